# %% [markdown]
# # Chapter 4 — Zero-shot RL under partial observability: FB with memory
#
# Chapter 4 of *On Zero-Shot Reinforcement Learning* asks how zero-shot RL methods fare
# when the Markov state is only partially observed, and proposes **FB-M**: forward-backward
# representations whose $F$, $B$ and $\pi_z$ each read the output of a memory model over the
# trajectory of (observation, action) pairs (Eq. FB with memory),
# $M(\tau^L, \tau^L_+) \approx F(f_F(\tau^L), a, z)^\top B(f_B(\tau^L_+))$, with the task
# inferred from reward-labelled trajectories, $z = \mathbb{E}[R(s)\,B(f_B(\tau^L))]$.
#
# The notebook regenerates the chapter's figures and tables at the preset's size:
#
# * the **failure modes** of memory-free FB (Fig. chapter4/bfm-failure-mode): partial
#   observations reaching F and π only (*state misidentification*), B only (*task
#   misidentification*), or all networks;
# * **partially observed states** (Fig. chapter4/pomdp-states, Table "partially observed
#   states"): `noisy` (Gaussian noise, σ = 0.2) and `flickering` (a state zeroed with
#   p = 0.2) views of the RND data for FB, HILP, FB-stack (the 4 most recent observations
#   and actions) and FB-M (GRU), normalised to the **oracle**, FB on the fully observed MDP;
# * **partially observed changes in dynamics** (Fig. chapter4/generalisation): trained on RND
#   data with every mass and damping scaled by the training scales, tested at ×1.0
#   (interpolation) and ×2.0 (extrapolation);
# * the **memory models** (Fig. chapter4/memory-models): GRU vs transformer vs S4d with the
#   same hidden-state size, memory in B only / F and π only / all;
# * the appendix sweeps: context length L for F/π and for B (Appendix C, "Context
#   Lengths") and the POMDP hyperparameters σ, p (Appendix A, "POMDPs").
#
# **Protocol** (Chapter 4, "Evaluation protocol"): at every evaluation step each task is
# rolled out $R$ times (FB-M's hidden state carried through the episode from zeros) and
# scored by the IQM of the returns; a run's task scores are those of the step where its
# seed-averaged all-task IQM is highest; aggregates are IQMs over seeds × tasks with 95%
# stratified-bootstrap CIs (`thesislib.stats`). Every "A > B" verdict is decided by the
# probability of improvement $P(A > B)$: the claim holds when its 95% CI lies above ½ ("A is
# similar to or better than B": the CI reaches ½). A comparison between methods that do not
# beat uniform-random and zero actions (the sanity check) says nothing about the methods, so
# such a claim is *not decided* and recorded as not holding, with the reason. With a single
# seed (`smoke`) the bootstrap over seeds has no spread, so no verdict holds; with short
# training a verdict says what *this* run shows, nothing more.

# %% tags=["parameters"]
PRESET = "default"
DEVICE = "auto"
EXECUTOR = "local"
EXECUTOR_OPTIONS = {}  # submitit options (the --slurm-* flags of regenerate) for EXECUTOR "submitit"
OUT_DIR = None  # None: _build/direct/<preset>/chNN/; regenerate --preset default: figures/chNN/
RESULTS_DIR = None  # None: $THESISLIB_RESULTS, else results/ (relative paths: from the repo root)
PROGRESS = True

# %%
import functools
import time

import numpy as np
import pandas as pd
from IPython.display import display

from thesislib.experiments import ch04 as X
from thesislib.experiments import ch04_figures as FIG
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
pc = preset.partial
fb_cfg = X.fb_config(preset)
device = resolve_device(DEVICE, EXECUTOR)
OUT_DIR, RESULTS_DIR = notebook_paths(4, PRESET, OUT_DIR, RESULTS_DIR)
store = RunStore(RESULTS_DIR)
pool = make_executor(EXECUTOR, folder=RESULTS_DIR / "submitit", max_workers=pc.workers,
                     **EXECUTOR_OPTIONS)
sweep = dict(executor=pool, store=store, progress=PROGRESS)
report = Report(OUT_DIR, chapter=4, preset=PRESET)
set_style()
L = X.METHOD_LABELS
thesis = thesis_reported(chapter=4)
poi_text = X.poi_text
# a verdict; with one seed the CI over seeds has no width, so no claim holds (X.claim says so)
claim = functools.partial(X.claim, report, single_seed=len(preset.seeds) < 2)
unchecked = []  # the thesis's claims this preset has no runs for (listed beside the verdicts)
print(f"preset {preset.name!r}: seeds {preset.seeds}; device {device}; {fb_cfg.learning_steps:,} learning steps, "
      f"batch {fb_cfg.batch_size}, d = {fb_cfg.d}, F/B widths {fb_cfg.forward_hidden}/{fb_cfg.backward_hidden}; "
      f"GRU {fb_cfg.gru_hidden}, context L = {fb_cfg.context_length} (F/π) / {fb_cfg.context_length_backward} (B); "
      f"R = {fb_cfg.eval_episodes} rollouts per task every {fb_cfg.eval_every:,} steps")
print(f"domains {pc.domains}, views {pc.observations} (σ = {pc.noise_std}, p = {pc.flicker_prob}), "
      f"methods {pc.methods} + oracle; writing to {OUT_DIR}; results cache {RESULTS_DIR}")

# %% [markdown]
# ## 1. Datasets
#
# The partially observed states experiments use the standard RND datasets: an ExORL download
# under `$THESISLIB_EXORL_ROOT` when there is one, else Chapter 3's **base collections**
# (the same cached runs of the package's RND collector). The changed-dynamics datasets are
# always collected here, with every mass and damping coefficient scaled (the thesis collects
# its own too); their collection is counted in this notebook's time. The partial views are
# applied once, when a dataset is loaded (`thesislib.data.pomdp`); at evaluation the
# environments draw them afresh (`thesislib.envs.wrappers.PartialObservation`).

# %%
sources = X.data_sources(preset, store, executor=pool, progress=PROGRESS)
src_table = X.sources_frame(sources)
display(src_table)
for (domain, scale), s in sources.items():
    report.value(f"data.{domain}.x{scale:g}.transitions", s.transitions)
report.table(src_table.set_index(["domain", "dynamics"]), "datasets",
             caption="Datasets of this run: source, dynamics scale and size (transitions)")

# %% [markdown]
# ## 2. Training every run
#
# One cached run per (method, domain, view, routing, dynamics): the partially observed
# states grid with the oracle, FB's three routings, the changed-dynamics runs, the memory-model
# comparison and the appendix sweeps (runs shared between experiments are trained once).
# Beside them the **sanity baselines**: uniform-random and all-zero actions scored with the
# same protocol (their actions read no observation, so one score serves every view).

# %%
grid, results = X.run_all(preset, sources, device=device, desc="Chapter 4 runs", **sweep)
all_domains = sorted({run.domain for run in results})
# as many chances as a run, which is scored at the best of its evaluation steps
evaluations = max(len(r["eval_steps"]) for r in results.values())
sanity = X.sanity_scores(preset, all_domains, evaluations=evaluations, desc="sanity baselines", **sweep)


def broken(frame, *compared):
    """The compared methods that fail the sanity check on ``frame``'s settings: a claim that
    compares them is not decided (X.claim's ``broken``)."""
    return X.sanity_failures(frame, sanity, compared)
train_minutes = sum(r["train_seconds"] for r in results.values()) / 60
print(f"{len(results)} training runs; {train_minutes:.1f} min of training (sum over runs)")
report.value("runs.count", len(results))
for exp in X.EXPERIMENTS:
    print(f"  {exp}: {len(grid.runs[exp])} runs")

# %% [markdown]
# ## 3. The failure modes of memory-free FB (Fig. chapter4/bfm-failure-mode)
#
# FB on the walker data seen through `failure_observation` (the thesis's caption: Gaussian
# noise) with the partial view routed to B only (the task is
# misidentified: $z$ is inferred from states B cannot tell apart), to F and π only (the state
# is misidentified: $Q$ and the policy condition on the wrong state), or to all networks;
# the other networks read the true states. The thesis: performance falls in both cases, most
# when all networks see the partial view.

# %%
failure = X.scores_frame(grid, results, "failure")
fail_table = X.iqm_table(failure, ["fb"], by=["route"])
states = X.scores_frame(grid, results, "states")
oracle_rows = states[states["method"] == "oracle"]
oracle_failure = X.iqm_table(oracle_rows[oracle_rows["domain"] == pc.failure_domain], ["oracle"])
oracle_iqm = float(oracle_failure["IQM"].iloc[0]) if len(oracle_failure) else None
report.figure(FIG.failure_mode_figure(fail_table, oracle_iqm), "bfm_failure_mode")
shown = fail_table.assign(route=fail_table["route"].map(X.ROUTE_LABELS)).set_index("route").drop(columns="method")
# the thesis's failure-mode figure gives no numbers; its memory-model figure has FB on the
# flickering views (500k steps, read from its chart), comparable only when this view is that one
shown["thesis"] = [X.thesis_value(thesis, "fig:chapter4/memory-models",
                                  f"exorl-rnd/walker_flickering/{X.ROUTE_REFERENCE[r]}", "FB")
                   if pc.failure_observation == "flickering" else None for r in fail_table["route"]]
display(shown)
report.table(shown, "bfm_failure_mode", caption=f"FB on {pc.failure_observation} {pc.failure_domain}: IQM by "
             "which networks see the partial view (thesis beside where its charts give this view: flickering, "
             "500k steps)")
for r, row in shown.iterrows():
    report.value(f"failure.iqm.{r}", row["IQM"], thesis=row["thesis"])
report.value("failure.oracle_iqm", oracle_iqm,
             thesis=X.thesis_value(thesis, "fig:chapter4/memory-models", "exorl-rnd/walker/MDP", "FB"))
routes_present = set(failure["size"])
if {"all", "f_pi_only", "b_only"} <= routes_present and oracle_iqm is not None:
    hold, parts = X.failure_modes(failure, oracle_rows[oracle_rows["domain"] == pc.failure_domain])
    claim("failure.both_modes_hurt", hold,
                 "FB falls below FB on the MDP whether the partial view reaches F and π, B, or all networks",
                 "; ".join(parts), rule="holds if, for each routing, the 95% CI of P(oracle > FB) lies above 1/2",
                 broken=broken(oracle_rows[oracle_rows["domain"] == pc.failure_domain], "oracle"))

# %% [markdown]
# ## 4. Partially observed states (Fig. chapter4/pomdp-states, Table "partially observed states")
#
# Each method's all-task IQM per (domain, view), divided by the oracle's IQM on that domain
# (the thesis's normalisation); the table adds the raw IQM, the 95% CI and the standard
# deviation over seeds of the all-task IQM (the thesis's table reports standard deviations).

# %%
methods = [m for m in ("fb", "hilp", "fb_stack", "fbm") if m in set(states["method"])]
st_table = X.states_table(states, methods)
report.figure(FIG.states_figure(st_table), "pomdp_states")
shown = st_table.assign(method=st_table["method"].map(L)).set_index(["domain", "dataset", "method"])
shown["thesis (IQM / oracle)"] = [X.thesis_value(thesis, "fig:chapter4/pomdp-states", f"exorl-rnd/{d}_{o}/all-tasks",
                                                 L[m], "iqm_relative_to_FB_on_MDP")
                                  for d, o, m in zip(st_table["domain"], st_table["dataset"], st_table["method"])]
display(shown)
report.table(shown, "partially_observed_states", caption="IQM on noisy / flickering states, its ratio to the "
             "oracle (FB on the MDP) and the std over seeds; the thesis's ratio beside (read from its chart)")
for (d, o, m), row in shown.iterrows():
    report.value(f"states.iqm_over_oracle.{d}.{o}.{m}",
                 None if pd.isna(row["IQM / oracle"]) else row["IQM / oracle"], thesis=row["thesis (IQM / oracle)"],
                 note=None if not pd.isna(row["IQM / oracle"]) else "the oracle's IQM is 0: no ratio")
    report.value(f"states.iqm.{d}.{o}.{m}", row["IQM"])

# %% [markdown]
# **Sanity first**: every method (and the oracle) against uniform-random and zero actions on
# each domain. Then the thesis's claims about partially observed states.

# %%
sanity_table = X.sanity_table(states, sanity, [*methods, "oracle"])
display(sanity_table)
report.table(sanity_table, "sanity", caption="Each method vs uniform-random and zero actions (P(improvement), 95% CI)")
beats = {m: bool(sanity_table.xs(m, level="method")["beats"].all())
         for m in sanity_table.index.get_level_values("method").unique()}
claim("sanity.every_method_beats_random_and_zero", all(beats.values()),
             "Every learnt method beats uniform-random and zero actions on every domain",
             ", ".join(f"{m}: {'yes' if b else 'NO'}" for m, b in beats.items()),
             rule="per domain, the 95% CI of P(method > baseline) lies above 1/2, for both baselines", kind="check")

if "fb" in methods:
    below = X.below_fraction_of(st_table, "fb", 0.5)
    claim("states.fb_below_half_oracle", bool(below.mean() > 0.5),
                 "FB reaches less than 50% of the oracle's IQM in most noisy / flickering settings",
                 ", ".join(f"{d} {o}: upper CI {h:.2f} of the oracle" for (d, o), h in
                           st_table[st_table["method"] == "fb"].set_index(["domain", "dataset"])["high / oracle"].items())
                 + f" ({int(below.sum())} of {len(below)} below 0.5)",
                 rule="holds if in more than half of the (domain, view) settings the upper end of FB's 95% CI "
                      "of IQM is below half the oracle's IQM", broken=broken(states, "oracle"))
for other in ("fb", "fb_stack"):
    if {"fbm", other} <= set(methods):
        poi = X.compare(states, "fbm", other)
        claim(f"states.fbm_beats_{other}", X.better(poi), f"FB-M > {L[other]} on partially observed states",
                     poi_text(poi), rule=f"holds if the 95% CI of P(FB-M > {L[other]}) over every seed x (domain, "
                                         "view, task) lies above 1/2", broken=broken(states, "fbm", other))
if {"fbm", "fb"} <= set(methods):  # the memory effect view by view (flickering: the issue's `default` check)
    for obs in pc.observations:
        view = states[states["observation"] == obs]
        poi = X.compare(view, "fbm", "fb")
        claim(f"states.fbm_beats_fb.{obs}", X.better(poi), f"FB-M > FB on {obs} states", poi_text(poi),
              rule=f"holds if the 95% CI of P(FB-M > FB) over every seed x (domain, task) of the {obs} view "
                   "lies above 1/2", broken=broken(view, "fbm", "fb"))
if "quadruped" in set(states["domain"]) and "fbm" in methods:
    q = states[states["domain"] == "quadruped"]
    poi = X.compare(X.with_oracle(q[q["method"] == "fbm"], q[q["method"] == "oracle"]), "fbm", "oracle")
    claim("states.fbm_near_oracle_quadruped", X.similar(poi) or X.better(poi),
                 "FB-M is close to the oracle on quadruped", poi_text(poi),
                 rule="holds if the 95% CI of P(FB-M > oracle) on quadruped (both views) contains 1/2 or lies above it",
                 broken=broken(q, "fbm", "oracle"))
else:
    print("quadruped is not part of this preset: the claim 'FB-M near the oracle on quadruped' is left unchecked")
    unchecked.append("FB-M is close to the oracle on quadruped (no quadruped runs)")
if "hilp" in methods and len(methods) > 1:
    pois = {m: X.compare(states, m, "hilp") for m in methods if m != "hilp"}
    claim("states.hilp_lowest", all(X.better(p) for p in pois.values()),
                 "HILP scores lowest on partially observed states",
                 "; ".join(f"P({L[m]} > HILP) {poi_text(p)}" for m, p in pois.items()),
                 rule="holds if, for every other method, the 95% CI of P(method > HILP) lies above 1/2",
                 broken=broken(states, *methods))

# %% [markdown]
# ## 5. Partially observed changes in dynamics (Fig. chapter4/generalisation, Table "full changed dynamics")
#
# The methods trained on the RND collections at the training scales (concatenated), with
# the fully observed states (the hidden variable is the dynamics); tested at each test scale.
# The oracle of a test scale is FB trained on data of that scale (×1.0: the MDP's oracle).

# %%
dyn = X.scores_frame(grid, results, "dynamics")
dyn_methods = [m for m in (*pc.methods, "oracle") if m in set(dyn["method"])]
dyn_table = X.dynamics_table(dyn, dyn_methods)
report.figure(FIG.generalisation_figure(dyn_table), "generalisation")
shown = dyn_table.assign(method=dyn_table["method"].map(L)).set_index(["domain", "dataset", "method"])
display(shown)
report.table(shown, "full_changed_dynamics", caption=f"Trained at dynamics x{', x'.join(f'{s:g}' for s in pc.dynamics_train)}"
             f", tested at each scale: IQM (95% CI) and its ratio to that scale's oracle (the thesis reports this "
             f"figure without numbers in the reference table)")
for (d, s, m), row in shown.iterrows():
    report.value(f"dynamics.iqm.{d}.{s}.{m}", row["IQM"], note="no number of the thesis to compare with")
others = [m for m in dyn_methods if m not in ("fbm", "oracle")]
x1 = dyn[dyn["dataset"] == "x1"]  # the sanity baselines are scored at standard dynamics
if "fbm" in dyn_methods and others:
    learnt = dyn[dyn["method"] != "oracle"]
    pois = {(s, m): X.compare(learnt[learnt["dataset"] == s], "fbm", m)
            for s in sorted(set(learnt["dataset"])) for m in others}
    claim("dynamics.fbm_not_worse", all(X.not_worse(p) for p in pois.values()),
                 "FB-M performs similarly to, or better than, every other method under changed dynamics",
                 "; ".join(f"{s}: P(FB-M > {L[m]}) {poi_text(p)}" for (s, m), p in pois.items()),
                 rule="holds if, at every test scale and for every other method, the 95% CI of P(FB-M > method) "
                      "reaches 1/2 or above (no method is significantly better)",
                 broken=broken(x1, "fbm", *others))
    if "hilp" in others:
        pois = {m: X.compare(dyn[dyn["method"] != "oracle"], m, "hilp") for m in dyn_methods
                if m not in ("hilp", "oracle")}
        claim("dynamics.hilp_lowest", all(X.better(p) for p in pois.values()),
                     "HILP is the lowest-scoring method under changed dynamics",
                     "; ".join(f"P({L[m]} > HILP) {poi_text(p)}" for m, p in pois.items()),
                     rule="holds if, for every other method but the oracle, the 95% CI of P(method > HILP) over all "
                          "test scales lies above 1/2", broken=broken(x1, "fbm", *others))
    if {"x1", "x2"} <= set(dyn["dataset"]) and "fb" in others:
        p1 = X.compare(x1, "fbm", "fb")
        p2 = X.compare(dyn[dyn["dataset"] == "x2"], "fbm", "fb")
        claim("dynamics.fbm_gain_largest_in_extrapolation", X.better(p2) and p2[0] > p1[0],
                     "FB-M's advantage over FB is largest in extrapolation (x2.0)",
                     f"x1.0 {poi_text(p1)}; x2.0 {poi_text(p2)}",
                     rule="holds if the 95% CI of P(FB-M > FB) at x2.0 lies above 1/2 and its point estimate exceeds "
                          "that at x1.0", broken=broken(x1, "fbm", "fb"))
    else:
        print("the extrapolation scale (x2.0) is not part of this preset: that claim is left unchecked")
        unchecked.append("FB-M's advantage over FB is largest in extrapolation (no x2.0 test)")

# %% [markdown]
# ## 6. Memory models (Fig. chapter4/memory-models)
#
# FB-M with a GRU, a causal transformer and S4d, each allowed the same hidden-state size,
# on flickering walker with memory (and the partial view) in B only, F and π only, or all;
# memory-free FB with the same routing beside. The thesis: the GRU is best in every routing,
# and training collapses when both F and B get a non-GRU memory model.

# %%
mem = X.scores_frame(grid, results, "memory")
if not mem.empty:
    mem_methods = [m for m in ("fb", "fbm_gru", "fbm_transformer", "fbm_s4d") if m in set(mem["method"])]
    mem_table = X.iqm_table(mem, mem_methods, by=["route"])
    report.figure(FIG.memory_models_figure(mem_table), "memory_models")
    shown = mem_table.assign(method=mem_table["method"].map(L), route=mem_table["route"].map(X.ROUTE_LABELS))
    shown["thesis"] = [X.thesis_value(thesis, "fig:chapter4/memory-models",
                                      f"exorl-rnd/walker_flickering/{X.ROUTE_REFERENCE[r]}",
                                      {"fb": "FB", "fbm_gru": "FB-M(GRU)"}.get(m, ""))
                       for r, m in zip(mem_table["route"], mem_table["method"])]
    shown = shown.set_index(["route", "method"])
    display(shown)
    report.table(shown, "memory_models", caption=f"FB-M's memory models (hidden state {pc.memory_state_size}), "
                 "flickering walker: IQM by routing (thesis beside where it reports a number)")
    for (r, m), row in shown.iterrows():
        report.value(f"memory.iqm.{r}.{m}", row["IQM"], thesis=row["thesis"])
    non_gru = [m for m in ("fbm_transformer", "fbm_s4d") if m in mem_methods]
    if "fbm_gru" in mem_methods and non_gru:
        routes = [r for r in pc.memory_routes if r in set(mem["route"])]
        pois = {(r, m): X.compare(mem[mem["route"] == r], "fbm_gru", m) for r in routes for m in non_gru}
        claim("memory.gru_best", all(X.better(p) for p in pois.values()),
                     "The GRU outperforms the transformer and S4d memory models",
                     "; ".join(f"{X.ROUTE_LABELS[r]}: P(GRU > {L[m]}) {poi_text(p)}" for (r, m), p in pois.items()),
                     rule="holds if, in every routing and for each non-GRU model, the 95% CI of P(GRU > model) over "
                          "seeds x tasks lies above 1/2",
                     broken=sorted({b for r in routes for b in broken(mem[mem["route"] == r], "fbm_gru")}))
        if "all" in set(mem["route"]):
            allr = mem[mem["route"] == "all"]
            col = {m: X.collapsed(allr, sanity, m) for m in ["fbm_gru", *non_gru]}
            # the thesis: non-GRU models do reasonably with memory in F or B alone, and a
            # collapse is told apart from learning nothing only where the GRU's run learns
            single = {(m, r): X.collapsed(mem[mem["route"] == r], sanity, m) for m in non_gru
                      for r in ("b_only", "f_pi_only") if r in set(mem["route"])}
            claim("memory.non_gru_both_collapse",
                  not col["fbm_gru"] and all(col[m] for m in non_gru) and not any(single.values()),
                         "Training collapses when both F and B use a non-GRU memory model",
                         ", ".join(f"{L[m]} (memory in all): {'collapsed' if c else 'beats random actions'}"
                                   for m, c in col.items())
                         + "".join(f", {L[m]} ({X.ROUTE_LABELS[r]}): {'collapsed' if c else 'beats random actions'}"
                                   for (m, r), c in single.items()),
                         rule="a run 'collapses' when the 95% CI of P(run > uniform-random actions) does not lie above "
                              "1/2; holds if every non-GRU model with memory in all networks collapses while the GRU's "
                              "does not and the non-GRU models with memory in B only or F and π only do not (where the "
                              "GRU's run also fails to beat random actions, a collapse cannot be told from learning "
                              "nothing, and the claim does not hold)")
else:
    print("the memory-model comparison is not part of this preset")
    unchecked += ["The GRU outperforms the transformer and S4d memory models (no comparison runs)",
                  "Training collapses when both F and B use a non-GRU memory model (no comparison runs)"]

# %% [markdown]
# ## Appendix: context length (Fig. appendix/context sweep) and POMDP hyperparameters (Fig. appendix/pomdp hyperparameters)
#
# FB-M on walker (the views of `context_observations`: the thesis's noisy and flickering)
# with the context length $L$ of F and π swept (B memory-free on the true states), and of B
# swept (F and π memory-free on the true states); FB on walker
# with noisy σ and flickering p swept.

# %%
sweeps, xlabels = {}, {}
for exp, name, xl in (("context_f", "context L of F and π", "L"), ("context_b", "context L of B", "L"),
                      ("pomdp", "POMDP hyperparameters", "σ (noisy) / p (flickering)")):
    if grid.runs[exp]:
        sweeps[name], xlabels[name] = X.sweep_table(X.scores_frame(grid, results, exp)), xl
for name, t in sweeps.items():
    shown = t.assign(method=t["method"].map(L)).set_index(["observation", "value", "method"])
    display(shown)
    key = {"context L of F and π": "context_sweep_f", "context L of B": "context_sweep_b"}.get(name, "pomdp_hyperparameters")
    report.table(shown, key, caption=f"IQM vs {name} (walker)")
ctx_tables = {k: v for k, v in sweeps.items() if k.startswith("context")}
if ctx_tables:
    report.figure(FIG.sweep_figure(ctx_tables, xlabels), "context_sweep")
if "POMDP hyperparameters" in sweeps:
    report.figure(FIG.sweep_figure({"POMDP hyperparameters": sweeps["POMDP hyperparameters"]}, xlabels),
                  "pomdp_hyperparameters")
if not sweeps:
    print("the appendix sweeps are not part of this preset (see `full`)")

# %% [markdown]
# ## Verdicts
#
# Claims of the thesis first (with this run's evidence and the rule that decides them),
# then checks of the implementation.

# %%
verdicts = report.claims_frame()
display(verdicts)
report.table(verdicts, "verdicts", caption="Chapter 4 claims checked at this preset")
wall = (time.perf_counter() - t_start) / 60
report.value("wall_time_minutes", wall, note="this execution (cached runs load instantly)")
report.value("claims_not_checked", "; ".join(unchecked) or "none",
             note="claims of the thesis this preset has no runs for")
report.write()
print(f"{(verdicts['holds'] == 'yes').sum()} of {len(verdicts)} verdicts hold at preset {PRESET!r}; {wall:.1f} min; "
      f"not checked at this preset: {'; '.join(unchecked) or 'none'}")
pool.shutdown()
