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
# **What this notebook runs today.** The thesis's three Energym buildings need an
# EnergyPlus 9.5 → 25.2 transition that is not written yet, so this notebook runs the
# package's *default building* — Sinergym's 18-zone ASHRAE OfficeMedium on real EnergyPlus
# 25.2, one setpoint per conditioned zone — in a Mediterranean (Athens-like) and a cold
# (Billund-like) climate, with our own hourly grid carbon intensity for Greece and
# Denmark 2017. It compares PEARL with the rule-based controller (RBC, Appendix C). The
# thesis's numbers for its buildings are shown beside ours for scale only: they are
# different buildings, a full year, and five more baselines (PPO, SAC, MPC-DNN, Oracle)
# that are not implemented yet.

# %% tags=["parameters"]
PRESET = "default"
DEVICE = "auto"
EXECUTOR = "local"
OUT_DIR = "figures/ch05"
RESULTS_DIR = "results"
PROGRESS = True

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from IPython.display import display

from thesislib.agents.building_runs import BuildingRunConfig, run_building
from thesislib.plotting import PALETTE, set_style
from thesislib.presets import get_preset
from thesislib.reference import thesis_reported
from thesislib.report import Report
from thesislib.stats import interval_estimate
from thesislib.sweep import grid, make_executor, run_grid

preset = get_preset(PRESET)
bcfg = preset.buildings
report = Report(OUT_DIR, chapter=5, preset=PRESET)
set_style()
pool = make_executor(EXECUTOR)
print(f"preset {preset.name!r}: {bcfg.simulated_days} simulated days from {bcfg.start}, "
      f"{bcfg.runs} run(s), climates {bcfg.climates}")

# %% [markdown]
# ## Runs
#
# Each (controller, climate, seed) is one cached run: the controller acts every 10
# minutes for the simulated period. PEARL's commissioning steps are not scored.

# %%
base = BuildingRunConfig(days=bcfg.simulated_days, start=bcfg.start, pearl=bcfg.pearl)
specs = grid(run_building, base, controller=["rbc", "pearl"], climate=list(bcfg.climates),
             seed=list(range(bcfg.runs)))
results = run_grid(specs, executor=pool, store=RESULTS_DIR, progress=PROGRESS, desc="building runs")
rows = [{"controller": s.config.controller.upper(), "climate": s.config.climate, "seed": s.config.seed, **r}
        for s, r in zip(specs, results)]
runs = pd.DataFrame(rows)

# %% [markdown]
# ## Table: emissions, temperature infractions, latency, reward (mean ± std over runs)

# %%
metrics = ["emissions_t", "infraction_days_pct", "latency_s", "reward"]
table = runs.groupby(["climate", "controller"])[metrics].agg(["mean", "std"])
display(table)
flat = runs.groupby(["climate", "controller"])[metrics].mean()
report.table(flat, "results", caption="RBC and PEARL in the default building (mean over runs)")
for (climate, ctrl), row in flat.iterrows():
    for m in metrics:
        report.value(f"{climate}.{ctrl}.{m}", row[m])
thesis = thesis_reported(chapter=5, artefact="table:chapter5/results")
thesis = thesis[thesis.method.isin(["RBC", "PEARL"])].pivot_table(
    index=["setting", "method"], columns="metric", values="value")
print("The thesis's numbers (its Energym buildings, one year, 3 runs) for scale:")
display(thesis)

# %% [markdown]
# ## Figure: cumulative emissions (top) and daily mean building temperature (bottom)

# %%
fig, axes = plt.subplots(2, len(bcfg.climates), figsize=(6 * len(bcfg.climates), 6), squeeze=False,
                         layout="constrained", sharex=True)
for j, climate in enumerate(bcfg.climates):
    for ctrl in ("RBC", "PEARL"):
        sub = runs[(runs.climate == climate) & (runs.controller == ctrl)]
        em = np.array(sub["cumulative_emissions_t"].tolist())
        T = np.array(sub["daily_mean_temperature"].tolist())
        days = np.arange(1, em.shape[1] + 1)
        axes[0, j].plot(days, em.mean(0), label=ctrl, color=PALETTE[ctrl])
        axes[1, j].plot(days, T.mean(0), label=ctrl, color=PALETTE[ctrl])
    axes[1, j].axhspan(19, 24, color="0.9", zorder=0, label="comfort band")
    axes[0, j].set_title(f"{climate} climate")
    axes[0, j].set_ylabel("cumulative emissions (tCO$_2$)")
    axes[1, j].set_ylabel("daily mean temperature (°C)")
    axes[1, j].set_xlabel("day")
    axes[0, j].legend()
report.figure(fig, "emissions_temperature")

# %% [markdown]
# ## Figure: load shifting — power of RBC and PEARL on one day against carbon intensity

# %%
from thesislib.envs.buildings.carbon import carbon_intensity  # noqa: E402
from thesislib.envs.buildings.office import CLIMATE_GRID  # noqa: E402

climate = bcfg.climates[0]
day = max(0, min(bcfg.simulated_days - 1, bcfg.simulated_days // 2))
fig, ax = plt.subplots(figsize=(7, 3.5), layout="constrained")
steps = slice(day * 144, (day + 1) * 144)
hours = np.arange(144) / 6
for ctrl in ("RBC", "PEARL"):
    sub = runs[(runs.climate == climate) & (runs.controller == ctrl)]
    ax.plot(hours, np.array(sub["power_kw"].tolist())[:, steps].mean(0), label=f"{ctrl} HVAC power",
            color=PALETTE[ctrl])
ax2 = ax.twinx()
start_doy = pd.Timestamp(2017, bcfg.start[1], bcfg.start[0]).dayofyear - 1
ci = carbon_intensity(CLIMATE_GRID[climate])[(start_doy + day) * 24:(start_doy + day + 1) * 24]
ax2.step(np.arange(24), ci, where="post", color="k", ls="--", label="grid carbon intensity")
ax.set_xlabel("hour of day")
ax.set_ylabel("kW")
ax2.set_ylabel("gCO$_2$/kWh")
ax.legend(loc="upper left")
ax2.legend(loc="upper right")
report.figure(fig, "load_shifting")

# %% [markdown]
# ## Verdicts
#
# At `smoke` (2 days, a tiny PEARL) the comparison means nothing; it only exercises the
# code. At `default` the period is 14 days in one building, so the verdicts speak of this
# building and period only, not of the thesis's buildings and year.

# %%
for climate in bcfg.climates:
    f = flat.loc[climate]
    e_pearl, e_rbc = f.loc["PEARL", "emissions_t"], f.loc["RBC", "emissions_t"]
    per_run = runs[(runs.climate == climate)].pivot_table(index="seed", columns="controller", values="emissions_t")
    m, lo, hi = interval_estimate((per_run["RBC"] - per_run["PEARL"]).to_numpy()[:, None], np.mean, reps=1000)
    report.claim(f"{climate}.pearl_emits_less", e_pearl < e_rbc,
                 "PEARL emits less than the RBC (thesis: in the Mixed-Use building)",
                 f"{climate}: PEARL {e_pearl:.2f} t vs RBC {e_rbc:.2f} t (saving {m:.2f} t, 95% CI [{lo:.2f}, {hi:.2f}])")
    report.claim(f"{climate}.pearl_comfort", f.loc["PEARL", "infraction_days_pct"] <= f.loc["RBC", "infraction_days_pct"] + 10,
                 "PEARL keeps the building comfortable (thesis: infractions comparable to the RBC)",
                 f"{climate}: days outside [19, 24] C: PEARL {f.loc['PEARL', 'infraction_days_pct']:.0f}%, "
                 f"RBC {f.loc['RBC', 'infraction_days_pct']:.0f}%")
lat = runs[runs.controller == "PEARL"]["latency_s"].mean()
report.value("pearl.latency_s", lat, thesis=0.87, note="per action, CPU here vs the thesis's laptop GPU")
report.claim("pearl.latency", lat < 0.87, "PEARL plans faster than the thesis's 0.87 s per action",
             f"{lat:.3f} s per action")
verdicts = report.claims_frame()
display(verdicts)
report.table(verdicts, "verdicts", caption="Chapter 5 claims checked at this preset (default building)")
print("wrote", report.write())
pool.shutdown()
