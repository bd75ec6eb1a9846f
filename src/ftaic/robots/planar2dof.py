"""The planar 2-DOF arm of the paper's simulation study
(docs/conventions.md#the-planar-arm).

Parameter table (source: the authors' Matlab ``RealrobotDynamics.m``, the companion code of
Pezzato et al. 2020 and of this paper):

=========  ============  ============  ======
symbol     link 1        link 2        unit
=========  ============  ============  ======
I_iz       1.0209        1.0218        kg·m²
m_i        2.1368        2.2418        kg
L_i        1.0446        1.0111        m
Lg_i       0.5451        0.5075        m
D_ii       101.519       103.8566      N·m·s
=========  ============  ============  ======

g = 9.81 m/s². A second published set ("heavy") uses m1 = 5.1368, m2 = 5.2418 kg.

Joint angles are measured from the horizontal; q = [−π/2, 0] hangs straight down and gravity
acts along −z. The end effector is at x = L1 c1 + L2 c12, z = L1 s1 + L2 s12.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ftaic.errors import ConfigError
from ftaic.robots.base import Array, Robot


@dataclass(frozen=True)
class Planar2DOFParameters:
    """Inertial, geometric and friction parameters of the planar arm
    (docs/conventions.md#the-planar-arm)."""

    I1z: float = 1.0209
    I2z: float = 1.0218
    m1: float = 2.1368
    m2: float = 2.2418
    L1: float = 1.0446
    L2: float = 1.0111
    Lg1: float = 0.5451
    Lg2: float = 0.5075
    g: float = 9.81
    d1: float = 101.519
    d2: float = 103.8566


#: the planar arms' PID where ``[controller.pid]`` leaves a gain out (docs/decisions.md):
#: |e_ss| <= 1e-3 rad noise-free on the paper's run
PLANAR_PID: dict[str, list[float]] = {"kp": [600.0, 300.0], "kd": [40.0, 20.0],
                                      "ki": [1500.0, 800.0], "i_max": [0.2, 0.1]}  # fmt: skip

PRESETS: dict[str, Planar2DOFParameters] = {
    "planar2dof": Planar2DOFParameters(),
    "heavy": Planar2DOFParameters(m1=5.1368, m2=5.2418),
}


@dataclass(frozen=True)
class Planar2DOF(Robot):
    """Closed-form M, C, D, G of the planar 2-DOF arm (docs/conventions.md#the-planar-arm)."""

    params: Planar2DOFParameters = field(default_factory=Planar2DOFParameters)
    n: int = 2
    task_dim: int = 2

    @classmethod
    def from_preset(cls, name: str) -> Planar2DOF:
        try:
            return cls(PRESETS[name])
        except KeyError:
            raise ConfigError(
                f"robot.model: unknown preset {name!r}; expected one of {sorted(PRESETS)}"
            ) from None

    def mass_matrix(self, q: Array) -> Array:
        p = self.params
        c2 = np.cos(q[..., 1])
        m11 = p.I1z + p.I2z + p.Lg1**2 * p.m1 + p.m2 * (p.L1**2 + p.Lg2**2 + 2 * p.L1 * p.Lg2 * c2)
        m12 = p.I2z + p.m2 * (p.Lg2**2 + p.L1 * p.Lg2 * c2)
        m22 = np.full_like(c2, p.I2z + p.Lg2**2 * p.m2)
        return np.stack([np.stack([m11, m12], -1), np.stack([m12, m22], -1)], -2)

    def coriolis_matrix(self, q: Array, dq: Array) -> Array:
        p = self.params
        h = p.L1 * p.Lg2 * p.m2 * np.sin(q[..., 1])
        dq1, dq2 = dq[..., 0], dq[..., 1]
        row1 = np.stack([-h * dq2, -h * (dq1 + dq2)], -1)
        row2 = np.stack([h * dq1, np.zeros_like(h)], -1)
        return np.stack([row1, row2], -2)

    def damping_matrix(self) -> Array:
        return np.diag([self.params.d1, self.params.d2])

    def gravity_torque(self, q: Array) -> Array:
        p = self.params
        c1 = np.cos(q[..., 0])
        c12 = np.cos(q[..., 0] + q[..., 1])
        return p.g * np.stack(
            [p.m1 * p.Lg1 * c1 + p.m2 * (p.Lg2 * c12 + p.L1 * c1), p.m2 * p.Lg2 * c12], -1
        )

    def potential_energy(self, q: Array) -> Array:
        """V(q) with ∂V/∂q = G(q) (zero at the horizontal)."""
        p = self.params
        s1 = np.sin(q[..., 0])
        s12 = np.sin(q[..., 0] + q[..., 1])
        return p.g * (p.m1 * p.Lg1 * s1 + p.m2 * (p.L1 * s1 + p.Lg2 * s12))

    def end_effector_position(self, q: Array) -> Array:
        p = self.params
        q1, q12 = q[..., 0], q[..., 0] + q[..., 1]
        x = p.L1 * np.cos(q1) + p.L2 * np.cos(q12)
        z = p.L1 * np.sin(q1) + p.L2 * np.sin(q12)
        return np.stack([x, z], -1)

    def end_effector_jacobian(self, q: Array) -> Array:
        p = self.params
        q1, q12 = q[..., 0], q[..., 0] + q[..., 1]
        s1, c1, s12, c12 = np.sin(q1), np.cos(q1), np.sin(q12), np.cos(q12)
        row_x = np.stack([-p.L1 * s1 - p.L2 * s12, -p.L2 * s12], -1)
        row_z = np.stack([p.L1 * c1 + p.L2 * c12, p.L2 * c12], -1)
        return np.stack([row_x, row_z], -2)

    def max_task_jacobian_gram_eigenvalue(self) -> float:
        # λ_max(JᵀJ) depends on q2 only; its maximum over q2 is at q2 = 0:
        # (L1 + L2)² + L2² ≈ 5.25 for the default table
        # (docs/conventions.md#stability-of-the-belief-step).
        q2 = np.linspace(-np.pi, np.pi, 721)
        q = np.stack([np.zeros_like(q2), q2], -1)
        jac = self.end_effector_jacobian(q)
        return float(np.linalg.eigvalsh(np.swapaxes(jac, -1, -2) @ jac).max())
