"""Networks whose parameters carry a leading *seed* dimension.

Every Chapter 3-4 agent is built from these layers so that ``S`` training seeds of one
config train as one model: a weight of shape ``S x in x out`` multiplies activations of
shape ``S x batch x in`` in one batched matmul (``torch.baddbmm``). Each seed's slice is
initialised from that seed's own ``torch.Generator`` and sees only its own batch, so
seed ``k`` of a stacked model follows the same computation as a separate run of seed
``k`` (tested). ``S = 1`` is an ordinary single run.

Adam and element-wise gradient clamping act per element, and every loss is a sum over
seeds of per-seed means, so nothing couples the seeds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as nnf
from torch import nn

Generators = Sequence[torch.Generator]


def make_generators(seeds: Sequence[int], device: torch.device | str = "cpu") -> list[torch.Generator]:
    """One generator per seed on ``device`` (initialisation and every random draw)."""
    gens = []
    for s in seeds:
        g = torch.Generator(device=device)
        g.manual_seed(int(s))
        gens.append(g)
    return gens


class StackedLinear(nn.Module):
    """``S`` independent linear layers: ``y[k] = x[k] @ W[k] + b[k]``.

    Initialised like :class:`torch.nn.Linear` (uniform in ``+-1/sqrt(in)``), each slice
    from its own generator. Inputs are ``S x ... x in``; any middle dimensions are
    flattened into one batch dimension.
    """

    def __init__(self, in_dim: int, out_dim: int, generators: Generators, device=None):
        super().__init__()
        S = len(generators)
        self.in_dim, self.out_dim = in_dim, out_dim
        bound = 1.0 / math.sqrt(in_dim)
        w = torch.empty(S, in_dim, out_dim, device=device)
        b = torch.empty(S, 1, out_dim, device=device)
        for k, g in enumerate(generators):
            # draw on the generator's device, then move: identical numbers whatever S is
            w[k] = (torch.rand(out_dim, in_dim, generator=g, device=g.device) * 2 - 1).mul_(bound).T.to(device)
            b[k] = (torch.rand(1, out_dim, generator=g, device=g.device) * 2 - 1).mul_(bound).to(device)
        self.weight = nn.Parameter(w)
        self.bias = nn.Parameter(b)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        shape = x.shape
        y = torch.baddbmm(self.bias, x.reshape(shape[0], -1, shape[-1]), self.weight)
        return y.reshape(*shape[:-1], self.out_dim)


class StackedLayerNorm(nn.Module):
    """Layer normalisation over the last dimension with per-seed gain and bias."""

    def __init__(self, dim: int, seeds: int, device=None):
        super().__init__()
        self.dim = dim
        self.weight = nn.Parameter(torch.ones(seeds, 1, dim, device=device))
        self.bias = nn.Parameter(torch.zeros(seeds, 1, dim, device=device))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        shape = x.shape
        y = nnf.layer_norm(x.reshape(shape[0], -1, self.dim), (self.dim,))
        return (y * self.weight + self.bias).reshape(shape)


class StackedMLP(nn.Module):
    """``in -> hidden... -> out`` with ReLU between layers.

    ``input_norm=True`` makes the first block Linear -> LayerNorm -> Tanh: the input
    standardisation of every FB / TD3 network (Appendix C, "Misc.").
    ``output_activation``: ``None``, ``"relu"`` (the preprocessors' 512-wide ReLU output)
    or ``"tanh"`` (the actors).
    """

    def __init__(self, in_dim: int, hidden: Sequence[int], out_dim: int, generators: Generators, *,
                 input_norm: bool = True, output_activation: str | None = None, device=None):
        super().__init__()
        if output_activation not in (None, "relu", "tanh"):
            raise ValueError(f"output_activation must be None, 'relu' or 'tanh', not {output_activation!r}")
        dims = [in_dim, *hidden, out_dim]
        self.layers = nn.ModuleList(StackedLinear(a, b, generators, device) for a, b in zip(dims[:-1], dims[1:]))
        self.norm = StackedLayerNorm(dims[1], len(generators), device) if input_norm and hidden else None
        self.output_activation = output_activation

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        last = len(self.layers) - 1
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i == last:
                break
            if i == 0 and self.norm is not None:
                x = torch.tanh(self.norm(x))
            else:
                x = torch.relu(x)
        if self.output_activation == "relu":
            x = torch.relu(x)
        elif self.output_activation == "tanh":
            x = torch.tanh(x)
        return x


class TwinHeads(nn.Module):
    """Two heads on the same input, evaluated in one batched matmul per layer.

    The heads of seed ``k`` are stored as stacks ``2k`` and ``2k + 1`` of one
    :class:`StackedMLP` with ``2S`` stacks; the output is ``S x 2 x ... x out``.
    """

    def __init__(self, in_dim: int, hidden: Sequence[int], out_dim: int, generators: Generators, *,
                 input_norm: bool = False, device=None):
        super().__init__()
        # stacks 2k and 2k + 1 both draw from seed k's generator, layer by layer; that
        # order does not depend on how many seeds are stacked, so stacked = separate runs
        both = [g for g in generators for _ in range(2)]
        self.net = StackedMLP(in_dim, hidden, out_dim, both, input_norm=input_norm, device=device)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        S = x.shape[0]
        x2 = x.unsqueeze(1).expand(S, 2, *x.shape[1:]).reshape(2 * S, *x.shape[1:])
        y = self.net(x2)
        return y.reshape(S, 2, *y.shape[1:])


def normalise_rows(x: torch.Tensor, radius: float) -> torch.Tensor:
    """Scale each row (last dimension) to norm ``radius`` (B and z live on the sqrt(d) sphere)."""
    return radius * nnf.normalize(x, dim=-1)
