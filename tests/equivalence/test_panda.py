"""The Panda (7 joints, a 3-D camera, a 7-D GP): Pinocchio's dynamics and kinematics
(:class:`ftaic.robots.pinocchio_robot.PinocchioRobot`) against the compiled chain
(:mod:`ftaic.fast.chain` through :mod:`ftaic.fast.robot` with a chain RobotModel), the
integrators, the exact camera, the GP's kernel and prediction (Eq. 13, 14), the dynamics
prediction and the sensors on the chain."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

pytest.importorskip(
    "pinocchio", reason="the Panda needs the panda extra: pip install 'ftaic[panda]'"
)

from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from ftaic import vocabulary as V  # noqa: E402
from ftaic.fast.camera import exact_camera_into, gp_mean_and_jacobian_into, se_kernel_into  # noqa: E402
from ftaic.fast.chain import chain_forward_dynamics_into, chain_gravity_into  # noqa: E402
from ftaic.fast.layouts import PlantState  # noqa: E402
from ftaic.fast.pack import pack_estimator, pack_observation, pack_robot, pack_sensors  # noqa: E402
from ftaic.fast.robot import end_effector_into, gravity_into, integrate_into  # noqa: E402
from ftaic.fast.sensors import read_sensors_into  # noqa: E402
from ftaic.fast.uaic import predict_into  # noqa: E402
from ftaic.fast.workspace import SensorWork, chain_work  # noqa: E402
from ftaic.inference.estimator import BeliefEstimator, EstimatorSettings  # noqa: E402
from ftaic.robots.integrators import INTEGRATORS  # noqa: E402
from ftaic.robots.pinocchio_robot import panda  # noqa: E402
from ftaic.sensors import DistortedCamera, SensorSuite  # noqa: E402
from ftaic.sensors.injection import fault_table, freeze_memory  # noqa: E402

from .helpers import (  # noqa: E402
    check,
    check_bound,
    distortion,
    examples,
    floats,
    gp_error_bound,
    run_setup,
)
from .test_sensors import faults  # noqa: E402

#: Pinocchio's ABA against the compiled CRBA + RNEA + Cholesky solve: different algorithms,
#: each backward stable, so the difference is ~cond(M) ε |q̈| with cond(M) ≤ 45 within the
#: limits (2000 draws; the armature 0.1 keeps M well conditioned): 1e-11 relative to
#: max(1, |q̈|) (measured 2e-15; tests/test_panda.py holds the chain to 1e-9)
DYNAMICS_TOL = 1e-11
#: G(q): RNEA in both (Pinocchio's computeGeneralizedGravity), sums in another order:
#: 1e-12 relative to max(1 N·m, |G|)
GRAVITY_TOL = 1e-12
#: forward kinematics: the same products of the placements (Pinocchio's SE3 against the
#: compiled Rodrigues rotations): 1e-12
KINEMATICS_TOL = 1e-12
#: a step of the integrators (dt ≤ 1e-2, |q̈| ≲ 800 rad/s²) on q̈ to DYNAMICS_TOL: 1e-11 of
#: max(1, |q|, |q̇|) (measured 7e-16)
INTEGRATOR_TOL = 1e-11
#: the 7-D GP: the kernel's exp (an ulp), and its sums held to GP_FACTOR times their
#: rounding bound (test_camera)
KERNEL_TOL = 1e-13
GP_FACTOR = 8.0
#: the camera reading on the chain: forward kinematics (1e-12), then the distortion
READING_TOL = 1e-12

N, M = 7, 3
D = 2 * N + M


@cache
def arm(gravity: bool):
    """(the Panda with or without gravity, its chain RobotModel, a chain work space)."""
    robot = panda(gravity_compensation=not gravity)
    return robot, pack_robot(robot), chain_work(robot.n)


LOW, HIGH = arm(True)[0].position_limits
VMAX = arm(True)[0].velocity_limits
UMAX = arm(True)[0].torque_limits


def joint_angles(low=LOW, high=HIGH):
    """Joint angles within the URDF's limits (or a box)."""
    return st.tuples(*[floats(float(a), float(b)) for a, b in zip(low, high, strict=True)]).map(
        np.array
    )


def joint_velocities():
    return st.tuples(*[floats(-float(v), float(v)) for v in VMAX]).map(np.array)


def joint_torques():
    return st.tuples(*[floats(-float(u), float(u)) for u in UMAX]).map(np.array)


GRAVITY = st.booleans()


@examples(40)
@given(gravity=GRAVITY, q=joint_angles(), dq=joint_velocities(), u=joint_torques())
def test_forward_dynamics(gravity, q, dq, u):
    """PinocchioRobot.forward_dynamics (ABA on u − D q̇) ↔ chain_forward_dynamics_into."""
    robot, model, work = arm(gravity)
    ddq = np.empty(N)
    chain_forward_dynamics_into(model.chain, work, q, dq, u, ddq)
    check("PinocchioRobot.forward_dynamics ↔ chain_forward_dynamics_into",
          robot.forward_dynamics(q, dq, u), ddq, DYNAMICS_TOL)  # fmt: skip


@examples(40)
@given(gravity=GRAVITY, q=joint_angles())
def test_gravity(gravity, q):
    """PinocchioRobot.gravity_torque ↔ chain_gravity_into and the dispatch gravity_into."""
    robot, model, work = arm(gravity)
    ref = robot.gravity_torque(q)
    out = np.empty(N)
    chain_gravity_into(model.chain, work, q, out)
    check("PinocchioRobot.gravity_torque ↔ chain_gravity_into", ref, out, GRAVITY_TOL)
    out[:] = np.nan
    gravity_into(model, work, q, out)
    check("PinocchioRobot.gravity_torque ↔ gravity_into", ref, out, GRAVITY_TOL)


@examples(40)
@given(q=joint_angles())
def test_end_effector(q):
    """PinocchioRobot.end_effector_position/jacobian ↔ end_effector_into (a chain)."""
    robot, model, work = arm(True)
    p, J = np.empty(3), np.empty((3, N))
    end_effector_into(model, work, q, True, p, J)
    check("PinocchioRobot.end_effector_position ↔ end_effector_into", robot.end_effector_position(q),
          p, KINEMATICS_TOL)  # fmt: skip
    check("PinocchioRobot.end_effector_jacobian ↔ end_effector_into", robot.end_effector_jacobian(q),
          J, KINEMATICS_TOL)  # fmt: skip


@pytest.mark.parametrize("code", range(len(V.INTEGRATORS)), ids=V.INTEGRATORS)
@examples(15)
@given(gravity=GRAVITY, q=joint_angles(), dq=joint_velocities(), u=joint_torques(),
       dt=floats(1e-4, 1e-2))  # fmt: skip
def test_integrators(code, gravity, q, dq, u, dt):
    """euler_step, semi_implicit_step, rk4_step on Pinocchio ↔ integrate_into (a chain)."""
    robot, model, work = arm(gravity)
    name = V.INTEGRATORS[code]
    q_ref, dq_ref = INTEGRATORS[name](robot, q, dq, u, dt)
    q_out, dq_out = np.empty(N), np.empty(N)
    integrate_into(model, work, code, q, dq, u, dt, q_out, dq_out)
    check(f"{name}_step ↔ integrate_into [chain] (q)", q_ref, q_out, INTEGRATOR_TOL)
    check(f"{name}_step ↔ integrate_into [chain] (dq)", dq_ref, dq_out, INTEGRATOR_TOL)


@examples(25)
@given(q=joint_angles(), dq=joint_velocities(), u=joint_torques(),
       integrator=st.sampled_from(V.INTEGRATORS))  # fmt: skip
def test_predict_dynamics(q, dq, u, integrator):
    """BeliefEstimator.predict with the dynamics (panda_healthy's, gravity compensated) ↔
    predict_into on the chain."""
    setup = run_setup("panda_healthy")
    robot = setup.robot
    model, work = pack_robot(robot), arm(False)[2]
    settings = EstimatorSettings(N, M, 1e-3, prediction="dynamics", integrator=integrator)
    mu = np.concatenate([q, dq])
    ref = BeliefEstimator(settings, None, robot).predict(mu, u)
    out = np.empty(2 * N)
    predict_into(pack_estimator(settings), model, work, V.code("integrator", integrator), mu, u,
                 1e-3, out)  # fmt: skip
    check("BeliefEstimator.predict ↔ predict_into [dynamics, chain]", ref, out, INTEGRATOR_TOL)


def placements():
    """A camera placement (position (m), rpy (rad)), either left out (None)."""
    position = st.tuples(*[floats(-1.0, 1.0)] * 3)
    rpy = st.tuples(*[floats(-np.pi, np.pi)] * 3)
    return st.tuples(st.none() | position, st.none() | rpy)


@examples(60)
@given(q=joint_angles(), want_jac=st.booleans(), placement=placements())
def test_exact_camera(q, want_jac, placement):
    """DistortedCamera.mean_and_jacobian ↔ exact_camera_into on the chain (the end effector
    in the camera frame, if placed; the image plane x, y distorted, the depth z passed
    through)."""
    robot, model, work = arm(False)
    camera = DistortedCamera(robot, distortion(), *placement)
    g, J = np.empty(M), np.empty((M, N))
    exact_camera_into(model, work, np.asarray(distortion()), camera.frame, q, want_jac, g, J)
    mean, jac = camera.mean_and_jacobian(q)
    check("DistortedCamera.mean ↔ exact_camera_into [chain]", mean, g, KINEMATICS_TOL)
    if want_jac:
        check("DistortedCamera.jacobian ↔ exact_camera_into [chain]", jac, J, KINEMATICS_TOL)


def panda_gp():
    setup = run_setup("panda_healthy")
    gp = setup.controller.camera
    return gp, pack_observation(gp, N, M), np.array(setup.scenario.sensors.camera.gp_box_joints)


BOX = np.array(run_setup("panda_healthy").scenario.sensors.camera.gp_box_joints)


@examples(40)
@given(q=joint_angles(BOX[:, 0] - 0.3, BOX[:, 1] + 0.3), want_jac=st.booleans())
def test_gp_7d(q, want_jac):
    """Eq. (13), (14) on 7 joints and 3 outputs: GPCameraModel.kernel_vector ↔
    se_kernel_into, GPCameraModel.mean_and_jacobian ↔ gp_mean_and_jacobian_into, within
    the training box and 0.3 rad beyond."""
    gp, obs, _ = panda_gp()
    k = np.empty(gp.x_train.shape[0])
    se_kernel_into(obs, q, k)
    check("GPCameraModel.kernel_vector ↔ se_kernel_into [7-D]", gp.kernel_vector(q), k, KERNEL_TOL,
          floor=gp.signal_var)  # fmt: skip
    g, J = np.empty(M), np.full((M, N), np.nan)
    gp_mean_and_jacobian_into(obs, q, want_jac, g, J, k)
    mean, jac = gp.mean_and_jacobian(q)
    bound_g, bound_J = gp_error_bound(gp, q)
    check_bound("GPCameraModel.mean ↔ gp_mean_and_jacobian_into [7-D]", mean, g, bound_g, GP_FACTOR)
    if want_jac:
        check_bound("GPCameraModel.jacobian ↔ gp_mean_and_jacobian_into [7-D]", jac, J, bound_J,
                    GP_FACTOR)  # fmt: skip


@examples(20)
@given(data=st.data(), seed=st.integers(0, 2**32 - 1), steps=st.integers(1, 6),
       placement=placements())  # fmt: skip
def test_sensor_readings(data, seed, steps, placement):
    """SensorRun.read ↔ read_sensors_into on the chain (the 3-D camera reading, placed or
    not), with up to three faults of any kind."""
    from ftaic.fast.driver import _blocks
    from ftaic.seeds import FAULT_NOISE_STREAM, SENSOR_NOISE_STREAM, child_seed

    robot, model, work = arm(False)
    scheduled = data.draw(st.lists(faults(steps, N, M), max_size=3), label="faults")
    camera = DistortedCamera(robot, distortion(), *placement)
    suite = SensorSuite(robot, 1e-3, 1e-3, 1e-3, 4e-3, camera,
                        data.draw(st.integers(1, 3)), tuple(scheduled))  # fmt: skip
    run = suite.start([seed])
    sensors, table = pack_sensors(suite, distortion()), fault_table(suite.faults, N, M)
    z = _blocks(np.random.default_rng(child_seed(seed, SENSOR_NOISE_STREAM)), steps, D)
    extra = _blocks(np.random.default_rng(child_seed(seed, FAULT_NOISE_STREAM)), steps, D)
    if not any(f.kind == "noise" for f in suite.faults):
        extra = np.zeros((steps, D))
    held, held_set = freeze_memory(table)
    plant = PlantState(np.zeros(N), np.zeros(N), held, held_set)
    sw = SensorWork(np.empty(D), np.empty(D), np.empty(M), np.empty((M, N)))
    for k in range(steps):
        q, dq = (
            data.draw(joint_angles(), label=f"q[{k}]"),
            data.draw(joint_velocities(), label=f"dq[{k}]"),
        )
        ref = run.read(k, q[None], dq[None]).stacked()[0]
        plant.q[:], plant.dq[:] = q, dq
        read_sensors_into(sensors, table, model, work, 1e-3, plant, k, z[k], extra[k], sw)
        check("SensorRun.read ↔ read_sensors_into [chain]", ref, sw.y, READING_TOL)
