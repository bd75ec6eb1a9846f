"""Local worker processes that never outlive the process that started them (issue #13):
campaigns, calibrations and ``reproduce`` run their work in forked pools whose workers exit
within half a second of their parent's death, SIGKILL included."""

from __future__ import annotations

import os
import time
from concurrent.futures import ProcessPoolExecutor


def exit_with_parent(parent: int, parent_stops_workers: bool = False, period: float = 0.5) -> None:
    """In a worker: exit when process ``parent`` is gone (the worker is then re-parented),
    checked every ``period`` s by a daemon thread. With ``parent_stops_workers`` the parent
    alone handles Ctrl-C and SIGTERM (and terminates its workers): the worker ignores SIGINT
    and dies of SIGTERM, without the parent's handlers that the fork copied."""
    import signal
    import threading

    if parent_stops_workers:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(period)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="exit-with-parent").start()


def fork_pool(workers: int, parent_stops_workers: bool = False) -> ProcessPoolExecutor:
    """``workers`` forked processes (the parent's imports and numba cache are shared) that
    exit with this process (:func:`exit_with_parent`)."""
    import multiprocessing as mp

    return ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("fork"),
                               initializer=exit_with_parent,
                               initargs=(os.getpid(), parent_stops_workers))  # fmt: skip
