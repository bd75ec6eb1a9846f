"""The Pinocchio backend (issue #6): Pinocchio's own identities on the Panda, and the planar
arm's closed form against the backend on a URDF of the same arm written from
docs/conventions.md#the-planar-arm."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip(
    "pinocchio", reason="the Pinocchio backend needs the panda extra: pip install 'ftaic[panda]'"
)

from ftaic.robots import Planar2DOF  # noqa: E402
from ftaic.robots.pinocchio_robot import PinocchioRobot, panda  # noqa: E402

from .conftest import central_difference  # noqa: E402

REL = 1e-8


def rel_err(a, b) -> float:
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))


@pytest.fixture(scope="module")
def arm() -> PinocchioRobot:
    return panda()


def random_states(robot: PinocchioRobot, count: int, seed: int):
    rng = np.random.default_rng(seed)
    lo, hi = robot.position_limits
    q = rng.uniform(lo, hi, size=(count, robot.n))
    dq = rng.uniform(-1, 1, size=(count, robot.n)) * robot.velocity_limits
    u = rng.uniform(-1, 1, size=(count, robot.n)) * robot.torque_limits
    return q, dq, u


def test_panda_has_seven_joints_and_its_urdf_limits(arm):
    assert arm.n == 7 and arm.task_dim == 3
    np.testing.assert_allclose(arm.torque_limits, [87, 87, 87, 87, 12, 12, 12])
    lo, hi = arm.position_limits
    assert np.all(lo < hi) and np.all(arm.velocity_limits > 0)


def test_aba_satisfies_the_equation_of_motion(arm):
    """M(q) q̈ + C(q, q̇) q̇ + D q̇ + G(q) = u for q̈ from ABA, at 100 random states."""
    q, dq, u = random_states(arm, 100, 0)
    ddq = arm.forward_dynamics(q, dq, u)
    M, C, G = arm.mass_matrix(q), arm.coriolis_matrix(q, dq), arm.gravity_torque(q)
    D = arm.damping_matrix()
    lhs = np.einsum("bij,bj->bi", M, ddq) + np.einsum("bij,bj->bi", C, dq) + dq @ D.T + G
    assert rel_err(lhs, u) <= REL
    nle = arm.nonlinear_effects(q, dq)
    assert rel_err(np.einsum("bij,bj->bi", C, dq) + G, nle) <= REL
    assert rel_err(arm.inverse_dynamics(q, dq, ddq), u) <= REL
    assert np.allclose(M, np.swapaxes(M, 1, 2)) and np.all(np.linalg.eigvalsh(M) > 0)


def test_end_effector_jacobian_is_the_derivative_of_the_position(arm):
    q, _, _ = random_states(arm, 20, 1)
    for qi in q:
        fd = central_difference(arm.end_effector_position, qi, 1e-6)
        assert rel_err(arm.end_effector_jacobian(qi), fd) <= 1e-6


PLANAR_URDF = """<?xml version="1.0"?>
<robot name="planar2dof">
  <link name="base"/>
  <joint name="joint1" type="revolute">
    <parent link="base"/><child link="link1"/>
    <origin xyz="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-10" upper="10" effort="1000" velocity="100"/>
    <dynamics damping="{d1}"/>
  </joint>
  <link name="link1">
    <inertial><origin xyz="{Lg1} 0 0"/><mass value="{m1}"/>
      <inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="{I1z}"/></inertial>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="{L1} 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-10" upper="10" effort="1000" velocity="100"/>
    <dynamics damping="{d2}"/>
  </joint>
  <link name="link2">
    <inertial><origin xyz="{Lg2} 0 0"/><mass value="{m2}"/>
      <inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="{I2z}"/></inertial>
  </link>
  <joint name="ee_joint" type="fixed">
    <parent link="link2"/><child link="ee"/><origin xyz="{L2} 0 0"/>
  </joint>
  <link name="ee"/>
</robot>
"""


@pytest.mark.parametrize("preset", ["planar2dof", "heavy"])
def test_planar_closed_form_equals_pinocchio_on_its_urdf(preset, tmp_path):
    """The arm of docs/conventions.md#the-planar-arm in the x–y plane (the paper's z is y
    here), gravity along −y."""
    closed = Planar2DOF.from_preset(preset)
    p = closed.params
    urdf = tmp_path / "planar.urdf"
    urdf.write_text(PLANAR_URDF.format(**vars(p)))
    backend = PinocchioRobot(str(urdf), "ee", gravity=(0.0, -p.g, 0.0), task_dim=2)
    assert backend.n == 2
    rng = np.random.default_rng(2)
    q = rng.uniform(-np.pi, np.pi, (100, 2))
    dq = rng.uniform(-3, 3, (100, 2))
    u = rng.uniform(-200, 200, (100, 2))
    np.testing.assert_allclose(backend.damping_matrix(), closed.damping_matrix())
    assert rel_err(backend.mass_matrix(q), closed.mass_matrix(q)) <= REL
    assert rel_err(backend.bias_torque(q, dq), closed.bias_torque(q, dq)) <= REL
    assert rel_err(backend.gravity_torque(q), closed.gravity_torque(q)) <= REL
    assert rel_err(backend.forward_dynamics(q, dq, u), closed.forward_dynamics(q, dq, u)) <= REL
    assert rel_err(backend.end_effector_position(q), closed.end_effector_position(q)) <= REL
    assert rel_err(backend.end_effector_jacobian(q), closed.end_effector_jacobian(q)) <= REL
