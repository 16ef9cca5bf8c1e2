"""D4RL-style datasets for Walker2d and HalfCheetah (thesis Appendices A-B, "D4RL").

* :func:`load_minari` reads Minari's ``mujoco/<env>/<kind>-v0`` datasets (the maintained
  successor of D4RL) from the local Minari store (``$MINARI_DATASETS_PATH``, default
  ``~/.minari/datasets``); nothing is downloaded.
* :func:`normalised_score` is D4RL's score normalisation with the constants of SPEC
  ("D4RL"): 100 x (return - random) / (expert - random).

Kinds: ``medium`` (a partially trained SAC policy's rollouts), ``medium-replay`` (its
replay buffer until it reached "medium"), ``medium-expert`` (medium and expert data
mixed half and half).
"""

from __future__ import annotations

import numpy as np

from .dataset import DatasetError, OfflineDataset

ENVS = {"walker2d": "Walker2d-v5", "halfcheetah": "HalfCheetah-v5"}
KINDS = ("medium", "medium-replay", "medium-expert")
#: (random return, expert return) used by D4RL to normalise scores
SCORE_BOUNDS = {"walker2d": (1.629, 4592.3), "halfcheetah": (-280.18, 12135.0)}


def normalised_score(env: str, episode_return) -> np.ndarray:
    if env not in SCORE_BOUNDS:
        raise ValueError(f"unknown D4RL environment {env!r}; choose from {sorted(SCORE_BOUNDS)}")
    lo, hi = SCORE_BOUNDS[env]
    return 100 * (np.asarray(episode_return, dtype=float) - lo) / (hi - lo)


def dataset_id(env: str, kind: str) -> str:
    if env not in ENVS:
        raise ValueError(f"unknown D4RL environment {env!r}; choose from {sorted(ENVS)}")
    if kind not in KINDS:
        raise ValueError(f"unknown D4RL dataset kind {kind!r}; choose from {KINDS}")
    return f"mujoco/{env}/{kind}-v0"


def from_episodes(episodes, name: str = "") -> OfflineDataset:
    """Minari-style episodes (observations T+1, actions/rewards/terminations T) in the
    package's row layout (row 0 of each episode a dummy). Physics states are not part of
    D4RL, so ``physics`` has zero columns; termination sets the discount to 0."""
    rows = []
    for ep in episodes:
        obs = np.asarray(ep.observations, np.float32)
        act = np.asarray(ep.actions, np.float32)
        T = len(act)
        if len(obs) != T + 1:
            raise DatasetError(f"{name}: episode {ep.id} has {len(obs)} observations for {T} actions")
        rows.append({"observation": obs,
                     "action": np.vstack([np.zeros((1, act.shape[1]), np.float32), act]),
                     "reward": np.r_[0.0, np.asarray(ep.rewards, np.float32)],
                     "discount": np.r_[1.0, 1.0 - np.asarray(ep.terminations, np.float32)],
                     "physics": np.zeros((T + 1, 0))})
    return OfflineDataset.from_episodes(rows, name=name)


def load_minari(env: str, kind: str, *, dataset: str | None = None) -> OfflineDataset:
    """Load a locally available Minari dataset (``dataset`` overrides the id)."""
    import minari

    did = dataset or dataset_id(env, kind)
    try:
        ds = minari.load_dataset(did, download=False)
    except (FileNotFoundError, ValueError) as err:
        raise DatasetError(f"Minari dataset {did!r} is not in the local store ({err}); "
                           f"download it where you have internet with `minari download {did}` "
                           "and point MINARI_DATASETS_PATH at it") from None
    return from_episodes(ds.iterate_episodes(), name=f"minari/{did}")
