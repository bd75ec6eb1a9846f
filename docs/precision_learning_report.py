"""The figures of docs/fdi.md#precision-learning, measured.

    .venv/bin/python docs/precision_learning_report.py table     # the two faults, 20 seeds
    .venv/bin/python docs/precision_learning_report.py healthy   # 200 healthy runs: the band

``table``: the median (and max) belief RMSE of each joint after the fault over seeds 1–20,
with ``recovery = "learned"`` (reference path), the detector's ``"channel"`` recovery and
``"none"``, on the shipped paper_encoder_fault and paper_camera_fault. ``healthy``: the learned
weights of 200 healthy paper runs (seeds 1–200, in batches of 20): the smallest weight of
each run, its quantiles, and the runs whose smallest weight fell below 0.1 and 0.01.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from ftaic import metrics
from ftaic.scenario import load_scenario
from ftaic.simulation import simulate_batch

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def table(seeds: list[int]) -> None:
    print("| scenario | recovery | belief RMSE q1 after the fault, median (max) | q2 | wall (s) |")
    print("|---|---|---|---|---|")
    for name in ("paper_encoder_fault", "paper_camera_fault"):
        base = load_scenario(SCENARIOS / f"{name}.toml")
        k0 = base.step_of(base.faults[0].t_start)
        for recovery in ("learned", "channel", "none"):
            start = time.perf_counter()
            r = simulate_batch(base.updated({"fdi": {"recovery": recovery}}), seeds)
            rmse = np.array([metrics.belief_rmse(r.trial(i), k0) for i in range(len(seeds))])
            wall = time.perf_counter() - start
            print(f"| {name} | {recovery} | {np.median(rmse[:, 0]):.3g} ({rmse[:, 0].max():.3g}) "
                  f"| {np.median(rmse[:, 1]):.3g} ({rmse[:, 1].max():.3g}) | {wall:.0f} |",
                  flush=True)  # fmt: skip


def healthy(runs: int = 200, batch: int = 20) -> None:
    s = load_scenario(SCENARIOS / "paper_healthy.toml")
    s = s.updated({"fdi": {"enabled": True, "recovery": "learned"}})
    smallest, means = [], []
    for first in range(1, runs + 1, batch):
        r = simulate_batch(s, list(range(first, first + batch)))
        assert r.precision_weight is not None
        smallest.extend(r.precision_weight.min(axis=(1, 2)))
        means.append(r.precision_weight.mean(axis=(0, 1)))
        print(f"runs {first}-{first + batch - 1} done", file=sys.stderr, flush=True)
    w = np.array(smallest)
    q = np.quantile(w, [0.0, 0.05, 0.5, 0.95])
    print(f"{runs} healthy runs: smallest weight per run min {q[0]:.3g}, 5 % {q[1]:.3g}, "
          f"median {q[2]:.3g}, 95 % {q[3]:.3g}; runs below 0.1: {(w < 0.1).sum()}, below "
          f"0.01: {(w < 0.01).sum()}; mean weight per channel "
          f"{np.round(np.mean(means, axis=0), 3).tolist()}")


if __name__ == "__main__":
    part = sys.argv[1] if len(sys.argv) > 1 else "table"
    if part == "table":
        table(list(range(1, 21)))
    elif part == "healthy":
        healthy()
    else:
        sys.exit(f"usage: {sys.argv[0]} table|healthy")
