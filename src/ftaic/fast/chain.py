"""A serial chain of revolute joints for the compiled loop: what Pinocchio parsed from the
URDF, packed once into a :class:`~ftaic.fast.layouts.Chain`, and the textbook recursions on it.

Pinocchio cannot be called from compiled code, so :func:`pack_chain` takes each joint's
placement in its parent, axis, inertia, damping and armature, and the end-effector frame,
and these functions evaluate (Featherstone, *Rigid Body Dynamics Algorithms*, 2008;
Pinocchio's conventions: spatial vectors linear part first, each joint's quantities in its
own frame):

- RNEA, τ = M(q) q̈ + C(q, q̇) q̇ + G(q) (+ armature q̈), :func:`chain_rnea_into`;
- M(q) column by column as RNEA(q, 0, e_j) without gravity, :func:`chain_mass_matrix_into`;
- q̈ by the articulated-body algorithm (:mod:`ftaic.fast.aba`, O(n)),
  :func:`chain_forward_dynamics_into`; the previous M⁻¹ (u − D q̇ − RNEA(q, q̇, 0)) by
  Cholesky, :func:`chain_forward_dynamics_crba_into`, kept as its twin;
- the end effector's position and its world-aligned translational Jacobian,
  :func:`chain_end_effector_into`.

Every one is checked against Pinocchio (``pin.rnea``, ``crba``, ``aba``, frame kinematics) at
random states in ``tests/test_panda.py`` (``test_compiled_chain_equals_pinocchio``). The
recursions write into a trial's own :class:`~ftaic.fast.workspace.ChainWork`.
"""

from __future__ import annotations

import math

import numpy as np

from ftaic.fast.aba import aba_placed
from ftaic.fast.layouts import JOINT, Chain
from ftaic.jit import hot

#: rows of ChainWork.vectors (length-n work vectors)
ZEROS, UNIT, COLUMN, NLE, RHS, DDQ, K1V, K2V, K3V, K4V, K2Q, K3Q, K4Q, Q_STAGE = range(14)
VECTORS = 14


def pack_chain(robot) -> Chain:  # noqa: ANN001 - a PinocchioRobot
    """The chain of a :class:`~ftaic.robots.pinocchio_robot.PinocchioRobot`, or a
    ``ValueError`` naming what the compiled path cannot run (a tree, a non-revolute joint)."""
    model = robot.pinocchio_model
    n = int(model.nv)
    if list(model.parents) != [0] + list(range(n)):
        raise ValueError("the fast path runs serial chains (each joint's parent the previous)")
    if model.nq != n:
        raise ValueError("the fast path runs revolute joints (nq = nv)")
    axes = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0)}
    axes["JointModelRZ"] = (0.0, 0.0, 1.0)
    frame = model.frames[robot.frame_id]
    parent = int(frame.parentJoint if hasattr(frame, "parentJoint") else frame.parent)
    if parent < 1:
        raise ValueError("the fast path needs an end-effector frame on a moving joint")
    names = [model.joints[i + 1].shortname() for i in range(n)]
    for name in names:
        if name not in axes:
            raise ValueError(f"the fast path runs revolute joints about x, y or z (got {name})")
    joints = np.zeros(n, dtype=JOINT)
    for i, name in enumerate(names):
        place, body = model.jointPlacements[i + 1], model.inertias[i + 1]
        joints[i] = (np.asarray(place.rotation), np.asarray(place.translation), axes[name],
                     body.mass, np.asarray(body.lever), np.asarray(body.inertia),
                     np.asarray(body.matrix()), model.damping[i], model.armature[i])  # fmt: skip
    return Chain(
        n=n,
        frame_joint=parent - 1,
        gravity=np.asarray(model.gravity.linear, dtype=float).copy(),
        joints=joints,
        frame_rotation=np.asarray(frame.placement.rotation, dtype=float).copy(),
        frame_translation=np.asarray(frame.placement.translation, dtype=float).copy(),
    )


# -- 3-vector algebra ---------------------------------------------------------------------


@hot
def _rot_t_into(R, x0, x1, x2, out):
    """out = Rᵀ x for a 3 × 3 R."""
    for c in range(3):
        out[c] = R[0, c] * x0 + R[1, c] * x1 + R[2, c] * x2


@hot
def _rot(R, x0, x1, x2):
    """R x for a 3 × 3 R."""
    return (
        R[0, 0] * x0 + R[0, 1] * x1 + R[0, 2] * x2,
        R[1, 0] * x0 + R[1, 1] * x1 + R[1, 2] * x2,
        R[2, 0] * x0 + R[2, 1] * x1 + R[2, 2] * x2,
    )


@hot
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


# -- kinematics ---------------------------------------------------------------------------


@hot
def _place_joint(J, B, qi):
    """Joint i's pose in its parent at q_i: R_i = R_placement Rot(axis_i, q_i) (Rodrigues),
    p_i = p_placement, into the body record B."""
    ax, ay, az = J.axis[0], J.axis[1], J.axis[2]
    s, c = math.sin(qi), math.cos(qi)
    t = 1.0 - c
    rot = (
        c + t * ax * ax,
        t * ax * ay - s * az,
        t * ax * az + s * ay,
        t * ay * ax + s * az,
        c + t * ay * ay,
        t * ay * az - s * ax,
        t * az * ax - s * ay,
        t * az * ay + s * ax,
        c + t * az * az,
    )
    for r in range(3):
        for col in range(3):
            acc = 0.0
            for k in range(3):
                acc += J.rotation[r, k] * rot[3 * k + col]
            B.R[r, col] = acc
    for c3 in range(3):
        B.p[c3] = J.translation[c3]


@hot
def chain_placements(chain, work, q):
    """Each joint's pose in its parent at q, into the bodies' R and p."""
    for i in range(chain.n):
        _place_joint(chain.joints[i], work.bodies[i], q[i])


@hot
def _compose_pose(A, B):
    """Body B's frame in the world from its parent A's: oR = A.oR R, op = A.op + A.oR p."""
    for r in range(3):
        for col in range(3):
            acc = 0.0
            for k in range(3):
                acc += A.oR[r, k] * B.R[k, col]
            B.oR[r, col] = acc
    x0, x1, x2 = _rot(A.oR, B.p[0], B.p[1], B.p[2])
    B.op[0] = A.op[0] + x0
    B.op[1] = A.op[1] + x1
    B.op[2] = A.op[2] + x2


@hot
def _world_poses(chain, work):
    """Each joint's frame in the world (the bodies' oR, op) from the placements."""
    B = work.bodies[0]
    for r in range(3):
        for col in range(3):
            B.oR[r, col] = B.R[r, col]
        B.op[r] = B.p[r]
    for i in range(1, chain.n):
        _compose_pose(work.bodies[i - 1], work.bodies[i])


@hot
def chain_end_effector_into(chain, work, q, want_jac, p, J):
    """The end-effector frame's origin in the world, p (3,), and if asked its Jacobian
    J[:, k] = z_k × (p − o_k) (world-aligned, the first ``J.shape[0]`` rows)."""
    chain_placements(chain, work, q)
    _world_poses(chain, work)
    j = chain.frame_joint
    F, f = work.bodies[j], chain.frame_translation
    x0, x1, x2 = _rot(F.oR, f[0], f[1], f[2])
    p0, p1, p2 = F.op[0] + x0, F.op[1] + x1, F.op[2] + x2
    p[0], p[1], p[2] = p0, p1, p2
    if not want_jac:
        return
    rows = J.shape[0]
    for k in range(chain.n):
        if k > j:
            for r in range(rows):
                J[r, k] = 0.0
            continue
        ax, B = chain.joints[k].axis, work.bodies[k]
        z0, z1, z2 = _rot(B.oR, ax[0], ax[1], ax[2])
        col = _cross(z0, z1, z2, p0 - B.op[0], p1 - B.op[1], p2 - B.op[2])
        for r in range(rows):
            J[r, k] = col[r]


# -- dynamics -----------------------------------------------------------------------------


@hot
def _forward_pass_joint(J, B, w, v, al, a, dqi, ddqi):
    """Joint i's velocity v_i = X_i v_parent + S q̇ and acceleration a_i = X_i a_parent +
    S q̈ + v_i ×m S q̇ (the body's w/v angular/linear velocity, alpha/acc acceleration), from
    the parent's motion (w, v, al, a)."""
    px, py, pz = B.p[0], B.p[1], B.p[2]
    ax, ay, az = J.axis[0], J.axis[1], J.axis[2]
    t0, t1, t2 = _cross(w[0], w[1], w[2], px, py, pz)
    _rot_t_into(B.R, w[0], w[1], w[2], B.w)
    _rot_t_into(B.R, v[0] + t0, v[1] + t1, v[2] + t2, B.v)
    wp0, wp1, wp2 = B.w[0], B.w[1], B.w[2]  # R_iᵀ ω_parent
    B.w[0] += ax * dqi
    B.w[1] += ay * dqi
    B.w[2] += az * dqi
    t0, t1, t2 = _cross(al[0], al[1], al[2], px, py, pz)
    _rot_t_into(B.R, al[0], al[1], al[2], B.alpha)
    _rot_t_into(B.R, a[0] + t0, a[1] + t1, a[2] + t2, B.acc)
    s0, s1, s2 = ax * dqi, ay * dqi, az * dqi
    c0, c1, c2 = _cross(wp0, wp1, wp2, s0, s1, s2)
    B.alpha[0] += ax * ddqi + c0
    B.alpha[1] += ay * ddqi + c1
    B.alpha[2] += az * ddqi + c2
    c0, c1, c2 = _cross(B.v[0], B.v[1], B.v[2], s0, s1, s2)
    B.acc[0] += c0
    B.acc[1] += c1
    B.acc[2] += c2


@hot
def _motion(B):
    """A body's spatial velocity and acceleration as 3-tuples (w, v, alpha, acc)."""
    return (
        (B.w[0], B.w[1], B.w[2]),
        (B.v[0], B.v[1], B.v[2]),
        (B.alpha[0], B.alpha[1], B.alpha[2]),
        (B.acc[0], B.acc[1], B.acc[2]),
    )


@hot
def _body_force_joint(J, B):
    """f_i = I a_i + v_i ×* I v_i with I v = [m (v − c × ω), I_c ω + c × lin]."""
    mass, In = J.mass, J.inertia
    cx, cy, cz = J.com[0], J.com[1], J.com[2]
    fi = (0.0, 0.0, 0.0)
    ni = (0.0, 0.0, 0.0)
    for which in range(2):
        lin = B.acc if which == 0 else B.v
        ang = B.alpha if which == 0 else B.w
        l0, l1, l2 = lin[0], lin[1], lin[2]
        o0, o1, o2 = ang[0], ang[1], ang[2]
        k0, k1, k2 = _cross(cx, cy, cz, o0, o1, o2)
        h0, h1, h2 = mass * (l0 - k0), mass * (l1 - k1), mass * (l2 - k2)
        i0 = In[0, 0] * o0 + In[0, 1] * o1 + In[0, 2] * o2
        i1 = In[1, 0] * o0 + In[1, 1] * o1 + In[1, 2] * o2
        i2 = In[2, 0] * o0 + In[2, 1] * o1 + In[2, 2] * o2
        e0, e1, e2 = _cross(cx, cy, cz, h0, h1, h2)
        g0, g1, g2 = i0 + e0, i1 + e1, i2 + e2
        if which == 0:
            fi, ni = (h0, h1, h2), (g0, g1, g2)
        else:  # v ×* (h, g) = (ω × h, v × h + ω × g)
            w0, w1, w2 = B.w[0], B.w[1], B.w[2]
            x0, x1, x2 = _cross(w0, w1, w2, h0, h1, h2)
            y0, y1, y2 = _cross(l0, l1, l2, h0, h1, h2)
            z0, z1, z2 = _cross(w0, w1, w2, g0, g1, g2)
            fi = (fi[0] + x0, fi[1] + x1, fi[2] + x2)
            ni = (ni[0] + y0 + z0, ni[1] + y1 + z1, ni[2] + y2 + z2)
    B.force[0], B.force[1], B.force[2] = fi
    B.torque[0], B.torque[1], B.torque[2] = ni


@hot
def _joint_torque(J, B, ddqi):
    """τ_i = Sᵀ f_i (+ armature q̈_i)."""
    nt = B.torque
    return J.axis[0] * nt[0] + J.axis[1] * nt[1] + J.axis[2] * nt[2] + J.armature * ddqi


@hot
def _force_to_parent(B, P):
    """f_parent += X_iᵀ f_i: (R f, R n + p × R f)."""
    f0, f1, f2 = _rot(B.R, B.force[0], B.force[1], B.force[2])
    n0, n1, n2 = _rot(B.R, B.torque[0], B.torque[1], B.torque[2])
    x0, x1, x2 = _cross(B.p[0], B.p[1], B.p[2], f0, f1, f2)
    P.force[0] += f0
    P.force[1] += f1
    P.force[2] += f2
    P.torque[0] += n0 + x0
    P.torque[1] += n1 + x1
    P.torque[2] += n2 + x2


@hot
def _rnea_placed(chain, work, dq, ddq, gravity, tau):
    """RNEA on the placements already in the work space (:func:`chain_placements`): the
    forward pass (base at rest, accelerating at −g if ``gravity``), then the backward pass."""
    g = chain.gravity
    zero = (0.0, 0.0, 0.0)
    base = (-g[0], -g[1], -g[2]) if gravity else zero
    w, v, al, a = zero, zero, zero, base
    for i in range(chain.n):
        J, B = chain.joints[i], work.bodies[i]
        _forward_pass_joint(J, B, w, v, al, a, dq[i], ddq[i])
        _body_force_joint(J, B)
        w, v, al, a = _motion(B)
    for i in range(chain.n - 1, -1, -1):
        J, B = chain.joints[i], work.bodies[i]
        tau[i] = _joint_torque(J, B, ddq[i])
        if i > 0:
            _force_to_parent(B, work.bodies[i - 1])


@hot
def chain_rnea_into(chain, work, q, dq, ddq, gravity, tau):
    """τ = M(q) q̈ + C(q, q̇) q̇ + G(q) (G only if ``gravity``), Pinocchio's ``rnea``
    (with the armature on M's diagonal; the damping D q̇ is not included)."""
    chain_placements(chain, work, q)
    _rnea_placed(chain, work, dq, ddq, gravity, tau)


@hot
def chain_mass_matrix_into(chain, work, q, M):
    """M(q) (Pinocchio's ``crba`` with armature): column j is RNEA(q, 0, e_j) without gravity."""
    n, vec = chain.n, work.vectors
    chain_placements(chain, work, q)
    for j in range(n):
        vec[ZEROS, j] = 0.0
    for j in range(n):
        for k in range(n):
            vec[UNIT, k] = 1.0 if k == j else 0.0
        _rnea_placed(chain, work, vec[ZEROS], vec[UNIT], False, vec[COLUMN])
        for k in range(n):
            M[k, j] = vec[COLUMN, k]


@hot
def _cholesky_solve_into(M, L, b, x):
    """x = M⁻¹ b by Cholesky M = L Lᵀ (L written), then L y = b and Lᵀ x = y."""
    n = M.shape[0]
    for i in range(n):
        for j in range(i + 1):
            acc = M[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = math.sqrt(acc) if i == j else acc / L[j, j]
    for i in range(n):
        acc = b[i]
        for k in range(i):
            acc -= L[i, k] * x[k]
        x[i] = acc / L[i, i]
    for i in range(n - 1, -1, -1):
        acc = x[i]
        for k in range(i + 1, n):
            acc -= L[k, i] * x[k]
        x[i] = acc / L[i, i]


@hot
def chain_forward_dynamics_into(chain, work, q, dq, u, ddq):
    """q̈ = M(q)⁻¹ (u − D q̇ − (C(q, q̇) q̇ + G(q))) by the articulated-body algorithm on
    τ = u − D q̇ (:mod:`ftaic.fast.aba`; PinocchioRobot.forward_dynamics, ``pin.aba``)."""
    vec = work.vectors
    chain_placements(chain, work, q)
    for i in range(chain.n):
        vec[RHS, i] = u[i] - chain.joints[i].damping * dq[i]
    aba_placed(chain, work, dq, vec[RHS], ddq)


@hot
def chain_forward_dynamics_crba_into(chain, work, q, dq, u, ddq):
    """The previous :func:`chain_forward_dynamics_into`, kept as its compiled twin and the
    benchmark's baseline: q̈ = M(q)⁻¹ (u − D q̇ − (C(q, q̇) q̇ + G(q))) with M from n RNEA
    passes, solved by Cholesky."""
    n, vec = chain.n, work.vectors
    chain_mass_matrix_into(chain, work, q, work.M)
    for j in range(n):
        vec[ZEROS, j] = 0.0
    _rnea_placed(chain, work, dq, vec[ZEROS], True, vec[NLE])
    for i in range(n):
        vec[RHS, i] = u[i] - chain.joints[i].damping * dq[i] - vec[NLE, i]
    _cholesky_solve_into(work.M, work.L, vec[RHS], ddq)


@hot
def chain_gravity_into(chain, work, q, tau):
    """G(q) = RNEA(q, 0, 0)."""
    vec = work.vectors
    for j in range(chain.n):
        vec[ZEROS, j] = 0.0
    chain_rnea_into(chain, work, q, vec[ZEROS], vec[ZEROS], True, tau)


@hot
def chain_integrate_into(chain, work, code, q, dq, u, dt, q_out, dq_out):
    """euler (0), semi_implicit (1), rk4 (2) of robots.integrators for the chain;
    q_out/dq_out may be q/dq."""
    n, vec = chain.n, work.vectors
    if code == 0 or code == 1:
        a = vec[DDQ]
        chain_forward_dynamics_into(chain, work, q, dq, u, a)
        for i in range(n):
            v = dq[i]
            nv = v + dt * a[i]
            q_out[i] = q[i] + dt * (v if code == 0 else nv)
            dq_out[i] = nv
        return
    h = 0.5 * dt
    k1v, k2v, k3v, k4v = vec[K1V], vec[K2V], vec[K3V], vec[K4V]
    k2q, k3q, k4q, qs = vec[K2Q], vec[K3Q], vec[K4Q], vec[Q_STAGE]
    chain_forward_dynamics_into(chain, work, q, dq, u, k1v)
    for i in range(n):
        k2q[i] = dq[i] + h * k1v[i]
        qs[i] = q[i] + h * dq[i]
    chain_forward_dynamics_into(chain, work, qs, k2q, u, k2v)
    for i in range(n):
        k3q[i] = dq[i] + h * k2v[i]
        qs[i] = q[i] + h * k2q[i]
    chain_forward_dynamics_into(chain, work, qs, k3q, u, k3v)
    for i in range(n):
        k4q[i] = dq[i] + dt * k3v[i]
        qs[i] = q[i] + dt * k3q[i]
    chain_forward_dynamics_into(chain, work, qs, k4q, u, k4v)
    w = dt / 6.0
    for i in range(n):
        q_out[i] = q[i] + w * (dq[i] + 2 * k2q[i] + 2 * k3q[i] + k4q[i])
        dq_out[i] = dq[i] + w * (k1v[i] + 2 * k2v[i] + 2 * k3v[i] + k4v[i])


@hot
def repeat_forward_dynamics(chain, work, q, dq, u, ddq, count, crba):
    """``count`` calls of :func:`chain_forward_dynamics_into` (``crba``: of the previous
    :func:`chain_forward_dynamics_crba_into`): the benchmark's per-call cost inside compiled
    code, without Python's call overhead."""
    for _ in range(count):
        if crba:
            chain_forward_dynamics_crba_into(chain, work, q, dq, u, ddq)
        else:
            chain_forward_dynamics_into(chain, work, q, dq, u, ddq)
