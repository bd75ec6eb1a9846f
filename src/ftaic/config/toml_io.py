"""Reading and writing TOML files; every problem reading one is a one-line ``ConfigError``."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import tomli_w
from pydantic import BaseModel

from ftaic.errors import ConfigError


def read_toml(path: Path, what: str, *, permission_hint: bool = True) -> dict[str, Any]:
    """The table of the TOML file ``path``, a ``what`` file ("scenario", "campaign") in the
    messages: a missing file, a directory, a file that is not UTF-8 or not valid TOML.

    ``permission_hint``: an unreadable file says "permission denied; make the ... file
    readable" (scenario files); without it, the generic "cannot read" line (campaign files)."""
    raw = _read_bytes(path, what, permission_hint)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(
            f"{path}: line {line}: not UTF-8 text (got byte 0x{raw[exc.start]:02x}); "
            "save the file with UTF-8 encoding"
        ) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        reason = " ".join(str(exc).split())
        raise ConfigError(f"{path}: not valid TOML: {reason}; fix the syntax there") from None


def _read_bytes(path: Path, what: str, permission_hint: bool) -> bytes:
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such {what} file; check the path") from None
    except IsADirectoryError:
        raise ConfigError(
            f"{path}: is a directory, not a {what} file; give the path of a .toml file"
        ) from None
    except PermissionError as exc:
        if permission_hint:
            raise ConfigError(f"{path}: permission denied; make the {what} file readable") from None
        raise ConfigError(_cannot_read(path, what, exc)) from None
    except OSError as exc:
        raise ConfigError(_cannot_read(path, what, exc)) from None


def _cannot_read(path: Path, what: str, exc: OSError) -> str:
    reason = exc.strerror or str(exc)
    return f"{path}: cannot read the {what} file ({reason}); check the path"


def drop_none(obj: Any) -> Any:
    """``obj`` without the keys whose value is None (TOML has no null: an omitted key is the
    default, which is None for every optional field)."""
    if isinstance(obj, dict):
        return {k: drop_none(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, list):
        return [drop_none(v) for v in obj]
    return obj


def model_to_toml(model: BaseModel) -> str:
    """The TOML text of a scenario or campaign (loading it again gives the same model)."""
    return tomli_w.dumps(drop_none(model.model_dump()))
