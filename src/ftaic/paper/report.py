"""Table I and report.md: each claim of the paper beside the figure we measured."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np

from ftaic.files import write_atomically, write_text_atomically
from ftaic.paper.paper_values import ENCODER_RECOVERY_DELAY_S, TABLE1

CASES = {
    ("encoder", True): "encoder_recovery",
    ("encoder", False): "encoder_no_recovery",
    ("camera", True): "camera_recovery",
    ("camera", False): "camera_no_recovery",
}


def table1_rows(results: dict[str, Any]) -> list[dict[str, Any]]:
    """16 rows: medians over seeds. e_ss is the *belief* error μ_q − q over the last 1 s of
    the run (the reading that matches the paper's Table I, docs/conventions.md#metrics); the
    tracking error μ_d − q over the same window is given beside it. RMSE: belief RMSE over the
    whole run."""
    rows = []
    for (fault, recovery), key in CASES.items():
        case = results[key]
        for metric in ("e_ss", "rmse"):
            for j in (1, 2):
                if metric == "e_ss":
                    value = float(np.median([e[j - 1] for e in case["e_ss_belief"]]))
                    other = float(np.median([e[j - 1] for e in case["e_ss_tracking"]]))
                else:
                    value = float(np.median([e[j - 1] for e in case["rmse"]]))
                    other = float(np.median([e[j - 1] for e in case["rmse_post"]]))
                rows.append(
                    {
                        "fault": fault,
                        "recovery": "true" if recovery else "false",
                        "metric": metric,
                        "joint": j,
                        "value": value,
                        "paper_value": TABLE1[(fault, recovery, metric, j)],
                        "definition": "belief error mu_q - q, last 1 s"
                        if metric == "e_ss"
                        else "belief RMSE over the run",
                        "companion_value": other,
                        "companion": "tracking error mu_d - q, last 1 s"
                        if metric == "e_ss"
                        else "belief RMSE after the fault",
                    }
                )
    return rows


def write_table1(results: dict[str, Any], out: Path) -> list[dict[str, Any]]:
    rows = table1_rows(results)
    def write_csv(path: Path) -> None:
        with open(path, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)

    write_atomically(out / "table1.csv", write_csv)
    seeds = len(results["encoder_recovery"]["seeds"])
    lines = [
        f"# Table I, reproduced (medians over {seeds} seeds)",
        "",
        "e_ss is the **belief** error μ_q − q averaged over the last 1 s of the run (the paper's",
        "values match this reading, docs/conventions.md#metrics); the tracking error μ_d − q is in",
        "the last column.",
        "RMSE is the belief RMSE over the whole run.",
        "",
        "| fault | recovery | metric | joint | ours | paper | ours / paper | tracking e_ss or post-fault RMSE |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ratio = abs(r["value"]) / abs(r["paper_value"])
        lines.append(
            f"| {r['fault']} | {r['recovery']} | {r['metric']} | {r['joint']} | {r['value']:.3g} | "
            f"{r['paper_value']:.3g} | {ratio:.2f} | {r['companion_value']:.3g} |"
        )
    write_text_atomically(out / "table1.md", "\n".join(lines) + "\n")
    return rows


def _delays(case: dict[str, Any]) -> dict[str, Any]:
    d = [x[0] for x in case["diagnoses"]]
    det = [x["delay_from_onset"] for x in d if x["delay_from_onset"] is not None]
    obs = [x["delay_from_observable"] for x in d if x["delay_from_observable"] is not None]
    iso = [x["isolated_time"] - x["onset"] for x in d if x["isolated_time"] is not None]
    return {
        "n": len(d),
        "detected": sum(x["status"] == "detected" for x in d),
        "isolated_correctly": sum(bool(x["isolation_correct"]) for x in d),
        "isolations": sorted({f"{x['isolated_sensor']}:{x['isolated_channel']}" for x in d}),
        "median_delay_ms": 1e3 * float(np.median(det)) if det else float("nan"),
        "max_delay_ms": 1e3 * float(np.max(det)) if det else float("nan"),
        "median_delay_observable_ms": 1e3 * float(np.median(obs)) if obs else float("nan"),
        "median_isolation_ms": 1e3 * float(np.median(iso)) if iso else float("nan"),
        "runs_with_alarm_before_fault": sum(a > 0 for a in case["alarms_before_fault"]),
    }


def _literal_form_detections(case: dict[str, Any]) -> int:
    """Seeds whose controller statistic would pass the paper's literal test d_M > n/α
    after the fault (from the recorded squared-form statistic: norm > n_r/α)."""
    x = np.asarray(case.get("norm_controller", np.zeros((0, 0))))
    t = np.asarray(case["window_t"])
    after = t >= 8.0
    n_r = 6
    return int(np.sum(np.nanmax(x[:, after], axis=1) > n_r / case["alpha"])) if x.size else 0


def write_report(results: dict[str, Any], table: list[dict[str, Any]], out: Path) -> None:
    """report.md: each claim of the paper beside our measurement, section by section."""
    L = _fault_sections(results)
    L += _table_section(results, table)
    L += _false_alarm_section(results["healthy"])
    L += _goal_change_section(results)
    L += _unobservable_section(results["unobservable_freeze"])
    write_text_atomically(out / "report.md", "\n".join(L) + "\n")


def _fault_sections(results: dict[str, Any]) -> list[str]:
    """The title, the detector, the encoder-freeze and camera-bias claims, Table I's head."""
    enc, cam = _delays(results["encoder_recovery"]), _delays(results["camera_recovery"])
    alpha = results["encoder_recovery"]["alpha"]
    level = results["encoder_recovery"]["level"]
    L: list[str] = ["# The paper's claims beside our measurements", ""]
    L += [
        "Produced by `ftaic reproduce`. Every number below is computed in this run; the",
        "paper's numbers are quoted from its text and Table I.",
        f"Detector: α = {alpha}, squared-distance Chebyshev threshold n_r/α, time-varying moments,",
        f"run-level level {level:.3g} (× the Chebyshev threshold), three tests (controlling",
        "u-AIC, F_p, F_v). Wall time of this run: "
        f"{results.get('wall_time_s', float('nan')):.0f} s.",
        "",
        "## Encoder freeze (joint 1 at 8 s, moving toward μ_d2)",
        "",
        f"- Paper: 'Recovery happens after {ENCODER_RECOVERY_DELAY_S * 1e3:.0f} ms'.",
        f"- Ours: detected in {enc['detected']}/{enc['n']} runs, median delay "
        f"{enc['median_delay_ms']:.0f} ms from onset (max {enc['max_delay_ms']:.0f} ms), "
        f"{enc['median_delay_observable_ms']:.0f} ms from observability; isolated (and recovered) "
        f"correctly in {enc['isolated_correctly']}/{enc['n']} (isolations: {', '.join(enc['isolations'])}), "
        f"median {enc['median_isolation_ms']:.0f} ms after onset; "
        f"runs with an alarm before the fault: {enc['runs_with_alarm_before_fault']}/{enc['n']}. "
        + _isolation_counts(results["encoder_recovery"]),
        f"- Verdict: {'agrees' if enc['median_delay_ms'] <= 60 else 'slower than the paper'}.",
        "",
        "## Camera bias (+0.04 m on both axes at 8 s)",
        "",
        f"- Ours: detected in {cam['detected']}/{cam['n']}, median delay {cam['median_delay_ms']:.0f} ms "
        f"(max {cam['max_delay_ms']:.0f} ms); isolated as the camera in {cam['isolated_correctly']}/{cam['n']} "
        f"(isolations: {', '.join(cam['isolations'])}); runs with an alarm before the fault: "
        f"{cam['runs_with_alarm_before_fault']}/{cam['n']}. "
        + _isolation_counts(results["camera_recovery"]),
        f"- With the paper's literal test d_M > n/α (unsquared distance) the same runs would "
        f"have detected the camera bias in {_literal_form_detections(results['camera_recovery'])}"
        f"/{cam['n']} (encoder: {_literal_form_detections(results['encoder_recovery'])}/{enc['n']}): "
        "we use the squared distance, which is what the Chebyshev bound is about.",
        "",
        "## Table I",
        "",
        "| fault | recovery | metric | joint | ours | paper | ours/paper |",
        "|---|---|---|---|---|---|---|",
    ]
    return L


def _table_section(results: dict[str, Any], table: list[dict[str, Any]]) -> list[str]:
    """Table I's rows, the ratios without/with recovery, the paper's literal recovery."""
    L: list[str] = []
    for r in table:
        L.append(
            f"| {r['fault']} | {r['recovery']} | {r['metric']} | {r['joint']} | "
            f"{r['value']:.3g} | {r['paper_value']:.3g} | "
            f"{abs(r['value']) / abs(r['paper_value']):.2f} |"
        )
    L += ["", "Ratios without/with recovery (ours; the paper's smallest is 6×):", ""]
    by = {(r["fault"], r["recovery"], r["metric"], r["joint"]): r["value"] for r in table}
    for fault in ("encoder", "camera"):
        ratios = [
            abs(by[(fault, "false", m, j)]) / abs(by[(fault, "true", m, j)])
            for m in ("e_ss", "rmse")
            for j in (1, 2)
        ]
        L.append(
            f"- {fault}: "
            + ", ".join(f"{x:.1f}×" for x in ratios)
            + " (e_ss q1, e_ss q2, RMSE q1, RMSE q2)"
        )
    sens = results.get("encoder_sensor_recovery")
    if sens is not None:
        e = np.median(np.abs(np.asarray(sens["e_ss_belief"])), axis=0)
        r_ = np.median(np.asarray(sens["rmse"]), axis=0)
        L += [
            "",
            "The paper's literal recovery (P_yq = 0 for the whole encoder) instead of our "
            f"per-channel recovery: |e_ss| = {e[0]:.2g}, {e[1]:.2g} rad, RMSE = {r_[0]:.2g}, "
            f"{r_[1]:.2g} rad (medians): with both encoder channels dropped the stretched arm is "
            f"poorly observable from the camera alone. {_isolation_counts(sens)}",
        ]
    return L


def _isolation_counts(case: dict[str, Any]) -> str:
    """How many isolation events the runs of a fault case made (one per fault is right; more
    is a cascade), and how many isolated a whole sensor."""
    events = case.get("isolation_events")
    if events is None:
        return ""
    counts = [len(e) for e in events]
    whole = sum(1 for e in events if e and all(ev[2] < 0 for ev in e))
    return (
        f"Isolation events per run: {min(counts)}–{max(counts)} "
        f"({sum(c == 1 for c in counts)}/{len(counts)} runs with exactly one; "
        f"{whole}/{len(counts)} isolating whole sensors only)."
    )


def _false_alarm_section(h: dict[str, Any]) -> list[str]:
    """False alarms on healthy runs at each α, and whether the Chebyshev guarantee holds."""
    L: list[str] = []
    L += [
        "",
        f"## False alarms on healthy runs ({h['seeds']} seeds, {h['steps_per_run']} steps each, "
        "seeds disjoint from the calibration)",
        "",
        "| α | threshold | level | per-step, any test | per-run, any test | per-step C | per-step F_p | per-step F_v |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in h["rows"]:
        L.append(
            f"| {row['alpha']} | {row['threshold']} | {row['level']:.3g} | {row['per_step_any']:.2e} | "
            f"{row['per_run_any']:.3f} ({row['runs_with_alarm']}) | "
            f"{row.get('per_step_controller', float('nan')):.2e} | "
            f"{row.get('per_step_proprioceptive', float('nan')):.2e} | "
            f"{row.get('per_step_visual', float('nan')):.2e} |"
        )
    ok = all(row["per_step_any"] <= row["alpha"] for row in h["rows"])
    L += [
        "",
        f"- Chebyshev guarantee (per-step rate ≤ α for each test and their union): "
        f"{'holds' if ok else 'VIOLATED'} at every α above.",
    ]
    return L


def _goal_change_section(results: dict[str, Any]) -> list[str]:
    """SPE peaks under goal changes, and the static threshold of the earlier work."""
    L: list[str] = []
    g = {k: results[k] for k in ("goal_aic", "goal_uaic", "goal_uaic_dynamics")}
    L += [
        "",
        "## SPE under goal changes (no fault; |SPE|/σ, peak within 0.5 s after each change)",
        "",
    ]
    for name, v in g.items():
        peaks = np.asarray(v["peaks_after_change"])
        before = np.asarray(v["peak_before_change"])
        L.append(
            f"- {name}: median peak {np.median(peaks):.3g} σ after a change "
            f"(max {peaks.max():.3g}); 0.5 s before a change: median {np.median(before):.3g} σ."
        )
    st = results["static_threshold"]
    L += [
        "",
        f"- Static threshold of the earlier work on the AIC camera SPE, ψ_v = {st['psi_v']:.3g} m² "
        "(the median of the AIC's camera SPE under the bias, i.e. tight enough to flag it "
        f"in half of the post-fault steps): false alarms in {st['runs_with_alarm']}/{st['runs']} healthy "
        f"goal-change runs, {st['alarm_steps_within_3s_of_change']} alarm steps within 3 s after a "
        f"goal change and {st['alarm_steps_elsewhere']} elsewhere.",
        "- The paper's claim that u-AIC residuals are not affected by goal changes holds in steady "
        "state; with the constant-velocity prediction the velocity SPE spikes for a few ms at each "
        "change (the PID torque step accelerates the arm). The dynamics prediction removes most "
        "of it (compare the two u-AIC rows above).",
    ]
    return L


def _unobservable_section(uf: dict[str, Any]) -> list[str]:
    """The freeze injected with the arm at rest: reported as not observable, not missed."""
    L: list[str] = []
    counts = {st_: uf["statuses"].count(st_) for st_ in sorted(set(uf["statuses"]))}
    late = [
        t
        for t, st_ in zip(uf["observable_times"], uf["statuses"], strict=True)
        if st_ == "missed" and t is not None
    ]
    L += [
        "",
        "## A fault the detector cannot observe",
        "",
        f"- Encoder freeze injected at {uf['t_fault']} s with the arm at rest at μ_d2: "
        + ", ".join(f"{k}: {v}" for k, v in counts.items())
        + f" of {len(uf['statuses'])} runs. A frozen encoder on a still arm reads the truth: "
        "such runs are reported as not observable, not as missed detections.",
    ]
    if late:
        L.append(
            f"- In {len(late)} runs the fault became observable later (first at "
            f"{min(late):.2f} s, median {float(np.median(late)):.2f} s): the frozen reading "
            "carries the noise of its first sample, the controller steers the belief, and so the "
            "arm, to reconcile it with the camera, and the arm drifts past 3σ from the frozen "
            "value. That slow drift stays below the detector's threshold: counted as missed."
        )
    return L
