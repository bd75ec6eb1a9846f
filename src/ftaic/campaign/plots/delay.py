"""``delay_distributions.png``: detection delay per fault kind and variant, detected trials
only (:func:`delay_table` → :func:`draw`)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from ftaic.campaign.plots.common import (
    display_label,
    fault_mask,
    no_data,
    numbers,
    ok_rows,
    truth,
    variant_colors,
)

#: fault kinds in the order of docs/conventions.md#faults-and-disturbances (x groups of the delay
#: figure)
FAULT_KINDS = ("freeze", "bias", "drift", "gain", "noise", "dropout")


def delay_table(df: pd.DataFrame) -> pd.DataFrame:
    """Detection delays of detected fault trials: ``variant``, ``fault_kind``, ``delay_s``,
    ``delay_ms`` (``ok`` rows with ``detected`` true and a finite delay)."""
    cols = ["variant", "fault_kind", "delay_s", "delay_ms"]
    ok = ok_rows(df)
    needed = {"healthy", "detected", "delay_s", "fault_kind", "variant"}
    if ok.empty or not needed <= set(ok.columns):
        return pd.DataFrame(columns=cols)
    delay = numbers(ok, "delay_s")
    keep = fault_mask(ok) & (truth(ok["detected"]) == 1.0) & np.isfinite(delay)
    out = pd.DataFrame(
        {
            "variant": ok["variant"].to_numpy()[keep].astype(str),
            "fault_kind": ok["fault_kind"].to_numpy()[keep].astype(str),
            "delay_s": delay[keep],
        }
    )
    out["delay_ms"] = 1e3 * out["delay_s"]
    return out.reset_index(drop=True)


def draw(df: pd.DataFrame, labels: Mapping[str, str] | None = None) -> Figure:
    """The figure (see :func:`ftaic.campaign.figures.delay_distributions`)."""
    table = delay_table(df)
    fig = Figure(
        figsize=(max(7.0, 1.6 * max(1, table["fault_kind"].nunique())), 4.5), layout="constrained"
    )
    ax = fig.subplots()
    if table.empty:
        no_data(ax, "no detected fault trials")
        ax.set_title("Detection delay")
        return fig
    present = set(table["fault_kind"])
    kinds = [k for k in FAULT_KINDS if k in present]
    kinds += sorted(present - set(kinds))
    palette = variant_colors(df)
    variants = [v for v in palette if v in set(table["variant"])]
    ms = table["delay_ms"].to_numpy(dtype=float)
    positive = ms[ms > 0]
    floor = 0.5 * float(positive.min()) if positive.size else 1.0
    ms = np.maximum(ms, floor)
    width = 0.8 / len(variants)
    rng = np.random.default_rng(0)  # jitter of the points only
    for j, v in enumerate(variants):
        c = palette[v]
        for g, k in enumerate(kinds):
            sel = (table["variant"] == v).to_numpy() & (table["fault_kind"] == k).to_numpy()
            y = ms[sel]
            if y.size == 0:
                continue
            x = g - 0.4 + width * (j + 0.5)
            ax.boxplot(
                [y],
                positions=[x],
                widths=0.8 * width,
                showfliers=False,
                patch_artist=True,
                boxprops={"facecolor": c, "alpha": 0.35, "edgecolor": c},
                medianprops={"color": c, "lw": 2},
                whiskerprops={"color": c},
                capprops={"color": c},
            )
            jitter = rng.uniform(-0.25, 0.25, y.size) * width
            ax.plot(x + jitter, y, ".", color=c, ms=3, alpha=0.6)
    counts = table.groupby("fault_kind").size()
    ax.set_xticks(range(len(kinds)), [f"{k}\n(n = {int(counts[k])})" for k in kinds])
    ax.set_xlim(-0.6, len(kinds) - 0.4)
    ax.set_yscale("log")
    ax.set_xlabel("fault kind (n: detected trials, all variants)")
    ax.set_ylabel("detection delay (ms)")
    ax.set_title("Detection delay after fault onset (detected trials only)")
    ax.grid(alpha=0.3, axis="y", which="both")
    handles = [
        Patch(facecolor=palette[v], alpha=0.5, label=display_label(v, labels)) for v in variants
    ]
    ax.legend(handles=handles, fontsize=8, loc="best")
    return fig
