from pathlib import Path

import pandas as pd

from thesislib.reference import COLUMNS, thesis_reported

SHARED = Path(__file__).resolve().parents[2] / "shared" / "reference" / "thesis_reported.csv"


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


def test_shipped_copy_matches_shared_reference():
    if SHARED.exists():
        pd.testing.assert_frame_equal(thesis_reported(), pd.read_csv(SHARED))
