"""``fa_vs_alpha.png``: the empirical false-alarm rate of healthy trials against the Chebyshev
level α, per step and per run (:func:`fa_vs_alpha_table` → :func:`draw`)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from ftaic.campaign.columns import alpha_column, sweep_columns
from ftaic.campaign.plots.common import (
    display_label,
    has_values,
    healthy_mask,
    no_data,
    numbers,
    ok_rows,
    truth,
    variant_colors,
    variant_order,
)
from ftaic.campaign.stats import wilson_interval

COLUMNS = [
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
TITLE = "False-alarm rate vs α (healthy trials)"


def table_alphas(df: pd.DataFrame) -> list[float]:
    """The α' of the table's closed-loop columns ``fa_step_a<α'>`` (of the declared sweep),
    increasing."""
    return sorted(a for a, col in sweep_columns("fa_step") if col in df.columns)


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
    ok = ok_rows(df)
    if ok.empty or "healthy" not in ok.columns or "variant" not in ok.columns:
        return pd.DataFrame(columns=COLUMNS)
    healthy = ok[healthy_mask(ok)]
    alphas = table_alphas(df)
    test_cols = [alpha_column("fa_step_test", a) for a in alphas]
    any_test = has_values(healthy, test_cols)
    rows: list[dict[str, Any]] = []
    for v in variant_order(df):
        sub = healthy[healthy["variant"] == v]
        if sub.empty:
            continue
        if has_values(sub, test_cols):
            mode = "test"
        elif not any_test and has_values(sub, [alpha_column("fa_step", a) for a in alphas]):
            mode = "closed_loop"
        else:
            continue
        rows += [_rates(sub, v, mode, alpha, confidence) for alpha in alphas]
    return pd.DataFrame(rows, columns=COLUMNS)


def _rates(sub: pd.DataFrame, v: str, mode: str, alpha: float, confidence: float) -> dict:
    """One row of :func:`fa_vs_alpha_table`: variant ``v``'s healthy trials ``sub`` at α."""
    if mode == "test":
        step = numbers(sub, alpha_column("fa_step_test", alpha))
        col = alpha_column("fa_run_test", alpha)
        run = truth(sub[col]) if col in sub.columns else np.full(len(sub), math.nan)
    else:
        step = numbers(sub, alpha_column("fa_step", alpha))
        run = np.where(np.isnan(step), math.nan, (step > 0).astype(float))
    step = step[np.isfinite(step)]
    run = run[~np.isnan(run)]
    k, n = int(np.count_nonzero(run)), int(run.size)
    low, high = wilson_interval(k, n, confidence)
    return {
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


def draw(df: pd.DataFrame, labels: Mapping[str, str] | None = None) -> Figure:
    """The figure (see :func:`ftaic.campaign.figures.false_alarm_vs_alpha`)."""
    table = fa_vs_alpha_table(df)
    fig = Figure(figsize=(11, 4.5), layout="constrained")
    axes = fig.subplots(1, 2)
    ax_step, ax_run = axes
    if table.empty:
        for ax in axes:
            no_data(ax, "no healthy trials of a Chebyshev variant")
        fig.suptitle(TITLE)
        return fig
    alphas = np.sort(table["alpha"].unique())
    ax_step.loglog(alphas, alphas, color="k", ls="--", lw=1.2, label="Chebyshev bound α")
    zero_step = False
    palette = variant_colors(df)
    for v in pd.unique(table["variant"]):
        t = table[table["variant"] == v]
        mode = "test mode" if t["mode"].iloc[0] == "test" else "closed loop"
        name = f"{display_label(str(v), labels)} ({mode})"
        zero_step |= _draw_variant(ax_step, ax_run, t, palette[str(v)], name)
    _decorate_step(ax_step, zero_step)
    _decorate_run(ax_run)
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8, loc="best")
    fig.suptitle(TITLE)
    return fig


def _draw_variant(ax_step: Axes, ax_run: Axes, t: pd.DataFrame, c: str, name: str) -> bool:
    """One variant's per-step and per-run curves; whether a per-step rate was 0 (not drawn)."""
    a = t["alpha"].to_numpy(dtype=float)
    rate = t["rate_step"].to_numpy(dtype=float)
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
    return bool(np.any(rate == 0))


def _decorate_step(ax: Axes, zero_step: bool) -> None:
    ax.set_xlabel("Chebyshev level α (threshold $n_r/α$)")
    ax.set_ylabel("false alarms per tested step")
    ax.set_title("per step (mean of per-trial rates)")
    if zero_step:
        ax.text(
            0.98,
            0.02,
            "rate 0 not drawn (log axis)",
            transform=ax.transAxes,
            ha="right",
            va="bottom",
            fontsize=8,
            color="0.4",
        )


def _decorate_run(ax: Axes) -> None:
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("Chebyshev level α (threshold $n_r/α$)")
    ax.set_ylabel("fraction of healthy runs with an alarm")
    ax.set_title("per run (Wilson 95 %; ▼ = upper bound of a zero rate)")
