"""Chapter 4's figures, drawn from the tidy frames and tables of :mod:`.ch04`.

Each function takes DataFrames (never runs anything) and returns a matplotlib figure;
names follow the thesis's figure labels (``chapter4/bfm-failure-mode`` ...). Error bars
are the 95% stratified-bootstrap CIs of the IQM (the thesis's plots; its tables give
standard deviations).
"""

from __future__ import annotations

from collections.abc import Mapping

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from .ch04 import DOMAIN_LABELS, ROUTE_LABELS, label

#: FB orange and HILP lilac as in Chapter 3; FB-M green, FB-stack blue, the oracle black
COLOURS = {"FB": "#e66101", "HILP": "#b2abd2", "FB-stack": "#2c7bb6", "FB-M": "#1a9641", "oracle": "#000000",
           "FB-M (GRU)": "#1a9641", "FB-M (transformer)": "#7b3294", "FB-M (S4d)": "#a6611a"}


def _bars(ax, t: pd.DataFrame, value: str = "IQM", low: str = "low", high: str = "high") -> None:
    labels = [label(m) for m in t["method"]]
    x = np.arange(len(t))
    ax.bar(x, t[value], yerr=np.array([t[value] - t[low], t[high] - t[value]], float), capsize=3,
           color=[COLOURS.get(lab, "0.5") for lab in labels])
    ax.set_xticks(x, labels, rotation=45, fontsize=7, ha="right")


def failure_mode_figure(table: pd.DataFrame, oracle: float | None = None) -> plt.Figure:
    """Fig. chapter4/bfm-failure-mode: FB's all-task IQM (95% CI) with the partial view
    reaching all networks, F and π only (state misidentification) or B only (task
    misidentification); the dashed line is FB on the MDP."""
    fig, ax = plt.subplots(figsize=(4.6, 3.4), layout="constrained")
    t = table.set_index("route").loc[[r for r in ("all", "f_pi_only", "b_only") if r in set(table["route"])]]
    x = np.arange(len(t))
    ax.bar(x, t["IQM"], yerr=np.array([t["IQM"] - t["low"], t["high"] - t["IQM"]], float), capsize=3,
           color=COLOURS["FB"])
    ax.set_xticks(x, [f"observations to\n{ROUTE_LABELS[r]}" for r in t.index], fontsize=8)
    if oracle is not None:
        ax.axhline(oracle, color="k", ls="--", lw=1, label="FB on the MDP")
        ax.legend(fontsize=7)
    ax.set(ylabel="all-task IQM score", ylim=(0, None), title="FB's failure modes")
    return fig


def states_figure(table: pd.DataFrame) -> plt.Figure:
    """Fig. chapter4/pomdp-states: per (observation view, domain) each method's IQM
    normalised to FB on the MDP (the oracle, dashed at 1)."""
    settings = table[["setting", "domain"]].drop_duplicates().to_numpy().tolist()
    fig, axes = plt.subplots(1, len(settings), figsize=(2.9 * len(settings), 3.3), layout="constrained",
                             squeeze=False)
    for ax, (obs, dom) in zip(axes[0], settings):
        g = table[(table["setting"] == obs) & (table["domain"] == dom)].reset_index(drop=True)
        _bars(ax, g, "IQM / oracle", "low / oracle", "high / oracle")
        ax.axhline(1.0, color="k", ls="--", lw=1)
        ax.set(title=f"{DOMAIN_LABELS.get(dom, dom)} {obs}", ylim=(0, None))
    axes[0, 0].set_ylabel("IQM / oracle's IQM")
    return fig


def generalisation_figure(table: pd.DataFrame) -> plt.Figure:
    """Fig. chapter4/generalisation: per (domain, test dynamics scale) each method's IQM
    (95% CI); x1.0 interpolates between the training scales, x2.0 extrapolates."""
    settings = table[["domain", "setting"]].drop_duplicates().to_numpy().tolist()
    fig, axes = plt.subplots(1, len(settings), figsize=(3.2 * len(settings), 3.3), layout="constrained",
                             squeeze=False)
    for ax, (dom, scale) in zip(axes[0], settings):
        g = table[(table["domain"] == dom) & (table["setting"] == scale)].reset_index(drop=True)
        _bars(ax, g)
        kind = "interpolation" if scale == "x1" else "extrapolation" if scale == "x2" else "test"
        ax.set(title=f"{DOMAIN_LABELS.get(dom, dom)}, dynamics {scale} ({kind})", ylim=(0, None))
    axes[0, 0].set_ylabel("all-task IQM score")
    return fig


def memory_models_figure(table: pd.DataFrame) -> plt.Figure:
    """Fig. chapter4/memory-models: flickering walker, memory (and observations) in B
    only / F and π only / all, FB beside FB-M with each memory model."""
    routes = [r for r in ("b_only", "f_pi_only", "all") if r in set(table["route"])]
    fig, axes = plt.subplots(1, len(routes), figsize=(3.2 * len(routes), 3.3), layout="constrained",
                             squeeze=False, sharey=True)
    for ax, r in zip(axes[0], routes):
        _bars(ax, table[table["route"] == r].reset_index(drop=True))
        ax.set(title=f"observations to {ROUTE_LABELS[r]}")
    # once every panel is drawn: a shared axis limited after the first panel cuts the others' bars
    axes[0, 0].set(ylabel="all-task IQM score", ylim=(0, None))
    return fig


def sweep_figure(tables: Mapping[str, pd.DataFrame], xlabel: Mapping[str, str]) -> plt.Figure:
    """The appendix sweeps: IQM (95% CI) against the swept value, one panel per sweep
    (``tables[name]`` has columns value, IQM, low, high and optionally observation)."""
    fig, axes = plt.subplots(1, len(tables), figsize=(4.0 * len(tables), 3.2), layout="constrained", squeeze=False)
    for ax, (name, t) in zip(axes[0], tables.items()):
        for key, g in t.groupby(["observation", "method"], sort=False):
            g = g.sort_values("value")
            ax.errorbar(g["value"], g["IQM"], yerr=np.array([g["IQM"] - g["low"], g["high"] - g["IQM"]], float),
                        marker="o",
                        capsize=3, label=f"{label(key[1])} {key[0]}")
        ax.set(xlabel=xlabel.get(name, name), ylabel="all-task IQM score", title=name, ylim=(0, None))
        ax.legend(fontsize=7)
    return fig
