"""A change to the detector must leave the per-step test's results as they were: run three
shipped scenarios on one source tree and save their outputs, then compare two trees' files.

    PYTHONPATH=TREE/src FTAIC_CACHE_DIR=OUT/cache python benchmarks/per_step_unchanged.py run OUT/x.npz
    python benchmarks/per_step_unchanged.py compare BASE.npz NEW.npz

Each scenario is calibrated on 50 + 50 healthy runs by the tree's own code, then run on the
fast path (seeds 1, 2) and the reference path (seed 1): states, beliefs, torques, readings,
each test's normalised statistic and threshold per step, and the isolation events.
"""

import sys
from pathlib import Path

import numpy as np

from ftaic.calibration import calibrate
from ftaic.scenario import load_scenario
from ftaic.sim.build import build_run
from ftaic.sim.dispatch import run

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def capture(dest: str) -> None:
    out = {}
    for name in ("paper_encoder_fault", "paper_camera_fault", "paper_healthy"):
        s = load_scenario(SCENARIOS / f"{name}.toml")
        healthy = s.updated({"faults": []})
        cal, _ = calibrate(healthy, runs=50, threshold_runs=50)
        for path in ("fast", "reference"):
            setup = build_run(s).with_calibration(cal)
            seeds = [1, 2] if path == "fast" else [1]
            r = run(setup, seeds, fdi_mode="on", reference=path == "reference", workers=1)
            key = f"{name}_{path}"
            for f in ("q", "mu_q", "u", "y_q", "y_v"):
                out[f"{key}_{f}"] = getattr(r, f)
            for t, rec in r.detector.tests.items():
                out[f"{key}_{t}_norm"] = rec.normalized
                out[f"{key}_{t}_thr"] = rec.threshold
            out[f"{key}_events"] = np.array(str(r.detector.events))
    np.savez(dest, **out)
    print("saved", len(out))


def compare(base: str, new: str) -> int:
    a, b = np.load(base), np.load(new)
    if set(a.files) != set(b.files):
        print("different outputs:", sorted(set(a.files) ^ set(b.files)))
        return 1
    differ = [
        k
        for k in sorted(a.files)
        if not np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f")
    ]
    print(f"{len(a.files)} arrays, {len(a.files) - len(differ)} identical; differ: {differ}")
    return 1 if differ else 0


if __name__ == "__main__":
    if sys.argv[1] == "run":
        capture(sys.argv[2])
    else:
        raise SystemExit(compare(sys.argv[2], sys.argv[3]))
