"""Robot models: the planar 2-DOF arm (closed form); any URDF arm on Pinocchio (the Panda,
``robot.model = "urdf"``)."""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from ftaic.errors import ConfigError
from ftaic.robots.base import Robot, cholesky_solve
from ftaic.robots.planar2dof import PLANAR_PID, PRESETS, Planar2DOF, Planar2DOFParameters

if TYPE_CHECKING:
    from ftaic.config.scenario_schema import RobotSection

__all__ = [
    "PRESETS",
    "ROBOT_DIMS",
    "Planar2DOF",
    "Planar2DOFParameters",
    "Robot",
    "cholesky_solve",
    "make_robot",
    "pid_with_defaults",
    "robot_dims",
    "robot_from_section",
]

#: (joints n, camera coordinates m) of each preset ``robot.model``, known without building
#: the robot; a URDF arm's come from its file (:func:`robot_dims`)
ROBOT_DIMS: dict[str, tuple[int, int]] = {"planar2dof": (2, 2), "heavy": (2, 2), "panda": (7, 3)}


def robot_dims(robot: RobotSection) -> tuple[int, int]:
    """(joints n, camera coordinates m) of a scenario's ``[robot]``, without building it."""
    if robot.model != "urdf":
        return ROBOT_DIMS[robot.model]
    from ftaic.robots.urdf import urdf_joint_count

    if robot.urdf is None:
        raise ConfigError("robot.urdf: required with model = 'urdf'; give a URDF file or an "
                          "example-robot-data name, e.g. urdf = \"ur5_robot\"")  # fmt: skip
    return urdf_joint_count(robot.urdf, tuple(robot.locked_joints)), 3


def robot_from_section(robot: RobotSection) -> Robot:
    """The arm of a scenario's ``[robot]``: a preset (:func:`make_robot`) or a URDF arm."""
    if robot.model != "urdf":
        return make_robot(robot.model, robot.gravity_compensation)
    from ftaic.robots.pinocchio_robot import PinocchioRobot
    from ftaic.robots.urdf import find_urdf

    robot_dims(robot)  # the file, its locked joints
    if robot.end_effector is None:
        raise ConfigError("robot.end_effector: required with model = 'urdf'; give the frame "
                          "the camera sees (a link or frame name of the URDF)")  # fmt: skip
    armature = robot.armature if robot.armature is not None else 0.0
    return PinocchioRobot(
        urdf=str(find_urdf(robot.urdf or "")),
        ee_frame=robot.end_effector,
        locked=tuple(robot.locked_joints),
        gravity=(0.0, 0.0, 0.0) if robot.gravity_compensation else (0.0, 0.0, -9.81),
        armature=tuple(armature) if isinstance(armature, list) else float(armature),
    )


def pid_with_defaults(pid: dict[str, Any], section: Any, robot: Any = None) -> dict[str, Any]:
    """``[controller.pid]`` (a dict) with each gain it leaves out taken from the robot of
    ``section`` (a scenario's ``[robot]``; ``robot``: that robot, if already built): the
    planar presets' tuning, a Pinocchio arm's :func:`model_pid`."""
    missing = [k for k in ("kp", "kd", "ki", "i_max") if pid.get(k) is None]
    if not missing:
        return pid
    from ftaic.robots.urdf import model_pid

    if section.model in ("planar2dof", "heavy"):
        defaults: dict[str, Any] = PLANAR_PID
    else:
        arm = robot if robot is not None else robot_from_section(section)
        defaults = model_pid(arm, np.asarray(section.q0), section.gravity_compensation)
    return {**pid, **{k: defaults[k] for k in missing}}


def make_robot(model: str, gravity_compensation: bool = False) -> Robot:
    """Build a robot from its preset name (``robot.model`` of a scenario).

    ``gravity_compensation``: the robot's torque interface adds G(q) to the command, as the
    Panda's does. The plant is then u = M q̈ + C q̇ + D q̇ (the G(q) added and the one of the
    dynamics cancel exactly: the compensation uses the true joint angles, as the robot's
    firmware uses its own), so the compensated robot is the same robot with gravity off, and
    the controller's model (``prediction = "dynamics"``) is that robot too.
    """
    if model == "panda":
        from ftaic.robots.pinocchio_robot import panda

        return panda(gravity_compensation=gravity_compensation)
    if model not in PRESETS:
        raise ConfigError(
            f"robot.model: unknown preset {model!r}; expected one of {sorted(ROBOT_DIMS)}"
        )
    robot = Planar2DOF.from_preset(model)
    if gravity_compensation:
        return Planar2DOF(replace(robot.params, g=0.0))
    return robot
