"""The Panda figures quoted in docs/panda.md (run: `.venv/bin/python docs/panda_report.py`).

Needs the extra ftaic[panda]. Prints, one JSON line each: the GP camera model's accuracy
against N and the training noise; the authors' tuning; the three Panda scenarios over 20
seeds with and without recovery, as shipped and with the camera's distortion scaled to the
arm (`scaled_camera`), with gravity compensated at the true angles and from the encoders
(`gravity_encoders`; arguments pick parts: gp authors scenarios figure scaled_camera
gravity_encoders). Writes docs/figures/panda_encoder_fault.png. About 10 min on 2 cores from
an empty cache (GP fits, one calibration of 200 + 200 healthy runs; `gravity_encoders` one
more).
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ftaic import metrics  # noqa: E402
from ftaic.calibration import calibration_for  # noqa: E402
from ftaic.diagnosis.evaluation import diagnose_faults, false_alarms  # noqa: E402
from ftaic.fast.driver import run_batch_fast  # noqa: E402
from ftaic.gp import GPSettings, fitted_camera_model  # noqa: E402
from ftaic.robots import make_robot  # noqa: E402
from ftaic.scenario import load_scenario, scenario_gp_box  # noqa: E402
from ftaic.sensors import DistortedCamera  # noqa: E402
from ftaic.sensors.camera import image_plane_reach, scaled_distortion  # noqa: E402
from ftaic.sim.build import build_run  # noqa: E402
from ftaic.simulation import prepared_setup  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SEEDS = list(range(1, 21))


def scenario(name: str, changes: dict | None = None):
    s = load_scenario(ROOT / "scenarios" / f"{name}.toml")
    return s.updated(changes) if changes else s


def gp_accuracy() -> None:
    """Error of the fitted GP against the exact camera map, on 2000 points drawn in the
    training box and on 2000 points of the straight joint-space paths between the goals."""
    s = scenario("panda_healthy")
    robot = make_robot("panda", gravity_compensation=True)
    low, high = scenario_gp_box(s)
    cam = DistortedCamera(robot, tuple(s.sensors.camera.distortion))
    rng = np.random.default_rng(7)
    q_box = rng.uniform(low, high, size=(2000, 7))
    goals = np.array([s.robot.q0] + [t.q for t in s.targets])
    lam = rng.uniform(0, 1, size=(2000, 1))
    idx = rng.integers(0, len(goals) - 1, 2000)
    q_path = goals[idx] * (1 - lam) + goals[idx + 1] * lam
    for sigma in (0.004, 0.0004):
        for n_points in (256, 512, 1024):
            settings = GPSettings(
                n_points=n_points,
                design="sobol",
                box_low=low,
                box_high=high,
                seed=s.sensors.camera.gp_seed,
                sigma=sigma,
                distortion=tuple(s.sensors.camera.distortion),  # type: ignore[arg-type]
                restarts=s.sensors.camera.gp_restarts,
                robot_key="panda",
            )
            gp = fitted_camera_model(robot, settings)
            e_box = np.linalg.norm(gp.mean(q_box) - cam.mean(q_box), axis=-1)
            e_path = np.linalg.norm(gp.mean(q_path) - cam.mean(q_path), axis=-1)
            print(
                json.dumps(
                    {
                        "gp_points": n_points,
                        "training_sigma_m": sigma,
                        "box_rms_mm": 1e3 * float(np.sqrt(np.mean(e_box**2))),
                        "box_max_mm": 1e3 * float(e_box.max()),
                        "paths_rms_mm": 1e3 * float(np.sqrt(np.mean(e_path**2))),
                        "paths_max_mm": 1e3 * float(e_path.max()),
                    }
                ),
                flush=True,
            )


def authors_tuning() -> None:
    s = scenario("panda_authors")
    r = run_batch_fast(build_run(s), SEEDS[:5], fdi_mode="off")
    e_ss = [np.abs(np.array(metrics.steady_state_error(r.trial(i)))) for i in range(5)]
    print(
        json.dumps(
            {
                "scenario": "panda_authors",
                "e_ss_max_per_joint": np.max(e_ss, axis=(0, 1)).round(4).tolist(),
                "settling_time_s": metrics.settling_times(r.trial(0)),
            }
        ),
        flush=True,
    )


def scaled_distortion_changes() -> dict:
    """The planar arm's camera distortion carried to the Panda's reach and σ (docs/urdf.md#camera)."""
    s = scenario("panda_healthy")
    robot = make_robot("panda", gravity_compensation=True)
    k = scaled_distortion(image_plane_reach(robot), s.sensors.camera.sigma)
    return {"sensors": {"camera": {"distortion": list(k)}}}


def scenarios(changes: dict | None = None, label: str = "shipped",
              calibrated_as: dict | None = None) -> None:  # fmt: skip
    """The three scenarios over 20 seeds, with and without recovery; ``changes`` applied to
    each (``label`` names them in the output); ``calibrated_as``: run with the calibration
    of the scenario with these changes instead of its own."""
    for which in ("healthy", "encoder_fault", "camera_fault"):
        for recovery in ("channel", "none"):
            if which == "healthy" and recovery == "none":
                continue
            s = scenario(f"panda_{which}", {"fdi": {"recovery": recovery}} | (changes or {}))
            setup = prepared_setup(s)
            if calibrated_as is not None:
                setup = build_run(s).with_calibration(calibration_for(s.updated(calibrated_as)))
            batch = run_batch_fast(setup, SEEDS, record=("q", "mu_q", "y_q"))
            runs = [batch.trial(i) for i in range(len(SEEDS))]
            out: dict = {
                "scenario": s.name,
                "variant": label,
                "recovery": recovery,
                "false_alarm_runs": sum(false_alarms(r, s)[0] > 0 for r in runs),
                "e_ss_max_rad": max(
                    float(np.abs(np.array(metrics.steady_state_error(r))).max()) for r in runs
                ),
            }
            if s.faults:
                k0 = s.step_of(s.faults[0].t_start)
                diagnoses = [diagnose_faults(r, s)[0] for r in runs]
                delays = [d.delay_from_onset for d in diagnoses if d.delay_from_onset is not None]
                rmse = np.array([metrics.belief_rmse(r, k0) for r in runs])
                out |= {
                    "detected": sum(d.status == "detected" for d in diagnoses),
                    "isolated_correctly": sum(bool(d.isolation_correct) for d in diagnoses),
                    "delay_median_s": float(np.median(delays)) if delays else None,
                    "delay_range_s": [min(delays), max(delays)] if delays else None,
                    "belief_rmse_after_fault_max_rad": float(rmse.max()),
                    "belief_rmse_after_fault_median_rad": float(np.median(rmse.max(axis=1))),
                }
            print(json.dumps(out), flush=True)


def encoder_fault_figure() -> None:
    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True, constrained_layout=True)
    for recovery, ax in zip(("channel", "none"), axes, strict=True):
        s = scenario("panda_encoder_fault", {"fdi": {"recovery": recovery}})
        r = run_batch_fast(prepared_setup(s), [1]).trial(0)
        ax.plot(r.t, r.q[:, 1], lw=1.2, label="q₂ (true)")
        ax.plot(r.t, r.mu_q[:, 1], lw=1.0, ls="--", label="μ_q₂ (belief)")
        ax.plot(r.t, r.y_q[:, 1], lw=0.6, alpha=0.7, label="y_q₂ (encoder)")
        ax.plot(r.t, r.goal[:, 1], lw=0.8, color="k", ls=":", label="goal")
        for k, _, _ in r.events[:1]:
            ax.axvline(k * 1e-3, color="r", lw=0.8, label=f"isolated at {k * 1e-3:.3f} s")
        ax.axvline(8.0, color="grey", lw=0.6)
        ax.set_xlim(6.0, 20.0)
        ax.set_ylabel("joint 2 (rad)")
        ax.set_title(f"Panda, encoder of joint 2 frozen at 8 s, recovery = {recovery!r}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower left")
    axes[-1].set_xlabel("t (s)")
    out = ROOT / "docs" / "figures" / "panda_encoder_fault.png"
    fig.savefig(out, dpi=120)
    print(f"wrote {out}")


if __name__ == "__main__":
    import sys

    parts = sys.argv[1:] or ["gp", "authors", "scenarios", "figure", "scaled_camera",
                             "gravity_encoders"]  # fmt: skip
    if "gp" in parts:
        gp_accuracy()
    if "authors" in parts:
        authors_tuning()
    if "scenarios" in parts:
        scenarios()
    if "figure" in parts:
        encoder_fault_figure()
    if "scaled_camera" in parts:  # issue #15 item 5: the distortion scaled to the arm
        changes = scaled_distortion_changes()
        print(json.dumps(changes), flush=True)
        scenarios(changes, "scaled_distortion")
    if "gravity_encoders" in parts:  # issue #15 item 5: G computed from the measured encoders
        scenarios(label="gravity_true_angles")
        encoders = {"robot": {"gravity_compensation_from": "encoders"}}
        scenarios(encoders, "gravity_encoders")
        true_angles = {"robot": {"gravity_compensation_from": "true_angles"}}
        scenarios(encoders, "gravity_encoders_true_angle_calibration", true_angles)
