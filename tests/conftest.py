import os

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(autouse=True)
def _isolated_results(tmp_path, monkeypatch):
    """Every test gets its own results root, never the user's ./results."""
    monkeypatch.setenv("THESISLIB_RESULTS", str(tmp_path / "results"))
    yield
