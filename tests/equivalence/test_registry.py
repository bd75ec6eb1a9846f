"""The equation registry (:data:`tests.equivalence.EQUATIONS`) names real tests, and every
equation the library cites ("Eq. (N)" in src/ftaic) is in it."""

from __future__ import annotations

import ast
import re

from . import EQUATIONS
from .helpers import ROOT

HERE = ROOT / "tests" / "equivalence"


def test_every_entry_names_a_test_function():
    for eq, names in EQUATIONS.items():
        assert names, f"Eq. ({eq}) has no test"
        for name in names:
            module, _, function = name.partition("::")
            path = HERE / module
            assert path.exists(), f"Eq. ({eq}): no module {module}"
            tree = ast.parse(path.read_text(encoding="utf-8"))
            tests = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
            assert function in tests and function.startswith("test_"), (
                f"Eq. ({eq}): {module} has no test function {function}"
            )


def test_every_cited_equation_is_registered():
    cited = set()
    for path in (ROOT / "src" / "ftaic").rglob("*.py"):
        text = path.read_text(encoding="utf-8")
        for a, b in re.findall(r"Eqs?\.\s*\(?(\d+)\)?(?:\s*[–-]\s*(\d+))?", text):
            cited.update(range(int(a), int(b or a) + 1))
    missing = sorted(cited - set(EQUATIONS))
    assert not missing, f"equations cited in src/ftaic without an equivalence test: {missing}"
