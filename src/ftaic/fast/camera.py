r"""The camera in the compiled loop: its barrel distortion, the exact camera map, and the
controller's observation model g_v(μ_q) (the GP of Eq. 13–14, its table, or the exact map).

Twins of :mod:`ftaic.sensors.camera` and :mod:`ftaic.gp`; sums run sequentially where NumPy
sums pairwise (a difference of ~1e-12, tested in ``tests/equivalence``).
"""

from __future__ import annotations

import math

from ftaic.fast.layouts import EXACT_CAMERA, GP, GP_TABLE
from ftaic.fast.robot import end_effector_into
from ftaic.fast.vector_math import dot, exp_nonpositive_into
from ftaic.jit import hot


@hot
def fill(dst, value):
    for i in range(dst.shape[0]):
        dst[i] = value


@hot
def barrel_distortion_into(dist, want_jac, g, J):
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
def is_base_frame(frame):
    """Whether the camera frame (rows 0-2 R_c, row 3 t_c) is the base frame: R_c = I, t_c = 0."""
    for i in range(3):
        if frame[3, i] != 0.0:
            return False
        for j in range(3):
            if frame[i, j] != (1.0 if i == j else 0.0):
                return False
    return True


@hot
def camera_frame_into(frame, g, J):
    """In place: the 3-D point g and its Jacobian J seen from the camera frame (rows 0-2 of
    ``frame`` R_c, row 3 t_c): g ← R_cᵀ (g − t_c), J ← R_cᵀ J, each row i the sum
    Σ_j R_c,ji (·)_j over j in order (in_camera_frame, jacobian_in_camera_frame)."""
    d0, d1, d2 = g[0] - frame[3, 0], g[1] - frame[3, 1], g[2] - frame[3, 2]
    for i in range(3):
        g[i] = frame[0, i] * d0 + frame[1, i] * d1 + frame[2, i] * d2
    for k in range(J.shape[1]):
        f0, f1, f2 = J[0, k], J[1, k], J[2, k]
        for i in range(3):
            J[i, k] = frame[0, i] * f0 + frame[1, i] * f1 + frame[2, i] * f2


@hot
def exact_camera_into(robot, chain_work, dist, frame, q, want_jac, g, J):
    """y_v = p (1 + K1 r² + K2 r⁴ + K3 r⁶) of the end effector p(q) (DistortedCamera): the
    planar arm's p = (x, z), or a chain's 3-D p seen from the camera frame
    (camera_frame_into, skipped for the base frame) distorted in its image plane (x, y)."""
    end_effector_into(robot, chain_work, q, want_jac, g, J)
    if g.shape[0] == 3 and not is_base_frame(frame):
        camera_frame_into(frame, g, J)
    barrel_distortion_into(dist, want_jac, g, J)


@hot
def se_kernel_into(cam, q, k):
    r"""The squared-exponential ARD kernel between q and every training input, Eq. (13):
    :math:`k_i = \sigma_f^2 \exp(-\tfrac12 \sum_j \theta_j (q_j - X_{ij})^2)` into ``k`` (N,)
    (the white-noise term is on the training diagonal only). One pass per joint over the
    inputs stored by joint (``x_train_t``, (n, N)), then the vector exp: every loop runs over
    the points, in SIMD lanes (:mod:`ftaic.fast.vector_math`)."""
    X, theta = cam.x_train_t, cam.theta
    n, N = X.shape
    fill(k, 0.0)
    for j in range(n):
        qj, half_theta, row = q[j], -0.5 * theta[j], X[j]
        for i in range(N):
            d = qj - row[i]
            k[i] += half_theta * (d * d)
    exp_nonpositive_into(k, k)
    for i in range(N):
        k[i] *= cam.signal_var


@hot
def gp_mean_and_jacobian_into(cam, q, want_jac, g, J, k):
    r"""The GP's prediction and its Jacobian, Eq. (14): :math:`g = \bar y + s\,k^\top\alpha`,
    :math:`\partial g/\partial q_j = -s\,\theta_j (q_j\,k^\top\alpha - k^\top\alpha_{x,j})`
    (GPCameraModel.mean_and_jacobian); ``k`` is an N-buffer for the kernel values. The sums
    are vector dot products over the points (``alpha_t`` (m, N), ``alpha_x`` (m, n, N))."""
    se_kernel_into(cam, q, k)
    theta = cam.theta
    for o in range(cam.alpha_t.shape[0]):
        ka = dot(k, cam.alpha_t[o])
        g[o] = cam.y_mean[o] + cam.y_scale[o] * ka
        for j in range(theta.shape[0]):
            if want_jac:
                mom = dot(k, cam.alpha_x[o, j])
                J[o, j] = cam.y_scale[o] * (-(q[j] * ka - mom) * theta[j])
            else:
                J[o, j] = 0.0


@hot
def se_kernel_scalar_into(cam, q, k):
    r"""The previous :func:`se_kernel_into`, the same kernel a point at a time with libm's
    exp (it read the inputs by point, now by joint): kept as the benchmark's baseline and
    the vector kernel's compiled twin."""
    X, theta = cam.x_train_t, cam.theta
    n, N = X.shape
    for i in range(N):
        quad = 0.0
        for j in range(n):
            d = q[j] - X[j, i]
            quad += theta[j] * d * d
        k[i] = cam.signal_var * math.exp(-0.5 * quad)


@hot
def gp_mean_and_jacobian_scalar_into(cam, q, want_jac, g, J, k):
    r"""The previous :func:`gp_mean_and_jacobian_into`, the same sums taken sequentially
    over the points with :func:`se_kernel_scalar_into`: the benchmark's baseline and the
    vector kernel's compiled twin; ``k`` is an N-buffer for the kernel values."""
    se_kernel_scalar_into(cam, q, k)
    alpha, alpha_x, theta = cam.alpha_t, cam.alpha_x, cam.theta
    n, N = cam.x_train_t.shape
    for o in range(alpha.shape[0]):
        ka = 0.0  # sequential; NumPy sums pairwise and its exp differs by an ulp: ~1e-12
        for i in range(N):
            ka += k[i] * alpha[o, i]
        g[o] = cam.y_mean[o] + cam.y_scale[o] * ka
        for j in range(n):
            if want_jac:
                mom = 0.0
                for i in range(N):
                    mom += k[i] * alpha_x[o, j, i]
                J[o, j] = cam.y_scale[o] * (-(q[j] * ka - mom) * theta[j])
            else:
                J[o, j] = 0.0


@hot
def _hermite_basis(t):
    """The cubic Hermite basis at t and its derivatives (TabulatedGP._hermite)."""
    return (
        2 * t**3 - 3 * t**2 + 1,
        t**3 - 2 * t**2 + t,
        -2 * t**3 + 3 * t**2,
        t**3 - t**2,
        6 * t**2 - 6 * t,
        3 * t**2 - 4 * t + 1,
        -6 * t**2 + 6 * t,
        3 * t**2 - 2 * t,
    )


@hot
def gp_table_into(cam, q, want_jac, g, J):
    """TabulatedGP.mean_and_jacobian inside the box (bicubic Hermite); False outside."""
    low, step, nodes = cam.table_low, cam.table_step, cam.table_nodes
    G, m = nodes.shape[0], nodes.shape[2]
    u0, u1 = (q[0] - low[0]) / step[0], (q[1] - low[1]) / step[1]
    if not (0.0 <= u0 <= G - 1 and 0.0 <= u1 <= G - 1):
        return False
    for o in range(m):
        g[o] = 0.0
        J[o, 0] = J[o, 1] = 0.0
    i, j = min(max(int(math.floor(u0)), 0), G - 2), min(max(int(math.floor(u1)), 0), G - 2)
    hx, hy = step[0], step[1]
    bx, by = _hermite_basis(u0 - i), _hermite_basis(u1 - j)
    for a in range(2):
        for b in range(2):
            h0x, h1x, d0x, d1x = bx[2 * a], bx[2 * a + 1], bx[4 + 2 * a], bx[5 + 2 * a]
            h0y, h1y, d0y, d1y = by[2 * b], by[2 * b + 1], by[4 + 2 * b], by[5 + 2 * b]
            for o in range(m):
                node = nodes[i + a, j + b, o]
                f, fx, fy, fxy = node[0], node[1], node[2], node[3]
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
def observation_model_into(cam, robot, chain_work, q, want_jac, g, J, k):
    """The controller's camera model g_v(q) and ∂g_v/∂q (``cam.kind``): the GP, the table
    (the exact GP outside its box), the exact camera map, or none (zeros)."""
    kind = cam.kind
    if kind == GP_TABLE:
        if gp_table_into(cam, q, want_jac, g, J):
            return
    if kind == GP or kind == GP_TABLE:
        gp_mean_and_jacobian_into(cam, q, want_jac, g, J, k)
    elif kind == EXACT_CAMERA:
        exact_camera_into(robot, chain_work, cam.distortion, cam.camera_frame, q, want_jac, g, J)
    else:
        fill(g, 0.0)
        for o in range(J.shape[0]):
            fill(J[o], 0.0)


@hot
def repeat_gp_evaluation(cam, q, g, J, k, count, scalar):
    """``count`` evaluations of the GP's mean and Jacobian at q, the vector kernel or (with
    ``scalar``) the previous one: the benchmark's per-call cost inside compiled code."""
    for _ in range(count):
        if scalar:
            gp_mean_and_jacobian_scalar_into(cam, q, True, g, J, k)
        else:
            gp_mean_and_jacobian_into(cam, q, True, g, J, k)
