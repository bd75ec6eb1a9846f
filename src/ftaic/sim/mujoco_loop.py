"""The step API (:class:`ftaic.control.UAICStepper`) driving a MuJoCo plant from Python, as
an external 1 kHz loop (a ROS node) would: read the sensors, ``step``, apply the torque,
step MuJoCo, and read the diagnosis when the stepper isolated something
(docs/urdf.md#mujoco-as-the-plant).

The sensors are the scenario's, read as :class:`ftaic.sensors.SensorRun` reads them (the same
noise streams for a seed, the same fault injection, camera frames), but for one trial and
with the camera's point from MuJoCo's kinematics (:class:`StepSensors`: a tenth of the cost).
The torque applied during step k is the stepper's u_{k-d} with d =
``simulation.control_delay_steps``, as in the closed loop, plus the servo's G(ŷ_q,k) of the
step's encoder reading with ``robot.gravity_compensation_from = "encoders"``
(:mod:`ftaic.plants.gravity`); the `block` disturbance holds the arm (q̇ = 0), and
``[[obstacles]]`` push it back through MuJoCo's contacts. The record is the trajectories, the
isolations and, in a scene with obstacles, the contact force; the detector's per-step
statistics stay inside the stepper (the closed loop, :func:`ftaic.simulation.simulate`,
records them).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ftaic.control import UAICStepper
from ftaic.errors import ConfigError
from ftaic.plants.gravity import EncoderGravity, encoder_gravity
from ftaic.plants.mujoco_plant import MujocoPlant
from ftaic.robots import Robot, robot_from_section
from ftaic.scenario import Scenario
from ftaic.seeds import FAULT_NOISE_STREAM, SENSOR_NOISE_STREAM, trial_generators
from ftaic.sensors import SensorSuite
from ftaic.sensors.injection import fault_table, freeze_memory, inject_faults_into
from ftaic.sensors.noise import BLOCK_ROWS
from ftaic.sim.build import schedule


def normal_rows(seed: int, stream: int, rows: int, width: int) -> np.ndarray:
    """The first ``rows`` rows a :class:`~ftaic.sensors.noise.BatchNormalStream` of one trial
    hands out (blocks of BLOCK_ROWS standard normals)."""
    g = trial_generators([seed], stream)[0]
    blocks = -(-rows // BLOCK_ROWS)
    return np.concatenate([g.standard_normal((BLOCK_ROWS, width)) for _ in range(blocks)])[:rows]


def distorted(p: np.ndarray, coefficients: tuple[float, float, float]) -> list[float]:
    """:func:`ftaic.sensors.camera.barrel_distortion` of one 3-D point in Python floats (the
    same operations; NumPy's overhead on three numbers was a tenth of a step):
    p_d = p (1 + K_1 r² + K_2 r⁴ + K_3 r⁶) in the image plane, r² = p_x² + p_y²."""
    x, y, z = p.tolist()
    k1, k2, k3 = coefficients
    r2 = x * x + y * y
    f = 1.0 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    return [x * f, y * f, z]


def seen_from(frame: np.ndarray, p: np.ndarray) -> np.ndarray:
    """:func:`ftaic.sensors.camera.in_camera_frame` of one 3-D point in Python floats (the
    same operations): p_c,i = Σ_j R_c,ji (p_j − t_c,j), R_c = frame[:3], t_c = frame[3]."""
    (r0, r1, r2), (t0, t1, t2) = frame[:3].tolist(), frame[3].tolist()
    d0, d1, d2 = (x - t for x, t in zip(p.tolist(), (t0, t1, t2), strict=True))
    return np.array([d0 * a + d1 * b + d2 * c for a, b, c in zip(r0, r1, r2, strict=True)])


class StepSensors:
    """One trial's sensors: y_k = [q_k, q̇_k, c(p_k)] + σ z_k, then the faults active at k,
    then NaN on the camera between frames (c: the barrel distortion of the end effector's
    position p_k); :meth:`read` equals ``SensorRun.read`` of the same seed."""

    def __init__(self, suite: SensorSuite, seed: int, steps: int) -> None:
        n, m = suite.robot.n, suite.camera_dim
        self.suite, self.n, self.m = suite, n, m
        sigma = np.repeat([suite.sigma_q, suite.sigma_dq, suite.sigma_v], [n, n, m])
        self._noise = sigma * normal_rows(seed, SENSOR_NOISE_STREAM, steps, 2 * n + m)
        noisy_faults = any(f.kind == "noise" for f in suite.faults)
        self._extra = (normal_rows(seed, FAULT_NOISE_STREAM, steps, 2 * n + m) if noisy_faults
                       else np.zeros((steps, 2 * n + m)))  # fmt: skip
        self._table = fault_table(suite.faults, n, m)
        self._held, self._held_set = freeze_memory(self._table)
        k = np.arange(steps)[:, None]
        active = (self._table.k_start <= k) & (k < self._table.k_end)
        self._active: np.ndarray = np.asarray(active.any(axis=1))
        self._clean = np.empty(2 * n + m)
        placed = suite.camera is not None and suite.camera.placed
        self._frame = suite.camera.frame if placed else None  # type: ignore[union-attr]

    def read(self, k: int, q: np.ndarray, dq: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The stacked reading [y_q, y_q̇, y_v] of step k at (q, q̇) with the end effector at p."""
        s, n, clean = self.suite, self.n, self._clean
        clean[:n], clean[n : 2 * n] = q, dq
        if self._frame is not None:  # the end effector in the camera frame
            p = seen_from(self._frame, p)
        clean[2 * n :] = distorted(p, s.camera.distortion) if s.camera else np.nan
        y = clean + self._noise[k]
        if self._active[k]:
            inject_faults_into(self._table, k, s.dt, n, self.m, clean, self._extra[k], y,
                               self._held, self._held_set)  # fmt: skip
        if s.camera is not None and k % s.camera_period != 0:
            y[2 * n :] = np.nan
        return y


@dataclass(frozen=True)
class StepLoopRun:
    """One run of :func:`step_loop`: (K, n) trajectories, the isolations, the wall time."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    u: np.ndarray
    goal: np.ndarray
    #: (step, sensor, channel) of each isolation the stepper reported
    isolations: tuple[tuple[int, str, int | None], ...]
    wall_time_s: float
    #: with ``diagnose_every_step``: the detector's alarm (K,) and the belief μ_q (K, n)
    alarm: np.ndarray | None = None
    mu_q: np.ndarray | None = None
    #: with ``diagnose_every_step``: whether the disturbance rule reports a disturbance (K,)
    disturbance: np.ndarray | None = None
    #: in a scene with obstacles: the size of their contact force on the arm (K,) (N)
    contact_force: np.ndarray | None = None


def servo_for(s: Scenario, plant: MujocoPlant, robot: Robot) -> EncoderGravity | None:
    """The servo's gravity compensation from the encoders (None without it), after checking
    the plant has the gravity it compensates."""
    servo = encoder_gravity(s.robot, robot, np.asarray(s.robot.q0, dtype=float)[None])
    if servo is not None and not np.any(plant.model.opt.gravity):
        raise ConfigError("plant: robot.gravity_compensation_from = 'encoders' needs a plant with "
                          "gravity: build it with ftaic.plants.plant_for(s, robot)")  # fmt: skip
    return servo


def step_loop(s: Scenario, ctrl: UAICStepper, plant: MujocoPlant, seed: int | None = None,
              diagnose_every_step: bool = False) -> StepLoopRun:  # fmt: skip
    """Run scenario ``s`` (its targets, faults, disturbances, sensors; seed: its own) with the
    controller ``ctrl`` on ``plant``, one step at a time; returns the record.
    ``diagnose_every_step`` also records each step's alarm and belief (slower: the
    diagnosis is built at every step)."""
    robot = robot_from_section(s.robot)
    suite, goals, blocked = schedule(s, robot)
    servo = servo_for(s, plant, robot)
    K, n, delay = s.n_steps, suite.robot.n, s.simulation.control_delay_steps
    sensors = StepSensors(suite, s.simulation.seed if seed is None else seed, K)
    q, dq = np.asarray(s.robot.q0, dtype=float), np.asarray(s.robot.dq0, dtype=float)
    precision = ctrl.precision.copy()  # recovery zeroes channels: restored after the run
    ctrl.reset(q, dq)
    out = {name: np.empty((K, n)) for name in ("q", "dq", "u", "mu_q")}
    alarm, disturbance = np.zeros(K, dtype=bool), np.zeros(K, dtype=bool)
    force = np.zeros(K) if s.obstacles else None
    isolations: list[tuple[int, str, int | None]] = []
    seen = 0  # isolations reported
    commands = [np.zeros(n)] * delay  # u_{k-d}, ..., u_{k-1}: the torques still to apply
    start = time.perf_counter()
    try:
        for k in range(K):
            y = sensors.read(k, q, dq, plant.observe(q, dq))
            commands.append(ctrl.step(y, goals[k]))
            u = commands.pop(0)  # u_{k-d}: the torque the plant gets this step
            out["q"][k], out["dq"][k], out["u"][k] = q, dq, u
            if diagnose_every_step:
                diagnosis, out["mu_q"][k] = ctrl.diagnosis, ctrl.mu[:n]
                alarm[k] = diagnosis is not None and diagnosis.alarm
                disturbance[k] = diagnosis is not None and diagnosis.disturbance
            if ctrl.isolation_count > seen:  # the diagnosis only when it says more
                seen, diagnosis = ctrl.isolation_count, ctrl.diagnosis
                if diagnosis is not None and diagnosis.isolated is not None:
                    isolations.append((k, *diagnosis.isolated))
            gravity = servo.torque(y[None, :n])[0] if servo is not None else None
            if blocked[k]:  # held still: the plant does not move
                dq = np.zeros(n)
            else:
                q, dq = plant.advance(u if gravity is None else u + gravity)
            if force is not None:
                force[k] = plant.contact_force()
        wall = time.perf_counter() - start
    finally:
        ctrl.precision = precision
    t = np.arange(K) * s.simulation.dt
    kept = {"alarm": alarm, "mu_q": out["mu_q"], "disturbance": disturbance}
    return StepLoopRun(t, out["q"], out["dq"], out["u"], goals, tuple(isolations), wall,
                       contact_force=force, **(kept if diagnose_every_step else {}))  # fmt: skip
