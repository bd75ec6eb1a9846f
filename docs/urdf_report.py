"""The URDF arms' figures quoted in docs/urdf.md (run: `.venv/bin/python docs/urdf_report.py`).

Needs the extra ftaic[panda]. Prints one JSON line per scenario of each arm over 20 seeds
(detection, isolation, false-alarm runs, belief RMSE, |e_ss|), then the xArm7's |e_ss| with
the default PD's K_d not lowered by the joints' own damping (parts ``ur5 xarm7``; about 6 min
per arm on 2 cores from an empty cache, one calibration per arm shared by its three
scenarios); the Panda's scenarios on MuJoCo with its model exact and ±10 % off
(``model_error``), the URDF arms on MuJoCo (``mujoco_arms``), and the UR5 on MuJoCo with the
authors' explicit Euler on the controller's side (``integrators``), all through the step API with
the internal plant's calibration (a few minutes each), and the UR5 running into an obstacle
on MuJoCo (``obstacles``, about 2 min); the largest |u|/τ̄ of the nine Panda, UR5 and xArm7
scenarios over 20 seeds, FDI on (``torque_limits``, one calibration per arm); and, asked for
by name only, the Panda's ±10 % runs with the detector calibrated on the perturbed MuJoCo arm
itself (``model_error_on_plant``: its calibration runs the reference path on MuJoCo).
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
from ftaic.sim.build import build_run, torque_limit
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


def step_loop_row(s, error: float, recovery: str | None = None,  # noqa: ANN001
                  on_plant: bool = False) -> dict:  # fmt: skip
    """20 seeds of ``s`` on MuJoCo with every link's mass and inertia and every joint's
    damping off by ``error`` (``[plant.model_error]``), driven by the step API whose
    detector is calibrated on the internal plant (the controller's model), as a detector
    calibrated in simulation meets the real arm; ``on_plant``: calibrated on that MuJoCo
    plant itself (``calibrate_on = "plant"``), as a detector calibrated on the real arm."""
    from ftaic.control import UAICStepper
    from ftaic.diagnosis.evaluation import isolation_correct
    from ftaic.plants.mujoco_plant import MujocoPlant
    from ftaic.sim.mujoco_loop import step_loop
    from ftaic.vocabulary import SENSORS, WHOLE_SENSOR

    if recovery is not None:
        s = s.updated({"fdi": {"recovery": recovery}})
    on = s.updated({"plant": {"engine": "mujoco", "model_error": {
        "mass": error, "inertia": error, "damping": error}}})  # fmt: skip
    ctrl = UAICStepper.from_scenario(on if on_plant else s)
    plant = MujocoPlant.for_scenario(on, robot_from_section(on.robot))
    fault = s.faults[0] if s.faults else None
    k0 = s.step_of(fault.t_start) if fault else s.n_steps
    dt, row = s.simulation.dt, {"scenario": s.name, "model_error": error,
                                "recovery": s.fdi.recovery,
                                "calibrated_on": "mujoco" if on_plant else "model"}  # fmt: skip
    runs = [step_loop(on, ctrl, plant, seed, diagnose_every_step=True) for seed in SEEDS]
    row["false_alarm_runs"] = sum(bool(r.alarm[:k0].any()) for r in runs)
    row["false_isolation_runs"] = sum(any(k < k0 for k, _, _ in r.isolations) for r in runs)
    ends = [s.step_of(t.t) for t in s.targets[1:]] + [s.n_steps]
    window = int(round(1.0 / dt))  # |e_ss|: the mean of goal − q over each goal's last 1 s
    row["e_ss_max"] = max(float(np.abs((r.goal[e - window:e] - r.q[e - window:e]).mean(0)).max())
                          for r in runs for e in ends)  # fmt: skip
    if fault is None:
        return row
    channels = fault.channels if fault.channels is not None else list(range(3))
    right = 0
    for r in runs:
        after = [(k, sensor, ch) for k, sensor, ch in r.isolations if k >= k0]
        if r.alarm[k0:].any() and after:
            sensor, ch = after[0][1], after[0][2]
            right += isolation_correct(fault.sensor, list(channels), len(s.robot.q0),
                                       SENSORS.index(sensor), WHOLE_SENSOR if ch is None else ch)
    rmse = [float(np.sqrt(((r.mu_q[k0:] - r.q[k0:]) ** 2).mean(0)).max()) for r in runs]
    return row | {"detected": sum(bool(r.alarm[k0:].any()) for r in runs),
                  "isolated_right": int(right), "belief_rmse_max": max(rmse)}  # fmt: skip


def panda_model_error(on_plant: bool = False) -> None:
    """The Panda's three scenarios on MuJoCo, exact model and ±10 % (issue #15 item 3);
    ``on_plant``: ±10 % only, the detector calibrated on the perturbed MuJoCo arm."""
    cases = ((0.1, None),) if on_plant else ((0.0, None), (0.1, None), (0.1, "none"))
    for which in ("healthy", "encoder_fault", "camera_fault"):
        s = load_scenario(ROOT / "scenarios" / f"panda_{which}.toml")
        for error, recovery in cases:
            print(json.dumps(step_loop_row(s, error, recovery, on_plant)), flush=True)


def obstacle_row(name: str = "ur5_obstacle") -> dict:
    """20 seeds of the UR5 running into its sphere on MuJoCo (issue #15 item 4): runs that
    report a disturbance within 50 ms of the first contact, runs that isolate a sensor, the
    delay from contact to report, the largest contact force, |goal − q| at the end."""
    from ftaic.control import UAICStepper
    from ftaic.plants.mujoco_plant import MujocoPlant
    from ftaic.sim.mujoco_loop import step_loop

    s = load_scenario(ROOT / "scenarios" / f"{name}.toml")
    ctrl = UAICStepper.from_scenario(s)  # plant.calibrate_on = "model"
    plant = MujocoPlant.for_scenario(s, robot_from_section(s.robot))
    runs = [step_loop(s, ctrl, plant, seed, diagnose_every_step=True) for seed in SEEDS]
    onsets = [int(np.flatnonzero(r.contact_force > 0)[0]) for r in runs]
    firsts = [np.flatnonzero(r.disturbance)[:1] for r in runs]
    delays = [int(f[0]) - k for f, k in zip(firsts, onsets, strict=True) if f.size]
    dt = s.simulation.dt
    return {"scenario": name, "contact_onset_s": [min(onsets) * dt, max(onsets) * dt],
            "disturbance_within_50ms": sum(0 <= d <= 50 for d in delays),
            "delay_median_s": float(np.median(delays)) * dt if delays else None,
            "sensor_isolation_runs": sum(bool(r.isolations) for r in runs),
            "alarm_before_contact_runs": sum(bool(r.alarm[:k].any()) for r, k in zip(runs, onsets, strict=True)),
            "contact_force_max_n": max(float(r.contact_force.max()) for r in runs),
            "end_error_max_rad": max(float(np.abs(r.goal[-1] - r.q[-1]).max()) for r in runs)}  # fmt: skip


def torque_limit_row(name: str) -> dict:
    """The largest |u_i|/τ̄_i per joint over 20 seeds of a shipped scenario (docs/urdf.md#torque-limits)."""
    s = load_scenario(ROOT / "scenarios" / f"{name}.toml")
    setup = prepared_setup(s)
    batch = run_batch_fast(setup, SEEDS, record=("u",))
    ratio = np.abs(batch.u).max(axis=(0, 1)) / torque_limit(s, setup.robot)
    return {"scenario": name, "peak_u_over_limit": [round(float(x), 3) for x in ratio]}


def main(parts: list[str]) -> None:
    warnings.filterwarnings("ignore")
    for arm in [p for p in parts if p in ("ur5", "xarm7")]:
        for which in ("healthy", "encoder_fault", "camera_fault"):
            print(json.dumps(scenario_row(arm, which)), flush=True)
    if "ur5" in parts or "xarm7" in parts:
        print(json.dumps(undamped_rule_e_ss()), flush=True)
    if "model_error" in parts:
        panda_model_error()
    if "model_error_on_plant" in parts:  # not in the default parts: ~400 reference runs on MuJoCo
        panda_model_error(on_plant=True)
    if "integrators" in parts:  # the UR5 as first shipped: explicit Euler on the controller's side
        for which in ("healthy", "encoder_fault"):
            s = load_scenario(ROOT / "scenarios" / f"ur5_{which}.toml").updated(
                {"simulation": {"integrator": "euler"}})  # fmt: skip
            print(json.dumps(step_loop_row(s, 0.0) | {"integrator": "euler"}), flush=True)
    if "mujoco_arms" in parts:  # the URDF arms on MuJoCo, their model exact and ±10 % off
        for arm in ("ur5", "xarm7"):
            for which in ("healthy", "encoder_fault", "camera_fault"):
                s = load_scenario(ROOT / "scenarios" / f"{arm}_{which}.toml")
                for error in (0.0, 0.1):
                    print(json.dumps(step_loop_row(s, error)), flush=True)


    if "obstacles" in parts:
        print(json.dumps(obstacle_row()), flush=True)
    if "torque_limits" in parts:
        for arm in ("panda", "ur5", "xarm7"):
            for which in ("healthy", "encoder_fault", "camera_fault"):
                print(json.dumps(torque_limit_row(f"{arm}_{which}")), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:] or ["ur5", "xarm7", "model_error", "mujoco_arms", "integrators", "obstacles",
                          "torque_limits"])
