"""Model predictive path integral control (MPPI): the one implementation in the package.

Two callers use it, each with its own settings:

* the Chapter 2 planning demo (:func:`thesislib.background.planning.plan`, Chapter 2,
  "One-step Model-based Reinforcement Learning"): the classic MPPI update, every sampled
  sequence weighted by ``exp((G - max G) / temperature)`` with a fixed sampling spread;
* PEARL's planner (:class:`thesislib.agents.pearl.MPPIPlanner`, Chapter 5, Eq. "mppi
  update" after Hansen et al. 2022): only the top ``elites`` sequences are kept, weighted
  by ``exp(tau z)`` with ``z`` their return standardised over the elites, the spread
  refitted to the elites each iteration, and momentum on the mean.

One iteration samples ``candidates`` sequences ``U ~ N(mean, std)`` clipped to
``[-bound, bound]``, scores them, and moves the mean to the weighted mean of the kept
sequences:

    w_i = softmax(tau * z_i),   mean <- momentum * mean + (1 - momentum) * sum_i w_i U_i

(and, with ``refit_std``, ``std <- sqrt(sum_i w_i (U_i - mean')^2)``, at least ``min_std``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
import torch

Score = Callable[[torch.Tensor], torch.Tensor]  # (n, *shape) candidate sequences -> (n,) scores


@dataclass(frozen=True)
class MPPISettings:
    """How one MPPI call samples, weights and updates (see the module docstring)."""

    iterations: int
    """Sample-and-update rounds per call."""
    candidates: int
    """Sequences sampled per round."""
    tau: float = 1.0
    """Inverse temperature of the weights ``exp(tau * z)`` (Eq. "mppi update")."""
    elites: int | None = None
    """Keep only the best this many sequences of a round (None: all of them, classic MPPI)."""
    standardise: bool = False
    """``z`` is the kept returns minus their maximum, divided by their standard deviation
    (PEARL: returns of order 1e2-1e4 would otherwise put all the weight on one sequence);
    False: the returns minus their maximum."""
    momentum: float = 0.0
    """Weight of the previous mean in the update (0: the new weighted mean alone)."""
    refit_std: bool = False
    """Refit the sampling spread to the weighted kept sequences each round (False: fixed)."""
    min_std: float = 0.0
    """Floor of the refitted spread."""
    keep_mean: bool = False
    """Replace the first candidate of every round by the current mean, so it competes."""
    bound: float = 1.0
    """Sequences are clipped to ``[-bound, bound]``."""

    def __post_init__(self) -> None:
        if self.iterations < 1 or self.candidates < 2:
            raise ValueError(f"MPPI needs iterations >= 1 and candidates >= 2, not {self.iterations}, "
                             f"{self.candidates}")
        if self.elites is not None and not 2 <= self.elites <= self.candidates:
            raise ValueError(f"elites must lie in [2, candidates={self.candidates}], not {self.elites}")
        if not 0.0 <= self.momentum < 1.0:
            raise ValueError(f"momentum must lie in [0, 1), not {self.momentum}")


def mppi(score: Score, mean: torch.Tensor, std: torch.Tensor | float, settings: MPPISettings, *,
         gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Improve the action-sequence distribution ``N(mean, std)``; returns the final
    ``(mean, std)``. ``mean`` has any shape (``H`` or ``H x a``); ``std`` is a tensor of that
    shape or a number. The noise is drawn with ``gen`` on its own device and moved to
    ``mean``'s (a CPU generator gives the same draws for every device)."""
    s = settings
    std = torch.as_tensor(std, dtype=mean.dtype, device=mean.device).expand_as(mean)
    for _ in range(s.iterations):
        noise = torch.randn(s.candidates, *mean.shape, generator=gen, device=gen.device).to(mean.device)
        U = (mean + std * noise).clamp(-s.bound, s.bound)
        if s.keep_mean:
            U[0] = mean
        G = score(U)
        if s.elites is not None:
            top = G.topk(s.elites)
            G, U = top.values, U[top.indices]
        z = G - G.max()
        if s.standardise:
            z = z / (G.std() + 1e-8)
        w = torch.softmax(s.tau * z, 0).view(-1, *([1] * mean.dim()))
        new_mean = (w * U).sum(0)
        if s.refit_std:
            std = (w * (U - new_mean) ** 2).sum(0).sqrt().clamp_min(s.min_std)
        mean = s.momentum * mean + (1 - s.momentum) * new_mean if s.momentum else new_mean
    return mean, std

