"""The step object for external loops reproduces the closed loop's commands."""

from __future__ import annotations

import numpy as np
import pytest

from ftaic.control import UAIC
from ftaic.errors import ConfigError
from ftaic.scenario import load_scenario
from ftaic.sim.build import build_run
from ftaic.sim.closed_loop import run_batch

from .conftest import SCENARIOS, shortened


def test_step_api_replays_the_reference_commands():
    s = shortened(load_scenario(SCENARIOS / "paper_healthy.toml"), 0.5)
    ref = run_batch(build_run(s), [3]).trial(0)
    ctrl = UAIC.from_scenario(s)
    commands = np.array(
        [
            ctrl.step(np.concatenate([ref.y_q[k], ref.y_dq[k], ref.y_v[k]]), ref.goal[k]).copy()
            for k in range(len(ref.t))
        ]
    )
    # one step of control delay: the torque applied during step k+1 is command k
    scale = np.maximum(1.0, np.abs(ref.u[1:]))
    assert np.max(np.abs(commands[:-1] - ref.u[1:]) / scale) <= 1e-9


def test_step_api_takes_missing_channels_and_recovery():
    ctrl = UAIC.from_scenario(shortened(load_scenario(SCENARIOS / "paper_healthy.toml"), 0.5))
    y = np.array([-np.pi / 2, 0.0, 0.0, 0.0, np.nan, np.nan])  # no camera frame
    u1 = ctrl.step(y, np.array([-0.2, 0.5])).copy()
    assert np.all(np.isfinite(u1))
    ctrl.precision[0] = 0.0  # recover: drop encoder channel 0
    u2 = ctrl.step(y, np.array([-0.2, 0.5]))
    assert np.all(np.isfinite(u2))


def test_step_api_refuses_the_aic():
    s = shortened(load_scenario(SCENARIOS / "authors_matlab_aic.toml"), 0.1)
    with pytest.raises(ConfigError, match="controller.type"):
        UAIC.from_scenario(s)
