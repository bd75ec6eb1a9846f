"""Each variant's detector calibrated on the campaign's own healthy calibration trials.

A campaign's trials have randomized goals, so a single scenario's time-varying moments do
not apply: the moments come from ``fdi.calibration_runs`` healthy calibration trials drawn
from the campaign's distribution (a seed stream disjoint from the trials',
:func:`ftaic.campaign.sampling.calibration_trial`), each run once in monitor mode. With
``run_level = "max"`` another ``fdi.threshold_runs`` calibration trials give the run-level
threshold (the largest normalised statistic of a healthy run, as in
:mod:`ftaic.diagnosis.calibration`). A static-threshold variant with
``static_thresholds = "healthy_max"`` sets each sensor's ψ_s to the largest ε_sᵀε_s of the
controlling estimator over the calibration trials. Variants that differ only in
``fdi.recovery`` share one calibration (recovery does not act on healthy runs).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ftaic.campaign.sampling import calibration_trial, trial_scenario
from ftaic.campaign.spec import Campaign, Variant
from ftaic.diagnosis.fdi import Calibration
from ftaic.diagnosis.moments import MomentAccumulator
from ftaic.sim.build import RunSetup, build_run

#: threshold calibration trials start here in the calibration stream (moments: 0, 1, ...)
THRESHOLD_OFFSET = 500_000
TESTS = (("controller", "residual_c"), ("proprioceptive", "residual_p"), ("visual", "residual_v"))


@dataclass(frozen=True)
class VariantCalibration:
    """What a variant's detector needs beyond its scenario."""

    calibration: Calibration | None
    static_thresholds: tuple[float, float, float] | None = None


def calibration_key(campaign: Campaign, variant: Variant) -> str:
    """Variants with the same key share a calibration: the scenario minus fdi.recovery."""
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


def calibrate_variant(
    campaign: Campaign,
    variant: Variant,
    base: RunSetup,
    progress: Callable[[int, int], None] | None = None,
) -> VariantCalibration:
    """Run the variant's healthy calibration trials (fast path, one at a time)."""
    from ftaic.fast.driver import run_batch_fast

    s = base.scenario
    f = s.fdi
    runs = f.calibration_runs
    extra_runs = f.threshold_runs if (f.method == "chebyshev" and f.run_level == "max") else 0
    total = runs + extra_runs
    static = f.moments == "static"
    acc: dict[str, MomentAccumulator] = {}
    spe = np.zeros(3)
    n = base.robot.n
    for j in range(runs):
        setup = base.for_scenario(trial_scenario(campaign, variant, calibration_trial(campaign, j)))
        r = run_batch_fast(setup, [setup.scenario.simulation.seed], fdi_mode="monitor",
                           record=(), workers=1)  # fmt: skip
        for test, key in TESTS:
            if key not in r.extra:
                continue
            res = r.extra[key]
            if test not in acc:
                acc[test] = MomentAccumulator(1 if static else setup.n_steps, res.shape[-1])
            acc[test].add(res.reshape(-1, 1, res.shape[-1]) if static else res)
        if variant.static_thresholds == "healthy_max":
            spe = np.maximum(spe, _spe_max(r.extra["residual_c"][0], n))
        if progress:
            progress(j + 1, total)
    thresholds = (
        tuple(float(x) for x in spe) if variant.static_thresholds == "healthy_max" else None
    )
    if f.method != "chebyshev":
        return VariantCalibration(None, thresholds)  # type: ignore[arg-type]
    moments = {name: a.moments(f.moments) for name, a in acc.items()}
    if s.fdi.tests:
        moments = {name: m for name, m in moments.items() if name in s.fdi.tests}
    cal = Calibration(moments=moments)
    if extra_runs:
        tested = base.with_calibration(cal)
        maxima: dict[str, list[float]] = {name: [] for name in moments}
        for j in range(extra_runs):
            trial = calibration_trial(campaign, THRESHOLD_OFFSET + j)
            setup = tested.for_scenario(trial_scenario(campaign, variant, trial))
            r = run_batch_fast(setup, [setup.scenario.simulation.seed], fdi_mode="test",
                               record=(), fdi_steps=False, workers=1)  # fmt: skip
            summary = r.extra["fdi_stream"]
            for name in moments:
                maxima[name].append(float(summary.max_ratio(name)[0]))
            if progress:
                progress(runs + j + 1, total)
        union = max(max(v) for v in maxima.values()) / f.alpha
        cal = Calibration(
            moments=moments,
            levels={name: max(v) / f.alpha for name, v in maxima.items()},
            union_level=union,
        )
    return VariantCalibration(cal, thresholds)  # type: ignore[arg-type]


def variant_setup(campaign: Campaign, variant: Variant, vc: VariantCalibration | None) -> RunSetup:
    """The variant's set-up (GP, controller, detector), calibrated; trials replace the
    schedule with :meth:`RunSetup.for_scenario`."""
    s = campaign.variant_scenario(variant.name)
    if vc is not None and vc.static_thresholds is not None:
        st = dict(zip(("encoder", "velocity", "camera"), vc.static_thresholds, strict=True))
        s = s.updated({"fdi": {"static_thresholds": st}})
    setup = build_run(s, source=f"{campaign.source}: variants.{variant.name}", free_energy=False)
    if vc is not None and vc.calibration is not None:
        setup = setup.with_calibration(vc.calibration)
    return setup


def to_jsonable(vc: VariantCalibration) -> dict[str, Any]:
    """For the campaign's calibration.json record (the moments are saved separately)."""
    cal = vc.calibration
    return {
        "static_thresholds": vc.static_thresholds,
        "levels": None if cal is None else cal.levels,
        "union_level": None if cal is None else cal.union_level,
        "runs": None if cal is None else {k: m.runs for k, m in cal.moments.items()},
    }
