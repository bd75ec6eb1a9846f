"""How a run's diagnosis went: false alarms, detection delay, observability, isolation.

Every isolation event is listed with the test that decided it; each fault is credited the
events from its onset until the next fault's onset (the run's end for the last), so a fault
isolated more than once (a cascade of isolations) shows in its count.

Delays are counted from fault onset and from when the fault first becomes observable
(docs/conventions.md#metrics): a freeze is observable once the true joint has left the frozen value by more
than 3σ of the encoder noise; a bias, drift, gain or noise fault at its onset. A fault that
never becomes observable before the run ends is ``"not_observable"``, not a miss.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ftaic.robots import robot_dims
from ftaic.scenario import Scenario
from ftaic.sim.result import SimulationResult
from ftaic.vocabulary import SENSORS as SENSOR_NAMES
from ftaic.vocabulary import TESTS, WHOLE_SENSOR


@dataclass(frozen=True)
class FaultDiagnosis:
    sensor: str
    kind: str
    channels: list[int]
    onset: float
    observable_time: float | None
    detected_time: float | None
    delay_from_onset: float | None
    delay_from_observable: float | None
    isolated_sensor: str | None
    isolated_channel: int | None
    isolated_time: float | None
    isolation_correct: bool | None
    status: str  # "detected" | "missed" | "not_observable"
    n_isolations: int  # isolation events credited to the fault (module doc)


def alarm_of(result: SimulationResult):  # noqa: ANN201 - an array or None
    """A single run's detector alarm per step (None without a per-step record)."""
    return None if result.detector is None else result.detector.alarm


def detections(result: SimulationResult) -> list[dict]:
    """Every isolation event as docs/conventions.md#output-files's ``{time, sensor, channel,
    test}`` (channel None: the whole sensor; test: the one that decided)."""
    dt = float(result.t[1] - result.t[0])
    return [
        {
            "time": k * dt,
            "sensor": SENSOR_NAMES[s],
            "channel": None if c == WHOLE_SENSOR else c,
            "test": TESTS[test],
        }
        for k, s, c, test in result.isolations
    ]


def dropout_reports(result: SimulationResult) -> list[dict]:
    """Every dropout as ``{time, sensor, channel, end_time}`` (end_time None: still missing
    at the run's end; docs/fdi.md#dropouts)."""
    dt = float(result.t[1] - result.t[0])
    return [
        {"time": k * dt, "sensor": SENSOR_NAMES[s], "channel": c,
         "end_time": None if end < 0 else end * dt}
        for k, s, c, end in result.dropouts
    ]  # fmt: skip


def first_diagnosis(
    result: SimulationResult, k0: int, alarm_step: int | None
) -> tuple[int | None, tuple[int, int, int] | None]:
    """From onset step k0: the detection step (the first alarm or dropout) and the first
    isolation (step, sensor, channel; a dropout isolates its channel)."""
    iso = next(((k, s, c) for k, s, c in result.events if k >= k0), None)
    drop = next(((k, s, c) for k, s, c, _ in result.dropouts if k >= k0), None)
    if drop is not None:
        alarm_step = drop[0] if alarm_step is None else min(alarm_step, drop[0])
        iso = drop if iso is None or drop[0] < iso[0] else iso
    return alarm_step, iso


def isolations_per_fault(result: SimulationResult, scenario: Scenario) -> list[int]:
    """Per fault, the isolation events from its onset until the next later fault's onset
    (the run's end for the last); faults with the same onset share their events."""
    onsets = [scenario.step_of(f.t_start) for f in scenario.faults]
    steps = [event.step for event in result.isolations]
    counts = []
    for k0 in onsets:
        k1 = min((k for k in onsets if k > k0), default=len(result.t))
        counts.append(sum(1 for k in steps if k0 <= k < k1))
    return counts


def first_step_time(result: SimulationResult, steps: list[int]) -> float | None:
    """The time of the earliest of ``steps``; None when there is none."""
    return float(result.t[min(steps)]) if steps else None


def first_fault_step(s: Scenario) -> int | None:
    return min((s.step_of(f.t_start) for f in s.faults), default=None)


def false_alarms(result: SimulationResult, scenario: Scenario) -> tuple[int, int]:
    """(alarm steps, steps) over the healthy part of the run (before the first fault)."""
    alarm = alarm_of(result)
    if alarm is None:
        return 0, 0
    k_f = first_fault_step(scenario)
    healthy = alarm[: k_f if k_f is not None else len(alarm)]
    return int(healthy.sum()), int(healthy.size)


def observable_step(result: SimulationResult, scenario: Scenario, i: int) -> int | None:
    """When fault i first shows: its onset, or for a freeze the first step its channel is
    3σ away from the true value (onset too when the run did not record the sensor)."""
    f = scenario.faults[i]
    k0 = scenario.step_of(f.t_start)
    if f.kind != "freeze":
        return k0
    channels = f.channels if f.channels is not None else list(range(result.n))
    if f.sensor == "encoder":
        truth, reading, sigma = result.q, result.y_q, scenario.sensors.encoder.sigma
    elif f.sensor == "velocity":
        truth, reading, sigma = result.dq, result.y_dq, scenario.sensors.velocity.sigma
    else:
        return k0  # the camera's truth is not recorded: its freeze counts from onset
    if reading.shape[0] <= k0 or truth.shape[0] <= k0:
        return k0  # the sensor's reading or truth was not recorded
    frozen = reading[k0, channels]
    gap = np.abs(truth[k0:, channels] - frozen).max(axis=1)
    idx = np.flatnonzero(gap > 3 * max(sigma, 1e-12))
    return None if idx.size == 0 else k0 + int(idx[0])


def isolation_correct(
    sensor: str, channels: list[int], n: int, isolated_sensor: int, isolated_channel: int
) -> bool:
    """Whether an isolation names the faulty sensor, and its channel: the whole sensor is
    right when every channel was faulty, one channel when it was among the faulty ones; the
    camera counts as right whether isolated as a whole or by its dominant axis."""
    same_sensor = SENSOR_NAMES[isolated_sensor] == sensor
    if sensor == "camera" and same_sensor:
        return True
    if isolated_channel == WHOLE_SENSOR:  # a joint sensor (n channels), or the wrong sensor
        return same_sensor and len(channels) == n
    return same_sensor and isolated_channel in channels


def diagnose_faults(result: SimulationResult, scenario: Scenario) -> list[FaultDiagnosis]:
    dt = float(result.t[1] - result.t[0])
    alarm = alarm_of(result)
    n_isolations = isolations_per_fault(result, scenario)
    out = []
    for i, f in enumerate(scenario.faults):
        k0 = scenario.step_of(f.t_start)
        k_obs = observable_step(result, scenario, i)
        k_det = None
        if alarm is not None:
            idx = np.flatnonzero(alarm[k0:])
            k_det = k0 + int(idx[0]) if idx.size else None
        k_det, iso = first_diagnosis(result, k0, k_det)
        channels = (
            f.channels
            if f.channels is not None
            else list(
                range(robot_dims(scenario.robot)[1] if f.sensor == "camera" else result.n)
            )
        )
        correct = None
        if iso is not None:
            correct = isolation_correct(f.sensor, list(channels), result.n, iso[1], iso[2])
        status = (
            "detected" if k_det is not None else ("not_observable" if k_obs is None else "missed")
        )
        out.append(
            FaultDiagnosis(
                sensor=f.sensor,
                kind=f.kind,
                channels=list(channels),
                onset=k0 * dt,
                observable_time=None if k_obs is None else k_obs * dt,
                detected_time=None if k_det is None else k_det * dt,
                delay_from_onset=None if k_det is None else (k_det - k0) * dt,
                delay_from_observable=None
                if (k_det is None or k_obs is None)
                else (k_det - k_obs) * dt,
                isolated_sensor=None if iso is None else SENSOR_NAMES[iso[1]],
                isolated_channel=None if iso is None or iso[2] == WHOLE_SENSOR else iso[2],
                isolated_time=None if iso is None else iso[0] * dt,
                isolation_correct=correct,
                status=status,
                n_isolations=n_isolations[i],
            )
        )
    return out


def fdi_summary(result: SimulationResult, scenario: Scenario) -> dict:
    """The detector's fields of ``summary.json`` (docs/conventions.md#output-files)."""
    n_fa, n_steps = false_alarms(result, scenario)
    alarm = alarm_of(result)
    per_fault = isolations_per_fault(result, scenario)
    return {
        "detections": detections(result),
        "false_alarms": n_fa,
        "false_alarm_rate_per_step": (n_fa / n_steps) if n_steps else None,
        "fault_diagnosis": [asdict(d) for d in diagnose_faults(result, scenario)],
        "n_isolations": 0 if result.detector is None else result.detector.isolation_count(),
        "first_alarm_time": None
        if alarm is None
        else first_step_time(result, np.flatnonzero(alarm).tolist()),
        "first_isolation_time": first_step_time(result, [e.step for e in result.isolations]),
        "isolations_per_fault": per_fault,
        "multiple_isolations": any(count > 1 for count in per_fault),
        "dropouts": dropout_reports(result),
        "n_dropouts": 0
        if result.detector is None or result.detector.dropout_count is None
        else int(result.detector.dropout_count[0]),
        **disturbance_reports(result),
    }


def disturbance_reports(result: SimulationResult) -> dict:
    """The disturbance rule's fields of ``summary.json`` (none without the rule): every
    disturbance as ``{time, end_time}`` (end_time None: still reported at the run's end) and
    their count (docs/fdi.md#disturbances)."""
    det = result.detector
    if det is None or det.disturbances is None or det.disturbance_count is None:
        return {}
    dt = float(result.t[1] - result.t[0])
    reports = [{"time": k * dt, "end_time": None if end < 0 else end * dt}
               for k, end in det.disturbances[0]]  # fmt: skip
    return {"disturbances": reports, "n_disturbances": int(det.disturbance_count[0])}
