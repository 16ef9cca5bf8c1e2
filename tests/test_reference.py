import tomllib
from importlib import resources
from pathlib import Path

import pandas as pd
import pytest

from thesislib.reference import COLUMNS, thesis_reported

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "reference" / "thesis_reported.csv"


def test_loader_returns_all_rows_with_columns():
    df = thesis_reported()
    assert tuple(df.columns) == COLUMNS
    assert len(df) > 100
    assert set(df["chapter"]) == {3, 4, 5}


def test_filtering():
    fb = thesis_reported(chapter=3, method="FB", metric="iqm_score")
    assert len(fb) > 0 and (fb["method"] == "FB").all() and (fb["chapter"] == 3).all()
    row = thesis_reported(chapter=3, artefact="table:chapter/dvcfb-exposition", method="VC-FB")
    assert row["value"].tolist() == [148]


def test_reference_csv_is_package_data_and_what_the_loader_reads():
    """The CSV ships inside the package (pyproject package-data), so an installed
    thesislib has it without any folder beside the checkout; the loader reads exactly it."""
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]["thesislib"]
    assert "reference/*.csv" in data
    shipped = resources.files("thesislib.reference").joinpath("thesis_reported.csv")
    assert shipped.is_file()
    with shipped.open() as fh:
        pd.testing.assert_frame_equal(thesis_reported(), pd.read_csv(fh))


@pytest.mark.parametrize("setting, method, metric, value", [
    # numbers quoted in the thesis's Chapter 5 text (and the issue/README): an edit of the
    # CSV that loses or changes them fails here
    ("Mixed-Use", "PEARL", "emissions_tCO2", 46.67),
    ("Mixed-Use", "RBC", "emissions_tCO2", 68.09),
    ("Mixed-Use", "PEARL", "temperature_infractions_pct", 0.55),
    ("Mixed-Use", "RBC", "temperature_infractions_pct", 2.47),
    ("Mixed-Use", "PEARL", "latency_s_per_action", 0.87),
])
def test_anchor_numbers_of_the_thesis(setting, method, metric, value):
    row = thesis_reported(chapter=5, artefact="table:chapter5/results", setting=setting, method=method,
                          metric=metric)
    assert row["value"].tolist() == [value]


def test_no_duplicate_or_empty_rows():
    df = thesis_reported()
    key = ["chapter", "artefact", "setting", "method", "metric"]
    assert not df.duplicated(key).any(), df[df.duplicated(key, keep=False)].sort_values(key)
    assert df["value"].notna().all()
    assert set(df["approx"].unique()) <= {0, 1}


@pytest.mark.skipif(not SHARED.exists(), reason=f"no shared reference copy at {SHARED} to compare with")
def test_shipped_copy_matches_shared_reference():
    pd.testing.assert_frame_equal(thesis_reported(), pd.read_csv(SHARED))
