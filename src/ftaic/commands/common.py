"""What the commands share: the progress bar, option checks, the output folder, and warnings
and messages as one line naming the file."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any, TextIO

import typer

from ftaic.errors import FtaicError


def progress_bar(label: str):
    """Progress on stderr: on a terminal a bar per task, labelled ``label: task``; off one
    (a pipe, a log file) a line per tenth of a task that has run for 2 s or more, so that a
    long phase says what it does and a short command stays silent."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    console = Console(stderr=True)
    if not console.is_terminal:
        return ProgressLines(label)
    return LabelledBars(label, Progress(
        TextColumn("{task.description}", markup=False),
        BarColumn(),
        TextColumn("{task.percentage:>3.0f}%"),
        TimeRemainingColumn(),
        console=console,
        transient=True,
    ))  # fmt: skip


class LabelledBars:
    """rich's bars, each task's description prefixed with the command's label."""

    disable = False

    def __init__(self, label: str, progress: Any) -> None:  # noqa: ANN401 - a rich Progress
        self.label, self.progress = label, progress

    def __enter__(self) -> LabelledBars:
        self.progress.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self.progress.__exit__(*exc)

    def add_task(self, description: str, total: float | None = None) -> int:
        return self.progress.add_task(f"{self.label}: {description}", total=total)

    def update(self, task: int, completed: float | None = None, total: float | None = None,
               description: str | None = None) -> None:  # fmt: skip
        shown = None if description is None else f"{self.label}: {description}"
        self.progress.update(task, completed=completed, total=total, description=shown)


class ProgressLines:
    """The bars as log lines, ``ftaic: LABEL: TASK DONE/TOTAL (P %), T s``: a task's line
    comes at each tenth it reaches once it has run for ``after`` s, and at its end."""

    disable = True  # no bar (callers may print their own stage lines)

    def __init__(self, label: str, after: float = 2.0, clock=time.monotonic,  # noqa: ANN001
                 out: TextIO | None = None) -> None:  # fmt: skip
        self.label, self.after, self.clock, self.out = label, after, clock, out
        self.tasks: list[dict[str, Any]] = []

    def __enter__(self) -> ProgressLines:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def add_task(self, description: str, total: float | None = None) -> int:
        self.tasks.append({"description": description, "total": total, "done": 0.0,
                           "shown": -1, "start": self.clock()})  # fmt: skip
        return len(self.tasks) - 1

    def update(self, task: int, completed: float | None = None, total: float | None = None,
               description: str | None = None) -> None:  # fmt: skip
        t = self.tasks[task]
        for key, value in (("done", completed), ("total", total), ("description", description)):
            if value is not None:
                t[key] = value
        elapsed = self.clock() - t["start"]
        tenth = int(10 * t["done"] / t["total"]) if t["total"] else 0
        if elapsed >= self.after and tenth > t["shown"]:
            t["shown"] = tenth
            total_text = f"{t['total']:g}" if t["total"] else "?"
            print(f"ftaic: {self.label}: {t['description']} {t['done']:g}/{total_text} "
                  f"({10 * tenth} %), {elapsed:.0f} s", file=self.out or sys.stderr,
                  flush=True)  # fmt: skip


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
