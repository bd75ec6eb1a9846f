"""The detector's calibration, its pure parts: which healthy runs (seeds), the cache key, the
file format (docs/conventions.md#fault-detection). Running the calibration is
:mod:`ftaic.calibration`.

Two independent sets of healthy runs of the scenario with its faults removed:

1. ``runs`` runs give the residual moments r̄, C_r of each test (time-varying or static);
2. ``threshold_runs`` further runs, tested with those moments, give the largest Chebyshev-
   normalised statistic s = d²/n_r of each run (max over steps and tests). With
   ``run_level = "max"`` the alarm level is max(1, α · max over runs of s): a new healthy
   run exceeds the largest of R exchangeable runs with probability 1/(R + 1).

Calibration seeds come from a fixed entropy with their own spawn key, so they are
independent of every evaluation seed; results are cached on disk under
:func:`calibration_key`, a hash of exactly the settings that change what is stored
(:data:`KEY_FDI_FIELDS`; the others are :data:`NOT_KEY_FDI_FIELDS` and
:data:`NOT_KEY_SCENARIO_FIELDS`, each with the reason).
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from pathlib import Path

import numpy as np

from ftaic.config.plant_schema import Plant
from ftaic.config.scenario_checks import URDF_FIELDS
from ftaic.diagnosis.disturbance import DisturbanceCalibration, channel_count
from ftaic.diagnosis.fdi import Calibration
from ftaic.diagnosis.moments import ResidualMoments
from ftaic.errors import ConfigError
from ftaic.gp import cache_dir, remove_stale_temporaries
from ftaic.scenario import Scenario

CALIBRATION_ENTROPY = 20_210_604  # fixed: calibration never shares a stream with a run
MOMENTS_KEY, THRESHOLD_KEY = 1, 2
FORMAT_VERSION = 3  # 2: the sequential test's scales and level; 3: the disturbance rule's


#: ``[fdi]`` fields that change what a calibration stores (its moments, levels, union level)
KEY_FDI_FIELDS: dict[str, str] = {
    "moments": "the moments are per step or pooled",
    "threshold_form": "the levels are max d²/n_r (squared) or max d/n_r (paper_literal)",
    "tests": "which tests' run maxima make the union level",
    "calibration_runs": "how many healthy runs the moments are estimated from",
    "threshold_runs": "how many further healthy runs the levels are the maximum of",
    "kappa_mu": "F_p's and F_v's belief updates, so their residuals",
    "prior": "F_p's and F_v's prior precision, so their residuals",
    "proprioceptive": "F_p's sensor precisions, so its residuals",
    "visual": "F_v's camera precision, so its residuals",
    "detector": "the levels are of the per-step test's d²/n_r or of the sequential test's "
    "CUSUMs, whose scales only a sequential calibration stores",
    "sequential": "the CUSUMs' drifts, variance ratio and scale quantile make the scales and "
    "the sequential level",
    "disturbance": "the disturbance rule's residuals (observer bandwidth, window) make its "
    "moments, scales and levels, and with it on the calibration runs have no disturbances "
    "(its decision settings are keyed too: a whole section)",
}
#: ``[fdi]`` fields that do not, and why
NOT_KEY_FDI_FIELDS: dict[str, str] = {
    "enabled": "calibration runs with the detector on whatever the scenario says",
    "calibration": "names the file a calibration is read from, not what it holds",
    "alpha": "the levels are stored without α (max d²/n_r); α is applied when a detector "
    "is built from them, level = max(1, α · union level)",
    "run_level": "the threshold runs are always made; run_level chooses whether a detector "
    "uses their level",
    "method": "calibration is of the Chebyshev tests whatever the method (static_spe reads none)",
    "static_thresholds": "ψ_s of method = static_spe, which no Chebyshev test reads",
    "recovery": "calibration runs test and never isolate, so never recover",
    "exclusion_steps": "isolation only: calibration runs never isolate",
    "refractory_steps": "isolation only: calibration runs never isolate",
    "dominance": "isolation only: calibration runs never isolate",
    "dropout_samples": "the dropout rule runs in 'on' mode only; calibration runs are healthy",
    "learning": "precision learning acts in 'on' mode under recovery = 'learned' only; "
    "calibration runs never recover",
}
#: settings outside ``[fdi]`` that do not change a calibration (every other one does: the
#: robot, sensors, controller, goals, disturbances and time stepping make the residuals)
NOT_KEY_SCENARIO_FIELDS: dict[str, str] = {
    "name": "a label",
    "description": "free text",
    "simulation.seed": "calibration runs have their own seeds (calibration_seeds)",
    "faults": "calibration runs are healthy: the faults are removed",
}


def healthy_scenario(s: Scenario) -> Scenario:
    """What calibration runs: the scenario with its faults removed and its Chebyshev tests
    on (``enabled``, ``method = "chebyshev"``; a static_spe scenario needs no calibration,
    and one asked for all the same is the Chebyshev tests'); with the disturbance rule on,
    its disturbances and obstacles removed too (the rule is calibrated on runs without them,
    docs/fdi.md#disturbances); with ``plant.calibrate_on = "model"``, on the internal plant
    without obstacles (docs/urdf.md#obstacles)."""
    data = s.model_dump()
    data["faults"] = []
    if s.fdi.disturbance.enabled:
        data["disturbances"], data["obstacles"] = [], []
    if s.plant.calibrate_on == "model":
        data["plant"], data["obstacles"] = Plant().model_dump(), []
    data["fdi"].update(enabled=True, method="chebyshev", calibration=None)
    return s.updated(data)


def calibration_seeds(kind: int, count: int) -> list[np.random.SeedSequence]:
    return [np.random.SeedSequence(CALIBRATION_ENTROPY, spawn_key=(kind, i)) for i in range(count)]


def calibration_key(s: Scenario) -> str:
    """Hash of every setting that changes what the calibration of ``s`` stores, and of no
    other: the scenario but :data:`NOT_KEY_SCENARIO_FIELDS`, and of ``[fdi]`` only
    :data:`KEY_FDI_FIELDS` (docs/conventions.md#fault-detection)."""
    data = s.model_dump()
    for path in NOT_KEY_SCENARIO_FIELDS:
        *parents, leaf = path.split(".")
        section = data
        for part in parents:
            section = section[part]
        section.pop(leaf)
    data["fdi"] = {k: data["fdi"][k] for k in KEY_FDI_FIELDS}
    if s.robot.model == "urdf":  # the file's content, not only its name
        from ftaic.robots.urdf import find_urdf, urdf_digest

        data["robot"]["urdf_content"] = urdf_digest(find_urdf(s.robot.urdf or ""))
    else:  # a preset's key as before the URDF fields existed: its caches stay valid
        for name in URDF_FIELDS:
            data["robot"].pop(name)
    for name in ("position", "rpy"):  # a camera left at the base: the key as before
        if data["sensors"]["camera"][name] is None:
            data["sensors"]["camera"].pop(name)
    if s.robot.gravity_compensation_from == "true_angles":  # as before the field existed
        data["robot"].pop("gravity_compensation_from")
    if s.robot.torque_limits == "model":  # as before the field existed (no shipped run
        data["robot"].pop("torque_limits")  # reached its arm's limits: docs/urdf.md#torque-limits)
    on_model = s.plant.engine == "internal" or s.plant.calibrate_on == "model"
    if on_model:  # the key as before [plant] existed: caches stay valid
        data.pop("plant")
    if not s.obstacles or s.fdi.disturbance.enabled or on_model:  # none in the calibration runs
        data.pop("obstacles")
    if any(v is None for v in data["controller"]["pid"].values()):  # a left-out gain:
        from ftaic.robots import pid_with_defaults  # the one that runs

        data["controller"]["pid"] = pid_with_defaults(data["controller"]["pid"], s.robot)
    payload = json.dumps({"scenario": data, "format": FORMAT_VERSION}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()[:20]


def save_calibration(cal: Calibration, meta: dict, path: Path) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, np.ndarray] = {}
    for name, m in cal.moments.items():
        arrays[f"{name}__mean"] = m.mean
        arrays[f"{name}__cov"] = m.cov
    for name, scale in cal.scales.items():
        arrays[f"{name}__scales"] = np.asarray(scale, dtype=float)
    if cal.disturbance is not None:
        for part in ("mean", "sd", "scales", "levels"):
            arrays[f"disturbance__{part}"] = np.asarray(getattr(cal.disturbance, part), float)
    meta = dict(
        meta,
        levels=cal.levels,
        union_level=cal.union_level,
        sequential_level=cal.sequential_level,
        kinds={n: m.kind for n, m in cal.moments.items()},
        runs_by_test={n: m.runs for n, m in cal.moments.items()},
    )
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    remove_stale_temporaries(path.parent)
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
            scales = {name: np.array(data[f"{name}__scales"]) for name in meta["kinds"]
                      if f"{name}__scales" in data}  # fmt: skip
            dist = None
            if "disturbance__mean" in data:
                dist = DisturbanceCalibration(*(np.array(data[f"disturbance__{part}"])
                                                for part in ("mean", "sd", "scales", "levels")))  # fmt: skip
    except FileNotFoundError:
        raise ConfigError(
            f"{path}: no such calibration file; run `ftaic calibrate` first"
        ) from None
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise ConfigError(
            f"{path}: not a calibration file written by `ftaic calibrate` ({exc})"
        ) from None
    level = float(meta.get("sequential_level", 1.0))
    return Calibration(moments, meta["levels"], meta["union_level"], scales, level, dist), meta


def _test_widths(s: Scenario) -> dict[str, int]:
    """Channels of each test the scenario runs (the camera's only with a camera)."""
    from ftaic.robots import robot_dims

    n, m = robot_dims(s.robot)
    camera = s.sensors.camera.enabled
    widths = {"controller": 2 * n + (m if camera else 0), "proprioceptive": 2 * n, "visual": m}
    return {t: widths[t] for t in s.fdi.tests if camera or t != "visual"}


def calibration_problem(cal: Calibration, meta: dict, s: Scenario) -> str | None:
    """Why a loaded calibration is not ``s``'s (None: it is): its recorded key, each test's
    moments (steps × channels, finite), the sequential test's scales and level."""
    if meta.get("key") != calibration_key(s):
        return f"it was made for another set-up (scenario {meta.get('scenario')!r})"
    rows = 1 if s.fdi.moments == "static" else s.n_steps
    for test, d in _test_widths(s).items():
        m = cal.moments.get(test)
        if m is None:
            return f"it has no moments for the {test} test"
        if m.mean.shape != (rows, d) or m.cov.shape != (rows, d, d):
            return f"its {test} moments are {m.mean.shape}, expected {(rows, d)}"
        if not (np.isfinite(m.mean).all() and np.isfinite(m.cov).all()):
            return f"its {test} moments are not finite"
        scale = cal.scales.get(test)
        if s.fdi.detector == "sequential" and (
            scale is None or scale.shape != (len(s.fdi.sequential.drifts) + 1, d)
            or not np.isfinite(scale).all()
        ):
            return f"its {test} test has no valid sequential scales"
    levels = [cal.union_level, cal.sequential_level, *cal.levels.values()]
    if not all(np.isfinite(levels)):
        return "its levels are not finite"
    return _disturbance_problem(cal, s)


def _disturbance_problem(cal: Calibration, s: Scenario) -> str | None:
    """Why the disturbance rule of ``s`` cannot use the calibration (None: it can)."""
    if not s.fdi.disturbance.enabled:
        return None
    if cal.disturbance is None:
        return "it has no constants of the disturbance rule"
    from ftaic.robots import robot_dims

    n, m = robot_dims(s.robot)
    return cal.disturbance.problem(channel_count(n, m), len(s.fdi.sequential.drifts) + 1)


def cached_calibration_path(s: Scenario) -> Path:
    return cache_dir() / "calibration" / f"{calibration_key(s)}.npz"
