"""The ``ftaic`` command line: parse, load, call one library function, write files.

Exit codes (SPEC §11): 0 ok, 2 user error (bad file, bad option), 1 internal error.
"""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path
from typing import Annotated

import typer

from ftaic import __version__
from ftaic.errors import FtaicError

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
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    progress = Progress(
        TextColumn(label),
        BarColumn(),
        TextColumn("{task.percentage:>3.0f}%"),
        TimeRemainingColumn(),
        transient=True,
    )
    return progress


@app.command()
def simulate(
    scenario: Annotated[Path, typer.Argument(help="Scenario TOML file (SPEC §10).")],
    out: Annotated[Path, typer.Option("--out", help="Output folder.")],
    seed: Annotated[
        int | None, typer.Option("--seed", help="Override the scenario's seed.")
    ] = None,
    plot: Annotated[bool, typer.Option("--plot", help="Also write response.png.")] = False,
    every: Annotated[int, typer.Option("--every", min=1, help="Write every K-th step.")] = 1,
) -> None:
    """Run one scenario; write trajectory.csv, summary.json, scenario.toml (and response.png)."""
    from ftaic.metrics import summary
    from ftaic.scenario import load_scenario
    from ftaic.sim.closed_loop import simulate as run

    s = load_scenario(scenario)
    if seed is not None and seed < 0:
        raise FtaicError(f"--seed: got {seed}; expected a seed >= 0")
    used_seed = s.simulation.seed if seed is None else seed
    s = s.updated({"simulation": {"seed": used_seed}})
    out.mkdir(parents=True, exist_ok=True)
    with _progress(f"simulate {s.name}") as bar:
        task = bar.add_task("run", total=s.n_steps)
        result = run(s, progress=lambda k, total: bar.update(task, completed=k))
    result.to_frame(every).to_csv(out / "trajectory.csv", index=False, float_format="%.10g")
    (out / "summary.json").write_text(json.dumps(summary(result), indent=2) + "\n")
    (out / "scenario.toml").write_text(s.to_toml())
    if plot:
        from ftaic.plotting import plot_response

        plot_response(result, out / "response.png", [f.t_start for f in s.faults])
    typer.echo(
        f"wrote {out}/trajectory.csv, summary.json, scenario.toml"
        + (", response.png" if plot else "")
        + f" ({result.wall_time_s:.1f} s)"
    )


def main() -> None:
    """Entry point: user errors are one line on stderr and exit code 2; usage errors too."""
    warnings.filterwarnings("ignore", module="sklearn")
    try:
        app()  # standalone: usage errors print one line and exit 2
    except FtaicError as exc:
        typer.echo(f"error: {exc}", err=True)
        sys.exit(2)


if __name__ == "__main__":  # pragma: no cover
    main()
