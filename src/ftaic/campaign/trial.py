"""One campaign trial run by every variant, and its metrics (one row per variant).

Metrics (docs/conventions.md#metrics, docs/campaigns.md), all from the streamed detector
summary and the recorded trajectories of that one run:

- false alarms on the healthy part (every step of a healthy trial; the steps before onset of a
  fault trial): alarm steps, tested steps, the per-step rate, and whether the run had any
  (per-run); the per-step rate the plain Chebyshev threshold gives at each α' of
  :data:`ALPHAS` (``fa_step_a<α'>``, from the sweep counts);
- detection: an alarm between onset and the fault's end + :data:`DETECTION_GRACE_S`; the delay
  from onset and from observability (a freeze: when the joint has left the frozen value by
  3σ, docs/conventions.md#metrics);
- isolation: the first isolation event at or after onset, and whether its sensor (and
  channel, where one channel was faulty and one was isolated) is right; how many isolation
  events followed onset, and whether there was more than one (a cascade);
- e_ss (tracking, μ_d − q, and belief, μ_q − q) of the last target, the belief RMSE over
  the run and after onset, settling time, overshoot and peak torque;
- divergence and its reason (:func:`ftaic.metrics.divergence_reason`): q or q̇ not finite,
  a joint past its limits, or the arm half a turn or more from its goal at the end;
- ``max_ratio_pre`` / ``max_ratio_post``: the largest statistic/threshold ratio before and
  after onset, for detection vs false-alarm curves (sweeping the threshold by a factor).
"""

from __future__ import annotations

import traceback
from typing import Any

import numpy as np

from ftaic import metrics
from ftaic.campaign.columns import ALPHAS, alpha_column
from ftaic.campaign.sampling import Trial, sample_trial, trial_scenario
from ftaic.campaign.spec import Campaign, Variant
from ftaic.diagnosis.evaluation import first_diagnosis, isolation_correct, observable_step
from ftaic.diagnosis.fault_size import fault_size_sigma, four_sigma_step
from ftaic.sim.build import RunSetup
from ftaic.sim.dispatch import run
from ftaic.vocabulary import SENSORS as SENSOR_NAMES
from ftaic.vocabulary import WHOLE_SENSOR

#: an alarm up to this long after a fault ends still counts as its detection
DETECTION_GRACE_S = 0.2
RECORD = ("q", "dq", "mu_q", "u", "y_q", "y_dq", "y_v")


def alpha_key(a: float) -> str:
    """The closed-loop per-step false-alarm column at α' (``fa_step_a<α'>``)."""
    return alpha_column("fa_step", a)


def trial_columns(trial: Trial) -> dict[str, Any]:
    """What the trial is, for the row: fault, timing, goals, disturbance."""
    f = trial.fault
    return {
        "trial": trial.index,
        "seed": trial.seed,
        "healthy": trial.healthy,
        "fault_sensor": None if f is None else f["sensor"],
        "fault_kind": "healthy" if f is None else f["kind"],
        "fault_channels": None if f is None else ",".join(str(c) for c in f["channels"]),
        "fault_t_start": None if f is None else float(f["t_start"]),
        "fault_t_end": None if f is None or f.get("t_end") is None else float(f["t_end"]),
        "fault_magnitude": None
        if f is None
        else next((float(f[k]) for k in ("value", "rate", "sigma") if f.get(k) is not None), None),
        "moving": trial.moving,
        "goal_changes": len(trial.targets) - 1,
        "blocked": bool(trial.disturbances),
    }


def run_variant(
    campaign: Campaign, variant: Variant, setup: RunSetup, trial: Trial
) -> dict[str, Any]:
    """One variant on one trial: a metrics row (status "ok"), or "failed" with the error."""
    row: dict[str, Any] = {"variant": variant.name}
    try:
        s = trial_scenario(campaign, variant, trial)
        row.update(_metrics(campaign, variant, setup.for_scenario(s), trial))
        row["status"], row["error"] = "ok", None
    except Exception as exc:  # noqa: BLE001 - a failed trial is recorded, the campaign goes on
        last = traceback.extract_tb(exc.__traceback__)[-1]
        row["status"] = "failed"
        row["error"] = f"{type(exc).__name__}: {exc} ({last.filename}:{last.lineno})"[:500]
    return row


def run_trial_index(
    campaign: Campaign, i: int, setups: dict[str, RunSetup]
) -> list[dict[str, Any]]:
    """Trial i by every variant, on the same noise, goals and fault (paired)."""
    trial = sample_trial(campaign, i)
    head = trial_columns(trial)
    return [{**head, **run_variant(campaign, v, setups[v.name], trial)} for v in campaign.variants]


def fault_isolations(events: list[tuple[int, int, int]], count: int, k0: int) -> dict[str, Any]:
    """The isolation events at or after onset step ``k0`` (``count`` is the run's exact
    number, ``events`` the ones kept) and whether the fault was isolated more than once."""
    n = count - sum(1 for k, _, _ in events if k < k0)
    return {"n_isolations": float(n), "multiple_isolations": n > 1}


def disturbance_columns(r, s, trial: Trial, k0: int,  # noqa: ANN001 - a result, a Scenario
                        events: list[tuple[int, int, int]]) -> dict[str, Any]:  # fmt: skip
    """The disturbance rule's columns (null without it, and where they do not apply):
    disturbances reported, the delay from the block's onset, isolations during the block, a
    fault reported as one."""
    out: dict[str, Any] = {"disturbances": np.nan, "disturbance_delay_s": np.nan,
                           "block_isolations": np.nan, "fault_as_disturbance": None}  # fmt: skip
    det = r.detector
    if det is None or det.disturbances is None or det.disturbance_count is None:
        return out
    reported = [start for start, _ in det.disturbances[0]]
    out["disturbances"] = float(det.disturbance_count[0])
    grace = round(DETECTION_GRACE_S / s.simulation.dt)
    if trial.disturbances:
        d = trial.disturbances[0]
        kb = s.step_of(d["t_start"])
        kb_end = s.step_of(d["t_start"] + d["duration"]) + grace
        after = [k for k in reported if k >= kb]
        out["disturbance_delay_s"] = (after[0] - kb) * s.simulation.dt if after else np.nan
        out["block_isolations"] = float(sum(1 for k, _, _ in events if kb <= k <= kb_end))
    if trial.fault is not None:
        f = trial.fault
        k_end = r.t.shape[-1] if f.get("t_end") is None else s.step_of(f["t_end"])
        out["fault_as_disturbance"] = any(k0 <= k <= k_end + grace for k in reported)
    return out


def _detector_only(setup: RunSetup, sweep: list[float]) -> dict[str, Any]:
    """A healthy trial again with the detector alone (fdi "test": no isolation, no recovery
    acting on the loop): the false-alarm rates the Chebyshev bound speaks about."""
    r = run(setup, [setup.scenario.simulation.seed], fdi_mode="test", record=(), workers=1,
            fdi_steps=False, sweep=sweep)  # fmt: skip
    summary = r.summary
    tested = float(summary.tested_steps()[0])
    n_fa = float(summary.alarm_steps()[0])
    out: dict[str, Any] = {
        "fa_rate_step_test": n_fa / tested if tested else np.nan,
        "fa_run_test": bool(n_fa > 0),
    }
    per_step = setup.scenario.fdi.detector == "per_step"  # the sweeps rescale its α
    for a, c in zip(ALPHAS, summary.sweep_counts()[0], strict=True):
        out[alpha_column("fa_step_test", a)] = float(c) / tested if tested and per_step else np.nan
    if per_step and setup.scenario.fdi.run_level == "none":  # level 1: ratio = d²/(n_r/α)
        # any alarm in the run at α' ⇔ its largest normalised statistic exceeds α/α'
        for a, level in zip(ALPHAS, sweep, strict=True):
            out[alpha_column("fa_run_test", a)] = bool(float(summary.max_ratio()[0]) > level)
    return out


def _metrics(campaign: Campaign, variant: Variant, setup: RunSetup, trial: Trial) -> dict:
    s = setup.scenario
    dt, K = s.simulation.dt, setup.n_steps
    alpha = s.fdi.alpha
    sweep = [alpha / a for a in ALPHAS]
    fdi_on = s.fdi.enabled
    r = run(setup, [s.simulation.seed], fdi_mode="on" if fdi_on else "off", record=RECORD,
            workers=1, fdi_steps=False, sweep=sweep).trial(0)  # fmt: skip
    out: dict[str, Any] = {}
    k0 = K if trial.fault is None else s.step_of(trial.fault["t_start"])
    summary = None if r.detector is None else r.detector.summary
    if summary is not None:
        tested = float(summary.tested_steps()[0])
        n_fa = float(summary.alarm_steps()[0])
        out["fa_steps"], out["tested_steps"] = n_fa, tested
        out["fa_rate_step"] = n_fa / tested if tested else np.nan
        out["fa_run"] = bool(n_fa > 0)
        counts = summary.sweep_counts()[0]
        for a, c in zip(ALPHAS, counts, strict=True):
            # the sweep rescales the per-step test's α; the sequential test has none
            swept = tested and s.fdi.detector == "per_step"
            out[alpha_key(a)] = float(c) / tested if swept else np.nan
        out["max_ratio_pre"] = float(summary.max_ratio()[0])
        out["max_ratio_post"] = float(summary.max_ratio(post=True)[0])
        first_post = int(summary.first_alarm(post=True)[0])
    else:
        first_post = -1
    events = r.events
    det = r.detector
    n_events = int(det.event_count[0]) if det is not None and det.event_count is not None else 0
    if trial.fault is not None:
        f = trial.fault
        k_end = K if f.get("t_end") is None else s.step_of(f["t_end"])
        grace = round(DETECTION_GRACE_S / dt)
        k_det, iso = first_diagnosis(r, k0, first_post if first_post >= 0 else None)
        first_post = -1 if k_det is None else k_det
        detected = 0 <= first_post < k_end + grace
        k_obs = observable_step(r, s, 0)
        out["detected"] = bool(detected)
        out["observable"] = k_obs is not None
        out["delay_s"] = (first_post - k0) * dt if detected else np.nan
        out["delay_obs_s"] = (
            (first_post - k_obs) * dt
            if detected and k_obs is not None and first_post >= k_obs
            else np.nan
        )
        out["isolated_sensor"] = None if iso is None else SENSOR_NAMES[iso[1]]
        out["isolated_channel"] = None if iso is None or iso[2] == WHOLE_SENSOR else int(iso[2])
        out["isolation_correct"] = (
            None
            if iso is None
            else bool(isolation_correct(f["sensor"], list(f["channels"]), r.n, iso[1], iso[2]))
        )
        out["isolation_delay_s"] = np.nan if iso is None else (iso[0] - k0) * dt
        out.update(fault_isolations(events, n_events, k0))
        out["fault_size_sigma"] = fault_size_sigma(r, s, 0)
        k4 = four_sigma_step(r, s, 0)
        out["delay_4sigma_s"] = (first_post - k4) * dt if detected and k4 is not None else np.nan
    out.update(disturbance_columns(r, s, trial, k0, events))
    if trial.healthy and fdi_on and variant.kind == "scenario" and s.fdi.method == "chebyshev":
        out.update(_detector_only(setup, sweep))
    out["events"] = n_events
    out["false_isolations"] = sum(1 for k, _, _ in events if k < k0)
    e_ss = metrics.steady_state_error(r)[-1]
    e_b = metrics.steady_state_belief_error(r)[-1]
    out["e_ss"] = float(np.max(np.abs(e_ss)))
    out["e_ss_belief"] = float(np.max(np.abs(e_b)))
    out["rmse_belief"] = float(np.max(metrics.belief_rmse(r)))
    out["rmse_belief_post"] = (
        float(np.max(metrics.belief_rmse(r, k0))) if trial.fault is not None else np.nan
    )
    settle = [t for row in metrics.settling_times(r) for t in row]
    settled = [t for t in settle if t is not None]
    out["settled"] = len(settled) == len(settle)
    out["settling_time"] = float(max(settled)) if out["settled"] and settled else np.nan
    out["overshoot_pct"] = float(max(max(row) for row in metrics.overshoot_pct(r)))
    out["peak_torque"] = float(np.max(np.abs(r.u)))
    reason = metrics.run_divergence(r, *setup.robot.position_limits)
    out["diverged"], out["diverged_reason"] = bool(reason), reason
    return out
