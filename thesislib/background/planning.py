"""One-step model-based control (Chapter 2, "One-step Model-based Reinforcement Learning").

A dynamics model ``f_theta(s, a) -> s'`` is fitted by maximum likelihood (Eq. "mbrl MLE";
with a fixed-variance Gaussian this is mean-squared error) on random transitions of a
pendulum swing-up, then used by model-predictive control (Eq. "analytic mpc") with three
sampling-based planners, at equal numbers of evaluated action sequences per step:

* random shooting: sample sequences, execute the first action of the best;
* the cross-entropy method (CEM): refit a Gaussian to the elite sequences, repeat;
* model predictive path integral (MPPI): reweight samples by exp(return / temperature)
  (:func:`thesislib.planning.mppi` with every sample kept and a fixed spread).

Dynamics: ``theta'' = 3 g / (2 l) sin(theta) + 3 u / (m l^2)`` (theta = 0 upright),
``u in [-2, 2]``, ``dt = 0.05``; reward ``-(angle^2 + 0.1 omega^2 + 0.001 u^2)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..nets import mlp
from ..planning import MPPISettings, mppi
from ..results import RunContext
from ..utils import run_device, seed_everything

MAX_TORQUE, MAX_SPEED, DT, G, M, L = 2.0, 8.0, 0.05, 10.0, 1.0, 1.0
PLANNERS = ("random_shooting", "cem", "mppi")


def angle_normalize(x):
    return ((x + np.pi) % (2 * np.pi)) - np.pi


def pendulum_step(state: np.ndarray, u: np.ndarray) -> np.ndarray:
    """True dynamics on (..., 2) states [theta, omega] and (...,) torques (numpy or torch)."""
    lib = torch if isinstance(state, torch.Tensor) else np
    th, om = state[..., 0], state[..., 1]
    u = lib.clip(u, -MAX_TORQUE, MAX_TORQUE)
    om2 = om + (3 * G / (2 * L) * lib.sin(th) + 3.0 / (M * L ** 2) * u) * DT
    om2 = lib.clip(om2, -MAX_SPEED, MAX_SPEED)
    return lib.stack([th + om2 * DT, om2], -1)


def pendulum_reward(state, u):
    lib = torch if isinstance(state, torch.Tensor) else np
    th = ((state[..., 0] + np.pi) % (2 * np.pi)) - np.pi
    return -(th ** 2 + 0.1 * state[..., 1] ** 2 + 0.001 * lib.clip(u, -MAX_TORQUE, MAX_TORQUE) ** 2)


def features(state: torch.Tensor) -> torch.Tensor:
    return torch.stack([torch.cos(state[..., 0]), torch.sin(state[..., 0]), state[..., 1] / MAX_SPEED], -1)


class LearnedModel(torch.nn.Module):
    """Predicts the state change from (cos theta, sin theta, omega, u)."""

    def __init__(self, hidden: int = 64):
        super().__init__()
        self.net = mlp(4, (hidden, hidden), 2)

    def forward(self, state: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        x = torch.cat([features(state), (u / MAX_TORQUE)[..., None]], -1)
        return state + self.net(x) * torch.tensor([DT * MAX_SPEED, MAX_SPEED * 0.5], device=state.device)


def fit_model(n: int, rng: np.random.Generator, *, epochs: int = 60, hidden: int = 64,
              device: torch.device | str = "cpu") -> tuple[LearnedModel, float]:
    """Fit :class:`LearnedModel` on ``n`` random transitions; returns (model, held-out MSE)."""
    s = np.stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(-MAX_SPEED, MAX_SPEED, n)], -1)
    u = rng.uniform(-MAX_TORQUE, MAX_TORQUE, n)
    s2 = pendulum_step(s, u)
    S, U, S2 = (torch.as_tensor(x, dtype=torch.float32, device=device) for x in (s, u, s2))
    n_train = int(0.9 * n)
    model = LearnedModel(hidden).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    gen = torch.Generator().manual_seed(int(rng.integers(2**31)))  # CPU draws, moved to the device
    for _ in range(epochs):
        for idx in torch.randperm(n_train, generator=gen).to(device).split(128):
            loss = ((model(S[idx], U[idx]) - S2[idx]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
    with torch.no_grad():
        test = ((model(S[n_train:], U[n_train:]) - S2[n_train:]) ** 2).mean().item()
    return model, test


@torch.no_grad()
def rollout_returns(model, s0: torch.Tensor, U: torch.Tensor) -> torch.Tensor:
    """Predicted return of each action sequence ``U`` (K x H) from state ``s0``."""
    s = s0.expand(U.shape[0], 2)
    total = torch.zeros(U.shape[0], device=U.device)
    for t in range(U.shape[1]):
        s = model(s, U[:, t])
        total += pendulum_reward(s, U[:, t])
    return total


def plan(score, mean: torch.Tensor, *, planner: str, budget: int, gen: torch.Generator,
         iterations: int = 4, elite_frac: float = 0.1, temperature: float = 1.0,
         std: float = 1.0, bound: float = MAX_TORQUE) -> torch.Tensor:
    """One planning step over action sequences in ``[-bound, bound]^H``.

    ``score(U)`` maps K x H candidate sequences to K predicted returns (for MPC: a model
    rollout from the current state). ``mean`` (H,) is the warm-started sequence; the
    improved sequence is returned (MPC executes its first action). ``budget`` counts
    sequences over all iterations, so the planners are compared at equal model evaluations.
    Candidates live on ``mean``'s device; ``gen`` is a CPU generator (its draws are moved).
    """
    H, dev = mean.shape[0], mean.device
    if planner == "random_shooting":
        U = (torch.rand(budget, H, generator=gen).to(dev) * 2 - 1) * bound
        U[0] = mean
        return U[score(U).argmax()]
    if planner not in PLANNERS:
        raise ValueError(f"unknown planner {planner!r}; choose from {PLANNERS}")
    per_iter = max(2, budget // iterations)
    if planner == "mppi":  # the package's MPPI (thesislib.planning), classic settings: every sample weighted
        settings = MPPISettings(iterations=iterations, candidates=per_iter, tau=1 / temperature, bound=bound)
        return mppi(score, mean, std * bound, settings, gen=gen)[0]
    sigma = torch.full((H,), std * bound, device=dev)
    for _ in range(iterations):  # CEM: refit a Gaussian to the elites
        U = (mean + sigma * torch.randn(per_iter, H, generator=gen).to(dev)).clamp(-bound, bound)
        elite = U[score(U).topk(max(2, int(elite_frac * per_iter))).indices]
        mean, sigma = elite.mean(0), elite.std(0) + 1e-3
    return mean


@dataclass(frozen=True)
class PlanningConfig:
    seed: int = 0
    planner: str = "mppi"
    budget: int = 64
    horizon: int = 15
    episode_steps: int = 100
    episodes: int = 4
    model_transitions: int = 4_000
    true_model: bool = False
    """Plan with the true dynamics instead of the learned model (a reference)."""
    device: str = "cpu"
    """Torch device of the model and the planner's candidates ("cpu" or "cuda")."""


def run_planning(cfg: PlanningConfig, ctx: RunContext | None = None) -> dict:
    """MPC with one planner and budget; mean episode return from hanging-down starts."""
    if cfg.planner not in PLANNERS:
        raise ValueError(f"unknown planner {cfg.planner!r}; choose from {PLANNERS}")
    dev = run_device(cfg.device)
    rng = seed_everything(cfg.seed)
    model_rng = np.random.default_rng([cfg.seed, 99])  # same model for every planner/budget
    if cfg.true_model:
        model, model_mse = pendulum_step, 0.0
    else:
        model, model_mse = fit_model(cfg.model_transitions, model_rng, device=dev)
    gen = torch.Generator().manual_seed(cfg.seed)
    returns = []
    for _ in range(cfg.episodes):
        s = np.array([np.pi + rng.uniform(-0.2, 0.2), 0.0])
        mean = torch.zeros(cfg.horizon, device=dev)
        total = 0.0
        for _t in range(cfg.episode_steps):
            s0 = torch.as_tensor(s, dtype=torch.float32, device=dev)
            mean = plan(lambda U: rollout_returns(model, s0, U), mean, planner=cfg.planner,
                        budget=cfg.budget, gen=gen)
            u = float(mean[0])
            s2 = pendulum_step(s, np.array(u))
            total += float(pendulum_reward(s2, np.array(u)))
            s = s2
            mean = torch.cat([mean[1:], mean[-1:]])  # warm start: shift by one step
        returns.append(total)
    return {"return": float(np.mean(returns)), "returns": returns, "model_mse": model_mse}
