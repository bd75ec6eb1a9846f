"""The result of a closed-loop run: named arrays, one row per recorded step, and the
detector's typed record (per test, per step) with its isolation events.

Single runs have shape (K, ·); batches (B, K, ·). Arrays not recorded have a step axis of
length 0 (trajectories) or are ``None`` (detector parts).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, NamedTuple

import numpy as np
import pandas as pd

from ftaic.diagnosis.decision import CONTROLLER
from ftaic.diagnosis.streaming import StreamSummary
from ftaic.robots.base import Array

#: the trajectories of a result, in the order of its fields
TRAJECTORY = ("q", "dq", "mu_q", "mu_dq", "u", "F", "residual", "y_q", "y_dq", "y_v")


@dataclass(frozen=True)
class TestRecord:
    """One residual test per step: d² (the UKF's: its NIS), the threshold on it, the
    normalised statistic (an alarm is above the test's level;
    docs/conventions.md#fault-detection) and the alarm; (B, K) or (K,)."""

    d2: Array
    threshold: Array
    normalized: Array
    alarm: Array

    def trial(self, i: int) -> TestRecord:
        return TestRecord(self.d2[i], self.threshold[i], self.normalized[i], self.alarm[i])


class Isolation(NamedTuple):
    """One isolation event: the step, the sensor's code, the channel (−1: the whole sensor)
    and the code of the test that decided it (its index in :data:`ftaic.vocabulary.TESTS`:
    F_p's or F_v's, or the controller's for the camera by exclusion and for a detector of
    one statistic)."""

    step: int
    sensor: int
    channel: int
    test: int


def _rows(a: Array | None, i: int) -> Array | None:
    return None if a is None else a[i : i + 1]


@dataclass(frozen=True)
class DetectorRecord:
    """What the detector did: per test (``"controller"``, ``"proprioceptive"``,
    ``"visual"``) its per-step record (empty when per-step records were not kept), the
    detector's alarm per step, the streamed run summary, and in "on" mode the isolation
    events ``(step, sensor code, channel)`` per trial (channel −1: the whole sensor) with
    their exact count (the fast path keeps the first 4096 of a run) and, per event, the
    code of the test that decided it (``event_tests``; None: the controller's)."""

    tests: dict[str, TestRecord]
    alarm: Array | None
    summary: StreamSummary | None
    events: list[list[tuple[int, int, int]]] | None = None
    event_count: Array | None = None
    event_tests: list[list[int]] | None = None
    #: per trial the dropouts (declared step, sensor code, channel, end step or −1: open)
    #: and their exact count (docs/fdi.md#dropouts)
    dropouts: list[list[tuple[int, int, int, int]]] | None = None
    dropout_count: Array | None = None
    #: the sequential test's per-run maxima of each raw statistic (B, 3 tests, L + 1
    #: families, D channels) (docs/fdi.md#the-sequential-test); None for the per-step test
    sequential_max: Array | None = None
    #: the disturbance rule's (docs/fdi.md#disturbances): per trial the disturbances
    #: (reported step, end step or −1: open) and their exact count; per run the maxima of
    #: each raw statistic (B, L + 1, C) and of each group's statistic (B, 4) (calibration)
    disturbances: list[list[tuple[int, int]]] | None = None
    disturbance_count: Array | None = None
    disturbance_max: Array | None = None
    disturbance_group_max: Array | None = None

    def trial(self, i: int) -> DetectorRecord:
        return DetectorRecord(
            tests={k: t.trial(i) for k, t in self.tests.items()},
            alarm=None if self.alarm is None else self.alarm[i],
            summary=None if self.summary is None else self.summary.trial(i),
            events=None if self.events is None else [self.events[i]],
            event_count=None if self.event_count is None else self.event_count[i : i + 1],
            event_tests=None if self.event_tests is None else [self.event_tests[i]],
            dropouts=None if self.dropouts is None else [self.dropouts[i]],
            dropout_count=None if self.dropout_count is None else self.dropout_count[i : i + 1],
            sequential_max=None if self.sequential_max is None else self.sequential_max[i : i + 1],
            disturbances=None if self.disturbances is None else [self.disturbances[i]],
            disturbance_count=_rows(self.disturbance_count, i),
            disturbance_max=_rows(self.disturbance_max, i),
            disturbance_group_max=_rows(self.disturbance_group_max, i),
        )

    def trial_dropouts(self) -> list[tuple[int, int, int, int]]:
        """A single run's dropouts (empty when there were none or no dropout rule ran)."""
        return list(self.dropouts[0]) if self.dropouts else []

    def trial_events(self) -> list[tuple[int, int, int]]:
        """A single run's isolation events (empty when there were none or no isolation)."""
        return list(self.events[0]) if self.events else []

    def trial_isolations(self) -> list[Isolation]:
        """A single run's isolation events with the test that decided each."""
        events = self.trial_events()
        tests = self.event_tests[0] if self.event_tests else [CONTROLLER] * len(events)
        return [Isolation(*event, test) for event, test in zip(events, tests, strict=True)]

    def isolation_count(self) -> int:
        """A single run's exact number of isolation events (0 without isolation)."""
        return 0 if self.event_count is None else int(self.event_count[0])


@dataclass(frozen=True)
class MonitorRecord:
    """The residuals each test would see, per step (calibration, ``fdi_mode = "monitor"``):
    the controller's tested channels, F_p's (2n) and F_v's (m; ``None`` without camera)."""

    controller: Array
    proprioceptive: Array
    visual: Array | None
    #: the disturbance rule's residuals (B, K, C) (docs/fdi.md#disturbances); None: not run
    disturbance: Array | None = None

    def trial(self, i: int) -> MonitorRecord:
        visual = None if self.visual is None else self.visual[i]
        dist = None if self.disturbance is None else self.disturbance[i]
        return MonitorRecord(self.controller[i], self.proprioceptive[i], visual, dist)


@dataclass(frozen=True)
class SimulationResult:
    """Recorded trajectories. Single runs have shape (K, ·); batches (B, K, ·).

    ``u`` is the torque applied during each step; ``mu_dq`` is μ′ for the AIC; ``residual``
    the stacked innovation [ε_yq, ε_yq̇, ε_yv] (NaN where missing; the UKF's ν); ``F`` the
    free energy; ``detector`` the detector's record (``None`` without one); ``monitor`` the
    calibration residuals; ``contact_force`` (B, K) or (K,) the obstacles' total contact
    force on the arm in each step (N), ``None`` in a scene without ``[[obstacles]]``;
    ``precision_weight`` (B, K, 2n + m) or (K, 2n + m) each channel's learned weight
    w = P/P⁰ after each step (``recovery = "learned"``, docs/fdi.md#precision-learning),
    ``None`` otherwise.
    """

    t: Array
    q: Array
    dq: Array
    mu_q: Array
    mu_dq: Array
    u: Array
    goal: Array
    F: Array
    residual: Array
    y_q: Array
    y_dq: Array
    y_v: Array
    seeds: tuple[int, ...]
    scenario_name: str
    controller: str
    wall_time_s: float
    detector: DetectorRecord | None = None
    monitor: MonitorRecord | None = None
    contact_force: Array | None = None
    precision_weight: Array | None = None

    @property
    def n(self) -> int:
        return int(self.q.shape[-1])

    @property
    def batched(self) -> bool:
        return self.q.ndim == 3

    @property
    def events(self) -> list[tuple[int, int, int]]:
        """A single run's isolation events (step, sensor code, channel)."""
        return self.detector.trial_events() if self.detector is not None else []

    @property
    def dropouts(self) -> list[tuple[int, int, int, int]]:
        """A single run's dropouts (declared step, sensor code, channel, end step or −1)."""
        return self.detector.trial_dropouts() if self.detector is not None else []

    @property
    def isolations(self) -> list[Isolation]:
        """A single run's isolation events (step, sensor, channel, deciding test)."""
        return self.detector.trial_isolations() if self.detector is not None else []

    @property
    def summary(self) -> StreamSummary:
        """The detector's streamed run summary; a run without a detector has none."""
        if self.detector is None or self.detector.summary is None:
            raise ValueError("this run has no detector summary: run it with its [fdi] enabled")
        return self.detector.summary

    def trial(self, i: int) -> SimulationResult:
        """The i-th trial of a batch as a single-run result."""
        if not self.batched:
            raise ValueError("not a batch result")
        names = ("q", "dq", "mu_q", "mu_dq", "u", "goal", "F", "residual", "y_q", "y_dq", "y_v")
        return replace(
            self,
            **{k: getattr(self, k)[i] for k in names},
            seeds=(self.seeds[i],),
            detector=None if self.detector is None else self.detector.trial(i),
            monitor=None if self.monitor is None else self.monitor.trial(i),
            contact_force=None if self.contact_force is None else self.contact_force[i],
            precision_weight=None if self.precision_weight is None else self.precision_weight[i],
        )

    @property
    def extra(self) -> dict[str, Any]:
        """The record as the string-keyed dict of earlier versions (``d2_<test>``,
        ``threshold_<test>``, ``norm_<test>``, ``alarm_<test>``, ``alarm``, ``fdi_stream``,
        ``events``, ``event_count``, ``residual_c``/``_p``/``_v``): kept for old scripts;
        new code reads :attr:`detector` and :attr:`monitor`."""
        out: dict[str, Any] = {}
        det, mon = self.detector, self.monitor
        if det is not None:
            for name, rec in det.tests.items():
                out[f"d2_{name}"], out[f"threshold_{name}"] = rec.d2, rec.threshold
                out[f"norm_{name}"], out[f"alarm_{name}"] = rec.normalized, rec.alarm
            if det.alarm is not None:
                out["alarm"] = det.alarm
            if det.summary is not None:
                out["fdi_stream"] = det.summary
            if det.events is not None:
                events = np.array([None] * len(det.events), dtype=object)
                for i, ev in enumerate(det.events):
                    events[i] = ev
                out["events"] = events[0] if not self.batched else events
                count = det.event_count
                assert count is not None  # kept with the events
                out["event_count"] = count[0] if not self.batched else count
        if mon is not None:
            out["residual_c"], out["residual_p"] = mon.controller, mon.proprioceptive
            if mon.visual is not None:
                out["residual_v"] = mon.visual
        return out

    def to_frame(self, every: int = 1) -> pd.DataFrame:
        """The ``trajectory.csv`` columns, every ``every``-th step: the groups declared in
        :data:`ftaic.sim.trajectory_columns.COLUMN_GROUPS` (docs/conventions.md#output-files)
        that this run has."""
        if self.batched:
            raise ValueError("to_frame() takes a single run; use result.trial(i)")
        from ftaic.sim.trajectory_columns import trajectory_frame

        return trajectory_frame(self, every)
