"""Local worker processes that never outlive the process that started them (issue #13):
campaigns, calibrations and ``reproduce`` run their work in forked pools whose workers exit
within half a second of their parent's death, SIGKILL included."""

from __future__ import annotations

import os
import time
from concurrent.futures import ProcessPoolExecutor


def exit_with_parent(parent: int, period: float = 0.5) -> None:
    """In a worker: exit when process ``parent`` is gone (the worker is then re-parented),
    checked every ``period`` s by a daemon thread."""
    import threading

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(period)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="exit-with-parent").start()


def fork_pool(workers: int) -> ProcessPoolExecutor:
    """``workers`` forked processes (the parent's imports and numba cache are shared) that
    exit with this process (:func:`exit_with_parent`)."""
    import multiprocessing as mp

    return ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("fork"),
                               initializer=exit_with_parent, initargs=(os.getpid(),))  # fmt: skip
