"""``ftaic calibrate``: the detector's healthy residual moments and run-level statistics."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ftaic.commands.common import check_cache_dir, progress_bar
from ftaic.errors import FtaicError


def calibrate(
    scenario: Annotated[Path, typer.Argument(help="Scenario TOML file; its faults are removed.")],
    runs: Annotated[int, typer.Option("--runs", help="Healthy runs for the moments (>= 10).")],
    out: Annotated[Path, typer.Option("--out", help="Calibration file to write (.npz).")],
    threshold_runs: Annotated[
        int | None,
        typer.Option("--threshold-runs", help="Further healthy runs for the run-level level."),
    ] = None,
    workers: Annotated[
        int | None, typer.Option("--workers", help="Threads or processes (default: 2 cores).")
    ] = None,
    reference: Annotated[
        bool,
        typer.Option("--reference", help="Run the NumPy reference path, not the compiled one."),
    ] = False,
) -> None:
    """Healthy residual moments and run-level statistics of the detector
    (docs/conventions.md#fault-detection)."""
    from ftaic.scenario import load_scenario

    s = load_scenario(scenario)
    if runs < 10:
        raise FtaicError(f"--runs: got {runs}; expected at least 10 healthy runs (100+ advised)")
    if threshold_runs is not None and threshold_runs < 0:
        raise FtaicError(f"--threshold-runs: got {threshold_runs}; expected >= 0")
    if workers is not None and workers < 1:
        raise FtaicError(f"--workers: got {workers}; expected >= 1")
    if out.exists() and out.is_dir():
        raise FtaicError(f"--out: got {out}; it is a folder, expected a file name")
    check_cache_dir()
    from ftaic.calibration import calibrate as run_calibration
    from ftaic.diagnosis.calibration import (
        cached_calibration_path,
        save_calibration,
    )
    from ftaic.gp import write_to_cache

    counts = {"calibration_runs": runs}
    if threshold_runs is not None:
        counts["threshold_runs"] = threshold_runs
    s = s.updated({"fdi": {"enabled": True, **counts}})
    total = runs + s.fdi.threshold_runs
    with progress_bar(f"calibrate {s.name}") as bar:
        task = bar.add_task("calibrate", total=total)
        cal, meta = run_calibration(
            s,
            progress=lambda done, t: bar.update(task, completed=done, total=t),
            workers=workers,
            reference=reference,
        )
    try:
        save_calibration(cal, meta, out)
    except OSError as exc:
        raise FtaicError(f"--out: cannot write {out} ({exc.strerror or exc})") from None
    write_to_cache(lambda: save_calibration(cal, meta, cached_calibration_path(s)), "calibration")
    typer.echo(
        f"wrote {out}: moments ({s.fdi.moments}) from {runs} healthy runs; largest run-level "
        f"statistic max d2/n_r = {cal.union_level:.3g} over {s.fdi.threshold_runs} more runs"
    )
