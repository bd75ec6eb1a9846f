"""The camera's placement (issue #15 item 1, docs/urdf.md#defaults): ``[sensors.camera]``
``position`` and ``rpy`` put a 3-D arm's camera in the base frame, y_v = distort(R_cᵀ (p(q) −
t_c)); omitted, the base frame (the reading as before the fields existed); a planar arm
refuses them in one line; both paths run a placed camera alike."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("pinocchio", reason="URDF arms need the panda extra: pip install 'ftaic[panda]'")

from ftaic.errors import ConfigError  # noqa: E402
from ftaic.gp import GPSettings, training_data  # noqa: E402
from ftaic.robots.pinocchio_robot import PinocchioRobot  # noqa: E402
from ftaic.robots.urdf import find_urdf  # noqa: E402
from ftaic.scenario import load_scenario, scenario_from_dict  # noqa: E402
from ftaic.sensors.camera import DistortedCamera, rpy_matrix  # noqa: E402
from ftaic.sim.build import build_run  # noqa: E402

from .conftest import SCENARIOS  # noqa: E402
from .test_fast_path import run_both  # noqa: E402
from .test_urdf import urdf_scenario  # noqa: E402

ROBOT = PinocchioRobot(urdf=str(find_urdf("ur5_robot")), ee_frame="tool0", armature=0.1)
#: the UR5 scenarios' distortion (the planar arm's scaled to its reach)
K = (-0.00616, 9.7e-05, 0.0)
LOW, HIGH = ROBOT.position_limits

angles = st.tuples(*[st.floats(-3.0, 3.0)] * ROBOT.n).map(np.array)
positions = st.tuples(*[st.floats(-1.0, 1.0)] * 3)
rpys = st.tuples(*[st.floats(-np.pi, np.pi)] * 3)


def by_hand(p: np.ndarray, position, rpy) -> np.ndarray:
    """distort(R_cᵀ (p − t_c)) written out: R_c = Rz(yaw) Ry(pitch) Rx(roll)."""
    (r, pi, y), (c, s) = rpy, (np.cos, np.sin)
    rx = np.array([[1, 0, 0], [0, c(r), -s(r)], [0, s(r), c(r)]])
    ry = np.array([[c(pi), 0, s(pi)], [0, 1, 0], [-s(pi), 0, c(pi)]])
    rz = np.array([[c(y), -s(y), 0], [s(y), c(y), 0], [0, 0, 1]])
    x = (rz @ ry @ rx).T @ (p - np.asarray(position))
    r2 = x[0] ** 2 + x[1] ** 2
    f = 1 + K[0] * r2 + K[1] * r2**2 + K[2] * r2**3
    return np.array([x[0] * f, x[1] * f, x[2]])


def test_rpy_is_urdfs_fixed_axis_convention():
    """roll about x, then pitch about y, then yaw about z, all about the parent's axes."""
    assert np.allclose(rpy_matrix((0.0, 0.0, np.pi / 2)) @ [1, 0, 0], [0, 1, 0])
    assert np.allclose(rpy_matrix((np.pi / 2, 0.0, 0.0)) @ [0, 1, 0], [0, 0, 1])
    assert np.allclose(rpy_matrix((0.0, np.pi / 2, 0.0)) @ [0, 0, 1], [1, 0, 0])


@settings(max_examples=40, deadline=None)
@given(q=angles, position=positions, rpy=rpys)
def test_a_placed_camera_reads_the_formula(q, position, rpy):
    camera = DistortedCamera(ROBOT, K, position, rpy)
    expected = by_hand(ROBOT.end_effector_position(q), position, rpy)
    assert np.allclose(camera.mean(q), expected, rtol=0, atol=1e-12)
    assert np.allclose(camera.mean_and_jacobian(q)[0], expected, rtol=0, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(q=angles, position=st.none() | positions, rpy=st.none() | rpys)
def test_a_placed_cameras_jacobian_is_its_derivative(q, position, rpy):
    """∂distort/∂p · R_cᵀ · J(q) against central differences (h = 1e-6: error ~h² + ε/h)."""
    camera, h = DistortedCamera(ROBOT, K, position, rpy), 1e-6
    _, jac = camera.mean_and_jacobian(q)
    steps = h * np.eye(ROBOT.n)
    numeric = (camera.mean(q + steps) - camera.mean(q - steps)).T / (2 * h)
    assert np.allclose(jac, numeric, rtol=0, atol=1e-7)


def test_the_identity_placement_is_no_placement():
    q = np.random.default_rng(4).uniform(LOW, HIGH, size=(50, ROBOT.n))
    plain = DistortedCamera(ROBOT, K)
    identity = DistortedCamera(ROBOT, K, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert identity.placed and not plain.placed
    assert np.array_equal(identity.mean(q), plain.mean(q))
    for a, b in zip(identity.mean_and_jacobian(q), plain.mean_and_jacobian(q), strict=True):
        assert np.array_equal(a, b)


def test_the_gp_learns_the_placed_camera():
    """The training readings are the placed camera's; the placement is in the GP's key only
    when it is given."""
    base = GPSettings(n_points=20, sigma=0.0, distortion=K, box_low=tuple(LOW * 0.5),
                      box_high=tuple(HIGH * 0.5), robot_key="ur5")  # fmt: skip
    placed = GPSettings(**{**base.__dict__, "camera_position": (0.5, 0.0, 1.0),
                           "camera_rpy": (np.pi, 0.0, 0.0)})  # fmt: skip
    q, y = training_data(ROBOT, placed)
    camera = DistortedCamera(ROBOT, K, (0.5, 0.0, 1.0), (np.pi, 0.0, 0.0))
    assert np.array_equal(y, camera.mean(q))
    assert placed.cache_key() != base.cache_key()
    assert GPSettings(**{**base.__dict__, "camera_rpy": None}).cache_key() == base.cache_key()


PLACED = {"position": [0.4, -0.3, 1.5], "rpy": [np.pi, 0.1, -0.4]}


@pytest.mark.parametrize("field", ["position", "rpy"])
def test_a_planar_arm_refuses_a_placement_in_one_line(field):
    data = load_scenario(SCENARIOS / "paper_healthy.toml").model_dump()
    data["sensors"]["camera"][field] = PLACED[field]
    with pytest.raises(ConfigError) as info:
        scenario_from_dict(data, source="s.toml")
    message = str(info.value)
    assert message.startswith(f"s.toml: sensors.camera.{field}: got ") and "\n" not in message
    assert "needs a 3-D arm" in message and "remove the key" in message


@pytest.mark.parametrize("field", ["position", "rpy"])
def test_a_placement_of_the_wrong_length_is_a_one_line_error(field):
    data = urdf_scenario("ur5")
    data["sensors"]["camera"][field] = [0.1, 0.2]
    with pytest.raises(ConfigError) as info:
        scenario_from_dict(data, source="s.toml")
    assert f"sensors.camera.{field}" in str(info.value) and "\n" not in str(info.value)


def test_the_cli_reports_a_planar_placement_in_one_line(tmp_path):
    path = tmp_path / "planar.toml"
    text = (SCENARIOS / "paper_healthy.toml").read_text()
    path.write_text(text.replace("[sensors.camera]", "[sensors.camera]\nposition = [0, 0, 1]", 1))
    res = subprocess.run([sys.executable, "-m", "ftaic", "simulate", str(path), "--out",
                          str(tmp_path / "o")], capture_output=True, text=True, timeout=120)  # fmt: skip
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "sensors.camera.position: got [0.0, 0.0, 1.0]" in res.stderr


def test_both_paths_run_a_placed_camera_alike():
    """1 s of the UR5 with a camera above the arm looking down, exact camera model: the
    fast path's trajectory and readings equal the reference's; the placement changes them."""
    data = urdf_scenario("ur5")
    data["simulation"]["duration"] = 1.0
    data["sensors"]["camera"].update(PLACED)
    setup = build_run(scenario_from_dict(data))
    ref, _ = run_both(setup, [1], fdi_mode="off")
    assert np.all(np.isfinite(ref.q))
    unplaced = urdf_scenario("ur5")
    unplaced["simulation"]["duration"] = 1.0
    from ftaic.sim.reference_loop import run_batch

    other = run_batch(build_run(scenario_from_dict(unplaced)), [1], fdi_mode="off")
    assert not np.allclose(ref.y_v, other.y_v, equal_nan=True)
