"""Time two source trees side by side on the same machine, alternating, several times:
the 20 s paper run on the compiled path (u-AIC + F_p + F_v + GP + FDI, best of 3), the 20 s
Panda run with FDI (best of 3), the paper run with the exact GP (N = 512, no F, nothing
kept, best of 3) and the step API (µs per call, best of 5 × 5000).

    python benchmarks/side_by_side.py BASE_TREE NEW_TREE [--rounds 3]

Each measurement runs in a fresh process (``PYTHONPATH=TREE/src``), after a warm-up that
compiles or loads the numba cache, so the trees share nothing but the machine and the GP and
calibration cache (``FTAIC_CACHE_DIR``). Prints one line per measurement, the median of
the rounds' ratios new/base, and the ratio of the trees' best times over all rounds (on a
shared machine contention only adds time, so the minima compare best).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

CODE = r"""
import json, sys, time
import numpy as np
from ftaic.scenario import load_scenario
from ftaic.sim.closed_loop import prepared_setup
from ftaic.fast.driver import run_batch_fast

# SBS_CLOCK=process: CPU time of this process, which a busy machine's waiting leaves out
clock = time.process_time if __import__("os").environ.get("SBS_CLOCK") == "process" else time.perf_counter

def best(repeats, fn):
    times = []
    for _ in range(repeats):
        t = clock(); fn(); times.append(clock() - t)
    return min(times)

out = {}
REPS = int(__import__("os").environ.get("SBS_REPS", "3"))
for key, path in (("paper_run_s", "scenarios/paper_encoder_fault.toml"),
                  ("panda_run_s", "scenarios/panda_encoder_fault.toml")):
    setup = prepared_setup(load_scenario(path))
    run_batch_fast(setup, [1], workers=1)  # warm: compile or load the cache
    out[key] = best(REPS, lambda: run_batch_fast(setup, [1], workers=1))
# the exact GP (N = 512), no F, nothing kept: the bench's fast_exact_gp_run_s
from ftaic.calibration import calibration_for
from ftaic.sim.build import build_run
paper = load_scenario("scenarios/paper_encoder_fault.toml")
exact = paper.updated({"sensors": {"camera": {"gp_evaluation": "exact"}}})
setup = build_run(exact, free_energy=False).with_calibration(calibration_for(paper))
lean = lambda: run_batch_fast(setup, [1], workers=1, record=(), fdi_steps=False)
lean()
out["exact_gp_run_s"] = best(REPS, lean)
from ftaic.control import UAIC
s = load_scenario("scenarios/paper_healthy.toml")
ctrl = UAIC.from_scenario(s)
y = np.concatenate([s.robot.q0, s.robot.dq0, [0.5, -1.9]])
goal = np.asarray(s.targets[0].q)
for _ in range(500):
    ctrl.step(y, goal)
def calls():
    for _ in range(5000):
        ctrl.step(y, goal)
out["step_api_us"] = best(5, calls) / 5000 * 1e6
print(json.dumps(out))
"""


def measure(tree: Path) -> dict[str, float]:
    env = dict(os.environ, PYTHONPATH=str(tree / "src"))
    proc = subprocess.run([sys.executable, "-c", CODE], cwd=tree, env=env, capture_output=True,
                          text=True, check=True)  # fmt: skip
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(argv: list[str]) -> int:
    base, new = Path(argv[0]).resolve(), Path(argv[1]).resolve()
    rounds = int(argv[argv.index("--rounds") + 1]) if "--rounds" in argv else 3
    ratios: dict[str, list[float]] = {}
    best: dict[str, list[float]] = {}
    for r in range(rounds):
        b, n = measure(base), measure(new)
        for key in b:
            ratios.setdefault(key, []).append(n[key] / b[key])
            low = best.setdefault(key, [b[key], n[key]])
            low[:] = [min(low[0], b[key]), min(low[1], n[key])]
            print(f"round {r + 1}: {key:13s} base {b[key]:.4g}  new {n[key]:.4g}  "
                  f"new/base {n[key] / b[key]:.3f}", flush=True)  # fmt: skip
    for key, values in ratios.items():
        print(f"median new/base {key:13s} {statistics.median(values):.3f}  ({values})")
    for key, (b_min, n_min) in best.items():  # contention only adds time: the minima compare
        print(f"best of all rounds {key:13s} base {b_min:.4g}  new {n_min:.4g}  "
              f"new/base {n_min / b_min:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
