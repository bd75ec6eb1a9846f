"""Run a scenario: build it, attach its detector's calibration, run it on either path.

``simulate`` runs one scenario once; ``simulate_batch`` several seeds as one batch. With
``[fdi] enabled`` the detector needs healthy moments: the scenario's calibration file, else
the cache, else computed now (:func:`ftaic.calibration.calibration_for`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from ftaic.config.scenario_schema import Scenario
from ftaic.diagnosis.fdi import Calibration
from ftaic.seeds import Seed
from ftaic.sim.build import RunSetup, build_run
from ftaic.sim.dispatch import run
from ftaic.sim.result import SimulationResult


def prepared_setup(
    scenario: Scenario, calibration: Calibration | None = None, reference: bool = False
) -> RunSetup:
    """Build the run; when the FDI is on, attach the given or the cached calibration."""
    setup = build_run(scenario)
    if setup.fdi is not None and setup.fdi.needs_calibration:
        if calibration is None:
            from ftaic.calibration import calibration_for

            calibration = calibration_for(scenario, reference=reference)
        setup = setup.with_calibration(calibration)
    return setup


def simulate(
    scenario: Scenario,
    seed: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    calibration: Calibration | None = None,
    reference: bool = False,
) -> SimulationResult:
    """Run one scenario once (its own seed, or ``seed``); returns a single-run result.
    ``reference=True`` runs the readable NumPy path instead of the compiled one."""
    setup = prepared_setup(scenario, calibration, reference)
    seed = scenario.simulation.seed if seed is None else seed
    return run(setup, [seed], progress, reference=reference, workers=1).trial(0)


def simulate_batch(
    scenario: Scenario,
    seeds: Sequence[Seed],
    progress: Callable[[int, int], None] | None = None,
    calibration: Calibration | None = None,
    reference: bool = False,
) -> SimulationResult:
    """Run one scenario for several seeds as one batch."""
    setup = prepared_setup(scenario, calibration, reference)
    return run(setup, seeds, progress, reference=reference)
