"""Chapter 4's experiment layer: the run grid (shared runs, routings, memory models,
changed dynamics, sweeps), the views a run trains, infers tasks and evaluates on, the
tidy frames and claim rules, and the notebook at the smoke preset."""

import dataclasses
import json
import math

import numpy as np
import pandas as pd
import pytest

from fixtures.scripts import benchmark_script
from thesislib import regenerate as RG
from thesislib.experiments import ch04 as X
from thesislib.experiments import ch04_runs as R
from thesislib.presets import get_preset


def _sources(preset, transitions: int = 3_000) -> dict:
    """Data sources of every dataset the grid names (no data are read by build_grid)."""
    standard, changed = X.needed(preset)
    out = {(d, 1.0): X.Source(d, 1.0, R.DataPart("rnd", f"/data/{d}", "test"), transitions, True) for d in standard}
    out |= {(d, s): X.Source(d, s, R.DataPart(f"rnd_scale{s:g}", f"/data/{d}", "test"), transitions, True)
            for d, s in changed}
    return out


@pytest.fixture(scope="module")
def smoke():
    return get_preset("smoke")


@pytest.fixture(scope="module")
def grid(smoke):
    return X.build_grid(smoke, _sources(smoke))


# ------------------------------------------------------------------------------ grid
def test_grid_has_every_experiment_with_the_oracle_and_the_methods(smoke, grid):
    pc = smoke.partial
    states = grid.runs["states"]
    assert {(row.method, row.observation) for row, _ in states} == \
        {("oracle", "full")} | {(m, o) for m in pc.methods for o in pc.observations}
    oracle = [run for row, run in states if row.method == "oracle"]
    assert [r.observation for r in oracle] == ["full"] and oracle[0].method == "oracle"
    assert all(run.observation != "full" for row, run in states if row.method != "oracle")
    assert [row.route for row, _ in grid.runs["failure"]] == ["all", "f_pi_only", "b_only"]
    assert all(run.method == "fb" and run.observation == pc.failure_observation for _, run in grid.runs["failure"])


def test_shared_runs_are_one_config(smoke, grid):
    states = {(row.method, row.observation): run for row, run in grid.runs["states"]}
    failure = {row.route: run for row, run in grid.runs["failure"]}
    # FB with the view routed to all networks is the states grid's FB run
    assert failure["all"] == states[("fb", smoke.partial.failure_observation)]
    # the x1.0 oracle of the dynamics study is the MDP's oracle
    dyn_oracle = [run for row, run in grid.runs["dynamics"] if row.method == "oracle" and row.value == 1.0]
    assert dyn_oracle == [states[("oracle", "full")]]
    # the POMDP sweep at the preset's σ and p is the states grid's run
    sweep = {(row.observation, row.value): run for row, run in grid.runs["pomdp"]}
    assert sweep[("noisy", 0.2)] == states[("fb", "noisy")]
    assert len(grid.unique()) < sum(len(v) for v in grid.runs.values())


def test_memory_study_sets_model_state_size_and_route(smoke, grid):
    pc = smoke.partial
    mem = grid.runs["memory"]
    models = {row.method: run for row, run in mem if row.method.startswith("fbm_")}
    assert set(models) == {f"fbm_{m}" for m in pc.memory_models}
    from thesislib import agents

    for name, run in models.items():
        assert run.method == "fbm" and agents.make("fbm", 24, 6, R.agent_config(run)).memory == name.removeprefix("fbm_")
        if name == "fbm_gru" and not pc.memory_gru_state_size:  # the main FB-M's GRU, shared
            assert run.config.memory_state_size is None
        else:
            assert run.config.memory_state_size == pc.memory_state_size
        assert R.agent_config(run).memory_route == run.route
    # the agent built from it has memory where the route says

    run = models["fbm_gru"]
    for route, f_mem, b_mem in (("all", True, True), ("f_pi_only", True, False), ("b_only", False, True)):
        cfg = R.agent_config(dataclasses.replace(run, route=route))
        agent = agents.make("fbm", 24, 6, cfg)
        assert agent.recurrent is f_mem and agent.needs_trajectories is b_mem, route


def test_a_gru_at_the_configs_width_is_the_states_grids_fbm():
    preset = get_preset("default")
    grid = X.build_grid(preset, _sources(preset))
    states = {(row.method, row.observation): run for row, run in grid.runs["states"]}
    mem = {(row.method, row.route): run for row, run in grid.runs["memory"]}
    assert mem[("fbm_gru", "all")] == states[("fbm", "flickering")]
    assert X.memory_changes(preset.partial.fb, "s4d", 1024) == {"memory": "s4d", "memory_state_size": 1024}


def test_the_thesis_sized_comparison_keeps_the_main_gru_unless_asked():
    """At `full` the comparison's GRU is the main FB-M's (512, the thesis's table and the
    reference), so it is the states grid's run; transformer and S4d get 32² = 1024 numbers."""
    preset = get_preset("full")
    pc, cfg = preset.partial, preset.fb
    assert pc.memory_state_size == 1024 and cfg.gru_hidden == 512 and not pc.memory_gru_state_size
    assert X.memory_changes(cfg, "gru", 1024, gru_at_state_size=False) == {}
    assert X.memory_changes(cfg, "gru", 1024, gru_at_state_size=True) == {"memory_state_size": 1024}
    grid = X.build_grid(preset, _sources(preset))
    states = {(row.method, row.observation): run for row, run in grid.runs["states"] if row.domain == "walker"}
    mem = {(row.method, row.route): run for row, run in grid.runs["memory"]}
    assert mem[("fbm_gru", "all")] == states[("fbm", "flickering")]
    assert mem[("fbm_s4d", "all")].config.memory_state_size == 1024
    wide = dataclasses.replace(preset, partial=dataclasses.replace(pc, memory_gru_state_size=True))
    mem = {(row.method, row.route): run for row, run in X.build_grid(wide, _sources(wide)).runs["memory"]}
    assert mem[("fbm_gru", "all")].config.memory_state_size == 1024


def test_full_runs_the_thesis_failure_view_context_and_sweeps():
    """The failure-mode figure on Gaussian-noise views (its caption), B's L = 32, the context
    sweep on noisy and flickering, and the dynamics data at 2,500 episodes per scale."""
    preset = get_preset("full")
    pc = preset.partial
    assert pc.failure_observation == "noisy" and pc.dynamics_episodes == 2_500
    assert preset.fb.context_length == preset.fb.context_length_backward == 32
    grid = X.build_grid(preset, _sources(preset))
    assert {run.observation for _, run in grid.runs["failure"]} == {"noisy"}
    for exp in ("context_f", "context_b"):
        cells = {(row.observation, row.value) for row, _ in grid.runs[exp]}
        assert cells == {(o, float(L)) for o in ("noisy", "flickering") for L in (2, 4, 8, 16, 32)}


def test_context_and_pomdp_sweeps_change_one_field(smoke, grid):
    base = [run for row, run in grid.runs["states"] if (row.method, row.observation) == ("fbm", "flickering")][0]
    for exp, route, field in (("context_f", "f_pi_only", "context_length"),
                              ("context_b", "b_only", "context_length_backward")):
        for row, run in grid.runs[exp]:
            assert run.route == route and getattr(run.config, field) == int(row.value)
            other = "context_length_backward" if field == "context_length" else "context_length"
            assert getattr(run.config, other) == getattr(base.config, other)
    for row, run in grid.runs["pomdp"]:
        value = run.noise_std if row.observation == "noisy" else run.flicker_prob
        assert value == row.value


def test_dynamics_runs_train_on_every_training_scale_and_test_on_each(smoke, grid):
    pc = smoke.partial
    for row, run in grid.runs["dynamics"]:
        if row.method == "oracle":
            continue
        assert [p.algo for p in run.parts] == [f"rnd_scale{s:g}" if s != 1.0 else "rnd" for s in pc.dynamics_train]
        assert run.test_scales == tuple(float(s) for s in pc.dynamics_test)
        assert run.observation == "full"


def test_a_routing_needs_a_partial_view():
    with pytest.raises(ValueError, match="partial view"):
        R.POMDPRun("fb", "walker", (), None, observation="full", route="b_only")
    with pytest.raises(ValueError, match="route"):
        R.POMDPRun("fb", "walker", (), None, observation="noisy", route="forward")
    run = R.POMDPRun("fb", "walker", (), None, observation="noisy", route="b_only")
    assert run.backward_partial and not run.forward_partial
    run = R.POMDPRun("fb", "walker", (), None, observation="noisy", route="f_pi_only")
    assert run.forward_partial and not run.backward_partial


def test_default_preset_runs_the_issues_minimum():
    pc = get_preset("default").partial
    assert {"fb", "hilp", "fb_stack", "fbm"} <= set(pc.methods) and set(pc.observations) == {"noisy", "flickering"}
    assert "walker" in pc.domains and pc.dynamics_domains and pc.failure_observation == "noisy"
    grid = X.build_grid(get_preset("default"), _sources(get_preset("default")))
    assert len(grid.runs["failure"]) == 3 and grid.runs["dynamics"]


# ------------------------------------------------------------------------------ the views of a run
@pytest.fixture(scope="module")
def walker_data(tmp_path_factory):
    """Two random-action walker episodes in the ExORL layout (the package's collector)."""
    from thesislib.data.collect import collect

    root = tmp_path_factory.mktemp("exorl")
    collect("walker_stand", 2, root, agent="random", progress=False)
    return str(root)


def _tiny_run(walker_data, **kw):
    from thesislib.presets import FBConfig

    cfg = FBConfig(d=4, forward_hidden=(16,), backward_hidden=(16,), preprocessor_hidden=(16,), preprocessor_out=16,
                   actor_hidden=(16,), memory_embed=8, gru_hidden=8, context_length=3, context_length_backward=2,
                   batch_size=16, hilp_hidden=(16,))
    return R.POMDPRun(method=kw.pop("method", "fb"), domain="walker", parts=(R.DataPart("random", walker_data, "t"),),
                      config=cfg, tasks=("walker_stand",), steps=2, eval_every=2, eval_episodes=1, labels=64,
                      max_episode_steps=5, **kw)


@pytest.mark.parametrize("method,route,labels_partial,eval_view", [
    ("fb", "b_only", True, "full"), ("fb", "f_pi_only", False, "flickering"), ("fb", "all", True, "flickering"),
    ("fbm", "b_only", True, "full"), ("hilp", "all", True, "flickering")])
def test_each_network_reads_its_view(walker_data, tmp_path, monkeypatch, method, route, labels_partial, eval_view):
    """Route b_only: B's task labels read the flickering view, the rollouts the true states;
    f_pi_only the reverse; all: both (the dataset itself is the view, so HILP's goals are too)."""
    from thesislib import evaluation, training
    from thesislib.sweep import RunSpec, run_grid

    seen = {}
    real_labels, real_eval = training.task_labels, evaluation.Evaluator

    def labels(data, task, k, seed=0, *, context=0, observation=None):
        obs = data.observation if observation is None else observation
        seen["zeroed_rows"] = int((np.abs(obs).sum(1) == 0).sum())
        seen["context"] = context
        return real_labels(data, task, k, seed, context=context, observation=observation)

    class Eval(real_eval):
        def __init__(self, *a, **kw):
            seen["eval"] = kw["observation"]
            super().__init__(*a, **kw)

    monkeypatch.setattr(training, "task_labels", labels)
    monkeypatch.setattr(evaluation, "Evaluator", Eval)
    run = _tiny_run(walker_data, method=method, observation="flickering", route=route, flicker_prob=0.5)
    [res] = run_grid([RunSpec(R.pomdp_run, run)], store=tmp_path, executor="serial", progress=False)
    assert (seen["zeroed_rows"] > 100) is labels_partial  # ~half of 2,002 rows zeroed where B sees the view
    assert seen["eval"] == eval_view
    assert seen["context"] == (2 if method == "fbm" and route != "f_pi_only" else 0)
    assert np.asarray(res["best_scores"]["None"]).shape == (1, 1)
    assert res["transitions"] == 2_000


def test_reward_labels_are_redrawn_at_every_evaluation(walker_data, tmp_path, monkeypatch):
    """The reference's Chapter 4 protocol: fresh labels per evaluation, seeded by the step,
    and each evaluation infers z from the labels drawn for it."""
    from thesislib import evaluation, training
    from thesislib.sweep import RunSpec, run_grid

    drawn, used = [], []
    real_labels, real_eval = training.task_labels, evaluation.Evaluator

    def labels(data, task, k, seed=0, **kw):
        out = real_labels(data, task, k, seed, **kw)
        drawn.append((seed, out))
        return out

    class Eval(real_eval):
        def __call__(self, agent):
            used.append(self.labels["walker_stand"])
            return super().__call__(agent)

    monkeypatch.setattr(training, "task_labels", labels)
    monkeypatch.setattr(evaluation, "Evaluator", Eval)
    run = dataclasses.replace(_tiny_run(walker_data), steps=4)
    run_grid([RunSpec(R.pomdp_run, run)], store=tmp_path, executor="serial", progress=False)
    assert [seed for seed, _ in drawn[1:]] == [2, 4]  # after the evaluators' first set (seed 0)
    assert used == [lab for _, lab in drawn[1:]]
    assert not np.array_equal(used[0].rewards, used[1].rewards)


def test_changed_dynamics_run_scores_each_test_scale(walker_data, tmp_path):
    from thesislib.sweep import RunSpec, run_grid

    run = _tiny_run(walker_data, test_scales=(1.0, 2.0))
    [res] = run_grid([RunSpec(R.pomdp_run, run)], store=tmp_path, executor="serial", progress=False)
    assert res["scales"] == ["1.0", "2.0"]
    a, b = (np.asarray(res["scores"][s]) for s in res["scales"])
    assert a.shape == b.shape == (1, 1, 1) and not np.allclose(a, b)  # heavier bodies, other returns


def test_parts_are_concatenated_before_subsampling(walker_data):
    part = R.DataPart("random", walker_data, "t")
    one = R.load_parts([part], "walker", None, 42)
    two = R.load_parts([part, part], "walker", None, 42)
    assert len(two) == 2 * len(one) and two.num_episodes == 2 * one.num_episodes
    assert len(R.load_parts([part, part], "walker", 500, 42)) == 500


# ------------------------------------------------------------------------------ frames and rules
def _fake_results(grid, score_of):
    """A result per run whose every task scores ``score_of(row, seed)``."""
    out = {}
    for rows in grid.runs.values():
        for row, run in rows:
            scales = [str(s) for s in run.test_scales] or ["None"]
            tasks = list(run.tasks)
            best = {s: [[score_of(row, seed)] * len(tasks) for seed in run.seeds] for s in scales}
            out.setdefault(run, {"seeds": list(run.seeds), "tasks": tasks, "scales": scales, "best_scores": best,
                                 "scores": {s: [b] for s, b in best.items()}, "eval_steps": [run.steps]})
    return out


def test_states_table_normalises_by_the_domains_oracle(smoke, grid):
    scores = {"oracle": 400.0, "fb": 100.0, "hilp": 50.0, "fb_stack": 200.0, "fbm": 300.0}
    results = _fake_results(grid, lambda row, seed: scores.get(row.method, 0.0))
    states = X.scores_frame(grid, results, "states")
    t = X.states_table(states, ["fb", "hilp", "fb_stack", "fbm"]).set_index(["setting", "method"])
    for obs in smoke.partial.observations:
        for m, s in scores.items():
            if m != "oracle":
                assert t.loc[(obs, m), "IQM / oracle"] == pytest.approx(s / 400.0)
                assert t.loc[(obs, m), "std"] == pytest.approx(0.0)
    assert X.below_fraction_of(t.reset_index(), "fb").all()
    assert not X.below_fraction_of(t.reset_index(), "fbm").any()


def test_dynamics_frame_names_the_test_scales(smoke, grid):
    results = _fake_results(grid, lambda row, seed: 10.0)
    dyn = X.scores_frame(grid, results, "dynamics")
    assert set(dyn["setting"]) == {f"x{s:g}" for s in smoke.partial.dynamics_test}
    t = X.dynamics_table(dyn, [*smoke.partial.methods, "oracle"])
    assert np.allclose(t["IQM / oracle"], 1.0)


def test_claim_rules():
    assert X.not_worse((0.4, 0.3, 0.55)) and not X.not_worse((0.2, 0.1, 0.45))
    rng = np.random.default_rng(0)
    rows = [{"method": m, "domain": "walker", "setting": "flickering", "variant": "all", "seed": s, "task": t,
             "score": base + rng.normal(0, 1)} for m, base in (("good", 500.0), ("bad", 0.0)) for s in range(3)
            for t in ("a", "b", "c", "d")]
    sanity = pd.DataFrame([{"method": "random actions", "domain": "walker", "dataset": "none", "size": None,
                            "seed": s, "task": t, "score": 5.0 + rng.normal(0, 1)} for s in range(3)
                           for t in ("a", "b", "c", "d")])
    scores = pd.DataFrame(rows)
    assert not X.collapsed(scores, sanity, "good") and X.collapsed(scores, sanity, "bad")
    oracle = scores[scores["method"] == "good"].assign(method="oracle", setting="full")
    both = X.with_oracle(scores[scores["method"] == "bad"], oracle)
    assert X.better(X.compare(both, "oracle", "bad"))
    # the sanity gate: "good" beats both baselines, "bad" neither; zero actions score like random ones
    zero = sanity.assign(method="zero actions")
    gate = pd.concat([sanity, zero])
    assert X.sanity_failures(scores, gate, ["good"]) == []
    assert X.sanity_failures(scores, gate, ["good", "bad"]) == ["bad"]
    # a method that beats the baselines on one view but not on the other fails the check
    mixed = pd.concat([scores[scores["method"] == "good"],
                       scores[scores["method"] == "bad"].assign(method="good", setting="noisy")])
    assert X.sanity_failures(mixed, gate, ["good"]) == ["good"]


def test_a_claim_comparing_broken_methods_is_not_decided(tmp_path):
    from thesislib.report import Report

    report = Report(tmp_path, chapter=4, preset="smoke")
    assert X.claim(report, "a", True, "A > B", "P 0.9", rule="CI above 1/2", broken=[])
    assert not X.claim(report, "b", True, "A > B", "P 0.9", rule="CI above 1/2", broken=["FB"])
    a, b = report.claims["a"], report.claims["b"]
    assert a["rule"] == b["rule"] and "sanity check" in b["rule"] and not b["holds"]
    assert (a["state"], b["state"]) == ("holds", "not decided")
    assert "not decided (would hold by the comparison alone): the sanity check fails for FB" in b["evidence"]
    assert X.claim(report, "c", True, "A > B", "P 0.9", rule="CI above 1/2")  # not gated
    assert report.claims["c"]["rule"] == "CI above 1/2"


def test_failure_modes_need_every_routing_below_the_oracle():
    rng = np.random.default_rng(0)

    def rows(method, route, base):
        return [{"method": method, "domain": "walker", "setting": "flickering", "variant": route, "seed": s,
                 "task": t, "score": base + rng.normal(0, 1)} for s in range(3) for t in ("a", "b", "c", "d")]

    oracle = pd.DataFrame(rows("oracle", None, 500.0)).assign(setting="full")
    low = pd.DataFrame(rows("fb", "all", 0.0) + rows("fb", "f_pi_only", 0.0) + rows("fb", "b_only", 0.0))
    hold, parts = X.failure_modes(low, oracle)
    assert hold and [p.split(":")[0] for p in parts] == ["all", "F and π only", "B only"]
    mixed = pd.DataFrame(rows("fb", "all", 0.0) + rows("fb", "f_pi_only", 0.0) + rows("fb", "b_only", 900.0))
    assert not X.failure_modes(mixed, oracle)[0]


def test_claim_with_one_seed_never_holds(tmp_path):
    from thesislib.report import Report

    report = Report(tmp_path, chapter=4, preset="smoke")
    X.claim(report, "a", True, "A", "P = 0.9", rule="CI above 1/2")
    X.claim(report, "b", True, "B", "P = 0.9", rule="CI above 1/2", kind="check", single_seed=True)
    assert (report.claims["a"]["holds"], report.claims["a"]["evidence"]) == (True, "P = 0.9")
    b = report.checks["b"]
    assert (b["holds"], b["state"]) == (False, "not decided")
    assert b["evidence"].endswith("(one seed: the CI has no width, no verdict)")
    assert b["rule"] == "CI above 1/2; with a single seed nothing holds"


# ------------------------------------------------------------------------------ notebook
CH04_FIGURES = ["bfm_failure_mode", "pomdp_states", "generalisation", "memory_models", "context_sweep",
                "pomdp_hyperparameters"]
CH04_TABLES = ["datasets", "bfm_failure_mode", "partially_observed_states", "sanity", "full_changed_dynamics",
               "memory_models", "context_sweep_f", "context_sweep_b", "pomdp_hyperparameters", "verdicts"]
CH04_CLAIMS = ["failure.both_modes_hurt", "states.fb_below_half_oracle", "states.fbm_beats_fb",
               "states.fbm_beats_fb.noisy", "states.fbm_beats_fb.flickering", "states.fbm_beats_fb_stack",
               "states.hilp_lowest", "dynamics.fbm_not_worse", "dynamics.hilp_lowest", "memory.gru_best",
               "memory.non_gru_both_collapse"]


def test_chapter_4_notebook_stem():
    assert RG.NOTEBOOKS[4] == "ch04_fb_memory"
    assert (RG._base() / "notebooks" / "ch04_fb_memory.py").exists()


@pytest.mark.notebook
def test_ch04_notebook_runs_at_smoke(tmp_path):
    [outcome] = RG.regenerate(preset="smoke", chapters=[4], executor="local", out=tmp_path / "figures",
                              build=tmp_path / "build", results=tmp_path / "results", progress=False)
    assert outcome.status == "ok", outcome.message
    out = tmp_path / "figures" / "ch04"
    for name in CH04_FIGURES:
        for ext in (".pdf", ".png"):
            assert (out / f"{name}{ext}").stat().st_size > 1000, name
    for name in CH04_TABLES:
        assert (out / f"{name}.csv").exists() and (out / f"{name}.tex").exists(), name
    values = json.loads((out / "values.json").read_text())
    assert values["chapter"] == 4 and values["preset"] == "smoke"
    assert sorted(values["claims"]) == sorted(CH04_CLAIMS)
    assert "sanity.every_method_beats_random_and_zero" in values["checks"]
    # smoke has neither quadruped nor the x2.0 test: those claims are listed as not checked
    not_checked = values["values"]["claims_not_checked"]["value"]
    assert "quadruped" in not_checked and "extrapolation" in not_checked
    for key, v in values["values"].items():
        x = v["value"]
        assert x is None or isinstance(x, str) or (isinstance(x, (int, float)) and math.isfinite(x)), key
    # the thesis's numbers sit beside the reproduced ones
    states = pd.read_csv(out / "partially_observed_states.csv", index_col=[0, 1, 2])
    assert states.loc[("walker", "flickering", "FB-M"), "thesis (IQM / oracle)"] == pytest.approx(0.8)
    # the failure-mode figure (Gaussian-noise views) gives no numbers; the memory-model
    # figure's flickering ones sit beside the memory comparison
    assert values["values"]["failure.iqm.B only"]["thesis"] is None
    assert any(v["thesis"] is not None for k, v in values["values"].items() if k.startswith("memory.iqm."))
    verdicts = pd.read_csv(out / "verdicts.csv", index_col=0)
    assert all(isinstance(r, str) and len(r) > 30 for r in verdicts["rule"])
    # smoke has one seed: a zero-width CI decides nothing, and the evidence says so
    assert not any(c["holds"] for c in values["claims"].values())
    assert all("one seed" in c["evidence"] for c in values["claims"].values())
    datasets = pd.read_csv(out / "datasets.csv")
    assert set(datasets["dynamics"]) == {"x1", "x0.5"} and set(datasets["source"]) == {"collected here"}


def test_memory_models_figure_shows_every_bar_and_its_ci():
    """The panels share their y axis: a limit set after the first panel cut the later ones' bars."""
    from thesislib.experiments import ch04_figures as FIG

    rows = [{"route": r, "method": m, "IQM": iqm, "low": iqm - 5, "high": iqm + 20}
            for r, scale in (("b_only", 1), ("f_pi_only", 2), ("all", 3))
            for m, iqm in (("fb", 10.0 * scale), ("fbm_gru", 12.0 * scale))]
    fig = FIG.memory_models_figure(pd.DataFrame(rows))
    for ax in fig.axes:
        bottom, top = ax.get_ylim()
        assert bottom == 0 and top >= 36 + 20


def test_the_run_profile_times_a_real_run_and_restores_what_it_wrapped(walker_data, tmp_path):
    """benchmarks/profile_pomdp_run.py runs the real pomdp_run (eager, 4 updates, short
    episodes) and splits its time; every function it wrapped is the original again after."""
    from thesislib import evaluation, training

    before = (training.train, training.task_labels, evaluation.Evaluator.__call__)
    prof = benchmark_script("profile_pomdp_run")
    out = tmp_path / "profile.json"
    prof.main(["--method", "fb", "--engine", "eager", "--steps", "4", "--eval-every", "2", "--max-episode-steps", "5",
               "--root", walker_data, "--algo", "random", "--out", str(out)])
    (row,) = json.loads(out.read_text())["runs"]
    assert row["engine"] == "eager" and row["evaluations"] == 2 and row["steps"] == 4
    assert row["max_episode_steps"] == 5
    assert row["seconds"]["updates"] >= 0 and row["seconds"]["evaluation rollouts"] > 0
    assert row["seconds"]["reward labels"] > 0 and row["labels_s_each"] > 0
    assert abs(sum(row["share"].values()) - 1) < 1e-9 and row["seconds"]["other"] > -1e-3
    assert (training.train, training.task_labels, evaluation.Evaluator.__call__) == before
