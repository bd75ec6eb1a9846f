"""How far the calibrations have got, counted in healthy runs (docs/campaigns.md#progress).

A local worker is forked from the campaign's process after :func:`open_run_reports`, so it
inherits the queue and puts (variant, runs done) after each calibration run; the campaign's
process drains the queue while it waits for the calibrations. A Dask worker has no queue:
its calibration counts when it ends.
"""

from __future__ import annotations

import multiprocessing as mp
import queue
from collections.abc import Callable
from typing import Any

_REPORTS: dict[str, Any] = {}  # "queue": the reports of this process's forked workers


def open_run_reports() -> None:
    """Before the local pool forks: the queue its workers will inherit."""
    _REPORTS["queue"] = mp.get_context("fork").Queue()


def close_run_reports() -> None:
    q = _REPORTS.pop("queue", None)
    if q is not None:
        q.cancel_join_thread()  # a worker killed mid-put must not hang this process
        q.close()


def run_reporter(name: str) -> Callable[[int, int], None] | None:
    """In a worker: a progress callback that reports ``name``'s runs done (None: no queue)."""
    q = _REPORTS.get("queue")
    if q is None:
        return None

    def report(done: int, total: int) -> None:  # about a hundred reports per calibration:
        if done == total or done % max(1, total // 100) == 0:  # the pipe never fills
            q.put((name, done))

    return report


def drain_run_reports(runs_done: dict[str, int]) -> bool:
    """The reports waiting into ``runs_done`` (per variant, the largest count); whether any."""
    q, changed = _REPORTS.get("queue"), False
    while q is not None:
        try:
            name, done = q.get_nowait()
        except (queue.Empty, OSError, ValueError):  # nothing waiting, or the queue closed
            break
        runs_done[name] = max(runs_done.get(name, 0), done)
        changed = True
    return changed
