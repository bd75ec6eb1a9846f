"""The code's house rules, checked on the source (docs/architecture.md#house-rules):

- the import graph of ``src/ftaic`` has no cycle (imports inside functions count too);
- no source file over 500 lines, no function over 80 lines;
- no compiled function (``hot``, ``hot_loop``, ``inlined``, ``njit``) over 10 parameters;
- no numeric index into a packed layout (a configuration or layout tuple is read by name);
- every equation of the paper the code implements is tagged ``Eq. (n)`` in the docstring of
  exactly one reference function and at most one compiled one, nowhere else, and has an
  equivalence test (``tests/equivalence``).
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "ftaic"
FILES = sorted(SRC.rglob("*.py"))
MAX_FILE_LINES, MAX_FUNCTION_LINES, MAX_COMPILED_PARAMETERS = 500, 80, 10
COMPILED = ("hot", "hot_loop", "inlined", "njit")
#: the paper's equations the code implements (docs/notation.md lists where)
IMPLEMENTED = (5, 6, 7, 8, 11, 12, 13, 14, 15, 16, 17, 22, 23, 24, 25, 26, 27)
#: layouts read only by name: tuples of arrays or scalars whose position means nothing
#: (the earlier packed arrays and tuples, and the layouts' tuple fields)
LAYOUT_NAMES = {"ci", "cf", "ctrl", "gp", "packed", "model", "rp", "umodel", "tests", "out",
                "state", "work", "batch", "config", "cfg", "f1", "f2", "b1", "i1", "si", "sf"}  # fmt: skip


def module_name(path: Path) -> str:
    rel = path.relative_to(SRC.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def runtime_nodes(tree: ast.AST):
    """Every node except those under ``if TYPE_CHECKING:`` (never executed)."""
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, ast.If) and ast.unparse(node.test) == "TYPE_CHECKING":
            continue
        yield node
        yield from runtime_nodes(node)


def imports_of(path: Path) -> set[str]:
    """The ftaic modules ``path`` imports at run time, anywhere in the file (in functions
    too; not the imports for type checkers only)."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out: set[str] = set()
    for node in runtime_nodes(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("ftaic")}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1])
                base = f"{base}.{node.module}" if node.module else base
            if base.startswith("ftaic"):
                out.add(base)
                out |= {f"{base}.{a.name}" for a in node.names}
    return out


def import_graph() -> dict[str, set[str]]:
    modules = {module_name(p): p for p in FILES}
    graph = {}
    for name, path in modules.items():
        graph[name] = {m for m in imports_of(path) if m in modules and m != name}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt) :] + [nxt]
            if nxt not in state and (cycle := visit(nxt)):
                return cycle
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)):
            return cycle
    return None


def test_the_import_graph_has_no_cycle():
    graph = import_graph()
    assert len(graph) > 50
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def test_the_cycle_finder_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def functions():
    for path in FILES:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                yield path, node


def is_compiled(node: ast.FunctionDef) -> bool:
    names = {ast.unparse(d).split("(")[0] for d in node.decorator_list}
    return bool(names & set(COMPILED))


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(SRC)))
def test_no_source_file_is_over_500_lines(path):
    assert len(path.read_text().splitlines()) <= MAX_FILE_LINES


def test_no_function_is_over_80_lines():
    long = [f"{p.relative_to(SRC)}:{f.lineno} {f.name} ({f.end_lineno - f.lineno + 1} lines)"
            for p, f in functions() if f.end_lineno - f.lineno + 1 > MAX_FUNCTION_LINES]  # fmt: skip
    assert not long, long


def test_no_compiled_function_has_over_10_parameters():
    wide = [f"{p.relative_to(SRC)}:{f.lineno} {f.name} ({len(f.args.args)} parameters)"
            for p, f in functions() if is_compiled(f) and len(f.args.args) > MAX_COMPILED_PARAMETERS]  # fmt: skip
    assert not wide, wide


def numeric_layout_indexes(source: str, label: str) -> list[str]:
    """Subscripts with an integer literal (or a slice of literals) of a layout name."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.Subscript):
            continue
        target = node.value
        name = target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", None)
        index = node.slice
        literal = isinstance(index, ast.Constant) and isinstance(index.value, int)
        literal |= isinstance(index, ast.Slice) and any(
            isinstance(b, ast.Constant) for b in (index.lower, index.upper)
        )
        if name in LAYOUT_NAMES and literal:
            found.append(f"{label}:{node.lineno} {ast.unparse(node)}")
    return found


def test_no_numeric_index_into_a_layout():
    paths = [*sorted((SRC / "fast").glob("*.py")), SRC / "control.py", SRC / "bench.py"]
    found = [
        hit for p in paths for hit in numeric_layout_indexes(p.read_text(), str(p.relative_to(SRC)))
    ]
    assert not found, found


def test_the_layout_index_check_finds_numeric_indexes():
    source = "def f(model, ci, x):\n    return model.tests[0], ci[7], ci[1:3], x[0], ci[k]\n"
    found = [hit.split(" ", 1)[1] for hit in numeric_layout_indexes(source, "f")]
    assert found == ["model.tests[0]", "ci[7]", "ci[1:3]"]


EQ = re.compile(r"Eq\. \((\d+)\)")


def equation_tags() -> dict[int, dict[str, list[str]]]:
    """Per equation: the functions whose docstring tags it, split reference/compiled, and
    any tag outside a function docstring."""
    tags: dict[int, dict[str, list[str]]] = {}
    for path in FILES:
        text = path.read_text()
        tree = ast.parse(text)
        in_docstrings: dict[int, int] = {}
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                doc = ast.get_docstring(node, clean=False) or ""
                found = [int(x) for x in EQ.findall(doc)]
                for n in set(found):
                    kind = "compiled" if path.parent.name == "fast" else "reference"
                    where = f"{path.relative_to(SRC)}::{node.name}"
                    tags.setdefault(n, {}).setdefault(kind, []).append(where)
                    in_docstrings[n] = in_docstrings.get(n, 0) + found.count(n)
        everywhere = [int(x) for x in EQ.findall(text)]
        for n in set(everywhere):
            if everywhere.count(n) != in_docstrings.get(n, 0):
                tags.setdefault(n, {}).setdefault("elsewhere", []).append(str(path))
    return tags


def test_each_equation_is_tagged_in_one_reference_and_at_most_one_compiled_function():
    tags = equation_tags()
    assert sorted(tags) == list(IMPLEMENTED), sorted(tags)
    for n in IMPLEMENTED:
        t = tags[n]
        assert len(t.get("reference", [])) == 1, (n, t)
        assert len(t.get("compiled", [])) <= 1, (n, t)
        assert not t.get("elsewhere"), (n, t)


def test_each_implemented_equation_has_an_equivalence_test():
    from tests import equivalence

    registry = equivalence.EQUATIONS
    missing = [n for n in IMPLEMENTED if not registry.get(n)]
    assert not missing, f"equations without an equivalence test: {missing}"
    names = set()
    for path in (ROOT / "tests" / "equivalence").glob("test_*.py"):
        tree = ast.parse(path.read_text())
        names |= {f"{path.name}::{f.name}" for f in tree.body if isinstance(f, ast.FunctionDef)}
    unknown = [t for tests in registry.values() for t in tests if t not in names]
    assert not unknown, f"registered tests that do not exist: {unknown}"


def test_notation_page_lists_each_equation_where_the_code_has_it():
    """docs/notation.md's "Equation → code" table names the same functions as the docstrings."""
    from tests import equivalence

    table = (ROOT / "docs" / "notation.md").read_text().split("## Equation → code", 1)[1]
    rows = {int(m.group(1)): m.group(2) for m in re.finditer(r"^\| \((\d+)\) \|(.*)$", table, re.M)}
    tags = equation_tags()
    assert sorted(rows) == sorted(tags)
    for n, row in rows.items():
        cells = [c.strip() for c in row.split("|")]
        named = lambda cell: sorted(re.findall(r"`([^`]+)`", cell))  # noqa: E731
        assert named(cells[1]) == sorted(tags[n].get("reference", [])), n
        assert named(cells[2]) == sorted(tags[n].get("compiled", [])), n
        assert named(cells[3]) == sorted(equivalence.EQUATIONS[n]), n
