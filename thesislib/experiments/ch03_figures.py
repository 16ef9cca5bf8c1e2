"""Chapter 3's figures, drawn from the tidy frames of :mod:`.ch03`.

Each function takes DataFrames (never runs anything) and returns a matplotlib figure;
names follow the thesis's figure labels (``chapter3/overestimate`` ...).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import scipy.stats

from .ch03 import DATASET_LABELS, DOMAIN_LABELS, MAX_SCORE, METHOD_LABELS

#: the thesis's colours: FB orange, VC-FB green, MC-FB blue (Chapter 3 figures)
COLOURS = {"FB": "#e66101", "VC-FB": "#1a9641", "MC-FB": "#2c7bb6", "DVC-FB": "#7b3294", "VC-SF": "#a6611a",
           "SF-LAP": "#80cdc1", "HILP": "#b2abd2", "GC-IQL": "#dfc27d", "CQL": "#404040", "TD3": "#999999",
           "random actions": "#bbbbbb", "zero actions": "#dddddd"}


def _label(method: str) -> str:
    return METHOD_LABELS.get(method, method)


def _all_task_curve(curves: pd.DataFrame, keys: Sequence[str]) -> pd.DataFrame:
    """Per ``keys`` and step: the all-task IQM of each seed, averaged over seeds (the
    thesis's learning curve)."""
    per_seed = (curves.groupby([*keys, "step", "seed"])["score"]
                .agg(lambda s: scipy.stats.trim_mean(s, 0.25)).reset_index())
    return per_seed.groupby([*keys, "step"])["score"].mean().reset_index()


def overestimate_figure(q: pd.DataFrame, curves: pd.DataFrame, sizes: Mapping) -> plt.Figure:
    """Fig. chapter3/overestimate: FB's predicted Q (log scale) during training and the
    rollout IQM, maze, RND vs RANDOM at each dataset size (``sizes[(dataset, size)]`` = n)."""
    fig, (ax_q, ax_r) = plt.subplots(1, 2, figsize=(10, 3.8), layout="constrained")
    keys = sorted({(d, s) for d, s in zip(q["dataset"], q["size"].fillna(-1))}, key=lambda k: (k[0], sizes[k]))
    ns = sorted({sizes[k] for k in keys})
    shade = {n: 0.35 + 0.65 * i / max(len(ns) - 1, 1) for i, n in enumerate(ns)}
    base = {"rnd": "#2c7bb6", "random": "#d7191c"}
    curve = _all_task_curve(curves.assign(size=curves["size"].fillna(-1)), ["dataset", "size"])
    for d, s in keys:
        n = sizes[(d, s)]
        style = dict(color=base.get(d, "k"), alpha=shade[n], label=f"{DATASET_LABELS.get(d, d)} {n:,}")
        g = q[(q["dataset"] == d) & (q["size"].fillna(-1) == s)]
        ax_q.plot(g["step"], np.maximum(g["q"].to_numpy(float), 1e-3), marker=".", **style)
        c = curve[(curve["dataset"] == d) & (curve["size"] == s)]
        ax_r.plot(c["step"], c["score"], marker="o", **style)
    ax_q.set(yscale="log", xlabel="learning step", ylabel="predicted Q (batch mean)",
             title="FB's predicted values")
    ax_r.set(xlabel="learning step", ylabel="all-task IQM return", ylim=(0, MAX_SCORE), title="rollout returns")
    ax_r.legend(fontsize=7, ncol=2)
    return fig


def didactic_figure(field: Mapping, results: Mapping[str, Mapping], tasks: Sequence[str]) -> plt.Figure:
    """Fig. chapter3/didactic: (a) the no-left dataset's mean action per cell; then per
    method the best seed's path to each goal."""
    from ..envs.tasks import MAZE_GOALS, MAZE_START_X, MAZE_START_Y

    n = 1 + len(results)
    fig, axes = plt.subplots(1, n, figsize=(3.6 * n, 3.6), layout="constrained")
    ax = axes[0]
    X, Y = np.meshgrid(field["x"], field["y"], indexing="ij")
    ok = field["count"] > 0
    ax.quiver(X[ok], Y[ok], field["u"][ok], field["v"][ok], angles="xy", scale=6, color="0.3")
    ax.set_title("(a) data: no action moves left")
    goal_colours = ["#2c7bb6", "#7b3294", "#1a9641", "#e66101"]
    for k, (method, res) in enumerate(results.items(), start=1):
        ax = axes[k]
        for j, task in enumerate(tasks):
            paths, rets = np.asarray(res["paths"][task]), np.asarray(res["path_returns"][task])
            best = int(np.argmax(rets))
            ax.plot(paths[best][:, 0], paths[best][:, 1], color=goal_colours[j % 4], lw=1.5,
                    label=f"{task.split('reach_')[-1]}: {rets[best]:.0f}")
        ax.set_title(f"({chr(ord('a') + k)}) {_label(method)}: best rollouts")
        ax.legend(fontsize=7, loc="lower right")
    for ax in axes:
        for j, task in enumerate(tasks):
            gx, gy = MAZE_GOALS[task.split("point_mass_maze_")[-1]]
            ax.scatter([gx], [gy], s=120, marker="*", color=goal_colours[j % 4], zorder=5)
        ax.add_patch(plt.Rectangle((MAZE_START_X[0], MAZE_START_Y[0]), MAZE_START_X[1] - MAZE_START_X[0],
                                   MAZE_START_Y[1] - MAZE_START_Y[0], fill=False, ls="--", color="0.5"))
        ax.axhline(0, color="0.85", lw=0.8)
        ax.axvline(0, color="0.85", lw=0.8)
        ax.set(xlim=(-0.3, 0.3), ylim=(-0.3, 0.3), aspect="equal", xticks=[], yticks=[])
    return fig


def _aggregate_bars(ax, table: pd.DataFrame, by_cql: bool, title: str, xlabel: str) -> None:
    """Horizontal IQM bars with 95% CIs per method (a dashed line at CQL's level when the
    table is normalised to CQL)."""
    t = table.reset_index(drop=True)
    labels = [_label(m) for m in t["method"]]
    y = np.arange(len(t))
    ax.barh(y, t["IQM"], xerr=[t["IQM"] - t["low"], t["high"] - t["IQM"]],
            color=[COLOURS.get(lab, "0.5") for lab in labels], capsize=3)
    if by_cql:
        ax.axvline(1.0, color="k", ls="--", lw=1)
    ax.set(yticks=y, yticklabels=labels, xlabel=xlabel, title=title)


def all_task_figure(normalised: pd.DataFrame, profiles: pd.DataFrame, *, by_cql: bool = True) -> plt.Figure:
    """Fig. chapter3/all-task-performance: (left) IQM normalised to CQL with 95% CIs
    (raw IQM when ``by_cql`` is False: CQL's IQM too small to divide by);
    (right) performance profiles over every run x task score."""
    fig, (ax_b, ax_p) = plt.subplots(1, 2, figsize=(10, 3.8), layout="constrained")
    _aggregate_bars(ax_b, normalised, by_cql, "aggregate (100k datasets)",
                    "IQM score / CQL's IQM" if by_cql else "IQM score (raw: CQL's IQM too small to normalise by)")
    for col in profiles.columns:
        ax_p.plot(profiles.index * MAX_SCORE, profiles[col], label=col, color=COLOURS.get(col, None))
    ax_p.set(xlabel="score τ", ylabel="fraction of runs with score > τ", title="performance profiles")
    ax_p.legend(fontsize=7)
    return fig


def dataset_domain_figure(table: pd.DataFrame) -> plt.Figure:
    """Fig. chapter3/dataset-domain-performance: IQM per (dataset, domain) with 95% CIs."""
    settings = table[["dataset", "domain"]].drop_duplicates().to_numpy().tolist()
    fig, axes = plt.subplots(1, len(settings), figsize=(3.4 * len(settings), 3.4), layout="constrained",
                             squeeze=False)
    for ax, (d, dom) in zip(axes[0], settings):
        g = table[(table["dataset"] == d) & (table["domain"] == dom)].reset_index(drop=True)
        labels = [_label(m) for m in g["method"]]
        x = np.arange(len(g))
        ax.bar(x, g["IQM"], yerr=[g["IQM"] - g["low"], g["high"] - g["IQM"]], capsize=3,
               color=[COLOURS.get(lab, "0.5") for lab in labels])
        ax.set_xticks(x, labels, rotation=60, fontsize=7)
        ax.set(title=f"{DATASET_LABELS.get(d, d)} / {DOMAIN_LABELS.get(dom, dom)}", ylim=(0, None))
    axes[0, 0].set_ylabel("IQM score")
    return fig


def size_figure(table: pd.DataFrame) -> plt.Figure:
    """Fig. "dataset size performance": aggregate IQM vs RND size, 95% CI bands."""
    fig, ax = plt.subplots(figsize=(5, 3.6), layout="constrained")
    for m, g in table.groupby("method", sort=False):
        g = g.sort_values("transitions")
        c = COLOURS.get(_label(m))
        ax.plot(g["transitions"], g["IQM"], marker="o", color=c, label=_label(m))
        ax.fill_between(g["transitions"], g["low"], g["high"], color=c, alpha=0.2)
    ax.set(xscale="log", xlabel="RND dataset size (transitions)", ylabel="IQM score")
    ax.legend()
    return fig


def learning_curves_figure(curves: pd.DataFrame) -> plt.Figure:
    """Appendix: seed-averaged all-task IQM learning curves per (domain, dataset)."""
    curve = _all_task_curve(curves, ["domain", "dataset", "method"])
    settings = curve[["domain", "dataset"]].drop_duplicates().to_numpy().tolist()
    fig, axes = plt.subplots(1, len(settings), figsize=(3.4 * len(settings), 3.2), layout="constrained",
                             squeeze=False)
    for ax, (dom, d) in zip(axes[0], settings):
        g = curve[(curve["domain"] == dom) & (curve["dataset"] == d)]
        for m, h in g.groupby("method", sort=False):
            ax.plot(h["step"], h["score"], marker=".", label=_label(m), color=COLOURS.get(_label(m)))
        ax.set(title=f"{DOMAIN_LABELS.get(dom, dom)} / {DATASET_LABELS.get(d, d)}", xlabel="learning step")
    axes[0, 0].set_ylabel("all-task IQM")
    axes[0, -1].legend(fontsize=7)
    return fig


def sensitivity_figure(tables: Mapping[str, pd.DataFrame],
                       means: Mapping[str, pd.DataFrame] | None = None,
                       reference: Mapping[str, Mapping[str, float]] | None = None) -> plt.Figure:
    """Appendix: IQM (95% CI) against a swept hyperparameter, one panel per sweep
    (``tables[name]`` has columns value, method, IQM, low, high); with ``means`` (the same
    with a ``mean`` column) a second row shows the mean score, 95% CI. ``reference``
    (``{method: {"IQM": v, "mean": w}}``, e.g. FB on the same data, which has no budget)
    is drawn as a dashed line in each row; keyed by panel names instead, each panel gets its own."""
    rows = [("IQM", tables)] + ([("mean", means)] if means else [])
    per_panel = any(k in tables for k in reference or {})
    fig, axes = plt.subplots(len(rows), len(tables), figsize=(4.2 * len(tables), 3.4 * len(rows)),
                             layout="constrained", squeeze=False)
    for r, (col, tabs) in enumerate(rows):
        for ax, (name, t) in zip(axes[r], tabs.items()):
            for m, g in t.groupby("method", sort=False):
                g = g.sort_values("value")
                c = COLOURS.get(_label(m))
                # arrays, not Series: matplotlib calls float() on a one-row Series (deprecated in pandas)
                yerr = [(g[col] - g["low"]).to_numpy(), (g["high"] - g[col]).to_numpy()]
                ax.errorbar(g["value"].to_numpy(), g[col].to_numpy(), yerr=yerr, marker="o", capsize=3, color=c,
                            label=_label(m))
            ref = (reference or {}).get(name, {}) if per_panel else (reference or {})
            for m, v in ref.items():
                if col in v:
                    ax.axhline(v[col], ls="--", lw=1, color=COLOURS.get(_label(m), "0.4"), label=f"{_label(m)} (no τ)")
            ax.set(xscale="log", xlabel=name, ylabel=f"{col} score")
            ax.legend(fontsize=7)
    return fig


def d4rl_figure(aggregate: pd.DataFrame, per_dataset: pd.DataFrame, *, by_cql: bool = True) -> plt.Figure:
    """Fig. chapter3/d4rl-performance: (left) the aggregate IQM over every D4RL dataset,
    normalised to CQL's (raw D4RL normalised scores when ``by_cql`` is False), 95% CIs;
    (right) the D4RL normalised score per dataset (the appendix table), 95% CIs."""
    fig, (ax_a, ax_d) = plt.subplots(1, 2, figsize=(11, 3.8), layout="constrained",
                                     gridspec_kw={"width_ratios": [1, 2]})
    _aggregate_bars(ax_a, aggregate, by_cql, "aggregate (D4RL)",
                    "IQM / CQL's IQM" if by_cql else "IQM D4RL score (raw: CQL's too small to normalise by)")
    settings = per_dataset[["domain", "dataset"]].drop_duplicates().to_numpy().tolist()
    methods = list(dict.fromkeys(per_dataset["method"]))
    width = 0.8 / max(len(methods), 1)
    for k, m in enumerate(methods):
        g = per_dataset[per_dataset["method"] == m].set_index(["domain", "dataset"])
        g = g.reindex([tuple(s) for s in settings])
        x = np.arange(len(settings)) + (k - (len(methods) - 1) / 2) * width
        ax_d.bar(x, g["IQM"], width, yerr=[g["IQM"] - g["low"], g["high"] - g["IQM"]], capsize=2,
                 color=COLOURS.get(_label(m), "0.5"), label=_label(m))
    ax_d.axhline(0, color="k", lw=0.8)
    ax_d.set(xticks=np.arange(len(settings)), xticklabels=[f"{e}\n{k}" for e, k in settings],
             ylabel="D4RL normalised score (IQM)", title="per dataset")
    ax_d.legend(fontsize=7)
    return fig


def finetune_figure(curves: pd.DataFrame) -> plt.Figure:
    """Fig. "offline finetuning" (Appendix "Downstream Finetuning"): all-task IQM against
    finetuning step, one panel per target dataset; solid lines the models pre-trained on
    RANDOM and finetuned (step 0: the pre-trained model), dashed lines the same methods
    trained from scratch."""
    targets = list(dict.fromkeys(curves["target"]))
    fig, axes = plt.subplots(1, len(targets), figsize=(4.6 * len(targets), 3.6), layout="constrained",
                             squeeze=False, sharey=True)
    curve = _all_task_curve(curves, ["method", "target", "kind"])
    for ax, target in zip(axes[0], targets):
        for (m, kind), g in curve[curve["target"] == target].groupby(["method", "kind"], sort=False):
            ax.plot(g["step"], g["score"], marker="o", ls="-" if kind == "finetuned" else "--",
                    color=COLOURS.get(_label(m)), label=f"{_label(m)} {kind}")
        ax.set(title=f"finetuned on {target}", xlabel="learning step", ylabel="all-task IQM return")
        ax.legend(fontsize=7)
    return fig


def online_finetune_figure(results: Mapping) -> plt.Figure:
    """Fig. "online finetuning": the task score (mean over seeds) against online steps,
    each method's pre-trained score as a dashed line of its colour."""
    fig, ax = plt.subplots(figsize=(5.2, 3.6), layout="constrained")
    for run, res in results.items():
        m = _label(run.pretrain.method)
        scores = np.asarray(res["scores"], float)[..., 0].mean(1)
        ax.plot(res["eval_steps"], scores, marker="o", color=COLOURS.get(m), label=f"{m} finetuned")
        ax.axhline(float(np.mean(res["init_scores"])), ls="--", color=COLOURS.get(m), label=f"{m} pre-trained")
        task = res["tasks"][0]
    ax.set(xlabel="online step", ylabel=f"score ({task})", title="online finetuning")
    ax.legend(fontsize=7)
    return fig
