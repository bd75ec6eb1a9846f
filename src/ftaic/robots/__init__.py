"""Robot models: the planar 2-DOF arm (closed form); any URDF arm on Pinocchio (the Panda)."""

from dataclasses import replace

from ftaic.errors import ConfigError
from ftaic.robots.base import Robot, cholesky_solve
from ftaic.robots.planar2dof import PRESETS, Planar2DOF, Planar2DOFParameters

__all__ = [
    "PRESETS",
    "ROBOT_DIMS",
    "Planar2DOF",
    "Planar2DOFParameters",
    "Robot",
    "cholesky_solve",
    "make_robot",
]

#: (joints n, camera coordinates m) of each ``robot.model``, known without building the robot
ROBOT_DIMS: dict[str, tuple[int, int]] = {"planar2dof": (2, 2), "heavy": (2, 2), "panda": (7, 3)}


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
