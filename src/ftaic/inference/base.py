"""What every controller shares: the camera-model protocol, step diagnostics, the effort limits."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ftaic.inference.free_energy import FreeEnergyTerms, sensory_prediction_error
from ftaic.robots.base import Array
from ftaic.sensors.reading import Reading


class CameraModel(Protocol):
    """An observation model g_v(μ_q) with its Jacobian (the GP, or the exact camera)."""

    @property
    def dim(self) -> int: ...

    def mean(self, q: Array) -> Array: ...

    def mean_and_jacobian(self, q: Array) -> tuple[Array, Array]: ...


@dataclass(frozen=True)
class StepDiagnostics:
    """Everything one controller step computed.

    ``residual`` is the stacked innovation [ε_yq, ε_yq̇, ε_yv] at the point the step starts
    from, before the belief update (the fault-detection residual, docs/conventions.md#fault-detection), NaN where a
    channel was missing. The ``eps_*`` errors and the free-energy ``terms`` are evaluated at
    the updated belief: F is the value the step descended to. ``eps_prior`` is ε_x for the
    u-AIC and [ε_μ, ε_μ′] for the AIC.
    """

    residual: Array
    eps_yq: Array
    eps_ydq: Array
    eps_yv: Array
    eps_prior: Array
    eps_u: Array
    terms: FreeEnergyTerms | None

    @property
    def F(self) -> Array:
        """F at the updated belief; NaN when the controller was told not to evaluate it."""
        if self.terms is None:
            return np.full(self.residual.shape[:-1], np.nan)
        return self.terms.total


def saturated_action(u: Array, limit: Array | None) -> Array:
    r"""The action within the torque interface's effort limits τ̄ (robot.torque_limits,
    docs/urdf.md#torque-limits): :math:`u_i \leftarrow \min(\max(u_i, -\bar\tau_i), \bar\tau_i)`.
    ``None`` or ∞: no limit. A NaN stays NaN (a fault to detect, never a limit's value)."""
    return u if limit is None else np.clip(u, -limit, limit)


def camera_prediction(camera: CameraModel | None, q: Array, m: int) -> tuple[Array, Array]:
    """g_v(q) and ∂g_v/∂q, or zeros when the controller has no camera model."""
    if camera is None:
        batch = q.shape[:-1]
        return np.zeros(batch + (m,)), np.zeros(batch + (m, q.shape[-1]))
    return camera.mean_and_jacobian(q)


def sensory_errors(
    reading: Reading, mu_q: Array, mu_dq: Array, g_v: Array, use_camera: bool
) -> tuple[tuple[Array, Array, Array], tuple[Array, Array, Array]]:
    """(ε_yq, ε_yq̇, ε_yv) with missing channels zeroed, and their presence masks."""
    eq, pq = sensory_prediction_error(reading.y_q, mu_q)
    edq, pdq = sensory_prediction_error(reading.y_dq, mu_dq)
    y_v = reading.y_v if use_camera else np.full(np.shape(g_v), np.nan)
    ev, pv = sensory_prediction_error(np.broadcast_to(y_v, np.shape(g_v)), g_v)
    return (eq, edq, ev), (pq, pdq, pv)


def stacked_residual(errors: tuple[Array, Array, Array], present: tuple[Array, Array, Array]):
    eps = np.concatenate(errors, axis=-1)
    mask = np.concatenate(present, axis=-1)
    return np.where(mask, eps, np.nan)
