"""Fault diagnosis (docs/conventions.md#fault-detection and
docs/conventions.md#isolation-and-recovery; paper §IV): distances, Chebyshev thresholds,
moments, the residual test, isolation, recovery, calibration bookkeeping and observability.

Everything here runs on synthetic data or on 0.2 s scenarios with the exact camera, so the
whole module takes a few seconds.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ftaic.calibration import calibrate, calibration_for
from ftaic.diagnosis import decision
from ftaic.diagnosis.calibration import (
    CALIBRATION_ENTROPY,
    MOMENTS_KEY,
    THRESHOLD_KEY,
    cached_calibration_path,
    calibration_key,
    calibration_seeds,
    load_calibration,
    save_calibration,
)
from ftaic.diagnosis.evaluation import diagnose_faults, observable_step
from ftaic.diagnosis.fdi import FDISystem, apply_recovery
from ftaic.diagnosis.isolation import NONE, WHOLE_SENSOR, IsolationSettings, isolate
from ftaic.diagnosis.mahalanobis import covariance_cholesky, mahalanobis, mahalanobis_sq
from ftaic.diagnosis.moments import MomentAccumulator, ResidualMoments
from ftaic.diagnosis.residual_test import ResidualTest
from ftaic.diagnosis.residual_test import TestOutcome as Outcome  # not a test class
from ftaic.diagnosis.threshold import (
    chebyshev_bound,
    chebyshev_false_alarm_bound,
    squared_distance_threshold,
)
from ftaic.errors import ConfigError
from ftaic.inference.precision import SensoryPrecision
from ftaic.scenario import Scenario, scenario_from_dict
from ftaic.seeds import SENSOR_NOISE_STREAM, trial_generators
from ftaic.sensors.noise import BatchNormalStream
from ftaic.sim.build import build_run
from ftaic.sim.result import DetectorRecord, SimulationResult

# the brief's tiny scenario trips the (harmless here) belief-oscillation warning of build_run
pytestmark = pytest.mark.filterwarnings("ignore:.*belief update oscillates:UserWarning")

N_SAMPLES = 200_000
ALPHAS = (0.01, 0.05, 0.1, 0.3)
DIMS = (2, 4, 6)
N_JOINTS, CAM_DIM = 2, 2
ENC, VEL, CAM = 0, 1, 2  # sensor codes of isolation.SENSOR_CODES


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    """Calibrations and GP models go to this test's own directory, never ~/.cache."""
    monkeypatch.setenv("FTAIC_CACHE_DIR", str(tmp_path / "cache"))


def random_spd(rng: np.random.Generator, d: int, log10_cond: float = 2.0) -> np.ndarray:
    """A random SPD matrix with eigenvalues 10^U(-c/2, c/2) in a random basis."""
    q, _ = np.linalg.qr(rng.standard_normal((d, d)))
    eig = 10.0 ** rng.uniform(-log10_cond / 2, log10_cond / 2, d)
    return (q * eig) @ q.T


def direct_d2(r: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """(r − m)ᵀ C⁻¹ (r − m) with an explicit inverse: the textbook reference."""
    e = r - mean
    return np.einsum("...i,ij,...j->...", e, np.linalg.inv(cov), e)


def binomial_ceiling(alpha: float, n: int) -> float:
    """α plus 3 binomial standard errors of a rate measured on n samples."""
    return alpha + 3.0 * np.sqrt(alpha * (1.0 - alpha) / n)


# --------------------------------------------------------------------------------------
# 1. The multivariate Chebyshev bound on non-Gaussian residuals
# --------------------------------------------------------------------------------------


def _mixing(d: int, seed: int) -> np.ndarray:
    """A fixed, well-conditioned, non-orthogonal mixing matrix (correlates the channels)."""
    g = np.random.default_rng(seed)
    return g.standard_normal((d, d)) + 0.5 * d * np.eye(d)


def sample_student(df: float):
    """x = A t + s with i.i.d. Student-t(df) components: E = s, Cov = df/(df−2) A Aᵀ."""

    def sample(rng, d, n):
        a, shift = _mixing(d, 100 + d), 0.3 * np.arange(d)
        x = rng.standard_t(df, (n, d)) @ a.T + shift
        return x, shift, df / (df - 2.0) * a @ a.T

    return sample


def sample_uniform(rng, d, n):
    """x = A u + s with u uniform on [−1, 1]^d: E = s, Cov = A Aᵀ / 3."""
    a, shift = _mixing(d, 200 + d), -np.ones(d)
    return rng.uniform(-1.0, 1.0, (n, d)) @ a.T + shift, shift, a @ a.T / 3.0


def sample_mixture(rng, d, n):
    """0.85 N(0, S₀) + 0.15 N(4·1, S₁): E = Σ wᵢ mᵢ, Cov = Σ wᵢ (Sᵢ + mᵢmᵢᵀ) − E Eᵀ."""
    w = np.array([0.85, 0.15])
    means = np.stack([np.zeros(d), 4.0 * np.ones(d)])
    chols = [0.5 * _mixing(d, 300 + 10 * i + d) for i in range(2)]
    second = rng.random(n) < w[1]
    z = rng.standard_normal((n, d))
    x = np.where(second[:, None], means[1] + z @ chols[1].T, means[0] + z @ chols[0].T)
    mean = w @ means
    cov = sum(w[i] * (chols[i] @ chols[i].T + np.outer(means[i], means[i])) for i in range(2))
    return x, mean, cov - np.outer(mean, mean)


DISTRIBUTIONS = {
    "student_t3": sample_student(3.0),
    "student_t5": sample_student(5.0),
    "uniform": sample_uniform,
    "gaussian_mixture": sample_mixture,
}


def static_moments(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Static moments by MomentAccumulator, the sample laid out as 1000 runs × K steps."""
    n, d = x.shape
    acc = MomentAccumulator(n // 1000, d)
    acc.add(x.reshape(1000, n // 1000, d))
    m = acc.moments("static")
    assert m.mean.shape == (1, d) and m.cov.shape == (1, d, d)
    return m.mean[0], m.cov[0]


@pytest.mark.parametrize("d", DIMS)
@pytest.mark.parametrize("dist", sorted(DISTRIBUTIONS))
def test_chebyshev_bound_holds_on_non_gaussian_residuals(dist, d):
    sample = DISTRIBUTIONS[dist]
    rng = np.random.default_rng([d, sorted(DISTRIBUTIONS).index(dist)])
    x_cal, true_mean, true_cov = sample(rng, d, N_SAMPLES)
    x_new, _, _ = sample(rng, d, N_SAMPLES)  # fresh samples, independent of x_cal
    est_mean, est_cov = static_moments(x_cal)
    # the estimated moments are close to the analytic ones (sanity of the sampler too)
    scale = np.sqrt(np.diag(true_cov))
    np.testing.assert_allclose(est_mean / scale, true_mean / scale, atol=0.02)
    np.testing.assert_allclose(
        est_cov / np.outer(scale, scale),
        true_cov / np.outer(scale, scale),
        atol=0.1 if dist == "student_t3" else 0.02,
    )
    for label, (mean, cov) in (("true", (true_mean, true_cov)), ("estimated", (est_mean, est_cov))):
        d2 = mahalanobis_sq(x_new, mean, covariance_cholesky(cov))
        # E[d²] = tr(C⁻¹ C) = d whatever the distribution
        rtol = 0.1 if dist == "student_t3" else 0.03
        assert d2.mean() == pytest.approx(d, rel=rtol), (dist, label)
        for alpha in ALPHAS:
            rate = float(np.mean(d2 > chebyshev_bound(d, alpha)))
            assert rate <= binomial_ceiling(alpha, N_SAMPLES), (dist, d, label, alpha, rate)


@pytest.mark.parametrize("d", DIMS)
def test_chebyshev_bound_is_nearly_attained_by_the_extremal_distribution(d):
    """Chebyshev is tight: r = A·s with s = ±√(d/p)·e_J with probability p, else 0, has
    E[r] = 0, Cov[r] = A Aᵀ and d² = d/p exactly on the alarm set. With p = 0.9 α the rate
    must be ≈ 0.9 α and still ≤ α; a threshold off by > 11 % upwards would find nothing."""
    rng = np.random.default_rng(40 + d)
    a = _mixing(d, 500 + d)
    for alpha in ALPHAS:
        p = 0.9 * alpha
        hit = rng.random(N_SAMPLES) < p
        s = np.zeros((N_SAMPLES, d))
        axis = rng.integers(0, d, N_SAMPLES)
        sign = rng.choice([-1.0, 1.0], N_SAMPLES)
        s[np.arange(N_SAMPLES), axis] = np.where(hit, sign * np.sqrt(d / p), 0.0)
        d2 = mahalanobis_sq(s @ a.T, np.zeros(d), covariance_cholesky(a @ a.T))
        rate = float(np.mean(d2 > squared_distance_threshold(d, alpha, "squared")))
        assert 0.8 * alpha <= rate <= binomial_ceiling(alpha, N_SAMPLES), (d, alpha, rate)
        # the paper-literal test never alarms here: d² = d/p ≪ (d/α)²
        literal = float(np.mean(d2 > squared_distance_threshold(d, alpha, "paper_literal")))
        assert literal == 0.0


def test_paper_literal_threshold_is_far_more_conservative():
    """Unsquared d_M > n/α (Eq. 22 as printed) is d_M² > (n/α)²: its rate is far below α."""
    d, alpha = 2, 0.3
    rng = np.random.default_rng(7)
    x, mean, cov = sample_student(3.0)(rng, d, N_SAMPLES)
    chol = covariance_cholesky(cov)
    d2 = mahalanobis_sq(x, mean, chol)
    dist = mahalanobis(x, mean, chol)
    squared = float(np.mean(d2 > squared_distance_threshold(d, alpha, "squared")))
    literal = float(np.mean(d2 > squared_distance_threshold(d, alpha, "paper_literal")))
    assert literal == float(np.mean(dist > d / alpha))  # the two readings of Eq. (22) agree
    assert squared_distance_threshold(d, alpha, "paper_literal") == pytest.approx((d / alpha) ** 2)
    assert literal <= binomial_ceiling(
        chebyshev_false_alarm_bound(alpha, d, "paper_literal"), N_SAMPLES
    )
    assert chebyshev_false_alarm_bound(alpha, d, "paper_literal") == pytest.approx(alpha**2 / d)
    assert squared > alpha / 10  # the squared test is used in earnest on this sample ...
    assert literal < alpha / 50  # ... while the literal one is far below its nominal α
    assert literal < squared / 10


# --------------------------------------------------------------------------------------
# 2. Mahalanobis distance by Cholesky = the direct formula
# --------------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(
    d=st.integers(1, 7),
    batch=st.lists(st.integers(1, 4), min_size=0, max_size=3).map(tuple),
    seed=st.integers(0, 2**32 - 1),
    log10_cond=st.floats(0.0, 4.0),
    per_trial_cov=st.booleans(),
)
def test_mahalanobis_sq_equals_direct_formula(d, batch, seed, log10_cond, per_trial_cov):
    rng = np.random.default_rng(seed)
    mean = rng.standard_normal(d)
    r = mean + 3.0 * rng.standard_normal(batch + (d,))
    if per_trial_cov:  # a stack of covariances, one per batch element
        cov = np.stack([random_spd(rng, d, log10_cond) for _ in range(int(np.prod(batch)))])
        cov = cov.reshape(batch + (d, d))
        expected = np.einsum("...i,...ij,...j->...", r - mean, np.linalg.inv(cov), r - mean)
    else:
        cov = random_spd(rng, d, log10_cond)
        expected = direct_d2(r, mean, cov)
    chol = covariance_cholesky(cov)
    got = mahalanobis_sq(r, mean, chol)
    assert got.shape == batch
    np.testing.assert_allclose(got, expected, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(mahalanobis(r, mean, chol), np.sqrt(expected), rtol=1e-8, atol=1e-12)
    assert np.all(got >= 0)


def test_mahalanobis_is_zero_at_the_mean_and_scales_quadratically():
    rng = np.random.default_rng(3)
    cov, mean = random_spd(rng, 4), rng.standard_normal(4)
    chol = covariance_cholesky(cov)
    e = rng.standard_normal(4)
    assert mahalanobis_sq(mean, mean, chol) == 0.0
    base = mahalanobis_sq(mean + e, mean, chol)
    assert mahalanobis_sq(mean + 3 * e, mean, chol) == pytest.approx(9 * base, rel=1e-12)
    assert mahalanobis(mean + 3 * e, mean, chol) == pytest.approx(3 * np.sqrt(base), rel=1e-12)


# --------------------------------------------------------------------------------------
# 3. MomentAccumulator
# --------------------------------------------------------------------------------------

B_RUNS, K_STEPS, DIM = 40, 7, 4


def residual_runs(seed: int = 0) -> np.ndarray:
    """(B, K, d) correlated residuals whose mean and covariance change with the step."""
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((K_STEPS, DIM, DIM))
    drift = np.linspace(0.0, 2.0, K_STEPS)[:, None] * np.arange(1, DIM + 1)
    z = rng.standard_normal((B_RUNS, K_STEPS, DIM))
    return np.einsum("kij,bkj->bki", a, z) + drift


def test_time_varying_moments_equal_numpy_per_step():
    r = residual_runs()
    acc = MomentAccumulator(K_STEPS, DIM)
    acc.add(r)
    m = acc.moments("time_varying")
    assert m.kind == "time_varying" and m.runs == B_RUNS and m.dim == DIM
    assert m.mean.shape == (K_STEPS, DIM) and m.cov.shape == (K_STEPS, DIM, DIM)
    for k in range(K_STEPS):
        np.testing.assert_allclose(m.mean[k], r[:, k].mean(axis=0), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(m.cov[k], np.cov(r[:, k].T, ddof=1), rtol=1e-10, atol=1e-12)
        mk, ck = m.at(k)
        assert np.array_equal(mk, m.mean[k]) and np.array_equal(ck, m.cov[k])


def test_static_moments_pool_every_step_and_run():
    r = residual_runs(1)
    acc = MomentAccumulator(K_STEPS, DIM)
    acc.add(r)
    m = acc.moments("static")
    pooled = r.reshape(-1, DIM)
    np.testing.assert_allclose(m.mean[0], pooled.mean(axis=0), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(m.cov[0], np.cov(pooled.T, ddof=1), rtol=1e-10, atol=1e-12)
    for k in (0, 3, 100):  # a static moment answers for any step
        mk, ck = m.at(k)
        assert np.array_equal(mk, m.mean[0]) and np.array_equal(ck, m.cov[0])


def test_moments_do_not_depend_on_how_runs_are_batched():
    r = residual_runs(2)
    at_once = MomentAccumulator(K_STEPS, DIM)
    at_once.add(r)
    batched = MomentAccumulator(K_STEPS, DIM)
    for lo, hi in ((0, 1), (1, 13), (13, 14), (14, 40)):
        batched.add(r[lo:hi])
    assert batched.runs == at_once.runs == B_RUNS
    for kind in ("time_varying", "static"):
        a, b = at_once.moments(kind), batched.moments(kind)
        np.testing.assert_allclose(b.mean, a.mean, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(b.cov, a.cov, rtol=1e-10, atol=1e-12)


def _pairwise_reference(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean per channel over the runs where it is present; covariance per pair over the
    runs where both are present (about the means of those runs), ddof = 1."""
    d = x.shape[1]
    mean = np.array([x[np.isfinite(x[:, i]), i].mean() for i in range(d)])
    cov = np.empty((d, d))
    for i in range(d):
        for j in range(d):
            both = np.isfinite(x[:, i]) & np.isfinite(x[:, j])
            cov[i, j] = np.cov(x[both, i], x[both, j], ddof=1)[0, 1]
    return mean, cov


def test_missing_channels_are_handled_pairwise():
    r = residual_runs(3)
    r[:10, 3, 2] = np.nan  # channel 2 missing in runs 0..9 at step 3
    r[1::2, 1, 0] = np.nan  # channel 0 missing in the odd runs at step 1
    r[5:25, 1, 3] = np.nan  # ... and channel 3 in runs 5..24 at the same step
    r[::3, 5, :] = np.nan  # every channel missing in every third run at step 5
    acc = MomentAccumulator(K_STEPS, DIM)
    acc.add(r[:17])
    acc.add(r[17:])
    m = acc.moments("time_varying")
    for k in range(K_STEPS):
        mean, cov = _pairwise_reference(r[:, k])
        np.testing.assert_allclose(m.mean[k], mean, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(m.cov[k], cov, rtol=1e-10, atol=1e-12)
    # pairwise, not listwise: channels 1 and 2 are present in every run at step 1, so their
    # covariance uses all 40 runs, not only the runs where channels 0 and 3 are present too
    np.testing.assert_allclose(m.cov[1, 1, 2], np.cov(r[:, 1, 1], r[:, 1, 2])[0, 1], rtol=1e-10)
    complete = np.all(np.isfinite(r[:, 1]), axis=1)
    assert 0 < complete.sum() < B_RUNS
    listwise = np.cov(r[complete, 1, 1], r[complete, 1, 2])[0, 1]
    assert not np.isclose(m.cov[1, 1, 2], listwise, rtol=1e-3)
    s = acc.moments("static")
    mean, cov = _pairwise_reference(r.reshape(-1, DIM))
    np.testing.assert_allclose(s.mean[0], mean, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(s.cov[0], cov, rtol=1e-10, atol=1e-12)


def test_a_channel_never_present_has_nan_moments():
    r = residual_runs(4)
    r[:, 2, 1] = np.nan  # e.g. no camera frame at step 2
    acc = MomentAccumulator(K_STEPS, DIM)
    acc.add(r)
    m = acc.moments("time_varying")
    assert np.all(np.isnan(m.mean[2, 1])) and np.all(np.isnan(m.cov[2, 1, :]))
    assert np.all(np.isfinite(np.delete(m.cov[2], 1, axis=0)[:, [0, 2, 3]]))
    chol = m.cholesky_full()
    assert np.all(np.isnan(chol[2])) and np.all(np.isfinite(np.delete(chol, 2, axis=0)))


@pytest.mark.parametrize("window", [1, 2, 3])
def test_window_pools_neighbouring_steps(window):
    r = residual_runs(5)
    acc = MomentAccumulator(K_STEPS, DIM)
    acc.add(r)
    m = acc.moments("time_varying", window=window)
    for k in range(K_STEPS):
        lo, hi = max(0, k - window), min(K_STEPS, k + window + 1)
        pooled = r[:, lo:hi].reshape(-1, DIM)
        np.testing.assert_allclose(m.mean[k], pooled.mean(axis=0), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(m.cov[k], np.cov(pooled.T, ddof=1), rtol=1e-10, atol=1e-12)
    # window = 0 is the per-step estimate
    plain = acc.moments("time_varying", window=0)
    np.testing.assert_allclose(plain.mean[2], r[:, 2].mean(axis=0), rtol=1e-12)


# --------------------------------------------------------------------------------------
# 4. ResidualTest.evaluate
# --------------------------------------------------------------------------------------

D_STACK = 6  # [ε_yq (2), ε_yq̇ (2), ε_yv (2)]
TEST_CHANNELS = (0, 2, 3, 5)


def time_varying_moments(seed: int = 0, steps: int = 4) -> ResidualMoments:
    rng = np.random.default_rng(seed)
    d = len(TEST_CHANNELS)
    mean = rng.standard_normal((steps, d))
    cov = np.stack([random_spd(rng, d, 2.0) for _ in range(steps)])
    return ResidualMoments("time_varying", mean, cov, runs=100)


def stacked_residual(rng, moments: ResidualMoments, k: int, batch: int) -> np.ndarray:
    """(B, D) stacked residuals whose test channels have spreads from 0.2× to 30× healthy."""
    mean, cov = moments.at(k)
    d = len(TEST_CHANNELS)
    z = rng.standard_normal((batch, d)) * np.geomspace(0.2, 30.0, batch)[:, None]
    r = np.full((batch, D_STACK), 1e6)  # channels outside the test: absurd on purpose
    r[:, list(TEST_CHANNELS)] = mean + z @ np.linalg.cholesky(cov).T
    return r


@pytest.mark.parametrize("form", ["squared", "paper_literal"])
@pytest.mark.parametrize("level", [1.0, 1.7])
def test_evaluate_full_residual_uses_the_steps_moments(form, level):
    moments = time_varying_moments(0)
    alpha = 0.4
    test = ResidualTest("controller", moments, TEST_CHANNELS, alpha, form, level)
    rng = np.random.default_rng(1)
    d = len(TEST_CHANNELS)
    for k in range(moments.mean.shape[0]):
        r = stacked_residual(rng, moments, k, 64)
        out = test.evaluate(k, r)
        mean, cov = moments.at(k)
        sub = r[:, list(TEST_CHANNELS)]
        np.testing.assert_allclose(
            out.d2, mahalanobis_sq(sub, mean, covariance_cholesky(cov)), rtol=1e-9
        )
        np.testing.assert_allclose(out.d2, direct_d2(sub, mean, cov), rtol=1e-8)
        # another step's moments give another answer: the right step is selected
        other_mean, other_cov = moments.at((k + 1) % moments.mean.shape[0])
        assert not np.allclose(out.d2, direct_d2(sub, other_mean, other_cov), rtol=1e-3)
        assert np.array_equal(out.n_r, np.full(64, d))
        bound = d / alpha
        if form == "squared":
            np.testing.assert_allclose(out.threshold, level * bound, rtol=1e-15)
            np.testing.assert_allclose(out.normalized, out.d2 / bound, rtol=1e-15)
        else:
            # d/(n/α) > level  ⇔  d² > (level·n/α)²: the threshold on d² carries level²
            np.testing.assert_allclose(out.threshold, (level * bound) ** 2, rtol=1e-15)
            np.testing.assert_allclose(out.normalized, np.sqrt(out.d2) / bound, rtol=1e-15)
        assert np.array_equal(out.alarm, out.normalized > level)
        assert np.array_equal(out.alarm, out.d2 > out.threshold)
        assert out.alarm.any() and not out.alarm.all()  # both outcomes exercised
        sd = np.sqrt(np.diag(cov))
        np.testing.assert_allclose(out.z, (sub - mean) / sd, rtol=1e-12)


def test_alarm_agrees_with_threshold_on_d2():
    """The reported threshold on d² and the alarm decision are the same test (squared form,
    any level; paper-literal form at level 1, see the report for level ≠ 1)."""
    moments = time_varying_moments(2)
    rng = np.random.default_rng(3)
    for form, level in (("squared", 1.0), ("squared", 2.5), ("paper_literal", 1.0)):
        test = ResidualTest("c", moments, TEST_CHANNELS, 0.3, form, level)
        r = stacked_residual(rng, moments, 1, 200)
        out = test.evaluate(1, r)
        assert np.array_equal(out.alarm, out.d2 > out.threshold), (form, level)


@pytest.mark.parametrize("form", ["squared", "paper_literal"])
def test_evaluate_missing_and_excluded_channels_use_the_sub_covariance(form):
    moments = time_varying_moments(4)
    alpha, level, k = 0.5, 1.3, 2
    test = ResidualTest("controller", moments, TEST_CHANNELS, alpha, form, level)
    rng = np.random.default_rng(5)
    r = stacked_residual(rng, moments, k, 8)
    excluded = np.zeros_like(r, dtype=bool)
    r[1, 2] = np.nan  # a test channel missing
    excluded[2, 5] = True  # a test channel excluded after isolation
    r[3, 0] = np.nan  # one missing and ...
    excluded[3, 3] = True  # ... one excluded
    r[4, [0, 2]] = np.nan  # every test channel gone
    excluded[4, [3, 5]] = True
    r[5, 1] = np.nan  # a channel outside the test: no effect
    excluded[6, 4] = True  # likewise
    r[7, [2, 3]] = np.nan  # same pattern as ...
    r[0, [2, 3]] = np.nan  # ... this row: grouped together
    out = test.evaluate(k, r, excluded)
    mean, cov = moments.at(k)
    chans = np.array(TEST_CHANNELS)
    for b in range(r.shape[0]):
        keep = np.isfinite(r[b, chans]) & ~excluded[b, chans]
        n_r = int(keep.sum())
        assert out.n_r[b] == n_r
        bound = max(n_r, 1) / alpha
        if form == "squared":
            assert out.threshold[b] == pytest.approx(level * bound, rel=1e-15)
        else:
            assert out.threshold[b] == pytest.approx((level * bound) ** 2, rel=1e-15)
        if n_r == 0:
            assert np.isnan(out.d2[b]) and np.isnan(out.normalized[b]) and not out.alarm[b]
            assert np.all(out.z[b] == 0.0)
            continue
        idx = np.flatnonzero(keep)
        expected = direct_d2(r[b, chans[idx]], mean[idx], cov[np.ix_(idx, idx)])
        assert out.d2[b] == pytest.approx(expected, rel=1e-8), b
        norm = expected / bound if form == "squared" else np.sqrt(expected) / bound
        assert out.normalized[b] == pytest.approx(norm, rel=1e-8)
        assert out.alarm[b] == (out.normalized[b] > level)
        z = np.where(keep, (r[b, chans] - mean) / np.sqrt(np.diag(cov)), 0.0)
        np.testing.assert_allclose(out.z[b], np.nan_to_num(z), rtol=1e-12)
    assert [int(n) for n in out.n_r] == [2, 3, 3, 2, 0, 4, 4, 2]


def test_evaluate_step_without_moments_for_a_channel_tests_the_others():
    """A step where one channel never had data (camera frame rate): rows missing that
    channel are tested on the rest; the full Cholesky of that step is unusable."""
    moments = time_varying_moments(6)
    cov = moments.cov.copy()
    mean = moments.mean.copy()
    cov[1, 3, :] = cov[1, :, 3] = np.nan
    mean[1, 3] = np.nan
    moments = ResidualMoments("time_varying", mean, cov, runs=100)
    test = ResidualTest("c", moments, TEST_CHANNELS, 0.2)
    rng = np.random.default_rng(7)
    r = stacked_residual(rng, time_varying_moments(6), 1, 5)
    r[:, TEST_CHANNELS[3]] = np.nan
    out = test.evaluate(1, r)
    idx = [0, 1, 2]
    expected = direct_d2(
        r[:, [TEST_CHANNELS[i] for i in idx]], mean[1, idx], cov[1][np.ix_(idx, idx)]
    )
    np.testing.assert_allclose(out.d2, expected, rtol=1e-8)
    assert np.array_equal(out.n_r, np.full(5, 3))


def test_static_moments_serve_every_step():
    rng = np.random.default_rng(8)
    d = len(TEST_CHANNELS)
    mean, cov = rng.standard_normal((1, d)), random_spd(rng, d)[None]
    test = ResidualTest("c", ResidualMoments("static", mean, cov, 50), TEST_CHANNELS, 0.1)
    r = stacked_residual(rng, ResidualMoments("static", mean, cov, 50), 0, 10)
    expected = direct_d2(r[:, list(TEST_CHANNELS)], mean[0], cov[0])
    for k in (0, 5, 19_999):
        np.testing.assert_allclose(test.evaluate(k, r).d2, expected, rtol=1e-8)


# --------------------------------------------------------------------------------------
# 5. Isolation: one test per row of the decision table
# --------------------------------------------------------------------------------------

ISO = IsolationSettings(exclusion_steps=3, dominance=3.0)


def decide(
    c=False,
    p=False,
    v=False,
    norm_p=0.0,
    norm_v=0.0,
    z_p=(0.0, 0.0, 0.0, 0.0),
    z_v=(0.0, 0.0),
    z_c=(0.0, 0.0),
    count=0,
    settings_=ISO,
):
    """One trial through isolate(); returns (sensor, channel, new count) as ints."""
    sensor, channel, new = isolate(
        np.array([c]),
        np.array([p]),
        np.array([v]),
        np.array([norm_p]),
        np.array([norm_v]),
        np.array([z_p], dtype=float),
        np.array([z_v], dtype=float),
        np.array([z_c], dtype=float),
        np.array([count]),
        N_JOINTS,
        settings_,
    )
    return int(sensor[0]), int(channel[0]), int(new[0])


@pytest.mark.parametrize("c_alarm", [False, True])
@pytest.mark.parametrize(
    ("z_p", "sensor", "channel"),
    [
        ((4.0, 1.0, 0.5, -2.0), ENC, 0),
        ((1.0, -6.0, 0.5, 2.0), ENC, 1),
        ((1.0, 1.0, -9.0, 2.0), VEL, 0),
        ((1.0, 1.0, 2.0, 3.5), VEL, 1),
    ],
)
def test_row_p_alone_names_the_proprioceptive_channel_of_largest_z(c_alarm, z_p, sensor, channel):
    got = decide(c=c_alarm, p=True, norm_p=2.0, z_p=z_p, z_v=(50.0, 0.0))
    assert got[:2] == (sensor, channel)
    assert got[2] == 0  # a P alarm never leaves an exclusion pending


@pytest.mark.parametrize("c_alarm", [False, True])
@pytest.mark.parametrize(
    ("z_v", "channel"),
    [
        ((6.0, 1.0), 0),  # dominant (6 ≥ 3·1)
        ((-0.5, 2.0), 1),  # dominant by |z|
        ((3.0, 1.0), 0),  # exactly at the dominance ratio
        ((2.9, 1.0), WHOLE_SENSOR),  # just below it
        ((4.0, -4.0), WHOLE_SENSOR),  # neither dominates
    ],
)
def test_row_v_alone_names_the_dominant_camera_channel_or_the_camera(c_alarm, z_v, channel):
    got = decide(c=c_alarm, v=True, norm_v=2.0, z_v=z_v, z_p=(9.0, 0.0, 0.0, 0.0))
    assert got == (CAM, channel, 0)


def test_row_p_and_v_the_larger_normalised_statistic_decides():
    z_p, z_v = (0.1, 0.2, 5.0, 0.3), (0.0, 8.0)
    assert decide(c=True, p=True, v=True, norm_p=3.0, norm_v=2.0, z_p=z_p, z_v=z_v)[:2] == (VEL, 0)
    assert decide(p=True, v=True, norm_p=2.0, norm_v=3.0, z_p=z_p, z_v=z_v)[:2] == (CAM, 1)
    # a tie goes to the proprioceptive test (norm_p >= norm_v)
    assert decide(p=True, v=True, norm_p=2.0, norm_v=2.0, z_p=z_p, z_v=z_v)[:2] == (VEL, 0)
    # NaN (no channel tested) counts as 0
    assert decide(p=True, v=True, norm_p=np.nan, norm_v=1.5, z_p=z_p, z_v=z_v)[:2] == (CAM, 1)


def test_row_nothing_alarming_is_healthy():
    assert decide(z_p=(9.0, 9.0, 9.0, 9.0), z_v=(9.0, 0.0), z_c=(9.0, 0.0)) == (
        NONE,
        WHOLE_SENSOR,
        0,
    )


def run_sequence(steps, settings_=ISO):
    """Feed a list of per-step kwargs through decide(), threading the exclusion counter."""
    count, out = 0, []
    for kw in steps:
        sensor, channel, count = decide(count=count, settings_=settings_, **kw)
        out.append((sensor, channel, count))
    return out


@pytest.mark.parametrize("exclusion_steps", [1, 3, 10])
def test_row_c_alone_isolates_the_camera_by_exclusion_after_the_pending_window(exclusion_steps):
    s = IsolationSettings(exclusion_steps=exclusion_steps, dominance=3.0)
    z_c = (0.5, 7.0)  # camera axis 1 dominates the controller's camera z-scores: no matter
    # C alarms once, then F_p and F_v stay silent (C itself need not keep alarming)
    steps = [dict(c=True, z_c=z_c)] + [dict(c=False, z_c=z_c)] * (exclusion_steps + 3)
    out = run_sequence(steps, s)
    sensors = [o[0] for o in out]
    # nothing during the first exclusion_steps steps, the camera on the next, then quiet
    assert sensors[:exclusion_steps] == [NONE] * exclusion_steps
    assert out[exclusion_steps][:2] == (CAM, WHOLE_SENSOR)
    assert sensors[exclusion_steps + 1 :] == [NONE] * 3
    assert [o[2] for o in out[: exclusion_steps + 2]] == list(range(1, exclusion_steps + 1)) + [
        0,
        0,
    ]


@pytest.mark.parametrize("z_c", [(3.0, -2.5), (0.1, 9.0), (9.0, 0.0)])
def test_exclusion_isolates_the_whole_camera_whatever_the_axes_z(z_c):
    """F_v is silent, so no test tells the axes apart: the whole camera (docs/fdi.md)."""
    steps = [dict(c=True, z_c=z_c)] * (ISO.exclusion_steps + 1)
    out = run_sequence(steps)
    assert out[-1][:2] == (CAM, WHOLE_SENSOR)
    assert all(o[0] == NONE for o in out[:-1])


def test_p_alarm_during_the_pending_window_cancels_the_exclusion():
    steps = [
        dict(c=True, z_c=(5.0, 0.0)),  # C alone: exclusion pending (count 1)
        dict(c=True, z_c=(5.0, 0.0)),  # still pending (count 2)
        dict(c=True, p=True, norm_p=1.5, z_p=(0.0, 4.0, 0.1, 0.2)),  # F_p confirms encoder 1
        dict(c=False, z_c=(5.0, 0.0)),
        dict(c=False, z_c=(5.0, 0.0)),
        dict(c=False, z_c=(5.0, 0.0)),
        dict(c=False, z_c=(5.0, 0.0)),
        dict(c=False, z_c=(5.0, 0.0)),
    ]
    out = run_sequence(steps)
    assert out[0] == (NONE, WHOLE_SENSOR, 1)
    assert out[1] == (NONE, WHOLE_SENSOR, 2)
    assert out[2] == (ENC, 1, 0)
    assert all(o == (NONE, WHOLE_SENSOR, 0) for o in out[3:])  # no late camera isolation


def test_v_alarm_during_the_pending_window_isolates_by_f_v_instead():
    steps = [dict(c=True), dict(c=True), dict(c=True, v=True, norm_v=1.2, z_v=(0.1, 2.0))]
    out = run_sequence(steps)
    assert out[2] == (CAM, 1, 0)


def test_isolation_is_per_trial_in_a_batch():
    """Every table row at once: the trials of a batch do not influence each other."""
    c = np.array([False, True, False, True, True, False])
    p = np.array([True, False, True, True, False, False])
    v = np.array([False, False, True, True, False, False])
    norm_p = np.array([2.0, 0.0, 1.0, 5.0, 0.0, 0.0])
    norm_v = np.array([0.0, 0.0, 3.0, 4.0, 0.0, 0.0])
    z_p = np.array([[0, 0, 0, 5.0], [9, 0, 0, 0], [5.0, 0, 0, 0], [0, 6.0, 0, 0], [0] * 4, [0] * 4])
    z_v = np.array([[9, 0.0], [9, 0], [1.0, 1.0], [0, 9.0], [0, 0], [0, 0]])
    z_c = np.array([[0, 0.0], [0, 9.0], [0, 0], [0, 0], [1.0, 1.0], [0, 0]])
    count = np.array([0, 3, 0, 2, 1, 2])
    sensor, channel, new = isolate(c, p, v, norm_p, norm_v, z_p, z_v, z_c, count, 2, ISO)
    assert sensor.tolist() == [VEL, CAM, CAM, ENC, NONE, NONE]
    assert channel.tolist() == [1, WHOLE_SENSOR, WHOLE_SENSOR, 1, WHOLE_SENSOR, WHOLE_SENSOR]
    assert new.tolist() == [0, 0, 0, 0, 2, 3]


# --------------------------------------------------------------------------------------
# 6. Recovery
# --------------------------------------------------------------------------------------


def precisions(batch: int = 3) -> SensoryPrecision:
    return SensoryPrecision.uniform(N_JOINTS, CAM_DIM, 1.0, 2.0, 3.0, (batch,))


def as_arrays(p: SensoryPrecision) -> dict[str, np.ndarray]:
    return {"yq": p.yq.copy(), "ydq": p.ydq.copy(), "yv": p.yv.copy()}


FIELD = {ENC: "yq", VEL: "ydq", CAM: "yv"}


@pytest.mark.parametrize("sensor_code", [ENC, VEL, CAM])
@pytest.mark.parametrize("channel", [0, 1, WHOLE_SENSOR])
@pytest.mark.parametrize("mode", ["channel", "sensor", "none"])
def test_apply_recovery_zeroes_exactly_the_isolated_channel(sensor_code, channel, mode):
    before = precisions()
    snapshot = as_arrays(before)
    sensor = np.array([NONE, sensor_code, NONE])
    chans = np.array([WHOLE_SENSOR, channel, 0])
    after = apply_recovery(before, sensor, chans, mode)
    expected = as_arrays(before)
    if mode != "none":
        cols = slice(None) if (mode == "sensor" or channel == WHOLE_SENSOR) else channel
        expected[FIELD[sensor_code]][1, cols] = 0.0
    for name, arr in as_arrays(after).items():
        assert np.array_equal(arr, expected[name]), name
    for name, arr in as_arrays(before).items():  # the input is not modified
        assert np.array_equal(arr, snapshot[name])


def test_apply_recovery_several_trials_at_once():
    p = apply_recovery(
        precisions(4), np.array([ENC, CAM, NONE, VEL]), np.array([1, 0, 1, -1]), "channel"
    )
    assert p.yq.tolist() == [[1, 0], [1, 1], [1, 1], [1, 1]]
    assert p.yv.tolist() == [[3, 3], [0, 3], [3, 3], [3, 3]]
    assert p.ydq.tolist() == [[2, 2], [2, 2], [2, 2], [0, 0]]


def tiny_scenario(**changes) -> Scenario:
    """0.2 s with the paper's per-step test (not ``[fdi]``'s default, docs/fdi.md#defaults)."""
    data = {
        "sensors": {"camera": {"model": "exact"}},
        "fdi": {"enabled": True, "calibration_runs": 10, "threshold_runs": 10,
                "detector": "per_step", "disturbance": {"enabled": False}},
        "targets": [{"t": 0.0, "q": [-0.2, 0.5]}],
        "simulation": {"duration": 0.2},
    }
    s = scenario_from_dict(data)
    return s.updated(changes) if changes else s


@pytest.fixture(scope="module")
def fdi_system() -> FDISystem:
    setup = build_run(tiny_scenario())
    assert setup.fdi is not None
    return setup.fdi


@pytest.mark.parametrize(
    ("sensor_code", "channel", "global_index"),
    [
        (ENC, 0, [0]),
        (ENC, 1, [1]),
        (VEL, 0, [2]),
        (VEL, 1, [3]),
        (CAM, 0, [4]),
        (CAM, 1, [5]),
        (ENC, WHOLE_SENSOR, [0, 1]),
        (CAM, WHOLE_SENSOR, [4, 5]),
    ],
)
def test_after_isolation_excludes_the_channels_global_index(
    fdi_system, sensor_code, channel, global_index
):
    """The FDI's isolation of trial 1 (the shared ``decision.isolate``, which
    ``FDISystem._isolation`` runs on each isolating trial's rows of the state)."""
    fdi = fdi_system
    B, k = 3, 17
    state = fdi.start(np.zeros((B, N_JOINTS)), np.zeros((B, N_JOINTS)))
    sensor = np.array([NONE, sensor_code, NONE])
    chans = np.array([WHOLE_SENSOR, channel, WHOLE_SENSOR])
    excluded, counters = state.excluded.copy(), state.counters.copy()
    prec_p, prec_v = state.prec_p.values.copy(), state.prec_v.values.copy()
    for b in np.flatnonzero(sensor != NONE):
        decision.isolate(
            excluded[b],
            prec_p[b],
            prec_v[b],
            counters[b],
            k,
            int(sensor[b]),
            int(chans[b]),
            decision.RECOVER_CHANNEL,
            fdi.settings.refractory_steps,
            N_JOINTS,
        )
    new = replace(
        state,
        excluded=excluded,
        counters=counters,
        prec_p=SensoryPrecision(prec_p, N_JOINTS),
        prec_v=SensoryPrecision(prec_v, N_JOINTS),
    )
    expected = np.zeros((B, 2 * N_JOINTS + CAM_DIM), dtype=bool)
    expected[1, global_index] = True
    assert np.array_equal(new.excluded, expected)
    assert fdi.global_channels(sensor_code, channel, whole=False) == global_index
    # the isolated channel is zeroed in F_p's and F_v's precisions, for that trial only
    for before, after in ((state.prec_p, new.prec_p), (state.prec_v, new.prec_v)):
        exp = as_arrays(before)
        cols = slice(None) if channel == WHOLE_SENSOR else channel
        exp[FIELD[sensor_code]][1, cols] = 0.0
        for name, arr in as_arrays(after).items():
            assert np.array_equal(arr, exp[name]), name
    assert new.counters["refractory_until"].tolist() == [0, k + fdi.settings.refractory_steps, 0]
    assert not state.excluded.any()  # the old state is untouched
    assert state.counters["refractory_until"].tolist() == [0, 0, 0]


@pytest.mark.parametrize(
    ("recovery", "channel", "excluded"),
    [
        (decision.RECOVER_CHANNEL, 1, [1]),
        (decision.RECOVER_SENSOR, 1, [0, 1]),  # the controller loses the whole encoder
        (decision.RECOVER_NONE, 1, [1]),
        (decision.RECOVER_SENSOR, WHOLE_SENSOR, [0, 1]),
    ],
)
def test_isolation_excludes_from_the_tests_what_recovery_removes(recovery, channel, excluded):
    """``recovery = "sensor"`` zeroes the whole encoder in the controller: its healthy
    channel leaves the tests too (else it alarms as the belief leaves it, a cascade), while
    F_p and F_v lose only the isolated channel."""
    D = 2 * N_JOINTS + CAM_DIM
    mask, prec_p, prec_v = np.zeros(D, dtype=bool), np.ones(D), np.ones(D)
    counters = decision.new_counters(1)
    decision.isolate(mask, prec_p, prec_v, counters[0], 5, ENC, channel, recovery, 200,
                     N_JOINTS)  # fmt: skip
    assert np.flatnonzero(mask).tolist() == excluded
    zeroed = [0, 1] if channel == WHOLE_SENSOR else [channel]
    assert np.flatnonzero(prec_p == 0).tolist() == zeroed
    assert np.flatnonzero(prec_v == 0).tolist() == zeroed


def test_isolation_step_without_an_alarm_leaves_the_state_alone(fdi_system):
    """Nothing isolated: FDISystem._isolation copies nothing and changes nothing."""
    fdi = fdi_system
    B, k = 3, 17
    state = fdi.start(np.zeros((B, N_JOINTS)), np.zeros((B, N_JOINTS)))
    quiet = {
        name: Outcome(
            np.zeros(B),
            np.full(B, len(ch)),
            np.ones(B),
            np.zeros(B),
            np.zeros(B, dtype=bool),
            np.zeros((B, len(ch))),
        )
        for name, ch in fdi.channels.items()
    }
    sensor, channel, test, same = fdi._isolation(k, state, quiet, np.ones(B, dtype=bool))
    assert sensor.tolist() == [NONE] * B and channel.tolist() == [WHOLE_SENSOR] * B
    assert test.tolist() == [NONE] * B  # no test decided anything
    assert same.excluded is state.excluded
    assert same.prec_p.values is state.prec_p.values
    assert same.prec_v.values is state.prec_v.values
    assert np.array_equal(same.counters, state.counters)
    assert same.mu_p is state.mu_p and same.mu_v is state.mu_v


def test_fdi_start_state_has_the_isolation_estimators_own_precisions(fdi_system):
    s = fdi_system.settings
    state = fdi_system.start(np.zeros((2, 2)), np.zeros((2, 2)))
    assert np.all(state.prec_p.yq == s.prop_encoder) and np.all(state.prec_p.ydq == s.prop_velocity)
    assert np.all(state.prec_p.yv == 0.0)
    assert np.all(state.prec_v.yq == 0.0) and np.all(state.prec_v.ydq == 0.0)
    assert np.all(state.prec_v.yv == s.visual_camera)
    assert fdi_system.channels == {
        "controller": (0, 1, 2, 3, 4, 5),
        "proprioceptive": (0, 1, 2, 3),
        "visual": (4, 5),
    }


# --------------------------------------------------------------------------------------
# 7. Calibration bookkeeping
# --------------------------------------------------------------------------------------


def first_noise_rows(seeds) -> np.ndarray:
    """Step 0's standard-normal sensor-noise row of each trial, as a SensorRun draws it."""
    return BatchNormalStream(trial_generators(seeds, SENSOR_NOISE_STREAM), 6).next()


def test_calibration_seeds_are_disjoint_from_integer_seeds():
    integer = first_noise_rows(list(range(1001)) + [CALIBRATION_ENTROPY])
    moments = first_noise_rows(calibration_seeds(MOMENTS_KEY, 300))
    thresholds = first_noise_rows(calibration_seeds(THRESHOLD_KEY, 300))
    # the seeds are reproducible: the same list twice gives the same noise
    assert np.array_equal(moments, first_noise_rows(calibration_seeds(MOMENTS_KEY, 300)))
    rows = np.concatenate([integer, moments, thresholds])
    first_values = rows[:, 0]
    assert np.unique(first_values).size == first_values.size  # no stream shared anywhere
    assert np.unique(rows, axis=0).shape[0] == rows.shape[0]


@pytest.fixture(scope="module")
def tiny_calibration(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    mp.setenv("FTAIC_CACHE_DIR", str(tmp_path_factory.mktemp("cal_cache")))
    try:
        cal, meta = calibrate(tiny_scenario(), runs=10, threshold_runs=10, workers=1)
    finally:
        mp.undo()
    return cal, meta


def test_calibrate_produces_moments_for_each_test(tiny_calibration):
    cal, meta = tiny_calibration
    K = tiny_scenario().n_steps
    dims = {"controller": 6, "proprioceptive": 4, "visual": 2}
    assert set(cal.moments) == set(dims)
    for name, d in dims.items():
        m = cal.moments[name]
        assert m.kind == "time_varying" and m.runs == 10
        assert m.mean.shape == (K, d) and m.cov.shape == (K, d, d)
        assert np.all(np.isfinite(m.cov))
    assert set(cal.levels) == set(dims)
    assert cal.union_level == pytest.approx(max(cal.levels.values()))
    assert len(meta["union_run_max"]) == 10
    assert meta["key"] == calibration_key(tiny_scenario())


def test_calibration_is_reproducible(tiny_calibration):
    again, _ = calibrate(tiny_scenario(), runs=10, threshold_runs=10, workers=1)
    cal, _ = tiny_calibration
    for name, m in cal.moments.items():
        assert np.array_equal(again.moments[name].cov, m.cov)
    assert again.levels == cal.levels


def test_save_and_load_calibration_round_trip(tiny_calibration, tmp_path):
    cal, meta = tiny_calibration
    path = tmp_path / "sub" / "cal.npz"
    save_calibration(cal, meta, path)
    loaded, loaded_meta = load_calibration(path)
    assert set(loaded.moments) == set(cal.moments)
    for name, m in cal.moments.items():
        got = loaded.moments[name]
        assert got.kind == m.kind and got.runs == m.runs
        assert np.array_equal(got.mean, m.mean, equal_nan=True)
        assert np.array_equal(got.cov, m.cov, equal_nan=True)
    assert loaded.levels == cal.levels
    assert loaded.union_level == cal.union_level
    assert loaded_meta["key"] == meta["key"]
    assert not list(tmp_path.glob("sub/*.tmp*"))  # the temporary file was renamed away


def test_load_calibration_rejects_garbage(tmp_path):
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"this is not a calibration file\x00\x01")
    with pytest.raises(ConfigError, match="not a calibration file"):
        load_calibration(garbage)
    no_meta = tmp_path / "no_meta.npz"
    np.savez(no_meta, controller__mean=np.zeros((1, 2)))
    with pytest.raises(ConfigError):
        load_calibration(no_meta)
    bad_meta = tmp_path / "bad_meta.npz"
    np.savez(
        bad_meta, meta=np.frombuffer(json.dumps({"kinds": {"c": "static"}}).encode(), np.uint8)
    )
    with pytest.raises(ConfigError):
        load_calibration(bad_meta)
    with pytest.raises(ConfigError, match="no such calibration file"):
        load_calibration(tmp_path / "missing.npz")


def test_calibration_for_rejects_a_file_made_for_another_setup(tiny_calibration, tmp_path):
    cal, meta = tiny_calibration
    path = tmp_path / "cal.npz"
    save_calibration(cal, meta, path)
    # the set-up it was made for accepts it (even renamed and with another alpha)
    ok = tiny_scenario(name="renamed", fdi={"calibration": str(path), "alpha": 0.01})
    got = calibration_for(ok)
    assert np.array_equal(got.moments["controller"].cov, cal.moments["controller"].cov)
    other = tiny_scenario(sensors={"encoder": {"sigma": 5e-3}}, fdi={"calibration": str(path)})
    with pytest.raises(ConfigError, match="another set-up"):
        calibration_for(other)


def test_calibration_for_computes_then_reuses_the_disk_cache(tmp_path):
    s = tiny_scenario()
    path = cached_calibration_path(s)
    assert str(path).startswith(str(tmp_path))  # FTAIC_CACHE_DIR is this test's own
    assert not path.exists()
    said: list[str] = []
    first = calibration_for(s, announce=said.append)
    assert path.exists() and len(said) == 1
    second = calibration_for(s.updated({"name": "again"}), announce=said.append)
    assert len(said) == 1  # served from the cache, nothing announced
    assert np.array_equal(first.moments["visual"].cov, second.moments["visual"].cov)
    path.write_bytes(b"corrupt")  # a corrupt cache entry is recomputed
    third = calibration_for(s, announce=said.append)
    assert len(said) == 2
    assert np.array_equal(first.moments["visual"].cov, third.moments["visual"].cov)


# --------------------------------------------------------------------------------------
# 8. Observability of a fault
# --------------------------------------------------------------------------------------

SIGMA_Q = 1e-3
K_OBS, DT_OBS, K0_OBS = 200, 1e-3, 50


def fault_scenario(sensor="encoder", kind="freeze", channels=(0,)) -> Scenario:
    fault = {"sensor": sensor, "kind": kind, "channels": list(channels), "t_start": K0_OBS * DT_OBS}
    if kind == "bias":
        fault["value"] = 0.05
    return tiny_scenario(faults=[fault])


def hand_result(
    q: np.ndarray,
    alarm: np.ndarray | None = None,
    seed: int = 0,
    events: list[tuple[int, int, int]] | None = None,
) -> SimulationResult:
    """A single-run result with encoder readings = q + bounded noise (|noise| ≤ 2σ), the
    detector's ``alarm`` per step and its isolation ``events``."""
    rng = np.random.default_rng(seed)
    K = q.shape[0]
    noise = SIGMA_Q * np.clip(rng.standard_normal(q.shape), -2.0, 2.0)
    dq = np.gradient(q, DT_OBS, axis=0)
    events = [] if events is None else events
    detector = DetectorRecord({}, alarm, None, [events], np.array([len(events)]))
    return SimulationResult(
        t=np.arange(K) * DT_OBS,
        q=q,
        dq=dq,
        mu_q=q.copy(),
        mu_dq=dq.copy(),
        u=np.zeros_like(q),
        goal=np.zeros_like(q),
        F=np.full(K, np.nan),
        residual=np.zeros((K, 6)),
        y_q=q + noise,
        y_dq=dq + SIGMA_Q * np.clip(rng.standard_normal(q.shape), -2.0, 2.0),
        y_v=np.zeros((K, 2)),
        seeds=(seed,),
        scenario_name="hand",
        controller="uaic",
        wall_time_s=0.0,
        detector=detector,
    )


def test_frozen_encoder_on_a_still_arm_is_not_observable():
    s = fault_scenario()
    assert s.step_of(s.faults[0].t_start) == K0_OBS and s.n_steps == K_OBS
    q = np.tile([-0.2, 0.5], (K_OBS, 1))
    q[:, 1] += 0.5 * np.arange(K_OBS) * DT_OBS  # the other joint moves: irrelevant
    result = hand_result(q, alarm=np.zeros(K_OBS, dtype=bool))
    assert observable_step(result, s, 0) is None
    (diag,) = diagnose_faults(result, s)
    assert diag.status == "not_observable"
    assert diag.observable_time is None and diag.detected_time is None
    assert diag.delay_from_observable is None and diag.isolated_sensor is None


def test_frozen_encoder_on_a_moving_arm_becomes_observable_after_3_sigma():
    s = fault_scenario()
    q = np.tile([-0.2, 0.5], (K_OBS, 1))
    q[:, 0] += 0.4 * np.arange(K_OBS) * DT_OBS  # 0.4 mrad per step
    result = hand_result(q, seed=1)
    frozen = result.y_q[K0_OBS, 0]
    expected = next(k for k in range(K0_OBS, K_OBS) if abs(result.q[k, 0] - frozen) > 3 * SIGMA_Q)
    assert K0_OBS < expected < K0_OBS + 20  # (3σ ± 2σ)/0.4 mrad: 3 to 13 steps
    assert observable_step(result, s, 0) == expected
    # detected 5 steps after it became observable, isolated right then
    alarm = np.zeros(K_OBS, dtype=bool)
    alarm[expected + 5 :] = True
    result = hand_result(q, alarm=alarm, seed=1, events=[(expected + 5, ENC, 0)])
    (diag,) = diagnose_faults(result, s)
    assert diag.status == "detected"
    assert diag.observable_time == pytest.approx(expected * DT_OBS)
    assert diag.delay_from_onset == pytest.approx((expected + 5 - K0_OBS) * DT_OBS)
    assert diag.delay_from_observable == pytest.approx(5 * DT_OBS)
    assert diag.isolated_sensor == "encoder" and diag.isolated_channel == 0
    assert diag.isolation_correct is True
    # observable but never alarmed: a miss, not "not observable"
    (miss,) = diagnose_faults(hand_result(q, alarm=np.zeros(K_OBS, dtype=bool), seed=1), s)
    assert miss.status == "missed"


def test_velocity_freeze_uses_the_velocity_sigma_and_non_freezes_count_from_onset():
    s = fault_scenario(sensor="velocity", channels=(1,))
    q = np.tile([-0.2, 0.5], (K_OBS, 1))
    still = hand_result(q)
    assert observable_step(still, s, 0) is None
    t = np.arange(K_OBS) * DT_OBS
    q[:, 1] += 0.5 * (t - t[K0_OBS]).clip(0) ** 2  # accelerates from the onset: dq = t − t0
    moving = hand_result(q, seed=2)
    frozen = moving.y_dq[K0_OBS, 1]
    expected = next(k for k in range(K0_OBS, K_OBS) if abs(moving.dq[k, 1] - frozen) > 3 * SIGMA_Q)
    assert observable_step(moving, s, 0) == expected
    assert observable_step(still, fault_scenario(kind="bias"), 0) == K0_OBS


def test_a_trial_the_disturbance_rule_holds_back_is_not_decided_on(fdi_system):
    """FDISystem._isolation with ``may_isolate`` False for a trial: its decision table does
    not run (no isolation, its exclusion count untouched), the others' does."""
    fdi = fdi_system
    B, k = 2, 17
    state = fdi.start(np.zeros((B, N_JOINTS)), np.zeros((B, N_JOINTS)))
    alarm_c = {
        name: Outcome(np.zeros(B), np.full(B, len(ch)), np.ones(B), np.zeros(B),
                      np.full(B, name == "controller"), np.zeros((B, len(ch))))
        for name, ch in fdi.channels.items()
    }  # fmt: skip
    _, _, _, after = fdi._isolation(k, state, alarm_c, np.array([True, False]))
    assert after.counters["exclusion"].tolist() == [1, 0]
