"""Performance metrics of a run (docs/conventions.md#metrics), computed from a
:class:`SimulationResult`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ftaic.robots.base import Array
from ftaic.sim.result import SimulationResult

STEADY_WINDOW_S = 1.0
#: a joint this far past its limit has gone through the hard stop a real arm has (rad)
JOINT_LIMIT_MARGIN = 0.1
#: |μ_d − q| above half a turn on a joint at the end of the run: the loop has run away (rad)
RUNAWAY_ERROR = float(np.pi)
#: :func:`divergence_reason`'s answers ("": the run did not diverge)
DIVERGENCE_REASONS = ("", "non_finite", "joint_limits", "unbounded_error")


@dataclass(frozen=True)
class Segment:
    """The steps during which one target is in force: k_start <= k < k_end."""

    k_start: int
    k_end: int
    goal: Array
    start_q: Array


def target_segments(result: SimulationResult) -> list[Segment]:
    goal = result.goal
    moved = np.any(goal[1:] != goal[:-1], axis=1)
    changes = [0] + [int(k) + 1 for k in np.flatnonzero(moved)]
    bounds = changes + [len(goal)]
    return [
        Segment(bounds[i], bounds[i + 1], goal[bounds[i]], result.q[bounds[i]])
        for i in range(len(changes))
    ]


def _window(result: SimulationResult, seg: Segment) -> slice:
    dt = float(result.t[1] - result.t[0]) if len(result.t) > 1 else 1.0
    width = max(1, round(STEADY_WINDOW_S / dt))
    return slice(max(seg.k_start, seg.k_end - width), seg.k_end)


def steady_state_error(result: SimulationResult) -> list[Array]:
    """e_ss per target: mean of μ_d − q over the last 1 s of the target's segment."""
    return [
        np.mean(seg.goal - result.q[_window(result, seg)], axis=0)
        for seg in target_segments(result)
    ]


def steady_state_belief_error(result: SimulationResult) -> list[Array]:
    """Mean of μ_q − q over the same windows as :func:`steady_state_error`."""
    return [
        np.mean(result.mu_q[_window(result, seg)] - result.q[_window(result, seg)], axis=0)
        for seg in target_segments(result)
    ]


def belief_rmse(result: SimulationResult, k_from: int = 0) -> Array:
    """sqrt(mean over steps k >= k_from of (μ_q − q)²), per joint."""
    err = result.mu_q[k_from:] - result.q[k_from:]
    return np.sqrt(np.mean(err * err, axis=0))


def settling_times(result: SimulationResult) -> list[list[float | None]]:
    """Per target and joint: the first time after the goal change after which |q − μ_d|
    stays within max(2 % of the step, 1e-3 rad); None if it never settles."""
    out = []
    for seg in target_segments(result):
        row: list[float | None] = []
        for j in range(result.n):
            band = max(0.02 * abs(seg.goal[j] - seg.start_q[j]), 1e-3)
            outside = np.abs(result.q[seg.k_start : seg.k_end, j] - seg.goal[j]) > band
            if outside[-1]:
                row.append(None)
                continue
            idx = np.flatnonzero(outside)
            k = 0 if idx.size == 0 else int(idx[-1]) + 1
            row.append(float(result.t[seg.k_start + k] - result.t[seg.k_start]))
        out.append(row)
    return out


def overshoot_pct(result: SimulationResult) -> list[list[float]]:
    """Per target and joint: the largest excursion past the goal, in % of the step."""
    out = []
    for seg in target_segments(result):
        row = []
        for j in range(result.n):
            step = seg.goal[j] - seg.start_q[j]
            if abs(step) < 1e-9:
                row.append(0.0)
                continue
            past = (result.q[seg.k_start : seg.k_end, j] - seg.goal[j]) * np.sign(step)
            row.append(float(max(0.0, past.max()) / abs(step) * 100.0))
        out.append(row)
    return out


def divergence_reason(
    q: Array, dq: Array, goal: Array, lower: Array, upper: Array, end_steps: int
) -> str:
    """Why a run diverged, "" if it did not: the first rule that holds of

    1. ``"non_finite"``: q or q̇ is not finite at some step;
    2. ``"joint_limits"``: some joint is beyond [lower − m, upper + m] at some step, m =
       :data:`JOINT_LIMIT_MARGIN` (a limit of ±∞: a joint that turns freely);
    3. ``"unbounded_error"``: |μ_d − q| > :data:`RUNAWAY_ERROR` (π) on some joint at some
       step of the last ``end_steps`` (the e_ss window): a settled arm is mrad from its goal,
       one half a turn away or more has run away (wound round, or fallen).

    The hand is not tested against the workspace: it is the forward kinematics of q, always
    within the arm's reach. ``q``, ``dq``, ``goal``: (K, n); ``lower``, ``upper``: (n,)."""
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq))):
        return "non_finite"
    if np.any(q < lower - JOINT_LIMIT_MARGIN) or np.any(q > upper + JOINT_LIMIT_MARGIN):
        return "joint_limits"
    end = slice(max(0, len(q) - end_steps), len(q))
    if np.any(np.abs(goal[end] - q[end]) > RUNAWAY_ERROR):
        return "unbounded_error"
    return ""


def run_divergence(result: SimulationResult, lower: Array, upper: Array) -> str:
    """:func:`divergence_reason` of a single run, its end being the e_ss window of the last
    target."""
    last = target_segments(result)[-1]
    end_steps = last.k_end - _window(result, last).start
    return divergence_reason(result.q, result.dq, result.goal, lower, upper, end_steps)


def non_finite_step(result: SimulationResult) -> int | None:
    """The first step at which the arm's state (q, q̇) or the belief (μ_q, μ_q̇) is not
    finite, None if there is none (a single run)."""
    arrays = [a for a in (result.q, result.dq, result.mu_q, result.mu_dq) if a.size]
    bad = np.zeros(len(result.t), dtype=bool)
    for a in arrays:
        bad |= ~np.isfinite(a).all(axis=-1)
    return int(np.argmax(bad)) if bad.any() else None


def summary(result: SimulationResult) -> dict:
    """The ``summary.json`` fields of docs/conventions.md#output-files (FDI fields filled in
    by the FDI layer)."""
    from ftaic import __version__

    e_ss = steady_state_error(result)
    e_belief = steady_state_belief_error(result)
    k_bad = non_finite_step(result)
    return {
        "scenario": result.scenario_name,
        "controller": result.controller,
        "seed": result.seeds[0],
        "e_ss": e_ss[-1].tolist(),
        "e_ss_belief": e_belief[-1].tolist(),
        "e_ss_per_target": [e.tolist() for e in e_ss],
        "e_ss_belief_per_target": [e.tolist() for e in e_belief],
        "rmse_belief": belief_rmse(result).tolist(),
        "settling_time": settling_times(result),
        "overshoot_pct": overshoot_pct(result),
        "peak_torque": np.max(np.abs(result.u), axis=0).tolist(),
        "detections": [],  # filled by the FDI layer (diagnosis.evaluation.fdi_summary)
        "false_alarms": None,
        "wall_time_s": result.wall_time_s,
        "ftaic_version": __version__,
        # the first time the arm's state or the belief is not finite; null: never
        "non_finite_time": None if k_bad is None else float(result.t[k_bad]),
    }
