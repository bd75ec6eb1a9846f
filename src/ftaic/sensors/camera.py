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


#: the planar arm's camera (the paper's): distortion coefficients, noise σ (m), reach L1 + L2 (m)
PLANAR_DISTORTION = (-1.5e-3, 5e-6, 0.0)
PLANAR_CAMERA_SIGMA = 0.01
PLANAR_REACH = 1.0446 + 1.0111


def scaled_distortion(reach: float, sigma: float) -> tuple[float, float, float]:
    r"""The planar arm's distortion carried to an arm of ``reach`` (m, in the image plane)
    seen with noise ``sigma`` (m): the same displacement in σ units at the same fraction of
    the reach (docs/urdf.md#camera). With s = reach / L and the displacement
    δ(r) = Σ_j K_j r^{2j+1}, δ'(s r)/σ' = δ(r)/σ holds for every r when

    .. math:: K'_j = K_j \,(\sigma'/\sigma)\, s^{-(2j+1)}, \quad j = 1, 2, 3.
    """
    s, ratio = reach / PLANAR_REACH, sigma / PLANAR_CAMERA_SIGMA
    k1, k2, k3 = PLANAR_DISTORTION
    return (k1 * ratio / s**3, k2 * ratio / s**5, k3 * ratio / s**7)


def image_plane_reach(robot: Robot, samples: int = 4000, seed: int = 0) -> float:
    """The largest image-plane radius ‖(x, y)‖ of the end effector over configurations drawn
    uniformly within the joint limits (each clipped to ±π), seeded."""
    lo, hi = robot.position_limits  # type: ignore[attr-defined]
    lo, hi = np.maximum(lo, -np.pi), np.minimum(hi, np.pi)
    q = np.random.default_rng(seed).uniform(lo, hi, size=(samples, robot.n))
    p = robot.end_effector_position(q)[..., :IMAGE_PLANE]
    return float(np.sqrt(np.sum(p * p, axis=-1)).max())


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
