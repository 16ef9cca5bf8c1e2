"""The offline training loop of every Chapter 3-4 agent.

:func:`train` trains one agent -- which may hold several stacked seeds
(:mod:`thesislib.agents.networks`) -- for ``steps`` gradient steps on an
:class:`~thesislib.data.dataset.OfflineDataset`, evaluating every ``eval_every`` steps
with the thesis's protocol (:mod:`thesislib.evaluation`). Seed ``k`` draws its batches
from its own generator, so a stacked run's seed ``k`` sees exactly the batches a separate
run of seed ``k`` would. The batches are drawn on tensors on the agent's device
(:class:`~thesislib.data.batches.TensorBatches`, a ``torch.Generator`` per seed);
``sampler="numpy"`` draws them with the numpy samplers instead
(``numpy.random.default_rng([seed, 0])``), the stream of the package's earlier results.

Inside a cached run (:class:`thesislib.results.RunContext`) the loop checkpoints after
every evaluation -- agent, batch generators, history -- and a killed run resumes from its
last checkpoint to the same numbers as an uninterrupted one. A NaN or infinite loss stops
training with :class:`~thesislib.results.NonFiniteError` naming the method, the step and
the loss term; the last good checkpoint is kept.

:func:`train_run` is the cached run of the Chapter 3-4 notebooks: one (method, domain,
dataset, seeds) configuration from the data on disk to per-task scores.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .results import RunContext, check_finite, depends_on


@dataclass(frozen=True)
class EvalProtocolConfig:
    """The thesis's evaluation protocol of Chapters 3-4 (Chapter 3 "Experiments"): when and how a run is scored."""

    eval_every: int = 20_000
    """Gradient steps between evaluations."""
    eval_episodes: int = 10
    """Episodes per task, seed and evaluation."""
    z_inference_labels: int = 10_000
    """Reward-labelled states z is inferred from at evaluation (Eq. (z inference))."""


#: how :func:`train` draws its batches
SAMPLERS = ("torch", "numpy")


def _batch_rngs(seeds: Sequence[int]) -> list[np.random.Generator]:
    return [np.random.default_rng([int(s), 0]) for s in seeds]


def sample_stacked(dataset, rngs: Sequence[np.random.Generator], batch_size: int,
                   future_gamma: float | None = None) -> dict[str, np.ndarray]:
    """One batch per seed, stacked along a leading seed dimension."""
    parts = [dataset.sample(batch_size, rng, future_gamma=future_gamma) for rng in rngs]
    out = {}
    for key in ("obs", "action", "next_obs", "discount", "reward", "future_obs"):
        values = [getattr(p, key) for p in parts]
        if values[0] is not None:
            out[key] = np.stack(values)
    return out


def _check(metrics: dict[str, float], method: str, step: int, ctx: RunContext | None) -> None:
    for term, value in metrics.items():
        check_finite(value, f"{method}: loss term {term!r}", step, ctx)


def _takes_step(evaluate: Callable) -> bool:
    import inspect

    try:
        return len(inspect.signature(evaluate).parameters) >= 2
    except (TypeError, ValueError):  # a builtin or C callable: the one-argument form
        return False


def train(agent, dataset, *, steps: int, batch_size: int, method: str = "agent",
          eval_every: int | None = None, evaluate: Callable[[Any], dict] | None = None,
          ctx: RunContext | None = None, progress: bool = False, log_every: int = 100,
          on_step: Callable[[int, dict], None] | None = None, views: dict | None = None,
          sampler: str = "torch") -> dict:
    """Train ``agent`` for ``steps`` updates; evaluate every ``eval_every`` steps and at the end.

    An agent with a ``sequence_length`` (FB-M, FB-stack) trains on trajectory windows
    (:mod:`thesislib.data.sequences`); ``views`` (``observation`` and/or
    ``backward_observation`` arrays, Chapter 4's partially observed views) are what the
    windows read, and with them a memory-free agent also gets window batches (2 steps).

    Returns ``{"eval_steps": [...], "evaluations": [evaluate(agent), ...], "log": {...}}``
    where ``log`` holds the metrics every ``log_every`` steps (means over seeds).
    ``evaluate`` is called as ``evaluate(agent)``, or ``evaluate(agent, step)`` where it
    takes two arguments (Chapter 4 draws fresh reward labels per evaluation, seeded by the
    step, so a resumed run draws the same ones). ``sampler``: "torch" (batches drawn on
    tensors on the agent's device) or "numpy" (see the module docstring).
    """
    if sampler not in SAMPLERS:
        raise ValueError(f"sampler must be one of {SAMPLERS}, not {sampler!r}")
    if steps <= 0 or batch_size <= 0:
        raise ValueError(f"steps and batch_size must be positive, got {steps} and {batch_size}")
    if dataset.obs_dim != agent.obs_dim or dataset.action_dim != agent.action_dim:
        raise ValueError(f"{method}: the agent was built for obs_dim={agent.obs_dim}, action_dim="
                         f"{agent.action_dim} but dataset {dataset.name!r} has {dataset.obs_dim} and "
                         f"{dataset.action_dim}")
    needs_reward = getattr(agent, "needs_reward", False)
    if needs_reward and dataset.reward is None:
        raise ValueError(f"{method} trains on reward-labelled data, but dataset {dataset.name!r} has no rewards")
    future_gamma = getattr(agent, "future_gamma", None)
    views = dict(views or {})
    seq_len = getattr(agent, "sequence_length", 0) or (2 if views else 0)
    from .data.batches import NumpyBatches, TensorBatches

    sample_with = TensorBatches if sampler == "torch" else NumpyBatches
    batches = sample_with(dataset, agent.seeds, device=getattr(agent, "device", "cpu"), future_gamma=future_gamma,
                          window=seq_len, **views)
    state = {"eval_steps": [], "evaluations": [], "log": {"step": []}}
    start = 0
    if ctx is not None and (resumed := ctx.resume()) is not None:
        saved, start = resumed
        agent.load_state_dict(saved["agent"])
        batches.load_state(saved["rngs"])
        state = saved["history"]
    eval_at = set(range(eval_every, steps + 1, eval_every)) if eval_every else set()
    eval_at.add(steps)

    from tqdm.auto import tqdm

    bar = tqdm(total=steps, initial=start, desc=method, disable=not progress, leave=False, mininterval=1.0)
    t0 = time.perf_counter()
    # an agent with update_tensors (the FB family) leaves its metrics on the device; they are
    # read, and checked for NaN, at log and evaluation steps only (a non-finite loss stays
    # non-finite, so the check names the range of steps it appeared in)
    lazy = getattr(agent, "update_tensors", None)
    checked = start
    for step in range(start + 1, steps + 1):
        batch = batches.sample(batch_size)
        if lazy is None:
            metrics = agent.update(batch, step)
            _check(metrics, method, step, ctx)
            checked = step
        else:
            metrics = lazy(batch, step)
        if on_step is not None:
            on_step(step, {k: float(v) for k, v in metrics.items()})
        if step % log_every == 0 or step == steps or step in eval_at:
            if lazy is not None:
                metrics = {k: float(v) for k, v in metrics.items()}
                where = step if checked == step - 1 else f"{checked + 1}-{step}"
                _check(metrics, method, where, ctx)
                checked = step
        if step % log_every == 0 or step == steps:
            state["log"]["step"].append(step)
            for k, v in metrics.items():
                state["log"].setdefault(k, []).append(v)
            bar.set_postfix({k: f"{v:.3g}" for k, v in list(metrics.items())[:4]}, refresh=False)
        bar.update(1)
        if step in eval_at:
            if evaluate is not None:
                state["eval_steps"].append(step)
                # plain lists: checkpoints load with torch.load(weights_only=True)
                result = evaluate(agent, step) if _takes_step(evaluate) else evaluate(agent)
                state["evaluations"].append({t: np.asarray(v).tolist() for t, v in result.items()})
            if ctx is not None:
                ctx.checkpoint({"agent": agent.state_dict(),
                                "rngs": batches.state(),
                                "history": state}, step)
    bar.close()
    state["train_seconds"] = time.perf_counter() - t0
    return state


# --------------------------------------------------------------------------------------
# The cached run of the Chapter 3-4 notebooks
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrainRun:
    """One (method, domain, dataset, seeds) training run, scored with the thesis's protocol.

    The dataset is read from ``$THESISLIB_EXORL_ROOT`` (or ``./datasets``) in the ExORL
    layout, which is also what the package's collector writes; ``transitions`` sub-samples
    it uniformly with ``subsample_seed`` (the thesis's 100k sets, SPEC: seed 42).
    """

    method: str
    domain: str
    algo: str
    config: Any
    """The preset's FBConfig (FB family, USF) or OfflineBaselineConfig (CQL, TD3, GC-IQL)."""
    seeds: tuple[int, ...] = (0,)
    tasks: tuple[str, ...] = ()
    """Tasks to evaluate (``domain_task`` names); empty: every task of the domain. CQL and
    TD3 must name exactly one (they are trained on that task's rewards)."""
    transitions: int | None = None
    subsample_seed: int = 42
    steps: int = 1_000
    eval_every: int = 500
    eval_episodes: int = 10
    labels: int = 10_000
    """Reward-labelled states used for zero-shot task inference."""
    dataset_tag: str = ""
    """Names the data source (e.g. "exorl" or "collected:<preset>") so different data never share a key."""
    root: str | None = None
    """ExORL-layout root holding ``<domain>/<algo>/buffer``; None: ``$THESISLIB_EXORL_ROOT``."""
    keep: str = ""
    """A named transition filter applied after sub-sampling, as the reference code does
    (:data:`thesislib.data.dataset.FILTERS`, e.g. ``"no_left"``: the didactic example's
    dataset without actions that move left; of a 100k sample about half remain)."""
    max_episode_steps: int | None = None
    device: str = "cpu"
    """Where the agent trains (part of the key: CPU and CUDA numbers differ in the last digits)."""


#: the tasks the thesis evaluates where the registry has more (Appendix "ExORL environments":
#: "17 tasks across four domains"; quadruped's walk and run are tasks of the registry only)
EVALUATED_TASKS: dict[str, tuple[str, ...]] = {"quadruped": ("stand", "roll", "roll_fast", "jump", "escape")}


def domain_tasks(domain: str) -> tuple[str, ...]:
    """The tasks a domain's runs are scored on: the thesis's (:data:`EVALUATED_TASKS`),
    else every task of the registry."""
    from .envs import registry

    tasks = EVALUATED_TASKS.get(domain, registry()[domain])
    return tuple(f"{domain}_{t}" for t in tasks)


def task_labels(dataset, task: str, k: int, seed: int = 0, *, context: int = 0,
                observation: np.ndarray | None = None):
    """How ``task`` is revealed: a goal state on the point-mass maze (``z = B(g)`` with
    ``g = (x, y, 0, 0)``, the reference protocol), else ``k`` reward-labelled dataset states.

    ``context > 0`` (an agent whose B has memory, ``agent.label_context``) adds the
    reward-labelled trajectories of Chapter 4: the ``context``-step windows ending at each
    labelled state; ``observation`` is the view they (and the labelled states) read. A B
    with memory reads windows, not a lone goal state, so on the maze it too is given the
    reward-labelled windows (the goal's reward relabelled on the dataset), Eq. (z inference
    with trajectories)."""
    from .evaluation import TaskLabels

    from .envs import split_name

    domain, name = split_name(task)
    if domain == "point_mass_maze" and not context:
        from .envs.tasks import MAZE_GOALS

        return TaskLabels(goal=np.array([*MAZE_GOALS[name], 0.0, 0.0], np.float32))
    from .data.relabel import relabel

    rows = np.sort(np.random.default_rng(seed).choice(dataset.transitions, min(k, len(dataset)), replace=False))
    sub = dataclasses.replace(dataset, transitions=rows)
    rewards = relabel(sub, task)[rows]
    obs = dataset.observation if observation is None else observation
    if context:
        from .data.sequences import windows

        w = windows(dataset, rows, max(int(context), 2), observation=observation)
        return TaskLabels(obs=obs[rows], rewards=rewards,
                          trajectories={key: w[key] for key in ("seq_obs", "seq_prev_action")})
    return TaskLabels(obs=obs[rows], rewards=rewards)


def load_run_dataset(run: TrainRun):
    from .data import exorl

    data = exorl.load(run.domain, run.algo, root=run.root)
    # sub-sampled first, then filtered, as the reference code makes the didactic set: of a
    # 100k RND sample about half the transitions move right and are kept
    if run.transitions is not None and run.transitions < len(data):
        data = data.subsample(run.transitions, seed=run.subsample_seed)
    if run.keep:
        from .data.dataset import keep_transitions

        data = keep_transitions(data, run.keep)
    return data


def fit(run: TrainRun, ctx: RunContext):
    """Train ``run.method`` on the run's dataset with the thesis's evaluation protocol.

    Returns ``(agent, history, tasks, data)``: the trained agent, :func:`train`'s history,
    the evaluated tasks and the training data (relabelled for a single-task baseline).
    :func:`train_run` turns this into a cached result; other run functions (the didactic
    example's trajectories) use the agent itself.
    """
    from . import agents
    from .evaluation import Evaluator
    from .utils import run_device

    tasks = run.tasks or domain_tasks(run.domain)
    single = run.method in agents.SINGLE_TASK
    if single and len(tasks) != 1:
        raise ValueError(f"{run.method} is a single-task baseline: give exactly one task, not {tasks}")
    data = load_run_dataset(run)
    if single:
        from .data.relabel import relabel

        data = data.with_reward(relabel(data, tasks[0]))
    cfg = agents.for_domain(run.config, run.domain)
    agent = agents.make(run.method, data.obs_dim, data.action_dim, cfg, seeds=run.seeds,
                        device=run_device(run.device))
    labels = {t: task_labels(data, t, run.labels) for t in tasks}
    evaluator = Evaluator(labels, agent.S, run.eval_episodes, max_steps=run.max_episode_steps)
    try:
        hist = train(agent, data, steps=run.steps, batch_size=cfg.batch_size, method=run.method,
                     eval_every=run.eval_every, evaluate=evaluator, ctx=ctx, progress=ctx.progress)
    finally:
        evaluator.close()
    return agent, hist, tuple(tasks), data


# make() imports the agent modules by name, which the code fingerprint cannot see
@depends_on("thesislib.agents.fb", "thesislib.agents.sf", "thesislib.agents.offline")
def train_run(run: TrainRun, ctx: RunContext) -> dict:
    """Train ``run.method`` on the run's dataset and score every task (cached run).

    Returns the evaluation steps, per-step returns ``{task: steps x seeds x R}``, task
    scores ``steps x seeds x tasks``, the best step and the scores there, the training
    metrics log and the mean predicted Q of the dataset batches (FB family).
    """
    from .evaluation import scores_array, select

    _, hist, tasks, _ = fit(run, ctx)
    scores = scores_array(hist["evaluations"], tasks)
    k, best = select(scores)
    return {
        "method": run.method, "domain": run.domain, "algo": run.algo, "tasks": list(tasks),
        "seeds": list(run.seeds), "eval_steps": hist["eval_steps"],
        "returns": {t: np.asarray([h[t] for h in hist["evaluations"]]) for t in tasks},
        "scores": scores, "best_step": hist["eval_steps"][k], "best_scores": best,
        "log": hist["log"], "train_seconds": hist["train_seconds"],
    }
