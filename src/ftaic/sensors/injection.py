"""Fault injection, written once for both paths: the faults of a run as a table, applied to
one trial's reading in place (compiled; the NumPy reference calls it trial by trial).

A fault acts between the true measurement and the controller during its steps
``k_start <= k < k_end``, in the order the scenario lists them (docs/conventions.md#faults-and-disturbances):
``freeze`` holds the (noisy) value the channel had at ``k_start``; ``bias`` adds ``value``;
``drift`` adds ``rate · (k − k_start) · dt``; ``gain`` adds ``(value − 1)`` times the clean
signal; ``noise`` adds ``sigma`` times its own standard-normal draw; ``dropout`` reads NaN.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from ftaic.jit import hot
from ftaic.vocabulary import FAULT_KINDS, SENSORS

FREEZE, BIAS, DRIFT, GAIN, NOISE, DROPOUT = range(len(FAULT_KINDS))


class FaultTable(NamedTuple):
    """The scheduled faults, one row each, in the order they act (codes of
    :data:`ftaic.vocabulary.SENSORS` and :data:`~ftaic.vocabulary.FAULT_KINDS`)."""

    sensor: np.ndarray  # (F,) int64
    kind: np.ndarray  # (F,) int64
    k_start: np.ndarray  # (F,) int64
    k_end: np.ndarray  # (F,) int64
    value: np.ndarray  # (F,) bias offset or gain factor
    rate: np.ndarray  # (F,) drift rate per second
    sigma: np.ndarray  # (F,) extra noise level
    channels: np.ndarray  # (F, max(n, m)) bool


def fault_table(faults: Sequence, n: int, m: int) -> FaultTable:
    """The :class:`FaultTable` of :class:`~ftaic.sensors.faults.ScheduledFault` s."""
    F = len(faults)
    channels = np.zeros((F, max(n, m)), dtype=np.bool_)
    for i, f in enumerate(faults):
        channels[i, list(f.channels)] = True
    return FaultTable(
        sensor=np.array([SENSORS.index(f.sensor) for f in faults], dtype=np.int64),
        kind=np.array([FAULT_KINDS.index(f.kind) for f in faults], dtype=np.int64),
        k_start=np.array([f.k_start for f in faults], dtype=np.int64),
        k_end=np.array([f.k_end for f in faults], dtype=np.int64),
        value=np.array([f.value for f in faults], dtype=float),
        rate=np.array([f.rate for f in faults], dtype=float),
        sigma=np.array([f.sigma for f in faults], dtype=float),
        channels=channels,
    )


def freeze_memory(faults: FaultTable) -> tuple[np.ndarray, np.ndarray]:
    """A trial's freeze memory before the run: the values held (F, max(n, m)) and whether
    each freeze has taken its value yet (F,)."""
    F, W = faults.channels.shape
    return np.zeros((F, W)), np.zeros(F, dtype=np.int64)


@hot
def sensor_channels(sensor, n, m):
    """(first index, width) of sensor code ``sensor`` in the stacked [y_q, y_q̇, y_v]:
    the encoder at 0 (n channels), the velocity sensors at n (n), the camera at 2n (m)."""
    if sensor == 0:
        return 0, n
    if sensor == 1:
        return n, n
    return 2 * n, m


@hot
def inject_faults_into(faults, k, dt, n, m, clean, noise, y, held, held_set):
    """Apply the faults active at step k to one trial's reading ``y`` (D,) in place.

    ``clean`` (D,) is the noise-free signal (for ``gain``), ``noise`` (D,) the fault-noise
    draw of this step (for ``noise``; any array when no fault needs it), ``held`` (F, W)
    and ``held_set`` (F,) the freeze memory, updated in place."""
    for f in range(faults.sensor.shape[0]):
        k0, kind = faults.k_start[f], faults.kind[f]
        if not (k0 <= k < faults.k_end[f]):
            continue
        base, width = sensor_channels(faults.sensor[f], n, m)
        if kind == FREEZE and (held_set[f] == 0 or k == k0):
            for c in range(width):
                held[f, c] = y[base + c]
            held_set[f] = 1
        for c in range(width):
            if not faults.channels[f, c]:
                continue
            i = base + c
            if kind == FREEZE:
                y[i] = held[f, c]
            elif kind == BIAS:
                y[i] += faults.value[f]
            elif kind == DRIFT:
                y[i] += faults.rate[f] * (k - k0) * dt
            elif kind == GAIN:
                y[i] += (faults.value[f] - 1.0) * clean[i]
            elif kind == NOISE:
                y[i] += faults.sigma[f] * noise[i]
            else:
                y[i] = np.nan
