"""Partially observed datasets (Chapter 4; SPEC "FB with memory and partial observability").

Occlusions are applied once, when a dataset is loaded (evaluation samples them fresh from
the environment wrappers of :mod:`thesislib.envs.wrappers`). For the failure-mode study
of Chapter 4 the partial observations can go to the forward model and policy only, to
the backward model only, or to all of them; :func:`views` returns the observation array
each side should read.
"""

from __future__ import annotations

import numpy as np

from .dataset import OfflineDataset

KINDS = ("noisy", "flickering", "occluded")
ROUTES = ("all", "forward", "backward")


def observation_layout(task: str) -> dict[str, slice]:
    """Observation key -> its columns in the flattened observation of ``task``."""
    from .. import envs

    layout, k = {}, 0
    for key, spec in envs.make(task).observation_spec().items():
        n = int(np.prod(spec.shape))
        layout[key] = slice(k, k + n)
        k += n
    return layout


def partial(observation: np.ndarray, task: str, kind: str, *, noise_std: float = 0.2,
            flicker_prob: float = 0.2, seed: int = 0) -> np.ndarray:
    """The partially observed version of a (rows x obs_dim) observation array."""
    from ..envs.wrappers import is_velocity_key

    if kind not in KINDS:
        raise ValueError(f"unknown observation kind {kind!r}; choose from {KINDS}")
    rng = np.random.default_rng([seed, 104729])
    if kind == "noisy":
        return (observation + noise_std * rng.standard_normal(observation.shape)).astype(np.float32)
    if kind == "flickering":
        keep = rng.random(len(observation)) >= flicker_prob
        return (observation * keep[:, None]).astype(np.float32)
    layout = observation_layout(task)
    if sum(s.stop - s.start for s in layout.values()) != observation.shape[1]:
        raise ValueError(f"observations have {observation.shape[1]} columns; {task} has "
                         f"{sum(s.stop - s.start for s in layout.values())}")
    cols = np.concatenate([np.arange(s.start, s.stop) for key, s in layout.items() if not is_velocity_key(key)])
    return np.ascontiguousarray(observation[:, cols])


def views(data: OfflineDataset, task: str, kind: str, route: str = "all", **kwargs) -> tuple[np.ndarray, np.ndarray]:
    """``(forward_obs, backward_obs)``: what F/pi and what B read, for a routing ``route``:
    ``all`` (both partial), ``forward`` (only F/pi partial), ``backward`` (only B partial)."""
    if route not in ROUTES:
        raise ValueError(f"unknown route {route!r}; choose from {ROUTES}")
    part = partial(data.observation, task, kind, **kwargs)
    full = data.observation
    return (full if route == "backward" else part), (full if route == "forward" else part)
