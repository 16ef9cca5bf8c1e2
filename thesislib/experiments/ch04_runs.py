"""The run functions of Chapter 4, "Zero-Shot RL Under Partial Observability".

They live apart from :mod:`.ch04` (grid, tables, verdicts) because a cached run's key
follows the source of its module: editing how a table is drawn must not re-collect a
dataset or retrain an agent. The changed-dynamics datasets are collected by
:func:`thesislib.data.dynamics_collection.collect_dynamics`, apart from the agents, so
that an agent's edit does not re-collect them.

* :func:`pomdp_run` -- one (method, domain, observation view, routing, dynamics)
  configuration trained on the offline data and scored with the thesis's protocol
  (Chapter 4, "Evaluation protocol"): observations partially observed by the view
  (``noisy``: Gaussian noise of std σ; ``flickering``: a state zeroed with probability
  p; Appendix A "POMDPs"), routed to F and π, to B or to all of them (Fig.
  chapter4/bfm-failure-mode, Fig. chapter4/memory-models), tasks inferred from reward-labelled
  states or, when B has memory, reward-labelled trajectories (Eq. FB with memory), and
  the rollouts made in environments that show the same view (and the test dynamics).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any


from ..results import RunContext, depends_on

#: the routing of the failure-mode and memory-model studies -> :func:`thesislib.data.pomdp.views`'s route
ROUTES = {"all": "all", "f_pi_only": "forward", "b_only": "backward"}


# --------------------------------------------------------------------------------------
# One Chapter 4 training run
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DataPart:
    """One dataset a run trains on (several parts are concatenated: the x0.5 and x1.5
    changed-dynamics collections)."""

    algo: str
    root: str
    tag: str


@dataclass(frozen=True)
class POMDPRun:
    """One Chapter 4 run: ``method`` trained on ``parts`` seen through ``observation``.

    ``observation``: ``full`` (the MDP: the oracle, and the changed-dynamics runs whose
    hidden variable is the dynamics), ``noisy`` or ``flickering``; ``route`` says which
    networks read the partial view (``all``, ``f_pi_only``: F and π, ``b_only``: B; the
    others read the true states). For ``fbm`` the same route says which networks get a
    memory model (``FBConfig.memory_route``). ``test_scales``: the dynamics scales the
    agent is evaluated at (empty: the standard dynamics).
    """

    method: str
    domain: str
    parts: tuple[DataPart, ...]
    config: Any
    observation: str = "full"
    route: str = "all"
    noise_std: float = 0.2
    flicker_prob: float = 0.2
    test_scales: tuple[float, ...] = ()
    seeds: tuple[int, ...] = (0,)
    tasks: tuple[str, ...] = ()
    transitions: int | None = None
    subsample_seed: int = 42
    steps: int = 1_000
    eval_every: int = 500
    eval_episodes: int = 10
    labels: int = 10_000
    max_episode_steps: int | None = None
    device: str = "cpu"

    def __post_init__(self):
        if self.route not in ROUTES:
            raise ValueError(f"route must be one of {tuple(ROUTES)}, not {self.route!r}")
        if self.observation == "full" and self.route != "all":
            raise ValueError("a routing needs a partial view (noisy or flickering)")

    @property
    def forward_partial(self) -> bool:
        return self.observation != "full" and self.route in ("all", "f_pi_only")

    @property
    def backward_partial(self) -> bool:
        return self.observation != "full" and self.route in ("all", "b_only")


def load_parts(parts: Sequence[DataPart], domain: str, transitions: int | None, seed: int):
    """The run's training data: the parts' episodes concatenated (in order), then the
    uniform ``transitions``-sized sub-sample (the thesis's fixed-seed sub-sampling)."""
    from ..data import exorl
    from ..data.dataset import OfflineDataset

    episodes = []
    for p in parts:
        files = exorl.episode_files(p.root, domain, p.algo)
        first = exorl.read_episode(files[0])
        dims = dict(obs_dim=first["observation"].shape[1], action_dim=first["action"].shape[1])
        episodes += [first] + [exorl.read_episode(f, **dims) for f in files[1:]]
    data = OfflineDataset.from_episodes(episodes, name=f"exorl/{domain}/" + "+".join(p.algo for p in parts))
    if transitions is not None and transitions < len(data):
        data = data.subsample(transitions, seed=seed)
    return data


def agent_config(run: POMDPRun):
    """The FB-family config the run's agent is built from: FB-M gets ``memory_route`` =
    the run's route (Fig. chapter4/memory-models); other agents the config as given."""
    from .. import agents

    cfg = agents.for_domain(run.config, run.domain)
    if run.method == "fbm":
        cfg = dataclasses.replace(cfg, memory_route=run.route)
    return cfg


# the agents are built by name (make() imports their modules), which the fingerprint cannot see
@depends_on("thesislib.agents.fb", "thesislib.agents.sf", "thesislib.agents.memory", "thesislib.data.sequences",
            "thesislib.data.pomdp", "thesislib.training", "thesislib.evaluation")
def pomdp_run(run: POMDPRun, ctx: RunContext) -> dict:
    """Train ``run.method`` on the run's view of the data and score every task (cached).

    Data: with ``route = all`` every network reads the partial view (the dataset's
    observations are replaced by it, so HILP's future-state goals read it too); with a
    routing, F/π's windows and B's inputs read their own views
    (``training.train(views=...)``). Task inference: ``k`` reward-labelled states of B's
    view, or (B with memory) the ``label_context``-step windows ending at them
    (``training.task_labels(context=..., observation=...)``), drawn afresh at every
    evaluation (seeded by its step) as the reference code does. Evaluation: per test scale,
    ``eval_episodes`` rollouts per task in environments showing F/π's view (the
    carried-state rollouts of FB-M).

    Returns, per test scale ``s`` (``None``: standard dynamics), ``scores[s]`` (steps x seeds
    x tasks) and ``best_scores[s]`` (seeds x tasks at the best step of that scale), the
    evaluation steps, the training log and the dataset size.
    """
    from .. import agents
    from ..data import pomdp
    from ..evaluation import Evaluator, scores_array, select
    from ..training import domain_tasks, task_labels, train
    from ..utils import run_device

    tasks = tuple(run.tasks or domain_tasks(run.domain))
    data = load_parts(run.parts, run.domain, run.transitions, run.subsample_seed)
    cfg = agent_config(run)
    agent = agents.make(run.method, data.obs_dim, data.action_dim, cfg, seeds=run.seeds,
                        device=run_device(run.device))
    views, label_obs = None, None
    if run.observation != "full":
        kw = dict(noise_std=run.noise_std, flicker_prob=run.flicker_prob, seed=0)
        forward, backward = pomdp.views(data, tasks[0], run.observation, ROUTES[run.route], **kw)
        if run.route == "all":
            data = dataclasses.replace(data, observation=forward)
        else:
            views, label_obs = {"observation": forward, "backward_observation": backward}, backward
    context = getattr(agent, "label_context", 0)
    labels = {t: task_labels(data, t, run.labels, context=context, observation=label_obs) for t in tasks}
    view = run.observation if run.forward_partial else "full"
    scales = tuple(run.test_scales) or (None,)
    evaluators = {s: Evaluator(labels, agent.S, run.eval_episodes, max_steps=run.max_episode_steps,
                               observation=view, noise_std=run.noise_std, flicker_prob=run.flicker_prob,
                               dynamics_scale=s) for s in scales}

    def evaluate(a, step: int) -> dict:
        # the reference code redraws the k reward labels at every evaluation (Chapter 4);
        # seeded by the step, so a resumed run draws the same ones
        fresh = {t: task_labels(data, t, run.labels, seed=step, context=context, observation=label_obs)
                 for t in tasks}
        for ev in evaluators.values():
            ev.labels = fresh
        out = {}
        for s, ev in evaluators.items():
            out |= {f"{t}@{s}": r for t, r in ev(a).items()}
        return out

    try:
        hist = train(agent, data, steps=run.steps, batch_size=cfg.batch_size, method=run.method,
                     eval_every=run.eval_every, evaluate=evaluate, ctx=ctx, progress=ctx.progress, views=views)
    finally:
        for ev in evaluators.values():
            ev.close()
    scores, best, best_step = {}, {}, {}
    for s in scales:
        per = [{t: h[f"{t}@{s}"] for t in tasks} for h in hist["evaluations"]]
        sc = scores_array(per, tasks)
        k, b = select(sc)
        scores[str(s)], best[str(s)], best_step[str(s)] = sc, b, hist["eval_steps"][k]
    return {"method": run.method, "domain": run.domain, "tasks": list(tasks), "seeds": list(run.seeds),
            "scales": [str(s) for s in scales], "eval_steps": hist["eval_steps"], "scores": scores,
            "best_scores": best, "best_step": best_step, "log": hist["log"], "transitions": int(len(data)),
            "train_seconds": hist["train_seconds"], "observation": run.observation, "route": run.route}
