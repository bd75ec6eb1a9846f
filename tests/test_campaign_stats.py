"""Campaign statistics (ftaic.campaign.stats) against independent oracles.

* Wilson interval: statsmodels' ``proportion_confint(method="wilson")`` to 1e-12, and the
  frequentist coverage of a seeded binomial simulation;
* percentile bootstrap: ``scipy.stats.bootstrap(method="percentile")`` — identical numbers on
  the same generator stream, within a Monte Carlo tolerance on independent streams;
* ROC points: a hand-counted example and a brute-force broadcast count (hypothesis).

Synthetic data only; the module takes a few seconds.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats
from statsmodels.stats.proportion import proportion_confint

from ftaic.campaign import stats as campaign_stats
from ftaic.campaign.stats import (
    bootstrap_mean_interval,
    bootstrap_median_interval,
    rate_summary,
    roc_points,
    wilson_interval,
)

WILSON_ATOL = 1e-12

# --------------------------------------------------------------------------- Wilson interval


@pytest.mark.parametrize(
    ("k", "n"),
    [(0, 1), (1, 1), (0, 2), (1, 2), (2, 2), (0, 10), (3, 10), (10, 10), (0, 20), (1, 20),
     (19, 20), (20, 20), (0, 200), (7, 200), (100, 200), (200, 200), (1, 1000), (999, 1000),
     (5000, 10000), (0, 10000), (10000, 10000)],
)  # fmt: skip
@pytest.mark.parametrize("confidence", [0.9, 0.95, 0.99])
def test_wilson_matches_statsmodels(k: int, n: int, confidence: float) -> None:
    low, high = wilson_interval(k, n, confidence)
    sm_low, sm_high = proportion_confint(k, n, alpha=1.0 - confidence, method="wilson")
    assert low == pytest.approx(sm_low, abs=WILSON_ATOL)
    assert high == pytest.approx(sm_high, abs=WILSON_ATOL)


def test_wilson_ends_are_exact_at_zero_and_all_successes() -> None:
    assert wilson_interval(0, 50)[0] == 0.0
    assert wilson_interval(50, 50)[1] == 1.0
    # the other end is the closed form z²/(n + z²) for k = 0
    z = stats.norm.ppf(0.975)
    assert wilson_interval(0, 50)[1] == pytest.approx(z**2 / (50 + z**2), rel=1e-14)


@settings(max_examples=300, deadline=None)
@given(
    n=st.integers(min_value=1, max_value=10_000),
    frac=st.floats(min_value=0.0, max_value=1.0),
    confidence=st.floats(min_value=0.5, max_value=0.999),
)
def test_wilson_property_against_statsmodels(n: int, frac: float, confidence: float) -> None:
    k = round(frac * n)
    low, high = wilson_interval(k, n, confidence)
    sm_low, sm_high = proportion_confint(k, n, alpha=1.0 - confidence, method="wilson")
    assert abs(low - sm_low) <= WILSON_ATOL
    assert abs(high - sm_high) <= WILSON_ATOL
    assert 0.0 <= low <= k / n <= high <= 1.0


def test_wilson_coverage_at_p_0_1_n_200() -> None:
    # 2000 seeded binomial samples: the coverage estimate has a standard error of
    # sqrt(0.95 * 0.05 / 2000) ≈ 0.5 %, so 93–97 % is ± 4 SE around the nominal 95 % (the exact
    # coverage at p = 0.1, n = 200 is 95.6 %, summed over the binomial pmf).
    p, n = 0.1, 200
    k = np.random.default_rng(20240607).binomial(n, p, size=2000)
    intervals = np.array([wilson_interval(int(ki), n) for ki in k])
    coverage = np.mean((intervals[:, 0] <= p) & (p <= intervals[:, 1]))
    assert 0.93 <= coverage <= 0.97


def test_wilson_n_zero_is_nan() -> None:
    low, high = wilson_interval(0, 0)
    assert math.isnan(low) and math.isnan(high)


@pytest.mark.parametrize(
    ("k", "n", "confidence", "match"),
    [
        (5, 4, 0.95, r"successes must be <= n"),
        (-1, 4, 0.95, r"successes must be >= 0"),
        (0, -3, 0.95, r"n must be >= 0"),
        (1, 4, 1.0, r"confidence must lie in \(0, 1\)"),
        (1, 4, 0.0, r"confidence must lie in \(0, 1\)"),
    ],
)
def test_wilson_rejects_invalid_input(k: int, n: int, confidence: float, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        wilson_interval(k, n, confidence)


def test_wilson_rejects_non_integer_counts() -> None:
    with pytest.raises(TypeError, match="successes must be an integer"):
        wilson_interval(2.5, 10)  # type: ignore[arg-type]
    assert wilson_interval(np.int64(3), np.int64(10)) == wilson_interval(3, 10)


# ------------------------------------------------------------------------------ rate_summary


def test_rate_summary_excludes_missing_entries() -> None:
    summary = rate_summary([True, False, None, math.nan, True, False, False])
    assert (summary["k"], summary["n"]) == (2, 5)
    assert summary["rate"] == pytest.approx(0.4)
    assert (summary["low"], summary["high"]) == wilson_interval(2, 5)


def test_rate_summary_of_a_numpy_bool_array() -> None:
    flags = np.zeros(200, dtype=bool)
    flags[:7] = True
    summary = rate_summary(flags)
    assert summary == {"k": 7, "n": 200, "rate": 7 / 200, "low": summary["low"],
                       "high": summary["high"]}  # fmt: skip
    sm_low, sm_high = proportion_confint(7, 200, alpha=0.05, method="wilson")
    assert summary["low"] == pytest.approx(sm_low, abs=WILSON_ATOL)
    assert summary["high"] == pytest.approx(sm_high, abs=WILSON_ATOL)


def test_rate_summary_of_no_runs() -> None:
    for flags in ([], [None, math.nan]):
        summary = rate_summary(flags)
        assert (summary["k"], summary["n"]) == (0, 0)
        assert all(math.isnan(summary[key]) for key in ("rate", "low", "high"))


def test_rate_summary_rejects_non_boolean_values() -> None:
    with pytest.raises(ValueError, match="flags must be booleans"):
        rate_summary([0.0, 0.5, 1.0])
    with pytest.raises(ValueError, match="flags must be booleans"):
        rate_summary(["yes", "no"])


# ----------------------------------------------------------------------- bootstrap intervals

DATA = np.random.default_rng(12345).normal(loc=1.0, scale=2.0, size=200)

# Independent resampling streams: each endpoint is an empirical 2.5 % / 97.5 % quantile of
# B = 5000 bootstrap replicates, whose Monte Carlo standard error is
# sqrt(0.025 * 0.975 / B) / f(q) ≈ 1 % of the interval width for a near-normal replicate
# distribution (f(q) = φ(1.96) / σ*, width = 3.92 σ*); the difference of two independent
# estimates has SE ≈ 1.4 % of the width. The median's replicates are also discrete (they
# sit on order statistics of the data, ~2–3 % of the width apart at n = 200). 10 % of the
# width is ~7 SE plus a few order-statistic gaps; over 200 seed pairs on this data the
# largest endpoint difference measured was 3.5 % of the width (median) and 4.5 % (mean).
INDEPENDENT_STREAM_TOL = 0.10
RESAMPLES = 5000


def _scipy_interval(data, statistic, seed: int) -> tuple[float, float]:
    result = stats.bootstrap(
        (data,),
        statistic,
        n_resamples=RESAMPLES,
        method="percentile",
        rng=np.random.default_rng(seed),
    )
    return float(result.confidence_interval.low), float(result.confidence_interval.high)


@pytest.mark.parametrize(
    ("ours", "statistic"),
    [(bootstrap_median_interval, np.median), (bootstrap_mean_interval, np.mean)],
)
def test_bootstrap_agrees_with_scipy_on_independent_streams(ours, statistic) -> None:
    estimate, low, high = ours(DATA, resamples=RESAMPLES, seed=1)
    sp_low, sp_high = _scipy_interval(DATA, statistic, seed=987_654)
    width = high - low
    assert estimate == statistic(DATA)
    assert abs(low - sp_low) <= INDEPENDENT_STREAM_TOL * width
    assert abs(high - sp_high) <= INDEPENDENT_STREAM_TOL * width


@pytest.mark.parametrize(
    ("ours", "statistic"),
    [(bootstrap_median_interval, np.median), (bootstrap_mean_interval, np.mean)],
)
def test_bootstrap_equals_scipy_on_the_same_stream(ours, statistic) -> None:
    # scipy draws its resamples as rng.integers(0, n, (B, n)), as we do: on the same generator
    # state the two estimators coincide up to the summation order of the mean. If a scipy
    # release changes how it draws, this test fails while the one above still holds.
    _, low, high = ours(DATA, resamples=RESAMPLES, seed=3)
    sp_low, sp_high = _scipy_interval(DATA, statistic, seed=3)
    assert low == pytest.approx(sp_low, abs=1e-12)
    assert high == pytest.approx(sp_high, abs=1e-12)


def test_bootstrap_is_reproducible_for_a_seed() -> None:
    first = bootstrap_median_interval(DATA, seed=42)
    assert bootstrap_median_interval(DATA, seed=42) == first
    assert bootstrap_median_interval(DATA, seed=43) != first
    assert bootstrap_mean_interval(DATA, seed=42) == bootstrap_mean_interval(DATA, seed=42)
    seq = np.random.SeedSequence(7).spawn(2)[1]
    assert bootstrap_median_interval(DATA, seed=seq) == bootstrap_median_interval(
        DATA, seed=np.random.SeedSequence(7).spawn(2)[1]
    )


def test_bootstrap_does_not_depend_on_the_block_size(monkeypatch) -> None:
    whole = bootstrap_median_interval(DATA, resamples=1000, seed=5)
    monkeypatch.setattr(campaign_stats, "_BOOTSTRAP_BLOCK_ELEMENTS", 7 * DATA.size + 3)
    assert bootstrap_median_interval(DATA, resamples=1000, seed=5) == whole


def test_bootstrap_drops_nans() -> None:
    with_nans = np.insert(DATA, [0, 50, 200], np.nan)
    assert bootstrap_median_interval(with_nans, seed=9) == bootstrap_median_interval(DATA, seed=9)
    assert bootstrap_mean_interval(with_nans, seed=9) == bootstrap_mean_interval(DATA, seed=9)


@pytest.mark.parametrize("ours", [bootstrap_median_interval, bootstrap_mean_interval])
def test_bootstrap_of_empty_and_single_samples(ours) -> None:
    for empty in ([], [math.nan, math.nan]):
        assert all(math.isnan(v) for v in ours(empty))
    assert ours([2.5]) == (2.5, 2.5, 2.5)
    assert ours([math.nan, 2.5]) == (2.5, 2.5, 2.5)


def test_bootstrap_interval_of_a_constant_sample_is_a_point() -> None:
    assert bootstrap_median_interval(np.full(30, 4.0)) == (4.0, 4.0, 4.0)


def test_bootstrap_rejects_invalid_settings() -> None:
    with pytest.raises(ValueError, match="resamples must be >= 1"):
        bootstrap_median_interval(DATA, resamples=0)
    with pytest.raises(ValueError, match=r"confidence must lie in \(0, 1\)"):
        bootstrap_mean_interval(DATA, confidence=95)
    with pytest.raises(ValueError, match="values must be one-dimensional"):
        bootstrap_median_interval(np.ones((3, 2)))


# -------------------------------------------------------------------------------- roc_points


def test_roc_points_by_hand() -> None:
    healthy = [0.5, 1.5, math.nan, 3.0]  # the NaN run never alarms but counts in N0 = 4
    fault = [2.0, 4.0, math.nan]  # N1 = 3
    far, dr = roc_points(healthy, fault, [0.0, 1.0, 2.0, 3.0, 4.0])
    # "exceeds" is strict: a maximum equal to the threshold is no alarm
    np.testing.assert_array_equal(far, [3 / 4, 2 / 4, 1 / 4, 0.0, 0.0])
    np.testing.assert_array_equal(dr, [2 / 3, 2 / 3, 1 / 3, 1 / 3, 0.0])


def test_roc_points_of_no_runs_are_nan() -> None:
    far, dr = roc_points([], [1.0], [0.0, 2.0])
    assert np.isnan(far).all()
    np.testing.assert_array_equal(dr, [1.0, 0.0])


def test_roc_points_reject_unsorted_or_nan_thresholds() -> None:
    with pytest.raises(ValueError, match="non-decreasing"):
        roc_points([1.0], [2.0], [2.0, 1.0])
    with pytest.raises(ValueError, match="must not contain NaN"):
        roc_points([1.0], [2.0], [1.0, math.nan])


maxima = st.lists(
    st.one_of(st.floats(min_value=-1e6, max_value=1e6), st.just(math.nan)), max_size=40
)


@settings(max_examples=200, deadline=None)
@given(
    healthy=maxima.filter(len),
    fault=maxima.filter(len),
    thresholds=st.lists(st.floats(min_value=-1e6, max_value=1e6), min_size=1, max_size=30),
)
def test_roc_points_are_monotone_and_match_a_brute_force_count(
    healthy: list[float], fault: list[float], thresholds: list[float]
) -> None:
    h = np.sort(thresholds)
    far, dr = roc_points(healthy, fault, h)
    assert np.all(np.diff(far) <= 0) and np.all(np.diff(dr) <= 0)
    assert np.all((far >= 0) & (far <= 1)) and np.all((dr >= 0) & (dr <= 1))
    with np.errstate(invalid="ignore"):  # NaN > h is False: no alarm
        brute_far = (np.asarray(healthy)[:, None] > h).mean(axis=0)
        brute_dr = (np.asarray(fault)[:, None] > h).mean(axis=0)
    np.testing.assert_array_equal(far, brute_far)
    np.testing.assert_array_equal(dr, brute_dr)
