"""Numba kernels of the closed loop; each mirrors a reference function named in its docstring.

Codes (ints) stand for the reference's strings; see :mod:`ftaic.fast.driver` for the packing.
Loops accumulate in the reference's order where it matters for round-off.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

NAN = np.nan

# -- robot: planar 2-DOF (ftaic.robots.planar2dof) -------------------------------------
# rp = [I1z, I2z, m1, m2, L1, L2, Lg1, Lg2, g, d1, d2]


@njit(cache=True)
def mass_matrix(rp, q):
    c2 = math.cos(q[1])
    I1z, I2z, m1, m2, L1, Lg1, Lg2 = rp[0], rp[1], rp[2], rp[3], rp[4], rp[6], rp[7]
    M = np.empty((2, 2))
    M[0, 0] = I1z + I2z + Lg1**2 * m1 + m2 * (L1**2 + Lg2**2 + 2 * L1 * Lg2 * c2)
    M[0, 1] = I2z + m2 * (Lg2**2 + L1 * Lg2 * c2)
    M[1, 0] = M[0, 1]
    M[1, 1] = I2z + Lg2**2 * m2
    return M


@njit(cache=True)
def bias_torque(rp, q, dq):
    """C(q, q̇) q̇ + D q̇ + G(q) (Robot.bias_torque)."""
    h = rp[4] * rp[7] * rp[3] * math.sin(q[1])
    c00, c01, c10 = -h * dq[1], -h * (dq[0] + dq[1]), h * dq[0]
    cdq0 = c00 * dq[0] + c01 * dq[1]
    cdq1 = c10 * dq[0] + 0.0 * dq[1]
    ddq0 = rp[9] * dq[0] + 0.0 * dq[1]
    ddq1 = 0.0 * dq[0] + rp[10] * dq[1]
    c1, c12 = math.cos(q[0]), math.cos(q[0] + q[1])
    g0 = rp[8] * (rp[2] * rp[6] * c1 + rp[3] * (rp[7] * c12 + rp[4] * c1))
    g1 = rp[8] * (rp[3] * rp[7] * c12)
    out = np.empty(2)
    out[0] = cdq0 + ddq0 + g0
    out[1] = cdq1 + ddq1 + g1
    return out


@njit(cache=True)
def gravity_torque(rp, q):
    c1, c12 = math.cos(q[0]), math.cos(q[0] + q[1])
    out = np.empty(2)
    out[0] = rp[8] * (rp[2] * rp[6] * c1 + rp[3] * (rp[7] * c12 + rp[4] * c1))
    out[1] = rp[8] * (rp[3] * rp[7] * c12)
    return out


@njit(cache=True)
def cholesky_solve(M, b):
    """M x = b for SPD M by Cholesky (robots.base.cholesky_solve)."""
    n = b.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        s = M[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        L[j, j] = math.sqrt(s)
        for i in range(j + 1, n):
            s = M[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    y = np.empty(n)
    for i in range(n):
        acc = 0.0
        for j in range(i):
            acc += L[i, j] * y[j]
        y[i] = (b[i] - acc) / L[i, i]
    x = np.empty(n)
    for i in range(n - 1, -1, -1):
        acc = 0.0
        for j in range(i + 1, n):
            acc += L[j, i] * x[j]
        x[i] = (y[i] - acc) / L[i, i]
    return x


@njit(cache=True)
def forward_dynamics(rp, q, dq, u):
    return cholesky_solve(mass_matrix(rp, q), u - bias_torque(rp, q, dq))


@njit(cache=True)
def integrate(code, rp, q, dq, u, dt):
    """euler (0), semi_implicit (1), rk4 (2): robots.integrators."""
    if code == 0:
        ddq = forward_dynamics(rp, q, dq, u)
        return q + dt * dq, dq + dt * ddq
    if code == 1:
        dq_next = dq + dt * forward_dynamics(rp, q, dq, u)
        return q + dt * dq_next, dq_next
    k1q, k1v = dq, forward_dynamics(rp, q, dq, u)
    k2q = dq + 0.5 * dt * k1v
    k2v = forward_dynamics(rp, q + 0.5 * dt * k1q, k2q, u)
    k3q = dq + 0.5 * dt * k2v
    k3v = forward_dynamics(rp, q + 0.5 * dt * k2q, k3q, u)
    k4q = dq + dt * k3v
    k4v = forward_dynamics(rp, q + dt * k3q, k4q, u)
    q_next = q + dt / 6.0 * (k1q + 2 * k2q + 2 * k3q + k4q)
    dq_next = dq + dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return q_next, dq_next


# -- camera: distortion, exact map, GP (sensors.camera, gp) ------------------------------


@njit(cache=True)
def end_effector(rp, q):
    p = np.empty(2)
    p[0] = rp[4] * math.cos(q[0]) + rp[5] * math.cos(q[0] + q[1])
    p[1] = rp[4] * math.sin(q[0]) + rp[5] * math.sin(q[0] + q[1])
    return p


@njit(cache=True)
def end_effector_jacobian(rp, q):
    s1, c1 = math.sin(q[0]), math.cos(q[0])
    s12, c12 = math.sin(q[0] + q[1]), math.cos(q[0] + q[1])
    J = np.empty((2, 2))
    J[0, 0] = -rp[4] * s1 - rp[5] * s12
    J[0, 1] = -rp[5] * s12
    J[1, 0] = rp[4] * c1 + rp[5] * c12
    J[1, 1] = rp[5] * c12
    return J


@njit(cache=True)
def distort(p, k):
    r2 = p[0] * p[0] + p[1] * p[1]
    scale = 1.0 + k[0] * r2 + k[1] * r2**2 + k[2] * r2**3
    return p * scale


@njit(cache=True)
def distort_jacobian(p, k):
    r2 = p[0] * p[0] + p[1] * p[1]
    scale = 1.0 + k[0] * r2 + k[1] * r2**2 + k[2] * r2**3
    ds = k[0] + 2 * k[1] * r2 + 3 * k[2] * r2**2
    J = np.empty((2, 2))
    for i in range(2):
        for j in range(2):
            J[i, j] = (scale if i == j else 0.0) + 2.0 * ds * (p[i] * p[j])
    return J


@njit(cache=True)
def exact_camera(rp, dist, q, want_jac):
    p = end_effector(rp, q)
    g = distort(p, dist)
    J = np.zeros((2, 2))
    if want_jac:
        Jd = distort_jacobian(p, dist)
        Jf = end_effector_jacobian(rp, q)
        for i in range(2):
            for j in range(2):
                J[i, j] = Jd[i, 0] * Jf[0, j] + Jd[i, 1] * Jf[1, j]
    return g, J


@njit(cache=True)
def gp_camera(X, alpha, alpha_x, theta, signal_var, y_mean, y_scale, q, want_jac):
    """GPCameraModel.mean / mean_and_jacobian: k_i = σ_f² exp(−½ Σ_j θ_j (q_j − X_ij)²)."""
    N, n = X.shape
    m = alpha.shape[1]
    k = np.empty(N)
    for i in range(N):
        quad = 0.0
        for j in range(n):
            d = q[j] - X[i, j]
            quad += theta[j] * d * d
        k[i] = signal_var * math.exp(-0.5 * quad)
    g = np.empty(m)
    J = np.zeros((m, n))
    w = np.empty(N)
    for o in range(m):
        for i in range(N):
            w[i] = k[i] * alpha[i, o]
        ka = 0.0  # sequential; NumPy sums pairwise and its exp differs by an ulp: ~1e-12
        for i in range(N):
            ka += w[i]
        g[o] = y_mean[o] + y_scale[o] * ka
        if want_jac:
            for j in range(n):
                for i in range(N):
                    w[i] = k[i] * alpha_x[o, j, i]
                mom = 0.0
                for i in range(N):
                    mom += w[i]
                J[o, j] = y_scale[o] * (-(q[j] * ka - mom) * theta[j])
    return g, J


@njit(cache=True)
def gp_table(low, step, nodes, q, want_jac):
    """TabulatedGP.mean_and_jacobian inside the box (bicubic Hermite); ok=False outside."""
    G = nodes.shape[0]
    m = nodes.shape[2]
    g = np.zeros(m)
    J = np.zeros((m, 2))
    u0, u1 = (q[0] - low[0]) / step[0], (q[1] - low[1]) / step[1]
    if not (0.0 <= u0 <= G - 1 and 0.0 <= u1 <= G - 1):
        return g, J, False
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
    return g, J, True


@njit(cache=True)
def camera_model(cam_code, rp, dist, gp, q, want_jac, m, n):
    """The controller's observation model: 0 GP, 2 tabulated GP (exact GP outside its
    box), 1 exact camera, −1 none (zeros)."""
    if cam_code == 2:
        g, J, ok = gp_table(gp[7], gp[8], gp[9], q, want_jac)
        if ok:
            return g, J
    if cam_code == 0 or cam_code == 2:
        return gp_camera(gp[0], gp[1], gp[2], gp[3], gp[4][0], gp[5], gp[6], q, want_jac)
    if cam_code == 1:
        return exact_camera(rp, dist, q, want_jac)
    return np.zeros(m), np.zeros((m, n))


# -- sensors and faults (sensors.suite, sensors.faults) ---------------------------------
# f_int rows: sensor (0 enc, 1 vel, 2 cam), kind (0 freeze, 1 bias, 2 drift, 3 gain,
# 4 noise, 5 dropout), k_start, k_end; f_flt rows: value, rate, sigma; f_ch: channel mask


@njit(cache=True)
def read_sensors(
    k,
    q,
    dq,
    z,
    extra,
    sig,
    cam_on,
    cam_period,
    rp,
    dist,
    f_int,
    f_flt,
    f_ch,
    held,
    held_set,
    dt,
    n,
    m,
):
    D = 2 * n + m
    clean = np.empty(D)
    y = np.empty(D)
    for j in range(n):
        clean[j] = q[j]
        clean[n + j] = dq[j]
        y[j] = q[j] + sig[0] * z[j]
        y[n + j] = dq[j] + sig[1] * z[n + j]
    if cam_on:
        cv, _ = exact_camera(rp, dist, q, False)
        for c in range(m):
            clean[2 * n + c] = cv[c]
            y[2 * n + c] = cv[c] + sig[2] * z[2 * n + c]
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
        if kind == 0 and (not held_set[f] or k == k0):
            for c in range(width):
                held[f, c] = y[base + c]
            held_set[f] = True
        for c in range(width):
            if not f_ch[f, c]:
                continue
            i = base + c
            if kind == 0:
                y[i] = held[f, c]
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
    return y


# -- estimation and control (inference.*) -----------------------------------------------


@njit(cache=True)
def sensory_errors(y, mu_q, mu_dq, g, use_cam, n, m):
    """(ε, present) stacked [yq, yq̇, yv]; missing channels 0 (inference.base.sensory_errors)."""
    D = 2 * n + m
    eps = np.zeros(D)
    present = np.zeros(D, dtype=np.bool_)
    for j in range(n):
        if np.isfinite(y[j]):
            eps[j] = y[j] - mu_q[j]
            present[j] = True
        if np.isfinite(y[n + j]):
            eps[n + j] = y[n + j] - mu_dq[j]
            present[n + j] = True
    if use_cam:
        for c in range(m):
            if np.isfinite(y[2 * n + c]):
                eps[2 * n + c] = y[2 * n + c] - g[c]
                present[2 * n + c] = True
    return eps, present


@njit(cache=True)
def predict(pred_code, integ, rp, mu, u_applied, dt, n):
    """Eq. (12) constant velocity (0), or one model step with the applied torque (1)."""
    if pred_code == 1:
        q1, dq1 = integrate(integ, rp, mu[:n], mu[n:], u_applied, dt)
        out = np.empty(2 * n)
        out[:n] = q1
        out[n:] = dq1
        return out
    out = np.empty(2 * n)
    for j in range(n):
        out[j] = mu[j] + dt * mu[n + j]
        out[n + j] = mu[n + j]
    return out


@njit(cache=True)
def belief_update(
    start, x_hat, eps, J, y, prec, prec_x, kappa, dt, steps, cam_code, rp, dist, gp, use_cam, n, m
):
    """Eq. (15): ``steps`` gradient steps from ``start`` (inference.estimator.update)."""
    mu = start.copy()
    e, Jv = eps, J
    for it in range(steps):
        if it > 0:
            g, Jv = camera_model(cam_code, rp, dist, gp, mu[:n], True, m, n)
            e, _ = sensory_errors(y, mu[:n], mu[n:], g, use_cam, n, m)
        new = np.empty(2 * n)
        for i in range(n):
            cam = 0.0
            for o in range(m):
                cam += Jv[o, i] * (prec[2 * n + o] * e[2 * n + o])
            gq = -prec[i] * e[i] - cam + prec_x[i] * (mu[i] - x_hat[i])
            gdq = -prec[n + i] * e[n + i] + prec_x[n + i] * (mu[n + i] - x_hat[n + i])
            new[i] = mu[i] - dt * kappa * gq
            new[n + i] = mu[n + i] - dt * kappa * gdq
        mu = new
    return mu


@njit(cache=True)
def log_det(prec, present):
    s = 0.0
    for i in range(prec.shape[0]):
        if prec[i] > 0 and present[i]:
            s += math.log(prec[i])
    return -0.5 * s


@njit(cache=True)
def quad(prec, e):
    s = 0.0
    for i in range(e.shape[0]):
        s += prec[i] * e[i] * e[i]
    return 0.5 * s


@njit(cache=True)
def matvec(A, x):
    r, c = A.shape
    out = np.empty(r)
    for i in range(r):
        s = 0.0
        for j in range(c):
            s += A[i, j] * x[j]
        out[i] = s
    return out


# -- diagnosis (diagnosis.residual_test, isolation, fdi) --------------------------------


@njit(cache=True)
def chol_lower(C):
    d = C.shape[0]
    L = np.zeros((d, d))
    for j in range(d):
        s = C[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        L[j, j] = math.sqrt(s)
        for i in range(j + 1, d):
            s = C[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    return L


@njit(cache=True)
def evaluate_test(
    k, residual, excluded, chans, mean, cov, W, sd, ok, static, alpha, literal, level
):
    """ResidualTest.evaluate for one trial: (d2, n_r, threshold, normalized, alarm, z)."""
    d = chans.shape[0]
    i = 0 if static else k
    r = np.empty(d)
    present = np.zeros(d, dtype=np.bool_)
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
        idx = np.empty(nr, dtype=np.int64)
        t = 0
        for c in range(d):
            if present[c]:
                idx[t] = c
                t += 1
        C = np.empty((nr, nr))
        tr = 0.0
        for a in range(nr):
            tr += cov[i, idx[a], idx[a]]
        for a in range(nr):
            for b in range(nr):
                C[a, b] = 0.5 * (cov[i, idx[a], idx[b]] + cov[i, idx[b], idx[a]])
            C[a, a] += 1e-12 * (tr / nr) + 1e-300
        L = chol_lower(C)
        zz = np.empty(nr)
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
    z = np.zeros(d)
    for c in range(d):
        if present[c]:
            v = (r[c] - mean[i, c]) / sd[i, c]
            if np.isnan(v):
                v = 0.0
            elif np.isinf(v):  # as np.nan_to_num
                v = 1.7976931348623157e308 if v > 0 else -1.7976931348623157e308
            z[c] = v
    return d2, nr, threshold, normalized, alarm, z


@njit(cache=True)
def dominant_channel(z, dominance):
    best = 0
    for c in range(1, z.shape[0]):
        if abs(z[c]) > abs(z[best]):
            best = c
    if z.shape[0] == 1:
        return best
    second = -np.inf
    for c in range(z.shape[0]):
        if c != best and abs(z[c]) > second:
            second = abs(z[c])
    return best if abs(z[best]) >= dominance * second else -1


@njit(cache=True)
def zero_channel(prec, sensor, channel, n, m):
    base = 0 if sensor == 0 else (n if sensor == 1 else 2 * n)
    width = m if sensor == 2 else n
    if channel < 0:
        for c in range(width):
            prec[base + c] = 0.0
    else:
        prec[base + channel] = 0.0


@njit(cache=True)
def uaic_action(ci, cf, rp, ctrl, mu, mu_u, iota, goal):
    """ι update, f* = PID on the beliefs and μ_u, Eq. (15)–(17) (UAIC.goal_steering and
    UAIC.action); ``iota`` is updated in place. Returns (μ_u, f*)."""
    n = goal.shape[0]
    dt, kappa_u = cf[0], cf[5]
    prec_u, kp, kd, ki, i_max = ctrl[1], ctrl[2], ctrl[3], ctrl[4], ctrl[5]
    ap_prec, ap_u = ctrl[6], ctrl[7]
    err = goal - mu[:n]
    for j in range(n):
        v = min(iota[j] + dt * err[j], i_max[j])
        if ci[9] == 0:  # symmetric clamp
            v = max(v, -i_max[j])
        iota[j] = v
    f_star = matvec(kp, err) + matvec(kd, -mu[n:]) + matvec(ki, iota)
    prior_kind = ci[10]
    u_ff = np.zeros(n)
    if prior_kind == 1:
        u_ff = gravity_torque(rp, goal)
    elif prior_kind == 0:
        u_ff = ap_u.copy()
    if np.isinf(kappa_u):
        if prior_kind < 0:
            return f_star, f_star
        return (prec_u * f_star + ap_prec * u_ff) / (prec_u + ap_prec), f_star
    grad = prec_u * (mu_u - f_star)
    if prior_kind >= 0:
        grad = grad + ap_prec * (mu_u - u_ff)
    return mu_u - dt * kappa_u * grad, f_star


# -- one trial of the closed loop (sim.closed_loop.run_batch, SPEC §13) ----------------
# ci (ints): 0 K, 1 delay, 2 integrator, 3 camera on, 4 camera period, 5 controller
# (0 uaic, 1 aic), 6 prediction, 7 belief start (0 prediction, 1 previous), 8 belief steps,
# 9 i_clamp (0 symmetric, 1 upper), 10 action prior (-1 none, 0 constant, 1 gravity),
# 11 camera model (-1 none, 0 GP, 1 exact), 12 free energy, 13 fdi mode (0 off, 1 monitor,
# 2 test, 3 on), 14 method (0 chebyshev, 1 static), 15 recovery (0 channel, 1 sensor,
# 2 none), 16 literal form, 17 exclusion steps, 18 refractory steps, 19 F_p/F_v prediction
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


@njit(cache=True, nogil=True)
def run_trial(
    ci,
    cf,
    rp,
    gp,
    q0,
    dq0,
    goals,
    blocked,
    z_all,
    extra_all,
    f_int,
    f_flt,
    f_ch,
    ctrl,
    prec0,
    tests,
    test_on,
    test_static,
    test_level,
    out_traj,
    out_F,
    out_res,
    out_fdi,
    out_alarm,
    out_mon,
    events,
):
    """One trial. ctrl = (prec_x, prec_u, kp, kd, ki, i_max, ap_prec, ap_u, prec_mu,
    prec_mu_p, fp_prec_x, fp_prec, fv_prec); tests[t] = (chans, mean, cov, W, sd, ok) for
    t = controller, proprioceptive, visual. Returns the number of isolation events."""
    n = q0.shape[0]
    m = 2
    D = 2 * n + m
    K, delay, integ = ci[CI_K], ci[CI_DELAY], ci[CI_INTEG]
    cam_on, cam_period, ctrl_type = ci[CI_CAM_ON] == 1, ci[CI_CAM_PERIOD], ci[CI_CTRL]
    pred_code, start_code, steps = ci[CI_PRED], ci[CI_START], ci[CI_STEPS]
    cam_code, fe, fdi_mode, method = ci[CI_CAM_MODEL], ci[CI_FE] == 1, ci[CI_FDI], ci[CI_METHOD]
    use_cam = cam_code >= 0
    dt = cf[0]
    sig = cf[1:4]
    dist = cf[7:10]
    kappa_mu, kappa_a = cf[4], cf[6]
    prec_x, prec_u, prec_mu, prec_mu_p = ctrl[0], ctrl[1], ctrl[8], ctrl[9]
    fp_prec_x, fp_prec, fv_prec = ctrl[10], ctrl[11].copy(), ctrl[12].copy()
    prec = prec0.copy()
    q, dq = q0.copy(), dq0.copy()
    # controller state
    mu = np.empty(2 * n)
    mu[:n], mu[n:] = q0, dq0
    if ctrl_type == 1:
        mu[n:] = 0.0
    mu_pp = np.zeros(n)
    mu_u = np.zeros(n)
    u_aic = np.zeros(n)
    iota = np.zeros(n)
    u_hist = np.zeros((delay + 1, n))
    commands = np.zeros((delay + 1, n))
    # fdi state
    mu_p = np.empty(2 * n)
    mu_p[:n], mu_p[n:] = q0, dq0
    mu_v = mu_p.copy()
    excluded = np.zeros(D, dtype=np.bool_)
    excl_count = 0
    refractory_until = 0
    n_events = 0
    nf = f_int.shape[0]
    held = np.zeros((max(nf, 1), max(n, m)))
    held_set = np.zeros(max(nf, 1), dtype=np.bool_)
    u_applied_prev = np.zeros(n)
    for k in range(K):
        y = read_sensors(
            k,
            q,
            dq,
            z_all[k],
            extra_all[min(k, extra_all.shape[0] - 1)],
            sig,
            cam_on,
            cam_period,
            rp,
            dist,
            f_int,
            f_flt,
            f_ch,
            held,
            held_set,
            dt,
            n,
            m,
        )
        goal = goals[k]
        # 2. prediction and innovation of the controlling estimator
        if ctrl_type == 0:
            x_hat = predict(pred_code, integ, rp, mu, u_hist[delay], dt, n)
            start = x_hat if start_code == 0 else mu
        else:
            x_hat = mu
            start = mu
        g, J = camera_model(cam_code, rp, dist, gp, start[:n], True, m, n)
        eps, present = sensory_errors(y, start[:n], start[n:], g, use_cam, n, m)
        residual = np.empty(D)
        for c in range(D):
            residual[c] = eps[c] if present[c] else NAN
        # 3.-4. FDI
        if fdi_mode > 0:
            xp = predict(ci[CI_FPRED], integ, rp, mu_p, u_applied_prev, dt, n)
            sp = xp if start_code == 0 else mu_p
            zeros_g, zeros_J = np.zeros(m), np.zeros((m, n))
            ep, prp = sensory_errors(y, sp[:n], sp[n:], zeros_g, False, n, m)
            res_p = np.empty(D)
            for c in range(D):
                res_p[c] = ep[c] if prp[c] else NAN
            mu_p = belief_update(
                sp,
                xp,
                ep,
                zeros_J,
                y,
                fp_prec,
                fp_prec_x,
                cf[12],
                dt,
                steps,
                -1,
                rp,
                dist,
                gp,
                False,
                n,
                m,
            )
            res_v = np.full(D, NAN)
            if cam_on:
                xv = predict(ci[CI_FPRED], integ, rp, mu_v, u_applied_prev, dt, n)
                sv = xv if start_code == 0 else mu_v
                gv, Jv = camera_model(cam_code, rp, dist, gp, sv[:n], True, m, n)
                ev, prv = sensory_errors(y, sv[:n], sv[n:], gv, True, n, m)
                for c in range(D):
                    res_v[c] = ev[c] if prv[c] else NAN
                mu_v = belief_update(
                    sv,
                    xv,
                    ev,
                    Jv,
                    y,
                    fv_prec,
                    fp_prec_x,
                    cf[12],
                    dt,
                    steps,
                    cam_code,
                    rp,
                    dist,
                    gp,
                    True,
                    n,
                    m,
                )
            if fdi_mode == 1:
                ch_c = tests[0][0]
                for c in range(ch_c.shape[0]):
                    out_mon[0, k, c] = residual[ch_c[c]]
                for c in range(2 * n):
                    out_mon[1, k, c] = res_p[c]
                for c in range(m):
                    out_mon[2, k, c] = res_v[2 * n + c]
            elif method == 1:  # the earlier work's static test on ε_sᵀε_s
                spe = np.zeros(3)
                for c in range(D):
                    v = residual[c] if np.isfinite(residual[c]) else 0.0
                    spe[0 if c < n else (1 if c < 2 * n else 2)] += v * v
                best, alarm_any, best_ratio = -1, False, -np.inf
                for s_ in range(3):
                    ratio = spe[s_] / cf[13 + s_]
                    if ratio > best_ratio:
                        best_ratio, best = ratio, s_
                    if ratio > 1.0:
                        alarm_any = True
                out_fdi[0, 0, k] = spe[0] + spe[1] + spe[2]
                out_fdi[0, 1, k] = NAN
                out_fdi[0, 2, k] = best_ratio
                out_fdi[0, 3, k] = 1.0 if alarm_any else 0.0
                out_alarm[k] = alarm_any
                if alarm_any and fdi_mode == 3:
                    events[n_events, 0], events[n_events, 1], events[n_events, 2] = k, best, -1
                    n_events += 1
                    if ci[CI_RECOVERY] != 2:
                        zero_channel(prec, best, -1, n, m)
            else:
                res_all = (residual, res_p, res_v)
                alarms = np.zeros(3, dtype=np.bool_)
                norms = np.zeros(3)
                zs_p = np.zeros(2 * n)
                zs_v = np.zeros(m)
                zs_c_cam = np.zeros(m)
                for t in range(3):
                    if not test_on[t]:
                        continue
                    chans, mean, cov, W, sd, ok = tests[t]
                    d2, nr, thr, nz, al, zt = evaluate_test(
                        k,
                        res_all[t],
                        excluded,
                        chans,
                        mean,
                        cov,
                        W,
                        sd,
                        ok,
                        test_static[t],
                        cf[10],
                        ci[CI_LITERAL] == 1,
                        test_level[t],
                    )
                    out_fdi[t, 0, k], out_fdi[t, 1, k], out_fdi[t, 2, k] = d2, thr, nz
                    out_fdi[t, 3, k] = 1.0 if al else 0.0
                    alarms[t] = al
                    # as np.nan_to_num: NaN → 0, ±inf → ±max float
                    norms[t] = 0.0 if np.isnan(nz) else min(nz, 1.7976931348623157e308)
                    if t == 0 and chans.shape[0] > 2 * n:
                        zs_c_cam[:] = zt[2 * n :]
                    elif t == 1:
                        zs_p[:] = zt
                    elif t == 2:
                        zs_v[:] = zt
                alarm = alarms[0] or alarms[1] or alarms[2]
                out_alarm[k] = alarm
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
                        channel = dominant_channel(zs_v, cf[11])
                    silent = (not ap) and (not av)
                    if silent and (excl_count > 0 or ac):
                        excl_count += 1
                    else:
                        excl_count = 0
                    if excl_count > ci[CI_EXCL]:
                        excl_count = 0
                        sensor = 2
                        channel = dominant_channel(zs_c_cam, cf[11])
                    if k < refractory_until:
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
                        refractory_until = k + ci[CI_REFR]
                        events[n_events, 0], events[n_events, 1] = k, sensor
                        events[n_events, 2] = channel
                        n_events += 1
                        if ci[CI_RECOVERY] != 2:
                            zero_channel(
                                prec, sensor, -1 if ci[CI_RECOVERY] == 1 else channel, n, m
                            )
        # 5. belief update and action
        F = NAN
        if ctrl_type == 0:
            mu = belief_update(
                start,
                x_hat,
                eps,
                J,
                y,
                prec,
                prec_x,
                kappa_mu,
                dt,
                steps,
                cam_code,
                rp,
                dist,
                gp,
                use_cam,
                n,
                m,
            )
            new_u, f_star = uaic_action(ci, cf, rp, ctrl, mu, mu_u, iota, goal)
            if fe:
                g2, _ = camera_model(cam_code, rp, dist, gp, mu[:n], False, m, n)
                e2, p2 = sensory_errors(y, mu[:n], mu[n:], g2, use_cam, n, m)
                ex = mu - x_hat
                eu = new_u - f_star
                ones = np.ones(2 * n, dtype=np.bool_)
                F = (
                    quad(prec[:n], e2[:n])
                    + quad(prec[n : 2 * n], e2[n : 2 * n])
                    + quad(prec[2 * n :], e2[2 * n :])
                    + quad(prec_x, ex)
                    + quad(prec_u, eu)
                    + (
                        log_det(prec[:n], p2[:n])
                        + log_det(prec[n : 2 * n], p2[n : 2 * n])
                        + log_det(prec[2 * n :], p2[2 * n :])
                        + log_det(prec_x, ones)
                        + log_det(prec_u, ones[:n])
                    )
                )
            mu_u = new_u
            for j in range(delay, 0, -1):
                u_hist[j] = u_hist[j - 1]
            u_hist[0] = mu_u
            u_k = mu_u
        else:
            em = mu[n:] + mu[:n] - goal
            emp = mu_pp + mu[n:]
            d_mu = np.empty(n)
            d_mup = np.empty(n)
            du = np.empty(n)
            for i in range(n):
                cam = 0.0
                for o in range(m):
                    cam += J[o, i] * (prec[2 * n + o] * eps[2 * n + o])
                d_mu[i] = -prec[i] * eps[i] - cam + prec_mu[i] * em[i]
                d_mup[i] = -prec[n + i] * eps[n + i] + prec_mu[i] * em[i] + prec_mu_p[i] * emp[i]
                du[i] = prec[n + i] * eps[n + i] + prec[i] * eps[i]
                if use_cam:
                    du[i] = du[i] + cam
            new_mu = np.empty(2 * n)
            for i in range(n):
                new_mu[i] = mu[i] + dt * (mu[n + i] - kappa_mu * d_mu[i])
                new_mu[n + i] = mu[n + i] + dt * (mu_pp[i] - kappa_mu * d_mup[i])
            mu_pp = mu_pp - dt * kappa_mu * (prec_mu_p * emp)
            mu = new_mu
            u_aic = u_aic - dt * kappa_a * du
            g2, _ = camera_model(cam_code, rp, dist, gp, mu[:n], False, m, n)
            e2, p2 = sensory_errors(y, mu[:n], mu[n:], g2, use_cam, n, m)
            em2 = mu[n:] + mu[:n] - goal
            emp2 = mu_pp + mu[n:]
            ones = np.ones(n, dtype=np.bool_)
            F = (
                quad(prec[:n], e2[:n])
                + quad(prec[n : 2 * n], e2[n : 2 * n])
                + quad(prec[2 * n :], e2[2 * n :])
                + (quad(prec_mu, em2) + quad(prec_mu_p, emp2))
                + 0.0
                + (
                    log_det(prec[:n], p2[:n])
                    + log_det(prec[n : 2 * n], p2[n : 2 * n])
                    + log_det(prec[2 * n :], p2[2 * n :])
                    + log_det(prec_mu, ones)
                    + log_det(prec_mu_p, ones)
                )
            )
            u_k = u_aic
        for j in range(delay, 0, -1):
            commands[j] = commands[j - 1]
        commands[0] = u_k
        u_applied = commands[delay].copy()
        # 7. record
        kr = k if out_traj.shape[1] > 1 else 0  # length-1 outputs: nothing is kept
        kf = k if out_F.shape[0] > 1 else 0
        ks = k if out_res.shape[0] > 1 else 0
        for j in range(n):
            out_traj[0, kr, j] = q[j]
            out_traj[1, kr, j] = dq[j]
            out_traj[2, kr, j] = mu[j]
            out_traj[3, kr, j] = mu[n + j]
            out_traj[4, kr, j] = u_applied[j]
            out_traj[5, kr, j] = y[j]
            out_traj[6, kr, j] = y[n + j]
        for c in range(m):
            out_traj[7, kr, c] = y[2 * n + c]
        out_F[kf] = F
        for c in range(D):
            out_res[ks, c] = residual[c]
        # 6. plant
        if blocked[k]:
            dq = np.zeros(n)
        else:
            q, dq = integrate(integ, rp, q, dq, u_applied, dt)
        u_applied_prev = u_applied
    return n_events


@njit(cache=True, nogil=True)
def run_batch_kernel(
    ci,
    cf,
    rp,
    gp,
    q0,
    dq0,
    goals,
    blocked,
    z_all,
    extra_all,
    f_int,
    f_flt,
    f_ch,
    ctrl,
    prec0,
    tests,
    test_on,
    test_static,
    test_level,
    out_traj,
    out_F,
    out_res,
    out_fdi,
    out_alarm,
    out_mon,
    events,
    n_events,
):
    """Trials one after another, without the GIL (the driver runs chunks in threads: numba's
    prange cannot take the tuples of arrays); every leading trial axis is per trial."""
    for b in range(z_all.shape[0]):
        n_events[b] = run_trial(
            ci,
            cf,
            rp,
            gp,
            q0,
            dq0,
            goals,
            blocked,
            z_all[b],
            extra_all[b],
            f_int,
            f_flt,
            f_ch,
            ctrl,
            prec0,
            tests,
            test_on,
            test_static,
            test_level,
            out_traj[b],
            out_F[b],
            out_res[b],
            out_fdi[b],
            out_alarm[b],
            out_mon[b],
            events[b],
        )


@njit(cache=True, nogil=True)
def uaic_step(ci, cf, rp, gp, ctrl, prec, mu, mu_u, iota, u_hist, y, goal):
    """One u-AIC step for external loops (ftaic.control.UAIC): the same compiled pieces as
    :func:`run_trial` (prediction, innovation, Eq. 15 descent, PID f*), state updated in
    place; returns the action μ_u."""
    n = goal.shape[0]
    m = 2
    delay, integ = ci[CI_DELAY], ci[CI_INTEG]
    pred_code, start_code, steps = ci[CI_PRED], ci[CI_START], ci[CI_STEPS]
    cam_code = ci[CI_CAM_MODEL]
    use_cam = cam_code >= 0
    dt, kappa_mu = cf[0], cf[4]
    dist = cf[7:10]
    prec_x = ctrl[0]
    x_hat = predict(pred_code, integ, rp, mu, u_hist[delay], dt, n)
    start = x_hat if start_code == 0 else mu.copy()
    g, J = camera_model(cam_code, rp, dist, gp, start[:n], True, m, n)
    eps, _ = sensory_errors(y, start[:n], start[n:], g, use_cam, n, m)
    new_mu = belief_update(
        start,
        x_hat,
        eps,
        J,
        y,
        prec,
        prec_x,
        kappa_mu,
        dt,
        steps,
        cam_code,
        rp,
        dist,
        gp,
        use_cam,
        n,
        m,
    )
    new_u, _ = uaic_action(ci, cf, rp, ctrl, new_mu, mu_u, iota, goal)
    mu[:] = new_mu
    mu_u[:] = new_u
    for j in range(delay, 0, -1):
        u_hist[j] = u_hist[j - 1]
    u_hist[0] = new_u
    return new_u
