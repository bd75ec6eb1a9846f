"""The outputs that tell a run's diagnosis story (docs/conventions.md#output-files): the raw
readings in ``trajectory.csv``, every isolation event with the test that decided it and the
isolations per fault in ``summary.json``, the decision's deciding test, and the diagnosis
panel of ``response.png``; on both paths."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure

from ftaic.calibration import calibrate, calibration_for
from ftaic.campaign.trial import fault_isolations
from ftaic.diagnosis import decision
from ftaic.diagnosis.evaluation import fdi_summary
from ftaic.diagnosis.isolation import NONE, IsolationSettings, decide_by_test
from ftaic.fast.driver import run_batch_fast
from ftaic.plotting import diagnosis_panel, threshold_ratio
from ftaic.scenario import Scenario, load_scenario, scenario_from_dict
from ftaic.sim.build import build_run
from ftaic.sim.closed_loop import run_batch
from ftaic.sim.result import SimulationResult
from ftaic.vocabulary import TESTS

from .conftest import SCENARIOS, SPEC_COLUMNS

N = 2  # joints of the planar arm
FDI_COLUMNS = ["d2", "d2_threshold", "alarm", "isolated", "d2_p", "d2_v"]
FDI_THRESHOLDS = ["d2_p_threshold", "d2_v_threshold"]
READINGS = ["y_q1", "y_q2", "y_dq1", "y_dq2", "y_v1", "y_v2"]
STATISTICS = ["stat", "stat_p", "stat_v"]

#: 1.2 s, goal change at 0.6 s; an encoder freeze at 0.7 s (isolated), a dropout of encoder 2
#: and a camera at 100 Hz (readings missing); α = 0.1 as tests/test_fast_path.py's FDI runs
SCENARIO = {
    "name": "diagnosis_outputs",
    "simulation": {"duration": 1.2, "seed": 1},
    "sensors": {"camera": {"model": "exact", "rate_hz": 100.0}},
    "controller": {"precision": {"camera": 0.2}},
    "targets": [{"t": 0.0, "q": [-0.2, 0.5]}, {"t": 0.6, "q": [-0.6, 0.2]}],
    "faults": [
        {"sensor": "encoder", "kind": "freeze", "channels": [0], "t_start": 0.7},
        {"sensor": "encoder", "kind": "dropout", "channels": [1], "t_start": 0.75, "t_end": 0.8},
    ],
    "fdi": {"enabled": True, "alpha": 0.1, "detector": "per_step", "disturbance": {"enabled": False}},  # the paper's test
}


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return scenario_from_dict(SCENARIO, source="<test_diagnosis_outputs>")


@pytest.fixture(scope="module")
def runs(scenario) -> dict[str, SimulationResult]:
    """The scenario on the reference and the compiled path (calibrated on 20 + 10 runs)."""
    healthy = scenario.updated({"faults": []})
    cal, _ = calibrate(healthy, runs=20, threshold_runs=10, workers=1)
    setup = build_run(scenario).with_calibration(cal)
    seed = [scenario.simulation.seed]
    return {
        "reference": run_batch(setup, seed).trial(0),
        "fast": run_batch_fast(setup, seed, workers=1).trial(0),
    }


PATHS = ["reference", "fast"]


# -- trajectory.csv -----------------------------------------------------------------------


@pytest.mark.parametrize("path", PATHS)
def test_earlier_columns_keep_their_order_and_the_readings_are_appended(runs, path):
    frame = runs[path].to_frame()
    assert list(frame.columns) == (
        SPEC_COLUMNS + FDI_COLUMNS + FDI_THRESHOLDS + READINGS + STATISTICS
    )


@pytest.mark.parametrize("path", PATHS)
def test_the_statistics_are_d2_over_the_threshold_for_the_per_step_test(runs, path):
    """At level 1 the per-step test's normalised statistic is d²/(n_r/α) = d2/d2_threshold."""
    frame = runs[path].to_frame()
    for stat, d2, threshold in (("stat", "d2", "d2_threshold"), ("stat_p", "d2_p", "d2_p_threshold"),
                                ("stat_v", "d2_v", "d2_v_threshold")):  # fmt: skip
        np.testing.assert_allclose(frame[stat], frame[d2] / frame[threshold], rtol=1e-12)


@pytest.mark.parametrize("path", PATHS)
def test_the_readings_are_the_sensor_models_output_nan_where_missing(runs, scenario, path):
    """The oracle: the reference sensor suite reading the run's recorded true states, step by
    step, on the run's seed (its noise stream and fault memory advance as in the loop)."""
    result = runs[path]
    frame = result.to_frame()
    sensors = build_run(scenario).sensors.start([scenario.simulation.seed])
    expected = np.array(
        [
            np.concatenate([r.y_q[0], r.y_dq[0], r.y_v[0]])
            for r in (
                sensors.read(k, result.q[None, k], result.dq[None, k]) for k in range(len(result.t))
            )
        ]
    )
    got = frame[READINGS].to_numpy(dtype=float)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(expected))
    tol = 0.0 if path == "reference" else 1e-9  # the compiled camera map's round-off
    np.testing.assert_allclose(got, expected, rtol=0, atol=tol, equal_nan=True)
    t = frame["t"].to_numpy()
    dropout = (t >= 0.75 - 1e-9) & (t < 0.8 - 1e-9)
    assert np.isnan(frame.loc[dropout, "y_q2"]).all() and frame.loc[~dropout, "y_q2"].notna().all()
    frames = np.arange(len(t)) % 10 == 0  # 100 Hz at dt = 1 ms
    assert frame.loc[frames, "y_v1"].notna().all() and frame.loc[~frames, "y_v1"].isna().all()


def test_both_paths_write_the_same_trajectory_table(runs):
    ref, fast = runs["reference"].to_frame(), runs["fast"].to_frame()
    assert list(fast.columns) == list(ref.columns)
    assert (fast["isolated"] == ref["isolated"]).all() and (fast["alarm"] == ref["alarm"]).all()
    numeric = [c for c in ref.columns if c not in ("isolated", "alarm")]
    a, b = ref[numeric].to_numpy(dtype=float), fast[numeric].to_numpy(dtype=float)
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
    np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-9, equal_nan=True)


# -- the deciding test ----------------------------------------------------------------------


def _decide(alarms, norms=(0.0, 2.0, 2.0), z_p=(5.0, 0.0, 0.0, 0.0), count=0, k=0, rest=0):
    counters = decision.new_counters(1)
    counters["exclusion"], counters["refractory_until"] = count, rest
    sensor, channel, test = decide_by_test(
        k, np.array([alarms]), np.array([norms], dtype=float), np.zeros((1, 2 * N + 2)),
        np.array([z_p], dtype=float), np.array([[0.0, 7.0]]), counters, N,
        IsolationSettings(exclusion_steps=3),
    )  # fmt: skip
    return int(sensor[0]), int(channel[0]), int(test[0])


def test_the_decision_names_the_test_that_decided():
    P, V, C = TESTS.index("proprioceptive"), TESTS.index("visual"), TESTS.index("controller")
    assert _decide([False, True, False]) == (0, 0, P)
    assert _decide([False, False, True]) == (2, 1, V)
    assert _decide([True, True, True], norms=(0.0, 3.0, 2.0)) == (0, 0, P)
    assert _decide([True, True, True], norms=(0.0, 2.0, 3.0)) == (2, 1, V)
    assert _decide([True, False, False], count=3)[::2] == (2, C)  # the camera by exclusion
    assert _decide([True, False, False]) == (NONE, -1, NONE)  # exclusion still pending
    assert _decide([False, True, False], k=5, rest=6)[::2] == (NONE, NONE)  # refractory


# -- summary.json ---------------------------------------------------------------------------


@pytest.mark.parametrize("path", PATHS)
def test_summary_lists_every_isolation_with_the_test_that_decided_it(runs, scenario, path):
    result = runs[path]
    summary = fdi_summary(result, scenario)
    det = result.detector
    assert det is not None and det.event_count is not None
    detections = summary["detections"]
    assert summary["n_isolations"] == len(detections) == int(det.event_count[0]) >= 1
    tests, dt = det.tests, scenario.simulation.dt
    for d in detections:
        k = round(d["time"] / dt)
        alarmed = {name for name, rec in tests.items() if rec.alarm[k]}
        if d["test"] == "controller":  # the camera by exclusion: F_p and F_v silent
            assert d["sensor"] == "camera" and not alarmed & {"proprioceptive", "visual"}
        else:
            assert d["test"] in alarmed, (d, alarmed)
    alarm_steps = np.flatnonzero(det.alarm)
    assert summary["first_alarm_time"] == pytest.approx(alarm_steps[0] * dt)
    assert summary["first_isolation_time"] == min(d["time"] for d in detections)


@pytest.mark.parametrize("path", PATHS)
def test_each_fault_is_credited_the_isolations_until_the_next_onset(runs, scenario, path):
    summary = fdi_summary(runs[path], scenario)
    times = [d["time"] for d in summary["detections"]]
    onsets = [f.t_start for f in scenario.faults]  # 0.7 s, then 0.75 s
    eps = 1e-9
    expected = [
        sum(1 for t in times if onsets[0] - eps <= t < onsets[1] - eps),
        sum(1 for t in times if t >= onsets[1] - eps),
    ]
    assert summary["isolations_per_fault"] == expected
    assert [f["n_isolations"] for f in summary["fault_diagnosis"]] == expected
    assert summary["multiple_isolations"] == any(n > 1 for n in expected)


@pytest.fixture(scope="module")
def paper_runs() -> dict[str, tuple[Scenario, SimulationResult]]:
    """paper_encoder_fault, seed 1, with recovery "channel" (as shipped) and "sensor", on the
    compiled path with the scenario's calibration (cached; ~2 min the first time)."""
    s = load_scenario(SCENARIOS / "paper_encoder_fault.toml")
    out = {}
    for recovery in ("channel", "sensor"):
        sr = s.updated({"fdi": {"recovery": recovery}})
        setup = build_run(sr).with_calibration(calibration_for(sr))
        out[recovery] = (sr, run_batch_fast(setup, [1], workers=1).trial(0))
    return out


@pytest.mark.slow
def test_sensor_recovery_isolates_once_and_the_summary_counts_every_event(paper_runs):
    """Zeroing the whole encoder (recovery "sensor") once cascaded into 55 isolations, which
    the summary showed as one; now the tests drop what the controller drops: one isolation,
    counted the same in every output."""
    scenario, result = paper_runs["sensor"]
    summary = fdi_summary(result, scenario)
    n = summary["n_isolations"]
    assert n == 1 and summary["multiple_isolations"] is False
    assert len(summary["detections"]) == n and summary["isolations_per_fault"] == [n]
    assert summary["fault_diagnosis"][0]["n_isolations"] == n
    assert (result.to_frame()["isolated"] != "").sum() == n
    first = summary["detections"][0]
    assert (first["sensor"], first["channel"]) == ("encoder", 0)


@pytest.mark.slow
def test_channel_recovery_isolates_the_frozen_encoder_once(paper_runs):
    scenario, result = paper_runs["channel"]
    summary = fdi_summary(result, scenario)
    assert summary["n_isolations"] == 1 and summary["multiple_isolations"] is False
    first = summary["detections"][0]
    assert (first["sensor"], first["channel"], first["test"]) == ("encoder", 0, "proprioceptive")


# -- the campaign's trials table ----------------------------------------------------------


def test_a_trials_isolations_after_onset_use_the_exact_count():
    events = [(5, 0, 0), (12, 2, -1), (20, 2, 0)]
    assert fault_isolations(events, 3, 10) == {"n_isolations": 2.0, "multiple_isolations": True}
    assert fault_isolations(events, 3, 15) == {"n_isolations": 1.0, "multiple_isolations": False}
    # more events than the compiled path keeps: the count is exact, the kept ones come first
    assert fault_isolations(events, 5000, 10)["n_isolations"] == 4999.0


# -- response.png's diagnosis panel ---------------------------------------------------------


@pytest.mark.parametrize("path", PATHS)
def test_the_statistic_over_its_threshold_crosses_1_where_the_test_alarms(runs, path):
    result = runs[path]
    assert result.detector is not None
    for name, record in result.detector.tests.items():
        ratio = threshold_ratio(result, name)
        np.testing.assert_array_equal(np.nan_to_num(ratio) > 1.0, record.alarm, err_msg=name)


def test_the_diagnosis_panel_draws_every_test_and_every_isolation(runs):
    result = runs["fast"]
    ax = Figure().subplots()
    diagnosis_panel(ax, result)
    labels = [text.get_text() for text in ax.get_legend().get_texts()]
    assert {"C (controller)", "P ($F_p$)", "V ($F_v$)", "threshold"} <= set(labels)
    isolation_marks = [
        line for line in ax.lines if line.get_marker() == "v" and len(line.get_xdata())
    ]
    assert len(isolation_marks) == len(result.isolations) >= 1
    assert sorted(float(line.get_xdata()[0]) for line in isolation_marks) == sorted(
        float(result.t[event.step]) for event in result.isolations
    )
