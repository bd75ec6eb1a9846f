"""The camera: end-effector position seen through Brown radial (barrel) distortion (SPEC §2)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ftaic.linalg import matmul
from ftaic.robots.base import Array, Robot


def barrel_distortion(p: Array, coefficients: tuple[float, float, float]) -> Array:
    r"""Brown radial distortion about the arm's base.

    .. math:: p_d = p\,(1 + K_1 r^2 + K_2 r^4 + K_3 r^6), \quad r = \lVert p \rVert

    ``p`` has shape (..., 2) in metres; the distortion acts in the image plane.
    """
    k1, k2, k3 = coefficients
    r2 = np.sum(p * p, axis=-1, keepdims=True)
    return p * (1.0 + k1 * r2 + k2 * r2**2 + k3 * r2**3)


def barrel_distortion_jacobian(p: Array, coefficients: tuple[float, float, float]) -> Array:
    """∂p_d/∂p of :func:`barrel_distortion`, shape (..., 2, 2)."""
    k1, k2, k3 = coefficients
    r2 = np.sum(p * p, axis=-1)
    scale = 1.0 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    dscale_dr2 = k1 + 2 * k2 * r2 + 3 * k3 * r2**2
    eye = np.eye(p.shape[-1])
    return scale[..., None, None] * eye + 2.0 * dscale_dr2[..., None, None] * (
        p[..., :, None] * p[..., None, :]
    )


@dataclass(frozen=True)
class DistortedCamera:
    """The noise-free camera map q ↦ distort(fk(q)), with its exact Jacobian.

    Serves as the plant's camera and as an exact observation model (an alternative to the
    GP, for ablations and noise-free checks).
    """

    robot: Robot
    distortion: tuple[float, float, float] = (-1.5e-3, 5e-6, 0.0)

    @property
    def dim(self) -> int:
        return self.robot.task_dim

    def mean(self, q: Array) -> Array:
        return barrel_distortion(self.robot.end_effector_position(q), self.distortion)

    def mean_and_jacobian(self, q: Array) -> tuple[Array, Array]:
        p = self.robot.end_effector_position(q)
        jac = matmul(
            barrel_distortion_jacobian(p, self.distortion), self.robot.end_effector_jacobian(q)
        )
        return barrel_distortion(p, self.distortion), jac
