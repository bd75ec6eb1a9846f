"""A robot backend on Pinocchio (PyPI ``pin``): any URDF arm, e.g. the Franka Emika Panda of
``example-robot-data``. Optional extra: ``pip install 'ftaic[panda]'``.

Dynamics u = M(q) q̈ + C(q, q̇) q̇ + D q̇ + G(q) with M from CRBA, C from
``computeCoriolisMatrix``, G from ``computeGeneralizedGravity``, D = diag of the URDF's joint
damping; the forward dynamics is ABA on u − D q̇, the inverse RNEA + D q̇. The end effector is
a frame's origin in the world; its Jacobian the translational rows of the frame Jacobian in
the world-aligned frame. Methods take a leading batch axis like the closed-form arm.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ftaic.errors import ConfigError
from ftaic.robots.base import Array, Robot

EXTRA_HINT = (
    "install the optional extra: pip install 'ftaic[panda]' (PyPI packages pin, example-robot-data)"
)


def _pinocchio() -> Any:
    try:
        import pinocchio
    except ImportError:
        raise ConfigError(f"robot: Pinocchio is not installed; {EXTRA_HINT}") from None
    return pinocchio


def parsed_model(pin: Any, path: Path) -> Any:
    """The URDF parsed by Pinocchio, or a one-line error saying why not."""
    try:
        model = pin.buildModelFromUrdf(str(path))
    except (RuntimeError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"robot.urdf: Pinocchio cannot read {path} ({first})") from None
    if model.nq != model.nv:
        raise ConfigError(f"robot.urdf: {path} has joints with nq != nv (continuous or "
                          "floating); the loop runs revolute and prismatic joints")  # fmt: skip
    return model


def cmeel_share_dirs() -> list[Path]:
    """The ``share`` folders of installed cmeel packages (example-robot-data's URDFs and
    meshes), in ``sys.path`` order, each once: ``cmeel.prefix`` in a path entry or three
    levels above it (a ``lib/pythonX.Y/site-packages`` entry of the prefix)."""
    out: list[Path] = []
    for base in map(Path, sys.path):
        for prefix in (base / "cmeel.prefix", base.parent.parent.parent / "cmeel.prefix"):
            if (prefix / "share").is_dir() and prefix / "share" not in out:
                out.append(prefix / "share")
    return out


def panda_urdf() -> Path:
    """The Panda URDF shipped by example-robot-data (found in its cmeel prefix)."""
    for share in cmeel_share_dirs():
        path = share / "example-robot-data/robots/panda_description/urdf/panda.urdf"
        if path.exists():
            return path
    raise ConfigError(f"robot.model: the Panda URDF of example-robot-data is missing; {EXTRA_HINT}")


def _batched(fn, *arrays: Array) -> Array:
    """Apply a one-sample function over the leading batch axes of its arguments."""
    lead = np.shape(arrays[0])[:-1]
    flat = [np.reshape(a, (-1, np.shape(a)[-1])) for a in arrays]
    out = [fn(*(a[i] for a in flat)) for i in range(flat[0].shape[0])]
    return np.reshape(np.array(out), lead + np.shape(out[0]))


@dataclass(frozen=True, eq=False)
class PinocchioRobot(Robot):
    """A URDF arm on Pinocchio; ``locked`` joints (e.g. the Panda's fingers) are fixed at 0."""

    urdf: str
    ee_frame: str
    locked: tuple[str, ...] = ()
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    #: reflected rotor inertia added to each joint's diagonal of M (kg·m²), one number or one
    #: per joint; a URDF has none
    armature: float | tuple[float, ...] = 0.0
    task_dim: int = 3
    n: int = field(init=False)
    _model: Any = field(init=False, repr=False)
    _data: Any = field(init=False, repr=False)
    _frame: int = field(init=False, repr=False)

    def __post_init__(self) -> None:
        pin = _pinocchio()
        model = parsed_model(pin, Path(self.urdf))
        if self.locked:
            ids = [model.getJointId(name) for name in self.locked]
            model = pin.buildReducedModel(model, ids, pin.neutral(model))
        model.gravity.linear = np.asarray(self.gravity, dtype=float)
        armature = np.asarray(self.armature, dtype=float).ravel()
        if armature.size not in (1, model.nv):
            raise ConfigError(f"robot.armature: got {armature.size} values; expected one "
                              f"number or {model.nv}, one per joint")  # fmt: skip
        model.armature = np.broadcast_to(armature, (model.nv,)).copy()
        if not model.existFrame(self.ee_frame):
            raise ConfigError(f"robot: no frame {self.ee_frame!r} in {self.urdf}")
        object.__setattr__(self, "_model", model)
        object.__setattr__(self, "_data", model.createData())
        object.__setattr__(self, "_frame", model.getFrameId(self.ee_frame))
        object.__setattr__(self, "n", int(model.nv))

    # -- limits from the URDF ------------------------------------------------------------
    @property
    def pinocchio_model(self) -> Any:
        """The ``pinocchio.Model`` parsed from the URDF (fingers locked), read-only by use."""
        return self._model

    @property
    def frame_id(self) -> int:
        """The end-effector frame's index in :attr:`pinocchio_model`."""
        return self._frame

    @property
    def position_limits(self) -> tuple[Array, Array]:
        return np.array(self._model.lowerPositionLimit), np.array(self._model.upperPositionLimit)

    @property
    def velocity_limits(self) -> Array:
        return np.array(self._model.velocityLimit)

    @property
    def torque_limits(self) -> Array:
        """The file's effort limits (N·m); a joint whose file gives none (0) is unlimited (∞)."""
        limits = np.array(self._model.effortLimit, dtype=float)
        return np.where(limits > 0, limits, np.inf)

    # -- dynamics --------------------------------------------------------------------------
    def mass_matrix(self, q: Array) -> Array:
        pin, model, data = _pinocchio(), self._model, self._data

        def one(qi: Array) -> Array:
            M = pin.crba(model, data, qi)
            return np.triu(M) + np.triu(M, 1).T  # CRBA fills the upper triangle

        return _batched(one, q)

    def coriolis_matrix(self, q: Array, dq: Array) -> Array:
        pin, model, data = _pinocchio(), self._model, self._data
        return _batched(lambda qi, vi: pin.computeCoriolisMatrix(model, data, qi, vi).copy(), q, dq)

    def damping_matrix(self) -> Array:
        return np.diag(np.array(self._model.damping, dtype=float))

    def gravity_torque(self, q: Array) -> Array:
        pin, model, data = _pinocchio(), self._model, self._data
        return _batched(lambda qi: pin.computeGeneralizedGravity(model, data, qi).copy(), q)

    def nonlinear_effects(self, q: Array, dq: Array) -> Array:
        """C(q, q̇) q̇ + G(q) by RNEA with q̈ = 0 (Pinocchio's nle)."""
        pin, model, data = _pinocchio(), self._model, self._data
        return _batched(lambda qi, vi: pin.nonLinearEffects(model, data, qi, vi).copy(), q, dq)

    def forward_dynamics(self, q: Array, dq: Array, u: Array) -> Array:
        """q̈ by ABA on the torque minus the joint damping."""
        pin, model, data = _pinocchio(), self._model, self._data
        D = np.array(self._model.damping, dtype=float)
        return _batched(
            lambda qi, vi, ui: pin.aba(model, data, qi, vi, ui - D * vi).copy(), q, dq, u
        )

    def inverse_dynamics(self, q: Array, dq: Array, ddq: Array) -> Array:
        """u by RNEA plus the joint damping."""
        pin, model, data = _pinocchio(), self._model, self._data
        D = np.array(self._model.damping, dtype=float)
        return _batched(lambda qi, vi, ai: pin.rnea(model, data, qi, vi, ai) + D * vi, q, dq, ddq)

    def max_task_jacobian_gram_eigenvalue(self) -> float:
        """max λ(JᵀJ) of the end-effector Jacobian over 2000 configurations drawn uniformly
        within the joint limits (seeded), times 1.1 for the configurations between them."""
        cached = self.__dict__.get("_gram_max")
        if cached is None:
            lo, hi = self.position_limits
            q = np.random.default_rng(0).uniform(lo, hi, size=(2000, self.n))
            jac = self.end_effector_jacobian(q)
            cached = 1.1 * float(np.linalg.eigvalsh(np.swapaxes(jac, -1, -2) @ jac).max())
            object.__setattr__(self, "_gram_max", cached)
        return cached

    # -- kinematics ------------------------------------------------------------------------
    def end_effector_position(self, q: Array) -> Array:
        pin, model, data, frame = _pinocchio(), self._model, self._data, self._frame

        def one(qi: Array) -> Array:
            pin.framesForwardKinematics(model, data, qi)
            return data.oMf[frame].translation[: self.task_dim].copy()

        return _batched(one, q)

    def end_effector_jacobian(self, q: Array) -> Array:
        pin, model, data, frame = _pinocchio(), self._model, self._data, self._frame
        world = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

        def one(qi: Array) -> Array:
            J = pin.computeFrameJacobian(model, data, qi, frame, world)
            return J[: self.task_dim].copy()

        return _batched(one, q)


#: reflected motor inertia of each Panda joint (kg·m²), as MuJoCo Menagerie's Panda model.
#: The URDF has none; without it the wrist's inertia about its axis is 0.007 kg·m² and the
#: authors' K_d = 30 makes the 1 kHz loop unstable (dt K_d / M_77 = 4.5 > 2; docs/panda.md)
PANDA_ARMATURE = 0.1


def panda(gravity_compensation: bool = False) -> PinocchioRobot:
    """The Franka Emika Panda (7 joints; the fingers locked), end effector ``panda_hand``,
    with the motors' reflected inertia :data:`PANDA_ARMATURE` on every joint.

    ``gravity_compensation``: its torque interface adds G(q) to the command; the plant seen
    from the command is then the arm without gravity (:func:`ftaic.robots.make_robot`)."""
    return PinocchioRobot(
        urdf=str(panda_urdf()),
        ee_frame="panda_hand",
        locked=("panda_finger_joint1", "panda_finger_joint2"),
        gravity=(0.0, 0.0, 0.0) if gravity_compensation else (0.0, 0.0, -9.81),
        armature=PANDA_ARMATURE,
    )
