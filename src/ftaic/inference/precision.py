"""Sensory precisions: relative weights P_yq, P_yq̇, P_yv, diagonal, per channel.

They are part of a controller's run state (not its settings) so that recovery can zero a
faulty channel between steps (paper §IV-E, Eq. 27: P_fs = 0).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ftaic.robots.base import Array

SENSOR_FIELDS = {"encoder": "yq", "velocity": "ydq", "camera": "yv"}


@dataclass(frozen=True)
class SensoryPrecision:
    """Diagonals of P_yq (..., n), P_yq̇ (..., n) and P_yv (..., m)."""

    yq: Array
    ydq: Array
    yv: Array

    @classmethod
    def uniform(cls, n: int, m: int, encoder, velocity, camera, batch: tuple[int, ...] = ()):
        def full(value, size: int) -> Array:
            return np.broadcast_to(np.asarray(value, dtype=float), batch + (size,)).copy()

        return cls(full(encoder, n), full(velocity, n), full(camera, m))

    def with_channel_zeroed(
        self, sensor: str, channel: int | None, trials=None
    ) -> SensoryPrecision:
        """A copy with one channel (or the whole sensor, ``channel=None``) set to 0.

        ``trials`` selects the batch rows to change (default: all).
        """
        name = SENSOR_FIELDS[sensor]
        arr = getattr(self, name).copy()
        rows = slice(None) if trials is None else trials
        cols = slice(None) if channel is None else channel
        if arr.ndim == 1:
            arr[cols] = 0.0
        else:
            arr[rows, cols] = 0.0
        return replace(self, **{name: arr})
