"""PEARL: Probabilistic Emission-Abating Reinforcement Learning (Chapter 5, Algorithm "PEARL").

Three pieces, each usable on its own:

* :class:`ProbabilisticEnsemble` — K probabilistic networks, each predicting a diagonal
  Gaussian over the next (normalised) state, trained with the Gaussian negative
  log-likelihood (Eq. "loss") on bootstrap resamples of the data. All members are
  evaluated at once: weights are stacked (K x in x out) and applied with batched matmuls.
* :class:`MPPIPlanner` — MPPI with trajectory sampling: U candidate action sequences,
  each rolled out by M particles, each particle tied to one fixed ensemble member; the
  return of a sequence is the particle mean of the summed rewards (Eq. "expected reward")
  and its *variance* across particles drives system identification. Elites are
  re-weighted by ``exp(temperature * normalised return)`` (Eq. "mppi update") with
  momentum on the mean; the update itself is :func:`thesislib.planning.mppi`, shared with
  the Chapter 2 demo. One planning step is one tensor computation per horizon step
  over candidates x particles.
* :class:`PEARL` — the agent: max-variance exploration with a model update after every
  step during the commissioning period, reward maximisation afterwards, and one model
  update per simulated day.

Devices and randomness: everything runs on the agent's ``device`` (the ensemble's
parameters and buffers, the planner's mean, every sampled tensor, and the sampling
generators, which are ``torch.Generator`` objects on that device). Nothing draws from
torch's global generator: the initial weights come from a CPU generator seeded with the
agent's seed (so they are the same on every device) and are then moved to the device.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
from torch import nn

from ..envs.buildings.interface import stack_history
from ..planning import MPPISettings, mppi
from ..nets import ACTIVATION_CLASSES, Activation
from ..utils import check_choice, check_positive, check_unit_interval
from .baselines import random_walk

Planner = Literal["mppi", "random_shooting"]
SystemID = Literal["max_variance", "random_walk"]
Engine = Literal["eager", "compiled"]


@dataclass(frozen=True)
class PEARLConfig:
    """PEARL and MPC-DNN, Table "PEARL and MPC-DNN hyperparameters" (Appendix C).

    The reward's emissions weight phi is not a field: it belongs to the reward the building
    scores, :data:`thesislib.envs.buildings.reward.PHI`, which the agent plans with too."""

    horizon_minutes: int = 300
    """Planning horizon H in minutes (Appendix C: 300, i.e. 30 control steps)."""
    history: int = 2
    """h: previous observations the model sees beside the current one."""
    lr: float = 3e-4
    """Adam step size of the model."""
    epochs: int = 25
    """Passes over the collected transitions per model update."""
    minibatch: int = 32
    """Minibatch size of the model updates."""
    candidates: int = 25
    """U: action sequences per planning iteration (random shooting draws this many once)."""
    particles: int = 10
    """M: trajectory-sampling particles per sequence (a multiple of ``ensemble``)."""
    mppi_iterations: int = 5
    """N: MPPI iterations per control step."""
    temperature: float = 2.0
    """tau of the elite weights exp(tau z), z an elite's return standardised over the elites
    (Eq. "mppi update"; the thesis gives no value and cites Hansen et al. 2022, whose
    temperature is 0.5 on unscaled returns). Why 2: docs/ch05.md (the planner's deviations)."""
    warm_start: bool = False
    """Whether each control step's MPPI search starts from the last plan shifted by one step
    (True, Hansen et al. 2022) or from the thesis's initial Gaussian, mean mu^0 = 0 (the
    mid-range setpoints) and spread 0.25, every step (False; Chapter 5: "sampled from an
    initially arbitrary multivariate Gaussian"; the thesis's code starts every call at its
    zero ``cem_init_mean``). Warm-starting makes PEARL execute search noise where the model
    is indifferent to a setpoint (``tests/test_pearl.py``; the measurements: docs/ch05.md)."""
    layers: int = 5
    """Fully connected layers of each network."""
    width: int = 200
    """Width of each hidden layer."""
    activation: Activation = "tanh"
    """Activation of the hidden layers (Appendix C: Tanh)."""
    ensemble: int = 5
    """K: members of the probabilistic ensemble (a deterministic network is one)."""
    system_id_minutes: int = 180
    """C: length of the commissioning period (max-variance or random-walk exploration)."""
    predict_delta: bool = False
    """False (the thesis's code, SPEC): networks predict the next normalised observation
    o_{t+1}, with a bounded mean. True: its change o_{t+1} - o_t (Chua et al. 2018), bounded
    to half the observation's range per step. The change model follows EnergyPlus's
    response better but held fewer of the chapter's checks at `default`, so the thesis's
    target is kept (docs/ch05.md, "Targets are the next state")."""
    probabilistic: bool = True
    """Gaussian-NLL ensemble (PEARL); False: one deterministic MSE network (MPC-DNN)."""
    planner: Planner = "mppi"
    """"mppi" (PEARL) or "random_shooting" (MPC-DNN: ``candidates`` uniform sequences,
    the best one's first action; the thesis's agents plan with the same number of
    candidates)."""
    system_id: SystemID = "max_variance"
    """Commissioning policy: "max_variance" (PEARL) or "random_walk" (Appendix C)."""
    random_walk_delta: float = 0.1
    """Largest step of the random walk per control step, in the [-1, 1] action scale."""
    discount: float = 1.0
    """gamma of the planned return sum_t gamma^t r_t over the horizon (Appendix C: 1)."""
    engine: Engine = "eager"
    """How the planner's particle step runs: "eager" (the reference) or "compiled" (the
    step and the reward compiled with ``torch.compile``, once per agent and batch shape;
    the `default`, `long` and `full` presets). The noise is drawn eagerly from the same
    generators either way, so the two engines plan with the same random numbers and
    differ only by floating-point rounding. Where compilation fails the agent warns once
    and plans eagerly; ``THESISLIB_ENGINE=eager`` forces eager without a warning
    (measured: docs/ch05.md, "Cost")."""

    def __post_init__(self) -> None:
        owner = "PEARLConfig"
        check_choice(owner, "engine", self.engine, ("eager", "compiled"))
        check_choice(owner, "activation", self.activation, ACTIVATION_CLASSES)
        check_choice(owner, "planner", self.planner, ("mppi", "random_shooting"))
        check_choice(owner, "system_id", self.system_id, ("max_variance", "random_walk"))
        check_positive(owner, horizon_minutes=self.horizon_minutes, lr=self.lr, epochs=self.epochs,
                        minibatch=self.minibatch, candidates=self.candidates, particles=self.particles,
                        mppi_iterations=self.mppi_iterations, layers=self.layers, width=self.width,
                        ensemble=self.ensemble, random_walk_delta=self.random_walk_delta)
        check_unit_interval(owner, discount=self.discount)
        if self.history < 0 or self.system_id_minutes < 0:
            raise ValueError(f"{owner}.history and system_id_minutes must be >= 0, not {self.history}, "
                             f"{self.system_id_minutes}")
        if not self.temperature >= 0:
            raise ValueError(f"{owner}.temperature must be >= 0 (0 weights the elites equally), not {self.temperature}")
        if self.system_id == "max_variance" and not self.probabilistic:
            raise ValueError("max-variance system identification needs the probabilistic ensemble's variance; "
                             "use system_id='random_walk' with a deterministic network (probabilistic=False)")

RewardFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]  # (states, actions) -> rewards


# ============================================================================ ensemble
class EnsembleLinear(nn.Module):
    """K independent linear layers applied to a (K, N, in) batch, the K members' weights
    drawn together from one ``generator`` (a CPU generator; torch's global one if None).
    Unlike :class:`thesislib.agents.networks.StackedLinear`, whose slices are seeds each
    drawn from its own generator, these are the members of one model's ensemble."""

    def __init__(self, k: int, d_in: int, d_out: int, *, generator: torch.Generator | None = None):
        super().__init__()
        bound = 1 / math.sqrt(d_in)
        self.weight = nn.Parameter(torch.empty(k, d_in, d_out).uniform_(-bound, bound, generator=generator))
        self.bias = nn.Parameter(torch.empty(k, 1, d_out).uniform_(-bound, bound, generator=generator))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


def tanh(x: torch.Tensor) -> torch.Tensor:
    """tanh computed as ``2 sigmoid(2x) - 1``: the same function (within 2e-7 in float32),
    measured 2.5-2.7x faster than ``torch.tanh`` on a (5, 50, 200) batch on one CPU thread,
    eager and compiled (docs/ch05.md, "Cost"). It is most of the ensemble's elementwise
    work in planning."""
    return 2 * torch.sigmoid(2 * x) - 1


class Tanh(nn.Module):
    """:func:`tanh` as a module (the ensemble's hidden activation for "tanh")."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return tanh(x)


def soft_clamp(x: torch.Tensor, low: torch.Tensor, high: torch.Tensor) -> torch.Tensor:
    """Smoothly keep ``x`` within (low, high) (PETS's log-variance bounds)."""
    x = high - nn.functional.softplus(high - x)
    return low + nn.functional.softplus(x - low)


class ProbabilisticEnsemble(nn.Module):
    """K Gaussian MLPs ``(x) -> (mean, log variance)`` over the next normalised state.

    Normalisation uses *fixed* bounds, never statistics of the training data (SPEC,
    "Normalisation in the reference code"; Appendix C): inputs are mapped from
    ``x_bounds`` to [-1, 1], targets from ``y_bounds`` to [-1, 1], so a commissioning set
    in which some input never moves (night-time solar radiation) cannot blow it up
    later. ``bounded``: the mean is ``tanh`` of the network's output, i.e. the sigmoid
    scaled to the target bounds, and samples are clipped to them. Bounds default to
    [-1, 1] (data already normalised).

    ``generator``: the CPU generator the initial weights are drawn from (torch's global
    one if None); ``device``: where the parameters and buffers live."""

    def __init__(self, d_in: int, d_out: int, *, members: int = 5, layers: int = 5, width: int = 200,
                 activation: type[nn.Module] = nn.Tanh, generator: torch.Generator | None = None,
                 device: torch.device | str | None = None, x_bounds=None, y_bounds=None, bounded: bool = True):
        super().__init__()
        self.members, self.d_in, self.d_out, self.bounded = members, d_in, d_out, bounded
        dims = [d_in] + [width] * (layers - 1)
        self.hidden = nn.ModuleList([EnsembleLinear(members, a, b, generator=generator)
                                     for a, b in zip(dims[:-1], dims[1:])])
        self.head = EnsembleLinear(members, dims[-1], 2 * d_out, generator=generator)
        self.act = Tanh() if activation is nn.Tanh else activation()
        self.max_logvar = nn.Parameter(torch.full((d_out,), 0.5))
        self.min_logvar = nn.Parameter(torch.full((d_out,), -10.0))
        for name, d, bounds in (("x", d_in, x_bounds), ("y", d_out, y_bounds)):
            low, high = (-np.ones(d), np.ones(d)) if bounds is None else bounds
            low, high = np.broadcast_to(np.asarray(low, np.float32), (d,)), np.broadcast_to(
                np.asarray(high, np.float32), (d,))
            if not np.all(high > low):
                raise ValueError(f"{name} bounds must have high > low in every column")
            self.register_buffer(f"{name}_low", torch.as_tensor(low.copy()))
            self.register_buffer(f"{name}_high", torch.as_tensor(high.copy()))
        if device is not None:
            self.to(device)

    @property
    def device(self) -> torch.device:
        return self.x_low.device

    def normalise_y(self, y: torch.Tensor) -> torch.Tensor:
        return 2 * (y - self.y_low) / (self.y_high - self.y_low) - 1

    def denormalise_y(self, y: torch.Tensor) -> torch.Tensor:
        return self.y_low + (y + 1) / 2 * (self.y_high - self.y_low)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x: (K, N, d_in) raw inputs -> mean, logvar: (K, N, d_out) in normalised units."""
        h = 2 * (x - self.x_low) / (self.x_high - self.x_low) - 1
        for layer in self.hidden:
            h = self.act(layer(h))
        mean, logvar = self.head(h).chunk(2, dim=-1)
        if self.bounded:
            mean = tanh(mean)
        return mean, soft_clamp(logvar, self.min_logvar, self.max_logvar)

    def sample(self, x: torch.Tensor, gen: torch.Generator | None = None, *, deterministic: bool = False,
               eps: torch.Tensor | None = None) -> torch.Tensor:
        """A sample of the next state (the mean if ``deterministic``), in raw units, for
        each (member, row), clipped to ``y_bounds`` if ``bounded``; ``eps`` gives the
        standard-normal noise (else it is drawn)."""
        mean, logvar = self(x)
        if not deterministic:
            if eps is None:
                eps = torch.randn(mean.shape, generator=gen, device=mean.device)
            mean = mean + eps * (0.5 * logvar).exp()
        if self.bounded:
            mean = mean.clamp(-1, 1)
        return self.denormalise_y(mean)

    def mse(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """Mean squared error of the means per member (a deterministic network's loss)."""
        mean, _ = self(x)
        return ((mean - self.normalise_y(y)) ** 2).mean(dim=(1, 2))

    def nll(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """Gaussian negative log-likelihood per member (Eq. "loss", constants dropped), plus
        the small penalty on the log-variance bounds that PETS uses."""
        mean, logvar = self(x)
        target = self.normalise_y(y)
        nll = (((mean - target) ** 2) * torch.exp(-logvar) + logvar).mean(dim=(1, 2))
        return nll + 0.01 * (self.max_logvar.sum() - self.min_logvar.sum()) / self.d_out


def fit_ensemble(model: ProbabilisticEnsemble, x: np.ndarray, y: np.ndarray, *, epochs: int = 25,
                 batch_size: int = 32, lr: float = 3e-4, rng: np.random.Generator | None = None,
                 optimizer: torch.optim.Optimizer | None = None, deterministic: bool = False) -> list[float]:
    """Train every member on its own bootstrap resample of (x, y) (raw units: the model's
    fixed bounds normalise them); returns the mean NLL of each epoch (Appendix C: Adam
    3e-4, 25 epochs, batch 32). ``deterministic``: MSE on the means instead (MPC-DNN's
    network)."""
    rng = rng or np.random.default_rng(0)
    dev = model.device
    X, Y = torch.as_tensor(x, dtype=torch.float32, device=dev), torch.as_tensor(y, dtype=torch.float32, device=dev)
    n, K = len(X), model.members
    boot = torch.as_tensor(rng.integers(0, n, (K, n)), device=dev)
    opt = optimizer or torch.optim.Adam(model.parameters(), lr=lr)
    history = []
    for _ in range(epochs):
        perm = torch.as_tensor(np.stack([rng.permutation(n) for _ in range(K)]), device=dev)
        order = torch.gather(boot, 1, perm)
        losses = []
        for k in range(0, n, batch_size):
            idx = order[:, k:k + batch_size]  # K x b
            loss = (model.mse if deterministic else model.nll)(X[idx], Y[idx]).sum()
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(loss.item() / K)
        history.append(float(np.mean(losses)))
    return history


# ============================================================================= planner
@dataclass(frozen=True)
class PlannerConfig:
    """PEARL's MPPI planner (Chapter 5, Eqs. "expected reward" and "mppi update"; Appendix C)."""

    horizon: int = 30
    """Planning steps (300 minutes at 10-minute control steps)."""
    candidates: int = 25
    """Action sequences sampled per iteration (U)."""
    particles: int = 10
    """Trajectory-sampling particles per sequence (M), particle m tied to member m mod K."""
    iterations: int = 5
    """MPPI iterations per control step (N)."""
    elite_frac: float = 0.2
    """Share of the candidates kept as elites (at least 2)."""
    temperature: float = 2.0
    """Weights exp(temperature * z) of the elites, z their return standardised over the elites
    (:attr:`PEARLConfig.temperature`)."""
    momentum: float = 0.1
    """Weight of the previous mean in each update."""
    warm_start: bool = False
    """Where each control step's search starts (:attr:`PEARLConfig.warm_start`):
    False, at the thesis's initial mean mu^0 = 0 every step; True, at the last plan shifted by
    one step (Hansen et al. 2022)."""
    init_std: float = 0.25
    """Sampling spread at the start of every control step."""
    min_std: float = 0.05
    """Floor of the refitted spread."""
    discount: float = 1.0
    """gamma of the return over the horizon, sum_t gamma^t r_t (Appendix C: 1)."""


def planner_config(cfg: PEARLConfig, step_minutes: int) -> PlannerConfig:
    """The :class:`PlannerConfig` of a :class:`PEARLConfig` at control
    steps of ``step_minutes`` (one particle for a deterministic network)."""
    return PlannerConfig(horizon=max(1, cfg.horizon_minutes // step_minutes), candidates=cfg.candidates,
                         particles=cfg.particles if cfg.probabilistic else 1, iterations=cfg.mppi_iterations,
                         temperature=cfg.temperature, warm_start=cfg.warm_start, discount=cfg.discount)


class MPPIPlanner:
    """MPPI over action sequences in [-1, 1]^(H x a) with trajectory sampling.

    ``step_fn(states, actions, member_of_particle)`` advances a (U, M, d) particle batch;
    with an ensemble it is :meth:`ensemble_step`. ``reward_fn(next_states, actions)``
    scores (U, M) transitions. Candidates, the mean and the generator live on ``device``.
    """

    OBJECTIVES = ("return", "variance")

    def __init__(self, action_dim: int, cfg: PlannerConfig, *, seed: int = 0,
                 device: torch.device | str = "cpu"):
        self.cfg, self.action_dim, self.device = cfg, action_dim, torch.device(device)
        self.gen = torch.Generator(device=self.device).manual_seed(seed)
        self.mean = torch.zeros(cfg.horizon, action_dim, device=self.device)
        # Eq. "mppi update" with this package's deviations (the notebook's "Planner" paragraph)
        self.settings = MPPISettings(iterations=cfg.iterations, candidates=cfg.candidates, tau=cfg.temperature,
                                     elites=max(2, int(round(cfg.elite_frac * cfg.candidates))), standardise=True,
                                     momentum=cfg.momentum, refit_std=True, min_std=cfg.min_std, keep_mean=True)

    def reset(self) -> None:
        self.mean.zero_()

    def rollout(self, step_fn, reward_fn: RewardFn, s0: torch.Tensor, U: torch.Tensor):
        """Discounted summed rewards of each candidate for each particle: (U, M)."""
        n_cand, M = U.shape[0], self.cfg.particles
        s = s0.expand(n_cand, M, -1)
        total = torch.zeros(n_cand, M, device=U.device)
        for t in range(U.shape[1]):
            a = U[:, t, None, :].expand(n_cand, M, -1)
            s = step_fn(s, a)
            total += self.cfg.discount ** t * reward_fn(s, a)
        return total

    @torch.no_grad()
    def random_shooting(self, step_fn, reward_fn: RewardFn, s0: np.ndarray) -> np.ndarray:
        """MPC-DNN's planner (Nagabandi et al.): ``candidates`` sequences drawn uniformly
        from [-1, 1], one evaluation, the first action of the best. "Both model-based agents
        plan with the same number of candidate actions" (Chapter 5, Baselines): U = 25."""
        cfg = self.cfg
        s0 = torch.as_tensor(s0, dtype=torch.float32, device=self.device)
        U = torch.rand(cfg.candidates, cfg.horizon, self.action_dim, generator=self.gen, device=self.device) * 2 - 1
        G = self.rollout(step_fn, reward_fn, s0, U)
        return U[G.mean(1).argmax(), 0].cpu().numpy()

    @torch.no_grad()
    def plan(self, step_fn, reward_fn: RewardFn, s0: np.ndarray, *, objective: str = "return") -> np.ndarray:
        """One planning step; returns the action to execute. ``objective="variance"`` is
        PEARL's max-variance system identification."""
        if objective not in self.OBJECTIVES:
            raise ValueError(f"unknown planning objective {objective!r}; choose from {self.OBJECTIVES}")
        cfg = self.cfg
        s0 = torch.as_tensor(s0, dtype=torch.float32, device=self.device)

        def score(U: torch.Tensor) -> torch.Tensor:
            G = self.rollout(step_fn, reward_fn, s0, U)  # candidates x particles
            return G.mean(1) if objective == "return" else G.var(1)

        return self.search(score)

    @torch.no_grad()
    def search(self, score) -> np.ndarray:
        """Eq. "mppi update" over ``score`` (``(U, H, a)`` candidate sequences -> ``(U,)``):
        from mu^0 = 0 (or, with ``warm_start``, the last plan shifted by one step) with
        spread ``init_std``; returns the first action of the final mean."""
        cfg = self.cfg
        start = self.mean.clone() if cfg.warm_start else torch.zeros_like(self.mean)
        mean, _ = mppi(score, start, cfg.init_std, self.settings, gen=self.gen)
        if cfg.warm_start:  # the shifted plan, where the next step starts
            self.mean = torch.cat([mean[1:], torch.zeros(1, self.action_dim, device=self.device)])
        return mean[0].cpu().numpy()

    @torch.no_grad()
    def blind(self) -> np.ndarray:
        """The sanity baseline "Blind planner" (Chapter 5 tables): :meth:`search` with every
        candidate scored by an independent standard normal draw, i.e. this planner's own
        start, spread, elites and weights driven by a model that knows nothing. What it
        executes is the search noise alone; a model worth having beats it."""
        return self.search(lambda U: torch.randn(U.shape[0], generator=self.gen, device=self.gen.device)
                           .to(U.device))


def particle_noise(model: ProbabilisticEnsemble, U: int, M: int, gen: torch.Generator, *,
                   common_noise: bool = True) -> torch.Tensor:
    """The standard-normal noise of one particle step, ``(K, U M/K, d)`` in the member-major
    layout :func:`ensemble_advance` takes. ``common_noise``: particle m draws the same noise
    for every candidate (common random numbers), so that candidates are compared on the
    same sampled futures and their return differences come from their actions, not from
    sampling noise. Each candidate's particles are still a trajectory-sampling estimate;
    only the comparison between candidates is less noisy."""
    K, d = model.members, model.d_out
    if common_noise:
        return (torch.randn(K, 1, M // K, d, generator=gen, device=gen.device).to(model.device)
                .expand(K, U, M // K, d).reshape(K, U * (M // K), d))
    return torch.randn(K, U * (M // K), d, generator=gen, device=gen.device).to(model.device)


def ensemble_advance(model: ProbabilisticEnsemble, x: torch.Tensor, eps: torch.Tensor | None) -> torch.Tensor:
    """The pure part of a particle step: inputs ``x`` ``(U, M, d_in)``, particle m of every
    candidate advanced by member ``m % K`` in one batched forward pass, with the noise
    ``eps`` of :func:`particle_noise` (None: the means, a deterministic network) ->
    ``(U, M, d_out)`` raw next values."""
    U, M, _ = x.shape
    K, d = model.members, model.d_out
    xk = x.view(U, M // K, K, -1).permute(2, 0, 1, 3).reshape(K, U * (M // K), -1)
    out = model.sample(xk, deterministic=eps is None, eps=eps)  # K x (U M/K) x d
    return out.view(K, U, M // K, d).permute(1, 2, 0, 3).reshape(U, M, d)


def ensemble_step(model: ProbabilisticEnsemble, make_input: Callable, gen: torch.Generator, *,
                  deterministic: bool = False, common_noise: bool = True):
    """A ``step_fn`` for :class:`MPPIPlanner`: :func:`ensemble_advance` of ``make_input(s,
    a)`` with the noise of :func:`particle_noise` (see there for ``common_noise``)."""

    def step(s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        eps = _step_noise(model, s, gen, deterministic=deterministic, common_noise=common_noise)
        return ensemble_advance(model, make_input(s, a), eps)

    return step


def _step_noise(model: ProbabilisticEnsemble, s: torch.Tensor, gen: torch.Generator, *, deterministic: bool,
                common_noise: bool = True) -> torch.Tensor | None:
    """The noise of one particle step from states ``s`` (candidates x particles x d), or
    None for a deterministic model; particles must be a multiple of the members."""
    U, M, _ = s.shape
    if M % model.members:
        raise ValueError(f"particles ({M}) must be a multiple of ensemble members ({model.members})")
    return None if deterministic else particle_noise(model, U, M, gen, common_noise=common_noise)


def planner_flops(cfg: PlannerConfig, d_in: int, d_out: int, layers: int, width: int) -> float:
    """Multiply-add FLOPs of one planning step (2 per multiply-add) through the ensemble."""
    dims = [d_in] + [width] * (layers - 1) + [2 * d_out]
    per_sample = sum(2 * a * b for a, b in zip(dims[:-1], dims[1:]))
    return float(per_sample * cfg.candidates * cfg.particles * cfg.horizon * cfg.iterations)


class _Compiled:
    """``fn`` through ``torch.compile`` (inductor, static shapes: one compilation per batch
    shape). If the compiled call fails where the eager one succeeds, it warns once and runs
    ``fn`` eagerly from then on; an error that eager ``fn`` raises too is raised as is."""

    def __init__(self, fn: Callable):
        import torch._dynamo

        cfg = torch._dynamo.config
        for name in ("recompile_limit", "cache_size_limit"):  # every agent of a worker process
            if hasattr(cfg, name):
                setattr(cfg, name, max(getattr(cfg, name), 256))
        self.fn, self.compiled = fn, torch.compile(fn, fullgraph=True, dynamic=False)

    def __call__(self, *args):
        if self.compiled is None:
            return self.fn(*args)
        try:
            return self.compiled(*args)
        except Exception as e:  # noqa: BLE001 - retried eagerly below
            out = self.fn(*args)  # raises if the inputs, not the compiler, are at fault
            warnings.warn(f"thesislib: PEARL's compiled planner is unavailable ({type(e).__name__}: "
                          f"{str(e).splitlines()[0] if str(e) else ''}); planning eagerly", RuntimeWarning,
                          stacklevel=2)
            self.compiled = None
            return out


# ============================================================================== agent
class PEARL:
    """The agent of Algorithm "PEARL" for any system with a known reward; ``cfg`` is the
    preset's :class:`PEARLConfig` (Appendix C table).

    The model input is the current observation, the previous ``history`` observations and
    the action. It predicts the next observation (or, with ``predict_delta``, its change)
    of every *learned* column: the columns of ``clock`` — ``(sin column, cos column,
    period in steps)`` pairs of calendar features — are known in advance and advanced
    analytically by a rotation of ``2 pi / period`` per step, never learned (SPEC,
    "Normalisation in the reference code"). Inputs and targets are normalised with the
    fixed bounds ``obs_low``/``obs_high`` (actions are already in [-1, 1]); the mean is
    bounded and sampled states are clipped to the bounds (:class:`ProbabilisticEnsemble`).
    Bounds default to [-1, 1] per column. ``reward_fn(next_obs, action)`` is the
    ground-truth reward on batches (the agent knows the reward function).

    ``device``: where the ensemble, the planner and every tensor they make live (a
    ``torch.device`` or its name; :func:`thesislib.utils.select_device` resolves "auto").
    Torch's global generator is neither reseeded nor drawn from.
    """

    def __init__(self, obs_dim: int, action_dim: int, reward_fn: RewardFn, cfg: PEARLConfig,
                 *, obs_low=None, obs_high=None, clock: tuple = (), step_minutes: int = 10, seed: int = 0,
                 device: torch.device | str = "cpu"):
        self.cfg, self.obs_dim, self.action_dim, self.reward_fn = cfg, obs_dim, action_dim, reward_fn
        self.device = torch.device(device)
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.gen = torch.Generator(device=self.device).manual_seed(seed)
        # cfg's choices (planner, system_id, activation) were checked when it was made
        low = np.full(obs_dim, -1.0, np.float32) if obs_low is None else np.asarray(obs_low, np.float32)
        high = np.full(obs_dim, 1.0, np.float32) if obs_high is None else np.asarray(obs_high, np.float32)
        if low.shape != (obs_dim,) or high.shape != (obs_dim,) or not np.all(high > low):
            raise ValueError(f"obs_low/obs_high must be ({obs_dim},) arrays with high > low")
        self.obs_low, self.obs_high = low, high
        self.clock = tuple((int(i), int(j), float(period)) for i, j, period in clock)
        known = {c for i, j, _ in self.clock for c in (i, j)}
        self.learned = np.array([c for c in range(obs_dim) if c not in known])
        d_state = obs_dim * (cfg.history + 1)
        x_low = np.r_[np.tile(low, cfg.history + 1), -np.ones(action_dim, np.float32)]
        x_high = np.r_[np.tile(high, cfg.history + 1), np.ones(action_dim, np.float32)]
        span = (high - low)[self.learned]
        y_bounds = (-span / 2, span / 2) if cfg.predict_delta else (low[self.learned], high[self.learned])
        # a deterministic network (MPC-DNN) is an ensemble of one trained on MSE
        self.deterministic = not cfg.probabilistic
        self.model = ProbabilisticEnsemble(d_state + action_dim, len(self.learned),
                                           members=1 if self.deterministic else cfg.ensemble,
                                           layers=cfg.layers, width=cfg.width,
                                           activation=getattr(nn, ACTIVATION_CLASSES[cfg.activation]),
                                           generator=torch.Generator().manual_seed(seed), device=self.device,
                                           x_bounds=(x_low, x_high), y_bounds=y_bounds)
        self._low = torch.as_tensor(low, device=self.device)
        self._high = torch.as_tensor(high, device=self.device)
        self._learned = torch.as_tensor(self.learned, device=self.device, dtype=torch.long)
        self.walk = np.zeros(action_dim)
        self.opt = torch.optim.Adam(self.model.parameters(), lr=cfg.lr)
        self.planner = MPPIPlanner(action_dim, planner_config(cfg, step_minutes), seed=seed, device=self.device)
        self.commissioning_steps = cfg.system_id_minutes // step_minutes
        self.steps_per_day = 24 * 60 // step_minutes
        self.t = 0
        self.X, self.Y = [], []
        self.history: list[np.ndarray] = []
        self.model_losses: list[float] = []
        self._fns: tuple[Callable, Callable] | None = None

    # ------------------------------------------------------------------ helpers
    def state(self, obs: np.ndarray) -> np.ndarray:
        """[o_t, o_{t-1}, ..., o_{t-h}] with the first observation repeated at the start
        (:func:`thesislib.envs.buildings.interface.stack_history`)."""
        return stack_history(self.history + [obs], self.cfg.history)

    def advance_clock(self, obs: torch.Tensor) -> torch.Tensor:
        """The calendar columns one step later: each (sin, cos) pair rotated by 2 pi / period."""
        out = obs.clone()
        for i, j, period in self.clock:
            c, s = math.cos(2 * math.pi / period), math.sin(2 * math.pi / period)
            out[..., i] = obs[..., i] * c + obs[..., j] * s
            out[..., j] = obs[..., j] * c - obs[..., i] * s
        return out

    def _transition(self, s: torch.Tensor, a: torch.Tensor, eps: torch.Tensor | None) -> torch.Tensor:
        """One particle step, a pure function of its tensors (what the compiled engine
        compiles): learned columns from the ensemble (plus the current value with
        ``predict_delta``) clipped to the observation bounds, calendar columns rotated,
        history window shifted; ``eps`` is the step's noise (:func:`particle_noise`)."""
        obs_dim, learned = self.obs_dim, self._learned
        current = s[..., :obs_dim]
        out = ensemble_advance(self.model, torch.cat([s, a], -1), eps)  # next value, or change from the current
        nxt = self.advance_clock(current)
        value = current[..., learned] + out if self.cfg.predict_delta else out
        nxt[..., learned] = torch.minimum(torch.maximum(value, self._low[learned]), self._high[learned])
        return torch.cat([nxt, s[..., :-obs_dim]], -1)  # shift the history window

    def _engine(self) -> tuple[Callable, Callable]:
        """``(transition, reward)`` as the config's engine runs them (built once per agent)."""
        if self._fns is None:
            self._fns = (self._transition, self._reward)
            if self.cfg.engine == "compiled" and os.environ.get("THESISLIB_ENGINE", "").lower() != "eager":
                self._fns = (_Compiled(self._transition), _Compiled(self._reward))
        return self._fns

    def _step_fn(self, gen: torch.Generator | None = None):
        """A particle step for the planner: the noise drawn eagerly from ``gen`` (the
        agent's if None), then :meth:`_transition` on the config's engine."""
        transition, _ = self._engine()
        gen = self.gen if gen is None else gen
        model, det = self.model, self.deterministic

        def step(s, a):
            return transition(s, a, _step_noise(model, s, gen, deterministic=det))

        return step

    def _reward(self, s, a):
        return self.reward_fn(s[..., : self.obs_dim], a)

    def _planning_reward(self, s, a):
        return self._engine()[1](s, a)

    @property
    def commissioning(self) -> bool:
        return self.t < self.commissioning_steps

    # ------------------------------------------------------------------- acting
    def act(self, obs: np.ndarray) -> np.ndarray:
        s = self.state(obs)
        if self.commissioning and self.cfg.system_id == "random_walk":
            self.walk = random_walk(self.walk, -1.0, 1.0, self.cfg.random_walk_delta, self.rng)
            return self.walk.astype(np.float32)
        if len(self.X) < 2:  # nothing to fit yet: explore at random
            return self.rng.uniform(-1, 1, self.action_dim).astype(np.float32)
        if self.commissioning:
            return self.planner.plan(self._step_fn(), self._planning_reward, s, objective="variance").astype(np.float32)
        if self.cfg.planner == "random_shooting":
            return self.planner.random_shooting(self._step_fn(), self._planning_reward, s).astype(np.float32)
        return self.planner.plan(self._step_fn(), self._planning_reward, s, objective="return").astype(np.float32)

    def observe(self, obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray, *,
                refit: bool | None = None) -> None:
        """Add (s_t, a_t, s_{t+1}); refit after every commissioning step, then daily
        (``refit`` overrides that schedule)."""
        self.X.append(np.r_[self.state(obs), action])
        target = np.asarray(next_obs, np.float32)[self.learned]
        self.Y.append(target - np.asarray(obs, np.float32)[self.learned] if self.cfg.predict_delta else target)
        self.history.append(np.asarray(obs, np.float32))
        self.history = self.history[-self.cfg.history:] if self.cfg.history else []
        self.t += 1
        if refit is None:
            refit = self.commissioning or self.t == self.commissioning_steps or self.t % self.steps_per_day == 0
        if refit:
            self.fit()

    def fit(self) -> None:
        if len(self.X) < 2:
            return
        hist = fit_ensemble(self.model, np.array(self.X), np.array(self.Y), epochs=self.cfg.epochs,
                            batch_size=self.cfg.minibatch, rng=self.rng, optimizer=self.opt,
                            deterministic=self.deterministic)
        self.model_losses.append(hist[-1])

    # ------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict:
        """Everything needed to continue exactly where the agent is (networks, optimiser,
        data, history, random generators), as tensors and plain Python values only, so
        that it loads with ``torch.load(weights_only=True)``."""
        def stack(rows: list[np.ndarray], width: int) -> torch.Tensor:
            return torch.as_tensor(np.array(rows, np.float32).reshape(len(rows), width))

        return {"model": self.model.state_dict(), "opt": self.opt.state_dict(),
                "rng": self.rng.bit_generator.state, "gen": self.gen.get_state(),
                "planner_gen": self.planner.gen.get_state(), "planner_mean": self.planner.mean.clone(),
                "t": self.t, "X": stack(self.X, self.model.d_in), "Y": stack(self.Y, len(self.learned)),
                "history": stack(self.history, self.obs_dim), "model_losses": [float(v) for v in self.model_losses],
                "walk": torch.as_tensor(self.walk, dtype=torch.float64)}

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict` (loaded with any ``map_location``: tensors are moved
        to this agent's device)."""
        self.model.load_state_dict(state["model"])
        self.opt.load_state_dict(state["opt"])
        self.rng = np.random.default_rng()
        self.rng.bit_generator.state = state["rng"]
        self.gen.set_state(state["gen"].cpu())
        self.planner.gen.set_state(state["planner_gen"].cpu())
        self.planner.mean = state["planner_mean"].to(self.device).clone()
        rows = lambda t: list(np.asarray(t.cpu(), np.float32))  # noqa: E731
        self.t, self.X, self.Y = int(state["t"]), rows(state["X"]), rows(state["Y"])
        self.history, self.model_losses = rows(state["history"]), list(state["model_losses"])
        self.walk = state["walk"].cpu().numpy().copy()

    # ------------------------------------------------------------- diagnostics
    @torch.no_grad()
    def open_loop_error(self, observations: np.ndarray, actions: np.ndarray, *, horizon: int,
                        dims: slice | list[int], every: int = 6, seed: int | None = None) -> float:
        """The model's *planning error* on a held-out trajectory (Chapter 5, system ID):
        from every ``every``-th step, roll the model forward ``horizon`` steps under the
        trajectory's own actions (particles as in planning) and average the absolute error
        of the particle-mean prediction of ``observations[:, dims]`` over the horizon.
        ``observations`` has one more row than ``actions``. The particles' noise comes from
        a generator seeded with ``seed`` (the agent's seed if None), made afresh for this
        call: the error does not depend on what was evaluated before."""
        obs, act = np.asarray(observations, np.float32), np.asarray(actions, np.float32)
        if len(obs) != len(act) + 1:
            raise ValueError("observations must have one more row than actions")
        gen = torch.Generator(device=self.device).manual_seed(self.seed if seed is None else seed)
        step = self._step_fn(gen)
        M = 1 if self.deterministic else self.cfg.particles
        h = self.cfg.history
        starts = list(range(h, len(act) - horizon + 1, every))
        if not starts:
            raise ValueError(f"trajectory of {len(act)} steps is shorter than the horizon {horizon} + history {h}")
        errors = []
        for t0 in starts:
            s0 = np.concatenate([obs[t0 - k] for k in range(h + 1)])
            s = torch.as_tensor(s0, device=self.device).expand(1, M, -1)
            err = []
            for t in range(horizon):
                a = torch.as_tensor(act[t0 + t], device=self.device).expand(1, M, -1)
                s = step(s, a)
                pred = s[0, :, : self.obs_dim].mean(0).cpu().numpy()
                err.append(np.abs(pred[dims] - obs[t0 + t + 1][dims]).mean())
            errors.append(np.mean(err))
        return float(np.mean(errors))


def persistence_error(observations: np.ndarray, *, horizon: int, dims: slice | list[int], every: int = 6,
                      history: int = 0) -> float:
    """The "no change" predictor's error on the same starts and horizon as
    :meth:`PEARL.open_loop_error`: every future observation predicted equal to the start's."""
    obs = np.asarray(observations, np.float32)
    starts = list(range(history, len(obs) - 1 - horizon + 1, every))
    if not starts:
        raise ValueError(f"trajectory of {len(obs) - 1} steps is shorter than the horizon {horizon}")
    return float(np.mean([np.abs(obs[t0 + 1:t0 + horizon + 1][:, dims] - obs[t0][dims]).mean() for t0 in starts]))
