"""The documentation site's configuration (mkdocs.yml) against the files it names.

Cheap checks without mkdocs: every page is in the nav, every nav entry is a page, every
``::: module`` of the API reference names a module under ``src/ftaic``. CI's ``make docs``
builds the site itself with ``--strict`` (links, anchors, the references' contents).
"""

from __future__ import annotations

import importlib.util
import re
import sys
import types
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
SRC = ROOT / "src"


class _Loader(yaml.SafeLoader):
    """mkdocs.yml's ``!!python/...`` tags (the toc's slugify) read as None, not executed."""


_Loader.add_multi_constructor("tag:yaml.org,2002:python/", lambda loader, suffix, node: None)


def _config() -> dict:
    return yaml.load((ROOT / "mkdocs.yml").read_text(encoding="utf-8"), Loader=_Loader)


def _nav_pages(entries: list) -> list[str]:
    pages: list[str] = []
    for entry in entries:
        if isinstance(entry, str):
            pages.append(entry)
        elif isinstance(entry, dict):
            for value in entry.values():
                pages.extend(_nav_pages(value) if isinstance(value, list) else [value])
    return pages


def _module_exists(name: str) -> bool:
    """A module or package under src/ by its file path (a folder of .py files without an
    ``__init__.py``, like ``ftaic.diagnosis``, counts: docs/griffe_namespace_packages.py
    loads it)."""
    path = SRC.joinpath(*name.split("."))
    return path.with_suffix(".py").is_file() or (path.is_dir() and any(path.glob("*.py")))


def test_config_reads_and_uses_docs_dir() -> None:
    config = _config()
    assert config["docs_dir"] == "docs"
    assert config["theme"]["name"] == "material"
    assert config["validation"]["anchors"] == "warn"


def test_every_page_is_in_the_nav_and_every_nav_entry_is_a_page() -> None:
    nav = _nav_pages(_config()["nav"])
    assert len(nav) == len(set(nav)), "a page is in the nav twice"
    pages = {p.relative_to(DOCS).as_posix() for p in DOCS.rglob("*.md")}
    assert sorted(pages - set(nav)) == [], "pages missing from mkdocs.yml's nav"
    assert sorted(set(nav) - pages) == [], "nav entries without a page in docs/"


def test_api_references_name_existing_modules() -> None:
    directives = [
        (page.name, m.group(1))
        for page in sorted((DOCS / "api").glob("*.md"))
        for m in re.finditer(r"^::: *([\w.]+)\s*$", page.read_text(encoding="utf-8"), re.M)
    ]
    assert len(directives) >= 10
    missing = [(page, name) for page, name in directives if not _module_exists(name)]
    assert missing == [], "::: references to modules that are not under src/"


def test_module_check_can_fail() -> None:
    assert _module_exists("ftaic.scenario") and _module_exists("ftaic.diagnosis.fdi")
    assert _module_exists("ftaic.inference")
    assert not _module_exists("ftaic.no_such_module")
    assert not _module_exists("ftaic.inference.no_such_module")


def test_griffe_extensions_named_in_the_config_exist() -> None:
    handler = _config()["plugins"][1]["mkdocstrings"]["handlers"]["python"]
    for spec in handler["options"]["extensions"]:
        path, _, cls = spec.partition(":")
        source = (ROOT / path).read_text(encoding="utf-8")
        assert f"class {cls}(" in source


def test_rest_markup_becomes_markdown(monkeypatch: pytest.MonkeyPatch) -> None:
    """The docstrings' reST roles and math blocks as the site shows them. The extension's
    file needs griffe only for its base class: without the docs extras a stand-in serves."""
    if importlib.util.find_spec("griffe") is None:
        monkeypatch.setitem(sys.modules, "griffe", types.SimpleNamespace(Extension=object))
    spec = importlib.util.spec_from_file_location("ext", DOCS / "griffe_namespace_packages.py")
    assert spec is not None and spec.loader is not None
    ext = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ext)
    text = (
        "See :func:`ftaic.simulation.simulate` and :class:`~ftaic.sim.result.SimulationResult`,"
        " with :math:`\\hat p`:\n\n    .. math:: a = b\n        + c\n\n    after\n"
    )
    assert ext.rest_to_markdown(text) == (
        "See `ftaic.simulation.simulate` and `SimulationResult`, with `\\hat p`:\n\n"
        "    ```tex\n    a = b\n    + c\n    ```\n\n    after\n"
    )
