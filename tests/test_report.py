"""Report: values, claims vs checks, and LaTeX tables that are safe to \\input."""

import json

import pandas as pd
import pytest

from latexcheck import latex_problems, unescape
from thesislib.report import Report, latex_escape, latex_table

NASTY = ["50% of runs", "pit_rate", "a^2 & b", "#1 $5", "{set}", "~home", "back\\slash", "x<y>z|w"]


@pytest.mark.parametrize("text", NASTY)
def test_escape_round_trips_ascii_specials(text):
    escaped = latex_escape(text)
    assert not latex_problems(f"\\begin{{tabular}}{{l}}\n{escaped} \\\\\n\\end{{tabular}}")
    assert unescape(escaped) == text


@pytest.mark.parametrize("text, expect", [
    ("TD3-BC λ=0.1", r"TD3-BC \ensuremath{\lambda}=0.1"),
    ("Δ ± μ ≤ 2 → ∞", r"\ensuremath{\Delta} \ensuremath{\pm} \ensuremath{\mu} \ensuremath{\leq} 2 "
                      r"\ensuremath{\rightarrow} \ensuremath{\infty}"),
    ("19–24 °C — ok…", r"19--24 \ensuremath{^\circ}C --- ok\ldots{}"),
    ("café", r"caf\'{e}"),
    ("BC <-> RL", r"BC \textless{}-\textgreater{} RL"),
])
def test_escape_of_non_ascii(text, expect):
    assert latex_escape(text) == expect


def test_unknown_character_is_visible_and_warned():
    with pytest.warns(UserWarning, match="no LaTeX form"):
        assert latex_escape("snow ☃") == "snow [U+2603]"


def _nasty_frame():
    idx = pd.MultiIndex.from_tuples([("mixed_use", "TD3-BC λ=10"), ("office_cold", "50% & more")],
                                    names=["building_name", "method #"])
    return pd.DataFrame({"pit_rate": [0.5, 1.0], "note": ["a_b ~ c", "x^2 {y}"], "ΔT (°C)": [1.0, 2.0]},
                        index=idx)


def test_every_table_report_writes_is_latex_safe(tmp_path):
    report = Report(tmp_path, chapter=9, preset="smoke")
    report.table(_nasty_frame(), "nasty", caption="BC <-> RL, 95% CI, λ_max")
    tex = (tmp_path / "nasty.tex").read_text(encoding="ascii")
    assert latex_problems(tex) == []
    assert r"\ensuremath{\lambda}" in tex and r"mixed\_use" in tex and r"50\% \& more" in tex
    assert "\\label{tab:ch09-nasty}" in tex, "the label itself is not escaped"
    # the CSV keeps the text as it is
    assert "TD3-BC λ=10" in (tmp_path / "nasty.csv").read_text()


def test_the_scanner_catches_what_pandas_writes_unescaped():
    """The check can fail: pandas' own to_latex leaves these raw."""
    raw = _nasty_frame().to_latex(caption="95% CI")
    problems = latex_problems(raw)
    assert any("non-ASCII" in p for p in problems)
    assert any("raw '_'" in p for p in problems) and any("raw '%'" in p for p in problems)
    assert latex_problems(latex_table(_nasty_frame(), caption="95% CI")) == []


def test_claims_and_checks_are_listed_apart(tmp_path):
    report = Report(tmp_path, chapter=2, preset="smoke")
    report.check("vi.fixed_point", True, "value iteration reaches the Bellman fixed point", "residual 1e-11",
                 rule="1e-8: float rounding")
    report.claim("fb.zero_shot", False, "FB solves goals zero-shot", "0.2", rule="lower CI end > 0.25")
    report.claim("q.beats_pg", True, "Q-learning needs fewer samples")
    with pytest.raises(ValueError, match="recorded twice"):
        report.claim("vi.fixed_point", True, "again")
    frame = report.claims_frame()
    assert list(frame.index) == ["fb.zero_shot", "q.beats_pg", "vi.fixed_point"], "claims first, then checks"
    assert list(frame["kind"]) == ["claim", "claim", "check"]
    assert list(frame["verdict"]) == ["does not hold", "holds", "holds"]
    assert frame.loc["fb.zero_shot", "rule"] == "lower CI end > 0.25"
    values = json.loads(report.write().read_text())
    assert sorted(values["claims"]) == ["fb.zero_shot", "q.beats_pg"]
    assert sorted(values["checks"]) == ["vi.fixed_point"]
    report.table(frame, "verdicts")
    assert latex_problems((tmp_path / "verdicts.tex").read_text()) == []
