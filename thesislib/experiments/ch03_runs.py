"""The run functions of Chapter 3 beyond :func:`thesislib.training.train_run`.

They live apart from :mod:`.ch03` (grids, tables, verdicts) because a cached run's key
follows the source of its module: editing how a table is drawn must not re-collect a
dataset or retrain an agent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..results import RunContext, depends_on
from ..training import TrainRun, domain_tasks, fit


@dataclass(frozen=True)
class SanityRun:
    domain: str
    policy: str  # "random" | "zero"
    seeds: tuple[int, ...] = (0,)
    episodes: int = 3
    max_episode_steps: int | None = None
    evaluations: int = 1
    """Rounds of ``episodes`` rollouts, of which the best is kept by the rule that picks a
    learnt run's best evaluation step (:func:`thesislib.evaluation.select`): a run scored
    at its best of k evaluations is compared with baselines given the same k chances."""


def sanity_run(cfg: SanityRun, ctx: RunContext) -> dict:
    """Task scores of uniform-random or all-zero actions (per seed and task, IQM over
    ``episodes`` rollouts): what a learnt agent must beat before its numbers mean anything.
    With ``evaluations`` = k > 1 the rollouts are repeated k times (fresh initial states)
    and the round whose seed-averaged all-task IQM is highest is kept."""
    from ..evaluation import EnvBatch, select, task_scores

    if cfg.policy not in ("random", "zero"):
        raise ValueError(f"unknown sanity policy {cfg.policy!r}; use 'random' or 'zero'")
    if cfg.evaluations < 1:
        raise ValueError(f"evaluations must be >= 1, got {cfg.evaluations}")
    tasks = domain_tasks(cfg.domain)
    out = np.zeros((cfg.evaluations, len(cfg.seeds), len(tasks)))
    for j, task in enumerate(tasks):
        batch = EnvBatch(task, len(cfg.seeds) * cfg.episodes, seed=1000 * j)
        spec = batch.envs[0].action_spec()
        rng = np.random.default_rng([j, 7])

        def policy(obs, spec=spec, rng=rng):
            if cfg.policy == "zero":
                return np.zeros((len(obs), *spec.shape))
            return rng.uniform(spec.minimum, spec.maximum, size=(len(obs), *spec.shape))

        for e in range(cfg.evaluations):
            returns = batch.rollout(policy, cfg.max_episode_steps).reshape(len(cfg.seeds), cfg.episodes)
            out[e, :, j] = task_scores(returns)
        batch.close()
    _, best = select(out)
    return {"tasks": list(tasks), "seeds": list(cfg.seeds), "scores": best}


@depends_on("thesislib.agents.fb", "thesislib.agents.sf", "thesislib.agents.offline")
def didactic_run(run: TrainRun, ctx: RunContext) -> dict:
    """Train on the filtered maze data, then roll the trained policy out from the top-left
    room to each goal and keep every seed's path (x, y per step) and return."""
    import torch

    from .. import envs
    from ..envs.wrappers import flatten
    from ..evaluation import scores_array, select
    from ..training import task_labels

    agent, hist, tasks, data = fit(run, ctx)
    scores = scores_array(hist["evaluations"], tasks)
    k, best = select(scores)
    paths, returns = {}, {}
    for task in tasks:
        z = task_labels(data, task, run.labels).infer(agent)
        env_list = [envs.make(task, seed=12345) for _ in agent.seeds]  # one start for every seed
        steps = [e.reset() for e in env_list]
        pos, ret, t = [[flatten(s.observation)[:2]] for s in steps], np.zeros(agent.S), 0
        while not steps[0].last() and (run.max_episode_steps is None or t < run.max_episode_steps):
            obs = np.stack([flatten(s.observation) for s in steps]).astype(np.float32)
            o = torch.as_tensor(obs, device=agent.device).reshape(agent.S, 1, -1)
            act = agent.act(o, z, eval=True).reshape(agent.S, -1).float().cpu().numpy()
            steps = [e.step(a) for e, a in zip(env_list, act.astype(np.float64))]
            for i, s in enumerate(steps):
                pos[i].append(flatten(s.observation)[:2])
                ret[i] += s.reward or 0.0
            t += 1
        paths[task], returns[task] = np.asarray(pos), ret
    return {"method": run.method, "tasks": list(tasks), "seeds": list(run.seeds), "eval_steps": hist["eval_steps"],
            "scores": scores, "best_scores": best, "paths": paths, "path_returns": returns}
