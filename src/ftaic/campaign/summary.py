"""A campaign's statistics: ``summary.csv`` (per variant and fault kind, 95 % intervals) and
``report.md`` (the tables a reviewer asks for).

Intervals: Wilson for rates (:func:`ftaic.campaign.stats.wilson_interval`), percentile
bootstrap for medians (2000 resamples, seed 0). Rates count trials; per-step false-alarm
rates are the mean of the per-trial rates over the healthy trials (each trial weighs the
same). A failed trial is counted in ``failed`` and left out of every other column.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ftaic.campaign.columns import alpha_column, sweep_columns
from ftaic.campaign.spec import Campaign
from ftaic.campaign.stats import bootstrap_median_interval, rate_summary
from ftaic.files import write_atomically, write_text_atomically

KINDS = ("all", "freeze", "bias", "drift", "gain", "noise", "dropout")


def _rate(flags: pd.Series) -> dict[str, Any]:
    return dict(rate_summary(flags.dropna().astype(bool).tolist()))


def count_true(part: pd.DataFrame, col: str) -> int:
    """The rows where a flag column is true (null, or a table without it: false)."""
    if col not in part or not len(part):
        return 0
    return int(part[col].fillna(False).astype(bool).sum())


def _median(values: pd.Series) -> tuple[float, float, float]:
    v = pd.to_numeric(values, errors="coerce").to_numpy(dtype=float)
    return bootstrap_median_interval(v)


def summarize(df: pd.DataFrame, campaign: Campaign) -> pd.DataFrame:
    """One row per (variant, fault kind), the kinds of :data:`KINDS` plus ``healthy``."""
    rows = []
    for v in campaign.variants:
        d = df[df["variant"] == v.name]
        ok = d[d["status"] == "ok"]
        healthy = ok[ok["healthy"]]
        for kind in ("healthy", "healthy_unblocked") + KINDS:
            if kind == "healthy":
                part = healthy
            elif kind == "healthy_unblocked":  # no block disturbance (a collision) in the run
                part = healthy[~healthy["blocked"].astype(bool)]
            elif kind == "all":
                part = ok[~ok["healthy"]]
            else:
                part = ok[(~ok["healthy"]) & (ok["fault_kind"] == kind)]
            failed = (
                d[(d["status"] != "ok") & (d["fault_kind"] == kind)]
                if kind != "all"
                else d[(d["status"] != "ok") & (~d["healthy"].astype(bool))]
            )
            row: dict[str, Any] = {
                "variant": v.name,
                "fault_kind": kind,
                "trials": int(len(part)),
                "failed": int(len(failed)),
            }
            if kind.startswith("healthy"):
                fa = _rate(part["fa_run"]) if "fa_run" in part else {}
                row.update({f"fa_run_{k}": fa.get(k) for k in ("k", "n", "rate", "low", "high")})
                row["fa_step_rate"] = float(part["fa_rate_step"].mean()) if len(part) else np.nan
                for _, col in sweep_columns("fa_step_test"):
                    if col in part and part[col].notna().any():
                        row[col] = float(part[col].mean())
                if "fa_run_test" in part and part["fa_run_test"].notna().any():
                    fr = _rate(part["fa_run_test"])
                    row.update({f"fa_run_test_{k}": fr[k] for k in ("rate", "low", "high")})
            else:
                det = _rate(part["detected"]) if len(part) else {}
                row.update({f"detected_{k}": det.get(k) for k in ("k", "n", "rate", "low", "high")})
                detected = part[part["detected"].fillna(False).astype(bool)]
                for col in ("delay_s", "delay_obs_s"):
                    m, lo, hi = _median(detected[col])
                    row.update({f"{col}_median": m, f"{col}_low": lo, f"{col}_high": hi})
                iso = _rate(detected["isolation_correct"].fillna(False)) if len(detected) else {}
                row.update(
                    {f"isolation_{k}": iso.get(k) for k in ("k", "n", "rate", "low", "high")}
                )
                for col in ("e_ss", "e_ss_belief", "rmse_belief_post"):
                    m, lo, hi = _median(part[col])
                    row.update({f"{col}_median": m, f"{col}_low": lo, f"{col}_high": hi})
                row["diverged"] = int(part["diverged"].sum()) if len(part) else 0
                row["multiple_isolations"] = count_true(part, "multiple_isolations")
            rows.append(row)
    return pd.DataFrame(rows)


def _fmt_rate(r: pd.Series, prefix: str) -> str:
    rate = r.get(f"{prefix}_rate")
    if rate is None or pd.isna(rate):
        return "–"
    return f"{100 * rate:.1f} % [{100 * r[f'{prefix}_low']:.1f}, {100 * r[f'{prefix}_high']:.1f}]"


def _fmt_median(r: pd.Series, col: str, scale: float = 1.0, unit: str = "") -> str:
    m = r.get(f"{col}_median")
    if m is None or pd.isna(m):
        return "–"
    lo, hi = r[f"{col}_low"], r[f"{col}_high"]
    return f"{scale * m:.3g} [{scale * lo:.3g}, {scale * hi:.3g}]{unit}"


def dominance(
    summary: pd.DataFrame, campaign: Campaign, baseline: str, healthy: str = "healthy"
) -> list[str]:
    """Which variants detect more faults than ``baseline`` at an equal or lower per-run
    false-alarm rate on the ``healthy`` trials (the acceptance test of issue #5), in words."""
    s = summary.set_index(["variant", "fault_kind"])
    if (baseline, "all") not in s.index:
        return []
    b_det, b_fa = (
        s.loc[(baseline, "all"), "detected_rate"],
        s.loc[(baseline, healthy), "fa_run_rate"],
    )
    lines = []
    for v in campaign.variants:
        if v.name == baseline or (v.name, "all") not in s.index:
            continue
        det, fa = s.loc[(v.name, "all"), "detected_rate"], s.loc[(v.name, healthy), "fa_run_rate"]
        verdict = "dominates" if (det > b_det and fa <= b_fa) else "does not dominate"
        lines.append(
            f"- `{v.name}` {verdict} `{baseline}`: detection {100 * det:.1f} % vs "
            f"{100 * b_det:.1f} %, per-run false alarms {100 * fa:.1f} % vs {100 * b_fa:.1f} %"
        )
    return lines


ROC_FACTORS = np.concatenate([np.geomspace(0.1, 1e4, 201), [1.0]])


def matched_detection(df: pd.DataFrame, variant: str, fa_target: float) -> tuple[float, float]:
    """(c, detection rate) at the smallest threshold factor c whose per-run false-alarm rate
    on healthy trials is ≤ ``fa_target``: a post-hoc sweep of the run's largest
    statistic/threshold ratios (exact for the first alarm; later isolations and recoveries
    happened at c = 1)."""
    from ftaic.campaign.stats import roc_points

    ok = df[(df["variant"] == variant) & (df["status"] == "ok")]
    healthy = ok[ok["healthy"].astype(bool)]["max_ratio_pre"].to_numpy(float)
    fault = ok[~ok["healthy"].astype(bool)]["max_ratio_post"].to_numpy(float)
    grid = np.unique(ROC_FACTORS)
    fa, det = roc_points(healthy, fault, grid)
    good = np.flatnonzero(fa <= fa_target + 1e-12)
    if good.size == 0:
        return float("nan"), float("nan")
    j = good[0]
    return float(grid[j]), float(det[j])


def matched_table(df: pd.DataFrame, campaign: Campaign, baseline: str) -> list[str]:
    """Markdown rows: every variant's detection at the baseline's per-run false-alarm rate."""
    from ftaic.campaign.stats import roc_points

    ok = df[(df["variant"] == baseline) & (df["status"] == "ok")]
    fa_b, det_b = roc_points(
        ok[ok["healthy"].astype(bool)]["max_ratio_pre"].to_numpy(float),
        ok[~ok["healthy"].astype(bool)]["max_ratio_post"].to_numpy(float),
        np.array([1.0]),
    )
    lines = [
        f"Threshold of every variant scaled by the smallest factor c that brings its per-run "
        f"false-alarm rate on healthy trials to ≤ the baseline's ({100 * fa_b[0]:.1f} %); "
        f"detection = any alarm after onset (baseline at c = 1: {100 * det_b[0]:.1f} %).",
        "",
        "| variant | c | per-run false alarms ≤ | detection at c |",
        "|---|---|---|---|",
    ]
    for v in campaign.variants:
        c, det = matched_detection(df, v.name, float(fa_b[0]))
        txt = "–" if np.isnan(c) else f"{c:.3g}"
        det_txt = "–" if np.isnan(det) else f"{100 * det:.1f} %"
        lines.append(f"| {v.title} | {txt} | {100 * fa_b[0]:.1f} % | {det_txt} |")
    return lines


#: the per-step detector-only rates report.md shows, α'
REPORT_ALPHAS = (0.01, 0.05, 0.1)
#: the figures report.md embeds: (alt text, file in figures/)
REPORT_FIGURES = (
    ("false alarms vs alpha", "fa_vs_alpha.png"),
    ("delays", "delay_distributions.png"),
    ("detection vs false alarm", "detection_vs_false_alarm.png"),
    ("isolation", "isolation_confusion.png"),
)


def report(df: pd.DataFrame, summary: pd.DataFrame, campaign: Campaign, meta: dict) -> str:
    """``report.md``: the campaign, then the tables."""
    s = summary.set_index(["variant", "fault_kind"])
    labels = {v.name: v.title for v in campaign.variants}
    lines = _report_head(df, campaign, meta)
    lines += _false_alarm_section(s, campaign, labels)
    lines += _detection_section(s, campaign, labels)
    lines += _isolation_section(s, campaign, labels)
    lines += _baseline_section(df, summary, campaign)
    lines += ["", "## Figures", ""]
    lines += [f"![{alt}](figures/{name})" for alt, name in REPORT_FIGURES]
    lines += [""]
    return "\n".join(lines)


def _report_head(df: pd.DataFrame, campaign: Campaign, meta: dict) -> list[str]:
    """The title, what ran (trials, variants, failures, seed) and ``meta``."""
    ok = df[df["status"] == "ok"]
    n_trials = int(df["trial"].nunique())
    lines = [
        f"# Campaign `{campaign.name}`",
        "",
        campaign.description,
        "",
        f"- trials: {n_trials} ({int(ok[ok['healthy']]['trial'].nunique())} healthy), "
        f"variants: {len(campaign.variants)}, runs: {len(df)}, failed: "
        f"{int((df['status'] != 'ok').sum())}",
        f"- seed {campaign.seed}; every variant runs each trial on the same noise, goals and "
        "fault (paired)",
    ]
    lines += [f"- {k}: {v}" for k, v in meta.items()]
    lines += [
        "",
        "Intervals are 95 %: Wilson for rates, percentile bootstrap for medians. Fault trials "
        "count as detected when an alarm fires between onset and 0.2 s after the fault ends.",
    ]
    return lines


def _false_alarm_section(s: pd.DataFrame, campaign: Campaign, labels: dict) -> list[str]:
    """False alarms on healthy trials: closed loop and detector only, per run and per step."""
    lines = [
        "",
        "## False alarms on healthy trials (α = 0.05)",
        "",
        "Closed loop: the detector with isolation and recovery acting on the loop. Detector "
        "only: the same trials again in test mode (no isolation, no recovery), which is what the "
        "Chebyshev bound Pr[d² ≥ n_r/α] ≤ α is about.",
        "",
        "| variant | per-run, closed loop | per-run, runs without a block | per-step, closed "
        "loop | per-run, detector only | per-step detector only at α = 0.01 / 0.05 / 0.1 |",
        "|---|---|---|---|---|---|",
    ]
    for v in campaign.variants:
        r = s.loc[(v.name, "healthy")]
        r_free = s.loc[(v.name, "healthy_unblocked")]
        test = [r.get(alpha_column("fa_step_test", a)) for a in REPORT_ALPHAS]
        test_txt = (
            " / ".join(f"{x:.2e}" for x in test)
            if all(x is not None and not pd.isna(x) for x in test)
            else "–"
        )
        lines.append(
            f"| {labels[v.name]} | {_fmt_rate(r, 'fa_run')} | {_fmt_rate(r_free, 'fa_run')} | "
            f"{r['fa_step_rate']:.2e} | "
            f"{_fmt_rate(r, 'fa_run_test')} | {test_txt} |"
        )
    return lines


def _detection_section(s: pd.DataFrame, campaign: Campaign, labels: dict) -> list[str]:
    """Detection rate and median delay of every variant per fault kind."""
    lines = ["", "## Detection rate and median delay per fault kind", ""]
    kinds = [k for k in KINDS if (campaign.variants[0].name, k) in s.index]
    lines.append("| variant | " + " | ".join(kinds) + " |")
    lines.append("|---|" + "---|" * len(kinds))
    for v in campaign.variants:
        cells = []
        for k in kinds:
            r = s.loc[(v.name, k)]
            cells.append(
                f"{_fmt_rate(r, 'detected')}<br>{_fmt_median(r, 'delay_s', 1e3, ' ms')}"
                if r["trials"]
                else "–"
            )
        lines.append(f"| {labels[v.name]} | " + " | ".join(cells) + " |")
    return lines


def _isolation_section(s: pd.DataFrame, campaign: Campaign, labels: dict) -> list[str]:
    """Isolation accuracy of detected faults, the errors and divergences of fault trials, and
    the runs that isolated their fault more than once."""
    lines = ["", "## Isolation accuracy (detected faults) and errors", ""]
    lines.append(
        "| variant | isolation correct | e_ss tracking (mrad) | e_ss belief (mrad) "
        "| belief RMSE after onset (mrad) | diverged | isolated more than once |"
    )
    lines.append("|---|---|---|---|---|---|---|")
    for v in campaign.variants:
        r = s.loc[(v.name, "all")]
        lines.append(
            f"| {labels[v.name]} | {_fmt_rate(r, 'isolation')} | "
            f"{_fmt_median(r, 'e_ss', 1e3)} | {_fmt_median(r, 'e_ss_belief', 1e3)} | "
            f"{_fmt_median(r, 'rmse_belief_post', 1e3)} | {int(r['diverged'])} | "
            f"{int(r['multiple_isolations'])} of {int(r['trials'])} |"
        )
    return lines


def _baseline_section(df: pd.DataFrame, summary: pd.DataFrame, campaign: Campaign) -> list[str]:
    """Every variant against the first AIC variant (none: no section)."""
    baseline = next((v.name for v in campaign.variants if v.name.startswith("aic")), None)
    if baseline is None:
        return []
    lines = ["", f"## Against the baseline `{baseline}`", ""]
    lines += [
        "At the operating point (α = 0.05, the variant's own threshold), all healthy trials:",
        "",
    ]
    lines += dominance(summary, campaign, baseline)
    lines += [
        "",
        "The same, healthy trials without a block disturbance (the arm held "
        "still, a collision: a real anomaly, though not a sensor fault):",
        "",
    ]
    lines += dominance(summary, campaign, baseline, "healthy_unblocked")
    lines += ["", "At an equal per-run false-alarm rate (threshold swept post hoc):", ""]
    lines += matched_table(df, campaign, baseline)
    return lines


def write_outputs(out: Path, df: pd.DataFrame, campaign: Campaign, meta: dict) -> pd.DataFrame:
    """summary.csv, report.md and the figures in ``out``."""
    summary = summarize(df, campaign)
    write_atomically(out / "summary.csv", lambda p: summary.to_csv(p, index=False))
    from ftaic.campaign.figures import write_all

    write_all(df, out / "figures", labels={v.name: v.title for v in campaign.variants})
    write_text_atomically(out / "report.md", report(df, summary, campaign, meta))
    return summary
