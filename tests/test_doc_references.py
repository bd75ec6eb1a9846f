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

import pytest

ROOT = Path(__file__).resolve().parents[1]
THIS_FILE = Path(__file__).resolve()

#: the citation of the internal design note that docs/conventions.md replaces
SPEC_CITATION = "SPEC §"

#: Files that still cite the internal design note by section. Other developers are rewriting
#: them; whoever edits one replaces its citations with docs/conventions.md anchors and removes
#: it from this tuple (test_spec_allow_list_only_shrinks fails once a listed file is clean).
#: The tuple only shrinks and must end empty.
SPEC_ALLOWED: tuple[str, ...] = (
    "scenarios/authors_matlab_aic.toml",
    "scenarios/authors_matlab_aic_block.toml",
    "scenarios/authors_matlab_uaic.toml",
    "scenarios/paper_camera_fault.toml",
    "scenarios/paper_encoder_fault.toml",
    "scenarios/paper_healthy.toml",
    "src/ftaic/baselines/ukf.py",
    "src/ftaic/baselines/ukf_loop.py",
    "src/ftaic/campaign/spec.py",
    "src/ftaic/campaign/trial.py",
    "src/ftaic/diagnosis/calibration.py",
    "src/ftaic/diagnosis/evaluation.py",
    "src/ftaic/diagnosis/fdi.py",
    "src/ftaic/diagnosis/isolation.py",
    "src/ftaic/diagnosis/moments.py",
    "src/ftaic/diagnosis/threshold.py",
    "src/ftaic/fast/kernels.py",
    "src/ftaic/inference/aic.py",
    "src/ftaic/inference/base.py",
    "src/ftaic/inference/estimator.py",
    "src/ftaic/inference/free_energy.py",
    "src/ftaic/inference/pid.py",
    "src/ftaic/inference/uaic.py",
    "src/ftaic/scenario.py",
    "src/ftaic/sensors/camera.py",
    "src/ftaic/sensors/faults.py",
    "src/ftaic/sensors/noise.py",
    "src/ftaic/sensors/reading.py",
    "src/ftaic/sensors/suite.py",
    "src/ftaic/sim/build.py",
    "src/ftaic/sim/closed_loop.py",
    "src/ftaic/sim/result.py",
)

#: (file, reference) pairs known to name a missing file, in files other developers are
#: rewriting now. Fix the reference there and remove the pair (test_known_missing_are_still_
#: missing fails once it is fixed). Must end empty.
KNOWN_MISSING: tuple[tuple[str, str], ...] = (
    # the chain is checked against Pinocchio in tests/test_panda.py
    ("src/ftaic/fast/chain.py", "tests/test_fast_chain.py"),
)

#: a repository path: a top-level folder and what follows, with an optional #anchor
REPO_PATH = re.compile(
    r"(?<![\w./-])"
    r"((?:docs|tests|scenarios|campaigns|benchmarks)/[\w./*-]*|src/ftaic(?:/[\w./*-]*)?)"
    r"(#[\w-]+)?"
)
#: a module path written without its src/ prefix (ftaic/fast/kernels.py)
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
            if (rel(path), written) in KNOWN_MISSING:
                continue
            if path == THIS_FILE and written in {w for _, w in KNOWN_MISSING}:
                continue  # this file names them in KNOWN_MISSING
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


def test_known_missing_are_still_missing():
    """A fixed reference must leave KNOWN_MISSING."""
    for file, written in KNOWN_MISSING:
        refs = {w for w, _, _ in references(ROOT / file)}
        assert written in refs, f"{file} no longer cites {written}: remove it from KNOWN_MISSING"
        assert not (ROOT / written).exists(), f"{written} exists now: remove it from KNOWN_MISSING"


def test_no_spec_citations_outside_the_allow_list():
    offenders = []
    for path in scanned_files():
        if path == THIS_FILE or rel(path) in SPEC_ALLOWED:
            continue
        for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if SPEC_CITATION in line:
                offenders.append(f"{rel(path)}:{i}: {line.strip()}")
    assert not offenders, (
        "cite docs/conventions.md#<section> instead of the design note:\n" + "\n".join(offenders)
    )


@pytest.mark.parametrize("name", SPEC_ALLOWED)
def test_spec_allow_list_only_shrinks(name: str):
    path = ROOT / name
    assert path.exists(), f"{name} is gone: remove it from SPEC_ALLOWED"
    assert SPEC_CITATION in path.read_text(encoding="utf-8"), (
        f"{name} no longer cites the design note: remove it from SPEC_ALLOWED"
    )


def test_library_leaves_the_matplotlib_backend_alone():
    calls = [
        f"{rel(p)}:{i}"
        for p in sorted((ROOT / "src" / "ftaic").rglob("*.py"))
        for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
        if "matplotlib.use(" in line
    ]
    assert not calls, "library modules must not switch the matplotlib backend: " + ", ".join(calls)
