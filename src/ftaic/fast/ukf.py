r"""The UKF baseline in the compiled loop (twins of :mod:`ftaic.baselines.ukf`).

Everything here writes into caller-provided buffers and allocates nothing (except
:func:`weights`, called once): the closed-loop kernel runs this at 1 kHz.

1. ``sigma_points_into(x, P, lam, X, L)`` — the sigma points of the current belief;
2. predict (:func:`ukf_predict_into`): ``Y[i] = f(X[i], u)``, then
   ``unscented_mean_cov_into(Y, Wm, Wc, Q_diag, x, P)``;
3. update (:func:`ukf_correct_step`): ``sigma_points_into`` of the predicted belief,
   ``Z[i] = h(X[i])``, then ``nis = ukf_correct_into(ukf, work, x, P, y)``.

Shapes: state L = 2n, S = 2L + 1 sigma points, measurement m = 2n + task_dim (the stacked
[y_q, y_q̇, y_v]). The equations are in :mod:`ftaic.baselines.ukf`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ftaic.fast.layouts import NO_CAMERA
from ftaic.fast.robot import integrate_into
from ftaic.fast.uaic import observe_into
from ftaic.jit import hot, inlined


@njit(cache=True)
def weights(n, alpha, beta, kappa, Wm_out, Wc_out):
    r"""Scaled-UT weights for a state of dimension ``n``; returns λ = α²(n + κ) − n.

    ``Wm_out``, ``Wc_out``: (2n + 1,). W^m_0 = λ/(n + λ), W^c_0 = W^m_0 + 1 − α² + β,
    W_i = 1/(2(n + λ)) for i ≥ 1.
    """
    lam = alpha * alpha * (n + kappa) - n
    w = 0.5 / (n + lam)
    for i in range(2 * n + 1):
        Wm_out[i] = w
        Wc_out[i] = w
    Wm_out[0] = lam / (n + lam)
    Wc_out[0] = Wm_out[0] + 1.0 - alpha * alpha + beta
    return lam


@hot
def _cholesky_into(A, off, d, scale, L_out):
    """Lower Cholesky of scale·A[off:off+d, off:off+d] into L_out[:d, :d]; False if not PD."""
    for j in range(d):
        s = scale * A[off + j, off + j]
        for k in range(j):
            s -= L_out[j, k] * L_out[j, k]
        if not s > 0.0:
            return False
        L_out[j, j] = math.sqrt(s)
        for i in range(j + 1, d):
            s = scale * A[off + i, off + j]
            for k in range(j):
                s -= L_out[i, k] * L_out[j, k]
            L_out[i, j] = s / L_out[j, j]
        for i in range(j):
            L_out[i, j] = 0.0
    return True


@hot
def _forward_into(L, d, b, off, y_out):
    """Solve L y = b[off:off+d] (L lower, d×d) into y_out[:d]."""
    for i in range(d):
        acc = b[off + i]
        for k in range(i):
            acc -= L[i, k] * y_out[k]
        y_out[i] = acc / L[i, i]


@hot
def _backward_inplace(L, d, y):
    """Solve Lᵀ x = y[:d] in place (L lower)."""
    for i in range(d - 1, -1, -1):
        acc = y[i]
        for k in range(i + 1, d):
            acc -= L[k, i] * y[k]
        y[i] = acc / L[i, i]


@hot
def _nis_block(S, off, d, nu, L_w, v_w):
    """ν[off:off+d]ᵀ S[off:off+d, off:off+d]⁻¹ ν[off:off+d] = ‖L⁻¹ν‖² (NaN if not PD)."""
    if not _cholesky_into(S, off, d, 1.0, L_w):
        return np.nan
    _forward_into(L_w, d, nu, off, v_w)
    acc = 0.0
    for i in range(d):
        acc += v_w[i] * v_w[i]
    return acc


@hot
def sigma_points_into(x, P, lam, X_out, L_work):
    """Sigma points of (x, P): X_0 = x, X_{1+i} = x + s_i, X_{1+L+i} = x − s_i.

    s_i are the columns of the lower Cholesky factor of (L + λ) P, computed into
    ``L_work``. Shapes: x (L,), P (L, L), X_out (2L + 1, L), L_work (L, L). Returns False
    (X_out unusable) when (L + λ) P is not positive definite.
    """
    nx = x.shape[0]
    if not _cholesky_into(P, 0, nx, nx + lam, L_work):
        return False
    for j in range(nx):
        X_out[0, j] = x[j]
    for i in range(nx):
        for j in range(nx):
            X_out[1 + i, j] = x[j] + L_work[j, i]
            X_out[1 + nx + i, j] = x[j] - L_work[j, i]
    return True


@hot
def unscented_mean_cov_into(Y, Wm, Wc, noise_diag, mean_out, cov_out):
    """ȳ = Σ_i W^m_i Y_i and Σ_i W^c_i (Y_i − ȳ)(Y_i − ȳ)ᵀ + diag(noise_diag).

    Y (S, d) (rows = sigma points); Wm, Wc (S,); noise_diag (d,); mean_out (d,);
    cov_out (d, d). The outputs may be the belief's own buffers (x, P): Y is only read.
    """
    ns, d = Y.shape
    for j in range(d):
        acc = 0.0
        for i in range(ns):
            acc += Wm[i] * Y[i, j]
        mean_out[j] = acc
    for j in range(d):
        for k in range(j + 1):
            acc = 0.0
            for i in range(ns):
                acc += (Y[i, j] - mean_out[j]) * (Wc[i] * (Y[i, k] - mean_out[k]))
            cov_out[j, k] = acc
            cov_out[k, j] = acc
        cov_out[j, j] += noise_diag[j]


@hot
def _compact_used_rows(work, z, n):
    """The rows that enter the correction (used and finite) into ``work.idx``, ν ← NaN, and
    each block's count (dof); returns their number d."""
    d = 0
    for r in range(z.shape[0]):
        work.nu[r] = np.nan
        if work.used[r] and math.isfinite(z[r]):
            work.idx[d] = r
            d += 1
    for b in range(3):
        work.block_nis[b] = np.nan
        work.block_dof[b] = 0
    for a in range(d):
        r = work.idx[a]
        work.block_dof[0 if r < n else (1 if r < 2 * n else 2)] += 1
    return d


@hot
def _innovation_moments(ukf, work, x, z, d):
    """ẑ, S = Σ W^c (Z − ẑ)(Z − ẑ)ᵀ + R and P_xz on the d used rows, and ν = z − ẑ
    (``work.zhat`` holds the compacted ν on return)."""
    X, Z, Wm, Wc, idx = work.X, work.Z, ukf.Wm, ukf.Wc, work.idx
    ns, nx = X.shape
    for a in range(d):
        acc = 0.0
        for i in range(ns):
            acc += Wm[i] * Z[i, idx[a]]
        work.zhat[a] = acc
    for a in range(d):
        ra = idx[a]
        for c in range(a + 1):
            rc = idx[c]
            acc = 0.0
            for i in range(ns):
                acc += (Z[i, ra] - work.zhat[a]) * (Wc[i] * (Z[i, rc] - work.zhat[c]))
            work.S[a, c] = acc
            work.S[c, a] = acc
        work.S[a, a] += ukf.r_diag[ra]
    for j in range(nx):
        for a in range(d):
            acc = 0.0
            for i in range(ns):
                acc += (X[i, j] - x[j]) * (Wc[i] * (Z[i, idx[a]] - work.zhat[a]))
            work.Pxz[j, a] = acc
    for a in range(d):
        work.nu[idx[a]] = z[idx[a]] - work.zhat[a]
    for a in range(d):
        work.zhat[a] = work.nu[idx[a]]


@hot
def _posterior_into(work, x, P, d):
    """NIS = νᵀS⁻¹ν, K = P_xz S⁻¹, x += K ν, P ← sym(P − (K S) Kᵀ); NaN if S is not PD."""
    nx = x.shape[0]
    S, L_w, v_w, K_w, KS_w, nu = work.S, work.L_S, work.v, work.K, work.KS, work.zhat
    if not _cholesky_into(S, 0, d, 1.0, L_w):
        return np.nan
    _forward_into(L_w, d, nu, 0, v_w)
    nis = 0.0
    for a in range(d):
        nis += v_w[a] * v_w[a]
    for i in range(nx):
        for a in range(d):  # L w = P_xz[i]ᵀ
            acc = work.Pxz[i, a]
            for c in range(a):
                acc -= L_w[a, c] * v_w[c]
            v_w[a] = acc / L_w[a, a]
        _backward_inplace(L_w, d, v_w)
        for a in range(d):
            K_w[i, a] = v_w[a]
    for i in range(nx):
        acc = 0.0
        for a in range(d):
            acc += K_w[i, a] * nu[a]
        x[i] = x[i] + acc
    for i in range(nx):
        for c in range(d):
            acc = 0.0
            for a in range(d):
                acc += K_w[i, a] * S[a, c]
            KS_w[i, c] = acc
    for i in range(nx):
        for j in range(i + 1):
            acc_ij = 0.0
            acc_ji = 0.0
            for c in range(d):
                acc_ij += KS_w[i, c] * K_w[j, c]
                acc_ji += KS_w[j, c] * K_w[i, c]
            sym = 0.5 * ((P[i, j] - acc_ij) + (P[j, i] - acc_ji))
            P[i, j] = sym
            P[j, i] = sym
    return nis


@hot
def ukf_correct_into(ukf, work, x, P, z):
    r"""The UKF correction on the usable rows; returns NIS = νᵀS⁻¹ν (NaN if none usable).

    x (L,), P (L, L): the predicted belief, replaced by the posterior. ``work`` (a
    :class:`~ftaic.fast.workspace.UKFWork`): X (S, L) the predicted belief's sigma points
    (:func:`sigma_points_into`); Z (S, m) the measurement sigma points h(X_i) (unusable
    columns are not read); used (m,) bool, False = excluded (a row enters iff used and z
    finite); z (m,) the reading, NaN = missing. Weights and diag R from ``ukf``.

    Outputs in ``work``: nu (m,) the innovation, NaN on unused rows; block_nis (3,) and
    block_dof (3,) the NIS and dof of the encoder (rows 0..n−1), velocity (n..2n−1) and
    camera (2n..m−1) blocks, each with its own diagonal block of S (NaN / 0 when unused).
    Scratch: idx, zhat, S, L_S, Pxz, K, KS, v; only their leading dof-sized parts are used,
    S[:d, :d] holds S on the used rows on return.

    Equations: ẑ = Σ W^m_i Z_i, S = Σ W^c_i (Z_i − ẑ)(Z_i − ẑ)ᵀ + R,
    P_xz = Σ W^c_i (X_i − x)(Z_i − ẑ)ᵀ, K = P_xz S⁻¹, x += K ν, P −= K S Kᵀ, symmetrised.
    """
    d = _compact_used_rows(work, z, x.shape[0] // 2)
    if d == 0:
        return np.nan
    _innovation_moments(ukf, work, x, z, d)
    off = 0  # per-block NIS (a block's used rows are contiguous in the compacted order)
    for b in range(3):
        db = work.block_dof[b]
        if db > 0:
            work.block_nis[b] = _nis_block(work.S, off, db, work.zhat, work.L_S, work.v)
        off += db
    return _posterior_into(work, x, P, d)


# -- the UKF as the loop's controlling estimator ------------------------------------------


@inlined
def ukf_predict_into(ukf, obs, dt, ctrl, uw):
    """x̂_{k|k−1}, P: the last posterior's sigma points, one Euler step of the arm each under
    the torque applied over the last step, their mean and covariance plus Q."""
    n = ctrl.u_prev.shape[0]
    x, P = ctrl.ukf_x, ctrl.ukf_P
    if not sigma_points_into(x, P, ukf.lam, uw.X, uw.L_x):
        raise FloatingPointError("UKF: the state covariance is not positive definite")
    for i in range(uw.X.shape[0]):
        X, Y = uw.X[i], uw.Y[i]
        integrate_into(obs.robot, obs.chain, 0, X[:n], X[n:], ctrl.u_prev, dt, Y[:n], Y[n:])
    unscented_mean_cov_into(uw.Y, ukf.Wm, ukf.Wc, ukf.q_diag, x, P)


@inlined
def ukf_correct_step(ukf, obs, ctrl, excluded, y, uw, g, J):
    """Correct x̂_{k|k−1} with y_k on the usable rows (finite, not ``excluded`` by recovery,
    camera rows only with a camera model; g, J scratch for the camera at the sigma points);
    the corrected estimate becomes the belief ``ctrl.mu``. Returns (NIS, dof)."""
    n, m = ctrl.u_prev.shape[0], g.shape[0]
    x, P = ctrl.ukf_x, ctrl.ukf_P
    use_cam = obs.camera.kind != NO_CAMERA
    cam_used = False
    for r in range(2 * n + m):
        uw.used[r] = (not excluded[r]) and (use_cam or r < 2 * n)
        if r >= 2 * n and uw.used[r] and np.isfinite(y[r]):
            cam_used = True
    if not sigma_points_into(x, P, ukf.lam, uw.X, uw.L_x):
        raise FloatingPointError("UKF: the state covariance is not positive definite")
    for i in range(uw.X.shape[0]):
        for j in range(2 * n):
            uw.Z[i, j] = uw.X[i, j]
        if cam_used:  # the camera columns are read only when a camera row is used
            observe_into(obs, uw.X[i, :n], False, g, J)
            for c in range(m):
                uw.Z[i, 2 * n + c] = g[c]
    nis = ukf_correct_into(ukf, uw, x, P, y)
    dof = uw.block_dof[0] + uw.block_dof[1] + uw.block_dof[2]
    if dof > 0 and np.isnan(nis):
        raise FloatingPointError("UKF: the innovation covariance is not positive definite")
    for j in range(2 * n):
        ctrl.mu[j] = x[j]
    return nis, dof
