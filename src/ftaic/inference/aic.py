r"""The standard active inference controller, AIC (Pezzato et al. 2020; paper §II-A,
docs/conventions.md#standard-aic).

Generalised motions μ̃ = [μ, μ′, μ″], τ = 1. One step:

- prediction errors at the belief before the update (these are also the residual);
- the belief law (:func:`aic_belief_update`), from the free energy's gradient;
- the action law (:func:`aic_action_update`), with the same prediction errors as the belief
  update (as the authors' Matlab).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ftaic.inference.base import (
    CameraModel,
    StepDiagnostics,
    camera_prediction,
    saturated_action,
    sensory_errors,
    stacked_residual,
)
from ftaic.inference.estimator import Innovation
from ftaic.inference.free_energy import (
    action_gradient_aic,
    free_energy_aic,
    grad_free_energy_aic,
    model_prediction_errors_aic,
)
from ftaic.inference.precision import SensoryPrecision
from ftaic.robots.base import Array
from ftaic.sensors.reading import Reading


@dataclass(frozen=True)
class AICSettings:
    """Settings of the standard AIC (authors' tuning: κ_μ = 200, κ_a = 500, all P = I)."""

    n: int
    camera_dim: int
    dt: float
    kappa_mu: float = 200.0
    kappa_a: float = 500.0
    prec_mu: Array = field(default_factory=lambda: np.ones(2))
    prec_mu_p: Array = field(default_factory=lambda: np.ones(2))
    torque_limit: Array | None = None  # τ̄ (n,) of robot.torque_limits; None: no limit


@dataclass(frozen=True)
class AICState:
    """Run state: μ, μ′, μ″ (..., n), the action u (..., n) and the precisions."""

    mu: Array
    mu_p: Array
    mu_pp: Array
    u: Array
    precision: SensoryPrecision

    @property
    def mu_x(self) -> Array:
        """[μ, μ′], the AIC's belief about position and velocity."""
        return np.concatenate([self.mu, self.mu_p], axis=-1)


def aic_belief_update(
    mu: Array,
    mu_p: Array,
    mu_pp: Array,
    d_mu: Array,
    d_mu_p: Array,
    d_mu_pp: Array,
    dt: float,
    kappa_mu: float,
) -> tuple[Array, Array, Array]:
    r"""The AIC's belief law, Eq. (7), one Euler step of
    :math:`\dot{	ilde\mu} = D	ilde\mu - \kappa_\mu\,\partial F/\partial	ilde\mu` (D the shift):
    μ ← μ + Δt (μ′ − κ_μ ∂F/∂μ), μ′ ← μ′ + Δt (μ″ − κ_μ ∂F/∂μ′), μ″ ← μ″ − Δt κ_μ ∂F/∂μ″,
    with the gradients of :func:`~ftaic.inference.free_energy.grad_free_energy_aic`."""
    return (
        mu + dt * (mu_p - kappa_mu * d_mu),
        mu_p + dt * (mu_pp - kappa_mu * d_mu_p),
        mu_pp - dt * kappa_mu * d_mu_pp,
    )


def aic_action_update(u: Array, du: Array, dt: float, kappa_a: float) -> Array:
    r"""The AIC's action law, Eq. (8): :math:`u \leftarrow u - \Delta t\,\kappa_a\,\partial F/\partial u`,
    ∂F/∂u by the chain rule (:func:`~ftaic.inference.free_energy.action_gradient_aic`)."""
    return u - dt * kappa_a * du


class AIC:
    """Standard AIC: ``state, u, diag = aic.step(state, reading, goal)``; arrays batched."""

    kind = "aic"

    def __init__(self, settings: AICSettings, camera: CameraModel | None = None) -> None:
        self.settings = settings
        self.camera = camera

    def initial_state(self, q0: Array, dq0: Array, precision: SensoryPrecision) -> AICState:
        """μ̃(0) = [q(0), 0, 0], u(0) = 0 (authors' choice; q̇(0) is not used)."""
        q0 = np.asarray(q0, dtype=float)
        zero = np.zeros_like(q0)
        return AICState(
            mu=q0.copy(), mu_p=zero, mu_pp=zero.copy(), u=zero.copy(), precision=precision
        )

    def prepare(self, state: AICState, reading: Reading) -> Innovation:
        """The step's sensory prediction errors at μ̃_{k−1} (the FDI residual)."""
        s = self.settings
        g_v, jac_v = camera_prediction(self.camera, state.mu, s.camera_dim)
        errors, present = sensory_errors(
            reading, state.mu, state.mu_p, g_v, self.camera is not None
        )
        mu_x = state.mu_x
        return Innovation(
            mu_x, mu_x, g_v, jac_v, errors, present, stacked_residual(errors, present)
        )

    def step(
        self,
        state: AICState,
        reading: Reading,
        goal: Array,
        prepared: Innovation | None = None,
    ) -> tuple[AICState, Array, StepDiagnostics]:
        """One control step; ``prepared`` is this step's :meth:`prepare` if already taken."""
        s, prec = self.settings, state.precision
        use_camera = self.camera is not None
        innov = self.prepare(state, reading) if prepared is None else prepared
        errors, g_v, jac_v, residual = innov.errors, innov.g_v, innov.jac_v, innov.residual
        eps_mu, eps_mu_p = model_prediction_errors_aic(state.mu, state.mu_p, state.mu_pp, goal)
        d_mu, d_mu_p, d_mu_pp = grad_free_energy_aic(
            *errors, jac_v, eps_mu, eps_mu_p, prec.yq, prec.ydq, prec.yv, s.prec_mu, s.prec_mu_p
        )
        mu, mu_p, mu_pp = aic_belief_update(
            state.mu, state.mu_p, state.mu_pp, d_mu, d_mu_p, d_mu_pp, s.dt, s.kappa_mu
        )
        du = action_gradient_aic(*errors, jac_v if use_camera else None, prec.yq, prec.ydq, prec.yv)
        u = saturated_action(aic_action_update(state.u, du, s.dt, s.kappa_a), s.torque_limit)
        # F at the updated belief (free_energy_aic)
        g_new = self.camera.mean(mu) if self.camera is not None else np.zeros_like(g_v)
        errors_new, present_new = sensory_errors(reading, mu, mu_p, g_new, use_camera)
        eps_mu, eps_mu_p = model_prediction_errors_aic(mu, mu_p, mu_pp, goal)
        terms = free_energy_aic(
            *errors_new,
            eps_mu,
            eps_mu_p,
            prec.yq,
            prec.ydq,
            prec.yv,
            s.prec_mu,
            s.prec_mu_p,
            present_new,
        )
        new_state = replace(state, mu=mu, mu_p=mu_p, mu_pp=mu_pp, u=u)
        eps_prior = np.concatenate([eps_mu, eps_mu_p], axis=-1)
        diag = StepDiagnostics(residual, *errors_new, eps_prior, np.zeros_like(u), terms)
        return new_state, u, diag

    def recover(self, state: AICState, sensor: Array, channel: Array, recovery: str) -> AICState:
        """Recovery of each trial's isolation (sensor code −1: none): its precision zeroed
        (:meth:`~ftaic.inference.precision.SensoryPrecision.recovered`)."""
        return replace(state, precision=state.precision.recovered(sensor, channel, recovery))

    def stability_number(self, jac_gram_max: float, precision: SensoryPrecision) -> float:
        """dt κ_μ λ_max(H), H the Hessian of F in μ̃ (per joint, camera bound added)."""
        s = self.settings
        cam = float(np.max(precision.yv)) * jac_gram_max if self.camera is not None else 0.0
        worst = 0.0
        for j in range(s.n):
            pq, pdq = float(np.max(precision.yq[..., j])), float(np.max(precision.ydq[..., j]))
            pm, pmp = float(s.prec_mu[j]), float(s.prec_mu_p[j])
            hess = np.array([[pq + pm + cam, pm, 0.0], [pm, pdq + pm + pmp, pmp], [0.0, pmp, pmp]])
            worst = max(worst, float(np.linalg.eigvalsh(hess).max()))
        return s.dt * s.kappa_mu * worst
