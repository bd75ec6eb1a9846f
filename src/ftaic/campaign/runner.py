"""Run a campaign: calibrate each variant, run the trials on an executor, keep every result.

Executors: local processes (default), a Dask cluster (``dask="tcp://host:8786"``) or a
Dask LocalCluster (``dask="local:N"``). Work goes out in chunks of :data:`CHUNK` trials; each
finished chunk is written at once as ``parts/part-<first>-<last>.parquet`` (to a temporary
name, then renamed, so a killed run leaves only whole parts). ``resume=True`` skips the trials
already in the parts; at the end the parts are merged into ``trials.parquet``, sorted by trial
and variant. Trial i depends only on (campaign seed, i), and the calibrations only on the
campaign, so the executor, the number of workers and interruptions do not change a number.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import sys
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, wait
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa

from ftaic.calibration import (
    VariantCalibration,
    calibrate_variant,
    needs_calibration,
    to_jsonable,
    variant_run_count,
    variant_setup,
)
from ftaic.calibration import variant_calibration_key as calibration_key
from ftaic.campaign import columns
from ftaic.campaign.progress import (
    close_run_reports,
    drain_run_reports,
    open_run_reports,
    run_reporter,
)
from ftaic.campaign.spec import Campaign
from ftaic.errors import ConfigError
from ftaic.files import write_atomically, write_text_atomically
from ftaic.processes import fork_pool

CHUNK = 4
Progress = Callable[[str, int, int], None]
_WORKER: dict[str, Any] = {}  # per worker process: the campaign's variant set-ups


def _digest(obj: Any) -> str:  # noqa: ANN401 - any JSON-able value
    text = json.dumps(obj, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def campaign_fingerprint(campaign: Campaign) -> dict[str, str]:
    """What a trial's result depends on, part by part (each hashed): the campaign file (the
    trial count aside), every variant's resolved scenario (the base scenario's content, not
    only its path), the campaign that calibrates it (``calibration_campaign``) and the
    package version."""
    from ftaic import __version__

    parts = {"campaign file": _digest(campaign.with_trials(1).to_toml())}
    for v in campaign.variants:
        parts[f"scenario of variant {v.name} (base scenario included)"] = _digest(
            campaign.variant_data(v.name)
        )
    source = campaign.calibration_source
    if source is not campaign:
        parts["calibration campaign"] = _digest(campaign_fingerprint(source))
    parts["ftaic version"] = __version__
    return parts


def campaign_hash(campaign: Campaign) -> str:
    """What the results depend on (:func:`campaign_fingerprint`), in one hash."""
    return _digest(campaign_fingerprint(campaign))


# -- work run in the workers -------------------------------------------------------------


def _calibrate_job(campaign: Campaign, name: str) -> VariantCalibration:
    """The variant's calibration, on the calibration trials of the campaign that calibrates
    it (its own, or ``calibration_campaign``'s variant of the same name)."""
    source = campaign.calibration_source
    variant = source.variant(name)
    base = variant_setup(source, variant, None)
    return calibrate_variant(source, variant, base, progress=run_reporter(name))


def _setups(campaign: Campaign, calibrations: dict[str, VariantCalibration | None]) -> dict:
    key = campaign_hash(campaign)
    if _WORKER.get("key") != key:
        _WORKER["setups"] = {
            v.name: variant_setup(campaign, v, calibrations.get(v.name)) for v in campaign.variants
        }
        _WORKER["key"] = key
    return _WORKER["setups"]


def _trials_job(
    campaign: Campaign, calibrations: dict[str, VariantCalibration | None], indices: list[int]
) -> list[dict[str, Any]]:
    from ftaic.campaign.trial import run_trial_index

    setups = _setups(campaign, calibrations)
    rows: list[dict[str, Any]] = []
    for i in indices:
        rows.extend(run_trial_index(campaign, i, setups))
    return rows


# -- executors ---------------------------------------------------------------------------


class _Local:
    """Processes on this machine (fork: the parent's imports and numba cache are shared);
    they exit when this process dies (:func:`ftaic.processes.exit_with_parent`)."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        open_run_reports()  # before the pool forks: its workers inherit the queue
        self.pool = fork_pool(workers, parent_stops_workers=True)  # close(cancel=True)

    def submit(self, fn, *args) -> Future:  # noqa: ANN001
        return self.pool.submit(fn, *args)

    def as_completed(self, futures: list, while_waiting: Callable[[], Any] | None = None
                     ) -> Iterator:  # fmt: skip
        """The futures as they finish; ``while_waiting`` is called every 0.25 s meanwhile."""
        pending = set(futures)
        while pending:
            done, pending = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
            if while_waiting is not None:
                while_waiting()
            yield from done

    def share(self, value: Any) -> Any:
        return value

    def close(self, cancel: bool = False) -> None:
        procs = list((getattr(self.pool, "_processes", None) or {}).values())
        manager = getattr(self.pool, "_executor_manager_thread", None)
        self.pool.shutdown(wait=not cancel, cancel_futures=cancel)
        if cancel:  # the running chunks are lost anyway: do not wait for them
            for p in procs:
                p.terminate()
            if manager is not None:  # its wakeup pipe closed before exit: Python 3.11's
                manager.join(timeout=5.0)  # exit hook races it ("Bad file descriptor")
        close_run_reports()


#: errors of a task that mean its worker was lost, not that the task failed
LOST = frozenset({"KilledWorker", "CommClosedError", "FutureCancelledError",
                  "FuturesCancelledError", "CancelledError"})  # fmt: skip


def worker_timeout() -> float:
    """``FTAIC_DASK_WORKER_TIMEOUT`` (s, default 60): how long a cluster may have no worker."""
    text = os.environ.get("FTAIC_DASK_WORKER_TIMEOUT", "60")
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not value > 0:
        raise ConfigError(
            f"FTAIC_DASK_WORKER_TIMEOUT: got {text!r}; expected a positive number of seconds"
        )
    return value


class _Dask:
    """A Dask distributed client: ``local:N`` starts a LocalCluster of N processes."""

    def __init__(self, address: str) -> None:
        from dask.distributed import Client, LocalCluster

        self.worker_timeout = worker_timeout()
        self.cluster = None
        if address.startswith("local:"):
            try:
                n = int(address.split(":", 1)[1])
            except ValueError:
                raise ConfigError(
                    f"--dask: got {address!r}; expected local:N (N workers) or tcp://host:port"
                ) from None
            self.cluster = LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None
            )
            self.client = Client(self.cluster)
        else:
            try:
                self.client = Client(address, timeout=10)
            except (OSError, ValueError, TypeError) as exc:  # unreachable, or no address
                reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                raise ConfigError(
                    f"--dask: cannot reach a scheduler at {address!r} ({reason}); give "
                    "tcp://host:port of a running `dask scheduler`, or local:N"
                ) from None
            self._wait_for_a_worker(address)
        self.workers = len(self.client.scheduler_info().get("workers", {})) or 1

    def _wait_for_a_worker(self, address: str) -> None:
        """A scheduler without workers would leave the campaign waiting without a word: wait
        ``FTAIC_DASK_WORKER_TIMEOUT`` s (default 60) for one, then say so."""
        timeout = self.worker_timeout
        try:
            self.client.wait_for_workers(1, timeout=timeout)
        except (TimeoutError, OSError):
            self.client.close()
            raise ConfigError(
                f"--dask: no worker joined the scheduler at {address} within {timeout:g} s; "
                f"start one with `dask worker {address}`"
            ) from None

    def submit(self, fn, *args):  # noqa: ANN001
        return self.client.submit(fn, *args, pure=False)

    def as_completed(self, futures: list, while_waiting: Callable[[], Any] | None = None
                     ) -> Iterator:  # fmt: skip
        """The futures as they finish (``while_waiting`` is called about every second); a
        cluster left without workers for
        ``FTAIC_DASK_WORKER_TIMEOUT`` s (a worker lost), or a task lost with its worker, is a
        one-line ConfigError: the finished trials are kept, ``--resume`` continues."""
        from dask.distributed import wait

        timeout = self.worker_timeout
        pending, alone_since = set(futures), None
        while pending:
            try:
                done, pending = wait(pending, timeout=1.0, return_when="FIRST_COMPLETED")
            except TimeoutError:  # nothing finished within the second
                done = set()
            except Exception as exc:  # futures cancelled with the lost worker
                if type(exc).__name__ not in LOST:
                    raise
                raise self._lost(type(exc).__name__) from None
            if while_waiting is not None:
                while_waiting()
            for fut in done:
                if fut.status == "cancelled":  # forgotten with its worker
                    raise self._lost("a task was cancelled")
                if fut.status == "error" and type(fut.exception()).__name__ in LOST:
                    raise self._lost(type(fut.exception()).__name__)
                yield fut
            if self.client.scheduler_info().get("workers"):
                alone_since = None
            elif alone_since is None:
                alone_since = time.monotonic()
            elif time.monotonic() - alone_since > timeout:
                raise self._lost(f"no worker for {timeout:g} s")

    def _lost(self, what: str) -> ConfigError:
        return ConfigError(
            f"--dask: the cluster lost its workers ({what}); the finished trials are kept: "
            "start a worker (`dask worker ADDRESS`) and run the same command with --resume"
        )

    def share(self, value: Any) -> Any:
        """``value`` on every worker, under a key of its content: scattered as a dict, its
        keys (the variant names) would be the cluster-wide keys, and a second campaign with
        the same variant names on the same scheduler would read the first one's data."""
        (future,) = self.client.scatter([value], broadcast=True, hash=True)
        return future

    def close(self, cancel: bool = False) -> None:
        if cancel:
            self.client.cancel(list(self.client.futures.values()) if self.client.futures else [])
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


# -- the run -----------------------------------------------------------------------------


def _part_name(indices: list[int]) -> str:
    return f"part-{indices[0]:06d}-{indices[-1]:06d}.parquet"


def finished_trials(out: Path) -> set[int]:
    """Trials whose rows are in the part files (every variant of a trial is in one part); a
    part that cannot be read (damaged outside ftaic: parts are renamed into place whole) is
    a ConfigError naming it and the fix."""
    done: set[int] = set()
    for part in sorted((out / "parts").glob("part-*.parquet")):
        try:
            trials = pd.read_parquet(part, columns=["trial"])["trial"]
        except (OSError, ValueError, pa.ArrowException) as exc:
            raise ConfigError(
                f"--resume: {part} is damaged ({str(exc).splitlines()[0]}); delete it "
                f"(`rm {part}`: its trials are run again) and run the same command"
            ) from None
        done.update(int(i) for i in trials.unique())
    return done


def _write_part(out: Path, indices: list[int], rows: list[dict[str, Any]]) -> None:
    path = out / "parts" / _part_name(indices)
    tmp = path.with_suffix(".tmp")
    try:
        columns.frame(rows).to_parquet(tmp, index=False)  # the rows checked against the declaration
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)  # a failed write (a full disk) leaves no part cut short


def merge_parts(out: Path, campaign: Campaign) -> pd.DataFrame:
    """All parts → one table, one row per (trial, variant), trials < count, sorted; the
    declared columns (:mod:`ftaic.campaign.columns`) in their order and dtypes, whatever the
    parts held (a part written by an earlier version may lack an all-null column)."""
    parts = sorted((out / "parts").glob("part-*.parquet"))
    frames = [columns.conform(pd.read_parquet(p), source=str(p)) for p in parts]
    if not frames:
        raise ConfigError(f"{out}: no finished trials to merge")
    df = pd.concat(frames, ignore_index=True)
    df = df[df["trial"] < campaign.trials.count]
    order = {v.name: j for j, v in enumerate(campaign.variants)}
    df = df.assign(_v=df["variant"].map(order)).sort_values(["trial", "_v"], kind="stable")
    df = df.drop_duplicates(["trial", "variant"]).drop(columns="_v").reset_index(drop=True)
    return canonical(df)


def _names_of(arrow_type: pa.DataType) -> tuple[str, ...]:
    return tuple(c.name for c in columns.COLUMNS if c.type == arrow_type)


#: the columns of each type, from the declaration (kept for callers of earlier versions)
INT_COLUMNS = _names_of(columns.INT)
STR_COLUMNS = frozenset(_names_of(columns.STRING))
BOOL_COLUMNS = frozenset(_names_of(columns.BOOL))


def canonical(df: pd.DataFrame) -> pd.DataFrame:
    """The trials table in the declared order and dtypes (:func:`ftaic.campaign.columns.conform`:
    ints, strings with NaN when missing, nullable booleans, floats with NaN when missing)."""
    return columns.conform(df)


def _prepare_out(out: Path, campaign: Campaign, resume: bool) -> None:
    manifest = out / "manifest.json"
    key = campaign_hash(campaign)
    if out.exists() and any((out / "parts").glob("part-*.parquet")) and not resume:
        raise ConfigError(
            f"--out: {out} already holds results; pass --resume to continue it or choose "
            "another directory"
        )
    for stale in (out / "parts").glob("*.tmp"):  # of a run killed mid-write: never whole
        stale.unlink(missing_ok=True)
    fingerprint = campaign_fingerprint(campaign)
    if resume and manifest.exists():
        _check_resumable(out, json.loads(manifest.read_text()), fingerprint, key)
    (out / "parts").mkdir(parents=True, exist_ok=True)
    (out / "calibration").mkdir(exist_ok=True)
    record = {"campaign": campaign.name, "campaign_hash": key, "fingerprint": fingerprint}
    write_text_atomically(manifest, json.dumps(record, indent=1) + "\n")
    write_text_atomically(out / "campaign.toml", campaign.to_toml())


def _check_resumable(out: Path, old: dict, fingerprint: dict[str, str], key: str) -> None:
    """Refuse to resume results made by something else, naming what changed."""
    if old.get("campaign_hash") == key:
        return
    before = old.get("fingerprint")
    if not isinstance(before, dict):
        what = "an earlier version of ftaic, which did not record what they depend on"
    else:
        parts = dict.fromkeys([*before, *fingerprint])
        changed = [k for k in parts if before.get(k) != fingerprint.get(k)]
        what = "a different " + ", ".join(changed)
    raise ConfigError(
        f"--resume: the results in {out} were made with {what}; continue with the setup that "
        "made them, or run into another --out"
    )


def run_campaign(
    campaign: Campaign,
    out: Path,
    workers: int | None = None,
    dask: str | None = None,
    resume: bool = False,
    progress: Progress | None = None,
) -> pd.DataFrame:
    """Calibrate, run every pending trial, merge: returns the trials table (also written to
    ``out/trials.parquet``). KeyboardInterrupt stops cleanly: finished parts are kept."""
    out = Path(out)
    _prepare_out(out, campaign, resume)
    executor: _Local | _Dask
    if dask:
        executor = _Dask(dask)
    else:
        executor = _Local(max(1, workers if workers is not None else (os.cpu_count() or 1)))
    try:
        calibrations = _calibrations(campaign, out, executor, progress)
        shared = executor.share(calibrations)
        done = finished_trials(out) if resume else set()
        pending = [i for i in range(campaign.trials.count) if i not in done]
        chunks = [pending[j : j + CHUNK] for j in range(0, len(pending), CHUNK)]
        total, finished = campaign.trials.count, campaign.trials.count - len(pending)
        if progress:
            progress("trials", finished, total)
        futures = {executor.submit(_trials_job, campaign, shared, c): c for c in chunks}
        for fut in executor.as_completed(list(futures)):
            indices = futures[fut]
            _write_part(out, indices, fut.result())
            finished += len(indices)
            if progress:
                progress("trials", finished, total)
    except BaseException:  # Ctrl-C, a lost cluster: the finished parts are kept
        executor.close(cancel=True)
        raise
    executor.close()
    df = merge_parts(out, campaign)
    write_atomically(out / "trials.parquet", lambda p: df.to_parquet(p, index=False))
    return df


def _save_calibration(path: Path, key: str, vc: VariantCalibration) -> None:
    """The calibration with its key, through a temporary name (a killed run leaves none)."""
    data = pickle.dumps({"key": key, "calibration": vc})
    write_atomically(path, lambda tmp: tmp.write_bytes(data))


def _load_calibration(path: Path, key: str) -> VariantCalibration | None:
    """A variant's saved calibration; None (recomputed) when the file is damaged or holds
    another key's (a file copied over it)."""
    try:
        saved = pickle.loads(path.read_bytes())
    except (pickle.UnpicklingError, EOFError, AttributeError, ImportError, IndexError,
            TypeError, ValueError):  # fmt: skip
        return None
    if not (isinstance(saved, dict) and saved.get("key") == key):
        return None
    vc = saved.get("calibration")
    return vc if isinstance(vc, VariantCalibration) else None


def _calibrations(
    campaign: Campaign, out: Path, executor: _Local | _Dask, progress: Progress | None
) -> dict[str, VariantCalibration | None]:
    """One calibration per calibration key, cached in ``out/calibration``; ``progress``
    counts their healthy runs (docs/campaigns.md#progress)."""
    keys = {v.name: calibration_key(campaign, v) for v in campaign.variants}
    wanted = {keys[v.name]: v.name for v in campaign.variants if needs_calibration(campaign, v)}
    source = campaign.calibration_source
    runs = {name: variant_run_count(source.variant_scenario(name).fdi) for name in wanted.values()}
    found: dict[str, VariantCalibration] = {}
    jobs = {}
    for key, name in wanted.items():
        path = out / "calibration" / f"{key}.pkl"
        loaded = _load_calibration(path, key) if path.exists() else None
        if loaded is not None:
            found[key] = loaded
        else:
            if path.exists():  # damaged, or another calibration under this one's name
                print(f"ftaic: {path} is not this variant's calibration: recomputed",
                      file=sys.stderr)  # fmt: skip
            jobs[executor.submit(_calibrate_job, campaign, name)] = key
    done = {wanted[key]: runs[wanted[key]] for key in found}

    def report() -> None:
        if progress and wanted:
            progress("calibration", sum(done.values()), sum(runs.values()))

    def drain() -> None:
        if drain_run_reports(done):
            report()

    report()
    for fut in executor.as_completed(list(jobs), while_waiting=drain):
        key = jobs[fut]
        found[key] = fut.result()
        _save_calibration(out / "calibration" / f"{key}.pkl", key, found[key])
        done[wanted[key]] = runs[wanted[key]]
        report()
    record = {v.name: {"key": keys[v.name]} for v in campaign.variants}
    for v in campaign.variants:
        vc = found.get(keys[v.name])
        if vc is not None:
            record[v.name].update(to_jsonable(vc))
    write_text_atomically(out / "calibration" / "calibration.json",
                          json.dumps(record, indent=2) + "\n")  # fmt: skip
    return {v.name: found.get(keys[v.name]) for v in campaign.variants}
