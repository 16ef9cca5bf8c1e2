"""Collecting datasets from scratch in the ExORL format.

``random`` takes uniform actions. (The RND and DIAYN exploration agents of URLB/ExORL are
the next step; their collected data goes through the same writer.) Collection is
resumable: episodes already in the buffer folder are kept and skipped, and each episode's
seed depends only on the collection seed and its index, so a resumed collection writes
exactly what an uninterrupted one would.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from ..results import atomic_write_json
from .exorl import buffer_dir, existing_indices, write_episode

AGENTS = ("random",)


def rollout_episode(env, policy, rng: np.random.Generator) -> dict:
    """One episode in ExORL layout: T+1 rows, row 0 the reset observation (dummy action)."""
    from ..envs.wrappers import flatten

    spec = env.action_spec()
    ts = env.reset()
    obs, act, rew, disc, phys = [flatten(ts.observation)], [np.zeros(spec.shape, np.float32)], [0.0], [1.0], \
        [env.physics.get_state().copy()]
    while not ts.last():
        a = np.asarray(policy(obs[-1], rng), dtype=np.float32)
        ts = env.step(a)
        obs.append(flatten(ts.observation))
        act.append(a)
        rew.append(ts.reward)
        disc.append(ts.discount)
        phys.append(env.physics.get_state().copy())
    return {"observation": np.array(obs, np.float32), "action": np.array(act, np.float32),
            "reward": np.array(rew, np.float32), "discount": np.array(disc, np.float32),
            "physics": np.array(phys, np.float64)}


def collect(task: str, episodes: int, root, *, agent: str = "random", seed: int = 0,
            dynamics_scale: float | None = None, progress: bool = True) -> dict:
    """Collect ``episodes`` episodes of ``task``'s domain into
    ``<root>/<domain>/<agent>[_mass<scale>]/buffer``; returns throughput numbers."""
    from .. import envs

    if agent not in AGENTS:
        raise ValueError(f"unknown collection agent {agent!r}; implemented: {AGENTS}")
    domain, _ = envs.split_name(task)
    algo = agent if dynamics_scale is None else f"{agent}_scale{dynamics_scale:g}"
    folder = buffer_dir(root, domain, algo)
    folder.mkdir(parents=True, exist_ok=True)
    done = existing_indices(folder)
    todo = [i for i in range(episodes) if i not in done]
    env = None
    steps, start = 0, time.perf_counter()
    for idx in tqdm(todo, desc=f"collect {domain}/{algo}", disable=not progress):
        env = envs.make(task, seed=seed * 1_000_003 + idx, dynamics_scale=dynamics_scale)
        spec = env.action_spec()

        def policy(obs, rng, lo=spec.minimum, hi=spec.maximum):
            return rng.uniform(lo, hi)

        ep = rollout_episode(env, policy, np.random.default_rng([seed, idx]))
        write_episode(folder, idx, ep)
        steps += len(ep["observation"]) - 1
    elapsed = time.perf_counter() - start
    info = {"task": task, "agent": agent, "episodes": episodes, "new_episodes": len(todo),
            "steps": steps, "seconds": elapsed, "steps_per_second": steps / elapsed if elapsed else None,
            "dynamics_scale": dynamics_scale}
    atomic_write_json(Path(folder).parent / "collection.json", info)
    return info
