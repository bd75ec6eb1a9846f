"""MuJoCo as the plant (issue #15 item 2, docs/urdf.md#mujoco-as-the-plant): the URDF compiled
by MuJoCo has the controller's dynamics (forward dynamics to ~1e-14), the two plants under
one closed loop agree over 1 s with identical parameters, the loop still tracks when they
differ, and the internal engine is unchanged."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pinocchio", reason="URDF arms need the panda extra: pip install 'ftaic[panda]'")
mujoco = pytest.importorskip("mujoco", reason="the MuJoCo plant needs mujoco: pip install mujoco")

from ftaic.diagnosis.calibration import calibration_key  # noqa: E402
from ftaic.errors import ConfigError  # noqa: E402
from ftaic.plants import InternalPlant, plant_for  # noqa: E402
from ftaic.plants.mujoco_plant import MujocoPlant, mujoco_urdf  # noqa: E402
from ftaic.robots import robot_from_section  # noqa: E402
from ftaic.robots.pinocchio_robot import PinocchioRobot  # noqa: E402
from ftaic.robots.urdf import find_urdf  # noqa: E402
from ftaic.scenario import Scenario, load_scenario  # noqa: E402
from ftaic.sim.build import build_run, schedule  # noqa: E402
from ftaic.sim.dispatch import run  # noqa: E402
from ftaic.sim.mujoco_loop import StepSensors, step_loop  # noqa: E402
from ftaic.sim.reference_loop import run_batch  # noqa: E402

from .conftest import SCENARIOS  # noqa: E402

ARMS = ("ur5", "panda", "xarm7")
#: measured: 6e-14 (xArm7), 5e-15 (UR5), 3e-15 (Panda) of max |q̈| at random states
FD_REL = 1e-10
#: measured: max |q_mujoco − q_internal| 4.4e-16 rad over 1 s (UR5), 3.9e-16 (Panda)
CLOSED_LOOP_RAD = 1e-12


def one_second(arm: str, **plant: str) -> Scenario:
    """1 s of the arm's healthy scenario toward its first goal, held still 0.3–0.5 s: exact
    camera, no noise, no FDI, the internal plant integrating as MuJoCo's Euler does."""
    s = load_scenario(SCENARIOS / f"{arm}_healthy.toml")
    noise_free = {"sigma": 0.0}
    return s.updated({
        "simulation": {"duration": 1.0, "integrator": "semi_implicit"},
        "targets": [s.targets[0].model_dump()],
        "sensors": {"camera": {"model": "exact", **noise_free}, "encoder": noise_free,
                    "velocity": noise_free},
        "disturbances": [{"kind": "block", "t_start": 0.3, "duration": 0.2}],
        "fdi": {"enabled": False}, "plant": plant,
    })  # fmt: skip


def mujoco_of(s: Scenario) -> tuple[PinocchioRobot, MujocoPlant]:
    robot = robot_from_section(s.robot)
    assert isinstance(robot, PinocchioRobot)
    return robot, MujocoPlant.for_robot(robot, s.simulation.dt, s.simulation.integrator)


@pytest.mark.parametrize("arm", ARMS)
def test_mujoco_has_the_controllers_forward_dynamics(arm):
    """q̈ of mj_forward = Pinocchio's ABA with damping and armature at random states: masses,
    inertias, joint axes and order, armature, damping and gravity converted alike."""
    robot, plant = mujoco_of(one_second(arm, engine="mujoco"))
    assert np.array_equal(plant.model.dof_damping[plant.dof], robot.pinocchio_model.damping)
    assert np.array_equal(plant.model.dof_armature[plant.dof], robot.pinocchio_model.armature)
    lo, hi = robot.position_limits
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(50):
        q, dq, u = rng.uniform(lo, hi), rng.normal(0, 1, robot.n), rng.normal(0, 5, robot.n)
        expected = robot.forward_dynamics(q, dq, u)
        worst = max(worst, np.abs(plant.forward_dynamics(q, dq, u) - expected).max()
                    / np.abs(expected).max())  # fmt: skip
        assert np.allclose(plant.end_effector_position(q), robot.end_effector_position(q),
                           rtol=0, atol=1e-12)  # fmt: skip
    assert worst <= FD_REL


def test_gravity_is_the_robots():
    """A compensated arm's plant has no gravity, as the internal compensated robot."""
    _, compensated = mujoco_of(one_second("panda", engine="mujoco"))
    assert np.array_equal(compensated.model.opt.gravity, [0.0, 0.0, 0.0])
    s = one_second("panda", engine="mujoco").updated({"robot": {"gravity_compensation": False}})
    robot, plant = mujoco_of(s)
    assert np.array_equal(plant.model.opt.gravity, robot.gravity)
    q, dq, u = np.asarray(s.robot.q0), np.zeros(robot.n), np.zeros(robot.n)
    ddq = robot.forward_dynamics(q, dq, u)
    assert np.abs(ddq).max() > 1.0  # gravity pulls
    assert np.allclose(plant.forward_dynamics(q, dq, u), ddq, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("arm", ARMS)
def test_the_two_plants_agree_over_one_second_of_closed_loop(arm):
    """The same loop (reference path) on the internal plant and on MuJoCo, through a goal
    step and a `block` disturbance."""
    internal = run_batch(build_run(one_second(arm)), [1])
    mujoco_run = run(build_run(one_second(arm, engine="mujoco")), [1])
    assert np.abs(internal.q[:, -1] - internal.q[:, 0]).max() > 0.1  # the arm moved
    assert np.all(internal.dq[:, 301:500] == 0.0) and np.all(mujoco_run.dq[:, 301:500] == 0.0)
    assert np.abs(mujoco_run.q - internal.q).max() <= CLOSED_LOOP_RAD
    assert np.abs(mujoco_run.dq - internal.dq).max() <= 100 * CLOSED_LOOP_RAD


@pytest.mark.parametrize("arm", ARMS)
def test_the_two_plants_agree_open_loop_under_a_recorded_torque_sequence(arm):
    """The torques a closed loop applied, replayed open loop for 1 s on both plants."""
    s = one_second(arm).updated({"disturbances": []})
    torques = run_batch(build_run(s), [1]).u[0]
    robot, mj_plant = mujoco_of(s)
    internal = plant_for(s, robot)
    q0, dq0 = np.asarray(s.robot.q0)[None], np.asarray(s.robot.dq0)[None]
    (qa, dqa), (qb, dqb), worst = (q0, dq0), (q0, dq0), 0.0
    for u in torques:
        qa, dqa = internal.step(qa, dqa, u[None], s.simulation.dt)
        qb, dqb = mj_plant.step(qb, dqb, u[None], s.simulation.dt)
        worst = max(worst, np.abs(qa - qb).max())
    assert np.abs(qa - q0).max() > 0.1
    assert worst <= CLOSED_LOOP_RAD, worst


def test_a_split_step_is_one_mj_step():
    """observe (mj_step1) + advance (mj_step2) = step_one (mj_step), bit for bit."""
    robot, plant = mujoco_of(one_second("ur5", engine="mujoco"))
    rng = np.random.default_rng(1)
    q, dq, u = rng.normal(0, 1, robot.n), rng.normal(0, 1, robot.n), rng.normal(0, 5, robot.n)
    whole = plant.step_one(q, dq, u)
    p = plant.observe(q, dq)
    split = plant.advance(u)
    assert np.array_equal(whole[0], split[0]) and np.array_equal(whole[1], split[1])
    assert np.allclose(p, robot.end_effector_position(q), rtol=0, atol=1e-12)


@pytest.mark.parametrize("placement", [{}, {"position": [0.4, -0.3, 1.5], "rpy": [3.1, 0.1, -0.4]}])
def test_the_step_loop_reads_the_sensors_as_the_closed_loop(placement):
    """StepSensors = SensorRun.read (noise streams, a freeze, a noise fault, camera frames,
    the camera at the base or placed)."""
    s = load_scenario(SCENARIOS / "ur5_encoder_fault.toml").updated({
        "simulation": {"duration": 0.3}, "targets": [{"t": 0.0, "q": [0.1] * 6}],
        "sensors": {"camera": {"rate_hz": 250.0, **placement}},
        "faults": [{"sensor": "encoder", "kind": "freeze", "channels": [1], "t_start": 0.1},
                   {"sensor": "camera", "kind": "noise", "sigma": 0.01, "t_start": 0.2}],
    })  # fmt: skip
    robot, plant = mujoco_of(s)
    suite, _, _ = schedule(s, robot)
    reference, lean = suite.start([3]), StepSensors(suite, 3, s.n_steps)
    rng = np.random.default_rng(2)
    for k in range(s.n_steps):
        q, dq = rng.normal(0, 1, robot.n), rng.normal(0, 1, robot.n)
        expected = reference.read(k, q[None], dq[None]).stacked()[0]
        got = lean.read(k, q, dq, plant.observe(q, dq))
        assert np.array_equal(np.isnan(got), np.isnan(expected)), k
        assert np.allclose(got, expected, rtol=0, atol=1e-12, equal_nan=True), k


def test_the_loop_tracks_a_mujoco_arm_heavier_than_its_model():
    """10 % heavier links (masses and inertias) in MuJoCo, the controller's model unchanged:
    the step API still holds the UR5 at its goal within 1 mrad over the last 0.2 s of 4 s
    (measured: 0.18 mrad, as on the identical plant: the encoders' noise is 1 mrad), without
    NaN, on a trajectory that is not the identical plant's."""
    from ftaic.control import UAICStepper

    s = load_scenario(SCENARIOS / "ur5_healthy.toml")
    s = s.updated({"simulation": {"duration": 4.0}, "targets": [s.targets[0].model_dump()],
                   "sensors": {"camera": {"model": "exact"}}, "fdi": {"enabled": False},
                   "plant": {"engine": "mujoco"}})  # fmt: skip
    ctrl = UAICStepper.from_scenario(s)
    same = step_loop(s, ctrl, mujoco_of(s)[1])
    _, plant = mujoco_of(s)
    plant.model.body_mass[:] *= 1.1
    plant.model.body_inertia[:] *= 1.1
    r = step_loop(s, ctrl, plant)
    assert np.isfinite(r.q).all() and np.isfinite(r.u).all()
    assert np.abs(r.q[0] - r.goal[0]).max() > 0.2  # there was a way to go
    assert np.abs(r.q - same.q).max() > 1e-4  # the heavier arm moved otherwise
    e_ss = np.abs(r.q[-200:] - r.goal[-200:]).max()
    assert e_ss <= 1e-3, e_ss


def test_the_step_loop_reports_the_isolations_step_diagnosed_reports():
    """step_loop reads the diagnosis only when isolation_count grows: the same isolations,
    at the same steps, as a loop that reads step_diagnosed at every step."""
    from ftaic.control import UAICStepper

    full = load_scenario(SCENARIOS / "ur5_encoder_fault.toml")
    ctrl = UAICStepper.from_scenario(full)  # its cached calibration
    s = full.updated({"simulation": {"duration": 1.6}, "targets": [full.targets[0].model_dump()],
                      "faults": [dict(full.faults[0].model_dump(), t_start=1.0)]})  # fmt: skip
    robot, plant = mujoco_of(s)
    r = step_loop(s, ctrl, plant)
    assert r.isolations and r.isolations[0][1:] == ("encoder", 1), r.isolations
    suite, goals, _ = schedule(s, robot)
    sensors, q, dq = StepSensors(suite, s.simulation.seed, s.n_steps), r.q[0], r.dq[0]
    precision = ctrl.precision.copy()
    ctrl.reset(q, dq)
    every_step = []
    for k in range(s.n_steps):
        _, diagnosis = ctrl.step_diagnosed(sensors.read(k, q, dq, plant.observe(q, dq)), goals[k])
        if diagnosis is not None and diagnosis.isolated is not None:
            every_step.append((k, *diagnosis.isolated))
        assert ctrl.isolation_count == len(every_step)
        q, dq = plant.advance(ctrl.u_hist[s.simulation.control_delay_steps])
    ctrl.precision = precision
    assert tuple(every_step) == r.isolations
    assert np.array_equal(q, plant.step_one(r.q[-1], r.dq[-1], r.u[-1])[0])


def test_mujoco_on_the_planar_arm_is_one_line():
    s = load_scenario(SCENARIOS / "paper_healthy.toml")
    with pytest.raises(ConfigError) as err:
        s.updated({"plant": {"engine": "mujoco"}})
    message = str(err.value)
    assert "plant.engine" in message and "\n" not in message


def test_the_internal_engine_is_the_default_and_unchanged():
    """[plant] omitted and engine = "internal": the same plant, bit-for-bit the same runs on
    both paths, the same calibration key (the caches stay valid); MuJoCo's key differs."""
    paper = load_scenario(SCENARIOS / "paper_encoder_fault.toml")
    base = paper.updated({"simulation": {"duration": 0.3}, "faults": [], "fdi": {"enabled": False},
                          "targets": [paper.targets[0].model_dump()]})  # fmt: skip
    explicit = base.updated({"plant": {"engine": "internal"}})
    assert base.plant.engine == "internal"
    assert isinstance(plant_for(base, robot_from_section(base.robot)), InternalPlant)
    for reference in (True, False):
        a = run(build_run(base), [1], reference=reference)
        b = run(build_run(explicit), [1], reference=reference)
        for name in ("q", "dq", "u", "mu_q", "y_q"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert calibration_key(base) == calibration_key(explicit)
    arm = one_second("ur5")
    assert calibration_key(arm.updated({"plant": {"engine": "mujoco"}})) != calibration_key(arm)


def test_meshes_mujoco_cannot_read_become_siblings_or_are_dropped(tmp_path):
    """A .dae collision mesh: its .stl sibling if there is one, else dropped and reported;
    visuals dropped; locked joints fixed."""
    (tmp_path / "a.dae").write_text("")
    (tmp_path / "b.dae").write_text("")
    stl = find_urdf("ur5_robot").parents[1] / "meshes/ur5/collision/base.stl"
    (tmp_path / "b.stl").write_bytes(stl.read_bytes())
    text = find_urdf("ur5_robot").read_text()
    text = text.replace("package://example-robot-data/robots/ur_description/meshes/ur5/collision/"
                        "base.stl", "a.dae", 1)  # fmt: skip
    text = text.replace("package://example-robot-data/robots/ur_description/meshes/ur5/collision/"
                        "shoulder.stl", "b.dae", 1)  # fmt: skip
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(text)
    converted, dropped = mujoco_urdf(urdf, ("wrist_3_joint",))
    assert dropped == ("base_link: a.dae",)
    assert str(tmp_path / "b.stl") in converted and "<visual" not in converted
    model = mujoco.MjModel.from_xml_string(converted)
    assert model.nv == 5  # wrist_3 fixed


def test_a_model_error_moves_each_parameter_by_exactly_its_fraction():
    """[plant.model_error] (issue #15 item 3): masses, principal inertias and damping times
    1 ± the fraction, the signs seeded; zero error is the model itself, bit for bit."""
    s = one_second("xarm7", engine="mujoco")  # the xArm7's URDF has damping on every joint
    robot, exact = mujoco_of(s)
    same = plant_for(s, robot)
    assert np.array_equal(same.model.body_mass, exact.model.body_mass)
    assert np.array_equal(same.model.body_inertia, exact.model.body_inertia)
    error = {"mass": 0.1, "inertia": 0.05, "damping": 0.2, "seed": 3}
    off = plant_for(s.updated({"plant": {"model_error": error}}), robot)
    links = exact.model.body_mass > 0
    for name, fraction in (("body_mass", 0.1), ("body_inertia", 0.05)):
        ratio = getattr(off.model, name)[links] / getattr(exact.model, name)[links]
        assert np.allclose(np.abs(ratio - 1.0), fraction, rtol=0, atol=1e-12), name
        assert (ratio > 1).any() and (ratio < 1).any(), name  # signs drawn, not all one way
    d = off.model.dof_damping[off.dof] / exact.model.dof_damping[exact.dof]
    assert np.allclose(np.abs(d - 1.0), 0.2, rtol=0, atol=1e-12)
    again = plant_for(s.updated({"plant": {"model_error": error}}), robot)
    assert np.array_equal(again.model.body_mass, off.model.body_mass)  # seeded
    other = plant_for(s.updated({"plant": {"model_error": error | {"seed": 4}}}), robot)
    assert not np.array_equal(other.model.body_mass, off.model.body_mass)


def test_the_model_error_is_in_the_calibration_key():
    s = one_second("ur5", engine="mujoco").updated({"fdi": {"enabled": True}})
    keys = {calibration_key(s.updated({"plant": {"model_error": e}}))
            for e in ({}, {"mass": 0.1}, {"inertia": 0.1}, {"damping": 0.1},
                      {"mass": 0.1, "seed": 1})}  # fmt: skip
    assert len(keys) == 5


def test_a_model_error_on_the_internal_plant_is_one_line():
    s = one_second("ur5")
    with pytest.raises(ConfigError) as info:
        s.updated({"plant": {"model_error": {"mass": 0.1}}})
    message = str(info.value)
    assert "plant.model_error.mass" in message and "mujoco" in message and "\n" not in message
