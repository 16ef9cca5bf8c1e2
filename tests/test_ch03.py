"""Chapter 3's experiment layer: data filters, the run grid, aggregates and verdict rules,
sanity baselines, and the notebook at the smoke preset."""

import dataclasses
import json
import math

import numpy as np
import pandas as pd
import pytest

from thesislib import regenerate as RG
from thesislib.data.dataset import DatasetError, OfflineDataset, keep_transitions
from thesislib.experiments import ch03 as X
from thesislib.presets import get_preset
from thesislib.report import Report


def _dataset(actions: np.ndarray, positions: np.ndarray | None = None) -> OfflineDataset:
    """One episode whose transition t has action ``actions[t]`` (row 0 a dummy)."""
    T = len(actions)
    obs = np.zeros((T + 1, 4), np.float32) if positions is None else np.c_[positions, np.zeros((T + 1, 2))]
    return OfflineDataset(observation=obs, action=np.vstack([np.zeros((1, 2)), actions]),
                          physics=np.zeros((T + 1, 4)), discount=np.ones(T + 1), episode_start=np.array([0]),
                          name="toy")


# ------------------------------------------------------------------------------ data
def test_no_left_filter_removes_exactly_the_left_actions():
    rng = np.random.default_rng(0)
    a = rng.uniform(-1, 1, size=(500, 2)).astype(np.float32)
    data = _dataset(a)
    kept = keep_transitions(data, "no_left")
    assert len(kept) == int((a[:, 0] >= 0).sum())
    assert (kept.action[kept.transitions, 0] >= 0).all()
    # sampled batches never contain a left action; episodes (observations) are untouched
    batch = kept.sample(256, np.random.default_rng(1))
    assert (batch.action[:, 0] >= 0).all()
    assert kept.observation is data.observation


def test_the_didactic_set_is_sub_sampled_then_filtered(tmp_path, monkeypatch):
    """The reference's order: a 100k sample of RND, then no left actions (about half kept)."""
    from thesislib import training
    from thesislib.data import exorl

    rng = np.random.default_rng(0)
    data = _dataset(rng.uniform(-1, 1, size=(400, 2)).astype(np.float32))
    monkeypatch.setattr(exorl, "load", lambda *a, **k: data)
    run = training.TrainRun("fb", "point_mass_maze", "rnd", None, transitions=200, keep="no_left")
    got = training.load_run_dataset(run)
    want = keep_transitions(data.subsample(200, seed=42), "no_left")
    assert np.array_equal(got.transitions, want.transitions) and 60 < len(got) < 140


def test_unknown_or_empty_filter_is_a_clear_error():
    data = _dataset(-np.ones((10, 2), np.float32))
    with pytest.raises(DatasetError, match="unknown transition filter 'no_up'.*no_left"):
        keep_transitions(data, "no_up")
    with pytest.raises(DatasetError, match="removes every transition"):
        keep_transitions(data, "no_left")


def test_rooms_reached_and_mean_action_field():
    pos = np.array([[-0.2, 0.2], [0.2, 0.2], [-0.01, -0.2], [0.2, -0.01]])
    # the third and fourth points sit in doorways, not inside a room
    assert X.rooms_reached(pos) == ["top_left", "top_right"]
    # every transition from the left half pushes right (+x), from the right half up (+y)
    positions = np.array([[-0.2, 0.0]] * 3 + [[0.2, 0.0]] * 3 + [[0.2, 0.0]], np.float32)
    actions = np.array([[1, 0], [0.5, 0], [0, 0], [0, 1], [0, 0.5], [0, 0]], np.float32)
    field = X.mean_action_field(_dataset(actions, positions), bins=2)
    # transition t starts at position t (its observation row t); y = 0 falls in the upper bin
    assert field["count"][0, 1] == 3 and field["count"][1, 1] == 3 and field["count"][:, 0].sum() == 0
    assert field["u"][0, 1] == pytest.approx(0.5) and field["v"][0, 1] == pytest.approx(0.0)
    assert field["u"][1, 1] == pytest.approx(0.0) and field["v"][1, 1] == pytest.approx(0.5)
    assert np.isnan(field["u"][0, 0])  # never visited: no arrow


# ------------------------------------------------------------------------ aggregates
def _scores(methods: dict[str, float], seeds=5, tasks=4, noise=1.0, seed=0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows = []
    for m, level in methods.items():
        for s in range(seeds):
            for t in range(tasks):
                rows.append({"method": m, "domain": "walker", "dataset": "rnd", "size": 100, "seed": s,
                             "task": f"t{t}", "score": level + 10 * t + noise * rng.normal()})
    return pd.DataFrame(rows)


def test_compare_and_verdict_rules():
    df = _scores({"vcfb": 600.0, "fb": 300.0, "twin": 300.0})
    assert X.better(X.compare(df, "vcfb", "fb"))
    assert not X.better(X.compare(df, "fb", "vcfb"))
    poi = X.compare(df, "twin", "fb")
    assert X.similar(poi) and not X.better(poi)


def test_iqm_table_matches_the_closed_form_and_normalises():
    df = _scores({"cql": 200.0, "fb": 400.0}, noise=0.0)
    t = X.iqm_table(df, ["fb", "cql"]).set_index("method")
    # no noise: the IQM of {level + 0, 10, 20, 30} x 5 seeds is level + 15
    assert t.loc["fb", "IQM"] == pytest.approx(415.0)
    assert t.loc["cql", "IQM"] == pytest.approx(215.0)
    norm = X.normalised(t.reset_index(), "cql").set_index("method")
    assert norm.loc["cql", "IQM"] == pytest.approx(1.0)
    assert norm.loc["fb", "IQM"] == pytest.approx(415 / 215)
    assert X.normalisable(t.reset_index(), "cql")
    with pytest.raises(ValueError, match="cql has IQM 0 in this table, below the floor"):
        X.normalised(X.iqm_table(_scores({"cql": 0.0}, tasks=1, noise=0.0), ["cql"]), "cql")
    # a positive but tiny IQM (the default run's 1e-208) is noise: not divided by
    tiny = X.iqm_table(_scores({"cql": 1e-6, "fb": 5.0}, tasks=1, noise=0.0), ["fb", "cql"])
    assert not X.normalisable(tiny, "cql")
    with pytest.raises(ValueError, match="below the floor 10"):
        X.normalised(tiny, "cql")
    with pytest.raises(ValueError, match="cql has no row"):
        X.normalised(tiny[tiny["method"] == "fb"], "cql")
    # the "x times FB" ratios use the same floor: a collapsed denominator gives None
    assert X.iqm_ratio(t.reset_index(), "fb", "cql") == pytest.approx(415 / 215)
    assert X.iqm_ratio(tiny, "fb", "cql") is None
    assert X.iqm_ratio(tiny, "cql", "fb") is None  # FB's IQM, 5, is below the floor of 10 too
    assert X.iqm_ratio(tiny, "cql", "fb", floor=1.0) == pytest.approx(1e-6 / 5.0)
    assert X.iqm_ratio(tiny, "fb", "cql", floor=1e-7) == pytest.approx(5.0 / 1e-6)


def test_aggregates_only_use_settings_every_method_ran():
    a = _scores({"fb": 100.0, "cql": 100.0}, noise=0.0)
    extra = _scores({"fb": 900.0}, noise=0.0).assign(domain="jaco")
    t = X.iqm_table(pd.concat([a, extra]), ["fb", "cql"]).set_index("method")
    assert t.loc["fb", "IQM"] == pytest.approx(t.loc["cql", "IQM"])


def test_sanity_table_flags_a_method_that_does_not_beat_random():
    df = _scores({"fb": 500.0, "vcfb": 5.0}, noise=1.0)
    sanity = _scores({"random actions": 10.0}, noise=1.0, seed=1).assign(dataset="none", size=None)
    t = X.sanity_table(df, sanity, ["fb", "vcfb"])
    assert bool(t.loc[("walker", "FB", "random actions"), "beats"])
    assert not bool(t.loc[("walker", "VC-FB", "random actions"), "beats"])


def test_sanity_table_per_dataset_and_the_gate_on_claims(tmp_path):
    """A method that beats random on one dataset but not on another passes the pooled
    per-domain check yet fails the per-(domain, dataset) one, and the gate sees it."""
    good = _scores({"fb": 500.0}, noise=1.0)
    poor = _scores({"fb": 5.0}, noise=1.0, seed=2).assign(dataset="random")
    df = pd.concat([good, poor, _scores({"cql": 500.0}, noise=1.0, seed=3)])
    random_ = _scores({"random actions": 10.0}, noise=1.0, seed=1).assign(dataset="none", size=None)
    sanity = pd.concat([random_, random_.assign(method="zero actions")])
    t = X.sanity_table(df, sanity, ["fb", "cql"], per_dataset=True)
    assert t.index.names == ["domain", "dataset", "method", "baseline"]
    assert bool(t.loc[("walker", "rnd", "FB", "random actions"), "beats"])
    assert not bool(t.loc[("walker", "random", "FB", "random actions"), "beats"])
    assert X.sanity_failures(df, sanity, ["cql"]) == []
    assert X.sanity_failures(df, sanity, ["fb", "cql", "vcfb"]) == ["FB", "VC-FB"]  # no rows fails too
    # sizes are settings of their own: a method that fails at one size fails the gate
    sized = pd.concat([good, _scores({"fb": 5.0}, noise=1.0, seed=4).assign(size=10)])
    assert X.sanity_failures(sized, sanity, ["fb"]) == ["FB"]
    assert X.sanity_failures(good, sanity, ["fb"]) == []

    report = Report(tmp_path, chapter=3, preset="smoke")
    assert not X.claim(report, "x", True, "FB > CQL", "P 0.9", rule="CI above 1/2",
                       broken=X.sanity_failures(df, sanity, ["fb", "cql"]))
    verdict = report.claims["x"]
    assert verdict["state"] == "not decided"
    assert "would hold by the comparison alone" in verdict["evidence"] and "for FB" in verdict["evidence"]


def test_returns_in_the_tolerance_tail_are_ties_not_wins():
    """The default run's maze returns (1e-17 vs a random policy's 1e-100) must not count
    as a method beating random: scores are rounded to SCORE_RESOLUTION first."""
    from types import SimpleNamespace
    assert X.resolved(1e-17) == 0.0 and X.resolved(0.004) == 0.0 and X.resolved(12.346) == pytest.approx(12.35)
    seeds, tasks = [0, 1, 2], ["reach_top_left", "reach_top_right"]
    res = {"best_scores": np.full((3, 2), 1e-17), "scores": np.full((1, 3, 2), 1e-17), "eval_steps": [10],
           "seeds": seeds, "tasks": tasks}
    grid = SimpleNamespace(runs={"main": [("fb", "point_mass_maze", "rnd", 100_000, "run")]})
    df = X.scores_frame(grid, {"run": res}, "main")
    assert (df["score"] == 0.0).all() and (X.curves_frame(grid, {"run": res}, "main")["score"] == 0.0).all()
    sanity = pd.DataFrame([{"method": "random actions", "domain": "point_mass_maze", "dataset": "none", "size": None,
                            "seed": s, "task": t, "score": float(X.resolved(1e-100))} for s in seeds for t in tasks])
    t = X.sanity_table(df, sanity, ["fb"])
    assert t.loc[("point_mass_maze", "FB", "random actions"), "P(method > baseline)"] == pytest.approx(0.5)
    assert not bool(t.loc[("point_mass_maze", "FB", "random actions"), "beats"])


def test_poi_text_and_thesis_value():
    assert X.poi_text((0.5, 0.25, 0.755)) == "P = 0.50 [0.25, 0.76]"
    thesis = pd.DataFrame([{"artefact": "fig:a", "setting": "s", "method": "FB", "metric": "iqm_score", "value": 12.5},
                           {"artefact": "fig:a", "setting": "s", "method": "FB", "metric": "ratio", "value": 2.0}])
    assert X.thesis_value(thesis, "fig:a", "s", "FB") == 12.5
    assert X.thesis_value(thesis, "fig:a", "s", "FB", "ratio") == 2.0
    assert X.thesis_value(thesis, "fig:a", "s", "VC-FB") is None


def test_size_gap_holds_only_when_the_advantage_shrinks():
    small = _scores({"vcfb": 600.0, "mcfb": 600.0, "fb": 300.0}).assign(size=1000)
    large_same = _scores({"vcfb": 300.0, "mcfb": 300.0, "fb": 300.0}, seed=1).assign(size=5000)
    shrinks, parts = X.size_gap(pd.concat([small, large_same]), ["fb", "vcfb", "mcfb"])
    assert shrinks and len(parts) == 2
    assert parts[0].startswith("VC-FB: 1,000 P = 1.00 [1.00, 1.00], 5,000 P = ")
    large_better = _scores({"vcfb": 600.0, "mcfb": 300.0, "fb": 300.0}, seed=1).assign(size=5000)
    shrinks, _ = X.size_gap(pd.concat([small, large_better]), ["fb", "vcfb", "mcfb"])
    assert not shrinks  # VC-FB's advantage did not shrink


def test_coverage_sets_and_table(monkeypatch):
    def positions(src, transitions=None, seed=42):
        return np.array([[-0.2, 0.2], [0.2, 0.2]]) if transitions is None else np.array([[-0.2, 0.2]])

    monkeypatch.setattr(X, "maze_positions", positions)
    src = X.DataSource(domain=X.MAZE, algo="rnd", root="/nowhere", tag="exorl", transitions=2_000, collected=False)
    cover = X.coverage_sets({(X.MAZE, "rnd"): src, ("walker", "rnd"): src}, transitions=1_000)
    assert list(cover) == ["RND base (2,000)", "RND 1,000"]
    assert list(X.coverage_sets({(X.MAZE, "rnd"): src}, transitions=2_000)) == ["RND base (2,000)"]
    table = X.coverage_table(cover)
    assert table.loc["RND base (2,000)", "rooms reached"] == "top_left, top_right"
    assert table.loc["RND 1,000", "rooms"] == 1
    assert table.loc["RND 1,000", "cells visited (30x30)"] == pytest.approx(1 / 900)
    # one state per dataset row: all of it in the most-visited cell(s)
    assert table["share in the 10 most-visited cells (100x100)"].tolist() == [1.0, 1.0]


def test_didactic_table_counts_the_seeds_that_reach_each_goal():
    from thesislib.envs.tasks import MAZE_GOALS

    goal = np.array(MAZE_GOALS["reach_top_right"])
    task = "point_mass_maze_reach_top_right"
    did = {"fb": {"paths": {task: [[[0.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], goal]]}, "path_returns": {task: [1.0, 3.0]}},
           "vcfb": {"paths": {task: [[goal], [goal]]}, "path_returns": {task: [5.0, 7.0]}}}
    table = X.didactic_table(did, [task])
    assert table.loc[("FB", "top_right"), "seeds reaching the goal"] == 1
    assert table.loc[("VC-FB", "top_right"), "seeds reaching the goal"] == 2
    assert table.loc[("FB", "top_right"), "best return"] == 3.0
    assert table.loc[("VC-FB", "top_right"), "mean return"] == 6.0
    assert list(table.columns) == ["best return", "mean return", "seeds reaching the goal", "seeds"]


def test_sanity_run_scores_random_and_zero_actions(tmp_path):
    from thesislib.experiments.ch03_runs import SanityRun, sanity_run
    from thesislib.results import RunStore

    store = RunStore(tmp_path)
    res = store.run(sanity_run, SanityRun("point_mass_maze", "zero", seeds=(0, 1), episodes=2, max_episode_steps=20))
    assert np.asarray(res["scores"]).shape == (2, 4)
    # zero actions from the top-left room never reach the other rooms' goals in 20 steps
    tasks = res["tasks"]
    far = [j for j, t in enumerate(tasks) if not t.endswith("top_left")]
    assert np.all(np.asarray(res["scores"])[:, far] == 0)
    with pytest.raises(ValueError, match="unknown sanity policy"):
        store.run(sanity_run, SanityRun("point_mass_maze", "greedy"))


def test_a_sanity_baseline_gets_as_many_chances_as_a_learnt_run(tmp_path):
    """evaluations = k: the best of k rounds by the learnt runs' rule, never below one round's score."""
    from thesislib.evaluation import learning_curve
    from thesislib.experiments.ch03_runs import SanityRun, sanity_run
    from thesislib.results import RunStore

    store = RunStore(tmp_path)
    one = store.run(sanity_run, SanityRun("point_mass_maze", "random", seeds=(0, 1), episodes=2,
                                          max_episode_steps=60))
    best = store.run(sanity_run, SanityRun("point_mass_maze", "random", seeds=(0, 1), episodes=2,
                                           max_episode_steps=60, evaluations=4))
    iqm = lambda r: float(learning_curve(np.asarray(r["scores"])[None])[0])  # noqa: E731
    assert np.asarray(best["scores"]).shape == (2, 4) and iqm(best) >= iqm(one)
    with pytest.raises(ValueError, match="evaluations must be >= 1"):
        store.run(sanity_run, SanityRun("point_mass_maze", "zero", evaluations=0))


# ------------------------------------------------------------------------------ grid
def _sources(preset):
    return {p: X.DataSource(*p, root="/nowhere", tag="test", transitions=3_000, collected=True)
            for p in X.needed_pairs(preset)}


def test_grid_shares_identical_runs_and_splits_single_task_baselines():
    preset = get_preset("smoke")
    grid = X.build_grid(preset, _sources(preset))
    unique = grid.unique()
    total = sum(len(v) for v in grid.runs.values())
    assert len(unique) < total  # e.g. FB on the 2,000-transition RND maze set: main, size, overestimate
    main = grid.runs["main"]
    cql = [run for m, d, a, n, run in main if m == "cql"]
    assert sorted(r.tasks[0] for r in cql) == sorted(f"point_mass_maze_{t}" for t in
                                                      ("reach_top_left", "reach_top_right", "reach_bottom_left",
                                                       "reach_bottom_right"))
    # a size at or above the collection trains on all of it, under the same key as "full"
    full = {run for *_, run in grid.runs["full"]}
    assert all(run.transitions is None for run in full)
    assert all(n == 3_000 for *_, n, _ in grid.runs["full"])


def test_sensitivity_sweeps_change_one_hyperparameter():
    preset = get_preset("smoke")
    grid = X.build_grid(preset, _sources(preset))
    assert [(d, a) for _, d, a, _, _ in grid.runs["tau"]] == list(preset.conservative.sweep_settings)
    for m, d, a, n, run in grid.runs["tau"]:
        [(_, _, _, _, base)] = [r for r in grid.runs["main"] if r[0] == m and r[2] == a and r[1] == d]
        assert run.config.conservative_budget == 5.0 != base.config.conservative_budget
        assert dataclasses.replace(run, config=base.config) == base
    assert [samples.config.ood_action_samples for *_, samples in grid.runs["samples"]] == [2, 2]


def test_sweeps_cover_the_thesis_grid_at_full_and_one_panel_per_setting():
    """The thesis's sweep figures: walker and the maze x RND and RANDOM, a panel each, FB's
    main-grid score on the same data drawn in each."""
    full = get_preset("full").conservative
    assert set(full.sweep_settings) == {(d, a) for d in ("walker", "point_mass_maze") for a in ("rnd", "random")}
    assert set(full.sweep_settings) <= set(X.needed_pairs(get_preset("full")))
    preset = get_preset("smoke")
    grid = X.build_grid(preset, _sources(preset))
    results = {}
    for _, d, _, _, run in grid.runs["tau"] + grid.runs["samples"] + grid.runs["main"]:
        score = 100.0 if d == "walker" else 300.0
        results[run] = {"seeds": [0], "tasks": list(run.tasks), "best_scores": [[score] * len(run.tasks)]}
    tables = X.sensitivity_tables(grid, results)
    assert set(tables) == {f"{q} · {d}" for q in ("budget τ", "samples N")
                           for d in ("point_mass_maze RND", "walker RND")}
    assert (tables["budget τ · walker RND"]["IQM"] == 100.0).all()
    assert (tables["budget τ · point_mass_maze RND"]["IQM"] == 300.0).all()
    ref = X.sensitivity_reference(grid, results)
    assert ref["budget τ · walker RND"]["fb"]["mean"] == 100.0
    assert ref["samples N · point_mass_maze RND"]["fb"]["mean"] == 300.0
    from thesislib.experiments import ch03_figures as FIG

    fig = FIG.sensitivity_figure(tables, None, ref)
    lines = {ax.get_xlabel(): [ln.get_ydata()[0] for ln in ax.get_lines() if ln.get_linestyle() == "--"]
             for ax in fig.axes}
    assert lines["budget τ · walker RND"] == [100.0] and lines["budget τ · point_mass_maze RND"] == [300.0]


def test_best_step_rules_show_where_the_reference_picks_another_step():
    """Steps x seeds x tasks: step 0 has the higher all-task IQM (three good tasks), step 1
    the higher mean (one huge task); the thesis's rule picks 0, the reference's 1."""
    from thesislib.evaluation import best_step, reference_best_step

    scores = np.array([[[500, 500, 500, 0]], [[2000, 100, 100, 100]]], float)
    assert best_step(scores) == 0 and reference_best_step(scores) == 1
    preset = get_preset("smoke")
    grid = X.build_grid(preset, _sources(preset))
    rows = grid.runs["main"][:2]
    results = {}
    for i, (*_, run) in enumerate(rows):
        k = len(run.tasks)
        same = np.full((2, 1, k), 10.0)
        differs = np.zeros((2, 1, k))
        differs[0, 0, : k - 1], differs[1, 0, 0] = 500.0, 3000.0
        results[run] = {"scores": differs if i == 0 else same, "eval_steps": [10, 20]}
    table = X.best_step_rules(X.Grid({"main": rows}), results)
    assert len(table) == 1 and table.iloc[0]["method"] == rows[0][0]
    assert (table.iloc[0]["thesis step"], table.iloc[0]["reference step"]) == (10, 20)
    assert table.iloc[0]["mean at reference step"] > table.iloc[0]["mean at thesis step"]
    with pytest.raises(ValueError, match="steps x seeds x tasks"):
        reference_best_step(np.zeros((2, 3)))


def test_best_step_rules_read_the_scores_the_run_chose_from():
    """Scores below the rounding resolution still order the steps for the run's own
    choice: the table names the step the run stored, not the first of the rounded ties."""
    preset = get_preset("smoke")
    grid = X.build_grid(preset, _sources(preset))
    rows = grid.runs["main"][:1]
    (*_, run), = rows
    k = len(run.tasks)
    scores = np.zeros((3, 2, k))
    scores[1] += 0.004  # a raw all-task IQM above step 0's, rounded away to 0
    scores[2, :, 0] = 400.0  # the largest mean, one task: the reference's step; IQM 0
    results = {run: {"scores": scores, "eval_steps": [10, 20, 30], "best_step": 20}}
    table = X.best_step_rules(X.Grid({"main": rows}), results)
    assert (table.iloc[0]["thesis step"], table.iloc[0]["reference step"]) == (20, 30)
    results[run]["best_step"] = 10
    with pytest.raises(ValueError, match="the run stored 10"):
        X.best_step_rules(X.Grid({"main": rows}), results)


def test_maze_secondary_evidence_sees_a_goal_the_iqm_hides():
    """One goal of four reached by every seed: the all-task IQM is 0, its per-goal mean and
    the domain mean are not, and the maze note is said only where maze rows are pooled."""
    rows = [{"method": m, "domain": X.MAZE, "dataset": "rnd", "size": 100, "seed": s, "task": f"{X.MAZE}_reach_{g}",
             "score": (600.0 if m == "vcfb" else 300.0) if g == "top_left" else 0.0}
            for m in ("fb", "vcfb") for s in range(3) for g in ("top_left", "top_right", "bottom_left", "bottom_right")]
    frame = pd.DataFrame(rows)
    assert (X.iqm_table(frame, ["fb", "vcfb"])["IQM"] == 0).all()
    sec = X.maze_secondary(frame, ["fb", "vcfb"], reps=200).set_index(["goal", "method"])
    assert sec.loc[("top_left", "vcfb"), "mean"] == pytest.approx(600.0)
    assert sec.loc[("top_right", "fb"), "mean"] == 0.0
    assert sec.loc[("domain mean", "vcfb"), "mean"] == pytest.approx(150.0)
    assert sec.loc[("domain mean", "fb"), "low"] <= 75.0 <= sec.loc[("domain mean", "fb"), "high"]
    assert "fewer than 2 of its 4 goals" in X.maze_note(frame)
    assert X.maze_note(frame.assign(domain="walker")) == ""
    assert X.maze_secondary(frame.assign(domain="walker"), ["fb"]).empty


def test_the_didactic_goals_are_the_thesis_figures():
    """Top-left (-0.15, 0.15), near the start, and top-right (0.15, 0.15) (SPEC)."""
    from thesislib.envs.tasks import MAZE_GOALS

    tasks = get_preset("default").conservative.didactic_tasks
    goals = [tuple(MAZE_GOALS[t.removeprefix("point_mass_maze_")]) for t in tasks]
    assert np.allclose(goals, [(-0.15, 0.15), (0.15, 0.15)])


def test_sweep_frame_labels_each_score_with_its_swept_value():
    preset = dataclasses.replace(get_preset("smoke"), conservative=dataclasses.replace(
        get_preset("smoke").conservative, tau_sweep=(5.0, 20.0), sweep_settings=(("point_mass_maze", "rnd"),)))
    grid = X.build_grid(preset, _sources(preset))
    results = {run: {"seeds": [0], "tasks": list(run.tasks), "best_scores": [[10.0 * run.config.conservative_budget] * len(run.tasks)]}
               for *_, run in grid.runs["tau"]}
    frame = X.sweep_frame(grid, results, "tau", "conservative_budget")
    assert sorted(set(frame["value"])) == [5.0, 20.0] and len(frame) == 2 * 4
    assert (frame["score"] == 10.0 * frame["value"]).all()


def test_sensitivity_tables_hold_the_sweeps_in_the_grid():
    preset = dataclasses.replace(get_preset("smoke"), conservative=dataclasses.replace(
        get_preset("smoke").conservative, tau_sweep=(5.0, 20.0), samples_sweep=(),
        sweep_settings=(("point_mass_maze", "rnd"),)))
    grid = X.build_grid(preset, _sources(preset))
    results = {run: {"seeds": [0], "tasks": list(run.tasks), "best_scores": [[10.0 * run.config.conservative_budget] * len(run.tasks)]}
               for *_, run in grid.runs["tau"]}
    tables = X.sensitivity_tables(grid, results)
    assert list(tables) == ["budget τ"], "no samples sweep in this grid"
    frame = X.sweep_frame(grid, results, "tau", "conservative_budget")
    expected = X.iqm_table(frame, sorted(set(frame["method"])), by=["value"])
    pd.testing.assert_frame_equal(tables["budget τ"], expected)
    assert sorted(set(tables["budget τ"]["value"])) == [5.0, 20.0]


def test_needed_pairs_cover_every_experiment():
    preset = get_preset("default")
    pairs = X.needed_pairs(preset)
    assert ("point_mass_maze", "rnd") in pairs and ("point_mass_maze", "random") in pairs
    assert ("walker", "rnd") in pairs
    cfgs = X.base_collections(preset, pairs)
    assert cfgs[("point_mass_maze", "rnd")].episodes == 300 and cfgs[("walker", "rnd")].episodes == 100


def test_the_presets_explorer_reaches_the_collector():
    """The preset's explorer (width, step size, lock-step environments) is what a base
    collection and a changed-dynamics collection collect with; RANDOM needs none."""
    from thesislib.data.explore import explore_config
    from thesislib.experiments import ch04

    preset = get_preset("default")
    ds = preset.datasets
    base = X.base_collections(preset, [("point_mass_maze", "rnd"), ("point_mass_maze", "random")])
    dyn = ch04.dynamics_collections(preset, [("walker", 0.5)])[("walker", 0.5)]
    for cfg in (base[("point_mass_maze", "rnd")], dyn):
        explore = explore_config("rnd", cfg)
        assert (explore.hidden, explore.lr, explore.envs, explore.update_every) == \
            (ds.explore_hidden, ds.explore_lr, ds.explore_envs, ds.explore_update_every)
    assert explore_config("random", base[("point_mass_maze", "random")]) is None
    assert (ds.explore_hidden, ds.explore_lr, ds.explore_envs, ds.explore_update_every) == (128, 1e-3, 16, 4)
    full = get_preset("full").datasets
    assert (full.explore_hidden, full.explore_lr, full.explore_update_every) == (1024, 1e-4, 2), \
        "full keeps URLB's explorer (one update every 2 environment steps)"


def test_default_grid_covers_what_the_issue_requires():
    cc = get_preset("default").conservative
    settings = {(d, a): set(m) for d, a, m in cc.settings}
    assert settings[("point_mass_maze", "rnd")] >= {"fb", "vcfb", "mcfb", "dvcfb", "cql"}
    assert settings[("point_mass_maze", "random")] >= {"fb", "vcfb", "mcfb", "dvcfb", "cql"}
    assert settings[("walker", "rnd")] >= {"fb", "vcfb", "mcfb", "cql"}
    assert len(get_preset("default").seeds) >= 3


def test_conservative_config_rejects_bad_sizes():
    cc = get_preset("smoke").conservative
    with pytest.raises(ValueError, match="positive"):
        dataclasses.replace(cc, transitions=0)
    with pytest.raises(ValueError, match="lists no methods"):
        dataclasses.replace(cc, settings=(("walker", "rnd", ()),))
    with pytest.raises(ValueError, match="unknown d4rl_source"):
        dataclasses.replace(cc, d4rl_source="internet")
    with pytest.raises(ValueError, match="d4rl_generate"):
        dataclasses.replace(cc, d4rl_generate=(400, 400))


def test_finetune_grid_pairs_each_finetuned_run_with_its_scratch_twin():
    from types import SimpleNamespace

    from thesislib.experiments.ch03_finetune import FinetuneRun

    preset = get_preset("smoke")
    src = {(d, a): X.DataSource(d, a, "/data", f"collected:{d}{a}", n, True)
           for d, a, n in (("walker", "random", 3000), ("walker", "rnd", 3000))}
    rows = X.finetune_runs(preset, src)
    assert [(m, t, k) for m, t, k, _ in rows] == [("vcfb", "RND-100k", "finetuned"), ("vcfb", "RND-100k", "scratch"),
                                                  ("vcfb", "RND full", "finetuned"), ("vcfb", "RND full", "scratch")]
    for (_, _, _, ft), (_, _, _, scratch) in zip(rows[::2], rows[1::2]):
        assert ft.target == scratch and ft.pretrain.algo == "random" and scratch.algo == "rnd"
        assert ft.pretrain.transitions == preset.conservative.transitions
    assert rows[0][3].target.transitions == preset.conservative.transitions and rows[2][3].target.transitions is None
    with pytest.raises(ValueError, match="continues one agent"):
        FinetuneRun(rows[0][3].pretrain, dataclasses.replace(rows[1][3], method="fb"))
    # the speed rule: a finetuned run that is ahead at every step is faster; equal curves are not
    res = {"seeds": [0, 1, 2], "tasks": ["a", "b"], "eval_steps": [10, 20]}
    fast = {**res, "scores": np.full((2, 3, 2), 500.0) + np.arange(3)[None, :, None], "init_scores": np.zeros((3, 2))}
    slow = {**res, "scores": np.full((2, 3, 2), 100.0) + np.arange(3)[None, :, None]}
    grid = [("vcfb", "RND-100k", "finetuned", "f"), ("vcfb", "RND-100k", "scratch", "s")]
    curves = X.finetune_curves(grid, {"f": fast, "s": slow})
    assert set(curves[curves["kind"] == "finetuned"]["step"]) == {0, 10, 20}
    assert X.better(X.finetune_speed(curves)[("vcfb", "RND-100k")])
    same = X.finetune_curves(grid, {"f": {**slow, "init_scores": np.zeros((3, 2))}, "s": slow})
    assert not X.better(X.finetune_speed(same)[("vcfb", "RND-100k")])
    del SimpleNamespace


def test_online_finetuning_buffer_runs_and_rule():
    from thesislib.experiments.ch03_finetune import OnlineBuffer, OnlineFinetuneRun

    buf = OnlineBuffer(2)
    buf.start(np.zeros(3, np.float32))
    for t in range(1, 5):
        buf.add(np.full(2, t, np.float32), np.full(3, t, np.float32), 1.0)
    assert buf.data is None  # nothing to sample before an episode is whole
    buf.finish()
    assert buf.data.num_episodes == 1 and len(buf.data) == 4
    b = buf.data.sample(64, np.random.default_rng(0))
    np.testing.assert_allclose(b.next_obs[:, 0], b.action[:, 0])  # action t leads to observation t
    np.testing.assert_allclose(b.obs[:, 0], b.action[:, 0] - 1)
    preset = get_preset("smoke")
    src = {(d, a): X.DataSource(d, a, "/data", f"collected:{d}{a}", 3000, True)
           for d, a in (("walker", "random"), ("walker", "rnd"))}
    [run] = X.online_finetune_runs(preset, src)
    assert run.pretrain.algo == "random" and run.pretrain.tasks == (preset.conservative.online_task,)
    with pytest.raises(ValueError, match="one task"):
        OnlineFinetuneRun(dataclasses.replace(run.pretrain, tasks=("walker_run", "walker_walk")), 10, 5)
    with pytest.raises(ValueError, match="not a task of the finetuning domain"):
        dataclasses.replace(preset.conservative, online_task="point_mass_maze_reach_top_left")
    assert X.online_finetune_runs(get_preset("default"), src) == []
    # the rule: last evaluation far above the pre-trained score on every seed is an improvement
    up = {"scores": np.array([[[100.0], [110.0], [120.0]], [[600.0], [610.0], [620.0]]]),
          "init_scores": np.array([[100.0], [110.0], [120.0]])}
    flat = {**up, "scores": up["scores"][:1]}
    gains = X.online_improvement({run: up})
    assert X.better(gains["vcfb"]) and not X.better(X.online_improvement({run: flat})["vcfb"])


def test_d4rl_grid_uses_the_thesis_budget_and_one_run_per_method():
    preset = get_preset("smoke")
    runs = X.d4rl_runs(preset)
    assert [r.method for r in runs] == list(preset.conservative.d4rl_methods)
    assert {r.seeds for r in runs} == {preset.conservative.d4rl_seeds}
    assert get_preset("full").conservative.d4rl_seeds == (0, 1, 2)  # the thesis's D4RL table: 3 seeds
    assert {r.data.name for r in runs} == {"walker2d-medium-replay"}
    budgets = {r.method: getattr(r.config, "conservative_budget", None) for r in runs}
    assert budgets["vcfb"] == budgets["mcfb"] == 45 and budgets["fb"] == 50 and budgets["cql"] is None
    assert X.d4rl_runs(get_preset("default")) == [] and X.d4rl_tau_runs(get_preset("default")) == []
    [tau5] = X.d4rl_tau_runs(preset)  # the sweep changes only the budget of the main grid's VC-FB run
    vcfb = next(r for r in runs if r.method == "vcfb")
    assert tau5.config.conservative_budget == 5.0
    assert dataclasses.replace(tau5, config=vcfb.config) == vcfb
    full = X.d4rl_runs(get_preset("full"))
    assert len({r.data.name for r in full}) == 6 and {r.data.source for r in full} == {"minari"}


# -------------------------------------------------------------------------- notebook
CH03_FIGURES = ["maze_coverage", "overestimate", "didactic", "all_task_performance", "dataset_domain_performance",
                "dataset_size_performance", "sensitivity", "learning_curves", "d4rl_performance",
                "d4rl_sensitivity_tau", "offline_finetuning", "online_finetuning"]
CH03_TABLES = ["datasets", "maze_coverage", "overestimate", "didactic", "all_task_performance",
               "dataset_domain_performance", "aggregate_metrics", "per_task_100k", "sanity", "dvcfb_exposition",
               "full_dataset_summary", "dataset_size_performance",
               *[f"sensitivity_{q}_{d}" for q in ("tau", "samples") for d in ("point_mass_maze_rnd", "walker_rnd")],
               "d4rl_performance", "d4rl_per_dataset", "d4rl_sanity", "d4rl_sensitivity_tau", "offline_finetuning",
               "online_finetuning", "best_step_rules", "maze_secondary", "verdicts"]
CH03_CLAIMS = ["overestimate.q_grows_as_data_shrink", "overestimate.q_grows_as_quality_drops",
               "didactic.vcfb_reaches_both_fb_neither", "main.vcfb_beats_fb", "main.mcfb_beats_fb",
               "main.vcfb_beats_cql", "main.mcfb_beats_cql", "main.rnd_gap_largest", "dvcfb.order",
               "full.vcfb_matches_fb", "full.mcfb_matches_fb", "size.gap_shrinks",
               "d4rl.conservative_beats_fb", "d4rl.cql_beats_conservative", "d4rl.fb_fails",
               "finetune.no_faster_than_scratch", "finetune.online_never_improves"]


@pytest.mark.notebook
def test_ch03_notebook_runs_at_smoke(tmp_path):
    [outcome] = RG.regenerate(preset="smoke", chapters=[3], executor="local", out=tmp_path / "figures",
                              build=tmp_path / "build", results=tmp_path / "results", progress=False)
    assert outcome.status == "ok", outcome.message
    out = tmp_path / "figures" / "ch03"
    for name in CH03_FIGURES:
        for ext in (".pdf", ".png"):
            assert (out / f"{name}{ext}").stat().st_size > 1000, name
    for name in CH03_TABLES:
        assert (out / f"{name}.csv").exists() and (out / f"{name}.tex").exists(), name
    values = json.loads((out / "values.json").read_text())
    assert values["chapter"] == 3 and values["preset"] == "smoke"
    assert sorted(values["claims"]) == sorted(CH03_CLAIMS)
    assert "sanity.every_method_beats_random_and_zero" in values["checks"]
    # the thesis's claims this preset has no runs for are listed, not skipped in silence
    not_checked = values["values"]["claims_not_checked"]["value"]
    assert "Quadruped / RND" in not_checked and "finetuning" not in not_checked
    assert "D4RL" not in not_checked  # smoke runs its generated D4RL set and the τ sweep on it
    assert values["values"]["d4rl.run"]["value"] == 4
    for key, v in values["values"].items():
        x = v["value"]
        assert x is None or isinstance(x, str) or (isinstance(x, (int, float)) and math.isfinite(x)), key
    # the thesis's numbers sit beside the reproduced ones
    shown = pd.read_csv(out / "all_task_performance.csv", index_col=0)
    assert shown.loc["VC-FB", "thesis"] == pytest.approx(1.16)
    assert any(k.startswith("all_task.") and k.endswith(".VC-FB") for k in values["values"])
    verdicts = pd.read_csv(out / "verdicts.csv", index_col=0)
    assert all(isinstance(r, str) and len(r) > 30 for r in verdicts["rule"])
    # every comparison of returns is gated by the sanity check (the Q and didactic claims are not)
    gated = [k for k in CH03_CLAIMS if k.split(".")[0] in ("main", "dvcfb", "full", "size", "d4rl", "finetune")]
    assert all("sanity check" in verdicts.loc[k, "rule"] for k in gated)
    assert all("sanity check" not in verdicts.loc[k, "rule"] for k in CH03_CLAIMS if k not in gated)
    sanity_rows = pd.read_csv(out / "sanity.csv")
    assert {"domain", "dataset", "method", "baseline", "beats"} <= set(sanity_rows.columns)
    # the collected data are reported as such, with their sizes
    datasets = pd.read_csv(out / "datasets.csv")
    assert set(datasets["source"]) == {"collected here"}


def test_sensitivity_means_see_what_the_iqm_hides():
    """Three of four maze goals at 0 make every IQM 0; the mean still shows the fourth."""
    preset = dataclasses.replace(get_preset("smoke"), conservative=dataclasses.replace(
        get_preset("smoke").conservative, tau_sweep=(5.0, 20.0), samples_sweep=(),
        sweep_settings=(("point_mass_maze", "rnd"),)))
    grid = X.build_grid(preset, _sources(preset))
    results = {}
    for *_, run in grid.runs["tau"]:
        row = [0.0] * len(run.tasks)
        row[0] = 4.0 * run.config.conservative_budget  # only the first task scores
        results[run] = {"seeds": [0], "tasks": list(run.tasks), "best_scores": [row]}
    iqm = X.sensitivity_tables(grid, results)["budget τ"]
    mean = X.sensitivity_tables(grid, results, statistic="mean")["budget τ"]
    assert (iqm["IQM"] == 0).all()
    n_tasks = len(next(iter(results)).tasks)
    for _, r in mean.iterrows():
        assert r["mean"] == pytest.approx(4.0 * r["value"] / n_tasks)
    with pytest.raises(ValueError, match="statistic"):
        X.iqm_table(X.sweep_frame(grid, results, "tau", "conservative_budget"), ["vcfb"], statistic="median")
    from thesislib.experiments import ch03_figures as FIG

    fig = FIG.sensitivity_figure({"budget τ": iqm}, {"budget τ": mean}, {"fb": {"IQM": 0.0, "mean": 7.0}})
    assert len(fig.axes) == 2 and fig.axes[1].get_ylabel() == "mean score"
    assert [ln.get_ydata()[0] for ln in fig.axes[1].lines if ln.get_linestyle() == "--"] == [7.0]


def test_sensitivity_reference_is_fb_on_the_swept_data():
    preset = dataclasses.replace(get_preset("smoke"), conservative=dataclasses.replace(
        get_preset("smoke").conservative, tau_sweep=(5.0,), samples_sweep=(),
        sweep_settings=(("point_mass_maze", "rnd"),)))
    grid = X.build_grid(preset, _sources(preset))
    (d, a, n), = {tuple(r[1:4]) for r in grid.runs["tau"]}
    results = {}
    for m, dom, alg, size, run in grid.runs["main"]:
        score = 8.0 if (m, dom, alg, size) == ("fb", d, a, n) else 500.0  # other data must not leak in
        row = [score] + [0.0] * (len(run.tasks) - 1)
        results[run] = {"seeds": [0, 1], "tasks": list(run.tasks), "best_scores": [row, row]}
    ref = X.sensitivity_reference(grid, results)
    k = len(next(r for m, *_, r in grid.runs["main"] if m == "fb").tasks)
    assert ref["fb"]["mean"] == pytest.approx(8.0 / k)
    assert ref["fb"]["IQM"] == pytest.approx(X.MAX_SCORE * X.stats.iqm(np.asarray([[8.0] + [0.0] * (k - 1)] * 2)
                                                                          / X.MAX_SCORE))
