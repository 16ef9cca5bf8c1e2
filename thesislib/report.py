"""What a chapter notebook shows, written where tests and readers can find it.

A notebook creates one :class:`Report` for its output folder (``figures/chNN/``) and
records every number it shows with :meth:`Report.value` (beside the thesis's number
where there is one), every claim of the thesis it tests with :meth:`Report.claim`, every
identity of the implementation it verifies with :meth:`Report.check` (listed apart:
a check passing says the code is right, not that the thesis is), every figure with
:meth:`Report.figure` and every table with :meth:`Report.table`. :meth:`Report.write`
stores ``values.json``; tests read those files rather than parsing notebook outputs.

Tables are written as CSV and as LaTeX; every label, cell and caption of the LaTeX
table goes through :func:`latex_escape`, so the ``.tex`` compiles whatever the text
holds (``%``, ``_``, ``&``, ``λ``, ...).
"""

from __future__ import annotations

import math
import os
import unicodedata
import warnings
from pathlib import Path
from typing import Any

import pandas as pd

from .plotting import save_figure
from .results import atomic_write_bytes, atomic_write_json, to_jsonable


_LATEX_SPECIAL = {
    "\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
    "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}",
    "<": r"\textless{}", ">": r"\textgreater{}", "|": r"\textbar{}",
    "\n": " ", "\t": " ", "\r": " ",
}
_LATEX_MATH = {  # non-ASCII symbols -> math-mode macros (base LaTeX, no packages)
    "±": r"\pm", "×": r"\times", "÷": r"\div", "·": r"\cdot", "−": "-", "≤": r"\leq", "≥": r"\geq",
    "≠": r"\neq", "≈": r"\approx", "∞": r"\infty", "→": r"\rightarrow", "←": r"\leftarrow",
    "↔": r"\leftrightarrow", "⇒": r"\Rightarrow", "°": r"^\circ", "²": r"^2", "³": r"^3", "µ": r"\mu",
    "√": r"\surd", "∑": r"\sum", "∈": r"\in", "✔": r"\surd", "✘": r"\times",
}
_LATEX_TEXT = {"…": r"\ldots{}", "–": "--", "—": "---", "‘": "`", "’": "'", "“": "``", "”": "''",
               "\u00a0": " ", "é": r"\'{e}", "è": r"\`{e}", "ü": r'\"{u}', "ö": r'\"{o}', "ä": r'\"{a}'}
_GREEK_CAPITALS = {"Gamma", "Delta", "Theta", "Lambda", "Xi", "Pi", "Sigma", "Upsilon", "Phi", "Psi", "Omega"}
_ACCENTS = {"\u0301": "'", "\u0300": "`", "\u0302": "^", "\u0308": '"', "\u0303": "~", "\u0304": "=",
            "\u0307": ".", "\u0327": "c", "\u030c": "v"}


def _greek(ch: str) -> str | None:
    name = unicodedata.name(ch, "")
    for prefix, capital in (("GREEK SMALL LETTER ", False), ("GREEK CAPITAL LETTER ", True)):
        if name.startswith(prefix):
            letter = name[len(prefix):].lower().replace("lamda", "lambda").replace("final sigma", "varsigma")
            if " " in letter:
                return None
            if letter == "omicron":  # no macro: it is the Latin letter
                return "O" if capital else "o"
            if capital:
                letter = letter.capitalize()
                if letter not in _GREEK_CAPITALS:
                    return None  # e.g. capital alpha is a Latin A in LaTeX
            return "\\" + letter
    return None


def latex_escape(text: Any) -> str:
    """``text`` as LaTeX that typesets it literally: the special characters
    ``\\ & % $ # _ { } ~ ^ < > |`` are escaped, Greek letters and common symbols become
    ``\\ensuremath{...}`` macros (``λ`` -> ``\\ensuremath{\\lambda}``), accented letters
    LaTeX accents; the result is ASCII. A character with no LaTeX form is written as
    ``[U+XXXX]`` with a warning."""
    out = []
    for ch in str(text):
        if ch in _LATEX_SPECIAL:
            out.append(_LATEX_SPECIAL[ch])
        elif ord(ch) < 128:
            out.append(ch)
        elif ch in _LATEX_MATH:
            out.append(r"\ensuremath{" + _LATEX_MATH[ch] + "}")
        elif ch in _LATEX_TEXT:
            out.append(_LATEX_TEXT[ch])
        elif (greek := _greek(ch)) is not None:
            out.append(r"\ensuremath{" + greek + "}")
        else:
            base, *marks = unicodedata.normalize("NFD", ch)
            if ord(base) < 128 and base.isalpha() and len(marks) == 1 and marks[0] in _ACCENTS:
                out.append("\\" + _ACCENTS[marks[0]] + "{" + base + "}")
            else:
                warnings.warn(f"no LaTeX form for {ch!r} (U+{ord(ch):04X}) in {str(text)!r}", stacklevel=2)
                out.append(f"[U+{ord(ch):04X}]")
    return "".join(out)


def _escape_labels(index: pd.Index) -> pd.Index:
    def esc(v):
        return latex_escape(v) if isinstance(v, str) else v

    names = [esc(n) for n in index.names]
    if isinstance(index, pd.MultiIndex):
        return pd.MultiIndex.from_tuples([tuple(esc(v) for v in t) for t in index], names=names)
    return pd.Index([esc(v) for v in index], name=names[0])


def latex_table(df: pd.DataFrame, *, caption: str = "", label: str | None = None,
                floatfmt: str = "%.3g") -> str:
    """``df`` as a booktabs LaTeX table with every label, text cell and the caption
    escaped (:func:`latex_escape`)."""
    safe = df.copy()
    safe.index = _escape_labels(df.index)
    safe.columns = _escape_labels(df.columns)
    safe = safe.map(lambda v: latex_escape(v) if isinstance(v, str) else v)
    return safe.to_latex(float_format=lambda x: floatfmt % x, escape=False,
                         caption=latex_escape(caption) if caption else None, label=label)


class Report:
    def __init__(self, out_dir: str | os.PathLike, chapter: int, preset: str):
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.chapter = chapter
        self.preset = preset
        self.values: dict[str, dict[str, Any]] = {}
        self.claims: dict[str, dict[str, Any]] = {}
        self.checks: dict[str, dict[str, Any]] = {}
        self.figures: list[str] = []
        self.tables: list[str] = []

    def value(self, key: str, value: Any, *, thesis: float | None = None,
              unit: str | None = None, note: str | None = None) -> Any:
        """Record a shown number (and the thesis's number for it, if it reports one)."""
        value = to_jsonable(value)
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"value {key!r} is {value}: a shown number must be finite")
        self.values[key] = {"value": value, "thesis": thesis, "unit": unit, "note": note}
        return value

    def claim(self, key: str, holds: bool, text: str, evidence: str | None = None, *,
              rule: str | None = None, state: str | None = None) -> bool:
        """Record whether a qualitative claim of the thesis holds in this run; ``rule``
        says why a threshold in the test is where it is. ``state`` is one of
        :data:`thesislib.analysis.STATES` (None: "holds" or "does not hold" from ``holds``);
        a claim that is "not decided" does not hold."""
        return self._verdict("claim", key, holds, text, evidence, rule, state)

    def check(self, key: str, holds: bool, text: str, evidence: str | None = None, *,
              rule: str | None = None, state: str | None = None) -> bool:
        """Record a check of the implementation (an identity that must hold at any size,
        e.g. a closed form matching an exact evaluation); listed apart from the claims."""
        return self._verdict("check", key, holds, text, evidence, rule, state)

    def _verdict(self, kind, key, holds, text, evidence, rule, state) -> bool:
        from .analysis import STATES

        if key in self.claims or key in self.checks:
            raise ValueError(f"verdict {key!r} recorded twice")
        state = state or ("holds" if holds else "does not hold")
        if state not in STATES:
            raise ValueError(f"verdict {key!r}: state must be one of {STATES}, not {state!r}")
        if (state == "holds") != bool(holds):
            raise ValueError(f"verdict {key!r}: holds={bool(holds)} contradicts state {state!r}")
        book = self.claims if kind == "claim" else self.checks
        book[key] = {"holds": bool(holds), "state": state, "claim": text, "evidence": evidence, "rule": rule}
        return bool(holds)

    def figure(self, fig, name: str) -> list[Path]:
        paths = save_figure(fig, self.out_dir / name)
        self.figures.append(name)
        return paths

    def table(self, df: pd.DataFrame, name: str, *, caption: str = "", floatfmt: str = "%.3g") -> Path:
        """Write ``name.csv`` and ``name.tex`` (a booktabs table, LaTeX-escaped)."""
        csv = self.out_dir / f"{name}.csv"
        atomic_write_bytes(csv, df.to_csv(float_format=floatfmt).encode())
        tex = latex_table(df, caption=caption, label=f"tab:ch{self.chapter:02d}-{name}", floatfmt=floatfmt)
        atomic_write_bytes(self.out_dir / f"{name}.tex", tex.encode("ascii"))
        self.tables.append(name)
        return csv

    def claims_frame(self) -> pd.DataFrame:
        """Claims of the thesis first, then checks of the implementation (``kind``), each
        with its ``verdict``: holds, does not hold, or not decided."""
        rows = [(key, kind, c) for kind, book in (("claim", self.claims), ("check", self.checks))
                for key, c in book.items()]
        return pd.DataFrame([{"kind": kind, "claim": c["claim"], "verdict": c["state"],
                              "evidence": c["evidence"], "rule": c["rule"]} for _, kind, c in rows],
                            index=[key for key, _, _ in rows],
                            columns=["kind", "claim", "verdict", "evidence", "rule"])

    def summary(self) -> str:
        """"h hold, n do not hold, u not decided, of N verdicts"."""
        states = [c["state"] for book in (self.claims, self.checks) for c in book.values()]
        return (f"{states.count('holds')} hold, {states.count('does not hold')} do not hold, "
                f"{states.count('not decided')} not decided, of {len(states)} verdicts")

    def write(self) -> Path:
        path = self.out_dir / "values.json"
        from .sweep import compute_seconds

        atomic_write_json(path, {"chapter": self.chapter, "preset": self.preset,
                                 "values": self.values, "claims": self.claims, "checks": self.checks,
                                 "figures": self.figures, "tables": self.tables,
                                 # the runs' own compute, summed: what the notebook costs from an
                                 # empty cache, where its wall time may be a cache read
                                 "runs_compute_s": round(compute_seconds(), 1)})
        return path
