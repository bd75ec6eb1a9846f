"""The URDF arms' figures quoted in docs/urdf.md (run: `.venv/bin/python docs/urdf_report.py`).

Needs the extra ftaic[panda]. Prints one JSON line per scenario of each arm over 20 seeds
(detection, isolation, false-alarm runs, belief RMSE, |e_ss|), then the xArm7's |e_ss| with
the default PD's K_d not lowered by the joints' own damping. About 6 min per arm on 2 cores
from an empty cache (one calibration per arm, shared by its three scenarios).
"""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path

import numpy as np

from ftaic import metrics
from ftaic.diagnosis.evaluation import diagnose_faults, false_alarms
from ftaic.fast.driver import run_batch_fast
from ftaic.robots import robot_from_section
from ftaic.robots.urdf import critically_damped_pd
from ftaic.scenario import load_scenario
from ftaic.sim.build import build_run
from ftaic.sim.closed_loop import prepared_setup

ROOT = Path(__file__).resolve().parents[1]
SEEDS = list(range(1, 21))


def worst_e_ss(results: list) -> float:
    return max(float(np.abs(np.array(metrics.steady_state_error(r))).max()) for r in results)


def scenario_row(arm: str, which: str) -> dict:
    s = load_scenario(ROOT / "scenarios" / f"{arm}_{which}.toml")
    batch = run_batch_fast(prepared_setup(s), SEEDS, record=("q", "mu_q", "y_q"))
    results = [batch.trial(i) for i in range(len(SEEDS))]
    row = {"arm": arm, "scenario": which,
           "false_alarm_runs": sum(false_alarms(r, s)[0] > 0 for r in results)}  # fmt: skip
    if not s.faults:
        return row | {"e_ss_max": worst_e_ss(results)}
    k0 = s.step_of(s.faults[0].t_start)
    diagnoses = [diagnose_faults(r, s)[0] for r in results]
    delays = [d.delay_from_onset for d in diagnoses if d.delay_from_onset is not None]
    return row | {
        "detected": sum(d.status == "detected" for d in diagnoses),
        "isolated_right": sum(bool(d.isolation_correct) for d in diagnoses),
        "delay_median_s": float(np.median(delays)) if delays else None,
        "belief_rmse_max": max(float(metrics.belief_rmse(r, k0).max()) for r in results),
    }


def undamped_rule_e_ss(arm: str = "xarm7") -> dict:
    """|e_ss| of the healthy runs (no detector) with K_d = 2 ω M_ii, the joints' damping
    left out of the rule, against the default K_d = max(2 ω M_ii − D_ii, 0)."""
    s = load_scenario(ROOT / "scenarios" / f"{arm}_healthy.toml").updated({"fdi": {"enabled": False}})
    robot = robot_from_section(s.robot)
    _, kd = critically_damped_pd(np.diag(robot.mass_matrix(np.asarray(s.robot.q0))))
    out = {"arm": arm}
    for name, scenario in (("default", s), ("without_D", s.updated(
            {"controller": {"pid": {"kd": kd.tolist()}}}))):  # fmt: skip
        batch = run_batch_fast(build_run(scenario), SEEDS, record=("q",))
        out[f"e_ss_max_{name}"] = worst_e_ss([batch.trial(i) for i in range(len(SEEDS))])
    return out


def main(arms: list[str]) -> None:
    warnings.filterwarnings("ignore")
    for arm in arms:
        for which in ("healthy", "encoder_fault", "camera_fault"):
            print(json.dumps(scenario_row(arm, which)), flush=True)
    print(json.dumps(undamped_rule_e_ss()), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:] or ["ur5", "xarm7"])
