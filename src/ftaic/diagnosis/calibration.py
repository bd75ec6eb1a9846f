"""Calibration of the detector on healthy runs (SPEC §8): moments and run-level levels.

Two independent sets of healthy runs of the scenario with its faults removed:

1. ``runs`` runs give the residual moments r̄, C_r of each test (time-varying or static);
2. ``threshold_runs`` further runs, tested with those moments, give the largest Chebyshev-
   normalised statistic s = d²/n_r of each run (max over steps and tests). With
   ``run_level = "max"`` the alarm level is max(1, α · max over runs of s): a new healthy
   run exceeds the largest of R exchangeable runs with probability 1/(R + 1).

Calibration seeds come from a fixed entropy with their own spawn key, so they are
independent of every evaluation seed; results are cached on disk by a hash of the healthy
scenario's settings.
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from ftaic.diagnosis.fdi import Calibration
from ftaic.diagnosis.moments import MomentAccumulator, ResidualMoments
from ftaic.errors import ConfigError
from ftaic.gp import cache_dir
from ftaic.scenario import Scenario

CALIBRATION_ENTROPY = 20_210_604  # fixed: calibration never shares a stream with a run
MOMENTS_KEY, THRESHOLD_KEY = 1, 2
FORMAT_VERSION = 1
BATCH = 100

Progress = Callable[[int, int], None]


def healthy_scenario(s: Scenario) -> Scenario:
    """The scenario with its faults removed and the FDI on (what calibration runs)."""
    data = s.model_dump()
    data["faults"] = []
    data["fdi"]["enabled"] = True
    data["fdi"]["calibration"] = None
    return s.updated(data)


def calibration_seeds(kind: int, count: int) -> list[np.random.SeedSequence]:
    return [np.random.SeedSequence(CALIBRATION_ENTROPY, spawn_key=(kind, i)) for i in range(count)]


def calibration_key(s: Scenario) -> str:
    """Hash of everything that changes the healthy residuals or the calibration runs."""
    data = healthy_scenario(s).model_dump()
    for k in ("name", "description"):
        data.pop(k, None)
    data["simulation"].pop("seed", None)
    f = data["fdi"]
    keep = {
        k: f[k]
        for k in (
            "moments",
            "calibration_runs",
            "threshold_runs",
            "tests",
            "kappa_mu",
            "prior",
            "proprioceptive",
            "visual",
        )
    }
    data["fdi"] = keep
    payload = json.dumps({"scenario": data, "format": FORMAT_VERSION}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()[:20]


def _chunks(seeds: Sequence, size: int) -> list[Sequence]:
    return [seeds[i : i + size] for i in range(0, len(seeds), size)]


def _moment_chunk(args) -> dict[str, MomentAccumulator]:
    scenario, seeds, reference, threads = args
    from ftaic.sim.build import build_run
    from ftaic.sim.closed_loop import run

    setup = build_run(scenario, free_energy=False)
    r = run(setup, seeds, fdi_mode="monitor", record=(), reference=reference, workers=threads)
    assert setup.fdi is not None
    acc: dict[str, MomentAccumulator] = {}
    for test, key in (
        ("controller", "residual_c"),
        ("proprioceptive", "residual_p"),
        ("visual", "residual_v"),
    ):
        if key in r.extra:
            a = MomentAccumulator(setup.n_steps, r.extra[key].shape[-1])
            a.add(r.extra[key])
            acc[test] = a
    return acc


def _threshold_chunk(args) -> dict[str, np.ndarray]:
    scenario, seeds, moments, reference, threads = args
    from ftaic.sim.build import build_run
    from ftaic.sim.closed_loop import run

    setup = build_run(scenario, free_energy=False).with_calibration(Calibration(moments))
    r = run(setup, seeds, fdi_mode="test", record=(), reference=reference, workers=threads)
    alpha = scenario.fdi.alpha
    out: dict[str, np.ndarray] = {}
    for test in moments:
        key = f"norm_{test}"
        if key in r.extra:
            out[test] = np.nanmax(r.extra[key], axis=1) / alpha  # per-run max of d²/n_r
    return out


def _merge(parts: list[dict[str, MomentAccumulator]]) -> dict[str, MomentAccumulator]:
    total = parts[0]
    for part in parts[1:]:
        for name, acc in part.items():
            t = total[name]
            t.count += acc.count
            t.sum += acc.sum
            t.sum_outer += acc.sum_outer
            t.runs += acc.runs
    return total


def _map(
    fn, jobs: list, workers: int, progress: Progress | None, done: int, total: int, sizes: list[int]
):
    results = []
    if workers <= 1 or len(jobs) <= 1:
        for job, size in zip(jobs, sizes, strict=True):
            results.append(fn(job))
            done += size
            if progress:
                progress(done, total)
        return results, done
    import multiprocessing as mp

    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("fork")) as pool:
        for res, size in zip(pool.map(fn, jobs), sizes, strict=True):
            results.append(res)
            done += size
            if progress:
                progress(done, total)
    return results, done


def calibrate(
    scenario: Scenario,
    runs: int | None = None,
    threshold_runs: int | None = None,
    progress: Progress | None = None,
    workers: int | None = None,
    reference: bool = False,
) -> tuple[Calibration, dict]:
    """Healthy moments and run-level statistics for ``scenario``'s detector.

    The fast path runs each chunk of trials on ``workers`` threads in this process; the
    reference path runs chunks in ``workers`` processes."""
    healthy = healthy_scenario(scenario)
    f = healthy.fdi
    runs = f.calibration_runs if runs is None else runs
    threshold_runs = f.threshold_runs if threshold_runs is None else threshold_runs
    if runs < 10:
        raise ConfigError(f"--runs: got {runs}; expected at least 10 healthy runs (100+ advised)")
    workers = min(2, os.cpu_count() or 1) if workers is None else workers
    total = runs + threshold_runs
    seeds_m = calibration_seeds(MOMENTS_KEY, runs)
    chunks = _chunks(seeds_m, BATCH)
    procs, threads = (workers, 1) if reference else (1, workers)
    parts, done = _map(
        _moment_chunk,
        [(healthy, c, reference, threads) for c in chunks],
        procs,
        progress,
        0,
        total,
        [len(c) for c in chunks],
    )
    accumulators = _merge(parts)
    moments = {name: acc.moments(f.moments) for name, acc in accumulators.items()}
    maxima: dict[str, np.ndarray] = {}
    if threshold_runs > 0:
        seeds_t = calibration_seeds(THRESHOLD_KEY, threshold_runs)
        chunks = _chunks(seeds_t, BATCH)
        outs, done = _map(
            _threshold_chunk,
            [(healthy, c, moments, reference, threads) for c in chunks],
            procs,
            progress,
            done,
            total,
            [len(c) for c in chunks],
        )
        for name in outs[0]:
            maxima[name] = np.concatenate([o[name] for o in outs])
    tests = [t for t in f.tests if t in maxima]
    union = np.max(np.stack([maxima[t] for t in tests]), axis=0) if tests else np.zeros(0)
    union_level = float(union.max()) if union.size else 1.0
    cal = Calibration(
        moments=moments,
        levels={t: float(maxima[t].max()) for t in tests},
        union_level=union_level,
    )
    meta = {
        "scenario": scenario.name,
        "key": calibration_key(scenario),
        "runs": runs,
        "threshold_runs": threshold_runs,
        "moments": f.moments,
        "union_run_max": union.tolist(),
        "format": FORMAT_VERSION,
    }
    return cal, meta


def save_calibration(cal: Calibration, meta: dict, path: Path) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, np.ndarray] = {}
    for name, m in cal.moments.items():
        arrays[f"{name}__mean"] = m.mean
        arrays[f"{name}__cov"] = m.cov
    meta = dict(
        meta,
        levels=cal.levels,
        union_level=cal.union_level,
        kinds={n: m.kind for n, m in cal.moments.items()},
        runs_by_test={n: m.runs for n, m in cal.moments.items()},
    )
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}.npz")
    np.savez(tmp, **arrays)  # type: ignore[arg-type]
    os.replace(tmp, path)


def load_calibration(path: str | Path) -> tuple[Calibration, dict]:
    path = Path(path)
    try:
        with np.load(path) as data:
            meta = json.loads(bytes(data["meta"]).decode())
            moments = {
                name: ResidualMoments(
                    kind, data[f"{name}__mean"], data[f"{name}__cov"], meta["runs_by_test"][name]
                )
                for name, kind in meta["kinds"].items()
            }
    except FileNotFoundError:
        raise ConfigError(
            f"{path}: no such calibration file; run `ftaic calibrate` first"
        ) from None
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise ConfigError(
            f"{path}: not a calibration file written by `ftaic calibrate` ({exc})"
        ) from None
    return Calibration(moments, meta["levels"], meta["union_level"]), meta


def cached_calibration_path(s: Scenario) -> Path:
    return cache_dir() / "calibration" / f"{calibration_key(s)}.npz"


def calibration_for(
    scenario: Scenario,
    progress: Progress | None = None,
    announce: Callable[[str], None] | None = None,
    reference: bool = False,
) -> Calibration:
    """The scenario's calibration: its file, else the disk cache, else computed and cached."""
    if scenario.fdi.calibration is not None:
        cal, meta = load_calibration(scenario.fdi.calibration)
        if meta.get("key") != calibration_key(scenario):
            raise ConfigError(
                f"fdi.calibration: {scenario.fdi.calibration} was made for another set-up "
                f"(scenario {meta.get('scenario')!r}); recalibrate with `ftaic calibrate`"
            )
        return cal
    path = cached_calibration_path(scenario)
    if path.exists():
        try:
            return load_calibration(path)[0]
        except ConfigError:
            pass  # a corrupt cache entry is recomputed
    if announce:
        announce(
            f"calibrating the detector on {scenario.fdi.calibration_runs} + "
            f"{scenario.fdi.threshold_runs} healthy runs (cached in {path.parent})"
        )
    cal, meta = calibrate(scenario, progress=progress, reference=reference)
    save_calibration(cal, meta, path)
    return cal
