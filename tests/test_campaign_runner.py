"""`ftaic campaign`: reproducible trials whatever the count, executor or interruptions."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from ftaic.campaign.runner import run_campaign
from ftaic.campaign.spec import load_campaign
from ftaic.campaign.summary import summarize, write_outputs

from .conftest import without_progress

TINY = Path(__file__).parent / "data" / "tiny_campaign.toml"


def _run(tmp: Path, name: str, trials: int, **kwargs) -> pd.DataFrame:
    c = load_campaign(TINY).with_trials(trials)
    return run_campaign(c, tmp / name, **kwargs)


FULL = 96  # trials of the uninterrupted reference run (24 parts of 4, ~0.06 s each)


@pytest.fixture(scope="module")
def six(tmp_path_factory) -> tuple[Path, pd.DataFrame]:
    """The uninterrupted reference: 96 trials on 2 local processes (folder "six")."""
    tmp = tmp_path_factory.mktemp("campaign")
    return tmp, _run(tmp, "six", FULL, workers=2)


def test_table_has_one_row_per_trial_and_variant(six):
    _, df = six
    assert list(df.columns[:2]) == ["trial", "variant"]
    assert len(df) == FULL * 2
    assert sorted(set(zip(df.trial, df.variant, strict=True))) == sorted(
        (i, v) for i in range(FULL) for v in ("uaic_dyn", "aic_static")
    )
    assert (df.status == "ok").all(), df[df.status != "ok"][["trial", "variant", "error"]]
    assert df.healthy.sum() == 2 * FULL // 3  # trials 2, 5, 8, ... (healthy_every = 3)
    fault = df[~df.healthy]
    assert fault.detected.notna().all() and fault.delay_s.notna().any()


def test_first_trials_do_not_depend_on_the_count_or_the_workers(six, tmp_path):
    _, full = six
    df6 = _run(tmp_path, "first", 6, workers=1)
    pd.testing.assert_frame_equal(df6, full[full.trial < 6].reset_index(drop=True))


def test_dask_local_cluster_gives_the_local_results(six, tmp_path):
    pytest.importorskip("dask.distributed")
    _, full = six
    df = _run(tmp_path, "dask", 6, dask="local:2")
    pd.testing.assert_frame_equal(df, full[full.trial < 6].reset_index(drop=True))


def _as_in_a_terminal() -> None:
    """Ctrl-C's default action: a shell that starts a job in the background (as `cmd &` in
    a script does, and CI may) makes it ignore SIGINT, and its children inherit that."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _cli(out: Path, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "ftaic", "campaign", str(TINY), "--out", str(out), *extra]
    return subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
        preexec_fn=_as_in_a_terminal,
    )  # fmt: skip


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_interrupted_then_resumed_equals_uninterrupted(six, tmp_path, sig):
    _, full = six
    out = tmp_path / "killed"
    proc = _cli(out, "--workers", "1", "--trials", str(FULL))
    deadline = time.time() + 240
    first = FULL // 4 // 4  # parts of 4 trials: 6 of 24 written, ~1 s of parts left
    while len(list((out / "parts").glob("part-*.parquet"))) < first:
        assert proc.poll() is None, proc.communicate()
        assert time.time() < deadline, "no part written"
        time.sleep(0.01)
    os.killpg(proc.pid, sig)  # the whole group, as Ctrl-C in a terminal or a lost machine
    _, err = proc.communicate(timeout=120)
    if sig == signal.SIGINT:
        assert proc.returncode == 130, err
        assert "--resume" in err
    parts = list((out / "parts").glob("part-*.parquet"))
    assert first <= len(parts) < FULL // 4, "not interrupted part-way"
    assert not list((out / "parts").glob("*.tmp"))
    resume = ["--resume", "--trials", str(FULL)]
    again = subprocess.run(
        [sys.executable, "-m", "ftaic", "campaign", str(TINY), "--out", str(out), *resume],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert again.returncode == 0, again.stderr
    pd.testing.assert_frame_equal(pd.read_parquet(out / "trials.parquet"), full)


def test_an_existing_folder_needs_resume(six):
    tmp, _ = six
    res = subprocess.run(
        [sys.executable, "-m", "ftaic", "campaign", str(TINY), "--out", str(tmp / "six")],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 2
    assert without_progress(res.stderr).count("\n") == 1 and "--resume" in res.stderr


def test_a_trial_that_raises_is_recorded_and_the_campaign_goes_on(tmp_path, monkeypatch):
    from ftaic.campaign import trial as trial_module

    real = trial_module._metrics

    def flaky(campaign, variant, setup, trial):
        if trial.index == 1 and variant.name == "uaic_dyn":
            raise RuntimeError("boom")
        return real(campaign, variant, setup, trial)

    monkeypatch.setattr(trial_module, "_metrics", flaky)
    df = _run(tmp_path, "flaky", 3, workers=1)  # fork: the workers inherit the patch
    bad = df[df.status == "failed"]
    assert list(zip(bad.trial, bad.variant, strict=True)) == [(1, "uaic_dyn")]
    assert "RuntimeError: boom" in bad.error.iloc[0]
    assert bad.seed.iloc[0] == df[df.trial == 1].seed.iloc[1]  # its seed is kept
    assert (df[df.status != "failed"].status == "ok").all()


def test_summary_and_report(six):
    tmp, df = six
    c = load_campaign(TINY)
    out = tmp / "six"
    summary = write_outputs(out, df, c, {"executor": "test"})
    assert set(summary.variant) == {"uaic_dyn", "aic_static"}
    healthy = summary[summary.fault_kind == "healthy"].set_index("variant")
    assert (healthy.fa_run_n == FULL // 3).all()
    assert 0 <= healthy.loc["uaic_dyn", "fa_run_low"] <= healthy.loc["uaic_dyn", "fa_run_high"]
    rows = summarize(df, c).set_index(["variant", "fault_kind"])
    k = rows.loc[("uaic_dyn", "all"), "detected_k"]
    assert k == df[(df.variant == "uaic_dyn") & ~df.healthy].detected.sum()
    fault = df[~df.healthy.astype(bool) & (df.status == "ok")]
    for v in ("uaic_dyn", "aic_static"):
        flags = fault[fault.variant == v].multiple_isolations
        assert rows.loc[(v, "all"), "multiple_isolations"] == int(flags.fillna(False).sum())
    text = (out / "report.md").read_text()
    for heading in ("False alarms on healthy trials", "Detection rate", "Isolation accuracy"):
        assert heading in text
    assert "| isolated more than once |" in text
    assert (out / "summary.csv").exists()
    assert all(
        (out / "figures" / f).exists()
        for f in (
            "fa_vs_alpha.png",
            "delay_distributions.png",
            "detection_vs_false_alarm.png",
            "isolation_confusion.png",
        )
    )


def test_resume_refuses_an_edited_base_scenario_naming_it(tmp_path):
    """The campaign file names its base scenario by path; the results depend on its content
    (issue #13): an edit between a run and its --resume is refused in one line, exit 2."""
    base = tmp_path / "base.toml"
    base.write_text((TINY.parent / "../../scenarios/paper_healthy.toml").resolve().read_text())
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY.read_text().replace('base = "../../scenarios/paper_healthy.toml"',
                                             'base = "base.toml"'))  # fmt: skip
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "ftaic", "campaign", str(spec), "--out", str(out), "--trials"]
    first = subprocess.run([*cmd, "2", "--workers", "1"], capture_output=True, text=True)
    assert first.returncode == 0, first.stderr
    unchanged = subprocess.run([*cmd, "3", "--workers", "1", "--resume"], capture_output=True,
                               text=True)  # fmt: skip
    assert unchanged.returncode == 0, unchanged.stderr  # the same setup resumes
    base.write_text(base.read_text().replace("sigma = 0.001", "sigma = 0.002", 1))
    edited = subprocess.run([*cmd, "4", "--workers", "1", "--resume"], capture_output=True,
                            text=True)  # fmt: skip
    assert edited.returncode == 2
    assert without_progress(edited.stderr).count("\n") == 1
    assert "scenario of variant uaic_dyn" in edited.stderr
    assert "campaign file" not in edited.stderr  # the campaign file itself did not change
    assert len(pd.read_parquet(out / "trials.parquet")) == 3 * 2  # nothing was added


@pytest.mark.parametrize("damage", ["truncated", "swapped"])
def test_a_damaged_calibration_file_is_recomputed_on_resume(six, tmp_path, damage):
    """The campaign's calibration is written with its key to a temporary name and renamed;
    one damaged anyway (truncated), or another variant's copied over it (swapped: a valid
    file under the wrong name), is recomputed, not a traceback or a wrong result: the table
    is the same."""
    _, full = six
    _run(tmp_path, "cut", 2, workers=1)
    saved = sorted((tmp_path / "cut" / "calibration").glob("*.pkl"))
    assert len(saved) == 2  # the tiny campaign's two variants
    if damage == "truncated":
        for path in saved:
            path.write_bytes(path.read_bytes()[:100])
    else:
        first, second = (p.read_bytes() for p in saved)
        saved[0].write_bytes(second)
        saved[1].write_bytes(first)
    df = _run(tmp_path, "cut", 3, workers=1, resume=True)
    pd.testing.assert_frame_equal(df, full[full.trial < 3].reset_index(drop=True))
    assert not list((tmp_path / "cut" / "calibration").glob("*.tmp*"))


def _session(sid: int) -> list[int]:
    """The live processes of session ``sid`` (zombies aside), from /proc."""
    alive = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[3]) == sid and fields[0] != "Z":  # fields: state, ppid, pgrp, session
            alive.append(int(stat.parent.name))
    return alive


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_no_worker_outlives_the_killed_campaign(tmp_path, sig):
    """SIGKILL or SIGTERM of the campaign's own process (not its group): no process of the
    campaign is alive 5 s later (issue #13); SIGTERM is handled as Ctrl-C."""
    out = tmp_path / "killed"
    proc = _cli(out, "--workers", "2", "--trials", str(FULL))
    deadline = time.time() + 240
    while not list((out / "parts").glob("part-*.parquet")):
        assert proc.poll() is None, proc.communicate()
        assert time.time() < deadline, "no part written"
        time.sleep(0.01)
    assert len(_session(proc.pid)) >= 3  # the campaign and its 2 workers
    os.kill(proc.pid, sig)
    _, err = proc.communicate(timeout=60)
    if sig == signal.SIGTERM:
        assert proc.returncode == 130 and "--resume" in err, (proc.returncode, err)
    time.sleep(5)
    left = _session(proc.pid)
    assert left == [], [Path(f"/proc/{p}/cmdline").read_bytes()[:200] for p in left]


def _campaign_cli(out: Path, *extra: str, env: dict | None = None) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "ftaic", "campaign", str(TINY), "--out", str(out), *extra]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300,
                          env=None if env is None else {**os.environ, **env})  # fmt: skip


def test_a_damaged_part_on_resume_is_named_with_the_fix(tmp_path):
    """A part cut short outside ftaic (a copy, a full disk): --resume says which and how to
    go on in one line, exit 2; following the advice completes the table."""
    out = tmp_path / "out"
    assert _campaign_cli(out, "--trials", "8", "--workers", "1").returncode == 0
    part = sorted((out / "parts").glob("part-*.parquet"))[1]
    part.write_bytes(part.read_bytes()[:200])
    res = _campaign_cli(out, "--trials", "8", "--workers", "1", "--resume")
    assert res.returncode == 2 and without_progress(res.stderr).count("\n") == 1, res.stderr
    assert part.name in res.stderr and f"rm {part}" in res.stderr
    part.unlink()
    again = _campaign_cli(out, "--trials", "8", "--workers", "1", "--resume")
    assert again.returncode == 0, again.stderr
    assert len(pd.read_parquet(out / "trials.parquet")) == 8 * 2


def test_a_bad_dask_address_is_one_line(tmp_path):
    res = _campaign_cli(tmp_path / "out", "--trials", "2", "--dask", "foo://bar")
    assert res.returncode == 2 and without_progress(res.stderr).count("\n") == 1, res.stderr
    assert "--dask" in res.stderr and "foo://bar" in res.stderr


def test_a_scheduler_without_workers_is_said_after_the_timeout(tmp_path):
    dd = pytest.importorskip("dask.distributed")
    with dd.LocalCluster(n_workers=0, processes=True, dashboard_address=None) as cluster:
        res = _campaign_cli(tmp_path / "out", "--trials", "2", "--dask",
                            cluster.scheduler_address, env={"FTAIC_DASK_WORKER_TIMEOUT": "2"})  # fmt: skip
    assert res.returncode == 2 and without_progress(res.stderr).count("\n") == 1, res.stderr
    assert "no worker joined" in res.stderr and "dask worker" in res.stderr


def test_a_full_disk_stops_the_campaign_in_one_line_keeping_what_is_written(tmp_path):
    """A file-size limit (a full disk alike) while the campaign writes: exit 2 with one
    `error:` line saying --resume continues, no traceback, no file cut short (issue #13)."""
    import resource

    limit = 8 * 1024  # a calibration file of the tiny campaign is larger

    def small_files() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    out = tmp_path / "full"
    cmd = [sys.executable, "-m", "ftaic", "campaign", str(TINY), "--out", str(out), "--trials",
           "4", "--workers", "1"]  # fmt: skip
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300,
                         preexec_fn=small_files)  # fmt: skip
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr and res.stderr.count("error:") == 1
    assert "cannot write into" in res.stderr and "--resume" in res.stderr
    assert not [p for p in out.rglob("*") if ".tmp" in p.name]


def test_the_dask_worker_timeout_is_read_once_and_checked(monkeypatch):
    from ftaic.campaign.runner import worker_timeout
    from ftaic.errors import ConfigError

    monkeypatch.setenv("FTAIC_DASK_WORKER_TIMEOUT", "2.5")
    assert worker_timeout() == 2.5
    monkeypatch.delenv("FTAIC_DASK_WORKER_TIMEOUT")
    assert worker_timeout() == 60.0
    for bad in ("abc", "0", "-3", "nan"):
        monkeypatch.setenv("FTAIC_DASK_WORKER_TIMEOUT", bad)
        with pytest.raises(ConfigError, match="FTAIC_DASK_WORKER_TIMEOUT: got"):
            worker_timeout()


# -- progress (issue #14 item 5) -----------------------------------------------------------


def test_the_calibration_progress_counts_every_healthy_run(tmp_path):
    """One total, the runs of every calibration; from 0 to it, never backwards."""
    from ftaic.calibration import needs_calibration, variant_run_count

    c = load_campaign(TINY).with_trials(2)
    seen: list[tuple[str, int, int]] = []
    run_campaign(c, tmp_path / "p", workers=2, progress=lambda *a: seen.append(a))
    done = [d for phase, d, _ in seen if phase == "calibration"]
    totals = {t for phase, _, t in seen if phase == "calibration"}
    expected = sum(variant_run_count(c.variant_scenario(v.name).fdi)
                   for v in c.variants if needs_calibration(c, v))  # fmt: skip
    assert totals == {expected} and expected == 20  # 10 runs each (tiny_campaign.toml)
    assert done[0] == 0 and done[-1] == expected and done == sorted(done)


def test_a_forked_worker_reports_its_runs_through_the_queue():
    import multiprocessing as mp

    from ftaic.campaign import progress

    progress.open_run_reports()
    try:
        def work() -> None:
            report = progress.run_reporter("v")
            assert report is not None
            for k in range(1, 6):
                report(k, 5)

        p = mp.get_context("fork").Process(target=work)
        p.start()
        p.join(10)
        assert p.exitcode == 0
        runs: dict[str, int] = {}
        deadline = time.monotonic() + 5
        while runs.get("v") != 5 and time.monotonic() < deadline:
            progress.drain_run_reports(runs)
        assert runs == {"v": 5}
    finally:
        progress.close_run_reports()
    assert progress.run_reporter("v") is None  # no queue: a Dask worker reports nothing


def test_a_cancelled_local_pool_has_no_thread_left_for_the_exit_hook():
    """Python 3.11's exit hook of ProcessPoolExecutor writes to the wakeup pipe of every
    manager thread still alive, racing the thread's own close: a traceback ending in "Bad
    file descriptor" after the one-line error of a full disk. close(cancel=True) joins it."""
    import time

    from ftaic.campaign.runner import _Local

    local = _Local(1)
    local.submit(time.sleep, 30.0)
    manager = local.pool._executor_manager_thread
    time.sleep(0.5)  # the worker has started the task
    local.close(cancel=True)
    assert manager is not None and not manager.is_alive()
