"""Offline datasets of transitions with episode boundaries and MuJoCo physics states.

Storage follows the ExORL layout (SPEC "ExORL datasets"): episodes are concatenated row
by row, each episode has ``T + 1`` rows and its row 0 is a dummy (reset observation, no
action). Row ``r`` (not an episode start) is the transition
``(observation[r-1], action[r], reward[r], discount[r], observation[r])`` and
``physics[r]`` is the simulator state *after* it, which is what rewards are relabelled
from. Observations and actions are float32, physics float64 (relabelling needs the exact
state); all arrays are contiguous.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np


class DatasetError(ValueError):
    """A dataset file or array is missing, corrupt or inconsistent."""


@dataclass
class Batch:
    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray | None
    discount: np.ndarray
    next_obs: np.ndarray
    future_obs: np.ndarray | None = None


@dataclass
class OfflineDataset:
    observation: np.ndarray  # rows x obs_dim, float32
    action: np.ndarray  # rows x act_dim, float32 (episode-start rows are dummies)
    physics: np.ndarray  # rows x physics_dim, float64
    discount: np.ndarray  # rows, float32
    episode_start: np.ndarray  # episodes, int64: first row of each episode
    reward: np.ndarray | None = None  # rows, float32 (None until relabelled)
    transitions: np.ndarray | None = None  # rows usable as transitions (default: all non-start rows)
    name: str = ""

    def __post_init__(self):
        self.observation = np.ascontiguousarray(self.observation, dtype=np.float32)
        self.action = np.ascontiguousarray(self.action, dtype=np.float32)
        self.physics = np.ascontiguousarray(self.physics, dtype=np.float64)
        self.discount = np.ascontiguousarray(self.discount, dtype=np.float32)
        self.episode_start = np.asarray(self.episode_start, dtype=np.int64)
        rows = len(self.observation)
        for k in ("action", "physics", "discount"):
            if len(getattr(self, k)) != rows:
                raise DatasetError(f"{self.name or 'dataset'}: {k} has {len(getattr(self, k))} rows, "
                                   f"observation has {rows}")
        if self.reward is not None:
            self.reward = np.ascontiguousarray(self.reward, dtype=np.float32)
            if len(self.reward) != rows:
                raise DatasetError(f"{self.name or 'dataset'}: reward has {len(self.reward)} rows, not {rows}")
        if len(self.episode_start) == 0 or self.episode_start[0] != 0 or np.any(np.diff(self.episode_start) < 2):
            raise DatasetError(f"{self.name or 'dataset'}: episodes must start at row 0 and hold >= 2 rows")
        self._episode_end = np.r_[self.episode_start[1:], rows]  # exclusive
        self._row_episode = np.repeat(np.arange(len(self.episode_start)), self._episode_end - self.episode_start)
        if self.transitions is None:
            is_start = np.zeros(rows, bool)
            is_start[self.episode_start] = True
            self.transitions = np.flatnonzero(~is_start)
        self.transitions = np.asarray(self.transitions, dtype=np.int64)

    # ------------------------------------------------------------------ basics
    def __len__(self) -> int:
        """Number of transitions."""
        return len(self.transitions)

    @property
    def num_episodes(self) -> int:
        return len(self.episode_start)

    @property
    def obs_dim(self) -> int:
        return self.observation.shape[1]

    @property
    def action_dim(self) -> int:
        return self.action.shape[1]

    def nbytes(self) -> int:
        arrays = [self.observation, self.action, self.physics, self.discount, self.transitions,
                  self._row_episode] + ([self.reward] if self.reward is not None else [])
        return int(sum(a.nbytes for a in arrays))

    def with_reward(self, reward: np.ndarray) -> "OfflineDataset":
        return dataclasses.replace(self, reward=reward)

    def subsample(self, n: int, seed: int = 42) -> "OfflineDataset":
        """``n`` transitions drawn uniformly without replacement with a fixed seed (the
        thesis's 100k datasets are identical across training seeds). Episodes stay whole,
        so trajectory windows still see their history."""
        if n > len(self):
            raise DatasetError(f"cannot sub-sample {n} transitions from a dataset of {len(self)}")
        rows = np.sort(np.random.default_rng(seed).choice(self.transitions, size=n, replace=False))
        return dataclasses.replace(self, transitions=rows, name=f"{self.name}[{n}]")

    # ----------------------------------------------------------------- sampling
    def _rows(self, batch_size: int, rng: np.random.Generator) -> np.ndarray:
        return self.transitions[rng.integers(0, len(self.transitions), batch_size)]

    def sample(self, batch_size: int, rng: np.random.Generator, *, future_gamma: float | None = None) -> Batch:
        """Uniform transitions; with ``future_gamma`` also a future observation
        ``observation[r + k - 1]``, ``k ~ Geometric(1 - gamma)``, truncated at the
        episode's end (the successor-measure target of FB)."""
        r = self._rows(batch_size, rng)
        future = None
        if future_gamma is not None:
            k = rng.geometric(1 - future_gamma, batch_size)
            last = self._episode_end[self._row_episode[r]] - 1
            future = self.observation[np.minimum(r + k - 1, last)]
        return Batch(obs=self.observation[r - 1], action=self.action[r],
                     reward=None if self.reward is None else self.reward[r],
                     discount=self.discount[r], next_obs=self.observation[r], future_obs=future)

    def sample_windows(self, batch_size: int, length: int, rng: np.random.Generator):
        """Trajectory windows for memory models: for a transition row r, the ``length``
        (observation, action) pairs ending at it, zero-padded before the episode start.

        Returns ``(obs, action, mask, batch)``: obs/action of shape batch x length x dim
        (the last entry is the transition's ``(observation[r-1], action[r])``), mask of
        shape batch x length (False on padding), and the transition batch itself.
        """
        r = self._rows(batch_size, rng)
        offsets = np.arange(-length + 1, 1)
        rows = r[:, None] + offsets[None, :]  # batch x length (transition rows)
        start = self.episode_start[self._row_episode[r]]
        mask = rows > start[:, None]
        safe = np.where(mask, rows, r[:, None])
        obs = np.where(mask[..., None], self.observation[safe - 1], 0.0).astype(np.float32)
        act = np.where(mask[..., None], self.action[safe], 0.0).astype(np.float32)
        batch = Batch(obs=self.observation[r - 1], action=self.action[r],
                      reward=None if self.reward is None else self.reward[r],
                      discount=self.discount[r], next_obs=self.observation[r])
        return obs, act, mask, batch

    # -------------------------------------------------------------- building
    @classmethod
    def from_episodes(cls, episodes: list[dict], name: str = "") -> "OfflineDataset":
        """Concatenate episode dicts with keys observation, action, physics, discount and
        (optionally) reward, each of T+1 rows."""
        if not episodes:
            raise DatasetError(f"{name or 'dataset'}: no episodes")
        lengths = [len(e["observation"]) for e in episodes]
        start = np.r_[0, np.cumsum(lengths)[:-1]]
        cat = {k: np.concatenate([e[k] for e in episodes]) for k in ("observation", "action", "physics", "discount")}
        reward = (np.concatenate([e["reward"] for e in episodes])
                  if all("reward" in e for e in episodes) else None)
        return cls(**cat, reward=reward, episode_start=start, name=name)


#: Named transition filters: name -> (description, predicate on the actions of the transitions).
FILTERS = {
    "no_left": ("every transition whose action moves left (a_x < 0) removed: the didactic "
                "example of Chapter 3 (Fig. chapter3/didactic), so a_x in [0, 1], a_y in [-1, 1]",
                lambda action: action[:, 0] >= 0),
}


def keep_transitions(data: OfflineDataset, name: str) -> OfflineDataset:
    """``data`` with only the transitions that filter ``name`` (:data:`FILTERS`) keeps.

    Episodes stay whole (a kept transition's history and future states are unchanged);
    only the rows a batch may be drawn from shrink.
    """
    if name not in FILTERS:
        raise DatasetError(f"unknown transition filter {name!r}; filters: {', '.join(FILTERS)}")
    _, keep = FILTERS[name]
    rows = data.transitions[keep(data.action[data.transitions])]
    if len(rows) == 0:
        raise DatasetError(f"{data.name}: filter {name!r} removes every transition")
    return dataclasses.replace(data, transitions=rows, name=f"{data.name}|{name}")
