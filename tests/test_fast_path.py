"""The compiled fast path (:mod:`ftaic.fast`) against the NumPy reference, the oracle of the
compiled path (docs/conventions.md#one-step-of-the-closed-loop).

Both paths run the same :class:`~ftaic.sim.build.RunSetup` with the same seeds; the reference
:func:`~ftaic.sim.closed_loop.run_batch` is the oracle. Tolerances (explicit, per quantity):

- q, q̇, μ_q, μ_q̇, y_q, y_q̇, y_v, the residual and F: max |Δ| ≤ 1e-9, NaN at the same places;
- the applied torque u (up to ~800 N·m): |Δu| ≤ 1e-9 · max(1, |u|);
- FDI statistics d², thresholds and normalised statistics: |Δ| ≤ 1e-9 · max(1, |ref|), NaN at
  the same places; the calibration residuals of ``fdi_mode = "monitor"``: max |Δ| ≤ 1e-9;
- alarms (boolean) and the isolation events (step, sensor, channel, the deciding test):
  exactly equal;
- the 20 s GP run only: u to 1e-8 and the FDI statistics to 1e-7 relative (the GP sums'
  round-off, see ``GP_RUN_STAT_TOL``), the d² computation itself to 1e-12.

The largest differences seen are collected in ``LARGEST`` and printed at the end of the module
(``pytest -s``).
"""

from __future__ import annotations

import copy
import itertools
from typing import Any

import numpy as np
import pytest

from ftaic.calibration import calibrate, calibration_for
from ftaic.diagnosis import streaming
from ftaic.diagnosis.streaming import StreamSummary
from ftaic.fast.driver import run_batch_fast
from ftaic.scenario import Scenario, load_scenario, scenario_from_dict
from ftaic.sim.build import RunSetup, build_run
from ftaic.sim.closed_loop import TRAJECTORY, run_batch
from ftaic.sim.result import DetectorRecord, MonitorRecord, SimulationResult
from ftaic.vocabulary import TESTS

from .conftest import SCENARIOS

ABS_TOL = 1e-9  # max |Δ| of states, beliefs, readings, residuals, F
REL_TOL = 1e-9  # |Δ| / max(1, |ref|) of u and of the FDI statistics
ABSOLUTE = ("q", "dq", "mu_q", "mu_dq", "y_q", "y_dq", "y_v", "residual", "F")

LARGEST: dict[str, float] = {}  # quantity → largest difference measured (abs or rel)


@pytest.fixture(scope="module", autouse=True)
def _report_largest_differences():
    yield
    if LARGEST:
        width = max(map(len, LARGEST))
        lines = [f"  {k:<{width}}  {v:.3e}" for k, v in sorted(LARGEST.items())]
        print("\nfast path vs reference, largest differences:\n" + "\n".join(lines))


# -- comparison helpers ------------------------------------------------------------------


def _note(name: str, value: float) -> None:
    LARGEST[name] = max(LARGEST.get(name, 0.0), value)


def assert_close(name: str, ref: Any, fast: Any, tol: float, relative: bool = False) -> float:
    """max |Δ| (or |Δ|/max(1, |ref|)) ≤ tol, NaN and ±inf at the same places; returns it."""
    ref, fast = np.asarray(ref, dtype=float), np.asarray(fast, dtype=float)
    assert ref.shape == fast.shape, f"{name}: shape {ref.shape} (reference) vs {fast.shape} (fast)"
    fin_r, fin_f = np.isfinite(ref), np.isfinite(fast)
    if not np.array_equal(fin_r, fin_f) or not np.array_equal(
        ref[~fin_r], fast[~fin_f], equal_nan=True
    ):
        bad = (fin_r != fin_f) | (~fin_r & ~np.isclose(ref, fast, equal_nan=True))
        where = tuple(int(i) for i in np.argwhere(bad)[0])
        raise AssertionError(
            f"{name}: NaN/inf at different places, first at index {where}: "
            f"reference {ref[where]!r}, fast {fast[where]!r}"
        )
    a, b = np.where(fin_r, ref, 0.0), np.where(fin_f, fast, 0.0)
    diff = np.abs(a - b)
    if relative:
        diff = diff / np.maximum(1.0, np.abs(a))
    worst = float(diff.max()) if diff.size else 0.0
    _note(name, worst)
    if not worst <= tol:
        where = tuple(int(i) for i in np.unravel_index(np.argmax(diff), diff.shape))
        kind = "|Δ|/max(1, |ref|)" if relative else "|Δ|"
        raise AssertionError(
            f"{name}: max {kind} = {worst:.3e} > {tol:g} at index {where} "
            f"(reference {a[where]!r}, fast {b[where]!r})"
        )
    return worst


def assert_stream_equal(r: StreamSummary, f: StreamSummary, tol: float) -> None:
    """Two run summaries agree: every count and first-alarm step exactly, maxima to tol."""
    assert (r.split, r.tests) == (f.split, f.tests)
    np.testing.assert_array_equal(r.sweep, f.sweep)
    exact = np.ones(r.values.shape[-1], dtype=bool)
    exact[[streaming.MAX_PRE, streaming.MAX_POST]] = False
    np.testing.assert_array_equal(r.values[..., exact], f.values[..., exact])
    for col in (streaming.MAX_PRE, streaming.MAX_POST):
        assert_close(
            "stream max ratio (relative)", r.values[..., col], f.values[..., col], tol, True
        )


def assert_alarms_equal(name: str, r: Any, f: Any) -> None:
    """Boolean alarms of the same shape, exactly equal."""
    assert r.dtype == bool and f.dtype == bool, (name, r.dtype, f.dtype)
    assert r.shape == f.shape, (name, r.shape, f.shape)
    if not np.array_equal(r, f):
        where = tuple(int(i) for i in np.argwhere(r != f)[0])
        raise AssertionError(f"{name}: alarms differ, first at (trial, step) {where}")


def assert_events_equal(r: list | None, f: list | None) -> None:
    """The isolation events (step, sensor, channel) of every trial, exactly equal."""
    assert (r is None) == (f is None), (r, f)
    if r is None:
        return
    assert len(f) == len(r)
    for b, (ev_r, ev_f) in enumerate(zip(r, f, strict=True)):
        assert list(ev_f) == list(ev_r), f"events of trial {b}: {ev_r} vs {ev_f}"


def assert_detector_equivalent(
    r: DetectorRecord | None, f: DetectorRecord | None, tol: float
) -> None:
    """Two detector records agree, field by field: every test's d², threshold and normalised
    statistic to ``tol`` relative, its alarms exactly; the detector's alarm exactly; the
    streamed summary (counts exact, maxima to ``tol``); the events and their count exactly."""
    assert (r is None) == (f is None), (r, f)
    if r is None:
        return
    assert sorted(f.tests) == sorted(r.tests), (sorted(r.tests), sorted(f.tests))
    for name, rt in r.tests.items():
        ft = f.tests[name]
        assert_close(f"d2_{name} (relative)", rt.d2, ft.d2, tol, relative=True)
        assert_close(f"threshold_{name} (relative)", rt.threshold, ft.threshold, tol, relative=True)
        assert_close(f"norm_{name} (relative)", rt.normalized, ft.normalized, tol, relative=True)
        assert_alarms_equal(f"alarm_{name}", rt.alarm, ft.alarm)
    assert (r.alarm is None) == (f.alarm is None)
    if r.alarm is not None:
        assert_alarms_equal("alarm", r.alarm, f.alarm)
    assert (r.summary is None) == (f.summary is None)
    if r.summary is not None:  # the streamed run summary: counts exact, maxima close
        assert_stream_equal(r.summary, f.summary, tol)
    assert_events_equal(r.events, f.events)
    assert f.event_tests == r.event_tests, "the tests that decided the isolations"
    assert (r.event_count is None) == (f.event_count is None)
    if r.event_count is not None:
        np.testing.assert_array_equal(f.event_count, r.event_count, err_msg="event_count")


def assert_monitor_equivalent(r: MonitorRecord | None, f: MonitorRecord | None) -> None:
    """The calibration residuals of ``fdi_mode = "monitor"``: max |Δ| ≤ ABS_TOL."""
    assert (r is None) == (f is None), (r, f)
    if r is None:
        return
    assert_close("residual_c", r.controller, f.controller, ABS_TOL)
    assert_close("residual_p", r.proprioceptive, f.proprioceptive, ABS_TOL)
    assert (r.visual is None) == (f.visual is None)
    if r.visual is not None:
        assert_close("residual_v", r.visual, f.visual, ABS_TOL)


def assert_equivalent(
    ref: SimulationResult,
    fast: SimulationResult,
    u_tol: float = REL_TOL,
    stat_tol: float = REL_TOL,
) -> None:
    """The fast result equals the reference within the module's tolerances (see top)."""
    np.testing.assert_array_equal(fast.t, ref.t)
    np.testing.assert_array_equal(fast.goal, ref.goal)
    assert fast.seeds == ref.seeds
    assert fast.controller == ref.controller
    assert fast.scenario_name == ref.scenario_name
    for name in ABSOLUTE:
        assert_close(name, getattr(ref, name), getattr(fast, name), ABS_TOL)
    assert_close("u (relative)", ref.u, fast.u, u_tol, relative=True)
    assert_detector_equivalent(ref.detector, fast.detector, stat_tol)
    assert_monitor_equivalent(ref.monitor, fast.monitor)


def assert_same_records(a: SimulationResult, b: SimulationResult) -> None:
    """Two runs' detector and monitor records are identical (bit for bit)."""
    assert (a.monitor is None) == (b.monitor is None)
    if a.monitor is not None:
        for name in ("controller", "proprioceptive", "visual"):
            np.testing.assert_array_equal(getattr(b.monitor, name), getattr(a.monitor, name))
    da, db = a.detector, b.detector
    assert (da is None) == (db is None)
    if da is None:
        return
    assert sorted(db.tests) == sorted(da.tests)
    for name, t in da.tests.items():
        for field in ("d2", "threshold", "normalized", "alarm"):
            np.testing.assert_array_equal(
                getattr(db.tests[name], field), getattr(t, field), err_msg=f"{field}_{name}"
            )
    np.testing.assert_array_equal(db.alarm, da.alarm, err_msg="alarm")
    assert (da.summary is None) == (db.summary is None)
    if da.summary is not None:
        np.testing.assert_array_equal(db.summary.values, da.summary.values)
    assert db.events == da.events
    assert db.event_tests == da.event_tests
    np.testing.assert_array_equal(db.event_count, da.event_count, err_msg="event_count")


def summary_of_steps(
    det: DetectorRecord, levels: dict[str, float], split: int, sweep
) -> StreamSummary:
    """The run summary folded from a detector's per-step record (each test's alarm level
    ``levels``), as the reference path does."""
    B, K = det.alarm.shape
    normalized = np.full((B, 3, K), np.nan)
    test_alarm = np.zeros((B, 3, K), dtype=bool)
    lv, active = np.ones(3), np.zeros(3, dtype=bool)
    for name, t in det.tests.items():
        i = TESTS.index(name)
        normalized[:, i], test_alarm[:, i] = t.normalized, t.alarm
        lv[i], active[i] = levels[name], True
    return streaming.summary_from_steps(
        normalized,
        test_alarm,
        det.alarm,
        lv,
        active,
        split,
        np.asarray(sweep, dtype=float),
        tuple(det.tests),
    )


def run_both(
    setup: RunSetup, seeds, fdi_mode: str = "on", record=None
) -> tuple[SimulationResult, SimulationResult]:
    """Reference and fast path on the same set-up and seeds, checked equal."""
    ref = run_batch(setup, seeds, fdi_mode=fdi_mode, record=record)
    fast = run_batch_fast(setup, seeds, fdi_mode=fdi_mode, record=record, workers=1)
    assert_equivalent(ref, fast)
    return ref, fast


def merged(base: dict, changes: dict) -> dict:
    out = copy.deepcopy(base)
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merged(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


# -- short runs: controllers, sensors, faults, plant --------------------------------------

#: 0.5 s, exact camera model (no GP fit), a goal change at 0.3 s while still moving
BASE: dict[str, Any] = {
    "name": "fast_path",
    "simulation": {"duration": 0.5, "seed": 1},
    "sensors": {"camera": {"model": "exact"}},
    "controller": {"precision": {"camera": 0.2}},
    "targets": [{"t": 0.0, "q": [-0.2, 0.5]}, {"t": 0.3, "q": [-0.6, 0.2]}],
}

AUTHORS_PID = {
    "kp": 250.0,
    "kd": [[100.0, 0.0], [20.0, 0.0]],
    "ki": 50.0,
    "i_max": [1.0, 0.1],
    "i_clamp": "upper",
}

CASES: dict[str, dict] = {
    "uaic_constant_velocity": {},
    "uaic_dynamics": {"controller": {"prediction": "dynamics"}},
    "uaic_previous_3_steps": {"controller": {"belief_start": "previous", "belief_steps": 3}},
    "uaic_dynamics_previous_2_steps": {
        "controller": {"prediction": "dynamics", "belief_start": "previous", "belief_steps": 2}
    },
    "uaic_prediction_3_steps": {"controller": {"belief_steps": 3}},
    "uaic_kappa_u_50": {"controller": {"kappa_u": 50.0}},
    "uaic_kappa_u_50_gravity_prior": {
        "controller": {"kappa_u": 50.0, "action_prior": {"kind": "gravity", "precision": 0.5}}
    },
    "uaic_kappa_u_50_constant_prior": {
        "controller": {
            "kappa_u": 50.0,
            "action_prior": {"kind": "constant", "u": [20.0, 10.0], "precision": [0.5, 2.0]},
        }
    },
    "uaic_kappa_u_inf_gravity_prior": {
        "controller": {"action_prior": {"kind": "gravity", "precision": 1.0}}
    },
    "uaic_kappa_u_inf_constant_prior": {
        "controller": {"action_prior": {"kind": "constant", "u": [5.0, -3.0], "precision": 0.3}}
    },
    "uaic_vector_precisions": {
        "controller": {
            "kappa_u": 80.0,
            "precision": {
                "encoder": [1.0, 0.5],
                "velocity": [0.8, 1.2],
                "camera": [0.2, 0.1],
                "prior": [1.0, 0.5, 1.5, 2.0],
                "action": [1.0, 2.0],
            },
        }
    },
    "pid_upper_clamp_matrix_kd": {"controller": {"pid": AUTHORS_PID}},
    "pid_full_matrices": {
        "controller": {
            "pid": {
                "kp": [[500.0, 30.0], [-20.0, 300.0]],
                "kd": [[40.0, 5.0], [0.0, 20.0]],
                "ki": [[1200.0, 0.0], [100.0, 800.0]],
                "i_max": 0.05,
            }
        }
    },
    "aic_camera": {"controller": {"type": "aic"}},
    "aic_no_camera": {"controller": {"type": "aic"}, "sensors": {"camera": {"enabled": False}}},
    "aic_camera_30hz": {"controller": {"type": "aic"}, "sensors": {"camera": {"rate_hz": 30.0}}},
    "aic_prior_vector": {"controller": {"type": "aic", "precision": {"prior": [1.0, 0.5]}}},
    "aic_authors_tuning_block": {
        "controller": {"type": "aic", "precision": {"camera": 1.0}},
        "sensors": {"camera": {"enabled": False}},
        "targets": [{"t": 0.0, "q": [-0.2, 0.3]}],
        "disturbances": [{"kind": "block", "t_start": 0.1, "duration": 0.2}],
    },
    "uaic_camera_disabled": {"sensors": {"camera": {"enabled": False}}},
    "camera_rate_100hz": {"sensors": {"camera": {"rate_hz": 100.0}}},
    "camera_rate_100hz_previous_2_steps": {
        "sensors": {"camera": {"rate_hz": 100.0}},
        "controller": {"belief_start": "previous", "belief_steps": 2},
    },
    "integrator_euler": {"simulation": {"integrator": "euler"}},
    "integrator_semi_implicit": {"simulation": {"integrator": "semi_implicit"}},
    "integrator_rk4": {"simulation": {"integrator": "rk4"}},
    "integrator_rk4_dynamics": {
        "simulation": {"integrator": "rk4"},
        "controller": {"prediction": "dynamics"},
    },
    "integrator_semi_implicit_dynamics": {
        "simulation": {"integrator": "semi_implicit"},
        "controller": {"prediction": "dynamics"},
    },
    "delay_0": {"simulation": {"control_delay_steps": 0}},
    "delay_1": {"simulation": {"control_delay_steps": 1}},
    "delay_3": {"simulation": {"control_delay_steps": 3}},
    "delay_3_dynamics": {
        "simulation": {"control_delay_steps": 3},
        "controller": {"prediction": "dynamics"},
    },
    "delay_0_aic": {"simulation": {"control_delay_steps": 0}, "controller": {"type": "aic"}},
    "delay_3_aic": {"simulation": {"control_delay_steps": 3}, "controller": {"type": "aic"}},
    "block": {"disturbances": [{"kind": "block", "t_start": 0.1, "duration": 0.15}]},
    "block_two_rk4": {
        "simulation": {"integrator": "rk4"},
        "disturbances": [
            {"kind": "block", "t_start": 0.05, "duration": 0.05},
            {"kind": "block", "t_start": 0.35, "duration": 0.1},
        ],
    },
    "heavy_robot": {"robot": {"model": "heavy"}},
    "start_moving": {"robot": {"q0": [-1.2, 0.4], "dq0": [0.5, -0.3]}},
    "noise_free_sensors": {
        "sensors": {"encoder": {"sigma": 0.0}, "velocity": {"sigma": 0.0}, "camera": {"sigma": 0.0}}
    },
    "overlapping_faults": {
        "faults": [
            {"sensor": "encoder", "kind": "freeze", "channels": [0], "t_start": 0.1},
            {"sensor": "encoder", "kind": "bias", "value": 0.03, "t_start": 0.15, "t_end": 0.4},
            {"sensor": "encoder", "kind": "freeze", "channels": [0, 1], "t_start": 0.3},
            {"sensor": "velocity", "kind": "drift", "rate": -0.5, "channels": [1], "t_start": 0.05},
            {"sensor": "velocity", "kind": "gain", "value": 0.8, "t_start": 0.2, "t_end": 0.35},
            {"sensor": "camera", "kind": "noise", "sigma": 0.02, "t_start": 0.1},
            {"sensor": "camera", "kind": "bias", "value": -0.02, "channels": [1], "t_start": 0.2},
            {"sensor": "camera", "kind": "dropout", "channels": [0], "t_start": 0.25, "t_end": 0.3},
            {"sensor": "encoder", "kind": "noise", "sigma": 0.01, "channels": [1], "t_start": 0.2},
        ]
    },
    "faults_with_camera_rate": {
        "sensors": {"camera": {"rate_hz": 100.0}},
        "faults": [
            {"sensor": "camera", "kind": "freeze", "t_start": 0.105, "t_end": 0.3},
            {"sensor": "camera", "kind": "gain", "value": 1.1, "channels": [0], "t_start": 0.2},
        ],
    },
}

FAULT_PARAMETERS = {
    "freeze": {},
    "bias": {"value": 0.05},
    "drift": {"rate": 0.4},
    "gain": {"value": 1.2},
    "noise": {"sigma": 0.02},
    "dropout": {},
}
for _sensor, (_kind, _params) in itertools.product(
    ("encoder", "velocity", "camera"), FAULT_PARAMETERS.items()
):
    # a subset of the channels with an end time, and all channels until the end of the run
    CASES[f"fault_{_sensor}_{_kind}_channel_1_until_0.4"] = {
        "faults": [
            {
                "sensor": _sensor,
                "kind": _kind,
                "channels": [1],
                "t_start": 0.15,
                "t_end": 0.4,
                **_params,
            }
        ]
    }
    CASES[f"fault_{_sensor}_{_kind}_all_channels"] = {
        "faults": [{"sensor": _sensor, "kind": _kind, "t_start": 0.2, **_params}]
    }


def short_scenario(changes: dict) -> Scenario:
    return scenario_from_dict(merged(BASE, changes), source="<test_fast_path>")


@pytest.mark.parametrize("case", list(CASES))
def test_short_run_matches_reference(case):
    setup = build_run(short_scenario(CASES[case]))
    ref, _ = run_both(setup, [3, 4])
    assert np.all(np.isfinite(ref.q)), "the reference run diverged: not a useful case"


@pytest.mark.parametrize("evaluation", ["exact", "table"])
def test_default_gp_camera_matches_reference(evaluation):
    """The default GP camera model (cached fit) on a 1 s run, evaluated exactly (Eq. 14) or
    from its interpolation table."""
    data = merged(BASE, {"simulation": {"duration": 1.0}})
    del data["sensors"]["camera"]["model"]
    data["sensors"]["camera"]["gp_evaluation"] = evaluation
    s = scenario_from_dict(data)
    assert s.sensors.camera.model == "gp"
    run_both(build_run(s), [5])


def test_free_energy_off_is_nan_on_both_paths():
    setup = build_run(short_scenario({}), free_energy=False)
    ref, fast = run_both(setup, [1])
    assert np.all(np.isnan(ref.F)) and np.all(np.isnan(fast.F))


def test_three_seeds_in_one_batch_match_each_run_alone():
    setup = build_run(short_scenario(CASES["overlapping_faults"]))
    ref, fast = run_both(setup, [11, 12, 13])
    alone = run_batch_fast(setup, [12], workers=1)
    for name in TRAJECTORY:
        np.testing.assert_array_equal(getattr(alone, name)[0], getattr(fast, name)[1])
    assert not np.array_equal(ref.q[0], ref.q[1])  # the seeds really differ


def test_seed_sequences_match_reference():
    seeds = [
        np.random.SeedSequence(2024),
        np.random.SeedSequence(7, spawn_key=(3,)),
        np.random.SeedSequence(7, spawn_key=(4, 1)),
    ]
    setup = build_run(short_scenario(CASES["fault_encoder_noise_all_channels"]))
    ref, fast = run_both(setup, seeds)
    assert not np.array_equal(ref.y_q[1], ref.y_q[2])  # different spawn keys, different noise
    # the same SeedSequence objects again: neither path consumed or mutated them
    ref2, fast2 = run_both(setup, seeds)
    np.testing.assert_array_equal(ref2.y_q, ref.y_q)
    np.testing.assert_array_equal(fast2.y_q, fast.y_q)


# -- fault detection, isolation and recovery ---------------------------------------------

#: 1.2 s, goal change at 0.6 s; faults at 0.7 s while the arm moves to the second goal.
#: α = 0.1 so that the run-level level max(1, α · max healthy d²/n_r) is above 1.
FDI_BASE: dict[str, Any] = {
    "name": "fast_path_fdi",
    "simulation": {"duration": 1.2, "seed": 1},
    "sensors": {"camera": {"model": "exact"}},
    "controller": {"precision": {"camera": 0.2}},
    "targets": [{"t": 0.0, "q": [-0.2, 0.5]}, {"t": 0.6, "q": [-0.6, 0.2]}],
    "fdi": {"enabled": True, "alpha": 0.1, "detector": "per_step", "disturbance": {"enabled": False}},  # the paper's test
}

FDI_FAULTS: dict[str, list[dict]] = {
    "encoder_freeze": [{"sensor": "encoder", "kind": "freeze", "channels": [0], "t_start": 0.7}],
    "camera_bias": [{"sensor": "camera", "kind": "bias", "value": 0.04, "t_start": 0.7}],
    "dropout": [  # partial channel sets in all three tests
        {"sensor": "encoder", "kind": "dropout", "channels": [1], "t_start": 0.7, "t_end": 0.9},
        {"sensor": "camera", "kind": "dropout", "channels": [0], "t_start": 0.8, "t_end": 1.0},
        {"sensor": "velocity", "kind": "dropout", "channels": [0], "t_start": 0.85, "t_end": 0.9},
        {"sensor": "camera", "kind": "dropout", "t_start": 1.05, "t_end": 1.1},
    ],
}

#: set-ups calibrated separately (the healthy residuals differ)
FDI_VARIANTS: dict[str, dict] = {
    "time_varying": {"fdi": {"moments": "time_varying"}},
    "static": {"fdi": {"moments": "static"}},
    "uaic_dynamics": {"controller": {"prediction": "dynamics"}},
    "uaic_previous_2_steps": {"controller": {"belief_start": "previous", "belief_steps": 2}},
    "aic": {"controller": {"type": "aic"}},
    "no_camera": {"sensors": {"camera": {"enabled": False}}},
    "camera_100hz": {"sensors": {"camera": {"rate_hz": 100.0}}},
    "visual_dynamics": {"fdi": {"visual": {"prediction": "dynamics"}}},
    "aic_visual_dynamics": {
        "controller": {"type": "aic"},
        "fdi": {"visual": {"prediction": "dynamics"}},
    },
}

_CALIBRATIONS: dict[str, Any] = {}


def fdi_scenario(variant: str, fdi: dict | None = None, faults: list | None = None) -> Scenario:
    data = merged(merged(FDI_BASE, FDI_VARIANTS[variant]), {"fdi": fdi or {}})
    data["faults"] = copy.deepcopy(faults or [])
    return scenario_from_dict(data, source="<test_fast_path fdi>")


def fdi_setup(variant: str, fdi: dict | None = None, faults: list | None = None) -> RunSetup:
    """The variant's set-up with its calibration (20 + 10 healthy runs, computed once)."""
    if variant not in _CALIBRATIONS:
        cal, _ = calibrate(fdi_scenario(variant), runs=20, threshold_runs=10, workers=1)
        _CALIBRATIONS[variant] = cal
    return build_run(fdi_scenario(variant, fdi, faults)).with_calibration(_CALIBRATIONS[variant])


SEEDS_FDI = [1, 2]


@pytest.mark.parametrize("fault", list(FDI_FAULTS))
def test_fdi_monitor_mode_matches_reference(fault):
    ref, _ = run_both(fdi_setup("time_varying", faults=FDI_FAULTS[fault]), SEEDS_FDI, "monitor")
    assert ref.monitor is not None and ref.monitor.visual is not None  # C, P and V residuals
    assert ref.detector is None


_COMBOS = list(
    itertools.product(("time_varying", "static"), ("squared", "paper_literal"), ("none", "max"))
)


def _level_check(setup: RunSetup, run_level: str) -> None:
    """With run_level = "max" the level must be above 1, or the case tests nothing new."""
    assert setup.fdi is not None
    levels = [t.level for t in setup.fdi.tests.values()]
    if run_level == "max":
        assert min(levels) > 1.0, levels
    else:
        assert levels == [1.0] * len(levels)


@pytest.mark.parametrize(
    ("moments", "form", "run_level", "fault"),
    [(*c, list(FDI_FAULTS)[i % 3]) for i, c in enumerate(_COMBOS)],
)
def test_fdi_test_mode_matches_reference(moments, form, run_level, fault):
    setup = fdi_setup(moments, {"threshold_form": form, "run_level": run_level}, FDI_FAULTS[fault])
    _level_check(setup, run_level)
    ref, _ = run_both(setup, SEEDS_FDI, "test")
    assert ref.detector.events is None and ref.detector.event_count is None


@pytest.mark.parametrize(
    ("moments", "form", "run_level", "recovery", "fault"),
    [
        (*c, rec, list(FDI_FAULTS)[(i + j) % 3])
        for i, c in enumerate(_COMBOS)
        for j, rec in enumerate(("channel", "sensor", "none"))
    ],
)
def test_fdi_on_mode_matches_reference(moments, form, run_level, recovery, fault):
    setup = fdi_setup(
        moments,
        {"threshold_form": form, "run_level": run_level, "recovery": recovery},
        FDI_FAULTS[fault],
    )
    _level_check(setup, run_level)
    run_both(setup, SEEDS_FDI, "on")


@pytest.mark.parametrize("mode", ["test", "on"])
@pytest.mark.parametrize(("moments", "fault"), [("time_varying", "encoder_freeze"),
                                                ("static", "dropout")])  # fmt: skip
def test_fdi_finite_sample_form_matches_reference(moments, fault, mode):
    """threshold_form = "finite_sample" (α = 0.5: the 20 calibration runs need α > 6/20):
    the same statistics, thresholds t_N(n_r) = n_r(N² − 1)/(N(αN − n_r)) with N = 20 for
    every number of channels present, alarms and isolations on both paths."""
    setup = fdi_setup(moments, {"threshold_form": "finite_sample", "alpha": 0.5},
                      FDI_FAULTS[fault])  # fmt: skip
    ref, _ = run_both(setup, SEEDS_FDI, mode)
    t_n = {n: n * (20**2 - 1) / (20 * (0.5 * 20 - n)) for n in range(1, 7)}
    for name, record in ref.detector.tests.items():
        seen = np.unique(record.threshold[np.isfinite(record.threshold)])
        n_r = [n for n in t_n if np.isclose(seen, t_n[n], rtol=1e-12).any()]
        assert len(n_r) == seen.size and seen.size > 0, (name, seen)
    assert ref.detector.alarm.any()


@pytest.mark.parametrize("recovery", ["channel", "sensor", "none"])
@pytest.mark.parametrize("fault", list(FDI_FAULTS))
def test_fdi_faults_and_recoveries_match_reference(fault, recovery):
    setup = fdi_setup("time_varying", {"recovery": recovery}, FDI_FAULTS[fault])
    ref, _ = run_both(setup, SEEDS_FDI, "on")
    events = ref.detector.events
    if fault == "encoder_freeze":  # the comparison must have isolations and recoveries in it
        # under "sensor" an earlier isolation of either encoder channel (these runs are
        # calibrated on few runs) drops the whole encoder, so no second one can follow
        named = (lambda e: e[1] == 0) if recovery == "sensor" else (lambda e: e[1:] == (0, 0))
        assert all(any(named(e) for e in ev) for ev in events), list(events)
        if recovery != "none":
            assert not np.allclose(ref.mu_q, run_batch(setup, SEEDS_FDI, fdi_mode="test").mu_q)


@pytest.mark.parametrize(
    ("variant", "fault", "fdi"),
    [
        ("uaic_dynamics", "encoder_freeze", {}),
        ("uaic_dynamics", "camera_bias", {"recovery": "sensor"}),
        ("uaic_previous_2_steps", "encoder_freeze", {}),
        ("uaic_previous_2_steps", "dropout", {"moments": "time_varying"}),
        ("aic", "encoder_freeze", {}),
        ("aic", "camera_bias", {}),
        ("no_camera", "encoder_freeze", {}),
        ("no_camera", "encoder_freeze", {"recovery": "sensor", "threshold_form": "paper_literal"}),
        ("camera_100hz", "encoder_freeze", {}),
        ("camera_100hz", "camera_bias", {}),
        ("visual_dynamics", "encoder_freeze", {}),
        ("visual_dynamics", "camera_bias", {"moments": "time_varying"}),
        ("aic_visual_dynamics", "camera_bias", {}),
        # isolation of the camera by exclusion only (no F_v test), short windows
        ("time_varying", "camera_bias", {"tests": ["controller", "proprioceptive"]}),
        ("time_varying", "camera_bias", {"tests": ["controller"], "exclusion_steps": 3}),
        # no refractory period: an isolation at every alarmed step; a weak dominance rule
        ("time_varying", "encoder_freeze", {"refractory_steps": 0, "dominance": 1.2}),
        ("time_varying", "camera_bias", {"refractory_steps": 5, "dominance": 1.0}),
        ("time_varying", "dropout", {"tests": ["proprioceptive", "visual"]}),
    ],
    ids=lambda x: x if isinstance(x, str) else "-".join(f"{k}={v}" for k, v in x.items()),
)
def test_fdi_variants_match_reference(variant, fault, fdi):
    setup = fdi_setup(variant, fdi, FDI_FAULTS[fault])
    for mode in ("monitor", "test", "on"):
        run_both(setup, SEEDS_FDI, mode)


def test_visual_dynamics_changes_f_vs_residuals_only():
    """fdi.visual.prediction = "dynamics" reaches the compiled F_v and nothing else: in
    monitor mode (no isolation, so no feedback into the loop) the controller's and F_p's
    residuals are bit-identical, F_v's differ."""
    faults = FDI_FAULTS["encoder_freeze"]
    held, dyn = (run_batch_fast(fdi_setup(v, faults=faults), SEEDS_FDI, fdi_mode="monitor",
                                workers=1).monitor for v in ("time_varying", "visual_dynamics"))  # fmt: skip
    assert held is not None and dyn is not None
    assert np.array_equal(held.controller, dyn.controller, equal_nan=True)
    assert np.array_equal(held.proprioceptive, dyn.proprioceptive, equal_nan=True)
    assert not np.allclose(held.visual, dyn.visual, equal_nan=True)


def test_fdi_off_on_a_calibrated_setup_records_no_fdi():
    setup = fdi_setup("time_varying", faults=FDI_FAULTS["encoder_freeze"])
    ref, fast = run_both(setup, SEEDS_FDI, "off")
    assert ref.detector is None and fast.detector is None
    assert ref.monitor is None and fast.monitor is None


STATIC_SPE = {
    "method": "static_spe",
    "static_thresholds": {"camera": 1e-3},
}


@pytest.mark.parametrize("recovery", ["sensor", "none"])
@pytest.mark.parametrize("fdi_mode", ["monitor", "test", "on"])
def test_fdi_static_spe_on_aic_matches_reference(fdi_mode, recovery):
    s = scenario_from_dict(
        merged(
            FDI_BASE,
            {
                "controller": {"type": "aic"},
                "fdi": {**STATIC_SPE, "recovery": recovery},
                "faults": FDI_FAULTS["camera_bias"],
            },
        )
    )
    setup = build_run(s)
    assert setup.fdi is not None and not setup.fdi.tests
    ref, _ = run_both(setup, SEEDS_FDI, fdi_mode)
    if fdi_mode == "on":
        assert all(len(ev) > 0 for ev in ref.detector.events)
        assert ref.detector.alarm.any()


# -- record, workers ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "record",
    # the subsets without a trajectory first: a wrong row index there gives wrong values,
    # in the others it writes past the end of the smaller outputs (heap corruption)
    [("F",), ("residual",), ("F", "residual"), ("q",), ("y_v", "F"), ("u", "residual"), ()],
    ids=lambda r: "+".join(r) or "nothing",
)
def test_record_subset_returns_only_the_requested_arrays(record):
    setup = fdi_setup("time_varying", faults=FDI_FAULTS["encoder_freeze"])
    ref = run_batch(setup, SEEDS_FDI, record=record)
    fast = run_batch_fast(setup, SEEDS_FDI, record=record, workers=1)
    full = run_batch_fast(setup, SEEDS_FDI, workers=1)
    B, K = len(SEEDS_FDI), setup.n_steps
    for name in TRAJECTORY:
        r, f = getattr(ref, name), getattr(fast, name)
        if name in record:
            assert r.shape[:2] == (B, K), (name, r.shape)
            # recording less does not change the run: the kept arrays are the full run's
            np.testing.assert_array_equal(f, getattr(full, name), err_msg=name)
            if name == "u":
                assert_close("u (relative)", r, f, REL_TOL, relative=True)
            else:
                assert_close(name, r, f, ABS_TOL)
        else:
            assert r.size == 0 and f.size == 0, (name, r.shape, f.shape)
    # the detector's record does not depend on what is recorded
    assert sorted(fast.detector.tests) == sorted(ref.detector.tests) == sorted(full.detector.tests)
    assert (ref.monitor, fast.monitor, full.monitor) == (None, None, None)
    for field in ("alarm", "summary", "events", "event_count"):
        kept = {
            name: getattr(r.detector, field) is not None
            for name, r in (("reference", ref), ("fast", fast), ("full", full))
        }
        assert len(set(kept.values())) == 1, (field, kept)
    assert_same_records(full, fast)
    assert fast.detector.events == full.detector.events == ref.detector.events


def test_record_nothing_in_monitor_mode_keeps_the_residuals():
    setup = fdi_setup("time_varying")
    ref, fast = run_both(setup, SEEDS_FDI, "monitor", record=())
    for name in TRAJECTORY:
        assert getattr(ref, name).size == 0 and getattr(fast, name).size == 0


def test_two_workers_give_bit_identical_results():
    setup = fdi_setup("time_varying", faults=FDI_FAULTS["encoder_freeze"])
    seeds = [21, 22, 23, 24, 25]
    one = run_batch_fast(setup, seeds, workers=1)
    two = run_batch_fast(setup, seeds, workers=2)
    for name in (*TRAJECTORY, "goal", "t"):
        np.testing.assert_array_equal(getattr(two, name), getattr(one, name), err_msg=name)
    assert_same_records(one, two)
    assert two.seeds == one.seeds


# -- the full-length paper scenario ---------------------------------------------------------


@pytest.fixture(scope="module")
def paper_encoder_fault_setup() -> RunSetup:
    """The paper's encoder-fault scenario (20 s, default GP) with its cached calibration
    (computed once into $FTAIC_CACHE_DIR or ~/.cache/ftaic: ~2 min the first time)."""
    s = load_scenario(SCENARIOS / "paper_encoder_fault.toml")
    return build_run(s).with_calibration(calibration_for(s))


#: The 20 s run with the GP camera: the two paths sum the GP's 512 kernel terms in different
#: orders (NumPy's pairwise sum vs a sequential loop); with Σ|α_i| ≈ 5e4 one GP mean differs
#: by up to ~1.4e-11, the beliefs and residuals by ~2e-11 after 20 s (within ABS_TOL), u by
#: ~7.5e-10 relative and d² (whitened by ‖L⁻¹‖ ≈ 1e3) by ~2.7e-9 relative. The FDI statistics
#: get this allowance; the d² computation itself is checked exactly against the reference's
#: test on the fast path's own residuals below.
GP_RUN_U_TOL = 1e-8
GP_RUN_STAT_TOL = 1e-7


@pytest.mark.slow
def test_paper_encoder_fault_full_length_matches_reference(paper_encoder_fault_setup):
    setup = paper_encoder_fault_setup
    assert setup.n_steps == 20_000
    seeds = [1, 2]
    ref = run_batch(setup, seeds)
    fast = run_batch_fast(setup, seeds, workers=1)
    assert_equivalent(ref, fast, u_tol=GP_RUN_U_TOL, stat_tol=GP_RUN_STAT_TOL)
    events = ref.detector.events
    k_fault = setup.scenario.step_of(8.0)
    assert all(any(e[0] >= k_fault and e[1:] == (0, 0) for e in ev) for ev in events), list(events)
    # before the first isolation nothing is excluded: the reference's controller test on
    # the fast path's residuals gives the fast path's d² (the test itself is equal)
    assert setup.fdi is not None
    test = setup.fdi.tests["controller"]
    k_first = min(ev[0][0] for ev in events)
    d2 = np.stack([test.evaluate(k, fast.residual[:, k]).d2 for k in range(k_first)], axis=1)
    assert_close(
        "d2_controller on the same residual (relative)",
        d2,
        fast.detector.tests["controller"].d2[:, :k_first],
        1e-12,
        relative=True,
    )


def test_uncalibrated_detector_raises_on_both_paths():
    """Both paths refuse to test without healthy moments (no silent 'never alarms')."""
    from ftaic.errors import NotCalibratedError

    s = scenario_from_dict(
        {
            "simulation": {"duration": 0.05},
            "sensors": {"camera": {"model": "exact"}},
            "fdi": {"enabled": True},
            "targets": [{"t": 0.0, "q": [-0.2, 0.5]}],
        }
    )
    setup = build_run(s)
    with pytest.raises(NotCalibratedError):
        run_batch(setup, [1])
    with pytest.raises(NotCalibratedError):
        run_batch_fast(setup, [1])


# -- streamed summaries, segments and memory ------------------------------------------------


@pytest.mark.parametrize("fault", ["encoder_freeze", "camera_bias", "dropout"])
def test_streamed_summary_equals_the_per_step_record(fault):
    setup = fdi_setup("time_varying", faults=FDI_FAULTS[fault])
    full = run_batch_fast(setup, SEEDS_FDI, workers=1)
    lean = run_batch_fast(setup, SEEDS_FDI, workers=1, record=(), fdi_steps=False)
    assert lean.detector.tests == {} and lean.detector.alarm is None  # no per-step record
    summary = lean.detector.summary
    np.testing.assert_array_equal(summary.values, full.detector.summary.values)
    again = summary_of_steps(
        full.detector, streaming.test_levels(setup.fdi), summary.split, summary.sweep
    )
    assert_stream_equal(again, summary, 1e-15)
    # the columns mean what they say, counted here from the per-step arrays
    alarm, split = full.detector.alarm, summary.split
    assert 0 < split < setup.n_steps
    for b in range(len(SEEDS_FDI)):
        hits = np.flatnonzero(alarm[b])
        post = hits[hits >= split]
        assert summary.first_alarm(post=True)[b] == (post[0] if post.size else -1)
        assert summary.alarm_steps()[b] == np.count_nonzero(alarm[b, :split])
        norm = full.detector.tests["controller"].normalized[b, :split]
        counts = summary.sweep_counts("controller")[b]
        assert list(counts) == [np.count_nonzero(norm > s) for s in summary.sweep]


def test_segments_do_not_change_the_run(monkeypatch):
    from ftaic.fast import driver

    setup = fdi_setup("time_varying", faults=FDI_FAULTS["camera_bias"])
    assert setup.n_steps > 1024
    whole = run_batch_fast(setup, SEEDS_FDI, workers=1)
    monkeypatch.setattr(driver, "SEGMENT", 1024)
    pieces = run_batch_fast(setup, SEEDS_FDI, workers=1)
    for name in TRAJECTORY:
        np.testing.assert_array_equal(getattr(pieces, name), getattr(whole, name), err_msg=name)
    np.testing.assert_array_equal(pieces.detector.alarm, whole.detector.alarm)
    np.testing.assert_array_equal(pieces.detector.summary.values, whole.detector.summary.values)
    assert pieces.detector.events == whole.detector.events


def test_memory_is_flat_in_run_length():
    """Summaries only: the peak of NumPy's traced memory does not grow with the run."""
    import tracemalloc

    base = load_scenario(SCENARIOS / "paper_healthy.toml")
    peaks = {}
    for duration in (40.0, 160.0):
        s = base.updated({"simulation": {"duration": duration}, "fdi": {"enabled": False}})
        setup = build_run(s, free_energy=False)
        run_batch_fast(setup, [1], workers=1, record=(), fdi_steps=False)  # warm
        tracemalloc.start()
        run_batch_fast(setup, [1, 2], workers=1, record=(), fdi_steps=False)
        peaks[duration] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    # 4× the steps: only the result's time axis (K floats) may grow
    assert peaks[160.0] <= peaks[40.0] + 8 * 120_000, peaks
