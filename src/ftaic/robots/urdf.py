"""Any serial arm from a URDF (``robot.model = "urdf"``, docs/urdf.md): the file found by path
or by its name in example-robot-data, checked for what the loop can run, and the defaults
the scenario leaves to the robot (PID gains, GP box).

The PID default is the Panda preset's rule (docs/panda.md): a PD critically damped at
ω = :data:`PD_BANDWIDTH` rad/s on the diagonal of M(q0), K_p = ω² M_ii, K_d = 2 ω M_ii less
the joint's own damping;
with gravity compensated no integral (K_i = 0), else K_i = ω K_p / 2, which keeps the
closed loop M s³ + K_d s² + K_p s + K_i stable (Routh: K_d K_p > M K_i, i.e. ω/2 < 2 ω).
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from ftaic.errors import ConfigError
from ftaic.robots.pinocchio_robot import cmeel_share_dirs

#: the closed-loop bandwidth of the default PD (rad/s), as the Panda preset's gains
PD_BANDWIDTH = 8.0
#: the default GP box: the task's joint range (q0 and every target) widened by this (rad)
GP_BOX_MARGIN = 0.3
#: the default integral limit ι_max of every joint (rad·s)
DEFAULT_I_MAX = 0.2


def example_robot_data_dir() -> Path | None:
    """``share/example-robot-data/robots`` of the installed example-robot-data (cmeel prefix)."""
    for share in cmeel_share_dirs():
        path = share / "example-robot-data/robots"
        if path.is_dir():
            return path
    return None


def example_robot_names() -> dict[str, Path]:
    """Every URDF of example-robot-data by its file name without ``.urdf``."""
    root = example_robot_data_dir()
    if root is None:
        return {}
    return {p.stem: p for p in sorted(root.glob("*/*/*.urdf"))}


def find_urdf(urdf: str) -> Path:
    """``robot.urdf``: an existing file, else the name of an example-robot-data URDF."""
    path = Path(urdf).expanduser()
    if path.is_file():
        return path.resolve()
    names = example_robot_names()
    if urdf in names:
        return names[urdf]
    if urdf.endswith(".urdf") or "/" in urdf:
        raise ConfigError(f"robot.urdf: no file {urdf!r}; give an existing URDF file "
                          "(relative paths start at the scenario file) or a robot name")  # fmt: skip
    close = [n for n in names if urdf.lower() in n.lower()][:8]
    hint = f" (did you mean {', '.join(close)}?)" if close else ""
    raise ConfigError(f"robot.urdf: {urdf!r} is neither a file nor an example-robot-data "
                      f"URDF{hint}; `ftaic schema` lists the fields, docs/urdf.md the names")  # fmt: skip


def urdf_digest(path: Path) -> str:
    """A hash of the file's content: the GP cache and calibrations follow edits of the file."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


@lru_cache(maxsize=32)
def _parsed_file(urdf: str) -> Any:
    """The URDF parsed once per process (read only: the checks of a scenario)."""
    from ftaic.robots.pinocchio_robot import _pinocchio, parsed_model

    return parsed_model(_pinocchio(), find_urdf(urdf))


def urdf_frame_exists(urdf: str, frame: str) -> bool:
    return bool(_parsed_file(urdf).existFrame(frame))


def urdf_joint_count(urdf: str, locked: tuple[str, ...]) -> int:
    """Joints of the arm once ``locked`` are fixed (parses the file, no robot built)."""
    model = _parsed_file(urdf)
    unknown = [name for name in locked if not model.existJointName(name)]
    if unknown:
        joints = [model.names[i] for i in range(1, model.njoints)]
        raise ConfigError(f"robot.locked_joints: no joint {unknown[0]!r} in {urdf}; its "
                          f"joints are {joints}")  # fmt: skip
    return int(model.nv) - sum(model.joints[model.getJointId(n)].nv for n in locked)


def critically_damped_pd(mass_diagonal: np.ndarray, bandwidth: float = PD_BANDWIDTH
                         ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """K_p = ω² M_ii, K_d = 2 ω M_ii: each joint a critically damped second order at ω."""
    m = np.asarray(mass_diagonal, dtype=float)
    return bandwidth**2 * m, 2.0 * bandwidth * m


def model_pid(robot: Any, q0: np.ndarray, gravity_compensated: bool) -> dict[str, list[float]]:
    """The PID a URDF arm (or the Panda) gets when ``[controller.pid]`` leaves a gain out:
    :func:`critically_damped_pd`, less the joint's own damping D_ii, which damps the loop too
    (K_d = max(2 ω M_ii − D_ii, 0): a joint damped more than critically by itself gets none)."""
    diag = np.diag(robot.mass_matrix(np.asarray(q0, dtype=float)))
    kp, kd = critically_damped_pd(diag)
    kd = np.maximum(kd - np.diag(robot.damping_matrix()), 0.0)
    ki = np.zeros_like(kp) if gravity_compensated else 0.5 * PD_BANDWIDTH * kp
    return {"kp": kp.tolist(), "kd": kd.tolist(), "ki": ki.tolist(),
            "i_max": [DEFAULT_I_MAX] * len(kp)}  # fmt: skip


def task_gp_box(q0: list[float], targets: list[list[float]], limits: tuple[np.ndarray, np.ndarray]
                ) -> tuple[tuple[float, ...], tuple[float, ...]]:  # fmt: skip
    """The default GP box of a URDF arm: the range of q0 and the targets, ± GP_BOX_MARGIN,
    within the joint limits."""
    q = np.array([q0, *targets], dtype=float)
    low = np.maximum(q.min(axis=0) - GP_BOX_MARGIN, limits[0])
    high = np.minimum(q.max(axis=0) + GP_BOX_MARGIN, limits[1])
    return tuple(low.tolist()), tuple(high.tolist())
