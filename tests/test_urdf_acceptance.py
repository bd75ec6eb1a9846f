"""Issue #15's acceptance for the URDF arms on the internal plant, 20 seeds each: the encoder
freeze and the camera bias detected and isolated right in >= 19/20 runs, and no healthy run
with a false alarm (docs/urdf.md#results-over-20-seeds-internal-plant).

Each arm's three scenarios share one healthy set-up, so one cached calibration serves them
(about 5 min per arm on 2 cores)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pinocchio", reason="URDF arms need the panda extra: pip install 'ftaic[panda]'")

from ftaic import metrics  # noqa: E402
from ftaic.diagnosis.evaluation import diagnose_faults, false_alarms  # noqa: E402
from ftaic.fast.driver import run_batch_fast  # noqa: E402
from ftaic.scenario import load_scenario  # noqa: E402
from ftaic.sim.closed_loop import prepared_setup  # noqa: E402

from .conftest import SCENARIOS  # noqa: E402

SEEDS = list(range(1, 21))
pytestmark = pytest.mark.slow


def runs(arm: str, which: str):
    s = load_scenario(SCENARIOS / f"{arm}_{which}.toml")
    batch = run_batch_fast(prepared_setup(s), SEEDS, record=("q", "mu_q", "y_q"))
    return s, [batch.trial(i) for i in range(len(SEEDS))]


@pytest.mark.parametrize("arm", ["ur5", "xarm7"])
def test_a_healthy_urdf_arm_reaches_every_goal_without_false_alarm(arm):
    s, results = runs(arm, "healthy")
    assert sum(false_alarms(r, s)[0] > 0 for r in results) == 0
    e_ss = max(float(np.abs(np.array(metrics.steady_state_error(r))).max()) for r in results)
    print(f"{arm} healthy: max |e_ss| {e_ss:.2e} rad")
    assert e_ss <= 2e-3


@pytest.mark.parametrize("arm", ["ur5", "xarm7"])
@pytest.mark.parametrize(("which", "sensor"), [("encoder_fault", "encoder"),
                                               ("camera_fault", "camera")])  # fmt: skip
def test_a_urdf_arm_fault_is_detected_and_isolated_right(arm, which, sensor):
    s, results = runs(arm, which)
    diagnoses = [diagnose_faults(r, s)[0] for r in results]
    right = sum(d.status == "detected" and d.isolated_sensor == sensor and bool(d.isolation_correct)
                for d in diagnoses)  # fmt: skip
    alarms = sum(false_alarms(r, s)[0] > 0 for r in results)
    k0 = s.step_of(s.faults[0].t_start)
    rmse = max(float(metrics.belief_rmse(r, k0).max()) for r in results)
    print(f"{arm} {which}: right {right}/20, false-alarm runs {alarms}/20, worst RMSE {rmse:.1e}")
    assert right >= 19 and alarms == 0
