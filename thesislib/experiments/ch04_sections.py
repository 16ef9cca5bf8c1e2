"""The Chapter 4 notebook's sections: each makes its figures, tables and values from the
runs and decides its claims (:mod:`.ch04_claims`), in the notebook's order.

Every function takes the run grid and results (:func:`.ch04.run_all`), the preset's
:class:`~thesislib.presets.PartialObservabilityConfig` ``pc``, the report, the thesis's
reported numbers, the sanity baselines and ``one_seed`` (with one seed nothing is decided);
those with claims the preset cannot check append them to ``unchecked``.
"""

from __future__ import annotations

import pandas as pd
from IPython.display import display

from . import ch04 as X
from . import ch04_claims as C
from . import ch04_figures as FIG

L = X.METHOD_LABELS


def failure_modes(grid, results, pc, report, thesis, sanity, one_seed: bool) -> None:
    """Fig. chapter4/bfm-failure-mode: memory-free FB with the partial view routed to B only,
    F and π only, or all networks, against the oracle (FB on the MDP)."""
    failure = X.scores_frame(grid, results, "failure")
    fail_table = X.iqm_table(failure, ["fb"], by=["route"])
    states = X.scores_frame(grid, results, "states")
    oracle_rows = states[states["method"] == "oracle"]
    oracle_failure = X.iqm_table(oracle_rows[oracle_rows["domain"] == pc.failure_domain], ["oracle"])
    oracle_iqm = float(oracle_failure["IQM"].iloc[0]) if len(oracle_failure) else None
    report.figure(FIG.failure_mode_figure(fail_table, oracle_iqm), "bfm_failure_mode")
    shown = fail_table.assign(route=fail_table["route"].map(X.ROUTE_LABELS)).set_index("route").drop(columns="method")
    # the thesis's failure-mode figure gives no numbers; its memory-model figure has FB on the
    # flickering views (500k steps, read from its chart), comparable only when this view is that one
    shown["thesis"] = [X.thesis_value(thesis, "fig:chapter4/memory-models",
                                      f"exorl-rnd/walker_flickering/{X.ROUTE_REFERENCE[r]}", "FB")
                       if pc.failure_observation == "flickering" else None for r in fail_table["route"]]
    display(shown)
    report.table(shown, "bfm_failure_mode", caption=f"FB on {pc.failure_observation} {pc.failure_domain}: IQM by "
                 "which networks see the partial view (thesis beside where its charts give this view: flickering, "
                 "500k steps)")
    for r, row in shown.iterrows():
        report.value(f"failure.iqm.{r}", row["IQM"], thesis=row["thesis"])
    report.value("failure.oracle_iqm", oracle_iqm,
                 thesis=X.thesis_value(thesis, "fig:chapter4/memory-models", "exorl-rnd/walker/MDP", "FB"))
    routes_present = set(failure["variant"])
    if {"all", "f_pi_only", "b_only"} <= routes_present and oracle_iqm is not None:
        C.failure_modes(report, failure, oracle_rows[oracle_rows["domain"] == pc.failure_domain], sanity,
                        single_seed=one_seed)


def partial_states(grid, results, pc, report, thesis, sanity, one_seed: bool, unchecked: list) -> None:
    """Fig. chapter4/pomdp-states and Table "partially observed states": each method's IQM
    per (domain, view) and its ratio to the oracle; the sanity table; the states claims."""
    states = X.scores_frame(grid, results, "states")
    methods = [m for m in ("fb", "hilp", "fb_stack", "fbm") if m in set(states["method"])]
    st_table = X.states_table(states, methods)
    report.figure(FIG.states_figure(st_table), "pomdp_states")
    shown = st_table.assign(method=st_table["method"].map(L)).set_index(["domain", "setting", "method"])
    shown["thesis (IQM / oracle)"] = [X.thesis_value(thesis, "fig:chapter4/pomdp-states", f"exorl-rnd/{d}_{o}/all-tasks",
                                                     L[m], "iqm_relative_to_FB_on_MDP")
                                      for d, o, m in zip(st_table["domain"], st_table["setting"], st_table["method"])]
    display(shown)
    report.table(shown, "partially_observed_states", caption="IQM on noisy / flickering states, its ratio to the "
                 "oracle (FB on the MDP) and the std over seeds; the thesis's ratio beside (read from its chart)")
    for (d, o, m), row in shown.iterrows():
        report.value(f"states.iqm_over_oracle.{d}.{o}.{m}",
                     None if pd.isna(row["IQM / oracle"]) else row["IQM / oracle"], thesis=row["thesis (IQM / oracle)"],
                     note=None if not pd.isna(row["IQM / oracle"]) else "the oracle's IQM is 0: no ratio")
        report.value(f"states.iqm.{d}.{o}.{m}", row["IQM"])
    sanity_table = X.sanity_table(states, sanity, [*methods, "oracle"])
    display(sanity_table)
    report.table(sanity_table, "sanity", caption="Each method vs uniform-random and zero actions (P(improvement), 95% CI)")
    C.sanity_check(report, sanity_table, single_seed=one_seed)
    if "fb" in methods:
        C.fb_below_half_oracle(report, st_table, states, sanity, single_seed=one_seed)
    C.decide(report, states, C.states_claims(pc.observations), sanity, single_seed=one_seed)
    if "quadruped" in set(states["domain"]) and "fbm" in methods:
        C.fbm_near_oracle(report, states[states["domain"] == "quadruped"], sanity, single_seed=one_seed)
    else:
        print("quadruped is not part of this preset: the claim 'FB-M near the oracle on quadruped' is left unchecked")
        unchecked.append("FB-M is close to the oracle on quadruped (no quadruped runs)")
    if "hilp" in methods and len(methods) > 1:
        C.decide(report, states, [C.lowest_claim("states.hilp_lowest", "HILP scores lowest on partially observed states",
                                                 methods, "holds if, for every other method, the 95% CI of P(method > "
                                                 "HILP) lies above 1/2", gate=methods)], sanity, single_seed=one_seed)


def changed_dynamics(grid, results, pc, report, thesis, sanity, one_seed: bool, unchecked: list) -> None:
    """Fig. chapter4/generalisation and Table "full changed dynamics": trained at the
    training scales, tested at each test scale against that scale's oracle."""
    dyn = X.scores_frame(grid, results, "dynamics")
    dyn_methods = [m for m in (*pc.methods, "oracle") if m in set(dyn["method"])]
    dyn_table = X.dynamics_table(dyn, dyn_methods)
    report.figure(FIG.generalisation_figure(dyn_table), "generalisation")
    shown = dyn_table.assign(method=dyn_table["method"].map(L)).set_index(["domain", "setting", "method"])
    display(shown)
    report.table(shown, "full_changed_dynamics", caption=f"Trained at dynamics x{', x'.join(f'{s:g}' for s in pc.dynamics_train)}"
                 f", tested at each scale: IQM (95% CI) and its ratio to that scale's oracle (the thesis reports this "
                 f"figure without numbers in the reference table)")
    for (d, s, m), row in shown.iterrows():
        report.value(f"dynamics.iqm.{d}.{s}.{m}", row["IQM"], note="no number of the thesis to compare with")
    others = [m for m in dyn_methods if m not in ("fbm", "oracle")]
    if "fbm" in dyn_methods and others:
        learnt = dyn[dyn["method"] != "oracle"]
        claims = list(C.dynamics_claims(sorted(set(learnt["setting"])), others))
        if "hilp" in others:
            claims.append(C.lowest_claim("dynamics.hilp_lowest", "HILP is the lowest-scoring method under changed dynamics",
                                         [m for m in dyn_methods if m != "oracle"], "holds if, for every other method but "
                                         "the oracle, the 95% CI of P(method > HILP) over all test scales lies above 1/2",
                                         gate=("fbm", *others), gate_where=C.X1))
        C.decide(report, learnt, claims, sanity, single_seed=one_seed)
        if {"x1", "x2"} <= set(dyn["setting"]) and "fb" in others:
            C.gain_in_extrapolation(report, dyn, sanity, single_seed=one_seed)
        else:
            print("the extrapolation scale (x2.0) is not part of this preset: that claim is left unchecked")
            unchecked.append("FB-M's advantage over FB is largest in extrapolation (no x2.0 test)")


def memory_models(grid, results, pc, report, thesis, sanity, one_seed: bool, unchecked: list) -> None:
    """Fig. chapter4/memory-models: FB-M's GRU, transformer and S4d by routing, FB beside."""
    mem = X.scores_frame(grid, results, "memory")
    if not mem.empty:
        mem_methods = [m for m in ("fb", "fbm_gru", "fbm_transformer", "fbm_s4d") if m in set(mem["method"])]
        mem_table = X.iqm_table(mem, mem_methods, by=["route"])
        report.figure(FIG.memory_models_figure(mem_table), "memory_models")
        shown = mem_table.assign(method=mem_table["method"].map(L), route=mem_table["route"].map(X.ROUTE_LABELS))
        shown["thesis"] = [X.thesis_value(thesis, "fig:chapter4/memory-models",
                                          f"exorl-rnd/walker_flickering/{X.ROUTE_REFERENCE[r]}",
                                          {"fb": "FB", "fbm_gru": "FB-M(GRU)"}.get(m, ""))
                           for r, m in zip(mem_table["route"], mem_table["method"])]
        shown = shown.set_index(["route", "method"])
        display(shown)
        report.table(shown, "memory_models", caption=f"FB-M's memory models (hidden state {pc.memory_state_size}), "
                     "flickering walker: IQM by routing (thesis beside where it reports a number)")
        for (r, m), row in shown.iterrows():
            report.value(f"memory.iqm.{r}.{m}", row["IQM"], thesis=row["thesis"])
        non_gru = [m for m in ("fbm_transformer", "fbm_s4d") if m in mem_methods]
        if "fbm_gru" in mem_methods and non_gru:
            routes = [r for r in pc.memory_routes if r in set(mem["route"])]
            C.decide(report, mem, C.memory_claims(routes, non_gru), sanity, single_seed=one_seed)
            if "all" in set(mem["route"]):
                C.non_gru_collapse(report, mem, sanity, non_gru, single_seed=one_seed)
    else:
        print("the memory-model comparison is not part of this preset")
        unchecked.extend(["The GRU outperforms the transformer and S4d memory models (no comparison runs)",
                      "Training collapses when both F and B use a non-GRU memory model (no comparison runs)"])


def sweeps(grid, results, report) -> None:
    """Appendix: FB-M's context length L of F and π and of B, and FB's POMDP hyperparameters."""
    tables, xlabels = {}, {}
    for exp, name, xl in (("context_f", "context L of F and π", "L"), ("context_b", "context L of B", "L"),
                          ("pomdp", "POMDP hyperparameters", "σ (noisy) / p (flickering)")):
        if grid.runs[exp]:
            tables[name], xlabels[name] = X.sweep_table(X.scores_frame(grid, results, exp)), xl
    for name, t in tables.items():
        shown = t.assign(method=t["method"].map(L)).set_index(["observation", "value", "method"])
        display(shown)
        key = {"context L of F and π": "context_sweep_f", "context L of B": "context_sweep_b"}.get(name, "pomdp_hyperparameters")
        report.table(shown, key, caption=f"IQM vs {name} (walker)")
    ctx_tables = {k: v for k, v in tables.items() if k.startswith("context")}
    if ctx_tables:
        report.figure(FIG.sweep_figure(ctx_tables, xlabels), "context_sweep")
    if "POMDP hyperparameters" in tables:
        report.figure(FIG.sweep_figure({"POMDP hyperparameters": tables["POMDP hyperparameters"]}, xlabels),
                      "pomdp_hyperparameters")
    if not tables:
        print("the appendix sweeps are not part of this preset (see `full`)")
