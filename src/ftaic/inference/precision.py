"""Sensory precisions: relative weights P_yq, P_yq̇, P_yv, diagonal, per channel.

They are part of a controller's run state (not its settings) so that recovery can zero a
faulty channel between steps (paper §IV-E: P_fs = 0, the shared
:func:`ftaic.diagnosis.decision.zero_precision`). Stored stacked, [P_yq, P_yq̇, P_yv]
(..., 2n + m), in the channel order of docs/conventions.md#channel-numbering.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ftaic.robots.base import Array
from ftaic.vocabulary import SENSORS, WHOLE_SENSOR


@dataclass(frozen=True)
class SensoryPrecision:
    """The stacked diagonals ``values`` (..., 2n + m) of n joints; ``yq``, ``ydq``, ``yv``
    are views of its parts."""

    values: Array
    n: int

    @property
    def yq(self) -> Array:
        return self.values[..., : self.n]

    @property
    def ydq(self) -> Array:
        return self.values[..., self.n : 2 * self.n]

    @property
    def yv(self) -> Array:
        return self.values[..., 2 * self.n :]

    @classmethod
    def uniform(cls, n: int, m: int, encoder, velocity, camera, batch: tuple[int, ...] = ()):
        """Each sensor's precision (a number or one per channel) on every channel."""

        def full(value, size: int) -> Array:
            return np.broadcast_to(np.asarray(value, dtype=float), batch + (size,))

        parts = [full(encoder, n), full(velocity, n), full(camera, m)]
        return cls(np.concatenate(parts, axis=-1), n)

    def batched(self, trials: int) -> SensoryPrecision:
        """The same precisions for each of ``trials`` trials, (trials, 2n + m)."""
        return SensoryPrecision(np.tile(self.values, (trials, 1)), self.n)

    def with_channel_zeroed(
        self, sensor: str, channel: int | None, trials=None
    ) -> SensoryPrecision:
        """A copy with one channel (or the whole sensor, ``channel=None``) set to 0, on the
        batch rows ``trials`` (default: all)."""
        from ftaic.diagnosis.decision import zero_precision

        values = np.array(self.values, dtype=float)
        rows = values.reshape(-1, values.shape[-1])
        picked = range(rows.shape[0]) if trials is None else np.atleast_1d(trials)
        code = SENSORS.index(sensor)  # type: ignore[arg-type]
        ch = WHOLE_SENSOR if channel is None else int(channel)
        m = values.shape[-1] - 2 * self.n
        for b in picked:
            zero_precision(rows[b], code, ch, self.n, m)
        return SensoryPrecision(values, self.n)

    def recovered(self, sensor: Array, channel: Array, recovery: str) -> SensoryPrecision:
        """The controller's recovery of each trial's isolation (sensor code −1: none), per
        ``recovery`` ("channel", "sensor" or "none"), by the shared
        :func:`ftaic.diagnosis.decision.recover`."""
        from ftaic.diagnosis.decision import recover
        from ftaic.vocabulary import code

        isolated = np.flatnonzero(np.asarray(sensor) >= 0)
        if isolated.size == 0:
            return self
        values = np.array(self.values, dtype=float)
        m, mode = values.shape[-1] - 2 * self.n, code("recovery", recovery)
        for b in isolated:
            recover(values[b], mode, int(sensor[b]), int(channel[b]), self.n, m)
        return SensoryPrecision(values, self.n)
