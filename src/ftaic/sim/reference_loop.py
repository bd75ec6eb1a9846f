"""The readable NumPy closed loop, the oracle of the compiled one (:mod:`ftaic.fast.loop`):
sensors → controlling estimator (u-AIC, AIC or the UKF baseline) + detector → plant, one step
at a time, in the order of docs/conventions.md#one-step-of-the-closed-loop.

Trials run as a batch (leading trial axis), each with its own seed, so trial i of a batch
equals the same seed run alone, bit for bit. Every estimator offers ``initial_state``,
``prepare`` (prediction and innovation), ``step`` (update and action) and ``recover``; every
detector ``start`` and ``step``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from ftaic.diagnosis.decision import CONTROLLER
from ftaic.diagnosis.disturbance import logged_disturbances
from ftaic.diagnosis.dropout import logged_dropouts
from ftaic.diagnosis.fdi import FDIState
from ftaic.diagnosis.isolation import NONE
from ftaic.diagnosis.precision_learning import PrecisionLearner, learning_sources
from ftaic.diagnosis.streaming import STREAM_SWEEP, split_step, summary_from_steps
from ftaic.errors import ConfigError
from ftaic.inference.precision import SensoryPrecision
from ftaic.plants import plant_for
from ftaic.plants.gravity import encoder_gravity
from ftaic.robots.base import Array
from ftaic.seeds import Seed, seed_id
from ftaic.sim.build import RunSetup
from ftaic.sim.result import TRAJECTORY, DetectorRecord, MonitorRecord, SimulationResult, TestRecord
from ftaic.vocabulary import TESTS

__all__ = ["TRAJECTORY", "run_batch"]


class _Recorder:
    """The per-step arrays of a run and the typed result they make."""

    def __init__(self, setup: RunSetup, B: int, keep: set[str], fdi_mode: str) -> None:
        K, n, m = setup.n_steps, setup.robot.n, setup.robot.task_dim
        widths = {"F": 0, "residual": 2 * n + m, "y_v": m}
        self.setup, self.fdi_mode, self.B = setup, fdi_mode, B
        self.rec = {
            name: np.empty((B, K, widths.get(name, n)) if widths.get(name, n) else (B, K))
            for name in TRAJECTORY
            if name in keep
        }
        self.stat = {name: np.full((B, 3, K), np.nan) for name in ("d2", "threshold", "normalized")}
        self.test_alarm = np.zeros((B, 3, K), dtype=bool)
        self.alarm = np.zeros((B, K), dtype=bool)
        self.monitor: dict[str, np.ndarray] = {}
        self.events: list[list[tuple[int, int, int]]] = [[] for _ in range(B)]
        self.event_tests: list[list[int]] = [[] for _ in range(B)]

    def step(self, k: int, values: dict[str, Any]) -> None:
        for name, arr in self.rec.items():
            arr[:, k] = values[name]

    def detector(self, k: int, out, innov_residual) -> None:  # noqa: ANN001 - an FDIStep
        fdi = self.setup.fdi
        if self.fdi_mode == "monitor":
            ch = fdi.channels
            self._keep("controller", k, innov_residual[:, list(ch["controller"])])
            self._keep(
                "proprioceptive", k, out.residuals["proprioceptive"][:, ch["proprioceptive"]]
            )
            if "visual" in out.residuals:
                self._keep("visual", k, out.residuals["visual"][:, ch["visual"]])
            if out.disturbance_residual is not None:
                self._keep("disturbance", k, out.disturbance_residual)
            return
        for name, o in out.outcomes.items():
            t = TESTS.index(name)
            self.stat["d2"][:, t, k], self.stat["threshold"][:, t, k] = o.d2, o.threshold
            self.stat["normalized"][:, t, k], self.test_alarm[:, t, k] = o.normalized, o.alarm
        self.alarm[:, k] = out.alarm
        if self.fdi_mode == "on":
            for b in np.flatnonzero(out.sensor != NONE):
                self.events[b].append((k, int(out.sensor[b]), int(out.channel[b])))
                self.event_tests[b].append(CONTROLLER if out.test is None else int(out.test[b]))

    def _keep(self, name: str, k: int, values: np.ndarray) -> None:
        if name not in self.monitor:
            K = self.setup.n_steps
            self.monitor[name] = np.empty((self.B, K, values.shape[1]))
        self.monitor[name][:, k] = values

    def detector_record(self, sweep: np.ndarray, fdi_steps: bool) -> DetectorRecord:
        fdi = self.setup.fdi
        names = list(fdi.tests) or ["controller"]
        tests = {
            name: TestRecord(
                d2=self.stat["d2"][:, TESTS.index(name)],
                threshold=self.stat["threshold"][:, TESTS.index(name)],
                normalized=self.stat["normalized"][:, TESTS.index(name)],
                alarm=self.test_alarm[:, TESTS.index(name)],
            )
            for name in names
        }
        levels, active = np.ones(3), np.zeros(3, dtype=bool)
        for name in names:
            t = TESTS.index(name)
            active[t] = True
            levels[t] = fdi.tests[name].level if name in fdi.tests else 1.0
        summary = summary_from_steps(
            self.stat["normalized"], self.test_alarm, self.alarm, levels, active,
            split_step(self.setup), sweep, tuple(names),
        )  # fmt: skip
        alarm = self.alarm if fdi_steps else None
        tests = tests if fdi_steps else {}
        if self.fdi_mode != "on":
            return DetectorRecord(tests, alarm, summary)
        count = np.array([len(e) for e in self.events], dtype=np.int64)
        return DetectorRecord(tests, alarm, summary, self.events, count, self.event_tests)

    def records(
        self,
        sweep: np.ndarray,
        fdi_steps: bool,
        fdi_state: Any,  # noqa: ANN401
    ) -> tuple[DetectorRecord | None, MonitorRecord | None]:
        """The run's detector record ("test" and "on" modes, with the dropouts in "on") or
        its monitored residuals ("monitor"); neither with the FDI off."""
        if self.fdi_mode == "monitor":
            return None, self.monitor_record()
        if self.fdi_mode == "off":
            return None, None
        detector = self.detector_record(sweep, fdi_steps)
        if isinstance(fdi_state, FDIState) and self.setup.fdi.sequential:
            detector = replace(detector, sequential_max=fdi_state.cusum_max.copy())
        if isinstance(fdi_state, FDIState) and self.setup.fdi.rule.model.enabled:
            detector = _with_disturbances(detector, fdi_state)
        return (_with_dropouts(detector, fdi_state) if self.fdi_mode == "on" else detector), None

    def monitor_record(self) -> MonitorRecord:
        mon = self.monitor
        return MonitorRecord(mon["controller"], mon["proprioceptive"], mon.get("visual"),
                             mon.get("disturbance"))  # fmt: skip


def _with_disturbances(detector: DetectorRecord, fdi_state: FDIState) -> DetectorRecord:
    """The record with the disturbance rule's log and per-run maxima."""
    count = fdi_state.counters["disturbances"].astype(np.int64).copy()
    st = fdi_state.disturbance
    return replace(detector, disturbances=logged_disturbances(fdi_state.disturbance_log, count),
                   disturbance_count=count, disturbance_max=st.maxima.copy(),
                   disturbance_group_max=st.group_max.copy())  # fmt: skip


def _with_dropouts(detector: DetectorRecord, fdi_state: Any) -> DetectorRecord:  # noqa: ANN401
    """The record with the dropout rule's log (FDISystem's; the UKF's NIS test has none)."""
    if not isinstance(fdi_state, FDIState):
        return detector
    count = fdi_state.counters["dropouts"].astype(np.int64).copy()
    return replace(detector, dropouts=logged_dropouts(fdi_state.dropouts, count),
                   dropout_count=count)  # fmt: skip


def _advance_plant(plant: Any, blocked: bool, q: Array, dq: Array, u: Array, dt: float,  # noqa: ANN401
                   forces: Array | None, k: int) -> tuple[Array, Array]:  # fmt: skip
    """Step 6: the plant integrates step k under u, or the `block` disturbance holds the arm
    still; ``forces[:, k]`` gets the obstacles' push in the step (MuJoCo's contacts)."""
    if blocked:
        return q, np.zeros_like(dq)
    q, dq = plant.step(q, dq, u, dt)
    if forces is not None:
        forces[:, k] = plant.last_contact_forces
    return q, dq


def precision_learner(setup: RunSetup, fdi_mode: str, B: int) -> PrecisionLearner | None:
    """The learner of ``recovery = "learned"`` in "on" mode (None otherwise), on F_p's and
    the controller's tests (:func:`~ftaic.diagnosis.precision_learning.learning_sources`)
    and the set-up's nominal precisions."""
    fdi = setup.fdi
    if fdi_mode != "on" or fdi is None or fdi.recovery != "learned":
        return None
    learning = setup.scenario.fdi.learning
    sources = learning_sources(setup.robot.n, setup.robot.task_dim, fdi.camera_enabled)
    return PrecisionLearner(fdi.tests, sources, setup.precision.batched(B).values,
                            setup.scenario.simulation.dt, learning.rate, learning.floor,
                            setup.n_steps)  # fmt: skip


def _recovered(ctrl: Any, state: Any, out: Any, recovery: str,  # noqa: ANN401
               learner: PrecisionLearner | None, k: int) -> Any:  # noqa: ANN401
    """Step 4's recovery: the isolated channel's precision zeroed, or under ``recovery =
    "learned"`` every precision learned from the step's residuals."""
    if learner is None:
        return ctrl.recover(state, out.sensor, out.channel, recovery)
    learned = learner.step(k, out.residuals)
    return replace(state, precision=SensoryPrecision(learned, state.precision.n))


def run_batch(
    setup: RunSetup,
    seeds: Sequence[Seed],
    progress: Callable[[int, int], None] | None = None,
    fdi_mode: str = "on",
    record: Sequence[str] | None = None,
    fdi_steps: bool = True,
    sweep: Sequence[float] = STREAM_SWEEP,
) -> SimulationResult:
    """Run B = len(seeds) trials of one set-up together; returns a batch result (B, K, ·).

    ``fdi_mode``: ``"on"`` tests, isolates and recovers; ``"test"`` tests only (no isolation,
    no recovery: the healthy statistic's own distribution); ``"monitor"`` runs the isolation
    estimators and records their residuals only (calibration); ``"off"`` skips the FDI.
    ``record`` limits the trajectories kept (default: all) to save memory in campaigns;
    ``fdi_steps=False`` keeps only the detector's summary (levels ``sweep``), as the fast
    path does.
    """
    s = setup.scenario
    robot, ctrl, dt = setup.robot, setup.controller, s.simulation.dt
    fdi = setup.fdi if fdi_mode != "off" else None
    fdi_mode = "off" if fdi is None else fdi_mode
    if ctrl.kind == "ukf" and fdi_mode == "monitor":
        raise ConfigError("the UKF baseline has no monitor mode (its test needs no calibration)")
    plant = plant_for(s, robot)  # 6.'s internal model or MuJoCo
    delay = s.simulation.control_delay_steps
    B, K, n = len(seeds), setup.n_steps, robot.n
    q = np.tile(np.asarray(s.robot.q0, dtype=float), (B, 1))
    dq = np.tile(np.asarray(s.robot.dq0, dtype=float), (B, 1))
    state: Any = ctrl.initial_state(q, dq, setup.precision.batched(B))
    fdi_state = fdi.start(q, dq) if fdi is not None else None
    servo = encoder_gravity(s.robot, robot, q)  # None unless compensating from the encoders
    sensors = setup.sensors.start(seeds)
    commands = np.zeros((delay + 1, B, n))  # commands[j] = u_{k-j} after this step's push
    recorder = _Recorder(setup, B, set(TRAJECTORY if record is None else record), fdi_mode)
    u_prev = np.zeros((B, n))
    forces = np.zeros((B, K)) if s.obstacles and s.plant.engine == "mujoco" else None
    learner = precision_learner(setup, fdi_mode, B)
    start, every = time.perf_counter(), max(1, K // 100)
    for k in range(K):
        reading = sensors.read(k, q, dq)  # 1. sensors read x_k
        servo_gravity = servo.torque(reading.y_q) if servo is not None else None
        innov = ctrl.prepare(state, reading)  # 2. prediction and residual r_k
        if fdi is not None:  # 3.–4. test, isolate, recover before the update
            fdi_state, out = fdi.step(k, fdi_state, reading, innov, u_prev, fdi_mode)
            recorder.detector(k, out, innov.residual)
            if fdi_mode == "on":
                state = _recovered(ctrl, state, out, fdi.recovery, learner, k)
        state, u_k, diag = ctrl.step(state, reading, setup.goals[k], prepared=innov)  # 5.
        commands = np.roll(commands, 1, axis=0)
        commands[0] = u_k
        u_applied = commands[delay]  # u_{k-delay}; zero before the first command
        mu_x = state.mu_x
        recorder.step(k, {  # 7. the step's record
            "q": q, "dq": dq, "mu_q": mu_x[:, :n], "mu_dq": mu_x[:, n:], "u": u_applied,
            "F": diag.F, "residual": diag.residual, "y_q": reading.y_q, "y_dq": reading.y_dq,
            "y_v": reading.y_v,
        })  # fmt: skip
        u_plant = u_applied if servo_gravity is None else u_applied + servo_gravity
        q, dq = _advance_plant(plant, bool(setup.blocked[k]), q, dq, u_plant, dt, forces, k)  # 6.
        u_prev = u_applied
        if progress is not None and (k % every == 0 or k == K - 1):
            progress(k + 1, K)
    wall = time.perf_counter() - start
    empty = np.empty((B, 0, n))
    arrays = {name: recorder.rec.get(name, empty) for name in TRAJECTORY}
    detector, monitor = recorder.records(np.asarray(sweep, dtype=float), fdi_steps, fdi_state)
    return SimulationResult(
        t=np.arange(K, dtype=float) * dt,
        goal=np.broadcast_to(setup.goals, (B, K, n)).copy(),
        seeds=tuple(seed_id(x) for x in seeds),
        scenario_name=s.name,
        controller=ctrl.kind,
        wall_time_s=wall,
        detector=detector,
        monitor=monitor,
        contact_force=forces,
        precision_weight=None if learner is None else learner.record,
        **arrays,
    )
