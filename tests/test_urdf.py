"""Any serial arm from a URDF (issue #15 item 1, docs/urdf.md): scenarios name the file or an
example-robot-data robot; the arm's size, PID and GP box come from the file; the compiled
chain runs it as Pinocchio does; bad fields are one-line errors."""

from __future__ import annotations

import shutil
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("pinocchio", reason="URDF arms need the panda extra: pip install 'ftaic[panda]'")

from ftaic.errors import ConfigError  # noqa: E402
from ftaic.robots import robot_dims, robot_from_section  # noqa: E402
from ftaic.robots.pinocchio_robot import PinocchioRobot, panda, panda_urdf  # noqa: E402
from ftaic.robots.urdf import critically_damped_pd, find_urdf  # noqa: E402
from ftaic.scenario import load_scenario, scenario_from_dict  # noqa: E402
from ftaic.sensors.camera import (  # noqa: E402
    PLANAR_CAMERA_SIGMA,
    PLANAR_DISTORTION,
    PLANAR_REACH,
    barrel_distortion,
    image_plane_reach,
    scaled_distortion,
)
from ftaic.sim.build import build_run, gp_box, pid_gains, robot_key  # noqa: E402

from .conftest import SCENARIOS  # noqa: E402
from .test_fast_path import run_both  # noqa: E402
from .test_panda import REL, chain_errors  # noqa: E402

ARMS = {"ur5": ("ur5_robot", "tool0", 6), "xarm7": ("xarm7", "link_eef", 7)}


def urdf_scenario(arm: str = "ur5", **robot) -> dict:
    """A short URDF scenario as a dict: 0.5 s, the exact camera map, two goals."""
    s = load_scenario(SCENARIOS / f"{arm}_encoder_fault.toml")
    data = s.model_dump()
    data["robot"].update(robot)
    data["simulation"]["duration"] = 0.5
    data["sensors"]["camera"]["model"] = "exact"
    data["targets"] = [{"t": 0.0, "q": s.targets[0].q}, {"t": 0.2, "q": s.targets[1].q}]
    data["faults"] = [dict(data["faults"][0], t_start=0.3)]
    data["fdi"]["enabled"] = False
    return data


@pytest.mark.parametrize("arm", sorted(ARMS))
def test_a_urdf_arm_has_the_files_joints_and_a_3d_camera(arm):
    s = load_scenario(SCENARIOS / f"{arm}_healthy.toml")
    robot = robot_from_section(s.robot)
    assert robot_dims(s.robot) == (ARMS[arm][2], 3) == (robot.n, robot.task_dim)
    assert np.array_equal(robot.position_limits[0], robot.pinocchio_model.lowerPositionLimit)


@pytest.mark.parametrize("arm", sorted(ARMS))
def test_the_compiled_chain_runs_the_urdf_arm_as_pinocchio(arm):
    urdf, frame, _ = ARMS[arm]
    robot = PinocchioRobot(urdf=str(find_urdf(urdf)), ee_frame=frame, armature=0.1)
    errs = chain_errors(robot)
    assert max(errs.values()) <= REL, errs


@pytest.mark.parametrize("arm", sorted(ARMS))
def test_the_fast_path_runs_a_urdf_arm_as_the_reference(arm):
    setup = build_run(scenario_from_dict(urdf_scenario(arm)))
    ref, _ = run_both(setup, [1, 2], fdi_mode="off")
    assert np.all(np.isfinite(ref.q)) and np.ptp(ref.q[0, :, 1]) > 1e-3


def test_the_panda_from_its_urdf_is_the_panda_preset():
    """model = "urdf" with the preset's file, fingers and armature builds the same arm."""
    data = urdf_scenario("ur5")
    section = scenario_from_dict(data).robot.model_copy(update={
        "urdf": str(panda_urdf()), "end_effector": "panda_hand", "armature": 0.1,
        "locked_joints": ["panda_finger_joint1", "panda_finger_joint2"]})  # fmt: skip
    urdf_arm, preset = robot_from_section(section), panda(gravity_compensation=True)
    q = np.random.default_rng(3).uniform(*preset.position_limits, size=(20, 7))
    assert np.array_equal(urdf_arm.mass_matrix(q), preset.mass_matrix(q))
    assert np.array_equal(urdf_arm.end_effector_position(q), preset.end_effector_position(q))


def test_left_out_gains_are_a_pd_critically_damped_on_the_mass_diagonal():
    s = scenario_from_dict(urdf_scenario("ur5"))
    robot = robot_from_section(s.robot)
    gains = pid_gains(s, robot)
    m = np.diag(robot.mass_matrix(np.asarray(s.robot.q0)))
    kp, kd = np.asarray(gains["kp"]), np.asarray(gains["kd"])
    omega = np.sqrt(kp / m)  # each joint: m s² + kd s + kp with damping ratio kd / (2 m ω) = 1
    assert np.allclose(omega, omega[0]) and np.allclose(kd / (2 * m * omega), 1.0)
    assert gains["ki"] == [0.0] * 6  # gravity compensated: nothing for an integral to remove
    data = urdf_scenario("ur5", gravity_compensation=False)
    data["controller"]["pid"]["kp"] = 10.0  # one gain given: it is kept, the others default
    gains = pid_gains(scenario_from_dict(data), robot)
    ki, kd = np.asarray(gains["ki"]), np.asarray(gains["kd"])
    assert gains["kp"] == 10.0 and np.all(ki > 0)


def test_a_damped_joint_gets_the_derivative_gain_its_own_damping_leaves():
    """The xArm7's URDF damps its joints by 2 to 10 N·m·s/rad: K_d + D = 2 ω M_ii, or K_d = 0
    where D alone is more than critical."""
    s = scenario_from_dict(urdf_scenario("xarm7"))
    robot = robot_from_section(s.robot)
    gains = pid_gains(s, robot)
    m, d = np.diag(robot.mass_matrix(np.asarray(s.robot.q0))), np.diag(robot.damping_matrix())
    kp, kd = np.asarray(gains["kp"]), np.asarray(gains["kd"])
    omega = np.sqrt(kp / m)
    assert np.all(d > 0) and np.any(kd == 0) and np.any(kd > 0)
    assert np.allclose(np.where(kd > 0, kd + d, 2 * m * omega), 2 * m * omega)


def test_the_calibration_key_follows_the_gains_that_run():
    """Left out or written out, the same gains give the same key (and other gains another)."""
    from ftaic.diagnosis.calibration import calibration_key

    data = urdf_scenario("ur5")
    data["fdi"]["enabled"] = True
    left_out = scenario_from_dict(data)
    written = left_out.updated({"controller": {"pid": pid_gains(left_out, robot_from_section(
        left_out.robot))}})  # fmt: skip
    assert calibration_key(written) == calibration_key(left_out)
    assert calibration_key(written.updated({"controller": {"pid": {"kp": 1.0}}})) != \
        calibration_key(left_out)


def test_a_planar_scenario_without_gains_keeps_the_planar_pid():
    s = load_scenario(SCENARIOS / "paper_healthy.toml")
    data = s.model_dump()
    data["controller"]["pid"] = {}
    bare = scenario_from_dict(data)
    robot = robot_from_section(bare.robot)
    assert pid_gains(bare, robot) == {"kp": [600.0, 300.0], "kd": [40.0, 20.0],
                                      "ki": [1500.0, 800.0], "i_max": [0.2, 0.1]}  # fmt: skip


def test_the_default_gp_box_spans_the_goals_within_the_limits():
    s = scenario_from_dict(urdf_scenario("xarm7"))
    robot = robot_from_section(s.robot)
    low, high = map(np.asarray, gp_box(s, robot))
    q = np.array([s.robot.q0] + [t.q for t in s.targets])
    lo_lim, hi_lim = robot.position_limits
    assert np.all(low <= q.min(0)) and np.all(high >= q.max(0))
    assert np.all(low >= lo_lim) and np.all(high <= hi_lim)
    assert np.allclose(low, np.maximum(q.min(0) - 0.3, lo_lim))


def test_a_relative_urdf_is_found_beside_the_scenario_and_its_content_keys_the_gp(tmp_path):
    folder = tmp_path / "arm"
    folder.mkdir()
    shutil.copy(find_urdf("ur5_robot"), folder / "my_arm.urdf")
    data = urdf_scenario("ur5", urdf="my_arm.urdf")
    from ftaic.config.toml_io import model_to_toml

    path = folder / "arm.toml"
    path.write_text(model_to_toml(scenario_from_dict(urdf_scenario("ur5"))).replace(
        'urdf = "ur5_robot"', 'urdf = "my_arm.urdf"'))  # fmt: skip
    s = load_scenario(path)
    assert s.robot.urdf == str((folder / "my_arm.urdf").resolve()) and data
    key = robot_key(s)
    text = (folder / "my_arm.urdf").read_text()
    (folder / "my_arm.urdf").write_text(text.replace('name="ur5"', 'name="my_ur5"', 1))
    assert robot_key(s) != key  # an edited file is another GP


@pytest.mark.parametrize(
    ("robot", "field"),
    [
        ({"urdf": None}, "robot.urdf: required"),
        ({"urdf": "ur5"}, "did you mean"),
        ({"urdf": "no/such/file.urdf"}, "robot.urdf: no file"),
        ({"end_effector": None}, "robot.end_effector: required"),
        ({"end_effector": "no_link"}, "robot.end_effector: got"),
        ({"locked_joints": ["elbow"]}, "robot.locked_joints: no joint 'elbow'"),
        ({"armature": [0.1, 0.2]}, "robot.armature: got 2 values"),
    ],
)
def test_a_bad_urdf_field_is_a_one_line_error_naming_it(robot, field):
    with pytest.raises(ConfigError) as info:
        build_run(scenario_from_dict(urdf_scenario("ur5", **robot), source="s.toml"))
    assert field in str(info.value) and "\n" not in str(info.value)


def test_a_preset_with_a_urdf_field_says_to_set_the_model():
    data = load_scenario(SCENARIOS / "paper_healthy.toml").model_dump()
    data["robot"]["end_effector"] = "tool0"
    with pytest.raises(ConfigError, match="robot.end_effector: .* only with model = 'urdf'"):
        scenario_from_dict(data)


def test_the_cli_reports_a_bad_urdf_in_one_line(tmp_path):
    path = tmp_path / "bad.toml"
    text = (SCENARIOS / "ur5_healthy.toml").read_text().replace('"tool0"', '"tool9"')
    path.write_text(text)
    res = subprocess.run([sys.executable, "-m", "ftaic", "simulate", str(path), "--out",
                          str(tmp_path / "o")], capture_output=True, text=True, timeout=120)  # fmt: skip
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "robot.end_effector: got 'tool9'" in res.stderr


@pytest.mark.parametrize("arm", sorted(ARMS))
def test_the_shipped_distortion_is_the_planar_one_scaled_to_the_arm(arm):
    s = load_scenario(SCENARIOS / f"{arm}_healthy.toml")
    robot = robot_from_section(s.robot.model_copy(update={"gravity_compensation": False}))
    expected = scaled_distortion(image_plane_reach(robot), s.sensors.camera.sigma)
    assert np.allclose(s.sensors.camera.distortion, expected, rtol=2e-3, atol=0.0)


@settings(max_examples=50, deadline=None)
@given(reach=st.floats(0.2, 5.0), sigma=st.floats(1e-4, 0.05), fraction=st.floats(0.05, 1.0))
def test_scaled_distortion_keeps_the_displacement_in_sigma_units(reach, sigma, fraction):
    """δ'(f·R')/σ' = δ(f·R)/σ at every fraction f of the reach."""
    def displacement(r: float, k: tuple[float, float, float]) -> float:
        return float(barrel_distortion(np.array([r, 0.0]), k)[0] - r)

    planar = displacement(fraction * PLANAR_REACH, PLANAR_DISTORTION) / PLANAR_CAMERA_SIGMA
    scaled = displacement(fraction * reach, scaled_distortion(reach, sigma)) / sigma
    assert scaled == pytest.approx(planar, rel=1e-9, abs=1e-12)


def test_critically_damped_pd_is_omega_squared_and_two_omega():
    kp, kd = critically_damped_pd(np.array([2.0, 0.5]), 4.0)
    assert np.array_equal(kp, [32.0, 8.0]) and np.array_equal(kd, [16.0, 4.0])


def test_a_campaign_on_a_urdf_arm_shares_one_gp_box_over_its_trials(tmp_path):
    from ftaic.campaign.sampling import sample_trial, trial_scenario
    from ftaic.campaign.spec import campaign_from_dict

    data = {"name": "ur5_tiny", "base": str(SCENARIOS / "ur5_healthy.toml"), "seed": 3,
            "duration": 2.0, "trials": {"count": 4, "healthy_every": 2},
            "targets": {"low": [-0.3, -1.8, 1.2, -1.8, -1.8, -0.3], "changes": [1, 1],
                        "high": [0.3, -1.2, 1.8, -1.2, -1.2, 0.3], "min_gap": 0.5},
            "faults": {"sensors": ["encoder"], "kinds": ["bias"], "onset": [1.0, 1.5]},
            "variants": [{"name": "uaic", "overrides": {"fdi": {"enabled": False}}}]}  # fmt: skip
    campaign = campaign_from_dict(data, source="c.toml", base_dir=tmp_path)
    boxes = [trial_scenario(campaign, "uaic", sample_trial(campaign, i)).sensors.camera
             .gp_box_joints for i in range(4)]  # fmt: skip
    assert boxes[0] is not None and all(b == boxes[0] for b in boxes)
    low = np.array([b[0] for b in boxes[0]])
    q0 = np.array(campaign.base_scenario.robot.q0)
    assert np.allclose(low, np.minimum(q0, data["targets"]["low"]) - 0.3)
