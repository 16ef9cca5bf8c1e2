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
import time

from IPython.display import display

from thesislib.experiments import ch04 as X
from thesislib.experiments import ch04_sections as S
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
# a verdict; with one seed the CI over seeds has no width, so no claim holds (X.claim says so)
one_seed = len(preset.seeds) < 2  # a bootstrap over one seed has no width: nothing is decided
unchecked = []  # the thesis's claims this preset has no runs for (listed beside the verdicts)
print(f"preset {preset.name!r}: seeds {preset.seeds}; device {device}; {fb_cfg.learning_steps:,} learning steps, "
      f"batch {fb_cfg.batch_size}, d = {fb_cfg.d}, F/B widths {fb_cfg.forward_hidden}/{fb_cfg.backward_hidden}; "
      f"embedding {fb_cfg.memory_embed}, GRU {fb_cfg.gru_hidden}, context L = {fb_cfg.context_length} (F/π) / {fb_cfg.context_length_backward} (B); "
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
S.failure_modes(grid, results, pc, report, thesis, sanity, one_seed)

# %% [markdown]
# ## 4. Partially observed states (Fig. chapter4/pomdp-states, Table "partially observed states")
#
# Each method's all-task IQM per (domain, view), divided by the oracle's IQM on that domain
# (the thesis's normalisation); the table adds the raw IQM, the 95% CI and the standard
# deviation over seeds of the all-task IQM (the thesis's table reports standard deviations).
#
# **Sanity first**: every method (and the oracle) against uniform-random and zero actions on
# each domain; then the thesis's claims about partially observed states.

# %%
S.partial_states(grid, results, pc, report, thesis, sanity, one_seed, unchecked)

# %% [markdown]
# ## 5. Partially observed changes in dynamics (Fig. chapter4/generalisation, Table "full changed dynamics")
#
# The methods trained on the RND collections at the training scales (concatenated), with
# the fully observed states (the hidden variable is the dynamics); tested at each test scale.
# The oracle of a test scale is FB trained on data of that scale (×1.0: the MDP's oracle).

# %%
S.changed_dynamics(grid, results, pc, report, thesis, sanity, one_seed, unchecked)

# %% [markdown]
# ## 6. Memory models (Fig. chapter4/memory-models)
#
# FB-M with a GRU, a causal transformer and S4d, each allowed the same hidden-state size,
# on flickering walker with memory (and the partial view) in B only, F and π only, or all;
# memory-free FB with the same routing beside. The thesis: the GRU is best in every routing,
# and training collapses when both F and B get a non-GRU memory model.

# %%
S.memory_models(grid, results, pc, report, thesis, sanity, one_seed, unchecked)

# %% [markdown]
# ## Appendix: context length (Fig. appendix/context sweep) and POMDP hyperparameters (Fig. appendix/pomdp hyperparameters)
#
# FB-M on walker (the views of `context_observations`: the thesis's noisy and flickering)
# with the context length $L$ of F and π swept (B memory-free on the true states), and of B
# swept (F and π memory-free on the true states); FB on walker
# with noisy σ and flickering p swept.

# %%
S.sweeps(grid, results, report)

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
print(f"{report.summary()} at preset {PRESET!r}; {wall:.1f} min; "
      f"not checked at this preset: {'; '.join(unchecked) or 'none'}")
pool.shutdown()
