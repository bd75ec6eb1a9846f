"""Figures of a Monte Carlo campaign report, from its trials table (one row per trial × variant).

Every figure has a small pure function behind it that turns the table into the numbers drawn
(a :class:`pandas.DataFrame`, tested on its own); the plotting functions only draw them:

* :func:`fa_vs_alpha_table` → :func:`false_alarm_vs_alpha` (``fa_vs_alpha.png``): empirical
  false-alarm rate of healthy trials against the Chebyshev level α, per step and per run;
* :func:`delay_table` → :func:`delay_distributions` (``delay_distributions.png``): detection
  delay per fault kind and variant;
* :func:`roc_table` → :func:`detection_vs_false_alarm` (``detection_vs_false_alarm.png``):
  per-run detection vs false-alarm rate over a sweep of the threshold factor ``c``;
* :func:`confusion_table` → :func:`isolation_confusion` (``isolation_confusion.png``): true
  faulty sensor vs isolated sensor.

:func:`write_all` writes all four. Rows whose ``status`` is not ``"ok"`` are ignored
everywhere; an empty selection gives a figure that says "no data". Variants keep the order of
their first appearance in the table; ``labels`` maps a variant name to its display label.
Figures are :class:`matplotlib.figure.Figure` objects saved without pyplot, so the caller's
matplotlib backend is left alone. Each family (its table and its drawing) is a module of
:mod:`ftaic.campaign.plots`; this module saves them. Column names come from the trials
table's declaration (:mod:`ftaic.campaign.columns`).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import pandas as pd
from matplotlib.figure import Figure

from ftaic.campaign.plots import confusion, delay, false_alarm, roc
from ftaic.campaign.plots.common import COLORS
from ftaic.campaign.plots.confusion import ISOLATED, SENSORS, confusion_table
from ftaic.campaign.plots.delay import FAULT_KINDS, delay_table
from ftaic.campaign.plots.false_alarm import fa_vs_alpha_table
from ftaic.campaign.plots.roc import ROC_FACTORS, roc_table
from ftaic.files import write_atomically

__all__ = [
    "COLORS",
    "DPI",
    "FAULT_KINDS",
    "FILES",
    "ISOLATED",
    "ROC_FACTORS",
    "SENSORS",
    "confusion_table",
    "delay_distributions",
    "delay_table",
    "detection_vs_false_alarm",
    "fa_vs_alpha_table",
    "false_alarm_vs_alpha",
    "isolation_confusion",
    "roc_table",
    "write_all",
]

DPI = 150
FILES = {
    "false_alarm_vs_alpha": "fa_vs_alpha.png",
    "delay_distributions": "delay_distributions.png",
    "detection_vs_false_alarm": "detection_vs_false_alarm.png",
    "isolation_confusion": "isolation_confusion.png",
}


def _save(fig: Figure, out_dir: Path | str, name: str) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / name
    write_atomically(path, lambda p: fig.savefig(p, dpi=DPI))
    return path


def false_alarm_vs_alpha(
    df: pd.DataFrame, out_dir: Path | str, labels: Mapping[str, str] | None = None
) -> Path:
    """False-alarm rate of healthy trials vs the Chebyshev level α (``fa_vs_alpha.png``).

    Left: per step (mean of the per-trial rates, trials weighted equally; see
    :func:`fa_vs_alpha_table`) with the Chebyshev bound rate = α; right: per run (fraction of
    healthy trials with any alarm) with Wilson 95 % intervals. Log-log; a zero rate cannot be
    drawn on a log axis: per step it is left out, per run its 95 % upper bound is drawn as ▼.
    """
    return _save(false_alarm.draw(df, labels), out_dir, FILES["false_alarm_vs_alpha"])


def delay_distributions(
    df: pd.DataFrame, out_dir: Path | str, labels: Mapping[str, str] | None = None
) -> Path:
    """Detection delay (ms, log axis) per fault kind and variant, detected trials only
    (``delay_distributions.png``): boxplots (median, quartiles, 1.5 IQR whiskers) over the
    points. A zero delay (alarm at the onset step) is drawn at the axis floor, half the smallest
    positive delay."""
    return _save(delay.draw(df, labels), out_dir, FILES["delay_distributions"])


def detection_vs_false_alarm(
    df: pd.DataFrame, out_dir: Path | str, labels: Mapping[str, str] | None = None
) -> Path:
    """Per-run detection rate vs false-alarm rate over the threshold factor c (0.1 … 1e4),
    one curve per variant, the operating point c = 1 as a dot
    (``detection_vs_false_alarm.png``); see :func:`roc_table`."""
    return _save(roc.draw(df, labels), out_dir, FILES["detection_vs_false_alarm"])


def isolation_confusion(
    df: pd.DataFrame, out_dir: Path | str, labels: Mapping[str, str] | None = None
) -> Path:
    """Per variant, true faulty sensor (rows) vs isolated sensor (columns, "none" when nothing
    was isolated) over fault trials (``isolation_confusion.png``): counts annotated, colour
    the row-normalised fraction; one small panel per variant. See :func:`confusion_table`."""
    return _save(confusion.draw(df, labels), out_dir, FILES["isolation_confusion"])


def write_all(
    df: pd.DataFrame, out_dir: Path | str, labels: Mapping[str, str] | None = None
) -> list[Path]:
    """All four campaign figures into ``out_dir``; returns their paths."""
    return [
        false_alarm_vs_alpha(df, out_dir, labels=labels),
        delay_distributions(df, out_dir, labels=labels),
        detection_vs_false_alarm(df, out_dir, labels=labels),
        isolation_confusion(df, out_dir, labels=labels),
    ]
