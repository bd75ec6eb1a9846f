"""griffe extensions for the docs build (mkdocs.yml); nothing here is imported by ftaic.

``NamespaceSubpackages`` loads ``ftaic``'s namespace subpackages; ``RestRoles`` renders the
docstrings' reStructuredText markup readably in Markdown.


``src/ftaic/diagnosis/`` has no ``__init__.py`` (Python imports it as a PEP 420 namespace
package inside the regular package ``ftaic``). griffe, which mkdocstrings uses to read the
source without importing it, skips such folders on purpose, so ``::: ftaic.diagnosis.fdi``
would not be found. This extension adds each such folder to the loaded package as a module
and visits its ``.py`` files statically, as griffe does for a regular package. Nothing is
imported. Once every such folder has an ``__init__.py`` the extension finds nothing to do.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import griffe


class NamespaceSubpackages(griffe.Extension):
    def on_package(self, *, pkg: griffe.Module, loader: griffe.GriffeLoader, **kwargs: Any) -> None:
        if not isinstance(pkg.filepath, Path) or pkg.filepath.name != "__init__.py":
            return
        self._add_folders(pkg, pkg.filepath.parent, loader)

    def _add_folders(
        self, parent: griffe.Module, folder: Path, loader: griffe.GriffeLoader
    ) -> None:
        for sub in sorted(folder.iterdir()):
            if not sub.is_dir() or sub.name.startswith(("_", ".")):
                continue
            if (sub / "__init__.py").exists():
                member = parent.members.get(sub.name)
                if isinstance(member, griffe.Module):
                    self._add_folders(member, sub, loader)
                continue
            if sub.name in parent.members or not any(sub.glob("*.py")):
                continue
            namespace = griffe.Module(sub.name, filepath=[sub], parent=parent)
            parent.set_member(sub.name, namespace)
            for path in sorted(sub.glob("*.py")):
                module = griffe.visit(
                    path.stem,
                    filepath=path,
                    code=path.read_text(encoding="utf-8"),
                    extensions=loader.extensions,
                    parent=namespace,
                    docstring_parser=loader.docstring_parser,
                    docstring_options=loader.docstring_options,
                    lines_collection=loader.lines_collection,
                    modules_collection=loader.modules_collection,
                )
                namespace.set_member(path.stem, module)
            self._add_folders(namespace, sub, loader)


# :func:`x`, :class:`~a.b.C` (the ~ shows only C), :math:`x`, ... -> a code span
_ROLE = re.compile(r":(?:attr|class|data|exc|func|math|meth|mod|obj):`(~?)([^`]+)`")
# a ``.. math::`` directive: its first line and the lines indented below it
_MATH = re.compile(r"^([ \t]*)\.\. math::[ \t]*(.*)\n?((?:\1[ \t]+\S.*\n?)*)", re.MULTILINE)


def _role(match: re.Match[str]) -> str:
    short, target = match.groups()
    return f"`{target.rsplit('.', 1)[-1] if short else target}`"


def _math(match: re.Match[str]) -> str:
    indent, first, rest = match.groups()
    lines = [first.strip()] if first.strip() else []
    lines += [line.strip() for line in rest.splitlines() if line.strip()]
    body = "\n".join(f"{indent}{line}" for line in lines)
    return f"{indent}```tex\n{body}\n{indent}```\n"


def rest_to_markdown(text: str) -> str:
    """The docstrings' reST markup in Markdown: roles as code spans, math blocks as code blocks."""
    return _ROLE.sub(_role, _MATH.sub(_math, text))


class RestRoles(griffe.Extension):
    def on_instance(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        if obj.docstring is not None:
            obj.docstring.value = rest_to_markdown(obj.docstring.value)
