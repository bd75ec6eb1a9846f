"""Robot models: the planar 2-DOF arm (closed form); a generic interface for n joints."""

from ftaic.robots.base import Robot, cholesky_solve
from ftaic.robots.planar2dof import PRESETS, Planar2DOF, Planar2DOFParameters

__all__ = ["PRESETS", "Planar2DOF", "Planar2DOFParameters", "Robot", "cholesky_solve", "make_robot"]


def make_robot(model: str) -> Robot:
    """Build a robot from its preset name (``robot.model`` of a scenario)."""
    return Planar2DOF.from_preset(model)
