r"""The standard AIC's equations in the compiled loop (twins of :mod:`ftaic.inference.aic` and
the AIC functions of :mod:`ftaic.inference.free_energy`): generalised motions
μ̃ = [μ, μ′, μ″] with τ = 1, the belief μ = [μ, μ′] (2n) and μ″ (n) apart.
"""

from __future__ import annotations

from ftaic.fast.uaic import log_det_all, log_det_term, quadratic_term, saturate_into
from ftaic.jit import hot


@hot
def aic_model_errors(mu, mu_pp, goal, i):
    r"""The AIC's model prediction errors at joint i with f(μ) = (μ_d − μ)/τ, τ = 1, Eq. (5):
    :math:`\varepsilon_\mu = \mu' + \mu - \mu_d`, :math:`\varepsilon_{\mu'} = \mu'' + \mu'`
    (inference.free_energy.model_prediction_errors_aic)."""
    n = goal.shape[0]
    return mu[n + i] + mu[i] - goal[i], mu_pp[i] + mu[n + i]


@hot
def aic_gradients_into(aic, innov, prec, mu, mu_pp, goal, use_cam, work):
    r"""∂F/∂μ, ∂F/∂μ′ of the AIC's free energy (:func:`free_energy_aic`) and ∂F/∂u with
    ∂y/∂u ≈ I (and ≈ J_v for the camera) into ``work`` (d_mu, d_mu_p, du), with ε_μ′ kept
    for ∂F/∂μ″ (inference.free_energy.grad_free_energy_aic, action_gradient_aic)."""
    n = goal.shape[0]
    eps, J = innov.eps, innov.J
    m = J.shape[0]
    for i in range(n):
        em, emp = aic_model_errors(mu, mu_pp, goal, i)
        cam = 0.0
        for o in range(m):
            cam += J[o, i] * (prec[2 * n + o] * eps[2 * n + o])
        work.d_mu[i] = -prec[i] * eps[i] - cam + aic.prec_mu[i] * em
        work.d_mu_p[i] = -prec[n + i] * eps[n + i] + aic.prec_mu[i] * em + aic.prec_mu_p[i] * emp
        work.du[i] = prec[n + i] * eps[n + i] + prec[i] * eps[i]
        if use_cam:
            work.du[i] = work.du[i] + cam
        work.eps_mu_p[i] = emp


@hot
def aic_belief_update(aic, mu, mu_pp, work, dt):
    r"""The AIC's belief law, Eq. (7):
    :math:`\tilde\mu \leftarrow \tilde\mu + \Delta t\,(D\tilde\mu - \kappa_\mu\,\partial F/\partial\tilde\mu)`,
    D the shift (μ ← μ + Δt (μ′ − κ ∂F/∂μ), μ′ ← μ′ + Δt (μ″ − κ ∂F/∂μ′),
    μ″ ← μ″ − Δt κ P_μ′ ε_μ′), from the gradients of :func:`aic_gradients_into`."""
    n = mu_pp.shape[0]
    kappa = aic.kappa_mu
    for i in range(n):
        new_q = mu[i] + dt * (mu[n + i] - kappa * work.d_mu[i])
        new_dq = mu[n + i] + dt * (mu_pp[i] - kappa * work.d_mu_p[i])
        mu[i], mu[n + i] = new_q, new_dq
    for i in range(n):
        mu_pp[i] = mu_pp[i] - dt * kappa * (aic.prec_mu_p[i] * work.eps_mu_p[i])


@hot
def aic_action_update(aic, u, work, dt):
    r"""The AIC's action law, Eq. (8): :math:`u \leftarrow u - \Delta t\,\kappa_a\,\partial F/\partial u`
    with ∂F/∂u by the chain rule (:func:`aic_gradients_into`), within the effort limits
    (:func:`~ftaic.fast.uaic.saturate_into`)."""
    for i in range(u.shape[0]):
        u[i] = u[i] - dt * aic.kappa_a * work.du[i]
    saturate_into(u, aic.torque_limit)


@hot
def free_energy_aic(aic, prec, eps, present, mu, mu_pp, goal):
    r"""The AIC's free energy, Eq. (6), constant dropped:
    :math:`F = \tfrac12\sum_i(\varepsilon_i^\top P_i\varepsilon_i - \ln|P_i|)`,
    :math:`i \in \{y_q, y_{\dot q}, y_v, \mu, \mu'\}` (inference.free_energy.free_energy_aic;
    the terms added in its order)."""
    n = goal.shape[0]
    D = prec.shape[0]
    q_mu = 0.0
    q_mup = 0.0
    for i in range(n):
        em, emp = aic_model_errors(mu, mu_pp, goal, i)
        q_mu += aic.prec_mu[i] * em * em
        q_mup += aic.prec_mu_p[i] * emp * emp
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
        + (0.5 * q_mu + 0.5 * q_mup)
        + 0.0
        + (log_q + log_dq + log_v + log_det_all(aic.prec_mu) + log_det_all(aic.prec_mu_p))
    )
