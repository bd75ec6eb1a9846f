"""The equivalence tests report the largest difference measured per pair against its
tolerance at the end of the run: one line by default, the whole table with ``-v`` or
``FTAIC_EQUIVALENCE_REPORT=file.json`` (which also writes it to that file)."""

from __future__ import annotations

import os


def pytest_terminal_summary(terminalreporter, config) -> None:  # noqa: ANN001
    from .helpers import LARGEST, report

    if not LARGEST:
        return
    lines = report()
    ratios = [(v / t, k) for k, (v, t) in LARGEST.items() if t == t and t > 0]
    worst, name = max(ratios, default=(0.0, "-"))
    terminalreporter.write_sep("-", "reference vs compiled (tests/equivalence)")
    terminalreporter.write_line(
        f"{len(LARGEST)} comparisons; the closest to its tolerance: {name} at {worst:.1e} of it"
    )
    if config.option.verbose > 0 or os.environ.get("FTAIC_EQUIVALENCE_REPORT"):
        for line in lines:
            terminalreporter.write_line(line)
