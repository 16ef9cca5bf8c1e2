"""RL evaluation statistics in the style of rliable (Agarwal et al., 2021).

The thesis reports interquartile means (IQM) with stratified-bootstrap 95% confidence
intervals, performance profiles, optimality gaps and probabilities of improvement
(Chapter 3, "Evaluation Protocol"). Every function takes a score matrix of shape
``(num_runs, num_tasks)``.

The point estimates are pure numpy and agree exactly with ``rliable.metrics``. The
bootstrap draws from an explicit ``numpy.random.Generator``: rliable 1.2.0's
``StratifiedBootstrap`` draws its indices from numpy's *global* RNG, so its
``random_state`` argument alone does not make intervals repeatable.
:func:`rliable_interval_estimates` wraps rliable with the global RNG seeded (and restored)
for cross-checks.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np
import scipy.stats

Aggregate = Callable[[np.ndarray], float]


def _matrix(scores) -> np.ndarray:
    x = np.asarray(scores, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.size == 0:
        raise ValueError(f"scores must be a non-empty (num_runs, num_tasks) matrix, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("scores contain NaN or infinite values")
    return x


# ----------------------------------------------------------------------------- aggregates
def iqm(scores) -> float:
    """Interquartile mean: the mean of the middle 50% of all run x task scores."""
    return float(scipy.stats.trim_mean(_matrix(scores), proportiontocut=0.25, axis=None))


def mean(scores) -> float:
    return float(np.mean(_matrix(scores)))


def median(scores) -> float:
    """Median over tasks of the per-task mean score (rliable's ``aggregate_median``)."""
    return float(np.median(np.mean(_matrix(scores), axis=0)))


def optimality_gap(scores, gamma: float = 1.0) -> float:
    """How far scores fall short of ``gamma`` on average (scores above it count as gamma)."""
    return float(gamma - np.mean(np.minimum(_matrix(scores), gamma)))


AGGREGATES: dict[str, Aggregate] = {
    "IQM": iqm, "Mean": mean, "Median": median, "Optimality gap": optimality_gap,
}


def probability_of_improvement(scores_x, scores_y) -> float:
    """P(X > Y): per task, the Mann-Whitney U statistic over (m * n) pairs (ties count
    1/2), averaged over tasks."""
    x, y = _matrix(scores_x), _matrix(scores_y)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"X has {x.shape[1]} tasks and Y {y.shape[1]}")
    per_task = []
    for j in range(x.shape[1]):
        greater = (x[:, j, None] > y[None, :, j]).sum()
        ties = (x[:, j, None] == y[None, :, j]).sum()
        per_task.append((greater + 0.5 * ties) / (x.shape[0] * y.shape[0]))
    return float(np.mean(per_task))


def performance_profile(scores, taus: Sequence[float]) -> np.ndarray:
    """Fraction of run x task scores strictly above each threshold tau."""
    x = _matrix(scores)
    return np.array([np.mean(x > t) for t in taus])


# ------------------------------------------------------------------------------ bootstrap
def stratified_bootstrap(scores, statistic: Callable[[np.ndarray], float | np.ndarray], *,
                         reps: int = 2000, rng: np.random.Generator | int = 0) -> np.ndarray:
    """Bootstrap replicates of ``statistic``: runs resampled with replacement within each
    task (the strata), as in rliable's ``StratifiedBootstrap``. Shape ``(reps, ...)``."""
    x = _matrix(scores)
    rng = np.random.default_rng(rng)
    n, m = x.shape
    cols = np.arange(m)
    out = [np.asarray(statistic(x[rng.integers(0, n, size=(n, m)), cols])) for _ in range(reps)]
    return np.stack(out)


def interval_estimate(scores, statistic: Aggregate = iqm, *, reps: int = 2000,
                      confidence: float = 0.95, rng: np.random.Generator | int = 0
                      ) -> tuple[float, float, float]:
    """``(point, low, high)``: the statistic and its percentile stratified-bootstrap CI."""
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
    point = float(statistic(_matrix(scores)))
    boot = stratified_bootstrap(scores, statistic, reps=reps, rng=rng)
    alpha = (1 - confidence) / 2
    low, high = np.percentile(boot, [100 * alpha, 100 * (1 - alpha)])
    return point, float(low), float(high)


def t_interval(values, confidence: float = 0.95) -> tuple[float, float, float]:
    """``(mean, low, high)``: the mean of independent runs and its Student-t interval,
    ``mean ± t_{(1+c)/2, n-1} s / √n``, which keeps its coverage at the few runs a
    building study affords (a percentile bootstrap of two runs is their min and max).
    One run (or identical runs) gives the point itself: no interval, no verdict."""
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
    x = np.asarray(values, float).ravel()
    if x.size == 0:
        raise ValueError("t_interval needs at least one value")
    m = float(x.mean())
    if x.size < 2:
        return m, m, m
    half = float(scipy.stats.t.ppf((1 + confidence) / 2, x.size - 1) * x.std(ddof=1) / np.sqrt(x.size))
    return m, m - half, m + half


def contrast_interval(groups: Sequence, weights: Sequence[float], confidence: float = 0.95
                      ) -> tuple[float, float, float]:
    """``(c, low, high)``: the contrast ``c = sum_i w_i mean_i`` of independent groups of runs
    and its Welch interval, ``c ± t_{(1+conf)/2, nu} SE`` with ``SE^2 = sum_i w_i^2 s_i^2 /
    n_i`` and the Welch-Satterthwaite ``nu = SE^4 / sum_i (w_i^2 s_i^2 / n_i)^2 / (n_i - 1)``.
    With two groups and weights (1, -1) it is Welch's interval of a difference of means.
    A group of one run has no variance to estimate: the point, no interval."""
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
    xs = [np.asarray(g, float).ravel() for g in groups]
    w = np.asarray(weights, float)
    if len(xs) != w.size or not xs or any(x.size == 0 for x in xs):
        raise ValueError(f"contrast_interval needs one weight per non-empty group, got {len(xs)} groups "
                         f"and {w.size} weights")
    c = float(sum(wi * x.mean() for wi, x in zip(w, xs)))
    if any(x.size < 2 for x in xs):
        return c, c, c
    parts = np.array([wi ** 2 * x.var(ddof=1) / x.size for wi, x in zip(w, xs)])
    se2 = float(parts.sum())
    if se2 == 0:
        return c, c, c
    nu = se2 ** 2 / float(sum(p ** 2 / (x.size - 1) for p, x in zip(parts, xs)))
    half = float(scipy.stats.t.ppf((1 + confidence) / 2, nu) * np.sqrt(se2))
    return c, c - half, c + half


def spearman_interval(x, y, *, reps: int = 2000, confidence: float = 0.95,
                      rng: np.random.Generator | int = 0) -> tuple[float, float, float]:
    """``(rho, low, high)``: Spearman's rank correlation of the pairs ``(x_i, y_i)`` and its
    percentile-bootstrap CI over pairs (resamples with one distinct x are skipped): a
    monotonicity test that looks at the whole curve, not only its two ends."""
    x, y = np.asarray(x, float).ravel(), np.asarray(y, float).ravel()
    if x.shape != y.shape or x.size < 3:
        raise ValueError(f"spearman_interval needs >= 3 pairs of equal length, got {x.size} and {y.size}")
    rho = float(scipy.stats.spearmanr(x, y)[0])
    rng = np.random.default_rng(rng)
    boot = []
    for _ in range(reps):
        i = rng.integers(0, x.size, x.size)
        if np.unique(x[i]).size > 1 and np.unique(y[i]).size > 1:
            boot.append(scipy.stats.spearmanr(x[i], y[i])[0])
    alpha = (1 - confidence) / 2
    low, high = np.percentile(boot, [100 * alpha, 100 * (1 - alpha)]) if boot else (rho, rho)
    return rho, float(low), float(high)


def poi_interval(scores_x, scores_y, *, reps: int = 2000, confidence: float = 0.95,
                 rng: np.random.Generator | int = 0) -> tuple[float, float, float]:
    """Probability of improvement with a CI from independent stratified resampling of X and Y."""
    x, y = _matrix(scores_x), _matrix(scores_y)
    rng = np.random.default_rng(rng)
    cols = np.arange(x.shape[1])
    boot = [probability_of_improvement(x[rng.integers(0, x.shape[0], size=x.shape), cols],
                                       y[rng.integers(0, y.shape[0], size=y.shape), cols])
            for _ in range(reps)]
    alpha = (1 - confidence) / 2
    low, high = np.percentile(boot, [100 * alpha, 100 * (1 - alpha)])
    return probability_of_improvement(x, y), float(low), float(high)


def aggregate_table(score_dict: Mapping[str, np.ndarray], *, reps: int = 2000,
                    confidence: float = 0.95, seed: int = 0):
    """A DataFrame: one row per method, IQM/Mean/Median/Optimality gap with CIs."""
    import pandas as pd

    rows = []
    for method, scores in score_dict.items():
        row = {"method": method}
        for k, (name, fn) in enumerate(AGGREGATES.items()):
            p, lo, hi = interval_estimate(scores, fn, reps=reps, confidence=confidence,
                                          rng=np.random.default_rng([seed, k]))
            row[name], row[f"{name} low"], row[f"{name} high"] = p, lo, hi
        rows.append(row)
    return pd.DataFrame(rows).set_index("method")


# -------------------------------------------------------------------------- rliable bridge
def rliable_interval_estimates(score_dict: Mapping[str, np.ndarray], func, *, reps: int = 2000,
                               confidence: float = 0.95, seed: int = 0):
    """``rliable.library.get_interval_estimates`` made repeatable: numpy's global RNG is
    seeded for the call and restored afterwards."""
    from rliable import library as rly

    state = np.random.get_state()
    np.random.seed(seed)
    try:
        return rly.get_interval_estimates(dict(score_dict), func, reps=reps,
                                          confidence_interval_size=confidence)
    finally:
        np.random.set_state(state)
