"""What a chapter notebook shows, written where tests and readers can find it.

A notebook creates one :class:`Report` for its output folder (``figures/chNN/``) and
records every number it shows with :meth:`Report.value` (beside the thesis's number
where there is one), every claim it checks with :meth:`Report.claim`, every figure with
:meth:`Report.figure` and every table with :meth:`Report.table`. :meth:`Report.write`
stores ``values.json``; tests read those files rather than parsing notebook outputs.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import pandas as pd

from .plotting import save_figure
from .results import atomic_write_bytes, atomic_write_json, to_jsonable


class Report:
    def __init__(self, out_dir: str | os.PathLike, chapter: int, preset: str):
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.chapter = chapter
        self.preset = preset
        self.values: dict[str, dict[str, Any]] = {}
        self.claims: dict[str, dict[str, Any]] = {}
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

    def claim(self, key: str, holds: bool, text: str, evidence: str | None = None) -> bool:
        """Record whether a qualitative claim of the thesis holds in this run."""
        self.claims[key] = {"holds": bool(holds), "claim": text, "evidence": evidence}
        return bool(holds)

    def figure(self, fig, name: str) -> list[Path]:
        paths = save_figure(fig, self.out_dir / name)
        self.figures.append(name)
        return paths

    def table(self, df: pd.DataFrame, name: str, *, caption: str = "", floatfmt: str = "%.3g") -> Path:
        """Write ``name.csv`` and ``name.tex`` (a booktabs table)."""
        csv = self.out_dir / f"{name}.csv"
        atomic_write_bytes(csv, df.to_csv(float_format=floatfmt).encode())
        tex = df.to_latex(float_format=lambda x: floatfmt % x, caption=caption or None,
                          label=f"tab:ch{self.chapter:02d}-{name}")
        atomic_write_bytes(self.out_dir / f"{name}.tex", tex.encode())
        self.tables.append(name)
        return csv

    def claims_frame(self) -> pd.DataFrame:
        return pd.DataFrame([{"claim": c["claim"], "holds": "yes" if c["holds"] else "NO",
                              "evidence": c["evidence"]} for c in self.claims.values()],
                            index=list(self.claims))

    def write(self) -> Path:
        path = self.out_dir / "values.json"
        atomic_write_json(path, {"chapter": self.chapter, "preset": self.preset,
                                 "values": self.values, "claims": self.claims,
                                 "figures": self.figures, "tables": self.tables})
        return path
