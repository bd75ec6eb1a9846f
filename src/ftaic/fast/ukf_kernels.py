r"""Numba twins of the UKF's pure-math parts (reference: :mod:`ftaic.baselines.ukf`).

Everything here writes into caller-provided buffers and allocates nothing (except
:func:`weights` and :func:`correct_workspace`, called once): the closed-loop kernel runs
this at 1 kHz. The caller evaluates the dynamics and the camera at the sigma points itself:

1. ``sigma_points_into(x, P, lam, X, L)`` — the sigma points of the current belief;
2. predict: ``Y[i] = f(X[i], u)``, then ``unscented_mean_cov_into(Y, Wm, Wc, Q_diag, x, P)``;
3. update: ``sigma_points_into`` of the predicted belief, ``Z[i] = h(X[i])``, then
   ``nis = ukf_correct_into(x, P, X, Z, y, used, Wm, Wc, R_diag, x, P, ...)``.

Shapes: state L = 2n, S = 2L + 1 sigma points, measurement m = 2n + task_dim (the stacked
[y_q, y_q̇, y_v]). The equations are in :mod:`ftaic.baselines.ukf`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ftaic.fast.jit import hot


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


@njit(cache=True)
def correct_workspace(nx, m):
    """Work buffers of :func:`ukf_correct_into`, in its argument order (allocate once).

    (idx_w (m,) int64, zhat_w (m,), S_w (m, m), L_w (m, m), Pxz_w (nx, m), K_w (nx, m),
    KS_w (nx, m), v_w (m,)).
    """
    return (
        np.zeros(m, dtype=np.int64),
        np.zeros(m),
        np.zeros((m, m)),
        np.zeros((m, m)),
        np.zeros((nx, m)),
        np.zeros((nx, m)),
        np.zeros((nx, m)),
        np.zeros(m),
    )


@hot
def ukf_correct_into(
    x_pred,
    P_pred,
    X,
    Z,
    z,
    used,
    Wm,
    Wc,
    R_diag,
    x_out,
    P_out,
    nu_out,
    block_nis_out,
    block_dof_out,
    idx_w,
    zhat_w,
    S_w,
    L_w,
    Pxz_w,
    K_w,
    KS_w,
    v_w,
):
    r"""The UKF correction on the usable rows; returns NIS = νᵀS⁻¹ν (NaN if none usable).

    Inputs: x_pred (L,), P_pred (L, L) the predicted belief; X (S, L) its sigma points
    (:func:`sigma_points_into`); Z (S, m) the measurement sigma points h(X_i) (rows = sigma
    points; unusable columns are not read); z (m,) the reading, NaN = missing; used (m,)
    bool, False = excluded (a row enters iff used and z finite); Wm, Wc (S,); R_diag (m,).

    Outputs: x_out (L,), P_out (L, L) the posterior (may alias x_pred, P_pred); nu_out (m,)
    the innovation, NaN on unused rows; block_nis_out (3,) float and block_dof_out (3,)
    int64 the NIS and dof of the encoder (rows 0..n−1), velocity (n..2n−1) and camera
    (2n..m−1) blocks, each with its own diagonal block of S (NaN / 0 when unused).

    Work (:func:`correct_workspace`): idx_w (m,) int64, zhat_w (m,), S_w (m, m),
    L_w (m, m), Pxz_w (L, m), K_w (L, m), KS_w (L, m), v_w (m,); only their leading
    dof-sized parts are used, S_w[:d, :d] holds S on the used rows on return.

    Equations: ẑ = Σ W^m_i Z_i, S = Σ W^c_i (Z_i − ẑ)(Z_i − ẑ)ᵀ + R,
    P_xz = Σ W^c_i (X_i − x)(Z_i − ẑ)ᵀ, K = P_xz S⁻¹, x += K ν, P −= K S Kᵀ, symmetrised.
    """
    ns, nx = X.shape
    m = Z.shape[1]
    n = nx // 2
    # the used rows, compacted
    d = 0
    for r in range(m):
        nu_out[r] = np.nan
        if used[r] and math.isfinite(z[r]):
            idx_w[d] = r
            d += 1
    for b in range(3):
        block_nis_out[b] = np.nan
        block_dof_out[b] = 0
    for a in range(d):
        r = idx_w[a]
        block_dof_out[0 if r < n else (1 if r < 2 * n else 2)] += 1
    if d == 0:
        for i in range(nx):
            x_out[i] = x_pred[i]
            for j in range(nx):
                P_out[i, j] = P_pred[i, j]
        return np.nan

    # ẑ, S, P_xz, ν
    for a in range(d):
        r = idx_w[a]
        acc = 0.0
        for i in range(ns):
            acc += Wm[i] * Z[i, r]
        zhat_w[a] = acc
    for a in range(d):
        ra = idx_w[a]
        for c in range(a + 1):
            rc = idx_w[c]
            acc = 0.0
            for i in range(ns):
                acc += (Z[i, ra] - zhat_w[a]) * (Wc[i] * (Z[i, rc] - zhat_w[c]))
            S_w[a, c] = acc
            S_w[c, a] = acc
        S_w[a, a] += R_diag[ra]
    for j in range(nx):
        for a in range(d):
            r = idx_w[a]
            acc = 0.0
            for i in range(ns):
                acc += (X[i, j] - x_pred[j]) * (Wc[i] * (Z[i, r] - zhat_w[a]))
            Pxz_w[j, a] = acc
    for a in range(d):
        nu_out[idx_w[a]] = z[idx_w[a]] - zhat_w[a]
    for a in range(d):
        zhat_w[a] = nu_out[idx_w[a]]  # zhat_w now holds the compacted ν

    # per-block NIS (the used rows of a block are contiguous in the compacted order)
    off = 0
    for b in range(3):
        db = block_dof_out[b]
        if db > 0:
            block_nis_out[b] = _nis_block(S_w, off, db, zhat_w, L_w, v_w)
        off += db

    # total NIS and gain K = P_xz S⁻¹ (row i: S k_i = P_xz[i]ᵀ, S symmetric)
    if not _cholesky_into(S_w, 0, d, 1.0, L_w):
        return np.nan
    _forward_into(L_w, d, zhat_w, 0, v_w)
    nis = 0.0
    for a in range(d):
        nis += v_w[a] * v_w[a]
    for i in range(nx):
        for a in range(d):  # L w = P_xz[i]ᵀ
            acc = Pxz_w[i, a]
            for c in range(a):
                acc -= L_w[a, c] * v_w[c]
            v_w[a] = acc / L_w[a, a]
        _backward_inplace(L_w, d, v_w)
        for a in range(d):
            K_w[i, a] = v_w[a]

    # x = x_pred + K ν
    for i in range(nx):
        acc = 0.0
        for a in range(d):
            acc += K_w[i, a] * zhat_w[a]
        x_out[i] = x_pred[i] + acc
    # P = sym(P_pred − (K S) Kᵀ)
    for i in range(nx):
        for c in range(d):
            acc = 0.0
            for a in range(d):
                acc += K_w[i, a] * S_w[a, c]
            KS_w[i, c] = acc
    for i in range(nx):
        for j in range(i + 1):
            acc_ij = 0.0
            acc_ji = 0.0
            for c in range(d):
                acc_ij += KS_w[i, c] * K_w[j, c]
                acc_ji += KS_w[j, c] * K_w[i, c]
            sym = 0.5 * ((P_pred[i, j] - acc_ij) + (P_pred[j, i] - acc_ji))
            P_out[i, j] = sym
            P_out[j, i] = sym
    return nis
