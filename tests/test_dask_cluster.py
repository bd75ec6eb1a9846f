"""Campaigns on a real Dask cluster: a `dask scheduler` and `dask worker` processes started as
a user would, with one and two workers, a worker lost mid-campaign (issues #13 and #14)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from ftaic.campaign.runner import CHUNK, run_campaign
from ftaic.campaign.spec import load_campaign

from .test_campaign_runner import FULL, TINY, _run


@pytest.fixture(scope="module")
def six(tmp_path_factory) -> tuple[Path, pd.DataFrame]:
    """The local reference: the tiny campaign's 96 trials on 2 local processes."""
    tmp = tmp_path_factory.mktemp("campaign")
    return tmp, _run(tmp, "six", FULL, workers=2)


class DaskProcesses:
    """A `dask scheduler` and `dask worker` processes, started as a user would (in their own
    sessions, so a worker and its nanny can be killed together)."""

    def __init__(self, tmp: Path) -> None:
        self.file = tmp / "scheduler.json"
        self.bin = Path(sys.executable).parent / "dask"
        self.scheduler = self._start("scheduler", "--host", "127.0.0.1", "--port", "0",
                                     "--no-dashboard")
        deadline = time.time() + 60
        while not self.file.exists():
            assert time.time() < deadline, "the scheduler did not start"
            time.sleep(0.1)
        time.sleep(0.5)  # the file is written whole before the scheduler listens
        self.address = json.loads(self.file.read_text())["address"]
        self.workers: list[subprocess.Popen] = []

    def _start(self, what: str, *args: str) -> subprocess.Popen:
        return subprocess.Popen([str(self.bin), what, "--scheduler-file", str(self.file), *args],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)  # fmt: skip

    def add_worker(self) -> None:
        self.workers.append(self._start("worker", "--nworkers", "1", "--nthreads", "1",
                                        "--host", "127.0.0.1", "--no-dashboard"))  # fmt: skip

    def kill_one(self) -> None:
        """SIGKILL the first worker (and its nanny, one session) and wait for it."""
        w = self.workers.pop(0)
        os.killpg(w.pid, signal.SIGKILL)
        w.wait()

    def kill_workers(self) -> None:
        for w in self.workers:
            os.killpg(w.pid, signal.SIGKILL)
            w.wait()
        self.workers = []

    def close(self) -> None:
        self.kill_workers()
        os.killpg(self.scheduler.pid, signal.SIGKILL)
        self.scheduler.wait()


@pytest.fixture
def dask_processes(tmp_path):
    pytest.importorskip("dask.distributed")
    procs = DaskProcesses(tmp_path)
    yield procs
    procs.close()


def test_two_campaigns_on_one_dask_scheduler_each_equal_their_local_run(tmp_path, dask_processes):
    """Two copies of one campaign file in two folders, each beside its own base scenario (the
    same variant names, the same file text, different set-ups) on one `dask scheduler` with a
    `dask worker` (issue #13): each campaign's rows are its own local run's. Before, the
    worker kept the first campaign's set-ups (calibration included) under the file's hash."""
    healthy = (TINY.parent / "../../scenarios/paper_healthy.toml").resolve().read_text()
    text = TINY.read_text().replace('base = "../../scenarios/paper_healthy.toml"',
                                    'base = "base.toml"')  # fmt: skip
    specs = []
    for name, sigma in (("a", "0.001"), ("b", "0.003")):
        folder = tmp_path / name
        folder.mkdir()
        (folder / "base.toml").write_text(healthy.replace("sigma = 0.001", f"sigma = {sigma}", 1))
        (folder / "campaign.toml").write_text(text)
        specs.append(load_campaign(folder / "campaign.toml").with_trials(3))
    dask_processes.add_worker()
    shared = [run_campaign(c, tmp_path / f"dask{i}", dask=dask_processes.address)
              for i, c in enumerate(specs)]  # fmt: skip
    local = [run_campaign(c, tmp_path / f"local{i}", workers=1) for i, c in enumerate(specs)]
    for got, expected in zip(shared, local, strict=True):
        pd.testing.assert_frame_equal(got, expected)
    assert not shared[0].equals(shared[1])  # the two set-ups do differ


def test_the_lost_worker_stops_in_one_line_and_resumes_to_the_same_table(
    six, tmp_path, dask_processes
):
    """Kill the only `dask worker` mid-campaign (issue #13): the campaign stops with one line
    (exit 2) once the cluster has had no worker for FTAIC_DASK_WORKER_TIMEOUT s; with a new
    worker, --resume completes the table, equal to the local run's."""
    _, full = six
    out, n = tmp_path / "lost", 24
    dask_processes.add_worker()
    env = {**os.environ, "FTAIC_DASK_WORKER_TIMEOUT": "3"}
    cmd = [sys.executable, "-m", "ftaic", "campaign", str(TINY), "--out", str(out), "--trials",
           str(n), "--dask", dask_processes.address]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env)  # fmt: skip
    deadline = time.time() + 240
    while not list((out / "parts").glob("part-*.parquet")):
        assert proc.poll() is None, proc.communicate()
        assert time.time() < deadline, "no part written"
        time.sleep(0.01)
    dask_processes.kill_workers()
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2, err
    said = [line for line in err.splitlines() if not line.startswith("ftaic: campaign tiny: ")]
    assert len(said) == 1 and "lost its workers" in said[0] and "--resume" in said[0]  # progress aside
    dask_processes.add_worker()
    again = subprocess.run([*cmd, "--resume"], capture_output=True, text=True, env=env,
                           timeout=300)  # fmt: skip
    assert again.returncode == 0, again.stderr
    pd.testing.assert_frame_equal(pd.read_parquet(out / "trials.parquet"),
                                  full[full.trial < n].reset_index(drop=True))  # fmt: skip


def test_a_worker_killed_mid_campaign_loses_nothing_with_another_left(six, tmp_path,
                                                                      dask_processes):  # fmt: skip
    """Two `dask worker` processes; one is killed (SIGKILL, worker and nanny) once the first
    part is written (issue #14): Dask runs its tasks again on the other, the campaign ends
    with exit 0, and its table equals the local run's, every trial once."""
    _, full = six
    out, n = tmp_path / "one_left", 48
    dask_processes.add_worker()
    dask_processes.add_worker()
    cmd = [sys.executable, "-m", "ftaic", "campaign", str(TINY), "--out", str(out), "--trials",
           str(n), "--dask", dask_processes.address]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 240
    while not list((out / "parts").glob("part-*.parquet")):
        assert proc.poll() is None, proc.communicate()
        assert time.time() < deadline, "no part written"
        time.sleep(0.01)
    dask_processes.kill_one()
    written_before = len(list((out / "parts").glob("part-*.parquet")))
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert written_before < n // CHUNK  # the kill came mid-campaign
    pd.testing.assert_frame_equal(pd.read_parquet(out / "trials.parquet"),
                                  full[full.trial < n].reset_index(drop=True))  # fmt: skip
