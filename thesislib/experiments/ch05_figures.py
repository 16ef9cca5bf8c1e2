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

#: the controllers' colours: the package's palette, greys for the sanity baselines
COLOURS = {**PALETTE, "Constant": (0.6, 0.6, 0.6), "Random": (0.74, 0.74, 0.13),
           "Blind planner": (0.4, 0.4, 0.4)}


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
            em, T = _stacked(sub, "cumulative_emissions_t"), _stacked(sub, "daily_mean_temperature")
            days = np.arange(1, em.shape[1] + 1)
            for ax, y in ((axes[0, j], em), (axes[1, j], T)):
                ax.plot(days, y.mean(0), label=ctrl, color=COLOURS[ctrl])
                ax.fill_between(days, y.mean(0) - y.std(0), y.mean(0) + y.std(0), color=COLOURS[ctrl], alpha=0.2)
        axes[1, j].axhspan(T_LOW, T_HIGH, color="tab:green", alpha=0.1, zorder=0, label="comfort band")
        axes[0, j].set_title(_title(building))
        axes[1, j].set_xlabel("day")
    axes[0, 0].set_ylabel("cumulative emissions (tCO$_2$)")
    axes[1, 0].set_ylabel("daily mean temperature (°C)")
    axes[0, 0].legend()
    return fig


def load_shifting_figure(main: pd.DataFrame, building: str, day: int, carbon: np.ndarray,
                         controllers: Sequence[str] = ("RBC", "PEARL")) -> plt.Figure:
    """HVAC power of ``controllers`` on ``day`` (0-based) of the period in ``building``,
    mean over runs, against that day's hourly grid carbon intensity ``carbon`` (24 values)."""
    fig, ax = plt.subplots(figsize=(7, 3.5), layout="constrained")
    steps = slice(day * STEPS_PER_DAY, (day + 1) * STEPS_PER_DAY)
    for ctrl in controllers:
        sub = main[(main.building == building) & (main.controller == ctrl)]
        ax.plot(np.arange(STEPS_PER_DAY) / STEPS_PER_HOUR, _stacked(sub, "power_kw")[:, steps].mean(0),
                label=f"{ctrl} HVAC power", color=COLOURS[ctrl])
    ax2 = ax.twinx()
    ax2.step(np.arange(24), carbon, where="post", color="k", ls="--", label="grid carbon intensity")
    ax.set_title(f"{_title(building)}, day {day + 1}")
    ax.set_xlabel("hour of day")
    ax.set_ylabel("kW")
    ax2.set_ylabel("gCO$_2$/kWh")
    ax.legend(loc="upper left")
    ax2.legend(loc="upper right")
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
            r = _stacked(main[(main.building == building) & (main.controller == ctrl)], "daily_reward")
            axes[0, j].plot(np.arange(1, r.shape[1] + 1), r.mean(0), label=ctrl, color=COLOURS[ctrl])
        axes[0, j].set_title(_title(building))
        axes[0, j].set_xlabel("day")
    axes[0, 0].set_ylabel("daily reward")
    axes[0, 0].legend()
    return fig
