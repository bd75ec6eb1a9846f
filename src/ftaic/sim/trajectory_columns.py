"""The columns of ``trajectory.csv``, declared once as groups (docs/conventions.md#output-files).

A group gives one column ``name`` when its quantity is (K,) and ``name1..nameW`` when it is
(K, W); a run without the quantity (no detector, a test that did not run, a trajectory not
recorded) has none of the group's columns. The file's columns are the groups in the order of
:data:`COLUMN_GROUPS`: new groups go at its end, so the columns earlier versions wrote keep
their names and places. Adding a per-step quantity to the file is one :class:`ColumnGroup`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from ftaic.vocabulary import isolation_label

if TYPE_CHECKING:
    from ftaic.sim.result import SimulationResult, TestRecord


@dataclass(frozen=True)
class ColumnGroup:
    """A group of ``trajectory.csv`` columns: ``values(result)`` is the run's (K,) or (K, W)
    array, or None where the run has no such quantity."""

    name: str
    values: Callable[[SimulationResult], Any]
    description: str


def _recorded(field: str) -> Callable[[SimulationResult], Any]:
    """A trajectory of the result; None when the run did not record it (no steps)."""

    def values(result: SimulationResult) -> Any:
        arr = getattr(result, field)
        return arr if arr.shape[0] else None

    return values


def _test_record(result: SimulationResult, test: str) -> TestRecord | None:
    """The per-step record of one test; None without a per-step detector record or when
    the test did not run."""
    det = result.detector
    if det is None or det.alarm is None or test not in det.tests:
        return None
    return det.tests[test]


def _statistic(test: str, field: str) -> Callable[[SimulationResult], Any]:
    def values(result: SimulationResult) -> Any:
        record = _test_record(result, test)
        return None if record is None else getattr(record, field)

    return values


def _alarm(result: SimulationResult) -> Any:
    """The detector's alarm (0/1), written with the controller's test's columns."""
    if _test_record(result, "controller") is None:
        return None
    assert result.detector is not None and result.detector.alarm is not None
    return result.detector.alarm.astype(int)


def _isolated(result: SimulationResult) -> Any:
    """Per step the isolation made there (``encoder:0``, ``camera``), else empty."""
    if _test_record(result, "controller") is None:
        return None
    col = np.full(len(result.t), "", dtype=object)
    for k, sensor, channel in result.events:
        col[k] = isolation_label(sensor, channel)
    return col


#: every group of trajectory.csv, in the file's order (new groups are appended)
COLUMN_GROUPS: tuple[ColumnGroup, ...] = (
    ColumnGroup("t", lambda r: r.t, "time (s)"),
    ColumnGroup("q", _recorded("q"), "true joint angles (rad)"),
    ColumnGroup("dq", _recorded("dq"), "true joint velocities (rad/s)"),
    ColumnGroup("mu_q", _recorded("mu_q"), "belief μ_q (rad)"),
    ColumnGroup("mu_dq", _recorded("mu_dq"), "belief μ_q̇ (rad/s; μ′ for the AIC)"),
    ColumnGroup("u", _recorded("u"), "torque applied during the step (N·m)"),
    ColumnGroup("goal", _recorded("goal"), "goal μ_d (rad)"),
    ColumnGroup("F", _recorded("F"), "free energy at the updated belief"),
    ColumnGroup("d2", _statistic("controller", "d2"), "d² of the controlling estimator's test"),
    ColumnGroup("d2_threshold", _statistic("controller", "threshold"), "its threshold on d²"),
    ColumnGroup("alarm", _alarm, "the detector's alarm, any test (0/1)"),
    ColumnGroup("isolated", _isolated, "the isolation made at the step, else empty"),
    ColumnGroup("d2_p", _statistic("proprioceptive", "d2"), "d² of F_p's test"),
    ColumnGroup("d2_v", _statistic("visual", "d2"), "d² of F_v's test"),
    ColumnGroup("d2_p_threshold", _statistic("proprioceptive", "threshold"), "its threshold"),
    ColumnGroup("d2_v_threshold", _statistic("visual", "threshold"), "its threshold"),
    ColumnGroup("y_q", _recorded("y_q"), "encoder readings as the controller got them (rad)"),
    ColumnGroup("y_dq", _recorded("y_dq"), "velocity sensor readings (rad/s)"),
    ColumnGroup("y_v", _recorded("y_v"), "camera readings (m); NaN between frames, off"),
    ColumnGroup("stat", _statistic("controller", "normalized"), "the controlling estimator's "
                "test's normalised statistic: d²/(n_r/α) (per_step; alarm above its level) or "
                "the largest CUSUM over its scale × level (sequential; alarm above 1)"),
    ColumnGroup("stat_p", _statistic("proprioceptive", "normalized"), "F_p's, as `stat`"),
    ColumnGroup("stat_v", _statistic("visual", "normalized"), "F_v's, as `stat`"),
    ColumnGroup("contact_force", lambda r: r.contact_force, "the obstacles' total contact "
                "force on the arm during the step (N); a scene with [[obstacles]] only"),
    ColumnGroup("precision_weight", lambda r: r.precision_weight, "each channel's learned "
                "precision weight w = P/P⁰ after the step, in the channel order of the "
                "residual; recovery = 'learned' only"),
)


def trajectory_frame(result: SimulationResult, every: int = 1) -> pd.DataFrame:
    """A single run's ``trajectory.csv`` table, every ``every``-th step."""
    sl = slice(None, None, every)
    cols: dict[str, Any] = {}
    for group in COLUMN_GROUPS:
        values = group.values(result)
        if values is None:
            continue
        values = np.asarray(values)[sl]
        if values.ndim == 1:
            cols[group.name] = values
        else:
            for j in range(values.shape[1]):
                cols[f"{group.name}{j + 1}"] = values[:, j]
    return pd.DataFrame(cols)
