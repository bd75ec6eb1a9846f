"""The trials-table section of ``docs/campaigns.md``, generated from the declaration
(:mod:`ftaic.campaign.columns`): one Markdown table per group of columns, an α'-swept family
on one line. ``python -m ftaic.campaign.columns_doc [docs/campaigns.md]`` rewrites the block
between :data:`BEGIN` and :data:`END`; ``tests/test_trials_schema.py`` fails when the
committed document differs from :func:`render_markdown`.
"""

from __future__ import annotations

import sys
from pathlib import Path

from ftaic.campaign.columns import ALPHAS, COLUMNS, SWEEPS, sweep_columns

DOC = Path("docs") / "campaigns.md"
REGENERATE = "python -m ftaic.campaign.columns_doc docs/campaigns.md"
BEGIN = "<!-- trials-table: begin (generated from ftaic.campaign.columns; do not edit) -->"
END = "<!-- trials-table: end -->"


def _rows(group: str) -> list[str]:
    rows = []
    seen: set[str] = set()
    for col in COLUMNS:
        if col.group != group or col.sweep in seen:
            continue
        name, text = f"`{col.name}`", col.description
        if col.sweep is not None:
            seen.add(col.sweep)
            names = [n for _, n in sweep_columns(col.sweep)]
            name = f"`{col.sweep}_a<α'>`"
            text = SWEEPS[col.sweep].description
            text += f" ({len(names)} columns, `{names[0]}` … `{names[-1]}`)"
        null = "yes" if col.nullable else "no"
        text = text.replace("|", "\\|")  # |x| in a table cell
        rows.append(f"| {name} | {col.type} | {null} | {col.unit or '–'} | {text} |")
    return rows


def render_markdown() -> str:
    """The generated block: one table per group of columns, in the table's order."""
    groups = list(dict.fromkeys(c.group for c in COLUMNS))
    alphas = ", ".join(f"{a:g}" for a in ALPHAS)
    lines = [
        BEGIN,
        "",
        f"{len(COLUMNS)} columns, in this order; α' ∈ {{{alphas}}} "
        f"(`ftaic.campaign.columns.ALPHAS`, the levels the trials sweep the detector at). Regenerate: `{REGENERATE}`.",
    ]
    for group in groups:
        lines += ["", f"**{group}**", ""]
        lines += ["| column | type | nullable | unit | meaning |", "|---|---|---|---|---|"]
        lines += _rows(group)
    lines += ["", END]
    return "\n".join(lines) + "\n"


def document_block(text: str) -> str:
    """The generated block of a document's text, from :data:`BEGIN` to :data:`END` and its
    line end."""
    start, end = text.find(BEGIN), text.find(END)
    if start < 0 or end < start:
        raise ValueError(f"no generated trials-table block ({BEGIN} … {END})")
    return text[start : end + len(END)] + "\n"


def update_document(path: Path = DOC) -> None:
    """Rewrite the generated block of ``path`` from the declaration."""
    text = path.read_text(encoding="utf-8")
    path.write_text(text.replace(document_block(text), render_markdown()), encoding="utf-8")


if __name__ == "__main__":  # pragma: no cover
    update_document(Path(sys.argv[1]) if len(sys.argv) > 1 else DOC)
