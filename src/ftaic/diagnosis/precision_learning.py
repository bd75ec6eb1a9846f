r"""Precision learning: the recovery ``[fdi] recovery = "learned"`` (docs/fdi.md#precision-learning).

The paper zeroes a faulty sensor's precision for good and names learning the precisions as
future work (§IV-D). Here each channel i of the controller keeps its precision as a learned
weight of its nominal one, :math:`P_i = w_i P_i^0`, :math:`w_i = e^{\lambda_i}`. The
channel's term of the free energy at the prediction, with the innovation whitened by the
healthy moments of a residual test (:math:`z_i = (r_i - \bar r_i)/\sigma_i`, so that
:math:`E z_i^2 = 1` on healthy runs; the encoders and velocity sensors on F_p's, the camera
on the controller's: :func:`learning_sources`) and the Gaussian's log-normaliser kept (it is
what stops the weight from going to zero), is

.. math:: F_i(\lambda_i) = \tfrac12 e^{\lambda_i} z_i^2 - \tfrac12 \lambda_i + \text{const},
          \qquad \frac{\partial F_i}{\partial \lambda_i} = \tfrac12\,(e^{\lambda_i} z_i^2 - 1),

zero at :math:`w_i = 1/z_i^2`: a channel earns the inverse of its squared error in healthy
σ, about 1 in health and :math:`1/z^2` under a fault of z σ. The update law is one gradient
step per control step, projected on the band :math:`[\ln w_{min}, 0]` (never above the
nominal precision, so the stability bound of the belief update still holds):

.. math:: \lambda_i \leftarrow \operatorname{clip}\big(\lambda_i - \Delta t\,\kappa_\lambda\,
          \partial F_i/\partial\lambda_i,\ \ln w_{min},\ 0\big).

A missing reading (NaN: a dropout) carries no error: its λ stays where it is. Reference path
only for now (:func:`ftaic.fast.driver.supported` sends such a run there).
"""

from __future__ import annotations

import numpy as np

from ftaic.robots.base import Array


def precision_free_energy(log_weight: Array, z: Array) -> Array:
    r"""F_i(λ_i) = ½ e^{λ_i} z_i² − ½ λ_i, per channel."""
    return 0.5 * np.exp(log_weight) * z * z - 0.5 * log_weight


def grad_precision_free_energy(log_weight: Array, z: Array) -> Array:
    r"""∂F_i/∂λ_i = ½ (e^{λ_i} z_i² − 1), per channel."""
    return 0.5 * (np.exp(log_weight) * z * z - 1.0)


def learned_log_weights(log_weight: Array, z: Array, dt: float, rate: float,
                        floor: float) -> Array:  # fmt: skip
    r"""The update law: λ ← clip(λ − Δt κ_λ ∂F/∂λ, ln w_min, 0); where z is NaN (a missing
    reading) λ is kept."""
    step = log_weight - dt * rate * grad_precision_free_energy(log_weight, z)
    stepped = np.clip(step, np.log(floor), 0.0)
    return np.where(np.isfinite(z), stepped, log_weight)


def learned_precision(nominal: Array, log_weight: Array) -> Array:
    r"""The controller's precisions P_i = e^{λ_i} P_i⁰ (stacked as nominal)."""
    return nominal * np.exp(log_weight)


class PrecisionLearner:
    """The learned log-weights λ (B, 2n + m) of a batch, each channel on the z-scores of the
    test named for it in ``sources`` (test name → its global channels): see
    :func:`learning_sources`."""

    def __init__(self, tests: dict, sources: dict[str, list[int]], nominal: Array,  # noqa: ANN001
                 dt: float, rate: float, floor: float, steps: int) -> None:  # fmt: skip
        self.tests, self.sources = tests, sources
        self.nominal = np.array(nominal, dtype=float)
        self.dt, self.rate, self.floor = dt, rate, floor
        self.log_weight = np.zeros(self.nominal.shape)
        #: w = e^λ after each step, (B, steps, 2n + m)
        self.record = np.ones((self.nominal.shape[0], steps, self.nominal.shape[1]))

    def step(self, k: int, residuals: dict[str, Array]) -> Array:
        """λ after step k's residuals (by test name, each (B, 2n + m)); returns P = e^λ P⁰."""
        z = np.full(self.log_weight.shape, np.nan)
        for name, wanted in self.sources.items():
            test = self.tests[name]
            columns = [test.channels.index(c) for c in wanted]
            z[:, wanted] = test.z_scores(k, residuals[name])[:, columns]
        self.log_weight = learned_log_weights(self.log_weight, z, self.dt, self.rate, self.floor)
        self.record[:, k] = self.weight
        return learned_precision(self.nominal, self.log_weight)

    @property
    def weight(self) -> Array:
        """w = e^λ (B, 2n + m)."""
        return np.exp(self.log_weight)


def learning_sources(n: int, m: int, camera: bool) -> dict[str, list[int]]:
    """Which test's z-score each channel learns from. The encoders and velocity sensors from
    F_p's (its own fixed precisions: a weight the controller lowers does not move the belief
    it is measured against; on the controller's own z-scores a velocity weight lowered to
    0.64 let its z grow from 2.4 to 38 in two steps of a healthy run, and every weight fell
    to the floor); the camera from the controller's (the encoders anchor its belief, so a
    lowered camera weight barely moves it). docs/fdi.md#precision-learning."""
    sources = {"proprioceptive": list(range(2 * n))}
    if camera:
        sources["controller"] = list(range(2 * n, 2 * n + m))
    return sources
