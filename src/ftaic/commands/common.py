"""What the commands share: the progress bar, option checks, the output folder, and warnings
and messages as one line naming the file."""

from __future__ import annotations

from pathlib import Path
from typing import TextIO

import typer

from ftaic.errors import FtaicError


def progress_bar(label: str):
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


def check_every(value: int) -> int:
    if value < 1:
        raise typer.BadParameter(f"got {value}; expected an integer >= 1 (write every K-th step)")
    return value


def check_seed(value: int | None) -> int | None:
    if value is not None and value < 0:
        raise typer.BadParameter(f"got {value}; expected an integer >= 0")
    return value


def check_out(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise FtaicError(f"--out: got {out}; it is a file, expected a folder")


def check_cache_dir() -> None:
    """Before any work: the cache folder (``FTAIC_CACHE_DIR``) must be a folder or creatable
    as one, so a run is not thrown away at its first cache write (a cache that exists but
    cannot be written is said and skipped then: :func:`ftaic.gp.write_to_cache`)."""
    from ftaic.gp import cache_dir

    path = cache_dir()
    for part in (path, *path.parents):
        if part.exists():
            if not part.is_dir():
                raise FtaicError(
                    f"FTAIC_CACHE_DIR: got {path}; {part} is a file, not a folder: set "
                    "FTAIC_CACHE_DIR to a folder (or unset it for ~/.cache/ftaic)"
                )
            return


def make_out_dir(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise FtaicError(f"--out: got {out}; it is a file, expected a folder") from None
    except OSError as exc:
        raise FtaicError(
            f"--out: got {out}; cannot create the folder ({exc.strerror or exc}); choose another"
        ) from None


def name_source(text: str, path: str) -> str:
    """The library names a scenario built without a file name 'scenario': name the file."""
    prefix = "scenario: "
    return f"{path}: {text[len(prefix) :]}" if text.startswith(prefix) else text


def one_line(text: str) -> str:
    return " ".join(text.split())


def show_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: TextIO | None = None,
    line: str | None = None,
    source: str | None = None,
) -> None:
    """Warnings (e.g. a gradient step close to unstable) as one line on stderr."""
    text = one_line(str(message))
    typer.echo(f"warning: {text if source is None else name_source(text, source)}", err=True)
