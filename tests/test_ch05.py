"""Chapter 5's tables and verdict rules (:mod:`thesislib.experiments.ch05`) on small
synthetic frames whose answers are known by hand; and the checks of its configs."""

import dataclasses

import numpy as np
import pandas as pd
import pytest

from thesislib.experiments import ch05 as X
from thesislib.presets import BuildingsConfig, PEARLConfig, PPOConfig, SACConfig, get_preset


def _main(values: dict[str, list[float]], building: str = "b", metric: str = "reward") -> pd.DataFrame:
    return pd.DataFrame([{"building": building, "controller": c, "seed": i, metric: v}
                         for c, vs in values.items() for i, v in enumerate(vs)])


# ---------------------------------------------------------------------------- tables
def test_mean_ci_is_the_t_interval_and_a_point_for_one_run():
    """mean ± t_{0.975, n-1} s / √n: for 1, 2, 3, 6 the mean 3, s = √(14/3), t = 3.182446."""
    m, lo, hi = X.mean_ci([1.0, 2.0, 3.0, 6.0])
    half = 3.182446305284263 * np.sqrt(14 / 3) / 2
    assert (m, lo, hi) == pytest.approx((3.0, 3.0 - half, 3.0 + half))
    # two runs: the interval is 12.7 half-ranges wide, not the min-max a bootstrap gives
    m, lo, hi = X.mean_ci([1.0, 3.0])
    assert (lo, hi) == pytest.approx((2.0 - 12.706204736, 2.0 + 12.706204736))
    assert X.mean_ci([5.0]) == (5.0, 5.0, 5.0)


def test_t_interval_and_spearman_interval_against_closed_forms():
    from thesislib import stats

    rng = np.random.default_rng(0)
    x = rng.normal(size=7)
    m, lo, hi = stats.t_interval(x, confidence=0.9)
    import scipy.stats

    want = scipy.stats.t.interval(0.9, 6, loc=x.mean(), scale=x.std(ddof=1) / np.sqrt(7))
    assert (lo, hi) == pytest.approx(want) and m == pytest.approx(x.mean())
    with pytest.raises(ValueError, match="confidence"):
        stats.t_interval(x, confidence=1.5)
    hours = np.repeat([3.0, 6.0, 12.0, 24.0], 3)
    rho, lo, hi = stats.spearman_interval(hours, 10.0 / hours + rng.normal(0, 0.01, hours.size))
    assert rho < -0.9 and hi < 0
    rho, lo, hi = stats.spearman_interval(hours, np.tile([1.0, 2.0, 3.0], 4))  # no trend in hours
    assert rho == pytest.approx(0.0, abs=1e-12) and lo < 0 < hi
    with pytest.raises(ValueError, match=">= 3 pairs"):
        stats.spearman_interval([1, 2], [3, 4])


def test_results_table_has_every_cell_once_with_mean_and_ci():
    main = pd.concat([_main({"PEARL": [1.0, 3.0], "RBC": [10.0, 10.0]}, metric="reward"),
                      _main({"PEARL": [1.0, 3.0], "RBC": [10.0, 10.0]}, metric="reward", building="c")])
    cis = X.intervals(main, metrics=["reward"])
    assert set(cis) == {(b, c, "reward") for b in "bc" for c in ("PEARL", "RBC")}
    table = X.results_table(cis, metrics=["reward"])
    assert list(table.index) == [("b", "PEARL"), ("b", "RBC"), ("c", "PEARL"), ("c", "RBC")]
    assert list(table.columns) == [("reward", "mean"), ("reward", "ci_low"), ("reward", "ci_high")]
    assert table.loc[("b", "PEARL"), ("reward", "mean")] == pytest.approx(2.0)
    assert table.loc[("b", "RBC")].tolist() == [10.0, 10.0, 10.0], "identical runs: a CI of one point"
    assert X.means(table).loc[("c", "PEARL"), "reward"] == pytest.approx(2.0)
    assert list(X.flat_table(table).columns) == ["reward mean", "reward ci_low", "reward ci_high"]


def test_decomposition_table_drops_the_commissioning_day_and_places_each_cell():
    rows = [("PEARL[Probabilistic,MPPI]", [-1e9, -1.0, -3.0]), ("MPC-DNN", [-1e9, -10.0, -10.0]),
            ("PEARL[Deterministic,MPPI]", [-1e9, -4.0, -4.0]), ("PEARL[Probabilistic,RS]", [-1e9, -8.0, -6.0]),
            ("RBC", [-1e9, -100.0, -100.0])]
    runs = pd.DataFrame([{"building": "b", "controller": c, "seed": 0, "daily_reward": d} for c, d in rows]
                        + [{"building": "other", "controller": "PEARL", "seed": 0, "daily_reward": [0, 0, 0]}])
    table = X.decomposition_table(runs, "b")
    assert table.loc["MPPI", "Probabilistic"] == pytest.approx(-2.0)
    assert table.loc["MPPI", "Deterministic"] == pytest.approx(-4.0)
    assert table.loc["Random Shooting (RS)", "Probabilistic"] == pytest.approx(-7.0)
    assert table.loc["Random Shooting (RS)", "Deterministic"] == pytest.approx(-10.0)
    ref = pd.DataFrame({"method": ["PEARL[Probabilistic,MPPI]"], "value": [-5.0]})
    values = X.decomposition_values(table, ref)
    assert values["decomposition.Probabilistic.MPPI"] == (pytest.approx(-2.0), -5.0)
    assert values["decomposition.Deterministic.RS"] == (pytest.approx(-10.0), None)
    # PEARL (MV-commissioned) is not a decomposition cell: every cell commissions by the random walk
    assert "PEARL" not in set(X.decomposition_runs(runs.assign(controller=runs.controller.replace(
        {"PEARL[Probabilistic,MPPI]": "PEARL"})), "b").controller)
    one = {c.key: c for c in X.decomposition_claims(X.decomposition_runs(runs, "b"))}
    assert not any(c.decided for c in one.values()), "one run per cell: a difference of two numbers"


def _decomposition_runs(cells: dict, seeds=3) -> pd.DataFrame:
    """Runs of the four cells: ``cells[name] = mean``, seed s adding (s - 1) * 0.5."""
    return X.decomposition_runs(pd.DataFrame([
        {"building": "b", "controller": c, "seed": s, "daily_reward": [-1e9, m + (s - 1) * 0.5, m + (s - 1) * 0.5]}
        for c, m in cells.items() for s in range(seeds)]), "b")


def test_decomposition_claims_decide_on_welch_intervals_of_the_contrasts():
    import scipy.stats

    cells = {"PEARL[Probabilistic,MPPI]": -2.0, "MPC-DNN": -10.0, "PEARL[Deterministic,MPPI]": -4.0,
             "PEARL[Probabilistic,RS]": -7.0}
    dec = _decomposition_runs(cells)
    c = X.decomposition_contrasts(dec)
    # planner: (MPPI - RS) averaged over networks = ((-4 + 10) + (-2 + 7)) / 2; network: ((-7 + 10) + (-2 + 4)) / 2
    assert c["planner"][0] == pytest.approx(5.5) and c["network"][0] == pytest.approx(2.5)
    # MPPI - RS with one network is Welch's difference of two means
    g = dec.groupby(["network", "planner"]).mean_daily_reward.apply(np.array)
    welch = scipy.stats.ttest_ind(g[("Deterministic", "MPPI")], g[("Deterministic", X.RS)],
                                  equal_var=False).confidence_interval()
    assert c["planner.Deterministic"][1:] == pytest.approx((welch.low, welch.high))
    claims = {k.key: k for k in X.decomposition_claims(dec)}
    assert claims["decomposition.mppi_matters_more"].holds and claims["decomposition.mppi_beats_rs"].holds
    assert all(k.decided for k in claims.values())
    close = _decomposition_runs({**cells, "PEARL[Deterministic,MPPI]": -9.8})  # MPPI ~ RS with the det. network
    assert not {k.key: k for k in X.decomposition_claims(close)}["decomposition.mppi_beats_rs"].holds
    assert X.decomposition_claims(dec[dec.network == "Probabilistic"]) == [], "no verdict without all four cells"
    left_out = X.decomposition_not_run("mine")
    assert [k.key for k in left_out] == list(claims) and not any(k.decided or k.holds for k in left_out)
    assert [k.text for k in left_out] == [k.text for k in claims.values()] and "'mine'" in left_out[0].evidence


def test_a_preset_may_run_no_decomposition():
    bcfg = dataclasses.replace(get_preset("smoke").buildings, decomposition_runs=0)
    g = X.build_grid(bcfg, ["mixed_use"], "mixed_use")
    assert not {"det_mppi", "prob_rs", "pearl_rw"} & {s.config.controller for s in g.building}
    assert "mpc_dnn" in {s.config.controller for s in g.building}, "MPC-DNN is a main controller still"
    with pytest.raises(ValueError, match="decomposition_runs must be >= 0"):
        dataclasses.replace(bcfg, decomposition_runs=-1)


def test_oracle_daily_reward_averages_its_runs_after_day_one():
    runs = pd.DataFrame([{"building": "b", "controller": "Oracle", "seed": s, "daily_reward": d}
                         for s, d in enumerate(([-50.0, -2.0, -4.0], [-50.0, -6.0, -8.0]))])
    assert X.oracle_daily_reward(runs, "b") == pytest.approx(-5.0)


def _oracle_runs(curve, deployed_days, random_days=((-3.0, -3.0), (-5.0, -5.0)), constant_days=(-4.0, -4.0)):
    rows = [{"building": "b", "controller": "Oracle", "seed": 0, "daily_reward": list(deployed_days),
             "pretrain_rewards": list(curve)}]
    rows += [{"building": "b", "controller": "Random", "seed": i, "daily_reward": list(d)}
             for i, d in enumerate(random_days)]
    rows.append({"building": "b", "controller": "Constant", "seed": 0, "daily_reward": list(constant_days)})
    return pd.DataFrame(rows)


def test_oracle_pretraining_curve_and_its_cause():
    runs = _oracle_runs([-20.0, -12.0, -9.0], (-6.0, -6.0))
    curve = X.oracle_pretraining(runs, "b")
    assert curve["pass"].tolist() == [1, 2, 3, 4] and curve.deployed.tolist() == [False] * 3 + [True]
    assert curve.reward.tolist() == [-20.0, -12.0, -9.0, -12.0]  # the deployed pass: its whole-period sum
    assert X.whole_period_reward(runs, "b", "Random") == -8.0 and X.whole_period_reward(runs, "b", "Constant") == -8.0
    assert "too little pre-training" in X.oracle_cause(curve, -8.0, -8.0)  # no pass reached -8
    # a curve that ends more than twice as bad as it started collapsed, whatever Random scores
    collapsed = X.oracle_pretraining(_oracle_runs([-9.0, -14.0, -34.0], (-34.0, -34.0)), "b")
    assert "collapsed" in X.oracle_cause(collapsed, -9.5, -6.7)
    assert "collapsed" in X.oracle_cause(collapsed, -40.0, -6.7)
    # a curve that dips below its start while it learns (the Seminar Centre at Adam 3e-4) did not
    dipping = X.oracle_pretraining(_oracle_runs([-9.5, -9.6, -12.4, -10.9, -13.0], (-9.0, -9.0)), "b")
    assert "too little pre-training" in X.oracle_cause(dipping, -9.46, -6.74)
    learnt = X.oracle_pretraining(_oracle_runs([-20.0, -7.0, -6.0], (-6.0, -6.0)), "b")
    assert "deterministic deployment does not" in X.oracle_cause(learnt, -8.0, -8.0)
    assert "pass 3" in X.oracle_cause(learnt, -8.0, -8.0)
    assert "clears both" in X.oracle_cause(learnt, -13.0, -13.0)
    assert "not by the rule" in X.oracle_cause(learnt, -13.0, -13.0, holds=False)
    assert X.oracle_pretraining(runs[runs.controller != "Oracle"], "b").empty
    # the best pass is found by position, whatever the frame's index (e.g. the notebook's building labels)
    shifted = learnt.set_axis(["b"] * len(learnt)).assign(deployed=learnt.deployed.astype(object).to_numpy())
    assert "best -6 (pass 3)" in X.oracle_cause(shifted, -8.0, -8.0)


def test_oracle_sanity_claim_needs_random_beaten_by_the_rule_and_constant_by_value():
    runs = _oracle_runs([-20.0, -7.0, -6.0], (-2.0, -2.0))
    n = {("b", "Oracle"): 1, ("b", "Random"): 2, ("b", "Constant"): 1}
    cis = {("b", "Oracle", "reward"): (-4.0, -4.0, -4.0), ("b", "Random", "reward"): (-8.0, -9.0, -7.0),
           ("b", "Constant", "reward"): (-8.0, -8.0, -8.0)}
    claim = X.oracle_sanity_claim(cis, n, runs, "b")
    assert claim.holds and claim.decided and "clears both" in claim.evidence and "by value" in claim.evidence
    below_constant = cis | {("b", "Constant", "reward"): (-3.0, -3.0, -3.0)}
    failed = X.oracle_sanity_claim(below_constant, n, runs, "b")
    assert not failed.holds and "not by the rule" in failed.evidence, "the evidence agrees with the verdict"
    overlapping = cis | {("b", "Random", "reward"): (-6.0, -9.0, -3.5)}
    assert not X.oracle_sanity_claim(overlapping, n, runs, "b").holds
    assert not X.oracle_sanity_claim(cis, n | {("b", "Random"): 1}, runs, "b").decided
    # with several Oracle runs Constant is compared by the rule: an interval reaching Constant does not beat it
    several = n | {("b", "Oracle"): 3}
    wide = cis | {("b", "Oracle", "reward"): (-4.0, -8.5, 0.5)}
    assert X.oracle_sanity_claim(cis, several, runs, "b").holds
    assert not X.oracle_sanity_claim(wide, several, runs, "b").holds
    assert X.oracle_sanity_claim(cis, {k: v for k, v in n.items() if k[1] != "Oracle"}, runs, "b") is None
    no_constant = {k: v for k, v in cis.items() if k[1] != "Constant"}
    assert X.oracle_sanity_claim(no_constant, n, runs, "b") is None, "a building without Constant: no claim"


def test_load_shifting_day_is_the_middle_of_the_period():
    assert [X.load_shifting_day(d) for d in (1, 2, 10, 365)] == [0, 1, 5, 182]


# --------------------------------------------------------------------------- verdicts
def _cis(**cells):
    """cells: controller -> (mean, low, high) for metric 'm' in building 'b'."""
    return {("b", c, "m"): v for c, v in cells.items()}


def test_better_needs_disjoint_cis_in_the_claimed_direction():
    n = {("b", "A"): 3, ("b", "B"): 3}
    cis = _cis(A=(1.0, 0.5, 1.5), B=(3.0, 2.0, 4.0))
    assert X.better(cis, n, "b", "A", "B", "m")[0], "A wholly below B"
    assert not X.better(cis, n, "b", "A", "B", "m", lower=False)[0]
    assert X.better(cis, n, "b", "B", "A", "m", lower=False)[0], "B wholly above A"
    touching = _cis(A=(1.0, 0.5, 2.0), B=(3.0, 2.0, 4.0))
    assert not X.better(touching, n, "b", "A", "B", "m")[0], "CIs that meet overlap"
    holds, evidence = X.better(cis, {("b", "A"): 1, ("b", "B"): 1}, "b", "A", "B", "m")
    assert not holds and "no verdict" in evidence, "one run each: no CI, no verdict"
    assert X.better(cis, {("b", "A"): 1, ("b", "B"): 2}, "b", "A", "B", "m")[0], "one side with a CI suffices"


def _building_cis(pearl_reward, pearl_emissions, pearl_infraction=(0.0, 0.0, 0.0), oracle=True):
    out = {}
    others = ["Random", "Constant", "Blind planner", "RBC", "PPO", "SAC", "MPC-DNN"] + (["Oracle"] if oracle else [])
    for c in others:
        out[("b", c, "reward")] = (-100.0, -110.0, -90.0)
        out[("b", c, "emissions_t")] = (10.0, 9.0, 11.0)
        out[("b", c, "infraction_days_pct")] = (20.0, 10.0, 30.0)
    if oracle:
        out[("b", "Oracle", "reward")] = (0.0, -1.0, 1.0)
    out[("b", "PEARL", "reward")] = pearl_reward
    out[("b", "PEARL", "emissions_t")] = pearl_emissions
    out[("b", "PEARL", "infraction_days_pct")] = pearl_infraction
    return out, {("b", c): 3 for c in others + ["PEARL"]}


def test_building_claims_when_pearl_dominates():
    cis, n = _building_cis((-10.0, -12.0, -8.0), (5.0, 4.0, 6.0))
    controllers = ["Random", "Constant", "Blind planner", "RBC", "PPO", "SAC", "MPC-DNN", "Oracle", "PEARL"]
    claims = X.building_claims(cis, n, "b", controllers)
    assert [c.key for c in claims] == [
        "b.pearl_emits_less", "b.pearl_comfort", "b.pearl_beats_random", "b.pearl_beats_constant",
        "b.pearl_beats_blind_planner", "b.pearl_beats_rbc", "b.pearl_beats_ppo", "b.pearl_beats_sac",
        "b.pearl_beats_mpc_dnn",
        "b.pearl_highest_reward", "b.pearl_emits_least_of_learners", "b.oracle_beats_pearl"]
    assert all(c.holds for c in claims)
    assert all(c.rule for c in claims)


def test_building_claims_fail_where_the_rule_says():
    # PEARL's reward CI overlaps SAC's only; its emissions overlap the RBC's; its comfort CI ends higher
    cis, n = _building_cis((-95.0, -99.0, -80.0), (10.0, 9.5, 10.5), pearl_infraction=(25.0, 20.0, 31.0),
                           oracle=False)
    cis[("b", "SAC", "reward")] = (-98.0, -100.0, -96.0)
    cis[("b", "PPO", "reward")] = (-130.0, -140.0, -120.0)
    claims = {c.key: c for c in X.building_claims(cis, n, "b", ["Random", "Constant", "Blind planner", "RBC", "PPO",
                                                                 "SAC", "PEARL"])}
    assert not claims["b.pearl_emits_less"].holds
    assert not claims["b.pearl_comfort"].holds, "PEARL's CI upper end (31) above the RBC's (30)"
    assert claims["b.pearl_beats_ppo"].holds and not claims["b.pearl_beats_sac"].holds
    assert not claims["b.pearl_highest_reward"].holds
    assert "does not beat: Random, Constant, Blind planner, RBC, SAC" in claims["b.pearl_highest_reward"].evidence
    assert "b.pearl_beats_mpc_dnn" not in claims, "only the learners that ran are compared"
    assert "b.oracle_beats_pearl" not in claims, "no Oracle, no Oracle claim"


def test_emits_least_of_learners_needs_a_learner():
    cis, n = _building_cis((-10.0, -12.0, -8.0), (5.0, 4.0, 6.0))
    claims = {c.key: c for c in X.building_claims(cis, n, "b", ["RBC", "PEARL"])}
    assert not claims["b.pearl_emits_least_of_learners"].holds


def _sysid(mv_72, rw_72, untrained, seeds=(0, 1, 2), no_change=(0.9, 1.0, 1.1), no_change_one_step=None):
    """A system-ID frame: each run's errors at 0, 3 and 72 h (one step ahead: a tenth), and
    its own "no change" errors (one step ahead: ``no_change_one_step``, else a tenth)."""
    rows = []
    for k, s in enumerate(seeds):
        for strategy, last in (("max_variance", mv_72), ("random_walk", rw_72)):
            nc1 = no_change[k] / 10 if no_change_one_step is None else no_change_one_step[k]
            for h, e in ((0, untrained[k]), (3, 2.0 + 0.1 * k), (72, last[k])):
                rows.append({"strategy": strategy, "seed": s, "hours": h, "error": e, "one_step": e / 10,
                             "no_change": no_change[k], "no_change_one_step": nc1})
    return pd.DataFrame(rows)


def test_system_id_claims():
    sysid = _sysid(mv_72=[0.5, 0.6, 0.55], rw_72=[1.5, 1.6, 1.4], untrained=[4.0, 4.2, 3.9])
    claims = {c.key: c for c in X.system_id_claims(sysid)}
    assert list(claims) == ["system_id.mv_beats_rw", "system_id.mv_beats_untrained", "system_id.mv_beats_no_change",
                            "system_id.mv_falls_with_data", "system_id.mv_beats_no_change_one_step"]
    # one step ahead at 3 h the model's 0.20-0.22 C loses to no change's 0.09-0.11 C; the rest hold
    assert [k for k, c in claims.items() if not c.holds] == ["system_id.mv_beats_no_change_one_step"]
    assert "after 72 h" in claims["system_id.mv_beats_rw"].evidence
    assert "After 3 h" in claims["system_id.mv_beats_no_change_one_step"].text
    worse = {c.key: c for c in X.system_id_claims(_sysid(mv_72=[0.5, 0.6, 0.55], rw_72=[1.5, 1.6, 1.4],
                                                         untrained=[4.0, 4.2, 3.9], no_change=(0.3, 0.35, 0.4)))}
    assert not worse["system_id.mv_beats_no_change"].holds
    beaten = {c.key: c for c in X.system_id_claims(_sysid(mv_72=[0.5, 0.6, 0.55], rw_72=[1.5, 1.6, 1.4],
                                                          untrained=[4.0, 4.2, 3.9],
                                                          no_change_one_step=(0.3, 0.31, 0.33)))}
    assert beaten["system_id.mv_beats_no_change_one_step"].holds, "0.20-0.22 C against 0.30-0.33 C, paired"
    one = _sysid(mv_72=[0.5], rw_72=[1.5], untrained=[4.0], seeds=(0,))
    single = {c.key: c for c in X.system_id_claims(one)}
    assert not any(single[k].holds for k in ("system_id.mv_beats_rw", "system_id.mv_beats_untrained",
                                             "system_id.mv_beats_no_change")), "one run: no CI, no verdict"
    assert single["system_id.mv_falls_with_data"].holds, "fewer than 3 points: the two ends' means"
    # the whole curve decides: an error that rises from 3 h to 24 h and falls at 72 h does not fall
    rows = [{"strategy": "max_variance", "seed": s, "hours": h, "error": e + 0.01 * s}
            for s in range(3) for h, e in ((0, 4.0), (3, 1.0), (6, 1.5), (12, 2.0), (24, 2.5), (72, 0.9))]
    rows += [{"strategy": "random_walk", "seed": s, "hours": h, "error": 1.0} for s in range(3) for h in (0, 3, 72)]
    bumpy = {c.key: c for c in X.system_id_claims(pd.DataFrame(rows).assign(one_step=0.1, no_change=1.0,
                                                                           no_change_one_step=0.2))}
    assert not bumpy["system_id.mv_falls_with_data"].holds
    assert "Spearman" in bumpy["system_id.mv_falls_with_data"].evidence


def test_record_writes_claims_in_order(tmp_path):
    from thesislib.report import Report

    report = Report(tmp_path, chapter=5, preset="smoke")
    X.record(report, [X.Claim("a", True, "A", "ev", "rule"), X.Claim("b", False, "B"),
                      X.Claim("c", False, "C", "one run each", "rule", decided=False)])
    assert list(report.claims) == ["a", "b", "c"]
    assert report.claims["a"] == {"holds": True, "state": "holds", "claim": "A", "evidence": "ev", "rule": "rule"}
    assert [report.claims[k]["state"] for k in "bc"] == ["does not hold", "not decided"]


def test_single_run_comparisons_are_not_decided():
    assert X.decided({("b", "A"): 1, ("b", "B"): 2}, "b", ("A", "B"))
    assert not X.decided({("b", "A"): 1, ("b", "B"): 1, ("b", "C"): 3}, "b", ("A", "C"), ("A", "B"))


def test_grid_covers_the_preset():
    bcfg = get_preset("smoke").buildings
    g = X.build_grid(bcfg, ["office_mediterranean", "mixed_use"], "mixed_use")
    controllers = [s.config.controller for s in g.building]
    n_sp, n_flow, n_supply = len(bcfg.frontier_setpoints), len(bcfg.frontier_flows), len(bcfg.frontier_supply)
    sweep = n_sp * n_flow * n_supply - 1 + n_sp - 1
    once = sum(c in X.DETERMINISTIC for c in bcfg.controllers)  # Constant and the RBC: one run each
    assert len(g.building) == (2 * (len(bcfg.controllers) - once) * bcfg.runs + 2 * once + 2 * bcfg.oracle_runs
                               + 3 * bcfg.decomposition_runs + sweep + 1)
    assert controllers.count("det_mppi") == bcfg.decomposition_runs
    assert {s.config.building for s in g.building if s.config.controller in ("prob_rs", "pearl_rw")} == {"mixed_use"}
    # the frontier: no second mid-range Constant, the AHU levels swept only where there are AHUs
    levels = {(s.config.building, s.config.constant_setpoint, s.config.constant_flow) for s in g.building
              if s.config.controller == "constant"}
    assert ("office_mediterranean", 0.5, 0.0) in levels and ("office_mediterranean", 0.5, 1.0) not in levels
    assert ("mixed_use", -0.5, 1.0) in levels
    sensitivity = [s.config for s in g.building if s.config.rbc_flow is not None]
    assert [(c.building, c.rbc_flow) for c in sensitivity] == [("mixed_use", 0.5)]
    assert X.label(sensitivity[0]) == "RBC, AHU flow 0.5"
    assert X.label(dataclasses.replace(sensitivity[0], controller="constant", constant_flow=0.5)) == X.SWEEP
    assert [s.config.strategy for s in g.system_id] == ["max_variance"] * bcfg.system_id_runs + [
        "random_walk"] * bcfg.system_id_runs


# ---------------------------------------------------------------------------- configs
def test_buildings_config_refuses_a_controller_or_climate_the_code_lacks():
    with pytest.raises(ValueError, match=r"BuildingsConfig.controllers must be one of .*'pearl'.*not 'dqn'"):
        BuildingsConfig(controllers=("pearl", "dqn"))
    with pytest.raises(ValueError, match=r"BuildingsConfig.climates must be one of .*'cold'.*not 'tropical'"):
        BuildingsConfig(climates=("tropical",))


@pytest.mark.parametrize("make, message", [
    (lambda: PEARLConfig(activation="gelu"), r"PEARLConfig.activation must be one of \('tanh', 'relu'\)"),
    (lambda: PEARLConfig(planner="cem"), r"PEARLConfig.planner must be one of"),
    (lambda: PEARLConfig(system_id="none"), r"PEARLConfig.system_id must be one of"),
    (lambda: PEARLConfig(discount=0.0), r"PEARLConfig.discount must lie in \(0, 1\]"),
    (lambda: PEARLConfig(candidates=0), r"PEARLConfig.candidates must be positive"),
    (lambda: PEARLConfig(history=-1), r"history and system_id_minutes must be >= 0"),
    (lambda: PEARLConfig(probabilistic=False), r"use system_id='random_walk'"),
    (lambda: PPOConfig(activation="sigmoid"), r"PPOConfig.activation must be one of"),
    (lambda: PPOConfig(gae_lambda=1.5), r"PPOConfig.gae_lambda must lie in \(0, 1\]"),
    (lambda: SACConfig(reward_scale=0.0), r"SACConfig.reward_scale must be positive"),
    (lambda: SACConfig(polyak=0.0), r"SACConfig.polyak must lie in"),
    (lambda: BuildingsConfig(controllers=("rbc", "dqn")), r"BuildingsConfig.controllers must be one of"),
    (lambda: BuildingsConfig(climates=("tropical",)), r"BuildingsConfig.climates must be one of"),
    (lambda: BuildingsConfig(runs=0), r"BuildingsConfig.runs must be positive"),
    (lambda: BuildingsConfig(system_id_hours=(0,)), r"at least one above 0"),
    (lambda: BuildingsConfig(start=(30, 2)), r"start must be a \(day, month\) of 2017"),
    (lambda: BuildingsConfig(frontier_setpoints=(0.0, 1.5)), r"frontier_setpoints must be actions in \[-1, 1\]"),
    (lambda: BuildingsConfig(frontier_flows=()), r"frontier_flows must be actions in \[-1, 1\]"),
    (lambda: BuildingsConfig(rbc_sensitivity_flow=2.0), r"rbc_sensitivity_flow is a flow fraction in \[0, 1\)"),
    (lambda: BuildingsConfig(rbc_sensitivity_flow=1.0), r"1 is the Appendix C RBC itself"),
])
def test_bad_chapter5_configs_are_clear_errors(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_every_chapter5_preset_config_is_valid_and_every_field_documented():
    import ast
    import inspect

    for name in ("smoke", "default", "full"):
        b = get_preset(name).buildings
        assert dataclasses.replace(b) == b  # __post_init__ passes
    for config in (PEARLConfig, PPOConfig, SACConfig, BuildingsConfig):
        cls = config.__name__
        tree = ast.parse(inspect.getsource(inspect.getmodule(config)))  # declared beside its reader
        [node] = [n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == cls]
        body = node.body
        for i, stmt in enumerate(body):
            if isinstance(stmt, ast.AnnAssign):
                doc = body[i + 1] if i + 1 < len(body) else None
                assert isinstance(doc, ast.Expr) and isinstance(doc.value, ast.Constant), \
                    f"{cls}.{stmt.target.id} has no docstring"
    fields = {f.name for c in (PEARLConfig, PPOConfig, SACConfig, BuildingsConfig) for f in dataclasses.fields(c)}
    assert not fields & {"emissions_phi", "control_step_minutes"}, "fields nothing reads are gone"


def test_comfort_metrics_cover_the_same_steps_as_emissions():
    """The commissioning hours count in no metric: a first day that is too warm only while
    the system is identified has no infraction, and the per-step share is reported too."""
    from thesislib.experiments import ch05_runs as BR
    from thesislib.envs.buildings.interface import STEPS_PER_DAY

    cfg = BR.BuildingRunConfig(controller="rbc", building="mixed_use", days=2)
    k = BR.commissioning_steps(cfg)
    assert 0 < k < STEPS_PER_DAY
    temps = np.full(2 * STEPS_PER_DAY, 21.0)
    temps[:k] = 40.0 + 30.0 * STEPS_PER_DAY / k  # day 1's mean over all its steps is far above 24 C
    temps[STEPS_PER_DAY + 5] = 30.0  # one evaluated step outside [19, 24] on day 2
    infos = [{"comfort_temperatures": [t], "energy_kwh": 1.0, "emissions_g": 10.0 * (i >= k), "reward": -1.0,
              "comfort_term": -2.0 * (i >= k) - 100.0 * (i < k), "carbon": 500.0} for i, t in enumerate(temps)]
    m = BR._metrics(infos, cfg)
    assert m["infraction_days_pct"] == 0.0
    assert m["infraction_steps_pct"] == pytest.approx(100 / (2 * STEPS_PER_DAY - k))
    assert m["emissions_t"] == pytest.approx(10.0 * (2 * STEPS_PER_DAY - k) / 1e6)
    assert m["comfort_penalty"] == pytest.approx(2.0 * (2 * STEPS_PER_DAY - k)), "the commissioning's term left out"

    assert m["reward"] == -(2 * STEPS_PER_DAY - k)
    assert "infraction_steps_pct" in X.METRICS


# ---------------------------------------------------------------------------- frontier
def _frontier_runs() -> pd.DataFrame:
    """A building with three Constant levels, Random (3 runs) and the RBC."""
    rows = []
    for sp, em, cp in ((-0.5, 1.0, 900.0), (0.0, 2.0, 100.0), (0.5, 3.0, 10.0)):
        rows.append({"controller": X.SWEEP if sp else "Constant", "constant_setpoint": sp, "emissions_t": em,
                     "comfort_penalty": cp, "seed": 0})
    rows += [{"controller": "Random", "constant_setpoint": 0.0, "emissions_t": 2.5 + d,
              "comfort_penalty": 300.0 + 10 * d, "seed": s} for s, d in enumerate((-0.1, 0.0, 0.1))]
    rows.append({"controller": "RBC", "constant_setpoint": 0.0, "emissions_t": 4.0, "comfort_penalty": 5.0, "seed": 0})
    return pd.DataFrame(rows).assign(building="b", constant_flow=0.0, constant_other=0.0)


def _with_pearl(emissions, comfort) -> pd.DataFrame:
    pearl = pd.DataFrame([{"controller": "PEARL", "constant_setpoint": 0.0, "constant_flow": 0.0,
                           "constant_other": 0.0, "emissions_t": e, "comfort_penalty": c, "seed": s, "building": "b"}
                          for s, (e, c) in enumerate(zip(emissions, comfort))])
    return pd.concat([_frontier_runs(), pearl])


def test_frontier_points_mark_the_pareto_front_and_who_dominates():
    pts = X.frontier_points(_with_pearl([2.5, 2.6, 2.7], [50.0, 55.0, 60.0]), "b").set_index("point")
    assert set(pts.index) == {"Constant (-0.5)", "Constant", "Constant (+0.5)", "Random", "RBC", "PEARL"}
    # Random (2.5 t, 300) is dominated by the mid-range Constant (2.0 t, 100); the other constants and the RBC trade off
    assert pts.loc["Random", "dominated_by"] == "Constant" and not pts.loc["Random", "on_front"]
    assert pts[pts.on_front].index.tolist() == ["Constant (-0.5)", "Constant", "Constant (+0.5)", "RBC"]
    assert pts.loc["PEARL", "learns"] and not pts.loc["PEARL", "on_front"]
    assert pts.loc["Random", "runs"] == 3 and pts.loc["Random", "emissions_low"] < 2.5 < pts.loc["Random",
                                                                                                   "emissions_high"]
    # between its points the front is linear in comfort: (10, 3 t) -> (100, 2 t) gives 2.5 t at 55
    assert X.front_emissions(pts.reset_index(), 55.0) == pytest.approx(2.5)
    assert X.front_emissions(pts.reset_index(), 5000.0) == pytest.approx(1.0), "beyond its last point: flat"
    assert np.isnan(X.front_emissions(pts.reset_index(), 1.0)), "more comfortable than any point: no front"


def test_frontier_claim_holds_only_below_the_interpolated_front_and_every_as_comfortable_point():
    # PEARL at ~2.2 t and a penalty up to ~60 (t interval): the front there is ~2.4 t, the points at least
    # as comfortable are the +0.5 Constant (3 t, 10) and the RBC (4 t, 5)
    beyond = X.frontier_claim(X.frontier_points(_with_pearl([2.15, 2.2, 2.25], [50.0, 55.0, 60.0]), "b"), "b")
    assert beyond.holds and beyond.decided and "not beaten" not in beyond.evidence
    # at ~2.6 t it beats both points but not the straight line between (10, 3 t) and (100, 2 t)
    above_line = X.frontier_claim(X.frontier_points(_with_pearl([2.55, 2.6, 2.65], [50.0, 55.0, 60.0]), "b"), "b")
    assert not above_line.holds and above_line.decided
    # at 3.5 t it is beaten by the +0.5 Constant, which is more comfortable and emits less
    inside = X.frontier_claim(X.frontier_points(_with_pearl([3.4, 3.5, 3.6], [50.0, 55.0, 60.0]), "b"), "b")
    assert not inside.holds and "not beaten: Constant (+0.5)" in inside.evidence
    # more comfortable than every non-learning point: nothing to compare with, not decided
    alone = X.frontier_claim(X.frontier_points(_with_pearl([9.0, 9.1, 9.2], [1.0, 1.1, 1.2]), "b"), "b")
    assert not alone.holds and not alone.decided and "no non-learning point is as comfortable" in alone.evidence
    once = X.frontier_claim(X.frontier_points(_with_pearl([2.2], [50.0]), "b"), "b")
    assert not once.decided, "one PEARL run: no interval, no verdict"
    assert X.frontier_claim(X.frontier_points(_frontier_runs(), "b"), "b") is None, "no PEARL: no claim"


def test_high_carbon_share_is_the_share_above_each_days_median():
    per_day = 4
    carbon = [100, 400, 300, 200] * 2
    kw = [1.0, 1.0, 2.0, 4.0, 0.0, 3.0, 1.0, 0.0]
    # above each day's median (250) are steps 1, 2 and 5, 6: 3 + 4 of 12 kW, pooled over the days
    assert X.high_carbon_share(kw, carbon, 0, per_day) == pytest.approx(100 * 7 / 12)
    # without the commissioning steps 0-1, day 1's median is over steps 2-3 (250): step 2 (2 kW) of 6, then 4 of 4
    assert X.high_carbon_share(kw, carbon, 2, per_day) == pytest.approx(100 * 6 / 10)
    assert np.isnan(X.high_carbon_share([0.0] * 8, carbon, 0, per_day)), "nothing drawn: no share"
    with pytest.raises(ValueError, match="equal, non-empty"):
        X.high_carbon_share(kw, carbon[:-1], 0, per_day)


def test_sanity_constant_holds_its_action_and_refuses_one_out_of_range():
    from thesislib.experiments import ch05_runs as BR

    class ThreeControls:
        thermostats, flows = np.array([True, True, False, False]), np.array([False, False, True, False])

    a = BR.constant_action(ThreeControls(), 0.3, 1.0, -0.5)
    np.testing.assert_allclose(a, [0.3, 0.3, 1.0, -0.5])
    c = BR.Sanity("constant", 4, seed=0, constant=a)
    np.testing.assert_allclose(c.act({}), a)
    assert BR.Sanity("constant", 3, seed=0).act({}).tolist() == [0.0, 0.0, 0.0], "mid-range by default"
    with pytest.raises(ValueError, match=r"3 values in \[-1, 1\]"):
        BR.Sanity("constant", 3, seed=0, constant=[0.0, 2.0, 0.0])
    with pytest.raises(ValueError, match=r"constant_setpoint is an action in \[-1, 1\]"):
        BR.run_building(BR.BuildingRunConfig(controller="constant", constant_setpoint=1.5))
