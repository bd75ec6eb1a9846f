"""Disturbances told from sensor faults (issue #12 item 2, docs/fdi.md#disturbances): the
structured residuals against their definitions, the decision against its table, the
calibration against its definition, the two paths and the step API against each other, and
the rule in the loop: a block is reported as a disturbance and isolates nothing, a sensor
fault is isolated and reported as none."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ftaic.calibration import calibrate
from ftaic.diagnosis.calibration import (
    THRESHOLD_KEY,
    calibration_problem,
    calibration_seeds,
    healthy_scenario,
    load_calibration,
    save_calibration,
)
from ftaic.diagnosis.decision import new_counters
from ftaic.diagnosis.disturbance import (
    DISTURBANCE,
    NOTHING,
    OPEN,
    PENDING,
    SENSOR_FAULT,
    STILL_SIGMAS,
    DisturbanceLog,
    DisturbanceModel,
    accumulate_velocity_readings,
    disturbance_decision,
    encoder_observer_residual,
    encoder_velocity_residual,
    held_still,
    new_disturbance_log,
    observer_gains,
)
from ftaic.diagnosis.evaluation import fdi_summary
from ftaic.errors import ConfigError
from ftaic.scenario import load_scenario, scenario_from_dict
from ftaic.sim.build import build_run
from ftaic.sim.dispatch import run

from .conftest import SCENARIOS

DT = 1e-3

# -- the residuals -----------------------------------------------------------------------


@settings(max_examples=100, deadline=None)
@given(st.integers(1, 12), st.integers(0, 27),
       st.lists(st.floats(-3, 3, allow_nan=False), min_size=80, max_size=80))  # fmt: skip
def test_kv_is_the_smaller_of_the_two_alignments(window, extra, values):
    """Kv at step k: Δ = y_q,k − y_q,k−W against Δt Σ y_q̇ over [k−W, k) and (k−W, k]."""
    k = window + extra
    y, ydq = np.array(values[:40]).reshape(-1, 1), np.array(values[40:]).reshape(-1, 1)
    ring_q, ring_dq = np.zeros((window + 1, 1)), np.zeros((window + 1, 1))
    for i in range(k - window, k + 1):
        ring_q[i % (window + 1)], ring_dq[i % (window + 1)] = y[i], ydq[i]
    out = np.zeros(1)
    encoder_velocity_residual(ring_q, ring_dq, k, DT, out)
    delta = y[k, 0] - y[k - window, 0]
    forward = delta - DT * ydq[k - window : k, 0].sum()
    backward = delta - DT * ydq[k - window + 1 : k + 1, 0].sum()
    expected = forward if abs(forward) <= abs(backward) else backward
    assert out[0] == pytest.approx(expected, abs=1e-12)


def test_the_observer_is_the_critically_damped_alpha_beta_filter():
    gain_q, gain_dq = observer_gains(10.0, DT)
    lam = 1 - 10.0 * DT
    assert gain_q == pytest.approx(1 - lam**2) and gain_dq == pytest.approx((1 - lam) ** 2 / DT)
    obs = np.array([0.1, -0.2, 1.0, 2.0])  # q̂, q̂̇
    y_q, accel, out = np.array([0.2, -0.1]), np.array([3.0, -4.0]), np.zeros(2)
    encoder_observer_residual(obs, y_q, accel, gain_q, gain_dq, DT, out)
    q_pred = np.array([0.1, -0.2]) + DT * np.array([1.0, 2.0])
    dq_pred = np.array([1.0, 2.0]) + DT * accel
    np.testing.assert_allclose(out, y_q - q_pred, atol=1e-15)
    np.testing.assert_allclose(obs[:2], q_pred + gain_q * out, atol=1e-15)
    np.testing.assert_allclose(obs[2:], dq_pred + gain_dq * out, atol=1e-12)
    obs2 = np.array([0.1, -0.2, 1.0, 2.0])
    encoder_observer_residual(obs2, np.array([np.nan, -0.1]), accel, gain_q, gain_dq, DT, out)
    assert np.isnan(out[0]) and obs2[0] == pytest.approx(q_pred[0])  # missing: predict only


# -- the decision ------------------------------------------------------------------------


def decision_model(lookback=2, decision=5, quiet=3) -> DisturbanceModel:
    C = 8
    return DisturbanceModel(True, 0.0, 0.0, 10, lookback, decision, quiet, np.zeros(C),
                            np.ones(C), np.ones((3, C)), np.ones(4), np.array([0.5, 2.0]),
                            2.0)  # fmt: skip


def labels_of(model, script, readings=None):
    """Feed (alarm, E, Vel, Kc, Kv) crossings and the velocity readings (K, 2) (default
    missing) step by step, as :func:`disturbance_step` does; the labels and the log."""
    counters, log = new_counters(1), new_disturbance_log(1)
    one = DisturbanceLog(log.start[0], log.end[0])
    still = np.zeros((2, 2))
    readings = np.full((len(script), 2), np.nan) if readings is None else readings
    out = []
    for k, (alarm, *flags) in enumerate(script):
        groups = np.array([2.0 if f else 0.0 for f in flags])
        accumulate_velocity_readings(still, readings[k], counters[0]["label"] == PENDING)
        out.append(disturbance_decision(model, groups, counters[0], one, alarm, still, k))
    kept = int(counters["disturbances"][0])
    return out, list(zip(log.start[0, :kept], log.end[0, :kept], strict=True))


def test_e_and_vel_with_the_alarm_make_a_disturbance_that_ends_when_quiet():
    script = [(0, 0, 0, 0, 0), (1, 1, 1, 0, 0), (1, 1, 1, 0, 0), (0, 0, 0, 0, 0),
              (0, 0, 0, 0, 0), (0, 0, 0, 0, 0), (0, 0, 0, 0, 0)]  # fmt: skip
    labels, log = labels_of(decision_model(), script)
    assert labels == [NOTHING, DISTURBANCE, DISTURBANCE, DISTURBANCE, DISTURBANCE, NOTHING,
                      NOTHING]  # fmt: skip
    assert log == [(1, 5)]


def test_a_consistency_crossing_is_a_sensor_fault_even_during_a_disturbance():
    labels, _ = labels_of(decision_model(), [(1, 0, 0, 1, 0)])
    assert labels == [SENSOR_FAULT]
    labels, log = labels_of(decision_model(), [(1, 1, 1, 0, 0), (0, 0, 0, 0, 1)])
    assert labels == [DISTURBANCE, SENSOR_FAULT] and log == [(0, 1)]


def test_an_alarm_without_both_dynamics_residuals_is_a_sensor_fault_after_the_window():
    labels, log = labels_of(decision_model(decision=5), [(1, 1, 0, 0, 0)] * 7)
    assert labels == [PENDING] * 5 + [SENSOR_FAULT] * 2 and log == []


SIGMA = 1 / np.sqrt(2)  # the velocity readings' σ of decision_model (σ_Vel = 1)
STILL = np.random.default_rng(5).normal(0.0, SIGMA, (102, 2))  # a held arm's readings


def test_vel_alone_with_the_arm_held_still_is_a_disturbance_after_the_window():
    """A block of an arm at rest: E never sees it, the velocity sensors read noise about 0."""
    script = [(0, 0, 0, 0, 0)] + [(1, 0, 1, 0, 0)] * 101
    labels, log = labels_of(decision_model(decision=100), script, STILL)
    assert labels == [NOTHING] + [PENDING] * 100 + [DISTURBANCE] and log == [(101, OPEN)]


@pytest.mark.parametrize("fault", ["bias", "noise", "freeze", "drift", "missing"])
def test_vel_alone_with_a_faulty_velocity_sensor_is_a_sensor_fault(fault):
    """What a velocity-sensor fault on a resting arm does to its readings fails the test."""
    y = STILL.copy()
    k = np.arange(102)
    y[:, 1] = {"bias": y[:, 1] + 1.0 * SIGMA, "noise": 2.0 * y[:, 1], "freeze": y[0, 1],
               "drift": y[:, 1] + 0.02 * SIGMA * k, "missing": np.where(k == 50, np.nan, y[:, 1])
               }[fault]  # fmt: skip
    script = [(0, 0, 0, 0, 0)] + [(1, 0, 1, 0, 0)] * 101
    labels, _ = labels_of(decision_model(decision=100), script, y)
    assert labels[-1] == SENSOR_FAULT and labels[-2] == PENDING


@settings(max_examples=200, deadline=None)
@given(st.integers(2, 300), st.floats(-3, 3), st.floats(0.2, 3), st.integers(0, 2**32 - 1))
def test_held_still_is_its_definition(steps, shift, scale, seed):
    """|ȳ| ≤ c σ/√N and |s²/σ² − 1| ≤ c √(2/N) on every joint, σ = σ_Vel/√2."""
    model = decision_model()
    y = np.random.default_rng(seed).normal(shift * SIGMA / np.sqrt(steps), scale * SIGMA,
                                           (steps, 2))  # fmt: skip
    sums = np.array([y.sum(0), (y * y).sum(0)])
    mean, var = y.mean(0), (y * y).mean(0) - y.mean(0) ** 2
    c = STILL_SIGMAS
    expected = bool(np.all((np.abs(mean) <= c * SIGMA / np.sqrt(steps))
                           & (np.abs(var / SIGMA**2 - 1) <= c * np.sqrt(2 / steps))))  # fmt: skip
    assert held_still(model, sums, steps) == expected


def test_an_alarm_no_residual_of_the_rule_confirms_isolates_nothing():
    script = [(1, 0, 0, 0, 0)] * 8 + [(0, 0, 0, 0, 0)]
    labels, log = labels_of(decision_model(decision=5), script)
    assert labels == [PENDING] * 8 + [NOTHING] and log == []


def test_crossings_older_than_the_lookback_do_not_count():
    script = [(0, 1, 1, 0, 0)] + [(0, 0, 0, 0, 0)] * 2 + [(1, 0, 0, 0, 0)]
    labels, _ = labels_of(decision_model(lookback=2), script)
    assert labels[-1] == PENDING  # crossed at 0, alarm at 3: 3 > H = 2 steps before
    labels, _ = labels_of(decision_model(lookback=3), script)
    assert labels[-1] == DISTURBANCE


# -- in the loop -------------------------------------------------------------------------


def short_scenario(faults=None, disturbances=None):
    """paper_healthy, 2 s, with ``[fdi]``'s defaults (the paper's scenarios pin the
    per-step test; the default is the sequential test with the rule, docs/fdi.md#defaults)."""
    data = load_scenario(SCENARIOS / "paper_healthy.toml").model_dump()
    data["fdi"] = {"enabled": True}
    s = scenario_from_dict(data)
    assert s.fdi.detector == "sequential" and s.fdi.disturbance.enabled
    return s.updated({
        "simulation": {"duration": 2.0},
        "targets": [{"t": 0.0, "q": [-0.2, 0.5]}],
        "faults": faults or [],
        "disturbances": disturbances or [],
    })  # fmt: skip


#: the URDF arms' scenarios (issue #15) came after [fdi]'s default changed: they run it, and
#: docs/urdf.md's figures are measured with it
URDF_ARMS = ("ur5_", "xarm7_")


@pytest.mark.parametrize(
    "path",
    [p for p in sorted(SCENARIOS.glob("*.toml")) if not p.name.startswith(URDF_ARMS)],
    ids=lambda p: p.stem,
)
def test_the_shipped_scenarios_pin_the_papers_test(path):
    """``make demo`` and ``ftaic reproduce`` report the paper's per-step test."""
    f = load_scenario(path).fdi
    assert f.detector == "per_step" and not f.disturbance.enabled


@pytest.mark.parametrize(
    "path",
    [p for p in sorted(SCENARIOS.glob("*.toml")) if p.name.startswith(URDF_ARMS)],
    ids=lambda p: p.stem,
)
def test_the_urdf_arms_run_the_default_detector(path):
    f = load_scenario(path).fdi
    assert f.detector == "sequential" and f.disturbance.enabled


BLOCK = [{"kind": "block", "t_start": 0.3, "duration": 0.2}]  # the arm moves at 0.3 s
ENCODER_BIAS = [{"sensor": "encoder", "kind": "bias", "channels": [0], "value": 0.02,
                 "t_start": 1.2}]  # fmt: skip


@pytest.fixture(scope="module")
def calibrated():
    s = short_scenario()
    cal, meta = calibrate(s, runs=20, threshold_runs=20)
    return s, cal, meta


def test_the_calibration_stores_the_rules_constants(calibrated, tmp_path):
    s, cal, meta = calibrated
    d = cal.disturbance
    assert d.mean.shape == d.sd.shape == (8,) and d.scales.shape == (3, 8)
    assert (d.sd > 0).all() and (d.scales > 0).all() and np.isfinite(d.levels).all()
    save_calibration(cal, meta, tmp_path / "c.npz")
    back, back_meta = load_calibration(tmp_path / "c.npz")
    for part in ("mean", "sd", "scales", "levels"):
        assert np.array_equal(getattr(back.disturbance, part), getattr(d, part))
    assert calibration_problem(back, back_meta, s) is None
    from dataclasses import replace

    broken = replace(back, disturbance=replace(back.disturbance, sd=np.zeros(3)))
    assert "disturbance" in calibration_problem(broken, back_meta, s)


def test_the_levels_are_the_largest_group_statistic_of_the_threshold_runs(calibrated):
    """Tested again with the calibration, the threshold runs reach each group's level and
    none exceeds it (a new healthy run crosses a group with probability ≤ 1/21)."""
    s, cal, _ = calibrated
    setup = build_run(healthy_scenario(s)).with_calibration(cal)
    r = run(setup, calibration_seeds(THRESHOLD_KEY, 20), fdi_mode="test", record=(), workers=1)
    np.testing.assert_allclose(r.detector.disturbance_group_max.max(0), cal.disturbance.levels,
                               rtol=1e-12)  # fmt: skip


def test_the_calibration_runs_have_no_disturbances():
    s = short_scenario(disturbances=BLOCK)
    assert healthy_scenario(s).disturbances == []
    off = s.updated({"fdi": {"disturbance": {"enabled": False}}})
    assert len(healthy_scenario(off).disturbances) == 1


@pytest.fixture(scope="module")
def block_runs(calibrated):
    s, cal, _ = calibrated
    setup = build_run(s.updated({"disturbances": BLOCK})).with_calibration(cal)
    return {ref: run(setup, [1, 2, 3], fdi_mode="on", reference=ref, workers=1)
            for ref in (False, True)}  # fmt: skip


def test_a_block_is_a_disturbance_within_50_ms_and_isolates_nothing(block_runs):
    det = block_runs[False].detector
    for reports, events in zip(det.disturbances, det.events, strict=True):
        assert events == []
        assert 300 <= reports[0][0] <= 350


def test_both_paths_run_the_same_rule(block_runs, calibrated):
    fast, ref = block_runs[False].detector, block_runs[True].detector
    assert fast.disturbances == ref.disturbances and fast.events == ref.events
    np.testing.assert_allclose(fast.disturbance_max, ref.disturbance_max, rtol=1e-9, atol=1e-12)
    s, cal, _ = calibrated
    setup = build_run(s).with_calibration(cal)
    mon = [run(setup, [4], fdi_mode="monitor", reference=r, workers=1).monitor for r in (0, 1)]
    np.testing.assert_allclose(mon[0].disturbance, mon[1].disturbance, rtol=0, atol=1e-12)


def test_a_sensor_fault_is_isolated_and_is_no_disturbance(calibrated):
    s, cal, _ = calibrated
    setup = build_run(s.updated({"faults": ENCODER_BIAS})).with_calibration(cal)
    det = run(setup, [1, 2, 3], fdi_mode="on", workers=1).detector
    for reports, events in zip(det.disturbances, det.events, strict=True):
        assert reports == []
        step, sensor, channel = events[0]
        assert (sensor, channel) == (0, 0) and 1200 <= step <= 1200 + 110


def test_summary_json_reports_the_disturbances(block_runs, calibrated):
    s, _, _ = calibrated
    r = block_runs[False].trial(0)
    fields = fdi_summary(r, s.updated({"disturbances": BLOCK}))
    assert fields["n_disturbances"] == 1
    assert fields["disturbances"][0]["time"] == pytest.approx(r.detector.disturbances[0][0][0]
                                                              * 1e-3)  # fmt: skip
    # time-varying moments: the disturbance stays reported to the run's end
    assert fields["disturbances"][0]["end_time"] is None and r.detector.disturbances[0][0][1] == OPEN


def test_the_step_api_reports_the_disturbance_as_the_closed_loop(calibrated, block_runs):
    from ftaic.control import UAICStepper

    s, cal, _ = calibrated
    setup = build_run(s.updated({"disturbances": BLOCK})).with_calibration(cal)
    r = block_runs[False].trial(0)
    ctrl = UAICStepper(setup)
    first = None
    for k in range(len(r.t)):
        _, d = ctrl.step_diagnosed(np.concatenate([r.y_q[k], r.y_dq[k], r.y_v[k]]), r.goal[k])
        assert d.isolated is None
        if d.disturbance and first is None:
            first = k
    assert first == r.detector.disturbances[0][0][0] and d.label == "disturbance"
    ctrl.reset(s.robot.q0, s.robot.dq0)
    _, d = ctrl.step_diagnosed(np.concatenate([r.y_q[0], r.y_dq[0], r.y_v[0]]), r.goal[0])
    assert d.label == "nothing"


def test_the_rules_settings_are_checked():
    s = short_scenario()
    for bad, field in (({"window": 0}, "window"), ({"observer_bandwidth": -1.0},
                       "observer_bandwidth"), ({"quiet_steps": 0}, "quiet_steps")):  # fmt: skip
        with pytest.raises(ConfigError, match=field):
            s.updated({"fdi": {"disturbance": bad}})
