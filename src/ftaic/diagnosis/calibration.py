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
independent of every evaluation seed; results are cached on disk by a hash of the healthy
scenario's settings.
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from pathlib import Path

import numpy as np

from ftaic.diagnosis.fdi import Calibration
from ftaic.diagnosis.moments import ResidualMoments
from ftaic.errors import ConfigError
from ftaic.gp import cache_dir
from ftaic.scenario import Scenario

CALIBRATION_ENTROPY = 20_210_604  # fixed: calibration never shares a stream with a run
MOMENTS_KEY, THRESHOLD_KEY = 1, 2
FORMAT_VERSION = 1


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
