"""The ``ftaic`` command line: parse, load, call one library function, write files.

Exit codes (docs/conventions.md#command-line-and-exit-codes): 0 ok, 2 user error (bad file,
bad option), 1 internal error.
"""

from __future__ import annotations

import functools
import json
import os
import sys
import traceback
import warnings
from pathlib import Path
from typing import Annotated, Any, TextIO

import typer

from ftaic import __version__
from ftaic.errors import ConfigError, FtaicError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Fault-tolerant active inference control of robot manipulators.",
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"ftaic {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_version, is_eager=True, help="Print the version and exit."
        ),
    ] = False,
) -> None:
    """ftaic: simulate, calibrate and reproduce fault-tolerant active inference control."""


def _progress(label: str):
    """A progress bar on stderr, only on a terminal (pipes and log files stay clean)."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    console = Console(stderr=True)
    progress = Progress(
        TextColumn(label),
        BarColumn(),
        TextColumn("{task.percentage:>3.0f}%"),
        TimeRemainingColumn(),
        console=console,
        transient=True,
        disable=not console.is_terminal,
    )
    return progress


def _check_every(value: int) -> int:
    if value < 1:
        raise typer.BadParameter(f"got {value}; expected an integer >= 1 (write every K-th step)")
    return value


def _check_seed(value: int | None) -> int | None:
    if value is not None and value < 0:
        raise typer.BadParameter(f"got {value}; expected an integer >= 0")
    return value


def _check_out(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise FtaicError(f"--out: got {out}; it is a file, expected a folder")


def _make_out_dir(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise FtaicError(f"--out: got {out}; it is a file, expected a folder") from None
    except OSError as exc:
        raise FtaicError(
            f"--out: got {out}; cannot create the folder ({exc.strerror or exc}); choose another"
        ) from None


def _name_source(text: str, path: str) -> str:
    """The library names a scenario built without a file name 'scenario': name the file."""
    prefix = "scenario: "
    return f"{path}: {text[len(prefix) :]}" if text.startswith(prefix) else text


@app.command()
def simulate(
    scenario: Annotated[
        Path, typer.Argument(help="Scenario TOML file (docs/conventions.md#scenario-files).")
    ],
    out: Annotated[Path, typer.Option("--out", help="Output folder.")],
    seed: Annotated[
        int | None,
        typer.Option("--seed", callback=_check_seed, help="Override the scenario's seed (>= 0)."),
    ] = None,
    plot: Annotated[bool, typer.Option("--plot", help="Also write response.png.")] = False,
    every: Annotated[
        int, typer.Option("--every", callback=_check_every, help="Write every K-th step (>= 1).")
    ] = 1,
    reference: Annotated[
        bool,
        typer.Option("--reference", help="Run the NumPy reference path, not the compiled one."),
    ] = False,
) -> None:
    """Run one scenario; write trajectory.csv, summary.json, scenario.toml (and response.png)."""
    from ftaic.scenario import load_scenario

    s = load_scenario(scenario)  # before the heavy imports: a bad file fails fast
    used_seed = s.simulation.seed if seed is None else seed
    s = s.updated({"simulation": {"seed": used_seed}})

    from ftaic.metrics import summary
    from ftaic.sim.closed_loop import simulate as run

    _check_out(out)
    calibration = _calibration_if_needed(s, str(scenario), reference)
    with warnings.catch_warnings(), _progress(f"simulate {s.name}") as bar:
        warnings.showwarning = functools.partial(_show_warning, source=str(scenario))
        task = bar.add_task("run", total=s.n_steps)
        # the build checks the gradient step's stability
        # (docs/conventions.md#stability-of-the-belief-step)
        try:
            result = run(
                s,
                progress=lambda k, total: bar.update(task, completed=k),
                calibration=calibration,
                reference=reference,
            )
        except ConfigError as exc:
            raise ConfigError(_name_source(str(exc), str(scenario))) from None
    _make_out_dir(out)
    try:
        result.to_frame(every).to_csv(out / "trajectory.csv", index=False, float_format="%.10g")
        sm = summary(result)
        if s.fdi.enabled:
            from ftaic.diagnosis.evaluation import fdi_summary

            sm.update(fdi_summary(result, s))
        (out / "summary.json").write_text(json.dumps(sm, indent=2) + "\n")
        (out / "scenario.toml").write_text(s.to_toml())
        if plot:
            from ftaic.plotting import plot_response

            plot_response(result, out / "response.png", [f.t_start for f in s.faults])
    except OSError as exc:
        raise FtaicError(
            f"--out: cannot write into {out} ({exc.strerror or exc}); choose another folder"
        ) from None
    typer.echo(
        f"wrote {out}/trajectory.csv, summary.json, scenario.toml"
        + (", response.png" if plot else "")
        + f" ({result.wall_time_s:.1f} s)"
    )


def _calibration_if_needed(s, source: str, reference: bool = False):
    """With the FDI on: the scenario's calibration file, the cache, or one computed now."""
    if not (s.fdi.enabled and s.fdi.method == "chebyshev"):
        return None
    from ftaic.diagnosis.calibration import calibration_for

    with _progress("calibrate") as bar:
        task = bar.add_task("calibrate", total=s.fdi.calibration_runs + s.fdi.threshold_runs)
        return calibration_for(
            s,
            progress=lambda done, total: bar.update(task, completed=done),
            announce=lambda text: typer.echo(text, err=True),
            reference=reference,
        )


@app.command()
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
    from ftaic.diagnosis.calibration import (
        cached_calibration_path,
        save_calibration,
    )
    from ftaic.diagnosis.calibration import calibrate as run_calibration

    counts = {"calibration_runs": runs}
    if threshold_runs is not None:
        counts["threshold_runs"] = threshold_runs
    s = s.updated({"fdi": {"enabled": True, **counts}})
    total = runs + s.fdi.threshold_runs
    with _progress(f"calibrate {s.name}") as bar:
        task = bar.add_task("calibrate", total=total)
        cal, meta = run_calibration(
            s,
            progress=lambda done, _t: bar.update(task, completed=done),
            workers=workers,
            reference=reference,
        )
    try:
        save_calibration(cal, meta, out)
    except OSError as exc:
        raise FtaicError(f"--out: cannot write {out} ({exc.strerror or exc})") from None
    save_calibration(cal, meta, cached_calibration_path(s))
    typer.echo(
        f"wrote {out}: moments ({s.fdi.moments}) from {runs} healthy runs; largest run-level "
        f"statistic max d2/n_r = {cal.union_level:.3g} over {s.fdi.threshold_runs} more runs"
    )


@app.command()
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
    _check_out(out)
    from ftaic.paper.reproduce import FAULT_SEEDS, HEALTHY_SEEDS
    from ftaic.paper.reproduce import reproduce as run

    fault_seeds = list(range(FAULT_SEEDS[0], FAULT_SEEDS[0] + seeds))
    healthy_seeds = list(range(HEALTHY_SEEDS[0], HEALTHY_SEEDS[0] + healthy_runs))
    with _progress("reproduce") as bar:
        tasks: dict[str, int] = {}

        def progress(stage: str, done: int, total: int) -> None:
            if stage not in tasks:
                if bar.disable:  # no terminal: one line per stage instead of a bar
                    typer.echo(f"{stage} ...", err=True)
                tasks[stage] = bar.add_task(stage, total=total)
            bar.update(tasks[stage], completed=done, description=stage)

        results = run(out, scenarios, fault_seeds, healthy_seeds, workers, progress, reference)
    typer.echo(
        f"wrote {out}/table1.csv, table1.md, report.md, results.json and 5 figures "
        f"({results['wall_time_s']:.0f} s)"
    )


@app.command()
def bench(
    json_out: Annotated[
        Path | None, typer.Option("--json", help="Also write the figures to this JSON file.")
    ] = None,
    scenario: Annotated[
        Path, typer.Option("--scenario", help="The run to time (u-AIC + F_p + F_v + GP + FDI).")
    ] = Path("scenarios/paper_encoder_fault.toml"),
    quick: Annotated[bool, typer.Option("--quick", help="Batches up to 100 runs only.")] = False,
) -> None:
    """Reference vs compiled path, batches, compile times, step API, memory (side by side)."""
    from ftaic.scenario import load_scenario

    load_scenario(scenario)  # a bad file fails fast, with its one-line message
    from rich.console import Console
    from rich.table import Table

    from ftaic.bench import bench as run
    from ftaic.bench import write_json

    err = Console(stderr=True)
    r = run(
        str(scenario),
        (1, 10, 100) if quick else (1, 10, 100, 1000),
        progress=lambda text: err.print(f"[dim]{text} ...[/dim]"),
    )
    table = Table(
        title=f"ftaic bench: {r['scenario']}, {r['steps']} steps, "
        f"{r['machine']['cpu']} ({r['machine']['cores']} cores)"
    )
    table.add_column("measure")
    table.add_column("value", justify="right")
    table.add_row(
        "reference path, one run",
        f"{r['reference_run_s']:.2f} s ({r['reference_us_per_step']:.0f} µs/step)",
    )
    table.add_row(
        "fast path, one run (1 core)",
        f"{r['fast_run_s'] * 1e3:.0f} ms ({r['fast_us_per_step']:.1f} µs/step)",
    )
    table.add_row("speed-up", f"{r['speedup']:.0f}×")
    table.add_row(
        "fast path, tabulated GP, no F, no record",
        f"{r['fast_table_run_s'] * 1e3:.0f} ms ({r['speedup_table']:.0f}× the reference)",
    )
    table.add_row(
        f"fast path, exact GP (N = {r['gp_points']}), no F, no record",
        f"{r['fast_exact_gp_run_s'] * 1e3:.0f} ms",
    )
    table.add_row("faster than real time", f"{r['real_time_factor_fast']:.0f}×")
    for row in r["batches"]:
        table.add_row(
            f"batch of {row['B']} (all cores, tabulated GP)", f"{row['runs_per_s']:.1f} runs/s"
        )
    table.add_row("runs per minute, all cores", f"{r['runs_per_min_all_cores']:.0f}")
    table.add_row("compile, cold cache", f"{r['compile_cold_s']:.1f} s")
    table.add_row("compile, warm cache", f"{r['compile_warm_s']:.2f} s")
    table.add_row("step API, per call", f"{r['step_api_us']:.1f} µs")
    table.add_row("peak memory", f"{r['peak_rss_mb']:.0f} MB")
    if "panda_fast_run_s" in r:
        table.add_row(
            f"Panda, one 20 s run with FDI (1 core, GP N = {r['panda_gp_points']})",
            f"{r['panda_fast_run_s'] * 1e3:.0f} ms ({r['panda_fast_us_per_step']:.1f} µs/step)",
        )
        table.add_row(
            "Panda, reference path",
            f"{r['panda_reference_us_per_step']:.0f} µs/step ({r['panda_speedup']:.0f}× slower)",
        )
        table.add_row(
            "Panda forward dynamics: compiled / pin.aba from Python",
            f"{r['panda_forward_dynamics_compiled_us']:.2f} / "
            f"{r['panda_aba_pinocchio_python_us']:.2f} µs",
        )
    else:
        table.add_row("Panda", str(r.get("panda", "skipped")))
    Console().print(table)
    if json_out is not None:
        write_json(r, json_out)


@app.command()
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
    _check_out(out)
    _make_out_dir(out)
    start = time.perf_counter()
    with _progress(f"campaign {c.name}") as bar:
        tasks: dict[str, Any] = {}

        def show(phase: str, done: int, total: int) -> None:
            if phase not in tasks:
                tasks[phase] = bar.add_task(phase, total=total)
            bar.update(tasks[phase], completed=done, total=total)

        try:
            df = run_campaign(c, out, workers=workers, dask=dask, resume=resume, progress=show)
            wall = time.perf_counter() - start
            meta = {"executor": dask or f"{workers or os.cpu_count()} local processes"}
            meta["wall time (this invocation)"] = f"{wall:.0f} s"
            write_outputs(out, df, c, meta)
        except KeyboardInterrupt:
            typer.echo(
                f"interrupted: finished trials are kept in {out / 'parts'}; run the same "
                "command with --resume to continue",
                err=True,
            )
            raise typer.Exit(130) from None
    failed = int((df["status"] != "ok").sum())
    typer.echo(
        f"wrote {out / 'trials.parquet'} ({df['trial'].nunique()} trials x "
        f"{len(c.variants)} variants, {failed} failed), summary.csv, report.md, figures/ "
        f"in {wall:.0f} s"
    )


def _check_format(value: str | None) -> str | None:
    from ftaic.config.schema_docs import FORMATS

    if value is not None and value not in FORMATS:
        expected = " or ".join(repr(name) for name in FORMATS)
        raise typer.BadParameter(f"got {value!r}; expected {expected}")
    return value


@app.command()
def schema(
    file_format: Annotated[
        str | None,
        typer.Argument(
            metavar="FORMAT",
            callback=_check_format,
            help="scenario or campaign (default: both).",
        ),
    ] = None,
    markdown: Annotated[
        bool, typer.Option("--markdown", help="Markdown, as in docs/scenario-format.md.")
    ] = False,
) -> None:
    """The scenario and campaign file formats: each key's type, default and meaning."""
    from ftaic.config.schema_docs import render_markdown, render_text

    render = render_markdown if markdown else render_text
    typer.echo(render(file_format), nl=False)


def _one_line(text: str) -> str:
    return " ".join(text.split())


def _show_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: TextIO | None = None,
    line: str | None = None,
    source: str | None = None,
) -> None:
    """Warnings (e.g. a gradient step close to unstable) as one line on stderr."""
    text = _one_line(str(message))
    typer.echo(f"warning: {text if source is None else _name_source(text, source)}", err=True)


def _run(argv: list[str] | None) -> int:
    try:
        code = app(args=argv, prog_name="ftaic", standalone_mode=False)
    except FtaicError as exc:
        typer.echo(f"error: {_one_line(str(exc))}", err=True)
        return 2
    except typer.TyperException as exc:  # usage errors: bad option value, missing argument
        message = _one_line(exc.format_message())
        if message:  # empty: no arguments at all, the help was printed
            ctx = getattr(exc, "ctx", None)
            hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
            typer.echo(f"error: {message}{hint}", err=True)
        return exc.exit_code
    except typer.Abort:
        typer.echo("aborted", err=True)
        return 1
    except Exception:
        traceback.print_exc()
        typer.echo(
            "error: internal error in ftaic (a bug): please report the traceback above", err=True
        )
        return 1
    return code if isinstance(code, int) else 0


def main(argv: list[str] | None = None) -> None:
    """Entry point (``argv`` defaults to ``sys.argv[1:]``). Exit codes
    (docs/conventions.md#command-line-and-exit-codes): 0 ok; 2 user error (bad scenario file,
    option or argument: one line on stderr, no traceback); 1 internal error (a bug: the
    traceback is printed)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", module="sklearn")
        warnings.showwarning = _show_warning
        code = _run(argv)
    sys.exit(code)


if __name__ == "__main__":  # pragma: no cover
    main()
