"""DeepMind Control environments of ExORL/URLB, named ``domain_task``.

>>> env = make("walker_flip", seed=0)            # a dm_control control.Environment
>>> ts = env.reset(); env.task.get_reward(env.physics)

Partial observability and changed dynamics (Chapter 4) are options of :func:`make`::

    make("walker_walk", seed=0, observation="flickering", dynamics_scale=1.5)

:func:`gym_env` wraps the same environments in a gymnasium-style interface.
"""

from __future__ import annotations

import difflib
import os

# headless rendering (EGL); set before dm_control/mujoco are imported. osmesa also works
# if libosmesa6 is installed: export MUJOCO_GL=osmesa.
os.environ.setdefault("MUJOCO_GL", "egl")

from dm_control.rl import control  # noqa: E402

from .dynamics import scale_dynamics  # noqa: E402
from .tasks import DOMAINS  # noqa: E402
from .wrappers import OBSERVATIONS, GymAdapter, PartialObservation  # noqa: E402

class UnknownTaskError(ValueError):
    pass


def registry() -> dict[str, tuple[str, ...]]:
    """Domain -> its task names."""
    return {d: tasks for d, (_, tasks) in DOMAINS.items()}


def all_tasks() -> list[str]:
    return [f"{d}_{t}" for d, tasks in registry().items() for t in tasks]


def split_name(name: str) -> tuple[str, str]:
    """``"point_mass_maze_reach_top_left"`` -> ``("point_mass_maze", "reach_top_left")``."""
    for domain in sorted(DOMAINS, key=len, reverse=True):
        if name.startswith(domain + "_"):
            task = name[len(domain) + 1:]
            if task in DOMAINS[domain][1]:
                return domain, task
            break
    close = difflib.get_close_matches(name, all_tasks(), n=4, cutoff=0.5)
    choices = " or ".join([", ".join(close[:-1]), close[-1]] if len(close) > 1 else close)
    hint = f"; did you mean {choices}?" if close else "."
    raise UnknownTaskError(f"unknown task {name!r}{hint} Known tasks: {', '.join(all_tasks())}.")


def make(name: str, seed: int = 0, *, observation: str = "full", noise_std: float = 0.2,
         flicker_prob: float = 0.2, dynamics_scale: float | None = None,
         environment_kwargs: dict | None = None) -> control.Environment:
    """Build the task ``domain_task`` seeded with ``seed``.

    ``observation``: ``full`` (the MDP), ``noisy``, ``flickering`` or ``occluded`` (the
    Chapter 4 POMDPs). ``dynamics_scale`` multiplies every body mass and dof damping.
    """
    domain, task = split_name(name)
    factory = DOMAINS[domain][0]
    env = factory(task, random=seed, environment_kwargs=environment_kwargs)
    if dynamics_scale is not None:
        scale_dynamics(env.physics, dynamics_scale)
    if observation != "full":
        env = PartialObservation(env, observation, seed=seed, noise_std=noise_std,
                                 flicker_prob=flicker_prob)
    return env


def gym_env(name: str, seed: int = 0, **kwargs) -> GymAdapter:
    """The same environment behind ``reset(seed=) / step -> (obs, r, terminated, truncated, info)``."""
    return GymAdapter(make(name, seed, **kwargs), seed=seed)


__all__ = ["make", "gym_env", "registry", "all_tasks", "split_name", "UnknownTaskError",
           "OBSERVATIONS", "scale_dynamics"]
