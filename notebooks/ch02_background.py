# %% [markdown]
# # Chapter 2 — Background, demonstrated
#
# Runnable versions of the ideas *On Zero-Shot Reinforcement Learning* builds on
# (Chapter 2 of the thesis), each with a figure and the numbers behind it:
#
# 1. **MDPs and value functions** — value iteration and the Bellman optimality equation;
#    Q-learning vs policy gradients (§2.1.3–2.1.4).
# 2. **Overestimation** — a single critic vs TD3's clipped double-Q (§2.1.4, Eq. TD3 critic loss).
# 3. **Multi-step models** — the successor representation in closed form, successor
#    features learned from data, and a forward-backward model that solves new tasks
#    zero-shot (§2.1.6).
# 4. **Offline RL** — trajectory stitching, and the behaviour-cloning ↔ RL continuum (§2.2).
# 5. **One-step model-based control** — random shooting vs CEM vs MPPI (§2.1.5).
# 6. **Memory** — a partially observed task that needs it (§2.1.2, §2.3.2).
#
# Chapter 2 reports no numbers of its own, so nothing here is compared with a thesis
# number; each section instead checks the qualitative claim the thesis makes and records a
# verdict. Every number shown is computed below and stored in `values.json`.

# %% tags=["parameters"]
PRESET = "default"
DEVICE = "auto"
EXECUTOR = "local"
EXECUTOR_OPTIONS = {}  # submitit options (the --slurm-* flags of regenerate) for EXECUTOR "submitit"
OUT_DIR = None  # None: _build/direct/<preset>/chNN/; regenerate --preset default: figures/chNN/
RESULTS_DIR = None  # None: $THESISLIB_RESULTS, else results/ (relative paths: from the repo root)
PROGRESS = True

# %%
import numpy as np
from IPython.display import display

from thesislib.background import experiments as X
from thesislib.background import figures as FIG
from thesislib.plotting import set_style
from thesislib.presets import get_preset
from thesislib.regenerate import notebook_paths
from thesislib.report import Report
from thesislib.sweep import make_executor
from thesislib.utils import resolve_device

preset = get_preset(PRESET)
bg = preset.background
# the device of every neural-network run ("auto": CUDA when present); part of each run's key
device = resolve_device(DEVICE, EXECUTOR)
OUT_DIR, RESULTS_DIR = notebook_paths(2, PRESET, OUT_DIR, RESULTS_DIR)  # absolute, from the repo root
# one pool for the whole notebook: workers start once
pool = make_executor(EXECUTOR, folder=RESULTS_DIR / "submitit", **EXECUTOR_OPTIONS)
sweep = dict(executor=pool, store=RESULTS_DIR, progress=PROGRESS)
report = Report(OUT_DIR, chapter=2, preset=PRESET)
set_style()
print(f"preset {preset.name!r}: {preset.description}; seeds {bg.seeds}; device {device}")
print(f"writing to {OUT_DIR}; results cache {RESULTS_DIR}")

# %% [markdown]
# ## 1. MDPs, value iteration and the Bellman optimality equation
#
# The gridworld below is an MDP $\mathcal{M} = \{\mathcal{S}, \mathcal{A}, P, R, \rho_0\}$:
# four moves that slip in a random direction 10% of the time, reward $R(s_{t+1}) = 1$ on
# entering the goal **G** (which ends the episode) and $\gamma = 0.95$. Value iteration
# applies the Bellman optimality operator
# $Q(s,a) \leftarrow \mathbb{E}_{s'}[R(s') + \gamma \max_{a'} Q(s', a')]$ until it reaches
# its fixed point $Q^*$; the operator is a $\gamma$-contraction, so the change per sweep
# shrinks at least as fast as $\gamma^k$.

# %%
vi = X.value_iteration_demo(bg)
report.value("vi.iterations", vi["iterations"], note="sweeps to a change < 1e-10")
report.value("vi.bellman_residual", vi["bellman_residual"], note="max |Q - T*Q| at the fixed point")
report.value("vi.optimal_return", vi["optimal_return"], note="J(pi*) from the start state")
report.check("vi.fixed_point", vi["bellman_residual"] < 1e-8,
             "value iteration converges to a Q that satisfies the Bellman optimality equation",
             f"residual {vi['bellman_residual']:.1e} after {vi['iterations']} sweeps",
             rule="iteration stops once a sweep changes Q by < 1e-10, so the residual |Q - T*Q| is "
                  "at most gamma * 1e-10; 1e-8 leaves two orders of magnitude for float rounding")
report.figure(FIG.value_iteration_figure(vi), "value_iteration")

# %% [markdown]
# **Q-learning vs REINFORCE.** The thesis notes that value-based methods "can arrive at
# the optimal policy using an order of magnitude less data than methods that attempt to
# extract the optimal policy directly". Both learners get the same environment steps;
# we track the exact return $J(\pi)$ of the current (greedy, resp. softmax) policy.

# %%
control = X.control_curves(bg, desc="Q-learning vs REINFORCE", **sweep)
reach = X.steps_to_fraction(control, 0.9)
for method, g in control[control.step == control.step.max()].groupby("method"):
    m, lo, hi = X.seed_mean_ci(g["return"])
    report.value(f"control.final_return.{method}", m, note=f"95% CI [{lo:.3f}, {hi:.3f}], "
                 f"after {control.step.max()} steps; J* = {vi['optimal_return']:.3f}")
summary = reach.groupby("method")["steps"].agg(["median", lambda s: int(s.isna().sum())])
summary.columns = ["median steps to 90% of J*", "seeds that never got there"]
display(summary)
for method, row in summary.iterrows():
    report.value(f"control.steps_to_90pct.{method}",
                 None if np.isnan(row.iloc[0]) else float(row.iloc[0]),
                 note=f"{int(row.iloc[1])} seed(s) never reached 90% of J*")
q_steps = reach[reach.method == "Q-learning"]["steps"].fillna(np.inf).median()
pg_steps = reach[reach.method == "REINFORCE"]["steps"].fillna(np.inf).median()
report.claim("control.value_based_more_efficient", q_steps < pg_steps,
             "Q-learning reaches a near-optimal policy with fewer samples than a policy-gradient method",
             f"median steps to 90% of J*: Q-learning {q_steps:g}, REINFORCE {pg_steps:g}")
report.figure(FIG.control_figure(control), "control_sample_efficiency")

# %% [markdown]
# ## 2. Overestimation: one critic vs TD3's clipped double-Q
#
# With a single critic, the actor climbs the critic's positive errors and the bootstrapped
# target $r + \gamma Q_{\phi^-}(s', \pi(s') + \epsilon)$ carries them forward. TD3 replaces
# the target by $r + \gamma \min_{i=1,2} Q_{\phi_i^-}(s', \pi(s') + \epsilon)$. On a
# 4-dimensional reaching task with noisy rewards we compare the critic's value of its own
# policy, $Q_1(s, \pi(s))$, with the true discounted return of $\pi$ from the same states.

# %%
over = X.overestimation_curves(bg, device=device, desc="overestimation", **sweep)
late = over[over.step > over.step.max() / 2].groupby(["critic", "seed"])["bias"].mean().reset_index()
bias = {}
for critic, g in late.groupby("critic"):
    m, lo, hi = X.seed_mean_ci(g["bias"])
    bias[critic] = m
    report.value(f"overestimation.bias.{critic}", m,
                 note=f"mean of Q_pred - true return over the second half of training; 95% CI [{lo:.2f}, {hi:.2f}]")
report.claim("overestimation.td3_reduces_bias",
             bias["clipped double-Q (TD3)"] < bias["single critic"],
             "clipped double-Q reduces the overestimation of a single critic",
             f"bias: single {bias['single critic']:.2f}, clipped double-Q {bias['clipped double-Q (TD3)']:.2f}")
report.figure(FIG.overestimation_figure(over), "td3_overestimation")

# %% [markdown]
# ## 3. Successor representations, successor features and FB
#
# The SR of a policy, $M^\pi(s_0, a_0, s) = \mathbb{E}[\sum_t \gamma^t \mathbf{1}(s_{t+1} = s)]$,
# is in closed form $M^\pi = P (I - \gamma P_\pi)^{-1}$ in a tabular MDP, and gives the
# value of *any* reward linearly: $Q^\pi_R = M^\pi R$ (Eq. SR→Q). Successor features
# $\psi^\pi(s, a) = \mathbb{E}[\sum_t \gamma^t \varphi(s_{t+1})]$ can be learned by TD from
# reward-free data; then $Q^\pi_R = \psi^{\pi\top} w_R$ with $w_R$ fitted by least squares to
# reward-labelled states. Below: the uniform policy in the gridworld, three rewards
# (the goal, a dense reward, a random reward), errors relative to exact policy evaluation.

# %%
succ = X.successor_demo(bg)
display(succ["table"])
for reward, row in succ["table"].iterrows():
    report.value(f"successor.sr_error.{reward}", row["SR max error"], note="closed-form SR vs policy evaluation")
    report.value(f"successor.sf_error.{reward}", row["SF max error"],
                 note=f"SFs by TD from {bg.sr_transitions} transitions")
report.check("successor.sr_exact", succ["table"]["SR max error"].max() < 1e-9,
             "Q^pi_R = M^pi R holds exactly for every reward", f"max relative error {succ['table']['SR max error'].max():.1e}",
             rule="both sides solve a linear system in float64 (relative rounding ~1e-16 times the "
                  "condition number of I - gamma P_pi, at most (1 + gamma)/(1 - gamma) = 39); 1e-9 "
                  "is far above rounding and far below any modelling error")

# %% [markdown]
# **Forward-backward representations** learn $M^{\pi_z}(s_0, a_0, \mathrm{d}s) \approx
# F(s_0, a_0, z)^\top B(s) \rho(\mathrm{d}s)$ for the whole family of policies
# $\pi_z(s) = \arg\max_a F(s, a, z)^\top z$, from reward-free transitions only. A new
# task is then solved *zero-shot*: label states with the reward, infer
# $z_R = \mathbb{E}_{s \sim \rho}[R(s) B(s)]$, act with $\pi_{z_R}$. We score four
# goal-reaching tasks (reward 1 for being at the goal) by the exact return of $\pi_{z_R}$,
# normalised so that 0 is the uniform random policy and 1 the optimal policy.

# %%
fb = X.fb_zero_shot(bg, device=device, desc="FB", **sweep)
per_seed = fb.groupby("seed")["normalised"].mean()
m, lo, hi = X.seed_mean_ci(per_seed)
report.value("fb.zero_shot_normalised_return", m, note=f"mean over 4 goals; 95% CI over seeds [{lo:.2f}, {hi:.2f}]")
report.value("fb.q_correlation", fb["q_correlation"].mean(),
             note="corr. of F(s,a,z)^T E[R B] with the exact Q of pi_z")
display(fb.groupby("goal")[["return_fb", "return_optimal", "return_random", "normalised"]].mean())
report.claim("fb.zero_shot", lo > 0.25,
             "FB trained without rewards solves unseen goal-reaching tasks zero-shot far better than chance",
             f"normalised return {m:.2f} (95% CI [{lo:.2f}, {hi:.2f}])",
             rule="0 is the uniform random policy and 1 the optimal one; 'far better than chance' is "
                  "read as the lower end of the 95% CI over seeds at least a quarter of the way to optimal")
report.figure(FIG.successor_figure(succ, fb), "successor_fb")

# %% [markdown]
# ## 4. Offline RL
#
# **Trajectory stitching.** None of the three dataset trajectories goes from start to
# goal by the shortest path, but together they contain it. Q-learning on the dataset
# alone (reward −1 per step) combines sub-trajectories into the shortest path; behaviour
# cloning copies the dataset's wandering.

# %%
stitch = X.stitching_demo()
report.value("stitching.q_learning_steps", stitch["q_steps"], note=f"shortest path: {stitch['shortest']}")
report.value("stitching.bc_expected_steps", stitch["bc_steps"], note="given success, exact")
report.value("stitching.bc_success_probability", stitch["bc_success"], note="within 20 steps")
report.claim("stitching.q_stitches", stitch["q_steps"] == stitch["shortest"],
             "offline Q-learning stitches sub-optimal trajectories into the optimal one",
             f"{stitch['q_steps']} steps vs shortest {stitch['shortest']}; BC {stitch['bc_steps']:.1f}")
report.figure(FIG.stitching_figure(stitch), "trajectory_stitching")

# %% [markdown]
# **The behaviour-cloning ↔ RL continuum.** A noisy behaviour policy walks around a pit
# to the goal; the dataset never enters the pit. On the same data we train behaviour
# cloning, TD3-BC $\mathcal{L}(\theta) = -\mathbb{E}[\lambda Q(s, \pi(s)) - (\pi(s) - a)^2]$
# for a sweep of $\lambda$ (λ = 0 is BC; λ → ∞ is RL), CQL, and offline TD3 without any
# constraint. The unconstrained learners query $Q$ at actions the data never took,
# overestimate them and take the short cut through the pit.

# %%
cont = X.continuum_results(bg, device=device, desc="offline continuum", **sweep)
table = (cont.groupby(["order", "method"])[["return", "overestimation", "pit_rate"]].mean()
         .reset_index(level=0, drop=True))
display(table)
report.table(table, "offline_continuum", caption="BC <-> RL continuum on the pit task (mean over seeds)")
for method, row in table.iterrows():
    report.value(f"continuum.return.{method}", row["return"])
    report.value(f"continuum.overestimation.{method}", row["overestimation"])
naive, bc = table.loc["Offline TD3 (naive)"], table.loc["BC"]
report.claim("continuum.naive_overestimates", naive["overestimation"] > max(bc["overestimation"], table.loc["CQL", "overestimation"]),
             "naive offline RL overestimates out-of-distribution actions; BC and CQL do not",
             f"overestimation: naive {naive['overestimation']:.2f}, BC {bc['overestimation']:.2f}, CQL {table.loc['CQL', 'overestimation']:.2f}")
best = table["return"].idxmax()
report.claim("continuum.middle_best", best not in ("BC", "Offline TD3 (naive)"),
             "the best offline method sits between behaviour cloning and unconstrained RL",
             f"best return: {best} ({table['return'].max():.2f}); BC {bc['return']:.2f}, naive {naive['return']:.2f}")
report.figure(FIG.continuum_figure(cont), "offline_continuum")

# %% [markdown]
# ## 5. One-step model-based control: random shooting vs CEM vs MPPI
#
# A neural dynamics model of a pendulum is fitted by maximum likelihood on random
# transitions and used for model-predictive control (Eq. MPC): at every step the planner
# searches action sequences of horizon 15 under the model and executes the first action.
# At an equal number of evaluated sequences, CEM and MPPI's iterative refinement should
# beat random shooting.

# %%
plan = X.planning_results(bg, device=device, desc="planners", **sweep)
ptable = plan.pivot_table(index="planner", columns="budget", values="return", aggfunc="mean")
display(ptable)
report.table(ptable, "planning", caption="Episode return of MPC on the pendulum swing-up")
report.value("planning.model_mse", plan["model_mse"].max(), note="held-out MSE of the learned model")
for (planner, budget), g in plan.groupby(["planner", "budget"]):
    report.value(f"planning.return.{planner}.{budget}", g["return"].mean())
b = max(bg.planner_budgets)
rs, iterative = ptable.loc["random shooting", b], max(ptable.loc["CEM", b], ptable.loc["MPPI", b])
report.claim("planning.iterative_beats_rs", iterative > rs,
             "CEM/MPPI beat random shooting at the same planning budget",
             f"budget {b}: random shooting {rs:.0f}, best of CEM/MPPI {iterative:.0f}")

report.figure(FIG.planning_figure(plan), "planners")

# %% [markdown]
# ## 6. Memory under partial observability
#
# In the cue-recall POMDP the cue is visible only at $t = 0$; the decision comes
# `memory_delay` steps later. A memoryless policy $\pi(a \mid o_t)$ cannot beat chance;
# a GRU memory model $h_t = f(o_t, h_{t-1})$ (Eq. memory model) can. This is the failure
# mode, and the fix, that Chapter 4 studies for zero-shot RL.

# %%
mem = X.memory_curves(bg, device=device, desc="memory", **sweep)
fin = mem[mem["update"] == mem["update"].max()]
rates = {}
for policy, g in fin.groupby("policy"):
    m, lo, hi = X.seed_mean_ci(g["success"])
    rates[policy] = m
    report.value(f"memory.success.{policy}", m, note=f"95% CI [{lo:.2f}, {hi:.2f}]")
report.claim("memory.gru_solves", rates["GRU (memory)"] > 0.9 and rates["MLP (memoryless)"] < 0.6,
             "a memory model solves the POMDP; a memoryless policy stays at chance",
             f"success: GRU {rates['GRU (memory)']:.2f}, MLP {rates['MLP (memoryless)']:.2f}",
             rule="two equally likely cues, so chance is 0.5 and no memoryless policy beats it in "
                  "expectation; each rate is a mean over 1024 evaluation episodes per seed (standard "
                  "error <= 0.5/sqrt(1024) = 0.016 for one seed), so 0.6 is > 6 standard errors above "
                  "chance and 'solves' is read as at most 1 wrong choice in 10 (> 0.9)")
report.figure(FIG.memory_figure(mem), "memory")

# %% [markdown]
# ## Verdicts
#
# Each `claim` row is one qualitative claim of Chapter 2, tested on this run. At the
# `smoke` preset the experiments are far too small for the effects to show, so "NO" there
# is expected; at `default` every claim should hold. The `check` rows come after: they
# verify identities of the implementation (a fixed point reached, a closed form matching
# exact evaluation), which must hold at any size and say nothing about the thesis. The
# `rule` column says why a threshold is where it is; claims without one compare two
# measured numbers directly.

# %%
verdicts = report.claims_frame()
display(verdicts)
report.table(verdicts, "verdicts", caption="Chapter 2 claims checked at this preset")
print("wrote", report.write())
pool.shutdown()
