"""Precision learning, ``[fdi] recovery = "learned"`` (docs/fdi.md#precision-learning): the
gradient against finite differences, the update law's fixed point and band, the loop on the
reference path (the fast path and the step API refuse it), and its recovery of the paper's
two faults beside the detector's and none."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ftaic import metrics
from ftaic.diagnosis.precision_learning import (
    grad_precision_free_energy,
    learned_log_weights,
    learned_precision,
    learning_sources,
    precision_free_energy,
)
from ftaic.errors import ConfigError
from ftaic.scenario import load_scenario
from ftaic.simulation import prepared_setup, simulate_batch

from .conftest import SCENARIOS

finite = st.floats(-1e3, 1e3, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(st.floats(-12.0, 3.0), finite)
def test_the_gradient_matches_central_differences(log_weight, z):
    h = 1e-6
    fd = (precision_free_energy(log_weight + h, z) - precision_free_energy(log_weight - h, z)) / (2 * h)
    exact = grad_precision_free_energy(log_weight, z)
    assert exact == pytest.approx(fd, rel=1e-6, abs=1e-6 * (1 + z * z))


@settings(max_examples=100, deadline=None)
@given(st.floats(0.05, 30.0), st.floats(1e-4, 0.5))
def test_a_constant_error_drives_the_weight_to_its_fixed_point_in_the_band(z, floor):
    """With z constant, λ → clip(−ln z², ln w_min, 0): w = 1/z² inside the band."""
    lam = np.zeros(1)
    for _ in range(20000):
        lam = learned_log_weights(lam, np.array([z]), 1e-3, 20.0, floor)
    expected = min(0.0, max(math.log(floor), -math.log(z * z)))
    assert lam[0] == pytest.approx(expected, abs=1e-6)
    assert math.log(floor) <= lam[0] <= 0.0


def test_a_missing_reading_keeps_its_weight_and_the_precision_scales_the_nominal():
    lam = np.array([-1.0, -2.0])
    out = learned_log_weights(lam, np.array([np.nan, 1.0]), 1e-3, 20.0, 1e-3)
    assert out[0] == -1.0 and out[1] != -2.0
    assert np.allclose(learned_precision(np.array([2.0, 0.0]), np.log([0.5, 0.5])), [1.0, 0.0])


def test_the_sources_are_f_p_for_proprioception_and_the_controller_for_the_camera():
    assert learning_sources(2, 2, True) == {"proprioceptive": [0, 1, 2, 3], "controller": [4, 5]}
    assert learning_sources(7, 3, False) == {"proprioceptive": list(range(14))}


def _learned(name: str, **fdi):
    s = load_scenario(SCENARIOS / f"{name}.toml")
    return s.updated({"fdi": {"enabled": True, "recovery": "learned", **fdi}})


def test_the_fast_path_hands_the_run_to_the_reference_and_the_step_api_refuses_it():
    from ftaic.control import UAICStepper
    from ftaic.fast.driver import supported

    s = _learned("paper_healthy")
    setup = prepared_setup(s)
    assert "reference path" in str(supported(setup))
    with pytest.raises(ConfigError, match="step API: fdi.recovery = 'learned'"):
        UAICStepper.from_scenario(s)
    short = s.updated({"simulation": {"duration": 0.2}, "targets": [s.model_dump()["targets"][0]]})
    r = simulate_batch(short, [1, 2])
    assert r.precision_weight is not None and r.precision_weight.shape == (2, short.n_steps, 6)
    assert np.all((r.precision_weight > 0) & (r.precision_weight <= 1))


@pytest.mark.parametrize(
    ("update", "field"),
    [({"controller": {"type": "aic"}}, "fdi.recovery"),
     ({"fdi": {"enabled": True, "recovery": "learned", "tests": ["controller"]}}, "fdi.tests")],
)  # fmt: skip
def test_learning_without_what_it_learns_from_is_a_one_line_error(update, field):
    s = load_scenario(SCENARIOS / "paper_healthy.toml")
    with pytest.raises(ConfigError, match=f"^<updated>: {field}: got") as info:
        s.updated({"fdi": {"enabled": True, "recovery": "learned"}, **update} if "fdi" not in update
                  else update)  # fmt: skip
    assert "\n" not in str(info.value)


def _post_fault_rmse(name: str, recovery: str, seeds: list[int]) -> float:
    s0 = load_scenario(SCENARIOS / f"{name}.toml")
    s = s0.updated({"fdi": {"recovery": recovery}})
    r = simulate_batch(s, seeds)
    k0 = s.step_of(s.faults[0].t_start)
    return float(np.median([metrics.belief_rmse(r.trial(i), k0)[0] for i in range(len(seeds))]))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper_encoder_fault", "paper_camera_fault"])
def test_learned_precision_recovers_the_paper_faults_without_the_detector_acting(name):
    """Median belief RMSE of q1 after the fault over 5 seeds: learned vs the detector's
    channel recovery and vs none. Issue #16's targets: within 2× of the detector's, and
    better than none by ≥ 3×; the camera bias misses the first (docs/fdi.md#precision-learning)."""
    seeds = [1, 2, 3, 4, 5]
    learned, channel, none = (_post_fault_rmse(name, rec, seeds)
                              for rec in ("learned", "channel", "none"))  # fmt: skip
    print(f"{name}: learned {learned:.3g}, channel {channel:.3g}, none {none:.3g} rad; "
          f"learned/channel {learned / channel:.2f}, none/learned {none / learned:.1f}")
    assert none / learned >= 3.0
    if name == "paper_encoder_fault":
        assert learned / channel <= 2.0
