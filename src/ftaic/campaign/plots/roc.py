"""``detection_vs_false_alarm.png``: per-run detection vs false-alarm rate of each variant over
a sweep of the threshold factor ``c`` (:func:`roc_table` → :func:`draw`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from ftaic.campaign.plots.common import (
    display_label,
    fault_mask,
    healthy_mask,
    no_data,
    numbers,
    ok_rows,
    variant_colors,
    variant_order,
)
from ftaic.campaign.stats import roc_points

#: the threshold factors c of the detection vs false-alarm sweep (c = 1 is included exactly)
ROC_FACTORS = np.unique(np.concatenate([np.logspace(-1.0, 4.0, 201), [1.0]]))


def roc_table(df: pd.DataFrame, factors: Any = None) -> pd.DataFrame:
    r"""Per-run false-alarm and detection rates of each variant over threshold factors ``c``.

    Scaling the threshold by ``c`` raises an alarm in a run when its largest
    statistic/threshold ratio exceeds ``c``: the false-alarm rate at ``c`` is the fraction of
    healthy trials with ``max_ratio_pre > c``, the detection rate the fraction of fault trials
    with ``max_ratio_post > c`` (:func:`~ftaic.campaign.stats.roc_points`; NaN maxima count as
    no alarm, −inf means nothing was tested). ``c = 1`` is the operating point. ``factors``
    defaults to :data:`ROC_FACTORS` (0.1 … 1e4, log grid, 1 included); it is sorted.

    One row per (variant, c): ``variant``, ``c``, ``false_alarm``, ``detection``,
    ``n_healthy``, ``n_fault``. Variants with no finite-or-infinite ratio at all (no detector
    statistic recorded, e.g. a baseline without one) are skipped.
    """
    cols = ["variant", "c", "false_alarm", "detection", "n_healthy", "n_fault"]
    ok = ok_rows(df)
    c = np.sort(np.asarray(ROC_FACTORS if factors is None else factors, dtype=float).ravel())
    if ok.empty or "healthy" not in ok.columns or "variant" not in ok.columns:
        return pd.DataFrame(columns=cols)
    frames = []
    for v in variant_order(df):
        sub = ok[ok["variant"] == v]
        if sub.empty:
            continue
        h = numbers(sub, "max_ratio_pre")[healthy_mask(sub)]
        f = numbers(sub, "max_ratio_post")[fault_mask(sub)]
        if np.isnan(h).all() and np.isnan(f).all():
            continue
        far, dr = roc_points(h, f, c)
        frames.append(
            pd.DataFrame(
                {
                    "variant": v,
                    "c": c,
                    "false_alarm": far,
                    "detection": dr,
                    "n_healthy": h.size,
                    "n_fault": f.size,
                }
            )
        )
    if not frames:
        return pd.DataFrame(columns=cols)
    return pd.concat(frames, ignore_index=True)[cols]


def draw(df: pd.DataFrame, labels: Mapping[str, str] | None = None) -> Figure:
    """The figure (see :func:`ftaic.campaign.figures.detection_vs_false_alarm`)."""
    table = roc_table(df)
    fig = Figure(figsize=(6.5, 5.5), layout="constrained")
    ax = fig.subplots()
    if table.empty:
        no_data(ax, "no statistic/threshold ratios")
        ax.set_title("Detection vs false alarm")
        return fig
    palette = variant_colors(df)
    for v in pd.unique(table["variant"]):
        t = table[table["variant"] == v]
        c = palette[str(v)]
        n_h, n_f = int(t["n_healthy"].iloc[0]), int(t["n_fault"].iloc[0])
        name = f"{display_label(str(v), labels)} ({n_h} healthy, {n_f} fault runs)"
        ax.plot(t["false_alarm"], t["detection"], "-", color=c, lw=1.5, label=name)
        op = t[t["c"] == 1.0]
        if not op.empty:
            ax.plot(op["false_alarm"], op["detection"], "o", color=c, ms=7, mec="k", mew=0.8)
    ax.plot([], [], "o", color="w", mec="k", label="c = 1 (operating point)")
    ax.set_xlim(-0.02, 1.02)
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("false-alarm rate (fraction of healthy runs with max ratio > c)")
    ax.set_ylabel("detection rate (fraction of fault runs with post-onset max ratio > c)")
    ax.set_title("Detection vs false alarm, threshold × c, c ∈ [0.1, 10⁴]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    return fig
