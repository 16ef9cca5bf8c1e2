import os
import sys
from pathlib import Path

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

# tests/fixtures (the toy run functions and the ring MDP) is importable as ``fixtures`` here
# and in the processes the tests start: pool workers, ``python -m``, notebook kernels.
_TESTS = str(Path(__file__).resolve().parent)
if _TESTS not in sys.path:
    sys.path.insert(0, _TESTS)
os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (_TESTS, os.environ.get("PYTHONPATH")) if p)


@pytest.fixture(autouse=True)
def _isolated_results(tmp_path, monkeypatch):
    """Every test gets its own results root, never the user's ./results."""
    monkeypatch.setenv("THESISLIB_RESULTS", str(tmp_path / "results"))
    yield
