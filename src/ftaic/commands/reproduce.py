"""``ftaic reproduce``: every experiment of the paper's Section V."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ftaic.commands.common import check_cache_dir, check_out, progress_bar
from ftaic.errors import FtaicError


def reproduce(
    out: Annotated[Path, typer.Option("--out", help="Output folder.")],
    scenarios: Annotated[
        Path, typer.Option("--scenarios", help="Folder of the shipped scenario files.")
    ] = Path("scenarios"),
    seeds: Annotated[int, typer.Option("--seeds", help="Seeds per fault experiment.")] = 20,
    healthy_runs: Annotated[
        int, typer.Option("--healthy-runs", help="Healthy runs for the false-alarm rates.")
    ] = 200,
    workers: Annotated[int, typer.Option("--workers", help="Worker processes.")] = 2,
    reference: Annotated[
        bool,
        typer.Option("--reference", help="Run the NumPy reference path, not the compiled one."),
    ] = False,
) -> None:
    """Every experiment of the paper's Section V: Table I, figures and report.md."""
    if seeds < 1 or healthy_runs < 2 or workers < 1:
        raise FtaicError(
            f"--seeds/--healthy-runs/--workers: got {seeds}/{healthy_runs}/{workers}; "
            "expected >= 1, >= 2 and >= 1"
        )
    check_out(out)
    check_cache_dir()
    from ftaic.paper.reproduce import FAULT_SEEDS, HEALTHY_SEEDS
    from ftaic.paper.reproduce import reproduce as run

    fault_seeds = list(range(FAULT_SEEDS[0], FAULT_SEEDS[0] + seeds))
    healthy_seeds = list(range(HEALTHY_SEEDS[0], HEALTHY_SEEDS[0] + healthy_runs))
    with progress_bar("reproduce") as bar:
        tasks: dict[str, int] = {}

        def progress(stage: str, done: int, total: int) -> None:
            if stage not in tasks:
                if bar.disable:  # no terminal: one line per stage instead of a bar
                    typer.echo(f"{stage} ...", err=True)
                tasks[stage] = bar.add_task(stage, total=total)
            bar.update(tasks[stage], completed=done, description=stage)

        try:
            results = run(out, scenarios, fault_seeds, healthy_seeds, workers, progress,
                          reference)  # fmt: skip
        except OSError as exc:  # a full disk, a file-size limit: the files written stay whole
            raise FtaicError(
                f"--out: cannot write into {out} ({exc.strerror or exc}); free some space or "
                "choose another folder"
            ) from None
    typer.echo(
        f"wrote {out}/table1.csv, table1.md, report.md, results.json and 5 figures "
        f"({results['wall_time_s']:.0f} s)"
    )
