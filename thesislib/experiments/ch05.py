"""Chapter 5, "Zero-shot building control with no prior data": the run grid, its tidy
results, tables and verdicts.

What is run is fixed by the preset's :class:`BuildingsConfig`:

* the main results (Table chapter5/results and the emissions, load-shifting and
  daily-reward figures) -- every controller of ``controllers`` in every building, ``runs``
  seeds each, and the pre-trained Oracle ``oracle_runs`` times;
* the agent decomposition (Table chapter5/agent-decomposition) -- the two variants that are
  neither PEARL nor MPC-DNN, in the decomposition building;
* the system-identification curve (Fig. "system ID") -- max-variance and random-walk
  commissioning, ``system_id_runs`` seeds each.

Each run is one cached :func:`~.ch05_runs.run_building` or
:func:`~.ch05_runs.system_id_curve` (the run functions live in :mod:`.ch05_runs`, so that
editing a table here does not rerun EnergyPlus).

The verdict rule (the notebook's "Verdicts"): "A is better than B" holds only when the 95%
bootstrap CIs of their means over runs do not overlap, in the claimed direction; a single
run of both (no CI) never supports a claim. Each verdict is a :class:`Claim`, recorded
with :meth:`thesislib.report.Report.claim`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import calendar
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..agents.model_free import PPOConfig, SACConfig
from ..agents.pearl import PEARLConfig
from ..envs.buildings.office import CLIMATES
from ..stats import spearman_interval, t_interval
from ..utils import check_choice, check_positive
from ..sweep import RunSpec, grid, run_grid
from .ch05_runs import CONTROLLERS, BuildingRunConfig, SystemIDConfig, run_building, system_id_curve


@dataclass(frozen=True)
class BuildingsConfig:
    """Size of the Chapter 5 experiments. The control step (10 minutes) is not a field: it
    is :data:`thesislib.envs.buildings.interface.CONTROL_STEP_MINUTES`, which every
    building's EnergyPlus time step follows."""

    simulated_days: int = 365
    """Length of each run's simulated period (thesis: a year)."""
    runs: int = 3
    """Seeds of every controller in ``controllers`` in every building."""
    buildings: tuple[str, ...] = ("mixed_use", "offices", "seminar_centre")
    """The thesis's Energym buildings (their files ship with the package; the notebook's
    ``BUILDINGS`` parameter overrides this list with its own)."""
    climates: tuple[str, ...] = ("mediterranean", "cold")
    """Climates of the default building (Sinergym's OfficeMedium), always run."""
    controllers: tuple[str, ...] = ("constant", "random", "blind_planner", "rbc", "ppo", "sac", "mpc_dnn", "pearl")
    """Run ``runs`` times in every building (the Oracle is run ``oracle_runs`` times);
    ``constant`` (every action at mid-range), ``random`` (uniform actions) and
    ``blind_planner`` (PEARL's MPPI search with scores that ignore the candidates: its
    search noise around mid-range) are the sanity baselines every learner must beat."""
    oracle_runs: int = 1
    """The thesis's Oracle "has converged on a policy prior to deployment with multiple
    runs showing the same performance"."""
    oracle_periods: int = 10
    """Passes over the simulated period the Oracle is pre-trained for (thesis: 10 years)."""
    decomposition_building: str = "mixed_use"
    """Where the agent-decomposition table and the system-ID curve are measured (when a
    notebook's ``BUILDINGS`` leaves it out, its first building is used)."""
    decomposition_runs: int = 3
    """Seeds of each agent-decomposition variant (PEARL[Deterministic,MPPI], PEARL[Probabilistic,RS])."""
    system_id_hours: tuple[int, ...] = (0, 3, 6, 12, 24, 48, 72)
    """Commissioning durations (hours) at which the system-ID curve evaluates the model."""
    system_id_runs: int = 3
    """Seeds of each system-ID strategy (max variance, random walk)."""
    system_id_refit_every: int = 1
    """Model updates every this many commissioning steps in the system-ID runs (1: after
    every step, as PEARL)."""
    start: tuple[int, int] = (1, 1)
    """(day, month) the simulated period starts."""
    pearl: PEARLConfig = field(default_factory=PEARLConfig)
    """PEARL's hyperparameters (MPC-DNN and the decomposition variants override a few)."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """PPO's hyperparameters."""
    sac: SACConfig = field(default_factory=SACConfig)
    """SAC's hyperparameters (the Oracle uses its own tuned ones, Appendix C)."""

    def __post_init__(self) -> None:
        owner = "BuildingsConfig"
        check_positive(owner, simulated_days=self.simulated_days, runs=self.runs, oracle_periods=self.oracle_periods,
                        decomposition_runs=self.decomposition_runs, system_id_runs=self.system_id_runs,
                        system_id_refit_every=self.system_id_refit_every)
        if self.oracle_runs < 0:
            raise ValueError(f"{owner}.oracle_runs must be >= 0, not {self.oracle_runs}")
        for c in self.controllers:
            check_choice(owner, "controllers", c, CONTROLLERS)
        for c in self.climates:
            check_choice(owner, "climates", c, CLIMATES)
        if not self.system_id_hours or min(self.system_id_hours) < 0 or max(self.system_id_hours) <= 0:
            raise ValueError(f"{owner}.system_id_hours must be hours >= 0 with at least one above 0, "
                             f"not {self.system_id_hours}")
        day, month = self.start
        if not (1 <= month <= 12 and 1 <= day <= calendar.monthrange(2017, month)[1]):
            raise ValueError(f"{owner}.start must be a (day, month) of 2017, not {self.start}")

#: display names of the controllers (and the decomposition variants)
NAMES = {"constant": "Constant", "random": "Random", "blind_planner": "Blind planner", "rbc": "RBC", "ppo": "PPO",
         "sac": "SAC", "pearl": "PEARL", "mpc_dnn": "MPC-DNN", "oracle": "Oracle",
         "det_mppi": "PEARL[Deterministic,MPPI]", "prob_rs": "PEARL[Probabilistic,RS]"}
#: the main table's metrics (Chapter 5, "Results")
METRICS = ("emissions_t", "infraction_days_pct", "infraction_steps_pct", "latency_s", "reward")
#: (network, planner) of each cell of Table "agent decomposition"
DECOMPOSITION_CELLS = {"MPC-DNN": ("Deterministic", "Random Shooting (RS)"),
                       "PEARL[Probabilistic,RS]": ("Probabilistic", "Random Shooting (RS)"),
                       "PEARL[Deterministic,MPPI]": ("Deterministic", "MPPI"), "PEARL": ("Probabilistic", "MPPI")}
#: the learners PEARL is compared with (the Oracle is pre-trained: not a learner here)
LEARNERS = ("PPO", "SAC", "MPC-DNN")
SANITY = ("Random", "Constant", "Blind planner")
RULE = "95% Student-t intervals of the means over runs do not overlap, in the claimed direction"
#: the thesis's mean daily reward of its Oracle in Mixed-Use (Table agent decomposition)
THESIS_ORACLE_DAILY = -477000.0
#: the thesis's PEARL latency per action, seconds (its laptop GPU)
THESIS_PEARL_LATENCY_S = 0.87


# --------------------------------------------------------------------------------------
# The grid
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Grid:
    """Every Chapter 5 run of a preset: ``building`` runs (main results and decomposition
    variants) and ``system_id`` runs, in the order they are run and cached."""

    building: list[RunSpec]
    system_id: list[RunSpec]


def build_grid(bcfg, buildings: Sequence[str], decomposition_building: str, device: str = "cpu") -> Grid:
    """The runs of ``bcfg`` (a :class:`BuildingsConfig`) in ``buildings``."""
    base = BuildingRunConfig(days=bcfg.simulated_days, start=bcfg.start, pearl=bcfg.pearl, ppo=bcfg.ppo,
                             sac=bcfg.sac, oracle_periods=bcfg.oracle_periods, device=device)
    buildings = list(buildings)
    specs = grid(run_building, base, controller=list(bcfg.controllers), building=buildings,
                 seed=list(range(bcfg.runs)))
    specs += grid(run_building, base, controller=["oracle"], building=buildings, seed=list(range(bcfg.oracle_runs)))
    specs += grid(run_building, base, controller=["det_mppi", "prob_rs"], building=[decomposition_building],
                  seed=list(range(bcfg.decomposition_runs)))
    sysid_base = SystemIDConfig(building=decomposition_building, hours=bcfg.system_id_hours, start=bcfg.start,
                                refit_every=bcfg.system_id_refit_every, pearl=bcfg.pearl, device=device)
    sysid = grid(system_id_curve, sysid_base, strategy=["max_variance", "random_walk"],
                 seed=list(range(bcfg.system_id_runs)))
    return Grid(specs, sysid)


def run_all(grid_: Grid, **sweep_kw) -> tuple[list[dict], list[dict]]:
    """Run (or load) every run of ``grid_`` in one sweep (``sweep_kw``: :func:`run_grid`'s
    ``executor``, ``store``, ``progress``, ``desc``); the building runs' and the system-ID
    runs' results."""
    results = run_grid(grid_.building + grid_.system_id, **sweep_kw)
    return results[:len(grid_.building)], results[len(grid_.building):]


# --------------------------------------------------------------------------------------
# Tidy frames
# --------------------------------------------------------------------------------------
def runs_frame(specs: Sequence[RunSpec], results: Sequence[Mapping]) -> pd.DataFrame:
    """One row per building run: ``controller`` (display name), ``building``, ``seed`` and
    every result of :func:`~.ch05_runs.run_building`."""
    return pd.DataFrame([{"controller": NAMES[s.config.controller], "building": s.config.building,
                          "seed": s.config.seed, **r} for s, r in zip(specs, results)])


def main_runs(runs: pd.DataFrame, controllers: Sequence[str]) -> pd.DataFrame:
    """The main-results rows: ``controllers`` (config names) and the Oracle."""
    return runs[runs.controller.isin([NAMES[c] for c in (*controllers, "oracle")])]


def system_id_frame(specs: Sequence[RunSpec], results: Sequence[Mapping]) -> pd.DataFrame:
    """One row per (strategy, seed, commissioning hours): the planning error (degrees C)."""
    return pd.DataFrame([{"strategy": s.config.strategy, "seed": s.config.seed, "hours": h, "error": e}
                         for s, r in zip(specs, results) for h, e in zip(r["hours"], r["planning_error_c"])])


def no_change_errors(results: Sequence[Mapping]) -> np.ndarray:
    """The "no change" predictor's error of each system-ID run."""
    return np.array([r["no_change_error_c"] for r in results])


def system_id_curve_table(sysid: pd.DataFrame) -> pd.DataFrame:
    """Mean and standard deviation over runs of the planning error per (strategy, hours)."""
    return sysid.groupby(["strategy", "hours"]).error.agg(["mean", "std"]).reset_index()


# --------------------------------------------------------------------------------------
# Tables
# --------------------------------------------------------------------------------------
def mean_ci(values) -> tuple[float, float, float]:
    """(mean, low, high): the mean over runs and its 95% Student-t interval
    (:func:`thesislib.stats.t_interval`; a percentile bootstrap of 2 runs is their min and
    max, which claims far more than 2 runs show). One run: the point, no interval."""
    return t_interval(values)


CIs = dict[tuple[str, str, str], tuple[float, float, float]]


def intervals(main: pd.DataFrame, metrics: Sequence[str] = METRICS) -> CIs:
    """``(building, controller, metric) -> (mean, low, high)`` over runs."""
    return {(b, c, m): mean_ci(g[m]) for (b, c), g in main.groupby(["building", "controller"]) for m in metrics}


def results_table(cis: CIs, metrics: Sequence[str] = METRICS) -> pd.DataFrame:
    """Table chapter5/results: rows (building, controller), columns (metric, mean / ci_low
    / ci_high)."""
    table = pd.DataFrame({(m, k): {(b, c): v[i] for (b, c, mm), v in cis.items() if mm == m}
                          for m in metrics for i, k in enumerate(("mean", "ci_low", "ci_high"))})
    table.index.names = ["building", "controller"]
    return table


def flat_table(table: pd.DataFrame) -> pd.DataFrame:
    """``table`` with one column per metric label ("emissions_t mean", ...), as written."""
    out = table.copy()
    out.columns = [f"{m} {k}" for m, k in table.columns]
    return out


def means(table: pd.DataFrame) -> pd.DataFrame:
    """The means of :func:`results_table`: rows (building, controller), one column per metric."""
    return table.xs("mean", axis=1, level=1)


def mean_daily_reward(daily_reward: Sequence[float]) -> float:
    """Mean daily reward over the evaluation days (day 1 holds the commissioning)."""
    return float(np.mean(daily_reward[1:]))


def decomposition_table(runs: pd.DataFrame, building: str) -> pd.DataFrame:
    """Table chapter5/agent-decomposition: mean daily reward, rows planner, columns network."""
    dec = runs[(runs.building == building) & runs.controller.isin(list(DECOMPOSITION_CELLS))].copy()
    dec["mean_daily_reward"] = [mean_daily_reward(d) for d in dec.daily_reward]
    dec["network"], dec["planner"] = zip(*[DECOMPOSITION_CELLS[c] for c in dec.controller])
    return dec.pivot_table(index="planner", columns="network", values="mean_daily_reward")


def oracle_daily_reward(runs: pd.DataFrame, building: str) -> float:
    """The Oracle's mean daily reward over its runs in ``building``."""
    oracle = runs[(runs.building == building) & (runs.controller == "Oracle")]
    return float(np.mean([mean_daily_reward(d) for d in oracle.daily_reward]))


def decomposition_values(decomposition: pd.DataFrame, reference: pd.DataFrame) -> dict[str, tuple[float, float | None]]:
    """``decomposition.{network}.{RS|MPPI}`` -> (ours, the thesis's or None), the thesis's
    from ``reference`` (rows of ``thesis_reported`` with ``method`` "PEARL[network,planner]")."""
    out = {}
    for (planner, network), v in decomposition.stack().items():
        short = "RS" if planner.startswith("Random") else "MPPI"
        t = reference[reference.method == f"PEARL[{network},{short}]"].value
        out[f"decomposition.{network}.{short}"] = (v, float(t.iloc[0]) if len(t) else None)
    return out


def load_shifting_day(simulated_days: int) -> int:
    """The day (0-based) the load-shifting figure shows: the middle of the period."""
    return max(0, min(simulated_days - 1, simulated_days // 2))


def day_carbon(building: str, start: tuple[int, int], day: int) -> np.ndarray:
    """The hourly grid carbon intensity (gCO2/kWh, 24 values) that ``building`` sees on
    ``day`` (0-based) of a period starting on ``start`` = (day, month) of 2017."""
    from ..envs.buildings.carbon import carbon_intensity
    from ..envs.buildings.energym import BUILDINGS as ENERGYM_BUILDINGS
    from ..envs.buildings.office import CLIMATE_GRID

    grid_name = (ENERGYM_BUILDINGS[building].grid if building in ENERGYM_BUILDINGS
                 else CLIMATE_GRID[building.removeprefix("office_")])
    start_doy = pd.Timestamp(2017, start[1], start[0]).dayofyear - 1
    return carbon_intensity(grid_name)[(start_doy + day) * 24:(start_doy + day + 1) * 24]


# --------------------------------------------------------------------------------------
# Verdicts
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Claim:
    """One verdict, as :meth:`thesislib.report.Report.claim` records it."""

    key: str
    holds: bool
    text: str
    evidence: str | None = None
    rule: str | None = None
    decided: bool = True
    """False where the runs cannot decide it (one run per side: no interval); the claim is
    then recorded "not decided" (:data:`thesislib.analysis.STATES`) and does not hold."""


def record(report, claims: Sequence[Claim]) -> None:
    """Record every claim in ``report``, in order, each in its state."""
    for c in claims:
        state = ("holds" if c.holds else "does not hold") if c.decided else "not decided"
        report.claim(c.key, c.holds and c.decided, c.text, c.evidence, rule=c.rule, state=state)


def decided(n_runs: Mapping, building: str, *pairs: tuple[str, str]) -> bool:
    """Whether every comparison of ``pairs`` has an interval on at least one side (the rule
    of :func:`better`)."""
    return all(n_runs[(building, a)] >= 2 or n_runs[(building, b)] >= 2 for a, b in pairs)


def better(cis: CIs, n_runs: Mapping, building: str, a: str, b: str, metric: str,
           lower: bool = True) -> tuple[bool, str]:
    """(holds, evidence): ``a``'s CI lies wholly below (``lower``) or above ``b``'s; never
    when both were run once (no CI at all). ``n_runs[(building, controller)]`` counts runs."""
    (ma, la, ha), (mb, lb, hb) = cis[(building, a, metric)], cis[(building, b, metric)]
    single = not decided(n_runs, building, (a, b))
    holds = (ha < lb if lower else la > hb) and not single
    return bool(holds), (f"{a} {ma:.4g} [{la:.4g}, {ha:.4g}] vs {b} {mb:.4g} [{lb:.4g}, {hb:.4g}]"
                         + (" (one run each: no CI, no verdict)" if single else ""))


def run_counts(main: pd.DataFrame) -> pd.Series:
    """Runs per (building, controller)."""
    return main.groupby(["building", "controller"]).size()


def building_claims(cis: CIs, n_runs: Mapping, building: str, controllers: Sequence[str]) -> list[Claim]:
    """The thesis's claims about PEARL in one building; ``controllers``: the display names
    run there (the sanity baselines and learners among them are compared; the Oracle's
    claim needs the Oracle)."""
    learners = [c for c in LEARNERS if c in controllers]
    where = ("thesis: 31% less in Mixed-Use" if building == "mixed_use"
             else "thesis: only in Mixed-Use; the RBC emits least in Offices and the Seminar Centre")
    holds, ev = better(cis, n_runs, building, "PEARL", "RBC", "emissions_t")
    claims = [Claim(f"{building}.pearl_emits_less", holds, f"PEARL emits less than the RBC ({where})", ev, RULE,
                    decided(n_runs, building, ("PEARL", "RBC")))]
    (mp, lp, hp), (mr, lr, hr) = (cis[(building, c, "infraction_days_pct")] for c in ("PEARL", "RBC"))
    claims.append(Claim(f"{building}.pearl_comfort", hp <= hr,
                        "PEARL keeps the building as comfortable as the RBC (thesis: infractions comparable to "
                        "the RBC)",
                        f"days outside [19, 24] C: PEARL {mp:.0f}% [{lp:.0f}, {hp:.0f}], RBC {mr:.0f}% [{lr:.0f}, "
                        f"{hr:.0f}]", "PEARL's CI upper end no higher than the RBC's"))
    others = [*(c for c in SANITY if c in controllers), "RBC", *learners]
    for other in others:
        holds, ev = better(cis, n_runs, building, "PEARL", other, "reward", lower=False)
        note = (" (a sanity baseline)" if other in SANITY else " (thesis: in every building)" if other != "RBC"
                else "")
        claims.append(Claim(f"{building}.pearl_beats_{other.lower().replace('-', '_').replace(' ', '_')}", holds,
                            f"PEARL earns more reward than {other}{note}", ev, RULE,
                            decided(n_runs, building, ("PEARL", other))))
    wins = [better(cis, n_runs, building, "PEARL", o, "reward", lower=False)[0] for o in others]
    claims.append(Claim(f"{building}.pearl_highest_reward", all(wins),
                        "PEARL reaches the highest reward of all controllers but the Oracle (thesis: in every "
                        "building)",
                        "beats: " + ", ".join(o for o, w in zip(others, wins) if w) + "; does not beat: "
                        + ", ".join(o for o, w in zip(others, wins) if not w), RULE,
                        decided(n_runs, building, *(("PEARL", o) for o in others))))
    emissions = [better(cis, n_runs, building, "PEARL", o, "emissions_t") for o in learners]
    claims.append(Claim(f"{building}.pearl_emits_least_of_learners", bool(learners) and all(w for w, _ in emissions),
                        "PEARL emits the least of all learners (PPO, SAC, MPC-DNN; thesis: in all cases bar one)",
                        "; ".join(ev for _, ev in emissions), RULE,
                        decided(n_runs, building, *(("PEARL", o) for o in learners))))
    if "Oracle" in controllers:
        holds, ev = better(cis, n_runs, building, "Oracle", "PEARL", "reward", lower=False)
        claims.append(Claim(f"{building}.oracle_beats_pearl", holds,
                            "The pre-trained Oracle earns more reward than PEARL (thesis: in every building)", ev,
                            RULE, decided(n_runs, building, ("Oracle", "PEARL"))))
    return claims


def decomposition_claims(decomposition: pd.DataFrame, runs_per_cell: int) -> list[Claim]:
    """Which matters more, the planner or the network (none unless all four cells ran)."""
    if decomposition.shape != (2, 2):
        return []
    rs = "Random Shooting (RS)"
    planner_gap = (decomposition.loc["MPPI"] - decomposition.loc[rs]).abs().mean()
    network_gap = (decomposition["Probabilistic"] - decomposition["Deterministic"]).abs().mean()
    enough = runs_per_cell >= 2  # one run per cell: a difference of two numbers, not decided
    return [Claim("decomposition.mppi_matters_more", planner_gap > network_gap,
                  "The planner (MPPI vs RS) matters more than the network (probabilistic vs deterministic)",
                  f"mean |MPPI - RS| {planner_gap:.3g} vs |prob - det| {network_gap:.3g} daily reward "
                  f"({runs_per_cell} run(s) per cell: means only)",
                  "holds if the mean |MPPI - RS| gap exceeds the mean |probabilistic - deterministic| gap of the "
                  "cells' mean daily rewards; not decided with one run per cell", enough),
            Claim("decomposition.mppi_beats_rs", bool((decomposition.loc["MPPI"] > decomposition.loc[rs]).all()),
                  "MPPI beats random shooting with either network", decomposition.round(1).to_string(),
                  "holds if MPPI's mean daily reward exceeds RS's with both networks; not decided with one run "
                  "per cell", enough)]


def _ci_text(x) -> tuple[float, float, float, str]:
    m, lo, hi = mean_ci(x)
    return m, lo, hi, f"{m:.2f} C [{lo:.2f}, {hi:.2f}]"


def system_id_claims(sysid: pd.DataFrame, no_change: np.ndarray) -> list[Claim]:
    """The system-ID claims: after the longest commissioning the max-variance (MV) model
    beats the random walk, the untrained network (hour 0) and "no change" (CIs over runs;
    one run per strategy has no CI and supports none), and its error falls with data."""
    hours_max = int(sysid.hours.max())
    err = {k: sysid[(sysid.strategy == k) & (sysid.hours == hours_max)].error.to_numpy()
           for k in ("max_variance", "random_walk")}
    untrained = sysid[sysid.hours == 0].error.to_numpy()
    mv, rw, un, nc = (_ci_text(x) for x in (err["max_variance"], err["random_walk"], untrained, no_change))
    several = sysid[sysid.strategy == "max_variance"].seed.nunique() >= 2
    curve = system_id_curve_table(sysid)
    mv_curve = curve[curve.strategy == "max_variance"].set_index("hours")["mean"]
    shortest = min(h for h in mv_curve.index if h > 0)
    return [
        Claim("system_id.mv_beats_rw", bool(several and mv[2] < rw[1]),
              "Max-variance system ID gives a more accurate model than a random walk",
              f"planning error after {hours_max} h: MV {mv[3]}, RW {rw[3]}", RULE),
        Claim("system_id.mv_beats_untrained", bool(several and mv[2] < un[1]),
              "After the longest commissioning, the MV model beats the untrained network",
              f"MV {mv[3]} vs untrained (0 h, both strategies) {un[3]}", RULE),
        Claim("system_id.mv_beats_no_change", bool(several and mv[2] < nc[1]),
              'After the longest commissioning, the MV model beats predicting "no change"',
              f"MV {mv[3]} vs no change {nc[3]}", RULE),
        falls_claim(sysid[(sysid.strategy == "max_variance") & (sysid.hours > 0)], mv_curve, shortest),
    ]


def falls_claim(mv: pd.DataFrame, mv_curve: pd.Series, shortest: float) -> Claim:
    """"The MV model's error falls with commissioning data", decided on the whole curve:
    Spearman's ρ between the hours and the error of every (run, duration) above 0 h, with a
    95% bootstrap CI that must lie below 0 (with fewer than 3 such points, the two ends'
    means)."""
    if len(mv) >= 3 and mv.hours.nunique() >= 2:
        rho, lo, hi = spearman_interval(mv.hours.to_numpy(), mv.error.to_numpy())
        return Claim("system_id.mv_falls_with_data", bool(hi < 0),
                     "The MV model's error falls with commissioning data (thesis: correlates with the period)",
                     f"Spearman ρ(hours, error) {rho:.2f} [{lo:.2f}, {hi:.2f}] over {len(mv)} (run, duration) "
                     f"points; mean error by hours: " + ", ".join(f"{h:g} h {e:.3g}" for h, e in mv_curve.items()),
                     "the 95% bootstrap CI of Spearman's rank correlation between commissioning hours (> 0) and "
                     "planning error lies below 0")
    return Claim("system_id.mv_falls_with_data", bool(mv_curve.iloc[-1] < mv_curve.loc[shortest]),
                 "The MV model's error falls with commissioning data (thesis: correlates with the period)",
                 mv_curve.round(3).to_string(), "fewer than 3 points: mean error at the longest period below the "
                 "shortest non-zero one")
