"""The campaign's trials table (``trials.parquet``), declared once: every column with its name,
Arrow type, nullability, unit and a one-line description, in the order the table has them.

* The α'-swept columns (``fa_step_a0.05``, ``fa_step_test_a0.01``, ``fa_run_test_a0.1``, ...)
  come from :data:`ALPHAS`, the levels :mod:`ftaic.campaign.trial` sweeps the detector at
  (it imports them from here, as ``trial.ALPHAS``), through one function each way:
  :func:`alpha_column` (sweep, α' → name) and :func:`column_alpha` (name → sweep, α'), a table
  lookup, no parsing.
* The writer (:mod:`ftaic.campaign.runner`) builds every part and the merged table with
  :func:`frame` / :func:`conform`: a row without a required column, with an undeclared column
  or with a value of the wrong type is refused with a :class:`TrialsTableError` naming the
  column. A nullable column may be left out of a row; it is null there (a healthy trial has no
  detection delay, a failed run no metrics, a variant without a detector no false alarms).
* Readers (:mod:`ftaic.campaign.summary`, :mod:`ftaic.campaign.figures`) take the names from
  here; ``docs/campaigns.md`` lists the columns generated from this declaration
  (:mod:`ftaic.campaign.columns_doc`).

In pandas the types are ``int64``, ``float64``, the nullable ``boolean`` and strings with NaN
for missing (``pd.StringDtype(na_value=np.nan)``), which parquet stores as ``int64``,
``double``, ``bool`` and ``large_string``. Counts of events and the isolated channel are
float64 (null where they do not apply), as the table has always had them.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa

from ftaic.metrics import DIVERGENCE_REASONS, JOINT_LIMIT_MARGIN

__all__ = [
    "ALPHAS",
    "BOOL",
    "COLUMNS",
    "FLOAT",
    "INT",
    "NAMES",
    "STRING",
    "SWEEPS",
    "Column",
    "TrialsTableError",
    "alpha_column",
    "arrow_schema",
    "check_row",
    "column",
    "column_alpha",
    "conform",
    "frame",
    "pandas_dtype",
    "sweep_columns",
]

#: α' of the per-step false-alarm sweep (the plain Chebyshev threshold n_r/α'), increasing
ALPHAS = (0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2)

INT = pa.int64()
FLOAT = pa.float64()
BOOL = pa.bool_()
STRING = pa.large_string()


class TrialsTableError(ValueError):
    """A trials-table row or frame that does not match the declaration (names the column)."""


@dataclass(frozen=True)
class Column:
    """One column of the trials table."""

    name: str
    type: pa.DataType
    nullable: bool
    unit: str
    description: str
    #: the part of the table it belongs to (a heading of docs/campaigns.md)
    group: str
    #: for an α'-swept column: its sweep (a key of :data:`SWEEPS`) and α'
    sweep: str | None = None
    alpha: float | None = None


@dataclass(frozen=True)
class Sweep:
    """A family of columns, one per α' of :data:`ALPHAS`."""

    type: pa.DataType
    unit: str
    #: the description (a column's adds its α')
    description: str


#: the α'-swept families: name prefix → type, unit, description
SWEEPS: dict[str, Sweep] = {
    "fa_step": Sweep(
        FLOAT,
        "1",
        "per-step false-alarm rate on the healthy part that the plain Chebyshev threshold "
        "n_r/α' would give (null for `detector = \"sequential\"`)",
    ),
    "fa_step_test": Sweep(
        FLOAT, "1", "per-step false-alarm rate, detector only, threshold n_r/α' (per_step only)"
    ),
    "fa_run_test": Sweep(
        BOOL,
        "",
        'any alarm in the run, detector only, threshold n_r/α\' (`run_level = "none"` and '
        '`detector = "per_step"` only)',
    ),
}


def alpha_column(sweep: str, alpha: float) -> str:
    """The column of ``sweep`` (a key of :data:`SWEEPS`) at α' = ``alpha`` (one of
    :data:`ALPHAS`): ``alpha_column("fa_step", 0.05) == "fa_step_a0.05"``."""
    if sweep not in SWEEPS:
        raise KeyError(f"no α' sweep {sweep!r}; the sweeps are {', '.join(SWEEPS)}")
    if alpha not in ALPHAS:
        raise ValueError(f"α' = {alpha!r} is not swept; the table has α' in {ALPHAS}")
    return f"{sweep}_a{alpha:g}"


def _swept_names() -> dict[str, tuple[str, float]]:
    return {alpha_column(s, a): (s, a) for s in SWEEPS for a in ALPHAS}


_SWEPT = _swept_names()


def column_alpha(name: str) -> tuple[str, float]:
    """(sweep, α') of an α'-swept column: ``column_alpha("fa_step_a0.05") == ("fa_step", 0.05)``
    (the inverse of :func:`alpha_column`)."""
    try:
        return _SWEPT[name]
    except KeyError:
        raise KeyError(f"{name!r} is not an α'-swept column of the trials table") from None


def sweep_columns(sweep: str) -> list[tuple[float, str]]:
    """``(α', column)`` of one sweep, in the order of :data:`ALPHAS` (increasing)."""
    return [(a, alpha_column(sweep, a)) for a in ALPHAS]


def _swept(sweep: str, group: str) -> list[Column]:
    spec = SWEEPS[sweep]
    return [
        Column(
            name,
            spec.type,
            True,
            spec.unit,
            f"{spec.description}; α' = {a:g}",
            group,
            sweep,
            a,
        )
        for a, name in sweep_columns(sweep)
    ]


TRIAL = "The trial (the same for every variant)"
CLOSED_LOOP = "False alarms in closed loop (null without a detector)"
DETECTION = "Detection and isolation (fault trials)"
RUN = "The run"
OUTCOME = "Outcome"
DETECTOR_ONLY = (
    "Detector only (healthy trials of Chebyshev variants, run again in `fdi` test mode: no "
    "isolation or recovery acting on the loop)"
)
#: columns appended after the table was first declared (each later group goes at the end)
ISOLATIONS = "Isolations of the fault (fault trials; appended columns)"
FAULT_SIZE = "Size of the fault (fault trials; appended columns)"
DISTURBANCES = "Disturbances told from sensor faults (appended columns; null without the rule)"
#: groups of columns appended after the table's first version (trial.py builds them earlier)
APPENDED = (ISOLATIONS, FAULT_SIZE, DISTURBANCES)


def _c(
    name: str, type_: pa.DataType, unit: str, description: str, group: str, nullable: bool = True
) -> Column:
    return Column(name, type_, nullable, unit, description, group)


#: every column of ``trials.parquet``, in its order
COLUMNS: tuple[Column, ...] = (
    _c(
        "trial",
        INT,
        "",
        "trial index i (everything drawn from SeedSequence([seed, i]))",
        TRIAL,
        nullable=False,
    ),
    _c("variant", STRING, "", "the variant's name in the campaign file", TRIAL, nullable=False),
    _c("seed", INT, "", "the trial's noise seed (simulation.seed)", TRIAL, nullable=False),
    _c("healthy", BOOL, "", "no sensor fault in the trial", TRIAL, nullable=False),
    _c("fault_sensor", STRING, "", "the faulty sensor: encoder, velocity or camera", TRIAL),
    _c(
        "fault_kind",
        STRING,
        "",
        "freeze, bias, drift, gain, noise, dropout, or healthy",
        TRIAL,
        nullable=False,
    ),
    _c("fault_channels", STRING, "", "the faulty channels, comma-separated (e.g. `0,1`)", TRIAL),
    _c("fault_t_start", FLOAT, "s", "fault onset", TRIAL),
    _c("fault_t_end", FLOAT, "s", "end of the fault; null: permanent", TRIAL),
    _c(
        "fault_magnitude",
        FLOAT,
        "sensor unit",
        "the fault's value (bias, gain), rate (drift, per s) or σ (noise); null for freeze and "
        "dropout",
        TRIAL,
    ),
    _c("moving", BOOL, "", "onset while the arm moves (after a goal change), not at rest", TRIAL),
    _c("goal_changes", INT, "", "goal changes in the run", TRIAL, nullable=False),
    _c(
        "blocked",
        BOOL,
        "",
        "the run has a block disturbance (the arm held still)",
        TRIAL,
        nullable=False,
    ),
    _c(
        "fa_steps",
        FLOAT,
        "steps",
        "alarm steps on the healthy part (a healthy trial's whole run, a fault trial's steps "
        "before onset)",
        CLOSED_LOOP,
    ),
    _c("tested_steps", FLOAT, "steps", "tested steps on the healthy part", CLOSED_LOOP),
    _c("fa_rate_step", FLOAT, "1", "fa_steps / tested_steps", CLOSED_LOOP),
    _c("fa_run", BOOL, "", "any alarm on the healthy part", CLOSED_LOOP),
    *_swept("fa_step", CLOSED_LOOP),
    _c(
        "max_ratio_pre",
        FLOAT,
        "1",
        "largest statistic / threshold before onset (−inf: nothing tested); "
        "detection_vs_false_alarm.png sweeps the threshold by a factor with it",
        CLOSED_LOOP,
    ),
    _c("max_ratio_post", FLOAT, "1", "largest statistic / threshold after onset", CLOSED_LOOP),
    _c("detected", BOOL, "", "an alarm between onset and 0.2 s after the fault ends", DETECTION),
    _c(
        "observable",
        BOOL,
        "",
        "the fault became observable (a freeze: the joint left the frozen value by 3σ)",
        DETECTION,
    ),
    _c("delay_s", FLOAT, "s", "detection delay from onset", DETECTION),
    _c("delay_obs_s", FLOAT, "s", "detection delay from observability", DETECTION),
    _c("isolated_sensor", STRING, "", "sensor of the first isolation at or after onset", DETECTION),
    _c("isolated_channel", FLOAT, "", "its channel; null: the whole sensor", DETECTION),
    _c(
        "isolation_correct",
        BOOL,
        "",
        "the isolated sensor (and channel, where one was faulty and one isolated) is the "
        "faulty one",
        DETECTION,
    ),
    _c("isolation_delay_s", FLOAT, "s", "first isolation at or after onset, from onset", DETECTION),
    _c("events", FLOAT, "", "isolation events in the run", RUN),
    _c("false_isolations", FLOAT, "", "isolation events before onset", RUN),
    _c("e_ss", FLOAT, "rad", "tracking error max |μ_d − q| over joints, last target", RUN),
    _c("e_ss_belief", FLOAT, "rad", "belief error max |μ_q − q| over joints, last target", RUN),
    _c("rmse_belief", FLOAT, "rad", "belief RMSE over the run (largest joint)", RUN),
    _c("rmse_belief_post", FLOAT, "rad", "belief RMSE after onset (fault trials)", RUN),
    _c("settled", BOOL, "", "every joint settled after every goal", RUN),
    _c("settling_time", FLOAT, "s", "largest settling time (null unless settled)", RUN),
    _c("overshoot_pct", FLOAT, "%", "largest overshoot", RUN),
    _c("peak_torque", FLOAT, "N·m", "largest |u|", RUN),
    _c(
        "diverged",
        BOOL,
        "",
        f"q or q̇ not finite, a joint > {JOINT_LIMIT_MARGIN:g} rad past its limits, or "
        "|μ_d − q| > π on a joint in the last target's e_ss window (ftaic.metrics."
        "divergence_reason)",
        RUN,
    ),
    _c(
        "diverged_reason",
        STRING,
        "",
        f"why: {', '.join(DIVERGENCE_REASONS[1:])} (the first that holds); empty if not diverged",
        RUN,
    ),
    _c(
        "status",
        STRING,
        "",
        "ok, or failed (the run raised: only the trial's columns)",
        OUTCOME,
        nullable=False,
    ),
    _c(
        "error",
        STRING,
        "",
        "a failed run's exception, `Type: message (file:line)`, ≤ 500 characters",
        OUTCOME,
    ),
    _c("fa_rate_step_test", FLOAT, "1", "per-step false-alarm rate, detector only", DETECTOR_ONLY),
    _c("fa_run_test", BOOL, "", "any alarm in the run, detector only", DETECTOR_ONLY),
    *_swept("fa_step_test", DETECTOR_ONLY),
    *_swept("fa_run_test", DETECTOR_ONLY),
    _c(
        "n_isolations",
        FLOAT,
        "",
        "isolation events at or after onset (`events` − `false_isolations`); the detection "
        "and the first isolation times are onset + `delay_s` and onset + `isolation_delay_s`",
        ISOLATIONS,
    ),
    _c(
        "multiple_isolations",
        BOOL,
        "",
        "the fault was isolated more than once (n_isolations > 1: a cascade of isolations, or "
        "a fault of several channels isolated one by one)",
        ISOLATIONS,
    ),
    _c(
        "fault_size_sigma",
        FLOAT,
        "σ",
        "the fault's size in σ of its channel (bias |b|/σ, noise added σ/σ, gain |g − 1|·|signal "
        "at onset|/σ, drift rate·duration/σ, freeze its excursion; null: a dropout or a camera "
        "freeze), docs/campaigns.md#detection-by-fault-size",
        FAULT_SIZE,
    ),
    _c(
        "delay_4sigma_s",
        FLOAT,
        "s",
        "detection delay from the first step the fault's deviation reaches 4σ (a step fault: "
        "its onset; a drift: when rate·t does); negative: detected before",
        FAULT_SIZE,
    ),
    _c("disturbances", FLOAT, "", "disturbances the rule reported in the run "
       "(docs/fdi.md#disturbances)", DISTURBANCES),
    _c(
        "disturbance_delay_s",
        FLOAT,
        "s",
        "from the block's onset to the first disturbance reported at or after it (null: no "
        "block, or none reported)",
        DISTURBANCES,
    ),
    _c(
        "block_isolations",
        FLOAT,
        "",
        "isolation events from the block's onset to 0.2 s after its end (blocked trials): the "
        "block reported as a sensor fault",
        DISTURBANCES,
    ),
    _c("fault_as_disturbance", BOOL, "", "a disturbance reported between the fault's onset "
       "and 0.2 s after its end (fault trials)", DISTURBANCES),
)
NAMES: tuple[str, ...] = tuple(c.name for c in COLUMNS)
_BY_NAME: dict[str, Column] = {c.name: c for c in COLUMNS}
assert len(_BY_NAME) == len(COLUMNS), "a column is declared twice"


def column(name: str) -> Column:
    """The declaration of one column (KeyError naming it if it is not declared)."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"{name!r} is not a column of the trials table") from None


def arrow_schema() -> pa.Schema:
    """The table as an Arrow schema (declared nullability; the parquet file written through
    pandas marks every field nullable)."""
    return pa.schema([pa.field(c.name, c.type, nullable=c.nullable) for c in COLUMNS])


_PANDAS = {INT: "int64", FLOAT: "float64", BOOL: "boolean"}


def pandas_dtype(col: Column) -> Any:
    """The pandas dtype a column has in the table."""
    if col.type == STRING:
        return pd.StringDtype(na_value=np.nan)  # as parquet reads it back
    return _PANDAS[col.type]


_TYPE_TEXT = {INT: "an integer", FLOAT: "a number", BOOL: "True or False", STRING: "a string"}


def _valid(col: Column, value: Any) -> bool:
    if isinstance(value, bool | np.bool_):
        return col.type == BOOL
    if col.type == INT:
        return isinstance(value, int | np.integer) and -(2**63) <= int(value) < 2**63
    if col.type == FLOAT:
        return isinstance(value, float | int | np.floating | np.integer)
    if col.type == STRING:
        return isinstance(value, str)
    return False


def _where(row: Mapping[str, Any]) -> str:
    return f"row of trial {row.get('trial')!r}, variant {row.get('variant')!r}"


def check_row(row: Mapping[str, Any]) -> None:
    """Refuse a row that does not match the declaration: an undeclared column, a required
    column left out or null, a value of the wrong type (the message names the column)."""
    for name in row:
        if name not in _BY_NAME:
            raise TrialsTableError(
                f"trials table, {_where(row)}: column {name!r} is not declared in "
                "ftaic.campaign.columns"
            )
    for col in COLUMNS:
        value = row.get(col.name)
        if value is None:
            if not col.nullable:
                what = "is missing" if col.name not in row else "is None"
                raise TrialsTableError(
                    f"trials table, {_where(row)}: required column {col.name!r} ({col.type}) {what}"
                )
        elif not _valid(col, value):
            raise TrialsTableError(
                f"trials table, {_where(row)}: column {col.name!r} ({col.type}) expects "
                f"{_TYPE_TEXT[col.type]}{' or None' if col.nullable else ''}, got "
                f"{type(value).__name__} {value!r}"
            )


_PYTHON = {INT: int, FLOAT: float, BOOL: bool, STRING: str}


def frame(rows: Iterable[Mapping[str, Any]]) -> pd.DataFrame:
    """Rows (dicts, as :mod:`ftaic.campaign.trial` builds them) as the declared table: every
    column in order with its dtype, null where a row leaves a nullable column out. Each row
    is checked first (:func:`check_row`)."""
    rows = list(rows)
    for row in rows:
        check_row(row)
    data = {}
    for col in COLUMNS:
        cast = _PYTHON[col.type]
        values = [row.get(col.name) for row in rows]
        data[col.name] = pd.Series(
            [None if v is None else cast(v) for v in values], dtype=pandas_dtype(col)
        )
    return pd.DataFrame(data)


def conform(df: pd.DataFrame, source: str = "trials table") -> pd.DataFrame:
    """A table read back (a part file, perhaps from an earlier version) in the declared order
    and dtypes; a nullable column it lacks is added, null. An undeclared column, a required
    column missing or null, or values a column's type cannot hold are a
    :class:`TrialsTableError` naming the column (and ``source``)."""
    extra = [str(c) for c in df.columns if c not in _BY_NAME]
    if extra:
        raise TrialsTableError(
            f"{source}: column {extra[0]!r} is not declared in ftaic.campaign.columns"
        )
    data = {}
    for col in COLUMNS:
        dtype = pandas_dtype(col)
        if col.name not in df.columns:
            if not col.nullable:
                raise TrialsTableError(f"{source}: required column {col.name!r} is missing")
            data[col.name] = pd.Series([None] * len(df), index=df.index, dtype=dtype)
            continue
        s = df[col.name]
        if not col.nullable and s.isna().any():
            raise TrialsTableError(f"{source}: required column {col.name!r} has nulls")
        try:
            data[col.name] = s.astype(dtype)
        except (TypeError, ValueError) as exc:
            raise TrialsTableError(
                f"{source}: column {col.name!r} ({col.type}) cannot hold its values ({exc})"
            ) from None
    return pd.DataFrame(data, index=df.index)
