"""Full-coverage point-mass-maze data: the control experiment for Chapter 3's overestimation.

Chapter 3 attributes FB's failure on small datasets to the overestimated value of
state-actions the data lack. The control is data that lack none: short episodes of
uniform-random actions, each started at a uniformly random free position of the maze, so
every room, every position and every action direction is in the data. On such data FB's
values must stay bounded and it must learn; on a narrow exploration dataset of the same
size they may diverge (``benchmarks/bench_fb_maze_coverage.py`` trains FB on both).

The episodes are written in the ExORL layout (:mod:`.exorl`), so everything that reads a
download or a collection reads them too.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: where the point mass may start: inside the arena and clear of the "+" wall
#: (half-thickness 0.02 plus the mass's radius 0.01 and a margin; half-length 0.18 + 0.02)
WALL_CLEARANCE, WALL_REACH, ARENA_FREE = 0.035, 0.2, 0.28
ALGO = "uniform"


def is_free(x: float, y: float) -> bool:
    """Whether the point mass fits at ``(x, y)`` without touching the inner walls."""
    on_x_wall = abs(y) < WALL_CLEARANCE and abs(x) < WALL_REACH
    on_y_wall = abs(x) < WALL_CLEARANCE and abs(y) < WALL_REACH
    return abs(x) <= ARENA_FREE and abs(y) <= ARENA_FREE and not (on_x_wall or on_y_wall)


def free_position(rng: np.random.Generator) -> tuple[float, float]:
    """A uniformly random free position (rejection sampling over the arena)."""
    while True:
        x, y = rng.uniform(-ARENA_FREE, ARENA_FREE, 2)
        if is_free(x, y):
            return float(x), float(y)


def collect_uniform_maze(root, episodes: int = 1_000, steps: int = 100, seed: int = 0) -> Path:
    """Write ``episodes`` episodes of ``steps`` uniform-random actions, each from a uniform
    free position at rest, to ``<root>/point_mass_maze/uniform/buffer``; returns that folder.

    Episodes already there are kept (an episode's start and actions depend only on
    ``seed`` and its index), so an interrupted call resumes."""
    from .. import envs
    from ..envs.wrappers import flatten
    from .exorl import buffer_dir, existing_indices, write_episode

    if episodes < 1 or steps < 1:
        raise ValueError(f"episodes and steps must be >= 1, not {episodes} and {steps}")
    folder = buffer_dir(root, "point_mass_maze", ALGO)
    folder.mkdir(parents=True, exist_ok=True)
    done = existing_indices(folder)
    env = envs.make("point_mass_maze_reach_top_left", seed=seed)
    for idx in range(episodes):
        if idx in done:
            continue
        rng = np.random.default_rng([seed, idx])
        env.reset()
        x, y = free_position(rng)
        with env.physics.reset_context():
            env.physics.named.data.qpos["root_x"], env.physics.named.data.qpos["root_y"] = x, y
            env.physics.named.data.qvel[:] = 0.0
        rows = {"observation": [flatten(env.task.get_observation(env.physics))],
                "action": [np.zeros(2, np.float32)], "reward": [0.0], "discount": [1.0],
                "physics": [env.physics.get_state().copy()]}
        for _ in range(steps):
            a = rng.uniform(-1.0, 1.0, 2).astype(np.float32)
            ts = env.step(a)
            rows["observation"].append(flatten(ts.observation))
            rows["action"].append(a)
            rows["reward"].append(ts.reward)
            rows["discount"].append(1.0)
            rows["physics"].append(env.physics.get_state().copy())
        write_episode(folder, idx, {k: np.asarray(v, np.float64 if k == "physics" else np.float32)
                                    for k, v in rows.items()})
    return folder
