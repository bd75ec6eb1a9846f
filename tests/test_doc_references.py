"""References in the code and the docs point at things that exist in the repository.

Scanned: every .py, .md and .toml file under src/ and tests/, the docs pages (docs/*.md),
README.md, benchmarks/README.md and the shipped scenario and campaign files. Checked:

* every repository path (under docs/, tests/, scenarios/, campaigns/, benchmarks/ or src/ftaic/,
  and module paths such as ftaic/linalg.py, which live under src/) names an existing file or
  folder; a glob such as scenarios/paper_*.toml must match one;
* every relative Markdown link of a docs page resolves;
* every anchor after a Markdown page (page.md#anchor) is the GitHub anchor of one of that
  page's headings;
* no file outside an explicit, shrinking allow-list cites the internal design note by section
  (the conventions it fixed are in docs/conventions.md);
* no library module calls matplotlib.use, which would change the backend of every program that
  imports ftaic.
"""

from __future__ import annotations

import re
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
THIS_FILE = Path(__file__).resolve()

#: the citation of the internal design note that docs/conventions.md replaces
SPEC_CITATION = "SPEC §"


#: a repository path: a top-level folder and what follows, with an optional #anchor
REPO_PATH = re.compile(
    r"(?<![\w./-])"
    r"((?:docs|tests|scenarios|campaigns|benchmarks)/[\w./*-]*|src/ftaic(?:/[\w./*-]*)?)"
    r"(#[\w-]+)?"
)
#: a module path written without its src/ prefix (ftaic/fast/loop.py)
MODULE_PATH = re.compile(r"(?<![\w./-])(ftaic/[\w/]+\.py)\b")
#: a Markdown link or image: [text](target)
MD_LINK = re.compile(r"\]\(([^()\s]+)\)")
HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")


def scanned_files() -> list[Path]:
    files: list[Path] = []
    for top in ("src", "tests"):
        files += [
            p
            for p in sorted((ROOT / top).rglob("*"))
            if p.suffix in {".py", ".md", ".toml"} and "__pycache__" not in p.parts
        ]
    files += sorted((ROOT / "docs").glob("*.md"))
    files += [ROOT / "README.md", ROOT / "benchmarks" / "README.md"]
    files += sorted((ROOT / "scenarios").glob("*.toml"))
    files += sorted((ROOT / "campaigns").glob("*.toml"))
    return files


def rel(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def github_anchor(heading: str) -> str:
    """The anchor GitHub gives a heading: lower case, link targets and punctuation dropped
    (letters, digits, '_', '-' and spaces kept), each space a '-'."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading).lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


@cache
def anchors_of(page: Path) -> frozenset[str]:
    """Every heading anchor of a Markdown page (repeated headings get -1, -2, ...)."""
    seen: dict[str, int] = {}
    out: set[str] = set()
    fenced = False
    for line in page.read_text(encoding="utf-8").splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
            continue
        m = None if fenced else HEADING.match(line)
        if m is None:
            continue
        base = github_anchor(m.group(2))
        count = seen.get(base, 0)
        seen[base] = count + 1
        out.add(base if count == 0 else f"{base}-{count}")
    return frozenset(out)


def references(path: Path) -> list[tuple[str, Path, str | None]]:
    """(reference as written, the path it names, its anchor or None) of one file."""
    text = path.read_text(encoding="utf-8")
    found: list[tuple[str, Path, str | None]] = []
    for m in REPO_PATH.finditer(text):
        target = m.group(1).rstrip(".")
        anchor = m.group(2)[1:] if m.group(2) else None
        found.append((m.group(0), ROOT / target, anchor))
    for m in MODULE_PATH.finditer(text):
        found.append((m.group(1), ROOT / "src" / m.group(1), None))
    if path.suffix == ".md":
        for m in MD_LINK.finditer(text):
            link = m.group(1)
            if re.match(r"^[a-z][a-z0-9+.-]*:", link):  # http:, https:, mailto:
                continue
            target, _, anchor = link.partition("#")
            resolved = (path.parent / target) if target else path
            found.append((link, resolved, anchor or None))
    return found


def _exists(target: Path) -> bool:
    if any(ch in target.name for ch in "*?["):
        return any(target.parent.glob(target.name))
    return target.exists()


def _problems() -> list[str]:
    problems = []
    for path in scanned_files():
        for written, target, anchor in references(path):
            if not _exists(target):
                problems.append(f"{rel(path)}: {written}: no such file or folder")
            elif anchor is not None and target.suffix == ".md":
                if anchor not in anchors_of(target.resolve()):
                    problems.append(f"{rel(path)}: {written}: no heading with anchor #{anchor}")
    return problems


def test_github_anchor_of_headings_of_this_repository():
    assert github_anchor("The authors' 2-DOF example") == "the-authors-2-dof-example"
    assert github_anchor("Plant, timing, randomness") == "plant-timing-randomness"
    assert github_anchor("Measured (α = 0.05, run-level on)") == "measured-α--005-run-level-on"
    assert (
        github_anchor("Variants of `campaigns/paper_mc.toml`")
        == "variants-of-campaignspaper_mctoml"
    )


def test_the_scan_sees_references():
    """The patterns find what they should (a broken pattern would pass every other test)."""
    refs = {written for written, _, _ in references(ROOT / "src" / "ftaic" / "vocabulary.py")}
    assert "docs/conventions.md" in refs
    md = {written for written, _, _ in references(ROOT / "docs" / "decisions.md")}
    assert "conventions.md#control-timing" in md and "tests/test_gp.py" in md


def test_every_referenced_file_and_anchor_exists():
    problems = _problems()
    assert not problems, "references to missing files or anchors:\n" + "\n".join(problems)


def test_no_spec_citations():
    offenders = []
    for path in scanned_files():
        if path == THIS_FILE:
            continue
        for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if SPEC_CITATION in line:
                offenders.append(f"{rel(path)}:{i}: {line.strip()}")
    assert not offenders, (
        "cite docs/conventions.md#<section> instead of the design note:\n" + "\n".join(offenders)
    )


def test_library_leaves_the_matplotlib_backend_alone():
    calls = [
        f"{rel(p)}:{i}"
        for p in sorted((ROOT / "src" / "ftaic").rglob("*.py"))
        for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
        if "matplotlib.use(" in line
    ]
    assert not calls, "library modules must not switch the matplotlib backend: " + ", ".join(calls)
