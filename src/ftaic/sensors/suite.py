"""Encoders, velocity sensors and the distorted camera, with noise and faults (SPEC §2–3)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ftaic.robots.base import Array, Robot
from ftaic.sensors.camera import DistortedCamera
from ftaic.sensors.faults import ScheduledFault, apply_fault
from ftaic.sensors.noise import BatchNormalStream, trial_generators
from ftaic.sensors.reading import Reading

#: index of each trial's spawned seed streams
SENSOR_NOISE_STREAM = 0
FAULT_NOISE_STREAM = 1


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
        self._held: list[Array | None] = [None] * len(suite.faults)

    def read(self, k: int, q: Array, dq: Array) -> Reading:
        """The reading of step k for the true state (q_k, q̇_k) of shape (B, n)."""
        s = self.suite
        n, _, m = self._dims
        z = self._noise.next()
        extra = self._extra.next() if self._extra is not None else None
        batch = q.shape[:-1]
        if s.camera is not None:
            clean_v = s.camera.mean(q)
        else:
            clean_v = np.full(batch + (m,), np.nan)
        clean = {"encoder": q, "velocity": dq, "camera": clean_v}
        noisy = {
            "encoder": q + s.sigma_q * z[..., :n],
            "velocity": dq + s.sigma_dq * z[..., n : 2 * n],
            "camera": clean_v + s.sigma_v * z[..., 2 * n :],
        }
        offsets = {"encoder": 0, "velocity": n, "camera": 2 * n}
        for i, fault in enumerate(s.faults):
            lo = offsets[fault.sensor]
            width = m if fault.sensor == "camera" else n
            fault_extra = extra[..., lo : lo + width] if extra is not None else None
            noisy[fault.sensor], self._held[i] = apply_fault(
                fault,
                k,
                s.dt,
                clean[fault.sensor],
                noisy[fault.sensor],
                self._held[i],
                fault_extra,
            )
        if s.camera is not None and k % s.camera_period != 0:
            noisy["camera"] = np.full_like(noisy["camera"], np.nan)
        return Reading(
            t=k * s.dt, y_q=noisy["encoder"], y_dq=noisy["velocity"], y_v=noisy["camera"]
        )
