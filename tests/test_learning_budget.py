"""benchmarks/bench_learning_budget.py: the study's rules on curves made here, and the
whole study end to end at a toy size (data the package's own code writes), resumed."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fixtures.scripts import benchmark_script


MAZE = ["point_mass_maze_reach_top_left", "point_mass_maze_reach_top_right", "point_mass_maze_reach_bottom_left",
        "point_mass_maze_reach_bottom_right"]


def _curve(steps, scores, tasks=MAZE):
    return {"eval_steps": steps, "scores": np.asarray(scores, float).tolist(), "tasks": tasks,
            "updates": steps[-1]}


def test_rules_find_the_first_budget_of_each_finding():
    lb = benchmark_script("bench_learning_budget")
    seeds, t = 3, 4
    zero = np.zeros((seeds, t))
    # (b): at 20k two seeds reach the bottom-left goal (>= 100); at 10k only one does
    s1 = zero.copy()
    s1[0, 2] = 500
    s2 = s1.copy()
    s2[1, 2] = 120
    fb = _curve([10_000, 20_000], [s1, s2])
    # (c): VC-FB far above FB at the second evaluation only
    vc = _curve([10_000, 20_000], [s1, s2 + 900])
    walker_tasks = ["walker_stand", "walker_walk", "walker_run", "walker_flip"]
    low, high = np.full((seeds, t), 10.0), np.full((seeds, t), 500.0)
    fbw = _curve([10_000, 20_000], [low, high], walker_tasks)
    mcw = _curve([10_000, 20_000], [high, low], walker_tasks)  # passes at 10k only
    curves = {("cfg", "maze_rnd", "fb"): fb, ("cfg", "maze_rnd", "vcfb"): vc, ("cfg", "walker_rnd", "fb"): fbw,
              ("cfg", "walker_rnd", "mcfb"): mcw}
    base = {"random": np.full((seeds, t), 50.0), "zero": np.full((seeds, t), 20.0)}
    f = lb.findings(curves, base)["cfg"]
    assert f["b_far_goal_by_2_of_3_seeds.maze_rnd.fb"] == 20_000
    assert f["c_vcfb_fb_separate_on_maze_rnd"] == 20_000
    assert f["a_fb_beats_sanity_on_walker"] == 20_000  # 10 < 50 at 10k; 500 beats both at 20k
    assert f["a_beats_sanity_on_walker.mcfb"] == 10_000
    ev = f["a_evidence_step_P_random_P_zero.mcfb"]
    assert [e[0] for e in ev] == [10_000, 20_000] and ev[0][2] > 0.5 and ev[1][3] < 0.5  # CI low / high
    never = lb.findings({("cfg", "maze_rnd", "fb"): _curve([10_000], [s1])}, None)["cfg"]
    assert never["b_far_goal_by_2_of_3_seeds.maze_rnd.fb"] is None


def test_study_runs_end_to_end_and_resumes(tmp_path, capsys):
    lb = benchmark_script("bench_learning_budget")
    out, work = tmp_path / "out", tmp_path / "work"
    argv = ["--configs", "tiny", "--datasets", "maze_uniform", "--workers", "1", "--max-updates", "20",
            "--eval-every", "10", "--max-episode-steps", "20", "--uniform-episodes", "8", "--core-hours", "1",
            "--out", str(out), "--work", str(work)]
    assert lb.main(argv) == 0
    first = json.loads((out / "tiny-maze_uniform-fb.json").read_text())
    assert first["eval_steps"] == [10, 20] and first["complete"]
    assert np.asarray(first["scores"]).shape == (2, 3, 4)
    summary = json.loads((out / "summary.json").read_text())
    assert "b_far_goal_by_2_of_3_seeds.maze_uniform.vcfb" in summary["findings"]["tiny"]
    assert (out / "curves.png").stat().st_size > 0
    # a second call finds every run complete in its checkpoint: same curves, nothing retrained
    assert lb.main(argv) == 0
    again = json.loads((out / "tiny-maze_uniform-fb.json").read_text())
    assert again["scores"] == first["scores"] and again["eval_steps"] == first["eval_steps"]


def test_study_says_what_it_needs_without_data(tmp_path, capsys):
    lb = benchmark_script("bench_learning_budget")
    assert lb.main(["--datasets", "maze_rnd", "--root", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "point_mass_maze/rnd/buffer" in capsys.readouterr().err
