"""The camera: end-effector position seen through Brown radial (barrel) distortion
(docs/conventions.md#sensors)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ftaic.linalg import matmul
from ftaic.robots.base import Array, Robot

#: the image plane: the first two coordinates of the end-effector position (x, z of the
#: planar arm; x, y of a 3-D arm, whose depth z the distortion leaves alone)
IMAGE_PLANE = 2


def barrel_distortion(p: Array, coefficients: tuple[float, float, float]) -> Array:
    r"""Brown radial distortion about the arm's base, in the image plane.

    .. math:: p_d = p\,(1 + K_1 r^2 + K_2 r^4 + K_3 r^6), \quad r = \lVert p \rVert

    ``p`` has shape (..., 2) or (..., 3) in metres. The image plane is the first two
    coordinates: r is their norm and only they are scaled (a third, depth, passes through).
    """
    k1, k2, k3 = coefficients
    plane = p[..., :IMAGE_PLANE]
    r2 = np.sum(plane * plane, axis=-1, keepdims=True)
    distorted = plane * (1.0 + k1 * r2 + k2 * r2**2 + k3 * r2**3)
    return np.concatenate([distorted, p[..., IMAGE_PLANE:]], axis=-1)


def barrel_distortion_jacobian(p: Array, coefficients: tuple[float, float, float]) -> Array:
    """∂p_d/∂p of :func:`barrel_distortion`, shape (..., m, m) for p of shape (..., m)."""
    k1, k2, k3 = coefficients
    plane = p[..., :IMAGE_PLANE]
    r2 = np.sum(plane * plane, axis=-1)
    scale = 1.0 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    dscale_dr2 = k1 + 2 * k2 * r2 + 3 * k3 * r2**2
    m = p.shape[-1]
    jac = np.zeros(p.shape[:-1] + (m, m))
    jac[..., :IMAGE_PLANE, :IMAGE_PLANE] = scale[..., None, None] * np.eye(
        IMAGE_PLANE
    ) + 2.0 * dscale_dr2[..., None, None] * (plane[..., :, None] * plane[..., None, :])
    for c in range(IMAGE_PLANE, m):
        jac[..., c, c] = 1.0
    return jac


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
