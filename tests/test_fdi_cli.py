"""`ftaic calibrate` and `ftaic simulate` with the FDI on; the earlier work's static test."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from ftaic.scenario import load_scenario
from ftaic.sim.build import build_run
from ftaic.sim.closed_loop import run_batch

from .conftest import SCENARIOS, SPEC_COLUMNS, without_progress


def _small_fault_scenario(tmp_path, duration=8.6):
    """The paper's encoder freeze, cut to 8.6 s, exact camera model (no GP fit), FDI on."""
    s = load_scenario(SCENARIOS / "paper_encoder_fault.toml")
    data = s.model_dump()
    data["simulation"]["duration"] = duration
    data["sensors"]["camera"]["model"] = "exact"
    # few calibration runs keep the test fast; the run-level level from 10 runs of moments
    # estimated on 30 would be loose, so this test uses the plain Chebyshev threshold
    data["fdi"].update({"calibration_runs": 30, "threshold_runs": 10, "run_level": "none"})
    path = tmp_path / "small.toml"
    path.write_text(s.updated(data).to_toml())
    return path


def _run(args, tmp_path):
    env = dict(os.environ, FTAIC_CACHE_DIR=str(tmp_path / "cache"))
    return subprocess.run(
        [sys.executable, "-m", "ftaic", *args], capture_output=True, text=True, env=env, timeout=600
    )


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fdi_cli")
    scenario = _small_fault_scenario(tmp)
    cal = tmp / "cal.npz"
    res = _run(
        [
            "calibrate",
            str(scenario),
            "--runs",
            "30",
            "--threshold-runs",
            "10",
            "--out",
            str(cal),
            "--workers",
            "1",
        ],
        tmp,
    )
    return tmp, scenario, cal, res


def test_calibrate_writes_file_and_cache(calibrated):
    tmp, _, cal, res = calibrated
    assert res.returncode == 0, res.stderr
    assert cal.stat().st_size > 0
    assert "healthy runs" in res.stdout
    assert list((tmp / "cache" / "calibration").glob("*.npz"))  # reused by later commands


def test_simulate_with_fdi_writes_detections_and_fdi_columns(calibrated):
    tmp, scenario, _, _ = calibrated
    out = tmp / "sim"
    res = _run(["simulate", str(scenario), "--out", str(out)], tmp)
    assert res.returncode == 0, res.stderr
    assert "calibrating" not in res.stderr  # the cached calibration was reused
    frame = pd.read_csv(out / "trajectory.csv", keep_default_na=False)
    base = SPEC_COLUMNS
    assert list(frame.columns[: len(base) + 6]) == base + [
        "d2",
        "d2_threshold",
        "alarm",
        "isolated",
        "d2_p",
        "d2_v",
    ]
    summary = json.loads((out / "summary.json").read_text())
    det = summary["detections"]
    assert det and det[0]["sensor"] == "encoder" and det[0]["channel"] == 0
    assert 8.0 <= det[0]["time"] <= 8.1
    assert (frame["isolated"] == "encoder:0").sum() == 1
    fd = summary["fault_diagnosis"][0]
    assert fd["status"] == "detected" and fd["isolation_correct"] is True
    assert summary["false_alarms"] == int(frame.loc[frame["t"] < 8.0, "alarm"].sum())


def _short_detected_scenario(tmp_path):
    """0.5 s of the encoder freeze (onset 0.3 s), exact camera, the detector on with 10 + 10
    calibration runs: a plain ``simulate`` of it calibrates first."""
    s = load_scenario(SCENARIOS / "paper_encoder_fault.toml")
    data = s.model_dump()
    data["simulation"]["duration"] = 0.5
    data["sensors"]["camera"]["model"] = "exact"
    data["targets"] = data["targets"][:1]
    data["faults"][0]["t_start"] = 0.3
    data["fdi"].update({"calibration_runs": 10, "threshold_runs": 10})
    path = tmp_path / "short_fdi.toml"
    path.write_text(s.updated(data).to_toml())
    return path


@pytest.mark.parametrize("no_fdi", [True, False])
def test_simulate_no_fdi_runs_without_the_detector_or_its_calibration(tmp_path, no_fdi):
    """``--no-fdi``: no calibration (the empty cache stays empty), no FDI columns, no detector
    in summary.json, and the saved scenario has its [fdi] off; without it the same command
    calibrates and runs the detector (so these checks can fail)."""
    scenario, out = _short_detected_scenario(tmp_path), tmp_path / "sim"
    res = _run(["simulate", str(scenario), "--out", str(out)] + ["--no-fdi"] * no_fdi, tmp_path)
    assert res.returncode == 0, res.stderr
    calibrations = list((tmp_path / "cache" / "calibration").glob("*.npz"))
    frame = pd.read_csv(out / "trajectory.csv", keep_default_na=False)
    summary = json.loads((out / "summary.json").read_text())
    saved = load_scenario(out / "scenario.toml")
    if no_fdi:
        assert not calibrations and "calibrating" not in res.stderr
        readings = ["y_q1", "y_q2", "y_dq1", "y_dq2", "y_v1", "y_v2"]  # appended by #12
        assert list(frame.columns) == SPEC_COLUMNS + readings  # no detector columns
        assert summary["false_alarms"] is None and summary["detections"] == []
        assert "fault_diagnosis" not in summary
        assert not saved.fdi.enabled
    else:
        assert len(calibrations) == 1 and "calibrating" in res.stderr
        assert "d2" in frame.columns and summary["false_alarms"] is not None
        assert "fault_diagnosis" in summary and saved.fdi.enabled
    assert saved.faults == load_scenario(scenario).faults  # only [fdi] is changed


def test_calibrate_rejects_bad_options(tmp_path):
    scenario = _small_fault_scenario(tmp_path)
    res = _run(
        ["calibrate", str(scenario), "--runs", "3", "--out", str(tmp_path / "c.npz")], tmp_path
    )
    assert res.returncode == 2
    assert res.stderr.strip().startswith("error: --runs: got 3")
    assert "Traceback" not in res.stderr


def test_static_spe_baseline_alarms_when_quadratic_spe_exceeds_psi():
    """The earlier work's detector: ε_sᵀε_s > ψ_s per sensor, no calibration needed."""
    s = load_scenario(SCENARIOS / "aic_goal_changes.toml")
    data = s.model_dump()
    data["simulation"]["duration"] = 6.0
    data["targets"] = data["targets"][:2]
    data["sensors"]["camera"]["model"] = "exact"
    psi = 1e-3
    data["fdi"] = {
        "enabled": True,
        "method": "static_spe",
        "recovery": "none",
        "static_thresholds": {"encoder": 1e9, "velocity": 1e9, "camera": psi},
    }
    s = s.updated(data)
    r = run_batch(build_run(s), [1]).trial(0)
    spe_v = np.nansum(r.residual[:, 4:] ** 2, axis=1)
    np.testing.assert_array_equal(r.detector.alarm, spe_v > psi)
    k_change = s.step_of(5.0)
    assert r.detector.alarm[k_change : k_change + 500].any()  # fires at the goal change


def test_simulate_runs_the_sequential_test_end_to_end(tmp_path):
    """``detector = "sequential"``: `simulate --plot` calibrates its three phases (moments,
    scales, level), caches them, and writes each test's statistic; the encoder freeze is
    detected and isolated on encoder 0 (a frozen joint separates from F_p's belief)."""
    path = _short_detected_scenario(tmp_path)
    s = load_scenario(path)
    path.write_text(s.updated({"fdi": {"detector": "sequential"}}).to_toml())
    out = tmp_path / "sim"
    res = _run(["simulate", str(path), "--out", str(out), "--plot"], tmp_path)
    assert res.returncode == 0, res.stderr
    assert "10 + 10 healthy runs" in res.stderr  # the announcement of the calibration
    frame = pd.read_csv(out / "trajectory.csv", keep_default_na=False)
    assert list(frame.columns[-3:]) == ["stat", "stat_p", "stat_v"]
    summary = json.loads((out / "summary.json").read_text())
    first = summary["detections"][0]
    assert (first["sensor"], first["channel"]) == ("encoder", 0) and first["time"] >= 0.3
    assert (out / "response.png").exists()
    (cached,) = (tmp_path / "cache" / "calibration").glob("*.npz")
    with np.load(cached) as data:
        assert "controller__scales" in data.files


def test_a_cache_folder_under_a_regular_file_is_refused_before_any_work(tmp_path):
    """FTAIC_CACHE_DIR under a regular file (issue #13): one line naming the file and the
    fix, exit 2, before the run (before: a traceback after the calibration, its work lost)."""
    scenario = _short_detected_scenario(tmp_path)
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    env = dict(os.environ, FTAIC_CACHE_DIR=str(blocker / "cache"))
    for args in (["simulate", str(scenario), "--out", str(tmp_path / "out")],
                 ["calibrate", str(scenario), "--runs", "10", "--out", str(tmp_path / "c.npz")]):  # fmt: skip
        res = subprocess.run([sys.executable, "-m", "ftaic", *args], capture_output=True,
                             text=True, env=env, timeout=600)  # fmt: skip
        assert res.returncode == 2, res.stderr
        err = without_progress(res.stderr)
        assert err.count("\n") == 1 and "FTAIC_CACHE_DIR" in err
        assert str(blocker) in res.stderr and "is a file" in res.stderr
    assert not (tmp_path / "out").exists() and not (tmp_path / "c.npz").exists()
