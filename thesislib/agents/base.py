"""What every Chapter 3-4 agent shares: stacked seeds, devices, random draws, checkpoints.

An agent holds ``S = len(seeds)`` independent models (:mod:`.networks`). Its public
methods take and return tensors with a leading seed dimension:

* ``update(batch, step) -> dict[str, float]`` with every batch field ``S x n x ...``;
* ``act(obs, task, eval=True)`` with ``obs`` ``S x n x obs_dim`` and a task ``S x d`` (or
  ``S x n x d``), returning ``S x n x action_dim`` actions in [-1, 1];
* ``infer_task(obs, rewards)`` / ``infer_task_from_goal(goal_obs)`` returning ``S x d``
  task vectors (single-task baselines return their task id);
* ``state_dict()`` / ``load_state_dict()`` which round-trip exactly (random generators
  included), loadable with ``torch.load(weights_only=True)``.

A 2-D ``obs`` (``n x obs_dim``) is shared by every seed, so a single run reads naturally:
``agent.act(obs, z)`` returns ``S x n x action_dim`` (``S = 1``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from ..utils import select_device
from .networks import make_generators


class AgentConfigError(ValueError):
    """An agent was asked for with a config or dimensions that do not fit."""


def noisy_action(mu: torch.Tensor, noise: torch.Tensor, std: float, clip: float) -> torch.Tensor:
    """Target-policy smoothing (Fujimoto et al. 2018; Appendix C "Actor"): ``mu`` plus
    ``N(0, std^2)`` noise clipped to ``+-clip``, clamped to the action box. The clamp is
    straight-through so the actor's gradient still reaches ``mu`` at the box's edge."""
    a = mu + torch.clamp(noise * std, -clip, clip)
    clamped = torch.clamp(a, -1.0, 1.0)
    return a - a.detach() + clamped.detach()


#: training engines: one compiled pure-function step, or the eager reference (:mod:`.engine`)
ENGINES = ("compiled", "eager")


class Nets(nn.Module):
    """An agent's networks under one module, so that :func:`torch.func.functional_call`
    can run any of the agent's methods with every parameter swapped at once (the compiled
    engine, :mod:`.engine`): ``nets(fn, *args)`` is ``fn(nets, *args)``."""

    def __init__(self, **modules: nn.Module):
        super().__init__()
        for name, module in modules.items():
            self.add_module(name, module)

    def forward(self, fn, *args):
        return fn(self, *args)


class StackedAgent:
    """Seeds, device, per-seed random draws and checkpointing for an agent."""

    #: attribute names of the networks / optimisers / tensors in a checkpoint
    _modules: tuple[str, ...] = ()
    _optimisers: tuple[str, ...] = ()
    _tensors: tuple[str, ...] = ()
    #: the function of :mod:`.engine` that builds this kind's compiled update (None: eager only)
    _compiled_step: str | None = None
    engine: str = "eager"
    _compiled = None

    def __init__(self, obs_dim: int, action_dim: int, *, seeds: Sequence[int] = (0,),
                 device: torch.device | str | None = "cpu"):
        if int(obs_dim) <= 0 or int(action_dim) <= 0:
            raise AgentConfigError(f"obs_dim and action_dim must be positive, got {obs_dim} and {action_dim}")
        seeds = tuple(int(s) for s in seeds)
        if not seeds or len(set(seeds)) != len(seeds):
            raise AgentConfigError(f"seeds must be a non-empty tuple of distinct integers, got {seeds}")
        self.obs_dim, self.action_dim = int(obs_dim), int(action_dim)
        self.seeds = seeds
        self.S = len(seeds)
        self.device = select_device(device or "cpu")
        self.generators = make_generators(seeds, self.device)

    # ------------------------------------------------------------------ random draws
    def randn(self, *shape: int) -> torch.Tensor:
        """``S x shape`` standard normals, slice k from seed k's generator."""
        return torch.stack([torch.randn(shape, generator=g, device=self.device) for g in self.generators])

    def rand(self, *shape: int) -> torch.Tensor:
        """``S x shape`` uniforms on [0, 1)."""
        return torch.stack([torch.rand(shape, generator=g, device=self.device) for g in self.generators])

    def randperm(self, n: int) -> torch.Tensor:
        """``S x n``: a permutation of ``range(n)`` per seed."""
        return torch.stack([torch.randperm(n, generator=g, device=self.device) for g in self.generators])

    # ------------------------------------------------------------------ conservatism
    def tune_alpha(self, penalty: torch.Tensor, budget: float) -> torch.Tensor:
        """One step of Lagrangian dual descent on ``self.log_alpha`` (Appendix C, α tuning;
        Appendix G's ``_tune_alpha``), then the new α per seed, detached."""
        from . import losses

        a_loss = losses.alpha_loss(self.log_alpha, penalty, budget).sum()
        self.alpha_opt.zero_grad(set_to_none=True)
        a_loss.backward(inputs=[self.log_alpha])
        self.alpha_opt.step()
        return losses.alpha(self.log_alpha).detach()

    # ------------------------------------------------------------------ inputs
    def tensor(self, x: Any, dim: int | None = None, what: str = "input") -> torch.Tensor:
        """``x`` as a float32 tensor on the agent's device with a leading seed dimension.

        A tensor without the seed dimension (``x.ndim == 2`` for observations) is shared
        by every seed. ``dim`` checks the last dimension.
        """
        t = torch.as_tensor(x, dtype=torch.float32, device=self.device)
        if dim is not None and t.shape[-1] != dim:
            raise AgentConfigError(f"{type(self).__name__}: {what} has last dimension {t.shape[-1]}, "
                                   f"but the agent was built for {dim}")
        if t.dim() == 2:
            t = t.unsqueeze(0).expand(self.S, *t.shape)
        elif t.dim() != 3 or t.shape[0] != self.S:
            raise AgentConfigError(f"{type(self).__name__}: {what} must be n x {dim} or "
                                   f"{self.S} x n x {dim} (seeds first), got shape {tuple(t.shape)}")
        return t

    def task_tensor(self, task: Any, n: int, dim: int | None = None, what: str = "task") -> torch.Tensor:
        """A task vector (``d``, ``S x d`` or ``S x n x d``) as ``S x n x d``: one task per
        seed, shared by that seed's ``n`` observations."""
        t = torch.as_tensor(task, dtype=torch.float32, device=self.device)
        if dim is not None and t.shape[-1] != dim:
            raise AgentConfigError(f"{type(self).__name__}: a {what} has dimension {dim}, got shape {tuple(t.shape)}")
        if t.dim() == 1:
            t = t.expand(self.S, -1)
        if t.dim() == 2:
            t = t.unsqueeze(1).expand(-1, n, -1)
        return t

    def goal_tensor(self, goal_obs: Any) -> torch.Tensor:
        """One goal observation, or one per seed, as ``S x 1 x obs_dim``."""
        g = torch.as_tensor(goal_obs, dtype=torch.float32, device=self.device).reshape(-1, self.obs_dim)
        if g.shape[0] not in (1, self.S):
            raise AgentConfigError(f"goal_obs must be one goal or one per seed ({self.S}), got {g.shape[0]}")
        return g.expand(self.S, -1).unsqueeze(1)

    def batch_tensors(self, batch: Any) -> dict[str, torch.Tensor]:
        """A batch (mapping or object with obs/action/next_obs/discount/...) as stacked
        tensors; a batch without ``discount`` gets ones."""
        get = batch.get if isinstance(batch, Mapping) else lambda k, d=None: getattr(batch, k, d)
        out = {}
        for key, dim in (("obs", self.obs_dim), ("next_obs", self.obs_dim), ("action", self.action_dim)):
            value = get(key)
            if value is None:
                raise AgentConfigError(f"{type(self).__name__}.update: the batch has no {key!r}")
            out[key] = self.tensor(value, dim, key)
        for key in ("discount", "reward"):
            value = get(key)
            if value is not None:
                t = torch.as_tensor(value, dtype=torch.float32, device=self.device)
                out[key] = t.reshape(self.S, -1) if t.numel() == out["obs"].shape[0] * out["obs"].shape[1] \
                    else t.reshape(1, -1).expand(self.S, -1)
        if "discount" not in out:  # no episode ends in the batch
            out["discount"] = torch.ones(out["obs"].shape[:2], device=self.device)
        for key in ("future_obs", "goal"):
            value = get(key)
            if value is not None:
                out[key] = self.tensor(value, self.obs_dim, key)
        return out

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        return {
            "seeds": list(self.seeds),
            "modules": {k: getattr(self, k).state_dict() for k in self._modules},
            "optimisers": {k: getattr(self, k).state_dict() for k in self._optimisers},
            "tensors": {k: getattr(self, k).detach().clone() for k in self._tensors},
            "generators": [g.get_state() for g in self.generators],
        }

    def load_state_dict(self, state: dict) -> None:
        if list(state["seeds"]) != list(self.seeds):
            raise AgentConfigError(f"checkpoint is for seeds {state['seeds']}, this agent has {list(self.seeds)}")
        for k in self._modules:
            getattr(self, k).load_state_dict(state["modules"][k])
        for k in self._optimisers:
            getattr(self, k).load_state_dict(state["optimisers"][k])
        with torch.no_grad():
            for k in self._tensors:
                getattr(self, k).copy_(state["tensors"][k])
        for g, s in zip(self.generators, state["generators"]):
            g.set_state(s.cpu() if self.device.type == "cpu" else s)
        if self._compiled is not None:  # the optimisers now hold new state tensors
            self._compiled.rebind()

    # ------------------------------------------------------------------ training engine
    def adam_kind(self, scalar: bool = False) -> dict:
        """``torch.optim.Adam``'s implementation for this agent's optimisers: fused on CUDA
        (its step counters live on the GPU, where the compiled engine updates them), and on
        a CPU the one each agent has always used (``foreach``; the default for a scalar),
        so that CPU runs keep their numbers."""
        if self.device.type == "cuda":
            return {"fused": True}
        return {} if scalar else {"foreach": True}

    def _init_engine(self, cfg) -> None:
        """Read ``cfg.engine``: "compiled" (:mod:`.engine`) or "eager" (autograd + torch.optim)."""
        engine = getattr(cfg, "engine", "eager")
        if engine not in ENGINES:
            raise AgentConfigError(f"engine must be one of {ENGINES}, not {engine!r}")
        self.engine, self._compiled = engine, None

    def _train_step(self, *inputs) -> dict[str, torch.Tensor]:
        """One update on ``inputs`` (the agent's ``_update`` arguments, its draws among
        them): the compiled step where there is one, else ``_update``; the metrics as 0-d
        means over seeds."""
        step = self._engine()
        if step is not None:
            return step(*inputs)
        return {k: v.detach().float().mean() for k, v in self._update(*inputs).items()}

    def _engine(self):
        """The compiled step for this agent (built at the first update), or None for the
        eager engine (asked for, or compilation unavailable: warned once by the engine)."""
        if self.engine != "compiled" or self._compiled_step is None:
            return None
        if self._compiled is None:
            from . import engine

            self._compiled = getattr(engine, self._compiled_step)(self)
            if self._compiled is None:
                self.engine = "eager"
        return self._compiled

    def parameters_of(self, *names: str) -> list[nn.Parameter]:
        return [p for n in names for p in getattr(self, n).parameters()]

    def tensors_on_device(self) -> bool:
        """Every parameter and buffer of the agent's networks lives on its device."""
        return all(t.device.type == self.device.type
                   for k in self._modules for t in [*getattr(self, k).parameters(), *getattr(self, k).buffers()])


def mean_metrics(values: Mapping[str, torch.Tensor]) -> dict[str, float]:
    """Per-seed metric tensors -> floats (means over seeds)."""
    return {k: float(v.detach().float().mean()) for k, v in values.items()}


def to_numpy(x: torch.Tensor) -> np.ndarray:
    return x.detach().float().cpu().numpy()
