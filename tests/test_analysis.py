"""The analysis layer: rules, strata, claims as data, and the three verdict states."""

import json

import numpy as np
import pandas as pd
import pytest

from thesislib import analysis as A
from thesislib.report import Report


def _scores(means: dict[str, float], seeds=(0, 1, 2, 3, 4), tasks=("a", "b", "c"), datasets=("rnd", "random")):
    """Long-format scores: method m scores means[m] + noise on every seed x dataset x task."""
    rng = np.random.default_rng(0)
    return pd.DataFrame([{"method": m, "domain": "walker", "dataset": d, "size": None, "seed": s, "task": t,
                          "score": mu + rng.normal(0, 5)}
                         for m, mu in means.items() for d in datasets for s in seeds for t in tasks])


def _compare(rows, x, y):
    """P(x > y) over paired rows, with a CI of +-0.05 (enough for the rules)."""
    a = rows[rows["method"] == x].sort_values(["dataset", "seed", "task"])["score"].to_numpy()
    b = rows[rows["method"] == y].sort_values(["dataset", "seed", "task"])["score"].to_numpy()
    p = float(np.mean(a[:, None] > b[None, :]))
    return p, p - 0.05, p + 0.05


def test_rules_read_the_ci():
    assert A.better((0.7, 0.6, 0.8)) and not A.better((0.7, 0.5, 0.8))
    assert A.similar((0.5, 0.4, 0.6)) and not A.similar((0.7, 0.6, 0.8))
    assert A.not_worse((0.3, 0.2, 0.5)) and not A.not_worse((0.3, 0.2, 0.45))
    assert A.better_or_similar((0.7, 0.6, 0.8)) and A.better_or_similar((0.5, 0.4, 0.6))
    with pytest.raises(ValueError, match="unknown rule 'bigger'"):
        A.Comparison("a", "b", "bigger")


def test_stratum_selects_explicit_columns():
    s = _scores({"fb": 10, "vcfb": 20})
    assert set(A.stratum(s, (("dataset", "rnd"),))["dataset"]) == {"rnd"}
    assert len(A.stratum(s, {"dataset": ("rnd", "random"), "task": "a"})) == 2 * 2 * 5
    with pytest.raises(KeyError, match="stratum column 'view'"):
        A.stratum(s, {"view": "noisy"})


def _evaluate(report, scores, claims, failing=(), single_seed=False):
    return A.evaluate_claims(report, scores, claims, compare=_compare,
                             failures=lambda rows, methods: [m.upper() for m in methods if m in failing],
                             single_seed=single_seed, name=str.upper)


def test_three_states(tmp_path):
    scores = _scores({"fb": 10, "vcfb": 60, "cql": 10})
    claims = [A.Claim("win", "VC-FB > FB", (A.Comparison("vcfb", "fb"),), "rule"),
              A.Claim("loss", "FB > VC-FB", (A.Comparison("fb", "vcfb"),), "rule"),
              A.Claim("gated", "VC-FB > CQL", (A.Comparison("vcfb", "cql"),), "rule"),
              A.Claim("missing", "VC-FB > MC-FB", (A.Comparison("vcfb", "mcfb"),), "rule")]
    report = Report(tmp_path, chapter=3, preset="smoke")
    skipped = _evaluate(report, scores, claims, failing=("cql",))
    assert [c.key for c in skipped] == ["missing"]
    states = {k: v["state"] for k, v in report.claims.items()}
    assert states == {"win": "holds", "loss": "does not hold", "gated": "not decided"}
    assert "would hold by the comparison alone" in report.claims["gated"]["evidence"]
    assert "CQL" in report.claims["gated"]["evidence"] and "sanity check" in report.claims["gated"]["rule"]
    assert not report.claims["gated"]["holds"]
    frame = report.claims_frame()
    assert list(frame["verdict"]) == ["holds", "does not hold", "not decided"]
    assert report.summary() == "1 hold, 1 do not hold, 1 not decided, of 3 verdicts"
    saved = json.loads(report.write().read_text())
    assert saved["claims"]["gated"]["state"] == "not decided"


def test_single_seed_decides_nothing(tmp_path):
    report = Report(tmp_path, chapter=4, preset="smoke")
    _evaluate(report, _scores({"fb": 10, "fbm": 60}, seeds=(0,)),
              [A.Claim("c", "FB-M > FB", (A.Comparison("fbm", "fb"),), "rule")], single_seed=True)
    assert report.claims["c"]["state"] == "not decided" and "one seed" in report.claims["c"]["evidence"]


def test_every_comparison_must_pass_and_evidence_names_each(tmp_path):
    scores = _scores({"dvcfb": 10, "mcfb": 40, "vcfb": 30})
    claim = A.Claim("order", "DVC-FB < MC-FB < VC-FB",
                    (A.Comparison("mcfb", "dvcfb", label="{x} > {y}"), A.Comparison("vcfb", "mcfb", label="{x} > {y}")),
                    "rule", gate=("dvcfb", "mcfb", "vcfb"))
    report = Report(tmp_path, chapter=3, preset="smoke")
    _evaluate(report, scores, [claim])
    v = report.claims["order"]
    assert v["state"] == "does not hold"  # VC-FB is below MC-FB
    assert v["evidence"].startswith("MCFB > DVCFB P = 1.00") and "; VCFB > MCFB P = 0.0" in v["evidence"]


def test_strata_and_gate_where(tmp_path):
    """A comparison on one stratum sees only its rows; the gate checks gate_where's rows."""
    scores = _scores({"fb": 10, "fbm": 10})
    scores.loc[(scores["method"] == "fbm") & (scores["dataset"] == "rnd"), "score"] += 100
    scores.loc[(scores["method"] == "fb") & (scores["dataset"] == "random"), "score"] += 100
    seen = []

    def failures(rows, methods):
        seen.append(set(rows["dataset"]))
        return []

    report = Report(tmp_path, chapter=4, preset="smoke")
    claims = [A.Claim("rnd", "FB-M > FB on RND", (A.Comparison("fbm", "fb", where=(("dataset", "rnd"),)),), "r"),
              A.Claim("random", "FB-M > FB on RANDOM",
                      (A.Comparison("fbm", "fb", where=(("dataset", "random"),), label="{where}: P({x} > {y})"),),
                      "r", gate_where=(("dataset", "rnd"),))]
    A.evaluate_claims(report, scores, claims, compare=_compare, failures=failures)
    assert report.claims["rnd"]["state"] == "holds" and report.claims["random"]["state"] == "does not hold"
    assert report.claims["random"]["evidence"].startswith("random: P(fbm > fb)")
    assert seen == [{"rnd"}, {"rnd"}]


def test_ungated_claims_ignore_the_sanity_check(tmp_path):
    report = Report(tmp_path, chapter=3, preset="smoke")
    _evaluate(report, _scores({"cql": 60, "fb": 10}),
              [A.Claim("c", "CQL > FB", (A.Comparison("cql", "fb"),), "rule", gate=None)], failing=("cql", "fb"))
    assert report.claims["c"]["state"] == "holds" and "sanity" not in report.claims["c"]["rule"]


def test_report_refuses_a_contradictory_state(tmp_path):
    report = Report(tmp_path, chapter=3, preset="smoke")
    with pytest.raises(ValueError, match="contradicts state 'not decided'"):
        report.claim("k", True, "text", state="not decided")
    with pytest.raises(ValueError, match="state must be one of"):
        report.claim("k2", False, "text", state="maybe")


def test_state_of_old_values():
    assert A.state_of({"holds": False, "evidence": "x; not decided (fails by the comparison alone)"}) == "not decided"
    assert A.state_of({"holds": True, "evidence": "P = 0.9"}) == "holds"
    assert A.state_of({"holds": False, "evidence": "P = 0.1", "state": "does not hold"}) == "does not hold"
