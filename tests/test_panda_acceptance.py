"""Issue #6's acceptance on the three Panda scenarios over 20 seeds: healthy runs reach every
goal without a false alarm; the encoder freeze and the camera bias are detected and isolated
in every run; with recovery the belief stays within 5e-3 rad RMSE per joint after the fault.

The detector is calibrated once (the three scenarios share their healthy set-up, so one
cached calibration of 200 + 200 healthy runs serves them all, ~4 min on 2 cores)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip(
    "pinocchio", reason="the Panda tests need the panda extra: pip install 'ftaic[panda]'"
)

from ftaic import metrics  # noqa: E402
from ftaic.diagnosis.evaluation import diagnose_faults, false_alarms  # noqa: E402
from ftaic.fast.driver import run_batch_fast  # noqa: E402
from ftaic.scenario import load_scenario  # noqa: E402
from ftaic.sim.closed_loop import prepared_setup  # noqa: E402

from .conftest import SCENARIOS  # noqa: E402

SEEDS = list(range(1, 21))
pytestmark = pytest.mark.slow


def runs(which: str, changes: dict | None = None):
    s = load_scenario(SCENARIOS / f"panda_{which}.toml")
    if changes:
        s = s.updated(changes)
    setup = prepared_setup(s)
    batch = run_batch_fast(setup, SEEDS, record=("q", "mu_q", "y_q"))
    return s, [batch.trial(i) for i in range(len(SEEDS))]


def test_healthy_panda_reaches_every_goal_without_false_alarm():
    s, results = runs("healthy")
    for r in results:
        assert false_alarms(r, s)[0] == 0
        e_ss = np.abs(np.array(metrics.steady_state_error(r)))
        assert e_ss.shape == (3, 7) and e_ss.max() <= 2e-3, e_ss.max()


@pytest.mark.parametrize(
    ("which", "sensor"), [("encoder_fault", "encoder"), ("camera_fault", "camera")]
)
def test_panda_fault_is_detected_isolated_and_recovered(which, sensor):
    s, results = runs(which)
    k0 = s.step_of(s.faults[0].t_start)
    delays = []
    for r in results:
        (d,) = diagnose_faults(r, s)
        assert d.status == "detected" and d.isolated_sensor == sensor and d.isolation_correct
        assert false_alarms(r, s)[0] == 0
        delays.append(d.delay_from_onset)
        assert metrics.belief_rmse(r, k0).max() <= 5e-3
    print(f"{which}: median delay {np.median(delays):.3f} s, max {max(delays):.3f} s")
