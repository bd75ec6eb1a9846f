r"""The goal-steering function f*(μ_x, μ_d) of the u-AIC: a PID on the beliefs
(docs/conventions.md#u-aic).

.. math:: f^*(\mu_x, \mu_d) = K_p(\mu_d - \mu_q) + K_d(\dot q_d - \mu_{\dot q}) + K_i\,\iota,
          \qquad \iota \leftarrow \mathrm{clip}(\iota + \Delta t\,(\mu_d - \mu_q), -\iota_{max}, \iota_{max})
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ftaic.linalg import matvec
from ftaic.robots.base import Array


@dataclass(frozen=True)
class PIDGains:
    """Gains as n×n matrices (a vector given in a scenario becomes a diagonal).

    ``i_clamp = "symmetric"`` clips ι to [−ι_max, ι_max]; ``"upper"`` only from above, as the
    authors' Matlab does.
    """

    kp: Array
    kd: Array
    ki: Array
    i_max: Array
    i_clamp: str = "symmetric"

    @staticmethod
    def as_matrix(value, n: int) -> Array:
        arr = np.asarray(value, dtype=float)
        if arr.ndim == 0:
            return float(arr) * np.eye(n)
        if arr.ndim == 1:
            return np.diag(arr)
        return arr


def integral_update(iota: Array, error: Array, dt: float, gains: PIDGains) -> Array:
    """ι ← clip(ι + Δt e, −ι_max, ι_max) (or only from above)."""
    new = iota + dt * error
    upper = np.minimum(new, gains.i_max)
    if gains.i_clamp == "upper":
        return upper
    return np.maximum(upper, -gains.i_max)


def pid_action(error: Array, error_rate: Array, iota: Array, gains: PIDGains) -> Array:
    """f* = K_p e + K_d ė + K_i ι with e = μ_d − μ_q and ė = q̇_d − μ_q̇ (all (..., n))."""
    return matvec(gains.kp, error) + matvec(gains.kd, error_rate) + matvec(gains.ki, iota)
