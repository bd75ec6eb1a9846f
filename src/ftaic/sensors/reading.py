"""The sensor reading handed to a controller at one step (docs/conventions.md#sensors)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ftaic.robots.base import Array


@dataclass(frozen=True)
class Reading:
    """One step's measurements; NaN marks a missing channel.

    Attributes
    ----------
    t : time of the reading, s
    y_q : encoder reading, rad, shape (..., n)
    y_dq : velocity-sensor reading, rad/s, shape (..., n)
    y_v : camera reading of the end effector, m, shape (..., task_dim); all NaN when the
        camera has no frame this step or is disabled
    """

    t: float
    y_q: Array
    y_dq: Array
    y_v: Array

    def stacked(self) -> Array:
        """[y_q, y_dq, y_v] along the last axis."""
        return np.concatenate([self.y_q, self.y_dq, self.y_v], axis=-1)
