"""The closed loop's entry points under their earlier import path (kept for scripts):
the reference loop (:mod:`ftaic.sim.reference_loop`), the path dispatcher
(:mod:`ftaic.sim.dispatch`) and running a scenario (:mod:`ftaic.simulation`)."""

from ftaic.sim.dispatch import run
from ftaic.sim.reference_loop import TRAJECTORY, run_batch
from ftaic.simulation import prepared_setup, simulate, simulate_batch
from ftaic.vocabulary import TESTS as TEST_NAMES

__all__ = ["TEST_NAMES", "TRAJECTORY", "prepared_setup", "run", "run_batch", "simulate",
           "simulate_batch"]  # fmt: skip
