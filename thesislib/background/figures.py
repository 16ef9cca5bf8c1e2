"""Figures of the Chapter 2 notebook (each takes the output of :mod:`.experiments`)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import networkx as nx
import numpy as np
import pandas as pd
import seaborn as sns

from . import offline as O
from .mdp import ACTIONS, TabularMDP

CI = ("ci", 95)


def _grid_image(mdp: TabularMDP, values: np.ndarray) -> np.ndarray:
    img = np.full(mdp.shape, np.nan)
    for (r, c), v in zip(mdp.coords, values):
        img[r, c] = v
    return img


def _grid_axes(ax, mdp: TabularMDP, values, title, cmap="viridis", label=""):
    img = ax.imshow(_grid_image(mdp, values), cmap=cmap)
    ax.set_xticks([]), ax.set_yticks([])
    ax.set_title(title)
    plt.colorbar(img, ax=ax, fraction=0.046, pad=0.04, label=label)
    for s in np.flatnonzero(mdp.R > 0):
        ax.text(mdp.coords[s, 1], mdp.coords[s, 0], "G", ha="center", va="center", color="w", weight="bold")
    for s in np.flatnonzero(mdp.rho0 > 0):
        ax.text(mdp.coords[s, 1], mdp.coords[s, 0], "S", ha="center", va="center", color="w", weight="bold")


def value_iteration_figure(vi: dict):
    mdp = vi["mdp"]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), layout="constrained")
    _grid_axes(axes[0], mdp, vi["V"], r"$V^*(s)$ and the greedy policy", label=r"$V^*$")
    for s, a in enumerate(vi["policy"]):
        if mdp.terminal[s]:
            continue
        dr, dc = ACTIONS[a]
        axes[0].arrow(mdp.coords[s, 1] - 0.2 * dc, mdp.coords[s, 0] - 0.2 * dr, 0.3 * dc, 0.3 * dr,
                      head_width=0.15, color="w", length_includes_head=True)
    k = np.arange(1, len(vi["residuals"]) + 1)
    axes[1].semilogy(k, vi["residuals"], label=r"$\max_s |V_{k+1}(s) - V_k(s)|$")
    axes[1].semilogy(k, vi["residuals"][0] * mdp.gamma ** (k - 1), "--", label=r"$\gamma^k$ (contraction)")
    axes[1].set_xlabel("value-iteration sweep $k$")
    axes[1].set_title("Bellman optimality operator contracts")
    axes[1].legend()
    return fig


def control_figure(curves: pd.DataFrame):
    fig, ax = plt.subplots(figsize=(5.5, 3.5), layout="constrained")
    sns.lineplot(curves, x="step", y="return", hue="method", errorbar=CI, seed=0, ax=ax)
    ax.axhline(curves["optimal"].iloc[0], ls="--", c="k", lw=1, label=r"$J(\pi^*)$")
    ax.set_xlabel("environment steps")
    ax.set_ylabel(r"$J(\pi) = \mathbb{E}_{s_0 \sim \rho_0} V^\pi(s_0)$")
    ax.set_title("Value-based vs policy-gradient sample efficiency")
    ax.legend()
    return fig


def overestimation_figure(curves: pd.DataFrame):
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5), layout="constrained")
    long = curves.melt(id_vars=["critic", "seed", "step"], value_vars=["q_pred", "q_true"],
                       var_name="quantity", value_name="value")
    long["quantity"] = long["quantity"].map({"q_pred": r"critic $Q_1(s, \pi(s))$",
                                             "q_true": r"true return of $\pi$"})
    sns.lineplot(long, x="step", y="value", hue="critic", style="quantity", errorbar=CI, seed=0, ax=axes[0])
    axes[0].set_title("Predicted vs true value")
    sns.lineplot(curves, x="step", y="bias", hue="critic", errorbar=CI, seed=0, ax=axes[1])
    axes[1].axhline(0, c="k", lw=1)
    axes[1].set_title("Overestimation bias (predicted − true)")
    for ax in axes:
        ax.set_xlabel("environment steps")
    return fig


def successor_figure(demo: dict, fb: pd.DataFrame, state: int = 0, action: int = 3):
    mdp = demo["mdp"]
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.6), layout="constrained")
    _grid_axes(axes[0], mdp, demo["M"][state, action],
               r"SR $M^\pi(s_0, a_0=\mathrm{right}, s)$, uniform $\pi$", cmap="magma")
    tab = demo["table"].reset_index().melt(id_vars="reward", value_vars=["SR max error", "SF max error"],
                                           var_name="method", value_name="error")
    sns.barplot(tab, x="reward", y="error", hue="method", ax=axes[1])
    axes[1].set_yscale("log")
    # headroom above the tallest bar (a sixth of the decades shown, at least one) for the
    # legend, one row across the top, so that it never covers a bar
    low, high = axes[1].get_ylim()
    decades = np.log10(high) - np.log10(low)
    axes[1].set_ylim(low, high * 10 ** max(1.0, decades / 5))
    sns.move_legend(axes[1], "upper center", ncol=2, title=None, frameon=False)
    axes[1].set_ylabel(r"max $|Q - Q^\pi_R|$ / max $|Q^\pi_R|$")
    axes[1].set_title("Q recovered linearly for several rewards")
    axes[1].tick_params(axis="x", labelrotation=15)
    sns.barplot(fb, x="goal", y="normalised", errorbar=CI, seed=0, ax=axes[2], color="C2")
    axes[2].axhline(1.0, ls="--", c="k", lw=1)
    axes[2].set_ylim(-0.1, 1.1)
    axes[2].set_xlabel("goal state")
    axes[2].set_ylabel("(J_FB − J_random) / (J* − J_random)")
    axes[2].set_title("FB zero-shot goal reaching")
    return fig


def stitching_figure(demo: dict):
    pos = {n: (n[1], -n[0]) for n in O.STITCH_NODES}
    g = nx.Graph(O.lattice_edges(O.STITCH_NODES))
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.8), layout="constrained")
    colours = ["C0", "C1", "C4"]
    for ax, title in zip(axes, [r"graph MDP $\mathcal{M}$", r"dataset $\mathcal{D}_{offline}$",
                                r"offline Q-learning policy $\pi$"]):
        nx.draw_networkx_edges(g, pos, ax=ax, edge_color="0.8", width=2)
        nx.draw_networkx_nodes(g, pos, ax=ax, node_color=["C2" if n == O.STITCH_GOAL else
                                                          "C3" if n == O.STITCH_START else "0.6"
                                                          for n in g.nodes], node_size=350)
        ax.set_title(title)
        ax.axis("off")
    for k, traj in enumerate(demo["dataset"]):
        edges = list(zip(traj[:-1], traj[1:]))
        nx.draw_networkx_edges(nx.DiGraph(edges), pos, ax=axes[1], edge_color=colours[k], width=3,
                               arrows=True, arrowsize=15, connectionstyle=f"arc3,rad={0.1 * (k + 1)}")
    path_edges = list(zip(demo["path"][:-1], demo["path"][1:]))
    nx.draw_networkx_edges(nx.DiGraph(path_edges), pos, ax=axes[2], edge_color="C2", width=4,
                           arrows=True, arrowsize=18)
    axes[0].text(0.5, -0.08, "red: start, green: goal", transform=axes[0].transAxes, ha="center")
    axes[2].text(0.5, -0.08, f"{demo['q_steps']} steps (shortest: {demo['shortest']}); "
                 f"BC: {demo['bc_steps']:.1f} expected", transform=axes[2].transAxes, ha="center")
    return fig


def continuum_figure(df: pd.DataFrame):
    df = df.sort_values("order")
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.6), layout="constrained")
    for ax, (col, title) in zip(axes, [("return", "Return (evaluation)"),
                                       ("overestimation", r"Overestimation $Q(s_0,\pi(s_0)) - G$"),
                                       ("pit_rate", "Episodes ending in the pit")]):
        sns.barplot(df, x="method", y=col, errorbar=CI, seed=0, ax=ax, color="C0")
        ax.set_title(title)
        ax.set_xlabel("")
        ax.tick_params(axis="x", labelrotation=60)
    axes[0].axhline(df["dataset_return"].iloc[0], ls="--", c="k", lw=1, label="behaviour policy")
    axes[0].legend()
    axes[1].axhline(0, c="k", lw=1)
    fig.suptitle("behaviour cloning  ←→  reinforcement learning")
    return fig


def planning_figure(df: pd.DataFrame):
    fig, ax = plt.subplots(figsize=(5.5, 3.5), layout="constrained")
    sns.lineplot(df[df.planner != "MPPI, true model"], x="budget", y="return", hue="planner",
                 marker="o", errorbar=CI, seed=0, ax=ax)
    ref = df[df.planner == "MPPI, true model"]["return"].mean()
    ax.axhline(ref, ls="--", c="k", lw=1, label="MPPI with the true model")
    ax.set_xscale("log", base=2)
    ax.set_xlabel("action sequences evaluated per step")
    ax.set_ylabel("episode return")
    ax.set_title("MPC with a learned pendulum model")
    ax.legend()
    return fig


def memory_figure(df: pd.DataFrame):
    fig, ax = plt.subplots(figsize=(5.5, 3.5), layout="constrained")
    sns.lineplot(df, x="update", y="success", hue="policy", errorbar=CI, seed=0, ax=ax)
    ax.axhline(0.5, ls=":", c="k", lw=1, label="chance")
    ax.set_ylim(0.3, 1.05)
    ax.set_xlabel("policy-gradient updates")
    ax.set_ylabel("success rate")
    ax.set_title("Cue recall: memory vs memoryless")
    ax.legend()
    return fig
