"""The file formats are documented from the schema itself: every field of the scenario and
campaign models has a one-line description, docs/scenario-format.md is what the generator
writes, and ``ftaic schema`` prints it (exit 2 and one line for an unknown format)."""

from __future__ import annotations

import typing

import pytest
from pydantic import BaseModel

from ftaic import cli
from ftaic.config.schema_docs import FORMATS, REGENERATE, render_markdown, sections

from .conftest import ROOT

DOC = ROOT / "docs" / "scenario-format.md"


def _models(root: type[BaseModel]) -> list[type[BaseModel]]:
    """Every model reachable from ``root`` through its fields (sections, lists of tables)."""
    found: list[type[BaseModel]] = []

    def visit(annotation: object) -> None:
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):
            if annotation in found:
                return
            found.append(annotation)
            for info in annotation.model_fields.values():
                visit(info.annotation)
        for arg in typing.get_args(annotation):
            visit(arg)

    visit(root)
    return found


@pytest.mark.parametrize("file_format", list(FORMATS))
def test_every_field_has_a_one_line_description(file_format: str):
    root, _ = FORMATS[file_format]
    missing = [
        f"{model.__name__}.{name}"
        for model in _models(root)
        for name, info in model.model_fields.items()
        if not info.description or "\n" in info.description
    ]
    assert not missing, f"fields without a one-line Field(description=...): {missing}"


@pytest.mark.parametrize("file_format", list(FORMATS))
def test_every_section_is_documented(file_format: str):
    root, _ = FORMATS[file_format]
    models = _models(root)
    assert all(m.__doc__ for m in models), [m.__name__ for m in models if not m.__doc__]
    documented = sections(root)
    assert len(documented) >= len(models)  # every section, none left out
    assert all(sec.text and sec.fields for sec in documented)


def test_the_committed_format_document_is_the_generated_one():
    assert DOC.read_text(encoding="utf-8") == render_markdown(), (
        f"{DOC.relative_to(ROOT)} is out of date with the schema: regenerate it with "
        f"`{REGENERATE}` (from the repository's root) and commit it"
    )


def test_schema_command_prints_the_formats(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(["schema"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    for fragment in (
        "Scenario files",
        "Campaign files",
        "[simulation]",
        "  duration: number > 0 = 20.0",
        "      length of the run (s)",
        '  integrator: "euler" | "semi_implicit" | "rk4" = "euler"',
        "[[targets]]",
        "  t: number >= 0 (required)",
        "[sensors.camera]",
        "  rate_hz: number > 0 (optional)",
        "[faults.magnitude.gain]",
        "[[variants]]",
        "  base: string (required)",
    ):
        assert fragment in out, fragment


@pytest.mark.parametrize(
    ("file_format", "present", "absent"),
    [("scenario", "[fdi.visual]", "[[variants]]"), ("campaign", "[[variants]]", "[fdi.visual]")],
)
def test_schema_command_prints_one_format(capsys, file_format: str, present: str, absent: str):
    with pytest.raises(SystemExit) as info:
        cli.main(["schema", file_format])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert present in out and absent not in out


def test_schema_command_writes_the_markdown_document(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(["schema", "--markdown"])
    assert info.value.code == 0
    assert capsys.readouterr().out == render_markdown()


def test_an_unknown_format_exits_2_with_one_line(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(["schema", "nonsense"])
    assert info.value.code == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("error: ") and "'nonsense'" in lines[0]
    assert "'scenario' or 'campaign'" in lines[0]
