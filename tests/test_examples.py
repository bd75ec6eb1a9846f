"""The examples run (issue #15 item 6): each script as a subprocess, checked for what it says."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from .conftest import ROOT

EXAMPLES = ROOT / "examples"


def run_example(name: str, *args: str) -> str:
    out = subprocess.run([sys.executable, str(EXAMPLES / name), *args], capture_output=True,
                         text=True, timeout=300, env=dict(os.environ), cwd=ROOT)  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout


def test_the_step_api_drives_mujoco_and_reacts_to_the_frozen_encoder():
    """The 1 kHz loop on MuJoCo: the encoder of joint 2 frozen at 1 s is isolated and its
    precision zeroed before 1.6 s, and the arm is still at its goal."""
    pytest.importorskip("pinocchio", reason="the UR5 needs the panda extra: pip install 'ftaic[panda]'")
    pytest.importorskip("mujoco", reason="the plant needs mujoco: pip install mujoco")
    from ftaic.calibration import calibration_for
    from ftaic.scenario import load_scenario

    # the UR5's calibration (200 runs of 20 s) into the cache the script reads, here rather
    # than inside the script's time limit: that limit is for the example, not for the cache
    calibration_for(load_scenario(ROOT / "scenarios" / "ur5_encoder_fault.toml"))
    text = run_example("mujoco_step_loop.py", "--seconds", "1.6")
    isolated = [line for line in text.splitlines() if "isolated" in line]
    assert isolated and "isolated encoder channel 1; its precision is now 0" in isolated[0], text
    assert 1.0 < float(isolated[0].split()[2]) < 1.6, text
    error = float(text.split("max |q - goal| = ")[1].split()[0])
    assert error < 0.01, text
