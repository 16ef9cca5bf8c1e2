"""The Chapter 3 notebook's longer sections: each trains (or loads) its runs, writes its
figures, tables and values into the report and decides its claims.

They are here so that the notebook reads as prose plus calls; each function is one
section of the notebook, in its order, and says which of the thesis's artefacts it makes.
"""

from __future__ import annotations

import os

import numpy as np
import pandas as pd
from IPython.display import display

from ..sweep import RunSpec, run_grid
from . import ch03 as X
from . import ch03_claims as C
from . import ch03_figures as FIG

L = X.METHOD_LABELS


def didactic(preset, sources, report, *, device: str, **sweep) -> dict[str, dict]:
    """Fig. chapter3/didactic: FB and VC-FB on the maze's RND data without the actions
    that move left, rolled out from the top-left room; the mean-action field of the data
    beside. Returns each method's didactic run result."""
    from ..data import exorl
    from ..data.dataset import keep_transitions

    cc = preset.conservative
    runs = X.didactic_runs(preset, sources, device)
    did = dict(zip(cc.didactic_methods, run_grid([RunSpec(X.didactic_run, r) for r in runs],
                                                desc="didactic", **sweep)))
    maze_rnd = exorl.load(X.MAZE, "rnd", root=sources[(X.MAZE, "rnd")].root)
    if cc.transitions < len(maze_rnd):  # sub-sampled, then filtered: the runs' data (training.load_run_dataset)
        maze_rnd = maze_rnd.subsample(cc.transitions, seed=runs[0].subsample_seed)
    field = X.mean_action_field(keep_transitions(maze_rnd, "no_left"))
    report.figure(FIG.didactic_figure(field, did, cc.didactic_tasks), "didactic")
    table = X.didactic_table(did, cc.didactic_tasks)
    display(table)
    report.table(table, "didactic", caption="Didactic example: rollouts from the top-left room, no-left data")
    C.didactic(report, table, did, cc.didactic_tasks)
    return did


def aggregate(main: pd.DataFrame, report, thesis: pd.DataFrame) -> tuple[list[str], pd.DataFrame]:
    """Figs. chapter3/all-task-performance and dataset-domain-performance: the IQM over
    every seed x task of the 100k grid, normalised to CQL's (where CQL's IQM is above
    :data:`.ch03.NORMALISE_FLOOR`), performance profiles, per-setting IQMs, rliable's
    aggregates and the per-task table. Returns the methods present and their IQM table."""
    methods = [m for m in L if m in set(main["method"])]
    agg = X.iqm_table(main, methods)
    cql_iqm = agg.set_index("method")["IQM"].get("cql", 0.0)
    by_cql = X.normalisable(agg, "cql")
    if by_cql:
        norm = X.normalised(agg, "cql")
    else:  # nothing to normalise by: the raw IQM is shown (and said so)
        print(f"CQL's IQM is {cql_iqm:.3g}, below {X.NORMALISE_FLOOR:g} (1% of a DMC episode's best return): "
              "the figure and table show raw IQM scores, not scores normalised to CQL")
        norm = agg
    profiles = X.profiles(main, methods, np.linspace(0, 1, 101))
    report.figure(FIG.all_task_figure(norm, profiles, by_cql=by_cql), "all_task_performance")
    shown = norm.assign(method=norm["method"].map(L)).set_index("method")
    shown["thesis"] = [X.thesis_value(thesis, "fig:chapter3/all-task-performance",
                                      "exorl-100k/ALL/all-domains/all-tasks", m, "iqm_normalised_to_CQL")
                       for m in shown.index]
    display(shown)
    report.table(shown, "all_task_performance",
                 caption=("IQM normalised to CQL" if by_cql else "raw IQM (CQL's IQM below the normalisation floor)")
                 + " (100k datasets), thesis (normalised to CQL) beside")
    for m, row in shown.iterrows():
        if by_cql:
            report.value(f"all_task.iqm_over_cql.{m}", row["IQM"], thesis=row["thesis"])
        else:
            report.value(f"all_task.iqm.{m}", row["IQM"],
                         note=f"raw IQM: CQL's IQM ({cql_iqm:.3g}) is below the normalisation floor")
    by_setting = X.iqm_table(main, methods, by=["dataset", "domain"])
    report.figure(FIG.dataset_domain_figure(by_setting), "dataset_domain_performance")
    shown_setting = by_setting.assign(method=by_setting["method"].map(L)).set_index(["dataset", "domain", "method"])
    display(shown_setting)
    report.table(shown_setting, "dataset_domain_performance", caption="IQM score per dataset and domain (100k), 95% CIs")
    metrics = X.aggregate_metrics(main, methods)
    display(metrics)
    report.table(metrics, "aggregate_metrics", caption="rliable aggregates (scores / 1000): median, IQM, mean, "
                 "optimality gap, 95% CIs")
    report.table(X.per_task_table(main, methods), "per_task_100k", caption="Per-task score (mean over seeds), 100k")
    return methods, agg


def d4rl(preset, report, thesis: pd.DataFrame, *, device: str, **sweep) -> tuple[list, list]:
    """Fig. chapter3/d4rl-performance, Table "D4RL experimental results" and the appendix's
    D4RL τ sweep (Fig. "d4rl hyperparams"): FB, VC-FB, MC-FB and CQL on D4RL, scored in D4RL
    normalised units. Returns the main runs and the sweep's (both empty where the preset
    has none)."""
    from .ch03_d4rl import d4rl_run

    cc = preset.conservative
    grid = X.d4rl_runs(preset, device)
    if not grid:
        minari = os.environ.get("MINARI_DATASETS_PATH", os.path.expanduser("~/.minari/datasets"))
        print(f"D4RL: not part of this preset (Minari store {minari} "
              f"{'exists' if os.path.isdir(minari) else 'not found'}); the thesis's Q4 claims are left unchecked here")
        report.value("d4rl.run", 0, note="D4RL is not part of this preset's grid")
        return [], []
    print(f"D4RL: {len(grid)} runs on {sorted({r.data.name for r in grid})}, data from "
          + ("the local Minari store" if cc.d4rl_source == "minari" else
             f"SAC run here (medium / expert train steps, transitions: {cc.d4rl_generate})"))
    results = dict(zip(grid, run_grid([RunSpec(d4rl_run, r) for r in grid], desc="D4RL", **sweep)))
    scores = X.d4rl_frame(results)
    sanity = X.d4rl_sanity_scores(preset, grid, evaluations=max(len(r["eval_steps"]) for r in results.values()),
                                  desc="D4RL sanity baselines", **sweep)
    methods = [m for m in L if m in set(scores["method"])]
    agg = X.iqm_table(scores, methods)
    by_cql = X.normalisable(agg, "cql", floor=1.0)
    norm = X.normalised(agg, "cql", floor=1.0) if by_cql else agg
    if not by_cql:
        print("CQL's D4RL IQM is below 1 (D4RL normalised): the figure shows raw D4RL scores")
    table = X.iqm_table(scores, methods, by=["domain", "dataset"])
    report.figure(FIG.d4rl_figure(norm, table, by_cql=by_cql), "d4rl_performance")
    shown = norm.assign(method=norm["method"].map(L)).set_index("method")
    # the thesis's numbers are ratios to CQL: shown beside normalised scores only
    shown["thesis"] = [X.thesis_value(thesis, "fig:chapter3/d4rl-performance", "d4rl/all", m,
                                      "iqm_normalised_to_CQL") if by_cql else None for m in shown.index]
    display(shown)
    report.table(shown, "d4rl_performance", caption=("IQM over the D4RL datasets normalised to CQL, thesis beside"
                 if by_cql else "IQM D4RL normalised score (CQL's below 1, so no ratio to the thesis's)"))
    per_dataset = table.assign(method=table["method"].map(L)).set_index(["domain", "dataset", "method"])
    display(per_dataset)
    report.table(per_dataset, "d4rl_per_dataset", caption="D4RL normalised score per dataset (IQM, 95% CI)")
    report.table(X.sanity_table(scores, sanity, methods, per_dataset=True), "d4rl_sanity",
                 caption="D4RL: each method vs uniform-random and zero actions")
    for m, row in shown.iterrows():
        if by_cql:
            report.value(f"d4rl.iqm_over_cql.{m}", row["IQM"], thesis=row["thesis"])
        else:
            report.value(f"d4rl.iqm.{m}", row["IQM"], note="raw D4RL normalised IQM: CQL's is below 1")
    a4 = agg.set_index("method")["IQM"]
    for m in ("vcfb", "mcfb"):
        if {m, "fb"} <= set(a4.index):
            report.value(f"d4rl.ratio_to_FB.{L[m]}", X.iqm_ratio(agg, m, "fb", floor=1.0),
                         thesis=X.thesis_value(thesis, "text:chapter3/results", "d4rl/all", L[m], "ratio_to_FB_iqm"),
                         note="IQM ratio (None: FB's IQM is below 1, the normalisation floor)")
    # FB, which the thesis says fails D4RL, is compared but not gated
    C.decide(report, scores, C.D4RL, sanity)
    if {"cql", "fb"} <= set(methods):
        ratio = X.iqm_ratio(agg, "fb", "cql", floor=1.0)
        report.value("d4rl.ratio_to_CQL.FB", ratio, thesis=X.thesis_value(thesis, "text:chapter3/results", "d4rl/all",
                                                                           "FB", "ratio_to_CQL_iqm"),
                     note="IQM ratio (None: CQL's IQM is below 1, the normalisation floor)")
        C.d4rl_fb_fails(report, scores, a4, sanity, ratio)
    C.decide(report, scores, C.D4RL_SFLAP, sanity)
    report.value("d4rl.run", len(grid), note="D4RL runs of this preset")

    # the appendix's D4RL sweep: VC-FB's sensitivity to the budget τ (Fig. "d4rl hyperparams")
    tau_runs = X.d4rl_tau_runs(preset, device)
    if tau_runs:
        tau_results = dict(zip(tau_runs, run_grid([RunSpec(d4rl_run, r) for r in tau_runs],
                                                  desc="D4RL τ sweep", **sweep)))
        frame = X.d4rl_frame(tau_results).assign(value=[r.config.conservative_budget for r in tau_runs
                                                        for _ in r.seeds])
        tau_table = X.iqm_table(frame, ["vcfb"], by=["value"])
        env, kind = cc.d4rl_sweep_data
        report.figure(FIG.sensitivity_figure({f"budget τ (D4RL {env} {kind})": tau_table}), "d4rl_sensitivity_tau")
        shown_tau = tau_table.assign(method=tau_table["method"].map(L)).set_index(["value", "method"])
        display(shown_tau)
        report.table(shown_tau, "d4rl_sensitivity_tau", caption=f"VC-FB's D4RL normalised score (IQM) vs τ, {env} {kind}")
    return grid, tau_runs


def sensitivity(grid, results, report, transitions: int) -> None:
    """Appendix: VC-FB / MC-FB against the budget τ and the action samples N, one panel per
    swept (domain, dataset), IQM and mean (:func:`.ch03.sensitivity_tables`), with FB on
    the same data as the reference line."""
    sens = X.sensitivity_tables(grid, results)
    sens_mean = X.sensitivity_tables(grid, results, statistic="mean")
    if not sens:
        print("the sensitivity sweeps are not part of this preset (see `full`)")
        return
    report.figure(FIG.sensitivity_figure(sens, sens_mean, X.sensitivity_reference(grid, results)), "sensitivity")
    for stat, tabs in (("IQM", sens), ("mean", sens_mean)):
        for name, t in tabs.items():
            shown = t.assign(method=t["method"].map(L)).set_index(["value", "method"])
            display(shown)
            setting = name.split(" · ")[1] if " · " in name else "maze RND"
            stem = ("sensitivity_" + ("tau" if "τ" in name else "samples")
                    + ("_" + setting.lower().replace(" ", "_") if " · " in name else "")
                    + ("" if stat == "IQM" else "_mean"))
            report.table(shown, stem, caption=f"{stat} vs {name.split(' · ')[0]} ({setting}, {transitions:,} transitions)")


def offline_finetuning(preset, sources, report, sanity: pd.DataFrame, *, device: str, **sweep) -> list:
    """Appendix "Downstream Finetuning": RANDOM-100k models finetuned on RND-100k and the
    full RND set against training from scratch for as many steps. Returns its rows."""
    from .ch03_finetune import finetune_run

    cc = preset.conservative
    rows = X.finetune_runs(preset, sources, device)
    if not rows:
        print("the finetuning experiment is not part of this preset (see `full`)")
        return rows
    kinds = {run: kind for *_, kind, run in rows}  # scratch runs may be the main grid's (cached)
    results = dict(zip(kinds, run_grid([RunSpec(finetune_run if k == "finetuned" else X.train_run, r)
                                        for r, k in kinds.items()], desc="finetuning", **sweep)))
    curves = X.finetune_curves(rows, results)
    report.figure(FIG.finetune_figure(curves), "offline_finetuning")
    speed = X.finetune_speed(curves)
    table = pd.DataFrame([{"method": L[m], "target": t, "P(finetuned > scratch)": p[0], "low": p[1], "high": p[2]}
                          for (m, t), p in speed.items()]).set_index(["method", "target"])
    display(table)
    report.table(table, "offline_finetuning", caption="Offline finetuning: P(finetuned > scratch) of the mean "
                 "score over the evaluation steps (95% CI)")
    best = pd.DataFrame([{"method": f"{m}_{kind}", "domain": cc.finetune_domain, "dataset": t, "size": None,
                          "seed": seed, "task": task, "score": s}
                         for m, t, kind, run in rows
                         for i, seed in enumerate(results[run]["seeds"])
                         for task, s in zip(results[run]["tasks"], X.resolved(results[run]["best_scores"])[i])])
    C.finetune(report, speed, best, sanity)
    return rows


def online_finetuning(preset, sources, report, sanity: pd.DataFrame, *, device: str, **sweep) -> list:
    """Online finetuning: the RANDOM-100k models deployed on one walker task, updated after
    every step on what they see. Returns its runs."""
    from .ch03_finetune import online_finetune_run

    cc = preset.conservative
    runs = X.online_finetune_runs(preset, sources, device)
    if not runs:
        print("online finetuning is not part of this preset (see `full`)")
        return runs
    results = dict(zip(runs, run_grid([RunSpec(online_finetune_run, r) for r in runs],
                                      desc="online finetuning", **sweep)))
    report.figure(FIG.online_finetune_figure(results), "online_finetuning")
    gains = X.online_improvement(results)
    table = pd.DataFrame([{"method": L[m], "task": cc.online_task, "online steps": cc.online_steps,
                           "pre-trained": float(np.mean(results[r]["init_scores"])),
                           "last evaluation": float(np.mean(np.asarray(results[r]["scores"])[-1])),
                           "P(last > pre-trained)": gains[m][0], "low": gains[m][1], "high": gains[m][2]}
                          for r in runs for m in [r.pretrain.method]]).set_index("method")
    display(table)
    report.table(table, "online_finetuning", caption="Online finetuning: pre-trained vs last score")
    best = pd.DataFrame([{"method": f"{r.pretrain.method}_online", "domain": cc.finetune_domain,
                          "dataset": "online", "size": None, "seed": seed, "task": cc.online_task,
                          "score": float(X.resolved(results[r]["init_scores"])[i, 0])}
                         for r in runs for i, seed in enumerate(results[r]["seeds"])])
    C.online(report, gains, best, sanity)
    return runs
