# %% [markdown]
# # Chapter 5 — Zero-shot building control with no prior data (PEARL)
#
# PEARL controls a building's HVAC with no prior data: a three-hour *commissioning
# period* of max-variance system identification (the agent explores where its
# probabilistic ensemble is most uncertain, refitting after every step), then MPPI
# planning with trajectory sampling to maximise the reward
# $R = -\phi \cdot \text{energy} \cdot \text{carbon} + \sum_i \text{Temp}^i$ (Appendix A),
# with one model update per simulated day (Algorithm "PEARL").
#
# **Buildings.** The thesis's three Energym buildings (Mixed-Use and Offices in Athens,
# Seminar Centre in Billund) run on EnergyPlus 25.2 after the package's own 9.5 → 25.2
# transition; their files ship with the package (Energym's, BSD-3, see
# `thesislib/envs/buildings/data/energym/README.md`; `$THESISLIB_ENERGYM` points at
# another copy). The package's default building — Sinergym's 18-zone ASHRAE OfficeMedium,
# one setpoint per conditioned zone, in a Mediterranean (Athens-like) and a cold
# (Billund-like) climate — runs beside them. `BUILDINGS` chooses the buildings (None: the
# preset's); a building whose files are missing stops the notebook before any run. Grid carbon intensity is our own
# hourly series for Greece and Denmark 2017. Natural gas counts at a constant combustion
# factor in the emissions term (the thesis's reward counts only electricity; see
# `thesislib.envs.buildings.reward`).
#
# **How faithful the buildings are.** All three Energym buildings run a full year on
# EnergyPlus 25.2 without fatal errors and respond to their setpoints
# (`benchmarks/bench_buildings.py`). Two caveats: EnergyPlus 25.2 rejects the Mixed-Use
# VRF's `Scheduled` master-thermostat priority (EnergyPlus issue #11610), so it runs with
# `LoadPriority`; and the Seminar Centre uses about five times the electricity that the
# thesis's emissions imply (its heat-pump water heaters report outlet air below the dew
# point and probably fall back on resistance heating) — its numbers (at `full` only) are
# not comparable with the thesis's until that is understood.
#
# **Comfort zones.** Comfort (the reward's temperature term and the infraction metric)
# is scored over the zones a thermostat is named after — Energym's controlled-zone
# temperature outputs, as in the thesis's code: Mixed-Use's 8 (TZ2–TZ5, TZ8–TZ11 for the
# Z02–Z05, Z08–Z11 thermostats; TZ1, TZ12 and TZ6, TZ7 only share the Z03 and Z05
# thermostats and Energym scores none of them), every zone of the Offices (14), the
# Seminar Centre (18) and the OfficeMedium (18), which have one thermostat per zone.
#
# **Controllers.** Three sanity baselines that every learner must beat — every action held
# at mid-range (`Constant`), actions drawn uniformly from their range (`Random`), and the
# `Blind planner`: PEARL's own MPPI search (its horizon, 25 candidates, 5 iterations,
# elites, temperature, start μ⁰ = 0 and spread σ⁰ = 0.25) with every candidate scored by
# independent noise instead of the model, so it executes PEARL's search noise around
# mid-range (mean step change 0.25 per setpoint) and PEARL beats it only where its
# model's predictions steer the search; the
# RBC (Appendix C: ±0.5 °C thermostat nudges; the Mixed-Use AHUs' flow rates and
# temperatures held at Energym's defaults, flow 1 and 20 °C, inside Energym's bounds of
# [0, 1] and [10, 30] °C, which are also the action bounds); PPO and SAC (stable-baselines3 with the
# Appendix C hyperparameters, one policy update per simulated day); MPC-DNN
# (deterministic network + random shooting); PEARL; the Oracle (SAC with the tuned
# Appendix C hyperparameters, pre-trained for `oracle_periods` passes over the same
# building and period, then frozen); and the agent-decomposition variants. Beside them, the
# **non-learning frontier**: Constant controllers swept over the thermostat setpoints (and,
# in Mixed-Use, the air handlers' flows and supply temperatures), and the RBC with its AHU
# flow at mid-range (a sensitivity row: how much of a cut against the RBC is the RBC's
# operating point).
#
# **PEARL's model** normalises every observation with fixed physical bounds (Energym's
# variable bounds) to [−1, 1], never with statistics of the data collected so far; the
# calendar features are advanced analytically in rollouts (not learned); the mean of the
# next normalised state is bounded and sampled states are clipped to the bounds (SPEC,
# Appendix C). Predicting the change of each observation instead (`PEARLConfig.predict_delta`)
# was measured: it follows EnergyPlus's heating response in the cold office better, but a
# whole `default` run of this notebook with it held fewer checks (README, "Chapter 5"),
# so the thesis's next-state target is kept. **Planner.** MPPI as the thesis's Eq. "mppi update" (after Hansen et al.
# 2022): $U = 25$ candidates from $\mathcal{N}(\mu, \sigma)$, the top 20% re-weighted by
# $\exp(\tau \, z)$ and momentum 0.1 on the mean, 5 iterations; every control step starts
# from the thesis's initial Gaussian, $\mu^0 = 0$ (mid-range setpoints) and $\sigma^0 = 0.25$,
# as the thesis's code does. Trajectory sampling uses Appendix C's $M = 10$ particles at
# `long` and `full`; `default` uses $M = 5$, one per ensemble member
# (`presets.DEFAULT_PEARL_PARTICLES`), which halves PEARL's planning so that the chapter
# fits its 90 minutes on 2 cores (docs/ch05.md, "Cost"). Warm-starting from the shifted last plan (Hansen et al. 2022;
# `PEARLConfig.warm_start`, this package's earlier choice) made PEARL execute noise: in
# every setpoint the model is indifferent to, each step's elite noise was carried into the
# next step's start, so the executed setpoints random-walked towards their bounds
# (README, "Chapter 5").
# Deviations from the thesis's text: (i) $z$ is an elite's return *standardised over the
# elites* (the thesis writes $e^{\tau G}$ of the raw return, which with returns of order
# $10^2$–$10^4$ puts all the weight on one elite), $\tau = 2$ (`PEARLConfig.temperature`);
# (ii) particle $m$ is tied to ensemble member $m \bmod K$ for the whole plan rather than assigned at random each iteration (the
# same number of particles per member either way); (iii) particles share their noise
# across candidates (common random numbers) so candidates are compared on the same
# sampled futures; (iv) the current mean is kept among the candidates; (v) $\sigma$ is
# refitted to the elites without momentum and samples are clipped to $[-1, 1]$ (the thesis's
# code puts its momentum on $\sigma$ too and samples a truncated normal).

# %% tags=["parameters"]
PRESET = "default"
DEVICE = "auto"
EXECUTOR = "local"
EXECUTOR_OPTIONS = {}  # submitit options (the --slurm-* flags of regenerate) for EXECUTOR "submitit"
OUT_DIR = None  # None: _build/direct/<preset>/chNN/; regenerate --preset default: figures/chNN/
RESULTS_DIR = None  # None: $THESISLIB_RESULTS, else results/ (relative paths: from the repo root)
PROGRESS = True
BUILDINGS = None  # None: the preset's (its OfficeMedium climates, then its Energym buildings); else a list of names

# %%
import pandas as pd
from IPython.display import display

from thesislib.envs.buildings import check_buildings
from thesislib.experiments import ch05 as X
from thesislib.experiments import ch05_figures as FIG
from thesislib.plotting import set_style
from thesislib.presets import get_preset
from thesislib.reference import thesis_reported
from thesislib.regenerate import notebook_paths
from thesislib.report import Report
from thesislib.sweep import make_executor
from thesislib.utils import resolve_device

preset = get_preset(PRESET)
bcfg = preset.buildings
OUT_DIR, RESULTS_DIR = notebook_paths(5, PRESET, OUT_DIR, RESULTS_DIR)  # absolute, from the repo root
print(f"writing to {OUT_DIR}; results cache {RESULTS_DIR}")
report = Report(OUT_DIR, chapter=5, preset=PRESET)
set_style()
pool = make_executor(EXECUTOR, folder=RESULTS_DIR / "submitit", **EXECUTOR_OPTIONS)
# learning controllers (PEARL, MPC-DNN, SAC, PPO, the Oracle) run on this device; part of each run's key
device = resolve_device(DEVICE, EXECUTOR)
# every building's files are checked now: a missing one is an error, never a building left out
buildings = check_buildings([f"office_{c}" for c in bcfg.climates] + list(bcfg.buildings)
                            if BUILDINGS is None else BUILDINGS)
# the decomposition table and system-ID figure use the preset's building when it is run, else the first one
decomposition_building = bcfg.decomposition_building if bcfg.decomposition_building in buildings else buildings[0]
print(f"preset {preset.name!r}: {bcfg.simulated_days} simulated days from {bcfg.start}, {bcfg.runs} run(s); "
      f"buildings {buildings} (decomposition and system ID: {decomposition_building}); device {device}")
pc = bcfg.pearl
print(f"PEARL's planner: {pc.candidates} candidates x {pc.particles} particles x {pc.mppi_iterations} MPPI iterations "
      f"over {pc.horizon_minutes} min, a {pc.ensemble}-member ensemble (Appendix C: 25 x 10 x 5 over 300 min, 5 members)")

# %% [markdown]
# ## Runs
#
# Each (controller, building, seed) is one cached run: the controller acts every 10
# minutes for the simulated period. The commissioning steps are not scored, for any
# controller. The decomposition variants run in one building.

# %%
grid = X.build_grid(bcfg, buildings, decomposition_building, device)
building_results, sysid_results = X.run_all(grid, executor=pool, store=RESULTS_DIR, progress=PROGRESS,
                                            desc="building runs")
runs = X.runs_frame(grid.building, building_results)
main = X.main_runs(runs, bcfg.controllers)

# %% [markdown]
# ## Table: emissions, temperature infractions, latency, reward (mean and 95% CI over runs)
#
# Emissions, reward and both comfort metrics (the share of days whose mean temperature
# leaves [19, 24] °C, and the share of control steps that do) cover the same evaluation
# period, after commissioning, of the simulated days; the thesis's numbers are one year in
# its buildings. Each cell is the mean over
# runs and its 95% Student-t interval (:func:`thesislib.stats.t_interval`: at 2 runs a
# percentile bootstrap is their min and max); a controller run once (the Oracle, or any
# at `smoke`) has an interval of one point. Latency is a
# measurement of this machine's CPU, not a claim.

# %%
cis = X.intervals(main)
table = X.results_table(cis)
display(table)
flat = X.means(table)
report.table(X.flat_table(table), "results", caption="Chapter 5 controllers (mean over runs and 95% Student-t interval, "
             "evaluation period)")
for (building, ctrl), row in flat.iterrows():
    for metric in X.METRICS:
        report.value(f"{building}.{ctrl}.{metric}", row[metric])
print("The thesis's numbers (its Energym buildings, one year, 3 runs):")
display(thesis_reported(chapter=5, artefact="table:chapter5/results").pivot_table(
    index=["setting", "method"], columns="metric", values="value"))

# %% [markdown]
# ## The Oracle's pre-training
#
# The Oracle must beat Random and Constant to mean anything; where it does not, its
# pre-training curve says which part falls short. Each pass over the period is the
# exploring, learning SAC's reward summed over the whole period; the last row is the
# frozen, deterministic pass that is scored, on the same basis (commissioning day
# included, unlike the results table).

# %%
oracle_curves = {b: X.oracle_pretraining(runs, b) for b in buildings}
oracle_table = pd.concat(oracle_curves, names=["building", "row"]).reset_index(level="row", drop=True)
if not oracle_table.empty:
    display(oracle_table.reset_index().pivot_table(index=["pass", "deployed"], columns="building", values="reward"))
    report.table(oracle_table.round(1), "oracle_pretraining", caption="The Oracle's whole-period reward per "
                 "pre-training pass (mean over its runs) and in its scored deterministic pass (deployed)")
    for b, c in oracle_curves.items():
        for _, row in c.iterrows():
            report.value(f"{b}.oracle.{'deployed' if row['deployed'] else 'pass_%d' % row['pass']}", row["reward"])

# %% [markdown]
# ## Figure and table: the non-learning frontier
#
# Every controller's emissions against its comfort penalty (the reward's temperature term,
# as a positive number), with the Pareto front of the controllers that learn nothing: the
# Constant sweep, Constant, Random, the Blind planner and the RBC (and its sensitivity
# row). A learner is worth its learning only where it lies beyond that front. Bars are 95%
# Student-t intervals over runs; the sweep's points are deterministic, one run each.

# %%
frontier_runs = X.frontier_runs(runs, bcfg.controllers)
frontier = {b: X.frontier_points(frontier_runs, b) for b in buildings}
report.figure(FIG.frontier_figure(frontier), "frontier")
frontier_table = pd.concat(frontier, names=["building", "row"]).reset_index(level="row", drop=True)
report.table(frontier_table.round(4), "frontier", caption="Emissions and comfort penalty of every controller and "
             "non-learning point (mean and 95% Student-t interval over runs; on_front: on the non-learning front)")
display(frontier_table[["point", "runs", "emissions_t", "comfort_penalty", "on_front", "dominated_by"]])

# %% [markdown]
# ## Figure: cumulative emissions (top) and daily mean building temperature (bottom)

# %%
report.figure(FIG.emissions_temperature_figure(main, buildings), "emissions_temperature")

# %% [markdown]
# ## Figure: load shifting — the RBC (top) and PEARL (bottom) on one day against carbon intensity
#
# The thesis shows the Office. The verdict below measures the share of the evaluated grid
# electricity drawn in the steps whose carbon intensity is above their day's median,
# pooled over the period (`high_carbon_share_pct` in the results table).

# %%
day = X.load_shifting_day(bcfg.simulated_days)
shift_building = bcfg.load_shifting_building if bcfg.load_shifting_building in buildings else decomposition_building
report.figure(FIG.load_shifting_figure(main, shift_building, day, X.day_carbon(shift_building, bcfg.start, day)),
              "load_shifting")

# %% [markdown]
# ## Figure: system identification — planning error vs commissioning duration
#
# The model after $h$ hours of commissioning (max-variance exploration, MV, or the random
# walk of Appendix C, RW) predicts the zone temperatures over PEARL's planning horizon,
# open loop, on a held-out day run by the RBC; the error is the mean absolute error of
# the comfort zones' temperatures over the horizon (the thesis uses 100 held-out
# trajectories from another controller). Hour 0 is the untrained network; the dashed line
# predicts "no change" from the same starts. Each snapshot draws its particle noise from
# its own seeded generator; bars are one standard deviation over runs. The model is refit
# every `system_id_refit_every` commissioning steps (1: after every step, as PEARL). The
# one-step (10-minute) errors are reported too: a model that cannot beat "no change" one
# step ahead cannot steer a plan.

# %%
sysid = X.system_id_frame(grid.system_id, sysid_results)
curve = X.system_id_curve_table(sysid)
no_change = X.no_change_errors(sysid_results)
no_change_one_step = X.no_change_errors(sysid_results, one_step=True)
report.value("system_id.no_change_c", float(no_change.mean()))
report.value("system_id.no_change_one_step_c", float(no_change_one_step.mean()))
for (strategy, hours), row in curve.set_index(["strategy", "hours"]).iterrows():
    report.value(f"system_id.{strategy}.{hours}h_c", row["mean"])
for (strategy, hours), e in sysid.groupby(["strategy", "hours"]).one_step.mean().items():
    report.value(f"system_id.{strategy}.{hours}h_one_step_c", e)
report.figure(FIG.system_id_figure(curve, no_change, decomposition_building), "system_id")
display(curve.pivot(index="hours", columns="strategy", values="mean"))

# %% [markdown]
# ## Table: agent decomposition (mean daily reward, evaluation days)
#
# Every cell commissions with the random walk (a deterministic network has no variance to
# maximise), so the network axis compares networks only; the Probabilistic-MPPI cell is
# PEARL so commissioned. Each effect is a contrast of the cells' means with its 95% Welch
# interval.

# %%
decomposition_runs = X.decomposition_runs(runs, decomposition_building)
decomposition = X.decomposition_table(runs, decomposition_building)
oracle_daily = X.oracle_daily_reward(runs, decomposition_building)
report.value("decomposition.Oracle", oracle_daily, thesis=X.THESIS_ORACLE_DAILY)
print(f"Oracle: {oracle_daily:.4g}")
ref = thesis_reported(chapter=5, artefact="table:chapter5/agent-decomposition")
if bcfg.decomposition_runs == 0:
    print(f"The decomposition is not run at the {preset.name!r} preset (decomposition_runs = 0); `long` and "
          "`full` run it.")
else:
    display(decomposition)
    report.table(decomposition, "agent_decomposition", caption=f"Mean daily reward, {decomposition_building}")
    for key, (ours, thesis) in X.decomposition_values(decomposition, ref).items():
        report.value(key, ours, thesis=thesis)
if decomposition.shape == (2, 2):
    for effect, (est, low, high) in X.decomposition_contrasts(decomposition_runs).items():
        report.value(f"decomposition.effect.{effect}", est, note=f"95% Welch interval [{low:.4g}, {high:.4g}]")
        print(f"{effect}: {est:.4g} [{low:.4g}, {high:.4g}]")
print("thesis (Mixed-Use, one year):")
display(ref[["method", "value"]])

# %% [markdown]
# ## Figure: daily reward

# %%
report.figure(FIG.daily_reward_figure(main, buildings), "daily_reward")

# %% [markdown]
# ## Verdicts
#
# At `smoke` (2 days, a tiny PEARL) the comparison means nothing; it only exercises the
# code. At `default` the period is the preset's January days (4; `long` runs 10), so the
# verdicts speak of these buildings and this period only, not of the thesis's year.
#
# **Rule.** "A is better than B" holds only when the 95% Student-t intervals of their means
# over runs do not overlap, in the claimed direction; overlapping CIs, or a single run of
# both (or a single system-ID run), do not support a claim. The comfort claim compares the share of days outside
# [19, 24] °C the same way: PEARL is comfortable "like the RBC" when its CI's upper end is
# no higher than the RBC's (no slack). "PEARL emits the least of all learners" and
# "PEARL reaches the highest reward" are checked against every learner (PPO, SAC,
# MPC-DNN) and the sanity baselines with the same rule; the Oracle is pre-trained and
# not a learner here. "The Oracle beats Random and Constant" (its sanity check) needs its
# reward above both by the same rule, except that where the Oracle and Constant both ran
# once their means are compared. "PEARL lies beyond the non-learning frontier" holds when PEARL's
# emissions interval lies below that of every non-learning point that may be at least as
# comfortable (whose comfort-penalty interval reaches PEARL's upper end or below); "PEARL
# load-shifts" when its high-carbon share's interval lies below the RBC's. The
# decomposition decides on Welch intervals of its contrasts. The rules are
# :mod:`thesislib.experiments.ch05`'s.

# %%
n_runs = X.run_counts(main)
for building in buildings:
    X.record(report, X.building_claims(cis, n_runs, building, list(flat.loc[building].index)))
    X.record(report, [c for c in (X.oracle_sanity_claim(cis, n_runs, runs, building),
                                  X.frontier_claim(frontier[building], building),
                                  X.load_shifting_claim(cis, n_runs, building)) if c is not None])
X.record(report, X.decomposition_claims(decomposition_runs) if bcfg.decomposition_runs
         else X.decomposition_not_run(preset.name))
X.record(report, X.system_id_claims(sysid, bcfg.pearl.system_id_minutes / 60))
report.value("pearl.latency_s", main[main.controller == "PEARL"]["latency_s"].mean(), thesis=X.THESIS_PEARL_LATENCY_S,
             note="per action, measured on this CPU; the thesis's laptop GPU")
verdicts = report.claims_frame()
display(verdicts)
report.table(verdicts, "verdicts", caption="Chapter 5 claims checked at this preset")
print("wrote", report.write())
pool.shutdown()
