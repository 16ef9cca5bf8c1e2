"""Verdicts for Chapters 3-5: the comparison rules, the sanity gate, and claims as data.

A chapter declares each claim of the thesis it tests as a :class:`Claim`: its key and
text, the comparisons that decide it (method ``x`` against method ``y`` under a rule, on
the rows of an explicit stratum), and the stated rule. :func:`evaluate_claims` decides them
on a chapter's scores and records each verdict in a :class:`~thesislib.report.Report` in
one of three states (:data:`STATES`):

* **holds** -- every comparison passes its rule and every compared method passes the
  sanity check;
* **does not hold** -- some comparison fails its rule, and the compared methods pass the
  sanity check;
* **not decided** -- a compared method does not beat uniform-random and zero actions on the
  rows the claim pools (a comparison between methods that learnt nothing says nothing
  about the methods), or there is a single seed, whose bootstrap CI has no width.

A comparison is a probability of improvement P(x > y) with its 95% stratified-bootstrap CI
(``stats.poi_interval``, rliable's protocol); the rules read that CI.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import pandas as pd

Poi = tuple[float, float, float]
"""A probability of improvement and its 95% CI: (point, low, high)."""

STATES = ("holds", "does not hold", "not decided")


def better(poi: Poi) -> bool:
    """The rule of every "A > B" claim: the 95% CI of P(A > B) lies above 1/2."""
    return poi[1] > 0.5


def similar(poi: Poi) -> bool:
    """The rule of every "A ≈ B" claim: the 95% CI of P(A > B) contains 1/2."""
    return poi[1] <= 0.5 <= poi[2]


def not_worse(poi: Poi) -> bool:
    """The rule of an "A ≥ B" claim: the 95% CI of P(A > B) reaches 1/2 or above (B is
    not significantly better)."""
    return poi[2] >= 0.5


def better_or_similar(poi: Poi) -> bool:
    """"A is close to or better than B": the CI contains 1/2 or lies above it."""
    return similar(poi) or better(poi)


RULES: dict[str, Callable[[Poi], bool]] = {"better": better, "similar": similar, "not_worse": not_worse,
                                           "better_or_similar": better_or_similar}


def poi_text(poi: Poi) -> str:
    """A probability of improvement with its CI, as the verdicts' evidence shows it."""
    return f"P = {poi[0]:.2f} [{poi[1]:.2f}, {poi[2]:.2f}]"


def stratum(scores: pd.DataFrame, where: Mapping[str, Any] | Sequence[tuple[str, Any]]) -> pd.DataFrame:
    """The rows of ``scores`` whose column ``c`` equals ``v`` for every ``(c, v)`` of
    ``where`` (``v`` a list or tuple: the column is one of them)."""
    mask = pd.Series(True, index=scores.index)
    for column, value in dict(where).items():
        if column not in scores.columns:
            raise KeyError(f"stratum column {column!r} is not in the scores (columns: {list(scores.columns)})")
        mask &= scores[column].isin(value) if isinstance(value, (list, tuple, set, frozenset)) else \
            scores[column] == value
    return scores[mask]


@dataclass(frozen=True)
class Comparison:
    """P(x > y) on the rows of ``where`` (``()``: every row), decided by ``RULES[rule]``.

    ``label`` is how the evidence names it: a format string of ``x``, ``y`` (the methods'
    labels) and ``where`` (the stratum's values joined by " "); None shows the bare P."""

    x: str
    y: str
    rule: str = "better"
    where: tuple[tuple[str, Any], ...] = ()
    label: str | None = None

    def __post_init__(self):
        if self.rule not in RULES:
            raise ValueError(f"unknown rule {self.rule!r}; the rules are {sorted(RULES)}")

    def text(self, poi: Poi, name: Callable[[str], str]) -> str:
        if self.label is None:
            return poi_text(poi)
        where = " ".join(str(v) for _, v in self.where)
        return f"{self.label.format(x=name(self.x), y=name(self.y), where=where)} {poi_text(poi)}"


@dataclass(frozen=True)
class Claim:
    """A claim of the thesis decided by comparisons: it holds when every comparison passes
    its rule (and the sanity gate passes).

    ``gate``: the methods that must beat uniform-random and zero actions (None: the claim is
    not gated; ``()``: the compared methods, in order). The gate is checked on each
    comparison's stratum, or on ``gate_where`` where given (e.g. the standard-dynamics rows,
    the only ones the baselines are scored on). ``iqm``: the evidence adds the two methods'
    IQMs (of the first comparison). ``rule`` is the stated rule, printed with the verdict."""

    key: str
    text: str
    comparisons: tuple[Comparison, ...]
    rule: str
    gate: tuple[str, ...] | None = ()
    gate_where: tuple[tuple[str, Any], ...] | None = None
    iqm: bool = False
    kind: str = "claim"

    @property
    def methods(self) -> tuple[str, ...]:
        out: list[str] = []
        for c in self.comparisons:
            out += [m for m in (c.x, c.y) if m not in out]
        return tuple(out)

    @property
    def gated(self) -> tuple[str, ...]:
        return self.methods if self.gate == () else tuple(self.gate or ())


def record(report, key: str, holds: bool, text: str, evidence: str, *, rule: str, kind: str = "claim",
           single_seed: bool = False, broken: Sequence[str] | None = None) -> bool:
    """Record a verdict in ``report`` in one of :data:`STATES`; return whether it holds.

    ``broken`` (the labels of the compared methods that fail the sanity check; None: the
    claim is not gated): where it is not empty the claim is not decided, and the evidence
    says what the comparison alone would have said. With a single seed
    (``single_seed``) the bootstrap over seeds has no spread, so no verdict is decided."""
    state = "holds" if holds else "does not hold"
    if broken is not None:
        rule = f"{rule}; and only if every method it compares beats uniform-random and zero actions (sanity check)"
        if broken:
            verdict = "would hold" if holds else "fails"
            state = "not decided"
            evidence = (f"{evidence}; not decided ({verdict} by the comparison alone): the sanity check fails "
                        f"for {', '.join(broken)} (not above both uniform-random and zero actions)")
    if single_seed:
        state, evidence = "not decided", f"{evidence} (one seed: the CI has no width, no verdict)"
        rule = f"{rule}; with a single seed nothing holds"
    write = report.check if kind == "check" else report.claim
    return write(key, state == "holds", text, evidence, rule=rule, state=state)


def evaluate_claims(report, scores: pd.DataFrame, claims: Sequence[Claim], *,
                    compare: Callable[[pd.DataFrame, str, str], Poi],
                    failures: Callable[[pd.DataFrame, Sequence[str]], list[str]] | None,
                    name: Callable[[str], str] = str, iqm: Mapping[str, float] | None = None,
                    rule_note: Callable[[pd.DataFrame], str] | None = None,
                    single_seed: bool = False) -> list[Claim]:
    """Decide every claim of ``claims`` whose methods all have rows in ``scores`` and record
    it in ``report`` (:func:`record`); return the claims left out for want of runs.

    ``compare(rows, x, y)`` gives P(x > y) on ``rows``; ``failures(rows, methods)`` the labels
    of ``methods`` that fail the sanity check on ``rows`` (None: nothing is gated);
    ``name`` labels a method; ``iqm`` (method -> IQM) serves claims with ``iqm=True``;
    ``rule_note(rows)`` is appended to the rule (e.g. what the maze's IQM hides)."""
    present = set(scores["method"])
    skipped = []
    for claim in claims:
        if not set(claim.methods) <= present:
            skipped.append(claim)
            continue
        parts, holds, broken = [], True, []
        pooled: dict = {}  # each distinct stratum once: several comparisons may share one
        for c in claim.comparisons:
            if c.where not in pooled:
                pooled[c.where] = stratum(scores, c.where)
            rows = pooled[c.where]
            poi = compare(rows, c.x, c.y)
            holds &= RULES[c.rule](poi)
            parts.append(c.text(poi, name))
        evidence = "; ".join(parts)
        if claim.iqm and iqm is not None:
            x, y = claim.comparisons[0].x, claim.comparisons[0].y
            evidence += f"; IQM {name(x)} {iqm[x]:.3g} vs {name(y)} {iqm[y]:.3g}"
        gated = claim.gate is not None and failures is not None
        if gated:
            gate_rows = [stratum(scores, claim.gate_where)] if claim.gate_where is not None else pooled.values()
            for rows in gate_rows:
                broken += [b for b in failures(rows, claim.gated) if b not in broken]
        rule = claim.rule + (rule_note(pd.concat(pooled.values())) if rule_note is not None else "")
        record(report, claim.key, holds, claim.text, evidence, rule=rule, kind=claim.kind,
               single_seed=single_seed, broken=broken if gated else None)
    return skipped


def state_of(entry: Mapping[str, Any]) -> str:
    """A recorded verdict's state: its ``state`` where the report recorded one, else read
    from the evidence of an older values.json ("not decided" / "not checked" in it)."""
    if entry.get("state") in STATES:
        return entry["state"]
    evidence = str(entry.get("evidence") or "").lower()
    if "not decided" in evidence or "not checked" in evidence:
        return "not decided"
    return "holds" if entry.get("holds") else "does not hold"
