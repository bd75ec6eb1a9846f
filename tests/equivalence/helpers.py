"""Shared pieces of the equivalence tests: hypothesis settings and strategies, the packed
layouts of real scenarios (built once: ``functools.cache``, an unbounded ``lru_cache``), and
the comparisons that record the largest difference seen per pair.

Differences are measured norm-wise: ``max |ref − fast| / max(floor, max |ref|)`` over the
compared array, with ``floor = 1`` (the quantities are O(1) in SI units, so near-zero
components are compared absolutely at the tolerance) unless a test passes its own floor.
NaN and ±inf must sit at the same places with the same values.
"""

from __future__ import annotations

import json
import math
import os
from functools import cache
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "scenarios"

#: reproducible in CI: the examples are a function of the test (derandomize), nothing is
#: stored in or replayed from a database, and no per-example deadline (the first call of a
#: compiled function may load it from numba's cache)
BASE = settings(
    derandomize=True,
    database=None,
    deadline=None,
    print_blob=False,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def examples(count: int) -> settings:
    """The shared settings with ``count`` examples."""
    return settings(BASE, max_examples=count)


# -- comparison ---------------------------------------------------------------------------

#: pair → (largest difference measured, its tolerance), printed at the end of the session
LARGEST: dict[str, tuple[float, float]] = {}


def note(name: str, value: float, tol: float) -> None:
    old = LARGEST.get(name, (0.0, tol))[0]
    LARGEST[name] = (max(old, value), tol)


def check(name: str, ref, fast, tol: float, floor: float = 1.0) -> float:
    """``max |ref − fast| / max(floor, max |ref|) ≤ tol`` with NaN/±inf at the same places;
    records and returns the difference."""
    ref = np.asarray(ref, dtype=float)
    fast = np.asarray(fast, dtype=float)
    assert ref.shape == fast.shape, f"{name}: shape {ref.shape} (reference) vs {fast.shape}"
    bad_r, bad_f = ~np.isfinite(ref), ~np.isfinite(fast)
    if not np.array_equal(bad_r, bad_f) or not np.array_equal(
        ref[bad_r], fast[bad_f], equal_nan=True
    ):
        where = np.argwhere(
            (bad_r != bad_f) | (bad_r & (ref != fast) & ~(np.isnan(ref) & np.isnan(fast)))
        )
        at = tuple(int(i) for i in where[0]) if where.size else ()
        raise AssertionError(
            f"{name}: NaN/inf at different places (first at {at}):\nreference {ref!r}\nfast {fast!r}"
        )
    a, b = ref[~bad_r], fast[~bad_f]
    diff = float(np.max(np.abs(a - b))) if a.size else 0.0
    scale = max(floor, float(np.max(np.abs(a)))) if a.size else floor
    rel = diff / scale if diff > 0 else 0.0
    note(name, rel, tol)
    assert rel <= tol, (
        f"{name}: difference {rel:.3e} > tolerance {tol:.1e}\nreference {ref!r}\nfast {fast!r}"
    )
    return rel


def check_equal(name: str, ref, fast) -> None:
    """Exact equality (booleans, counts, codes)."""
    ref, fast = np.asarray(ref), np.asarray(fast)
    assert ref.shape == fast.shape, f"{name}: shape {ref.shape} vs {fast.shape}"
    assert np.array_equal(ref, fast), f"{name}:\nreference {ref!r}\nfast {fast!r}"
    note(name, 0.0, 0.0)


def check_bound(name: str, ref, fast, bound, factor: float) -> float:
    """Elementwise ``|ref − fast| ≤ factor · bound`` (a rounding-error bound of the
    computation, see :func:`gp_error_bound`); records and returns max |Δ| / bound."""
    ref, fast, bound = (np.asarray(a, dtype=float) for a in (ref, fast, bound))
    assert ref.shape == fast.shape == bound.shape, f"{name}: shapes differ"
    assert np.all(np.isfinite(ref)) and np.all(np.isfinite(fast)), f"{name}: not finite"
    diff = np.abs(ref - fast)
    ratio = np.where(
        bound > 0, diff / np.where(bound > 0, bound, 1.0), np.where(diff > 0, np.inf, 0.0)
    )
    worst = float(ratio.max()) if ratio.size else 0.0
    note(name + " [|Δ|/bound]", worst, factor)
    note(name, float(diff.max()) / max(1.0, float(np.abs(ref).max())), float("nan"))
    assert worst <= factor, (
        f"{name}: |Δ| = {diff!r} exceeds {factor} × the rounding bound {bound!r}\n"
        f"reference {ref!r}\nfast {fast!r}"
    )
    return worst


def check_scaled(name: str, ref, fast, scale, tol: float) -> float:
    """Elementwise ``|ref − fast| ≤ tol · scale`` (a quantity's own spread: a covariance on
    √(P_ii P_jj), an innovation on √S_rr), NaN at the same places; records max |Δ|/scale."""
    ref, fast = np.asarray(ref, dtype=float), np.asarray(fast, dtype=float)
    scale = np.broadcast_to(np.asarray(scale, dtype=float), ref.shape)
    assert ref.shape == fast.shape, f"{name}: shape {ref.shape} vs {fast.shape}"
    assert np.array_equal(np.isnan(ref), np.isnan(fast)), f"{name}: NaN at different places"
    ok = ~np.isnan(ref)
    assert np.all(scale[ok] > 0), f"{name}: non-positive scale"
    worst = float(np.max(np.abs(ref[ok] - fast[ok]) / scale[ok], initial=0.0))
    note(name, worst, tol)
    assert worst <= tol, (
        f"{name}: scaled difference {worst:.3e} > {tol:.1e}\nreference {ref!r}\nfast {fast!r}"
    )
    return worst


EPS = float(np.finfo(float).eps)


def gp_error_bound(gp, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First-order rounding bounds of the GP's mean (m,) and Jacobian (m, n) at q (Eq. 14):
    ε · s_o · Σ_i |k_i α_io| for g, ε · s_o · θ_j (|q_j| Σ_i |k_i α_io| + Σ_i |k_i α_io x_ij|)
    for ∂g/∂q. The two paths add the same N terms in different orders (NumPy pairwise, the
    compiled loop sequentially) and exp differs by an ulp, so their difference is a few ε
    times the sum of the terms' magnitudes: with |α| up to ~340 the terms reach 1e5 where
    the result is O(1) (outside the training box), a difference of ~1e-11 there."""
    k = gp.kernel_vector(q)
    ka = np.abs(k[:, None] * gp.alpha)  # (N, m)
    total = ka.sum(axis=0)
    kax = (ka[:, :, None] * np.abs(gp.x_train)[:, None, :]).sum(axis=0)  # (m, n)
    bound_g = EPS * gp.y_scale * total
    bound_J = (
        EPS * gp.y_scale[:, None] * gp.theta[None, :] * (np.abs(q)[None, :] * total[:, None] + kax)
    )
    return bound_g, bound_J


def report() -> list[str]:
    """The table of largest differences (also written to $FTAIC_EQUIVALENCE_REPORT)."""
    path = os.environ.get("FTAIC_EQUIVALENCE_REPORT")
    if path:
        Path(path).write_text(json.dumps(LARGEST, indent=1, sort_keys=True))
    width = max(map(len, LARGEST), default=0)
    return [
        f"{k:<{width}}  {v:9.2e}  " + (f"(tol {t:.0e})" if t == t else "(reported)")
        for k, (v, t) in sorted(LARGEST.items())
    ]


# -- strategies ---------------------------------------------------------------------------


def floats(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False, allow_subnormal=False)


def vectors(n: int, lo: float, hi: float) -> st.SearchStrategy[np.ndarray]:
    return hnp.arrays(np.float64, n, elements=floats(lo, hi))


def matrices(r: int, c: int, lo: float, hi: float) -> st.SearchStrategy[np.ndarray]:
    return hnp.arrays(np.float64, (r, c), elements=floats(lo, hi))


def angles(n: int) -> st.SearchStrategy[np.ndarray]:
    """Joint angles within ±π."""
    return vectors(n, -math.pi, math.pi)


def velocities(n: int) -> st.SearchStrategy[np.ndarray]:
    """Joint velocities within ±3 rad/s."""
    return vectors(n, -3.0, 3.0)


def torques(n: int) -> st.SearchStrategy[np.ndarray]:
    """Torques within ±100 N·m."""
    return vectors(n, -100.0, 100.0)


def precisions(n: int) -> st.SearchStrategy[np.ndarray]:
    """Precisions in [0, 10], exact zeros (a recovered channel) among them."""
    return hnp.arrays(np.float64, n, elements=st.one_of(st.just(0.0), floats(0.0, 10.0)))


def positive_precisions(n: int) -> st.SearchStrategy[np.ndarray]:
    return vectors(n, 1e-3, 10.0)


def masks(n: int) -> st.SearchStrategy[np.ndarray]:
    """Any boolean mask (hypothesis favours the extremes: all False, all True)."""
    return hnp.arrays(np.bool_, n)


def few(n: int, most: int) -> st.SearchStrategy[np.ndarray]:
    """A mask of at most ``most`` of n entries (a few channels missing or excluded)."""

    def mask(idx: list[int]) -> np.ndarray:
        out = np.zeros(n, dtype=np.bool_)
        out[idx] = True
        return out

    return st.lists(st.integers(0, n - 1), unique=True, max_size=min(most, n)).map(mask)


@st.composite
def with_missing(draw, values: st.SearchStrategy[np.ndarray]) -> np.ndarray:
    """``values`` with some entries NaN (a missing channel) or ±inf."""
    v = np.array(draw(values), dtype=float)
    gone = draw(st.one_of(masks(v.shape[0]), few(v.shape[0], 2)))
    fill = draw(st.sampled_from([np.nan, np.nan, np.inf, -np.inf]))
    v[gone] = fill
    return v


@st.composite
def spd_matrices(draw, d: int, lo: float = 1e-4, hi: float = 1e-1) -> np.ndarray:
    """A random symmetric positive-definite d × d matrix diag(s) C diag(s): C a correlation
    matrix (AᵀA of a random A, normalised, plus 0.05 I) and standard deviations s within
    [lo, hi] (log-uniform)."""
    A = draw(matrices(d + 2, d, -1.0, 1.0))
    C = A.T @ A + 0.05 * np.eye(d)
    dinv = 1.0 / np.sqrt(np.diag(C))
    C = C * dinv[:, None] * dinv[None, :]
    logs = draw(vectors(d, math.log10(lo), math.log10(hi)))
    s = 10.0**logs
    return 0.5 * ((C * s[:, None] * s[None, :]) + (C * s[:, None] * s[None, :]).T)


# -- real set-ups, packed -------------------------------------------------------------------


@cache
def run_setup(name: str):
    """``build_run`` of ``scenarios/<name>.toml`` (GP fits from $FTAIC_CACHE_DIR)."""
    from ftaic.scenario import load_scenario
    from ftaic.sim.build import build_run

    return build_run(load_scenario(SCENARIOS / f"{name}.toml"))


@cache
def planar():
    """(the planar arm of paper_healthy, its packed RobotModel, a chain work space)."""
    from ftaic.fast.pack import pack_robot
    from ftaic.fast.workspace import chain_work

    robot = run_setup("paper_healthy").robot
    return robot, pack_robot(robot), chain_work(0)


PLANAR_CAMERAS = ("gp_table", "gp", "exact", "none")


@cache
def planar_camera(kind: str):
    """(reference camera model or None, its packed ObservationModel, an Observer) of the
    planar arm: paper_healthy's tabulated GP, the exact GP under it, the exact distorted
    camera, none."""
    from ftaic.fast.layouts import Observer
    from ftaic.fast.pack import pack_observation
    from ftaic.sensors.camera import DistortedCamera

    setup = run_setup("paper_healthy")
    robot, model, work = planar()
    table = setup.controller.camera
    camera = {
        "gp_table": table,
        "gp": table.exact,
        "exact": DistortedCamera(robot, tuple(setup.scenario.sensors.camera.distortion)),
        "none": None,
    }[kind]
    obs = pack_observation(camera, robot.n, robot.task_dim)
    observer = Observer(obs, model, work, np.empty(obs.x_train_t.shape[1]))
    return camera, obs, observer


def stable_kappa(stability: float, dt: float, prec, prec_x, camera_gram: float) -> float:
    """κ_μ giving the belief step the stability number ``stability`` = dt κ_μ λ_max(H)
    (< 2 is stable; the bound of UAIC.stability_number: H's largest eigenvalue bounded by
    max(P_q + P_x,q) + max(P_v) λ_max(JᵀJ) and max(P_q̇ + P_x,q̇)); 200 when H = 0."""
    prec, prec_x = np.asarray(prec), np.asarray(prec_x)
    n = prec_x.shape[0] // 2
    cam = float(np.max(prec[2 * n :], initial=0.0)) * camera_gram
    lam = max(
        float(np.max(prec[:n] + prec_x[:n])) + cam, float(np.max(prec[n : 2 * n] + prec_x[n:]))
    )
    return stability / (dt * lam) if lam > 0 else 200.0


def distortion() -> tuple[float, float, float]:
    """The scenarios' barrel distortion (K1, K2, K3)."""
    return tuple(run_setup("paper_healthy").scenario.sensors.camera.distortion)
