"""Encoders, velocity sensors and the distorted camera, with noise and faults
(docs/conventions.md#sensors, docs/conventions.md#faults-and-disturbances)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ftaic.robots.base import Array, Robot
from ftaic.seeds import FAULT_NOISE_STREAM, SENSOR_NOISE_STREAM, trial_generators
from ftaic.sensors.camera import DistortedCamera
from ftaic.sensors.faults import ScheduledFault
from ftaic.sensors.injection import fault_table, freeze_memory, inject_faults_into
from ftaic.sensors.noise import BatchNormalStream
from ftaic.sensors.reading import Reading

__all__ = ["FAULT_NOISE_STREAM", "SENSOR_NOISE_STREAM", "SensorRun", "SensorSuite"]


@dataclass(frozen=True)
class SensorSuite:
    """Settings of the sensors of one run (no run state: see :class:`SensorRun`).

    ``camera_period`` is the number of steps between camera frames (1: every step);
    ``camera is None`` disables the camera (its reading is then all NaN).
    """

    robot: Robot
    dt: float
    sigma_q: float
    sigma_dq: float
    sigma_v: float
    camera: DistortedCamera | None
    camera_period: int = 1
    faults: tuple[ScheduledFault, ...] = ()

    @property
    def camera_dim(self) -> int:
        return self.robot.task_dim

    def start(self, seeds: Sequence[int | np.random.SeedSequence]) -> SensorRun:
        """Begin a run of B = len(seeds) trials."""
        return SensorRun(self, seeds)


class SensorRun:
    """Run state of the sensors: the noise streams and what frozen channels hold."""

    def __init__(self, suite: SensorSuite, seeds: Sequence[int | np.random.SeedSequence]):
        self.suite = suite
        n, m = suite.robot.n, suite.camera_dim
        self._dims = (n, n, m)
        width = 2 * n + m
        self._noise = BatchNormalStream(trial_generators(seeds, SENSOR_NOISE_STREAM), width)
        needs_extra = any(f.kind == "noise" for f in suite.faults)
        self._extra = (
            BatchNormalStream(trial_generators(seeds, FAULT_NOISE_STREAM), width)
            if needs_extra
            else None
        )
        self._table = fault_table(suite.faults, n, m)
        held, held_set = freeze_memory(self._table)
        self._held = np.stack([held] * len(seeds)) if len(seeds) else held[None]
        self._held_set = np.stack([held_set] * len(seeds)) if len(seeds) else held_set[None]

    def read(self, k: int, q: Array, dq: Array) -> Reading:
        """The reading of step k for the true state (q_k, q̇_k) of shape (B, n): noise, then
        the faults (the shared :func:`~ftaic.sensors.injection.inject_faults_into`, trial by
        trial), then NaN on the camera between frames."""
        s = self.suite
        n, _, m = self._dims
        z = self._noise.next()
        batch = q.shape[:-1]
        if s.camera is not None:
            clean_v = s.camera.mean(q)
        else:
            clean_v = np.full(batch + (m,), np.nan)
        clean = np.concatenate([q, dq, clean_v], axis=-1)
        noisy = np.concatenate(
            [q + s.sigma_q * z[..., :n], dq + s.sigma_dq * z[..., n : 2 * n],
             clean_v + s.sigma_v * z[..., 2 * n :]], axis=-1,
        )  # fmt: skip
        if s.faults:
            extra = self._extra.next() if self._extra is not None else np.zeros_like(noisy)
            rows, clean_rows = (
                noisy.reshape(-1, noisy.shape[-1]),
                clean.reshape(-1, clean.shape[-1]),
            )
            extra_rows = np.ascontiguousarray(extra).reshape(-1, noisy.shape[-1])
            for b in range(rows.shape[0]):
                inject_faults_into(self._table, k, s.dt, n, m, clean_rows[b], extra_rows[b],
                                   rows[b], self._held[b], self._held_set[b])  # fmt: skip
        if s.camera is not None and k % s.camera_period != 0:
            noisy[..., 2 * n :] = np.nan
        return Reading(
            t=k * s.dt, y_q=noisy[..., :n], y_dq=noisy[..., n : 2 * n], y_v=noisy[..., 2 * n :]
        )
