"""benchmarks/gpu_curves.py, the thesis-size GPU learning curves, run at toy sizes on CPU:
the same code path (training to a budget, per-task evaluations, the timed segment, the
`full` GPU-hours estimate, JSON and PNG) on a maze set the package's own code writes."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from thesislib.data.uniform_maze import collect_uniform_maze

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "gpu_curves.py"


def _script():
    spec = importlib.util.spec_from_file_location("gpu_curves", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def maze_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("exorl")
    collect_uniform_maze(root, episodes=6, steps=40)
    return root


def test_gpu_curves_runs_end_to_end_at_tiny_size(maze_root, tmp_path):
    out = tmp_path / "out"
    rc = _script().main(["--root", str(maze_root), "--algo", "uniform", "--size", "tiny", "--engine", "eager",
                         "--seeds", "2", "--max-updates", "30", "--eval-every", "10", "--eval-episodes", "1",
                         "--segment", "10", "--max-episode-steps", "20", "--budget-s", "600", "--out", str(out)])
    assert rc == 0
    res = json.loads((out / "gpu_curves.json").read_text())
    assert (out / "gpu_curves.png").stat().st_size > 0
    assert [r["method"] for r in res["results"]] == ["fb", "vcfb"]
    for r in res["results"]:
        assert r["eval_steps"] == [10, 20, 30] and r["updates"] == 30
        assert np.asarray(r["scores"]).shape == (3, 2, 4)  # evaluations x seeds x the maze's 4 goals
        assert r["ms_per_update"] > 0
    est = res["full_estimate"]
    assert est["learning_steps"] == 1_000_000
    assert set(est["runs"]) == {"fb", "vcfb", "mcfb", "dvcfb"} and est["gpu_hours_timed_methods"] > 0
    assert res["config"]["d"] == 8  # the maze's d of the tiny size (d_maze)


def test_gpu_curves_says_what_it_needs_without_data(tmp_path, capsys):
    assert _script().main(["--root", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "point_mass_maze/rnd/buffer" in capsys.readouterr().err
