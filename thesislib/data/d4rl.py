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


# ------------------------------------------------------------------------------ generator
def _episodes_from_rollouts(obs, actions, rewards, terminated, truncated) -> list[dict]:
    """Split flat (s, a, r, s') rollouts into episodes in the package's row layout."""
    episodes, start = [], 0
    ends = np.flatnonzero(np.asarray(terminated) | np.asarray(truncated))
    for end in ends:
        sl = slice(start, end + 1)
        T = end + 1 - start
        episodes.append({
            "observation": np.vstack([obs[sl][:1, 0], obs[sl][:, 1]]).astype(np.float32),
            "action": np.vstack([np.zeros((1, actions.shape[1])), actions[sl]]).astype(np.float32),
            "reward": np.r_[0.0, rewards[sl]].astype(np.float32),
            "discount": np.r_[1.0, 1.0 - np.asarray(terminated[sl], float)].astype(np.float32),
            "physics": np.zeros((T + 1, 0))})
        start = end + 1
    return episodes


def rollout(model, env_id: str, steps: int, seed: int) -> dict:
    """``steps`` transitions of ``model``'s stochastic policy (D4RL samples its actions)."""
    import gymnasium as gym

    env = gym.make(env_id)
    o, _ = env.reset(seed=seed)
    out = {k: [] for k in ("obs", "actions", "rewards", "terminated", "truncated")}
    for t in range(steps):
        a, _ = model.predict(o, deterministic=False)
        o2, r, term, trunc, _ = env.step(a)
        trunc = trunc or t == steps - 1
        out["obs"].append(np.stack([o, o2])), out["actions"].append(a), out["rewards"].append(r)
        out["terminated"].append(term), out["truncated"].append(trunc)
        o = env.reset()[0] if term or trunc else o2
    return {k: np.asarray(v) for k, v in out.items()}


def generate(env: str, kind: str, *, medium_train_steps: int, expert_train_steps: int,
             transitions: int, seed: int = 0, progress: bool = False) -> OfflineDataset:
    """Make a D4RL-style dataset from scratch with stable-baselines3's SAC.

    SAC is trained for ``medium_train_steps`` ("medium" level). ``medium``: ``transitions``
    rollouts of that policy; ``medium-replay``: its replay buffer up to that point;
    ``medium-expert``: half medium rollouts, half rollouts of SAC trained on to
    ``expert_train_steps``. (D4RL's sizes: 1M transitions; medium = SAC early-stopped at
    about a third of expert return.)
    """
    from stable_baselines3 import SAC

    env_id = ENVS[env] if env in ENVS else None
    dataset_id(env, kind)  # validates both names
    model = SAC("MlpPolicy", env_id, seed=seed, verbose=0, learning_starts=min(1000, medium_train_steps // 2))
    model.learn(total_timesteps=medium_train_steps, progress_bar=progress)
    name = f"generated/{env}/{kind}"
    if kind == "medium-replay":
        buf, n = model.replay_buffer, model.replay_buffer.size()
        obs = np.stack([buf.observations[:n, 0], buf.next_observations[:n, 0]], 1)
        dones = buf.dones[:n, 0].astype(bool)
        timeouts = buf.timeouts[:n, 0].astype(bool)
        truncated = timeouts.copy()
        truncated[-1] = True
        # SB3 marks time-limit ends as done with a timeout flag; a termination is done and not timeout
        return OfflineDataset.from_episodes(_episodes_from_rollouts(
            obs, buf.actions[:n, 0], buf.rewards[:n, 0], dones & ~timeouts, truncated | (dones & timeouts)), name)
    if kind == "medium":
        r = rollout(model, env_id, transitions, seed)
        return OfflineDataset.from_episodes(_episodes_from_rollouts(
            r["obs"], r["actions"], r["rewards"], r["terminated"], r["truncated"]), name)
    medium = rollout(model, env_id, transitions // 2, seed)
    model.learn(total_timesteps=max(0, expert_train_steps - medium_train_steps), reset_num_timesteps=False,
                progress_bar=progress)
    expert = rollout(model, env_id, transitions - transitions // 2, seed + 1)
    eps = [e for r in (medium, expert) for e in _episodes_from_rollouts(
        r["obs"], r["actions"], r["rewards"], r["terminated"], r["truncated"])]
    return OfflineDataset.from_episodes(eps, name)
