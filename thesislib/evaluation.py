"""The thesis's evaluation protocol for zero-shot agents (Chapter 3, "Evaluation Protocol").

Every ``eval_every`` learning steps each task is rolled out ``R`` times; a task's score
at that step is the interquartile mean (IQM) of its ``R`` returns; the learning curve is
the all-task IQM averaged over seeds; the reported task scores are those at the step
where that curve is highest; aggregation over tasks, domains and datasets is by IQM with
95% stratified-bootstrap confidence intervals (:mod:`thesislib.stats`).

Rollouts step many environments in lock-step and query the policy once per step on
the whole batch of observations: every seed x every rollout of a task, and for the
zero-shot agents (FB, FB-M, USF) of every task at once.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.stats
import torch

from .envs.wrappers import flatten


# --------------------------------------------------------------------------------------
# The protocol as pure functions of a returns array
# --------------------------------------------------------------------------------------
def task_scores(returns: np.ndarray) -> np.ndarray:
    """IQM over the last axis (rollouts): ``... x R`` -> ``...`` (25% trimmed mean)."""
    r = np.asarray(returns, dtype=float)
    return scipy.stats.trim_mean(r, 0.25, axis=-1)


def learning_curve(scores: np.ndarray) -> np.ndarray:
    """All-task IQM per evaluation step averaged over seeds: ``steps x seeds x tasks`` -> ``steps``."""
    s = np.asarray(scores, dtype=float)
    if s.ndim != 3:
        raise ValueError(f"scores must be steps x seeds x tasks, got shape {s.shape}")
    return scipy.stats.trim_mean(s, 0.25, axis=-1).mean(-1)


def best_step(scores: np.ndarray) -> int:
    """Index of the evaluation step whose seed-averaged all-task IQM is maximal (the first
    one on ties)."""
    return int(np.argmax(learning_curve(scores)))


def reference_best_step(scores: np.ndarray) -> int:
    """The reference code's choice of step: the mean over seeds and tasks of the task scores
    (each already an IQM of rollouts), where the thesis's text takes the all-task IQM
    (:func:`best_step`); the package reports the thesis's and shows this one beside it."""
    s = np.asarray(scores, dtype=float)
    if s.ndim != 3:
        raise ValueError(f"scores must be steps x seeds x tasks, got shape {s.shape}")
    return int(np.argmax(s.mean(axis=(1, 2))))


def select(scores: np.ndarray) -> tuple[int, np.ndarray]:
    """``(best step index, seeds x tasks scores at that step)``: what the thesis reports."""
    k = best_step(scores)
    return k, np.asarray(scores, dtype=float)[k]


# --------------------------------------------------------------------------------------
# Lock-step rollouts
# --------------------------------------------------------------------------------------
class EnvBatch:
    """``n`` dm_control environments of one task stepped in lock-step.

    The environments are built once and reset for every evaluation; environment ``i`` is
    seeded with ``seed + i``, so an evaluation is repeatable.
    """

    def __init__(self, task: str, n: int, seed: int = 0, **make_kwargs):
        from . import envs

        self.task = task
        self.envs = [envs.make(task, seed=seed + i, **make_kwargs) for i in range(n)]

    def rollout(self, policy: Callable[[np.ndarray], np.ndarray], max_steps: int | None = None) -> np.ndarray:
        """Returns of one episode per environment: ``policy`` maps ``n x obs_dim`` to ``n x action_dim``."""
        steps = [e.reset() for e in self.envs]
        returns = np.zeros(len(self.envs))
        t = 0
        while not steps[0].last() and (max_steps is None or t < max_steps):
            obs = np.stack([flatten(s.observation) for s in steps]).astype(np.float32)
            actions = np.asarray(policy(obs), dtype=np.float64)
            steps = [e.step(a) for e, a in zip(self.envs, actions)]
            returns += [s.reward or 0.0 for s in steps]
            t += 1
        return returns

    def close(self) -> None:
        for e in self.envs:
            close = getattr(e, "close", None)
            if close is not None:
                close()


def rollout_returns(agent, tasks_z: torch.Tensor, env_batch: EnvBatch, episodes: int,
                    max_steps: int | None = None) -> np.ndarray:
    """``S x episodes`` returns of ``agent`` for one task: all seeds and rollouts at once.

    ``tasks_z`` is the ``S x d`` task vector (or per-seed task ids) from the agent's
    task inference; ``env_batch`` holds ``S * episodes`` environments (seed-major).
    """
    S = agent.S
    if len(env_batch.envs) != S * episodes:
        raise ValueError(f"env_batch has {len(env_batch.envs)} environments, need seeds x episodes = {S * episodes}")

    memory = agent.start_episode(episodes) if getattr(agent, "recurrent", False) else None

    def policy(obs: np.ndarray) -> np.ndarray:
        o = torch.as_tensor(obs, device=agent.device).reshape(S, episodes, -1)
        z = tasks_z(o) if isinstance(tasks_z, GoalDirection) else tasks_z
        if memory is not None:  # FB-M: the hidden state is carried through the episode (Appendix C)
            return agent.act_step(o, z, memory, eval=True).reshape(S * episodes, -1).float().cpu().numpy()
        return agent.act(o, z, eval=True).reshape(S * episodes, -1).float().cpu().numpy()

    return env_batch.rollout(policy, max_steps).reshape(S, episodes)


def rollout_tasks(agent, tasks_z: dict, batches: dict[str, EnvBatch], episodes: int,
                  max_steps: int | None = None) -> dict[str, np.ndarray]:
    """``{task: S x episodes}`` returns of a zero-shot agent on every task at once: all
    seeds x rollouts x tasks step in lock-step and the actor is called once per
    environment step on the ``S x (tasks x episodes)`` observations (each task's rows with
    its own z, or a :class:`GoalDirection` evaluated on them). The same environments and
    actions as one :func:`rollout_returns` per task, with a quarter of the actor calls on a
    4-task domain; the actor's batched matmuls may differ from the per-task ones in the
    last bits.

    A recurrent agent (FB-M, ``agent.recurrent``) carries one memory for all those rows
    (:meth:`start_episode` / :meth:`act_step`). Its rows keep their places to the end: a
    task whose episodes have ended is fed its last observation and its actions are
    dropped, so the other rows' memories are those of their own episodes."""
    S, tasks = agent.S, list(tasks_z)
    for t in tasks:
        if len(batches[t].envs) != S * episodes:
            raise ValueError(f"{t}: {len(batches[t].envs)} environments, need seeds x episodes = {S * episodes}")
    memory = agent.start_episode(len(tasks) * episodes) if getattr(agent, "recurrent", False) else None
    steps = {t: [e.reset() for e in batches[t].envs] for t in tasks}
    returns = {t: np.zeros(S * episodes) for t in tasks}
    n = 0
    while max_steps is None or n < max_steps:
        active = [t for t in tasks if not steps[t][0].last()]
        if not active:
            break
        fed = active if memory is None else tasks
        obs = {t: torch.as_tensor(np.stack([flatten(s.observation) for s in steps[t]]).astype(np.float32),
                                  device=agent.device).reshape(S, episodes, -1) for t in fed}
        z = torch.cat([tasks_z[t](obs[t]) if isinstance(tasks_z[t], GoalDirection)
                       else agent.task_tensor(tasks_z[t], episodes) for t in fed], 1)
        o = torch.cat([obs[t] for t in fed], 1)
        act = (agent.act(o, z, eval=True) if memory is None else agent.act_step(o, z, memory, eval=True))
        act = act.float().cpu().numpy()
        for k, t in enumerate(fed):
            if t not in active:
                continue
            a = act[:, k * episodes:(k + 1) * episodes].reshape(S * episodes, -1).astype(np.float64)
            steps[t] = [e.step(x) for e, x in zip(batches[t].envs, a)]
            returns[t] += [s.reward or 0.0 for s in steps[t]]
        n += 1
    return {t: returns[t].reshape(S, episodes) for t in tasks}


@dataclass(frozen=True)
class GoalDirection:
    """A goal task whose z is recomputed from every observation: the reference code's goal
    reaching with successor features, ``z = √d normalise(φ(g) - φ(s))``
    (``agent.infer_task_towards_goal``); ``self(obs)`` gives ``S x n x d``."""

    agent: object
    goal: np.ndarray

    def __call__(self, obs: torch.Tensor) -> torch.Tensor:
        return self.agent.infer_task_towards_goal(obs, self.goal)


@dataclass
class TaskLabels:
    """What a zero-shot agent is told about a task: reward-labelled states, or a goal."""

    obs: np.ndarray | None = None  # k x obs_dim
    rewards: np.ndarray | None = None  # k
    goal: np.ndarray | None = None  # obs_dim
    trajectories: dict[str, np.ndarray] | None = None
    """Chapter 4: the windows ending at each labelled state (``seq_obs`` k x W x obs_dim,
    ``seq_prev_action`` k x W x action_dim), for agents whose B has memory."""

    def infer(self, agent) -> torch.Tensor:
        if getattr(agent, "needs_trajectories", False):
            if self.trajectories is None or self.rewards is None:
                raise ValueError("this agent's B has memory: its task labels need reward-labelled trajectories "
                                 "(task_labels(..., context=agent.label_context))")
            return agent.infer_task_from_trajectories(self.trajectories["seq_obs"],
                                                      self.trajectories["seq_prev_action"], self.rewards)
        if self.goal is not None:
            if getattr(agent, "goal_relative", False):
                return GoalDirection(agent, self.goal)
            return agent.infer_task_from_goal(self.goal)
        if self.obs is None or self.rewards is None:
            raise ValueError("a task needs reward-labelled states or a goal")
        return agent.infer_task(self.obs, self.rewards)


class Evaluator:
    """Scores an agent on several tasks of one domain with the thesis's protocol.

    ``labels[task]`` says how the task is revealed (:class:`TaskLabels`); ``episodes`` is
    R, the rollouts per task and seed. Call it at every evaluation step; it returns
    ``{task: S x R returns}``.
    """

    def __init__(self, labels: dict[str, TaskLabels], seeds: int, episodes: int, *, seed: int = 0,
                 max_steps: int | None = None, **make_kwargs):
        self.labels, self.episodes, self.max_steps = labels, int(episodes), max_steps
        self.tasks = tuple(labels)
        self._batches = {t: EnvBatch(t, seeds * self.episodes, seed=seed + 1000 * k, **make_kwargs)
                         for k, t in enumerate(self.tasks)}

    def __call__(self, agent) -> dict[str, np.ndarray]:
        zs = {task: self.labels[task].infer(agent) for task in self.tasks}
        if getattr(agent, "batched_tasks", False):
            # FB, FB-M and USF: one actor call per environment step for every task (rollout_tasks)
            return rollout_tasks(agent, zs, self._batches, self.episodes, self.max_steps)
        return {task: rollout_returns(agent, zs[task], self._batches[task], self.episodes, self.max_steps)
                for task in self.tasks}

    def close(self) -> None:
        for b in self._batches.values():
            b.close()


def scores_array(history: Sequence[dict[str, np.ndarray]], tasks: Sequence[str]) -> np.ndarray:
    """Evaluation history ``[{task: S x R}]`` -> ``steps x seeds x tasks`` task scores."""
    return np.stack([np.stack([task_scores(np.asarray(h[t])) for t in tasks], -1) for h in history])
