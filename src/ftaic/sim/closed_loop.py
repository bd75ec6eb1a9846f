"""The closed loop of SPEC §13: sensors → controller (+ FDI) → plant, one step at a time.

Trials run as a batch (leading trial axis), each with its own seed, so trial i of a batch
equals the same seed run alone, bit for bit.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from ftaic.diagnosis.fdi import TEST_NAMES, apply_recovery
from ftaic.diagnosis.isolation import NONE
from ftaic.diagnosis.streaming import STREAM_SWEEP, split_step, summary_from_steps, test_levels
from ftaic.robots.integrators import get_integrator
from ftaic.scenario import Scenario
from ftaic.sim.build import RunSetup, build_run
from ftaic.sim.result import SimulationResult

Seed = int | np.random.SeedSequence
TRAJECTORY = ("q", "dq", "mu_q", "mu_dq", "u", "F", "residual", "y_q", "y_dq", "y_v")


def run_batch(
    setup: RunSetup,
    seeds: Sequence[Seed],
    progress: Callable[[int, int], None] | None = None,
    fdi_mode: str = "on",
    record: Sequence[str] | None = None,
) -> SimulationResult:
    """Run B = len(seeds) trials of one set-up together; returns a batch result (B, K, ·).

    ``fdi_mode``: ``"on"`` tests, isolates and recovers; ``"test"`` tests only (no isolation,
    no recovery: the healthy statistic's own distribution); ``"monitor"`` runs the isolation
    estimators and records their residuals only (calibration); ``"off"`` skips the FDI.
    ``record`` limits the trajectories kept (default: all) to save memory in campaigns.
    """
    s = setup.scenario
    robot, ctrl, dt = setup.robot, setup.controller, s.simulation.dt
    fdi = setup.fdi if fdi_mode != "off" else None
    integrate = get_integrator(s.simulation.integrator)
    delay = s.simulation.control_delay_steps
    B, K, n, m = len(seeds), setup.n_steps, robot.n, robot.task_dim
    D = 2 * n + m
    q = np.tile(np.asarray(s.robot.q0, dtype=float), (B, 1))
    dq = np.tile(np.asarray(s.robot.dq0, dtype=float), (B, 1))
    precision = type(setup.precision)(
        *(np.tile(getattr(setup.precision, f), (B, 1)) for f in ("yq", "ydq", "yv"))
    )
    state: Any = ctrl.initial_state(q, dq, precision)
    fdi_state = fdi.start(q, dq) if fdi is not None else None
    sensors = setup.sensors.start(seeds)
    commands = np.zeros((delay + 1, B, n))  # commands[j] = u_{k-j} after this step's push
    keep = set(TRAJECTORY if record is None else record)
    shapes = {
        "q": n,
        "dq": n,
        "mu_q": n,
        "mu_dq": n,
        "u": n,
        "F": 0,
        "residual": D,
        "y_q": n,
        "y_dq": n,
        "y_v": m,
    }
    rec: dict[str, Any] = {
        name: np.empty((B, K, w) if w else (B, K)) for name, w in shapes.items() if name in keep
    }
    fdi_rec: dict[str, Any] = {}
    events: list[list[tuple[int, int, int]]] = [[] for _ in range(B)]
    if fdi is not None:
        if fdi_mode == "monitor":
            fdi_rec["residual_p"] = np.empty((B, K, 2 * n))
            if fdi.est_v is not None:
                fdi_rec["residual_v"] = np.empty((B, K, m))
            fdi_rec["residual_c"] = np.empty((B, K, len(fdi.channels["controller"])))
        else:
            for name in list(fdi.tests) or ["controller"]:
                fdi_rec[f"d2_{name}"] = np.full((B, K), np.nan)
                fdi_rec[f"threshold_{name}"] = np.full((B, K), np.nan)
                fdi_rec[f"norm_{name}"] = np.full((B, K), np.nan)
                fdi_rec[f"alarm_{name}"] = np.zeros((B, K), dtype=bool)
            fdi_rec["alarm"] = np.zeros((B, K), dtype=bool)
    u_applied_prev = np.zeros((B, n))
    start = time.perf_counter()
    every = max(1, K // 100)
    goals = setup.goals
    for k in range(K):
        reading = sensors.read(k, q, dq)  # 1. sensors read x_k
        innov = ctrl.prepare(state, reading)  # 2. prediction and residual r_k
        if fdi is not None:  # 3.–4. test, isolate, recover before the update
            assert fdi_state is not None
            fdi_state, out = fdi.step(
                k, fdi_state, reading, innov.residual, u_applied_prev, fdi_mode
            )
            if fdi_mode == "monitor":
                ch = fdi.channels
                fdi_rec["residual_p"][:, k] = out.residuals["proprioceptive"][
                    :, ch["proprioceptive"]
                ]
                if "residual_v" in fdi_rec:
                    fdi_rec["residual_v"][:, k] = out.residuals["visual"][:, ch["visual"]]
                fdi_rec["residual_c"][:, k] = innov.residual[:, list(fdi.channels["controller"])]
            else:
                for name, o in out.outcomes.items():
                    fdi_rec[f"d2_{name}"][:, k] = o.d2
                    fdi_rec[f"threshold_{name}"][:, k] = o.threshold
                    fdi_rec[f"norm_{name}"][:, k] = o.normalized
                    fdi_rec[f"alarm_{name}"][:, k] = o.alarm
                fdi_rec["alarm"][:, k] = out.alarm
                if fdi_mode == "on" and np.any(out.sensor != NONE):
                    for b in np.flatnonzero(out.sensor != NONE):
                        events[b].append((k, int(out.sensor[b]), int(out.channel[b])))
                    state = replace(
                        state,
                        precision=apply_recovery(
                            state.precision, out.sensor, out.channel, fdi.settings.recovery
                        ),
                    )
        state, u_k, diag = ctrl.step(state, reading, goals[k], prepared=innov)  # 5.
        commands = np.roll(commands, 1, axis=0)
        commands[0] = u_k
        u_applied = commands[delay]  # u_{k-delay}; zero before the first command
        mu_x = state.mu_x
        values = {
            "q": q,
            "dq": dq,
            "mu_q": mu_x[:, :n],
            "mu_dq": mu_x[:, n:],
            "u": u_applied,
            "F": diag.F,
            "residual": diag.residual,
            "y_q": reading.y_q,
            "y_dq": reading.y_dq,
            "y_v": reading.y_v,
        }
        for name, arr in rec.items():  # 7. the step's record
            arr[:, k] = values[name]
        if setup.blocked[k]:  # 6. the `block` disturbance holds the arm still
            dq = np.zeros_like(dq)
        else:
            q, dq = integrate(robot, q, dq, u_applied, dt)
        u_applied_prev = u_applied
        if progress is not None and (k % every == 0 or k == K - 1):
            progress(k + 1, K)
    wall = time.perf_counter() - start
    empty = np.empty((B, 0, n))
    arrays = {name: rec.get(name, empty) for name in TRAJECTORY}
    extra: dict[str, Any] = dict(fdi_rec)
    if fdi is not None and fdi_mode in ("test", "on"):
        extra["fdi_stream"] = summary_from_steps(
            extra, test_levels(fdi), split_step(setup), np.asarray(STREAM_SWEEP)
        )
    if fdi is not None and fdi_mode == "on":
        extra["events"] = np.array([None] * B, dtype=object)
        for i, trial_events in enumerate(events):
            extra["events"][i] = trial_events
        extra["event_count"] = np.array([len(e) for e in events], dtype=np.int64)
    return SimulationResult(
        t=np.arange(K, dtype=float) * dt,
        goal=np.broadcast_to(setup.goals, (B, K, n)).copy(),
        seeds=tuple(_seed_id(x) for x in seeds),
        scenario_name=s.name,
        controller=ctrl.kind,
        wall_time_s=wall,
        extra=extra,
        **arrays,
    )


def _seed_id(seed: Seed) -> int:
    if isinstance(seed, np.random.SeedSequence):
        return int(seed.entropy) if isinstance(seed.entropy, int) else -1  # type: ignore[arg-type]
    return int(seed)


def run(
    setup: RunSetup,
    seeds: Sequence[Seed],
    progress: Callable[[int, int], None] | None = None,
    fdi_mode: str = "on",
    record: Sequence[str] | None = None,
    reference: bool = False,
    workers: int | None = None,
) -> SimulationResult:
    """Run a batch on the compiled fast path (default) or on the NumPy reference.

    The two give the same trajectories to ~1e-12 and the same alarms, isolations and
    recoveries (``tests/test_fast_path.py``); the fast path runs ``workers`` threads.
    """
    if not reference:
        from ftaic.fast.driver import run_batch_fast, supported

        if supported(setup) is None:
            return run_batch_fast(setup, seeds, progress, fdi_mode, record, workers)
    return run_batch(setup, seeds, progress, fdi_mode, record)


def simulate(
    scenario: Scenario,
    seed: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    calibration=None,
    reference: bool = False,
) -> SimulationResult:
    """Run one scenario once (its own seed, or ``seed``); returns a single-run result.

    With ``[fdi] enabled`` the detector needs ``calibration`` (see :mod:`ftaic.diagnosis.
    calibration`, which computes and caches one when it is not given). ``reference=True``
    runs the readable NumPy path instead of the compiled one.
    """
    setup = prepared_setup(scenario, calibration, reference)
    seed = scenario.simulation.seed if seed is None else seed
    return run(setup, [seed], progress, reference=reference, workers=1).trial(0)


def simulate_batch(
    scenario: Scenario,
    seeds: Sequence[Seed],
    progress: Callable[[int, int], None] | None = None,
    calibration=None,
    reference: bool = False,
) -> SimulationResult:
    """Run one scenario for several seeds as one batch."""
    setup = prepared_setup(scenario, calibration, reference)
    return run(setup, seeds, progress, reference=reference)


def prepared_setup(scenario: Scenario, calibration=None, reference: bool = False) -> RunSetup:
    """Build the run; when the FDI is on, attach the given or the cached calibration."""
    setup = build_run(scenario)
    if setup.fdi is not None and setup.fdi.needs_calibration:
        if calibration is None:
            from ftaic.diagnosis.calibration import calibration_for

            calibration = calibration_for(scenario, reference=reference)
        setup = setup.with_calibration(calibration)
    return setup


__all__ = ["TEST_NAMES", "prepared_setup", "run", "run_batch", "simulate", "simulate_batch"]
