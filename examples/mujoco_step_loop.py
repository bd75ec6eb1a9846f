"""The step API driving MuJoCo in a 1 kHz loop, as a ROS node would (docs/urdf.md#mujoco-as-the-plant).

Each step: read the sensors (encoders and velocity sensors: MuJoCo's qpos and qvel plus noise;
the camera: the end effector's position, distorted, at the scenario's frame rate), ``ctrl.step_diagnosed``, apply the
torque, step MuJoCo, and react to a diagnosis. At 1 s the encoder of joint 2 freezes; the
detector isolates it and the controller drops its precision; the script reports it.

    .venv/bin/python examples/mujoco_step_loop.py --seconds 2
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ftaic.control import UAICStepper
from ftaic.plants.mujoco_plant import MujocoPlant
from ftaic.robots import robot_from_section
from ftaic.scenario import load_scenario
from ftaic.sensors.camera import barrel_distortion
from ftaic.sim.build import camera_period

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "ur5_encoder_fault.toml"
FREEZE_AT, FROZEN_JOINT = 1.0, 1


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="length of the run (s)")
    seconds = parser.parse_args().seconds
    s = load_scenario(SCENARIO)  # the controller, its GP and calibrated detector
    ctrl = UAICStepper.from_scenario(s)
    plant = MujocoPlant.for_robot(robot_from_section(s.robot), s.simulation.dt, "semi_implicit")
    sensors, rng, n, every = s.sensors, np.random.default_rng(7), ctrl.n, camera_period(s)
    goal = np.asarray(s.targets[0].q)
    q, dq = np.asarray(s.robot.q0, dtype=float), np.asarray(s.robot.dq0, dtype=float)
    ctrl.reset(q, dq)
    frozen = None
    for k in range(round(seconds / s.simulation.dt)):
        t = k * s.simulation.dt
        p = plant.observe(q, dq)  # MuJoCo's kinematics at this step's state
        y_q = q + sensors.encoder.sigma * rng.standard_normal(n)
        if t >= FREEZE_AT:  # the fault: encoder 2 holds its last value
            frozen = y_q[FROZEN_JOINT] if frozen is None else frozen
            y_q[FROZEN_JOINT] = frozen
        y_dq = dq + sensors.velocity.sigma * rng.standard_normal(n)
        y_v = barrel_distortion(p, tuple(sensors.camera.distortion)) + sensors.camera.sigma * rng.standard_normal(3)
        if k % every != 0:  # no frame this step
            y_v[:] = np.nan
        u, diagnosis = ctrl.step_diagnosed(np.concatenate([y_q, y_dq, y_v]), goal)
        if diagnosis is not None and diagnosis.isolated is not None:
            sensor, channel = diagnosis.isolated
            print(f"t = {t:.3f} s: isolated {sensor} channel {channel}; its precision is now "
                  f"{ctrl.precision[channel if sensor == 'encoder' else n + (channel or 0)]:g}")
        q, dq = plant.advance(ctrl.u_hist[s.simulation.control_delay_steps])  # the torque of k - d
    error = np.abs(q - goal).max()
    print(f"after {seconds:g} s: max |q - goal| = {error:.4f} rad, torque {np.abs(u).max():.2f} N·m")


if __name__ == "__main__":
    main()
