"""``ftaic campaign``: a Monte Carlo campaign, its statistics, report and figures."""

from __future__ import annotations

import os
import signal
from pathlib import Path
from typing import Annotated, Any

import typer

from ftaic.commands.common import check_cache_dir, check_out, make_out_dir, progress_bar
from ftaic.errors import FtaicError


def _terminate_as_interrupt(signum: int, frame: object) -> None:
    """SIGTERM is handled as Ctrl-C: finished trials are kept, the run can be resumed."""
    raise KeyboardInterrupt


def campaign(
    spec: Annotated[Path, typer.Argument(help="Campaign TOML file (see campaigns/).")],
    out: Annotated[Path, typer.Option("--out", help="Output folder.")],
    trials: Annotated[
        int | None, typer.Option("--trials", help="Run only the first N trials (quick looks).")
    ] = None,
    workers: Annotated[
        int | None, typer.Option("--workers", help="Local processes (default: all cores).")
    ] = None,
    dask: Annotated[
        str | None,
        typer.Option("--dask", help="A Dask scheduler (tcp://host:8786) or local:N workers."),
    ] = None,
    resume: Annotated[
        bool, typer.Option("--resume", help="Continue a run in --out, skipping finished trials.")
    ] = False,
) -> None:
    """Monte Carlo campaign: every variant on every randomized trial, with statistics."""
    import time

    from ftaic.campaign.runner import run_campaign
    from ftaic.campaign.spec import load_campaign
    from ftaic.campaign.summary import write_outputs

    c = load_campaign(spec)
    if trials is not None:
        if trials < 1:
            raise FtaicError(f"--trials: got {trials}; expected an integer >= 1")
        c = c.with_trials(trials)
    if workers is not None and workers < 1:
        raise FtaicError(f"--workers: got {workers}; expected >= 1")
    if workers is not None and dask is not None:
        raise FtaicError("--workers and --dask: choose one executor")
    check_out(out)
    check_cache_dir()
    make_out_dir(out)
    start = time.perf_counter()
    with progress_bar(f"campaign {c.name}") as bar:
        tasks: dict[str, Any] = {}

        def show(phase: str, done: int, total: int) -> None:
            if phase not in tasks:
                tasks[phase] = bar.add_task(phase, total=total)
            bar.update(tasks[phase], completed=done, total=total)

        previous = signal.signal(signal.SIGTERM, _terminate_as_interrupt)
        try:
            df = run_campaign(c, out, workers=workers, dask=dask, resume=resume, progress=show)
            wall = time.perf_counter() - start
            meta = {"executor": dask or f"{workers or os.cpu_count()} local processes"}
            meta["wall time (this invocation)"] = f"{wall:.0f} s"
            write_outputs(out, df, c, meta)
        except OSError as exc:  # a full disk: the parts written are whole, --resume continues
            raise FtaicError(
                f"--out: cannot write into {out} ({exc.strerror or exc}); the finished trials "
                "are kept: free some space and run the same command with --resume"
            ) from None
        except KeyboardInterrupt:
            typer.echo(
                f"interrupted: finished trials are kept in {out / 'parts'}; run the same "
                "command with --resume to continue",
                err=True,
            )
            raise typer.Exit(130) from None
        finally:
            signal.signal(signal.SIGTERM, previous)
    failed = int((df["status"] != "ok").sum())
    typer.echo(
        f"wrote {out / 'trials.parquet'} ({df['trial'].nunique()} trials x "
        f"{len(c.variants)} variants, {failed} failed), summary.csv, report.md, figures/ "
        f"in {wall:.0f} s"
    )
