"""``ftaic simulate``: one scenario → trajectory.csv, summary.json, scenario.toml (response.png)."""

from __future__ import annotations

import functools
import json
import warnings
from pathlib import Path
from typing import Annotated

import typer

from ftaic.commands.common import (
    check_cache_dir,
    check_every,
    check_out,
    check_seed,
    make_out_dir,
    name_source,
    progress_bar,
    show_warning,
)
from ftaic.errors import ConfigError, FtaicError
from ftaic.files import write_atomically


def simulate(
    scenario: Annotated[
        Path, typer.Argument(help="Scenario TOML file (docs/conventions.md#scenario-files).")
    ],
    out: Annotated[Path, typer.Option("--out", help="Output folder.")],
    seed: Annotated[
        int | None,
        typer.Option("--seed", callback=check_seed, help="Override the scenario's seed (>= 0)."),
    ] = None,
    plot: Annotated[bool, typer.Option("--plot", help="Also write response.png.")] = False,
    every: Annotated[
        int, typer.Option("--every", callback=check_every, help="Write every K-th step (>= 1).")
    ] = 1,
    reference: Annotated[
        bool,
        typer.Option("--reference", help="Run the NumPy reference path, not the compiled one."),
    ] = False,
    no_fdi: Annotated[
        bool,
        typer.Option(
            "--no-fdi", help="Run with the scenario's [fdi] off: no detector, no calibration."
        ),
    ] = False,
) -> None:
    """Run one scenario; write trajectory.csv, summary.json, scenario.toml (and response.png)."""
    from ftaic.scenario import load_scenario

    s = load_scenario(scenario)  # before the heavy imports: a bad file fails fast
    used_seed = s.simulation.seed if seed is None else seed
    # scenario.toml records the run as made: the seed used, and the detector off with --no-fdi
    changes: dict = {"simulation": {"seed": used_seed}}
    if no_fdi:
        changes["fdi"] = {"enabled": False}
    s = s.updated(changes)

    from ftaic.simulation import simulate as run

    check_out(out)
    check_cache_dir()
    calibration = _calibration_if_needed(s, str(scenario), reference)
    with warnings.catch_warnings(), progress_bar(f"simulate {s.name}") as bar:
        warnings.showwarning = functools.partial(show_warning, source=str(scenario))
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
            raise ConfigError(name_source(str(exc), str(scenario))) from None
    make_out_dir(out)
    sm = _write_outputs(result, s, out, every, plot)
    typer.echo(
        f"wrote {out}/trajectory.csv, summary.json, scenario.toml"
        + (", response.png" if plot else "")
        + f" ({result.wall_time_s:.1f} s)"
    )
    if sm["non_finite_time"] is not None:  # never a quiet "no detection" (exit code 3)
        typer.echo(
            f"error: the run went non-finite at t = {sm['non_finite_time']:g} s (the arm's "
            "state or the belief); its outputs are written, summary.json non_finite_time",
            err=True,
        )
        raise typer.Exit(3)


def _write_outputs(result, s, out: Path, every: int, plot: bool) -> dict:  # noqa: ANN001
    """trajectory.csv, summary.json, scenario.toml (and response.png), each through a
    temporary name; returns the summary. A failed write is one line (exit 2)."""
    from ftaic.metrics import summary

    try:
        frame = result.to_frame(every)
        write_atomically(out / "trajectory.csv",
                         lambda p: frame.to_csv(p, index=False, float_format="%.10g"))  # fmt: skip
        sm = summary(result)
        if s.fdi.enabled:
            from ftaic.diagnosis.evaluation import fdi_summary

            sm.update(fdi_summary(result, s))
        text = json.dumps(sm, indent=2) + "\n"
        write_atomically(out / "summary.json", lambda p: p.write_text(text))
        write_atomically(out / "scenario.toml", lambda p: p.write_text(s.to_toml()))
        if plot:
            from ftaic.plotting import plot_response

            plot_response(result, out / "response.png", [f.t_start for f in s.faults])
    except OSError as exc:
        raise FtaicError(
            f"--out: cannot write into {out} ({exc.strerror or exc}); choose another folder"
        ) from None
    return sm


def _calibration_if_needed(s, source: str, reference: bool = False):
    """With the FDI on: the scenario's calibration file, the cache, or one computed now."""
    if not (s.fdi.enabled and s.fdi.method == "chebyshev"):
        return None
    from ftaic.calibration import calibration_for

    with progress_bar("calibrate") as bar:
        task = bar.add_task("calibrate", total=s.fdi.calibration_runs + s.fdi.threshold_runs)
        return calibration_for(
            s,
            progress=lambda done, total: bar.update(task, completed=done, total=total),
            announce=lambda text: typer.echo(text, err=True),
            reference=reference,
        )
