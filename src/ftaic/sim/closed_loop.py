"""The closed loop of SPEC §13: sensors → controller → plant, one step at a time.

Trials run as a batch (leading trial axis), each with its own seed, so trial i of a batch
equals the same seed run alone, bit for bit.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ftaic.robots.integrators import get_integrator
from ftaic.scenario import Scenario
from ftaic.sim.build import RunSetup, build_run
from ftaic.sim.result import SimulationResult


def run_batch(
    setup: RunSetup,
    seeds: Sequence[int],
    progress: Callable[[int, int], None] | None = None,
) -> SimulationResult:
    """Run B = len(seeds) trials of one set-up together; returns a batch result (B, K, ·)."""
    s = setup.scenario
    robot, ctrl, dt = setup.robot, setup.controller, s.simulation.dt
    integrate = get_integrator(s.simulation.integrator)
    delay = s.simulation.control_delay_steps
    B, K, n, m = len(seeds), setup.n_steps, robot.n, robot.task_dim
    q = np.tile(np.asarray(s.robot.q0, dtype=float), (B, 1))
    dq = np.tile(np.asarray(s.robot.dq0, dtype=float), (B, 1))
    precision = type(setup.precision)(
        *(np.tile(getattr(setup.precision, f), (B, 1)) for f in ("yq", "ydq", "yv"))
    )
    state: Any = ctrl.initial_state(q, dq, precision)
    sensors = setup.sensors.start(seeds)
    commands = np.zeros((delay + 1, B, n))  # commands[j] = u_{k-j} after this step's push
    rec: dict[str, Any] = {
        "q": np.empty((B, K, n)),
        "dq": np.empty((B, K, n)),
        "mu_q": np.empty((B, K, n)),
        "mu_dq": np.empty((B, K, n)),
        "u": np.empty((B, K, n)),
        "F": np.empty((B, K)),
        "residual": np.empty((B, K, 2 * n + m)),
        "y_q": np.empty((B, K, n)),
        "y_dq": np.empty((B, K, n)),
        "y_v": np.empty((B, K, m)),
    }
    start = time.perf_counter()
    every = max(1, K // 100)
    for k in range(K):
        reading = sensors.read(k, q, dq)  # 1. sensors read x_k
        goal = setup.goals[k]
        state, u_k, diag = ctrl.step(state, reading, goal)  # 2.–5. estimate and act
        commands = np.roll(commands, 1, axis=0)
        commands[0] = u_k
        u_applied = commands[delay]  # u_{k-delay}; zero before the first command
        mu_x = state.mu_x
        rec["q"][:, k], rec["dq"][:, k] = q, dq
        rec["mu_q"][:, k], rec["mu_dq"][:, k] = mu_x[:, :n], mu_x[:, n:]
        rec["u"][:, k], rec["F"][:, k], rec["residual"][:, k] = u_applied, diag.F, diag.residual
        rec["y_q"][:, k], rec["y_dq"][:, k], rec["y_v"][:, k] = (
            reading.y_q,
            reading.y_dq,
            reading.y_v,
        )
        if setup.blocked[k]:  # 6. the `block` disturbance holds the arm still
            dq = np.zeros_like(dq)
        else:
            q, dq = integrate(robot, q, dq, u_applied, dt)
        if progress is not None and (k % every == 0 or k == K - 1):
            progress(k + 1, K)
    wall = time.perf_counter() - start
    return SimulationResult(
        t=np.arange(K, dtype=float) * dt,
        goal=np.broadcast_to(setup.goals, (B, K, n)).copy(),
        seeds=tuple(int(x) for x in seeds),
        scenario_name=s.name,
        controller=ctrl.kind,
        wall_time_s=wall,
        **rec,
    )


def simulate(
    scenario: Scenario,
    seed: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> SimulationResult:
    """Run one scenario once (its own seed, or ``seed``); returns a single-run result."""
    setup = build_run(scenario)
    seed = scenario.simulation.seed if seed is None else seed
    return run_batch(setup, [seed], progress).trial(0)


def simulate_batch(
    scenario: Scenario,
    seeds: Sequence[int],
    progress: Callable[[int, int], None] | None = None,
) -> SimulationResult:
    """Run one scenario for several seeds as one vectorised batch."""
    return run_batch(build_run(scenario), seeds, progress)
