"""The camera: end-effector position seen through Brown radial (barrel) distortion
(docs/conventions.md#sensors)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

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


def rpy_matrix(rpy: tuple[float, float, float]) -> Array:
    """The rotation R = Rz(yaw) Ry(pitch) Rx(roll) of URDF's ``rpy = (roll, pitch, yaw)``
    (rad): its columns are the rotated frame's axes in the parent frame."""
    roll, pitch, yaw = rpy
    cr, sr, cp, sp, cy, sy = (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch),
                              np.cos(yaw), np.sin(yaw))  # fmt: skip
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])  # fmt: skip


def camera_frame(
    position: tuple[float, float, float] | None, rpy: tuple[float, float, float] | None
) -> Array:
    """The camera's frame in the base frame as a (4, 3) array: rows 0-2 the rotation R_c
    (:func:`rpy_matrix`), row 3 the origin t_c; omitted: the identity, zero (the base frame)."""
    frame = np.zeros((4, 3))
    frame[:3] = np.eye(3) if rpy is None else rpy_matrix(rpy)
    if position is not None:
        frame[3] = position
    return frame


def in_camera_frame(frame: Array, p: Array) -> Array:
    r"""The point ``p`` (..., 3) of the base frame in the camera's ``frame``
    (:func:`camera_frame`): :math:`p_c = R_c^\top (p - t_c)`, i.e.
    p_c,i = Σ_j R_c,ji (p_j − t_c,j), summed over j in order (as the compiled twin does)."""
    d = p - frame[3]
    R = frame[:3]
    return d[..., 0:1] * R[0] + d[..., 1:2] * R[1] + d[..., 2:3] * R[2]


def jacobian_in_camera_frame(frame: Array, J: Array) -> Array:
    r""":math:`R_c^\top J` of a Jacobian ``J`` (..., 3, n) of a base-frame point: row i is
    Σ_j R_c,ji J_j, summed over j in order."""
    R = frame[:3]
    return (R[0][:, None] * J[..., 0:1, :] + R[1][:, None] * J[..., 1:2, :]
            + R[2][:, None] * J[..., 2:3, :])  # fmt: skip


@dataclass(frozen=True)
class DistortedCamera:
    r"""The noise-free camera map q ↦ distort(R_cᵀ (fk(q) − t_c)), with its exact Jacobian
    ∂distort/∂p · R_cᵀ · J(q).

    ``position`` t_c (m) and ``rpy`` (rad, URDF's R_c = Rz(yaw) Ry(pitch) Rx(roll)) place a
    3-D arm's camera in the base frame (its optical axis its z, its image plane its x, y);
    omitted, the camera frame is the base frame and the map is distort(fk(q)) as computed
    before the placement existed (no transform is applied).

    Serves as the plant's camera and as an exact observation model (an alternative to the
    GP, for ablations and noise-free checks).
    """

    robot: Robot
    distortion: tuple[float, float, float] = (-1.5e-3, 5e-6, 0.0)
    position: tuple[float, float, float] | None = None
    rpy: tuple[float, float, float] | None = None

    @property
    def dim(self) -> int:
        return self.robot.task_dim

    @property
    def placed(self) -> bool:
        """Whether a placement is given (else the camera frame is the base frame)."""
        return self.position is not None or self.rpy is not None

    @cached_property  # built once: the reference loop reads it at every camera call
    def frame(self) -> Array:
        """The camera frame, (4, 3): rows 0-2 R_c, row 3 t_c (:func:`camera_frame`)."""
        return camera_frame(self.position, self.rpy)

    def point(self, q: Array) -> Array:
        """The end effector's position in the camera frame (the base frame's if unplaced)."""
        p = self.robot.end_effector_position(q)
        return in_camera_frame(self.frame, p) if self.placed else p

    def mean(self, q: Array) -> Array:
        return barrel_distortion(self.point(q), self.distortion)

    def mean_and_jacobian(self, q: Array) -> tuple[Array, Array]:
        p, J = self.robot.end_effector_position(q), self.robot.end_effector_jacobian(q)
        if self.placed:
            frame = self.frame
            p, J = in_camera_frame(frame, p), jacobian_in_camera_frame(frame, J)
        jac = matmul(barrel_distortion_jacobian(p, self.distortion), J)
        return barrel_distortion(p, self.distortion), jac
