"""Scenario values → what the simulation is built from (arrays, boxes)."""

from __future__ import annotations

import numpy as np

from ftaic.config.scenario_schema import Scenario


def scenario_gp_box(s: Scenario) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The GP's training box: ``gp_box_joints`` if given, else ``gp_box`` on every joint."""
    cam = s.sensors.camera
    if cam.gp_box_joints is not None:
        return tuple(b[0] for b in cam.gp_box_joints), tuple(b[1] for b in cam.gp_box_joints)
    lo, hi = cam.gp_box
    n = len(s.robot.q0)
    return (lo,) * n, (hi,) * n


def as_vector(value: float | list[float], size: int) -> np.ndarray:
    """A number or a list as a vector of ``size`` (a number, or a list of one, is repeated)."""
    arr = np.asarray(value, dtype=float)
    return np.broadcast_to(arr, (size,)).copy() if arr.ndim == 0 or arr.size == 1 else arr
