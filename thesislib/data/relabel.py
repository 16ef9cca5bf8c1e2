"""Reward relabelling from stored physics states (SPEC "ExORL datasets")."""

from __future__ import annotations

import numpy as np
from tqdm.auto import tqdm

from .dataset import OfflineDataset


def relabel(data: OfflineDataset, task: str, *, set_control: bool = True, progress: bool = False) -> np.ndarray:
    """Rewards of ``task`` (a registered ``domain_task``) for every row of ``data``.

    Each row's physics state is set inside ``physics.reset_context()`` and the task's
    ``get_reward(physics)`` is called. ``set_control=True`` also sets the actuators to the
    row's action, so control-cost terms (point-mass maze) see the action that led to the
    state, as at collection time; the ExORL reference code leaves the controls at zero
    (``set_control=False``). Only the dataset's transition rows are computed; episode-start
    rows (dummies) and rows a sub-sample left out get reward 0.
    """
    from .. import envs

    env = envs.make(task)
    physics = env.physics
    rewards = np.zeros(len(data.observation), np.float32)
    if data.physics.shape[1] != physics.get_state().shape[0]:
        raise ValueError(f"dataset physics states have {data.physics.shape[1]} entries; "
                         f"{task} expects {physics.get_state().shape[0]}: wrong domain?")
    for r in tqdm(data.transitions, desc=f"relabel {task}", disable=not progress, mininterval=1.0):
        with physics.reset_context():
            physics.set_state(data.physics[r])
            if set_control:
                physics.data.ctrl[:] = data.action[r]
        rewards[r] = env.task.get_reward(physics)
    return rewards
