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
The fast path folds each step in as it goes (:func:`ftaic.fast.kernels.stream_step`);
:func:`summary_from_steps` computes the same from a result's per-step arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FIRST, FIRST_POST, N_PRE, N_POST, T_PRE, T_POST, MAX_PRE, MAX_POST, SWEEP = range(9)
ROWS = ("controller", "proprioceptive", "visual", "detector")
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


def summary_from_steps(
    extra: dict, levels: dict[str, float], split: int, sweep: np.ndarray
) -> StreamSummary:
    """The :class:`StreamSummary` of a result's per-step arrays (``alarm_<test>``,
    ``norm_<test>``, ``alarm``); ``levels`` maps each test to its alarm level."""
    tests = tuple(levels)
    B, K = extra["alarm"].shape
    out = empty_summary(B, sweep.size)
    steps = np.arange(K)
    combined_ratio = np.full((B, K), -np.inf)
    combined_raw = np.full((B, K), -np.inf)
    for name in tests:
        raw = extra[f"norm_{name}"]
        ratio = raw / levels[name]
        _fold(out[:, ROWS.index(name)], extra[f"alarm_{name}"], ratio, raw, split, sweep, steps)
        finite = np.isfinite(ratio)
        combined_ratio = np.where(finite, np.fmax(combined_ratio, ratio), combined_ratio)
        combined_raw = np.where(finite, np.fmax(combined_raw, raw), combined_raw)
    combined_ratio[np.isneginf(combined_ratio)] = np.nan
    _fold(out[:, 3], extra["alarm"], combined_ratio, combined_raw, split, sweep, steps)
    return StreamSummary(out, split, sweep, tests)


def _fold(row, alarm, ratio, raw, split, sweep, steps) -> None:
    tested = np.isfinite(ratio)
    alarm = alarm & tested
    for b in range(alarm.shape[0]):
        hits = np.flatnonzero(alarm[b])
        row[b, FIRST] = hits[0] if hits.size else -1
        post_hits = hits[hits >= split]
        row[b, FIRST_POST] = post_hits[0] if post_hits.size else -1
    for post, sl in ((False, steps < split), (True, steps >= split)):
        t = tested[:, sl]
        row[:, N_POST if post else N_PRE] = alarm[:, sl].sum(axis=1)
        row[:, T_POST if post else T_PRE] = t.sum(axis=1)
        r = np.where(t, ratio[:, sl], -np.inf)
        row[:, MAX_POST if post else MAX_PRE] = r.max(axis=1, initial=-np.inf)
        lo = SWEEP + (sweep.size if post else 0)
        for j, s in enumerate(sweep):
            row[:, lo + j] = (t & (raw[:, sl] > s)).sum(axis=1)
