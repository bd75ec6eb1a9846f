"""The sequential test (issue #12 item 1, docs/fdi.md#the-sequential-test): CUSUMs on each
channel's whitened residual, thresholded for a per-run false-alarm rate. The recursions are
checked against their closed forms (Page's partial-sum form, the Gaussian log-likelihood
ratio), the calibration against its definition, and the two paths against each other."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import norm

from ftaic.calibration import calibrate
from ftaic.diagnosis.calibration import (
    THRESHOLD_KEY,
    calibration_seeds,
    load_calibration,
    save_calibration,
)
from ftaic.diagnosis.sequential import (
    Z2_CLIP,
    mean_cusum_step,
    new_cusums,
    reset_cusums,
    scales_from_maxima,
    sequential_test_step,
    variance_cusum_step,
)
from ftaic.errors import ConfigError
from ftaic.scenario import load_scenario
from ftaic.sim.build import build_run
from ftaic.sim.dispatch import run

from .conftest import SCENARIOS

zs = st.lists(st.floats(-8, 8, allow_nan=False), min_size=1, max_size=60)


@settings(max_examples=200, deadline=None)
@given(zs, st.floats(0.05, 3.0))
def test_the_mean_cusum_is_pages_partial_sum_form(z, drift):
    """g⁺_k = S_k − min_{j ≤ k} S_j with S_k = Σ_{i ≤ k} (z_i − ν), S_0 = 0 (and g⁻ on −z)."""
    g_pos = g_neg = 0.0
    s_pos, s_neg = np.concatenate([[0.0], np.cumsum(np.array(z) - drift)]), np.concatenate(
        [[0.0], np.cumsum(-np.array(z) - drift)]
    )
    for k, value in enumerate(z, 1):
        g_pos, g_neg = mean_cusum_step(g_pos, g_neg, value, drift)
        assert g_pos == pytest.approx(s_pos[k] - s_pos[: k + 1].min(), abs=1e-9)
        assert g_neg == pytest.approx(s_neg[k] - s_neg[: k + 1].min(), abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(st.floats(-4.99, 4.99), st.floats(1.1, 4.0), st.floats(0, 50))
def test_the_variance_increment_is_the_gaussian_log_likelihood_ratio(z, ratio, h):
    """Below the clip the increment is ln N(z; 0, λ²) − ln N(z; 0, 1)."""
    llr = norm.logpdf(z, scale=ratio) - norm.logpdf(z)
    assert variance_cusum_step(h, z, ratio) == pytest.approx(max(0.0, h + llr), abs=1e-9)


def test_one_outlier_adds_at_most_the_clipped_increment():
    ratio = 2.0
    most = 0.5 * (1 - 1 / ratio**2) * Z2_CLIP - math.log(ratio)
    assert variance_cusum_step(0.0, 1e6, ratio) == pytest.approx(most)


def test_the_statistic_is_the_largest_scaled_family_and_reports_each_channels_evidence():
    drifts, L, D = np.array([0.5, 2.0]), 2, 3
    g, maxima = new_cusums(1, L, D)
    g, maxima = g[0, 0], maxima[0, 0]
    scale = np.array([[10.0, 10.0, 0.0], [2.0, 2.0, 0.0], [5.0, 5.0, 0.0]])
    z = np.array([3.0, -1.0, 50.0])  # channel 2 has no scale: it is not tested
    stat = sequential_test_step(g, z, scale, maxima, D, drifts, 2.0, z)
    # channel 0: mean ν=0.5 → 2.5/10, ν=2 → 1/2, variance ½·¾·9 − ln 2 → /5
    var0 = 0.5 * 0.75 * 9 - math.log(2)
    assert z[0] == pytest.approx(max(0.25, 0.5, var0 / 5))
    assert z[1] == pytest.approx(0.5 / 10)  # only g⁻ of ν = 0.5 leaves zero
    assert z[2] == 0.0 and stat == pytest.approx(z[0])
    assert maxima[0, 0] == pytest.approx(2.5) and maxima[1, 2] == pytest.approx(48.0)
    reset_cusums(g[None])
    assert not g.any()


def test_scales_are_the_quantile_of_the_run_maxima():
    maxima = np.arange(100, dtype=float).reshape(100, 1, 1)
    assert scales_from_maxima(maxima, 0.95)[0, 0] == 95.0


# -- in the loop -------------------------------------------------------------------------


def short_scenario(detector: str = "sequential", faults: list | None = None):
    s = load_scenario(SCENARIOS / "paper_healthy.toml")
    return s.updated({
        "simulation": {"duration": 2.0},
        "targets": [{"t": 0.0, "q": [-0.2, 0.5]}],
        "fdi": {"enabled": True, "detector": detector},
        "faults": faults or [],
    })  # fmt: skip


ENCODER_BIAS_4_SIGMA = [
    {"sensor": "encoder", "kind": "bias", "channels": [0], "value": 0.004, "t_start": 1.2}
]


@pytest.fixture(scope="module")
def calibrated():
    s = short_scenario()
    cal, meta = calibrate(s, runs=20, threshold_runs=20)
    return s, cal, meta


def test_a_sequential_calibration_stores_scales_and_its_level(calibrated, tmp_path):
    s, cal, meta = calibrated
    assert set(cal.scales) == {"controller", "proprioceptive", "visual"}
    L = len(s.fdi.sequential.drifts)
    assert cal.scales["controller"].shape == (L + 1, 6) and (cal.scales["visual"] > 0).all()
    assert cal.sequential_level == pytest.approx(max(meta["union_run_max"]))
    save_calibration(cal, meta, tmp_path / "c.npz")
    back, _ = load_calibration(tmp_path / "c.npz")
    assert back.sequential_level == cal.sequential_level
    for name in cal.scales:
        assert np.array_equal(back.scales[name], cal.scales[name])


def test_the_threshold_runs_reach_the_level_and_do_not_cross_it(calibrated):
    """The level is the largest normalised statistic of the threshold runs: tested again
    with the calibration, the largest of them is exactly at the alarm boundary, none over."""
    s, cal, _ = calibrated
    setup = build_run(s).with_calibration(cal)
    seeds = calibration_seeds(THRESHOLD_KEY, 20)
    r = run(setup, seeds, fdi_mode="test", record=(), workers=1)
    worst = max(float(np.max(r.detector.summary.max_ratio(t))) for t in r.detector.summary.tests)
    assert worst == pytest.approx(1.0, rel=1e-9)
    assert not any(r.detector.summary.max_ratio(t).max() > 1.0 + 1e-9
                   for t in r.detector.summary.tests)  # fmt: skip


@pytest.mark.parametrize("reference", [False, True])
def test_a_four_sigma_encoder_bias_is_isolated_within_50_ms(calibrated, reference):
    """4σ on one channel adds ~16 to d², far below the per-step threshold n_r/α = 120; the
    CUSUMs name the channel within 50 ms of the onset (step 1200)."""
    s, cal, _ = calibrated
    faulty = s.updated({"faults": ENCODER_BIAS_4_SIGMA})
    seq = run(build_run(faulty).with_calibration(cal), [1, 2, 3, 4], fdi_mode="on",
              reference=reference, workers=1).detector  # fmt: skip
    for events in seq.events:
        step, sensor, channel = events[0]
        assert (sensor, channel) == (0, 0) and 1200 <= step <= 1250


def test_both_paths_run_the_same_sequential_test(calibrated):
    s, cal, _ = calibrated
    setup = build_run(s.updated({"faults": ENCODER_BIAS_4_SIGMA})).with_calibration(cal)
    seeds = [1, 2, 3]
    ref = run(setup, seeds, fdi_mode="on", reference=True, workers=1).detector
    fast = run(setup, seeds, fdi_mode="on", workers=1).detector
    assert ref.events == fast.events and ref.event_tests == fast.event_tests
    for name in ref.tests:
        np.testing.assert_allclose(fast.tests[name].normalized, ref.tests[name].normalized,
                                   rtol=1e-9, atol=1e-9)  # fmt: skip
    np.testing.assert_allclose(fast.sequential_max, ref.sequential_max, rtol=1e-9, atol=1e-9)


def test_after_the_first_isolation_the_per_step_test_decides(calibrated):
    s, cal, _ = calibrated
    setup = build_run(s.updated({"faults": ENCODER_BIAS_4_SIGMA})).with_calibration(cal)
    det = run(setup, [1], fdi_mode="on", workers=1).detector
    first = det.events[0][0][0]
    threshold = det.tests["controller"].threshold[0]
    assert np.isnan(threshold[: first + 1]).all()  # the sequential test: no threshold on d²
    assert np.isfinite(threshold[first + 1 :]).all()  # the per-step test's n_r/α


def test_the_sequential_settings_are_checked():
    s = short_scenario()
    for bad, field in (({"drifts": []}, "drifts"), ({"variance_ratio": 1.0}, "variance_ratio"),
                       ({"scale_quantile": 1.0}, "scale_quantile")):  # fmt: skip
        with pytest.raises(ConfigError, match=field):
            s.updated({"fdi": {"sequential": bad}})
    with pytest.raises(ConfigError, match="--threshold-runs"):
        calibrate(s, runs=10, threshold_runs=0)


def test_the_step_api_runs_the_sequential_test_as_the_closed_loop(calibrated):
    """Fed the closed loop's readings, the step object isolates at the same steps."""
    from ftaic.control import UAICStepper

    s, cal, _ = calibrated
    setup = build_run(s.updated({"faults": ENCODER_BIAS_4_SIGMA})).with_calibration(cal)
    r = run(setup, [2], fdi_mode="on", workers=1).trial(0)
    ctrl = UAICStepper(setup)
    isolations = []
    for k in range(len(r.t)):
        _, d = ctrl.step_diagnosed(np.concatenate([r.y_q[k], r.y_dq[k], r.y_v[k]]), r.goal[k])
        if d.isolated is not None:
            isolations.append((k, *d.isolated))
    expected = [(k, ("encoder", "velocity", "camera")[s_], None if c < 0 else c)
                for k, s_, c in r.events]  # fmt: skip
    assert isolations == expected and expected
