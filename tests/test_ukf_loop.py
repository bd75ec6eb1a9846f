"""The UKF baseline in the closed loop: a UKF set-up (:meth:`RunSetup.with_ukf`) on the
compiled loop against the readable reference loop (:func:`ftaic.sim.reference_loop.run_batch`,
one trial per seed), segments, missing readings, the healthy alarm rate and the detection and
isolation of a camera bias.

The UKF's NIS test is the detector's "controller" test (``result.detector.tests
["controller"]``: d2 the NIS, threshold χ²_{1−α}(dof), normalized NIS / threshold, alarm);
``result.residual`` is the innovation ν and mu_q, mu_dq the corrected estimate.

Tolerances: q, q̇, the estimate, the readings, the innovation and u to 1e-9 relative
(|Δ| / max(1, |ref|)), the NIS and its normalised value to 1e-9 relative; alarms and the
isolation events (step, sensor, channel) exactly equal.
"""

from __future__ import annotations

import copy
import os
import subprocess
import sys
import textwrap
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from ftaic.baselines.ukf import UKFSettings, nis_threshold
from ftaic.baselines.ukf_estimator import NISDetector, UKFController
from ftaic.diagnosis import streaming
from ftaic.diagnosis.streaming import STREAM_SWEEP, split_step, summary_from_steps
from ftaic.errors import ConfigError
from ftaic.fast import driver
from ftaic.fast.driver import run_batch_fast
from ftaic.scenario import load_scenario, scenario_from_dict
from ftaic.sim.build import RunSetup, build_run
from ftaic.sim.closed_loop import TRAJECTORY, run_batch
from ftaic.sim.result import SimulationResult

from .conftest import SCENARIOS

TOL = 1e-9
SETTINGS = UKFSettings()
SEEDS = [1, 2]

#: 1.5 s, exact camera model, goal change at 0.6 s, faults at 0.7 s (tests/test_fast_path.py)
BASE: dict[str, Any] = {
    "name": "ukf_loop",
    "simulation": {"duration": 1.5, "seed": 1},
    "sensors": {"camera": {"model": "exact"}},
    "controller": {"precision": {"camera": 0.2}},
    "targets": [{"t": 0.0, "q": [-0.2, 0.5]}, {"t": 0.6, "q": [-0.6, 0.2]}],
    "fdi": {"enabled": True, "alpha": 0.1, "detector": "per_step", "disturbance": {"enabled": False}},
}

CAMERA_BIAS = [{"sensor": "camera", "kind": "bias", "value": 0.04, "t_start": 0.7}]
ENCODER_FREEZE = [{"sensor": "encoder", "kind": "freeze", "channels": [0], "t_start": 0.7}]
DROPOUT = [
    {"sensor": "encoder", "kind": "dropout", "channels": [1], "t_start": 0.7, "t_end": 0.9},
    {"sensor": "camera", "kind": "dropout", "channels": [0], "t_start": 0.8, "t_end": 1.0},
    {"sensor": "velocity", "kind": "dropout", "channels": [0], "t_start": 0.85, "t_end": 0.9},
    {"sensor": "camera", "kind": "dropout", "t_start": 1.05, "t_end": 1.1},
]
#: every sensor silent for 0.1 s (no usable row), under a 30 Hz camera
ALL_DROPOUT = [
    {"sensor": s, "kind": "dropout", "t_start": 0.3, "t_end": 0.4}
    for s in ("encoder", "velocity", "camera")
]

#: name → (scenario changes, faults, fdi_mode)
CASES: dict[str, tuple[dict, list, str]] = {
    # α = 0.01: fewer false isolations before the onset (α = 0.1 has excluded most rows by then)
    "camera_bias_channel": ({"fdi": {"alpha": 0.01}}, CAMERA_BIAS, "on"),
    "encoder_freeze_channel": ({"fdi": {"alpha": 0.01}}, ENCODER_FREEZE, "on"),
    "dropout_none": ({"fdi": {"recovery": "none"}}, DROPOUT, "on"),
    "camera_100hz_bias_none": (
        {"sensors": {"camera": {"rate_hz": 100.0}}, "fdi": {"recovery": "none"}},
        CAMERA_BIAS,
        "on",
    ),
    "no_camera_freeze_sensor": (
        {"sensors": {"camera": {"enabled": False}}, "fdi": {"recovery": "sensor"}},
        ENCODER_FREEZE,
        "on",
    ),
    "camera_bias_test_mode": ({}, CAMERA_BIAS, "test"),
    "delay_3_rk4_block_off": (
        {
            "simulation": {"control_delay_steps": 3, "integrator": "rk4"},
            "disturbances": [{"kind": "block", "t_start": 0.2, "duration": 0.1}],
        },
        ENCODER_FREEZE,
        "off",
    ),
    "all_dropout_camera_30hz": (
        {"sensors": {"camera": {"rate_hz": 30.0}}, "fdi": {"alpha": 0.01}},
        ALL_DROPOUT,
        "on",
    ),
}


def merged(base: dict, changes: dict) -> dict:
    out = copy.deepcopy(base)
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merged(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def make_setup(changes: dict, faults: list, base: dict = BASE) -> RunSetup:
    data = merged(base, changes)
    data["faults"] = copy.deepcopy(faults)
    return build_run(scenario_from_dict(data, source="<test_ukf_loop>"))


def ukf_setup(setup: RunSetup, settings: UKFSettings = SETTINGS) -> RunSetup:
    """The set-up with the UKF baseline as controlling estimator and its NIS detector."""
    out = setup.with_ukf(settings)
    assert isinstance(out.controller, UKFController) and out.controller.settings is settings
    assert setup.fdi is None or isinstance(out.fdi, NISDetector)
    return out


def run_fast(setup: RunSetup, seeds, **kwargs) -> SimulationResult:
    """The compiled loop on the UKF set-up of ``setup``."""
    return run_batch_fast(ukf_setup(setup), seeds, **kwargs)


def nis(result: SimulationResult):  # noqa: ANN201 - a TestRecord
    """The NIS test's per-step record (the detector's "controller" test)."""
    assert result.detector is not None and list(result.detector.tests) == ["controller"]
    return result.detector.tests["controller"]


def assert_rel(name: str, ref: np.ndarray, fast: np.ndarray, tol: float = TOL) -> float:
    """|Δ| / max(1, |ref|) ≤ tol with NaN at the same places; returns the largest."""
    ref, fast = np.asarray(ref, dtype=float), np.asarray(fast, dtype=float)
    assert ref.shape == fast.shape, (name, ref.shape, fast.shape)
    np.testing.assert_array_equal(np.isnan(ref), np.isnan(fast), err_msg=f"{name}: NaN places")
    ok = ~np.isnan(ref)
    diff = np.abs(ref[ok] - fast[ok]) / np.maximum(1.0, np.abs(ref[ok]))
    worst = float(diff.max(initial=0.0))
    assert worst <= tol, f"{name}: max relative difference {worst:.3e} > {tol:g}"
    return worst


def summary_of_steps(result: SimulationResult, setup: RunSetup) -> streaming.StreamSummary:
    """The run summary folded from the per-step record of the NIS test (row 0, level 1)."""
    test, det = nis(result), result.detector
    B, K = det.alarm.shape
    normalized = np.full((B, 3, K), np.nan)
    test_alarm = np.zeros((B, 3, K), dtype=bool)
    normalized[:, 0], test_alarm[:, 0] = test.normalized, test.alarm
    active = np.array([True, False, False])
    return summary_from_steps(
        normalized,
        test_alarm,
        det.alarm,
        np.ones(3),
        active,
        split_step(setup),
        np.asarray(STREAM_SWEEP),
        ("controller",),
    )


def check_against_reference(setup: RunSetup, fdi_mode: str, seeds=SEEDS) -> dict[str, float]:
    """The fast path on ``seeds`` equals the reference loop run on each seed alone; returns
    the largest errors."""
    ukf = ukf_setup(setup)
    fast = run_batch_fast(ukf, seeds, fdi_mode=fdi_mode, workers=1)
    assert fast.controller == "ukf"
    assert np.all(np.isnan(fast.F))
    worst: dict[str, float] = {}
    for b, seed in enumerate(seeds):
        ref = run_batch(ukf, [seed], fdi_mode=fdi_mode).trial(0)
        assert ref.controller == "ukf"
        for name in ("q", "dq", "mu_q", "mu_dq", "u", "y_q", "y_dq", "y_v", "residual"):
            w = assert_rel(name, getattr(ref, name), getattr(fast, name)[b])
            worst[name] = max(worst.get(name, 0.0), w)
        if fdi_mode == "off":  # no detector: no NIS record, alarms or events
            assert fast.detector is None and ref.detector is None
            assert fast.monitor is None and ref.monitor is None
            continue
        r, f = nis(ref), nis(fast).trial(b)
        worst["nis"] = max(worst.get("nis", 0.0), assert_rel("nis", r.d2, f.d2))
        np.testing.assert_array_equal(f.threshold, r.threshold)
        assert_rel("norm", r.normalized, f.normalized)
        np.testing.assert_array_equal(f.alarm, r.alarm)
        np.testing.assert_array_equal(fast.detector.alarm[b], ref.detector.alarm)
        np.testing.assert_array_equal(ref.detector.alarm, r.alarm)
        if fdi_mode == "on":
            assert fast.detector.events[b] == ref.events, (fast.detector.events[b], ref.events)
            assert fast.detector.event_count[b] == len(ref.events)
        else:
            assert fast.detector.events is None and fast.detector.event_count is None
            assert ref.detector.events is None and ref.events == []
        # the reference's summary is the fast path's (counts exact, maxima to TOL)
        rs, fs = ref.detector.summary, fast.detector.summary.trial(b)
        assert (rs.split, rs.tests) == (fs.split, fs.tests)
        exact = np.ones(rs.values.shape[-1], dtype=bool)
        exact[[streaming.MAX_PRE, streaming.MAX_POST]] = False
        np.testing.assert_array_equal(rs.values[..., exact], fs.values[..., exact])
        for col in (streaming.MAX_PRE, streaming.MAX_POST):  # −inf: nothing tested
            r_max, f_max = rs.values[..., col], fs.values[..., col]
            fin = np.isfinite(r_max)
            np.testing.assert_array_equal(np.isfinite(f_max), fin)
            np.testing.assert_array_equal(f_max[~fin], r_max[~fin])
            assert_rel("stream max ratio", r_max[fin], f_max[fin])
    if fdi_mode != "off":
        # the streamed summary is the per-step record's
        again = summary_of_steps(fast, setup)
        np.testing.assert_array_equal(fast.detector.summary.values, again.values)
        assert fast.detector.summary.tests == ("controller",)
    return worst


@pytest.mark.parametrize("case", list(CASES))
def test_kernel_equals_the_reference_loop(case):
    changes, faults, mode = CASES[case]
    setup = make_setup(changes, faults)
    worst = check_against_reference(setup, mode)
    print(f"{case}: " + ", ".join(f"{k} {v:.1e}" for k, v in worst.items()))


def test_kernel_equals_the_reference_loop_with_the_tabulated_gp():
    """The paper's camera model (the tabulated GP) over the first 1.5 s, camera bias at 0.7 s."""
    data = load_scenario(SCENARIOS / "paper_healthy.toml").model_dump()
    data = merged(data, {"simulation": {"duration": 1.5}, "fdi": {"enabled": True, "alpha": 0.01}})
    data["targets"] = data["targets"][:1]
    data["faults"] = copy.deepcopy(CAMERA_BIAS)
    setup = build_run(scenario_from_dict(data, source="<test_ukf_loop gp>"), free_energy=False)
    assert type(setup.controller.camera).__name__ == "TabulatedGP"
    worst = check_against_reference(setup, "on", seeds=[1])
    print("tabulated GP: " + ", ".join(f"{k} {v:.1e}" for k, v in worst.items()))


def test_recovery_drops_the_isolated_rows():
    """After an isolation with recovery "channel" the innovation is NaN on the channel (the
    whole camera for −1) for the rest of the run, with "sensor" on the whole sensor; with
    "none" every row stays in use. Isolations are a refractory window apart."""
    n = 2
    for recovery in ("channel", "sensor", "none"):
        setup = make_setup({"fdi": {"recovery": recovery}}, CAMERA_BIAS)
        res = run_fast(setup, SEEDS, workers=1)
        for b, events in enumerate(res.detector.events):
            assert events, "α = 0.1 over 1.5 s: there are isolations"
            for k, sensor, channel in events:
                base, width = (0, n, 2 * n)[sensor], 2
                whole = channel < 0 or recovery == "sensor"
                cols = list(range(base, base + width)) if whole else [base + channel]
                later = res.residual[b, k + 1 :][:, cols]
                if recovery == "none":
                    assert np.all(np.isfinite(later)), (k, sensor, channel)
                else:
                    assert np.all(np.isnan(later)), (k, sensor, channel)
            ks = [e[0] for e in events]
            gaps = np.diff(ks)
            assert np.all(gaps >= setup.fdi.settings.refractory_steps), ks


def test_segments_continue_exactly(monkeypatch):
    setup = make_setup({}, CAMERA_BIAS)
    assert setup.n_steps > 1024
    whole = run_fast(setup, SEEDS, workers=1)
    monkeypatch.setattr(driver, "SEGMENT", 1024)
    pieces = run_fast(setup, SEEDS, workers=1)
    for name in TRAJECTORY:
        np.testing.assert_array_equal(getattr(pieces, name), getattr(whole, name), err_msg=name)
    np.testing.assert_array_equal(nis(pieces).d2, nis(whole).d2, err_msg="NIS")
    np.testing.assert_array_equal(nis(pieces).normalized, nis(whole).normalized, err_msg="norm")
    np.testing.assert_array_equal(pieces.detector.alarm, whole.detector.alarm, err_msg="alarm")
    np.testing.assert_array_equal(pieces.detector.summary.values, whole.detector.summary.values)
    assert pieces.detector.events == whole.detector.events


def test_two_workers_give_the_same_run():
    setup = make_setup({}, CAMERA_BIAS)
    one = run_fast(setup, [1, 2, 3], workers=1)
    two = run_fast(setup, [1, 2, 3], workers=2)
    for name in TRAJECTORY:
        np.testing.assert_array_equal(getattr(two, name), getattr(one, name), err_msg=name)
    assert two.detector.events == one.detector.events


def test_the_step_loop_does_not_allocate():
    """numba's NRT allocation count of one kernel call does not grow with its steps
    (1 s vs 5 s in one segment; counted in a child interpreter with NUMBA_NRT_STATS)."""
    code = textwrap.dedent(
        f"""
        from numba.core.runtime import rtsys
        from ftaic.baselines.ukf import UKFSettings
        from ftaic.fast.driver import SEGMENT, run_batch_fast
        from ftaic.scenario import scenario_from_dict
        from ftaic.sim.build import build_run

        base = {BASE!r}
        base["faults"] = {CAMERA_BIAS!r}
        def allocations(duration):
            base["simulation"]["duration"] = duration
            setup = build_run(scenario_from_dict(base, source="x")).with_ukf(UKFSettings())
            assert setup.n_steps <= SEGMENT
            before = rtsys.get_allocation_stats().alloc
            run_batch_fast(setup, [1], workers=1)
            return rtsys.get_allocation_stats().alloc - before

        setup = build_run(scenario_from_dict(base, source="x")).with_ukf(UKFSettings())
        run_batch_fast(setup, [1], workers=1)  # load the kernels
        print(allocations(1.0), allocations(5.0))
        """
    )
    env = dict(os.environ, NUMBA_NRT_STATS="1")
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    short, long = out.stdout.split()
    print(f"NRT allocations of one call: {short} (1 s), {long} (5 s)")
    assert int(short) > 0 and short == long, out.stdout + out.stderr


def test_missing_readings_do_not_crash():
    """No usable row for 0.1 s (and a 30 Hz camera): the filter predicts, the NIS is NaN
    there, nothing alarms, the estimate and the arm stay on track."""
    changes, faults, _ = CASES["all_dropout_camera_30hz"]
    setup = make_setup(changes, faults)
    res = run_fast(setup, SEEDS, workers=1)
    dark = slice(300, 400)
    assert np.all(np.isfinite(res.mu_q)) and np.all(np.isfinite(res.u))
    assert np.all(np.isnan(res.residual[:, dark]))
    assert np.all(np.isnan(nis(res).d2[:, dark]))
    assert np.all(np.isnan(nis(res).threshold[:, dark]))
    assert not res.detector.alarm[:, dark].any()
    # the estimate tracks the arm through the gap, and the run ends where the healthy one does
    assert np.max(np.abs(res.q - res.mu_q)) < 5e-3
    healthy = run_fast(make_setup(changes, []), SEEDS, workers=1)
    assert np.max(np.abs(res.q[:, -1] - healthy.q[:, -1])) < 5e-3
    # between camera frames the camera rows are never used
    frames = np.arange(setup.n_steps) % setup.sensors.camera_period == 0
    assert np.all(np.isnan(res.residual[:, ~frames, 4:]))


def test_healthy_alarm_rate():
    """5 s healthy at α = 0.05, test only: per-step rate ≤ 0.08 (measured ≈ 0.043)."""
    setup = make_setup({"simulation": {"duration": 5.0}, "fdi": {"alpha": 0.05}}, [])
    res = run_fast(setup, [1, 2], fdi_mode="test", workers=1)
    rate = res.detector.alarm.mean()
    d2 = nis(res).d2
    print(
        f"healthy 5 s, α = 0.05: per-step alarm rate {rate:.4f}, mean NIS {d2.mean():.3f} (dof 6)"
    )
    assert np.all(nis(res).threshold == nis_threshold(6, 0.05))
    assert rate <= 0.08
    assert abs(d2.mean() - 6.0) <= 0.6


def test_camera_bias_is_detected_and_isolated():
    """+0.04 m on the camera from 0.7 s, α = 0.05, recovery "none" (every later alarm is
    the fault's): the NIS alarms at nearly every step after the onset and the first
    isolation after it names the whole camera."""
    setup = make_setup({"fdi": {"alpha": 0.05, "recovery": "none"}}, CAMERA_BIAS)
    onset = setup.sensors.faults[0].k_start
    seeds = [1, 2, 3]
    res = run_fast(setup, seeds, workers=1)
    rate_after = res.detector.alarm[:, onset : onset + 50].mean(axis=1)
    print(f"camera bias: alarm rate over the first 50 ms {rate_after}")
    assert np.all(rate_after >= 0.9)
    refractory = setup.fdi.settings.refractory_steps
    for events in res.detector.events:
        after = [e for e in events if e[0] >= onset]
        assert after, events
        k, sensor, channel = after[0]
        assert (sensor, channel) == (2, -1)
        assert k < onset + refractory  # as soon as the refractory window allows
        assert all(e[1:] == (2, -1) for e in after)


def matched_settings(setup: RunSetup, base: UKFSettings | None = None) -> UKFSettings:
    """``base`` (default :class:`UKFSettings`) with R from the run's sensors' σ."""
    sens = setup.sensors
    return replace(
        base or UKFSettings(), sigma_q=sens.sigma_q, sigma_dq=sens.sigma_dq, sigma_v=sens.sigma_v
    )


def test_matched_settings_take_the_sensor_noise():
    setup = make_setup({"sensors": {"encoder": {"sigma": 2e-3}, "camera": {"sigma": 5e-3}}}, [])
    s = matched_settings(setup)
    assert (s.sigma_q, s.sigma_dq, s.sigma_v) == (2e-3, 1e-3, 5e-3)
    assert s.process_std_dq == SETTINGS.process_std_dq
    # the UKF set-up's filter takes them: its prior P0 and its R
    ctrl = ukf_setup(setup, s).controller
    _, P0 = ctrl.initial_belief(np.zeros(2), np.zeros(2))
    np.testing.assert_array_equal(np.diag(P0), [2e-3**2] * 2 + [1e-3**2] * 2)
    (f,) = ctrl.initial_state(np.zeros((1, 2)), np.zeros((1, 2))).filters
    np.testing.assert_array_equal(f.R_diag, [2e-3**2] * 2 + [1e-3**2] * 2 + [5e-3**2] * 2)


def test_invalid_uses_raise():
    setup = make_setup({}, [])
    with pytest.raises(ConfigError):
        run_fast(setup, [1], fdi_mode="monitor", workers=1)
    aic = make_setup({"controller": {"type": "aic"}}, [])
    with pytest.raises(ConfigError):  # the UKF baseline uses the u-AIC's PID
        aic.with_ukf(SETTINGS)
