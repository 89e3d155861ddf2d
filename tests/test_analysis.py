"""rlgrad.analysis checked against scipy, not against a copy of its own code: the probability of
improvement against the Mann-Whitney U, the IQM against the 25 % trimmed mean, the bootstrap
against ``scipy.stats.bootstrap`` (percentile method); and the report's one list of blocks laid
out for stdout and for report.md."""

import inspect
import math

import numpy as np
import pytest
from scipy.stats import bootstrap, mannwhitneyu, trim_mean

from rlgrad.analysis.render import MARKDOWN, Heading, Image, Items, Paragraph, Table, to_markdown, to_text
from rlgrad.analysis.runs import aggregate_trial
from rlgrad.analysis.stats import (
    bootstrap_ci,
    iqm,
    iqm_difference_rows,
    iqm_rows,
    mean_rows,
    probability_of_improvement,
    probability_rows,
)

RESAMPLES = 50_000  # Monte Carlo error of a 2.5 % quantile: about 0.5 % of the interval's width
WIDTH_TOLERANCE = 0.03  # of scipy's interval's width: 6 such errors


# ---- probability of improvement ----------------------------------------------------------------
@pytest.mark.parametrize("n, m", [(1, 1), (3, 7), (10, 10), (25, 13)])
@pytest.mark.parametrize("ties", [True, False])
def test_probability_of_improvement_is_the_mann_whitney_u_over_n_m(n, m, ties):
    rng = np.random.default_rng(n * 100 + m)
    draw = (lambda size: rng.integers(0, 4, size=size)) if ties else (lambda size: rng.normal(size=size))
    x, y = draw(n).astype(float), draw(m).astype(float)
    # U counts the pairs with x > y, and half the tied pairs: P(X > Y) + P(X = Y) / 2 = U / (n m)
    u = mannwhitneyu(x, y, alternative="two-sided").statistic
    assert probability_of_improvement(x, y) == pytest.approx(u / (n * m), rel=1e-12)
    assert probability_of_improvement(x, y) + probability_of_improvement(y, x) == pytest.approx(1.0)
    rows = probability_rows(np.stack([x, x[::-1]]), np.stack([y, y + 1.0]))
    np.testing.assert_allclose(rows, mannwhitneyu(np.stack([x, x[::-1]]), np.stack([y, y + 1.0]), axis=1).statistic
                               / (n * m), rtol=1e-12)


# ---- IQM ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("n", [4, 8, 12, 40, 100])
def test_the_iqm_of_a_multiple_of_4_is_the_mean_of_the_middle_half(n):
    x = np.random.default_rng(n).normal(size=n)
    assert iqm(x) == pytest.approx(trim_mean(x, 0.25), rel=1e-12)
    assert iqm(x) == pytest.approx(np.sort(x)[n // 4: 3 * n // 4].mean(), rel=1e-12)  # exactly n/2 kept
    batch = np.random.default_rng(n + 1).normal(size=(5, n))
    np.testing.assert_allclose(iqm_rows(batch), trim_mean(batch, 0.25, axis=1), rtol=1e-12)


@pytest.mark.parametrize("n", [1, 2, 3, 5, 6, 7, 9, 10, 11])
def test_the_iqm_of_other_sizes_cuts_floor_n_over_4_as_scipy_does(n):
    # Otherwise floor(n/4) values are cut from each end, as scipy (and rliable, which calls it)
    # does: the middle kept is more than half (3 of 5, 5 of 7), and below 4 values it is the mean.
    x = np.random.default_rng(n).normal(size=n)
    cut = n // 4
    assert n - 2 * cut > n / 2
    assert iqm(x) == pytest.approx(trim_mean(x, 0.25), rel=1e-12)
    assert iqm(x) == pytest.approx(np.sort(x)[cut:n - cut].mean(), rel=1e-12)
    if n < 4:
        assert iqm(x) == pytest.approx(x.mean(), rel=1e-12)


def test_iqm_of_an_outlier_seed_of_five():
    assert iqm([1.0, 2.0, 3.0, 4.0, 100.0]) == trim_mean([1.0, 2.0, 3.0, 4.0, 100.0], 0.25) == 3.0


# ---- the bootstrap -----------------------------------------------------------------------------
def scipy_interval(statistic, *samples, confidence=0.95, paired=False, seed=1) -> tuple[float, float]:
    """scipy's percentile bootstrap: each sample resampled on its own (unless ``paired``)."""
    seeding = "rng" if "rng" in inspect.signature(bootstrap).parameters else "random_state"  # scipy < 1.15
    result = bootstrap(samples, statistic, n_resamples=RESAMPLES, method="percentile", vectorized=True,
                       paired=paired, confidence_level=confidence, **{seeding: np.random.default_rng(seed)})
    return float(result.confidence_interval.low), float(result.confidence_interval.high)


def scipy_mean(x, axis=-1):
    return np.mean(x, axis=axis)


def scipy_iqm_difference(x, y, axis=-1):
    return trim_mean(x, 0.25, axis=axis) - trim_mean(y, 0.25, axis=axis)


def scipy_probability(x, y, axis=-1):
    return mannwhitneyu(x, y, axis=axis).statistic / (x.shape[axis] * y.shape[axis])


def seeds(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Final returns of 12 and 10 seeds, rounded as returns often are (ties)."""
    rng = np.random.default_rng(seed)
    return rng.normal(400, 60, size=12).round(), rng.normal(330, 80, size=10).round()


def assert_close_intervals(ours, theirs, tolerance):
    assert ours[0] == pytest.approx(theirs[0], abs=tolerance) and ours[1] == pytest.approx(theirs[1], abs=tolerance), \
        f"ours {ours}, scipy's {theirs}, tolerance {tolerance}"


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("name", ["mean", "iqm difference", "probability of improvement"])
def test_bootstrap_ci_is_scipys_percentile_bootstrap(name, seed):
    x, y = seeds(seed)
    ours_statistic, theirs_statistic, samples = {
        "mean": (mean_rows, scipy_mean, (x,)),
        "iqm difference": (iqm_difference_rows, scipy_iqm_difference, (x, y)),
        "probability of improvement": (probability_rows, scipy_probability, (x, y)),
    }[name]
    theirs = scipy_interval(theirs_statistic, *samples, seed=seed + 10)
    ours = bootstrap_ci(ours_statistic, *samples, reps=RESAMPLES, seed=seed)
    tolerance = WIDTH_TOLERANCE * (theirs[1] - theirs[0])
    if name == "probability of improvement":  # it takes the values k / (n m): its quantiles can be one apart
        tolerance = max(tolerance, 2 / (x.size * y.size))
    assert_close_intervals(ours, theirs, tolerance)


def test_the_bootstrap_check_tells_another_interval_apart():
    # The tolerance is tight enough to fail on a 90 % interval, and on resampling both groups with
    # the same indices (scipy's paired=True) where each group is resampled on its own.
    x, y = seeds(0)
    theirs = scipy_interval(scipy_iqm_difference, x, y)
    tolerance = WIDTH_TOLERANCE * (theirs[1] - theirs[0])
    with pytest.raises(AssertionError):
        assert_close_intervals(bootstrap_ci(iqm_difference_rows, x, y, confidence=0.9, reps=RESAMPLES), theirs,
                               tolerance)
    close = x + np.random.default_rng(2).normal(0, 5, size=x.size)  # a second run of each seed, nearly the same
    independent = scipy_interval(scipy_iqm_difference, x, close)
    ours = bootstrap_ci(iqm_difference_rows, x, close, reps=RESAMPLES)
    assert_close_intervals(ours, independent, WIDTH_TOLERANCE * (independent[1] - independent[0]))
    paired = scipy_interval(scipy_iqm_difference, x, close, paired=True)
    assert paired[1] - paired[0] < 0.5 * (ours[1] - ours[0])


def test_bootstrap_ci_leaves_out_missing_runs_and_is_deterministic():
    assert bootstrap_ci(mean_rows, [1.0, None, math.nan, 3.0]) == bootstrap_ci(mean_rows, [1.0, 3.0])
    assert all(math.isnan(v) for v in bootstrap_ci(probability_rows, [1.0, 2.0], [None]))
    x, y = seeds(3)
    assert bootstrap_ci(probability_rows, x, y, seed=4) == bootstrap_ci(probability_rows, x, y, seed=4)
    assert bootstrap_ci(probability_rows, x, y, seed=4) != bootstrap_ci(probability_rows, x, y, seed=5)


def test_a_trials_aggregate_of_its_seeds():
    values = [3.0, 1.0, 100.0, 2.0, 4.0]
    assert aggregate_trial(values, "mean") == pytest.approx(np.mean(values))
    assert aggregate_trial(values, "min") == 1.0
    assert aggregate_trial(values, "iqm") == pytest.approx(trim_mean(values, 0.25))


# ---- one report, two layouts -------------------------------------------------------------------
def test_one_list_of_blocks_is_laid_out_for_stdout_and_for_markdown():
    blocks = [Heading("rlgrad report", level=1, only=MARKDOWN), Paragraph("2 runs (under `out`)"),
              Heading("CartPole-v1: 2 runs"), Table(["group", "runs"], [["a|b", "2/2"]]),
              Items("not included", ["x [a]: failed"], code=True), Items("vs the baseline", ["a beats b"]),
              Paragraph("what the columns mean", only=MARKDOWN), Image("curves", "curves.png")]
    assert to_text(blocks) == ("2 runs (under out)\n\n"
                               "CartPole-v1: 2 runs\ngroup  runs\n-----  ----\na|b    2/2\n\n"
                               "not included:\n  x [a]: failed\n\nvs the baseline:\n  a beats b")
    assert to_markdown(blocks) == ("# rlgrad report\n\n2 runs (under `out`)\n\n## CartPole-v1: 2 runs\n\n"
                                   "| group | runs |\n|---|---|\n| a\\|b | 2/2 |\n\n"
                                   "Not included:\n\n- `x [a]: failed`\n\nVs the baseline:\n\n- a beats b\n\n"
                                   "what the columns mean\n\n![curves](curves.png)\n")
