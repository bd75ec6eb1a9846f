"""The scenario and campaign file formats, generated from the schema: every section, every key
with its type, default and description (``ftaic schema``, ``docs/scenario-format.md``).

The descriptions are the fields' ``Field(description=...)``, the sections' texts their
models' docstrings; nothing here is written by hand about a field, so the document cannot
drift from the code. ``tests/test_schema_docs.py`` fails when the committed
``docs/scenario-format.md`` differs from :func:`render_markdown`.
"""

from __future__ import annotations

import inspect
import json
import re
import textwrap
import types
import typing
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Annotated, Any, Literal

import annotated_types
from pydantic import AfterValidator, BaseModel
from pydantic.fields import FieldInfo

from ftaic.config.campaign_schema import CampaignFile, _ordered
from ftaic.config.scenario_schema import Scenario

#: the formats ``ftaic schema`` knows: name -> (root model, title)
FORMATS: dict[str, tuple[type[BaseModel], str]] = {
    "scenario": (Scenario, "Scenario files"),
    "campaign": (CampaignFile, "Campaign files"),
}
REGENERATE = "ftaic schema --markdown > docs/scenario-format.md"
#: line width of the terminal format
_WIDTH = 96


@dataclass(frozen=True)
class FieldDoc:
    """One key of a section."""

    key: str
    type: str
    #: the default as TOML, or "required", "optional" (omitted: None), "table" (a section)
    default: str
    description: str


@dataclass(frozen=True)
class SectionDoc:
    """One table of a file: ``top level``, ``[simulation]``, ``[[targets]]``, ..."""

    header: str
    text: str
    fields: tuple[FieldDoc, ...]


def sections(root: type[BaseModel]) -> list[SectionDoc]:
    """The sections of a file format, the top level first, then depth-first in field order."""
    return list(_walk(root, "", "top level"))


def _walk(model: type[BaseModel], path: str, header: str) -> Iterator[SectionDoc]:
    fields = tuple(_field_doc(name, info) for name, info in model.model_fields.items())
    yield SectionDoc(header, _doc_text(model), fields)
    for name, info in model.model_fields.items():
        sub, many = _section_model(info.annotation)
        if sub is not None:
            sub_path = f"{path}.{name}" if path else name
            yield from _walk(sub, sub_path, f"[[{sub_path}]]" if many else f"[{sub_path}]")


def _section_model(annotation: Any) -> tuple[type[BaseModel] | None, bool]:
    """The model of a sub-table (and whether it is a list of tables), else (None, False)."""
    annotation = _strip(annotation)
    many = typing.get_origin(annotation) is list
    if many:
        annotation = _strip(typing.get_args(annotation)[0])
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation, many
    return None, False


def _strip(annotation: Any) -> Any:
    """``X`` of ``Annotated[X, ...]`` and of ``X | None``."""
    while True:
        if typing.get_origin(annotation) is Annotated:
            annotation = typing.get_args(annotation)[0]
            continue
        members = _union_members(annotation)
        if members is None or len([m for m in members if m is not type(None)]) != 1:
            return annotation
        annotation = next(m for m in members if m is not type(None))


def _union_members(annotation: Any) -> tuple[Any, ...] | None:
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        return typing.get_args(annotation)
    return None


def _doc_text(model: type[BaseModel]) -> str:
    """A model's docstring as plain paragraphs (without a leading ``[section]``: of its own)."""
    text = inspect.cleandoc(model.__doc__ or "")
    text = re.sub(r"^``[^`]+``: ", "", text)
    text = re.sub(r":\w+:`~?([^`]+)`", r"`\1`", text)  # :func:`x` -> `x`
    text = text.replace("``", "`")
    paragraphs = [" ".join(p.split()) for p in text.split("\n\n")]
    return "\n\n".join(_capitalised(p) for p in paragraphs if p)


def _capitalised(paragraph: str) -> str:
    """A paragraph that starts with a word (not a symbol such as ``f*`` or ``ψ_s``) in capitals."""
    if re.match(r"[a-z][a-z']* ", paragraph):
        return paragraph[0].upper() + paragraph[1:]
    return paragraph


def _field_doc(name: str, info: FieldInfo) -> FieldDoc:
    sub, many = _section_model(info.annotation)
    if sub is not None:
        kind = "list of tables" if many else "table"
        optional = _union_members(info.annotation) is not None
        default = "optional" if optional else ("required" if _required(info) else "table")
        return FieldDoc(name, kind, default, info.description or "")
    return FieldDoc(
        name, _type(info.annotation, info.metadata), _default(info), info.description or ""
    )


def _required(info: FieldInfo) -> bool:
    """Required, or a list that must not stay empty (e.g. ``targets``)."""
    if info.is_required():
        return True
    min_len = next(
        (m.min_length for m in info.metadata if isinstance(m, annotated_types.MinLen)), 0
    )
    return min_len > 0 and info.get_default(call_default_factory=True) == []


def _default(info: FieldInfo) -> str:
    if _required(info):
        return "required"
    value = info.get_default(call_default_factory=True)
    if value is None:
        return "optional"
    return toml_value(value)


def toml_value(value: Any) -> str:
    """A default as it is written in a TOML file."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items()) + "}"
    return repr(value)


# -- types -------------------------------------------------------------------------------

_WORDS = {float: "number", int: "integer", str: "string", bool: "boolean"}
_PLURALS = ("number", "integer", "string", "boolean", "list", "table")


def _type(annotation: Any, metadata: list[Any] | tuple[Any, ...] = ()) -> str:
    """A field's type as people read it: ``number > 0``, ``list of 2 numbers``, ``"a" | "b"``."""
    if typing.get_origin(annotation) is Annotated:
        base, *extra = typing.get_args(annotation)
        return _type(base, [*metadata, *_flatten(extra)])
    members = _union_members(annotation)
    if members is not None:
        shown = [_type(m) for m in members if m is not type(None)]
        return " or ".join(shown)
    origin = typing.get_origin(annotation)
    if origin is Literal:
        return " | ".join(json.dumps(v) for v in typing.get_args(annotation))
    if origin is list:
        return _list_type(typing.get_args(annotation)[0], metadata)
    if origin is dict:
        return "table"
    word = _WORDS.get(annotation, getattr(annotation, "__name__", str(annotation)))
    return word + _bounds(metadata)


def _flatten(metadata: list[Any]) -> list[Any]:
    """``Field(...)`` inside ``Annotated`` carries its constraints in its own metadata."""
    out: list[Any] = []
    for m in metadata:
        out.extend(m.metadata if isinstance(m, FieldInfo) else [m])
    return out


def _bounds(metadata: list[Any] | tuple[Any, ...]) -> str:
    low = next(
        (m for m in metadata if isinstance(m, annotated_types.Gt | annotated_types.Ge)), None
    )
    high = next(
        (m for m in metadata if isinstance(m, annotated_types.Lt | annotated_types.Le)), None
    )
    if low is not None and high is not None:
        left = "(" if isinstance(low, annotated_types.Gt) else "["
        right = ")" if isinstance(high, annotated_types.Lt) else "]"
        lo = low.gt if isinstance(low, annotated_types.Gt) else low.ge
        hi = high.lt if isinstance(high, annotated_types.Lt) else high.le
        return f" in {left}{lo}, {hi}{right}"
    if low is not None:
        return f" > {low.gt}" if isinstance(low, annotated_types.Gt) else f" >= {low.ge}"
    if high is not None:
        return f" < {high.lt}" if isinstance(high, annotated_types.Lt) else f" <= {high.le}"
    return ""


def _list_type(item: Any, metadata: list[Any] | tuple[Any, ...]) -> str:
    min_len = next((m.min_length for m in metadata if isinstance(m, annotated_types.MinLen)), None)
    max_len = next((m.max_length for m in metadata if isinstance(m, annotated_types.MaxLen)), None)
    items = _plural(_type(item))
    if min_len is not None and min_len == max_len:
        text = f"list of {min_len} {items}"
    elif min_len:
        text = f"list of at least {min_len} {items}"
    else:
        text = f"list of {items}"
    ordered = any(isinstance(m, AfterValidator) and m.func is _ordered for m in metadata)
    return text + (" (low <= high)" if ordered else "")


def _plural(text: str) -> str:
    word, _, rest = text.partition(" ")
    if word in _PLURALS:
        return f"{word}s" + (f" {rest}" if rest else "")
    return f"({text})"


# -- rendering -------------------------------------------------------------------------


def _formats(which: str | None) -> list[str]:
    return list(FORMATS) if which is None else [which]


def render_text(which: str | None = None) -> str:
    """The format(s) for a terminal: each section, each ``key: type = default`` and what it does."""
    lines: list[str] = []
    for name in _formats(which):
        root, title = FORMATS[name]
        lines += [title, "=" * len(title), ""]
        for sec in sections(root):
            lines.append(sec.header)
            for paragraph in sec.text.split("\n\n"):
                lines += [*_wrap(paragraph, "  "), ""]
            for f in sec.fields:
                lines += _wrap(f"{f.key}: {f.type}{_text_default(f.default)}", "  ", "      ")
                lines += _wrap(f.description, "      ")
            lines.append("")
    return "\n".join(lines).rstrip("\n") + "\n"


def _wrap(text: str, indent: str, later: str | None = None) -> list[str]:
    return textwrap.wrap(
        text,
        width=_WIDTH,
        initial_indent=indent,
        subsequent_indent=indent if later is None else later,
        break_long_words=False,
        break_on_hyphens=False,
    )


def _text_default(default: str) -> str:
    if default in ("required", "optional"):
        return f" ({default})"
    return "" if default == "table" else f" = {default}"


def render_markdown(which: str | None = None) -> str:
    """The format(s) as Markdown: ``docs/scenario-format.md`` is ``render_markdown()``."""
    lines = [
        "# Scenario and campaign file formats",
        "",
        "Generated from the schema (`ftaic.config`: each field's description, each section's "
        f"docstring); do not edit by hand. Regenerate: `{REGENERATE}`. In a terminal: "
        "`ftaic schema scenario`, `ftaic schema campaign`.",
        "",
        "Both formats are TOML. Unknown keys are errors; every error is one line naming the "
        "file, the key, the value received and what is expected. A key that is not written "
        "takes its default; `optional` keys have none (omitting them means what the "
        "description says). Units: angles rad, positions m, times s, torques N·m.",
        "",
    ]
    for name in _formats(which):
        root, title = FORMATS[name]
        lines += [f"## {title}", ""]
        for sec in sections(root):
            lines += [f"### `{sec.header}`" if sec.header != "top level" else "### Top level", ""]
            lines += [*(p + "\n" for p in sec.text.split("\n\n") if p)]
            for f in sec.fields:
                if f.default in ("required", "optional"):
                    shown = f", {f.default}"
                else:
                    shown = "" if f.default == "table" else f", default `{f.default}`"
                lines.append(f"- `{f.key}` ({f.type}{shown}): {f.description}")
            lines.append("")
    return "\n".join(lines).rstrip("\n") + "\n"
