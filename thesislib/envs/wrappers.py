"""Partial observability (Chapter 4, "Partially Observed States"; Appendix A "POMDPs")
and a gymnasium-style adapter."""

from __future__ import annotations

import collections

import dm_env
import numpy as np

OBSERVATIONS = ("full", "noisy", "flickering", "occluded")


def flatten(obs: dict) -> np.ndarray:
    """dm_control observation dict -> one float32 vector (in the dict's order)."""
    return np.concatenate([np.asarray(v, dtype=np.float32).ravel() for v in obs.values()])


def obs_dim(env) -> int:
    """Length of :func:`flatten` of the environment's observations."""
    return sum(int(np.prod(v.shape)) for v in env.observation_spec().values())


def is_velocity_key(key: str) -> bool:
    """dm_control names velocity observations ``velocity``, ``torso_velocity`` or ``*_vel``."""
    return "velocity" in key or key.endswith("_vel")


class PartialObservation:
    """Wrap a dm_control environment so that it emits partial observations.

    * ``noisy``: ``o = s + eps``, ``eps ~ N(0, noise_std^2)`` (sigma is a standard deviation)
    * ``flickering``: the whole observation is zeroed with probability ``flicker_prob``
    * ``occluded``: velocity entries removed (see :func:`is_velocity_key`)

    The wrapper has its own generator seeded with ``seed``; everything else (``physics``,
    ``task``, specs of the actions) is the wrapped environment's.
    """

    def __init__(self, env, kind: str, *, seed: int = 0, noise_std: float = 0.2, flicker_prob: float = 0.2):
        if kind not in OBSERVATIONS[1:]:
            raise ValueError(f"unknown observation kind {kind!r}; choose from {OBSERVATIONS}")
        if noise_std < 0 or not 0 <= flicker_prob <= 1:
            raise ValueError("noise_std must be >= 0 and flicker_prob in [0, 1]")
        self._env, self.kind = env, kind
        self.noise_std, self.flicker_prob = noise_std, flicker_prob
        self.rng = np.random.default_rng([seed, 7919])

    def __getattr__(self, name):
        return getattr(self._env, name)

    def observe(self, obs: dict) -> collections.OrderedDict:
        if self.kind == "occluded":
            return collections.OrderedDict((k, v) for k, v in obs.items() if not is_velocity_key(k))
        if self.kind == "noisy":
            return collections.OrderedDict(
                (k, np.asarray(v) + self.noise_std * self.rng.standard_normal(np.shape(v))) for k, v in obs.items())
        drop = self.rng.random() < self.flicker_prob
        return collections.OrderedDict((k, np.zeros_like(np.asarray(v, dtype=float)) if drop else v)
                                       for k, v in obs.items())

    def _wrap(self, ts: dm_env.TimeStep) -> dm_env.TimeStep:
        return ts._replace(observation=self.observe(ts.observation))

    def reset(self) -> dm_env.TimeStep:
        return self._wrap(self._env.reset())

    def step(self, action) -> dm_env.TimeStep:
        return self._wrap(self._env.step(action))

    def observation_spec(self):
        spec = self._env.observation_spec()
        if self.kind == "occluded":
            return collections.OrderedDict((k, v) for k, v in spec.items() if not is_velocity_key(k))
        return spec


class GymAdapter:
    """gymnasium-style view of a dm_control environment: flattened float32 observations,
    ``reset(seed=) -> (obs, info)`` and ``step(a) -> (obs, reward, terminated, truncated, info)``.
    Episodes end by time limit, so ``terminated`` is always False and ``truncated`` marks
    the last step."""

    def __init__(self, env, seed: int = 0):
        import gymnasium as gym

        self.env = env
        spec = env.action_spec()
        self.action_space = gym.spaces.Box(spec.minimum.astype(np.float32), spec.maximum.astype(np.float32))
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim(env),), np.float32)
        self._seed = seed

    def reset(self, *, seed: int | None = None, options=None):
        if seed is not None:  # suite tasks keep their generator on the task, composer on the env
            if hasattr(self.env, "_random_state"):
                self.env._random_state.seed(seed)
            else:
                self.env.task._random = np.random.RandomState(seed)
            if hasattr(self.env, "rng"):
                self.env.rng = np.random.default_rng([seed, 7919])
        ts = self.env.reset()
        return flatten(ts.observation), {"physics": self.env.physics.get_state().copy()}

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action has shape {action.shape}; this environment takes {self.action_space.shape}")
        ts = self.env.step(np.clip(action, self.action_space.low, self.action_space.high))
        return (flatten(ts.observation), float(ts.reward or 0.0), False, ts.last(),
                {"physics": self.env.physics.get_state().copy(), "discount": ts.discount})
