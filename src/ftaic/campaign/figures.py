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
matplotlib backend is left alone.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from ftaic.campaign.stats import roc_points, wilson_interval

COLORS = (
    "tab:blue",
    "tab:orange",
    "tab:green",
    "tab:red",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:gray",
    "tab:olive",
    "tab:cyan",
)
DPI = 150
#: the sensors a fault can hit (rows of the confusion matrix), and the isolation outcomes
SENSORS = ("encoder", "velocity", "camera")
ISOLATED = (*SENSORS, "none")
#: fault kinds in the order of docs/conventions.md#faults-and-disturbances (x groups of the delay
#: figure)
FAULT_KINDS = ("freeze", "bias", "drift", "gain", "noise", "dropout")
#: the threshold factors c of the detection vs false-alarm sweep (c = 1 is included exactly)
ROC_FACTORS = np.unique(np.concatenate([np.logspace(-1.0, 4.0, 201), [1.0]]))

FILES = {
    "false_alarm_vs_alpha": "fa_vs_alpha.png",
    "delay_distributions": "delay_distributions.png",
    "detection_vs_false_alarm": "detection_vs_false_alarm.png",
    "isolation_confusion": "isolation_confusion.png",
}

_ALPHA_COLUMN = re.compile(r"^fa_step_a(.+)$")


# --------------------------------------------------------------------------- table helpers


def _ok(df: pd.DataFrame) -> pd.DataFrame:
    """The rows of successful runs (all rows when the table has no ``status`` column)."""
    if "status" not in df.columns:
        return df
    return df[df["status"] == "ok"]


def _truth(values: Any) -> np.ndarray:
    """A column of True/False/None/NaN (any dtype) as floats 1.0/0.0/NaN."""
    return np.array([math.nan if pd.isna(v) else float(bool(v)) for v in values], dtype=float)


def _numbers(df: pd.DataFrame, column: str) -> np.ndarray:
    """A numeric column as floats (None → NaN); all NaN when the column is absent."""
    if column not in df.columns:
        return np.full(len(df), math.nan)
    return pd.to_numeric(df[column], errors="coerce").to_numpy(dtype=float)


def _healthy_mask(df: pd.DataFrame) -> np.ndarray:
    return _truth(df["healthy"]) == 1.0


def _fault_mask(df: pd.DataFrame) -> np.ndarray:
    return _truth(df["healthy"]) == 0.0


def _variants(df: pd.DataFrame) -> list[str]:
    """Variant names in the order of first appearance."""
    return [str(v) for v in pd.unique(df["variant"])] if "variant" in df.columns else []


def _label(variant: str, labels: Mapping[str, str] | None) -> str:
    return str(labels.get(variant, variant)) if labels else variant


def _alpha_keys(df: pd.DataFrame) -> list[tuple[float, str]]:
    """``(α, key)`` of the ``fa_step_a<key>`` columns, by increasing α."""
    keys = []
    for col in df.columns:
        m = _ALPHA_COLUMN.match(str(col))
        if m is None:
            continue
        try:
            keys.append((float(m.group(1)), m.group(1)))
        except ValueError:
            continue
    return sorted(keys)


def _has_values(df: pd.DataFrame, columns: list[str]) -> bool:
    return any(np.isfinite(_numbers(df, c)).any() for c in columns)


def fa_vs_alpha_table(df: pd.DataFrame, confidence: float = 0.95) -> pd.DataFrame:
    r"""Empirical false-alarm rates of healthy trials at each α of the plain Chebyshev threshold.

    One row per (Chebyshev variant, α), variants in order of appearance, α increasing. A
    variant's source (``mode``) is its test-mode columns (``fa_step_test_a<α>``,
    ``fa_run_test_a<α>``: detector alone, no isolation or recovery acting on the loop) when it
    has them; a variant without them is skipped (UKF, static thresholds) unless no variant of
    the table has test-mode columns, in which case the closed-loop ``fa_step_a<α>`` are used
    (``mode = "closed_loop"``). Only ``ok`` rows of healthy trials count.

    * ``rate_step``: the per-step rate, pooled as the mean of the per-trial rates, every trial
      weighted equally (not by its number of tested steps; in a campaign the healthy runs have
      equal length, so the two nearly agree); ``n_step`` trials with a finite rate.
    * ``k_run`` of ``n_run`` healthy trials had any alarm (test mode: ``fa_run_test_a<α>``;
      closed loop: ``fa_step_a<α> > 0``); ``rate_run = k_run/n_run`` and its Wilson interval
      ``run_low``, ``run_high``.
    """
    cols = [
        "variant",
        "mode",
        "alpha",
        "n_step",
        "rate_step",
        "k_run",
        "n_run",
        "rate_run",
        "run_low",
        "run_high",
    ]
    ok = _ok(df)
    if ok.empty or "healthy" not in ok.columns or "variant" not in ok.columns:
        return pd.DataFrame(columns=cols)
    healthy = ok[_healthy_mask(ok)]
    keys = _alpha_keys(df)
    any_test = _has_values(healthy, [f"fa_step_test_a{k}" for _, k in keys])
    rows: list[dict[str, Any]] = []
    for v in _variants(df):
        sub = healthy[healthy["variant"] == v]
        if sub.empty:
            continue
        test_cols = [f"fa_step_test_a{k}" for _, k in keys]
        if _has_values(sub, test_cols):
            mode = "test"
        elif not any_test and _has_values(sub, [f"fa_step_a{k}" for _, k in keys]):
            mode = "closed_loop"
        else:
            continue
        for alpha, key in keys:
            if mode == "test":
                step = _numbers(sub, f"fa_step_test_a{key}")
                col = f"fa_run_test_a{key}"
                run = _truth(sub[col]) if col in sub.columns else np.full(len(sub), math.nan)
            else:
                step = _numbers(sub, f"fa_step_a{key}")
                run = np.where(np.isnan(step), math.nan, (step > 0).astype(float))
            step = step[np.isfinite(step)]
            run = run[~np.isnan(run)]
            k, n = int(np.count_nonzero(run)), int(run.size)
            low, high = wilson_interval(k, n, confidence)
            rows.append(
                {
                    "variant": v,
                    "mode": mode,
                    "alpha": alpha,
                    "n_step": int(step.size),
                    "rate_step": float(np.mean(step)) if step.size else math.nan,
                    "k_run": k,
                    "n_run": n,
                    "rate_run": k / n if n else math.nan,
                    "run_low": low,
                    "run_high": high,
                }
            )
    return pd.DataFrame(rows, columns=cols)


def delay_table(df: pd.DataFrame) -> pd.DataFrame:
    """Detection delays of detected fault trials: ``variant``, ``fault_kind``, ``delay_s``,
    ``delay_ms`` (``ok`` rows with ``detected`` true and a finite delay)."""
    cols = ["variant", "fault_kind", "delay_s", "delay_ms"]
    ok = _ok(df)
    needed = {"healthy", "detected", "delay_s", "fault_kind", "variant"}
    if ok.empty or not needed <= set(ok.columns):
        return pd.DataFrame(columns=cols)
    delay = _numbers(ok, "delay_s")
    keep = _fault_mask(ok) & (_truth(ok["detected"]) == 1.0) & np.isfinite(delay)
    out = pd.DataFrame(
        {
            "variant": ok["variant"].to_numpy()[keep].astype(str),
            "fault_kind": ok["fault_kind"].to_numpy()[keep].astype(str),
            "delay_s": delay[keep],
        }
    )
    out["delay_ms"] = 1e3 * out["delay_s"]
    return out.reset_index(drop=True)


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
    ok = _ok(df)
    c = np.sort(np.asarray(ROC_FACTORS if factors is None else factors, dtype=float).ravel())
    if ok.empty or "healthy" not in ok.columns or "variant" not in ok.columns:
        return pd.DataFrame(columns=cols)
    frames = []
    for v in _variants(df):
        sub = ok[ok["variant"] == v]
        if sub.empty:
            continue
        h = _numbers(sub, "max_ratio_pre")[_healthy_mask(sub)]
        f = _numbers(sub, "max_ratio_post")[_fault_mask(sub)]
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


def confusion_table(df: pd.DataFrame) -> pd.DataFrame:
    """Isolation counts of fault trials: rows (``variant``, ``fault_sensor``) for every variant
    and every sensor of :data:`SENSORS`, columns :data:`ISOLATED` (a missing ``isolated_sensor``
    is ``"none"``); ``ok`` rows only, integer counts."""
    index = pd.MultiIndex.from_tuples([], names=["variant", "fault_sensor"])
    ok = _ok(df)
    needed = {"healthy", "fault_sensor", "variant"}
    if ok.empty or not needed <= set(ok.columns):
        return pd.DataFrame(columns=list(ISOLATED), index=index, dtype=int)
    faults = ok[_fault_mask(ok)]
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
    for v in _variants(df):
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


# --------------------------------------------------------------------------- drawing helpers


def _save(fig: Figure, out_dir: Path | str, name: str) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / name
    fig.savefig(path, dpi=DPI)
    return path


def _no_data(ax: Axes, what: str) -> None:
    ax.text(
        0.5,
        0.5,
        f"no data\n({what})",
        ha="center",
        va="center",
        transform=ax.transAxes,
        fontsize=11,
        color="0.4",
    )
    ax.set_xticks([])
    ax.set_yticks([])


def _palette(df: pd.DataFrame) -> dict[str, str]:
    """One colour per variant (order of first appearance), the same in every figure."""
    return {v: COLORS[i % len(COLORS)] for i, v in enumerate(_variants(df))}


# --------------------------------------------------------------------------- figures


def false_alarm_vs_alpha(
    df: pd.DataFrame, out_dir: Path | str, labels: Mapping[str, str] | None = None
) -> Path:
    """False-alarm rate of healthy trials vs the Chebyshev level α (``fa_vs_alpha.png``).

    Left: per step (mean of the per-trial rates, trials weighted equally; see
    :func:`fa_vs_alpha_table`) with the Chebyshev bound rate = α; right: per run (fraction of
    healthy trials with any alarm) with Wilson 95 % intervals. Log-log; a zero rate cannot be
    drawn on a log axis: per step it is left out, per run its 95 % upper bound is drawn as ▼.
    """
    table = fa_vs_alpha_table(df)
    fig = Figure(figsize=(11, 4.5), layout="constrained")
    axes = fig.subplots(1, 2)
    ax_step, ax_run = axes
    if table.empty:
        for ax in axes:
            _no_data(ax, "no healthy trials of a Chebyshev variant")
        fig.suptitle("False-alarm rate vs α (healthy trials)")
        return _save(fig, out_dir, FILES["false_alarm_vs_alpha"])
    alphas = np.sort(table["alpha"].unique())
    ax_step.loglog(alphas, alphas, color="k", ls="--", lw=1.2, label="Chebyshev bound α")
    zero_step = False
    palette = _palette(df)
    for v in pd.unique(table["variant"]):
        t = table[table["variant"] == v]
        c = palette[str(v)]
        mode = "test mode" if t["mode"].iloc[0] == "test" else "closed loop"
        name = f"{_label(str(v), labels)} ({mode})"
        a = t["alpha"].to_numpy(dtype=float)
        rate = t["rate_step"].to_numpy(dtype=float)
        zero_step |= bool(np.any(rate == 0))
        ax_step.plot(a, np.where(rate > 0, rate, np.nan), "o-", color=c, lw=1.4, ms=4, label=name)
        r = t["rate_run"].to_numpy(dtype=float)
        lo = t["run_low"].to_numpy(dtype=float)
        hi = t["run_high"].to_numpy(dtype=float)
        pos = r > 0
        n_run = int(t["n_run"].max())
        ax_run.errorbar(
            a[pos],
            r[pos],
            yerr=np.vstack([r[pos] - lo[pos], hi[pos] - r[pos]]),
            fmt="o-",
            color=c,
            lw=1.4,
            ms=4,
            capsize=3,
            label=f"{name}, n = {n_run}",
        )
        zero = r == 0
        if zero.any():
            ax_run.plot(a[zero], hi[zero], "v", color=c, ms=6, ls="none")
    ax_step.set_xlabel("Chebyshev level α (threshold $n_r/α$)")
    ax_step.set_ylabel("false alarms per tested step")
    ax_step.set_title("per step (mean of per-trial rates)")
    if zero_step:
        ax_step.text(
            0.98,
            0.02,
            "rate 0 not drawn (log axis)",
            transform=ax_step.transAxes,
            ha="right",
            va="bottom",
            fontsize=8,
            color="0.4",
        )
    ax_run.set_xscale("log")
    ax_run.set_yscale("log")
    ax_run.set_xlabel("Chebyshev level α (threshold $n_r/α$)")
    ax_run.set_ylabel("fraction of healthy runs with an alarm")
    ax_run.set_title("per run (Wilson 95 %; ▼ = upper bound of a zero rate)")
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8, loc="best")
    fig.suptitle("False-alarm rate vs α (healthy trials)")
    return _save(fig, out_dir, FILES["false_alarm_vs_alpha"])


def delay_distributions(
    df: pd.DataFrame, out_dir: Path | str, labels: Mapping[str, str] | None = None
) -> Path:
    """Detection delay (ms, log axis) per fault kind and variant, detected trials only
    (``delay_distributions.png``): boxplots (median, quartiles, 1.5 IQR whiskers) over the
    points. A zero delay (alarm at the onset step) is drawn at the axis floor, half the smallest
    positive delay."""
    table = delay_table(df)
    fig = Figure(
        figsize=(max(7.0, 1.6 * max(1, table["fault_kind"].nunique())), 4.5), layout="constrained"
    )
    ax = fig.subplots()
    if table.empty:
        _no_data(ax, "no detected fault trials")
        ax.set_title("Detection delay")
        return _save(fig, out_dir, FILES["delay_distributions"])
    present = set(table["fault_kind"])
    kinds = [k for k in FAULT_KINDS if k in present]
    kinds += sorted(present - set(kinds))
    palette = _palette(df)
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
    handles = [Patch(facecolor=palette[v], alpha=0.5, label=_label(v, labels)) for v in variants]
    ax.legend(handles=handles, fontsize=8, loc="best")
    return _save(fig, out_dir, FILES["delay_distributions"])


def detection_vs_false_alarm(
    df: pd.DataFrame, out_dir: Path | str, labels: Mapping[str, str] | None = None
) -> Path:
    """Per-run detection rate vs false-alarm rate over the threshold factor c (0.1 … 1e4),
    one curve per variant, the operating point c = 1 as a dot
    (``detection_vs_false_alarm.png``); see :func:`roc_table`."""
    table = roc_table(df)
    fig = Figure(figsize=(6.5, 5.5), layout="constrained")
    ax = fig.subplots()
    if table.empty:
        _no_data(ax, "no statistic/threshold ratios")
        ax.set_title("Detection vs false alarm")
        return _save(fig, out_dir, FILES["detection_vs_false_alarm"])
    palette = _palette(df)
    for v in pd.unique(table["variant"]):
        t = table[table["variant"] == v]
        c = palette[str(v)]
        n_h, n_f = int(t["n_healthy"].iloc[0]), int(t["n_fault"].iloc[0])
        name = f"{_label(str(v), labels)} ({n_h} healthy, {n_f} fault runs)"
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
    return _save(fig, out_dir, FILES["detection_vs_false_alarm"])


def isolation_confusion(
    df: pd.DataFrame, out_dir: Path | str, labels: Mapping[str, str] | None = None
) -> Path:
    """Per variant, true faulty sensor (rows) vs isolated sensor (columns, "none" when nothing
    was isolated) over fault trials (``isolation_confusion.png``): counts annotated, colour
    the row-normalised fraction; one small panel per variant. See :func:`confusion_table`."""
    table = confusion_table(df)
    variants = list(pd.unique(table.index.get_level_values("variant"))) if len(table) else []
    if not variants:
        fig = Figure(figsize=(5, 4), layout="constrained")
        ax = fig.subplots()
        _no_data(ax, "no fault trials")
        ax.set_title("Isolation confusion")
        return _save(fig, out_dir, FILES["isolation_confusion"])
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
        ax.set_title(_label(str(v), labels), fontsize=10)
    for j in range(len(variants), nrows * ncols):
        axes[j // ncols][j % ncols].axis("off")
    if image is not None:
        fig.colorbar(image, ax=axes, shrink=0.8, label="fraction of the row")
    fig.suptitle("Isolation: faulty vs isolated sensor (fault trials)")
    return _save(fig, out_dir, FILES["isolation_confusion"])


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
