"""benchmarks/estimate_long.py: the `long` preset's time from `default`'s recorded runs."""

from __future__ import annotations

import importlib.util
import json
import os
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.fixture(scope="module")
def est():
    sys.path.insert(0, str(BENCH))
    spec = importlib.util.spec_from_file_location("estimate_long", BENCH / "estimate_long.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _run(root: Path, kind: str, key: str, code: str, domain: str, steps: int, wall: float, mtime: float):
    d = root / kind / key
    d.mkdir(parents=True)
    (d / "config.json").write_text(json.dumps({"config": {"run": {"domain": domain, "steps": steps}}}))
    (d / "result.json").write_text(json.dumps({"code": code, "wall_time_s": wall}))
    os.utime(d / "result.json", (mtime, mtime))


def test_walker_runs_scale_by_the_updates_and_old_code_is_ignored(est, tmp_path, capsys):
    kind = est.TRAINING_RUNS[3]
    _run(tmp_path, kind, "a", "new", "walker", 8_000, 100.0, 2e9)
    _run(tmp_path, kind, "b", "new", "point_mass_maze", 8_000, 300.0, 2e9)
    _run(tmp_path, kind, "c", "old", "walker", 8_000, 9_999.0, 1e9)  # a stale entry of older code
    runs = est.latest_runs(tmp_path / kind)
    assert sorted(r["wall_time_s"] for r in runs) == [100.0, 300.0]
    before, after, ratio = est.compute_ratio(runs, steps_from=8_000, steps_to=30_000)
    assert (before, after) == (400.0, 100.0 * 30_000 / 8_000 + 300.0)
    assert est.main(["--results", str(tmp_path), "--wall-min", "3=60", "5=10", "2=8"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["chapters"]["3"]["long_min"] == pytest.approx(60 * ratio, abs=0.05)
    assert out["chapters"]["5"]["ratio"] == pytest.approx(est.LONG_BUILDING_RUNS / est.DEFAULT_BUILDING_RUNS)
    assert out["chapters"]["2"]["long_min"] == 8


def test_without_default_runs_it_says_what_to_do(est, tmp_path):
    (tmp_path / est.TRAINING_RUNS[4]).mkdir(parents=True)
    with pytest.raises(SystemExit, match="regenerate the chapter at `default` first"):
        est.main(["--results", str(tmp_path), "--wall-min", "4=60"])
