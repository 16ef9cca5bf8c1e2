"""Chapter 4's claims, declared as data, and the rules that are not "A vs B".

Strata are explicit columns of :func:`.ch04.scores_frame`: ``observation`` (the view),
``route`` (which networks see it) and ``setting`` (the view, or for the changed
dynamics the test scale ``x<scale>``). The baselines are scored at standard dynamics, so every
changed-dynamics claim is gated on the x1 rows.
"""

from __future__ import annotations

from collections.abc import Sequence

import pandas as pd

from ..analysis import Claim, Comparison, better, better_or_similar, evaluate_claims, poi_text, record
from . import ch04 as X

L = X.METHOD_LABELS
X1 = (("setting", "x1"),)


def states_claims(observations: Sequence[str]) -> tuple[Claim, ...]:
    """FB-M against FB and FB-stack on partially observed states (Fig. chapter4/pomdp-states),
    pooled and view by view."""
    pooled = tuple(Claim(f"states.fbm_beats_{other}", f"FB-M > {L[other]} on partially observed states",
                         (Comparison("fbm", other),),
                         f"holds if the 95% CI of P(FB-M > {L[other]}) over every seed x (domain, view, task) lies "
                         "above 1/2") for other in ("fb", "fb_stack"))
    views = tuple(Claim(f"states.fbm_beats_fb.{obs}", f"FB-M > FB on {obs} states",
                        (Comparison("fbm", "fb", where=(("observation", obs),)),),
                        f"holds if the 95% CI of P(FB-M > FB) over every seed x (domain, task) of the {obs} view "
                        "lies above 1/2") for obs in observations)
    return pooled + views


def lowest_claim(key: str, text: str, methods: Sequence[str], rule: str, *, gate: Sequence[str],
                 gate_where=None) -> Claim:
    """"HILP scores lowest": every other method of ``methods`` beats HILP."""
    return Claim(key, text, tuple(Comparison(m, "hilp", label="P({x} > {y})") for m in methods if m != "hilp"),
                 rule, gate=tuple(gate), gate_where=gate_where)


def dynamics_claims(scales: Sequence[str], others: Sequence[str]) -> tuple[Claim, ...]:
    """Fig. chapter4/generalisation: FB-M is not worse than any method at any test scale."""
    return (Claim("dynamics.fbm_not_worse",
                  "FB-M performs similarly to, or better than, every other method under changed dynamics",
                  tuple(Comparison("fbm", m, "not_worse", where=(("setting", s),), label="{where}: P({x} > {y})")
                        for s in scales for m in others),
                  "holds if, at every test scale and for every other method, the 95% CI of P(FB-M > method) "
                  "reaches 1/2 or above (no method is significantly better)",
                  gate=("fbm", *others), gate_where=X1),)


def memory_claims(routes: Sequence[str], non_gru: Sequence[str]) -> tuple[Claim, ...]:
    """Fig. chapter4/memory-models: the GRU beats the transformer and S4d in every routing."""
    return (Claim("memory.gru_best", "The GRU outperforms the transformer and S4d memory models",
                  tuple(Comparison("fbm_gru", m, where=(("route", r),), label=f"{X.ROUTE_LABELS[r]}: P(GRU > {{y}})")
                        for r in routes for m in non_gru),
                  "holds if, in every routing and for each non-GRU model, the 95% CI of P(GRU > model) over "
                  "seeds x tasks lies above 1/2", gate=("fbm_gru",)),)


def decide(report, scores: pd.DataFrame, claims: Sequence[Claim], sanity: pd.DataFrame, *,
           single_seed: bool) -> list[Claim]:
    """:func:`~thesislib.analysis.evaluate_claims` with this chapter's sanity gate
    (:func:`.ch04.sanity_failures` against ``sanity``) and labels."""
    return evaluate_claims(report, scores, claims, compare=X.compare,
                           failures=lambda rows, methods: X.sanity_failures(rows, sanity, methods),
                           name=X.label, single_seed=single_seed)


# --------------------------------------------------------------------------------------
# Rules that are not a comparison of two methods
# --------------------------------------------------------------------------------------
def failure_modes(report, failure: pd.DataFrame, oracle: pd.DataFrame, sanity: pd.DataFrame, *,
                  single_seed: bool) -> None:
    """Fig. chapter4/bfm-failure-mode: FB falls below the oracle whichever networks see the
    partial view (``oracle``: the oracle's rows on the failure domain)."""
    hold, parts = X.failure_modes(failure, oracle)
    record(report, "failure.both_modes_hurt", hold,
           "FB falls below FB on the MDP whether the partial view reaches F and π, B, or all networks",
           "; ".join(parts), rule="holds if, for each routing, the 95% CI of P(oracle > FB) lies above 1/2",
           single_seed=single_seed, broken=X.sanity_failures(oracle, sanity, ["oracle"]))


def sanity_check(report, table: pd.DataFrame, *, single_seed: bool) -> None:
    """Every method (and the oracle) beats uniform-random and zero actions on every domain."""
    beats = {m: bool(table.xs(m, level="method")["beats"].all()) for m in table.index.get_level_values("method").unique()}
    record(report, "sanity.every_method_beats_random_and_zero", all(beats.values()),
           "Every learnt method beats uniform-random and zero actions on every domain",
           ", ".join(f"{m}: {'yes' if b else 'NO'}" for m, b in beats.items()),
           rule="per domain, the 95% CI of P(method > baseline) lies above 1/2, for both baselines", kind="check",
           single_seed=single_seed)


def fb_below_half_oracle(report, table: pd.DataFrame, states: pd.DataFrame, sanity: pd.DataFrame, *,
                         single_seed: bool) -> None:
    """The thesis: FB reaches less than half the oracle's IQM on most partially observed
    settings (``table``: :func:`.ch04.states_table`)."""
    below = X.below_fraction_of(table, "fb", 0.5)
    record(report, "states.fb_below_half_oracle", bool(below.mean() > 0.5),
           "FB reaches less than 50% of the oracle's IQM in most noisy / flickering settings",
           ", ".join(f"{d} {o}: upper CI {h:.2f} of the oracle" for (d, o), h in
                     table[table["method"] == "fb"].set_index(["domain", "setting"])["high / oracle"].items())
           + f" ({int(below.sum())} of {len(below)} below 0.5)",
           rule="holds if in more than half of the (domain, view) settings the upper end of FB's 95% CI "
                "of IQM is below half the oracle's IQM", single_seed=single_seed,
           broken=X.sanity_failures(states, sanity, ["oracle"]))


def fbm_near_oracle(report, quadruped: pd.DataFrame, sanity: pd.DataFrame, *, single_seed: bool) -> None:
    """FB-M is close to the oracle on quadruped (both views)."""
    q = quadruped
    poi = X.compare(X.with_oracle(q[q["method"] == "fbm"], q[q["method"] == "oracle"]), "fbm", "oracle")
    record(report, "states.fbm_near_oracle_quadruped", better_or_similar(poi),
           "FB-M is close to the oracle on quadruped", poi_text(poi),
           rule="holds if the 95% CI of P(FB-M > oracle) on quadruped (both views) contains 1/2 or lies above it",
           single_seed=single_seed, broken=X.sanity_failures(q, sanity, ["fbm", "oracle"]))


def gain_in_extrapolation(report, dyn: pd.DataFrame, sanity: pd.DataFrame, *, single_seed: bool) -> None:
    """FB-M's advantage over FB is largest at the extrapolation scale x2.0."""
    x1 = dyn[dyn["setting"] == "x1"]
    p1, p2 = X.compare(x1, "fbm", "fb"), X.compare(dyn[dyn["setting"] == "x2"], "fbm", "fb")
    record(report, "dynamics.fbm_gain_largest_in_extrapolation", better(p2) and p2[0] > p1[0],
           "FB-M's advantage over FB is largest in extrapolation (x2.0)", f"x1.0 {poi_text(p1)}; x2.0 {poi_text(p2)}",
           rule="holds if the 95% CI of P(FB-M > FB) at x2.0 lies above 1/2 and its point estimate exceeds "
                "that at x1.0", single_seed=single_seed, broken=X.sanity_failures(x1, sanity, ["fbm", "fb"]))


def non_gru_collapse(report, mem: pd.DataFrame, sanity: pd.DataFrame, non_gru: Sequence[str], *,
                     single_seed: bool) -> None:
    """The thesis: training collapses when both F and B use a non-GRU memory model, while
    the same models do reasonably with memory in F or B alone. A collapse is told apart
    from learning nothing only where the GRU's run learns."""
    allr = mem[mem["route"] == "all"]
    col = {m: X.collapsed(allr, sanity, m) for m in ["fbm_gru", *non_gru]}
    single = {(m, r): X.collapsed(mem[mem["route"] == r], sanity, m) for m in non_gru
              for r in ("b_only", "f_pi_only") if r in set(mem["route"])}
    record(report, "memory.non_gru_both_collapse",
           not col["fbm_gru"] and all(col[m] for m in non_gru) and not any(single.values()),
           "Training collapses when both F and B use a non-GRU memory model",
           ", ".join(f"{L[m]} (memory in all): {'collapsed' if c else 'beats random actions'}" for m, c in col.items())
           + "".join(f", {L[m]} ({X.ROUTE_LABELS[r]}): {'collapsed' if c else 'beats random actions'}"
                     for (m, r), c in single.items()),
           rule="a run 'collapses' when the 95% CI of P(run > uniform-random actions) does not lie above "
                "1/2; holds if every non-GRU model with memory in all networks collapses while the GRU's "
                "does not and the non-GRU models with memory in B only or F and π only do not (where the "
                "GRU's run also fails to beat random actions, a collapse cannot be told from learning "
                "nothing, and the claim does not hold)", single_seed=single_seed)
