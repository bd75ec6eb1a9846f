"""Which path runs a batch: the compiled fast path (default) or the NumPy reference.

The two give the same trajectories to ~1e-12 and the same alarms, isolations and
recoveries (``tests/test_fast_path.py``); the fast path runs ``workers`` threads.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from ftaic.diagnosis.streaming import STREAM_SWEEP
from ftaic.seeds import Seed
from ftaic.sim.build import RunSetup
from ftaic.sim.result import SimulationResult


def run(
    setup: RunSetup,
    seeds: Sequence[Seed],
    progress: Callable[[int, int], None] | None = None,
    fdi_mode: str = "on",
    record: Sequence[str] | None = None,
    reference: bool = False,
    workers: int | None = None,
    fdi_steps: bool = True,
    sweep: Sequence[float] = STREAM_SWEEP,
) -> SimulationResult:
    """Run a batch on the compiled path when it can run the set-up (and ``reference`` is
    False), else on the reference path. ``fdi_steps=False`` keeps only the detector's
    streamed summary (with the levels ``sweep``), not its per-step record."""
    # the compiled loop integrates its own model: another plant engine (MuJoCo) runs here
    if not reference and setup.scenario.plant.engine == "internal":
        from ftaic.fast.driver import run_batch_fast, supported

        if supported(setup) is None:
            return run_batch_fast(setup, seeds, progress, fdi_mode, record, workers, fdi_steps,
                                  sweep)  # fmt: skip
    from ftaic.sim.reference_loop import run_batch

    return run_batch(setup, seeds, progress, fdi_mode, record, fdi_steps, sweep)
