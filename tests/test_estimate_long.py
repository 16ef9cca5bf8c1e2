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
    _ch05_runs(est, tmp_path)
    assert est.main(["--results", str(tmp_path), "--wall-min", "3=60", "5=10", "2=8"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["chapters"]["3"]["long_min"] == pytest.approx(60 * ratio, abs=0.05)
    assert out["chapters"]["5"]["ratio"] == pytest.approx(est.chapter5_ratio(tmp_path)[2], abs=5e-4)
    assert out["chapters"]["2"]["long_min"] == 8


def _ch05_runs(est, root: Path, per_day: float = 10.0, sysid: float = 60.0) -> int:
    """One default-length run of every (controller, building) at ``per_day`` s a day; returns their number."""
    from thesislib.presets import get_preset

    b = get_preset("default").buildings
    keys = [(c, bld) for c in (*b.controllers, "oracle") for bld in b.buildings]
    for i, (c, bld) in enumerate(keys):
        d = root / est.CH5_RUNS / f"r{i}"
        d.mkdir(parents=True)
        (d / "config.json").write_text(json.dumps({"config": {"controller": c, "building": bld,
                                                              "days": b.simulated_days}}))
        (d / "result.json").write_text(json.dumps({"code": "x", "wall_time_s": per_day * b.simulated_days}))
    for name, hours, wall in (("s0", b.system_id_hours, sysid), ("s_other", (0, 1), 9_999.0)):
        d = root / est.CH5_SYSID / name
        d.mkdir(parents=True)
        (d / "config.json").write_text(json.dumps({"config": {"strategy": "max_variance", "hours": list(hours)}}))
        (d / "result.json").write_text(json.dumps({"code": "y", "wall_time_s": wall}))
    return len(keys)


def test_chapter5_scales_each_controllers_cost_per_day_to_longs_grid(est, tmp_path):
    from thesislib.experiments import ch05
    from thesislib.presets import get_preset

    _ch05_runs(est, tmp_path)
    d, long = get_preset("default").buildings, get_preset("long").buildings
    before, after, ratio, basis = est.chapter5_ratio(tmp_path)
    runs_default = len(ch05.build_grid(d, d.buildings, d.decomposition_building).building)
    long_grid = ch05.build_grid(long, long.buildings, long.decomposition_building).building
    planning = sum(s.config.controller in ("pearl", *est.DECOMPOSITION_VARIANTS) for s in long_grid)
    # long plans with twice default's particles: PEARL's runs and the system-ID curves cost twice as much
    ps = long.pearl.particles / d.pearl.particles
    assert est.PARTICLE_SCALE == ps == 2.0 and f"x {ps:.3g} for long's particles" in basis
    scale = (max(long.system_id_hours) / max(d.system_id_hours)) * (long.system_id_runs / d.system_id_runs) * ps
    # both grids at 10 s a simulated day; only the system-ID runs of default's curve count (not "s_other")
    assert before == pytest.approx(runs_default * 10.0 * d.simulated_days + 60.0)
    assert after == pytest.approx(((len(long_grid) - planning) + planning * ps) * 10.0 * long.simulated_days
                                  + 60.0 * scale)
    runs_long = len(long_grid)
    assert ratio == pytest.approx(after / before) and f"{runs_long} building runs" in basis
    # a recorded run of long's own length wins over the scaled default one
    r = tmp_path / est.CH5_RUNS / "r_long"
    r.mkdir()
    (r / "config.json").write_text(json.dumps({"config": {"controller": "pearl", "building": "offices",
                                                          "days": long.simulated_days}}))
    (r / "result.json").write_text(json.dumps({"code": "x", "wall_time_s": 5.0 * long.simulated_days}))
    pearl_offices = sum(s.config.building == "offices" and s.config.controller in ("pearl", *est.DECOMPOSITION_VARIANTS)
                        for s in long_grid)
    assert est.chapter5_ratio(tmp_path)[1] == pytest.approx(after - pearl_offices * (10.0 * ps - 5.0)
                                                            * long.simulated_days)


def test_chapter5_without_its_runs_says_what_to_do(est, tmp_path):
    (tmp_path / est.CH5_RUNS).mkdir(parents=True)
    with pytest.raises(SystemExit, match="no finished runs under"):
        est.chapter5_ratio(tmp_path)
    _ch05_runs(est, tmp_path)
    for f in (tmp_path / est.CH5_RUNS).glob("*/config.json"):  # runs of another length only
        f.write_text(f.read_text().replace('"days": 4', '"days": 3'))
    with pytest.raises(SystemExit, match="no Chapter 5 runs of 4 days"):
        est.chapter5_ratio(tmp_path)


def test_chapter5_names_a_controller_without_a_recorded_run(est, tmp_path):
    _ch05_runs(est, tmp_path)
    for f in (tmp_path / est.CH5_RUNS).glob("*/config.json"):
        if '"controller": "oracle", "building": "offices"' in f.read_text():
            f.write_text(f.read_text().replace('"controller": "oracle"', '"controller": "nobody"'))
    with pytest.raises(SystemExit, match="no recorded Chapter 5 run of oracle in offices"):
        est.chapter5_ratio(tmp_path)


def test_without_default_runs_it_says_what_to_do(est, tmp_path):
    (tmp_path / est.TRAINING_RUNS[4]).mkdir(parents=True)
    with pytest.raises(SystemExit, match="regenerate the chapter at `default` first"):
        est.main(["--results", str(tmp_path), "--wall-min", "4=60"])
