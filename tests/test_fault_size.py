"""A fault's size in σ and its 4σ step (issue #12's detection tables): each kind against its
definition, on short runs of the paper's arm (σ: encoder 1e-3 rad, velocity 1e-3 rad/s)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ftaic.diagnosis.fault_size import fault_size_sigma, four_sigma_step
from ftaic.scenario import load_scenario
from ftaic.sim.build import build_run
from ftaic.sim.dispatch import run

from .conftest import SCENARIOS

ONSET, END = 0.3, 0.6


def faulty_run(fault: dict):
    s = load_scenario(SCENARIOS / "paper_healthy.toml").updated({
        "simulation": {"duration": 1.0},
        "targets": [{"t": 0.0, "q": [-0.2, 0.5]}],
        "faults": [{"channels": [0], "t_start": ONSET, "t_end": END, **fault}],
    })  # fmt: skip
    r = run(build_run(s), [1], fdi_mode="off", record=("q", "dq", "y_q", "y_dq", "y_v"))
    return r.trial(0), s


def test_a_bias_is_its_value_over_sigma_from_onset():
    r, s = faulty_run({"sensor": "encoder", "kind": "bias", "value": -0.006})
    assert fault_size_sigma(r, s, 0) == pytest.approx(6.0)
    assert four_sigma_step(r, s, 0) == 300


def test_a_small_bias_never_reaches_four_sigma():
    r, s = faulty_run({"sensor": "velocity", "kind": "bias", "value": 0.003})
    assert fault_size_sigma(r, s, 0) == pytest.approx(3.0) and four_sigma_step(r, s, 0) is None


def test_a_drift_is_rate_times_duration_and_reaches_four_sigma_at_its_time():
    r, s = faulty_run({"sensor": "encoder", "kind": "drift", "rate": 0.02})
    assert fault_size_sigma(r, s, 0) == pytest.approx(0.02 * (END - ONSET) / 1e-3)
    assert four_sigma_step(r, s, 0) == 300 + math.ceil(4e-3 / 0.02 / 1e-3 - 1e-9)


def test_a_gain_is_its_deviation_at_onset():
    r, s = faulty_run({"sensor": "encoder", "kind": "gain", "value": 1.1})
    assert fault_size_sigma(r, s, 0) == pytest.approx(0.1 * abs(r.q[300, 0]) / 1e-3)


def test_a_freeze_is_its_excursion_and_reaches_four_sigma_when_it_does():
    r, s = faulty_run({"sensor": "encoder", "kind": "freeze"})
    gap = np.abs(r.q[300:600, 0] - r.y_q[300, 0]) / 1e-3
    assert fault_size_sigma(r, s, 0) == pytest.approx(gap.max())
    assert four_sigma_step(r, s, 0) == 300 + int(np.flatnonzero(gap >= 4.0)[0])


def test_a_dropout_has_no_size():
    r, s = faulty_run({"sensor": "camera", "kind": "dropout"})
    assert math.isnan(fault_size_sigma(r, s, 0)) and four_sigma_step(r, s, 0) is None
