"""Unsupervised exploration agents that collect ExORL-style datasets (thesis Appendix B).

ExORL's datasets were collected by URLB agents trained online on an intrinsic reward,
with a DDPG-style actor-critic underneath; everything the agent experiences is the
dataset. Two of them are used in the thesis:

* **RND** (Random Network Distillation): intrinsic reward = error of a predictor network
  trained to match a fixed random target network on (normalised) observations; high where
  the agent has rarely been. Informally the thesis says RND datasets have *high* state
  diversity.
* **DIAYN** (Diversity is All You Need): a skill ``z`` (one-hot, resampled every
  ``skill_every`` steps) conditions the policy; a discriminator learns ``q(z | s')`` and
  the intrinsic reward is ``log q(z | s') - log p(z)``, so skills become distinguishable
  by the states they reach (*medium* diversity).

The actor-critic is deterministic with Gaussian exploration noise (std 0.2, clipped at
0.3 in the target), twin critics with a min target and Polyak-averaged targets, as in
URLB's DDPG. Sizes are set by :class:`ExploreConfig` (URLB uses 1024-wide networks and
batch 1024; the presets choose smaller ones for CPUs).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as Fn
from torch import nn

from ..nets import mlp, soft_update, target_copy


@dataclass(frozen=True)
class DatasetsConfig:
    """Datasets collected here when no ExORL download is available (Appendix B)."""

    episodes: int = 100
    """Episodes per domain and agent (1,000 steps each; jaco 250): 100 = the thesis's 100k sets."""
    agents: tuple[str, ...] = ("random", "diayn", "rnd")
    domains: tuple[str, ...] = ("walker", "quadruped", "point_mass_maze", "jaco", "cheetah")
    explore_hidden: int = 256
    """Width of the RND/DIAYN actor-critic (URLB: 1024)."""
    explore_batch: int = 256
    """RND/DIAYN batch size (URLB: 1024)."""
    explore_lr: float = 1e-4
    """Adam step size of the RND/DIAYN networks (URLB: 1e-4)."""
    explore_envs: int = 8
    """Environments the RND/DIAYN collector steps in lock-step (one batched actor call per step)."""
    explore_update_every: int = 8
    """One RND/DIAYN update every this many environment steps, all environments counted
    (URLB: 2 with one environment; 8 with 8 environments = one update per lock-step)."""

    def explore_fields(self) -> dict:
        """The explorer's ``explore_*`` fields, as a cached collection's config
        (:class:`~thesislib.data.base_collection.BaseCollection`, Chapter 4's
        ``DynamicsCollection``) takes them."""
        return {"explore_hidden": self.explore_hidden, "explore_batch": self.explore_batch,
                "explore_lr": self.explore_lr, "explore_envs": self.explore_envs,
                "explore_update_every": self.explore_update_every}

AGENTS = ("rnd", "diayn")


@dataclass(frozen=True)
class ExploreConfig:
    agent: str = "rnd"
    hidden: int = 256
    lr: float = 1e-4
    batch_size: int = 256
    discount: float = 0.99
    polyak: float = 0.01
    noise_std: float = 0.2
    noise_clip: float = 0.3
    seed_steps: int = 4_000
    """Uniform random actions before learning starts (URLB: num_seed_frames)."""
    update_every: int = 8
    """One gradient update every ``update_every`` environment steps, counted over all the
    lock-step environments (URLB: 2 with one environment). At the default 8, 1/8 update
    per environment step (one per lock-step of 8 environments, two of 16), a quarter of
    URLB's rate, which is what makes collection fast."""
    envs: int = 8
    """Environments of the same task stepped in lock-step, one batched actor call per step
    for all of them; each runs its own episode (seeded by its episode index)."""
    rnd_rep_dim: int = 512
    rnd_scale: float = 1.0
    diayn_skills: int = 16
    diayn_scale: float = 1.0
    skill_every: int = 50


def explore_config(agent: str, source) -> ExploreConfig | None:
    """The collector's :class:`ExploreConfig` for ``agent`` from ``source``'s ``explore_*``
    fields (a preset's :class:`DatasetsConfig` or a cached collection's
    config); None for ``random``, which needs none."""
    if agent == "random":
        return None
    return ExploreConfig(agent=agent, hidden=source.explore_hidden, batch_size=source.explore_batch,
                         lr=source.explore_lr, envs=source.explore_envs, update_every=source.explore_update_every)


class RunningMeanStd:
    def __init__(self, shape=()):
        self.mean, self.var, self.count = np.zeros(shape), np.ones(shape), 1e-4

    def update(self, x: np.ndarray) -> None:
        b_mean, b_var, n = x.mean(0), x.var(0), len(x)
        delta, total = b_mean - self.mean, self.count + n
        self.mean = self.mean + delta * n / total
        self.var = (self.var * self.count + b_var * n + delta ** 2 * self.count * n / total) / total
        self.count = total

    def state(self) -> dict:
        """Float64 tensors and a number (a checkpoint holds no pickled objects)."""
        import torch

        return {"mean": torch.as_tensor(np.asarray(self.mean, float)),
                "var": torch.as_tensor(np.asarray(self.var, float)), "count": float(self.count)}

    def load_state(self, state: dict) -> None:
        def value(v):  # after an update a scalar statistic is a numpy scalar, not a 0-d array
            v = np.asarray(v.cpu().numpy() if hasattr(v, "cpu") else v, float)
            return np.float64(v[()]) if v.ndim == 0 else v.copy()

        self.mean, self.var, self.count = value(state["mean"]), value(state["var"]), float(state["count"])


class Explorer(nn.Module):
    """DDPG actor-critic + the intrinsic-reward module of RND or DIAYN."""

    def __init__(self, obs_dim: int, action_dim: int, cfg: ExploreConfig):
        super().__init__()
        if cfg.agent not in AGENTS:
            raise ValueError(f"unknown exploration agent {cfg.agent!r}; choose from {AGENTS}")
        self.cfg, self.obs_dim, self.action_dim = cfg, obs_dim, action_dim
        self.skill_dim = cfg.diayn_skills if cfg.agent == "diayn" else 0
        inp = obs_dim + self.skill_dim
        h = (cfg.hidden, cfg.hidden)
        self.actor = mlp(inp, h, action_dim, input_norm=True, output_activation=nn.Tanh())
        self.critics = nn.ModuleList([mlp(inp + action_dim, h, 1, input_norm=True) for _ in range(2)])
        self.critics_target = target_copy(self.critics)
        self.opt_actor = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr)
        self.opt_critic = torch.optim.Adam(self.critics.parameters(), lr=cfg.lr)
        if cfg.agent == "rnd":
            self.rnd_target = target_copy(mlp(obs_dim, h, cfg.rnd_rep_dim))
            self.rnd_predictor = mlp(obs_dim, h, cfg.rnd_rep_dim)
            self.opt_intr = torch.optim.Adam(self.rnd_predictor.parameters(), lr=cfg.lr)
            self.obs_rms = RunningMeanStd((obs_dim,))
            self.intr_rms = RunningMeanStd()
        else:
            self.discriminator = mlp(obs_dim, h, self.skill_dim)
            self.opt_intr = torch.optim.Adam(self.discriminator.parameters(), lr=cfg.lr)

    # -------------------------------------------------------------- acting
    def act(self, obs: np.ndarray, skill: np.ndarray | None, rng: np.random.Generator, explore: bool = True):
        """Action(s) for one observation ``(d,)`` or a batch ``(E, d)`` (skills likewise)."""
        obs = np.asarray(obs, np.float32)
        x = torch.as_tensor(np.concatenate([obs, skill], -1) if skill is not None else obs, dtype=torch.float32)
        with torch.no_grad():
            a = self.actor(x[None])[0].numpy() if x.ndim == 1 else self.actor(x).numpy()
        if explore:
            a = a + self.cfg.noise_std * rng.standard_normal(a.shape)
        return np.clip(a, -1, 1).astype(np.float32)

    # ------------------------------------------------------- intrinsic reward
    def _normalise(self, obs: torch.Tensor) -> torch.Tensor:
        mean = torch.as_tensor(self.obs_rms.mean, dtype=torch.float32)
        std = torch.as_tensor(np.sqrt(self.obs_rms.var), dtype=torch.float32)
        return ((obs - mean) / (std + 1e-8)).clamp(-5, 5)

    def intrinsic_update(self, next_obs: torch.Tensor, skill: torch.Tensor | None) -> tuple[torch.Tensor, float]:
        """Train the intrinsic module on the batch; return the batch's intrinsic rewards."""
        if self.cfg.agent == "rnd":
            self.obs_rms.update(next_obs.numpy())
            x = self._normalise(next_obs)
            err = ((self.rnd_predictor(x) - self.rnd_target(x)) ** 2).mean(-1)
            loss = err.mean()
            self.opt_intr.zero_grad()
            loss.backward()
            self.opt_intr.step()
            err = err.detach()
            self.intr_rms.update(err.numpy())
            reward = self.cfg.rnd_scale * err / (np.sqrt(self.intr_rms.var) + 1e-8)
        else:
            logits = self.discriminator(next_obs)
            target = skill.argmax(-1)
            loss = Fn.cross_entropy(logits, target)
            self.opt_intr.zero_grad()
            loss.backward()
            self.opt_intr.step()
            with torch.no_grad():
                logq = Fn.log_softmax(self.discriminator(next_obs), -1).gather(1, target[:, None]).squeeze(1)
            reward = self.cfg.diayn_scale * (logq - np.log(1.0 / self.skill_dim))
        return reward.detach(), float(loss.item())

    # -------------------------------------------------------------- update
    def update(self, batch: dict, gen: torch.Generator) -> dict:
        cfg = self.cfg
        obs, act, nxt, disc = batch["obs"], batch["action"], batch["next_obs"], batch["discount"]
        skill = batch.get("skill")
        reward, intr_loss = self.intrinsic_update(nxt, skill)
        if skill is not None:
            obs, nxt = torch.cat([obs, skill], -1), torch.cat([nxt, skill], -1)
        with torch.no_grad():
            noise = (cfg.noise_std * torch.randn(act.shape, generator=gen)).clamp(-cfg.noise_clip, cfg.noise_clip)
            a2 = (self.actor(nxt) + noise).clamp(-1, 1)
            q2 = torch.min(*(c(torch.cat([nxt, a2], -1)).squeeze(-1) for c in self.critics_target))
            y = reward + cfg.discount * disc * q2
        critic_loss = sum(((c(torch.cat([obs, act], -1)).squeeze(-1) - y) ** 2).mean() for c in self.critics)
        self.opt_critic.zero_grad()
        critic_loss.backward()
        self.opt_critic.step()
        pi = self.actor(obs)
        actor_loss = -torch.min(*(c(torch.cat([obs, pi], -1)) for c in self.critics)).mean()
        self.opt_actor.zero_grad()
        actor_loss.backward()
        self.opt_actor.step()
        soft_update(self.critics_target, self.critics, cfg.polyak)
        return {"critic_loss": critic_loss.item(), "actor_loss": actor_loss.item(),
                "intrinsic_loss": intr_loss, "intrinsic_reward": reward.mean().item()}


class ReplayBuffer:
    """Transition storage for online training (the dataset itself is written separately).

    Grows by doubling up to ``max_size`` transitions, then overwrites the oldest (FIFO)."""

    FIELDS = ("obs", "next_obs", "action", "discount", "skill")

    def __init__(self, obs_dim: int, action_dim: int, skill_dim: int, max_size: int = 1_000_000):
        self.dims = {"obs": (obs_dim,), "next_obs": (obs_dim,), "action": (action_dim,), "discount": (),
                     "skill": (skill_dim,)}
        self.max_size, self.size, self.pos = max_size, 0, 0
        self._alloc(min(4096, max_size))

    def _alloc(self, capacity: int) -> None:
        old = {k: getattr(self, k, None) for k in self.FIELDS}
        for k in self.FIELDS:
            arr = np.zeros((capacity, *self.dims[k]), np.float32)
            if old[k] is not None:
                arr[: self.size] = old[k][: self.size]
            setattr(self, k, arr)
        self.capacity = capacity

    def add(self, obs, action, discount, next_obs, skill):
        if self.pos == self.capacity and self.capacity < self.max_size:
            self._alloc(min(2 * self.capacity, self.max_size))
        i = self.pos % self.max_size
        self.obs[i], self.action[i], self.discount[i], self.next_obs[i] = obs, action, discount, next_obs
        if skill is not None:
            self.skill[i] = skill
        self.pos = (i + 1) if i + 1 < self.max_size else 0
        self.size = min(self.size + 1, self.max_size)

    def sample(self, n: int, rng: np.random.Generator, with_skill: bool) -> dict:
        idx = rng.integers(0, self.size, n)
        out = {k: torch.as_tensor(getattr(self, k)[idx]) for k in ("obs", "action", "discount", "next_obs")}
        if with_skill:
            out["skill"] = torch.as_tensor(self.skill[idx])
        return out

    def state(self) -> dict:
        return {k: getattr(self, k)[: self.size].copy() for k in self.FIELDS} | {"pos": self.pos, "size": self.size}

    def load(self, state: dict) -> None:
        n = state["size"]
        self._alloc(max(n, self.capacity))
        for k in self.FIELDS:
            getattr(self, k)[:n] = state[k]
        self.pos, self.size = state["pos"], n
