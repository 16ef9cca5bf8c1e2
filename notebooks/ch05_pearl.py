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
# **Controllers.** Two sanity baselines that every learner must beat — every action held
# at mid-range (`Constant`) and actions drawn uniformly from their range (`Random`); the
# RBC (Appendix C: ±0.5 °C thermostat nudges; the Mixed-Use AHUs' flow rates and
# temperatures held at Energym's defaults, flow 1 and 20 °C, inside Energym's bounds of
# [0, 1] and [10, 30] °C, which are also the action bounds); PPO and SAC (stable-baselines3 with the
# Appendix C hyperparameters, one policy update per simulated day); MPC-DNN
# (deterministic network + random shooting); PEARL; the Oracle (SAC with the tuned
# Appendix C hyperparameters, pre-trained for `oracle_periods` passes over the same
# building and period, then frozen); and the agent-decomposition variants.
#
# **PEARL's model** normalises every observation with fixed physical bounds (Energym's
# variable bounds) to [−1, 1], never with statistics of the data collected so far; the
# calendar features are advanced analytically in rollouts (not learned); the mean of the
# next normalised state is bounded and sampled states are clipped to the bounds (SPEC,
# Appendix C). **Planner.** MPPI as the thesis's Eq. "mppi update" (after Hansen et al.
# 2022): $U = 25$ candidates from $\mathcal{N}(\mu, \sigma)$, the top 20% re-weighted by
# $\exp(\tau \, z)$ and momentum 0.1 on the mean, 5 iterations; the mean is warm-started
# by shifting the last plan, $\sigma$ restarts at 0.25 every step. Deviations from the
# thesis's text: (i) $z$ is an elite's return *standardised over the elites* (the thesis
# writes $e^{\tau G}$ of the raw return, which with returns of order $10^2$–$10^4$ puts all
# the weight on one elite), $\tau = 2$; (ii) particle $m$ is tied to ensemble member
# $m \bmod K$ for the whole plan rather than assigned at random each iteration (the
# same number of particles per member either way); (iii) particles share their noise
# across candidates (common random numbers) so candidates are compared on the same
# sampled futures; (iv) the current mean is kept among the candidates.

# %% tags=["parameters"]
PRESET = "default"
DEVICE = "auto"
EXECUTOR = "local"
EXECUTOR_OPTIONS = {}  # submitit options (--slurm-* of regenerate), with EXECUTOR = "submitit"
OUT_DIR = None  # None: _build/direct/<preset>/chNN/; regenerate --preset default: figures/chNN/
RESULTS_DIR = None  # None: $THESISLIB_RESULTS, else results/ (relative paths: from the repo root)
PROGRESS = True
BUILDINGS = None  # None: the preset's (its OfficeMedium climates, then its Energym buildings); else a list of names

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from IPython.display import display

from thesislib.agents.building_runs import BuildingRunConfig, SystemIDConfig, run_building, system_id_curve
from thesislib.envs.buildings import check_buildings
from thesislib.plotting import PALETTE, set_style
from thesislib.presets import get_preset
from thesislib.reference import thesis_reported
from thesislib.regenerate import notebook_paths
from thesislib.report import Report
from thesislib.stats import interval_estimate
from thesislib.sweep import grid, make_executor, run_grid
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
NAMES = {"constant": "Constant", "random": "Random", "rbc": "RBC", "ppo": "PPO", "sac": "SAC", "pearl": "PEARL",
         "mpc_dnn": "MPC-DNN", "oracle": "Oracle", "det_mppi": "PEARL[Deterministic,MPPI]",
         "prob_rs": "PEARL[Probabilistic,RS]"}
COLOURS = {**PALETTE, "Constant": (0.6, 0.6, 0.6), "Random": (0.74, 0.74, 0.13)}
print(f"preset {preset.name!r}: {bcfg.simulated_days} simulated days from {bcfg.start}, {bcfg.runs} run(s); "
      f"buildings {buildings} (decomposition and system ID: {decomposition_building}); device {device}")

# %% [markdown]
# ## Runs
#
# Each (controller, building, seed) is one cached run: the controller acts every 10
# minutes for the simulated period. The commissioning steps are not scored, for any
# controller. The decomposition variants run in one building.

# %%
base = BuildingRunConfig(days=bcfg.simulated_days, start=bcfg.start, pearl=bcfg.pearl, ppo=bcfg.ppo, sac=bcfg.sac,
                         oracle_periods=bcfg.oracle_periods, device=device)
specs = grid(run_building, base, controller=list(bcfg.controllers), building=buildings,
             seed=list(range(bcfg.runs)))
specs += grid(run_building, base, controller=["oracle"], building=buildings, seed=list(range(bcfg.oracle_runs)))
specs += grid(run_building, base, controller=["det_mppi", "prob_rs"], building=[decomposition_building],
              seed=list(range(bcfg.decomposition_runs)))
sysid_base = SystemIDConfig(building=decomposition_building, hours=bcfg.system_id_hours, start=bcfg.start,
                            refit_every=bcfg.system_id_refit_every, pearl=bcfg.pearl, device=device)
sysid_specs = grid(system_id_curve, sysid_base, strategy=["max_variance", "random_walk"],
                   seed=list(range(bcfg.system_id_runs)))
results = run_grid(specs + sysid_specs, executor=pool, store=RESULTS_DIR, progress=PROGRESS, desc="building runs")
rows = [{"controller": NAMES[s.config.controller], "building": s.config.building, "seed": s.config.seed, **r}
        for s, r in zip(specs, results[:len(specs)])]
runs = pd.DataFrame(rows)
main = runs[runs.controller.isin([NAMES[c] for c in (*bcfg.controllers, "oracle")])]

# %% [markdown]
# ## Table: emissions, temperature infractions, latency, reward (mean and 95% CI over runs)
#
# Emissions and reward cover the evaluation period (after commissioning) of the simulated
# days; the thesis's numbers are one year in its buildings. Each cell is the mean over
# runs and its 95% percentile-bootstrap CI (:func:`thesislib.stats.interval_estimate`); a
# controller run once (the Oracle, or any at `smoke`) has a CI of one point. Latency is a
# measurement of this machine's CPU, not a claim.

# %%
metrics = ["emissions_t", "infraction_days_pct", "latency_s", "reward"]


def mean_ci(values):
    """(mean, low, high) of the mean over runs, 95% bootstrap CI."""
    return interval_estimate(np.asarray(values, float)[:, None], np.mean, reps=2000)


cis = {(b, c, m): mean_ci(g[m]) for (b, c), g in main.groupby(["building", "controller"]) for m in metrics}
table = pd.DataFrame({(m, k): {(b, c): v[i] for (b, c, mm), v in cis.items() if mm == m}
                      for m in metrics for i, k in enumerate(("mean", "ci_low", "ci_high"))})
table.index.names = ["building", "controller"]
display(table)
flat = table.xs("mean", axis=1, level=1)
table.columns = [f"{m} {k}" for m, k in table.columns]
report.table(table, "results", caption="Chapter 5 controllers (mean over runs and 95% bootstrap CI, "
             "evaluation period)")
for (building, ctrl), row in flat.iterrows():
    for m in metrics:
        report.value(f"{building}.{ctrl}.{m}", row[m])
thesis = thesis_reported(chapter=5, artefact="table:chapter5/results").pivot_table(
    index=["setting", "method"], columns="metric", values="value")
print("The thesis's numbers (its Energym buildings, one year, 3 runs):")
display(thesis)

# %% [markdown]
# ## Figure: cumulative emissions (top) and daily mean building temperature (bottom)

# %%
fig, axes = plt.subplots(2, len(buildings), figsize=(4.5 * len(buildings), 6), squeeze=False,
                         layout="constrained", sharex=True)
for j, building in enumerate(buildings):
    for ctrl in main.controller.unique():
        sub = main[(main.building == building) & (main.controller == ctrl)]
        em = np.array(sub["cumulative_emissions_t"].tolist())
        T = np.array(sub["daily_mean_temperature"].tolist())
        days = np.arange(1, em.shape[1] + 1)
        for ax, y in ((axes[0, j], em), (axes[1, j], T)):
            ax.plot(days, y.mean(0), label=ctrl, color=COLOURS[ctrl])
            ax.fill_between(days, y.mean(0) - y.std(0), y.mean(0) + y.std(0), color=COLOURS[ctrl], alpha=0.2)
    axes[1, j].axhspan(19, 24, color="tab:green", alpha=0.1, zorder=0, label="comfort band")
    axes[0, j].set_title(building.replace("_", " "))
    axes[1, j].set_xlabel("day")
axes[0, 0].set_ylabel("cumulative emissions (tCO$_2$)")
axes[1, 0].set_ylabel("daily mean temperature (°C)")
axes[0, 0].legend()
report.figure(fig, "emissions_temperature")

# %% [markdown]
# ## Figure: load shifting — power of RBC and PEARL on one day against carbon intensity

# %%
from thesislib.envs.buildings.carbon import carbon_intensity  # noqa: E402
from thesislib.envs.buildings.energym import BUILDINGS as ENERGYM_BUILDINGS  # noqa: E402
from thesislib.envs.buildings.office import CLIMATE_GRID  # noqa: E402

shift_building = decomposition_building
grid_name = (ENERGYM_BUILDINGS[shift_building].grid if shift_building in ENERGYM_BUILDINGS
             else CLIMATE_GRID[shift_building.removeprefix("office_")])
day = max(0, min(bcfg.simulated_days - 1, bcfg.simulated_days // 2))
fig, ax = plt.subplots(figsize=(7, 3.5), layout="constrained")
steps = slice(day * 144, (day + 1) * 144)
for ctrl in ("RBC", "PEARL"):
    sub = main[(main.building == shift_building) & (main.controller == ctrl)]
    ax.plot(np.arange(144) / 6, np.array(sub["power_kw"].tolist())[:, steps].mean(0), label=f"{ctrl} HVAC power",
            color=COLOURS[ctrl])
ax2 = ax.twinx()
start_doy = pd.Timestamp(2017, bcfg.start[1], bcfg.start[0]).dayofyear - 1
ci = carbon_intensity(grid_name)[(start_doy + day) * 24:(start_doy + day + 1) * 24]
ax2.step(np.arange(24), ci, where="post", color="k", ls="--", label="grid carbon intensity")
ax.set_title(f"{shift_building.replace('_', ' ')}, day {day + 1}")
ax.set_xlabel("hour of day")
ax.set_ylabel("kW")
ax2.set_ylabel("gCO$_2$/kWh")
ax.legend(loc="upper left")
ax2.legend(loc="upper right")
report.figure(fig, "load_shifting")

# %% [markdown]
# ## Figure: system identification — planning error vs commissioning duration
#
# The model after $h$ hours of commissioning (max-variance exploration, MV, or the random
# walk of Appendix C, RW) predicts the zone temperatures over PEARL's planning horizon,
# open loop, on a held-out day run by the RBC; the error is the mean absolute error of
# the comfort zones' temperatures over the horizon (the thesis uses 100 held-out
# trajectories from another controller). Hour 0 is the untrained network; the dashed line
# predicts "no change" from the same starts. Each snapshot draws its particle noise from
# its own seeded generator; bars are one standard deviation over runs.

# %%
sysid_results = results[len(specs):]
sysid = pd.DataFrame([{"strategy": s.config.strategy, "seed": s.config.seed, "hours": h, "error": e}
                      for s, r in zip(sysid_specs, sysid_results)
                      for h, e in zip(r["hours"], r["planning_error_c"])])
curve = sysid.groupby(["strategy", "hours"]).error.agg(["mean", "std"]).reset_index()
no_change = np.array([r["no_change_error_c"] for r in sysid_results])
fig, ax = plt.subplots(figsize=(5, 3.5), layout="constrained")
for strategy, label, color in (("max_variance", "MV (PEARL)", PALETTE["PEARL"]), ("random_walk", "RW", "0.4")):
    c = curve[curve.strategy == strategy]
    ax.errorbar(c.hours, c["mean"], yerr=c["std"].fillna(0), marker="o", label=label, color=color, capsize=3)
ax.axhline(no_change.mean(), color="k", ls="--", lw=1, label='"no change"')
report.value("system_id.no_change_c", float(no_change.mean()))
for (strategy, hours), row in curve.set_index(["strategy", "hours"]).iterrows():
    report.value(f"system_id.{strategy}.{hours}h_c", row["mean"])
ax.set_yscale("log")
ax.set_xlabel("commissioning period (hours)")
ax.set_ylabel("planning error, zone temperature (°C)")
ax.set_title(decomposition_building.replace("_", " "))
ax.legend()
report.figure(fig, "system_id")
display(curve.pivot(index="hours", columns="strategy", values="mean"))

# %% [markdown]
# ## Table: agent decomposition (mean daily reward, evaluation days)

# %%
dec = runs[(runs.building == decomposition_building)
           & runs.controller.isin(["PEARL", "MPC-DNN", "PEARL[Deterministic,MPPI]", "PEARL[Probabilistic,RS]"])].copy()
dec["mean_daily_reward"] = [np.mean(d[1:]) for d in dec.daily_reward]  # day 1 holds the commissioning
cells = {"MPC-DNN": ("Deterministic", "Random Shooting (RS)"), "PEARL[Probabilistic,RS]": ("Probabilistic", "Random Shooting (RS)"),
         "PEARL[Deterministic,MPPI]": ("Deterministic", "MPPI"), "PEARL": ("Probabilistic", "MPPI")}
dec["network"], dec["planner"] = zip(*[cells[c] for c in dec.controller])
decomposition = dec.pivot_table(index="planner", columns="network", values="mean_daily_reward")
oracle = runs[(runs.building == decomposition_building) & (runs.controller == "Oracle")]
oracle_daily = float(np.mean([np.mean(d[1:]) for d in oracle.daily_reward]))
report.value("decomposition.Oracle", oracle_daily, thesis=-477000.0)
display(decomposition)
print(f"Oracle: {oracle_daily:.4g}")
report.table(decomposition, "agent_decomposition", caption=f"Mean daily reward, {decomposition_building}")
ref = thesis_reported(chapter=5, artefact="table:chapter5/agent-decomposition")
for (planner, network), v in decomposition.stack().items():
    short = "RS" if planner.startswith("Random") else "MPPI"
    t = ref[ref.method == f"PEARL[{network},{short}]"].value
    report.value(f"decomposition.{network}.{short}", v, thesis=float(t.iloc[0]) if len(t) else None)
print("thesis (Mixed-Use, one year):")
display(ref[["method", "value"]])

# %% [markdown]
# ## Figure: daily reward

# %%
fig, axes = plt.subplots(1, len(buildings), figsize=(4.5 * len(buildings), 3.2), squeeze=False, layout="constrained")
for j, building in enumerate(buildings):
    for ctrl in main.controller.unique():
        sub = main[(main.building == building) & (main.controller == ctrl)]
        r = np.array(sub["daily_reward"].tolist())
        axes[0, j].plot(np.arange(1, r.shape[1] + 1), r.mean(0), label=ctrl, color=COLOURS[ctrl])
    axes[0, j].set_title(building.replace("_", " "))
    axes[0, j].set_xlabel("day")
axes[0, 0].set_ylabel("daily reward")
axes[0, 0].legend()
report.figure(fig, "daily_reward")

# %% [markdown]
# ## Verdicts
#
# At `smoke` (2 days, a tiny PEARL) the comparison means nothing; it only exercises the
# code. At `default` the period is the preset's January days (10), so the verdicts speak
# of these buildings and this period only, not of the thesis's year.
#
# **Rule.** "A is better than B" holds only when the 95% bootstrap CIs of their means
# over runs do not overlap, in the claimed direction; overlapping CIs, or a single run of
# both (or a single system-ID run), do not support a claim. The comfort claim compares the share of days outside
# [19, 24] °C the same way: PEARL is comfortable "like the RBC" when its CI's upper end is
# no higher than the RBC's (no slack). "PEARL emits the least of all learners" and
# "PEARL reaches the highest reward" are checked against every learner (PPO, SAC,
# MPC-DNN) and the sanity baselines with the same rule; the Oracle is pre-trained and
# not a learner here.

# %%
n_runs = main.groupby(["building", "controller"]).size()


def better(building, a, b, metric, lower=True):
    """(holds, evidence): a's CI lies wholly below (``lower``) or above b's; never when
    both were run once (no CI at all)."""
    (ma, la, ha), (mb, lb, hb) = cis[(building, a, metric)], cis[(building, b, metric)]
    single = n_runs[(building, a)] < 2 and n_runs[(building, b)] < 2
    holds = (ha < lb if lower else la > hb) and not single
    return bool(holds), (f"{a} {ma:.4g} [{la:.4g}, {ha:.4g}] vs {b} {mb:.4g} [{lb:.4g}, {hb:.4g}]"
                         + (" (one run each: no CI, no verdict)" if single else ""))


RULE = "95% bootstrap CIs of the means over runs do not overlap, in the claimed direction"
learners = [c for c in ("PPO", "SAC", "MPC-DNN") if c in flat.index.get_level_values(1)]
for building in buildings:
    f = flat.loc[building]
    where = ("thesis: 31% less in Mixed-Use" if building == "mixed_use"
             else "thesis: only in Mixed-Use; the RBC emits least in Offices and the Seminar Centre")
    holds, ev = better(building, "PEARL", "RBC", "emissions_t")
    report.claim(f"{building}.pearl_emits_less", holds, f"PEARL emits less than the RBC ({where})", ev, rule=RULE)
    (mp, lp, hp), (mr, lr, hr) = cis[(building, "PEARL", "infraction_days_pct")], cis[(building, "RBC",
                                                                                      "infraction_days_pct")]
    report.claim(f"{building}.pearl_comfort", hp <= hr,
                 "PEARL keeps the building as comfortable as the RBC (thesis: infractions comparable to the RBC)",
                 f"days outside [19, 24] C: PEARL {mp:.0f}% [{lp:.0f}, {hp:.0f}], RBC {mr:.0f}% [{lr:.0f}, {hr:.0f}]",
                 rule="PEARL's CI upper end no higher than the RBC's")
    for other in ("Random", "Constant", "RBC", *learners):
        holds, ev = better(building, "PEARL", other, "reward", lower=False)
        report.claim(f"{building}.pearl_beats_{other.lower().replace('-', '_')}", holds,
                     f"PEARL earns more reward than {other}"
                     + (" (a sanity baseline)" if other in ("Random", "Constant") else
                        " (thesis: in every building)" if other != "RBC" else ""), ev, rule=RULE)
    others = [c for c in ("Random", "Constant", "RBC", *learners)]
    wins = [better(building, "PEARL", o, "reward", lower=False)[0] for o in others]
    report.claim(f"{building}.pearl_highest_reward", all(wins),
                 "PEARL reaches the highest reward of all controllers but the Oracle (thesis: in every building)",
                 "beats: " + ", ".join(o for o, w in zip(others, wins) if w) + "; does not beat: "
                 + ", ".join(o for o, w in zip(others, wins) if not w), rule=RULE)
    wins = [better(building, "PEARL", o, "emissions_t")[0] for o in learners]
    report.claim(f"{building}.pearl_emits_least_of_learners", bool(learners) and all(wins),
                 "PEARL emits the least of all learners (PPO, SAC, MPC-DNN; thesis: in all cases bar one)",
                 "; ".join(better(building, "PEARL", o, "emissions_t")[1] for o in learners), rule=RULE)
    if "Oracle" in f.index:
        holds, ev = better(building, "Oracle", "PEARL", "reward", lower=False)
        report.claim(f"{building}.oracle_beats_pearl", holds,
                     "The pre-trained Oracle earns more reward than PEARL (thesis: in every building)", ev, rule=RULE)
if decomposition.shape == (2, 2):
    planner_gap = (decomposition.loc["MPPI"] - decomposition.loc["Random Shooting (RS)"]).abs().mean()
    network_gap = (decomposition["Probabilistic"] - decomposition["Deterministic"]).abs().mean()
    report.claim("decomposition.mppi_matters_more", planner_gap > network_gap,
                 "The planner (MPPI vs RS) matters more than the network (probabilistic vs deterministic)",
                 f"mean |MPPI - RS| {planner_gap:.3g} vs |prob - det| {network_gap:.3g} daily reward "
                 f"({bcfg.decomposition_runs} run(s) per cell: means only)")
    report.claim("decomposition.mppi_beats_rs",
                 bool((decomposition.loc["MPPI"] > decomposition.loc["Random Shooting (RS)"]).all()),
                 "MPPI beats random shooting with either network", decomposition.round(1).to_string())
hours_max = max(bcfg.system_id_hours)
err = {k: sysid[(sysid.strategy == k) & (sysid.hours == h)].error.to_numpy()
       for k, h in (("max_variance", hours_max), ("random_walk", hours_max))}
untrained = sysid[sysid.hours == 0].error.to_numpy()


def ci_text(x):
    m, lo, hi = mean_ci(x)
    return m, lo, hi, f"{m:.2f} C [{lo:.2f}, {hi:.2f}]"


mv, rw, un, nc = (ci_text(x) for x in (err["max_variance"], err["random_walk"], untrained, no_change))
several = bcfg.system_id_runs >= 2  # one run has no CI: no verdict
report.claim("system_id.mv_beats_rw", several and mv[2] < rw[1],
             "Max-variance system ID gives a more accurate model than a random walk",
             f"planning error after {hours_max} h: MV {mv[3]}, RW {rw[3]}", rule=RULE)
report.claim("system_id.mv_beats_untrained", several and mv[2] < un[1],
             "After the longest commissioning, the MV model beats the untrained network",
             f"MV {mv[3]} vs untrained (0 h, both strategies) {un[3]}", rule=RULE)
report.claim("system_id.mv_beats_no_change", several and mv[2] < nc[1],
             'After the longest commissioning, the MV model beats predicting "no change"',
             f"MV {mv[3]} vs no change {nc[3]}", rule=RULE)
mv_curve = curve[curve.strategy == "max_variance"].set_index("hours")["mean"]
report.claim("system_id.mv_falls_with_data", bool(mv_curve.iloc[-1] < mv_curve.loc[min(h for h in mv_curve.index
                                                                                          if h > 0)]),
             "The MV model's error falls with commissioning data (thesis: correlates with the period)",
             mv_curve.round(3).to_string(), rule="mean error at the longest period below the shortest non-zero one")
lat = main[main.controller == "PEARL"]["latency_s"].mean()
report.value("pearl.latency_s", lat, thesis=0.87, note="per action, measured on this CPU; the thesis's laptop GPU")
verdicts = report.claims_frame()
display(verdicts)
report.table(verdicts, "verdicts", caption="Chapter 5 claims checked at this preset")
print("wrote", report.write())
pool.shutdown()
