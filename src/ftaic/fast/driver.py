"""Run a :class:`~ftaic.sim.build.RunSetup` on the compiled loop: pack, allocate, feed noise
segment by segment on threads, unpack into a :class:`~ftaic.sim.result.SimulationResult`.

:func:`run_batch_fast` takes the arguments of :func:`ftaic.sim.reference_loop.run_batch`
and returns the same result (``tests/test_fast_path.py`` holds them equal).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from typing import Any

import numpy as np

from ftaic.diagnosis.decision import new_counters
from ftaic.diagnosis.disturbance import (
    channel_count,
    logged_disturbances,
    new_disturbance_log,
    new_disturbance_state,
)
from ftaic.diagnosis.dropout import (
    MAX_DROPOUTS,
    logged_dropouts,
    new_dropout_log,
    new_dropout_state,
)
from ftaic.diagnosis.sequential import new_cusums
from ftaic.diagnosis.streaming import STREAM_SWEEP, StreamSummary, empty_summary, split_step
from ftaic.errors import ConfigError, NotCalibratedError, NumericalError
from ftaic.fast.layouts import (
    ControllerState,
    DetectorOutputs,
    DetectorState,
    LoopModel,
    PlantState,
    TrajectoryOutputs,
    TrialOutputs,
    TrialState,
)
from ftaic.fast.pack import pack_model, pack_plant_robot, pack_robot
from ftaic.seeds import FAULT_NOISE_STREAM, SENSOR_NOISE_STREAM, Seed, child_seed, seed_id
from ftaic.sensors.injection import freeze_memory
from ftaic.sensors.noise import BLOCK_ROWS
from ftaic.sim.build import RunSetup
from ftaic.sim.result import DetectorRecord, MonitorRecord, SimulationResult, TestRecord
from ftaic.vocabulary import TESTS

CHUNK = 64  # trials per kernel call: bounds one segment's noise (CHUNK × SEGMENT × D)
SEGMENT = 8 * BLOCK_ROWS  # steps per kernel call: noise is drawn a segment at a time
MAX_EVENTS = 4096  # isolation events kept per run (the count is exact)
TRAJ = ("q", "dq", "mu_q", "mu_dq", "u", "y_q", "y_dq", "y_v")
RECORDED = (*TRAJ, "F", "residual")


def supported(setup: RunSetup) -> str | None:
    """None if the fast path runs this set-up, else the reason it does not."""
    if setup.fdi is not None and getattr(setup.fdi, "recovery", None) == "learned":
        return "fdi.recovery = 'learned' runs on the reference path (docs/fdi.md#precision-learning)"
    try:
        pack_robot(setup.robot)
    except ValueError as exc:
        return str(exc)
    return None


def _blocks(g: np.random.Generator, rows: int, D: int) -> np.ndarray:
    """The next ``rows`` rows the reference's BatchNormalStream hands out for one trial
    (blocks of BLOCK_ROWS; ``rows`` is a multiple of it except at the run's end)."""
    blocks = -(-rows // BLOCK_ROWS)
    return np.concatenate([g.standard_normal((BLOCK_ROWS, D)) for _ in range(blocks)])[:rows]


def initial_state(setup: RunSetup, model: LoopModel, B: int) -> TrialState:
    """The batch's state at k = 0 (a :class:`TrialState` of (B, ...) arrays)."""
    s, n, m = setup.scenario, setup.robot.n, setup.robot.task_dim
    q0, dq0 = np.asarray(s.robot.q0, dtype=float), np.asarray(s.robot.dq0, dtype=float)
    x0 = np.concatenate([q0, dq0])
    mu0 = np.concatenate([q0, np.zeros(n)]) if setup.controller.kind == "aic" else x0
    held, held_set = freeze_memory(model.faults)
    ukf_x, ukf_P = np.zeros(2 * n), np.zeros((2 * n, 2 * n))
    if setup.controller.kind == "ukf":
        ukf_x, ukf_P = setup.controller.initial_belief(q0, dq0)

    def rows(v: np.ndarray) -> np.ndarray:
        return np.broadcast_to(v, (B, *np.shape(v))).copy()  # a writable copy per trial

    zn, delay = np.zeros(n), s.simulation.control_delay_steps
    servo = np.zeros((1, held.shape[1]))  # the servo's ŷ_q after the freezes' rows: q_0
    servo[0, :n] = q0
    plant = PlantState(rows(q0), rows(dq0), rows(np.vstack([held, servo])), rows(held_set))
    controller = ControllerState(
        rows(mu0), rows(zn), rows(zn), rows(zn), rows(setup.precision.values),
        rows(np.zeros((delay + 1, n))), rows(zn), rows(ukf_x), rows(ukf_P),
    )  # fmt: skip
    detector = DetectorState(
        rows(x0), rows(x0), rows(model.fdi.prec_p), rows(model.fdi.prec_v),
        rows(np.zeros(2 * n + m, dtype=np.bool_)), new_counters(B),
        *new_dropout_state(B, 2 * n + m), *new_cusums(B, model.fdi.drifts.size, 2 * n + m),
        new_disturbance_state(np.tile(q0, (B, 1)), np.tile(dq0, (B, 1)), m,
                              model.fdi.disturbance.window, model.fdi.drifts.size),
    )  # fmt: skip
    return TrialState(plant, controller, detector)


def batch_outputs(
    setup: RunSetup, B: int, keep: set[str], fdi_steps: bool, fdi_mode: str, sweep_size: int
) -> TrialOutputs:
    """The batch's result arrays; a quantity not kept gets a step axis of length 1."""
    K, n, m = setup.n_steps, setup.robot.n, setup.robot.task_dim
    D = 2 * n + m
    Kt = K if keep & set(TRAJ) else 1
    Kd = K if fdi_steps else 1
    Km = K if fdi_mode == "monitor" else 1
    dist = getattr(setup.fdi, "rule", None) is not None and setup.fdi.rule.model.enabled
    E = min(K, MAX_EVENTS) if fdi_mode == "on" else 1
    traj = {name: np.empty((B, Kt, m if name == "y_v" else n)) for name in TRAJ}
    trajectory = TrajectoryOutputs(
        **traj,
        F=np.empty((B, K if "F" in keep else 1)),
        residual=np.empty((B, K if "residual" in keep else 1, D)),
    )
    stat = {name: np.full((B, 3, Kd), np.nan) for name in ("d2", "threshold", "normalized")}
    events = {
        name: np.zeros((B, E), dtype=np.int64) for name in ("step", "sensor", "channel", "test")
    }
    detector = DetectorOutputs(
        **stat,
        test_alarm=np.zeros((B, 3, Kd), dtype=np.bool_),
        alarm=np.zeros((B, Kd), dtype=np.bool_),
        monitor_c=np.full((B, Km, D), np.nan),
        monitor_p=np.full((B, Km, 2 * n), np.nan),
        monitor_v=np.full((B, Km, m), np.nan),
        event_step=events["step"],
        event_sensor=events["sensor"],
        event_channel=events["channel"],
        event_test=events["test"],
        summary=empty_summary(B, sweep_size),
        dropouts=new_dropout_log(B, MAX_DROPOUTS if fdi_mode == "on" else 1),
        monitor_d=np.full((B, Km if dist else 1, channel_count(n, m)), np.nan),
        disturbances=new_disturbance_log(B),
    )
    return TrialOutputs(trajectory, detector)


def _rows(batch, sl: slice):  # noqa: ANN001, ANN202 - a layout of (B, ...) arrays
    """The same (nested) layout over the trials of ``sl`` (views)."""
    return type(batch)(*(_rows(a, sl) if isinstance(a, tuple) else a[sl] for a in batch))


def _check_runnable(setup: RunSetup, fdi_mode: str) -> str:
    """The FDI mode the run takes; a ConfigError or NotCalibratedError if it cannot run."""
    reason = supported(setup)
    if reason is not None:
        raise ConfigError(f"fast path: {reason}; run with --reference")
    if setup.fdi is None:
        return "off"
    if setup.controller.kind == "ukf" and fdi_mode == "monitor":
        raise ConfigError("the UKF baseline has no monitor mode (its test needs no calibration)")
    fdi = setup.fdi
    if fdi_mode in ("test", "on") and getattr(fdi, "needs_calibration", False) and not fdi.tests:
        raise NotCalibratedError(
            "the detector has no healthy moments: run `ftaic calibrate` or pass a calibration"
        )
    return fdi_mode


def _run_chunks(model, plant_robot, state, out, seeds, progress, threads, has_fault_noise) -> None:  # noqa: ANN001
    """The kernel over chunks of trials (threads share the outputs) and segments of steps."""
    from ftaic.fast.loop import run_batch_kernel

    K, D = model.config.n_steps, 2 * model.config.n + model.config.m
    B = len(seeds)

    def chunk(sl: slice) -> None:
        gens = [np.random.default_rng(child_seed(sd, SENSOR_NOISE_STREAM)) for sd in seeds[sl]]
        fgens = [np.random.default_rng(child_seed(sd, FAULT_NOISE_STREAM)) for sd in seeds[sl]]
        st, ou = _rows(state, sl), _rows(out, sl)
        for k0 in range(0, K, SEGMENT):
            k1 = min(k0 + SEGMENT, K)
            z = np.stack([_blocks(g, k1 - k0, D) for g in gens])
            if has_fault_noise:
                extra = np.stack([_blocks(g, k1 - k0, D) for g in fgens])
            else:
                extra = np.zeros((z.shape[0], 1, D))
            try:
                run_batch_kernel(model, plant_robot, st, ou, k0, k1, z, extra)
            except FloatingPointError as exc:
                raise NumericalError(str(exc)) from exc

    size = max(1, min(CHUNK, -(-B // threads)))
    slices = [slice(i, min(i + size, B)) for i in range(0, B, size)]
    done = 0
    if threads == 1:
        results: Any = map(chunk, slices)
    else:  # the kernel releases the GIL: threads use every core
        pool = ThreadPoolExecutor(max_workers=threads)
        results = pool.map(chunk, slices)
    try:
        for sl, _ in zip(slices, results, strict=True):
            done += sl.stop - sl.start
            if progress is not None:
                progress(done, B)
    finally:
        if threads > 1:
            pool.shutdown()


def _detector_record(setup, out, state, fdi_mode, fdi_steps, split, sweep) -> DetectorRecord:  # noqa: ANN001
    """The typed record of the tests, alarms, summary, events and the sequential test's
    maxima (``out`` the batch's DetectorOutputs, ``state`` its DetectorState)."""
    fdi, B, counters = setup.fdi, out.alarm.shape[0], state.counters
    names = (
        ["controller"] if setup.controller.kind == "ukf" else (list(fdi.tests) or ["controller"])
    )
    tests: dict[str, TestRecord] = {}
    if fdi_steps:
        for name in names:
            t = TESTS.index(name)
            tests[name] = TestRecord(out.d2[:, t].copy(), out.threshold[:, t].copy(),
                                     out.normalized[:, t].copy(), out.test_alarm[:, t].copy())  # fmt: skip
    events, count, event_tests = None, None, None
    if fdi_mode == "on":
        count = counters["events"].astype(np.int64).copy()
        events, event_tests = [], []
        for b in range(B):
            kept = min(int(count[b]), out.event_step.shape[1])
            events.append([(int(out.event_step[b, e]), int(out.event_sensor[b, e]),
                            int(out.event_channel[b, e])) for e in range(kept)])  # fmt: skip
            event_tests.append([int(t) for t in out.event_test[b, :kept]])
    summary = StreamSummary(out.summary, split, sweep, tuple(names))
    alarm = out.alarm if fdi_steps else None
    dropouts, dropout_count = None, None
    if fdi_mode == "on" and setup.controller.kind != "ukf":
        dropout_count = counters["dropouts"].astype(np.int64).copy()
        dropouts = logged_dropouts(out.dropouts, dropout_count)
    sequential_max = state.cusum_max.copy() if getattr(fdi, "sequential", False) else None
    record = DetectorRecord(tests, alarm, summary, events, count, event_tests, dropouts,
                            dropout_count, sequential_max)  # fmt: skip
    if getattr(fdi, "rule", None) is None or not fdi.rule.model.enabled:
        return record
    dist_count = counters["disturbances"].astype(np.int64).copy()
    return replace(record, disturbances=logged_disturbances(out.disturbances, dist_count),
                   disturbance_count=dist_count, disturbance_max=state.disturbance.maxima.copy(),
                   disturbance_group_max=state.disturbance.group_max.copy())  # fmt: skip


def _monitor_record(setup, out) -> MonitorRecord:  # noqa: ANN001
    n = setup.robot.n
    nc = len(setup.fdi.channels["controller"])
    visual = out.monitor_v.copy() if setup.fdi.est_v is not None else None
    dist = out.monitor_d.copy() if setup.fdi.rule.model.enabled else None
    return MonitorRecord(
        out.monitor_c[:, :, :nc].copy(), out.monitor_p[:, :, : 2 * n].copy(), visual, dist
    )


def run_batch_fast(
    setup: RunSetup,
    seeds: Sequence[Seed],
    progress: Callable[[int, int], None] | None = None,
    fdi_mode: str = "on",
    record: Sequence[str] | None = None,
    workers: int | None = None,
    fdi_steps: bool = True,
    sweep: Sequence[float] = STREAM_SWEEP,
) -> SimulationResult:
    """The compiled twin of :func:`ftaic.sim.reference_loop.run_batch`; ``workers`` threads
    (default: the machine's cores) run chunks of trials in parallel.

    With ``record=()`` and ``fdi_steps=False`` nothing per step is kept: the detector's
    summary (``result.detector.summary``) is streamed and memory stays flat in run length
    (noise is drawn segment by segment). A UKF set-up (:meth:`RunSetup.with_ukf`) runs the
    Kalman-filter baseline: its NIS test is the detector's "controller" test."""
    workers = (os.cpu_count() or 1) if workers is None else workers
    fdi_mode = _check_runnable(setup, fdi_mode)
    K, n, B = setup.n_steps, setup.robot.n, len(seeds)
    split, sweep_arr = split_step(setup), np.asarray(sweep, dtype=float)
    model = pack_model(setup, fdi_mode, split, sweep_arr)
    keep = set(RECORDED if record is None else record)
    out = batch_outputs(setup, B, keep, fdi_steps, fdi_mode, sweep_arr.size)
    state = initial_state(setup, model, B)
    has_fault_noise = any(f.kind == "noise" for f in setup.sensors.faults)
    start = time.perf_counter()
    _run_chunks(model, pack_plant_robot(setup), state, out, seeds, progress,
                max(1, min(workers, B)), has_fault_noise)  # fmt: skip
    wall = time.perf_counter() - start
    empty = np.empty((B, 0, n))
    traj = out.trajectory
    arrays = {name: (getattr(traj, name).copy() if name in keep else empty) for name in RECORDED}
    detector = monitor = None
    if fdi_mode == "monitor":
        monitor = _monitor_record(setup, out.detector)
    elif fdi_mode != "off":
        detector = _detector_record(setup, out.detector, state.detector, fdi_mode,
                                    fdi_steps, split, sweep_arr)  # fmt: skip
    goal = np.broadcast_to(setup.goals, (B, K, n))
    return SimulationResult(
        t=np.arange(K, dtype=float) * setup.scenario.simulation.dt,
        # without trajectories nothing per step and trial is kept: one shared, read-only view
        goal=goal if not keep & set(TRAJ) else goal.copy(),
        seeds=tuple(seed_id(x) for x in seeds),
        scenario_name=setup.scenario.name,
        controller=setup.controller.kind,
        wall_time_s=wall,
        detector=detector,
        monitor=monitor,
        **arrays,
    )


def warm_up(setup: RunSetup) -> None:
    """Compile the kernels (or load them from numba's cache) on a two-step run."""
    short = replace(setup, n_steps=2, goals=setup.goals[:2], blocked=setup.blocked[:2])
    run_batch_fast(short, [0], fdi_mode="off", workers=1)
