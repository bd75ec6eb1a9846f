"""A robot interface generic in the number of joints n.

Every method accepts arrays with any leading batch axes (the trial axis first,
docs/conventions.md#vectors-and-batches): ``q`` and ``dq`` have shape ``(..., n)``; matrices
come back as ``(..., n, n)``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ftaic.errors import NumericalError
from ftaic.linalg import dot, matvec

Array = NDArray[Any]  # float arrays; bool masks share the alias


def cholesky_solve(matrix: Array, rhs: Array) -> Array:
    """Solve ``matrix @ x = rhs`` for symmetric positive-definite ``matrix`` by Cholesky.

    Works on stacks: ``matrix`` is ``(..., n, n)`` and ``rhs`` is ``(..., n)``. The two
    triangular solves are written as loops over n (n is small) vectorised over the stack.
    """
    try:
        chol = np.linalg.cholesky(matrix)
    except np.linalg.LinAlgError as exc:  # pragma: no cover - physical M is always SPD
        raise NumericalError(
            "mass matrix is not positive definite: check the robot's inertial parameters"
        ) from exc
    n = rhs.shape[-1]
    y = np.empty(np.broadcast_shapes(chol.shape[:-1], rhs.shape), dtype=float)
    for i in range(n):  # forward substitution, L y = b
        acc = rhs[..., i] - dot(chol[..., i, :i], y[..., :i])
        y[..., i] = acc / chol[..., i, i]
    x = np.empty_like(y)
    for i in reversed(range(n)):  # back substitution, L^T x = y
        acc = y[..., i] - dot(chol[..., i + 1 :, i], x[..., i + 1 :])
        x[..., i] = acc / chol[..., i, i]
    return x


class Robot(ABC):
    """Rigid-body manipulator u = M(q) q̈ + C(q, q̇) q̇ + D q̇ + G(q)."""

    #: number of joints
    n: int
    #: dimension of the end-effector position the camera sees
    task_dim: int

    @abstractmethod
    def mass_matrix(self, q: Array) -> Array:
        """Joint-space inertia matrix M(q), shape (..., n, n)."""

    @abstractmethod
    def coriolis_matrix(self, q: Array, dq: Array) -> Array:
        """Coriolis and centrifugal matrix C(q, q̇), shape (..., n, n)."""

    @abstractmethod
    def damping_matrix(self) -> Array:
        """Viscous friction matrix D, shape (n, n)."""

    @abstractmethod
    def gravity_torque(self, q: Array) -> Array:
        """Gravity torque G(q), shape (..., n)."""

    @abstractmethod
    def end_effector_position(self, q: Array) -> Array:
        """Forward kinematics of the end effector, shape (..., task_dim)."""

    @abstractmethod
    def end_effector_jacobian(self, q: Array) -> Array:
        """∂p/∂q of :meth:`end_effector_position`, shape (..., task_dim, n)."""

    @property
    def position_limits(self) -> tuple[Array, Array]:
        """Lower and upper joint angles (rad), each (n,); ±∞ for a joint that turns freely
        (the planar arms). A URDF arm's are its file's."""
        return np.full(self.n, -np.inf), np.full(self.n, np.inf)

    @property
    def torque_limits(self) -> Array:
        """The effort limit of each joint (N·m), (n,); ∞ for none (the planar arms). A URDF
        arm's are its file's."""
        return np.full(self.n, np.inf)

    def bias_torque(self, q: Array, dq: Array) -> Array:
        """C(q, q̇) q̇ + D q̇ + G(q), shape (..., n)."""
        c = self.coriolis_matrix(q, dq)
        return matvec(c, dq) + matvec(self.damping_matrix(), dq) + self.gravity_torque(q)

    def forward_dynamics(self, q: Array, dq: Array, u: Array) -> Array:
        """q̈ = M(q)⁻¹ (u − C q̇ − D q̇ − G), by a Cholesky solve."""
        return cholesky_solve(self.mass_matrix(q), u - self.bias_torque(q, dq))

    def inverse_dynamics(self, q: Array, dq: Array, ddq: Array) -> Array:
        """u = M(q) q̈ + C q̇ + D q̇ + G."""
        return matvec(self.mass_matrix(q), ddq) + self.bias_torque(q, dq)

    def kinetic_energy(self, q: Array, dq: Array) -> Array:
        """½ q̇ᵀ M(q) q̇."""
        return 0.5 * dot(dq, matvec(self.mass_matrix(q), dq))

    def max_task_jacobian_gram_eigenvalue(self) -> float:
        """An upper estimate of λ_max(Jᵀ J) over the joint space (used for step stability)."""
        return float("nan")
