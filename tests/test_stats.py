import numpy as np
import pytest
from rliable import metrics as rm

from thesislib import stats


HAND = np.array([[1.0, 2.0], [0.0, 1.0], [3.0, 2.0], [1.0, 10.0]])  # 4 runs x 2 tasks


def test_iqm_by_hand():
    # sorted scores 0 1 1 1 2 2 3 10: drop the lowest and highest 2 -> mean(1, 1, 2, 2) = 1.5
    assert stats.iqm(HAND) == pytest.approx(1.5)


def test_other_aggregates_by_hand():
    assert stats.mean(HAND) == pytest.approx(20 / 8)
    assert stats.median(HAND) == pytest.approx(np.median([1.25, 3.75]))
    # min(score, 1): 1 1 0 1 1 1 1 1 -> mean 7/8, gap 1/8
    assert stats.optimality_gap(HAND, gamma=1.0) == pytest.approx(1 / 8)


def test_probability_of_improvement_by_hand():
    x = np.array([[2.0], [3.0]])
    y = np.array([[1.0], [3.0]])
    # pairs: (2>1) (2<3) (3>1) (3=3 -> 1/2): (1 + 0 + 1 + 0.5) / 4
    assert stats.probability_of_improvement(x, y) == pytest.approx(2.5 / 4)
    assert stats.probability_of_improvement(y, x) == pytest.approx(1.5 / 4)


def test_performance_profile_by_hand():
    np.testing.assert_allclose(stats.performance_profile(HAND, [0.5, 1.0, 2.5]), [7 / 8, 4 / 8, 2 / 8])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_point_estimates_match_rliable(seed):
    rng = np.random.default_rng(seed)
    x, y = rng.normal(size=(7, 5)), rng.normal(0.3, size=(6, 5))
    assert stats.iqm(x) == pytest.approx(rm.aggregate_iqm(x))
    assert stats.mean(x) == pytest.approx(rm.aggregate_mean(x))
    assert stats.median(x) == pytest.approx(rm.aggregate_median(x))
    assert stats.optimality_gap(x, 0.5) == pytest.approx(rm.aggregate_optimality_gap(x, 0.5))
    assert stats.probability_of_improvement(x, y) == pytest.approx(rm.probability_of_improvement(x, y))


def test_bootstrap_is_stratified_by_task():
    # task 0 always 0, task 1 always 1: every resample keeps one of each per run
    x = np.array([[0.0, 1.0]] * 5)
    boot = stats.stratified_bootstrap(x, np.mean, reps=50, rng=0)
    np.testing.assert_allclose(boot, 0.5)


def test_bootstrap_repeatable_and_close_to_rliable():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(10, 4))
    a = stats.interval_estimate(x, stats.iqm, reps=3000, rng=5)
    b = stats.interval_estimate(x, stats.iqm, reps=3000, rng=5)
    assert a == b, "same generator seed, same interval"
    point, (lo, hi) = a[0], a[1:]
    assert lo < point < hi
    pe, ie = stats.rliable_interval_estimates({"m": x}, lambda s: np.array([rm.aggregate_iqm(s)]),
                                              reps=3000, seed=0)
    assert pe["m"][0] == pytest.approx(point)
    r_lo, r_hi = ie["m"][:, 0]
    width = hi - lo
    assert abs(r_lo - lo) < 0.15 * width and abs(r_hi - hi) < 0.15 * width


def test_rliable_wrapper_is_repeatable_and_restores_global_rng():
    x = np.random.default_rng(0).normal(size=(8, 3))
    f = lambda s: np.array([rm.aggregate_iqm(s)])  # noqa: E731
    np.random.seed(123)
    before = np.random.random()
    np.random.seed(123)
    r1 = stats.rliable_interval_estimates({"m": x}, f, reps=200, seed=7)[1]["m"]
    after = np.random.random()
    r2 = stats.rliable_interval_estimates({"m": x}, f, reps=200, seed=7)[1]["m"]
    np.testing.assert_array_equal(r1, r2)
    assert before == after, "the caller's global RNG stream is left as it was"


def test_poi_interval_contains_point():
    rng = np.random.default_rng(0)
    p, lo, hi = stats.poi_interval(rng.normal(1, size=(6, 3)), rng.normal(size=(6, 3)), reps=500)
    assert lo <= p <= hi and p > 0.5


def test_aggregate_table():
    t = stats.aggregate_table({"A": HAND, "B": HAND + 1}, reps=200)
    assert list(t.index) == ["A", "B"]
    assert t.loc["A", "IQM"] == pytest.approx(1.5)
    assert (t["IQM low"] <= t["IQM"]).all() and (t["IQM"] <= t["IQM high"]).all()


@pytest.mark.parametrize("bad", [np.zeros((0, 2)), np.array([[np.nan, 1.0]]), np.zeros((2, 2, 2))])
def test_bad_scores_raise(bad):
    with pytest.raises(ValueError, match="scores"):
        stats.iqm(bad)


def test_mismatched_tasks_raise():
    with pytest.raises(ValueError, match="tasks"):
        stats.probability_of_improvement(np.zeros((3, 2)), np.zeros((3, 3)))


def test_contrast_interval_is_welchs_interval_and_its_satterthwaite_generalisation():
    import scipy.stats

    from thesislib.stats import contrast_interval

    a, b = np.array([1.0, 2.0, 4.0, 3.5]), np.array([0.0, 0.5, 1.0, 3.0, 2.0, 1.0])
    c, lo, hi = contrast_interval([a, b], [1, -1])
    welch = scipy.stats.ttest_ind(a, b, equal_var=False).confidence_interval()
    assert c == pytest.approx(a.mean() - b.mean()) and (lo, hi) == pytest.approx((welch.low, welch.high))
    # four groups, weights +-1/2: SE^2 = sum w^2 s^2 / n, Welch-Satterthwaite degrees of freedom
    groups = [a, b, a + 1.0, b * 2.0]
    w = np.array([0.5, -0.5, 0.5, -0.5])
    parts = np.array([wi ** 2 * g.var(ddof=1) / g.size for wi, g in zip(w, groups)])
    nu = parts.sum() ** 2 / sum(p ** 2 / (g.size - 1) for p, g in zip(parts, groups))
    half = scipy.stats.t.ppf(0.975, nu) * np.sqrt(parts.sum())
    est = sum(wi * g.mean() for wi, g in zip(w, groups))
    assert contrast_interval(groups, w) == pytest.approx((est, est - half, est + half))
    assert contrast_interval([[1.0], b], [1, -1]) == (1.0 - b.mean(),) * 3, "one run: the point, no interval"
    with pytest.raises(ValueError, match="one weight per non-empty group"):
        contrast_interval([a, b], [1.0])
