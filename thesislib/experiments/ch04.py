"""Chapter 4, "Zero-Shot RL Under Partial Observability": the run grid, tidy results, tables.

What is trained is fixed by the preset's :class:`~thesislib.presets.PartialObservabilityConfig`:

* ``states`` -- every method of ``methods`` on every (domain, observation view) of
  ``domains`` x ``observations`` (Fig. chapter4/pomdp-states, Table "partially observed
  states"), beside the oracle: FB on the fully observed MDP;
* ``failure`` -- memory-free FB on ``failure_observation`` ``failure_domain`` with the
  partial view routed to all networks, to F and π only (state misidentification) or to B
  only (task misidentification) (Fig. chapter4/bfm-failure-mode);
* ``dynamics`` -- the methods trained on the RND collections at mass/damping
  ``dynamics_train`` (concatenated) and tested at ``dynamics_test`` (x1.0 interpolates,
  x2.0 extrapolates); the oracle of a test scale is FB trained at that scale
  (Fig. chapter4/generalisation);
* ``memory`` -- FB-M with each of ``memory_models`` (equal hidden-state size
  ``memory_state_size``) and memory in ``memory_routes`` (Fig. chapter4/memory-models);
* ``context_f`` / ``context_b`` -- FB-M's context length L for F/π (B memory-free) and for
  B (F/π memory-free) (Appendix C, "Context Lengths");
* ``pomdp`` -- FB on noisy walker at σ and flickering walker at p from ``pomdp_sweep``
  (Appendix A, "POMDPs").

Runs shared between experiments (FB on flickering walker is in ``states`` and, routed
to all, in ``failure``) have one config and so one cached result. Aggregation, verdicts
and sanity tables reuse :mod:`.ch03`'s helpers (IQM with stratified-bootstrap CIs,
P(improvement) rules).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import scipy.stats

from ..analysis import not_worse  # noqa: F401  (a rule of this chapter's claims, re-exported)
from ..results import RunStore
from ..sweep import RunSpec, run_grid
from ..training import domain_tasks
from . import ch03 as X3
from .ch03 import DOMAIN_LABELS, MAX_SCORE, better, claim, poi_text, similar, thesis_value  # noqa: F401
from ..data.dynamics_collection import DynamicsCollection, collect_dynamics
from .ch04_runs import DataPart, POMDPRun, pomdp_run


@dataclass(frozen=True)
class PartialObservabilityConfig:
    """What the Chapter 4 notebook trains, at a preset's size (Chapter 4 "Experiments";
    Appendix A "POMDPs"; Appendix C "FB with memory", "Context Lengths").

    The thesis's protocol: RND datasets of walker, cheetah and quadruped; noisy (σ = 0.2)
    and flickering (p = 0.2) observations; FB, HILP, FB-stack, FB-M (GRU) and the oracle
    (FB on the fully observed MDP); changed dynamics trained at mass/damping x{0.5, 1.5}
    and tested at x{1.0, 2.0}; 5 seeds, 1M learning steps, evaluation every 20k steps.
    """

    domains: tuple[str, ...] = ("walker", "cheetah", "quadruped")
    """Domains of Fig. chapter4/pomdp-states."""
    observations: tuple[str, ...] = ("noisy", "flickering")
    methods: tuple[str, ...] = ("fb", "hilp", "fb_stack", "fbm")
    """Trained on the partially observed data; ``oracle`` is added on the fully observed MDP."""
    algo: str = "rnd"
    transitions: int | None = None
    """None: the whole RND dataset (the thesis takes ExORL's); an int sub-samples it (seed 42)."""
    noise_std: float = 0.2
    """σ of the noisy observations (a standard deviation, SPEC)."""
    flicker_prob: float = 0.2
    dynamics_domains: tuple[str, ...] = ("walker", "cheetah", "quadruped")
    """Domains of Fig. chapter4/generalisation (changed dynamics)."""
    dynamics_train: tuple[float, ...] = (0.5, 1.5)
    """Mass and damping scales the RND datasets are collected at (by the package)."""
    dynamics_test: tuple[float, ...] = (1.0, 2.0)
    """Test scales: 1.0 interpolates, 2.0 extrapolates."""
    dynamics_episodes: int = 2_500
    """RND episodes collected per training scale (counted in the chapter's time budget): the
    reference code's 5,000 in all, 2,500 per scale, the data the thesis's numbers came from."""
    failure_domain: str = "walker"
    failure_observation: str = "noisy"
    """Fig. chapter4/bfm-failure-mode: the thesis's caption, "observations are created by
    adding Gaussian noise"; its memory-model section calls the same three views
    "flickering", which ``memory_observation`` keeps."""
    memory_models: tuple[str, ...] = ("gru", "transformer", "s4d")
    memory_routes: tuple[str, ...] = ("b_only", "f_pi_only", "all")
    memory_observation: str = "flickering"
    """Fig. chapter4/memory-models: walker flickering, memory in B only / F and π only / all."""
    memory_state_size: int | None = 32 ** 2
    """Equal hidden-state size of the memory-model comparison (the thesis: 32² = 1024)."""
    memory_gru_state_size: bool = False
    """False: the comparison's GRU is the main FB-M's (``gru_hidden``, 512 in the
    thesis's table and the reference code, which made the figure), so those runs are shared;
    True: the GRU too is ``memory_state_size`` wide (the thesis's text, 32² = 1024)."""
    context_sweep: tuple[int, ...] = (2, 4, 8, 16, 32)
    """Appendix Fig. context sweep: L for F/π (B memory-free on states) and for B (F/π on
    states); empty: not run."""
    context_observations: tuple[str, ...] = ("noisy", "flickering")
    """Walker views of the context sweep (the thesis's figure: noisy (a, c), flickering (b, d))."""
    pomdp_sweep: tuple[float, ...] = (0.05, 0.1, 0.2)
    """Appendix Fig. POMDP hyperparameters: σ and p swept for FB on walker; empty: not run."""
    fb: FBConfig | None = None
    """FB-family config of every Chapter 4 run; None: the preset's ``fb``."""
    max_episode_steps: int | None = None
    """Cut evaluation episodes short (smoke only)."""
    workers: int = 2
    """Training runs computed at once by the notebook's local executor."""

    def __post_init__(self):
        if not self.domains or not self.observations or not self.methods:
            raise ValueError("Chapter 4 needs at least one domain, observation kind and method")
        if self.noise_std < 0 or not 0 <= self.flicker_prob <= 1:
            raise ValueError("noise_std must be >= 0 and flicker_prob in [0, 1]")
        if any(L < 1 for L in self.context_sweep):
            raise ValueError("context lengths must be >= 1")

METHOD_LABELS = {"fb": "FB", "hilp": "HILP", "fb_stack": "FB-stack", "fbm": "FB-M", "oracle": "oracle",
                 "fbm_gru": "FB-M (GRU)", "fbm_transformer": "FB-M (transformer)", "fbm_s4d": "FB-M (S4d)",
                 "random actions": "random actions", "zero actions": "zero actions"}
ROUTE_LABELS = {"all": "all", "f_pi_only": "F and π only", "b_only": "B only"}
#: the thesis's reference rows name the routes so (thesis_reported.csv, Fig. chapter4/memory-models)
ROUTE_REFERENCE = {"all": "memory_in_all", "f_pi_only": "memory_in_F_and_pi_only", "b_only": "memory_in_B_only"}
EXPERIMENTS = ("states", "failure", "dynamics", "memory", "context_f", "context_b", "pomdp")


#: the strata of this chapter's scores frames (with the task): the domain, the *setting*
#: (the observation view, or ``x<scale>`` for the changed dynamics) and the *variant* (the
#: memory route, or the swept value of the appendix sweeps)
STRATA: tuple[str, ...] = ("domain", "setting", "variant")


def label(method: str) -> str:
    return METHOD_LABELS.get(method, method)


def compare(scores: pd.DataFrame, x: str, y: str, **kw) -> tuple[float, float, float]:
    """:func:`.ch03.compare` over this chapter's :data:`STRATA`."""
    return X3.compare(scores, x, y, strata=STRATA, **kw)


def iqm_table(scores: pd.DataFrame, methods: Sequence[str], **kw) -> pd.DataFrame:
    """:func:`.ch03.iqm_table` over this chapter's :data:`STRATA`."""
    return X3.iqm_table(scores, methods, strata=STRATA, **kw)


def fb_config(preset):
    """The FB-family config of every Chapter 4 run: the grid's own where it sets one, else the preset's."""
    return preset.partial.fb or preset.fb


# --------------------------------------------------------------------------------------
# Datasets: standard RND (a download or Chapter 3's base collection) and changed dynamics
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Source:
    """One dataset of the chapter: ``scale`` 1.0 is the standard dynamics."""

    domain: str
    scale: float
    part: DataPart
    transitions: int
    collected: bool


def needed(preset) -> tuple[list[str], list[tuple[str, float]]]:
    """(domains whose standard RND data are read, (domain, scale) changed-dynamics sets)."""
    pc = preset.partial
    standard = set(pc.domains) | {pc.failure_domain}
    if pc.memory_models or pc.context_sweep or pc.pomdp_sweep:
        standard.add("walker")
    changed = set()
    for d in pc.dynamics_domains:
        changed |= {(d, float(s)) for s in pc.dynamics_train if s != 1.0}
        changed |= {(d, float(s)) for s in pc.dynamics_test if s != 1.0}
        if 1.0 in pc.dynamics_test or 1.0 in pc.dynamics_train:
            standard.add(d)
    return sorted(standard), sorted(changed)


def dynamics_collections(preset, keys: Iterable[tuple[str, float]]) -> dict[tuple[str, float], DynamicsCollection]:
    pc, ds = preset.partial, preset.datasets
    return {(d, s): DynamicsCollection(d, pc.algo, pc.dynamics_episodes, float(s), **ds.explore_fields())
            for d, s in keys}


def data_sources(preset, store: RunStore | str | os.PathLike, *, exorl_root: str | os.PathLike | None = None,
                 **sweep_kw) -> dict[tuple[str, float], Source]:
    """Every dataset the grid reads: the standard RND sets from ``exorl_root`` (default
    ``$THESISLIB_EXORL_ROOT``) where it holds them, else Chapter 3's base collections (the
    same cached runs, :func:`~thesislib.data.base_collection.collect_base`); the
    changed-dynamics sets always collected by the package (:func:`collect_dynamics`)."""
    from ..data import exorl
    from ..data.base_collection import collect_base, count_transitions

    store = store if isinstance(store, RunStore) else RunStore(store)
    exorl_root = exorl_root or os.environ.get(exorl.ROOT_ENV)
    pc = preset.partial
    standard, changed = needed(preset)
    out, todo = {}, []
    for d in standard:
        folder = Path(exorl_root) / d / pc.algo / "buffer" if exorl_root else None
        if folder is not None and folder.is_dir() and any(folder.glob("*.npz")):
            files = exorl.episode_files(exorl_root, d, pc.algo)
            root = str(Path(exorl_root).resolve())
            out[(d, 1.0)] = Source(d, 1.0, DataPart(pc.algo, root, "exorl"), count_transitions(files), False)
        else:
            todo.append(d)
    base = X3.base_collections(preset, [(d, pc.algo) for d in todo])
    dyn = dynamics_collections(preset, changed)
    specs = [RunSpec(collect_base, base[(d, pc.algo)]) for d in todo] + [RunSpec(collect_dynamics, dyn[k])
                                                                        for k in changed]
    # a collector is single-threaded (load 1.0 measured), so the notebook's pool runs
    # collections side by side (``executor``; serial when none is given)
    results = run_grid(specs, store=store, **({"executor": "serial"} | sweep_kw))
    for spec, res in zip(specs, results):
        run_dir = store.run_dir(spec.fn, spec.config)
        cfg = spec.config
        scale = float(getattr(cfg, "dynamics_scale", 1.0))
        algo = cfg.folder_algo if isinstance(cfg, DynamicsCollection) else cfg.algo
        out[(cfg.domain, scale)] = Source(cfg.domain, scale, DataPart(algo, str(run_dir / "exorl"),
                                                                      f"collected:{run_dir.name}"),
                                          int(res["transitions"]), True)
    return out


def sources_frame(sources: dict[tuple[str, float], Source]) -> pd.DataFrame:
    return pd.DataFrame([{"domain": DOMAIN_LABELS.get(d, d), "dynamics": f"x{s:g}", "dataset": src.part.algo,
                          "source": "collected here" if src.collected else "ExORL download",
                          "transitions": src.transitions} for (d, s), src in sorted(sources.items())])


# --------------------------------------------------------------------------------------
# The run grid
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Row:
    """One run's place in an experiment: what the tidy frames and figures group by."""

    experiment: str
    method: str
    """The label in this experiment (``fbm_gru`` in the memory study)."""
    domain: str
    observation: str
    route: str = "all"
    value: float | None = None
    """A swept value: σ / p (pomdp), L (context), the dynamics scale trained at."""


@dataclass
class Grid:
    runs: dict[str, list[tuple[Row, POMDPRun]]]

    def unique(self) -> list[POMDPRun]:
        seen: dict[POMDPRun, None] = {}
        for rows in self.runs.values():
            for _, run in rows:
                seen.setdefault(run, None)
        return list(seen)


def make_run(preset, method: str, domain: str, parts: Sequence[Source], *, observation: str = "full",
             route: str = "all", device: str = "cpu", **changes) -> POMDPRun:
    """The POMDPRun of one method (``changes``: the view's σ/p, the test scales, or FBConfig
    fields under ``config_changes``)."""
    pc, cfg = preset.partial, fb_config(preset)
    config_changes = changes.pop("config_changes", {})
    if config_changes:
        cfg = dataclasses.replace(cfg, **config_changes)
    n = None if pc.transitions is None or pc.transitions >= sum(p.transitions for p in parts) else pc.transitions
    kw = dict(noise_std=pc.noise_std, flicker_prob=pc.flicker_prob) | changes
    return POMDPRun(method=method, domain=domain, parts=tuple(p.part for p in parts), config=cfg,
                    observation=observation, route=route, seeds=tuple(preset.seeds), tasks=domain_tasks(domain),
                    transitions=n, steps=cfg.learning_steps, eval_every=cfg.eval_every,
                    eval_episodes=cfg.eval_episodes, labels=cfg.z_inference_labels,
                    max_episode_steps=pc.max_episode_steps, device=device, **kw)


def memory_changes(cfg, model: str, state_size: int | None, gru_at_state_size: bool = True) -> dict:
    """The FBConfig fields of FB-M with ``model`` at hidden-state size ``state_size``; none
    where ``fbm`` already builds that (a GRU whose width is ``state_size``), so the run is
    shared with the partially observed states grid's FB-M. ``gru_at_state_size=False``
    leaves the GRU at the main FB-M's width (``PartialObservabilityConfig.memory_gru_state_size``)."""
    changes = {}
    is_gru = model == "gru" and getattr(cfg, "memory", "gru") in ("none", "gru")
    if not is_gru:
        changes["memory"] = model
    if is_gru and not gru_at_state_size:
        return changes
    builds = getattr(cfg, "memory_state_size", None)
    if builds is None and model == "gru":  # the GRU's state is its width (memory.encoder_for)
        builds = int(cfg.gru_hidden)
    if state_size is not None and state_size != builds:
        changes["memory_state_size"] = state_size
    return changes


def build_grid(preset, sources: dict[tuple[str, float], Source], device: str = "cpu") -> Grid:
    pc = preset.partial
    runs: dict[str, list] = {e: [] for e in EXPERIMENTS}

    def add(row: Row, run: POMDPRun):
        runs[row.experiment].append((row, run))

    std = {d: sources[(d, 1.0)] for d, s in sources if s == 1.0}
    for domain in pc.domains:
        add(Row("states", "oracle", domain, "full"), make_run(preset, "oracle", domain, [std[domain]], device=device))
        for obs in pc.observations:
            for m in pc.methods:
                add(Row("states", m, domain, obs), make_run(preset, m, domain, [std[domain]], observation=obs,
                                                            device=device))
    d, obs = pc.failure_domain, pc.failure_observation
    for route in ("all", "f_pi_only", "b_only"):
        add(Row("failure", "fb", d, obs, route), make_run(preset, "fb", d, [std[d]], observation=obs, route=route,
                                                          device=device))
    for domain in pc.dynamics_domains:
        train = [sources[(domain, float(s))] for s in pc.dynamics_train]
        tests = tuple(float(s) for s in pc.dynamics_test)
        for m in pc.methods:
            add(Row("dynamics", m, domain, "full"), make_run(preset, m, domain, train, test_scales=tests,
                                                             device=device))
        for s in tests:  # the oracle of a test scale: FB trained on data of that scale (x1.0: the MDP's oracle)
            add(Row("dynamics", "oracle", domain, "full", value=s),
                make_run(preset, "oracle", domain, [sources[(domain, s)]], test_scales=() if s == 1.0 else (s,),
                         device=device))
    mem_obs = pc.memory_observation
    for route in pc.memory_routes if pc.memory_models else ():
        add(Row("memory", "fb", "walker", mem_obs, route),
            make_run(preset, "fb", "walker", [std["walker"]], observation=mem_obs, route=route, device=device))
        for model in pc.memory_models:
            add(Row("memory", f"fbm_{model}", "walker", mem_obs, route),
                make_run(preset, "fbm", "walker", [std["walker"]], observation=mem_obs, route=route, device=device,
                         config_changes=memory_changes(fb_config(preset), model, pc.memory_state_size,
                                                       pc.memory_gru_state_size)))
    for obs in pc.context_observations if pc.context_sweep else ():
        for L in pc.context_sweep:
            add(Row("context_f", "fbm", "walker", obs, "f_pi_only", float(L)),
                make_run(preset, "fbm", "walker", [std["walker"]], observation=obs, route="f_pi_only",
                         device=device, config_changes={"context_length": int(L)}))
            add(Row("context_b", "fbm", "walker", obs, "b_only", float(L)),
                make_run(preset, "fbm", "walker", [std["walker"]], observation=obs, route="b_only",
                         device=device, config_changes={"context_length_backward": int(L)}))
    for v in pc.pomdp_sweep:
        add(Row("pomdp", "fb", "walker", "noisy", value=float(v)),
            make_run(preset, "fb", "walker", [std["walker"]], observation="noisy", noise_std=float(v), device=device))
        add(Row("pomdp", "fb", "walker", "flickering", value=float(v)),
            make_run(preset, "fb", "walker", [std["walker"]], observation="flickering", flicker_prob=float(v),
                     device=device))
    return Grid(runs)


def run_all(preset, sources, *, device: str = "cpu", **sweep_kw) -> tuple[Grid, dict[POMDPRun, dict]]:
    """Train (or load) every run of the grid; returns the grid and ``{run: result}``."""
    grid = build_grid(preset, sources, device)
    unique = grid.unique()
    results = run_grid([RunSpec(pomdp_run, r) for r in unique], **sweep_kw)
    return grid, dict(zip(unique, results))


# --------------------------------------------------------------------------------------
# Tidy frames (in :mod:`.ch03`'s long format, so its IQM / P(improvement) helpers apply)
# --------------------------------------------------------------------------------------
def scores_frame(grid: Grid, results: dict[POMDPRun, dict], experiment: str) -> pd.DataFrame:
    """One row per (method, domain, observation, route, value, test scale, seed, task):
    the task's score at the run's best step for that test scale (the thesis's protocol).

    ``setting`` is the observation view (``x<scale>`` for the changed dynamics) and
    ``variant`` the route or swept value: with the domain, the frame's :data:`STRATA`."""
    rows = []
    for row, run in grid.runs[experiment]:
        res = results[run]
        for s in res["scales"]:
            best = np.asarray(res["best_scores"][s], float)
            scale = None if s == "None" else float(s)
            if scale is not None:
                setting = f"x{scale:g}"
            else:  # standard dynamics: x1.0 in the dynamics study
                setting = f"x{row.value:g}" if experiment == "dynamics" else row.observation
            variant = row.value if experiment in ("context_f", "context_b", "pomdp") else row.route
            for i, seed in enumerate(res["seeds"]):
                for j, task in enumerate(res["tasks"]):
                    rows.append({"method": row.method, "domain": row.domain, "observation": row.observation,
                                 "route": row.route, "value": row.value, "scale": scale, "setting": setting,
                                 "variant": variant, "seed": seed, "task": task, "score": best[i, j]})
    return pd.DataFrame(rows)


def curves_frame(grid: Grid, results: dict[POMDPRun, dict], experiment: str) -> pd.DataFrame:
    """Learning curves: one row per (method, domain, setting, variant = route, step, seed, task)."""
    rows = []
    for row, run in grid.runs[experiment]:
        res = results[run]
        for s in res["scales"]:
            scores = np.asarray(res["scores"][s], float)
            if s != "None":
                setting = f"x{float(s):g}"
            else:
                setting = f"x{row.value:g}" if experiment == "dynamics" else row.observation
            for k, step in enumerate(res["eval_steps"]):
                for i, seed in enumerate(res["seeds"]):
                    for j, task in enumerate(res["tasks"]):
                        rows.append({"method": row.method, "domain": row.domain, "setting": setting,
                                     "variant": row.route, "step": step, "seed": seed, "task": task,
                                     "score": scores[k, i, j]})
    return pd.DataFrame(rows)


def states_table(scores: pd.DataFrame, methods: Sequence[str]) -> pd.DataFrame:
    """Fig. chapter4/pomdp-states: per (domain, observation) each method's IQM (95% CI)
    divided by the domain's oracle IQM (FB on the MDP), with the raw IQM and the standard
    deviation over seeds of the all-task IQM (the thesis's table reports std)."""
    oracle = iqm_table(scores[scores["method"] == "oracle"], ["oracle"], by=["domain"]).set_index("domain")["IQM"]
    partial = scores[scores["method"] != "oracle"]
    t = iqm_table(partial, [m for m in methods if m != "oracle"], by=["domain", "setting"])
    per_seed = (partial.groupby(["domain", "setting", "method", "seed"])["score"]
                .agg(lambda s: float(scipy.stats.trim_mean(s, 0.25)))
                .groupby(["domain", "setting", "method"]).std(ddof=0))
    t["std"] = [per_seed.get((d, o, m), np.nan) for d, o, m in zip(t["domain"], t["setting"], t["method"])]
    t["oracle IQM"] = t["domain"].map(oracle)
    for c in ("IQM", "low", "high"):
        t[f"{c} / oracle"] = np.where(t["oracle IQM"] > 0, t[c] / t["oracle IQM"], np.nan)
    return t


def dynamics_table(scores: pd.DataFrame, methods: Sequence[str]) -> pd.DataFrame:
    """Fig. chapter4/generalisation: per (domain, test scale) each method's IQM (95% CI)
    and its ratio to the oracle of that scale."""
    t = iqm_table(scores, list(methods), by=["domain", "setting"])
    oracle = t[t["method"] == "oracle"].set_index(["domain", "setting"])["IQM"]
    t["oracle IQM"] = [oracle.get((d, s), np.nan) for d, s in zip(t["domain"], t["setting"])]
    t["IQM / oracle"] = np.where(t["oracle IQM"] > 0, t["IQM"] / t["oracle IQM"], np.nan)
    return t


def sweep_table(scores: pd.DataFrame) -> pd.DataFrame:
    """IQM (95% CI) per swept value (and observation view): the appendix sweeps."""
    return iqm_table(scores, sorted(set(scores["method"])), by=["observation", "value"])


# --------------------------------------------------------------------------------------
# Sanity baselines (Chapter 3's run function, at Chapter 4's evaluation sizes)
# --------------------------------------------------------------------------------------
def sanity_scores(preset, domains: Iterable[str], *, evaluations: int = 1, **sweep_kw) -> pd.DataFrame:
    """Uniform-random and zero-action scores per domain (standard dynamics; the actions
    read no observation, so one score serves every view), ``dataset`` = "none". Like a
    learnt run, which is scored at the best of its evaluation steps, a baseline is scored at
    the best of ``evaluations`` rounds of rollouts (pass the runs' number of evaluations)."""
    return X3.baseline_scores(domains, preset.seeds, fb_config(preset).eval_episodes, preset.partial.max_episode_steps,
                              evaluations=evaluations, **sweep_kw)


def sanity_table(scores: pd.DataFrame, sanity: pd.DataFrame, methods: Sequence[str]) -> pd.DataFrame:
    """:func:`.ch03.sanity_table` per domain over its settings (pass one variant per
    setting: the baselines' tasks are matched on (setting, task))."""
    t = X3.sanity_table(scores, sanity, methods, setting="setting")
    return t.rename(index=lambda m: label(m) if m in METHOD_LABELS else m, level="method")


def with_oracle(scores: pd.DataFrame, oracle: pd.DataFrame) -> pd.DataFrame:
    """``scores`` plus the oracle's rows copied into each of their (domain, setting)
    strata, so that P(method > oracle) compares the same tasks."""
    parts = [scores]
    for (domain, setting), _ in scores.groupby(["domain", "setting"]):
        o = oracle[oracle["domain"] == domain]
        parts.append(o.assign(setting=setting, variant=scores["variant"].iloc[0]))
    return pd.concat(parts, ignore_index=True)


# --------------------------------------------------------------------------------------
# Claim rules beyond "A > B"
# --------------------------------------------------------------------------------------
def below_fraction_of(table: pd.DataFrame, method: str, fraction: float = 0.5) -> pd.Series:
    """Per (domain, observation) setting of :func:`states_table`: whether the upper end of
    ``method``'s 95% CI of IQM lies below ``fraction`` x the oracle's IQM."""
    t = table[table["method"] == method].set_index(["domain", "setting"])
    return t["high / oracle"] < fraction


def collapsed(scores: pd.DataFrame, sanity: pd.DataFrame, method: str, domain: str = "walker") -> bool:
    """Training "collapses": ``method`` does not beat uniform-random actions, i.e. the 95%
    CI of P(method > random actions) does not lie above 1/2."""
    t = X3.sanity_table(scores[scores["method"] == method], sanity[sanity["domain"] == domain], [method],
                        setting="setting")
    return not bool(t.xs("random actions", level="baseline")["beats"].all())


def failure_modes(failure: pd.DataFrame, oracle: pd.DataFrame) -> tuple[bool, list[str]]:
    """The rule of "both failure modes hurt": for each routing of the partial view (all
    networks, F and π only, B only), whether the 95% CI of P(oracle > FB) lies above 1/2,
    and the evidence per routing (``oracle``: the oracle's rows on the failure domain)."""
    hold, parts = True, []
    for route in ("all", "f_pi_only", "b_only"):
        poi = compare(with_oracle(failure[failure["variant"] == route], oracle), "oracle", "fb")
        hold &= better(poi)
        parts.append(f"{ROUTE_LABELS[route]}: P(oracle > FB) {poi_text(poi)}")
    return hold, parts


def sanity_failures(scores: pd.DataFrame, sanity: pd.DataFrame, methods: Sequence[str]) -> list[str]:
    """The labels of ``methods`` that fail the sanity check somewhere in ``scores``: in some
    (domain, setting) stratum the 95% CI of P(method > uniform-random actions) or of
    P(method > zero actions) does not lie above 1/2 (the baselines are scored at standard
    dynamics, so pass the x1.0 rows of a changed-dynamics frame). Chapter 3's check per
    (domain, setting), with this chapter's labels."""
    return X3.sanity_failures(scores, sanity, methods, by=("domain", "setting"), label=label)
