r"""The unbiased active inference controller, u-AIC (paper §III, docs/conventions.md#u-aic).

One step, in the loop's order (docs/conventions.md#one-step-of-the-closed-loop):

1. predict the state x̂_k from μ_{x,k−1} (:meth:`BeliefEstimator.predict`: the constant-velocity
   prediction, ``"constant_velocity"``, or the robot model with the torque applied over the
   last step, ``"dynamics"``);
2. start the belief at the prediction (``belief_start = "prediction"``, default: then the
   step's sensory prediction errors are the filter's innovation, the detector's residual) or
   at the previous belief (``"previous"``, as in the authors' C++);
3. descend F in μ_x, ``belief_steps`` times (:meth:`BeliefEstimator.update`, the belief law);
4. act (:meth:`UAIC.action`): :math:`\mu_u \leftarrow \mu_u - \Delta t\,\kappa_u P_u(\mu_u - f^*)`,
   or :math:`\mu_u = f^*(\mu_x, \mu_d)` for ``kappa_u = inf`` (the authors' choice), with f*
   the PID of :mod:`ftaic.inference.pid` evaluated on the updated belief.

The belief gradient leaves out the coupling term −(∂f*/∂μ_x)ᵀP_u ε_u: it is exactly zero for
``kappa_u = inf`` without action prior (μ_u = f*), and otherwise it would put the goal back
into the belief, the bias the u-AIC exists to remove (and with K_p = 250 its curvature
K_pᵀP_uK_p would make the gradient step unstable). Mean-field Q(x)Q(u) as in the paper.

Optional action prior p(u) (paper Eq. 17), a feed-forward u_ff with precision P_ff:
:math:`\mu_u = (P_u f^* + P_{ff} u_{ff})/(P_u + P_{ff})` for ``kappa_u = inf``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ftaic.inference.base import CameraModel, StepDiagnostics, saturated_action, sensory_errors
from ftaic.inference.estimator import BeliefEstimator, EstimatorSettings, Innovation
from ftaic.inference.free_energy import free_energy_uaic, grad_free_energy_uaic_mu_u
from ftaic.inference.pid import PIDGains, integral_update, pid_action
from ftaic.inference.precision import SensoryPrecision
from ftaic.robots.base import Array, Robot
from ftaic.sensors.reading import Reading


@dataclass(frozen=True)
class ActionPrior:
    """Feed-forward prior p(u) = N(u_ff, P_ff⁻¹); ``kind = "gravity"`` uses u_ff = G(μ_d)."""

    kind: str  # "constant" | "gravity"
    precision: Array
    u: Array | None = None


@dataclass(frozen=True)
class UAICSettings:
    """Settings of the u-AIC (no run state)."""

    n: int
    camera_dim: int
    dt: float
    pid: PIDGains
    kappa_mu: float = 200.0
    kappa_u: float = float("inf")
    prec_x: Array = field(default_factory=lambda: np.ones(4))
    prec_u: Array = field(default_factory=lambda: np.ones(2))
    prediction: str = "constant_velocity"
    belief_start: str = "prediction"
    belief_steps: int = 1
    control_delay_steps: int = 1
    integrator: str = "euler"
    action_prior: ActionPrior | None = None
    torque_limit: Array | None = None  # τ̄ (n,) of robot.torque_limits; None: no limit


@dataclass(frozen=True)
class UAICState:
    """Run state: beliefs μ_x (..., 2n), μ_u (..., n), PID integral ι (..., n), the last
    ``delay + 1`` actions u_hist (..., delay+1, n) (u_hist[j] = u_{k-1-j}) and the precisions."""

    mu_x: Array
    mu_u: Array
    iota: Array
    u_hist: Array
    precision: SensoryPrecision


class UAIC:
    """u-AIC: ``state, u, diag = uaic.step(state, reading, goal)``; all arrays batched.

    ``free_energy=False`` skips evaluating F at the updated belief (one camera-model call
    less per step; ``diag.F`` is then NaN), for Monte Carlo runs that need only residuals.
    """

    kind = "uaic"

    def __init__(
        self,
        settings: UAICSettings,
        camera: CameraModel | None = None,
        robot: Robot | None = None,
        free_energy: bool = True,
    ) -> None:
        self.settings = settings
        self.camera = camera
        self.robot = robot
        self.free_energy = free_energy
        self.estimator = BeliefEstimator(
            EstimatorSettings(
                n=settings.n,
                camera_dim=settings.camera_dim,
                dt=settings.dt,
                kappa_mu=settings.kappa_mu,
                prec_x=settings.prec_x,
                prediction=settings.prediction,
                belief_start=settings.belief_start,
                belief_steps=settings.belief_steps,
                integrator=settings.integrator,
            ),
            camera,
            robot,
        )

    def initial_state(self, q0: Array, dq0: Array, precision: SensoryPrecision) -> UAICState:
        """μ_x(0) = [q(0), q̇(0)], μ_u(0) = 0, ι(0) = 0 (batch shape from ``q0``)."""
        s = self.settings
        batch = np.shape(q0)[:-1]
        return UAICState(
            mu_x=np.concatenate([q0, dq0], axis=-1).astype(float),
            mu_u=np.zeros(batch + (s.n,)),
            iota=np.zeros(batch + (s.n,)),
            u_hist=np.zeros(batch + (s.control_delay_steps + 1, s.n)),
            precision=precision,
        )

    # -- the step's parts, each one equation -------------------------------------------
    def applied_torque(self, state: UAICState) -> Array:
        """The torque the plant integrated over the last step, u_{k−1−delay}."""
        return state.u_hist[..., self.settings.control_delay_steps, :]

    def predict(self, state: UAICState) -> Array:
        """x̂_k from μ_{x,k−1} (:meth:`BeliefEstimator.predict`)."""
        return self.estimator.predict(state.mu_x, self.applied_torque(state))

    def prepare(self, state: UAICState, reading: Reading) -> Innovation:
        """The step's prediction and innovation (the FDI residual), before any update."""
        return self.estimator.innovation(state.mu_x, reading, self.applied_torque(state))

    def goal_steering(self, mu_x: Array, iota: Array, goal: Array) -> tuple[Array, Array]:
        """ι update and f*(μ_x, μ_d), the PID on the beliefs: the mean of p(u | x)."""
        s = self.settings
        error = goal - mu_x[..., : s.n]
        iota = integral_update(iota, error, s.dt, s.pid)
        return pid_action(error, -mu_x[..., s.n :], iota, s.pid), iota

    def action(self, state: UAICState, f_star: Array, goal: Array) -> Array:
        r"""The action from :math:`\partial F/\partial\mu_u = P_u(\mu_u - f^*)`, Eq. (16), with the
        optional feed-forward prior p(u) = N(u_ff, P_ff⁻¹) of Eq. (17): for κ_u = ∞ the optimum
        :math:`(P_u f^* + P_{ff} u_{ff})/(P_u + P_{ff})` (f* without a prior), else one descent
        step :math:`\mu_u - \Delta t\,\kappa_u\,\partial F/\partial\mu_u`; u_ff = G(μ_d) for
        the gravity prior."""
        s = self.settings
        prior = s.action_prior
        u_ff: Array = np.zeros(s.n)
        if prior is not None:
            if prior.kind == "gravity":
                assert self.robot is not None
                u_ff = self.robot.gravity_torque(goal)
            elif prior.u is not None:
                u_ff = prior.u
        if np.isinf(s.kappa_u):
            if prior is None:
                return f_star
            return (s.prec_u * f_star + prior.precision * u_ff) / (s.prec_u + prior.precision)
        grad = grad_free_energy_uaic_mu_u(state.mu_u - f_star, s.prec_u)
        if prior is not None:
            grad = grad + prior.precision * (state.mu_u - u_ff)
        return state.mu_u - s.dt * s.kappa_u * grad

    def step(
        self,
        state: UAICState,
        reading: Reading,
        goal: Array,
        prepared: Innovation | None = None,
    ) -> tuple[UAICState, Array, StepDiagnostics]:
        """One control step; ``prepared`` is this step's :meth:`prepare` if already taken."""
        s, n, prec = self.settings, self.settings.n, state.precision
        innov = self.prepare(state, reading) if prepared is None else prepared
        mu = self.estimator.update(innov, reading, prec)
        f_star, iota = self.goal_steering(mu, state.iota, goal)
        mu_u = saturated_action(self.action(state, f_star, goal), s.torque_limit)
        eps_x, eps_u = mu - innov.x_hat, mu_u - f_star
        if self.free_energy:  # F at the updated belief, term by term (free_energy_uaic)
            g_v = (
                self.camera.mean(mu[..., :n])
                if self.camera is not None
                else np.zeros(mu.shape[:-1] + (s.camera_dim,))
            )
            errors, present = sensory_errors(
                reading, mu[..., :n], mu[..., n:], g_v, self.camera is not None
            )
            terms = free_energy_uaic(
                *errors, eps_x, eps_u, prec.yq, prec.ydq, prec.yv, s.prec_x, s.prec_u, present
            )
        else:
            errors, terms = innov.errors, None
        u_hist = np.concatenate([mu_u[..., None, :], state.u_hist[..., :-1, :]], axis=-2)
        new_state = replace(state, mu_x=mu, mu_u=mu_u, iota=iota, u_hist=u_hist)
        diag = StepDiagnostics(innov.residual, *errors, eps_x, eps_u, terms)
        return new_state, mu_u, diag

    def recover(self, state: UAICState, sensor: Array, channel: Array, recovery: str) -> UAICState:
        """Recovery of each trial's isolation (sensor code −1: none): its precision zeroed
        (:meth:`~ftaic.inference.precision.SensoryPrecision.recovered`)."""
        return replace(state, precision=state.precision.recovered(sensor, channel, recovery))

    def stability_number(self, jac_gram_max: float, precision: SensoryPrecision) -> float:
        """dt κ_μ λ_max(H), H the Hessian of F in μ_x (an upper bound); < 2 is stable."""
        s, n = self.settings, self.settings.n
        cam = float(np.max(precision.yv)) * jac_gram_max if self.camera is not None else 0.0
        lam_q = float(np.max(precision.yq + s.prec_x[:n])) + cam
        lam_dq = float(np.max(precision.ydq + s.prec_x[n:]))
        return s.dt * s.kappa_mu * max(lam_q, lam_dq)
