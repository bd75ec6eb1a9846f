"""The robot in the compiled loop: the planar 2-DOF arm on scalars, or a Pinocchio chain.

The planar arm's 2 × 2 algebra runs on scalars (numba's small heap arrays cost ~40 ns each),
in the reference's order of operations (:class:`ftaic.robots.Planar2DOF`,
:func:`ftaic.robots.base.cholesky_solve`, :mod:`ftaic.robots.integrators`). A chain runs
:mod:`ftaic.fast.chain` in the trial's own work space. Integrator codes are those of
:data:`ftaic.vocabulary.INTEGRATORS` (euler 0, semi_implicit 1, rk4 2).
"""

from __future__ import annotations

import math

from ftaic.fast.chain import (
    chain_end_effector_into,
    chain_forward_dynamics_into,
    chain_gravity_into,
    chain_integrate_into,
)
from ftaic.fast.layouts import CHAIN
from ftaic.jit import hot

# -- the planar 2-DOF arm ----------------------------------------------------------------


@hot
def planar_gravity(arm, q0, q1):
    """G(q) (Planar2DOF.gravity_torque)."""
    c1, c12 = math.cos(q0), math.cos(q0 + q1)
    g0 = arm.g * (arm.m1 * arm.Lg1 * c1 + arm.m2 * (arm.Lg2 * c12 + arm.L1 * c1))
    g1 = arm.g * (arm.m2 * arm.Lg2 * c12)
    return g0, g1


@hot
def planar_forward_dynamics(arm, q0, q1, dq0, dq1, u0, u1):
    """q̈ = M(q)⁻¹ (u − C(q, q̇) q̇ − D q̇ − G(q)) by Cholesky (Robot.forward_dynamics)."""
    c2 = math.cos(q1)
    I1z, I2z, m1, m2, L1, Lg1, Lg2 = arm.I1z, arm.I2z, arm.m1, arm.m2, arm.L1, arm.Lg1, arm.Lg2
    M00 = I1z + I2z + Lg1**2 * m1 + m2 * (L1**2 + Lg2**2 + 2 * L1 * Lg2 * c2)
    M01 = I2z + m2 * (Lg2**2 + L1 * Lg2 * c2)
    M11 = I2z + Lg2**2 * m2
    h = L1 * Lg2 * m2 * math.sin(q1)
    c00, c01, c10 = -h * dq1, -h * (dq0 + dq1), h * dq0
    cdq0 = c00 * dq0 + c01 * dq1
    cdq1 = c10 * dq0 + 0.0 * dq1
    ddq0 = arm.d1 * dq0 + 0.0 * dq1
    ddq1 = 0.0 * dq0 + arm.d2 * dq1
    g0, g1 = planar_gravity(arm, q0, q1)
    b0 = u0 - (cdq0 + ddq0 + g0)
    b1 = u1 - (cdq1 + ddq1 + g1)
    L00 = math.sqrt(M00)
    L10 = M01 / L00
    L11 = math.sqrt(M11 - L10 * L10)
    y0 = (b0 - 0.0) / L00
    y1 = (b1 - L10 * y0) / L11
    x1 = (y1 - 0.0) / L11
    x0 = (y0 - L10 * x1) / L00
    return x0, x1


@hot
def planar_integrate_into(arm, code, q, dq, u, dt, q_out, dq_out):
    """One step of the integrator ``code`` for the planar arm; q_out/dq_out may be q/dq."""
    q0, q1, v0, v1, u0, u1 = q[0], q[1], dq[0], dq[1], u[0], u[1]
    if code == 0:
        a0, a1 = planar_forward_dynamics(arm, q0, q1, v0, v1, u0, u1)
        q_out[0], q_out[1] = q0 + dt * v0, q1 + dt * v1
        dq_out[0], dq_out[1] = v0 + dt * a0, v1 + dt * a1
        return
    if code == 1:
        a0, a1 = planar_forward_dynamics(arm, q0, q1, v0, v1, u0, u1)
        n0, n1 = v0 + dt * a0, v1 + dt * a1
        q_out[0], q_out[1] = q0 + dt * n0, q1 + dt * n1
        dq_out[0], dq_out[1] = n0, n1
        return
    h = 0.5 * dt
    k1q0, k1q1 = v0, v1
    k1v0, k1v1 = planar_forward_dynamics(arm, q0, q1, v0, v1, u0, u1)
    k2q0, k2q1 = v0 + h * k1v0, v1 + h * k1v1
    k2v0, k2v1 = planar_forward_dynamics(arm, q0 + h * k1q0, q1 + h * k1q1, k2q0, k2q1, u0, u1)
    k3q0, k3q1 = v0 + h * k2v0, v1 + h * k2v1
    k3v0, k3v1 = planar_forward_dynamics(arm, q0 + h * k2q0, q1 + h * k2q1, k3q0, k3q1, u0, u1)
    k4q0, k4q1 = v0 + dt * k3v0, v1 + dt * k3v1
    k4v0, k4v1 = planar_forward_dynamics(arm, q0 + dt * k3q0, q1 + dt * k3q1, k4q0, k4q1, u0, u1)
    w = dt / 6.0
    q_out[0] = q0 + w * (k1q0 + 2 * k2q0 + 2 * k3q0 + k4q0)
    q_out[1] = q1 + w * (k1q1 + 2 * k2q1 + 2 * k3q1 + k4q1)
    dq_out[0] = v0 + w * (k1v0 + 2 * k2v0 + 2 * k3v0 + k4v0)
    dq_out[1] = v1 + w * (k1v1 + 2 * k2v1 + 2 * k3v1 + k4v1)


@hot
def planar_end_effector_into(arm, q, want_jac, p, J):
    """The planar arm's p = (x, z) and, if asked, ∂p/∂q (Planar2DOF.end_effector_*)."""
    s1, c1 = math.sin(q[0]), math.cos(q[0])
    s12, c12 = math.sin(q[0] + q[1]), math.cos(q[0] + q[1])
    p[0] = arm.L1 * c1 + arm.L2 * c12
    p[1] = arm.L1 * s1 + arm.L2 * s12
    if want_jac:
        J[0, 0], J[0, 1] = -arm.L1 * s1 - arm.L2 * s12, -arm.L2 * s12
        J[1, 0], J[1, 1] = arm.L1 * c1 + arm.L2 * c12, arm.L2 * c12


# -- either robot -------------------------------------------------------------------------


@hot
def integrate_into(robot, chain_work, code, q, dq, u, dt, q_out, dq_out):
    """(q, q̇) → (q_{k+1}, q̇_{k+1}) under the torque u held over the step (the integrators
    of :mod:`ftaic.robots.integrators`); q_out/dq_out may be q/dq."""
    if robot.kind == CHAIN:
        chain_integrate_into(robot.chain, chain_work, code, q, dq, u, dt, q_out, dq_out)
    else:
        planar_integrate_into(robot.planar, code, q, dq, u, dt, q_out, dq_out)


@hot
def end_effector_into(robot, chain_work, q, want_jac, p, J):
    """The end effector's position p(q) the camera sees and, if asked, ∂p/∂q."""
    if robot.kind == CHAIN:
        chain_end_effector_into(robot.chain, chain_work, q, want_jac, p, J)
    else:
        planar_end_effector_into(robot.planar, q, want_jac, p, J)


@hot
def forward_dynamics_into(robot, chain_work, q, dq, u, ddq):
    """q̈ = M(q)⁻¹ (u − C(q, q̇) q̇ − D q̇ − G(q)) into ``ddq`` (n,)."""
    if robot.kind == CHAIN:
        chain_forward_dynamics_into(robot.chain, chain_work, q, dq, u, ddq)
    else:
        ddq[0], ddq[1] = planar_forward_dynamics(robot.planar, q[0], q[1], dq[0], dq[1], u[0],
                                                 u[1])  # fmt: skip


@hot
def gravity_into(robot, chain_work, q, tau):
    """G(q) into ``tau`` (n,)."""
    if robot.kind == CHAIN:
        chain_gravity_into(robot.chain, chain_work, q, tau)
    else:
        g0, g1 = planar_gravity(robot.planar, q[0], q[1])
        tau[0], tau[1] = g0, g1


@hot
def servo_torque_into(robot, chain_work, y, held, u, gravity):
    """The torque of a plant compensated from the encoders (:mod:`ftaic.plants.gravity`):
    ŷ_q ← y_q on each finite channel of the reading ``y`` (ŷ_q: the first n entries of the
    freeze memory's last row), then u ← u_{k−d} + G(ŷ_q) in place (``robot`` the arm with
    gravity, ``gravity`` (n,) scratch for G)."""
    n, servo = u.shape[0], held.shape[0] - 1
    for j in range(n):
        if math.isfinite(y[j]):
            held[servo, j] = y[j]
    gravity_into(robot, chain_work, held[servo, :n], gravity)
    for j in range(n):
        u[j] += gravity[j]


@hot
def plant_step(robot, chain_work, integrator, blocked, q, dq, u_applied, dt):
    """The plant over step k: the ``block`` disturbance holds the arm (q̇ = 0, q kept),
    else one integrator step with the applied torque."""
    if blocked:
        for j in range(dq.shape[0]):
            dq[j] = 0.0
    else:
        integrate_into(robot, chain_work, integrator, q, dq, u_applied, dt, q, dq)
