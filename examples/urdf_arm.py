"""Bring your own arm: a URDF file in a scenario (docs/urdf.md), run on the compiled loop.

    .venv/bin/python examples/urdf_arm.py [--urdf FILE] [--end-effector FRAME] [--seconds S]

Without --urdf it copies example-robot-data's UR5 next to a scenario written to a temporary
folder (removed at the end), as your own file would sit beside your scenario. Prints the
tracking error per joint at the end of each goal's segment and the PID the arm got by default.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

import numpy as np

from ftaic import load_scenario, simulate
from ftaic.robots import robot_from_section
from ftaic.robots.urdf import find_urdf
from ftaic.sim.build import pid_gains

SCENARIO = """
name = "my_arm"
[simulation]
duration = {seconds}
[robot]
model = "urdf"
urdf = "{urdf}"             # relative: beside this file
end_effector = "{frame}"
armature = 0.1
gravity_compensation = true
q0 = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]
dq0 = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
[sensors.camera]
sigma = 0.004
model = "exact"             # the camera map itself: no GP to fit for a first try
[controller]
kappa_mu = 51.6
prediction = "dynamics"
[controller.precision]
prior = 0.1
[[targets]]
t = 0.0
q = [0.3, -1.3, 1.3, -1.8, -1.3, 0.3]
[[targets]]
t = {half}
q = [-0.3, -1.8, 1.8, -1.3, -1.8, -0.3]
[fdi]
enabled = false
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--urdf", type=Path, help="a 6-joint arm's URDF (default: the UR5)")
    parser.add_argument("--end-effector", default="tool0")
    parser.add_argument("--seconds", type=float, default=4.0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="ftaic_urdf_") as tmp:  # removed when done
        folder = Path(tmp)
        shutil.copy(args.urdf or find_urdf("ur5_robot"), folder / "my_arm.urdf")
        text = SCENARIO.format(urdf="my_arm.urdf", frame=args.end_effector,
                               seconds=args.seconds, half=args.seconds / 2)
        (folder / "my_arm.toml").write_text(text)
        scenario = load_scenario(folder / "my_arm.toml")
        print("urdf:", scenario.robot.urdf)
        gains = pid_gains(scenario, robot_from_section(scenario.robot))
        print("default K_p:", np.round(gains["kp"], 1), " K_d:", np.round(gains["kd"], 2))
        result = simulate(scenario)  # the arm is built from the file: inside the folder's life
    for t_end in (args.seconds / 2, args.seconds):
        k = int(round(t_end / scenario.simulation.dt)) - 1
        error = result.goal[k] - result.q[k]  # a single run: arrays (steps, joints)
        print(f"|goal - q| at {t_end:.1f} s (rad):", np.round(np.abs(error), 4))


if __name__ == "__main__":
    main()
