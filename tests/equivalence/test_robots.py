"""The planar 2-DOF arm: reference (:class:`ftaic.robots.Planar2DOF`,
:mod:`ftaic.robots.integrators`) against the compiled scalar twins (:mod:`ftaic.fast.robot`).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ftaic.fast.robot import (
    end_effector_into,
    gravity_into,
    integrate_into,
    planar_end_effector_into,
    planar_forward_dynamics,
    planar_gravity,
    planar_integrate_into,
)
from ftaic.robots.integrators import INTEGRATORS
from ftaic.vocabulary import INTEGRATORS as INTEGRATOR_NAMES

from .helpers import angles, check, examples, floats, planar, torques, velocities

#: the same operations in the same order on scalars; NumPy's vectorised cos/sin may differ
#: from libm's by an ulp, which the dynamics amplify by at most a few: 1e-12 relative
ROBOT_TOL = 1e-12
#: a step of rk4 runs 4 forward-dynamics evaluations chained: the same 1e-12 (measured ~1e-15)
INTEGRATOR_TOL = 1e-12

DT = floats(1e-4, 1e-2)


@examples(80)
@given(q=angles(2))
def test_planar_gravity(q):
    robot, model, work = planar()
    ref = robot.gravity_torque(q)
    check(
        "Planar2DOF.gravity_torque ↔ planar_gravity",
        ref,
        planar_gravity(model.planar, q[0], q[1]),
        ROBOT_TOL,
    )
    out = np.empty(2)
    gravity_into(model, work, q, out)
    check("Planar2DOF.gravity_torque ↔ gravity_into", ref, out, ROBOT_TOL)


@examples(80)
@given(q=angles(2), dq=velocities(2), u=torques(2))
def test_planar_forward_dynamics(q, dq, u):
    robot, model, _ = planar()
    ref = robot.forward_dynamics(q, dq, u)
    fast = planar_forward_dynamics(model.planar, q[0], q[1], dq[0], dq[1], u[0], u[1])
    check("Planar2DOF.forward_dynamics ↔ planar_forward_dynamics", ref, fast, ROBOT_TOL)


@pytest.mark.parametrize("code", range(len(INTEGRATOR_NAMES)), ids=INTEGRATOR_NAMES)
@examples(40)
@given(q=angles(2), dq=velocities(2), u=torques(2), dt=DT, in_place=st.booleans())
def test_planar_integrators(code, q, dq, u, dt, in_place):
    """euler_step, semi_implicit_step, rk4_step ↔ planar_integrate_into (codes 0, 1, 2) and
    the robot dispatch integrate_into; the outputs may alias the inputs."""
    robot, model, work = planar()
    name = INTEGRATOR_NAMES[code]
    q_ref, dq_ref = INTEGRATORS[name](robot, q, dq, u, dt)
    for fn, label in ((planar_integrate_into, "planar_integrate_into"), (None, "integrate_into")):
        qi, dqi = q.copy(), dq.copy()
        q_out, dq_out = (qi, dqi) if in_place else (np.empty(2), np.empty(2))
        if fn is None:
            integrate_into(model, work, code, qi, dqi, u, dt, q_out, dq_out)
        else:
            fn(model.planar, code, qi, dqi, u, dt, q_out, dq_out)
        check(f"{name}_step ↔ {label} (q)", q_ref, q_out, INTEGRATOR_TOL)
        check(f"{name}_step ↔ {label} (dq)", dq_ref, dq_out, INTEGRATOR_TOL)


@examples(80)
@given(q=angles(2), want_jac=st.booleans())
def test_planar_end_effector(q, want_jac):
    robot, model, work = planar()
    p_ref, J_ref = robot.end_effector_position(q), robot.end_effector_jacobian(q)
    for label in ("planar_end_effector_into", "end_effector_into"):
        p, J = np.full(2, np.nan), np.full((2, 2), 7.0)
        if label == "end_effector_into":
            end_effector_into(model, work, q, want_jac, p, J)
        else:
            planar_end_effector_into(model.planar, q, want_jac, p, J)
        check(f"end_effector_position ↔ {label}", p_ref, p, ROBOT_TOL)
        if want_jac:
            check(f"end_effector_jacobian ↔ {label}", J_ref, J, ROBOT_TOL)
        else:
            assert np.all(J == 7.0), "J written although no Jacobian was asked for"
