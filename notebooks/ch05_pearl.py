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
# **Controllers.** The RBC (Appendix C); PPO and SAC (stable-baselines3 with the
# Appendix C hyperparameters, one policy update per simulated day); MPC-DNN
# (deterministic network + random shooting); PEARL; the Oracle (SAC with the tuned
# Appendix C hyperparameters, pre-trained for `oracle_periods` passes over the same
# building and period, then frozen); and the agent-decomposition variants.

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
NAMES = {"rbc": "RBC", "ppo": "PPO", "sac": "SAC", "pearl": "PEARL", "mpc_dnn": "MPC-DNN", "oracle": "Oracle",
         "det_mppi": "PEARL[Deterministic,MPPI]", "prob_rs": "PEARL[Probabilistic,RS]"}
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
# ## Table: emissions, temperature infractions, latency, reward (mean ± std over runs)
#
# Emissions and reward cover the evaluation period (after commissioning) of the simulated
# days; the thesis's numbers are one year in its buildings.

# %%
metrics = ["emissions_t", "infraction_days_pct", "latency_s", "reward"]
table = main.groupby(["building", "controller"])[metrics].agg(["mean", "std"])
display(table)
flat = main.groupby(["building", "controller"])[metrics].mean()
report.table(flat, "results", caption="Chapter 5 controllers (mean over runs, evaluation period)")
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
            ax.plot(days, y.mean(0), label=ctrl, color=PALETTE[ctrl])
            ax.fill_between(days, y.mean(0) - y.std(0), y.mean(0) + y.std(0), color=PALETTE[ctrl], alpha=0.2)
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
            color=PALETTE[ctrl])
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
# open loop, on a held-out day run by the RBC; the error is the mean absolute error over
# the horizon (the thesis uses 100 held-out trajectories from another controller).

# %%
sysid = pd.DataFrame([{"strategy": s.config.strategy, "seed": s.config.seed, "hours": h, "error": e}
                      for s, r in zip(sysid_specs, results[len(specs):])
                      for h, e in zip(r["hours"], r["planning_error_c"])])
curve = sysid.groupby(["strategy", "hours"]).error.agg(["mean", "std"]).reset_index()
fig, ax = plt.subplots(figsize=(5, 3.5), layout="constrained")
for strategy, label, color in (("max_variance", "MV (PEARL)", PALETTE["PEARL"]), ("random_walk", "RW", "0.4")):
    c = curve[curve.strategy == strategy]
    ax.errorbar(c.hours, c["mean"], yerr=c["std"].fillna(0), marker="o", label=label, color=color, capsize=3)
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
        axes[0, j].plot(np.arange(1, r.shape[1] + 1), r.mean(0), label=ctrl, color=PALETTE[ctrl])
    axes[0, j].set_title(building.replace("_", " "))
    axes[0, j].set_xlabel("day")
axes[0, 0].set_ylabel("daily reward")
axes[0, 0].legend()
report.figure(fig, "daily_reward")

# %% [markdown]
# ## Verdicts
#
# At `smoke` (2 days, a tiny PEARL) the comparison means nothing; it only exercises the
# code. At `default` the period is 14 January days, so the verdicts speak of these
# buildings and this period only, not of the thesis's year.

# %%
def saving(building, a="RBC", b="PEARL"):
    per_run = main[main.building == building].pivot_table(index="seed", columns="controller", values="emissions_t")
    return interval_estimate((per_run[a] - per_run[b]).to_numpy()[:, None], np.mean, reps=1000)


for building in buildings:
    f = flat.loc[building]
    m, lo, hi = saving(building)
    where = ("thesis: 31% less in Mixed-Use" if building == "mixed_use"
             else "thesis: only in Mixed-Use; the RBC emits least in Offices and the Seminar Centre")
    report.claim(f"{building}.pearl_emits_less", f.loc["PEARL", "emissions_t"] < f.loc["RBC", "emissions_t"],
                 f"PEARL emits less than the RBC ({where})",
                 f"PEARL {f.loc['PEARL', 'emissions_t']:.2f} t vs RBC {f.loc['RBC', 'emissions_t']:.2f} t "
                 f"(saving {m:.2f} t, 95% CI [{lo:.2f}, {hi:.2f}])")
    report.claim(f"{building}.pearl_comfort",
                 f.loc["PEARL", "infraction_days_pct"] <= f.loc["RBC", "infraction_days_pct"] + 10,
                 "PEARL keeps the building comfortable (thesis: infractions comparable to the RBC)",
                 f"days outside [19, 24] C: PEARL {f.loc['PEARL', 'infraction_days_pct']:.0f}%, "
                 f"RBC {f.loc['RBC', 'infraction_days_pct']:.0f}%")
    for other in ("PPO", "SAC", "MPC-DNN"):
        if other in f.index:
            report.claim(f"{building}.pearl_beats_{other.lower().replace('-', '_')}",
                         f.loc["PEARL", "reward"] > f.loc[other, "reward"],
                         f"PEARL earns more reward than {other} (thesis: in every building)",
                         f"reward PEARL {f.loc['PEARL', 'reward']:.3g} vs {other} {f.loc[other, 'reward']:.3g}")
    if "Oracle" in f.index:
        report.claim(f"{building}.oracle_beats_pearl", f.loc["Oracle", "reward"] > f.loc["PEARL", "reward"],
                     "The pre-trained Oracle earns more reward than PEARL (thesis: in every building)",
                     f"reward Oracle {f.loc['Oracle', 'reward']:.3g} vs PEARL {f.loc['PEARL', 'reward']:.3g}")
if decomposition.shape == (2, 2):
    planner_gap = (decomposition.loc["MPPI"] - decomposition.loc["Random Shooting (RS)"]).abs().mean()
    network_gap = (decomposition["Probabilistic"] - decomposition["Deterministic"]).abs().mean()
    report.claim("decomposition.mppi_matters_more", planner_gap > network_gap,
                 "The planner (MPPI vs RS) matters more than the network (probabilistic vs deterministic)",
                 f"mean |MPPI - RS| {planner_gap:.3g} vs |prob - det| {network_gap:.3g} daily reward")
    report.claim("decomposition.mppi_beats_rs",
                 bool((decomposition.loc["MPPI"] > decomposition.loc["Random Shooting (RS)"]).all()),
                 "MPPI beats random shooting with either network", decomposition.round(1).to_string())
final = curve[curve.hours == max(bcfg.system_id_hours)].set_index("strategy")["mean"]
report.claim("system_id.mv_beats_rw", final["max_variance"] < final["random_walk"],
             "Max-variance system ID gives a more accurate model than a random walk",
             f"planning error after {max(bcfg.system_id_hours)} h: MV {final['max_variance']:.2f} C, "
             f"RW {final['random_walk']:.2f} C")
lat = main[main.controller == "PEARL"]["latency_s"].mean()
report.value("pearl.latency_s", lat, thesis=0.87, note="per action, CPU here vs the thesis's laptop GPU")
report.claim("pearl.latency", lat < 0.87, "PEARL plans faster than the thesis's 0.87 s per action",
             f"{lat:.3f} s per action")
verdicts = report.claims_frame()
display(verdicts)
report.table(verdicts, "verdicts", caption="Chapter 5 claims checked at this preset")
print("wrote", report.write())
pool.shutdown()
