"""Small neural-network helpers shared by every method family."""

from __future__ import annotations

import copy
from collections.abc import Sequence

from typing import Literal

import torch
from torch import nn

Activation = Literal["tanh", "relu"]
#: the torch.nn class of each activation name a config may give
ACTIVATION_CLASSES: dict[str, str] = {"tanh": "Tanh", "relu": "ReLU"}


def mlp(in_dim: int, hidden: Sequence[int], out_dim: int, *, activation: type[nn.Module] = nn.ReLU,
        input_norm: bool = False, output_activation: nn.Module | None = None) -> nn.Sequential:
    """Linear layers with ``activation`` between them.

    ``input_norm=True`` makes the first block Linear -> LayerNorm -> Tanh, the input
    standardisation the thesis uses in the first layer of its FB/TD3 networks (Appendix C,
    "Misc.").
    """
    layers: list[nn.Module] = []
    dims = [in_dim, *hidden]
    for k, (a, b) in enumerate(zip(dims[:-1], dims[1:])):
        layers.append(nn.Linear(a, b))
        if k == 0 and input_norm:
            layers += [nn.LayerNorm(b), nn.Tanh()]
        else:
            layers.append(activation())
    layers.append(nn.Linear(dims[-1], out_dim))
    if output_activation is not None:
        layers.append(output_activation)
    return nn.Sequential(*layers)


def target_copy(net: nn.Module) -> nn.Module:
    """A frozen copy of ``net`` to serve as its target network."""
    target = copy.deepcopy(net)
    for p in target.parameters():
        p.requires_grad_(False)
    return target


@torch.no_grad()
def soft_update(target: nn.Module, online: nn.Module, tau: float) -> None:
    """Polyak averaging: theta^- <- (1 - tau) theta^- + tau theta."""
    for t, o in zip(target.parameters(), online.parameters()):
        t.lerp_(o, tau)
