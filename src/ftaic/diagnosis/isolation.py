"""Fault isolation from the three residual tests (paper §IV-D, SPEC §9).

The controlling estimator fuses every sensor; F_p (Eq. 25) uses only the proprioceptive
sensors and F_v (Eq. 26) only the camera, so a fault of one group cannot reach the other
group's estimator. The decision at one step, per trial (see docs/fdi.md for the case table):

======  ======  ======  ==============================================================
 C       P       V       decision
======  ======  ======  ==============================================================
 any     yes     no      proprioceptive: the F_p channel with the largest |z| names the
                         sensor (encoder j or velocity j) and the channel
 any     no      yes     camera: the F_v channel with the largest |z| if it dominates,
                         else the whole camera
 any     yes     yes     the test with the larger normalised statistic decides as above
 yes     no      no      camera *by exclusion*, when F_p and F_v stay silent for
                         ``exclusion_steps`` steps after C's alarm (a camera bias moves
                         F_v's belief with it, so F_v cannot see it; only the fusion can,
                         and F_p gets that long to confirm a proprioceptive fault instead)
 no      no      no      healthy
======  ======  ======  ==============================================================
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ftaic.robots.base import Array

SENSOR_CODES = {0: "encoder", 1: "velocity", 2: "camera"}
NONE = -1
WHOLE_SENSOR = -1


@dataclass(frozen=True)
class IsolationSettings:
    exclusion_steps: int = 10
    dominance: float = 3.0


def dominant_channel(z: Array, dominance: float) -> Array:
    """Index of the channel with the largest |z| if it exceeds every other by ``dominance``×,
    else WHOLE_SENSOR; z is (B, c)."""
    a = np.abs(z)
    best = np.argmax(a, axis=1)
    if z.shape[1] == 1:
        return best
    top = np.take_along_axis(a, best[:, None], axis=1)[:, 0]
    masked = a.copy()
    masked[np.arange(len(best)), best] = -np.inf
    second = masked.max(axis=1)
    return np.where(top >= dominance * second, best, WHOLE_SENSOR)


def isolate(
    alarm_c: Array,
    alarm_p: Array,
    alarm_v: Array,
    norm_p: Array,
    norm_v: Array,
    z_p: Array,
    z_v: Array,
    z_c_camera: Array,
    exclusion_count: Array,
    n: int,
    settings: IsolationSettings,
) -> tuple[Array, Array, Array]:
    """One step of the decision table. Returns (sensor code, channel, new exclusion count),
    with sensor NONE where nothing is isolated this step; all (B,)."""
    B = alarm_c.shape[0]
    sensor = np.full(B, NONE)
    channel = np.full(B, WHOLE_SENSOR)
    both = alarm_p & alarm_v
    prop = (alarm_p & ~alarm_v) | (both & (np.nan_to_num(norm_p) >= np.nan_to_num(norm_v)))
    vis = (alarm_v & ~alarm_p) | (both & ~prop)
    if prop.any():
        ch = np.argmax(np.abs(z_p[prop]), axis=1)
        sensor[prop] = np.where(ch < n, 0, 1)
        channel[prop] = np.where(ch < n, ch, ch - n)
    if vis.any():
        sensor[vis] = 2
        channel[vis] = dominant_channel(z_v[vis], settings.dominance)
    # exclusion_count: steps since C alarmed with F_p and F_v silent (0: nothing pending)
    silent = ~alarm_p & ~alarm_v
    pending = exclusion_count > 0
    count = np.where(silent & (pending | alarm_c), exclusion_count + 1, 0)
    excl = count > settings.exclusion_steps
    count = np.where(excl, 0, count)
    if excl.any():
        sensor[excl] = 2
        channel[excl] = dominant_channel(z_c_camera[excl], settings.dominance)
    return sensor, channel, count
