r"""The u-AIC's equations in the compiled loop, one function each (twins of
:mod:`ftaic.inference.free_energy`, :mod:`ftaic.inference.estimator`, :mod:`ftaic.inference.pid`
and :mod:`ftaic.inference.uaic`). The isolation estimators F_p and F_v run the same belief
update with their own precisions.

Stacked vectors: a reading, error or precision is [q-part (n), q̇-part (n), camera (m)];
a belief μ_x is [μ_q, μ_q̇] (2n).
"""

from __future__ import annotations

import math

import numpy as np

from ftaic.fast.camera import observation_model_into
from ftaic.fast.robot import gravity_into, integrate_into
from ftaic.jit import hot, inlined

DYNAMICS = 1  # prediction code of :data:`ftaic.vocabulary.PREDICTIONS`
FROM_PREDICTION = 0  # belief-start code of :data:`ftaic.vocabulary.BELIEF_STARTS`
PRIOR_CONSTANT, PRIOR_GRAVITY = 1, 2  # codes of :data:`ftaic.vocabulary.ACTION_PRIORS`


@inlined
def observe_into(obs, q, want_jac, g, J):
    """g_v(q) and, if asked, ∂g_v/∂q of the controller's observation model (``obs`` an
    :class:`~ftaic.fast.layouts.Observer`)."""
    observation_model_into(obs.camera, obs.robot, obs.chain, q, want_jac, g, J, obs.gp_k)


@hot
def predict_constant_velocity_into(mu, dt, n, out):
    r"""The u-AIC's prior prediction, Eq. (12):
    :math:`\hat x_k = [\mu_q + \Delta t\,\mu_{\dot q},\ \mu_{\dot q}]`."""
    for j in range(n):
        out[j] = mu[j] + dt * mu[n + j]
        out[n + j] = mu[n + j]


@hot
def predict_dynamics_into(robot, chain_work, integrator, mu, u_applied, dt, out):
    r"""The dynamics prediction, one step of the robot model from μ_{x,k−1} with the torque
    applied over the last step; with explicit Euler
    :math:`\hat x_k = [\mu_q + \Delta t\,\mu_{\dot q},\ \mu_{\dot q} + \Delta t\,M(\mu_q)^{-1}
    (u - C(\mu_q, \mu_{\dot q})\mu_{\dot q} - D\mu_{\dot q} - G(\mu_q))]`, else the
    integrator of ``simulation.integrator`` (inference.free_energy.predict_state_dynamics)."""
    n = u_applied.shape[0]
    integrate_into(robot, chain_work, integrator, mu[:n], mu[n:], u_applied, dt, out[:n], out[n:])


@hot
def predict_into(est, robot, chain_work, integrator, mu, u_applied, dt, out):
    """x̂_k from μ_{x,k−1}: :func:`predict_constant_velocity_into`, or
    :func:`predict_dynamics_into` (``est.prediction`` "dynamics": the u-AIC's
    ``prediction``, F_v's ``fdi.visual.prediction``)."""
    if est.prediction == DYNAMICS:
        predict_dynamics_into(robot, chain_work, integrator, mu, u_applied, dt, out)
        return
    predict_constant_velocity_into(mu, dt, u_applied.shape[0], out)


@hot
def sensory_errors_into(y, mu, g, use_cam, n, m, eps, present):
    r"""The sensory prediction errors :math:`\varepsilon_{y_s} = y_s - g_s(\mu)` (paper
    §II-A) of [y_q, y_q̇, y_v] at μ = [μ_q, μ_q̇], g = g_v(μ_q), and which channels are
    present; a missing channel (NaN) and, without ``use_cam``, the camera give 0
    (inference.free_energy.sensory_prediction_error)."""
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
def free_energy_gradient_mu_x_into(eps, J, prec, prec_x, mu, x_hat, n, m, grad):
    r""":math:`\partial F/\partial\mu_x` of the u-AIC's free energy (:func:`free_energy_uaic`):
    :math:`\partial F/\partial\mu_q = -P_{y_q}\varepsilon_{y_q} - J_v^\top P_{y_v}\varepsilon_{y_v}
    + P_{x,q}(\mu_q - \hat x_q)`, :math:`\partial F/\partial\mu_{\dot q} = -P_{y_{\dot q}}
    \varepsilon_{y_{\dot q}} + P_{x,\dot q}(\mu_{\dot q} - \hat x_{\dot q})`
    (inference.free_energy.grad_free_energy_uaic_mu_x)."""
    for i in range(n):
        cam = 0.0
        for o in range(m):
            cam += J[o, i] * (prec[2 * n + o] * eps[2 * n + o])
        grad[i] = -prec[i] * eps[i] - cam + prec_x[i] * (mu[i] - x_hat[i])
        grad[n + i] = -prec[n + i] * eps[n + i] + prec_x[n + i] * (mu[n + i] - x_hat[n + i])


@inlined
def belief_update_into(est, obs, innov, start, y, prec, use_cam, dt, mu, bw):
    r"""The belief law, Eq. (15): ``est.belief_steps`` gradient steps
    :math:`\mu_x \leftarrow \mu_x - \Delta t\,\kappa_\mu\,\partial F/\partial\mu_x` from
    ``start`` into ``mu`` (inference.estimator.BeliefEstimator.update); the first step uses
    the innovation's errors and Jacobian, later ones re-evaluate them (the camera only with
    ``use_cam``) at the reading ``y``; ``bw`` the descent's scratch. ``start`` may be ``mu``."""
    n = mu.shape[0] // 2
    m = innov.g.shape[0]
    for i in range(2 * n):
        mu[i] = start[i]
    for it in range(est.belief_steps):
        e, Jv = innov.eps, innov.J
        if it > 0:
            if use_cam:
                observe_into(obs, mu[:n], True, bw.g, bw.J)
                Jv = bw.J
            sensory_errors_into(y, mu, bw.g, use_cam, n, m, bw.eps, bw.present)
            e = bw.eps
        free_energy_gradient_mu_x_into(e, Jv, prec, est.prec_x, mu, innov.x_hat, n, m, bw.new)
        for i in range(2 * n):
            bw.new[i] = mu[i] - dt * est.kappa_mu * bw.new[i]
        for i in range(2 * n):
            mu[i] = bw.new[i]


@inlined
def errors_at_into(obs, y, start, evaluate_camera, use_cam, innov):
    """An estimator's innovation at its starting belief: g_v and J_v there (if
    ``evaluate_camera``; else ``innov.g``, ``innov.J`` as they are), the sensory prediction
    errors of the reading ``y`` and the residual r_k (NaN where missing)."""
    n, m = start.shape[0] // 2, innov.g.shape[0]
    if evaluate_camera:
        observe_into(obs, start[:n], True, innov.g, innov.J)
    sensory_errors_into(y, start, innov.g, use_cam, n, m, innov.eps, innov.present)
    for c in range(2 * n + m):
        innov.residual[c] = innov.eps[c] if innov.present[c] else np.nan


@hot
def integral_update_into(uaic, iota, goal, mu, dt):
    r"""The PID's integral :math:`\iota \leftarrow \mathrm{clip}(\iota + \Delta t(\mu_d - \mu_q),
    -\iota_{max}, \iota_{max})`, or clipped from above only (inference.pid.integral_update)."""
    for j in range(goal.shape[0]):
        v = min(iota[j] + dt * (goal[j] - mu[j]), uaic.i_max[j])
        if not uaic.i_clamp_upper:
            v = max(v, -uaic.i_max[j])
        iota[j] = v


@hot
def pid_action_into(uaic, goal, mu, iota, f_star):
    r"""f* = K_p (μ_d − μ_q) + K_d (−μ_q̇) + K_i ι, the PID on the beliefs
    (inference.pid.pid_action)."""
    n = goal.shape[0]
    for i in range(n):
        sp = 0.0
        sd = 0.0
        si = 0.0
        for j in range(n):
            sp += uaic.kp[i, j] * (goal[j] - mu[j])
        for j in range(n):
            sd += uaic.kd[i, j] * (-mu[n + j])
        for j in range(n):
            si += uaic.ki[i, j] * iota[j]
        f_star[i] = sp + sd + si


@hot
def action_update_into(uaic, robot, chain_work, mu_u, f_star, goal, dt, u_new, u_ff_work):
    r"""The action from :math:`\partial F/\partial\mu_u = P_u(\mu_u - f^*)`, Eq. (16), with
    the feed-forward prior p(u) = N(u_ff, P_ff⁻¹) of Eq. (17): for κ_u = ∞ the optimum
    :math:`\mu_u = (P_u f^* + P_{ff} u_{ff})/(P_u + P_{ff})` (f* without a prior), else one
    descent step :math:`\mu_u - \Delta t\,\kappa_u\,\partial F/\partial\mu_u`
    (inference.uaic.UAIC.action); u_ff = G(μ_d) for the gravity prior (into ``u_ff_work``)."""
    kind = uaic.action_prior
    grav = u_ff_work
    if kind == PRIOR_GRAVITY:
        gravity_into(robot, chain_work, goal, grav)
    n = goal.shape[0]
    for i in range(n):
        u_ff = 0.0
        if kind == PRIOR_GRAVITY:
            u_ff = grav[i]
        elif kind == PRIOR_CONSTANT:
            u_ff = uaic.prior_u[i]
        p_ff = uaic.prior_precision[i]
        if math.isinf(uaic.kappa_u):
            if kind == 0:
                u_new[i] = f_star[i]
            else:
                u_new[i] = (uaic.prec_u[i] * f_star[i] + p_ff * u_ff) / (uaic.prec_u[i] + p_ff)
        else:
            grad = uaic.prec_u[i] * (mu_u[i] - f_star[i])
            if kind != 0:
                grad = grad + p_ff * (mu_u[i] - u_ff)
            u_new[i] = mu_u[i] - dt * uaic.kappa_u * grad
    saturate_into(u_new, uaic.torque_limit)


@hot
def saturate_into(u, limit):
    r"""The action within the effort limits τ̄, in place:
    :math:`u_i \leftarrow \min(\max(u_i, -\bar\tau_i), \bar\tau_i)` (∞: no limit; a NaN
    stays NaN) (inference.base.saturated_action)."""
    for i in range(u.shape[0]):
        if u[i] > limit[i]:
            u[i] = limit[i]
        elif u[i] < -limit[i]:
            u[i] = -limit[i]


@hot
def log_det_term(prec, present):
    """−½ Σ ln P over the present channels with P > 0 (free_energy.log_det_term)."""
    s = 0.0
    for i in range(prec.shape[0]):
        if prec[i] > 0 and present[i]:
            s += math.log(prec[i])
    return -0.5 * s


@hot
def log_det_all(prec):
    """−½ Σ ln P over the channels with P > 0."""
    s = 0.0
    for i in range(prec.shape[0]):
        if prec[i] > 0:
            s += math.log(prec[i])
    return -0.5 * s


@hot
def quadratic_term(prec, e):
    """½ Σ P e² (free_energy.quadratic_term)."""
    s = 0.0
    for i in range(e.shape[0]):
        s += prec[i] * e[i] * e[i]
    return 0.5 * s


@hot
def quadratic_difference(prec, a, b):
    """½ Σ P (a − b)²."""
    s = 0.0
    for i in range(a.shape[0]):
        e = a[i] - b[i]
        s += prec[i] * e * e
    return 0.5 * s


@hot
def free_energy_uaic(prec, eps, present, prec_x, mu, x_hat, prec_u, mu_u, f_star):
    r"""The u-AIC's free energy, Eq. (11), constant dropped:
    :math:`F = \tfrac12(\varepsilon_{y_q}^\top P_{y_q}\varepsilon_{y_q} + \varepsilon_{y_{\dot q}}^\top
    P_{y_{\dot q}}\varepsilon_{y_{\dot q}} + \varepsilon_{y_v}^\top P_{y_v}\varepsilon_{y_v}
    + \varepsilon_x^\top P_x\varepsilon_x + \varepsilon_u^\top P_u\varepsilon_u
    - \ln|P_u P_{y_q} P_{y_{\dot q}} P_{y_v} P_x|)` with ε_x = μ_x − x̂, ε_u = μ_u − f*
    (inference.free_energy.free_energy_uaic; the terms added in its order)."""
    n = mu_u.shape[0]
    D = prec.shape[0]
    quad_q = quadratic_term(prec[:n], eps[:n])
    quad_dq = quadratic_term(prec[n : 2 * n], eps[n : 2 * n])
    quad_v = quadratic_term(prec[2 * n : D], eps[2 * n : D])
    log_q = log_det_term(prec[:n], present[:n])
    log_dq = log_det_term(prec[n : 2 * n], present[n : 2 * n])
    log_v = log_det_term(prec[2 * n : D], present[2 * n : D])
    return (
        quad_q
        + quad_dq
        + quad_v
        + quadratic_difference(prec_x, mu, x_hat)
        + quadratic_difference(prec_u, mu_u, f_star)
        + (log_q + log_dq + log_v + log_det_all(prec_x) + log_det_all(prec_u))
    )
