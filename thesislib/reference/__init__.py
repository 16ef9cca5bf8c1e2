"""The numbers the thesis reports, shipped as package data.

``thesis_reported.csv`` has one row per reported number (long format): chapter,
artefact (thesis table/figure label or ``text:``), setting, method, metric, value,
ci_low, ci_high, std, approx (1 = read by eye from a chart), source.
"""

from __future__ import annotations

from importlib import resources

import pandas as pd

COLUMNS = ("chapter", "artefact", "setting", "method", "metric", "value",
           "ci_low", "ci_high", "std", "approx", "source")


def thesis_reported(chapter: int | None = None, **equals) -> pd.DataFrame:
    """The thesis's reported numbers, optionally filtered (``chapter=3, method="FB"``)."""
    with resources.files(__name__).joinpath("thesis_reported.csv").open("r") as fh:
        df = pd.read_csv(fh)
    missing = set(COLUMNS) - set(df.columns)
    if missing:
        raise ValueError(f"thesis_reported.csv lacks columns {sorted(missing)}")
    if chapter is not None:
        df = df[df["chapter"] == chapter]
    for col, val in equals.items():
        if col not in df.columns:
            raise KeyError(f"unknown column {col!r}; columns are {list(df.columns)}")
        df = df[df[col] == val]
    return df.reset_index(drop=True)
