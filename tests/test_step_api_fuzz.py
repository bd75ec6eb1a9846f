"""Fuzz the step API (issue #11, item 8): random shapes, dtypes and values thrown at
``UAICStepper.step`` (reading and goal), ``reset`` and ``precision`` must each either raise
a ValueError naming the argument, leaving the state as it was, or return n finite torques.

A wrong shape used to reach the compiled code and abort the interpreter (``free(): invalid
next size``), which would kill pytest, so the hypothesis loop runs in a child process: this
file run as a script. The test asserts the child exits 0 and prints its summary line. On a
crash, the last call it attempted is in the assertion message (the child logs each call
before it makes it). ``FTAIC_FUZZ_SEED`` replays a run, ``FTAIC_FUZZ_EXAMPLES`` sets its size.
"""

from __future__ import annotations

import os
import random
import re
import subprocess
import sys
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "paper_healthy.toml"
SUMMARY = re.compile(
    r"^fuzz: (\d+) examples, (\d+) calls: (\d+) steps returned finite torques, "
    r"(\d+) calls refused, seed (\d+)$",
    re.MULTILINE,
)
EXAMPLES = 2000  # ~15 s on one core, with ~5 s to start the child and build the controller

#: the prefixes of the step object's ValueErrors, by call
PREFIXES = {
    "step": ("reading: ", "goal: ", "precision: ", "step: "),
    "reset": ("q0: ", "dq0: "),
    "set_precision": ("precision: ",),
}


def test_the_step_api_survives_random_inputs(tmp_path):
    seed = int(os.environ.get("FTAIC_FUZZ_SEED", random.randrange(2**32)))
    log = tmp_path / "calls.log"
    src = str(ROOT / "src")
    env = dict(
        os.environ,
        PYTHONPATH=os.pathsep.join([src, os.environ.get("PYTHONPATH", "")]),
        FTAIC_FUZZ_SEED=str(seed),
        FTAIC_FUZZ_LOG=str(log),
    )
    env.setdefault("FTAIC_FUZZ_EXAMPLES", str(EXAMPLES))
    start = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-X", "faulthandler", __file__],
        cwd=tmp_path,  # hypothesis writes nothing into the tree
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    elapsed = time.perf_counter() - start
    last = log.read_text().splitlines()[-1:] if log.exists() else []
    assert proc.returncode == 0, (
        f"the fuzz child exited with {proc.returncode} (negative: killed by that signal) "
        f"after {elapsed:.0f} s; replay with FTAIC_FUZZ_SEED={seed}; last call: {last}\n"
        f"{proc.stdout[-2000:]}\n{proc.stderr[-6000:]}"
    )
    found = SUMMARY.search(proc.stdout)
    assert found, proc.stdout + proc.stderr
    examples, calls, returned, refused, _ = map(int, found.groups())
    assert examples >= 100 and calls >= examples
    assert returned > 0 and refused > 0  # both the kernel and the checks were exercised
    print(found.group(0), f"in {elapsed:.1f} s")


# -- the child: the hypothesis loop ----------------------------------------------------------


def main() -> int:
    import numpy as np
    from hypothesis import HealthCheck, given, settings
    from hypothesis import seed as hypothesis_seed
    from hypothesis import strategies as st
    from hypothesis.errors import HypothesisWarning
    from hypothesis.extra import numpy as hnp

    from ftaic.control import UAICStepper
    from ftaic.sensors.reading import Reading

    seed = int(os.environ.get("FTAIC_FUZZ_SEED", "0"))
    n_examples = int(os.environ.get("FTAIC_FUZZ_EXAMPLES", str(EXAMPLES)))
    log_path = os.environ.get("FTAIC_FUZZ_LOG")
    log = open(log_path, "w", buffering=1) if log_path else None

    ctrl = UAICStepper.from_scenario(SCENARIO)
    n, m = ctrl.n, ctrl.m
    D = 2 * n + m
    q0, dq0 = ctrl.mu[:n].copy(), ctrl.mu[n:].copy()
    prec0 = ctrl.precision.copy()
    shapes = {
        "mu": (2 * n,),
        "mu_u": (n,),
        "iota": (n,),
        "u_hist": ctrl.u_hist.shape,
        "precision": (D,),
    }
    counts = {"examples": 0, "calls": 0, "returned": 0, "refused": 0}

    # -- what is thrown ----------------------------------------------------------------------
    weird_floats = st.sampled_from(
        [0.0, -0.0, 1.0, 1e308, -1e308, 1e300, 5e-324, np.nan, np.inf, -np.inf, 1e154]
    )
    floats = st.floats(allow_nan=True, allow_infinity=True) | weird_floats
    sane = st.floats(-10.0, 10.0)
    element = (
        floats
        | st.integers(-(2**70), 2**70)
        | st.booleans()
        | st.complex_numbers()
        | st.none()
        | st.text(max_size=3)
        | st.binary(max_size=3)
    )
    dtypes = st.sampled_from(
        "f8 f4 f2 g >f8 i1 i4 i8 u1 u8 ? c16 U3 S2 M8[s] m8[s]".split()
    )  # floats (g: long double), ints, bool, complex, strings, bytes, dates, durations

    def object_array(values: list) -> np.ndarray:
        a = np.empty(len(values), dtype=object)
        a[:] = values
        return a

    def readonly(a: np.ndarray) -> np.ndarray:
        a.flags.writeable = False
        return a

    def vectors(length: int, good: st.SearchStrategy) -> st.SearchStrategy:
        """Two times in three a vector of ``length`` numbers (from ``good``, as floats, ints,
        a list, a strided or read-only array), else something that is not one."""
        lengths = st.just(length) | st.integers(0, 2 * length + 2)
        any_shape = hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=length + 2)
        right = st.one_of(
            hnp.arrays(np.float64, length, elements=good),
            hnp.arrays(np.float64, 2 * length, elements=good).map(lambda a: a[::2]),  # strided
            hnp.arrays(np.float64, length, elements=good).map(readonly),
            hnp.arrays(st.sampled_from(["f4", ">f8", "i4", "u1"]), length),
            st.lists(good, min_size=length, max_size=length),
            st.lists(good, min_size=length, max_size=length).map(tuple),
            st.lists(st.integers(-5, 5), min_size=length, max_size=length),
        )
        wrong = st.one_of(
            hnp.arrays(np.float64, length, elements=floats),  # the right shape, any float
            hnp.arrays(dtypes, st.just((length,)) | any_shape),
            hnp.arrays(np.float64, (length, 1), elements=good),
            hnp.arrays(np.float64, (1, length), elements=good).map(np.asfortranarray),
            lengths.flatmap(lambda k: st.lists(good, min_size=k, max_size=k)),
            lengths.flatmap(lambda k: st.lists(good, min_size=k, max_size=k).map(tuple)),
            st.lists(element, max_size=length + 2),
            st.lists(element, min_size=length, max_size=length).map(object_array),
            st.lists(st.lists(floats, max_size=3), max_size=length),  # nested, maybe ragged
            element,
            st.just(object()),
            st.dictionaries(st.text(max_size=2), floats, max_size=2),
            st.builds(range, st.integers(0, 2 * length)),
        )
        return st.one_of(right, right, wrong)

    readings = st.one_of(
        vectors(D, floats),
        vectors(D, floats),
        st.builds(
            Reading,
            t=floats,
            y_q=vectors(n, floats),
            y_dq=vectors(n, floats),
            y_v=vectors(m, floats),
        ),
    )
    goals = vectors(n, sane)
    states = vectors(n, sane)
    weights = vectors(D, st.floats(0.0, 10.0) | floats)
    views = st.sampled_from(sorted(shapes))
    view_changes = st.one_of(
        st.tuples(st.just("shape"), hnp.array_shapes(min_dims=0, max_dims=3, max_side=D)),
        st.tuples(st.just("dtype"), dtypes),
    )
    ops = st.one_of(
        st.tuples(st.just("step"), readings, goals),
        st.tuples(st.just("step"), readings, goals),
        st.tuples(  # a well-formed step: any floats in the reading
            st.just("step"),
            hnp.arrays(np.float64, D, elements=floats),
            hnp.arrays(np.float64, n, elements=sane),
        ),
        st.tuples(  # a plausible step: what a robot would send
            st.just("step"),
            hnp.arrays(np.float64, D, elements=sane | st.just(np.nan)),
            hnp.arrays(np.float64, n, elements=sane),
        ),
        st.tuples(st.just("reset"), states, states),
        st.tuples(st.just("set_precision"), weights),
        st.tuples(st.just("write_precision"), st.integers(-D - 2, D + 2), element),
        st.tuples(st.just("change_view"), views, view_changes),
        st.tuples(st.just("replace_state"), st.sampled_from([*shapes, "n", "m"]), element),
    )

    # -- what must hold ----------------------------------------------------------------------
    def snapshot() -> list[np.ndarray]:
        return [ctrl.mu.copy(), ctrl.mu_u.copy(), ctrl.iota.copy(), ctrl.u_hist.copy()]

    def check_invariants() -> None:
        for name, shape in shapes.items():
            a = getattr(ctrl, name)
            assert a.shape == shape and a.dtype == np.float64, (name, a.shape, a.dtype)
        for a in snapshot():  # a refused or undone step leaves the state finite
            assert np.isfinite(a).all(), snapshot()

    def refused(kind: str, err: ValueError, before: list[np.ndarray]) -> None:
        assert str(err).startswith(PREFIXES[kind]), (kind, str(err))
        for now, then in zip(snapshot(), before, strict=True):
            assert np.array_equal(now, then), (kind, "changed the state", str(err))
        counts["refused"] += 1

    def run(op: tuple) -> None:
        kind = op[0]
        if log is not None:
            log.write(f"{kind}: {op[1:]!r:.600}\n".replace("\n", " ").rstrip() + "\n")
        counts["calls"] += 1
        before = snapshot()
        if kind == "step":
            try:
                u = ctrl.step(op[1], op[2])
            except ValueError as err:
                refused(kind, err, before)
                return
            assert isinstance(u, np.ndarray) and u.shape == (n,), u
            assert u.dtype == np.float64 and np.isfinite(u).all(), u
            counts["returned"] += 1
        elif kind == "reset":
            try:
                ctrl.reset(op[1], op[2])
            except ValueError as err:
                refused(kind, err, before)
                return
            assert np.array_equal(ctrl.mu, np.concatenate([op[1], op[2]]).astype(float))
            assert not ctrl.u_hist.any() and not ctrl.iota.any() and not ctrl.mu_u.any()
        elif kind == "set_precision":
            old = ctrl.precision.copy()
            try:
                ctrl.precision = op[1]
            except ValueError as err:
                refused(kind, err, before)
                assert np.array_equal(ctrl.precision, old, equal_nan=True)
                return
            assert np.array_equal(ctrl.precision, np.asarray(op[1], dtype=float))
        elif kind == "write_precision":  # numpy's own item assignment, checked at next step
            try:
                ctrl.precision[op[1]] = op[2]
            except (IndexError, ValueError, TypeError, OverflowError):
                pass
        elif kind == "change_view":  # changes the returned view only
            view = getattr(ctrl, op[1])
            try:
                setattr(view, op[2][0], op[2][1])
            except (ValueError, TypeError, AttributeError):
                pass
        elif kind == "replace_state":
            try:
                setattr(ctrl, op[1], op[2])
            except ValueError as err:  # precision: checked like set_precision
                assert op[1] == "precision", (op[1], err)
            except AttributeError:
                pass
            else:
                assert op[1] == "precision", f"{op[1]} was replaced"
        check_invariants()

    @hypothesis_seed(seed)
    @settings(
        max_examples=n_examples,
        deadline=None,
        database=None,
        suppress_health_check=list(HealthCheck),
    )
    @given(
        fresh_state=st.booleans(),
        fresh_precision=st.integers(0, 3),
        calls=st.lists(ops, min_size=1, max_size=8),
    )
    def fuzz(fresh_state: bool, fresh_precision: int, calls: list[tuple]) -> None:
        if fresh_state:
            ctrl.reset(q0, dq0)
        if fresh_precision:  # else the last example's (maybe NaN) precision stays
            ctrl.precision = prec0
        counts["examples"] += 1
        for op in calls:
            run(op)

    warnings.simplefilter("ignore", HypothesisWarning)  # the strategies' long repr
    fuzz()
    print(
        f"fuzz: {counts['examples']} examples, {counts['calls']} calls: "
        f"{counts['returned']} steps returned finite torques, {counts['refused']} calls "
        f"refused, seed {seed}",
        flush=True,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
