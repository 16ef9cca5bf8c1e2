"""Trajectory windows for FB with memory (Chapter 4, "Zero-Shot RL Methods with Memory";
Appendix C, "Context Lengths").

For a transition row ``r`` of an :class:`~.dataset.OfflineDataset` -- the transition
``(o_t, a_t, o_{t+1})`` with ``o_t = observation[r-1]``, ``a_t = action[r]``,
``o_{t+1} = observation[r]`` -- a window holds the ``W`` time steps
``tau = t-W+2, ..., t+1`` (position ``W-2`` is ``t``, position ``W-1`` is ``t+1``):

* ``seq_obs[p]``         ``o_tau``
* ``seq_action[p]``      ``a_tau`` (zero at ``t+1``: the agent puts its own action there)
* ``seq_prev_action[p]`` ``a_{tau-1}`` (zero at the episode's first step)
* ``seq_mask[p]``        False where ``tau < 0``

Entries before the episode start are zero ("Observation and action sequences are
zero-padded for all t - L - 1 < 0"), so a window never crosses an episode boundary.
``backward_observation`` (an array like ``dataset.observation``) gives B its own view
of the observations, for the routing study of Chapter 4's failure-mode figure.
"""

from __future__ import annotations

import numpy as np

from .dataset import OfflineDataset


def windows(dataset: OfflineDataset, rows: np.ndarray, length: int, *, observation: np.ndarray | None = None,
            backward_observation: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Windows of ``length`` steps ending at ``t + 1`` for transition rows ``rows`` (see the
    module docstring); ``observation`` replaces ``dataset.observation`` (a partially
    observed view). Returns ``n x length x ...`` arrays."""
    if length < 2:
        raise ValueError(f"a window needs at least 2 steps (t and t+1), got {length}")
    rows = np.asarray(rows, dtype=np.int64)
    obs_arr = dataset.observation if observation is None else observation
    start = dataset.episode_start[dataset._row_episode[rows]]  # the episode's reset row
    offsets = np.arange(-(length - 2), 2)  # tau - t
    obs_rows = rows[:, None] - 1 + offsets[None, :]  # observation row of o_tau
    valid = obs_rows >= start[:, None]
    safe = np.where(valid, obs_rows, rows[:, None])
    act_valid = valid & (offsets[None, :] <= 0)  # a_tau known in the data for tau <= t
    prev_valid = obs_rows - 1 >= start[:, None]  # a_{tau-1} exists once tau >= 1
    act_rows = np.where(act_valid, obs_rows + 1, rows[:, None])
    prev_rows = np.where(prev_valid, obs_rows, rows[:, None])
    out = {
        "seq_obs": np.where(valid[..., None], obs_arr[safe], 0.0).astype(np.float32),
        "seq_action": np.where(act_valid[..., None], dataset.action[act_rows], 0.0).astype(np.float32),
        "seq_prev_action": np.where(prev_valid[..., None], dataset.action[prev_rows], 0.0).astype(np.float32),
        "seq_mask": valid,
    }
    if backward_observation is not None:
        out["seq_obs_backward"] = np.where(valid[..., None], backward_observation[safe], 0.0).astype(np.float32)
    return out


def sample_sequences(dataset: OfflineDataset, batch_size: int, length: int, rng: np.random.Generator, *,
                     observation: np.ndarray | None = None,
                     backward_observation: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Uniform transitions with their windows: the transition fields (``obs``, ``action``,
    ``next_obs``, ``discount``, ``reward``) plus the window arrays of :func:`windows`."""
    rows = dataset.transitions[rng.integers(0, len(dataset.transitions), batch_size)]
    out = windows(dataset, rows, length, observation=observation, backward_observation=backward_observation)
    out["obs"] = out["seq_obs"][:, -2]
    out["next_obs"] = out["seq_obs"][:, -1]
    out["action"] = dataset.action[rows]
    out["discount"] = dataset.discount[rows]
    if dataset.reward is not None:
        out["reward"] = dataset.reward[rows]
    return out


def sample_stacked_sequences(dataset: OfflineDataset, rngs, batch_size: int, length: int,
                             **views) -> dict[str, np.ndarray]:
    """One window batch per seed generator, stacked along a leading seed dimension
    (the sequence counterpart of :func:`thesislib.training.sample_stacked`)."""
    parts = [sample_sequences(dataset, batch_size, length, rng, **views) for rng in rngs]
    return {k: np.stack([p[k] for p in parts]) for k in parts[0]}
