"""The sensors in the compiled loop: y_k = h(x_k) + noise, the faults, missing frames
(twin of :class:`ftaic.sensors.suite.SensorRun`; the faults are the shared
:func:`ftaic.sensors.injection.inject_faults_into`)."""

from __future__ import annotations

import numpy as np

from ftaic.fast.camera import exact_camera_into
from ftaic.jit import inlined
from ftaic.sensors.injection import inject_faults_into


@inlined
def read_sensors_into(sensors, faults, robot, chain, dt, plant, k, noise, fault_noise, sw):
    """Step k's reading of the true state ``plant.q``, ``plant.dq`` into ``sw.y`` (D,):
    encoders and velocity sensors q + σ z, the camera's distorted end-effector position
    + σ_v z (NaN when it is off), then the faults in order (``fault_noise`` their draw, the
    freeze memory in ``plant``), then NaN on the camera between frames."""
    n, m = plant.q.shape[0], sw.g.shape[0]
    clean, y, q, dq = sw.clean, sw.y, plant.q, plant.dq
    for j in range(n):
        clean[j] = q[j]
        clean[n + j] = dq[j]
        y[j] = q[j] + sensors.sigma_q * noise[j]
        y[n + j] = dq[j] + sensors.sigma_dq * noise[n + j]
    if sensors.camera_on:
        exact_camera_into(robot, chain, sensors.distortion, sensors.camera_frame, q, False,
                          sw.g, sw.J)  # fmt: skip
        for c in range(m):
            clean[2 * n + c] = sw.g[c]
            y[2 * n + c] = sw.g[c] + sensors.sigma_v * noise[2 * n + c]
    else:
        for c in range(m):
            clean[2 * n + c] = np.nan
            y[2 * n + c] = np.nan
    inject_faults_into(faults, k, dt, n, m, clean, fault_noise, y, plant.held, plant.held_set)
    if sensors.camera_on and k % sensors.camera_period != 0:
        for c in range(m):
            y[2 * n + c] = np.nan
