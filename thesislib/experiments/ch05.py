"""Chapter 5, "Zero-shot building control with no prior data": the run grid, its tidy
results, tables and verdicts.

What is run is fixed by the preset's :class:`BuildingsConfig`:

* the main results (Table chapter5/results and the emissions, load-shifting and
  daily-reward figures) -- every controller of ``controllers`` in every building, ``runs``
  seeds each, and the pre-trained Oracle ``oracle_runs`` times;
* the non-learning frontier -- Constant controllers at ``frontier_setpoints`` (and, in
  the buildings with air handlers, every pair of ``frontier_flows`` and
  ``frontier_supply``), one run each, and the RBC with its AHU flow at
  ``rbc_sensitivity_flow``: every point's emissions and comfort penalty;
* the agent decomposition (Table chapter5/agent-decomposition) -- the four cells of
  {deterministic, probabilistic} x {random shooting, MPPI}, all commissioned by the random
  walk, ``decomposition_runs`` seeds each (MPC-DNN's are the main runs), in the
  decomposition building;
* the system-identification curve (Fig. "system ID") -- max-variance and random-walk
  commissioning, ``system_id_runs`` seeds each.

Each run is one cached :func:`~.ch05_runs.run_building` or
:func:`~.ch05_runs.system_id_curve` (the run functions live in :mod:`.ch05_runs`, so that
editing a table here does not rerun EnergyPlus).

The verdict rule (the notebook's "Verdicts"): "A is better than B" holds only when the 95%
Student-t intervals of their means over runs do not overlap, in the claimed direction; a
single run of both (no interval) never supports a claim. Each verdict is a :class:`Claim`, recorded
with :meth:`thesislib.report.Report.claim`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import calendar
import dataclasses
import itertools
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..agents.model_free import PPOConfig, SACConfig
from ..agents.pearl import PEARLConfig
from ..envs.buildings.office import CLIMATES
from ..envs.buildings.interface import STEPS_PER_DAY
from ..stats import contrast_interval, spearman_interval, t_interval
from ..utils import check_choice, check_positive
from ..sweep import RunSpec, grid, run_grid
from .ch05_runs import (CONTROLLERS, DECOMPOSITION, BuildingRunConfig, SystemIDConfig, commissioning_steps,
                        run_building, system_id_curve)

#: controllers whose runs do not depend on the seed (the buildings are deterministic too):
#: run once
DETERMINISTIC = ("constant", "rbc")
#: the Energym buildings whose controls include air handlers (Mixed-Use: two AHUs' flow
#: rates and supply temperatures); the frontier sweeps those controls there
AHU_BUILDINGS = ("mixed_use",)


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
    """Seeds of each agent-decomposition cell other than MPC-DNN (whose cell is its main
    runs): PEARL[Deterministic,MPPI], PEARL[Probabilistic,RS] and PEARL commissioned by the
    random walk. 0 runs no decomposition (its claims are then recorded not decided): at 3
    seeds its 9 runs plan as PEARL's 15 main runs do, 3 of them at PEARL's own cost."""
    frontier_setpoints: tuple[float, ...] = (-0.9, -0.6, -0.3, 0.0, 0.3, 0.6, 0.9)
    """Thermostat actions in [-1, 1] (16.5-25.5 C on the 16-26 C thermostats) of the
    Constant controllers that trace the non-learning frontier, one run each (they are
    deterministic)."""
    frontier_flows: tuple[float, ...] = (-1.0, 0.0, 1.0)
    """Actions in [-1, 1] on the air handlers' flow rates (no flow, half, full), swept
    with every thermostat action and supply temperature in :data:`AHU_BUILDINGS`."""
    frontier_supply: tuple[float, ...] = (-0.5, 0.0, 0.5)
    """Actions in [-1, 1] on the air handlers' supply temperatures (15, 20, 25 C on
    Energym's 10-30 C; with full flow and 20 C, the RBC's own AHU setting)."""
    rbc_sensitivity_flow: float | None = 0.5
    """The RBC sensitivity row, in :data:`AHU_BUILDINGS`: the Appendix C RBC with its AHU
    flow held at this fraction of its range instead of Energym's default 1 (None: no row)."""
    load_shifting_building: str = "offices"
    """Where the load-shifting figure is drawn (the thesis: the Office); when the notebook
    does not run it, the decomposition building."""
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
                        system_id_runs=self.system_id_runs, system_id_refit_every=self.system_id_refit_every)
        if self.decomposition_runs < 0:
            raise ValueError(f"{owner}.decomposition_runs must be >= 0 (0: no decomposition), not "
                             f"{self.decomposition_runs}")
        for name in ("frontier_setpoints", "frontier_flows", "frontier_supply"):
            levels = getattr(self, name)
            if not levels or any(not -1.0 <= v <= 1.0 for v in levels):
                raise ValueError(f"{owner}.{name} must be actions in [-1, 1], not {levels}")
        if self.rbc_sensitivity_flow is not None and not 0.0 <= self.rbc_sensitivity_flow < 1.0:
            raise ValueError(f"{owner}.rbc_sensitivity_flow is a flow fraction in [0, 1) (1 is the Appendix C RBC "
                             f"itself) or None, not {self.rbc_sensitivity_flow}")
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
         "det_mppi": "PEARL[Deterministic,MPPI]", "prob_rs": "PEARL[Probabilistic,RS]",
         "pearl_rw": "PEARL[Probabilistic,MPPI]"}
#: the label of the Constant controllers that trace the frontier away from mid-range
SWEEP = "Constant sweep"
#: the label's start of the RBC sensitivity rows ("RBC, AHU flow 0.5")
RBC_ROW = "RBC, AHU flow"


def is_rbc_row(controller: str) -> bool:
    """Whether ``controller`` is an RBC sensitivity row (:data:`RBC_ROW`)."""
    return controller.startswith(RBC_ROW)
#: the main table's metrics (Chapter 5, "Results"): the comfort penalty is the reward's
#: temperature term as a positive number, the high-carbon share the load-shifting measure
METRICS = ("emissions_t", "infraction_days_pct", "infraction_steps_pct", "comfort_penalty", "high_carbon_share_pct",
           "latency_s", "reward")
#: (network, planner) of each cell of Table "agent decomposition" (every cell commissioned
#: by the random walk; the Probabilistic-MPPI cell is PEARL so commissioned)
DECOMPOSITION_CELLS = {"MPC-DNN": ("Deterministic", "Random Shooting (RS)"),
                       "PEARL[Probabilistic,RS]": ("Probabilistic", "Random Shooting (RS)"),
                       "PEARL[Deterministic,MPPI]": ("Deterministic", "MPPI"),
                       "PEARL[Probabilistic,MPPI]": ("Probabilistic", "MPPI")}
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
    stochastic = [c for c in bcfg.controllers if c not in DETERMINISTIC]
    specs = grid(run_building, base, controller=stochastic, building=buildings, seed=list(range(bcfg.runs)))
    specs += grid(run_building, base, controller=[c for c in bcfg.controllers if c in DETERMINISTIC],
                  building=buildings, seed=[0])
    specs += grid(run_building, base, controller=["oracle"], building=buildings, seed=list(range(bcfg.oracle_runs)))
    specs += frontier_specs(bcfg, base, buildings)
    decomposition = [c for c in DECOMPOSITION if c not in bcfg.controllers]
    specs += grid(run_building, base, controller=decomposition, building=[decomposition_building],
                  seed=list(range(bcfg.decomposition_runs)))
    sysid_base = SystemIDConfig(building=decomposition_building, hours=bcfg.system_id_hours, start=bcfg.start,
                                refit_every=bcfg.system_id_refit_every, pearl=bcfg.pearl, device=device)
    sysid = grid(system_id_curve, sysid_base, strategy=["max_variance", "random_walk"],
                 seed=list(range(bcfg.system_id_runs)))
    return Grid(specs, sysid)


def frontier_specs(bcfg, base: BuildingRunConfig, buildings: Sequence[str]) -> list[RunSpec]:
    """The non-learning frontier's extra runs: a Constant controller at every thermostat
    level of ``bcfg.frontier_setpoints`` (x every flow of ``frontier_flows`` x every supply
    temperature of ``frontier_supply`` in :data:`AHU_BUILDINGS`), one run each, leaving
    out mid-range everywhere (the main Constant run), and the RBC sensitivity row in
    :data:`AHU_BUILDINGS`."""
    specs = []
    for building in buildings:
        ahu = building in AHU_BUILDINGS
        for setpoint, flow, other in itertools.product(bcfg.frontier_setpoints, bcfg.frontier_flows if ahu else (0.0,),
                                                       bcfg.frontier_supply if ahu else (0.0,)):
            if (setpoint, flow, other) != (0.0, 0.0, 0.0):
                specs.append(RunSpec(run_building, dataclasses.replace(
                    base, controller="constant", building=building, seed=0, constant_setpoint=float(setpoint),
                    constant_flow=float(flow), constant_other=float(other))))
        if building in AHU_BUILDINGS and bcfg.rbc_sensitivity_flow is not None:
            specs.append(RunSpec(run_building, dataclasses.replace(base, controller="rbc", building=building, seed=0,
                                                                   rbc_flow=float(bcfg.rbc_sensitivity_flow))))
    return specs


def run_all(grid_: Grid, **sweep_kw) -> tuple[list[dict], list[dict]]:
    """Run (or load) every run of ``grid_`` in one sweep (``sweep_kw``: :func:`run_grid`'s
    ``executor``, ``store``, ``progress``, ``desc``); the building runs' and the system-ID
    runs' results."""
    results = run_grid(grid_.building + grid_.system_id, **sweep_kw)
    return results[:len(grid_.building)], results[len(grid_.building):]


# --------------------------------------------------------------------------------------
# Tidy frames
# --------------------------------------------------------------------------------------
def label(cfg: BuildingRunConfig) -> str:
    """A run's row label: the controller's display name, :data:`SWEEP` for a Constant away
    from mid-range, :data:`RBC_ROW` and the flow ("RBC, AHU flow 0.5") for the RBC
    sensitivity row."""
    if cfg.controller == "constant" and (cfg.constant_setpoint, cfg.constant_flow, cfg.constant_other) != (0, 0, 0):
        return SWEEP
    if cfg.controller == "rbc" and cfg.rbc_flow is not None:
        return f"{RBC_ROW} {cfg.rbc_flow:g}"
    return NAMES[cfg.controller]


def high_carbon_share(grid_kw: Sequence[float], carbon: Sequence[float], first: int,
                      per_day: int = STEPS_PER_DAY) -> float:
    """The load-shifting measure (%): the share of the evaluated grid electricity drawn in
    the high-carbon steps, those whose carbon intensity lies above their own day's median
    (steps before ``first``, the commissioning, are left out). Pooled over the period, so
    a day that draws nothing weighs nothing; NaN if nothing is drawn at all."""
    kw, co2 = np.asarray(grid_kw, float)[first:], np.asarray(carbon, float)[first:]
    if kw.shape != co2.shape or kw.size == 0:
        raise ValueError(f"high_carbon_share needs equal, non-empty power and carbon series after step {first}")
    day = np.arange(first, first + kw.size) // per_day
    high = np.zeros(kw.size, bool)
    for d in np.unique(day):
        high[day == d] = co2[day == d] > np.median(co2[day == d])
    total = kw.sum()
    return float(100 * kw[high].sum() / total) if total > 0 else float("nan")


def runs_frame(specs: Sequence[RunSpec], results: Sequence[Mapping]) -> pd.DataFrame:
    """One row per building run: ``controller`` (:func:`label`), ``building``, ``seed``,
    the frontier's ``constant_setpoint`` / ``constant_flow`` / ``constant_other``, every result of
    :func:`~.ch05_runs.run_building` and its ``high_carbon_share_pct``."""
    return pd.DataFrame([{"controller": label(s.config), "building": s.config.building, "seed": s.config.seed,
                          "constant_setpoint": s.config.constant_setpoint,
                          "constant_flow": s.config.constant_flow, "constant_other": s.config.constant_other, **r,
                          "high_carbon_share_pct": high_carbon_share(r["grid_kw"], r["carbon_g_per_kwh"],
                                                                     commissioning_steps(s.config))}
                         for s, r in zip(specs, results)])


def main_runs(runs: pd.DataFrame, controllers: Sequence[str]) -> pd.DataFrame:
    """The main-results rows: ``controllers`` (config names), the Oracle and the RBC
    sensitivity row."""
    return runs[runs.controller.isin([NAMES[c] for c in (*controllers, "oracle")])
                | runs.controller.map(is_rbc_row)]


def frontier_runs(runs: pd.DataFrame, controllers: Sequence[str]) -> pd.DataFrame:
    """The rows the frontier figure compares: the main results (:func:`main_runs`) and the
    Constant sweep."""
    return pd.concat([main_runs(runs, controllers), runs[runs.controller == SWEEP]])


def system_id_frame(specs: Sequence[RunSpec], results: Sequence[Mapping]) -> pd.DataFrame:
    """One row per (strategy, seed, commissioning hours): the planning error over PEARL's
    horizon (``error``) and at one step (``one_step``), and the run's "no change" errors on
    its own held-out day (``no_change``, ``no_change_one_step``), degrees C."""
    return pd.DataFrame([{"strategy": s.config.strategy, "seed": s.config.seed, "hours": h, "error": e,
                          "one_step": e1, "no_change": r["no_change_error_c"],
                          "no_change_one_step": r["no_change_one_step_c"]}
                         for s, r in zip(specs, results)
                         for h, e, e1 in zip(r["hours"], r["planning_error_c"], r["one_step_error_c"])])


def no_change_errors(results: Sequence[Mapping], one_step: bool = False) -> np.ndarray:
    """The "no change" predictor's error of each system-ID run, over PEARL's horizon or at
    one step."""
    return np.array([r["no_change_one_step_c" if one_step else "no_change_error_c"] for r in results])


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


def decomposition_runs(runs: pd.DataFrame, building: str) -> pd.DataFrame:
    """The decomposition cells' runs in ``building``: one row per run with its ``network``,
    ``planner`` and ``mean_daily_reward``."""
    dec = runs[(runs.building == building) & runs.controller.isin(list(DECOMPOSITION_CELLS))].copy()
    dec["mean_daily_reward"] = [mean_daily_reward(d) for d in dec.daily_reward]
    cells = [DECOMPOSITION_CELLS[c] for c in dec.controller]
    dec["network"], dec["planner"] = [c[0] for c in cells], [c[1] for c in cells]
    return dec


def decomposition_table(runs: pd.DataFrame, building: str) -> pd.DataFrame:
    """Table chapter5/agent-decomposition: mean daily reward, rows planner, columns network."""
    return decomposition_runs(runs, building).pivot_table(index="planner", columns="network",
                                                          values="mean_daily_reward")


def oracle_daily_reward(runs: pd.DataFrame, building: str) -> float:
    """The Oracle's mean daily reward over its runs in ``building``."""
    oracle = runs[(runs.building == building) & (runs.controller == "Oracle")]
    return float(np.mean([mean_daily_reward(d) for d in oracle.daily_reward]))


def whole_period_reward(runs: pd.DataFrame, building: str, controller: str) -> float:
    """A controller's reward summed over the whole period (commissioning day included),
    mean over its runs: the basis the Oracle's pre-training passes are recorded on."""
    sub = runs[(runs.building == building) & (runs.controller == controller)]
    return float(np.mean([np.sum(d) for d in sub.daily_reward])) if len(sub) else float("nan")


def oracle_pretraining(runs: pd.DataFrame, building: str) -> pd.DataFrame:
    """The Oracle's pre-training curve in ``building``: one row per pass (``pass``, from 1)
    with the exploring, learning policy's whole-period reward, mean over the Oracle's runs,
    and the scored deterministic pass as ``pass`` = ``passes + 1`` (``deployed`` True).
    Empty when no Oracle ran there."""
    sub = runs[(runs.building == building) & (runs.controller == "Oracle")]
    if sub.empty:
        return pd.DataFrame(columns=["pass", "reward", "deployed"])
    curves = np.array([list(c) for c in sub.pretrain_rewards], float)
    rows = [{"pass": i + 1, "reward": float(r), "deployed": False} for i, r in enumerate(curves.mean(0))]
    rows.append({"pass": len(rows) + 1, "reward": whole_period_reward(runs, building, "Oracle"), "deployed": True})
    return pd.DataFrame(rows)


def oracle_cause(curve: pd.DataFrame, random: float, constant: float, holds: bool | None = None) -> str:
    """Which part of the Oracle falls short of the better of Random and Constant (each a
    whole-period reward), read from its pre-training ``curve`` (:func:`oracle_pretraining`):
    a collapse (the last pass more than twice as bad as the first: a curve that falls far
    below where it started, not one that dips while it learns), too little pre-training
    (no pass reached the better baseline), or a deployment that loses what exploring found;
    ``holds``: the sanity claim's verdict, when the whole-period means and the rule disagree."""
    deployed_rows = curve.deployed.to_numpy(bool)  # by position: the index may be anything
    rewards = curve.reward.to_numpy(float)
    passes, deployed = rewards[~deployed_rows], float(rewards[deployed_rows][0])
    bar = max(random, constant)
    head = (f"pre-training passes: first {passes[0]:.4g}, best {passes.max():.4g} (pass {int(passes.argmax()) + 1}), "
            f"last {passes[-1]:.4g}; the scored deterministic pass {deployed:.4g}; Random {random:.4g}, Constant "
            f"{constant:.4g} (whole-period sums)")
    if deployed >= bar:
        if holds is False:
            return head + (": the Oracle clears both by these means, but not by the rule (the evaluation period's "
                           "intervals)")
        return head + ": the Oracle clears both"
    if passes.max() < bar and passes[-1] < passes[0] - abs(passes[0]):
        return head + (": the pre-training collapsed (its last pass is more than twice as bad as its first, "
                       "exploring one): its settings diverge here, and more passes are unlikely to help")
    if passes.max() < bar:
        return head + ": no pass of the pre-training reached the better baseline: too little pre-training"
    return head + (": the exploring policy reached the better baseline during pre-training but its deterministic "
                   "deployment does not")


ORACLE_RULE = (RULE + " (against Random and Constant; where the Oracle and Constant both ran once, against Constant "
               "by the means)")


def oracle_sanity_claim(cis: CIs, n_runs: Mapping, runs: pd.DataFrame, building: str) -> Claim | None:
    """"The Oracle beats Random and Constant" (the issue's sanity check of the Oracle): its
    reward above each by :func:`better`, except that where the Oracle and the deterministic
    Constant both ran once they are compared by value; decided when the comparison with
    Random is. The evidence names the cause when it fails (:func:`oracle_cause`). None when
    the Oracle, Random or Constant did not run in ``building``."""
    if any(n_runs.get((building, c), 0) < 1 or (building, c, "reward") not in cis
           for c in ("Oracle", "Random", "Constant")):
        return None
    beats_random, ev_random = better(cis, n_runs, building, "Oracle", "Random", "reward", lower=False)
    if decided(n_runs, building, ("Oracle", "Constant")):
        beats_constant, ev_constant = better(cis, n_runs, building, "Oracle", "Constant", "reward", lower=False)
    else:
        oracle, constant = cis[(building, "Oracle", "reward")][0], cis[(building, "Constant", "reward")][0]
        beats_constant = oracle > constant
        ev_constant = f"Oracle {oracle:.4g} vs Constant {constant:.4g} (one run each: by value)"
    holds = bool(beats_random and beats_constant)
    cause = oracle_cause(oracle_pretraining(runs, building), whole_period_reward(runs, building, "Random"),
                         whole_period_reward(runs, building, "Constant"), holds)
    return Claim(f"{building}.oracle_sanity", holds,
                 "The pre-trained Oracle earns more reward than Random and Constant (a sanity check of the Oracle)",
                 f"{ev_random}; {ev_constant}; {cause}", ORACLE_RULE, decided(n_runs, building, ("Oracle", "Random")))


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
    rows = others + [c for c in controllers if is_rbc_row(c)]  # the sensitivity row counts here
    wins = [better(cis, n_runs, building, "PEARL", o, "reward", lower=False)[0] for o in rows]
    claims.append(Claim(f"{building}.pearl_highest_reward", all(wins),
                        "PEARL reaches the highest reward of all controllers but the Oracle (thesis: in every "
                        "building)",
                        "beats: " + ", ".join(o for o, w in zip(rows, wins) if w) + "; does not beat: "
                        + ", ".join(o for o, w in zip(rows, wins) if not w), RULE,
                        decided(n_runs, building, *(("PEARL", o) for o in rows))))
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


# --------------------------------------------------------------------------------------
# The non-learning frontier and load shifting
# --------------------------------------------------------------------------------------
#: the controllers that learn nothing (the frontier's points): the Constant sweep, the
#: sanity baselines and the RBC (with its sensitivity row)
NON_LEARNING = ("Constant", SWEEP, "Random", "Blind planner", "RBC")
FRONTIER_RULE = ("PEARL lies beyond the non-learning frontier when its 95% Student-t interval of emissions lies "
                 "below (i) the interval of every non-learning point that may be at least as comfortable (whose "
                 "comfort-penalty interval reaches down to PEARL's upper end or below) and (ii) the front "
                 "interpolated linearly between its points at PEARL's upper comfort penalty; not decided when no "
                 "non-learning point is as comfortable or PEARL ran once")


def is_non_learning(controller: str) -> bool:
    return controller in NON_LEARNING or is_rbc_row(controller)


def point_name(controller: str, setpoint: float, flow: float, other: float, building: str) -> str:
    """A frontier point's name: the controller's, or the Constant sweep's actions
    (thermostat, and in :data:`AHU_BUILDINGS` AHU flow and supply temperature, in [-1, 1])."""
    if controller != SWEEP:
        return controller
    levels = (setpoint, flow, other) if building in AHU_BUILDINGS else (setpoint,)
    return "Constant (" + ", ".join(f"{v:+.1f}" for v in levels) + ")"


def frontier_points(runs: pd.DataFrame, building: str) -> pd.DataFrame:
    """Every controller's point in ``building``: mean and 95% Student-t interval over runs
    of emissions (t) and comfort penalty, whether it learns, whether it lies on the
    non-learning Pareto front (no non-learning point is at least as good in both and
    better in one, by the means), and the first non-learning point that dominates it."""
    sub = runs[runs.building == building]
    rows = []
    for (ctrl, sp, flow, other), g in sub.groupby(["controller", "constant_setpoint", "constant_flow",
                                                   "constant_other"], sort=False):
        (em, em_lo, em_hi), (cp, cp_lo, cp_hi) = t_interval(g.emissions_t), t_interval(g.comfort_penalty)
        rows.append({"point": point_name(ctrl, sp, flow, other, building), "controller": ctrl,
                     "learns": not is_non_learning(ctrl), "runs": len(g), "emissions_t": em, "emissions_low": em_lo,
                     "emissions_high": em_hi, "comfort_penalty": cp, "comfort_low": cp_lo, "comfort_high": cp_hi})
    points = pd.DataFrame(rows)
    base = points[~points.learns]

    def dominator(r) -> str | None:
        better = base[(base.emissions_t <= r.emissions_t) & (base.comfort_penalty <= r.comfort_penalty)
                      & ((base.emissions_t < r.emissions_t) | (base.comfort_penalty < r.comfort_penalty))]
        return None if better.empty else better.sort_values("emissions_t").point.iloc[0]

    points["dominated_by"] = [dominator(r) for r in points.itertuples()]
    points["on_front"] = ~points.learns & points.dominated_by.isna()
    return points


def front_emissions(points: pd.DataFrame, comfort: float) -> float:
    """The non-learning front's emissions at comfort penalty ``comfort``: linear between the
    front's points (sorted by comfort), its least emissions beyond the least comfortable
    one, NaN below the most comfortable one (no non-learning point is that comfortable)."""
    front = points[points.on_front].sort_values("comfort_penalty")
    if front.empty or not np.isfinite(comfort) or comfort < front.comfort_penalty.iloc[0]:
        return float("nan")
    return float(np.interp(comfort, front.comfort_penalty, front.emissions_t))


def frontier_claim(points: pd.DataFrame, building: str, who: str = "PEARL") -> Claim | None:
    """"``who`` lies beyond the non-learning frontier" (:data:`FRONTIER_RULE`) in one building
    (``points``: :func:`frontier_points`); None when ``who`` was not run there."""
    if who not in set(points.point):
        return None
    me = points[points.point == who].iloc[0]
    base = points[~points.learns]
    values = [me.emissions_high, me.comfort_high, *base.emissions_low, *base.comfort_low]
    rivals = base[base.comfort_low <= me.comfort_high]
    beaten = rivals.emissions_low > me.emissions_high
    at = front_emissions(points, me.comfort_high)
    below_front = bool(np.isfinite(at) and me.emissions_high < at)
    unbeaten = ", ".join(f"{r.point} ({r.emissions_t:.3g} t, {r.comfort_penalty:.4g})"
                         for r in rivals[~beaten].itertuples())
    evidence = (f"{who}: {me.emissions_t:.3g} t [{me.emissions_low:.3g}, {me.emissions_high:.3g}], comfort penalty "
                f"{me.comfort_penalty:.4g} [{me.comfort_low:.4g}, {me.comfort_high:.4g}]; the front at {who}'s upper "
                "comfort penalty: " + (f"{at:.3g} t" if np.isfinite(at) else "none (no non-learning point is as "
                                                                           "comfortable)")
                + f"; {len(rivals)} non-learning point(s) may be as comfortable"
                + (f", not beaten: {unbeaten}" if unbeaten else ""))
    where = " (thesis: not compared; PEARL beats the RBC in Mixed-Use)" if building == "mixed_use" else ""
    decidable = bool(me.runs >= 2 and len(rivals) and np.all(np.isfinite(values)))
    return Claim(f"{building}.{who.lower()}_beyond_frontier", bool(decidable and beaten.all() and below_front),
                 f"{who} lies beyond the non-learning frontier: lower emissions at equal or better comfort{where}",
                 evidence, FRONTIER_RULE, decidable)


def load_shifting_claim(cis: CIs, n_runs: Mapping, building: str) -> Claim:
    """PEARL draws a smaller share of its electricity in the high-carbon steps (above their
    day's median intensity; :func:`high_carbon_share`) than the RBC."""
    holds, ev = better(cis, n_runs, building, "PEARL", "RBC", "high_carbon_share_pct")
    where = "thesis: shown on one day in the Office" if building == "offices" else "thesis: shown in the Office"
    return Claim(f"{building}.pearl_load_shifts", holds,
                 f"PEARL draws less of its electricity in the high-carbon hours than the RBC ({where})",
                 ev + " (% of the evaluated grid electricity drawn in the steps above their day's median carbon "
                 "intensity)",
                 RULE, decided(n_runs, building, ("PEARL", "RBC")))


RS = "Random Shooting (RS)"
CONTRAST_RULE = ("95% Welch intervals of the contrasts of the cells' mean daily rewards over runs "
                 "(thesislib.stats.contrast_interval)")


def decomposition_contrasts(dec: pd.DataFrame) -> dict[str, tuple[float, float, float]]:
    """The decomposition's effects, each ``(estimate, low, high)`` in mean daily reward
    (:func:`thesislib.stats.contrast_interval` over the cells' runs): ``planner`` (MPPI -
    RS, averaged over the two networks), ``network`` (probabilistic - deterministic,
    averaged over the planners), and MPPI - RS with each network (``planner.<network>``)."""
    cell = {(n, p): g.mean_daily_reward.to_numpy() for (n, p), g in dec.groupby(["network", "planner"])}
    order = [("Deterministic", RS), ("Deterministic", "MPPI"), ("Probabilistic", RS), ("Probabilistic", "MPPI")]
    groups = [cell[k] for k in order]
    out = {"planner": contrast_interval(groups, [-0.5, 0.5, -0.5, 0.5]),
           "network": contrast_interval(groups, [-0.5, -0.5, 0.5, 0.5])}
    for network in ("Deterministic", "Probabilistic"):
        out[f"planner.{network}"] = contrast_interval([cell[(network, "MPPI")], cell[(network, RS)]], [1, -1])
    return out


MATTERS_MORE = "The planner (MPPI vs RS) matters more than the network (probabilistic vs deterministic)"
MPPI_BEATS_RS = "MPPI beats random shooting with either network"


def decomposition_not_run(preset: str) -> list[Claim]:
    """The decomposition's claims, not decided, for a preset that runs no decomposition
    (``decomposition_runs = 0``)."""
    why = f"not run at the {preset!r} preset (decomposition_runs = 0): `default`, `long` and `full` run it"
    return [Claim("decomposition.mppi_matters_more", False, MATTERS_MORE, why, CONTRAST_RULE, False),
            Claim("decomposition.mppi_beats_rs", False, MPPI_BEATS_RS, why, CONTRAST_RULE, False)]


def decomposition_claims(dec: pd.DataFrame) -> list[Claim]:
    """Which matters more, the planner or the network, decided on the Welch intervals of
    their contrasts (``dec``: :func:`decomposition_runs`; none unless all four cells ran;
    not decided unless every cell has 2 runs or more)."""
    if dec.groupby(["network", "planner"]).ngroups != 4:
        return []
    per_cell = dec.groupby(["network", "planner"]).size()
    enough = bool(per_cell.min() >= 2)
    c = decomposition_contrasts(dec)
    text = lambda k: f"{c[k][0]:.4g} [{c[k][1]:.4g}, {c[k][2]:.4g}]"  # noqa: E731
    near = lambda lo, hi: 0.0 if lo <= 0 <= hi else min(abs(lo), abs(hi))  # noqa: E731
    planner_near, network_far = near(*c["planner"][1:]), max(abs(c["network"][1]), abs(c["network"][2]))
    runs_text = ", ".join(f"{n[:4]}./{p.split()[0]} {k}" for (n, p), k in per_cell.items())
    return [Claim("decomposition.mppi_matters_more", planner_near > network_far, MATTERS_MORE,
                  f"MPPI - RS {text('planner')}, probabilistic - deterministic {text('network')} mean daily reward "
                  f"(runs per cell: {runs_text})",
                  f"{CONTRAST_RULE}: holds if the planner effect's interval lies farther from 0 than every point "
                  "of the network effect's", enough),
            Claim("decomposition.mppi_beats_rs",
                  all(c[f"planner.{n}"][1] > 0 for n in ("Deterministic", "Probabilistic")), MPPI_BEATS_RS,
                  f"MPPI - RS: deterministic {text('planner.Deterministic')}, probabilistic "
                  f"{text('planner.Probabilistic')}",
                  f"{CONTRAST_RULE}: holds if the interval of MPPI - RS lies above 0 with both networks", enough)]


def _ci_text(x) -> tuple[float, float, float, str]:
    m, lo, hi = mean_ci(x)
    return m, lo, hi, f"{m:.2f} C [{lo:.2f}, {hi:.2f}]"


PAIRED_RULE = ('95% Student-t interval over the MV runs of (model error - "no change" error), each run on its '
               'own held-out day, lies below 0')


def system_id_claims(sysid: pd.DataFrame, commissioning_hours: float = 3.0) -> list[Claim]:
    """The system-ID claims (``sysid``: :func:`system_id_frame`): after the longest
    commissioning the max-variance (MV) model beats the random walk and the untrained
    network (hour 0; CIs over runs, one run per strategy supports none), it beats "no
    change" over PEARL's horizon and, after PEARL's ``commissioning_hours`` (else the
    shortest duration above 0), one step ahead (:func:`beats_no_change_claim`, paired per
    run), and its error falls with data."""
    hours_max = int(sysid.hours.max())
    err = {k: sysid[(sysid.strategy == k) & (sysid.hours == hours_max)].error.to_numpy()
           for k in ("max_variance", "random_walk")}
    untrained = sysid[sysid.hours == 0].error.to_numpy()
    mv, rw, un = (_ci_text(x) for x in (err["max_variance"], err["random_walk"], untrained))
    several = sysid[sysid.strategy == "max_variance"].seed.nunique() >= 2
    curve = system_id_curve_table(sysid)
    mv_curve = curve[curve.strategy == "max_variance"].set_index("hours")["mean"]
    shortest = min(h for h in mv_curve.index if h > 0)
    deployed = commissioning_hours if commissioning_hours in set(mv_curve.index) else shortest
    return [
        Claim("system_id.mv_beats_rw", bool(several and mv[2] < rw[1]),
              "Max-variance system ID gives a more accurate model than a random walk",
              f"planning error after {hours_max} h: MV {mv[3]}, RW {rw[3]}", RULE),
        Claim("system_id.mv_beats_untrained", bool(several and mv[2] < un[1]),
              "After the longest commissioning, the MV model beats the untrained network",
              f"MV {mv[3]} vs untrained (0 h, both strategies) {un[3]}", RULE),
        beats_no_change_claim(sysid, hours_max, one_step=False),
        falls_claim(sysid[(sysid.strategy == "max_variance") & (sysid.hours > 0)], mv_curve, shortest),
        beats_no_change_claim(sysid, deployed, one_step=True),
    ]


def beats_no_change_claim(sysid: pd.DataFrame, hours: float, one_step: bool) -> Claim:
    """After ``hours`` of MV commissioning the model's error (over PEARL's horizon, or one
    10-minute step ahead) lies below that of predicting "no change" on the same held-out
    day: a paired Student-t interval over the MV runs (:data:`PAIRED_RULE`); not decided
    with one run."""
    mv = sysid[(sysid.strategy == "max_variance") & (sysid.hours == hours)]
    model, base = ("one_step", "no_change_one_step") if one_step else ("error", "no_change")
    d, lo, hi = t_interval(mv[model] - mv[base])
    several = len(mv) >= 2
    what = "one step (10 min) ahead" if one_step else "over PEARL's planning horizon"
    return Claim("system_id.mv_beats_no_change" + ("_one_step" if one_step else ""), bool(several and hi < 0),
                 f'After {hours:g} h of MV commissioning the model beats predicting "no change" {what}',
                 f"MV {_ci_text(mv[model])[3]} vs no change {_ci_text(mv[base])[3]}; paired difference "
                 f"{d:.2f} C [{lo:.2f}, {hi:.2f}] over {len(mv)} run(s)", PAIRED_RULE, several)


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
