"""Writing output files so that none is ever left cut short (issue #13): each is written to
a temporary name beside it and renamed into place, which is atomic on one file system; a
write that fails (a full disk, a file-size limit, Ctrl-C) leaves the earlier file, if any,
and no temporary."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path


def write_atomically(path: Path, write: Callable[[Path], object]) -> None:
    """``write(tmp)`` to ``.<name>.tmp<pid><suffix>`` beside ``path``, then rename it to
    ``path`` (the suffix is kept: writers such as matplotlib read the format from it)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text_atomically(path: Path, text: str) -> None:
    """:func:`write_atomically` of a text file (UTF-8)."""
    write_atomically(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))
