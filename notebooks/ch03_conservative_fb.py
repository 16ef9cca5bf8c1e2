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

import pandas as pd
from IPython.display import display

from thesislib.data.coverage import coverage_figure
from thesislib.experiments import ch03 as X
from thesislib.experiments import ch03_claims as C
from thesislib.experiments import ch03_figures as FIG
from thesislib.experiments import ch03_sections as S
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
fb_cfg = X.agent_config(preset)
device = resolve_device(DEVICE, EXECUTOR)
OUT_DIR, RESULTS_DIR = notebook_paths(3, PRESET, OUT_DIR, RESULTS_DIR)
store = RunStore(RESULTS_DIR)
pool = make_executor(EXECUTOR, folder=RESULTS_DIR / "submitit", max_workers=cc.workers, **EXECUTOR_OPTIONS)
sweep = dict(executor=pool, store=store, progress=PROGRESS)
report = Report(OUT_DIR, chapter=3, preset=PRESET)
set_style()
L = X.METHOD_LABELS
thesis = thesis_reported(chapter=3)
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
C.overestimate(report, last)

# %% [markdown]
# ## 4. The didactic example (Fig. chapter3/didactic)
#
# RND maze data with every action that moves left removed ($a_x \in [0, 1]$): the data
# hold what is needed to reach both goals from the top-left room, but no left action is
# ever seen. The thesis: FB overestimates the unseen actions and reaches neither goal;
# VC-FB reaches both.

# %%
did = S.didactic(preset, sources, report, device=device, **sweep)

# %% [markdown]
# ## 5. Aggregate performance on the 100k datasets (Figs. chapter3/all-task-performance, dataset-domain-performance)
#
# IQM over every seed × task of the main grid, normalised to CQL's IQM (the thesis's
# baseline; the CI is the method's CI divided by CQL's IQM), and performance profiles.

# %%
methods, agg = S.aggregate(main, report, thesis)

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
C.sanity_check(report, sanity_table, methods)
iqm = agg.set_index("method")["IQM"]
C.decide(report, main, C.MAIN, sanity, iqm=iqm, maze_note=True)
for m in ("vcfb", "mcfb"):
    if {m, "fb"} <= set(methods):
        report.value(f"ratio_to_FB.{L[m]}", X.iqm_ratio(agg, m, "fb"),
                     thesis=X.thesis_value(thesis, "text:chapter3/results", "exorl-100k/ALL", L[m], "ratio_to_FB_iqm"),
                     note=f"IQM ratio (None: FB's IQM is below {X.NORMALISE_FLOOR:g}, the normalisation floor)")

# %% [markdown]
# **DVC-FB** (Table chapter/dvcfb-exposition): the thesis finds DVC-FB < MC-FB < VC-FB.

# %%
dvc_methods = [m for m in ("fb", "dvcfb", "mcfb", "vcfb") if m in methods]
dvc = X.iqm_table(main, dvc_methods).assign(method=lambda t: t["method"].map(L)).set_index("method")
dvc["thesis"] = [X.thesis_value(thesis, "table:chapter/dvcfb-exposition",
                                "exorl-100k/ALL/all-domains/all-tasks", m) for m in dvc.index]
display(dvc)
report.table(dvc, "dvcfb_exposition", caption="DVC-FB vs MC-FB vs VC-FB (IQM, 100k), thesis beside")
C.decide(report, main, C.DVCFB, sanity)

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
C.decide(report, full, C.FULL, sanity)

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
C.size_gap(report, size_scores, size_methods, sanity)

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
d4rl_grid, d4rl_sweep = S.d4rl(preset, report, thesis, device=device, **sweep)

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
S.sensitivity(grid, results, report, cc.transitions)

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
ft_rows = S.offline_finetuning(preset, sources, report, sanity, device=device, **sweep)

# %% [markdown]
# **Online finetuning.** The models pre-trained on RANDOM-100k deployed on one walker task:
# each seed acts in its own environment, adds what it sees to its replay buffer, and is
# updated on a batch of it after every step (z from the prior for the actor). The thesis:
# performance never improves beyond the pre-trained one. Rule: for every method, the 95%
# CI of P(score at the last evaluation > pre-trained score) over seeds does not lie
# above 1/2.

# %%
online = S.online_finetuning(preset, sources, report, sanity, device=device, **sweep)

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
unchecked = C.unchecked(preset, online=bool(online), finetune=bool(ft_rows), d4rl=bool(d4rl_grid),
                        d4rl_sweep=bool(d4rl_sweep))
wall = (time.perf_counter() - t_start) / 60
report.value("wall_time_minutes", wall, note="this execution (cached runs load instantly)")
report.value("claims_not_checked", "; ".join(unchecked) or "none",
             note="claims of the thesis this preset has no runs for")
report.write()
print(f"{report.summary()} at preset {PRESET!r}; {wall:.1f} min; "
      f"not checked at this preset: {'; '.join(unchecked) or 'none'}")
pool.shutdown()
