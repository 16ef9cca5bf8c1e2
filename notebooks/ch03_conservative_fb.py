# %% [markdown]
# # Chapter 3 — Zero-shot RL from low-quality data: conservative forward-backward representations
#
# Chapter 3 of *On Zero-Shot Reinforcement Learning* asks what happens to zero-shot RL
# methods when the pre-training data are small or of low quality, and proposes two
# conservative variants of forward-backward representations (FB):
#
# * **VC-FB** (value-conservative, Eq. VC-FB loss): CQL's penalty on $F(s,a,z)^\top z$, for
#   every task vector $z$ at once;
# * **MC-FB** (measure-conservative, Eq. MC-FB loss): the same penalty on the successor
#   measure $F(s,a,z)^\top B(s_+)$;
# * **DVC-FB** (the directed variant of the appendix table): VC-FB with $z = B(s_g)$ of
#   dataset goal states.
#
# The notebook trains them beside FB and the baselines on ExORL-style datasets, and
# regenerates the chapter's figures and tables: the overestimation figure, the didactic
# example, aggregate and per-dataset performance (normalised to CQL), performance vs
# dataset size, the full-dataset table, the DVC-FB table and the learning curves. Each
# headline claim gets a verdict computed from this run's own numbers with the rule
# stated; a claim that fails at this preset is reported as failing.
#
# **Protocol** (Chapter 3, "Evaluation Protocol"): at every evaluation step each task is
# rolled out $R$ times and scored by the IQM of the returns; a run's task scores are those
# of the step where its seed-averaged all-task IQM is highest; aggregates are IQMs over
# seeds × tasks with 95% stratified-bootstrap CIs (rliable's protocol, `thesislib.stats`).
# Every "A > B" verdict is decided by the probability of improvement $P(A > B)$: the claim
# holds when its 95% CI lies above ½.

# %% tags=["parameters"]
PRESET = "default"
DEVICE = "auto"
EXECUTOR = "local"
EXECUTOR_OPTIONS = {}  # submitit options (the --slurm-* flags of regenerate) for EXECUTOR "submitit"
OUT_DIR = None  # None: _build/direct/<preset>/chNN/; regenerate --preset default: figures/chNN/
RESULTS_DIR = None  # None: $THESISLIB_RESULTS, else results/ (relative paths: from the repo root)
PROGRESS = True

# %%
import time

import numpy as np
import pandas as pd
from IPython.display import display

from thesislib.data.coverage import coverage_figure
from thesislib.experiments import ch03 as X
from thesislib.experiments import ch03_figures as FIG
from thesislib.plotting import set_style
from thesislib.presets import get_preset
from thesislib.reference import thesis_reported
from thesislib.regenerate import notebook_paths
from thesislib.report import Report
from thesislib.results import RunStore
from thesislib.sweep import make_executor
from thesislib.utils import resolve_device

t_start = time.perf_counter()
preset = get_preset(PRESET)
cc = preset.conservative
fb_cfg = cc.fb or preset.fb
device = resolve_device(DEVICE, EXECUTOR)
OUT_DIR, RESULTS_DIR = notebook_paths(3, PRESET, OUT_DIR, RESULTS_DIR)
store = RunStore(RESULTS_DIR)
pool = make_executor(EXECUTOR, folder=RESULTS_DIR / "submitit", max_workers=cc.workers, **EXECUTOR_OPTIONS)
sweep = dict(executor=pool, store=store, progress=PROGRESS)
report = Report(OUT_DIR, chapter=3, preset=PRESET)
set_style()
L = X.METHOD_LABELS
thesis = thesis_reported(chapter=3)
poi_text = X.poi_text
print(f"preset {preset.name!r}: seeds {preset.seeds}; device {device}; "
      f"{fb_cfg.learning_steps:,} learning steps, batch {fb_cfg.batch_size}, F/B widths "
      f"{fb_cfg.forward_hidden}/{fb_cfg.backward_hidden}, d = {fb_cfg.d} (maze {fb_cfg.d_maze}), "
      f"R = {fb_cfg.eval_episodes} rollouts per task every {fb_cfg.eval_every:,} steps")
print(f"writing to {OUT_DIR}; results cache {RESULTS_DIR}")

# %% [markdown]
# ## 1. Datasets
#
# The thesis trains on ExORL's RND, DIAYN and RANDOM datasets, sub-sampled uniformly to
# 100k transitions with a fixed seed (Appendix B). With an ExORL download under
# `$THESISLIB_EXORL_ROOT` the notebook uses it; otherwise it collects one long **base
# collection** per (domain, dataset) with the package's lock-step RND/DIAYN collector and
# sub-samples the 100k sets from it, as ExORL's 100k sets keep a long exploration run's
# coverage. The base collections are cached runs (re-collected only when the collector's
# code or config changes) and are shared with Chapter 4.

# %%
sources = X.data_sources(preset, store, executor=pool, progress=PROGRESS)
src_table = X.sources_frame(sources, store, preset)
display(src_table)
for (domain, algo), s in sources.items():
    print(f"{domain}/{algo}: {'ExORL download' if not s.collected else 'collected by the package'} "
          f"({s.transitions:,} transitions)")
    report.value(f"data.{domain}.{algo}.transitions", s.transitions)
report.table(src_table.set_index(["domain", "dataset"]), "datasets",
             caption="Datasets of this run: source and size (transitions)")

# %% [markdown]
# **Coverage** (the thesis's appendix heat map): the maze's state visitation for the base
# collections and their 100k sub-samples. A goal in a room the data never enter cannot be
# learnt by any method, so the number of rooms reached is a property of the data, not of
# the agents. The last column says how much of the data piles up in a few places (the
# share of states in the 10 most-visited of 100 x 100 cells; states spread uniformly over
# the arena: ~0.002, the package's full-coverage uniform-action maze data: 0.015): an
# explorer that holds the point mass against a wall fills the data with copies of one
# state, over which FB's B cannot be orthonormal, and FB's values then diverge whatever
# the actions (docs/ch03.md, "why FB diverged").

# %%
cover = X.coverage_sets(sources, cc.transitions)
coverage_table = X.coverage_table(cover)
for name, row in coverage_table.iterrows():
    report.value(f"coverage.{name}", row["cells visited (30x30)"], note=f"rooms reached: {row['rooms reached']}")
    report.value(f"concentration.{name}", row["share in the 10 most-visited cells (100x100)"],
                 note="share of the states in the 10 most-visited of 100 x 100 cells")
display(coverage_table)
report.table(coverage_table, "maze_coverage", caption="Maze state coverage of the base collections and 100k sets")
report.figure(coverage_figure(cover), "maze_coverage")

# %% [markdown]
# ## 2. Training every run
#
# One cached run per (method, domain, dataset, size): the main results on the
# 100k-style sub-samples, the full base collections, the RND size sweep and FB on the
# maze at several sizes of RND and RANDOM (runs shared between experiments are trained
# once). CQL and TD3 are single-task: one agent per task, trained on that task's
# relabelled rewards. Beside them, two **sanity baselines** scored with the same
# protocol: uniform-random actions and all-zero actions. A learnt agent that does not beat
# them has learnt nothing, and a claim that compares methods of which one fails this
# check on the settings it pools is reported as *not decided* (it does not hold), with
# what the comparison alone would say in its evidence. A learnt run is scored at the best
# of its evaluation steps, so each baseline is scored at the best of as many rounds of
# rollouts, chosen by the same rule.

# %%
grid, results = X.run_all(preset, sources, device=device, desc="Chapter 3 runs", **sweep)
domains = sorted({d for d, _, _ in cc.settings})
evaluations = max(len(r["eval_steps"]) for r in results.values())
sanity = X.sanity_scores(preset, domains, evaluations=evaluations, desc="sanity baselines", **sweep)


def broken(frame, *compared):
    """The compared methods that fail the sanity check on ``frame``'s settings: a claim that
    compares them is not decided (X.claim's ``broken``)."""
    return X.sanity_failures(frame, sanity, compared)


main = X.scores_frame(grid, results, "main")
train_minutes = sum(r["train_seconds"] for r in results.values()) / 60
print(f"{len(results)} training runs; {train_minutes:.1f} min of training (sum over runs)")
report.value("runs.count", len(results))

# %% [markdown]
# ## 3. FB overestimates values as data shrink and worsen (Fig. chapter3/overestimate)
#
# The thesis: FB's predicted $Q$ grows as the dataset gets smaller and lower in quality
# (RANDOM < RND), while the rollout returns stay low.

# %%
q = X.q_frame(grid, results, "overestimate")
over_curves = X.curves_frame(grid, results, "overestimate")
sizes = {(d, s): s for d, s in zip(q["dataset"], q["size"])}
report.figure(FIG.overestimate_figure(q, over_curves, sizes), "overestimate")
# the predicted Q of a run: the mean over the last quarter of its logged steps
last = q[q["step"] > 0.75 * q["step"].max()].groupby(["dataset", "size"])["q"].mean().unstack("dataset")
final_return = (X.scores_frame(grid, results, "overestimate").groupby(["dataset", "size"])["score"].mean()
                .unstack("dataset"))
over_table = pd.concat({"predicted Q": last, "return (best step)": final_return}, axis=1)
display(over_table)
report.table(over_table, "overestimate", caption="FB on the maze: predicted Q (last quarter of training) and score")
q_shrinks = all(np.all(np.diff(last[a].to_numpy()) < 0) for a in last.columns)
q_worse = bool(np.all(last["random"].to_numpy() > last["rnd"].to_numpy())) if {"random", "rnd"} <= set(last) else False
report.claim("overestimate.q_grows_as_data_shrink", q_shrinks,
             "FB's predicted Q grows as the dataset shrinks (maze, RND and RANDOM)",
             "; ".join(f"{a}: " + ", ".join(f"{n:,}: {v:.3g}" for n, v in last[a].items()) for a in last.columns),
             rule="holds if, for both datasets, the predicted Q (mean over the last quarter of training) "
                  "strictly decreases with every increase of dataset size")
report.claim("overestimate.q_grows_as_quality_drops", q_worse,
             "FB's predicted Q is higher on RANDOM than on RND at every size",
             ", ".join(f"{n:,}: {last['random'][n]:.3g} vs {last['rnd'][n]:.3g}" for n in last.index)
             if q_worse or {"random", "rnd"} <= set(last) else "missing dataset",
             rule="holds if RANDOM's predicted Q exceeds RND's at every size")

# %% [markdown]
# ## 4. The didactic example (Fig. chapter3/didactic)
#
# RND maze data with every action that moves left removed ($a_x \in [0, 1]$): the data
# hold what is needed to reach both goals from the top-left room, but no left action is
# ever seen. The thesis: FB overestimates the unseen actions and reaches neither goal;
# VC-FB reaches both.

# %%
from thesislib.data import exorl
from thesislib.data.dataset import keep_transitions
from thesislib.sweep import RunSpec, run_grid

did_runs = X.didactic_runs(preset, sources, device)
did = dict(zip(cc.didactic_methods, run_grid([RunSpec(X.didactic_run, r) for r in did_runs],
                                            desc="didactic", **sweep)))
src = sources[(X.MAZE, "rnd")]
maze_rnd = exorl.load(X.MAZE, "rnd", root=src.root)
if cc.transitions < len(maze_rnd):  # sub-sampled, then filtered: the runs' data (training.load_run_dataset)
    maze_rnd = maze_rnd.subsample(cc.transitions, seed=did_runs[0].subsample_seed)
no_left = keep_transitions(maze_rnd, "no_left")
field = X.mean_action_field(no_left)
report.figure(FIG.didactic_figure(field, did, cc.didactic_tasks), "didactic")
did_table = X.didactic_table(did, cc.didactic_tasks)
display(did_table)
report.table(did_table, "didactic", caption="Didactic example: rollouts from the top-left room, no-left data")
solved = {m: all(did_table.loc[(L[m], t.split("reach_")[-1]), "seeds reaching the goal"] > 0
                 for t in cc.didactic_tasks) for m in cc.didactic_methods}
if {"fb", "vcfb"} <= set(did):
    report.claim("didactic.vcfb_reaches_both_fb_neither", solved["vcfb"] and not any(
        did_table.loc[(L["fb"], t.split("reach_")[-1]), "seeds reaching the goal"] > 0 for t in cc.didactic_tasks),
        "On the no-left maze data VC-FB reaches both goals and FB neither",
        "; ".join(f"{L[m]}: " + ", ".join(f"{t.split('reach_')[-1]} {did_table.loc[(L[m], t.split('reach_')[-1]), 'seeds reaching the goal']}"
                                         f"/{len(did[m]['seeds'])}" for t in cc.didactic_tasks) for m in did),
        rule="a seed reaches a goal when its rollout ends within twice the target's radius (0.03) of it; "
             "holds if some VC-FB seed reaches each goal and no FB seed reaches either")

# %% [markdown]
# ## 5. Aggregate performance on the 100k datasets (Figs. chapter3/all-task-performance, dataset-domain-performance)
#
# IQM over every seed × task of the main grid, normalised to CQL's IQM (the thesis's
# baseline; the CI is the method's CI divided by CQL's IQM), and performance profiles.

# %%
methods = [m for m in L if m in set(main["method"])]
agg = X.iqm_table(main, methods)
cql_iqm = agg.set_index("method")["IQM"].get("cql", 0.0)
by_cql = X.normalisable(agg, "cql")
if by_cql:
    norm = X.normalised(agg, "cql")
else:  # nothing to normalise by: the raw IQM is shown (and said so)
    print(f"CQL's IQM is {cql_iqm:.3g}, below {X.NORMALISE_FLOOR:g} (1% of a DMC episode's best return): "
          "the figure and table show raw IQM scores, not scores normalised to CQL")
    norm = agg
profiles = X.profiles(main, methods, np.linspace(0, 1, 101))
report.figure(FIG.all_task_figure(norm, profiles, by_cql=by_cql), "all_task_performance")
shown = norm.assign(method=norm["method"].map(L)).set_index("method")
shown["thesis"] = [X.thesis_value(thesis, "fig:chapter3/all-task-performance",
                                  "exorl-100k/ALL/all-domains/all-tasks", m, "iqm_normalised_to_CQL")
                   for m in shown.index]
display(shown)
report.table(shown, "all_task_performance",
             caption=("IQM normalised to CQL" if by_cql else "raw IQM (CQL's IQM below the normalisation floor)")
             + " (100k datasets), thesis (normalised to CQL) beside")
for m, row in shown.iterrows():
    if by_cql:
        report.value(f"all_task.iqm_over_cql.{m}", row["IQM"], thesis=row["thesis"])
    else:
        report.value(f"all_task.iqm.{m}", row["IQM"], note=f"raw IQM: CQL's IQM ({cql_iqm:.3g}) is below the normalisation floor")

by_setting = X.iqm_table(main, methods, by=["dataset", "domain"])
report.figure(FIG.dataset_domain_figure(by_setting), "dataset_domain_performance")
display(by_setting.assign(method=by_setting["method"].map(L)).set_index(["dataset", "domain", "method"]))
report.table(by_setting.assign(method=by_setting["method"].map(L)).set_index(["dataset", "domain", "method"]),
             "dataset_domain_performance", caption="IQM score per dataset and domain (100k), 95% CIs")

metrics = X.aggregate_metrics(main, methods)
display(metrics)
report.table(metrics, "aggregate_metrics", caption="rliable aggregates (scores / 1000): median, IQM, mean, "
             "optimality gap, 95% CIs")
report.table(X.per_task_table(main, methods), "per_task_100k", caption="Per-task score (mean over seeds), 100k")

# %% [markdown]
# **The maze, where learning is partial.** Every claim below is decided by the thesis's
# statistic. On the maze it hides partial learning: the all-task IQM trims the lowest
# and highest quarter of the 3 seeds × 4 goals, so it is 0 whenever fewer than 2 of the 4
# goals are reached. As *secondary evidence only* (it decides nothing), each goal's mean
# score over seeds and the maze's domain mean, with 95% bootstrap CIs:

# %%
secondary = X.maze_secondary(main, methods)
if len(secondary):
    shown_secondary = secondary.assign(method=secondary["method"].map(L)).set_index(["dataset", "goal", "method"])
    display(shown_secondary)
    report.table(shown_secondary, "maze_secondary", caption="Secondary evidence (decides no claim): the maze's "
                 "per-goal mean score over seeds and its domain mean over seeds x goals, 95% bootstrap CIs, 100k")

# %% [markdown]
# **Sanity first**: every method against uniform-random and zero actions on each
# (domain, dataset) it was trained on. Then the thesis's claims about the 100k datasets;
# each is decided only where the methods it compares pass this check on the settings it
# pools.

# %%
sanity_table = X.sanity_table(main, sanity, methods, per_dataset=True)
display(sanity_table)
report.table(sanity_table, "sanity", caption="Each method vs uniform-random and zero actions per domain and "
             f"dataset (P(improvement), 95% CI; baselines at the best of {evaluations} rounds)")
beats_all = {L[m]: bool(sanity_table.xs(L[m], level="method")["beats"].all()) for m in methods}
failing = {L[m]: [f"{d}/{X.DATASET_LABELS.get(a, a)}" for (d, a), ok in
                  sanity_table.xs(L[m], level="method")["beats"].groupby(level=["domain", "dataset"]).all().items()
                  if not ok] for m in methods}
report.check("sanity.every_method_beats_random_and_zero", all(beats_all.values()),
             "Every learnt method beats uniform-random and zero actions on every domain and dataset",
             ", ".join(f"{m}: {'yes' if b else 'NO (' + ', '.join(failing[m]) + ')'}" for m, b in beats_all.items()),
             rule="per (domain, dataset), the 95% CI of P(method > baseline) lies above 1/2, for both baselines")

claims_100k = [("vcfb", "fb", "main.vcfb_beats_fb", "VC-FB > FB on the 100k datasets"),
               ("mcfb", "fb", "main.mcfb_beats_fb", "MC-FB > FB on the 100k datasets"),
               ("vcfb", "cql", "main.vcfb_beats_cql", "VC-FB > CQL on the 100k datasets (120% of CQL's IQM)"),
               ("mcfb", "cql", "main.mcfb_beats_cql", "MC-FB > CQL on the 100k datasets (111% of CQL's IQM)")]
for x, y, key, text in claims_100k:
    if {x, y} <= set(methods):
        poi = X.compare(main, x, y)
        X.claim(report, key, X.better(poi), text, f"{poi_text(poi)}; IQM {L[x]} "
                f"{agg.set_index('method').loc[x, 'IQM']:.3g} vs {L[y]} {agg.set_index('method').loc[y, 'IQM']:.3g}",
                rule="holds if the 95% stratified-bootstrap CI of P(A > B) over every seed x task lies above 1/2"
                     + X.maze_note(main), broken=broken(main, x, y))
for m in ("vcfb", "mcfb"):
    if {m, "fb"} <= set(methods):
        a = agg.set_index("method")["IQM"]
        report.value(f"ratio_to_FB.{L[m]}", a[m] / a["fb"] if a["fb"] > 0 else None,
                     thesis=X.thesis_value(thesis, "text:chapter3/results", "exorl-100k/ALL", L[m],
                                           "ratio_to_FB_iqm"),
                     note="IQM ratio (None: FB's IQM is 0)")
rnd_main = main[main["dataset"] == "rnd"]
if {"vcfb", "fb"} <= set(rnd_main["method"]):
    poi = X.compare(rnd_main, "vcfb", "fb")
    X.claim(report, "main.rnd_gap_largest", X.better(poi),
            "On RND, VC-FB beats FB (the thesis: the largest gap of the three datasets, 2.5x)", poi_text(poi),
            rule="holds if the 95% CI of P(VC-FB > FB) on the RND settings lies above 1/2" + X.maze_note(rnd_main),
            broken=broken(rnd_main, "vcfb", "fb"))

# %% [markdown]
# **DVC-FB** (Table chapter/dvcfb-exposition): the thesis finds DVC-FB < MC-FB < VC-FB.

# %%
dvc_methods = [m for m in ("fb", "dvcfb", "mcfb", "vcfb") if m in methods]
dvc = X.iqm_table(main, dvc_methods).assign(method=lambda t: t["method"].map(L)).set_index("method")
dvc["thesis"] = [X.thesis_value(thesis, "table:chapter/dvcfb-exposition",
                                "exorl-100k/ALL/all-domains/all-tasks", m) for m in dvc.index]
display(dvc)
report.table(dvc, "dvcfb_exposition", caption="DVC-FB vs MC-FB vs VC-FB (IQM, 100k), thesis beside")
if {"dvcfb", "mcfb", "vcfb"} <= set(methods):
    p1, p2 = X.compare(main, "mcfb", "dvcfb"), X.compare(main, "vcfb", "mcfb")
    X.claim(report, "dvcfb.order", X.better(p1) and X.better(p2), "DVC-FB < MC-FB < VC-FB",
            f"MC-FB > DVC-FB {poi_text(p1)}; VC-FB > MC-FB {poi_text(p2)}",
            rule="holds if both 95% CIs of P(MC-FB > DVC-FB) and P(VC-FB > MC-FB) lie above 1/2",
            broken=broken(main[main["method"].isin(["dvcfb", "mcfb", "vcfb"])], "dvcfb", "mcfb", "vcfb"))

# %% [markdown]
# ## 6. Full datasets (Table chapter3/full-dataset-summary)
#
# The conservative variants on the whole base collections. The thesis: they keep FB's
# performance (FB ≈ VC-FB ≈ MC-FB). Here "full" is the package's base collection (see the
# datasets table), far smaller than ExORL's ~10M transitions unless a download is used.

# %%
full = X.scores_frame(grid, results, "full")
full_methods = [m for m in cc.full_methods if m in set(full["method"])]
full_table = X.iqm_table(full, full_methods, by=["dataset"])
full_all = X.iqm_table(full, full_methods).assign(dataset="ALL")
full_table = pd.concat([full_table, full_all]).assign(method=lambda t: t["method"].map(L))
full_table["thesis"] = [X.thesis_value(thesis, "table:chapter3/full-dataset-summary",
                                       f"exorl-full/{X.DATASET_LABELS.get(d, d)}/all-domains/all-tasks", m)
                        for d, m in zip(full_table["dataset"], full_table["method"])]
full_table = full_table.set_index(["dataset", "method"])
display(full_table)
report.table(full_table, "full_dataset_summary", caption="IQM on the full datasets, thesis beside")
for m in ("vcfb", "mcfb"):
    if {m, "fb"} <= set(full_methods):
        poi = X.compare(full, m, "fb")
        X.claim(report, f"full.{m}_matches_fb", X.similar(poi), f"{L[m]} ≈ FB on the full datasets", poi_text(poi),
                rule="holds if the 95% CI of P(A > FB) contains 1/2 (neither better nor worse)",
                broken=broken(full, m, "fb"))

# %% [markdown]
# ## 7. Performance vs dataset size (Fig. "dataset size performance")
#
# The same RND base collection sub-sampled at growing sizes. The thesis: the advantage of
# the conservative variants shrinks as the dataset grows.

# %%
size_scores = X.scores_frame(grid, results, "size")
size_methods = [m for m in cc.size_methods if m in set(size_scores["method"])]
size_table = X.iqm_table(size_scores, size_methods, by=["size"]).rename(columns={"size": "transitions"})
report.figure(FIG.size_figure(size_table), "dataset_size_performance")
display(size_table.assign(method=size_table["method"].map(L)).set_index(["transitions", "method"]))
report.table(size_table.assign(method=size_table["method"].map(L)).set_index(["transitions", "method"]),
             "dataset_size_performance", caption="IQM vs RND size")
if "fb" in size_methods and len(set(size_scores["size"])) > 1:
    shrinks, parts = X.size_gap(size_scores, size_methods)
    X.claim(report, "size.gap_shrinks", shrinks, "The conservative advantage over FB shrinks as RND grows",
            "; ".join(parts),
            rule="holds if, for each conservative variant, the CI of P(variant > FB) at the smallest size "
                 "lies wholly above its CI at the largest size",
            broken=broken(size_scores[size_scores["size"].isin([min(size_scores["size"]), max(size_scores["size"])])],
                          *size_methods))

# %% [markdown]
# ## 8. D4RL (Fig. chapter3/d4rl-performance, Table "D4RL experimental results")
#
# FB, VC-FB, MC-FB (the conservative variants with the thesis's D4RL budget τ = 45) and
# CQL on D4RL's Walker2d / HalfCheetah datasets, evaluated in Gymnasium's MuJoCo
# environments on the dataset's own reward (the zero-shot methods infer the task from
# reward-labelled dataset states) and scored in D4RL normalised units (0 = random,
# 100 = expert). The data come from a local Minari store (`thesislib.data.d4rl.load_minari`;
# nothing is downloaded) or, at `smoke`, from a few hundred steps of SAC run here (the
# code path only). The thesis: FB fails every D4RL dataset (10% of CQL's IQM), VC-FB and
# MC-FB improve on it considerably (6.8x and 5.6x) but stay below CQL.

# %%
import os

from thesislib.experiments.ch03_d4rl import d4rl_run

d4rl_grid = X.d4rl_runs(preset, device)
if d4rl_grid:
    print(f"D4RL: {len(d4rl_grid)} runs on {sorted({r.data.name for r in d4rl_grid})}, data from "
          + ("the local Minari store" if cc.d4rl_source == "minari" else
             f"SAC run here (medium / expert train steps, transitions: {cc.d4rl_generate})"))
    d4rl_results = dict(zip(d4rl_grid, run_grid([RunSpec(d4rl_run, r) for r in d4rl_grid], desc="D4RL", **sweep)))
    d4rl_scores = X.d4rl_frame(d4rl_results)
    d4rl_sanity = X.d4rl_sanity_scores(preset, d4rl_grid, evaluations=max(len(r["eval_steps"]) for r in
                                                                           d4rl_results.values()),
                                       desc="D4RL sanity baselines", **sweep)
    d4rl_methods = [m for m in L if m in set(d4rl_scores["method"])]
    d4rl_agg = X.iqm_table(d4rl_scores, d4rl_methods)
    d4rl_by_cql = X.normalisable(d4rl_agg, "cql", floor=1.0)
    d4rl_norm = X.normalised(d4rl_agg, "cql", floor=1.0) if d4rl_by_cql else d4rl_agg
    if not d4rl_by_cql:
        print("CQL's D4RL IQM is below 1 (D4RL normalised): the figure shows raw D4RL scores")
    d4rl_table = X.iqm_table(d4rl_scores, d4rl_methods, by=["domain", "dataset"])
    report.figure(FIG.d4rl_figure(d4rl_norm, d4rl_table, by_cql=d4rl_by_cql), "d4rl_performance")
    shown_d4rl = d4rl_norm.assign(method=d4rl_norm["method"].map(L)).set_index("method")
    # the thesis's numbers are ratios to CQL: shown beside normalised scores only
    shown_d4rl["thesis"] = [X.thesis_value(thesis, "fig:chapter3/d4rl-performance", "d4rl/all", m,
                                           "iqm_normalised_to_CQL") if d4rl_by_cql else None
                            for m in shown_d4rl.index]
    display(shown_d4rl)
    report.table(shown_d4rl, "d4rl_performance", caption=("IQM over the D4RL datasets normalised to CQL, thesis beside"
                 if d4rl_by_cql else "IQM D4RL normalised score (CQL's below 1, so no ratio to the thesis's)"))
    per_dataset = d4rl_table.assign(method=d4rl_table["method"].map(L)).set_index(["domain", "dataset", "method"])
    display(per_dataset)
    report.table(per_dataset, "d4rl_per_dataset", caption="D4RL normalised score per dataset (IQM, 95% CI)")
    d4rl_sanity_table = X.sanity_table(d4rl_scores, d4rl_sanity, d4rl_methods, per_dataset=True)
    report.table(d4rl_sanity_table, "d4rl_sanity", caption="D4RL: each method vs uniform-random and zero actions")
    for m, row in shown_d4rl.iterrows():
        if d4rl_by_cql:
            report.value(f"d4rl.iqm_over_cql.{m}", row["IQM"], thesis=row["thesis"])
        else:
            report.value(f"d4rl.iqm.{m}", row["IQM"], note="raw D4RL normalised IQM: CQL's is below 1")
    a4 = d4rl_agg.set_index("method")["IQM"]
    for m in ("vcfb", "mcfb"):
        if {m, "fb"} <= set(a4.index):
            report.value(f"d4rl.ratio_to_FB.{L[m]}", a4[m] / a4["fb"] if a4["fb"] > 0 else None,
                         thesis=X.thesis_value(thesis, "text:chapter3/results", "d4rl/all", L[m], "ratio_to_FB_iqm"),
                         note="IQM ratio (None: FB's IQM is not positive)")

    def d4rl_broken(*compared):
        """A claim about methods that work is decided only where they beat random and zero
        actions; FB, which the thesis says fails D4RL, is compared but not gated."""
        return X.sanity_failures(d4rl_scores, d4rl_sanity, compared)

    if {"fb", "vcfb", "mcfb"} <= set(d4rl_methods):
        pv, pm = X.compare(d4rl_scores, "vcfb", "fb"), X.compare(d4rl_scores, "mcfb", "fb")
        X.claim(report, "d4rl.conservative_beats_fb", X.better(pv) and X.better(pm),
                "On D4RL VC-FB and MC-FB improve on FB (thesis: 6.8x and 5.6x)",
                f"P(VC-FB > FB) {poi_text(pv)}; P(MC-FB > FB) {poi_text(pm)}",
                rule="holds if both 95% CIs of P(variant > FB) over every seed x dataset lie above 1/2",
                broken=d4rl_broken("vcfb", "mcfb"))
    if {"cql", "vcfb", "mcfb"} <= set(d4rl_methods):
        cv, cm = X.compare(d4rl_scores, "cql", "vcfb"), X.compare(d4rl_scores, "cql", "mcfb")
        X.claim(report, "d4rl.cql_beats_conservative", X.better(cv) and X.better(cm),
                "On D4RL VC-FB and MC-FB stay below CQL",
                f"P(CQL > VC-FB) {poi_text(cv)}; P(CQL > MC-FB) {poi_text(cm)}",
                rule="holds if both 95% CIs of P(CQL > variant) over every seed x dataset lie above 1/2",
                broken=d4rl_broken("cql"))
    if {"cql", "fb"} <= set(d4rl_methods):
        cf = X.compare(d4rl_scores, "cql", "fb")
        ratio = a4["fb"] / a4["cql"] if a4["cql"] > 0 else None
        report.value("d4rl.ratio_to_CQL.FB", ratio, thesis=X.thesis_value(thesis, "text:chapter3/results", "d4rl/all",
                                                                           "FB", "ratio_to_CQL_iqm"),
                     note="IQM ratio (None: CQL's IQM is not positive)")
        X.claim(report, "d4rl.fb_fails", X.better(cf),
                "On D4RL FB fails (thesis: 10% of CQL's IQM)",
                f"P(CQL > FB) {poi_text(cf)}; FB / CQL IQM {'-' if ratio is None else f'{ratio:.2f}'}",
                rule="holds if the 95% CI of P(CQL > FB) over every seed x dataset lies above 1/2",
                broken=d4rl_broken("cql"))
    if {"sf_lap", "fb", "vcfb", "mcfb", "cql"} <= set(d4rl_methods):
        above = X.compare(d4rl_scores, "sf_lap", "fb")
        below = {m: X.compare(d4rl_scores, m, "sf_lap") for m in ("vcfb", "mcfb", "cql")}
        X.claim(report, "d4rl.sflap_between", X.better(above) and all(X.better(p) for p in below.values()),
                "On D4RL SF-LAP beats FB but stays below VC-FB, MC-FB and CQL",
                f"P(SF-LAP > FB) {poi_text(above)}; " + "; ".join(f"P({L[m]} > SF-LAP) {poi_text(p)}"
                                                                  for m, p in below.items()),
                rule="holds if the 95% CIs of P(SF-LAP > FB) and of P(method > SF-LAP) for VC-FB, MC-FB and "
                     "CQL all lie above 1/2",
                broken=d4rl_broken("sf_lap", "vcfb", "mcfb", "cql"))
    report.value("d4rl.run", len(d4rl_grid), note="D4RL runs of this preset")

    # the appendix's D4RL sweep: VC-FB's sensitivity to the budget τ (Fig. "d4rl hyperparams")
    d4rl_sweep = X.d4rl_tau_runs(preset, device)
    if d4rl_sweep:
        sweep_results = dict(zip(d4rl_sweep, run_grid([RunSpec(d4rl_run, r) for r in d4rl_sweep],
                                                      desc="D4RL τ sweep", **sweep)))
        frame = X.d4rl_frame(sweep_results).assign(value=[r.config.conservative_budget for r in d4rl_sweep
                                                          for _ in r.seeds])
        tau_table = X.iqm_table(frame, ["vcfb"], by=["value"])
        env, kind = cc.d4rl_sweep_data
        report.figure(FIG.sensitivity_figure({f"budget τ (D4RL {env} {kind})": tau_table}), "d4rl_sensitivity_tau")
        shown_tau = tau_table.assign(method=tau_table["method"].map(L)).set_index(["value", "method"])
        display(shown_tau)
        report.table(shown_tau, "d4rl_sensitivity_tau",
                     caption=f"VC-FB's D4RL normalised score (IQM) vs τ, {env} {kind}")
else:
    d4rl_sweep = []
    minari = os.environ.get("MINARI_DATASETS_PATH", os.path.expanduser("~/.minari/datasets"))
    print(f"D4RL: not part of this preset (Minari store {minari} "
          f"{'exists' if os.path.isdir(minari) else 'not found'}); the thesis's Q4 claims are left unchecked here")
    report.value("d4rl.run", 0, note="D4RL is not part of this preset's grid")

# %% [markdown]
# ## Appendix: sensitivity to the conservative budget τ and the action samples N
#
# VC-FB and MC-FB with τ (the Lagrangian budget of the penalty, Appendix C "α tuning") or
# N (action samples per source of Eq. logsumexp) changed, one panel per (domain, dataset)
# of `sweep_settings` (the thesis: walker and the maze x RND and RANDOM; `default`: the
# maze's RND 100k set).
# The thesis plots the IQM (top row). Where most goals score 0 in every run (the maze at
# `default`, whose three goals beyond the start room are not reached), the IQM of the
# seed × task scores is 0 whatever the start-room goal scores, so the bottom row adds the
# mean over seeds and tasks (95% stratified-bootstrap CI).

# %%
sens = X.sensitivity_tables(grid, results)
sens_mean = X.sensitivity_tables(grid, results, statistic="mean")
if sens:
    # FB on the same data (the main grid's run; FB has no budget) as a dashed line
    report.figure(FIG.sensitivity_figure(sens, sens_mean, X.sensitivity_reference(grid, results)), "sensitivity")
    for stat, tabs in (("IQM", sens), ("mean", sens_mean)):
        for name, t in tabs.items():
            shown_t = t.assign(method=t["method"].map(L)).set_index(["value", "method"])
            display(shown_t)
            setting = name.split(" · ")[1] if " · " in name else "maze RND"
            stem = ("sensitivity_" + ("tau" if "τ" in name else "samples")
                    + ("_" + setting.lower().replace(" ", "_") if " · " in name else "")
                    + ("" if stat == "IQM" else "_mean"))
            report.table(shown_t, stem, caption=f"{stat} vs {name.split(' · ')[0]} ({setting}, "
                                                f"{cc.transitions:,} transitions)")
else:
    print("the sensitivity sweeps are not part of this preset (see `full`)")

# %% [markdown]
# ## Appendix: offline finetuning (a negative result)
#
# Models pre-trained on walker's RANDOM-100k set, then finetuned with the usual training
# protocol on RND-100k and on the full RND set, against the same methods trained from
# scratch on that data for as many steps (Appendix "Downstream Finetuning"). The thesis:
# finetuning improves performance, but no quicker than training from scratch. Rule: for
# every method and target, the 95% CI of P(finetuned > scratch), each run scored by the
# mean of its task scores over the evaluation steps (the area under its learning curve),
# does not lie above 1/2.

# %%
from thesislib.experiments.ch03_finetune import finetune_run

ft_rows = X.finetune_runs(preset, sources, device)
if ft_rows:
    ft_kinds = {run: kind for *_, kind, run in ft_rows}  # scratch runs may be the main grid's (cached)
    ft_results = dict(zip(ft_kinds, run_grid([RunSpec(finetune_run if k == "finetuned" else X.train_run, r)
                                              for r, k in ft_kinds.items()], desc="finetuning", **sweep)))
    ft_curves = X.finetune_curves(ft_rows, ft_results)
    report.figure(FIG.finetune_figure(ft_curves), "offline_finetuning")
    speed = X.finetune_speed(ft_curves)
    ft_table = pd.DataFrame([{"method": L[m], "target": t, "P(finetuned > scratch)": p[0], "low": p[1], "high": p[2]}
                             for (m, t), p in speed.items()]).set_index(["method", "target"])
    display(ft_table)
    report.table(ft_table, "offline_finetuning", caption="Offline finetuning: P(finetuned > scratch) of the mean "
                 "score over the evaluation steps (95% CI)")
    ft_best = pd.DataFrame([{"method": f"{m}_{kind}", "domain": cc.finetune_domain, "dataset": t, "size": None,
                             "seed": seed, "task": task, "score": s}
                            for m, t, kind, run in ft_rows
                            for i, seed in enumerate(ft_results[run]["seeds"])
                            for task, s in zip(ft_results[run]["tasks"], X.resolved(ft_results[run]["best_scores"])[i])])
    X.claim(report, "finetune.no_faster_than_scratch", not any(X.better(p) for p in speed.values()),
            "Finetuning a RANDOM-100k model is no faster than training from scratch",
            "; ".join(f"{L[m]} on {t}: {poi_text(p)}" for (m, t), p in speed.items()),
            rule="holds if, for every method and target, the 95% CI of P(finetuned > scratch) of the mean score "
                 "over the evaluation steps does not lie above 1/2",
            broken=broken(ft_best, *sorted(set(ft_best["method"]))))
else:
    print("the finetuning experiment is not part of this preset (see `full`)")

# %% [markdown]
# **Online finetuning.** The models pre-trained on RANDOM-100k deployed on one walker task:
# each seed acts in its own environment, adds what it sees to its replay buffer, and is
# updated on a batch of it after every step (z from the prior for the actor). The thesis:
# performance never improves beyond the pre-trained one. Rule: for every method, the 95%
# CI of P(score at the last evaluation > pre-trained score) over seeds does not lie
# above 1/2.

# %%
from thesislib.experiments.ch03_finetune import online_finetune_run

online = X.online_finetune_runs(preset, sources, device)
if online:
    online_results = dict(zip(online, run_grid([RunSpec(online_finetune_run, r) for r in online],
                                               desc="online finetuning", **sweep)))
    report.figure(FIG.online_finetune_figure(online_results), "online_finetuning")
    gains = X.online_improvement(online_results)
    online_table = pd.DataFrame([{"method": L[m], "task": cc.online_task, "online steps": cc.online_steps,
                                  "pre-trained": float(np.mean(online_results[r]["init_scores"])),
                                  "last evaluation": float(np.mean(np.asarray(online_results[r]["scores"])[-1])),
                                  "P(last > pre-trained)": gains[m][0], "low": gains[m][1], "high": gains[m][2]}
                                 for r in online for m in [r.pretrain.method]]).set_index("method")
    display(online_table)
    report.table(online_table, "online_finetuning", caption="Online finetuning: pre-trained vs last score")
    online_best = pd.DataFrame([{"method": f"{r.pretrain.method}_online", "domain": cc.finetune_domain,
                                 "dataset": "online", "size": None, "seed": seed, "task": cc.online_task,
                                 "score": float(X.resolved(online_results[r]["init_scores"])[i, 0])}
                                for r in online for i, seed in enumerate(online_results[r]["seeds"])])
    X.claim(report, "finetune.online_never_improves", not any(X.better(p) for p in gains.values()),
            "Online finetuning never improves on the pre-trained performance",
            "; ".join(f"{L[m]}: {poi_text(p)}" for m, p in gains.items()),
            rule="holds if, for every method, the 95% CI of P(score at the last evaluation > pre-trained score) "
                 "over seeds does not lie above 1/2",
            broken=broken(online_best, *sorted(set(online_best["method"]))))
else:
    print("online finetuning is not part of this preset (see `full`)")

# %% [markdown]
# ## Appendix: learning curves

# %%
curves = X.curves_frame(grid, results, "main")
report.figure(FIG.learning_curves_figure(curves), "learning_curves")

# %% [markdown]
# Every score above is taken at the step where the seed-averaged all-task IQM peaks (the
# thesis's text). The reference code picks the step by the mean of the per-task scores
# instead; the runs where the two rules pick different steps:

# %%
rules = X.best_step_rules(grid, results)
display(rules if len(rules) else "the two rules pick the same step in every run")
report.table(rules, "best_step_rules", caption="Runs whose best step differs between the thesis's rule (all-task "
             "IQM) and the reference code's (mean of task scores); scores above use the thesis's")

# %% [markdown]
# ## Verdicts
#
# Claims of the thesis first (with this run's evidence and the rule that decides them),
# then checks of the implementation.

# %%
verdicts = report.claims_frame()
display(verdicts)
report.table(verdicts, "verdicts", caption="Chapter 3 claims checked at this preset")
# the thesis's claims this preset has no runs for: listed, not silently skipped
unchecked = []
if not online:
    unchecked.append("online finetuning never improves on the pre-trained performance")
if not ft_rows:
    unchecked.append("offline finetuning of a Random-100k model is no faster than training from scratch")
if not d4rl_sweep:
    unchecked.append("VC-FB's sensitivity to tau on D4RL")
if not d4rl_grid:
    unchecked.append("on D4RL VC-FB and MC-FB improve on FB but stay below CQL (no D4RL runs at this preset)")
if not cc.tau_sweep:
    unchecked.append("VC-FB / MC-FB sensitivity to the budget tau")
if not cc.samples_sweep:
    unchecked.append("VC-FB / MC-FB sensitivity to the action samples N")
trained = {(d, a) for d, a, _ in cc.settings}
unchecked += [f"the 100k results on {X.DOMAIN_LABELS.get(d, d)} / {X.DATASET_LABELS[a]}"
              for d in ("walker", "quadruped", X.MAZE, "jaco") for a in ("rnd", "diayn", "random")
              if (d, a) not in trained]
wall = (time.perf_counter() - t_start) / 60
report.value("wall_time_minutes", wall, note="this execution (cached runs load instantly)")
report.value("claims_not_checked", "; ".join(unchecked) or "none",
             note="claims of the thesis this preset has no runs for")
report.write()
print(f"{(verdicts['holds'] == 'yes').sum()} of {len(verdicts)} verdicts hold at preset {PRESET!r}; {wall:.1f} min; "
      f"not checked at this preset: {'; '.join(unchecked) or 'none'}")
pool.shutdown()
