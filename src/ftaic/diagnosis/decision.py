"""Decisions, written once for both paths: the isolation table, exclusion and recovery.

Pure functions of one trial's small arrays, compiled (the NumPy reference calls them trial by
trial), so the two paths cannot decide differently. The decision at one step (the case table
of docs/fdi.md):

======  ======  ======  ==============================================================
 C       P       V       decision
======  ======  ======  ==============================================================
 any     yes     no      proprioceptive: the F_p channel with the largest |z| names the
                         sensor (encoder j or velocity j) and the channel
 any     no      yes     camera: the F_v channel with the largest |z| if it dominates,
                         else the whole camera
 any     yes     yes     the test with the larger normalised statistic decides as above
 yes     no      no      the whole camera *by exclusion*, when F_p and F_v stay silent
                         for ``exclusion_steps`` steps after C's alarm (a camera bias
                         moves F_v's belief with it, so F_v cannot see it; only the fusion
                         can, and F_p gets that long to confirm a proprioceptive fault
                         instead). Whole: F_v, the only test that could tell the axes
                         apart, is silent, and in the fused residual the axes are coupled
                         through the belief (a bias on both axes was named as one axis in
                         4 of 20 of the paper's runs, docs/fdi.md#whole-faults)
 no      no      no      healthy
======  ======  ======  ==============================================================

Within ``refractory_steps`` of an isolation nothing is isolated. Sensor codes and the
"whole sensor" channel −1 are those of :mod:`ftaic.vocabulary`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ftaic.jit import hot
from ftaic.sensors.injection import sensor_channels

COUNTERS = np.dtype([("exclusion", np.int64), ("refractory_until", np.int64), ("events", np.int64),
                     ("dropouts", np.int64), ("label", np.int64), ("alarm_step", np.int64),
                     ("last_e", np.int64), ("last_v", np.int64), ("quiet", np.int64),
                     ("disturbances", np.int64)])  # fmt: skip
"""Per trial: steps since the controller alarmed alone (isolation by exclusion), the step
until which isolation rests, the number of isolation events, the number of dropouts
(:mod:`ftaic.diagnosis.dropout`); the disturbance rule's label, the step of the alarm it
decides on, E's and Vel's last crossings, its quiet steps and the number of disturbances
(:mod:`ftaic.diagnosis.disturbance`)."""

NEVER = -(1 << 40)  # the step of a crossing that has not happened
CONTROLLER, PROPRIOCEPTIVE, VISUAL = 0, 1, 2  # rows of the per-test decision arrays
RECOVER_CHANNEL, RECOVER_SENSOR, RECOVER_NONE, RECOVER_LEARNED = 0, 1, 2, 3


class DecisionWork(NamedTuple):
    """Per test (rows: controller, F_p, F_v): the channels' z-scores in the test's order,
    the normalised statistic (``normalized``; ``norms`` with NaN → 0 for the decision
    table), the alarm level, whether it ran, and the alarm; the static test's ε_sᵀε_s per
    sensor."""

    z: np.ndarray
    normalized: np.ndarray
    norms: np.ndarray
    levels: np.ndarray
    active: np.ndarray
    alarms: np.ndarray
    spe: np.ndarray


def new_counters(trials: int) -> np.ndarray:
    """The counters of ``trials`` trials before their first step (zero; E and Vel have
    never crossed)."""
    counters = np.zeros(trials, dtype=COUNTERS)
    counters["last_e"] = counters["last_v"] = NEVER
    return counters


@hot
def dominant_channel(z, width, dominance):
    """The channel whose |z| is ≥ ``dominance`` × every other's, else −1 (whole sensor);
    ties go to the first channel."""
    best = 0
    for c in range(1, width):
        if abs(z[c]) > abs(z[best]):
            best = c
    if width == 1:
        return best
    second = -np.inf
    for c in range(width):
        if c != best and abs(z[c]) > second:
            second = abs(z[c])
    return best if abs(z[best]) >= dominance * second else -1


@hot
def largest_abs(z, width):
    """The first index of the largest |z[c]|, c < width."""
    best = 0
    for c in range(1, width):
        if abs(z[c]) > abs(z[best]):
            best = c
    return best


@hot
def isolation_decision(decision, counters, k, n, m, exclusion_steps, dominance):
    """One step of the decision table (module doc) for one trial; returns (sensor, channel,
    test), sensor and test −1 when nothing is isolated; ``test`` is the row that decided
    (F_p, F_v, or the controller's when the camera is isolated by exclusion). ``decision``
    holds per test (rows controller, F_p, F_v) the alarm, the normalised statistic (NaN → 0)
    and the z-scores in the test's channel order. Updates ``counters.exclusion``."""
    alarms, norms, z = decision.alarms, decision.norms, decision.z
    ac, ap, av = alarms[CONTROLLER], alarms[PROPRIOCEPTIVE], alarms[VISUAL]
    sensor, channel, test = -1, -1, -1
    both = ap and av
    prop = (ap and not av) or (both and norms[PROPRIOCEPTIVE] >= norms[VISUAL])
    vis = (av and not ap) or (both and not prop)
    if prop:
        best = largest_abs(z[PROPRIOCEPTIVE], 2 * n)
        sensor, test = (0 if best < n else 1), PROPRIOCEPTIVE
        channel = best if best < n else best - n
    if vis:
        sensor, channel, test = 2, dominant_channel(z[VISUAL], m, dominance), VISUAL
    silent = (not ap) and (not av)
    if silent and (counters.exclusion > 0 or ac):
        counters.exclusion += 1
    else:
        counters.exclusion = 0
    if counters.exclusion > exclusion_steps:
        counters.exclusion = 0
        sensor, channel, test = 2, -1, CONTROLLER
    if k < counters.refractory_until:
        sensor, test = -1, -1
    return sensor, channel, test


@hot
def exclude_channels(excluded, sensor, channel, n, m):
    """Mark the channel (or the whole sensor, channel −1) as excluded from later tests."""
    base, width = sensor_channels(sensor, n, m)
    if channel < 0:
        for c in range(width):
            excluded[base + c] = True
    else:
        excluded[base + channel] = True


@hot
def zero_precision(prec, sensor, channel, n, m):
    """Recovery, Eq. (27): :math:`P_{fs} = 0`, the precision of the isolated channel (or
    of the whole sensor, channel −1) in a stacked precision vector [P_yq, P_yq̇, P_yv]."""
    base, width = sensor_channels(sensor, n, m)
    if channel < 0:
        for c in range(width):
            prec[base + c] = 0.0
    else:
        prec[base + channel] = 0.0


@hot
def recovered_channel(recovery, channel):
    """What the controller zeroes: the isolated channel (``"channel"``), the whole sensor
    (``"sensor"``, the paper's literal P_yq = 0: −1), or nothing (``"none"``, and
    ``"learned"``, whose precisions precision learning sets: −2)."""
    if recovery == RECOVER_NONE or recovery == RECOVER_LEARNED:
        return -2
    return -1 if recovery == RECOVER_SENSOR else channel


@hot
def isolate(excluded, prec_p, prec_v, counters, k, sensor, channel, recovery,
            refractory_steps, n):  # fmt: skip
    """After an isolation at step k: drop from every test the channel and whatever the
    controller's ``recovery`` removes with it (the whole sensor under ``"sensor"``: a test
    of a channel the controller no longer uses alarms as the belief leaves it), zero the
    channel in F_p and F_v, and rest the isolation for ``refractory_steps``. ``excluded``
    is (2n + m,)."""
    m = excluded.shape[0] - 2 * n
    removed = recovered_channel(recovery, channel)
    exclude_channels(excluded, sensor, channel if removed < -1 else removed, n, m)
    zero_precision(prec_p, sensor, channel, n, m)
    zero_precision(prec_v, sensor, channel, n, m)
    counters.refractory_until = k + refractory_steps


@hot
def recover(prec, recovery, sensor, channel, n, m):
    """The controller's recovery of an isolated channel (:func:`recovered_channel`)."""
    target = recovered_channel(recovery, channel)
    if target >= -1:
        zero_precision(prec, sensor, target, n, m)


@hot
def static_spe_decision(spe, thresholds):
    """The earlier work's static test: alarm when any sensor's ε_sᵀε_s exceeds its ψ_s;
    returns (alarm, the sensor with the largest ratio ε_sᵀε_s / ψ_s, that ratio)."""
    best, alarm, best_ratio = -1, False, -np.inf
    for s in range(3):
        ratio = spe[s] / thresholds[s]
        if ratio > best_ratio:
            best_ratio, best = ratio, s
        if ratio > 1.0:
            alarm = True
    return alarm, best, best_ratio


@hot
def ukf_block_isolation(nu, S, idx, block_nis, block_dof, z, thresholds, n, m, dominance):
    """The sensor block with the largest NIS_s / χ²_{1−α}(dof_s) (first on ties) and its
    channel: for the encoder or velocity block the row with the largest |ν_i| / √S_ii, for
    the camera −1 (whole camera) unless one axis dominates by ``dominance``. ``S`` is the
    innovation covariance on the used rows ``idx`` (in order); ``z`` (D,) gets
    |ν_i| / √S_ii on the used rows, 0 elsewhere. Returns (sensor, channel); (−1, −1) when
    no block was used. The UKF baseline's isolation (both paths)."""
    best, best_ratio = -1, -np.inf
    for b in range(3):
        if block_dof[b] > 0:
            ratio = block_nis[b] / thresholds[block_dof[b]]
            if ratio > best_ratio:
                best, best_ratio = b, ratio
    if best < 0:
        return -1, -1
    for c in range(z.shape[0]):
        z[c] = 0.0
    for a in range(block_dof[0] + block_dof[1] + block_dof[2]):
        r = idx[a]
        z[r] = abs(nu[r]) / math.sqrt(S[a, a])
    if best == 2:
        return 2, dominant_channel(z[2 * n :], m, dominance)
    base = 0 if best == 0 else n
    channel = 0
    for c in range(1, n):
        if z[base + c] > z[base + channel]:
            channel = c
    return best, channel
