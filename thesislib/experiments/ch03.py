"""Chapter 3, "From Low Quality Data": the run grid, its tidy results, tables and verdicts.

What is trained is fixed by the preset's :class:`ConservativeConfig`:

* the main results -- every (domain, dataset, methods) of ``settings`` on the
  ``transitions``-sized uniform sub-sample of the dataset (the thesis's 100k sets);
* the full datasets (Table chapter3/full-dataset-summary) -- ``full_methods`` on the whole
  collections of ``full_settings``;
* performance vs RND size (Fig. "dataset size performance") and FB's predicted Q vs size
  and quality (Fig. chapter3/overestimate) -- sub-samples of the same base collections;
* the didactic example (Fig. chapter3/didactic) -- the maze's RND data with every action
  that moves left removed (:data:`thesislib.data.dataset.FILTERS`).

Each training run is a :class:`~thesislib.training.TrainRun` scored by the thesis's
protocol (:mod:`thesislib.evaluation`); runs that several figures share (the 100k RND
maze runs belong to the main results, the size sweep and the overestimation figure) have
one config and so one cached result. Datasets come from a real ExORL download where
``$THESISLIB_EXORL_ROOT`` holds them, otherwise from the package's own collector
(:func:`collect_base`, itself a cached run, so the data follow the collector's code).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .. import stats
from ..analysis import better, poi_text, similar  # noqa: F401  (the rules, re-exported)
from ..analysis import record as claim  # noqa: F401
from ..results import RunStore
from ..sweep import RunSpec, run_grid
from ..training import TrainRun, domain_tasks, train_run
from ..data.base_collection import BaseCollection, collect_base, count_transitions
from .ch03_runs import SanityRun, didactic_run, sanity_run


@dataclass(frozen=True)
class ConservativeConfig:
    """What the Chapter 3 notebook trains, on which data, at a preset's size.

    The thesis's protocol (Chapter 3, "Experiments"): 4 domains x 3 ExORL datasets, each
    sub-sampled to 100k transitions and in full, 5 seeds, 1M learning steps, every method.
    Without an ExORL download the package collects one *base* collection per (domain,
    dataset) and sub-samples the 100k sets from it, as the thesis's 100k sets are uniform
    sub-samples of ExORL's long collections.
    """

    settings: tuple[tuple[str, str, tuple[str, ...]], ...] = tuple(
        (d, a, ("fb", "vcfb", "mcfb", "dvcfb", "vcsf", "sf_lap", "gciql", "cql", "td3"))
        for d in ("walker", "quadruped", "point_mass_maze", "jaco") for a in ("rnd", "diayn", "random"))
    """(domain, dataset, methods) trained on the ``transitions``-sized sub-samples: the main results."""
    transitions: int = 100_000
    """Size of the sub-sampled sets (the thesis's 100k; seed 42, SPEC)."""
    base_episodes: tuple[tuple[str, str, int], ...] = ()
    """(domain, dataset, episodes) of the base collections the package collects when no
    ExORL download is found; unlisted pairs get ``default_base_episodes``."""
    default_base_episodes: int = 10_000
    full_methods: tuple[str, ...] = ("fb", "vcfb", "mcfb")
    """Methods trained on the whole base collections (Table chapter3/full-dataset-summary)."""
    full_settings: tuple[tuple[str, str], ...] | None = None
    """(domain, dataset) pairs trained in full; None: every pair of ``settings``."""
    sizes: tuple[int, ...] = (100_000, 1_000_000, 10_000_000)
    """RND sizes of Fig. "dataset size performance" (sub-samples of the same base set; a size
    at or above the base collection's means the whole collection)."""
    size_domains: tuple[str, ...] = ("walker", "quadruped", "point_mass_maze", "jaco")
    size_methods: tuple[str, ...] = ("fb", "vcfb", "mcfb")
    overestimate_sizes: tuple[int, ...] = (10_000, 100_000, 1_000_000, 10_000_000)
    """Dataset sizes of Fig. chapter3/overestimate (FB on the maze, RND and RANDOM)."""
    tau_sweep: tuple[float, ...] = (1.0, 5.0, 10.0, 50.0, 100.0)
    """Conservative budgets τ of the appendix sensitivity figure (VC-FB, MC-FB; maze RND, 100k);
    empty: not run."""
    samples_sweep: tuple[int, ...] = (1, 3, 10)
    """Action samples N per source of the penalty (appendix sensitivity figure); empty: not run."""
    sweep_methods: tuple[str, ...] = ("vcfb", "mcfb")
    sweep_settings: tuple[tuple[str, str], ...] = (("walker", "rnd"), ("walker", "random"),
                                                   ("point_mass_maze", "rnd"), ("point_mass_maze", "random"))
    """(domain, dataset) pairs of the τ and N sweeps, one panel each (the thesis's appendix
    figures: walker and the maze x RND and RANDOM, 3 seeds), on ``transitions``-sized sets."""
    didactic_methods: tuple[str, ...] = ("fb", "vcfb")
    didactic_tasks: tuple[str, ...] = ("point_mass_maze_reach_top_left", "point_mass_maze_reach_top_right")
    """The didactic example's two goals, the thesis's figure's (SPEC): the top-left room's
    goal (-0.15, 0.15), near the start and reachable without a left action, and the
    top-right room's (0.15, 0.15). The start is in the top-left room; no action moves left."""
    d4rl: tuple[tuple[str, str], ...] = tuple((e, k) for e in ("walker2d", "halfcheetah")
                                              for k in ("medium", "medium-replay", "medium-expert"))
    """(environment, dataset kind) pairs of the D4RL experiment (Q4, Fig. chapter3/d4rl-performance);
    empty: not run."""
    d4rl_methods: tuple[str, ...] = ("fb", "vcfb", "mcfb", "sf_lap", "cql")
    d4rl_seeds: tuple[int, ...] = (0, 1, 2)
    """Seeds of the D4RL runs (the thesis's D4RL table: 3; ExORL: 5)."""
    d4rl_source: str = "minari"
    """``minari``: the local Minari store (nothing is downloaded); ``generated``: datasets
    made here by stable-baselines3 SAC (:func:`thesislib.data.d4rl.generate`) at ``d4rl_generate``."""
    d4rl_generate: tuple[int, ...] = ()
    """(medium_train_steps, expert_train_steps, transitions) of the generated D4RL sets."""
    d4rl_tau_sweep: tuple[float, ...] = (1.0, 5.0, 10.0, 45.0, 100.0)
    """Budgets τ of the appendix's D4RL sensitivity figure (VC-FB on ``d4rl_sweep_data``); empty: not run."""
    d4rl_sweep_data: tuple[str, str] = ("walker2d", "medium-expert")
    finetune_methods: tuple[str, ...] = ("fb", "vcfb", "mcfb")
    """Methods of the offline-finetuning experiment (pre-trained on RANDOM-``transitions``,
    finetuned on RND-``transitions`` and full RND; Appendix "Downstream Finetuning"); empty: not run."""
    finetune_domain: str = "walker"
    finetune_steps: int | None = 250_000
    """Finetuning steps (the thesis: 250k); None: the config's learning steps."""
    online_steps: int = 500_000
    """Environment steps of online finetuning (the thesis's text: 500k; its figure's caption
    says 250k); 0: not run. One update per environment step."""
    online_eval_every: int = 20_000
    online_task: str = "walker_run"
    """The task the deployed agent acts for (the thesis does not name it)."""
    fb: FBConfig | None = None
    """FB-family config of every Chapter 3 run; None: the preset's ``fb``."""
    offline: OfflineBaselineConfig | None = None
    """CQL / TD3 / GC-IQL config; None: the preset's ``offline``."""
    domain_budgets: tuple[tuple[str, int, int], ...] = ()
    """(domain, learning steps, evaluate every) overriding the configs' ``learning_steps``
    and ``eval_every`` for every run on that domain's data: the `long` preset gives walker
    the updates at which the learning-budget study saw FB pass the sanity check
    (docs/learning_budget.md)."""
    max_episode_steps: int | None = None
    """Cut evaluation episodes short (smoke only: the tasks' own time limits otherwise)."""
    workers: int = 2
    """Runs trained at once by the local executor (one thread each)."""

    def __post_init__(self):
        for domain, steps, every in self.domain_budgets:
            if not 0 < every <= steps:
                raise ValueError(f"domain_budgets: {domain} needs 0 < eval_every <= learning steps, "
                                 f"not {every} and {steps}")
        for domain, algo, methods in self.settings:
            if not methods:
                raise ValueError(f"setting ({domain}, {algo}) lists no methods")
        if self.transitions <= 0 or any(n <= 0 for n in (*self.sizes, *self.overestimate_sizes)):
            raise ValueError("dataset sizes must be positive")
        if self.finetune_methods and self.online_steps and not self.online_task.startswith(f"{self.finetune_domain}_"):
            raise ValueError(f"online_task {self.online_task!r} is not a task of the finetuning domain "
                             f"{self.finetune_domain!r}")
        if self.d4rl_source not in ("minari", "generated"):
            raise ValueError(f"unknown d4rl_source {self.d4rl_source!r}; use 'minari' or 'generated'")
        if self.d4rl and self.d4rl_source == "generated" and (len(self.d4rl_generate) != 3
                                                              or min(self.d4rl_generate) <= 0):
            raise ValueError("generated D4RL data need d4rl_generate = (medium_train_steps, "
                             "expert_train_steps, transitions), all positive")

METHOD_LABELS = {"fb": "FB", "vcfb": "VC-FB", "mcfb": "MC-FB", "dvcfb": "DVC-FB", "vcsf": "VC-SF",
                 "sf_lap": "SF-LAP", "hilp": "HILP", "gciql": "GC-IQL", "cql": "CQL", "td3": "TD3"}
DATASET_LABELS = {"rnd": "RND", "diayn": "DIAYN", "random": "RANDOM"}
DOMAIN_LABELS = {"walker": "Walker", "quadruped": "Quadruped", "point_mass_maze": "Maze", "jaco": "Jaco",
                 "cheetah": "Cheetah"}
MAZE = "point_mass_maze"
#: dm_control rewards lie in [0, 1] per step over 1,000 steps: scores lie in [0, 1000]
MAX_SCORE = 1000.0
SCORE_RESOLUTION = 0.01
"""Episode returns are rounded to this before any table or comparison. A return is a sum
of at most 1,000 per-step rewards in [0, 1]; what lies below 0.01 is the far Gaussian tail
of dm_control's ``tolerance`` (the default run's maze returns of 1e-17 against a random
policy's 1e-100), which would otherwise count as one policy "beating" another."""


def resolved(score) -> np.ndarray:
    """``score`` rounded to :data:`SCORE_RESOLUTION` (see there)."""
    return np.round(np.asarray(score, float) / SCORE_RESOLUTION) * SCORE_RESOLUTION


# --------------------------------------------------------------------------------------
# Datasets: a real ExORL download, else the package's base collections
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DataSource:
    """Where one (domain, dataset) pair's data lives and how big it is."""

    domain: str
    algo: str
    root: str
    tag: str
    """``"exorl"`` for a download, ``"collected:<run key>"`` for the package's collection."""
    transitions: int
    collected: bool


def needed_pairs(preset) -> list[tuple[str, str]]:
    """Every (domain, dataset) a preset's Chapter 3 grid reads."""
    cc = preset.conservative
    pairs = {(d, a) for d, a, _ in cc.settings} | set(full_settings(cc))
    pairs |= {(d, "rnd") for d in cc.size_domains}
    pairs |= {(MAZE, "rnd"), (MAZE, "random")} if cc.overestimate_sizes else set()
    pairs |= {(MAZE, "rnd")} if cc.didactic_methods else set()
    pairs |= set(cc.sweep_settings) if cc.tau_sweep or cc.samples_sweep else set()
    pairs |= {(cc.finetune_domain, "random"), (cc.finetune_domain, "rnd")} if cc.finetune_methods else set()
    return sorted(pairs)


def full_settings(cc) -> tuple[tuple[str, str], ...]:
    return cc.full_settings if cc.full_settings is not None else tuple((d, a) for d, a, _ in cc.settings)


def base_collections(preset, pairs: Iterable[tuple[str, str]]) -> dict[tuple[str, str], BaseCollection]:
    cc, ds = preset.conservative, preset.datasets
    episodes = {(d, a): n for d, a, n in cc.base_episodes}
    return {(d, a): BaseCollection(d, a, episodes.get((d, a), cc.default_base_episodes), **ds.explore_fields())
            for d, a in pairs}


def data_sources(preset, store: RunStore | str | os.PathLike, *, exorl_root: str | os.PathLike | None = None,
                 **sweep_kw) -> dict[tuple[str, str], DataSource]:
    """The data of every pair the grid needs: ``exorl_root`` (default
    ``$THESISLIB_EXORL_ROOT``) where it holds ``<domain>/<algo>/buffer/*.npz``, else a base
    collection computed (or reused) now."""
    from ..data import exorl

    store = store if isinstance(store, RunStore) else RunStore(store)
    exorl_root = exorl_root or os.environ.get(exorl.ROOT_ENV)
    out, todo = {}, {}
    for pair in needed_pairs(preset):
        folder = Path(exorl_root) / pair[0] / pair[1] / "buffer" if exorl_root else None
        if folder is not None and folder.is_dir() and any(folder.glob("*.npz")):
            files = exorl.episode_files(exorl_root, *pair)
            out[pair] = DataSource(*pair, root=str(Path(exorl_root).resolve()), tag="exorl",
                                   transitions=count_transitions(files), collected=False)
        else:
            todo[pair] = None
    cfgs = base_collections(preset, todo)
    specs = [RunSpec(collect_base, cfgs[p]) for p in todo]
    # a collector is single-threaded (load 1.0 measured), so the notebook's pool runs
    # collections side by side (``executor``; serial when none is given)
    results = run_grid(specs, store=store, **({"executor": "serial"} | sweep_kw))
    for p, res in zip(todo, results):
        run_dir = store.run_dir(collect_base, cfgs[p])
        out[p] = DataSource(*p, root=str(run_dir / "exorl"), tag=f"collected:{run_dir.name}",
                            transitions=int(res["transitions"]), collected=True)
    return out


def sources_frame(sources: dict[tuple[str, str], DataSource], store: RunStore | None = None,
                  preset=None) -> pd.DataFrame:
    rows = []
    for (d, a), s in sources.items():
        row = {"domain": DOMAIN_LABELS.get(d, d), "dataset": DATASET_LABELS.get(a, a),
               "source": "ExORL download" if not s.collected else "collected here",
               "transitions": s.transitions}
        if s.collected and store is not None and preset is not None:
            cfg = base_collections(preset, [(d, a)])[(d, a)]
            res = store.load(collect_base, cfg)
            if res is not None:
                row["steps/s"] = res["steps_per_second"]
                row["minutes"] = res["seconds"] / 60
        rows.append(row)
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------------------
# The run grid
# --------------------------------------------------------------------------------------
def agent_config(preset, method: str = "fb"):
    """The config Chapter 3 trains ``method`` with: the grid's own (``conservative.fb`` /
    ``.offline``) where it sets one, else the preset's. The one place this is resolved."""
    from ..agents import config_family

    cc = preset.conservative
    if config_family(method) == "fb":
        return cc.fb or preset.fb
    return cc.offline or preset.offline


def make_runs(preset, method: str, src: DataSource, *, transitions: int | None, device: str,
              keep: str = "", tasks: Sequence[str] | None = None) -> list[TrainRun]:
    """The TrainRuns of one method on one dataset: one run for a zero-shot method, one per
    task for a single-task baseline (CQL, TD3: trained on that task's rewards)."""
    from ..agents import SINGLE_TASK

    cfg = agent_config(preset, method)
    fb = agent_config(preset)
    eval_every = getattr(cfg, "eval_every", fb.eval_every)
    budget = {d: (steps, every) for d, steps, every in preset.conservative.domain_budgets}.get(src.domain)
    if budget is not None:
        cfg = dataclasses.replace(cfg, learning_steps=int(budget[0]))
        eval_every = int(budget[1])
    n = None if transitions is None or transitions >= src.transitions else int(transitions)
    tasks = tuple(tasks or domain_tasks(src.domain))
    base = TrainRun(method=method, domain=src.domain, algo=src.algo, config=cfg, seeds=tuple(preset.seeds),
                    tasks=tasks, transitions=n, steps=cfg.learning_steps, eval_every=eval_every,
                    eval_episodes=getattr(cfg, "eval_episodes", fb.eval_episodes),
                    labels=fb.z_inference_labels, dataset_tag=src.tag, root=src.root, keep=keep,
                    max_episode_steps=preset.conservative.max_episode_steps, device=device)
    if method in SINGLE_TASK:
        return [dataclasses.replace(base, tasks=(t,)) for t in tasks]
    return [base]


@dataclass
class Grid:
    """Every training run of the chapter, by experiment; identical runs appear once."""

    runs: dict[str, list[tuple[str, str, str, int, TrainRun]]]
    """experiment -> [(method, domain, dataset, transitions trained on, run)]"""

    def unique(self) -> list[TrainRun]:
        seen: dict[TrainRun, None] = {}
        for rows in self.runs.values():
            for *_, run in rows:
                seen.setdefault(run, None)
        return list(seen)


def build_grid(preset, sources: dict[tuple[str, str], DataSource], device: str = "cpu") -> Grid:
    cc = preset.conservative
    runs: dict[str, list] = {"main": [], "full": [], "size": [], "overestimate": [], "tau": [], "samples": []}

    def add(exp, method, domain, algo, size, **changes):
        src = sources[(domain, algo)]
        for run in make_runs(preset, method, src, transitions=size, device=device):
            if changes:  # a sensitivity sweep: the same run with one hyperparameter changed
                run = dataclasses.replace(run, config=dataclasses.replace(run.config, **changes))
            n = src.transitions if run.transitions is None else run.transitions
            runs[exp].append((method, domain, algo, n, run))

    for domain, algo, methods in cc.settings:
        for m in methods:
            add("main", m, domain, algo, cc.transitions)
    for domain, algo in full_settings(cc):
        for m in cc.full_methods:
            add("full", m, domain, algo, None)
    for domain in cc.size_domains:
        for size in cc.sizes:
            for m in cc.size_methods:
                add("size", m, domain, "rnd", size)
    for algo in ("rnd", "random") if cc.overestimate_sizes else ():
        for size in cc.overestimate_sizes:
            add("overestimate", "fb", MAZE, algo, size)
    for domain, algo in cc.sweep_settings:
        for tau in cc.tau_sweep:
            for m in cc.sweep_methods:
                add("tau", m, domain, algo, cc.transitions, conservative_budget=float(tau))
        for n in cc.samples_sweep:
            for m in cc.sweep_methods:
                add("samples", m, domain, algo, cc.transitions, ood_action_samples=int(n))
    return Grid(runs)


def sweep_frame(grid: Grid, results: dict[TrainRun, dict], experiment: str, field: str) -> pd.DataFrame:
    """A sensitivity sweep's scores (:func:`scores_frame`) with the swept hyperparameter
    as a column (``value``)."""
    values = [getattr(run.config, field) for *_, run in grid.runs[experiment]
              for _ in range(len(results[run]["seeds"]) * len(results[run]["tasks"]))]
    return scores_frame(grid, results, experiment).assign(value=values)


def sensitivity_tables(grid: Grid, results: dict[TrainRun, dict], statistic: str = "IQM"
                       ) -> dict[str, pd.DataFrame]:
    """The appendix sweeps in the grid (the conservative budget τ, the action samples N):
    IQM (the thesis's figures) or mean, by swept value and method, keyed by the swept
    quantity's name. The mean is shown beside the IQM where most task scores are 0 (the
    maze at `default`: an IQM of 12 seed-task scores of which 9 are 0 is 0 whatever the
    start-room goal scores)."""
    tables = {}
    for experiment, field, name in (("tau", "conservative_budget", "budget τ"),
                                    ("samples", "ood_action_samples", "samples N")):
        if grid.runs[experiment]:
            frame = sweep_frame(grid, results, experiment, field)
            for key, part in sweep_panels(frame, name):
                tables[key] = iqm_table(part, sorted(set(part["method"])), by=["value"], statistic=statistic)
    return tables


def panel_name(name: str, domain: str, algo: str, several: bool) -> str:
    """A sweep panel's name: the swept quantity, with its (domain, dataset) where a sweep
    has several (:func:`sensitivity_tables` and :func:`sensitivity_reference` agree on it)."""
    return f"{name} · {domain} {algo.upper()}" if several else name


def sweep_panels(frame: pd.DataFrame, name: str):
    """``(panel name, rows)`` per (domain, dataset) of a sweep, one panel each as in the
    thesis's appendix figures; a single setting keeps the bare ``name``."""
    settings = frame[["domain", "dataset"]].drop_duplicates().to_numpy().tolist()
    for domain, algo in settings:
        rows = frame[(frame["domain"] == domain) & (frame["dataset"] == algo)]
        yield panel_name(name, domain, algo, len(settings) > 1), rows


def sensitivity_reference(grid: Grid, results: dict[TrainRun, dict], method: str = "fb"
                          ) -> dict[str, dict[str, float]]:
    """``{method: {"IQM": v, "mean": w}}``: ``method``'s main-grid scores on the data the
    sensitivity sweeps train on (FB has no budget to sweep, so the figure draws it as a
    line); empty when the grid has no sweep or no such run. Sweeps on several settings get
    one such dict per panel, keyed by the panel names of :func:`sensitivity_tables`."""
    swept = sorted({(d, a, n) for exp in ("tau", "samples") for _, d, a, n, _ in grid.runs[exp]})
    out = {}
    for d, a, n in swept:
        rows = [row for row in grid.runs["main"] if row[0] == method and tuple(row[1:4]) == (d, a, n)]
        if rows:
            x = score_matrix(scores_frame(Grid({"main": rows}), results, "main"), method)
            out[(d, a)] = {method: {"IQM": MAX_SCORE * stats.iqm(x), "mean": MAX_SCORE * stats.mean(x)}}
    if len(swept) == 1:
        return out.get(swept[0][:2], {})
    # one reference per panel, keyed as :func:`sensitivity_tables` names them
    return {panel_name(name, d, a, True): ref for (d, a), ref in out.items() for name in ("budget τ", "samples N")}


def run_all(preset, sources, *, device: str = "cpu", **sweep_kw) -> tuple[Grid, dict[TrainRun, dict]]:
    """Train (or load) every run of the grid; returns the grid and ``{run: result}``."""
    grid = build_grid(preset, sources, device)
    unique = grid.unique()
    results = run_grid([RunSpec(train_run, r) for r in unique], **sweep_kw)
    return grid, dict(zip(unique, results))


# --------------------------------------------------------------------------------------
# Tidy frames
# --------------------------------------------------------------------------------------
def scores_frame(grid: Grid, results: dict[TrainRun, dict], experiment: str) -> pd.DataFrame:
    """One row per (method, domain, dataset, size, seed, task): the task's score at the
    run's best step (the thesis's protocol), rounded to :data:`SCORE_RESOLUTION`."""
    rows = []
    for method, domain, algo, size, run in grid.runs[experiment]:
        res = results[run]
        best = resolved(res["best_scores"])  # seeds x tasks
        for i, seed in enumerate(res["seeds"]):
            for j, task in enumerate(res["tasks"]):
                rows.append({"method": method, "domain": domain, "dataset": algo, "size": size,
                             "seed": seed, "task": task, "score": best[i, j]})
    return pd.DataFrame(rows)


def best_step_rules(grid: Grid, results: dict[TrainRun, dict], experiment: str = "main") -> pd.DataFrame:
    """Runs whose best step differs between the thesis's rule (the seed-averaged all-task
    IQM, :func:`~thesislib.evaluation.best_step`) and the reference code's (the mean of the
    per-task scores, :func:`~thesislib.evaluation.reference_best_step`): the two steps and
    the mean score over seeds x tasks at each. The package reports the thesis's."""
    from ..evaluation import best_step, reference_best_step

    rows = []
    for method, domain, algo, size, run in grid.runs[experiment]:
        res = results[run]
        # both rules read the scores the run chose its step from (unrounded), so the thesis's
        # step is the one every table above uses (res["best_step"]); the means are of the
        # rounded scores, as the tables show them
        raw, scores = np.asarray(res["scores"], dtype=float), resolved(res["scores"])
        k, r = best_step(raw), reference_best_step(raw)
        if "best_step" in res and res["eval_steps"][k] != res["best_step"]:
            raise ValueError(f"{method} on {domain}/{algo}: the thesis's rule picks step {res['eval_steps'][k]}, "
                             f"the run stored {res['best_step']}")
        if k != r:
            rows.append({"method": method, "domain": domain, "dataset": algo, "size": size,
                         "thesis step": res["eval_steps"][k], "reference step": res["eval_steps"][r],
                         "mean at thesis step": float(np.mean(scores[k])),
                         "mean at reference step": float(np.mean(scores[r]))})
    return pd.DataFrame(rows, columns=["method", "domain", "dataset", "size", "thesis step", "reference step",
                                       "mean at thesis step", "mean at reference step"])


def curves_frame(grid: Grid, results: dict[TrainRun, dict], experiment: str) -> pd.DataFrame:
    """Learning curves: one row per (method, domain, dataset, size, step, seed, task),
    scores rounded to :data:`SCORE_RESOLUTION`."""
    rows = []
    for method, domain, algo, size, run in grid.runs[experiment]:
        res = results[run]
        scores = resolved(res["scores"])  # steps x seeds x tasks
        for k, step in enumerate(res["eval_steps"]):
            for i, seed in enumerate(res["seeds"]):
                for j, task in enumerate(res["tasks"]):
                    rows.append({"method": method, "domain": domain, "dataset": algo, "size": size,
                                 "step": step, "seed": seed, "task": task, "score": scores[k, i, j]})
    return pd.DataFrame(rows)


def q_frame(grid: Grid, results: dict[TrainRun, dict], experiment: str = "overestimate") -> pd.DataFrame:
    """FB's mean predicted Q of the training batches (seed mean) against learning step."""
    rows = []
    for method, _, algo, size, run in grid.runs[experiment]:
        log = results[run]["log"]
        if "q" not in log:
            continue
        for step, q in zip(log["step"], log["q"]):
            rows.append({"method": method, "dataset": algo, "size": size, "step": step, "q": q})
    return pd.DataFrame(rows)


def rooms_reached(positions: np.ndarray, margin: float = 0.05) -> list[str]:
    """The maze rooms (quadrants) a dataset enters: a room counts once some state lies
    more than ``margin`` inside it (past the doorways on the walls x = 0, y = 0)."""
    x, y = np.asarray(positions, float)[:, 0], np.asarray(positions, float)[:, 1]
    rooms = {"top_left": (x < -margin) & (y > margin), "top_right": (x > margin) & (y > margin),
             "bottom_left": (x < -margin) & (y < -margin), "bottom_right": (x > margin) & (y < -margin)}
    return [r for r, inside in rooms.items() if inside.any()]


def maze_positions(src: DataSource, transitions: int | None = None, seed: int = 42) -> np.ndarray:
    """(x, y) of every state of a maze dataset (or of its uniform sub-sample)."""
    from ..data import exorl

    data = exorl.load(src.domain, src.algo, root=src.root)
    if transitions is not None and transitions < len(data):
        data = data.subsample(transitions, seed=seed)
    return data.observation[data.transitions, :2]


def coverage_sets(sources: dict[tuple[str, str], DataSource], transitions: int) -> dict[str, np.ndarray]:
    """Maze positions of the coverage figure, by label: each maze base collection (RND,
    RANDOM) and, when it is larger, its ``transitions``-sized sub-sample."""
    cover = {}
    for algo in ("rnd", "random"):
        if (MAZE, algo) not in sources:
            continue
        src = sources[(MAZE, algo)]
        cover[f"{DATASET_LABELS[algo]} base ({src.transitions:,})"] = maze_positions(src)
        if transitions < src.transitions:
            cover[f"{DATASET_LABELS[algo]} {transitions:,}"] = maze_positions(src, transitions)
    return cover


def coverage_table(cover: dict[str, np.ndarray]) -> pd.DataFrame:
    """Per dataset: the fraction of the 30 x 30 grid's cells visited, the rooms reached and
    the share of the states in the 10 most-visited of 100 x 100 cells (how much of the
    data piles up in a few places, :func:`thesislib.data.coverage.concentration`)."""
    from ..data.coverage import concentration, coverage_fraction

    rows = []
    for name, pos in cover.items():
        rooms = rooms_reached(pos)
        rows.append({"dataset": name, "cells visited (30x30)": coverage_fraction(pos), "rooms": len(rooms),
                     "rooms reached": ", ".join(rooms),
                     "share in the 10 most-visited cells (100x100)": concentration(pos)})
    return pd.DataFrame(rows).set_index("dataset")


# --------------------------------------------------------------------------------------
# Aggregates and comparisons (IQM with stratified-bootstrap CIs, rliable's protocol)
# --------------------------------------------------------------------------------------
#: the columns that name one setting of a scores frame: with the task, the strata of the
#: stratified bootstrap. Another chapter passes its own (``strata=``), e.g. Chapter 4's
#: (domain, observation setting, variant).
STRATA: tuple[str, ...] = ("domain", "dataset", "size")


def score_matrix(scores: pd.DataFrame, method: str, *, strata: Sequence[str] = STRATA) -> np.ndarray:
    """``seeds x tasks`` for one method, tasks = every (``*strata``, task) of the frame in a
    fixed order (the strata of the bootstrap). Scores are divided by 1,000 (the maximum
    return), so thresholds and the optimality gap read in [0, 1]."""
    sub = scores[scores["method"] == method]
    if sub.empty:
        raise KeyError(f"no scores for method {method!r}; methods: {sorted(scores['method'].unique())}")
    wide = sub.pivot_table(index="seed", columns=[*strata, "task"], values="score")
    if wide.isna().any().any():
        raise ValueError(f"{method}: some seeds miss some tasks")
    return wide.sort_index(axis=1).to_numpy() / MAX_SCORE


def _common(scores: pd.DataFrame, methods: Sequence[str], strata: Sequence[str] = STRATA) -> pd.DataFrame:
    """Rows of the ``strata`` settings that every method in ``methods`` ran."""
    keys = list(strata)
    sets = [set(map(tuple, scores[scores["method"] == m][keys].fillna(-1).drop_duplicates().to_numpy()))
            for m in methods]
    shared = set.intersection(*sets) if sets else set()
    mask = scores[keys].fillna(-1).apply(tuple, axis=1).isin(shared) & scores["method"].isin(methods)
    return scores[mask]


def iqm_table(scores: pd.DataFrame, methods: Sequence[str], *, by: Sequence[str] = (), reps: int = 2000,
              seed: int = 0, statistic: str = "IQM", strata: Sequence[str] = STRATA) -> pd.DataFrame:
    """IQM (x 1,000) with 95% CIs per method (and per ``by`` group) over the settings every
    method ran; ``statistic="mean"`` gives the mean instead (column ``mean``)."""
    estimators = {"IQM": stats.iqm, "mean": stats.mean}
    if statistic not in estimators:
        raise ValueError(f"statistic must be one of {sorted(estimators)}, not {statistic!r}")
    rows = []
    groups = scores.groupby(list(by), dropna=False) if by else [((), scores)]
    for key, g in groups:
        present = [m for m in methods if m in set(g["method"])]
        if not present:
            continue
        g = _common(g, present, strata)
        for k, m in enumerate(present):
            p, lo, hi = stats.interval_estimate(score_matrix(g, m, strata=strata), estimators[statistic], reps=reps,
                                                rng=np.random.default_rng([seed, k]))
            key = key if isinstance(key, tuple) else (key,)
            rows.append({**dict(zip(by, key)), "method": m, statistic: MAX_SCORE * p, "low": MAX_SCORE * lo,
                         "high": MAX_SCORE * hi})
    return pd.DataFrame(rows)


def compare(scores: pd.DataFrame, x: str, y: str, *, reps: int = 2000, seed: int = 0,
            strata: Sequence[str] = STRATA) -> tuple[float, float, float]:
    """P(x > y) with its 95% CI over the ``strata`` settings both ran (``stats.poi_interval``)."""
    g = _common(scores, [x, y], strata)
    return stats.poi_interval(score_matrix(g, x, strata=strata), score_matrix(g, y, strata=strata), reps=reps,
                              rng=seed)


def thesis_value(thesis: pd.DataFrame, artefact: str, setting: str, method: str,
                 metric: str = "iqm_score") -> float | None:
    """The thesis's number for one cell of ``thesis`` (:func:`thesislib.reference.thesis_reported`),
    None where it reports none."""
    row = thesis[(thesis["artefact"] == artefact) & (thesis["setting"] == setting)
                 & (thesis["method"] == method) & (thesis["metric"] == metric)]
    return float(row["value"].iloc[0]) if len(row) else None


def size_gap(size_scores: pd.DataFrame, methods: Sequence[str]) -> tuple[bool, list[str]]:
    """The "advantage shrinks as RND grows" rule: for every method but FB, whether the CI of
    P(method > FB) at the smallest size lies wholly above its CI at the largest, and the
    evidence per method."""
    small, large = min(size_scores["size"]), max(size_scores["size"])
    shrinks, parts = True, []
    for m in [m for m in methods if m != "fb"]:
        p_small = compare(size_scores[size_scores["size"] == small], m, "fb")
        p_large = compare(size_scores[size_scores["size"] == large], m, "fb")
        shrinks &= p_small[1] > p_large[2]
        parts.append(f"{METHOD_LABELS[m]}: {small:,} {poi_text(p_small)}, {large:,} {poi_text(p_large)}")
    return shrinks, parts


NORMALISE_FLOOR = 10.0
"""Smallest baseline IQM the scores are divided by: 1% of a DMC episode's best return
(1000). Below it the quotient is noise divided by noise (a CQL IQM of 1e-208 gave CIs
up to 1e19), so tables and figures show raw scores instead, and say so."""


def normalisable(table: pd.DataFrame, baseline: str = "cql", floor: float = NORMALISE_FLOOR) -> bool:
    """Whether ``baseline``'s IQM in ``table`` is large enough to normalise by (>= ``floor``)."""
    base = table.loc[table["method"] == baseline, "IQM"]
    return not base.empty and float(base.iloc[0]) >= floor


def iqm_ratio(table: pd.DataFrame, method: str, baseline: str = "fb",
              floor: float = NORMALISE_FLOOR) -> float | None:
    """``method``'s IQM over ``baseline``'s (the thesis's "x times FB's IQM"), or None
    where the baseline's IQM is below ``floor``: as with :func:`normalised`, a quotient
    by a score that has collapsed to ~0 is noise divided by noise (an FB IQM of 0.0025
    made MC-FB "251x FB")."""
    if not normalisable(table, baseline, floor):
        return None
    iqm = table.set_index("method")["IQM"]
    return float(iqm[method] / iqm[baseline])


def normalised(table: pd.DataFrame, baseline: str = "cql", floor: float = NORMALISE_FLOOR) -> pd.DataFrame:
    """IQM and CI divided by the baseline's IQM (the thesis's "normalised to CQL").

    Raises when the baseline's IQM is missing or below ``floor`` (see :data:`NORMALISE_FLOOR`).
    """
    if not normalisable(table, baseline, floor):
        base = table.loc[table["method"] == baseline, "IQM"]
        got = "no row" if base.empty else f"IQM {float(base.iloc[0]):.3g}"
        raise ValueError(f"cannot normalise: {baseline} has {got} in this table, below the floor {floor:g} "
                         "(the scores' 1%); show raw scores instead")
    base = float(table.loc[table["method"] == baseline, "IQM"].iloc[0])
    out = table.copy()
    for c in ("IQM", "low", "high"):
        out[c] = out[c] / base
    return out


def aggregate_metrics(scores: pd.DataFrame, methods: Sequence[str], reps: int = 2000) -> pd.DataFrame:
    """Median, IQM, mean and optimality gap (scores / 1,000) with CIs, per method."""
    g = _common(scores, methods)
    return stats.aggregate_table({METHOD_LABELS[m]: score_matrix(g, m) for m in methods if m in set(g["method"])},
                                 reps=reps)


def profiles(scores: pd.DataFrame, methods: Sequence[str], taus: np.ndarray) -> pd.DataFrame:
    """Performance profiles: the fraction of run x task scores (/1,000) above each tau."""
    g = _common(scores, methods)
    return pd.DataFrame({METHOD_LABELS[m]: stats.performance_profile(score_matrix(g, m), taus)
                         for m in methods if m in set(g["method"])}, index=pd.Index(taus, name="tau"))


def per_task_table(scores: pd.DataFrame, methods: Sequence[str]) -> pd.DataFrame:
    """The appendix's per-task table: mean over seeds of each task's score, per method."""
    t = scores[scores["method"].isin(methods)].groupby(["domain", "dataset", "task", "method"])["score"]
    wide = t.mean().unstack("method")
    return wide[[m for m in methods if m in wide.columns]].rename(columns=METHOD_LABELS)


#: said wherever a verdict pools maze scores (issue: "verdicts that can see partial learning")
MAZE_IQM_NOTE = ("the maze's all-task IQM trims the lowest and the highest quarter of its seed x task scores, "
                 "so it is 0 whenever fewer than 2 of its 4 goals are reached; the per-task scores and the "
                 "domain mean (maze_secondary) are secondary evidence")


def maze_note(scores: pd.DataFrame) -> str:
    """``"; " + MAZE_IQM_NOTE`` where ``scores`` hold maze rows, else ``""`` (for a claim's rule)."""
    return f"; {MAZE_IQM_NOTE}" if MAZE in set(scores["domain"]) else ""


def maze_secondary(scores: pd.DataFrame, methods: Sequence[str], reps: int = 2000, seed: int = 0) -> pd.DataFrame:
    """Secondary evidence on the maze, beside the thesis's all-task IQM: each goal's mean
    score over seeds and the domain mean over seeds x tasks, with 95% bootstrap CIs
    (:func:`iqm_table` with ``statistic="mean"``), per dataset and method; empty without maze rows."""
    maze = scores[(scores["domain"] == MAZE) & scores["method"].isin(methods)]
    if maze.empty:
        return pd.DataFrame(columns=["dataset", "goal", "method", "mean", "low", "high"])
    per_goal = iqm_table(maze, methods, by=["dataset", "task"], reps=reps, seed=seed, statistic="mean")
    per_goal["goal"] = per_goal.pop("task").str.removeprefix(f"{MAZE}_reach_")
    domain = iqm_table(maze, methods, by=["dataset"], reps=reps, seed=seed, statistic="mean").assign(
        goal="domain mean")
    out = pd.concat([per_goal, domain], ignore_index=True)
    return out[["dataset", "goal", "method", "mean", "low", "high"]]


# --------------------------------------------------------------------------------------
# Sanity baselines: uniform-random and constant (zero) actions, scored like the agents
# --------------------------------------------------------------------------------------
def sanity_scores(preset, domains: Iterable[str], *, evaluations: int = 1, **sweep_kw) -> pd.DataFrame:
    """Random/zero-action scores in the same long format as :func:`scores_frame`
    (``dataset`` = "none", rounded to :data:`SCORE_RESOLUTION`), for every domain of the grid.
    A learnt run is scored at the best of its evaluation steps, so a baseline is scored at
    the best of ``evaluations`` rounds of rollouts (pass the runs' number of evaluations)."""
    fb = agent_config(preset)
    return baseline_scores(domains, preset.seeds, fb.eval_episodes, preset.conservative.max_episode_steps,
                           evaluations=evaluations, **sweep_kw)


def baseline_scores(domains: Iterable[str], seeds: Sequence[int], episodes: int, max_episode_steps: int | None,
                    *, evaluations: int = 1, **sweep_kw) -> pd.DataFrame:
    """Uniform-random and zero-action scores (:func:`~.ch03_runs.sanity_run`) per domain,
    in :func:`scores_frame`'s long format: the sanity baselines of Chapters 3 and 4."""
    specs = [RunSpec(sanity_run, SanityRun(d, p, tuple(seeds), episodes, max_episode_steps, evaluations=evaluations))
             for d in sorted(set(domains)) for p in ("random", "zero")]
    rows = []
    for spec, res in zip(specs, run_grid(specs, **sweep_kw)):
        for i, seed in enumerate(res["seeds"]):
            for j, task in enumerate(res["tasks"]):
                rows.append({"method": f"{spec.config.policy} actions", "domain": spec.config.domain,
                             "dataset": "none", "size": None, "seed": seed, "task": task,
                             "score": float(resolved(res["scores"][i][j]))})
    return pd.DataFrame(rows)


def sanity_table(scores: pd.DataFrame, sanity: pd.DataFrame, methods: Sequence[str], *,
                 per_dataset: bool = False, setting: str = "dataset") -> pd.DataFrame:
    """Each method against each sanity baseline, per domain (and with ``per_dataset`` per
    (domain, ``setting``)): P(method > baseline) with its 95% CI over the method's seeds x
    (setting, task) and the baseline's seeds x task (the baseline's scores stand for every
    setting of the domain: a dataset here, an observation view in Chapter 4), and whether
    it "beats" it (:func:`better`). Pass one row per (seed, setting, task)."""
    rows = []
    keys = ["domain", setting] if per_dataset else ["domain"]
    for key, sub in scores.groupby(keys):
        key = key if isinstance(key, tuple) else (key,)
        base = sanity[sanity["domain"] == key[0]]
        for m in methods:
            x = sub[sub["method"] == m].pivot_table(index="seed", columns=[setting, "task"], values="score")
            if x.empty:
                continue
            for b in sorted(set(base["method"])):
                y = base[base["method"] == b].pivot_table(index="seed", columns="task", values="score")
                y = y[[t for _, t in x.columns]]
                poi = stats.poi_interval(x.to_numpy(), y.to_numpy(), rng=0)
                rows.append({**dict(zip(keys, key)), "method": METHOD_LABELS.get(m, m), "baseline": b,
                             "P(method > baseline)": poi[0], "low": poi[1], "high": poi[2], "beats": better(poi)})
    return pd.DataFrame(rows).set_index([*keys, "method", "baseline"])


def sanity_failures(scores: pd.DataFrame, sanity: pd.DataFrame, methods: Sequence[str], *,
                    by: Sequence[str] = STRATA, label=None) -> list[str]:
    """The labels (``label(method)``; default :data:`METHOD_LABELS`) of ``methods`` that
    fail the sanity check somewhere in ``scores``: in some ``by`` setting (``by[1]`` names
    the column of settings, :func:`sanity_table`'s ``setting``) the 95% CI of
    P(method > uniform-random actions) or of P(method > zero actions) does not lie above
    1/2 (a method with no rows fails too)."""
    label = label or (lambda m: METHOD_LABELS.get(m, m))
    out = []
    for m in methods:
        sub = scores[scores["method"] == m]
        setting = by[1] if len(by) > 1 else "dataset"
        ok = not sub.empty and all(bool(sanity_table(part, sanity, [m], setting=setting)["beats"].all())
                                   for _, part in sub.groupby(list(by), dropna=False))
        if not ok:
            out.append(label(m))
    return out


# --------------------------------------------------------------------------------------
# The didactic example (Fig. chapter3/didactic)
# --------------------------------------------------------------------------------------
def didactic_runs(preset, sources, device: str = "cpu") -> list[TrainRun]:
    cc = preset.conservative
    src = sources[(MAZE, "rnd")]
    return [make_runs(preset, m, src, transitions=cc.transitions, device=device, keep="no_left",
                      tasks=cc.didactic_tasks)[0] for m in cc.didactic_methods]


def mean_action_field(data, bins: int = 12, arena: float = 0.3) -> dict:
    """The didactic figure's quiver: the mean action of the transitions in each
    ``bins x bins`` cell of the arena (NaN where the data never go)."""
    rows = data.transitions
    xy, a = data.observation[rows - 1, :2], data.action[rows]
    edges = np.linspace(-arena, arena, bins + 1)
    ix = np.clip(np.digitize(xy[:, 0], edges) - 1, 0, bins - 1)
    iy = np.clip(np.digitize(xy[:, 1], edges) - 1, 0, bins - 1)
    count = np.zeros((bins, bins))
    total = np.zeros((bins, bins, 2))
    np.add.at(count, (ix, iy), 1)
    np.add.at(total, (ix, iy), a[:, :2])
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = total / count[..., None]
    centres = (edges[:-1] + edges[1:]) / 2
    return {"x": centres, "y": centres, "u": mean[..., 0], "v": mean[..., 1], "count": count}


def reached(path: np.ndarray, task: str, radius: float | None = None) -> bool:
    """Whether a maze path ends within the target's radius of the task's goal."""
    from ..envs.tasks import MAZE_GOALS

    goal = np.asarray(MAZE_GOALS[task.removeprefix(f"{MAZE}_")])
    # twice the target's radius (0.015, point_mass_maze.xml): the reward there is still 0.1
    radius = 0.03 if radius is None else radius
    return bool(np.linalg.norm(np.asarray(path)[-1] - goal) <= radius)


def didactic_table(did: dict[str, dict], tasks: Sequence[str]) -> pd.DataFrame:
    """Per (method label, goal): best and mean return of the rollouts from the top-left room,
    and how many seeds reach the goal (:func:`reached`)."""
    rows = []
    for m, res in did.items():
        for t in tasks:
            paths, rets = np.asarray(res["paths"][t]), np.asarray(res["path_returns"][t])
            rows.append({"method": METHOD_LABELS[m], "task": t.split("reach_")[-1], "best return": rets.max(),
                         "mean return": rets.mean(), "seeds reaching the goal": sum(reached(p, t) for p in paths),
                         "seeds": len(rets)})
    return pd.DataFrame(rows).set_index(["method", "task"])


# --------------------------------------------------------------------------------------
# D4RL (Q4, Fig. chapter3/d4rl-performance, Table "D4RL experimental results")
# --------------------------------------------------------------------------------------
def d4rl_runs(preset, device: str = "cpu") -> list:
    """One :class:`~.ch03_d4rl.D4RLRun` per (D4RL dataset, method) of the preset
    (``ConservativeConfig.d4rl``; empty: none). CQL trains on the dataset's rewards, the
    zero-shot methods infer the task from them; the conservative variants use the
    thesis's D4RL budget τ."""
    from .ch03_d4rl import D4RLData, D4RLRun, d4rl_config, minari_tag

    cc = preset.conservative
    fb = agent_config(preset)
    gen = dict(zip(("medium_train_steps", "expert_train_steps", "transitions"), cc.d4rl_generate))
    runs = []
    for env, kind in cc.d4rl:
        data = (D4RLData(env, kind, source="generated", **gen) if cc.d4rl_source == "generated"
                else D4RLData(env, kind, source="minari", tag=minari_tag(env, kind)))
        for m in cc.d4rl_methods:
            cfg = agent_config(preset, m)
            runs.append(D4RLRun(method=m, data=data, config=d4rl_config(cfg, m), seeds=tuple(cc.d4rl_seeds),
                                steps=cfg.learning_steps, eval_every=getattr(cfg, "eval_every", fb.eval_every),
                                eval_episodes=getattr(cfg, "eval_episodes", fb.eval_episodes),
                                labels=fb.z_inference_labels, max_episode_steps=cc.max_episode_steps,
                                device=device))
    return runs


def d4rl_tau_runs(preset, device: str = "cpu") -> list:
    """The appendix's D4RL τ sweep: VC-FB on ``d4rl_sweep_data`` at each budget of
    ``d4rl_tau_sweep`` (the rest as :func:`d4rl_runs`; τ = 45 is the main grid's run)."""
    cc = preset.conservative
    if not cc.d4rl_tau_sweep:
        return []
    env, kind = cc.d4rl_sweep_data
    base = d4rl_runs(dataclasses.replace(preset, conservative=dataclasses.replace(
        cc, d4rl=((env, kind),), d4rl_methods=("vcfb",))), device)[0]
    return [dataclasses.replace(base, config=dataclasses.replace(base.config, conservative_budget=float(tau)))
            for tau in cc.d4rl_tau_sweep]


def d4rl_frame(results: dict) -> pd.DataFrame:
    """The D4RL scores (D4RL normalised, at each run's best step) in :func:`scores_frame`'s
    long format: ``domain`` the environment, ``dataset`` the kind."""
    rows = []
    for run, res in results.items():
        best = resolved(res["best_scores"])
        for i, seed in enumerate(res["seeds"]):
            rows.append({"method": run.method, "domain": run.data.env, "dataset": run.data.kind,
                         "size": res["transitions"], "seed": seed, "task": run.data.name, "score": best[i, 0]})
    return pd.DataFrame(rows)


def d4rl_sanity_scores(preset, runs: Sequence, *, evaluations: int = 1, **sweep_kw) -> pd.DataFrame:
    """Uniform-random and zero actions in each D4RL environment of ``runs``, scored like the
    runs (best of ``evaluations`` rounds), one row per seed and D4RL dataset of that
    environment (the actions read no data, so one score serves every dataset)."""
    from .ch03_d4rl import D4RLSanity, d4rl_sanity_run

    cc = preset.conservative
    episodes = agent_config(preset).eval_episodes
    envs = sorted({r.data.env for r in runs})
    specs = [RunSpec(d4rl_sanity_run, D4RLSanity(env, p, tuple(cc.d4rl_seeds), episodes, evaluations,
                                                 cc.max_episode_steps))
             for env in envs for p in ("random", "zero")]
    rows = []
    for spec, res in zip(specs, run_grid(specs, **sweep_kw)):
        for task in sorted({r.data.name for r in runs if r.data.env == spec.config.env}):
            for i, seed in enumerate(res["seeds"]):
                rows.append({"method": f"{spec.config.policy} actions", "domain": spec.config.env,
                             "dataset": "none", "size": None, "seed": seed, "task": task,
                             "score": float(resolved(res["scores"][i][0]))})
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------------------
# Offline finetuning (Appendix "Downstream Finetuning": a negative result)
# --------------------------------------------------------------------------------------
def finetune_runs(preset, sources: dict[tuple[str, str], DataSource], device: str = "cpu") -> list[tuple]:
    """``[(method, target label, "finetuned" | "scratch", run)]``: each method of
    ``finetune_methods`` pre-trained on the domain's RANDOM-sized-``transitions`` set and
    finetuned on RND-100k and on the full RND set, beside the same method trained from
    scratch on each for the same number of steps (``finetune_steps``; None: the
    preset's learning steps, so the scratch RND-100k run is the main grid's)."""
    from .ch03_finetune import FinetuneRun

    cc = preset.conservative
    rows = []
    for m in cc.finetune_methods:
        [pre] = make_runs(preset, m, sources[(cc.finetune_domain, "random")], transitions=cc.transitions,
                          device=device)
        for label, size in (("RND-100k", cc.transitions), ("RND full", None)):
            [scratch] = make_runs(preset, m, sources[(cc.finetune_domain, "rnd")], transitions=size, device=device)
            if cc.finetune_steps is not None:
                scratch = dataclasses.replace(scratch, steps=cc.finetune_steps)
            rows.append((m, label, "finetuned", FinetuneRun(pre, scratch)))
            rows.append((m, label, "scratch", scratch))
    return rows


def online_finetune_runs(preset, sources: dict[tuple[str, str], DataSource], device: str = "cpu") -> list:
    """One :class:`~.ch03_finetune.OnlineFinetuneRun` per ``finetune_methods`` (pre-trained
    on the domain's RANDOM-``transitions`` set, deployed on ``online_task``); none when
    ``online_steps`` is 0."""
    from .ch03_finetune import OnlineFinetuneRun

    cc = preset.conservative
    if not cc.online_steps:
        return []
    out = []
    for m in cc.finetune_methods:
        [pre] = make_runs(preset, m, sources[(cc.finetune_domain, "random")], transitions=cc.transitions,
                          device=device, tasks=(cc.online_task,))
        out.append(OnlineFinetuneRun(pre, cc.online_steps, cc.online_eval_every))
    return out


def online_improvement(results: dict) -> dict[str, tuple[float, float, float]]:
    """Per method: P(score at the last online evaluation > the pre-trained score) with its
    95% CI over seeds (the thesis: never above the pre-trained performance)."""
    out = {}
    for run, res in results.items():
        last = resolved(res["scores"])[-1]
        init = resolved(res["init_scores"])
        out[run.pretrain.method] = stats.poi_interval(last, init, rng=0)
    return out


def finetune_curves(rows: Sequence[tuple], results: dict) -> pd.DataFrame:
    """Learning curves of the finetuning experiment: one row per (method, target, kind,
    step, seed, task); the finetuned runs' pre-trained scores appear at step 0."""
    out = []
    for m, target, kind, run in rows:
        res = results[run]
        steps, scores = list(res["eval_steps"]), resolved(res["scores"])
        if kind == "finetuned":
            steps, scores = [0, *steps], np.concatenate([resolved(res["init_scores"])[None], scores])
        for k, step in enumerate(steps):
            for i, seed in enumerate(res["seeds"]):
                for j, task in enumerate(res["tasks"]):
                    out.append({"method": m, "target": target, "kind": kind, "step": step, "seed": seed,
                                "task": task, "score": scores[k, i, j]})
    return pd.DataFrame(out)


def finetune_speed(curves: pd.DataFrame) -> dict[tuple[str, str], tuple[float, float, float]]:
    """Per (method, target): P(finetuned > scratch) with its 95% CI over seeds x tasks,
    each run scored by the mean of its task scores over the shared evaluation steps (the
    area under its learning curve: how fast it learns, not only where it ends)."""
    shared = curves[curves["step"] > 0]
    out = {}
    for (m, target), g in shared.groupby(["method", "target"], sort=False):
        auc = (g.groupby(["kind", "seed", "task"])["score"].mean().reset_index()
               .rename(columns={"kind": "method"}).assign(domain="-", dataset=target, size=0))
        out[(m, target)] = compare(auc, "finetuned", "scratch")
    return out
