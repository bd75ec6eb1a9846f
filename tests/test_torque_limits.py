"""The effort limits (``robot.torque_limits``, docs/urdf.md#torque-limits): the saturation law
and its compiled twin for all inputs (hypothesis), the field's validation and calibration key,
the limits read from a URDF, and closed loops whose action does reach them, on the reference
and the compiled path, for the u-AIC, the AIC and the UKF baseline."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from ftaic.diagnosis.calibration import calibration_key
from ftaic.errors import ConfigError
from ftaic.fast.uaic import saturate_into
from ftaic.inference.base import saturated_action
from ftaic.sim.build import build_run, torque_limit
from ftaic.sim.reference_loop import run_batch

from .test_fast_path import run_both, short_scenario

#: limits the planar arm's 0.5 s goal change reaches (its |u| peaks near 60 N·m unlimited)
TIGHT = [8.0, 3.0]

values = st.floats(allow_nan=True, allow_infinity=True, width=64)
limits = st.floats(min_value=1e-6, max_value=1e6) | st.just(np.inf)


@settings(max_examples=200, deadline=None)
@given(arrays(np.float64, 5, elements=values), arrays(np.float64, 5, elements=limits))
def test_the_saturated_action_is_within_the_limits_and_the_twins_agree(u, limit):
    """|ū| ≤ τ̄, ū = u where |u| ≤ τ̄, NaN kept, the compiled twin bit for bit."""
    ref = saturated_action(u, limit)
    fast = u.copy()
    saturate_into(fast, limit)
    assert np.array_equal(ref, fast, equal_nan=True)
    finite = ~np.isnan(u)
    assert np.all(np.abs(ref[finite]) <= limit[finite])
    inside = finite & (np.abs(u) <= limit)
    assert np.array_equal(ref[inside], u[inside])
    assert np.array_equal(np.isnan(ref), np.isnan(u))


@pytest.mark.parametrize(
    ("given_limits", "expected"),
    [([5.0], "expected 2 values (one per joint), 'model' or 'none'"),
     ([5.0, 0.0], "expected every limit > 0"),
     ([5.0, -1.0], "expected every limit > 0"),
     ("some", "'model' or 'none'")],
)  # fmt: skip
def test_bad_limits_are_one_line_naming_the_field(given_limits, expected):
    with pytest.raises(ConfigError) as err:
        short_scenario({"robot": {"torque_limits": given_limits}})
    message = str(err.value)
    assert "\n" not in message and "robot.torque_limits" in message, message
    assert expected in message, message


def test_the_limits_key_the_calibration_and_the_default_keeps_the_old_key():
    s = short_scenario({})
    data = s.model_dump()
    assert data["robot"]["torque_limits"] == "model"
    assert calibration_key(s) == calibration_key(s.updated({"robot": {"torque_limits": "model"}}))
    keys = {calibration_key(s.updated({"robot": {"torque_limits": v}})) for v in ("none", TIGHT)}
    assert len(keys | {calibration_key(s)}) == 3


def test_a_planar_preset_has_no_limits_and_given_ones_are_used():
    s = short_scenario({})
    assert torque_limit(s, build_run(s).robot) is None
    tight = s.updated({"robot": {"torque_limits": TIGHT}})
    assert np.array_equal(torque_limit(tight, build_run(tight).robot), TIGHT)


def test_a_urdf_arm_takes_the_files_effort_limits():
    pin = pytest.importorskip("pinocchio")
    from ftaic.robots import robot_from_section
    from ftaic.robots.urdf import find_urdf
    from ftaic.scenario import load_scenario

    from .conftest import SCENARIOS

    s = load_scenario(SCENARIOS / "ur5_healthy.toml")
    model = pin.buildModelFromUrdf(str(find_urdf(s.robot.urdf or "")))  # not the robot class
    expected = np.array(model.effortLimit)[: len(s.robot.q0)]
    robot = robot_from_section(s.robot)
    assert np.array_equal(torque_limit(s, robot), expected)
    assert torque_limit(s.updated({"robot": {"torque_limits": "none"}}), robot) is None


@pytest.mark.parametrize(
    "controller", [{}, {"type": "aic"}, {"kappa_u": 50.0}], ids=["uaic", "aic", "uaic_kappa_50"]
)
def test_a_loop_at_its_limits_stays_within_them_on_both_paths(controller):
    """The action reaches τ̄ and never passes it; the compiled path equals the reference."""
    s = short_scenario({"controller": controller, "robot": {"torque_limits": TIGHT}})
    ref, fast = run_both(build_run(s), [3, 4])
    for r in (ref, fast):
        peak = np.abs(r.u).max(axis=(0, 1))
        assert np.all(peak <= TIGHT), peak
        assert np.allclose(peak, TIGHT), f"the limits were never reached: {peak}"


def test_the_ukf_baseline_stays_within_the_limits_on_both_paths():
    from ftaic.fast.driver import run_batch_fast

    s = short_scenario({"robot": {"torque_limits": TIGHT}})
    setup = build_run(s).with_ukf()
    for r in (run_batch(setup, [3], fdi_mode="off"),
              run_batch_fast(setup, [3], fdi_mode="off", workers=1)):  # fmt: skip
        peak = np.abs(r.u).max(axis=(0, 1))
        assert np.all(peak <= TIGHT) and np.allclose(peak, TIGHT), peak


def test_limits_the_loop_never_reaches_change_no_bit():
    """A limit above every |u| of the run is the run without limits, bit for bit."""
    free = build_run(short_scenario({"robot": {"torque_limits": "none"}}))
    wide = build_run(short_scenario({"robot": {"torque_limits": [1e6, 1e6]}}))
    a, b = run_batch(free, [3]), run_batch(wide, [3])
    assert np.array_equal(a.u, b.u) and np.array_equal(a.q, b.q)
