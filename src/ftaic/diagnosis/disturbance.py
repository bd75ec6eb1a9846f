"""Disturbances told from sensor faults, written once for both paths
(docs/fdi.md#disturbances; the design and its offline measurement:
docs/disturbance_study.md).

Structured residuals (Gertler): two *dynamics* residuals that need one sensor each and the
applied torque u_{k−1}, and two *consistency* residuals that use no dynamics:

- **E**, an encoder-only α–β observer driven by the model: x̂⁻ = (q̂ + Δt q̂̇,
  q̂̇ + Δt q̈(q̂, q̂̇, u_{k−1})), e_k = y_q,k − q̂⁻, then q̂ = q̂⁻ + α e_k,
  q̂̇ = q̂̇⁻ + (β/Δt) e_k, with α = 1 − λ², β = (1 − λ)², λ = 1 − ωΔt;
- **Vel**, the velocity sensor's one-step dynamics innovation
  v_k = y_q̇,k − y_q̇,k−1 − Δt q̈(y_q,k−1, y_q̇,k−1, u_{k−1});
- **Kc**, the camera against the camera model at the encoders: y_v,k − g_v(y_q,k);
- **Kv**, the encoders against the velocity sensor over W steps: with Δ = y_q,k − y_q,k−W,
  the smaller in size of Δ − Δt Σ_{j=k−W}^{k−1} y_q̇,j and Δ − Δt Σ_{j=k−W+1}^{k} y_q̇,j.

An external torque (a collision, the ``block``) changes the motion: E and Vel react, Kc and
Kv stay silent. A sensor fault shows in at most one of E, Vel, or breaks a consistency.
Each channel is whitened with its static healthy moments, runs the detector's CUSUMs
(:mod:`ftaic.diagnosis.sequential`), and each group (E, Vel, Kc, Kv) crosses its level when
the largest statistic/scale of its channels exceeds it. The decision
(:func:`disturbance_decision`) labels the run nothing → pending (the detector alarms) →
``disturbance`` (E and Vel both crossed within ``lookback`` steps before the alarm) or
``sensor fault`` (a consistency crossed, or ``decision_steps`` passed, unless Vel alone
crossed and the velocity sensors say the arm is held still: a disturbance); a disturbance ends
after ``quiet_steps`` steps without the alarm, E or Vel, and turns into a sensor fault if a
consistency crosses. Only a sensor fault isolates.

Channels of one trial, C = 3n + m: E [0, n), Vel [n, 2n), Kc [2n, 2n + m), Kv [2n + m, C).
The q̈ and g_v the residuals need are computed by each path into the state's ``accel`` and
``camera`` before :func:`residuals_step` (the model differs per path, the equations not).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ftaic.diagnosis.sequential import cusum_update, family_statistic
from ftaic.jit import hot

E, VEL, KC, KV = 0, 1, 2, 3  # groups of residuals
GROUPS = ("E", "Vel", "Kc", "Kv")
NOTHING, PENDING, DISTURBANCE, SENSOR_FAULT = 0, 1, 2, 3  # the run's label
LABELS = ("nothing", "pending", "disturbance", "sensor_fault")
OPEN = -1  # log.end of a disturbance still reported
MAX_DISTURBANCES = 64  # disturbances kept per run (all are counted)
QUIET_STEPS = 500  # Q with static moments
STILL_SIGMAS = 4.0  # c of held_still's bands (its fail rates: docs/fdi.md#disturbances)


class DisturbanceModel(NamedTuple):
    """The rule's constants: whether it runs, the observer's gains α and β/Δt, the window
    W of Kv, the decision's look-back H, window T and quiet Q (steps), each channel's healthy
    static mean and deviation (C,) (deviation 0: not calibrated, never tested), the CUSUMs'
    scales (L + 1, C) and drifts (L,), variance ratio, and the four groups' levels."""

    enabled: bool
    gain_q: float
    gain_dq: float
    window: int
    lookback: int
    decision_steps: int
    quiet_steps: int
    mean: np.ndarray
    sd: np.ndarray
    scales: np.ndarray
    levels: np.ndarray
    drifts: np.ndarray
    variance_ratio: float


class DisturbanceState(NamedTuple):
    """One trial's (the batch's: a leading trial axis): the observer [q̂, q̂̇] (2n,), the
    last readings [y_q, y_q̇] (2n,), the last W + 1 readings of each (W + 1, n) by step
    modulo W + 1, the step's q̈ at the observer and at the last readings (2, n) and g_v(y_q)
    (m,), residuals and z-scores (C,), CUSUMs (2L + 1, C), their running maxima (L + 1, C),
    the groups' statistics and their running maxima (4,), and Σ y_q̇, Σ y_q̇² since the
    alarm (2, n)."""

    observer: np.ndarray
    previous: np.ndarray
    ring_q: np.ndarray
    ring_dq: np.ndarray
    accel: np.ndarray
    camera: np.ndarray
    residual: np.ndarray
    z: np.ndarray
    g: np.ndarray
    maxima: np.ndarray
    groups: np.ndarray
    group_max: np.ndarray
    still: np.ndarray


class DisturbanceLog(NamedTuple):
    """Per disturbance kept: the step it was reported and the step it ended (OPEN)."""

    start: np.ndarray  # (E,) int64
    end: np.ndarray  # (E,) int64


def channel_count(n: int, m: int) -> int:
    return 3 * n + m


def observer_gains(bandwidth: float, dt: float) -> tuple[float, float]:
    """The critically damped α–β gains (α, β/Δt) of bandwidth ω: λ = 1 − ωΔt."""
    lam = 1.0 - bandwidth * dt
    return 1.0 - lam * lam, (1.0 - lam) ** 2 / dt


def new_disturbance_state(q0: np.ndarray, dq0: np.ndarray, m: int, window: int,
                          drifts: int) -> DisturbanceState:  # fmt: skip
    """The batch's state before the first step, the observer at (q0, dq0) (B, n) as the
    controller's belief starts."""
    B, n = q0.shape
    C = channel_count(n, m)
    return DisturbanceState(
        np.concatenate([q0, dq0], axis=1).astype(float), np.full((B, 2 * n), np.nan),
        np.full((B, window + 1, n), np.nan), np.full((B, window + 1, n), np.nan),
        np.zeros((B, 2, n)), np.full((B, m), np.nan), np.full((B, C), np.nan),
        np.zeros((B, C)), np.zeros((B, 2 * drifts + 1, C)), np.zeros((B, drifts + 1, C)),
        np.zeros((B, 4)), np.zeros((B, 4)), np.zeros((B, 2, n)),
    )  # fmt: skip


def new_disturbance_log(trials: int) -> DisturbanceLog:
    z = np.zeros((trials, MAX_DISTURBANCES), dtype=np.int64)
    return DisturbanceLog(z, np.full_like(z, OPEN))


def logged_disturbances(log: DisturbanceLog, count: np.ndarray) -> list[list[tuple[int, int]]]:
    """Per trial the kept disturbances (reported step, end step or OPEN)."""
    return [[(int(log.start[b, e]), int(log.end[b, e]))
             for e in range(min(int(count[b]), log.start.shape[1]))]
            for b in range(log.start.shape[0])]  # fmt: skip


# -- the residuals -----------------------------------------------------------------------


@hot
def encoder_observer_residual(observer, y_q, accel, gain_q, gain_dq, dt, out):
    """E: the observer's prediction (q̂ + Δt q̂̇, q̂̇ + Δt q̈), its innovation e = y_q − q̂⁻
    into ``out`` and the correction q̂ = q̂⁻ + α e, q̂̇ = q̂̇⁻ + (β/Δt) e (a missing
    reading: prediction only)."""
    n = y_q.shape[0]
    for j in range(n):
        q_pred = observer[j] + dt * observer[n + j]
        dq_pred = observer[n + j] + dt * accel[j]
        e = y_q[j] - q_pred
        out[j] = e
        if not np.isfinite(e):
            e = 0.0
        observer[j], observer[n + j] = q_pred + gain_q * e, dq_pred + gain_dq * e


@hot
def velocity_dynamics_residual(y_dq, previous_dq, accel, dt, out):
    """Vel: v = y_q̇,k − y_q̇,k−1 − Δt q̈(y_q,k−1, y_q̇,k−1, u_{k−1}) (NaN when either
    reading is missing)."""
    for j in range(y_dq.shape[0]):
        out[j] = y_dq[j] - previous_dq[j] - dt * accel[j]


@hot
def camera_consistency_residual(y_v, camera_at_encoders, out):
    """Kc: y_v − g_v(y_q), no dynamics (NaN off the camera's frames)."""
    for c in range(y_v.shape[0]):
        out[c] = y_v[c] - camera_at_encoders[c]


@hot
def encoder_velocity_residual(ring_q, ring_dq, k, dt, out):
    """Kv at step k ≥ W: Δ = y_q,k − y_q,k−W against Δt times the velocity readings summed
    over [k−W, k) and over (k−W, k]; the smaller in size (a one-sample slip between the two
    sensors is no inconsistency)."""
    rows = ring_q.shape[0]
    W = rows - 1
    for j in range(ring_q.shape[1]):
        inner = 0.0
        for i in range(k - W + 1, k):
            inner += ring_dq[i % rows, j]
        delta = ring_q[k % rows, j] - ring_q[(k - W) % rows, j]
        forward = delta - dt * (inner + ring_dq[(k - W) % rows, j])
        backward = delta - dt * (inner + ring_dq[k % rows, j])
        out[j] = forward if abs(forward) <= abs(backward) else backward


@hot
def residuals_step(model, st, y, n, dt, k):
    """Step k's residuals E, Vel, Kc, Kv into ``st.residual`` (NaN where undefined: Vel at
    k = 0, Kv for k < W), from the reading ``y`` [y_q, y_q̇, y_v], ``st.accel`` and
    ``st.camera``; then the reading becomes the last one."""
    r = st.residual
    for c in range(r.shape[0]):
        r[c] = np.nan
    rows = st.ring_q.shape[0]
    for j in range(n):
        st.ring_q[k % rows, j], st.ring_dq[k % rows, j] = y[j], y[n + j]
    if k > 0:
        encoder_observer_residual(st.observer, y[:n], st.accel[0], model.gain_q,
                                  model.gain_dq, dt, r[:n])  # fmt: skip
        velocity_dynamics_residual(y[n : 2 * n], st.previous[n:], st.accel[1], dt, r[n : 2 * n])
    m = st.camera.shape[0]
    camera_consistency_residual(y[2 * n : 2 * n + m], st.camera, r[2 * n : 2 * n + m])
    if k >= rows - 1:
        encoder_velocity_residual(st.ring_q, st.ring_dq, k, dt, r[2 * n + m :])
    for j in range(2 * n):
        st.previous[j] = y[j]


# -- the statistics ----------------------------------------------------------------------


@hot
def group_of(c, n, m):
    """The group (E, VEL, KC, KV) of channel c."""
    if c < n:
        return E
    if c < 2 * n:
        return VEL
    return KC if c < 2 * n + m else KV


@hot
def whiten_residuals(model, st, k):
    """z_c = (r_c − r̄_c)/σ_c; 0 where r_c is missing, the channel is not calibrated, or
    k < W (Kv's window is not full: every channel waits, as in calibration)."""
    for c in range(st.z.shape[0]):
        x = st.residual[c]
        ok = k >= model.window and model.sd[c] > 0.0 and np.isfinite(x)
        st.z[c] = (x - model.mean[c]) / model.sd[c] if ok else 0.0


@hot
def group_statistics(model, st, n, m):
    """The CUSUMs on the z-scores, then each group's statistic, the largest statistic/scale
    of its channels (a family with no positive scale is not tested), into ``st.groups``;
    each family's raw maximum and each group's into their running maxima."""
    C, L = st.z.shape[0], model.drifts.shape[0]
    cusum_update(st.g, st.z, C, model.drifts, model.variance_ratio)
    for grp in range(4):
        st.groups[grp] = 0.0
    for c in range(C):
        grp = group_of(c, n, m)
        for f in range(L + 1):
            stat = family_statistic(st.g, f, c, L)
            st.maxima[f, c] = max(st.maxima[f, c], stat)
            if model.scales[f, c] > 0.0:
                st.groups[grp] = max(st.groups[grp], stat / model.scales[f, c])
    for grp in range(4):
        st.group_max[grp] = max(st.group_max[grp], st.groups[grp])


# -- the decision ------------------------------------------------------------------------


@hot
def report_disturbance(log, counters, k):
    """A disturbance reported at step k (kept while the log has room; all counted)."""
    row = counters.disturbances
    if row < log.start.shape[0]:
        log.start[row], log.end[row] = k, OPEN
    counters.disturbances = row + 1


@hot
def end_disturbance(log, counters, k):
    """The open disturbance ends at step k."""
    row = counters.disturbances - 1
    if 0 <= row < log.start.shape[0]:
        log.end[row] = k


@hot
def accumulate_velocity_readings(still, y_dq, pending):
    """Σ y_q̇ and Σ y_q̇² per joint over the steps of a pending alarm (restarted outside
    one; a missing reading makes them NaN)."""
    for j in range(y_dq.shape[0]):
        if not pending:
            still[0, j], still[1, j] = 0.0, 0.0
        still[0, j] += y_dq[j]
        still[1, j] += y_dq[j] * y_dq[j]


@hot
def held_still(model, still, steps):
    """Whether the velocity sensors say the arm is held still over the alarm's N = ``steps``
    steps: on every joint the readings are zero-mean noise of the sensor's σ,
    |ȳ| ≤ c σ/√N and |s²/σ² − 1| ≤ c √(2/N) (ȳ = Σy/N, s² = Σy²/N − ȳ², c =
    STILL_SIGMAS), with σ = σ_Vel/√2 from the healthy deviation of Vel, the difference of
    two readings. A block (q̇ = 0) passes; a biased, drifting, noisier or frozen sensor
    fails (a missing reading fails)."""
    n = still.shape[1]
    N = float(steps)
    for j in range(n):
        sigma = model.sd[n + j] / np.sqrt(2.0)
        if not sigma > 0.0:
            return False
        mean = still[0, j] / N
        ratio = (still[1, j] / N - mean * mean) / (sigma * sigma)
        if not (abs(mean) <= STILL_SIGMAS * sigma / np.sqrt(N)
                and abs(ratio - 1.0) <= STILL_SIGMAS * np.sqrt(2.0 / N)):  # fmt: skip
            return False
    return True


@hot
def pending_decision(model, counters, consistency, alarm, still, k):
    """From pending: a sensor fault if a consistency crossed; a disturbance if E and Vel
    have both crossed since H steps before the alarm; once T steps passed with one of them
    crossed, a sensor fault, unless it is Vel alone and the velocity sensors say the arm is
    held still (:func:`held_still` on ``still``, their sums since the alarm): a block of
    an arm at rest, which E does not see. An alarm no residual of the rule confirms
    isolates nothing: it stays pending while it lasts, and its end is nothing."""
    if consistency:
        return SENSOR_FAULT
    since = counters.alarm_step - model.lookback
    e, v = counters.last_e >= since, counters.last_v >= since
    if e and v:
        return DISTURBANCE
    steps = k - counters.alarm_step
    if (e or v) and steps >= model.decision_steps:
        if v and held_still(model, still, steps + 1):
            return DISTURBANCE
        return SENSOR_FAULT
    return PENDING if alarm else NOTHING


@hot
def disturbance_decision(model, groups, counters, log, alarm, still, k):
    """The run's label after step k from the groups' statistics ``groups`` against their
    levels (``counters`` keeps the label, the alarm's step, E's and Vel's last crossings
    and the quiet count; ``still`` the velocity readings' sums since the alarm); returns
    it."""
    lv = model.levels
    flag_e, flag_v = groups[E] > lv[E], groups[VEL] > lv[VEL]
    consistency = groups[KC] > lv[KC] or groups[KV] > lv[KV]
    if flag_e:
        counters.last_e = k
    if flag_v:
        counters.last_v = k
    label = counters.label
    if label == NOTHING and alarm:
        label, counters.alarm_step = PENDING, k
    if label == PENDING:
        label = pending_decision(model, counters, consistency, alarm, still, k)
        if label == DISTURBANCE:
            report_disturbance(log, counters, k)
            counters.quiet = 0
    elif label == DISTURBANCE:
        if consistency:
            label = SENSOR_FAULT
            end_disturbance(log, counters, k)
        else:
            counters.quiet = 0 if (alarm or flag_e or flag_v) else counters.quiet + 1
            if counters.quiet >= model.quiet_steps:
                label = NOTHING
                end_disturbance(log, counters, k)
    counters.label = label
    return label


@hot
def restart_dynamics_cusums(g, n):
    """E's and Vel's accumulators to zero: during a disturbance their evidence is the
    step's own, so that its end shows (what the disturbance pushed into them would take
    thousands of steps to drain)."""
    for r in range(g.shape[0]):
        for c in range(2 * n):
            g[r, c] = 0.0


@hot
def rest_detector(counters, k):
    """During a disturbance the detector rests as after an isolation: its sequential test
    starts afresh at the next step (docs/fdi.md#after-an-isolation)."""
    counters.refractory_until = max(counters.refractory_until, k + 2)


@hot
def disturbance_step(model, st, counters, log, y, alarm, n, dt, k):
    """The rule at step k after the detector's tests (its ``alarm``) and before isolation,
    which it gates: the residuals, z-scores, CUSUMs and groups, then the decision; returns
    the run's label (isolate only on SENSOR_FAULT). While a disturbance is reported, E's
    and Vel's CUSUMs and the detector restart every step."""
    residuals_step(model, st, y, n, dt, k)
    whiten_residuals(model, st, k)
    if counters.label == DISTURBANCE:
        restart_dynamics_cusums(st.g, n)
    group_statistics(model, st, n, st.camera.shape[0])
    accumulate_velocity_readings(st.still, y[n : 2 * n], counters.label == PENDING)
    label = disturbance_decision(model, st.groups, counters, log, alarm, st.still, k)
    if label == DISTURBANCE:
        rest_detector(counters, k)
    return label


# -- settings, calibration and the model both paths build --------------------------------


@dataclass(frozen=True)
class DisturbanceSettings:
    """``[fdi.disturbance]`` (docs/fdi.md#disturbances)."""

    observer_bandwidth: float = 10.0
    window: int = 10
    lookback_steps: int = 20
    decision_steps: int = 100
    quiet_steps: int = 500


@dataclass(frozen=True)
class DisturbanceCalibration:
    """Healthy constants of the rule: per channel the static mean and deviation (C,), per
    family and channel the CUSUMs' scales (L + 1, C), per group its level (4,): the largest
    group statistic of the threshold runs (a new healthy run crosses it with probability
    ≤ 1/(R + 1) per group)."""

    mean: np.ndarray
    sd: np.ndarray
    scales: np.ndarray
    levels: np.ndarray

    def problem(self, channels: int, families: int) -> str | None:
        """Why it cannot be used for C ``channels`` and L + 1 ``families`` (None: it can)."""
        shapes = (self.mean.shape, self.sd.shape, self.scales.shape, self.levels.shape)
        if shapes != ((channels,), (channels,), (families, channels), (4,)):
            return f"its disturbance constants have shapes {shapes}"
        if not all(np.isfinite(a).all() for a in (self.mean, self.sd, self.scales)):
            return "its disturbance constants are not finite"
        return None


def disturbance_model(settings: DisturbanceSettings | None, cal: DisturbanceCalibration | None,
                      drifts: np.ndarray, ratio: float, dt: float, n: int,
                      m: int) -> DisturbanceModel:  # fmt: skip
    """The rule's constants for either path; without settings it does not run, without a
    calibration it computes its residuals only (nothing is tested, no level is crossed)."""
    s = settings or DisturbanceSettings()
    C, L = channel_count(n, m), drifts.shape[0]
    gain_q, gain_dq = observer_gains(s.observer_bandwidth, dt)
    if cal is None:
        cal = DisturbanceCalibration(np.zeros(C), np.zeros(C), np.zeros((L + 1, C)),
                                     np.full(4, np.inf))  # fmt: skip
    return DisturbanceModel(
        settings is not None, gain_q, gain_dq, s.window, s.lookback_steps, s.decision_steps,
        s.quiet_steps, np.asarray(cal.mean, float), np.asarray(cal.sd, float),
        np.asarray(cal.scales, float), np.asarray(cal.levels, float),
        np.asarray(drifts, float), float(ratio),
    )  # fmt: skip


class ResidualSums:
    """Static moments of the rule's residuals over healthy runs, from step W on, NaN
    skipped per channel: count, Σr, Σr² per channel."""

    def __init__(self, channels: int) -> None:
        self.count, self.sum, self.sum_sq = (np.zeros(channels) for _ in range(3))

    def add(self, residual: np.ndarray, window: int) -> None:
        """Residuals (B, K, C) of healthy runs."""
        r = residual[:, window:].reshape(-1, residual.shape[-1])
        ok = np.isfinite(r)
        x = np.where(ok, r, 0.0)
        self.count += ok.sum(0)
        self.sum += x.sum(0)
        self.sum_sq += (x * x).sum(0)

    def merge(self, other: ResidualSums) -> ResidualSums:
        self.count, self.sum = self.count + other.count, self.sum + other.sum
        self.sum_sq = self.sum_sq + other.sum_sq
        return self

    def moments(self) -> tuple[np.ndarray, np.ndarray]:
        """(mean, deviation) per channel; a channel never observed gets deviation 0."""
        c = np.maximum(self.count, 1.0)
        mean = self.sum / c
        var = np.maximum(self.sum_sq / c - mean * mean, 0.0) * c / np.maximum(c - 1.0, 1.0)
        sd = np.where(self.count > 1, np.sqrt(var), 0.0)
        return np.where(self.count > 0, mean, 0.0), sd
