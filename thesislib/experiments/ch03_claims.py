"""Chapter 3's claims, declared as data, and the few rules that are not "A vs B".

The comparisons are decided by :func:`thesislib.analysis.evaluate_claims` on the
chapter's tidy scores (:func:`.ch03.scores_frame`); a claim whose compared methods do not
beat uniform-random and zero actions is not decided. Each claim names the thesis's
statement it tests; its rule is printed beside its verdict.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from ..analysis import Claim, Comparison, better, evaluate_claims, poi_text, record
from . import ch03 as X

L = X.METHOD_LABELS
POOLED = "holds if the 95% stratified-bootstrap CI of P(A > B) over every seed x task lies above 1/2"
RND = (("dataset", "rnd"),)


def _gt(x: str, y: str, **kw) -> Comparison:
    return Comparison(x, y, "better", **kw)


#: the 100k datasets (Fig. chapter3/all-task-performance and the text's ratios)
MAIN = (
    Claim("main.vcfb_beats_fb", "VC-FB > FB on the 100k datasets", (_gt("vcfb", "fb"),), POOLED, iqm=True),
    Claim("main.mcfb_beats_fb", "MC-FB > FB on the 100k datasets", (_gt("mcfb", "fb"),), POOLED, iqm=True),
    Claim("main.vcfb_beats_cql", "VC-FB > CQL on the 100k datasets (120% of CQL's IQM)", (_gt("vcfb", "cql"),),
          POOLED, iqm=True),
    Claim("main.mcfb_beats_cql", "MC-FB > CQL on the 100k datasets (111% of CQL's IQM)", (_gt("mcfb", "cql"),),
          POOLED, iqm=True),
    Claim("main.rnd_gap_largest", "On RND, VC-FB beats FB (the thesis: the largest gap of the three datasets, 2.5x)",
          (_gt("vcfb", "fb", where=RND),), "holds if the 95% CI of P(VC-FB > FB) on the RND settings lies above 1/2"),
)

#: Table chapter/dvcfb-exposition
DVCFB = (
    Claim("dvcfb.order", "DVC-FB < MC-FB < VC-FB",
          (_gt("mcfb", "dvcfb", label="{x} > {y}"), _gt("vcfb", "mcfb", label="{x} > {y}")),
          "holds if both 95% CIs of P(MC-FB > DVC-FB) and P(VC-FB > MC-FB) lie above 1/2",
          gate=("dvcfb", "mcfb", "vcfb")),
)

#: Table chapter3/full-dataset-summary
FULL = tuple(
    Claim(f"full.{m}_matches_fb", f"{L[m]} ≈ FB on the full datasets", (Comparison(m, "fb", "similar"),),
          "holds if the 95% CI of P(A > FB) contains 1/2 (neither better nor worse)")
    for m in ("vcfb", "mcfb"))

#: Fig. chapter3/d4rl-performance and the text (FB, which fails D4RL, is compared but not gated)
D4RL = (
    Claim("d4rl.conservative_beats_fb", "On D4RL VC-FB and MC-FB improve on FB (thesis: 6.8x and 5.6x)",
          (_gt("vcfb", "fb", label="P({x} > {y})"), _gt("mcfb", "fb", label="P({x} > {y})")),
          "holds if both 95% CIs of P(variant > FB) over every seed x dataset lie above 1/2", gate=("vcfb", "mcfb")),
    Claim("d4rl.cql_beats_conservative", "On D4RL VC-FB and MC-FB stay below CQL",
          (_gt("cql", "vcfb", label="P({x} > {y})"), _gt("cql", "mcfb", label="P({x} > {y})")),
          "holds if both 95% CIs of P(CQL > variant) over every seed x dataset lie above 1/2", gate=("cql",)),
)
D4RL_SFLAP = (
    Claim("d4rl.sflap_between", "On D4RL SF-LAP beats FB but stays below VC-FB, MC-FB and CQL",
          (_gt("sf_lap", "fb", label="P({x} > {y})"),
           *(_gt(m, "sf_lap", label="P({x} > {y})") for m in ("vcfb", "mcfb", "cql"))),
          "holds if the 95% CIs of P(SF-LAP > FB) and of P(method > SF-LAP) for VC-FB, MC-FB and CQL all lie above 1/2",
          gate=("sf_lap", "vcfb", "mcfb", "cql")),
)


def decide(report, scores: pd.DataFrame, claims: Sequence[Claim], sanity: pd.DataFrame, *,
           iqm: pd.Series | None = None, maze_note: bool = False) -> list[Claim]:
    """:func:`~thesislib.analysis.evaluate_claims` with this chapter's P(A > B)
    (:func:`.ch03.compare`), sanity gate (:func:`.ch03.sanity_failures` against ``sanity``)
    and labels; ``maze_note`` appends what the maze's IQM hides to rules that pool maze rows."""
    return evaluate_claims(report, scores, claims, compare=X.compare,
                           failures=lambda rows, methods: X.sanity_failures(rows, sanity, methods),
                           name=lambda m: L.get(m, m), iqm=iqm, rule_note=X.maze_note if maze_note else None)


# --------------------------------------------------------------------------------------
# Rules that are not a comparison of two methods
# --------------------------------------------------------------------------------------
def sanity_check(report, table: pd.DataFrame, methods: Sequence[str]) -> bool:
    """The check that every learnt method beats uniform-random and zero actions on every
    (domain, dataset) (``table``: :func:`.ch03.sanity_table` with ``per_dataset``)."""
    beats = {L[m]: bool(table.xs(L[m], level="method")["beats"].all()) for m in methods}
    failing = {L[m]: [f"{d}/{X.DATASET_LABELS.get(a, a)}" for (d, a), ok in
                      table.xs(L[m], level="method")["beats"].groupby(level=["domain", "dataset"]).all().items()
                      if not ok] for m in methods}
    return report.check("sanity.every_method_beats_random_and_zero", all(beats.values()),
                        "Every learnt method beats uniform-random and zero actions on every domain and dataset",
                        ", ".join(f"{m}: {'yes' if b else 'NO (' + ', '.join(failing[m]) + ')'}"
                                  for m, b in beats.items()),
                        rule="per (domain, dataset), the 95% CI of P(method > baseline) lies above 1/2, for both "
                             "baselines")


def overestimate(report, last: pd.DataFrame) -> None:
    """Fig. chapter3/overestimate's two claims on FB's predicted Q (``last``: the mean Q over
    the last quarter of training, sizes x datasets)."""
    shrinks = all(np.all(np.diff(last[a].to_numpy()) < 0) for a in last.columns)
    both = {"random", "rnd"} <= set(last)
    worse = bool(np.all(last["random"].to_numpy() > last["rnd"].to_numpy())) if both else False
    report.claim("overestimate.q_grows_as_data_shrink", shrinks,
                 "FB's predicted Q grows as the dataset shrinks (maze, RND and RANDOM)",
                 "; ".join(f"{a}: " + ", ".join(f"{n:,}: {v:.3g}" for n, v in last[a].items()) for a in last.columns),
                 rule="holds if, for both datasets, the predicted Q (mean over the last quarter of training) "
                      "strictly decreases with every increase of dataset size")
    report.claim("overestimate.q_grows_as_quality_drops", worse,
                 "FB's predicted Q is higher on RANDOM than on RND at every size",
                 ", ".join(f"{n:,}: {last['random'][n]:.3g} vs {last['rnd'][n]:.3g}" for n in last.index)
                 if both else "missing dataset",
                 rule="holds if RANDOM's predicted Q exceeds RND's at every size")


def didactic(report, table: pd.DataFrame, did: dict[str, dict], tasks: Sequence[str]) -> None:
    """Fig. chapter3/didactic's claim: on the no-left data VC-FB reaches both goals, FB
    neither (``table``: :func:`.ch03.didactic_table`)."""
    if not {"fb", "vcfb"} <= set(did):
        return

    def reaching(m: str, task: str) -> int:
        return table.loc[(L[m], task.split("reach_")[-1]), "seeds reaching the goal"]

    vcfb_both = all(reaching("vcfb", t) > 0 for t in tasks)
    fb_any = any(reaching("fb", t) > 0 for t in tasks)
    report.claim("didactic.vcfb_reaches_both_fb_neither", vcfb_both and not fb_any,
                 "On the no-left maze data VC-FB reaches both goals and FB neither",
                 "; ".join(f"{L[m]}: " + ", ".join(f"{t.split('reach_')[-1]} {reaching(m, t)}/{len(did[m]['seeds'])}"
                                                   for t in tasks) for m in did),
                 rule="a seed reaches a goal when its rollout ends within twice the target's radius (0.03) of it; "
                      "holds if some VC-FB seed reaches each goal and no FB seed reaches either")


def size_gap(report, size_scores: pd.DataFrame, methods: Sequence[str], sanity: pd.DataFrame) -> None:
    """Fig. "dataset size performance"'s claim: the conservative advantage over FB shrinks
    as the RND set grows (:func:`.ch03.size_gap`)."""
    if "fb" not in methods or len(set(size_scores["size"])) < 2:
        return
    shrinks, parts = X.size_gap(size_scores, methods)
    ends = size_scores[size_scores["size"].isin([min(size_scores["size"]), max(size_scores["size"])])]
    record(report, "size.gap_shrinks", shrinks, "The conservative advantage over FB shrinks as RND grows",
           "; ".join(parts), rule="holds if, for each conservative variant, the CI of P(variant > FB) at the smallest "
                                  "size lies wholly above its CI at the largest size",
           broken=X.sanity_failures(ends, sanity, methods))


def d4rl_fb_fails(report, scores: pd.DataFrame, iqm: pd.Series, sanity: pd.DataFrame, ratio: float | None) -> None:
    """The text's "FB fails every D4RL dataset": CQL beats FB (``ratio``: FB's IQM / CQL's)."""
    cf = X.compare(scores, "cql", "fb")
    record(report, "d4rl.fb_fails", better(cf), "On D4RL FB fails (thesis: 10% of CQL's IQM)",
           f"P(CQL > FB) {poi_text(cf)}; FB / CQL IQM {'-' if ratio is None else f'{ratio:.2f}'}",
           rule="holds if the 95% CI of P(CQL > FB) over every seed x dataset lies above 1/2",
           broken=X.sanity_failures(scores, sanity, ["cql"]))


def finetune(report, speed: dict, best: pd.DataFrame, sanity: pd.DataFrame) -> None:
    """Appendix "Downstream Finetuning": finetuning is no faster than training from scratch
    (``speed``: :func:`.ch03.finetune_speed`; ``best``: the runs' scores for the gate)."""
    record(report, "finetune.no_faster_than_scratch", not any(better(p) for p in speed.values()),
           "Finetuning a RANDOM-100k model is no faster than training from scratch",
           "; ".join(f"{L[m]} on {t}: {poi_text(p)}" for (m, t), p in speed.items()),
           rule="holds if, for every method and target, the 95% CI of P(finetuned > scratch) of the mean score "
                "over the evaluation steps does not lie above 1/2",
           broken=X.sanity_failures(best, sanity, sorted(set(best["method"]))))


def online(report, gains: dict, best: pd.DataFrame, sanity: pd.DataFrame) -> None:
    """Online finetuning never improves on the pre-trained performance (``gains``:
    :func:`.ch03.online_improvement`)."""
    record(report, "finetune.online_never_improves", not any(better(p) for p in gains.values()),
           "Online finetuning never improves on the pre-trained performance",
           "; ".join(f"{L[m]}: {poi_text(p)}" for m, p in gains.items()),
           rule="holds if, for every method, the 95% CI of P(score at the last evaluation > pre-trained score) "
                "over seeds does not lie above 1/2",
           broken=X.sanity_failures(best, sanity, sorted(set(best["method"]))))


def unchecked(preset, *, online: bool, finetune: bool, d4rl: bool, d4rl_sweep: bool) -> list[str]:
    """The thesis's Chapter 3 claims this preset has no runs for: listed, not silently skipped."""
    cc = preset.conservative
    out = []
    if not online:
        out.append("online finetuning never improves on the pre-trained performance")
    if not finetune:
        out.append("offline finetuning of a Random-100k model is no faster than training from scratch")
    if not d4rl_sweep:
        out.append("VC-FB's sensitivity to tau on D4RL")
    if not d4rl:
        out.append("on D4RL VC-FB and MC-FB improve on FB but stay below CQL (no D4RL runs at this preset)")
    if not cc.tau_sweep:
        out.append("VC-FB / MC-FB sensitivity to the budget tau")
    if not cc.samples_sweep:
        out.append("VC-FB / MC-FB sensitivity to the action samples N")
    trained = {(d, a) for d, a, _ in cc.settings}
    out += [f"the 100k results on {X.DOMAIN_LABELS.get(d, d)} / {X.DATASET_LABELS[a]}"
            for d in ("walker", "quadruped", X.MAZE, "jaco") for a in ("rnd", "diayn", "random")
            if (d, a) not in trained]
    return out
