"""A refactor changes no result: run two source trees on the same inputs and compare outputs.

    python benchmarks/compare_outputs.py capture TREE OUT     # run TREE's code, keep outputs
    python benchmarks/compare_outputs.py compare BASE NEW     # compare two captures

``capture`` runs, with ``PYTHONPATH=TREE/src`` and a cache of its own (``OUT/cache``, so GP
fits and calibrations are recomputed by that tree's code), every shipped scenario through
``ftaic simulate`` on the fast path and on the reference path (``--reference``), the same
runs through ``ftaic.sim.closed_loop.simulate`` saving every recorded array at full precision
(``trajectory.csv`` keeps 10 digits), ``ftaic reproduce`` and ``ftaic campaign
campaigns/quick.toml``. ``compare`` checks:

- the full-precision arrays (states, beliefs, torques, readings, F, residuals, each test's
  d², threshold and normalised statistic): within 1e-12 of the array's largest magnitude,
  NaN at the same places; alarms and isolation events identical;

- ``trajectory.csv``: the base's columns in its order and the same rows (columns the new tree
  appends, a contract extended, are named and not compared); every numeric column within 1e-12 relative to
  the column's largest magnitude (``|a - b| <= 1e-12 * max(max|a|, tiny)``); the ``alarm``
  and ``isolated`` columns identical;
- ``summary.json``: the same keys; numbers within the same tolerance, everything else
  (detections, statuses, isolations) identical; ``wall_time_s`` ignored;
- ``table1.csv`` of ``reproduce`` and ``trials.parquet`` of the campaign: identical (wall
  times aside), value for value.

It prints one line per output and exits 1 if any differs. To compare a change with the commit
before it: ``git worktree add /tmp/base HEAD~1``, capture both trees, compare.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

RTOL = 1e-12
IGNORED_KEYS = {"wall_time_s"}
IGNORED_COLUMNS = {"wall_time_s", "wall_s"}


def _run(tree: Path, out: Path, args: list[str], log) -> float:
    env = dict(os.environ, PYTHONPATH=str(tree / "src"), FTAIC_CACHE_DIR=str(out / "cache"))
    start = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "ftaic", *args], cwd=tree, env=env, capture_output=True, text=True
    )
    wall = time.perf_counter() - start
    log.write(f"$ ftaic {' '.join(args)}  # {wall:.1f} s, exit {proc.returncode}\n")
    log.write(proc.stdout[-2000:] + proc.stderr[-2000:] + "\n")
    log.flush()
    if proc.returncode != 0:
        raise SystemExit(f"ftaic {' '.join(args)} failed in {tree}: {proc.stderr[-500:]}")
    return wall


ARRAYS_SCRIPT = r"""
import sys, numpy as np
from ftaic.scenario import load_scenario
from ftaic.sim.closed_loop import simulate
path, dest, reference = sys.argv[1], sys.argv[2], sys.argv[3] == "1"
r = simulate(load_scenario(path), reference=reference)
out = {k: np.asarray(getattr(r, k)) for k in
       ("q", "dq", "mu_q", "mu_dq", "u", "F", "residual", "y_q", "y_dq", "y_v")}
for k, v in r.extra.items():
    if k == "events":
        out["events"] = np.array(list(v) if v is not None else [], dtype=np.int64).reshape(-1, 3)
    elif isinstance(v, np.ndarray) and v.dtype != object:
        out["extra_" + k] = v
np.savez(dest, **out)
"""


def _arrays(tree: Path, out: Path, path: Path, label: str, log) -> None:
    dest = out / "arrays" / label / f"{path.stem}.npz"
    if dest.exists():
        return
    dest.parent.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONPATH=str(tree / "src"), FTAIC_CACHE_DIR=str(out / "cache"))
    flag = "1" if label == "reference" else "0"
    proc = subprocess.run([sys.executable, "-c", ARRAYS_SCRIPT, str(path), str(dest), flag],
                          cwd=tree, env=env, capture_output=True, text=True)  # fmt: skip
    log.write(f"$ arrays {label} {path.stem}: exit {proc.returncode}\n{proc.stderr[-2000:]}\n")
    if proc.returncode != 0:
        raise SystemExit(f"arrays of {path.stem} ({label}) failed in {tree}: {proc.stderr[-500:]}")


def capture(tree: Path, out: Path, only: list[str]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "capture.log", "a") as log:
        scenarios = sorted((tree / "scenarios").glob("*.toml"))
        for path in scenarios:
            if only and path.stem not in only:
                continue
            for label, extra in (("fast", []), ("reference", ["--reference"])):
                dest = out / label / path.stem
                if not (dest / "summary.json").exists():
                    wall = _run(tree, out, ["simulate", str(path), "--out", str(dest), *extra], log)
                    print(f"{label:9s} {path.stem:28s} {wall:7.1f} s", flush=True)
                _arrays(tree, out, path, label, log)
        if not only or "reproduce" in only:
            if not (out / "reproduce" / "table1.csv").exists():
                wall = _run(tree, out, ["reproduce", "--out", str(out / "reproduce")], log)
                print(f"reproduce {wall:7.1f} s", flush=True)
        if not only or "quick" in only:
            if not (out / "quick" / "trials.parquet").exists():
                spec = str(tree / "campaigns" / "quick.toml")
                wall = _run(tree, out, ["campaign", spec, "--out", str(out / "quick")], log)
                print(f"campaign quick {wall:7.1f} s", flush=True)


def _close(a: float, b: float, scale: float) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b or abs(a - b) <= RTOL * max(scale, 1e-300)


def _compare_json(a, b, path: str, problems: list[str]) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            problems.append(f"{path}: keys differ: {sorted(set(a) ^ set(b))}")
        for k in set(a) & set(b):
            if k not in IGNORED_KEYS:
                _compare_json(a[k], b[k], f"{path}.{k}", problems)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            problems.append(f"{path}: lengths {len(a)} != {len(b)}")
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            _compare_json(x, y, f"{path}[{i}]", problems)
    elif isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        if not _close(float(a), float(b), max(abs(float(a)), abs(float(b)))):
            problems.append(f"{path}: {a!r} != {b!r}")
    elif a != b:
        problems.append(f"{path}: {a!r} != {b!r}")


def _compare_trajectory(a: Path, b: Path) -> tuple[list[str], float]:
    labels = {c: str for c in ("alarm", "isolated")}  # text columns, compared as text
    fa, fb = pd.read_csv(a, dtype=labels), pd.read_csv(b, dtype=labels)
    extended = list(fb.columns[: len(fa.columns)]) == list(fa.columns)
    if not extended or len(fa) != len(fb):
        return [f"columns or rows differ: {list(fa.columns)} vs {list(fb.columns)}"], np.inf
    if len(fb.columns) > len(fa.columns):  # columns appended (a contract extended): not compared
        print(f"  {b}: {len(fb.columns) - len(fa.columns)} columns appended", flush=True)
    problems, worst = [], 0.0
    for col in fa.columns:
        x, y = fa[col].to_numpy(), fb[col].to_numpy()
        if col in ("alarm", "isolated") or x.dtype == object or y.dtype == object:
            same = pd.Series(x, dtype=object).fillna("").astype(str).equals(
                pd.Series(y, dtype=object).fillna("").astype(str)
            )
            if not same:
                problems.append(f"{col}: differs")
            continue
        x, y = x.astype(float), y.astype(float)
        both_nan = np.isnan(x) & np.isnan(y)
        if np.any(np.isnan(x) != np.isnan(y)):
            problems.append(f"{col}: NaN pattern differs")
            continue
        scale = max(float(np.nanmax(np.abs(x), initial=0.0)), 1e-300)
        err = float(np.max(np.where(both_nan, 0.0, np.abs(x - y)), initial=0.0)) / scale
        worst = max(worst, err)
        if err > RTOL:
            problems.append(f"{col}: relative difference {err:.2e}")
    return problems, worst


def _compare_table(a: Path, b: Path) -> list[str]:
    read = pd.read_parquet if a.suffix == ".parquet" else pd.read_csv
    fa, fb = read(a), read(b)
    fa = fa.drop(columns=[c for c in fa.columns if c in IGNORED_COLUMNS])
    fb = fb.drop(columns=[c for c in fb.columns if c in IGNORED_COLUMNS])
    try:
        pd.testing.assert_frame_equal(fa, fb, check_exact=True)
    except AssertionError as exc:
        return [" ".join(str(exc).split())[:400]]
    return []


def _compare_arrays(a: Path, b: Path) -> tuple[list[str], float]:
    problems, worst = [], 0.0
    with np.load(a) as fa, np.load(b) as fb:
        if set(fa.files) != set(fb.files):
            return [f"arrays differ: {sorted(set(fa.files) ^ set(fb.files))}"], np.inf
        for name in fa.files:
            x, y = fa[name], fb[name]
            if x.shape != y.shape:
                problems.append(f"{name}: shape {x.shape} != {y.shape}")
                continue
            if x.dtype.kind in "biu" or name == "events":
                if not np.array_equal(x, y):
                    problems.append(f"{name}: differs")
                continue
            if not np.array_equal(np.isnan(x), np.isnan(y)):
                problems.append(f"{name}: NaN pattern differs")
                continue
            both = np.isfinite(x) & np.isfinite(y)
            if not np.array_equal(x[~both], y[~both], equal_nan=True):
                problems.append(f"{name}: inf pattern differs")
                continue
            scale = max(float(np.max(np.abs(x[both]), initial=0.0)), 1e-300)
            err = float(np.max(np.abs(x[both] - y[both]), initial=0.0)) / scale
            worst = max(worst, err)
            if err > RTOL:
                problems.append(f"{name}: relative difference {err:.2e}")
    return problems, worst


def compare(base: Path, new: Path) -> int:
    failed = 0
    for label in ("fast", "reference"):
        for arr in sorted((base / "arrays" / label).glob("*.npz")):
            other = new / "arrays" / label / arr.name
            problems, worst = (
                _compare_arrays(arr, other) if other.exists() else (["missing"], np.inf)
            )
            failed += bool(problems)
            status = "same" if not problems else "DIFFERS"
            print(f"arrays {label:9s} {arr.stem:28s} {status} (worst relative {worst:.1e})")
            for p in problems[:5]:
                print(f"    {p}")
    for label in ("fast", "reference"):
        for run in sorted((base / label).glob("*")):
            other = new / label / run.name
            problems: list[str] = []
            worst = 0.0
            if not (other / "summary.json").exists():
                problems.append("missing")
            else:
                p, worst = _compare_trajectory(run / "trajectory.csv", other / "trajectory.csv")
                problems += p
                _compare_json(
                    json.loads((run / "summary.json").read_text()),
                    json.loads((other / "summary.json").read_text()),
                    "summary",
                    problems,
                )
            status = "same" if not problems else "DIFFERS"
            failed += bool(problems)
            print(f"{label:9s} {run.name:28s} {status} (worst relative {worst:.1e})")
            for p in problems[:5]:
                print(f"    {p}")
    for name, rel in (("reproduce", "reproduce/table1.csv"), ("quick", "quick/trials.parquet")):
        if (base / rel).exists():
            problems = (
                _compare_table(base / rel, new / rel) if (new / rel).exists() else ["missing"]
            )
            failed += bool(problems)
            print(f"{name:9s} {rel:28s} {'identical' if not problems else 'DIFFERS'}")
            for p in problems:
                print(f"    {p}")
    return 1 if failed else 0


def main(argv: list[str]) -> int:
    if len(argv) >= 3 and argv[0] == "capture":
        capture(Path(argv[1]).resolve(), Path(argv[2]).resolve(), argv[3:])
        return 0
    if len(argv) == 3 and argv[0] == "compare":
        return compare(Path(argv[1]), Path(argv[2]))
    print(__doc__)
    return 2


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
