"""The statistics of a report: pure functions of plain numbers (numpy only), testable without files.

Over the seeds of a group: :func:`mean_std`, :func:`median`, :func:`iqm`. One group against
another: :func:`probability_of_improvement`, and :func:`compare`, which gives both comparisons
with their intervals. Confidence intervals: :func:`bootstrap_ci`, the one bootstrap, for any
statistic of one or more samples (modelled on rliable's ``get_interval_estimates``);
:func:`bootstrap_band` is it at every point of a curve. Curves: :func:`interpolate_curve`,
:func:`common_grid`, :func:`rolling_mean`, :func:`training_curve`.

Functions named ``*_rows`` are statistics vectorized over resamples, as :func:`bootstrap_ci`
calls them: every sample's resamples at once, ``[reps, n]``, to ``[reps]``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

CONFIDENCE = 0.95
RESAMPLES = 2000
GRID_POINTS = 100
MIN_SEEDS = 3  # below this many finished runs per group a comparison is noise
TRAIN_WINDOW = 10  # curve=train: each run's episode returns smoothed over this many episodes


def _values(values) -> np.ndarray:
    """The numbers of ``values`` as a float array, None and NaN left out."""
    x = np.asarray([v for v in values if v is not None], dtype=float)
    return x[~np.isnan(x)]


def mean_std(values) -> tuple[float, float]:
    """Mean and sample standard deviation (ddof=1) over seeds; std is NaN for a single value.

    >>> mean_std([1.0, 2.0, 3.0])
    (2.0, 1.0)
    """
    x = np.asarray([v for v in values if v is not None], dtype=float)
    if x.size == 0:
        return math.nan, math.nan
    return float(x.mean()), float(x.std(ddof=1)) if x.size > 1 else math.nan


def median(values) -> float:
    x = [v for v in values if v is not None]
    return float(np.median(x)) if x else math.nan


def iqm_rows(samples) -> np.ndarray:
    """The IQM of every row of ``samples`` (``[rows, n]``, no NaN): see :func:`iqm`."""
    x = np.sort(np.asarray(samples, dtype=float), axis=-1)
    n = x.shape[-1]
    cut = int(0.25 * n)
    return x[..., cut:n - cut].mean(axis=-1)


def iqm(values) -> float:
    """Interquartile mean: the mean of the middle 50 % (``floor(n/4)`` values cut from each end).

    The same as ``scipy.stats.trim_mean(values, 0.25)`` (and rliable's IQM); when ``n`` is not a
    multiple of 4 the middle kept is more than half (3 of 5), and below 4 values nothing is cut
    and it is the plain mean.

    >>> iqm([0.0, 1.0, 2.0, 100.0])
    1.5
    """
    x = np.asarray([v for v in values if v is not None], dtype=float)
    return float(iqm_rows(x[None])[0]) if x.size else math.nan


def mean_rows(samples) -> np.ndarray:
    """The mean over runs of every resample, ``[reps, n, ...]`` -> ``[reps, ...]``: the statistic
    of :func:`bootstrap_ci` for a CI of the mean."""
    return np.asarray(samples).mean(axis=1)


def probability_rows(x, y) -> np.ndarray:
    """P(X > Y) (ties 1/2) for every row pair of ``x`` ``[r, n]`` and ``y`` ``[r, m]``."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    out = np.empty(x.shape[0])
    chunk = max(1, 4_000_000 // (x.shape[1] * y.shape[1]))  # bounds the [chunk, n, m] comparison
    for start in range(0, x.shape[0], chunk):
        diff = x[start:start + chunk, :, None] - y[start:start + chunk, None, :]
        out[start:start + chunk] = ((diff > 0) + 0.5 * (diff == 0)).mean(axis=(1, 2))
    return out


def iqm_difference_rows(x, y) -> np.ndarray:
    """``IQM(x) - IQM(y)`` for every row pair of ``x`` ``[r, n]`` and ``y`` ``[r, m]``."""
    return iqm_rows(x) - iqm_rows(y)


def probability_of_improvement(x, y) -> float:
    """P(X > Y): the chance that a random seed of ``x`` beats a random seed of ``y``, ties 1/2.

    The Mann-Whitney U statistic of ``x`` over ``y`` divided by ``n * m``, as rliable's
    probability of improvement (None and NaN values are left out; NaN if either side is empty).

    >>> probability_of_improvement([1, 2, 3], [0, 0, 0])
    1.0
    >>> probability_of_improvement([1, 2], [1, 3])  # pairs 1v1, 1v3, 2v1, 2v3: (0.5 + 0 + 1 + 0) / 4
    0.375
    """
    x, y = _values(x), _values(y)
    if x.size == 0 or y.size == 0:
        return math.nan
    return float(probability_rows(x[None], y[None])[0])


def _runs(sample) -> np.ndarray:
    """A sample as a float array of runs along its first axis; a run holding None or NaN left out."""
    x = np.asarray(sample, dtype=float)
    return x[~np.isnan(x).any(axis=tuple(range(1, x.ndim)))]


def bootstrap_ci(statistic, *samples, confidence: float = CONFIDENCE, reps: int = RESAMPLES,
                 seed: int | np.random.Generator = 0) -> tuple[Any, Any]:
    """Percentile-bootstrap confidence interval of ``statistic(*samples)``.

    Each sample (its runs along the first axis) is resampled with replacement on its own, ``reps``
    times, as rliable resamples each task's runs: two groups are never drawn with shared indices.
    The interval is the ``(1 - confidence) / 2`` and ``(1 + confidence) / 2`` quantiles of the
    statistic over the resamples. ``statistic`` is vectorized: it is given every sample's
    resamples at once, ``[reps, n, ...]`` each, and returns ``[reps]`` (the interval is two
    floats) or ``[reps, k]`` (two arrays: an interval per value). A run holding None or NaN is
    left out; a sample with no run left gives NaN. Deterministic for a given ``seed`` (or
    Generator, whose draws continue).

    >>> bootstrap_ci(mean_rows, [7.0, None])
    (7.0, 7.0)
    >>> bootstrap_ci(iqm_difference_rows, [5, 5, 5], [2, 2, 2, 2])
    (3.0, 3.0)
    """
    rng = np.random.default_rng(seed)
    runs = [_runs(sample) for sample in samples]
    if any(len(r) == 0 for r in runs):
        return math.nan, math.nan
    resampled = [r[rng.integers(0, len(r), size=(reps, len(r)))] for r in runs]
    alpha = (1.0 - confidence) / 2
    low, high = np.quantile(statistic(*resampled), [alpha, 1.0 - alpha], axis=0)
    return (float(low), float(high)) if np.ndim(low) == 0 else (low, high)


def bootstrap_band(samples, confidence: float = CONFIDENCE, reps: int = RESAMPLES,
                   seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """:func:`bootstrap_ci` of the mean over runs at every point of curves ``[runs, points]``.

    NaN marks a point a run does not cover, and each point's interval is computed from the runs
    that cover it. Columns with the same coverage share their resampled run indices, so a band is
    smooth along a curve. With one run the interval is that run's value.
    """
    samples = np.asarray(samples, dtype=float)
    if samples.ndim == 1:
        samples = samples[:, None]
    runs, points = samples.shape
    low, high = np.full(points, np.nan), np.full(points, np.nan)
    if runs == 0:
        return low, high
    rng = np.random.default_rng(seed)
    covered = ~np.isnan(samples)
    patterns, which = np.unique(covered.T, axis=0, return_inverse=True)
    for p, pattern in enumerate(patterns):
        rows = np.flatnonzero(pattern)
        if rows.size == 0:
            continue
        cols = np.flatnonzero(which.reshape(-1) == p)
        low[cols], high[cols] = bootstrap_ci(mean_rows, samples[np.ix_(rows, cols)], confidence=confidence,
                                             reps=reps, seed=rng)
    return low, high


def compare(x, y, min_seeds: int = MIN_SEEDS, seed: int = 0) -> dict:
    """A group's values ``x`` against the baseline's ``y``: the numbers of one comparison.

    ``runs``/``baseline_runs`` count the values; below ``min_seeds`` on either side the
    statistics are NaN (``meaningful`` is False): a bootstrap over one or two seeds says nothing.
    """
    x, y = _values(x), _values(y)
    out = {"runs": int(x.size), "baseline_runs": int(y.size), "meaningful": min(x.size, y.size) >= min_seeds,
           "prob_improvement": math.nan, "prob_improvement_low": math.nan, "prob_improvement_high": math.nan,
           "iqm_difference": math.nan, "iqm_difference_low": math.nan, "iqm_difference_high": math.nan}
    if out["meaningful"]:
        out["prob_improvement"] = probability_of_improvement(x, y)
        out["prob_improvement_low"], out["prob_improvement_high"] = bootstrap_ci(probability_rows, x, y, seed=seed)
        out["iqm_difference"] = iqm(x) - iqm(y)
        out["iqm_difference_low"], out["iqm_difference_high"] = bootstrap_ci(iqm_difference_rows, x, y, seed=seed)
    return out


# ---- curves ------------------------------------------------------------------------------------
def interpolate_curve(steps, values, grid, hold_last: bool = False) -> np.ndarray:
    """``values`` at ``steps`` linearly interpolated onto ``grid``; NaN outside the run's steps.

    ``hold_last`` carries the last value to the right: for runs that stopped early because they
    were solved, whose policy would have stayed at that level.
    """
    steps, values, grid = (np.asarray(a, dtype=float) for a in (steps, values, grid))
    out = np.full(grid.shape, np.nan)
    if steps.size == 0:
        return out
    order = np.argsort(steps, kind="stable")
    steps, values = steps[order], values[order]
    inside = (grid >= steps[0]) & (grid <= steps[-1])
    out[inside] = np.interp(grid[inside], steps, values)
    if hold_last:
        out[grid > steps[-1]] = values[-1]
    return out


def common_grid(curves: list[tuple[np.ndarray, np.ndarray]], points: int = GRID_POINTS) -> np.ndarray:
    """Evenly spaced steps from the earliest to the latest evaluation of any run."""
    firsts = [s.min() for s, _ in curves if len(s)]
    lasts = [s.max() for s, _ in curves if len(s)]
    if not firsts:
        return np.zeros(0)
    start, stop = min(firsts), max(lasts)
    return np.array([start]) if stop <= start else np.linspace(start, stop, points)


def rolling_mean(values, window: int) -> np.ndarray:
    """Trailing mean over the last ``window`` values (over the values so far at the start).

    >>> rolling_mean([1, 2, 3, 4], 2).tolist()
    [1.0, 1.5, 2.5, 3.5]
    """
    x = np.asarray(values, dtype=float)
    total = np.concatenate([[0.0], np.cumsum(x)])
    count = np.arange(1, x.size + 1)
    return (total[1:] - total[np.maximum(count - window, 0)]) / np.minimum(count, window)


def training_curve(steps, returns, window: int = TRAIN_WINDOW) -> tuple[np.ndarray, np.ndarray]:
    """Per-episode training returns -> one point per step at which episodes ended.

    Episodes in step order (file order within a step), smoothed by :func:`rolling_mean`; several
    episodes end at the same step (one update, several envs or workers), and the point there is the
    mean of the last ``window`` episodes finished by then. Given episode numbers for ``steps``
    (``x=episodes``), every episode is a point.

    >>> [a.tolist() for a in training_curve([10, 10, 20], [1.0, 3.0, 5.0], window=2)]
    [[10.0, 20.0], [2.0, 4.0]]
    """
    steps, returns = np.asarray(steps, dtype=float), np.asarray(returns, dtype=float)
    if steps.size == 0:
        return steps, returns
    order = np.argsort(steps, kind="stable")
    steps, smoothed = steps[order], rolling_mean(returns[order], window)
    last = np.append(steps[1:] != steps[:-1], True)  # the last episode of every step
    return steps[last], smoothed[last]
