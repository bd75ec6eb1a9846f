"""``ftaic schema``: the scenario and campaign file formats."""

from __future__ import annotations

from typing import Annotated

import typer


def _check_format(value: str | None) -> str | None:
    from ftaic.config.schema_docs import FORMATS

    if value is not None and value not in FORMATS:
        expected = " or ".join(repr(name) for name in FORMATS)
        raise typer.BadParameter(f"got {value!r}; expected {expected}")
    return value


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
