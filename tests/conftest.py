"""Shared fixtures. GP models are cached under $FTAIC_CACHE_DIR (CI sets it per clone)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from ftaic.scenario import Scenario, load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"

#: trajectory.csv columns of docs/conventions.md#output-files (2 joints, FDI off), and
#: summary.json's required keys
SPEC_COLUMNS = [
    "t",
    "q1",
    "q2",
    "dq1",
    "dq2",
    "mu_q1",
    "mu_q2",
    "mu_dq1",
    "mu_dq2",
    "u1",
    "u2",
    "goal1",
    "goal2",
    "F",
]
SUMMARY_KEYS = {
    "e_ss",
    "rmse_belief",
    "settling_time",
    "overshoot_pct",
    "detections",
    "false_alarms",
    "wall_time_s",
    "ftaic_version",
    "seed",
}


def noise_free(s: Scenario) -> Scenario:
    """The same scenario with every sensor sigma set to 0 (the GP is then fitted noise-free)."""
    return s.updated(
        {
            "sensors": {
                "encoder": {"sigma": 0.0},
                "velocity": {"sigma": 0.0},
                "camera": {"sigma": 0.0},
            }
        }
    )


@pytest.fixture(scope="session")
def paper_healthy() -> Scenario:
    return load_scenario(SCENARIOS / "paper_healthy.toml")


def shortened(s: Scenario, duration: float) -> Scenario:
    """The scenario cut to ``duration`` s, dropping the events after it."""
    data = s.model_dump()
    data["simulation"]["duration"] = duration
    data["targets"] = [t for t in data["targets"] if t["t"] < duration]
    data["faults"] = [f for f in data["faults"] if f["t_start"] < duration]
    for f in data["faults"]:
        if f.get("t_end") is not None and f["t_end"] > duration:
            f["t_end"] = None
    data["disturbances"] = [d for d in data["disturbances"] if d["t_start"] < duration]
    return s.updated(data)


def central_difference(f, x: np.ndarray, h: float = 1e-5) -> np.ndarray:
    """∂f/∂x by central differences for f: (..., n) -> (..., m); result (..., m, n)."""
    cols = []
    for j in range(x.shape[-1]):
        e = np.zeros(x.shape[-1])
        e[j] = h
        cols.append((f(x + e) - f(x - e)) / (2 * h))
    return np.stack(cols, axis=-1)


#: a progress log line off a terminal (ftaic.commands.common.ProgressLines): a phase that
#: runs past 2 s prints them, so a loaded machine adds them to any command's stderr
PROGRESS_LINE = re.compile(r"ftaic: .+ [\d.]+/[\d.?]+ \(\d+ %\), \d+ s")


def without_progress(stderr: str) -> str:
    """``stderr`` without its progress lines: what a test of messages should look at."""
    kept = [line for line in stderr.splitlines(keepends=True)
            if not PROGRESS_LINE.fullmatch(line.rstrip("\n"))]  # fmt: skip
    return "".join(kept)
