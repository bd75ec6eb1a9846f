"""Run summaries of the detector that need no per-step storage (streamed by the fast path).

For every trial and every test (controller, proprioceptive, visual, and the detector's
combined alarm) the summary keeps, split at the first fault's onset step ``split`` (the
healthy part is before it; a healthy run has ``split = K``):

- the first alarm step, and the first at or after ``split`` (−1: none);
- the number of alarm steps and of tested steps (statistic defined) before and after;
- the maximum of the ratio statistic / alarm level (an alarm is ratio > 1) before and after;
- for each level s_j of ``sweep``, the number of steps whose normalised statistic
  d²/(n_r/α) exceeds s_j, before and after: the per-step false-alarm rate the plain Chebyshev
  threshold would give at α' = α/s_j.

The combined row's ratio is the largest over the tests (scaling every test's threshold by
one factor c alarms exactly when it exceeds c), its statistic the largest normalised one.
Both paths fold each step in with the same compiled :func:`stream_tests_step`: the fast path
as it goes, the reference from its per-step record (:func:`summary_from_steps`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ftaic.jit import hot

FIRST, FIRST_POST, N_PRE, N_POST, T_PRE, T_POST, MAX_PRE, MAX_POST, SWEEP = range(9)
ROWS = ("controller", "proprioceptive", "visual", "detector")
DETECTOR = 3  # the row of the detector's combined alarm
#: default levels s_j of the sweep counts (α' = α/s_j)
STREAM_SWEEP = (0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0)


def split_step(setup) -> int:  # noqa: ANN001 - a ftaic.sim.build.RunSetup
    """The first fault's onset step (the healthy part ends there), else the run's length."""
    starts = [f.k_start for f in setup.sensors.faults]
    return int(min(starts)) if starts else int(setup.n_steps)


def test_levels(fdi) -> dict[str, float]:  # noqa: ANN001 - a ftaic.diagnosis.fdi.FDISystem
    """Each recorded test's alarm level (the static ε_sᵀε_s test: its ratio, level 1)."""
    if fdi.settings.method == "static_spe" or not fdi.tests:
        return {"controller": 1.0}
    return {name: float(test.level) for name, test in fdi.tests.items()}


def empty_summary(B: int, n_sweep: int) -> np.ndarray:
    """The summary before any step: no alarm (−1), zero counts, maxima −inf."""
    out = np.zeros((B, len(ROWS), SWEEP + 2 * n_sweep))
    out[:, :, [FIRST, FIRST_POST]] = -1.0
    out[:, :, [MAX_PRE, MAX_POST]] = -np.inf
    return out


@dataclass(frozen=True)
class StreamSummary:
    """values[b, row, column] for trial b; rows follow :data:`ROWS`."""

    values: np.ndarray
    split: int
    sweep: np.ndarray
    tests: tuple[str, ...]

    def row(self, name: str) -> np.ndarray:
        return self.values[:, ROWS.index(name)]

    def first_alarm(self, name: str = "detector", post: bool = False) -> np.ndarray:
        """Step of the first alarm (from ``split`` on with ``post``), −1 for none."""
        return self.row(name)[:, FIRST_POST if post else FIRST].astype(int)

    def alarm_steps(self, name: str = "detector", post: bool = False) -> np.ndarray:
        return self.row(name)[:, N_POST if post else N_PRE]

    def tested_steps(self, name: str = "detector", post: bool = False) -> np.ndarray:
        return self.row(name)[:, T_POST if post else T_PRE]

    def max_ratio(self, name: str = "detector", post: bool = False) -> np.ndarray:
        return self.row(name)[:, MAX_POST if post else MAX_PRE]

    def sweep_counts(self, name: str = "detector", post: bool = False) -> np.ndarray:
        """(B, len(sweep)) steps with normalised statistic > sweep[j]."""
        S = self.sweep.size
        lo = SWEEP + (S if post else 0)
        return self.row(name)[:, lo : lo + S]

    def trial(self, b: int) -> StreamSummary:
        return StreamSummary(self.values[b : b + 1], self.split, self.sweep, self.tests)


@hot
def stream_step(summ, row, k, split, alarm, ratio, raw, sweep):
    """Fold one step's alarm, ratio (statistic / its alarm level) and raw normalised
    statistic into ``summ[row]``; steps before ``split`` count as healthy, a step whose
    ratio is not finite (nothing tested) is skipped."""
    post = k >= split
    if not np.isfinite(ratio):
        return
    if alarm:
        if summ[row, FIRST] < 0:
            summ[row, FIRST] = k
        if post and summ[row, FIRST_POST] < 0:
            summ[row, FIRST_POST] = k
    S = sweep.shape[0]
    if post:
        summ[row, T_POST] += 1
        summ[row, N_POST] += 1.0 if alarm else 0.0
        summ[row, MAX_POST] = max(summ[row, MAX_POST], ratio)
        for j in range(S):
            if raw > sweep[j]:
                summ[row, SWEEP + S + j] += 1
    else:
        summ[row, T_PRE] += 1
        summ[row, N_PRE] += 1.0 if alarm else 0.0
        summ[row, MAX_PRE] = max(summ[row, MAX_PRE], ratio)
        for j in range(S):
            if raw > sweep[j]:
                summ[row, SWEEP + j] += 1


@hot
def stream_tests_step(summ, k, split, sweep, normalized, levels, alarms, active, alarm):
    """Fold step k of every active test (rows 0–2: its alarm, ratio normalized / level and
    normalised statistic) and of the detector (``alarm``; the largest finite ratio and
    statistic over the tests) into one trial's summary ``summ`` (4, columns)."""
    ratio_all, raw_all, any_finite = -np.inf, -np.inf, False
    for t in range(3):
        if not active[t]:
            continue
        ratio = normalized[t] / levels[t]
        stream_step(summ, t, k, split, alarms[t], ratio, normalized[t], sweep)
        if np.isfinite(ratio):
            any_finite = True
            ratio_all = max(ratio_all, ratio)
            raw_all = max(raw_all, normalized[t])
    if any_finite:
        stream_step(summ, DETECTOR, k, split, alarm, ratio_all, raw_all, sweep)


@hot
def fold_steps_into(summ, split, sweep, normalized, levels, test_alarm, active, alarm):
    """A trial's summary from its per-step record: ``normalized``, ``test_alarm`` (3, K)
    per test, ``alarm`` (K,) the detector's (the reference path's :func:`summary_from_steps`)."""
    for k in range(alarm.shape[0]):
        stream_tests_step(
            summ, k, split, sweep, normalized[:, k], levels, test_alarm[:, k], active, alarm[k]
        )


def summary_from_steps(
    normalized: np.ndarray,
    test_alarm: np.ndarray,
    alarm: np.ndarray,
    levels: np.ndarray,
    active: np.ndarray,
    split: int,
    sweep: np.ndarray,
    tests: tuple[str, ...],
) -> StreamSummary:
    """The :class:`StreamSummary` of per-step arrays, ``normalized``/``test_alarm`` (B, 3, K)
    (rows: controller, proprioceptive, visual), the detector's ``alarm`` (B, K), each test's
    alarm ``levels`` (3,) and which tests are ``active`` (3,)."""
    B = alarm.shape[0]
    out = empty_summary(B, sweep.size)
    norm = np.ascontiguousarray(normalized, dtype=float)
    flags = np.ascontiguousarray(test_alarm, dtype=np.bool_)
    for b in range(B):
        fold_steps_into(out[b], split, sweep, norm[b], levels, flags[b], active, alarm[b])
    return StreamSummary(out, split, sweep, tests)
