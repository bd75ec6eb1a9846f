r"""The articulated-body algorithm (ABA) for the compiled chain: q̈ from (q, q̇, τ) in O(n).

Featherstone, *Rigid Body Dynamics Algorithms* (2008), Table 7.1, for a serial chain of
revolute joints, in Pinocchio's conventions (spatial vectors linear part first, each body's
quantities in its joint's frame; S_i = [0; a_i] for the joint axis a_i):

1. outwards: :math:`v_i = X_i v_{i-1} + S_i\dot q_i`, :math:`c_i = v_i \times S_i \dot q_i`,
   :math:`I^A_i = I_i`, :math:`p^A_i = v_i \times^* I_i v_i`;
2. inwards: :math:`U_i = I^A_i S_i`, :math:`D_i = S_i^\top U_i + \text{armature}_i`,
   :math:`u_i = \tau_i - S_i^\top p^A_i`, and into the parent
   :math:`I^A_{i-1} \mathrel{+}= X_i^\top (I^A_i - U_i U_i^\top / D_i) X_i`,
   :math:`p^A_{i-1} \mathrel{+}= X_i^\top (p^A_i + I^a_i c_i + U_i u_i / D_i)`;
3. outwards: :math:`a'_i = X_i a_{i-1} + c_i` (:math:`a_0 = -g`),
   :math:`\ddot q_i = (u_i - U_i^\top a'_i) / D_i`, :math:`a_i = a'_i + S_i \ddot q_i`.

X_i maps a motion from the parent's frame to joint i's: with joint i's pose (R, p) in its
parent, :math:`X_i = [[R^\top, -R^\top [p]_\times], [0, R^\top]]`; its transpose maps a force
back. Both are applied from R and p (never as 6 × 6 matrices), and Xᵀ I X block by block.
The bodies' spatial inertias are Pinocchio's (``Inertia.matrix()``, packed once). The joints' placements at q come from :func:`ftaic.fast.chain.chain_placements`.
Checked against ``pin.aba`` and against the previous M⁻¹ by Cholesky (CRBA from n RNEA
passes) in ``tests/test_panda.py``.
"""

from __future__ import annotations

from ftaic.jit import hot

#: rows of a body's ``spatial`` field (its 6-vectors; ftaic.fast.workspace.BODY)
VELOCITY, BIAS_ACC, BIAS_FORCE, U_VEC, ACCELERATION = range(5)
SPATIAL_ROWS = 5


@hot
def motion_to_child_into(B, m, out):
    """out = X_i m: a motion from the parent's frame into joint i's (pose B.R, B.p):
    [Rᵀ (m_lin − p × m_ang), Rᵀ m_ang]."""
    R, p = B.R, B.p
    w0, w1, w2 = m[3], m[4], m[5]
    l0 = m[0] - (p[1] * w2 - p[2] * w1)
    l1 = m[1] - (p[2] * w0 - p[0] * w2)
    l2 = m[2] - (p[0] * w1 - p[1] * w0)
    for c in range(3):
        out[c] = R[0, c] * l0 + R[1, c] * l1 + R[2, c] * l2
        out[3 + c] = R[0, c] * w0 + R[1, c] * w1 + R[2, c] * w2


@hot
def add_force_to_parent(B, f, dst):
    """dst += X_iᵀ f: a force from joint i's frame into its parent's (pose B.R, B.p):
    [R f_lin, R f_ang + p × R f_lin]."""
    R, p = B.R, B.p
    l0 = R[0, 0] * f[0] + R[0, 1] * f[1] + R[0, 2] * f[2]
    l1 = R[1, 0] * f[0] + R[1, 1] * f[1] + R[1, 2] * f[2]
    l2 = R[2, 0] * f[0] + R[2, 1] * f[1] + R[2, 2] * f[2]
    dst[0] += l0
    dst[1] += l1
    dst[2] += l2
    for r in range(3):
        dst[3 + r] += R[r, 0] * f[3] + R[r, 1] * f[4] + R[r, 2] * f[5]
    dst[3] += p[1] * l2 - p[2] * l1
    dst[4] += p[2] * l0 - p[0] * l2
    dst[5] += p[0] * l1 - p[1] * l0


@hot
def _rotate_block(R, inertia, r0, c0, out):
    """out = R M Rᵀ for the 3 × 3 block M = inertia[r0:r0+3, c0:c0+3]."""
    for r in range(3):
        t0 = t1 = t2 = 0.0
        for k in range(3):
            t0 += R[r, k] * inertia[r0 + k, c0]
            t1 += R[r, k] * inertia[r0 + k, c0 + 1]
            t2 += R[r, k] * inertia[r0 + k, c0 + 2]
        for c in range(3):
            out[r, c] = t0 * R[c, 0] + t1 * R[c, 1] + t2 * R[c, 2]


@hot
def _skew_product_into(p, M, out):
    """out = [p]× M (each column p × M[:, c])."""
    for c in range(3):
        m0, m1, m2 = M[0, c], M[1, c], M[2, c]
        out[0, c] = p[1] * m2 - p[2] * m1
        out[1, c] = p[2] * m0 - p[0] * m2
        out[2, c] = p[0] * m1 - p[1] * m0


@hot
def add_inertia_to_parent(B, inertia, scratch, dst):
    """dst += X_iᵀ I X_i: an articulated inertia [[A, B], [Bᵀ, C]] from joint i's frame into
    its parent's. Rotated: A' = R A Rᵀ, B' = R B Rᵀ, C' = R C Rᵀ; moved by p (P = [p]×,
    Pᵀ = −P, so A' P = −(P A')ᵀ and B'ᵀ P = −(P B')ᵀ):
    [[A', B' − A' P], [(B' − A' P)ᵀ, C' + P B' + (P B')ᵀ − P A' P]]."""
    R, p = B.R, B.p
    A, Bp, C, PA, PB, PAP = scratch[0], scratch[1], scratch[2], scratch[3], scratch[4], scratch[5]
    _rotate_block(R, inertia, 0, 0, A)
    _rotate_block(R, inertia, 0, 3, Bp)
    _rotate_block(R, inertia, 3, 3, C)
    _skew_product_into(p, A, PA)
    _skew_product_into(p, Bp, PB)
    for r in range(3):  # A P = −(P A)ᵀ, kept in A (A' is added first)
        for c in range(3):
            dst[r, c] += A[r, c]
    for r in range(3):
        for c in range(3):
            A[r, c] = -PA[c, r]
    _skew_product_into(p, A, PAP)  # P (A' P)
    for r in range(3):
        for c in range(3):
            b2 = Bp[r, c] + PA[c, r]
            dst[r, 3 + c] += b2
            dst[3 + c, r] += b2
            dst[3 + r, 3 + c] += C[r, c] + PB[r, c] + PB[c, r] - PAP[r, c]


@hot
def _motion_cross_axis(v, a, rate, out):
    """out = v ×m (S q̇) with S q̇ = [0; a q̇]: [v_lin × a q̇, v_ang × a q̇]."""
    s0, s1, s2 = a[0] * rate, a[1] * rate, a[2] * rate
    for h in range(2):
        o = 3 * h
        out[o] = v[o + 1] * s2 - v[o + 2] * s1
        out[o + 1] = v[o + 2] * s0 - v[o] * s2
        out[o + 2] = v[o] * s1 - v[o + 1] * s0


@hot
def _velocity_product_force(inertia, v, force):
    """force = v ×* (I v) with h = I v: [v_ang × h_lin, v_lin × h_lin + v_ang × h_ang]."""
    h0 = h1 = h2 = h3 = h4 = h5 = 0.0
    for k in range(6):
        h0 += inertia[0, k] * v[k]
        h1 += inertia[1, k] * v[k]
        h2 += inertia[2, k] * v[k]
        h3 += inertia[3, k] * v[k]
        h4 += inertia[4, k] * v[k]
        h5 += inertia[5, k] * v[k]
    l0, l1, l2, w0, w1, w2 = v[0], v[1], v[2], v[3], v[4], v[5]
    force[0] = w1 * h2 - w2 * h1
    force[1] = w2 * h0 - w0 * h2
    force[2] = w0 * h1 - w1 * h0
    force[3] = l1 * h2 - l2 * h1 + w1 * h5 - w2 * h4
    force[4] = l2 * h0 - l0 * h2 + w2 * h3 - w0 * h5
    force[5] = l0 * h1 - l1 * h0 + w0 * h4 - w1 * h3


@hot
def aba_velocities(chain, work, dq):
    """Pass 1: v_i, c_i, I^A_i = I_i and p^A_i = v_i ×* I_i v_i, base to tip."""
    for i in range(chain.n):
        J, B = chain.joints[i], work.bodies[i]
        v = B.spatial[VELOCITY]
        if i == 0:
            for r in range(6):
                v[r] = 0.0
        else:
            motion_to_child_into(B, work.bodies[i - 1].spatial[VELOCITY], v)
        for r in range(3):
            v[3 + r] += J.axis[r] * dq[i]
        _motion_cross_axis(v, J.axis, dq[i], B.spatial[BIAS_ACC])
        for r in range(6):
            for c in range(6):
                B.IA[r, c] = J.spatial_inertia[r, c]
        _velocity_product_force(B.IA, v, B.spatial[BIAS_FORCE])


@hot
def aba_articulated_inertias(chain, work, tau):
    """Pass 2: U_i, D_i, u_i, and each body's articulated inertia and bias force handed to
    its parent, tip to base."""
    for i in range(chain.n - 1, -1, -1):
        J, B = chain.joints[i], work.bodies[i]
        IA, U, pa, a = B.IA, B.spatial[U_VEC], B.spatial[BIAS_FORCE], J.axis
        for r in range(6):
            U[r] = IA[r, 3] * a[0] + IA[r, 4] * a[1] + IA[r, 5] * a[2]
        D = a[0] * U[3] + a[1] * U[4] + a[2] * U[5] + J.armature
        u = tau[i] - (a[0] * pa[3] + a[1] * pa[4] + a[2] * pa[5])
        B.D, B.u = D, u
        if i == 0:
            continue
        inv_d = 1.0 / D  # one division: 36 of them took a quarter of the pass
        for r in range(6):  # I^a = I^A − U Uᵀ / D, in place (pass 3 needs only U, D, u)
            ur = U[r] * inv_d
            for c in range(6):
                IA[r, c] -= ur * U[c]
        c_i = B.spatial[BIAS_ACC]
        for r in range(6):  # p^a = p^A + I^a c + U u / D
            acc = pa[r] + U[r] * (u * inv_d)
            for k in range(6):
                acc += IA[r, k] * c_i[k]
            pa[r] = acc
        P = work.bodies[i - 1]
        add_inertia_to_parent(B, IA, B.scratch, P.IA)
        add_force_to_parent(B, pa, P.spatial[BIAS_FORCE])


@hot
def _base_acceleration_into(B, g, out):
    """X_1 a_0 with the base accelerating at a_0 = [−g; 0]: [−Rᵀ g, 0] (no rotation rate)."""
    R = B.R
    for c in range(3):
        out[c] = -(R[0, c] * g[0] + R[1, c] * g[1] + R[2, c] * g[2])
        out[3 + c] = 0.0


@hot
def aba_accelerations(chain, work, ddq):
    """Pass 3: a'_i = X_i a_{i−1} + c_i (a_0 = −g), q̈_i and a_i, base to tip."""
    for i in range(chain.n):
        J, B = chain.joints[i], work.bodies[i]
        acc = B.spatial[ACCELERATION]
        if i == 0:
            _base_acceleration_into(B, chain.gravity, acc)
        else:
            motion_to_child_into(B, work.bodies[i - 1].spatial[ACCELERATION], acc)
        U, c_i = B.spatial[U_VEC], B.spatial[BIAS_ACC]
        for r in range(6):
            acc[r] += c_i[r]
        ua = 0.0
        for r in range(6):
            ua += U[r] * acc[r]
        ddq[i] = (B.u - ua) / B.D
        for r in range(3):
            acc[3 + r] += J.axis[r] * ddq[i]


@hot
def aba_placed(chain, work, dq, tau, ddq):
    """q̈ = ABA(q, q̇, τ) on the placements already in the work space (with gravity, the
    armature on D_i; τ includes any damping torque)."""
    aba_velocities(chain, work, dq)
    aba_articulated_inertias(chain, work, tau)
    aba_accelerations(chain, work, ddq)
