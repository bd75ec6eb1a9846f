"""Calibrating detectors on healthy runs, on either path: a scenario's (seeded healthy runs
of it, cached on disk) and a campaign variant's (the campaign's own healthy calibration
trials). The pure parts (seeds, keys, the file format) are :mod:`ftaic.diagnosis.calibration`.

Both run the same two phases (docs/conventions.md#fault-detection):

1. **moments**: healthy runs in ``fdi_mode = "monitor"`` give each test's residual moments
   r̄, C_r (:func:`accumulate_moments`);
2. **run level** (when asked): further healthy runs tested with those moments give each
   test's largest normalised statistic per run (:func:`run_maxima`); with ``run_level =
   "max"`` the alarm level is max(1, α · the largest of them).

A scenario's moments are accumulated per step (then pooled for ``moments = "static"``); a
campaign's pooled as they come (its trials' goals differ, so only static moments apply).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ftaic.campaign.sampling import calibration_trial, trial_scenario
from ftaic.campaign.spec import Campaign, Variant
from ftaic.config.scenario_schema import Scenario
from ftaic.diagnosis.calibration import (
    FORMAT_VERSION,
    MOMENTS_KEY,
    THRESHOLD_KEY,
    cached_calibration_path,
    calibration_key,
    calibration_problem,
    calibration_seeds,
    healthy_scenario,
    load_calibration,
    save_calibration,
)
from ftaic.diagnosis.disturbance import DisturbanceCalibration, ResidualSums
from ftaic.diagnosis.fdi import Calibration
from ftaic.diagnosis.moments import MomentAccumulator
from ftaic.diagnosis.sequential import scales_from_maxima
from ftaic.errors import ConfigError
from ftaic.gp import write_to_cache
from ftaic.processes import fork_pool
from ftaic.sim.build import RunSetup, build_run
from ftaic.sim.dispatch import run
from ftaic.sim.result import SimulationResult
from ftaic.vocabulary import TESTS

Progress = Callable[[int, int], None]
BATCH = 100  # a scenario's healthy runs per batch
#: a campaign's run-level calibration trials start here in its calibration stream
THRESHOLD_OFFSET = 500_000


# -- the two phases ----------------------------------------------------------------------


def accumulate_moments(
    results: Iterable[SimulationResult], pooled: bool, into: dict[str, MomentAccumulator]
) -> dict[str, MomentAccumulator]:
    """Add the monitored residuals of ``results`` to each test's accumulator (per step, or
    ``pooled`` into one row as they come)."""
    for r in results:
        mon = r.monitor
        assert mon is not None, "calibration runs record their residuals (fdi_mode monitor)"
        for test, res in (("controller", mon.controller), ("proprioceptive", mon.proprioceptive),
                          ("visual", mon.visual)):  # fmt: skip
            if res is None:
                continue
            if test not in into:
                into[test] = MomentAccumulator(1 if pooled else res.shape[1], res.shape[-1])
            into[test].add(res.reshape(-1, 1, res.shape[-1]) if pooled else res)
    return into


def run_maxima(results: Iterable[SimulationResult], tests: Sequence[str]) -> dict[str, list[float]]:
    """Each test's largest normalised statistic per healthy run (the run's streamed maximum
    of statistic / level, the level being 1 in calibration)."""
    out: dict[str, list[float]] = {t: [] for t in tests}
    for r in results:
        summary = r.summary
        for t in tests:
            if t in summary.tests:
                out[t].extend(float(x) for x in summary.max_ratio(t))
    return {t: v for t, v in out.items() if v}


# -- a scenario --------------------------------------------------------------------------


def _monitor_batch(args) -> tuple[dict[str, MomentAccumulator], ResidualSums | None]:  # noqa: ANN001
    """A batch's moment accumulators, and the disturbance rule's residual sums (when it
    runs)."""
    scenario, seeds, reference, threads = args
    setup = build_run(scenario, free_energy=False)
    r = run(setup, seeds, fdi_mode="monitor", record=(), reference=reference, workers=threads)
    return accumulate_moments([r], pooled=False, into={}), disturbance_sums(r, scenario)


def disturbance_sums(r: SimulationResult, s: Scenario) -> ResidualSums | None:
    """The rule's residual sums of healthy runs from step W on (None: the rule is off)."""
    mon = r.monitor
    if mon is None or mon.disturbance is None:
        return None
    sums = ResidualSums(mon.disturbance.shape[-1])
    sums.add(mon.disturbance, s.fdi.disturbance.window)
    return sums


def _test_batch(args) -> tuple[dict[str, list[float]], np.ndarray | None]:  # noqa: ANN001
    """Each test's run maxima, and the rule's group maxima (B, 4) when it runs."""
    scenario, seeds, cal, reference, threads = args
    setup = build_run(scenario, free_energy=False).with_calibration(cal)
    r = run(setup, seeds, fdi_mode="test", record=(), reference=reference, workers=threads)
    assert r.detector is not None
    return run_maxima([r], list(cal.moments)), r.detector.disturbance_group_max


def _sequential_batch(args) -> tuple[np.ndarray | None, np.ndarray | None]:  # noqa: ANN001
    """The per-run maxima of each raw statistic of a batch tested with unit scales: the
    sequential test's (B, 3, L + 1, D) and the disturbance rule's (B, L + 1, C)."""
    scenario, seeds, moments, dist, reference, threads = args
    setup = build_run(scenario, free_energy=False)
    setup = setup.with_calibration(
        Calibration(moments, scales=unit_scales(setup, moments), disturbance=dist)
    )
    r = run(setup, seeds, fdi_mode="test", record=(), reference=reference, workers=threads)
    assert r.detector is not None
    return r.detector.sequential_max, r.detector.disturbance_max


def unit_disturbance(sums: ResidualSums | None, families: int) -> DisturbanceCalibration | None:
    """The rule's moments with scales of 1 and no level (calibration's second pass)."""
    if sums is None:
        return None
    mean, sd = sums.moments()
    return DisturbanceCalibration(mean, sd, np.ones((families, mean.size)), np.full(4, np.inf))


def unit_scales(setup: RunSetup, moments: dict) -> dict[str, np.ndarray]:  # noqa: ANN001
    """Scales of 1 for every test: its statistics as they are (calibration's first pass)."""
    L = len(setup.scenario.fdi.sequential.drifts)
    return {name: np.ones((L + 1, m.mean.shape[-1])) for name, m in moments.items()}


def scales_of(maxima: np.ndarray, moments: dict, quantile: float) -> dict[str, np.ndarray]:  # noqa: ANN001
    """Per test (L + 1, d) the ``quantile`` of the per-run maxima (runs, 3, L + 1, D)."""
    out = {}
    for name, m in moments.items():
        t, d = TESTS.index(name), m.mean.shape[-1]
        out[name] = scales_from_maxima(maxima[:, t, :, :d], quantile)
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


def _map(fn, jobs: list, workers: int, progress: Progress | None, done: int, total: int):  # noqa: ANN001
    """fn over jobs (a batch of seeds each) in ``workers`` processes; progress by runs."""
    results = []
    sizes = [len(job[1]) for job in jobs]
    if workers <= 1 or len(jobs) <= 1:
        outputs: Iterable = map(fn, jobs)
        pool = None
    else:
        pool = fork_pool(workers)
        outputs = pool.map(fn, jobs)
    try:
        for res, size in zip(outputs, sizes, strict=True):
            results.append(res)
            done += size
            if progress:
                progress(done, total)
    finally:
        if pool is not None:
            pool.shutdown()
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

    The fast path runs each batch of runs on ``workers`` threads in this process; the
    reference path runs batches in ``workers`` processes."""
    healthy = healthy_scenario(scenario)
    f = healthy.fdi
    runs = f.calibration_runs if runs is None else runs
    threshold_runs = f.threshold_runs if threshold_runs is None else threshold_runs
    if runs < 10:
        raise ConfigError(f"--runs: got {runs}; expected at least 10 healthy runs (100+ advised)")
    if f.detector == "sequential" and threshold_runs < 10:
        raise ConfigError(
            f"--threshold-runs: got {threshold_runs}; the sequential test's level is the largest "
            "statistic of its threshold runs: give at least 10 (200 advised)"
        )
    workers = min(2, os.cpu_count() or 1) if workers is None else workers
    procs, threads = (workers, 1) if reference else (1, workers)
    sequential, rule = f.detector == "sequential", f.disturbance.enabled
    total = runs * (2 if sequential or rule else 1) + threshold_runs
    seeds = calibration_seeds(MOMENTS_KEY, runs)
    batches = [seeds[i : i + BATCH] for i in range(0, runs, BATCH)]
    jobs = [(healthy, batch, reference, threads) for batch in batches]
    parts, done = _map(_monitor_batch, jobs, procs, progress, 0, total)
    moments = {name: acc.moments(f.moments) for name, acc in _merge([p[0] for p in parts]).items()}
    families = len(f.sequential.drifts) + 1
    dist = unit_disturbance(_merge_sums([p[1] for p in parts]), families)
    scales: dict[str, np.ndarray] = {}
    if sequential or rule:  # the same runs tested with unit scales: each statistic's scale
        seq_jobs = [(healthy, batch, moments, dist, reference, threads) for batch in batches]
        outs, done = _map(_sequential_batch, seq_jobs, procs, progress, done, total)
        q = f.sequential.scale_quantile
        if sequential:
            scales = scales_of(np.concatenate([o[0] for o in outs]), moments, q)
        if dist is not None:
            rule_scales = scales_from_maxima(np.concatenate([o[1] for o in outs]), q)
            dist = dataclasses.replace(dist, scales=rule_scales)
    maxima: dict[str, np.ndarray] = {}
    if threshold_runs > 0:
        seeds = calibration_seeds(THRESHOLD_KEY, threshold_runs)
        tested = Calibration(moments, scales=scales, disturbance=dist)
        test_jobs = [(healthy, seeds[i : i + BATCH], tested, reference, threads)
                     for i in range(0, threshold_runs, BATCH)]  # fmt: skip
        outs, done = _map(_test_batch, test_jobs, procs, progress, done, total)
        for name in outs[0][0]:
            maxima[name] = np.concatenate([o[0][name] for o in outs]) / (1.0 if sequential else f.alpha)
        if dist is not None:  # each group's level: the largest of its threshold runs
            dist = dataclasses.replace(dist, levels=np.concatenate([o[1] for o in outs]).max(0))
    return _scenario_calibration(scenario, moments, scales, maxima, dist, runs, threshold_runs)


def _merge_sums(parts: list[ResidualSums | None]) -> ResidualSums | None:
    if parts[0] is None:
        return None
    total = parts[0]
    for part in parts[1:]:
        total = total.merge(part)  # type: ignore[arg-type]
    return total


def _scenario_calibration(scenario: Scenario, moments: dict, scales: dict, maxima: dict,  # noqa: ANN001
                          dist: DisturbanceCalibration | None, runs: int,
                          threshold_runs: int) -> tuple[Calibration, dict]:  # fmt: skip
    """The calibration of the phases' results and its file's meta data."""
    f = scenario.fdi
    tests = [t for t in f.tests if t in maxima]
    union = np.max(np.stack([maxima[t] for t in tests]), axis=0) if tests else np.zeros(0)
    levels: dict[str, float] = {t: float(maxima[t].max()) for t in tests}
    level = float(union.max()) if union.size else 1.0
    if f.detector == "sequential":  # the union level of the CUSUMs, none of the per-step test's
        cal = Calibration(moments, {}, 1.0, scales, level, dist)
    else:
        cal = Calibration(moments, levels, level, disturbance=dist)
    meta = {"scenario": scenario.name, "key": calibration_key(scenario), "runs": runs,
            "threshold_runs": threshold_runs, "moments": f.moments, "detector": f.detector,
            "union_run_max": union.tolist(), "format": FORMAT_VERSION}  # fmt: skip
    return cal, meta


def calibration_for(
    scenario: Scenario,
    progress: Progress | None = None,
    announce: Callable[[str], None] | None = None,
    reference: bool = False,
) -> Calibration:
    """The scenario's calibration: its file, else the disk cache, else computed and cached."""
    if scenario.fdi.calibration is not None:
        cal, meta = load_calibration(scenario.fdi.calibration)
        problem = calibration_problem(cal, meta, scenario)
        if problem is not None:
            raise ConfigError(
                f"fdi.calibration: {scenario.fdi.calibration} is not this scenario's: "
                f"{problem}; recalibrate with `ftaic calibrate`"
            )
        return cal
    path = cached_calibration_path(scenario)
    if path.exists():
        try:
            cal, meta = load_calibration(path)
        except ConfigError:
            pass  # a corrupt cache entry is recomputed
        else:
            problem = calibration_problem(cal, meta, scenario)
            if problem is None:
                return cal
            if announce:  # a readable entry that is not this scenario's: said, recomputed
                announce(f"the cached calibration {path.name} is not this scenario's ({problem})")
    if announce:
        announce(
            f"calibrating the detector on {scenario.fdi.calibration_runs} + "
            f"{scenario.fdi.threshold_runs} healthy runs (cached in {path.parent})"
        )
    cal, meta = calibrate(scenario, progress=progress, reference=reference)
    write_to_cache(lambda: save_calibration(cal, meta, path), "calibration")
    return cal


# -- a campaign variant ------------------------------------------------------------------


@dataclass(frozen=True)
class VariantCalibration:
    """What a variant's detector needs beyond its scenario."""

    calibration: Calibration | None
    static_thresholds: tuple[float, float, float] | None = None


def variant_calibration_key(campaign: Campaign, variant: Variant) -> str:
    """Variants with the same key share a calibration: the scenario minus fdi.recovery, of
    the campaign that calibrates it (:attr:`Campaign.calibration_source`)."""
    campaign = campaign.calibration_source
    variant = campaign.variant(variant.name)
    data = campaign.variant_data(variant.name)
    fdi = dict(data.get("fdi", {}))
    fdi.pop("recovery", None)
    payload = {
        "scenario": {**data, "fdi": fdi},
        "kind": variant.kind,
        "static": variant.static_thresholds,
        "seed": campaign.seed,
        "duration": campaign.run_duration,
        "targets": campaign.targets.model_dump(),
        "disturbances": campaign.disturbances.model_dump(),
        "format": FORMAT_VERSION,
    }
    text = json.dumps(payload, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def needs_calibration(campaign: Campaign, variant: Variant) -> bool:
    s = campaign.variant_scenario(variant.name)
    if variant.kind != "scenario" or not s.fdi.enabled:
        return False
    return s.fdi.method == "chebyshev" or variant.static_thresholds == "healthy_max"


def _spe_max(residual: np.ndarray, n: int) -> np.ndarray:
    """Per sensor (encoder, velocity, camera): max over steps of ε_sᵀε_s (NaN → 0)."""
    r = np.nan_to_num(residual, nan=0.0)
    blocks = (r[..., :n], r[..., n : 2 * n], r[..., 2 * n :])
    return np.array([float(np.max(np.sum(b * b, axis=-1), initial=0.0)) for b in blocks])


def _trial_runs(campaign, variant, base, indices, fdi_mode, reference, progress, done):  # noqa: ANN001
    """The variant's calibration trials ``indices`` one at a time (a generator of results);
    the sequential test's and the disturbance rule's without their disturbances
    (docs/fdi.md#the-sequential-test, docs/fdi.md#disturbances); static_spe's ψ_s are
    calibrated on the trials as drawn, blocks included (the rule does not gate that test)."""
    f = base.scenario.fdi
    undisturbed = f.method == "chebyshev" and (f.detector == "sequential" or f.disturbance.enabled)
    for count, j in enumerate(indices, 1):
        trial = calibration_trial(campaign, j)
        if undisturbed:
            trial = dataclasses.replace(trial, disturbances=())
        setup = base.for_scenario(trial_scenario(campaign, variant, trial))
        seeds = [setup.scenario.simulation.seed]
        yield run(setup, seeds, fdi_mode=fdi_mode, record=(), reference=reference, workers=1)
        if progress:
            progress(done + count, None)


def variant_run_count(f) -> int:  # noqa: ANN001 - an [fdi] section
    """The healthy runs :func:`calibrate_variant` makes: the moments' runs, again for the
    sequential test's and the rule's scales, and the threshold runs of a run-level level."""
    chebyshev = f.method == "chebyshev"
    scaled = chebyshev and (f.detector == "sequential" or f.disturbance.enabled)
    run_level = chebyshev and (f.run_level == "max" or scaled)
    return f.calibration_runs * (2 if scaled else 1) + (f.threshold_runs if run_level else 0)


def calibrate_variant(
    campaign: Campaign,
    variant: Variant,
    base: RunSetup,
    progress: Callable[[int, int], None] | None = None,
    reference: bool = False,
) -> VariantCalibration:
    """Run the variant's healthy calibration trials, one at a time, on either path."""
    f = base.scenario.fdi
    runs = f.calibration_runs
    chebyshev = f.method == "chebyshev"
    sequential = chebyshev and f.detector == "sequential"
    rule = chebyshev and f.disturbance.enabled
    run_level = chebyshev and (f.run_level == "max" or sequential or rule)
    extra_runs = f.threshold_runs if run_level else 0
    total = variant_run_count(f)
    report = (lambda done, _: progress(done, total)) if progress else None
    spe, acc, sums = np.zeros(3), dict[str, MomentAccumulator](), []
    for r in _trial_runs(campaign, variant, base, range(runs), "monitor", reference, report, 0):
        accumulate_moments([r], pooled=f.moments == "static", into=acc)
        sums.append(disturbance_sums(r, base.scenario))
        if variant.static_thresholds == "healthy_max":
            spe = np.maximum(spe, _spe_max(r.monitor.controller[0], base.robot.n))
    thresholds = (
        tuple(float(x) for x in spe) if variant.static_thresholds == "healthy_max" else None
    )
    if not chebyshev:
        return VariantCalibration(None, thresholds)  # type: ignore[arg-type]
    moments = {n: a.moments(f.moments) for n, a in acc.items() if not f.tests or n in f.tests}
    dist = unit_disturbance(_merge_sums(sums), len(f.sequential.drifts) + 1)
    cal = Calibration(moments=moments, disturbance=dist)
    if sequential or rule:  # the calibration trials again, tested: each statistic's scale
        cal = _variant_scales(campaign, variant, base, cal, reference, report)
    if extra_runs:
        done = runs * (2 if sequential or rule else 1)
        cal = _variant_levels(campaign, variant, base, cal, reference, report, done)
    return VariantCalibration(cal, thresholds)  # type: ignore[arg-type]


def _variant_scales(campaign, variant, base, cal, reference, report) -> Calibration:  # noqa: ANN001
    """The calibration trials tested with unit scales: the sequential test's and the
    disturbance rule's scales, each statistic's quantile of its per-run maxima."""
    f, runs = base.scenario.fdi, base.scenario.fdi.calibration_runs
    moments, q = cal.moments, f.sequential.scale_quantile
    tested = base.with_calibration(dataclasses.replace(cal, scales=unit_scales(base, moments)))
    trials = list(_trial_runs(campaign, variant, tested, range(runs), "test", reference, report,
                              runs))  # fmt: skip
    if f.detector == "sequential":
        run_max = np.concatenate([r.detector.sequential_max for r in trials])
        cal = dataclasses.replace(cal, scales=scales_of(run_max, moments, q))
    if cal.disturbance is not None:
        rule_max = np.concatenate([r.detector.disturbance_max for r in trials])
        cal = dataclasses.replace(cal, disturbance=dataclasses.replace(
            cal.disturbance, scales=scales_from_maxima(rule_max, q)))  # fmt: skip
    return cal


def _variant_levels(campaign, variant, base, cal, reference, report, done) -> Calibration:  # noqa: ANN001
    """The threshold trials tested with the calibration so far: the run level (per-step
    test), the union level (sequential test), the disturbance rule's group levels."""
    f = base.scenario.fdi
    indices = range(THRESHOLD_OFFSET, THRESHOLD_OFFSET + f.threshold_runs)
    trials = list(_trial_runs(campaign, variant, base.with_calibration(cal), indices, "test",
                              reference, report, done))  # fmt: skip
    maxima = run_maxima(trials, list(cal.moments))
    level = max(max(v) for v in maxima.values())
    if cal.disturbance is not None:
        group_max = np.concatenate([r.detector.disturbance_group_max for r in trials]).max(0)
        cal = dataclasses.replace(cal, disturbance=dataclasses.replace(cal.disturbance,
                                                                       levels=group_max))  # fmt: skip
    if f.detector == "sequential":
        return Calibration(cal.moments, {}, 1.0, cal.scales, level, cal.disturbance)
    if f.run_level != "max":  # the rule's levels only: the per-step test keeps its own
        return cal
    levels = {name: max(v) / f.alpha for name, v in maxima.items()}
    return Calibration(cal.moments, levels, level / f.alpha, disturbance=cal.disturbance)


def variant_setup(campaign: Campaign, variant: Variant, vc: VariantCalibration | None) -> RunSetup:
    """The variant's set-up (GP, controller, detector), calibrated; trials replace the
    schedule with :meth:`RunSetup.for_scenario`. A UKF variant runs the Kalman baseline."""
    s = campaign.variant_scenario(variant.name)
    if vc is not None and vc.static_thresholds is not None:
        st = dict(zip(("encoder", "velocity", "camera"), vc.static_thresholds, strict=True))
        s = s.updated({"fdi": {"static_thresholds": st}})
    setup = build_run(s, source=f"{campaign.source}: variants.{variant.name}", free_energy=False)
    if vc is not None and vc.calibration is not None:
        setup = setup.with_calibration(vc.calibration)
    return setup.with_ukf() if variant.kind == "ukf" else setup


def to_jsonable(vc: VariantCalibration) -> dict[str, Any]:
    """For the campaign's calibration.json record (the moments are saved separately)."""
    cal = vc.calibration
    return {
        "static_thresholds": vc.static_thresholds,
        "levels": None if cal is None else cal.levels,
        "union_level": None if cal is None else cal.union_level,
        "sequential_level": None if cal is None or not cal.scales else cal.sequential_level,
        "runs": None if cal is None else {k: m.runs for k, m in cal.moments.items()},
    }
