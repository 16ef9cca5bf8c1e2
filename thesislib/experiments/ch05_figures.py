"""Chapter 5's figures, drawn from the tidy frames of :mod:`.ch05`.

Each function takes DataFrames (never runs anything) and returns a matplotlib figure;
names follow the thesis's figures (emissions and temperature, load shifting, system ID,
daily reward).
"""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from ..envs.buildings.interface import STEPS_PER_DAY, STEPS_PER_HOUR
from ..envs.buildings.reward import T_HIGH, T_LOW
from ..plotting import PALETTE
from .ch05 import SWEEP, is_rbc_row

#: the controllers' colours: the package's palette, greys for the sanity baselines
COLOURS = {**PALETTE, "Constant": (0.6, 0.6, 0.6), "Random": (0.74, 0.74, 0.13),
           "Blind planner": (0.4, 0.4, 0.4), SWEEP: (0.75, 0.75, 0.75)}


#: the RBC sensitivity rows (:data:`.ch05.RBC_ROW`): brown, apart from the greys of the baselines
RBC_SENSITIVITY_COLOUR = (0.55, 0.34, 0.29)


def colour(ctrl: str):
    """A controller's colour."""
    return RBC_SENSITIVITY_COLOUR if is_rbc_row(ctrl) else COLOURS[ctrl]


def _title(building: str) -> str:
    return building.replace("_", " ")


def _stacked(sub: pd.DataFrame, column: str) -> np.ndarray:
    """Runs x time of a per-run list column."""
    return np.array(sub[column].tolist())


def emissions_temperature_figure(main: pd.DataFrame, buildings: Sequence[str]) -> plt.Figure:
    """Cumulative emissions (top) and daily mean building temperature (bottom) per building,
    mean and one standard deviation over runs of each controller; the comfort band shaded."""
    fig, axes = plt.subplots(2, len(buildings), figsize=(4.5 * len(buildings), 6), squeeze=False,
                             layout="constrained", sharex=True)
    for j, building in enumerate(buildings):
        for ctrl in main.controller.unique():
            sub = main[(main.building == building) & (main.controller == ctrl)]
            if sub.empty:  # a row run in some buildings only (the RBC sensitivity row)
                continue
            em, T = _stacked(sub, "cumulative_emissions_t"), _stacked(sub, "daily_mean_temperature")
            days = np.arange(1, em.shape[1] + 1)
            for ax, y in ((axes[0, j], em), (axes[1, j], T)):
                ax.plot(days, y.mean(0), label=ctrl, color=colour(ctrl))
                ax.fill_between(days, y.mean(0) - y.std(0), y.mean(0) + y.std(0), color=colour(ctrl), alpha=0.2)
        axes[1, j].axhspan(T_LOW, T_HIGH, color="tab:green", alpha=0.1, zorder=0, label="comfort band")
        axes[0, j].set_title(_title(building))
        axes[1, j].set_xlabel("day")
    axes[0, 0].set_ylabel("cumulative emissions (tCO$_2$)")
    axes[1, 0].set_ylabel("daily mean temperature (°C)")
    axes[0, 0].legend()
    return fig


def load_shifting_figure(main: pd.DataFrame, building: str, day: int, carbon: np.ndarray,
                         controllers: Sequence[str] = ("RBC", "PEARL")) -> plt.Figure:
    """Figure "load shifting": one panel per controller (the thesis: RBC top, PEARL bottom),
    its grid electricity on ``day`` (0-based) of the period in ``building``, mean over runs,
    against that day's hourly grid carbon intensity ``carbon`` (24 values). Both are drawn
    as shares of the day's peak; the shaded area lies between the carbon curve and the
    power curve where carbon is the higher, our reading of the thesis's "we wish to
    maximise the shaded area": power drawn away from the high-carbon hours."""
    fig, axes = plt.subplots(len(controllers), 1, figsize=(7, 2.4 * len(controllers)), layout="constrained",
                             sharex=True, squeeze=False)
    steps = slice(day * STEPS_PER_DAY, (day + 1) * STEPS_PER_DAY)
    hours = np.arange(STEPS_PER_DAY) / STEPS_PER_HOUR
    c = np.repeat(np.asarray(carbon, float), STEPS_PER_HOUR)[:STEPS_PER_DAY]
    c = c / c.max()
    for ax, ctrl in zip(axes[:, 0], controllers):
        sub = main[(main.building == building) & (main.controller == ctrl)]
        kw = _stacked(sub, "grid_kw")[:, steps].mean(0)
        p = kw / max(kw.max(), 1e-9)
        ax.plot(hours, p, color=colour(ctrl), label=f"{ctrl} grid electricity (peak {kw.max():.3g} kW)")
        ax.plot(hours, c, color="k", ls="--", lw=1, label="grid carbon intensity")
        ax.fill_between(hours, p, c, where=c > p, color=colour(ctrl), alpha=0.25)
        ax.set_ylabel("share of the day's peak")
        ax.set_ylim(0, 1.3)  # headroom for the legend above the curves
        ax.set_title(f"{ctrl}, {_title(building)}, day {day + 1}")
        ax.legend(loc="upper center", ncol=2, fontsize="small")
    axes[-1, 0].set_xlabel("hour of day")
    return fig


def frontier_figure(points: dict[str, pd.DataFrame]) -> plt.Figure:
    """Emissions against comfort penalty, one panel per building (``points``: building ->
    :func:`.ch05.frontier_points`): the non-learning points in grey with the Pareto front
    through them, every controller's mean with its 95% intervals."""
    fig, axes = plt.subplots(1, len(points), figsize=(4.8 * len(points), 4), squeeze=False, layout="constrained")
    for ax, (building, pts) in zip(axes[0], points.items()):
        sweep = pts[pts.controller == SWEEP]
        ax.scatter(sweep.comfort_penalty, sweep.emissions_t, s=14, color=COLOURS[SWEEP], label=SWEEP, zorder=2)
        front = pts[pts.on_front].sort_values("comfort_penalty")
        # straight between the front's points (as the verdict's rule), then flat to the right
        right = max(pts.comfort_penalty.max(), front.comfort_penalty.max()) * 1.2
        c = np.concatenate([np.linspace(a, b, 50) for a, b in zip(front.comfort_penalty.iloc[:-1],
                                                                   front.comfort_penalty.iloc[1:])]
                           + [[front.comfort_penalty.iloc[-1], right]])
        ax.plot(c, np.interp(c, front.comfort_penalty, front.emissions_t), color="0.3", lw=1,
                label="non-learning front", zorder=1)
        for r in pts[pts.controller != SWEEP].itertuples():
            ax.errorbar(r.comfort_penalty, r.emissions_t,
                        xerr=[[r.comfort_penalty - r.comfort_low], [r.comfort_high - r.comfort_penalty]],
                        yerr=[[r.emissions_t - r.emissions_low], [r.emissions_high - r.emissions_t]],
                        fmt="o" if r.learns else "s", color=colour(r.controller), label=r.point, capsize=2,
                        zorder=3)
        ax.set_xscale("symlog", linthresh=10)
        ax.set_xlabel("comfort penalty (the reward's temperature term)")
        ax.set_title(_title(building))
    axes[0, 0].set_ylabel("emissions (tCO$_2$)")
    handles = {}
    for ax in axes[0]:  # every label once, whichever building has it
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, h)
    fig.legend(handles.values(), handles.keys(), loc="outside right upper", fontsize="small")
    return fig


def system_id_figure(curve: pd.DataFrame, no_change: np.ndarray, building: str) -> plt.Figure:
    """Planning error vs commissioning hours (``curve``: :func:`.ch05.system_id_curve_table`),
    MV and RW with one standard deviation over runs, and the "no change" error (dashed)."""
    fig, ax = plt.subplots(figsize=(5, 3.5), layout="constrained")
    for strategy, label, color in (("max_variance", "MV (PEARL)", PALETTE["PEARL"]), ("random_walk", "RW", "0.4")):
        c = curve[curve.strategy == strategy]
        ax.errorbar(c.hours, c["mean"], yerr=c["std"].fillna(0), marker="o", label=label, color=color, capsize=3)
    ax.axhline(no_change.mean(), color="k", ls="--", lw=1, label='"no change"')
    ax.set_yscale("log")
    ax.set_xlabel("commissioning period (hours)")
    ax.set_ylabel("planning error, zone temperature (°C)")
    ax.set_title(_title(building))
    ax.legend()
    return fig


def daily_reward_figure(main: pd.DataFrame, buildings: Sequence[str]) -> plt.Figure:
    """Daily reward per building, mean over runs of each controller."""
    fig, axes = plt.subplots(1, len(buildings), figsize=(4.5 * len(buildings), 3.2), squeeze=False,
                             layout="constrained")
    for j, building in enumerate(buildings):
        for ctrl in main.controller.unique():
            sub = main[(main.building == building) & (main.controller == ctrl)]
            if sub.empty:
                continue
            r = _stacked(sub, "daily_reward")
            axes[0, j].plot(np.arange(1, r.shape[1] + 1), r.mean(0), label=ctrl, color=colour(ctrl))
        axes[0, j].set_title(_title(building))
        axes[0, j].set_xlabel("day")
    axes[0, 0].set_ylabel("daily reward")
    axes[0, 0].legend()
    return fig
