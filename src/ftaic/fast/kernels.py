"""Numba kernels of the closed loop; each mirrors a reference function named in its docstring.

Codes (ints) stand for the reference's strings; see :mod:`ftaic.fast.driver` for the packing.
Loops accumulate in the reference's order where it matters for round-off.

The hot loop allocates nothing: every helper writes into buffers the trial allocates once
(``*_into``), and the arm's 2 × 2 algebra works on scalars (numba's small heap arrays cost
~40 ns each, which was most of a step). A trial runs in segments of steps whose state lives in
one float and one int vector, so the driver can feed noise segment by segment and memory stays
flat in run length.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ftaic.fast.chain import (
    CHAIN,
    chain_end_effector_into,
    chain_gravity_into,
    chain_integrate_into,
    chain_work_offset,
)
from ftaic.fast.jit import hot
from ftaic.fast.ukf_kernels import (
    correct_workspace,
    sigma_points_into,
    ukf_correct_into,
    unscented_mean_cov_into,
)

NAN = np.nan
BIG = 1.7976931348623157e308  # np.nan_to_num's replacement for +inf


@hot
def copy_into(dst, src):
    for i in range(dst.shape[0]):
        dst[i] = src[i]


@hot
def fill(dst, value):
    for i in range(dst.shape[0]):
        dst[i] = value


# -- robot: planar 2-DOF (ftaic.robots.planar2dof), on scalars -------------------------
# rp = [0, I1z, I2z, m1, m2, L1, L2, Lg1, Lg2, g, d1, d2]; the 2-DOF functions take rp[1:].
# rp[0] = 1: a serial chain of revolute joints (ftaic.fast.chain, the Pinocchio robots).


@hot
def gravity_torque2(rp, q0, q1):
    """G(q) (Planar2DOF.gravity)."""
    c1, c12 = math.cos(q0), math.cos(q0 + q1)
    g0 = rp[8] * (rp[2] * rp[6] * c1 + rp[3] * (rp[7] * c12 + rp[4] * c1))
    g1 = rp[8] * (rp[3] * rp[7] * c12)
    return g0, g1


@hot
def forward_dynamics2(rp, q0, q1, dq0, dq1, u0, u1):
    """q̈ = M(q)⁻¹ (u − C(q, q̇) q̇ − D q̇ − G(q)) by Cholesky (Robot.forward_dynamics,
    robots.base.cholesky_solve), in the reference's order of operations."""
    c2 = math.cos(q1)
    I1z, I2z, m1, m2, L1, Lg1, Lg2 = rp[0], rp[1], rp[2], rp[3], rp[4], rp[6], rp[7]
    M00 = I1z + I2z + Lg1**2 * m1 + m2 * (L1**2 + Lg2**2 + 2 * L1 * Lg2 * c2)
    M01 = I2z + m2 * (Lg2**2 + L1 * Lg2 * c2)
    M11 = I2z + Lg2**2 * m2
    h = rp[4] * rp[7] * rp[3] * math.sin(q1)
    c00, c01, c10 = -h * dq1, -h * (dq0 + dq1), h * dq0
    cdq0 = c00 * dq0 + c01 * dq1
    cdq1 = c10 * dq0 + 0.0 * dq1
    ddq0 = rp[9] * dq0 + 0.0 * dq1
    ddq1 = 0.0 * dq0 + rp[10] * dq1
    g0, g1 = gravity_torque2(rp, q0, q1)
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
def integrate_into(code, rp, q, dq, u, dt, q_out, dq_out):
    """euler (0), semi_implicit (1), rk4 (2): robots.integrators; q_out/dq_out may be q/dq."""
    if rp[0] == CHAIN:
        chain_integrate_into(code, rp, q, dq, u, dt, q_out, dq_out)
    else:
        integrate2_into(code, rp[1:], q, dq, u, dt, q_out, dq_out)


@hot
def integrate2_into(code, rp, q, dq, u, dt, q_out, dq_out):
    """:func:`integrate_into` for the planar arm, on scalars."""
    q0, q1, v0, v1, u0, u1 = q[0], q[1], dq[0], dq[1], u[0], u[1]
    if code == 0:
        a0, a1 = forward_dynamics2(rp, q0, q1, v0, v1, u0, u1)
        q_out[0], q_out[1] = q0 + dt * v0, q1 + dt * v1
        dq_out[0], dq_out[1] = v0 + dt * a0, v1 + dt * a1
        return
    if code == 1:
        a0, a1 = forward_dynamics2(rp, q0, q1, v0, v1, u0, u1)
        n0, n1 = v0 + dt * a0, v1 + dt * a1
        q_out[0], q_out[1] = q0 + dt * n0, q1 + dt * n1
        dq_out[0], dq_out[1] = n0, n1
        return
    h = 0.5 * dt
    k1q0, k1q1 = v0, v1
    k1v0, k1v1 = forward_dynamics2(rp, q0, q1, v0, v1, u0, u1)
    k2q0, k2q1 = v0 + h * k1v0, v1 + h * k1v1
    k2v0, k2v1 = forward_dynamics2(rp, q0 + h * k1q0, q1 + h * k1q1, k2q0, k2q1, u0, u1)
    k3q0, k3q1 = v0 + h * k2v0, v1 + h * k2v1
    k3v0, k3v1 = forward_dynamics2(rp, q0 + h * k2q0, q1 + h * k2q1, k3q0, k3q1, u0, u1)
    k4q0, k4q1 = v0 + dt * k3v0, v1 + dt * k3v1
    k4v0, k4v1 = forward_dynamics2(rp, q0 + dt * k3q0, q1 + dt * k3q1, k4q0, k4q1, u0, u1)
    w = dt / 6.0
    q_out[0] = q0 + w * (k1q0 + 2 * k2q0 + 2 * k3q0 + k4q0)
    q_out[1] = q1 + w * (k1q1 + 2 * k2q1 + 2 * k3q1 + k4q1)
    dq_out[0] = v0 + w * (k1v0 + 2 * k2v0 + 2 * k3v0 + k4v0)
    dq_out[1] = v1 + w * (k1v1 + 2 * k2v1 + 2 * k3v1 + k4v1)


# -- camera: distortion, exact map, GP (sensors.camera, gp) ------------------------------


@hot
def exact_camera_into(rp, dist, q, want_jac, g, J):
    """y_v = p (1 + K1 r² + K2 r⁴ + K3 r⁶) of the end effector p(q) (DistortedCamera): the
    planar arm's p = (x, z), or a chain's 3-D p distorted in its image plane (x, y)."""
    if rp[0] == CHAIN:
        chain_end_effector_into(rp, q, want_jac, g, J)
    else:
        end_effector2_into(rp[1:], q, want_jac, g, J)
    distort_image_plane_into(dist, want_jac, g, J)


@hot
def end_effector2_into(rp, q, want_jac, p, J):
    """The planar arm's p = (x, z) and, if asked, ∂p/∂q (Planar2DOF.end_effector_*)."""
    s1, c1 = math.sin(q[0]), math.cos(q[0])
    s12, c12 = math.sin(q[0] + q[1]), math.cos(q[0] + q[1])
    p[0] = rp[4] * c1 + rp[5] * c12
    p[1] = rp[4] * s1 + rp[5] * s12
    if want_jac:
        J[0, 0], J[0, 1] = -rp[4] * s1 - rp[5] * s12, -rp[5] * s12
        J[1, 0], J[1, 1] = rp[4] * c1 + rp[5] * c12, rp[5] * c12


@hot
def distort_image_plane_into(dist, want_jac, g, J):
    """In place: the image-plane coordinates g[0:2] ← g (1 + K1 r² + K2 r⁴ + K3 r⁶) with
    r² = g0² + g1², and J's first two rows ← ∂p_d/∂p J (barrel_distortion[_jacobian]);
    J ← 0 when no Jacobian is asked for. A third coordinate (depth) is left alone."""
    p0, p1 = g[0], g[1]
    r2 = p0 * p0 + p1 * p1
    scale = 1.0 + dist[0] * r2 + dist[1] * r2**2 + dist[2] * r2**3
    g[0], g[1] = p0 * scale, p1 * scale
    if not want_jac:
        for o in range(J.shape[0]):
            fill(J[o], 0.0)
        return
    ds = dist[0] + 2 * dist[1] * r2 + 3 * dist[2] * r2**2
    d00 = scale + 2.0 * ds * (p0 * p0)
    d01 = 0.0 + 2.0 * ds * (p0 * p1)
    d11 = scale + 2.0 * ds * (p1 * p1)
    for k in range(J.shape[1]):
        f0, f1 = J[0, k], J[1, k]
        J[0, k] = d00 * f0 + d01 * f1
        J[1, k] = d01 * f0 + d11 * f1


@hot
def gp_camera_into(X, alpha, alpha_x, theta, signal_var, y_mean, y_scale, q, want_jac, g, J, k):
    """GPCameraModel.mean / mean_and_jacobian: k_i = σ_f² exp(−½ Σ_j θ_j (q_j − X_ij)²),
    g = ȳ + s kᵀα, ∂g/∂q_j = −s θ_j (q_j kᵀα − kᵀα_x,j); ``k`` is an N-buffer."""
    N, n = X.shape
    m = alpha.shape[1]
    for i in range(N):
        quad = 0.0
        for j in range(n):
            d = q[j] - X[i, j]
            quad += theta[j] * d * d
        k[i] = signal_var * math.exp(-0.5 * quad)
    for o in range(m):
        ka = 0.0  # sequential; NumPy sums pairwise and its exp differs by an ulp: ~1e-12
        for i in range(N):
            ka += k[i] * alpha[i, o]
        g[o] = y_mean[o] + y_scale[o] * ka
        for j in range(n):
            if want_jac:
                mom = 0.0
                for i in range(N):
                    mom += k[i] * alpha_x[o, j, i]
                J[o, j] = y_scale[o] * (-(q[j] * ka - mom) * theta[j])
            else:
                J[o, j] = 0.0


@hot
def gp_table_into(low, step, nodes, q, want_jac, g, J):
    """TabulatedGP.mean_and_jacobian inside the box (bicubic Hermite); False outside."""
    G = nodes.shape[0]
    m = nodes.shape[2]
    u0, u1 = (q[0] - low[0]) / step[0], (q[1] - low[1]) / step[1]
    if not (0.0 <= u0 <= G - 1 and 0.0 <= u1 <= G - 1):
        return False
    for o in range(m):
        g[o] = 0.0
        J[o, 0] = J[o, 1] = 0.0
    i, j = min(max(int(math.floor(u0)), 0), G - 2), min(max(int(math.floor(u1)), 0), G - 2)
    t, v = u0 - i, u1 - j
    hx, hy = step[0], step[1]
    bx = (
        2 * t**3 - 3 * t**2 + 1,
        t**3 - 2 * t**2 + t,
        -2 * t**3 + 3 * t**2,
        t**3 - t**2,
        6 * t**2 - 6 * t,
        3 * t**2 - 4 * t + 1,
        -6 * t**2 + 6 * t,
        3 * t**2 - 2 * t,
    )
    by = (
        2 * v**3 - 3 * v**2 + 1,
        v**3 - 2 * v**2 + v,
        -2 * v**3 + 3 * v**2,
        v**3 - v**2,
        6 * v**2 - 6 * v,
        3 * v**2 - 4 * v + 1,
        -6 * v**2 + 6 * v,
        3 * v**2 - 2 * v,
    )
    for a in range(2):
        for b in range(2):
            h0x, h1x, d0x, d1x = bx[2 * a], bx[2 * a + 1], bx[4 + 2 * a], bx[5 + 2 * a]
            h0y, h1y, d0y, d1y = by[2 * b], by[2 * b + 1], by[4 + 2 * b], by[5 + 2 * b]
            for o in range(m):
                f, fx, fy, fxy = (
                    nodes[i + a, j + b, o, 0],
                    nodes[i + a, j + b, o, 1],
                    nodes[i + a, j + b, o, 2],
                    nodes[i + a, j + b, o, 3],
                )
                g[o] += (
                    f * (h0x * h0y)
                    + fx * (hx * h1x * h0y)
                    + fy * (hy * h0x * h1y)
                    + fxy * (hx * hy * h1x * h1y)
                )
                if want_jac:
                    J[o, 0] += (
                        f * (d0x * h0y / hx)
                        + fx * (d1x * h0y)
                        + fy * (hy * d0x * h1y / hx)
                        + fxy * (hy * d1x * h1y)
                    )
                    J[o, 1] += (
                        f * (h0x * d0y / hy)
                        + fx * (hx * h1x * d0y / hy)
                        + fy * (h0x * d1y)
                        + fxy * (hx * h1x * d1y)
                    )
    return True


@hot
def camera_model_into(cam_code, rp, dist, gp, q, want_jac, g, J, k):
    """The controller's observation model g(q) and ∂g/∂q: 0 GP, 2 tabulated GP (exact GP
    outside its box), 1 exact camera, −1 none (zeros)."""
    if cam_code == 2:
        if gp_table_into(gp[7], gp[8], gp[9], q, want_jac, g, J):
            return
    if cam_code == 0 or cam_code == 2:
        gp_camera_into(gp[0], gp[1], gp[2], gp[3], gp[4][0], gp[5], gp[6], q, want_jac, g, J, k)
    elif cam_code == 1:
        exact_camera_into(rp, dist, q, want_jac, g, J)
    else:
        fill(g, 0.0)
        for o in range(J.shape[0]):
            fill(J[o], 0.0)


# -- sensors and faults (sensors.suite, sensors.faults) ---------------------------------
# f_int rows: sensor (0 enc, 1 vel, 2 cam), kind (0 freeze, 1 bias, 2 drift, 3 gain,
# 4 noise, 5 dropout), k_start, k_end; f_flt rows: value, rate, sigma; f_ch: channel mask


@hot
def read_sensors_into(
    k, q, dq, z, extra, sig, cam_on, cam_period, rp, dist, f_int, f_flt, f_ch, held, held_set,
    dt, n, m, clean, y, g2, J2,
):  # fmt: skip
    """y_k = h(x_k) + noise, then the faults of SPEC §3 in order (SensorSuite.read)."""
    for j in range(n):
        clean[j] = q[j]
        clean[n + j] = dq[j]
        y[j] = q[j] + sig[0] * z[j]
        y[n + j] = dq[j] + sig[1] * z[n + j]
    if cam_on:
        exact_camera_into(rp, dist, q, False, g2, J2)
        for c in range(m):
            clean[2 * n + c] = g2[c]
            y[2 * n + c] = g2[c] + sig[2] * z[2 * n + c]
    else:
        for c in range(m):
            clean[2 * n + c] = NAN
            y[2 * n + c] = NAN
    for f in range(f_int.shape[0]):
        sensor, kind, k0, k1 = f_int[f, 0], f_int[f, 1], f_int[f, 2], f_int[f, 3]
        if not (k0 <= k < k1):
            continue
        base = 0 if sensor == 0 else (n if sensor == 1 else 2 * n)
        width = m if sensor == 2 else n
        if kind == 0 and (held_set[f] == 0 or k == k0):
            for c in range(width):
                held[f * max(n, m) + c] = y[base + c]
            held_set[f] = 1
        for c in range(width):
            if not f_ch[f, c]:
                continue
            i = base + c
            if kind == 0:
                y[i] = held[f * max(n, m) + c]
            elif kind == 1:
                y[i] += f_flt[f, 0]
            elif kind == 2:
                y[i] += f_flt[f, 1] * (k - k0) * dt
            elif kind == 3:
                y[i] += (f_flt[f, 0] - 1.0) * clean[i]
            elif kind == 4:
                y[i] += f_flt[f, 2] * extra[i]
            else:
                y[i] = NAN
    if cam_on and k % cam_period != 0:
        for c in range(m):
            y[2 * n + c] = NAN


# -- estimation and control (inference.*) -----------------------------------------------


@hot
def sensory_errors_into(y, mu, g, use_cam, n, m, eps, present):
    """ε = y − [μ_q, μ_q̇, g(μ_q)] and the present mask; missing channels give 0
    (inference.base.sensory_errors)."""
    for j in range(n):
        eps[j] = 0.0
        eps[n + j] = 0.0
        present[j] = False
        present[n + j] = False
        if np.isfinite(y[j]):
            eps[j] = y[j] - mu[j]
            present[j] = True
        if np.isfinite(y[n + j]):
            eps[n + j] = y[n + j] - mu[n + j]
            present[n + j] = True
    for c in range(m):
        eps[2 * n + c] = 0.0
        present[2 * n + c] = False
        if use_cam and np.isfinite(y[2 * n + c]):
            eps[2 * n + c] = y[2 * n + c] - g[c]
            present[2 * n + c] = True


@hot
def predict_into(pred_code, integ, rp, mu, u_applied, dt, n, out):
    """Eq. (12) constant velocity x̂ = [μ_q + Δt μ_q̇, μ_q̇] (0), or one model step with the
    applied torque (1)."""
    if pred_code == 1:
        integrate_into(integ, rp, mu[:n], mu[n:], u_applied, dt, out[:n], out[n:])
        return
    for j in range(n):
        out[j] = mu[j] + dt * mu[n + j]
        out[n + j] = mu[n + j]


@hot
def belief_update_into(
    start, x_hat, eps, J, y, prec, prec_x, kappa, dt, steps, cam_code, rp, dist, gp, use_cam,
    n, m, mu, w_new, w_g, w_J, w_e, w_p, w_k,
):  # fmt: skip
    """Eq. (15): ``steps`` gradient steps μ ← μ − Δt κ_μ ∂F/∂μ from ``start`` into ``mu``
    (inference.estimator.update); ∂F/∂μ_q = −P_q ε_q − Jᵀ P_v ε_v + P_x (μ_q − x̂_q),
    ∂F/∂μ_q̇ = −P_q̇ ε_q̇ + P_x (μ_q̇ − x̂_q̇). ``start`` may be ``mu``."""
    for i in range(2 * n):
        mu[i] = start[i]
    for it in range(steps):
        e, Jv = eps, J
        if it > 0:
            camera_model_into(cam_code, rp, dist, gp, mu[:n], True, w_g, w_J, w_k)
            sensory_errors_into(y, mu, w_g, use_cam, n, m, w_e, w_p)
            e, Jv = w_e, w_J
        for i in range(n):
            cam = 0.0
            for o in range(m):
                cam += Jv[o, i] * (prec[2 * n + o] * e[2 * n + o])
            gq = -prec[i] * e[i] - cam + prec_x[i] * (mu[i] - x_hat[i])
            gdq = -prec[n + i] * e[n + i] + prec_x[n + i] * (mu[n + i] - x_hat[n + i])
            w_new[i] = mu[i] - dt * kappa * gq
            w_new[n + i] = mu[n + i] - dt * kappa * gdq
        for i in range(2 * n):
            mu[i] = w_new[i]


@hot
def log_det(prec, present):
    """−½ Σ log P over present channels with P > 0 (free_energy's log-determinant term)."""
    s = 0.0
    for i in range(prec.shape[0]):
        if prec[i] > 0 and present[i]:
            s += math.log(prec[i])
    return -0.5 * s


@hot
def log_det_all(prec):
    s = 0.0
    for i in range(prec.shape[0]):
        if prec[i] > 0:
            s += math.log(prec[i])
    return -0.5 * s


@hot
def quad(prec, e):
    """½ Σ P e² (free_energy's quadratic term)."""
    s = 0.0
    for i in range(e.shape[0]):
        s += prec[i] * e[i] * e[i]
    return 0.5 * s


@hot
def quad_diff(prec, a, b):
    """½ Σ P (a − b)²."""
    s = 0.0
    for i in range(a.shape[0]):
        e = a[i] - b[i]
        s += prec[i] * e * e
    return 0.5 * s


@hot
def uaic_action_into(ci, cf, rp, ctrl, mu, mu_u, iota, goal, u_new, f_star):
    """ι ← clamp(ι + Δt (μ_d − μ_q)), f* = K_p (μ_d − μ_q) + K_d (−μ_q̇) + K_i ι (Eq. 16–17,
    UAIC.goal_steering), then μ_u (Eq. 15, UAIC.action): the precision-weighted mean of f* and
    the action prior when κ_u = ∞, else one descent step. ``iota`` is updated in place."""
    n = goal.shape[0]
    dt, kappa_u = cf[0], cf[5]
    prec_u, kp, kd, ki, i_max = ctrl[1], ctrl[2], ctrl[3], ctrl[4], ctrl[5]
    ap_prec, ap_u = ctrl[6], ctrl[7]
    for j in range(n):
        v = min(iota[j] + dt * (goal[j] - mu[j]), i_max[j])
        if ci[9] == 0:  # symmetric clamp
            v = max(v, -i_max[j])
        iota[j] = v
    for i in range(n):
        sp = 0.0
        sd = 0.0
        si = 0.0
        for j in range(n):
            sp += kp[i, j] * (goal[j] - mu[j])
        for j in range(n):
            sd += kd[i, j] * (-mu[n + j])
        for j in range(n):
            si += ki[i, j] * iota[j]
        f_star[i] = sp + sd + si
    prior_kind = ci[10]
    g0, g1 = 0.0, 0.0
    chain = rp[0] == CHAIN
    og = chain_work_offset(rp, 14) if chain else 0
    grav = rp[og : og + n]
    if prior_kind == 1:
        if chain:
            chain_gravity_into(rp, goal, grav)
        else:
            g0, g1 = gravity_torque2(rp[1:], goal[0], goal[1])
    for i in range(n):
        u_ff = 0.0
        if prior_kind == 1:
            u_ff = grav[i] if chain else (g0 if i == 0 else g1)
        elif prior_kind == 0:
            u_ff = ap_u[i]
        if np.isinf(kappa_u):
            if prior_kind < 0:
                u_new[i] = f_star[i]
            else:
                u_new[i] = (prec_u[i] * f_star[i] + ap_prec[i] * u_ff) / (prec_u[i] + ap_prec[i])
        else:
            grad = prec_u[i] * (mu_u[i] - f_star[i])
            if prior_kind >= 0:
                grad = grad + ap_prec[i] * (mu_u[i] - u_ff)
            u_new[i] = mu_u[i] - dt * kappa_u * grad


# -- diagnosis (diagnosis.residual_test, isolation, fdi) --------------------------------


@hot
def evaluate_test_into(
    k, residual, excluded, chans, mean, cov, W, sd, ok, static, alpha, literal, level,
    r, present, idx, C, L, zz, z,
):  # fmt: skip
    """ResidualTest.evaluate for one trial: d² = (r − r̄)ᵀ C⁻¹ (r − r̄) on the present,
    non-excluded channels, the Chebyshev threshold n_r/α (× level; squared for the literal
    form) and the per-channel z-scores in ``z``. Returns (d2, n_r, threshold, normalized,
    alarm)."""
    d = chans.shape[0]
    i = 0 if static else k
    nr = 0
    for c in range(d):
        r[c] = residual[chans[c]]
        present[c] = np.isfinite(r[c]) and not excluded[chans[c]]
        if present[c]:
            nr += 1
    d2 = NAN
    if ok[i] and nr == d:
        d2 = 0.0
        for a in range(d):
            s = 0.0
            for b in range(d):
                s += W[i, a, b] * (r[b] - mean[i, b])
            d2 += s * s
    elif nr > 0:
        t = 0
        for c in range(d):
            if present[c]:
                idx[t] = c
                t += 1
        tr = 0.0
        for a in range(nr):
            tr += cov[i, idx[a], idx[a]]
        for a in range(nr):
            for b in range(nr):
                C[a, b] = 0.5 * (cov[i, idx[a], idx[b]] + cov[i, idx[b], idx[a]])
            C[a, a] += 1e-12 * (tr / nr) + 1e-300
        for j in range(nr):  # Cholesky C = L Lᵀ
            s = C[j, j]
            for kk in range(j):
                s -= L[j, kk] * L[j, kk]
            L[j, j] = math.sqrt(s)
            for a in range(j + 1, nr):
                s = C[a, j]
                for kk in range(j):
                    s -= L[a, kk] * L[j, kk]
                L[a, j] = s / L[j, j]
        d2 = 0.0
        for a in range(nr):
            acc = 0.0
            for b in range(a):
                acc += L[a, b] * zz[b]
            zz[a] = ((r[idx[a]] - mean[i, idx[a]]) - acc) / L[a, a]
            d2 += zz[a] * zz[a]
    bound = max(nr, 1) / alpha
    if literal:
        threshold = bound * bound * level * level
        normalized = math.sqrt(d2) / bound
    else:
        threshold = bound * level
        normalized = d2 / bound
    alarm = (normalized if np.isfinite(normalized) else 0.0) > level
    for c in range(d):
        z[c] = 0.0
        if present[c]:
            v = (r[c] - mean[i, c]) / sd[i, c]
            if np.isnan(v):
                v = 0.0
            elif np.isinf(v):  # as np.nan_to_num
                v = BIG if v > 0 else -BIG
            z[c] = v
    return d2, nr, threshold, normalized, alarm


@hot
def dominant_channel(z, width, dominance):
    """The channel whose |z| is ≥ ``dominance`` × every other's, else −1 (isolation)."""
    best = 0
    for c in range(1, width):
        if abs(z[c]) > abs(z[best]):
            best = c
    if width == 1:
        return best
    second = -np.inf
    for c in range(width):
        if c != best and abs(z[c]) > second:
            second = abs(z[c])
    return best if abs(z[best]) >= dominance * second else -1


@hot
def zero_channel(prec, sensor, channel, n, m):
    """Recovery: P of the channel (or of the whole sensor, channel −1) ← 0."""
    base = 0 if sensor == 0 else (n if sensor == 1 else 2 * n)
    width = m if sensor == 2 else n
    if channel < 0:
        for c in range(width):
            prec[base + c] = 0.0
    else:
        prec[base + channel] = 0.0


# -- trial state (the driver allocates and initialises it; see driver._initial_state) -----
# float state: q, dq, mu (2n), mu_pp, mu_u, u_aic, iota, mu_p (2n), mu_v (2n), u_prev,
# prec (D), fp_prec (D), fv_prec (D), u_hist ((delay+1) n), commands ((delay+1) n),
# held (nf · max(n, m)), UKF x (2n), UKF P ((2n)²); int state: excl_count, refractory_until, n_events, held_set (nf),
# excluded (D)
SI_EXCL, SI_REFR, SI_EVENTS, SI_HELD = 0, 1, 2, 3


@hot
def _base_state_size(n, m, delay, nf):
    D = 2 * n + m
    return 13 * n + 3 * D + 2 * (delay + 1) * n + max(nf, 1) * max(n, m)


@hot
def float_state_size(n, m, delay, nf):
    """The float state's length: the vectors of :func:`state_views`, then the UKF baseline's
    belief x (2n) and P ((2n)², row-major; :func:`ukf_state_views`)."""
    L = 2 * n
    return _base_state_size(n, m, delay, nf) + L + L * L


@hot
def state_views(sf, n, m, delay, nf):
    """Views of the float state: the 13 vectors, u_hist, commands and the held values."""
    D = 2 * n + m
    q, dq = sf[0:n], sf[n : 2 * n]
    mu = sf[2 * n : 4 * n]
    mu_pp, mu_u, u_aic, iota = (
        sf[4 * n : 5 * n],
        sf[5 * n : 6 * n],
        sf[6 * n : 7 * n],
        sf[7 * n : 8 * n],
    )
    mu_p, mu_v, u_prev = sf[8 * n : 10 * n], sf[10 * n : 12 * n], sf[12 * n : 13 * n]
    o = 13 * n
    prec, fp_prec, fv_prec = sf[o : o + D], sf[o + D : o + 2 * D], sf[o + 2 * D : o + 3 * D]
    vec = (q, dq, mu, mu_pp, mu_u, u_aic, iota, mu_p, mu_v, u_prev, prec, fp_prec, fv_prec)
    e, h = o + 3 * D, (delay + 1) * n
    u_hist = sf[e : e + h].reshape((delay + 1, n))
    commands = sf[e + h : e + 2 * h].reshape((delay + 1, n))
    return vec, u_hist, commands, sf[e + 2 * h : e + 2 * h + max(nf, 1) * max(n, m)]


@hot
def ukf_state_views(sf, n, m, delay, nf):
    """Views of the UKF baseline's belief in the float state: x (2n,) and P (2n, 2n)."""
    L = 2 * n
    o = _base_state_size(n, m, delay, nf)
    return sf[o : o + L], sf[o + L : o + L + L * L].reshape((L, L))


# -- streamed FDI summary (diagnosis.streaming.stream_summary) --------------------------
# rows: tests 0-2 and 3 = the detector's alarm; columns: see ftaic.diagnosis.streaming
SUM_FIRST, SUM_FIRST_POST, SUM_N_PRE, SUM_N_POST, SUM_T_PRE, SUM_T_POST = 0, 1, 2, 3, 4, 5
SUM_MAX_PRE, SUM_MAX_POST, SUM_SWEEP = 6, 7, 8


@hot
def stream_step(summ, row, k, split, alarm, ratio, raw, sweep):
    """Fold one step's alarm, ratio (statistic / its alarm level) and raw normalised
    statistic into ``summ[row]``; steps before ``split`` count as healthy."""
    post = k >= split
    if not np.isfinite(ratio):
        return
    if alarm:
        if summ[row, SUM_FIRST] < 0:
            summ[row, SUM_FIRST] = k
        if post and summ[row, SUM_FIRST_POST] < 0:
            summ[row, SUM_FIRST_POST] = k
    S = sweep.shape[0]
    if post:
        summ[row, SUM_T_POST] += 1
        summ[row, SUM_N_POST] += 1.0 if alarm else 0.0
        summ[row, SUM_MAX_POST] = max(summ[row, SUM_MAX_POST], ratio)
        for j in range(S):
            if raw > sweep[j]:
                summ[row, SUM_SWEEP + S + j] += 1
    else:
        summ[row, SUM_T_PRE] += 1
        summ[row, SUM_N_PRE] += 1.0 if alarm else 0.0
        summ[row, SUM_MAX_PRE] = max(summ[row, SUM_MAX_PRE], ratio)
        for j in range(S):
            if raw > sweep[j]:
                summ[row, SUM_SWEEP + j] += 1


@hot
def push_command(commands, u, delay, u_applied):
    """commands[j] = u_{k−j}: shift, push u_k, and the applied torque u_{k−delay}."""
    for j in range(delay, 0, -1):
        copy_into(commands[j], commands[j - 1])
    copy_into(commands[0], u)
    copy_into(u_applied, commands[delay])


@hot
def record_step(out_traj, out_F, out_res, k, q, dq, mu, u_applied, y, F, residual, n, m):
    """Step k's record (SPEC §13 step 7); length-1 outputs are not kept."""
    if out_traj.shape[1] > 1:
        for j in range(n):
            out_traj[0, k, j] = q[j]
            out_traj[1, k, j] = dq[j]
            out_traj[2, k, j] = mu[j]
            out_traj[3, k, j] = mu[n + j]
            out_traj[4, k, j] = u_applied[j]
            out_traj[5, k, j] = y[j]
            out_traj[6, k, j] = y[n + j]
        for c in range(m):
            out_traj[7, k, c] = y[2 * n + c]
    if out_F.shape[0] > 1:
        out_F[k] = F
    if out_res.shape[0] > 1:
        for c in range(2 * n + m):
            out_res[k, c] = residual[c]


@hot
def plant_step(blocked, integ, rp, q, dq, u_applied, dt):
    """SPEC §13 step 6: the `block` disturbance holds the arm, else one integrator step."""
    if blocked:
        fill(dq, 0.0)
    else:
        integrate_into(integ, rp, q, dq, u_applied, dt, q, dq)


# -- the closed loop (sim.closed_loop.run_batch, SPEC §13) ------------------------------
# ci (ints): 0 K, 1 delay, 2 integrator, 3 camera on, 4 camera period, 5 controller
# (0 uaic, 1 aic), 6 prediction, 7 belief start (0 prediction, 1 previous), 8 belief steps,
# 9 i_clamp (0 symmetric, 1 upper), 10 action prior (-1 none, 0 constant, 1 gravity),
# 11 camera model (-1 none, 0 GP, 1 exact, 2 table), 12 free energy, 13 fdi mode (0 off,
# 1 monitor, 2 test, 3 on), 14 method (0 chebyshev, 1 static), 15 recovery (0 channel,
# 1 sensor, 2 none), 16 literal form, 17 exclusion steps, 18 refractory steps, 19 F_p/F_v
# prediction, 20 summary split step (healthy before it)
# cf (floats): 0 dt, 1-3 sigmas, 4 kappa_mu, 5 kappa_u, 6 kappa_a, 7-9 distortion, 10 alpha,
# 11 dominance, 12 fdi kappa_mu, 13-15 static thresholds
CI_K, CI_DELAY, CI_INTEG, CI_CAM_ON, CI_CAM_PERIOD, CI_CTRL = 0, 1, 2, 3, 4, 5
CI_PRED, CI_START, CI_STEPS, CI_CLAMP, CI_PRIOR, CI_CAM_MODEL, CI_FE = 6, 7, 8, 9, 10, 11, 12
CI_FDI, CI_METHOD, CI_RECOVERY, CI_LITERAL, CI_EXCL, CI_REFR, CI_FPRED = (
    13,
    14,
    15,
    16,
    17,
    18,
    19,
)
CI_SPLIT = 20
CI_M = 21  # camera coordinates m (2: planar arm, 3: a 3-D end effector)


@njit(cache=True)
def own_robot(rp):
    """A chain's vector holds its work space: each trial (thread) writes its own copy."""
    return rp.copy() if rp[0] == CHAIN else rp


@njit(cache=True, nogil=True)
def run_trial(model, k_begin, k_end, sf, si, z_seg, extra_seg, out, summ):
    """Steps [k_begin, k_end) of one trial, from and back into its state (sf, si).

    model = (ci, cf, rp, gp, goals, blocked, f_int, f_flt, f_ch, ctrl, tests, test_on,
    test_static, test_level, sweep) with ctrl = (prec_x, prec_u, kp, kd, ki, i_max, ap_prec,
    ap_u, prec_mu, prec_mu_p, fp_prec_x, fp_prec, fv_prec) and tests[t] = (chans, mean, cov,
    W, sd, ok) for t = controller, proprioceptive, visual; out = (traj, F, res, fdi, alarm,
    mon, events) indexed by step (length-1 arrays: not kept); z_seg/extra_seg rows are steps
    from k_begin. Allocates the work buffers, then runs :func:`trial_steps`."""
    n = model[4].shape[1]
    m = model[0][CI_M]
    D = 2 * n + m
    N = model[3][0].shape[0]
    model = model[:2] + (own_robot(model[2]),) + model[3:]
    f1 = (
        np.empty(N),
        np.empty(D),
        np.empty(D),
        np.empty(D),
        np.empty(D),
        np.empty(D),
        np.empty(D),
        np.empty(D),
        np.empty(D),
        np.empty(D),
        np.empty(D),
        np.empty(D),
        np.empty(D),
        np.empty(D),
        np.empty(D),
        np.empty(D),
        np.empty(2 * n),
        np.empty(2 * n),
        np.empty(2 * n),
        np.empty(2 * n),
        np.zeros(2 * n),
        np.empty(m),
        np.empty(m),
        np.empty(m),
        np.empty(m),
        np.empty(m),
        np.zeros(m),
        np.zeros(m),
        np.zeros(m),
        np.zeros(3),
        np.empty(n),
        np.empty(n),
        np.empty(n),
        np.empty(n),
        np.empty(n),
        np.empty(n),
    )
    f2 = (
        np.empty((m, n)),
        np.empty((m, n)),
        np.empty((m, n)),
        np.empty((m, n)),
        np.zeros((m, n)),
        np.empty((D, D)),
        np.zeros((D, D)),
    )
    b = np.bool_
    b1 = (
        np.empty(D, dtype=b),
        np.empty(D, dtype=b),
        np.empty(D, dtype=b),
        np.empty(D, dtype=b),
        np.empty(D, dtype=b),
        np.empty(D, dtype=b),
        np.zeros(3, dtype=b),
        np.ones(2 * n, dtype=b),
    )
    trial_steps(model, k_begin, k_end, sf, si, z_seg, extra_seg, out, summ, f1, f2, b1,
                np.empty(D, np.int64))  # fmt: skip


@hot
def trial_steps(model, k_begin, k_end, sf, si, z_seg, extra_seg, out, summ, f1, f2, b1, i1):
    """The step loop of :func:`run_trial` (SPEC §13), in preallocated buffers."""
    ci, cf, rp, gp, goals, blocked, f_int, f_flt, f_ch, ctrl = model[:10]
    tests, test_on, test_static, test_level, sweep = model[10:]
    out_traj, out_F, out_res, out_fdi, out_alarm, out_mon, events = out
    n = goals.shape[1]
    m = ci[CI_M]
    D = 2 * n + m
    delay, integ = ci[CI_DELAY], ci[CI_INTEG]
    cam_on, cam_period, ctrl_type = ci[CI_CAM_ON] == 1, ci[CI_CAM_PERIOD], ci[CI_CTRL]
    pred_code, start_code, steps = ci[CI_PRED], ci[CI_START], ci[CI_STEPS]
    cam_code, fe, fdi_mode, method = ci[CI_CAM_MODEL], ci[CI_FE] == 1, ci[CI_FDI], ci[CI_METHOD]
    split = ci[CI_SPLIT]
    use_cam = cam_code >= 0
    dt = cf[0]
    sig = cf[1:4]
    dist = cf[7:10]
    kappa_mu, kappa_a = cf[4], cf[6]
    prec_x, prec_u, prec_mu, prec_mu_p = ctrl[0], ctrl[1], ctrl[8], ctrl[9]
    fp_prec_x = ctrl[10]
    nf = f_int.shape[0]
    vec, u_hist, commands, held_f = state_views(sf, n, m, delay, nf)
    q, dq, mu, mu_pp, mu_u, u_aic, iota, mu_p, mu_v, u_prev, prec, fp_prec, fv_prec = vec
    excluded = si[SI_HELD + max(nf, 1) :]
    held_set = si[SI_HELD : SI_HELD + max(nf, 1)]
    # work buffers (see run_trial)
    w_k, clean, y, eps, ep, ev, e2, residual, res_p, res_v, w_e, t_r, t_zz, t_z = f1[:14]
    x_hat, xp, xv, w_new, zs_p = f1[16:21]
    g, gv, g2, w_g = f1[21:25]
    zero_g, zs_v, zs_c_cam = f1[26:29]
    norms, u_new, f_star, u_applied, d_mu, d_mup, du = f1[29:36]
    J, Jv, J2, w_J, zero_J, t_C, t_L = f2
    present, prp, prv, p2, w_p, t_present, alarms, ones = b1
    t_idx = i1
    max_events = events.shape[0]
    ch0, mean0, cov0, W0, sd0, ok0 = tests[0]
    ch1, mean1, cov1, W1, sd1, ok1 = tests[1]
    ch2, mean2, cov2, W2, sd2, ok2 = tests[2]
    for k in range(k_begin, k_end):
        kz = k - k_begin
        read_sensors_into(
            k, q, dq, z_seg[kz], extra_seg[min(kz, extra_seg.shape[0] - 1)], sig, cam_on,
            cam_period, rp, dist, f_int, f_flt, f_ch, held_f, held_set, dt, n, m, clean, y,
            g2, J2,
        )  # fmt: skip
        goal = goals[k]
        # 2. prediction and innovation of the controlling estimator
        if ctrl_type == 0:
            predict_into(pred_code, integ, rp, mu, u_hist[delay], dt, n, x_hat)
            start = x_hat if start_code == 0 else mu
        else:
            copy_into(x_hat, mu)
            start = x_hat
        camera_model_into(cam_code, rp, dist, gp, start[:n], True, g, J, w_k)
        sensory_errors_into(y, start, g, use_cam, n, m, eps, present)
        for c in range(D):
            residual[c] = eps[c] if present[c] else NAN
        # 3.-4. FDI
        if fdi_mode > 0:
            predict_into(ci[CI_FPRED], integ, rp, mu_p, u_prev, dt, n, xp)
            xp_start = xp if start_code == 0 else mu_p
            sensory_errors_into(y, xp_start, zero_g, False, n, m, ep, prp)
            for c in range(D):
                res_p[c] = ep[c] if prp[c] else NAN
            belief_update_into(
                xp_start, xp, ep, zero_J, y, fp_prec, fp_prec_x, cf[12], dt, steps, -1, rp,
                dist, gp, False, n, m, mu_p, w_new, w_g, w_J, w_e, w_p, w_k,
            )  # fmt: skip
            fill(res_v, NAN)
            if cam_on:
                predict_into(ci[CI_FPRED], integ, rp, mu_v, u_prev, dt, n, xv)
                xv_start = xv if start_code == 0 else mu_v
                camera_model_into(cam_code, rp, dist, gp, xv_start[:n], True, gv, Jv, w_k)
                sensory_errors_into(y, xv_start, gv, True, n, m, ev, prv)
                for c in range(D):
                    res_v[c] = ev[c] if prv[c] else NAN
                belief_update_into(
                    xv_start, xv, ev, Jv, y, fv_prec, fp_prec_x, cf[12], dt, steps, cam_code,
                    rp, dist, gp, True, n, m, mu_v, w_new, w_g, w_J, w_e, w_p, w_k,
                )  # fmt: skip
            if fdi_mode == 1:
                ch_c = ch0
                for c in range(ch_c.shape[0]):
                    out_mon[0, k, c] = residual[ch_c[c]]
                for c in range(2 * n):
                    out_mon[1, k, c] = res_p[c]
                for c in range(m):
                    out_mon[2, k, c] = res_v[2 * n + c]
            elif method == 1:  # the earlier work's static test on ε_sᵀε_s
                s0 = s1 = s2 = 0.0
                for c in range(D):
                    v = residual[c] if np.isfinite(residual[c]) else 0.0
                    if c < n:
                        s0 += v * v
                    elif c < 2 * n:
                        s1 += v * v
                    else:
                        s2 += v * v
                best, alarm_any, best_ratio = -1, False, -np.inf
                for s_ in range(3):
                    ratio = (s0 if s_ == 0 else (s1 if s_ == 1 else s2)) / cf[13 + s_]
                    if ratio > best_ratio:
                        best_ratio, best = ratio, s_
                    if ratio > 1.0:
                        alarm_any = True
                kf = k if out_fdi.shape[2] > 1 else 0
                out_fdi[0, 0, kf] = s0 + s1 + s2
                out_fdi[0, 1, kf] = NAN
                out_fdi[0, 2, kf] = best_ratio
                out_fdi[0, 3, kf] = 1.0 if alarm_any else 0.0
                out_alarm[k if out_alarm.shape[0] > 1 else 0] = alarm_any
                stream_step(summ, 0, k, split, alarm_any, best_ratio, best_ratio, sweep)
                stream_step(summ, 3, k, split, alarm_any, best_ratio, best_ratio, sweep)
                if alarm_any and fdi_mode == 3:
                    ne = si[SI_EVENTS]
                    if ne < max_events:
                        events[ne, 0], events[ne, 1], events[ne, 2] = k, best, -1
                    si[SI_EVENTS] = ne + 1
                    if ci[CI_RECOVERY] != 2:
                        zero_channel(prec, best, -1, n, m)
            else:
                ratio_all, raw_all, any_finite = -np.inf, -np.inf, False
                for t in range(3):
                    alarms[t] = False
                    norms[t] = 0.0
                    if not test_on[t]:
                        continue
                    if t == 0:  # static tuple indices: a runtime index copies the tuple
                        chans, mean, cov, W, sd, ok = ch0, mean0, cov0, W0, sd0, ok0
                    elif t == 1:
                        chans, mean, cov, W, sd, ok = ch1, mean1, cov1, W1, sd1, ok1
                    else:
                        chans, mean, cov, W, sd, ok = ch2, mean2, cov2, W2, sd2, ok2
                    res_t = residual if t == 0 else (res_p if t == 1 else res_v)
                    d2, nr, thr, nz, al = evaluate_test_into(
                        k, res_t, excluded, chans, mean, cov, W, sd, ok, test_static[t],
                        cf[10], ci[CI_LITERAL] == 1, test_level[t], t_r, t_present, t_idx,
                        t_C, t_L, t_zz, t_z,
                    )  # fmt: skip
                    kf = k if out_fdi.shape[2] > 1 else 0
                    out_fdi[t, 0, kf], out_fdi[t, 1, kf], out_fdi[t, 2, kf] = d2, thr, nz
                    out_fdi[t, 3, kf] = 1.0 if al else 0.0
                    alarms[t] = al
                    # as np.nan_to_num: NaN → 0, ±inf → ±max float
                    norms[t] = 0.0 if np.isnan(nz) else min(nz, BIG)
                    ratio_t = nz / test_level[t]
                    stream_step(summ, t, k, split, al, ratio_t, nz, sweep)
                    if np.isfinite(ratio_t):
                        any_finite = True
                        ratio_all = max(ratio_all, ratio_t)
                        raw_all = max(raw_all, nz)
                    d = chans.shape[0]
                    if t == 0 and d > 2 * n:
                        for c in range(m):
                            zs_c_cam[c] = t_z[2 * n + c]
                    elif t == 1:
                        for c in range(2 * n):
                            zs_p[c] = t_z[c]
                    elif t == 2:
                        for c in range(m):
                            zs_v[c] = t_z[c]
                alarm = alarms[0] or alarms[1] or alarms[2]
                out_alarm[k if out_alarm.shape[0] > 1 else 0] = alarm
                if any_finite:
                    stream_step(summ, 3, k, split, alarm, ratio_all, raw_all, sweep)
                if fdi_mode == 3:
                    ac, ap, av = alarms[0], alarms[1], alarms[2]
                    sensor, channel = -1, -1
                    both = ap and av
                    prop = (ap and not av) or (both and norms[1] >= norms[2])
                    vis = (av and not ap) or (both and not prop)
                    if prop:
                        best = 0
                        for c in range(1, 2 * n):
                            if abs(zs_p[c]) > abs(zs_p[best]):
                                best = c
                        sensor = 0 if best < n else 1
                        channel = best if best < n else best - n
                    if vis:
                        sensor = 2
                        channel = dominant_channel(zs_v, m, cf[11])
                    silent = (not ap) and (not av)
                    if silent and (si[SI_EXCL] > 0 or ac):
                        si[SI_EXCL] += 1
                    else:
                        si[SI_EXCL] = 0
                    if si[SI_EXCL] > ci[CI_EXCL]:
                        si[SI_EXCL] = 0
                        sensor = 2
                        channel = dominant_channel(zs_c_cam, m, cf[11])
                    if k < si[SI_REFR]:
                        sensor = -1
                    if sensor >= 0:
                        base = 0 if sensor == 0 else (n if sensor == 1 else 2 * n)
                        width = m if sensor == 2 else n
                        if channel < 0:
                            for c in range(width):
                                excluded[base + c] = True
                        else:
                            excluded[base + channel] = True
                        zero_channel(fp_prec, sensor, channel, n, m)
                        zero_channel(fv_prec, sensor, channel, n, m)
                        si[SI_REFR] = k + ci[CI_REFR]
                        ne = si[SI_EVENTS]
                        if ne < max_events:
                            events[ne, 0], events[ne, 1], events[ne, 2] = k, sensor, channel
                        si[SI_EVENTS] = ne + 1
                        if ci[CI_RECOVERY] != 2:
                            zero_channel(
                                prec, sensor, -1 if ci[CI_RECOVERY] == 1 else channel, n, m
                            )
        # 5. belief update and action
        F = NAN
        if ctrl_type == 0:
            belief_update_into(
                start, x_hat, eps, J, y, prec, prec_x, kappa_mu, dt, steps, cam_code, rp, dist,
                gp, use_cam, n, m, mu, w_new, w_g, w_J, w_e, w_p, w_k,
            )  # fmt: skip
            uaic_action_into(ci, cf, rp, ctrl, mu, mu_u, iota, goal, u_new, f_star)
            if fe:
                camera_model_into(cam_code, rp, dist, gp, mu[:n], False, g2, J2, w_k)
                sensory_errors_into(y, mu, g2, use_cam, n, m, e2, p2)
                F = (
                    quad(prec[:n], e2[:n])
                    + quad(prec[n : 2 * n], e2[n : 2 * n])
                    + quad(prec[2 * n :], e2[2 * n :])
                    + quad_diff(prec_x, mu, x_hat)
                    + quad_diff(prec_u, u_new, f_star)
                    + (
                        log_det(prec[:n], p2[:n])
                        + log_det(prec[n : 2 * n], p2[n : 2 * n])
                        + log_det(prec[2 * n :], p2[2 * n :])
                        + log_det_all(prec_x)
                        + log_det_all(prec_u)
                    )
                )
            copy_into(mu_u, u_new)
            for j in range(delay, 0, -1):
                copy_into(u_hist[j], u_hist[j - 1])
            copy_into(u_hist[0], mu_u)
            u_k = mu_u
        else:
            for i in range(n):
                em = mu[n + i] + mu[i] - goal[i]
                emp = mu_pp[i] + mu[n + i]
                cam = 0.0
                for o in range(m):
                    cam += J[o, i] * (prec[2 * n + o] * eps[2 * n + o])
                d_mu[i] = -prec[i] * eps[i] - cam + prec_mu[i] * em
                d_mup[i] = -prec[n + i] * eps[n + i] + prec_mu[i] * em + prec_mu_p[i] * emp
                du[i] = prec[n + i] * eps[n + i] + prec[i] * eps[i]
                if use_cam:
                    du[i] = du[i] + cam
                w_new[i] = emp  # keep e_μ′ for the μ″ update below
            for i in range(n):
                new_q = mu[i] + dt * (mu[n + i] - kappa_mu * d_mu[i])
                new_dq = mu[n + i] + dt * (mu_pp[i] - kappa_mu * d_mup[i])
                mu[i], mu[n + i] = new_q, new_dq
            for i in range(n):
                mu_pp[i] = mu_pp[i] - dt * kappa_mu * (prec_mu_p[i] * w_new[i])
                u_aic[i] = u_aic[i] - dt * kappa_a * du[i]
            camera_model_into(cam_code, rp, dist, gp, mu[:n], False, g2, J2, w_k)
            sensory_errors_into(y, mu, g2, use_cam, n, m, e2, p2)
            q_mu = 0.0
            q_mup = 0.0
            for i in range(n):
                em2 = mu[n + i] + mu[i] - goal[i]
                emp2 = mu_pp[i] + mu[n + i]
                q_mu += prec_mu[i] * em2 * em2
                q_mup += prec_mu_p[i] * emp2 * emp2
            F = (
                quad(prec[:n], e2[:n])
                + quad(prec[n : 2 * n], e2[n : 2 * n])
                + quad(prec[2 * n :], e2[2 * n :])
                + (0.5 * q_mu + 0.5 * q_mup)
                + 0.0
                + (
                    log_det(prec[:n], p2[:n])
                    + log_det(prec[n : 2 * n], p2[n : 2 * n])
                    + log_det(prec[2 * n :], p2[2 * n :])
                    + log_det(prec_mu, ones[:n])
                    + log_det(prec_mu_p, ones[:n])
                )
            )
            u_k = u_aic
        push_command(commands, u_k, delay, u_applied)
        record_step(out_traj, out_F, out_res, k, q, dq, mu, u_applied, y, F, residual, n, m)
        plant_step(blocked[k], integ, rp, q, dq, u_applied, dt)  # 6.
        copy_into(u_prev, u_applied)


# -- the UKF baseline in the loop (reference: ftaic.baselines.ukf_loop.run_ukf_loop) ------
# umodel = (Wm, Wc, uf, q_diag, r_diag, thresholds): the sigma-point weights (2L + 1,),
# uf = [λ], diag Q (2n,), diag R (D,) and χ²_{1−α}(dof) for dof = 0..D (NaN at 0); ci and
# cf are the u-AIC's packing with the action prior off and κ_u = ∞ (u = f*).


@njit(cache=True)
def ukf_block_isolation_into(nu, bnis, bdof, idx_w, S_w, thresholds, n, m, dominance, z):
    """The sensor block with the largest NIS_s / χ²_{1−α}(dof_s) (first on ties) and its
    channel: for the encoder or velocity block the row with the largest |ν_i| / √S_ii, for
    the camera −1 (whole camera) unless one axis dominates by ``dominance``. ``z`` (D,) gets
    |ν_i| / √S_ii on the used rows, 0 elsewhere. Returns (sensor, channel); (−1, −1) when no
    block was used."""
    best, best_ratio = -1, -np.inf
    for b in range(3):
        if bdof[b] > 0:
            ratio = bnis[b] / thresholds[bdof[b]]
            if ratio > best_ratio:
                best, best_ratio = b, ratio
    if best < 0:
        return -1, -1
    for c in range(z.shape[0]):
        z[c] = 0.0
    for a in range(bdof[0] + bdof[1] + bdof[2]):
        r = idx_w[a]
        z[r] = abs(nu[r]) / math.sqrt(S_w[a, a])
    if best == 2:
        return 2, dominant_channel(z[2 * n :], m, dominance)
    base = 0 if best == 0 else n
    channel = 0
    for c in range(1, n):
        if z[base + c] > z[base + channel]:
            channel = c
    return best, channel


@njit(cache=True, nogil=True)
def run_trial_ukf(model, umodel, k_begin, k_end, sf, si, z_seg, extra_seg, out, summ):
    """Steps [k_begin, k_end) of one trial with the UKF baseline as the controlling
    estimator (the arguments as :func:`run_trial`'s, plus ``umodel``).

    Per step k: the sensors read y_k; the UKF corrects its prediction x̂_k|k−1 with y_k on the
    usable rows (finite, not excluded by recovery, camera rows only with a camera model);
    the NIS is tested against χ²_{1−α}(dof) and, in "on" mode outside the refractory window,
    an alarm isolates a block and channel (:func:`ukf_block_isolation_into`); u_k = f* (PID
    on the corrected estimate); the delayed command is applied; the UKF predicts x̂_k+1|k
    with it (one Euler step of the arm per sigma point); the plant steps."""
    n = model[4].shape[1]
    m = model[0][CI_M]
    D = 2 * n + m
    L = 2 * n
    ns = 2 * L + 1
    model = model[:2] + (own_robot(model[2]),) + model[3:]
    w_k = np.empty(model[3][0].shape[0])
    vecs = (np.empty(D), np.empty(D), np.empty(m), np.empty(D), np.empty(3), np.zeros(D))
    vecs = vecs + (np.empty(n), np.empty(n), np.empty(n))
    mats = (np.empty((m, n)), np.empty((ns, L)), np.empty((ns, L)), np.empty((L, L)))
    mats = mats + (np.zeros((ns, D)),)
    used, bdof = np.empty(D, dtype=np.bool_), np.empty(3, dtype=np.int64)
    ws = correct_workspace(L, D)
    ukf_trial_steps(model, umodel, k_begin, k_end, sf, si, z_seg, extra_seg, out, summ, w_k,
                    vecs, mats, used, bdof, ws)  # fmt: skip


@hot
def ukf_trial_steps(
    model, umodel, k_begin, k_end, sf, si, z_seg, extra_seg, out, summ, w_k, vecs, mats, used,
    bdof, ws,
):  # fmt: skip
    """The step loop of :func:`run_trial_ukf`, in preallocated buffers."""
    ci, cf, rp, gp, goals, blocked, f_int, f_flt, f_ch, ctrl = model[:10]
    sweep = model[14]
    Wm, Wc, uf, q_diag, r_diag, thresholds = umodel
    out_traj, out_F, out_res, out_fdi, out_alarm, out_mon, events = out
    n = goals.shape[1]
    m = ci[CI_M]
    D = 2 * n + m
    L = 2 * n
    ns = 2 * L + 1
    delay, integ = ci[CI_DELAY], ci[CI_INTEG]
    cam_on, cam_period = ci[CI_CAM_ON] == 1, ci[CI_CAM_PERIOD]
    cam_code, fdi_mode, split = ci[CI_CAM_MODEL], ci[CI_FDI], ci[CI_SPLIT]
    recovery, refractory = ci[CI_RECOVERY], ci[CI_REFR]
    use_cam = cam_code >= 0
    dt = cf[0]
    sig = cf[1:4]
    dist = cf[7:10]
    dominance = cf[11]
    lam = uf[0]
    nf = f_int.shape[0]
    vec, u_hist, commands, held_f = state_views(sf, n, m, delay, nf)
    q, dq, mu, mu_u, iota = vec[0], vec[1], vec[2], vec[4], vec[6]
    x, P = ukf_state_views(sf, n, m, delay, nf)
    excluded = si[SI_HELD + max(nf, 1) :]
    held_set = si[SI_HELD : SI_HELD + max(nf, 1)]
    clean, y, g2, nu, bnis, z_iso, u_new, f_star, u_applied = vecs
    J2, X, Y, L_x, Z = mats
    idx_w, zhat_w, S_w, L_w, Pxz_w, K_w, KS_w, v_w = ws
    max_events = events.shape[0]
    for k in range(k_begin, k_end):
        kz = k - k_begin
        # 1. sensors
        read_sensors_into(
            k, q, dq, z_seg[kz], extra_seg[min(kz, extra_seg.shape[0] - 1)], sig, cam_on,
            cam_period, rp, dist, f_int, f_flt, f_ch, held_f, held_set, dt, n, m, clean, y,
            g2, J2,
        )  # fmt: skip
        goal = goals[k]
        # 2. the correction of x̂_k|k−1 with y_k
        cam_used = False
        for r in range(D):
            used[r] = (not excluded[r]) and (use_cam or r < 2 * n)
            if r >= 2 * n and used[r] and np.isfinite(y[r]):
                cam_used = True
        if not sigma_points_into(x, P, lam, X, L_x):
            raise FloatingPointError("UKF: the state covariance is not positive definite")
        for i in range(ns):
            for j in range(L):
                Z[i, j] = X[i, j]
            if cam_used:  # the camera columns are read only when a camera row is used
                camera_model_into(cam_code, rp, dist, gp, X[i, :n], False, g2, J2, w_k)
                for c in range(m):
                    Z[i, 2 * n + c] = g2[c]
        nis = ukf_correct_into(
            x, P, X, Z, y, used, Wm, Wc, r_diag, x, P, nu, bnis, bdof, idx_w, zhat_w, S_w,
            L_w, Pxz_w, K_w, KS_w, v_w,
        )  # fmt: skip
        dof = bdof[0] + bdof[1] + bdof[2]
        if dof > 0 and np.isnan(nis):
            raise FloatingPointError("UKF: the innovation covariance is not positive definite")
        for j in range(L):
            mu[j] = x[j]
        # 3.-4. the NIS test, isolation and recovery
        if fdi_mode >= 2:
            thr = thresholds[dof]
            norm = nis / thr
            alarm = dof > 0 and nis > thr
            kf = k if out_fdi.shape[2] > 1 else 0
            out_fdi[0, 0, kf], out_fdi[0, 1, kf], out_fdi[0, 2, kf] = nis, thr, norm
            out_fdi[0, 3, kf] = 1.0 if alarm else 0.0
            out_alarm[k if out_alarm.shape[0] > 1 else 0] = alarm
            stream_step(summ, 0, k, split, alarm, norm, norm, sweep)
            stream_step(summ, 3, k, split, alarm, norm, norm, sweep)
            if fdi_mode == 3 and alarm and k >= si[SI_REFR]:
                sensor, channel = ukf_block_isolation_into(
                    nu, bnis, bdof, idx_w, S_w, thresholds, n, m, dominance, z_iso
                )
                if sensor >= 0:
                    si[SI_REFR] = k + refractory
                    ne = si[SI_EVENTS]
                    if ne < max_events:
                        events[ne, 0], events[ne, 1], events[ne, 2] = k, sensor, channel
                    si[SI_EVENTS] = ne + 1
                    if recovery != 2:  # channel (0) or whole sensor (1)
                        base = 0 if sensor == 0 else (n if sensor == 1 else 2 * n)
                        width = m if sensor == 2 else n
                        if channel < 0 or recovery == 1:
                            for c in range(width):
                                excluded[base + c] = True
                        else:
                            excluded[base + channel] = True
        # 5. action u_k = f* on the corrected estimate, delayed command
        uaic_action_into(ci, cf, rp, ctrl, mu, mu_u, iota, goal, u_new, f_star)
        copy_into(mu_u, u_new)
        push_command(commands, u_new, delay, u_applied)
        # the prediction x̂_k+1|k with the applied torque
        if not sigma_points_into(x, P, lam, X, L_x):
            raise FloatingPointError("UKF: the state covariance is not positive definite")
        for i in range(ns):
            integrate_into(0, rp, X[i, :n], X[i, n:], u_applied, dt, Y[i, :n], Y[i, n:])
        unscented_mean_cov_into(Y, Wm, Wc, q_diag, x, P)
        record_step(out_traj, out_F, out_res, k, q, dq, mu, u_applied, y, NAN, nu, n, m)
        plant_step(blocked[k], integ, rp, q, dq, u_applied, dt)  # 6.


@njit(cache=True, nogil=True)
def run_batch_ukf_kernel(model, umodel, k_begin, k_end, sf, si, z_seg, extra_seg, out, summ):
    """:func:`run_batch_kernel` with the UKF baseline (:func:`run_trial_ukf`)."""
    traj, F, res, fdi, alarm, mon, events = out
    for b in range(sf.shape[0]):
        run_trial_ukf(
            model,
            umodel,
            k_begin,
            k_end,
            sf[b],
            si[b],
            z_seg[b],
            extra_seg[b],
            (traj[b], F[b], res[b], fdi[b], alarm[b], mon[b], events[b]),
            summ[b],
        )


@njit(cache=True, nogil=True)
def run_batch_kernel(model, k_begin, k_end, sf, si, z_seg, extra_seg, out, summ):
    """Steps [k_begin, k_end) of trials one after another, without the GIL (the driver runs
    chunks in threads: numba's prange cannot take the tuples of arrays); every leading
    trial axis is per trial."""
    traj, F, res, fdi, alarm, mon, events = out
    for b in range(sf.shape[0]):
        run_trial(
            model,
            k_begin,
            k_end,
            sf[b],
            si[b],
            z_seg[b],
            extra_seg[b],
            (traj[b], F[b], res[b], fdi[b], alarm[b], mon[b], events[b]),
            summ[b],
        )


@njit(cache=True, nogil=True)
def uaic_step(ci, cf, rp, gp, ctrl, prec, mu, mu_u, iota, u_hist, y, goal):
    """One u-AIC step for external loops (ftaic.control.UAIC): the same compiled pieces as
    :func:`run_trial` (prediction, innovation, Eq. 15 descent, PID f*), state updated in
    place; returns the action μ_u."""
    n = goal.shape[0]
    m = ci[CI_M]
    D = 2 * n + m
    rp = own_robot(rp)
    delay, integ = ci[CI_DELAY], ci[CI_INTEG]
    pred_code, start_code, steps = ci[CI_PRED], ci[CI_START], ci[CI_STEPS]
    cam_code = ci[CI_CAM_MODEL]
    use_cam = cam_code >= 0
    dt, kappa_mu = cf[0], cf[4]
    dist = cf[7:10]
    prec_x = ctrl[0]
    w_k = np.empty(gp[0].shape[0])
    x_hat = np.empty(2 * n)
    predict_into(pred_code, integ, rp, mu, u_hist[delay], dt, n, x_hat)
    start = x_hat if start_code == 0 else mu.copy()
    g, J = np.empty(m), np.empty((m, n))
    camera_model_into(cam_code, rp, dist, gp, start[:n], True, g, J, w_k)
    eps, present = np.empty(D), np.empty(D, dtype=np.bool_)
    sensory_errors_into(y, start, g, use_cam, n, m, eps, present)
    belief_update_into(
        start, x_hat, eps, J, y, prec, prec_x, kappa_mu, dt, steps, cam_code, rp, dist, gp,
        use_cam, n, m, mu, np.empty(2 * n), np.empty(m), np.empty((m, n)), np.empty(D),
        np.empty(D, dtype=np.bool_), w_k,
    )  # fmt: skip
    new_u = np.empty(n)
    uaic_action_into(ci, cf, rp, ctrl, mu, mu_u, iota, goal, new_u, np.empty(n))
    mu_u[:] = new_u
    for j in range(delay, 0, -1):
        u_hist[j] = u_hist[j - 1]
    u_hist[0] = new_u
    return new_u
