"""A serial chain of revolute joints for the compiled loop: the Pinocchio robot's kinematic
tree packed into one float vector, and its dynamics and kinematics on it.

Pinocchio cannot be called from compiled code, so the fast path takes what Pinocchio parsed
from the URDF (each joint's placement in its parent, axis, inertia, damping and armature, and
the end-effector frame) once, in :func:`pack_chain`, and evaluates the textbook recursions on
it (Featherstone, *Rigid Body Dynamics Algorithms*, 2008; Pinocchio's conventions: spatial
vectors linear part first, each joint's quantities in its own frame):

- RNEA, τ = M(q) q̈ + C(q, q̇) q̇ + G(q) (+ armature q̈), :func:`chain_rnea_into`;
- M(q) column by column as RNEA(q, 0, e_j) without gravity, :func:`chain_mass_matrix_into`;
- q̈ = M⁻¹ (u − D q̇ − RNEA(q, q̇, 0)) by Cholesky, :func:`chain_forward_dynamics_into`;
- the end effector's position and its world-aligned translational Jacobian,
  :func:`chain_end_effector_into`.

Every one is checked against Pinocchio (``pin.rnea``, ``crba``, ``aba``, frame kinematics) at
random states in ``tests/test_fast_chain.py``. The vector also holds the chain's work space
(the recursions allocate nothing), so each trial uses its own copy (``kernels.own_robot``).

Layout of ``rp`` (``rp[0] = 1`` marks a chain; the planar arm is ``rp[0] = 0``):
header ``[1, n, gx, gy, gz, frame joint]``, then per joint (``JOINT`` floats) the placement
rotation (row-major) and translation, axis, mass, centre of mass, rotational inertia about
it (row-major), damping, armature; then the frame's rotation, translation; then work space.
"""

from __future__ import annotations

import math

import numpy as np

from ftaic.fast.jit import hot

CHAIN = 1.0
HEADER = 6
JOINT = 30  # R 9, p 3, axis 3, mass 1, com 3, inertia 9, damping 1, armature 1
FRAME = 12  # R 9, p 3
BODY = 42  # work per joint: R 9, p 3, w 3, v 3, alpha 3, a 3, f 3, n 3, oR 9, op 3
VECTORS = 16  # work vectors of length n


def pack_chain(robot) -> np.ndarray:  # noqa: ANN001 - a PinocchioRobot
    """The chain vector of a :class:`~ftaic.robots.pinocchio_robot.PinocchioRobot`, or a
    ``ValueError`` naming what the compiled path cannot run (a tree, a non-revolute joint)."""
    model = robot._model
    n = int(model.nv)
    parents = list(model.parents)
    if parents != [0] + list(range(n)):
        raise ValueError("the fast path runs serial chains (each joint's parent the previous)")
    if model.nq != n:
        raise ValueError("the fast path runs revolute joints (nq = nv)")
    axes = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0)}
    axes["JointModelRZ"] = (0.0, 0.0, 1.0)
    frame = model.frames[robot._frame]
    parent = int(frame.parentJoint if hasattr(frame, "parentJoint") else frame.parent)
    if parent < 1:
        raise ValueError("the fast path needs an end-effector frame on a moving joint")
    size = HEADER + JOINT * n + FRAME + BODY * n + 2 * n * n + VECTORS * n
    rp = np.zeros(size)
    rp[0], rp[1] = CHAIN, n
    rp[2:5] = np.asarray(model.gravity.linear, dtype=float)
    rp[5] = parent - 1
    for i in range(n):
        joint = model.joints[i + 1]
        name = joint.shortname()
        if name not in axes:
            raise ValueError(f"the fast path runs revolute joints about x, y or z (got {name})")
        place, inertia = model.jointPlacements[i + 1], model.inertias[i + 1]
        o = HEADER + JOINT * i
        rp[o : o + 9] = np.asarray(place.rotation).ravel()
        rp[o + 9 : o + 12] = np.asarray(place.translation)
        rp[o + 12 : o + 15] = axes[name]
        rp[o + 15] = inertia.mass
        rp[o + 16 : o + 19] = np.asarray(inertia.lever)
        rp[o + 19 : o + 28] = np.asarray(inertia.inertia).ravel()
        rp[o + 28] = model.damping[i]
        rp[o + 29] = model.armature[i]
    o = HEADER + JOINT * n
    rp[o : o + 9] = np.asarray(frame.placement.rotation).ravel()
    rp[o + 9 : o + 12] = np.asarray(frame.placement.translation)
    return rp


# -- offsets ------------------------------------------------------------------------------


@hot
def _joint(i):
    return HEADER + JOINT * i


@hot
def _body(n, i):
    return HEADER + JOINT * n + FRAME + BODY * i


@hot
def _matrices(n):
    return HEADER + JOINT * n + FRAME + BODY * n


@hot
def _vector(n, j):
    """Start of work vector j (of length n)."""
    return _matrices(n) + 2 * n * n + j * n


# -- 3-vector algebra on slices of rp ------------------------------------------------------


@hot
def _rot_t(rp, r, x, o):
    """rp[o:o+3] = Rᵀ x with R = rp[r:r+9] (row-major), x a 3-tuple."""
    for c in range(3):
        rp[o + c] = rp[r + c] * x[0] + rp[r + 3 + c] * x[1] + rp[r + 6 + c] * x[2]


@hot
def _rot(rp, r, x0, x1, x2):
    """R x with R = rp[r:r+9] (row-major)."""
    return (
        rp[r] * x0 + rp[r + 1] * x1 + rp[r + 2] * x2,
        rp[r + 3] * x0 + rp[r + 4] * x1 + rp[r + 5] * x2,
        rp[r + 6] * x0 + rp[r + 7] * x1 + rp[r + 8] * x2,
    )


@hot
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


# -- kinematics ---------------------------------------------------------------------------


@hot
def chain_placements(rp, q):
    """Each joint's pose in its parent at q: R_i = R_placement Rot(axis_i, q_i) (Rodrigues),
    p_i = p_placement, into the work space."""
    n = int(rp[1])
    for i in range(n):
        o, b = _joint(i), _body(n, i)
        ax, ay, az = rp[o + 12], rp[o + 13], rp[o + 14]
        s, c = math.sin(q[i]), math.cos(q[i])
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
                    acc += rp[o + 3 * r + k] * rot[3 * k + col]
                rp[b + 3 * r + col] = acc
        for c3 in range(3):
            rp[b + 9 + c3] = rp[o + 9 + c3]


@hot
def chain_end_effector_into(rp, q, want_jac, p, J):
    """The end-effector frame's origin in the world, p (3,), and if asked its Jacobian
    J[:, k] = z_k × (p − o_k) (world-aligned, the first ``J.shape[0]`` rows)."""
    n = int(rp[1])
    chain_placements(rp, q)
    for i in range(n):
        b = _body(n, i)
        if i == 0:
            for k in range(9):
                rp[b + 30 + k] = rp[b + k]
            for k in range(3):
                rp[b + 39 + k] = rp[b + 9 + k]
            continue
        a = _body(n, i - 1)
        for r in range(3):
            for col in range(3):
                acc = 0.0
                for k in range(3):
                    acc += rp[a + 30 + 3 * r + k] * rp[b + 3 * k + col]
                rp[b + 30 + 3 * r + col] = acc
        x0, x1, x2 = _rot(rp, a + 30, rp[b + 9], rp[b + 10], rp[b + 11])
        rp[b + 39] = rp[a + 39] + x0
        rp[b + 40] = rp[a + 40] + x1
        rp[b + 41] = rp[a + 41] + x2
    j = int(rp[5])
    b, f = _body(n, j), HEADER + JOINT * n
    x0, x1, x2 = _rot(rp, b + 30, rp[f + 9], rp[f + 10], rp[f + 11])
    p0, p1, p2 = rp[b + 39] + x0, rp[b + 40] + x1, rp[b + 41] + x2
    p[0], p[1], p[2] = p0, p1, p2
    if not want_jac:
        return
    rows = J.shape[0]
    for k in range(n):
        if k > j:
            for r in range(rows):
                J[r, k] = 0.0
            continue
        bk, ok = _body(n, k), _joint(k)
        z0, z1, z2 = _rot(rp, bk + 30, rp[ok + 12], rp[ok + 13], rp[ok + 14])
        c0, c1, c2 = _cross(z0, z1, z2, p0 - rp[bk + 39], p1 - rp[bk + 40], p2 - rp[bk + 41])
        col = (c0, c1, c2)
        for r in range(rows):
            J[r, k] = col[r]


# -- dynamics -----------------------------------------------------------------------------


@hot
def _rnea_placed(rp, dq, ddq, gravity, tau):
    """RNEA on the placements already in the work space (:func:`chain_placements`)."""
    n = int(rp[1])
    gx, gy, gz = (rp[2], rp[3], rp[4]) if gravity else (0.0, 0.0, 0.0)
    for i in range(n):
        o, b = _joint(i), _body(n, i)
        if i == 0:
            w, v, al, a = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (-gx, -gy, -gz)
        else:
            c = _body(n, i - 1)
            w = (rp[c + 12], rp[c + 13], rp[c + 14])
            v = (rp[c + 15], rp[c + 16], rp[c + 17])
            al = (rp[c + 18], rp[c + 19], rp[c + 20])
            a = (rp[c + 21], rp[c + 22], rp[c + 23])
        px, py, pz = rp[b + 9], rp[b + 10], rp[b + 11]
        ax, ay, az = rp[o + 12], rp[o + 13], rp[o + 14]
        # velocity: v_i = X_i v_parent + S q̇
        t0, t1, t2 = _cross(w[0], w[1], w[2], px, py, pz)
        _rot_t(rp, b, w, b + 12)
        _rot_t(rp, b, (v[0] + t0, v[1] + t1, v[2] + t2), b + 15)
        wp0, wp1, wp2 = rp[b + 12], rp[b + 13], rp[b + 14]  # R_iᵀ ω_parent
        rp[b + 12] += ax * dq[i]
        rp[b + 13] += ay * dq[i]
        rp[b + 14] += az * dq[i]
        # acceleration: a_i = X_i a_parent + S q̈ + v_i ×m S q̇
        t0, t1, t2 = _cross(al[0], al[1], al[2], px, py, pz)
        _rot_t(rp, b, al, b + 18)
        _rot_t(rp, b, (a[0] + t0, a[1] + t1, a[2] + t2), b + 21)
        s0, s1, s2 = ax * dq[i], ay * dq[i], az * dq[i]
        c0, c1, c2 = _cross(wp0, wp1, wp2, s0, s1, s2)
        rp[b + 18] += ax * ddq[i] + c0
        rp[b + 19] += ay * ddq[i] + c1
        rp[b + 20] += az * ddq[i] + c2
        c0, c1, c2 = _cross(rp[b + 15], rp[b + 16], rp[b + 17], s0, s1, s2)
        rp[b + 21] += c0
        rp[b + 22] += c1
        rp[b + 23] += c2
        # force: f_i = I a_i + v_i ×* I v_i, I v = [m (v − c × ω), I_c ω + c × lin]
        mass = rp[o + 15]
        cx, cy, cz = rp[o + 16], rp[o + 17], rp[o + 18]
        fi = (0.0, 0.0, 0.0)
        ni = (0.0, 0.0, 0.0)
        for which in range(2):
            lo = b + (21 if which == 0 else 15)
            ao = b + (18 if which == 0 else 12)
            l0, l1, l2 = rp[lo], rp[lo + 1], rp[lo + 2]
            o0, o1, o2 = rp[ao], rp[ao + 1], rp[ao + 2]
            k0, k1, k2 = _cross(cx, cy, cz, o0, o1, o2)
            h0, h1, h2 = mass * (l0 - k0), mass * (l1 - k1), mass * (l2 - k2)
            i0 = rp[o + 19] * o0 + rp[o + 20] * o1 + rp[o + 21] * o2
            i1 = rp[o + 22] * o0 + rp[o + 23] * o1 + rp[o + 24] * o2
            i2 = rp[o + 25] * o0 + rp[o + 26] * o1 + rp[o + 27] * o2
            e0, e1, e2 = _cross(cx, cy, cz, h0, h1, h2)
            g0, g1, g2 = i0 + e0, i1 + e1, i2 + e2
            if which == 0:
                fi, ni = (h0, h1, h2), (g0, g1, g2)
            else:  # v ×* (h, g) = (ω × h, v × h + ω × g)
                w0, w1, w2 = rp[b + 12], rp[b + 13], rp[b + 14]
                x0, x1, x2 = _cross(w0, w1, w2, h0, h1, h2)
                y0, y1, y2 = _cross(l0, l1, l2, h0, h1, h2)
                z0, z1, z2 = _cross(w0, w1, w2, g0, g1, g2)
                fi = (fi[0] + x0, fi[1] + x1, fi[2] + x2)
                ni = (ni[0] + y0 + z0, ni[1] + y1 + z1, ni[2] + y2 + z2)
        rp[b + 24], rp[b + 25], rp[b + 26] = fi
        rp[b + 27], rp[b + 28], rp[b + 29] = ni
    for i in range(n - 1, -1, -1):
        o, b = _joint(i), _body(n, i)
        tau[i] = rp[o + 12] * rp[b + 27] + rp[o + 13] * rp[b + 28] + rp[o + 14] * rp[b + 29]
        tau[i] += rp[o + 29] * ddq[i]
        if i > 0:  # f_parent += X_iᵀ f_i: (R f, R n + p × R f)
            c = _body(n, i - 1)
            f0, f1, f2 = _rot(rp, b, rp[b + 24], rp[b + 25], rp[b + 26])
            n0, n1, n2 = _rot(rp, b, rp[b + 27], rp[b + 28], rp[b + 29])
            x0, x1, x2 = _cross(rp[b + 9], rp[b + 10], rp[b + 11], f0, f1, f2)
            rp[c + 24] += f0
            rp[c + 25] += f1
            rp[c + 26] += f2
            rp[c + 27] += n0 + x0
            rp[c + 28] += n1 + x1
            rp[c + 29] += n2 + x2


@hot
def chain_rnea_into(rp, q, dq, ddq, gravity, tau):
    """τ = M(q) q̈ + C(q, q̇) q̇ + G(q) (G only if ``gravity``), Pinocchio's ``rnea``
    (with the armature on M's diagonal; the damping D q̇ is not included)."""
    chain_placements(rp, q)
    _rnea_placed(rp, dq, ddq, gravity, tau)


@hot
def chain_mass_matrix_into(rp, q, M):
    """M(q) (Pinocchio's ``crba`` with armature): column j is RNEA(q, 0, e_j) without gravity."""
    n = int(rp[1])
    zero, unit, col = _vector(n, 0), _vector(n, 1), _vector(n, 2)
    chain_placements(rp, q)
    for j in range(n):
        rp[zero + j] = 0.0
    for j in range(n):
        for k in range(n):
            rp[unit + k] = 1.0 if k == j else 0.0
        _rnea_placed(rp, rp[zero : zero + n], rp[unit : unit + n], False, rp[col : col + n])
        for k in range(n):
            M[k, j] = rp[col + k]


@hot
def chain_forward_dynamics_into(rp, q, dq, u, ddq):
    """q̈ = M(q)⁻¹ (u − D q̇ − (C(q, q̇) q̇ + G(q))) by Cholesky (PinocchioRobot.forward_dynamics,
    which runs ABA on u − D q̇)."""
    n = int(rp[1])
    mo = _matrices(n)
    M = rp[mo : mo + n * n].reshape((n, n))
    L = rp[mo + n * n : mo + 2 * n * n].reshape((n, n))
    zero, nle, b = _vector(n, 0), _vector(n, 3), _vector(n, 4)
    chain_mass_matrix_into(rp, q, M)
    for j in range(n):
        rp[zero + j] = 0.0
    _rnea_placed(rp, dq, rp[zero : zero + n], True, rp[nle : nle + n])
    for i in range(n):
        rp[b + i] = u[i] - rp[_joint(i) + 28] * dq[i] - rp[nle + i]
    for i in range(n):  # Cholesky M = L Lᵀ
        for j in range(i + 1):
            acc = M[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = math.sqrt(acc) if i == j else acc / L[j, j]
    for i in range(n):  # L y = b
        acc = rp[b + i]
        for k in range(i):
            acc -= L[i, k] * ddq[k]
        ddq[i] = acc / L[i, i]
    for i in range(n - 1, -1, -1):  # Lᵀ x = y
        acc = ddq[i]
        for k in range(i + 1, n):
            acc -= L[k, i] * ddq[k]
        ddq[i] = acc / L[i, i]


@hot
def chain_gravity_into(rp, q, tau):
    """G(q) = RNEA(q, 0, 0)."""
    n = int(rp[1])
    zero = _vector(n, 0)
    for j in range(n):
        rp[zero + j] = 0.0
    z = rp[zero : zero + n]
    chain_rnea_into(rp, q, z, z, True, tau)


@hot
def chain_integrate_into(code, rp, q, dq, u, dt, q_out, dq_out):
    """euler (0), semi_implicit (1), rk4 (2) of robots.integrators for the chain;
    q_out/dq_out may be q/dq."""
    n = int(rp[1])
    a = rp[_vector(n, 5) : _vector(n, 5) + n]
    if code == 0 or code == 1:
        chain_forward_dynamics_into(rp, q, dq, u, a)
        for i in range(n):
            v = dq[i]
            nv = v + dt * a[i]
            q_out[i] = q[i] + dt * (v if code == 0 else nv)
            dq_out[i] = nv
        return
    h = 0.5 * dt
    k1v = rp[_vector(n, 6) : _vector(n, 6) + n]
    k2v = rp[_vector(n, 7) : _vector(n, 7) + n]
    k3v = rp[_vector(n, 8) : _vector(n, 8) + n]
    k4v = rp[_vector(n, 9) : _vector(n, 9) + n]
    k2q = rp[_vector(n, 10) : _vector(n, 10) + n]
    k3q = rp[_vector(n, 11) : _vector(n, 11) + n]
    k4q = rp[_vector(n, 12) : _vector(n, 12) + n]
    qs = rp[_vector(n, 13) : _vector(n, 13) + n]
    chain_forward_dynamics_into(rp, q, dq, u, k1v)
    for i in range(n):
        k2q[i] = dq[i] + h * k1v[i]
        qs[i] = q[i] + h * dq[i]
    chain_forward_dynamics_into(rp, qs, k2q, u, k2v)
    for i in range(n):
        k3q[i] = dq[i] + h * k2v[i]
        qs[i] = q[i] + h * k2q[i]
    chain_forward_dynamics_into(rp, qs, k3q, u, k3v)
    for i in range(n):
        k4q[i] = dq[i] + dt * k3v[i]
        qs[i] = q[i] + dt * k3q[i]
    chain_forward_dynamics_into(rp, qs, k4q, u, k4v)
    w = dt / 6.0
    for i in range(n):
        q_out[i] = q[i] + w * (dq[i] + 2 * k2q[i] + 2 * k3q[i] + k4q[i])
        dq_out[i] = dq[i] + w * (k1v[i] + 2 * k2v[i] + 2 * k3v[i] + k4v[i])


@hot
def chain_work_offset(rp, j):
    """Where work vector j (length n) starts; 14 and 15 are free for callers."""
    return _vector(int(rp[1]), j)


@hot
def repeat_forward_dynamics(rp, q, dq, u, ddq, count):
    """``count`` calls of :func:`chain_forward_dynamics_into` (the benchmark's per-call cost
    inside compiled code, without Python's call overhead)."""
    for _ in range(count):
        chain_forward_dynamics_into(rp, q, dq, u, ddq)
