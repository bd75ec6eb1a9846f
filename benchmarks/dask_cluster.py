"""A campaign on a real Dask cluster on this machine: a `dask scheduler` and `dask worker`
processes started as separate processes (as on a cluster), with one worker, with two, and
with two of which one is killed (SIGKILL) once the first part is written (issue #14).

    python benchmarks/dask_cluster.py [CAMPAIGN] [--trials N] [--keep DIR] [--calibration DIR]

Default: campaigns/quick.toml with --trials 40, every run from an empty output folder
(calibrations included). With ``--calibration DIR`` (a finished run's ``calibration``
folder) each run starts with those calibrations in place, so only the trials are timed. Prints the wall time of each run, the ratio one worker / two
workers, the cost of the kill, and whether the three tables are identical (they must be:
trials are seeded by their index). Each worker is `--nworkers 1 --nthreads 1`.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

BIN = Path(sys.executable).parent


class Cluster:
    """A scheduler and its workers, each in its own session (a worker and its nanny die
    together)."""

    def __init__(self, folder: Path, workers: int) -> None:
        self.file = folder / "scheduler.json"
        self.scheduler = self._start("scheduler", "--host", "127.0.0.1", "--port", "0",
                                     "--no-dashboard")  # fmt: skip
        deadline = time.time() + 60
        while not self.file.exists():
            if time.time() > deadline:
                raise RuntimeError("the scheduler did not start")
            time.sleep(0.1)
        time.sleep(0.5)
        self.address = json.loads(self.file.read_text())["address"]
        self.workers = [self._start("worker", "--nworkers", "1", "--nthreads", "1", "--host",
                                    "127.0.0.1", "--no-dashboard") for _ in range(workers)]  # fmt: skip

    def _start(self, what: str, *args: str) -> subprocess.Popen:
        return subprocess.Popen([str(BIN / "dask"), what, "--scheduler-file", str(self.file),
                                 *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)  # fmt: skip

    def kill_worker(self) -> None:
        w = self.workers.pop(0)
        os.killpg(w.pid, signal.SIGKILL)
        w.wait()

    def close(self) -> None:
        for p in [*self.workers, self.scheduler]:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def campaign(path: str, trials: int, out: Path, workers: int, kill: bool,
             calibration: Path | None) -> float:  # fmt: skip
    """Wall time of one campaign on a fresh cluster of ``workers`` workers."""
    if calibration is not None:
        shutil.copytree(calibration, out / "calibration")
    with tempfile.TemporaryDirectory() as folder:
        cluster = Cluster(Path(folder), workers)
        try:
            cmd = [str(BIN / "ftaic"), "campaign", path, "--out", str(out), "--trials",
                   str(trials), "--dask", cluster.address]  # fmt: skip
            t = time.perf_counter()
            proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                    text=True)  # fmt: skip
            if kill:
                while not list((out / "parts").glob("part-*.parquet")):
                    if proc.poll() is not None:
                        break
                    time.sleep(0.05)
                cluster.kill_worker()
                print(f"  killed a worker at {time.perf_counter() - t:.1f} s, "
                      f"{len(list((out / 'parts').glob('part-*.parquet')))} parts written",
                      flush=True)  # fmt: skip
            _, err = proc.communicate()
            wall = time.perf_counter() - t
            if proc.returncode != 0:
                raise RuntimeError(f"campaign failed ({proc.returncode}): {err[-2000:]}")
            return wall
        finally:
            cluster.close()


def main(argv: list[str]) -> int:
    values = {argv[i + 1] for i, a in enumerate(argv[:-1]) if a.startswith("--")}
    path = next((a for a in argv if not a.startswith("--") and a not in values),
                "campaigns/quick.toml")  # fmt: skip
    trials = int(argv[argv.index("--trials") + 1]) if "--trials" in argv else 40
    keep = Path(argv[argv.index("--keep") + 1]) if "--keep" in argv else None
    given = Path(argv[argv.index("--calibration") + 1]) if "--calibration" in argv else None
    root = keep or Path(tempfile.mkdtemp(prefix="dask_bench_"))
    runs = {"one worker": (1, False), "two workers": (2, False),
            "two workers, one killed": (2, True)}  # fmt: skip
    walls, tables = {}, {}
    for name, (workers, kill) in runs.items():
        out = root / name.replace(" ", "_").replace(",", "")
        shutil.rmtree(out, ignore_errors=True)
        print(f"{name}: {path} --trials {trials}", flush=True)
        walls[name] = campaign(path, trials, out, workers, kill, given)
        tables[name] = pd.read_parquet(out / "trials.parquet")
        print(f"  {walls[name]:.1f} s", flush=True)
    one, two, killed = walls.values()
    print(f"one worker / two workers: {one / two:.2f}x")
    print(f"the kill's cost: {killed - two:+.1f} s ({killed / two:.2f}x the two-worker run)")
    first = tables["one worker"]
    same = all(first.equals(t) for t in tables.values())
    print(f"tables identical: {same} ({len(first)} rows)")
    if keep is None:
        shutil.rmtree(root, ignore_errors=True)
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
