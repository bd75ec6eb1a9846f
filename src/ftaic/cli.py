"""The ``ftaic`` command line: parse, load, call one library function, write files.

Exit codes (docs/conventions.md#command-line-and-exit-codes): 0 ok, 2 user error (bad file,
bad option), 1 internal error.

Each command is a module of :mod:`ftaic.commands` (what they share is in
:mod:`ftaic.commands.common`); this module registers them on the Typer app, in the order
``ftaic --help`` lists them, and turns errors into exit codes.
"""

from __future__ import annotations

import sys
import traceback
import warnings
from typing import Annotated

import typer

from ftaic import __version__
from ftaic.commands.bench import bench
from ftaic.commands.calibrate import calibrate
from ftaic.commands.campaign import campaign
from ftaic.commands.common import one_line, show_warning
from ftaic.commands.reproduce import reproduce
from ftaic.commands.schema import schema
from ftaic.commands.simulate import simulate
from ftaic.errors import FtaicError

__all__ = ["app", "bench", "calibrate", "campaign", "main", "reproduce", "schema", "simulate"]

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


for _command in (simulate, calibrate, reproduce, bench, campaign, schema):
    app.command()(_command)


def _run(argv: list[str] | None) -> int:
    try:
        code = app(args=argv, prog_name="ftaic", standalone_mode=False)
    except FtaicError as exc:
        typer.echo(f"error: {one_line(str(exc))}", err=True)
        return 2
    except typer.TyperException as exc:  # usage errors: bad option value, missing argument
        message = one_line(exc.format_message())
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
        warnings.showwarning = show_warning
        code = _run(argv)
    sys.exit(code)


if __name__ == "__main__":  # pragma: no cover
    main()
