"""``isolation_confusion.png``: per variant, the true faulty sensor against the isolated one over
fault trials (:func:`confusion_table` → :func:`draw`)."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from ftaic.campaign.plots.common import display_label, fault_mask, no_data, ok_rows, variant_order

#: the sensors a fault can hit (rows of the confusion matrix), and the isolation outcomes
SENSORS = ("encoder", "velocity", "camera")
ISOLATED = (*SENSORS, "none")


def confusion_table(df: pd.DataFrame) -> pd.DataFrame:
    """Isolation counts of fault trials: rows (``variant``, ``fault_sensor``) for every variant
    and every sensor of :data:`SENSORS`, columns :data:`ISOLATED` (a missing ``isolated_sensor``
    is ``"none"``); ``ok`` rows only, integer counts."""
    index = pd.MultiIndex.from_tuples([], names=["variant", "fault_sensor"])
    ok = ok_rows(df)
    needed = {"healthy", "fault_sensor", "variant"}
    if ok.empty or not needed <= set(ok.columns):
        return pd.DataFrame(columns=list(ISOLATED), index=index, dtype=int)
    faults = ok[fault_mask(ok)]
    iso_raw = (
        faults["isolated_sensor"].to_numpy()
        if "isolated_sensor" in faults.columns
        else np.full(len(faults), None)
    )
    isolated = np.array(["none" if pd.isna(s) else str(s) for s in iso_raw], dtype=object)
    true = np.array(["" if pd.isna(s) else str(s) for s in faults["fault_sensor"]], dtype=object)
    variants = faults["variant"].to_numpy().astype(str)
    tuples, counts = [], []
    present = set(variants)
    for v in variant_order(df):
        if v not in present:
            continue
        for s in SENSORS:
            sel = (variants == v) & (true == s)
            tuples.append((v, s))
            counts.append([int(np.count_nonzero(sel & (isolated == i))) for i in ISOLATED])
    if not tuples:
        return pd.DataFrame(columns=list(ISOLATED), index=index, dtype=int)
    return pd.DataFrame(
        counts,
        index=pd.MultiIndex.from_tuples(tuples, names=["variant", "fault_sensor"]),
        columns=list(ISOLATED),
    )


def draw(df: pd.DataFrame, labels: Mapping[str, str] | None = None) -> Figure:
    """The figure (see :func:`ftaic.campaign.figures.isolation_confusion`)."""
    table = confusion_table(df)
    variants = list(pd.unique(table.index.get_level_values("variant"))) if len(table) else []
    if not variants:
        fig = Figure(figsize=(5, 4), layout="constrained")
        ax = fig.subplots()
        no_data(ax, "no fault trials")
        ax.set_title("Isolation confusion")
        return fig
    ncols = min(3, len(variants))
    nrows = math.ceil(len(variants) / ncols)
    fig = Figure(figsize=(3.9 * ncols + 0.8, 3.4 * nrows), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False)
    image = None
    for i, v in enumerate(variants):
        ax = axes[i // ncols][i % ncols]
        counts = table.loc[v].reindex(index=list(SENSORS), columns=list(ISOLATED))
        m = counts.to_numpy(dtype=float)
        totals = m.sum(axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            frac = np.where(totals > 0, m / totals, np.nan)
        image = ax.imshow(frac, cmap="Blues", vmin=0.0, vmax=1.0, aspect="auto")
        for r in range(m.shape[0]):
            for col in range(m.shape[1]):
                dark = np.isfinite(frac[r, col]) and frac[r, col] > 0.6
                ax.text(
                    col,
                    r,
                    f"{int(m[r, col])}",
                    ha="center",
                    va="center",
                    fontsize=9,
                    color="w" if dark else "k",
                )
        ax.set_xticks(range(len(ISOLATED)), list(ISOLATED), fontsize=8)
        ax.set_yticks(
            range(len(SENSORS)),
            [f"{s}\n(n = {int(t)})" for s, t in zip(SENSORS, totals[:, 0], strict=True)],
            fontsize=8,
        )
        ax.set_xlabel("isolated sensor")
        ax.set_ylabel("faulty sensor")
        ax.set_title(display_label(str(v), labels), fontsize=10)
    for j in range(len(variants), nrows * ncols):
        axes[j // ncols][j % ncols].axis("off")
    if image is not None:
        fig.colorbar(image, ax=axes, shrink=0.8, label="fraction of the row")
    fig.suptitle("Isolation: faulty vs isolated sensor (fault trials)")
    return fig
