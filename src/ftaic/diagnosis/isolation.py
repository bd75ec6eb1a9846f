"""Fault isolation from the three residual tests (paper §IV-D,
docs/conventions.md#isolation-and-recovery), batched over trials for the reference path.

The controlling estimator fuses every sensor; F_p uses only the proprioceptive sensors and
F_v only the camera, so a fault of one group cannot reach the other group's estimator. The
decision table (docs/fdi.md) is written once, in :mod:`ftaic.diagnosis.decision`, and
compiled; these functions apply it trial by trial.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ftaic.diagnosis import decision as shared
from ftaic.robots.base import Array
from ftaic.vocabulary import NO_SENSOR, SENSORS, WHOLE_SENSOR

SENSOR_CODES = dict(enumerate(SENSORS))
NONE = NO_SENSOR
__all__ = [
    "NONE",
    "WHOLE_SENSOR",
    "IsolationSettings",
    "decide",
    "decide_by_test",
    "dominant_channel",
    "isolate",
]


@dataclass(frozen=True)
class IsolationSettings:
    """Steps F_p and F_v get to confirm a controller alarm before the camera is isolated by
    exclusion, and the |z| ratio by which one camera axis must dominate to be named alone."""

    exclusion_steps: int = 10
    dominance: float = 3.0


def dominant_channel(z: Array, dominance: float) -> Array:
    """Per trial the channel with the largest |z| if it exceeds every other by
    ``dominance``×, else WHOLE_SENSOR; z is (B, c)."""
    z = np.ascontiguousarray(z, dtype=float)
    return np.array([shared.dominant_channel(row, z.shape[1], dominance) for row in z])


def decide(
    k: int,
    alarms: Array,
    norms: Array,
    z_c: Array,
    z_p: Array,
    z_v: Array,
    counters: Array,
    n: int,
    settings: IsolationSettings,
) -> tuple[Array, Array]:
    """The decision table at step k for B trials (:func:`decide_by_test` without the test
    that decided). Returns (sensor, channel), sensor NONE where nothing is isolated."""
    sensor, channel, _ = decide_by_test(k, alarms, norms, z_c, z_p, z_v, counters, n, settings)
    return sensor, channel


def decide_by_test(
    k: int,
    alarms: Array,
    norms: Array,
    z_c: Array,
    z_p: Array,
    z_v: Array,
    counters: Array,
    n: int,
    settings: IsolationSettings,
    may_isolate: Array | None = None,
) -> tuple[Array, Array, Array]:
    """The decision table at step k for B trials (those of ``may_isolate`` when given: the
    others, held back by the disturbance rule, are not decided on): ``alarms``, ``norms`` (B, 3) per test
    (NaN → 0), the tests' z-scores (``z_c`` the controller's, all its channels), and the
    trials' :data:`~ftaic.diagnosis.decision.COUNTERS` (updated). Returns (sensor, channel,
    test): sensor and test NONE where nothing is isolated, else the test's code (its index
    in :data:`~ftaic.vocabulary.TESTS`) that decided."""
    B, m = alarms.shape[0], z_v.shape[1]
    D = 2 * n + m
    sensor, channel = np.full(B, NONE), np.full(B, WHOLE_SENSOR)
    test = np.full(B, NONE)
    for b in range(B) if may_isolate is None else np.flatnonzero(may_isolate):
        z = np.zeros((3, D))
        z[0, : z_c.shape[1]], z[1, : 2 * n], z[2, :m] = z_c[b], z_p[b], z_v[b]
        work = shared.DecisionWork(z, np.zeros(3), np.ascontiguousarray(norms[b], dtype=float),
                            np.ones(3), np.ones(3, dtype=np.bool_),
                            np.ascontiguousarray(alarms[b], dtype=np.bool_),
                            np.zeros(3))  # fmt: skip
        sensor[b], channel[b], test[b] = shared.isolation_decision(
            work, counters[b], k, n, m, settings.exclusion_steps, settings.dominance
        )
    return sensor, channel, test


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
    """One step of the decision table without the refractory rest. Returns (sensor code,
    channel, new exclusion count), with sensor NONE where nothing is isolated; all (B,)."""
    B = alarm_c.shape[0]
    counters = shared.new_counters(B)
    counters["exclusion"] = exclusion_count
    alarms = np.stack([alarm_c, alarm_p, alarm_v], axis=1)
    zero = np.zeros(B)
    norms = np.nan_to_num(np.stack([zero, norm_p, norm_v], axis=1).astype(float))
    z_c = np.concatenate([np.zeros((B, 2 * n)), z_c_camera], axis=1)
    sensor, channel = decide(0, alarms, norms, z_c, z_p, z_v, counters, n, settings)
    return sensor, channel, counters["exclusion"].copy()
