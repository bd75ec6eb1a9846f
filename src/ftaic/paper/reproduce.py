"""``ftaic reproduce``: every experiment of the paper's Section V, Table I, figures, report.

Experiments run as batches (leading trial axis) in up to two worker processes; each one's
summary is written to ``results.json`` as soon as it finishes, so an interrupted run loses
nothing that was done.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, wait
from pathlib import Path
from typing import Any

import numpy as np

from ftaic.calibration import calibration_for
from ftaic.errors import ConfigError
from ftaic.files import write_text_atomically
from ftaic.paper import experiments as ex
from ftaic.paper.figures import fig_normalised_statistic, fig_response, fig_spe_goal_changes
from ftaic.paper.report import write_report, write_table1
from ftaic.processes import fork_pool
from ftaic.scenario import Scenario, load_scenario

FAULT_SEEDS = list(range(1, 21))
HEALTHY_SEEDS = list(range(1001, 1201))  # disjoint from the fault seeds and calibration
GOAL_SEEDS = [1, 2, 3, 4, 5]

Progress = Callable[[str, int, int], None]


def _load(scenarios: Path, name: str) -> Scenario:
    path = scenarios / f"{name}.toml"
    if not path.exists():
        raise ConfigError(
            f"--scenarios: {path} not found; run from the repository root or pass "
            "--scenarios DIR with the shipped scenario files"
        )
    return load_scenario(path)


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items() if k not in _BULKY}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.floating | np.integer):
        return obj.item()
    return obj


_BULKY = {
    "example",
    "window_t",
    "norm_controller",
    "norm_proprioceptive",
    "norm_visual",
    "t",
    "spe",
    "spe_sq_camera",
    "spe_sq_camera_all",
    "spe_post_fault",
    "healthy_before",
}


def reproduce(
    out: Path,
    scenarios: Path = Path("scenarios"),
    fault_seeds: list[int] | None = None,
    healthy_seeds: list[int] | None = None,
    workers: int = 2,
    progress: Progress | None = None,
    reference: bool = False,
) -> dict[str, Any]:
    """Run everything and write table1.csv/md, the figures, report.md and results.json.

    ``reference=True`` runs the NumPy reference path instead of the compiled one."""
    fault_seeds = FAULT_SEEDS if fault_seeds is None else fault_seeds
    healthy_seeds = HEALTHY_SEEDS if healthy_seeds is None else healthy_seeds
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    enc = _load(scenarios, "paper_encoder_fault")
    cam = _load(scenarios, "paper_camera_fault")
    goal = _load(scenarios, "aic_goal_changes")
    paper_pid = _load(scenarios, "paper_healthy").controller.pid.model_dump()

    def note(stage: str, done: int, total: int) -> None:
        if progress:
            progress(stage, done, total)

    calibration = calibration_for(
        enc,
        progress=lambda d, t: note("calibration (healthy runs)", d, t),
        announce=lambda text: note(text, 0, 1),
    )
    cal_cam = calibration_for(cam)  # the same healthy scenario: a cache hit
    jobs = _jobs(enc, cam, goal, paper_pid, (calibration, cal_cam), fault_seeds, healthy_seeds)
    results_path = out / "results.json"
    results = _run_jobs(jobs, workers, reference, results_path, note)
    healthy = _merge_healthy(results.pop("healthy_a"), results.pop("healthy_b"))
    results["healthy"] = healthy
    _figures(results, out)
    table = write_table1(results, out)
    results["wall_time_s"] = time.perf_counter() - start
    write_report(results, table, out)
    serial = {k: _jsonable(v) for k, v in results.items()}
    write_text_atomically(results_path, json.dumps(serial, indent=1) + "\n")
    return results


def _jobs(
    enc: Scenario,
    cam: Scenario,
    goal: Scenario,
    paper_pid: dict,
    calibrations: tuple[Any, Any],
    fault_seeds: list[int],
    healthy_seeds: list[int],
) -> dict[str, tuple]:
    """Every experiment: name → (function, its arguments), longest first (the pool starts them
    in this order). ``calibrations``: the encoder and the camera scenario's."""
    calibration, cal_cam = calibrations
    half = len(healthy_seeds) // 2
    return {
        "healthy_a": (ex.healthy_false_alarms, enc, healthy_seeds[:half], calibration),
        "healthy_b": (ex.healthy_false_alarms, enc, healthy_seeds[half:], calibration),
        "encoder_recovery": (ex.fault_case, enc, fault_seeds, calibration, "channel"),
        "encoder_no_recovery": (ex.fault_case, enc, fault_seeds, calibration, "none"),
        "camera_recovery": (ex.fault_case, cam, fault_seeds, cal_cam, "channel"),
        "camera_no_recovery": (ex.fault_case, cam, fault_seeds, cal_cam, "none"),
        "encoder_sensor_recovery": (ex.fault_case, enc, fault_seeds, calibration, "sensor"),
        "unobservable_freeze": (ex.unobservable_freeze, enc, fault_seeds, calibration),
        "goal_aic": (ex.goal_change_spe, goal, "aic", GOAL_SEEDS, paper_pid),
        "goal_uaic": (ex.goal_change_spe, goal, "uaic", GOAL_SEEDS, paper_pid),
        "goal_uaic_dynamics": (ex.goal_change_spe, goal, "uaic_dynamics", GOAL_SEEDS, paper_pid),
        "aic_camera_bias": (ex.aic_camera_bias_spe, cam, GOAL_SEEDS),
    }


def _run_jobs(
    jobs: dict[str, tuple], workers: int, reference: bool, results_path: Path, note: Progress
) -> dict[str, Any]:
    """The experiments in up to ``workers`` processes; results.json rewritten as each ends."""
    results: dict[str, Any] = {}
    with fork_pool(max(1, workers)) as pool:
        futures = {
            pool.submit(job[0], *job[1:], reference=reference): name for name, job in jobs.items()
        }
        pending = set(futures)
        note("experiments", 0, len(jobs))
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                results[futures[fut]] = fut.result()
            serial = {k: _jsonable(v) for k, v in results.items()}
            write_text_atomically(results_path, json.dumps(serial, indent=1) + "\n")
            note("experiments", len(results), len(jobs))
    return results


def _figures(results: dict[str, Any], out: Path) -> None:
    """The five figures; sets ``results["static_threshold"]`` (ψ_v and its false alarms)."""
    fig_normalised_statistic(
        results["encoder_recovery"], out / "fig_dm_encoder.png", "Encoder freeze of joint 1 at 8 s"
    )
    fig_normalised_statistic(
        results["camera_recovery"],
        out / "fig_dm_camera.png",
        "Camera bias of +0.04 m on both axes at 8 s",
    )
    fig_response(
        results["encoder_recovery"],
        results["encoder_no_recovery"],
        out / "fig_response_encoder.png",
        "Encoder freeze at 8 s, seed 1",
    )
    fig_response(
        results["camera_recovery"],
        results["camera_no_recovery"],
        out / "fig_response_camera.png",
        "Camera bias at 8 s, seed 1",
    )
    # ψ_v: the median of the AIC's camera SPE under the bias, i.e. tight enough to flag the
    # bias in half of its steps (detection within a few ms), as the earlier work would tune it
    psi_v = float(np.percentile(results["aic_camera_bias"]["spe_post_fault"], 50))
    results["static_threshold"] = _static_threshold_false_alarms(results["goal_aic"], psi_v)
    variants = [results["goal_aic"], results["goal_uaic"], results["goal_uaic_dynamics"]]
    fig_spe_goal_changes(variants, psi_v, out / "fig_spe_goal_changes.png")


def _merge_healthy(a: dict, b: dict) -> dict:
    runs = a["seeds"] + b["seeds"]
    rows = []
    for ra, rb in zip(a["rows"], b["rows"], strict=True):
        row = dict(ra)
        for key in ra:
            if key.startswith("per_step") or key.startswith("per_run"):
                row[key] = (ra[key] * a["seeds"] + rb[key] * b["seeds"]) / runs
        row["runs_with_alarm"] = ra["runs_with_alarm"] + rb["runs_with_alarm"]
        rows.append(row)
    return {"seeds": runs, "steps_per_run": a["steps_per_run"], "rows": rows}


def _static_threshold_false_alarms(goal_aic: dict, psi_v: float) -> dict:
    spe = np.asarray(goal_aic["spe_sq_camera_all"])
    alarms = spe > psi_v
    dt = goal_aic["dt"]
    changes = [round(t / dt) for t in goal_aic["changes_t"]]
    near = np.zeros(spe.shape[1], dtype=bool)
    for k in changes:  # the AIC's belief bias takes ~3 s to decay after a change
        near[k : k + round(3.0 / dt)] = True
    return {
        "psi_v": psi_v,
        "runs": int(spe.shape[0]),
        "per_step_rate": float(alarms[:, 1000:].mean()),
        "runs_with_alarm": int(alarms[:, 1000:].any(axis=1).sum()),
        "alarm_steps_within_3s_of_change": int(alarms[:, near].sum()),
        "alarm_steps_elsewhere": int(alarms[:, 1000:][:, ~near[1000:]].sum()),
    }
