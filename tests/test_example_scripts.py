"""The scripts of examples/ run as a user runs them, and print what docs/examples.md says."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def run(script: str, *args: str) -> str:
    res = subprocess.run([sys.executable, str(ROOT / "examples" / script), *args], cwd=ROOT,
                         capture_output=True, text=True, timeout=900)  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    return res.stdout


def test_the_urdf_example_tracks_its_goal():
    pytest.importorskip("pinocchio", reason="URDF arms need the panda extra")
    out = run("urdf_arm.py", "--seconds", "2")
    assert "default K_p:" in out
    errors = re.findall(r"\|goal - q\| at 2\.0 s \(rad\): \[([^\]]+)\]", out)
    assert errors and max(float(x) for x in errors[0].split()) < 0.05


def test_the_campaign_example_writes_its_table_and_figure(tmp_path):
    out = run("campaign_from_python.py", "--out", str(tmp_path / "c"), "--trials", "6")
    assert (tmp_path / "c" / "rates.png").stat().st_size > 10_000
    assert (tmp_path / "c" / "trials.parquet").exists()
    rates = re.findall(r"^uaic\s+detected \(fault runs\)\s+([0-9.]+) \[", out, re.M)
    assert rates and 0.0 <= float(rates[0]) <= 1.0
    rmse = dict(re.findall(r"^(\S+)\s+belief RMSE after the fault, median: (\S+) rad", out, re.M))
    assert float(rmse["uaic"]) < float(rmse["uaic_norec"])  # recovery keeps the belief
