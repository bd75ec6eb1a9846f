"""A step object for external control loops (e.g. a ROS node at 1 kHz).

>>> ctrl = UAICStepper.from_scenario("scenarios/paper_healthy.toml")   # doctest: +SKIP
>>> u = ctrl.step(reading, goal)                                        # doctest: +SKIP
>>> u, diagnosis = ctrl.step_diagnosed(reading, goal)                   # doctest: +SKIP

With the scenario's ``[fdi]`` on, each step also runs the detector, isolation, recovery (the
isolated channel's precision is zeroed in ``ctrl.precision``) and the dropout rule, exactly
as the closed loop does; :attr:`UAICStepper.diagnosis` is the last step's
:class:`StepDiagnosis`.

Built on the compiled loop's own step (:func:`ftaic.fast.loop.step_kernel`, steps 2–5 of
the closed loop's step); the pure, batched reference controller is
:class:`ftaic.inference.UAIC`. ``UAIC`` here is the step object's old name, kept as an alias.

Everything the compiled step reads is checked in Python first, because the compiled code
does not check shapes: a reading of the wrong length used to give torques of −4e261 and then
abort the process. Inputs that cannot be a reading, a goal, a state or a precision raise
:class:`ValueError` naming the argument, the expected shape and the one received.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, NamedTuple, Self

import numba
import numpy as np

from ftaic.diagnosis.decision import new_counters
from ftaic.diagnosis.disturbance import LABELS, new_disturbance_state
from ftaic.errors import ConfigError
from ftaic.fast.layouts import FDI_OFF
from ftaic.fast.loop import STEP_BAD_GOAL, STEP_BAD_PRECISION, STEP_OK
from ftaic.inference import UAIC as ReferenceUAIC
from ftaic.robots.base import Array
from ftaic.scenario import Scenario, load_scenario
from ftaic.sensors.reading import Reading
from ftaic.vocabulary import SENSORS, TESTS

#: dtype kinds taken as numbers and converted to float64: floats, signed and unsigned
#: integers. Booleans, complex numbers, strings, objects and dates are refused.
_REAL_KINDS = "fiu"


def _describe(value: Any) -> str:
    """What a value that is not an array of numbers is, for an error message."""
    if value is None:
        return "None"
    text = repr(value)
    if len(text) > 40:
        text = text[:37] + "..."
    return f"a {type(value).__name__} ({text})"


def _vector_into(out: np.ndarray, name: str, value: Any, what: str) -> None:
    """Check that ``value`` is a 1-D array of real numbers of ``out``'s length and copy it
    into ``out`` as float64; else ValueError naming ``name``, the expected shape and ``what``
    it holds, and what was received. (Kept lean: it runs twice in every step.)"""
    if type(value) is np.ndarray and value.shape == out.shape and value.dtype.kind == "f":
        out[...] = value  # the usual case: a float array of the right length
        return
    try:
        arr = np.asarray(value)
    except (ValueError, TypeError, OverflowError, RecursionError) as err:
        raise ValueError(f"{_expected(out, name, what)}, got {_describe(value)}: {err}") from None
    if arr.shape != out.shape or arr.dtype.kind not in _REAL_KINDS:
        expected = _expected(out, name, what)
        if arr.ndim == 0:  # None, a number, a string, a dict...
            raise ValueError(f"{expected}, got {_describe(value)}")
        if arr.dtype.kind not in _REAL_KINDS:
            raise ValueError(
                f"{expected} of real numbers, got dtype {arr.dtype} of shape {arr.shape}"
            )
        raise ValueError(f"{expected}, got {arr.shape}")
    out[...] = arr  # float, int or uint to float64


def _expected(out: np.ndarray, name: str, what: str) -> str:
    return f"{name}: expected shape {out.shape} ({what})"


def _all_finite(x: np.ndarray) -> bool:
    """No NaN or ±inf in ``x``. A finite sum proves it; a sum that overflowed on finite
    values does not prove the contrary, so then each value is checked. (On a Python list: for
    the few numbers of a step, 3× faster than np.isfinite(x).all().)"""
    values = x.tolist()
    return math.isfinite(sum(values)) or all(map(math.isfinite, values))


class StepDiagnosis(NamedTuple):
    """What the detector found at one step of the step API (docs/fdi.md#the-step-api).

    ``alarm``: some test alarmed; ``alarms``: per test that ran (``"controller"``,
    ``"proprioceptive"``, ``"visual"``), its alarm; ``isolated``: the (sensor, channel)
    isolated and recovered at this step (channel None: the whole sensor), else None;
    ``dropouts``: the (sensor, channel) declared dropped out at this step; ``missing``: the
    channels in a dropout that has not ended; ``disturbance``: the disturbance rule reports
    a disturbance (an external torque: nothing isolated, docs/fdi.md#disturbances) at this
    step; ``label``: the rule's label of the run (``"nothing"``, ``"pending"``,
    ``"disturbance"``, ``"sensor_fault"``; None without the rule)."""

    alarm: bool
    alarms: dict[str, bool]
    isolated: tuple[str, int | None] | None
    dropouts: tuple[tuple[str, int], ...]
    missing: tuple[tuple[str, int], ...]
    disturbance: bool = False
    label: str | None = None


def _read_only(a: np.ndarray) -> np.ndarray:
    view = a.view()
    view.flags.writeable = False
    return view


class UAICStepper:
    """u-AIC with its state inside: ``u = ctrl.step(reading, goal)``, one trial.

    Attributes
    ----------
    n, m : joints and camera coordinates (read only)
    precision : [P_yq, P_yq̇, P_yv], 2n + m weights ≥ 0; write into it
        (``ctrl.precision[0] = 0.0``) or assign a new vector to drop or recover a channel
    mu, mu_u, iota, u_hist : the state the compiled step updates in place: the belief
        [μ_q, μ_q̇], the action μ_u, the integral ι and the last ``delay + 1`` actions (read-only
        views; :meth:`reset` sets them)
    """

    def __init__(self, setup) -> None:  # noqa: ANN001 - a ftaic.sim.build.RunSetup
        """From a built run; its detector, if it has one, runs at every step (a Chebyshev
        detector needs its calibration attached: :meth:`from_scenario` does it)."""
        from ftaic.diagnosis.streaming import STREAM_SWEEP
        from ftaic.fast.driver import batch_outputs, initial_state, supported
        from ftaic.fast.loop import new_workspace, step_kernel
        from ftaic.fast.pack import pack_model

        if not isinstance(setup.controller, ReferenceUAIC):
            raise ConfigError("controller.type: the step API runs the u-AIC; set type = 'uaic'")
        reason = supported(setup)
        if reason is not None:
            raise ConfigError(f"step API: {reason}")
        sweep = np.asarray(STREAM_SWEEP)
        fdi = setup.fdi
        if fdi is not None and fdi.needs_calibration and not fdi.tests:
            raise ConfigError(
                "fdi: the step API's detector has no calibration: build it with "
                "UAICStepper.from_scenario, or attach one (setup.with_calibration)"
            )
        mode = "off" if fdi is None else "on"
        self._model = pack_model(setup, mode, setup.n_steps, sweep)
        # time-varying moments hold one row per step of the scenario: no step beyond it
        tests = [t for t in self._model.tests if t.active]
        self._k_limit = setup.n_steps if any(not t.static for t in tests) else None
        n, m = int(setup.robot.n), int(setup.robot.task_dim)
        self._n, self._m = n, m
        self._reading_what = f"[y_q, y_dq, y_v] for {n} joints and {m} camera coordinates"
        self._goal_what = f"joint angles for {n} joints"
        # the state the compiled step updates in place: its float arrays are views of one
        # buffer, so that a step that goes non-finite is undone with one copy; the arrays
        # are C-contiguous float64, the types the kernel is compiled for, and private, so
        # they cannot be replaced
        self._state, self._buffer = _in_one_buffer(initial_state(setup, self._model, 1))
        self._saved = np.empty_like(self._buffer)
        ctrl = self._state.controller
        self._mu, self._mu_u, self._iota = ctrl.mu[0], ctrl.mu_u[0], ctrl.iota[0]
        self._u_hist, self._prec = ctrl.commands[0], ctrl.prec[0]
        self._work = new_workspace(self._model)
        self._out = batch_outputs(setup, 1, set(), False, mode, sweep.size)
        self._counts = (0, 0)  # isolation events and dropouts before the last step
        # the checked inputs are copied into these (the kernel's types, no recompilation)
        self._y, self._goal = self._work.sensor.y, np.empty(n)
        self._k = np.int64(0)
        args = (self._model, self._state, self._work, self._out, self._k, self._goal,
                self._buffer, self._saved)  # fmt: skip
        signature = tuple(numba.typeof(a) for a in args)
        step_kernel.compile(signature)
        # the compiled entry point itself: the dispatcher's type resolution of the nested
        # layouts would cost more than the step
        self._kernel = step_kernel.overloads[signature].entry_point
        s = setup.scenario
        self.reset(np.asarray(s.robot.q0, dtype=float), np.asarray(s.robot.dq0, dtype=float))

    @classmethod
    def from_scenario(cls, scenario: Scenario | str | Path, diagnose: bool = True) -> Self:
        """From a scenario (or its TOML file): the controller, sensors' set-up and GP, and,
        when its ``[fdi]`` is on and ``diagnose``, the detector with its calibration (the
        file, the cache, or computed now: the scenario's healthy runs)."""
        from ftaic.sim.build import build_run

        s = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        if not (diagnose and s.fdi.enabled):
            return cls(build_run(s.updated({"fdi": {"enabled": False}}), free_energy=False))
        from ftaic.simulation import prepared_setup

        return cls(prepared_setup(s))

    @property
    def n(self) -> int:
        """Number of joints."""
        return self._n

    @property
    def m(self) -> int:
        """Number of camera (task-space) coordinates in a reading."""
        return self._m

    @property
    def mu(self) -> Array:
        """Belief [μ_q, μ_q̇], shape (2n,), read only."""
        return _read_only(self._mu)

    @property
    def mu_u(self) -> Array:
        """Action belief μ_u (the last command), shape (n,), read only."""
        return _read_only(self._mu_u)

    @property
    def iota(self) -> Array:
        """PID integral ι, shape (n,), read only."""
        return _read_only(self._iota)

    @property
    def u_hist(self) -> Array:
        """The last ``delay + 1`` commands, newest first, shape (delay + 1, n), read only."""
        return _read_only(self._u_hist)

    @property
    def precision(self) -> Array:
        """[P_yq, P_yq̇, P_yv], shape (2n + m,), finite weights ≥ 0; 0 drops a channel.

        A view of the controller's own vector: ``ctrl.precision[j] = 0.0`` changes it.
        Assigning a vector checks its shape and values and copies it in; values written in
        place are checked at the next :meth:`step`.
        """
        return self._prec.view()

    @precision.setter
    def precision(self, value: Array) -> None:
        new = np.empty_like(self._prec)
        _vector_into(new, "precision", value, self._precision_what)
        self._check_weights(new)
        self._prec[:] = new

    @property
    def _precision_what(self) -> str:
        return f"[P_yq, P_yq̇, P_yv] for {self._n} joints and {self._m} camera coordinates"

    @staticmethod
    def _check_weights(p: np.ndarray) -> None:
        if not (min(p.tolist()) >= 0.0 and _all_finite(p)):
            raise ValueError(f"precision: expected finite weights >= 0, got {p.tolist()}")

    def reset(self, q0: Array, dq0: Array) -> None:
        """μ_x = [q0, q̇0], μ_u = 0, ι = 0, no past actions.

        ``q0`` and ``dq0``: 1-D arrays of n finite numbers (integers are converted to float);
        anything else raises ValueError and leaves the state as it was.
        """
        n = self._n
        q, dq = np.empty(n), np.empty(n)
        _vector_into(q, "q0", q0, f"joint angles for {n} joints")
        _vector_into(dq, "dq0", dq0, f"joint velocities for {n} joints")
        for name, v in (("q0", q), ("dq0", dq)):
            if not _all_finite(v):
                raise ValueError(f"{name}: expected finite numbers, got {v.tolist()}")
        prec = self._prec.copy()
        self._buffer[:] = 0.0
        self._prec[:] = prec
        self._mu[:n] = q
        self._mu[n:] = dq
        self._k = np.int64(0)
        self._reset_detector(np.concatenate([q, dq]))

    def _reset_detector(self, x0: np.ndarray) -> None:
        """The detector's state at the start: F_p and F_v at x0 with their own precisions,
        nothing excluded, no count, no dropout."""
        det, fdi = self._state.detector, self._model.fdi
        det.mu_p[0], det.mu_v[0] = x0, x0
        det.prec_p[0], det.prec_v[0] = fdi.prec_p, fdi.prec_v
        det.excluded[0] = False
        det.counters[0] = new_counters(1)[0]
        det.missing_run[0], det.dropout_row[0] = 0, -1
        n, rule = self._n, fdi.disturbance
        fresh = new_disturbance_state(x0[None, :n], x0[None, n:], det.disturbance.camera.shape[1],
                                      rule.window, rule.drifts.shape[0])  # fmt: skip
        for now, start in zip(det.disturbance, fresh, strict=True):
            now[...] = start

    def step(self, reading: Reading | Array, goal: Array) -> Array:
        """One control step; returns the torque to apply, shape (n,), finite.

        ``reading``: a :class:`Reading` or the stacked [y_q, y_q̇, y_v], a 1-D array of
        2n + m numbers. A non-finite value (NaN, +inf or −inf) marks that channel missing this
        step, as in the closed loop (:func:`ftaic.inference.free_energy.sensory_prediction_error`).
        ``goal``: the joint-space goal, 1-D, n finite numbers.

        Integer arrays (and lists of ints) are converted to float; booleans, complex
        numbers, strings and objects are refused. Every refusal is a :class:`ValueError`
        naming the argument, and leaves the controller's state as it was; so does a step
        whose belief or torque comes out non-finite (inputs far outside the arm's range),
        which is undone.
        """
        if isinstance(reading, Reading):
            try:
                reading = reading.stacked()
            except (ValueError, TypeError) as err:
                raise ValueError(
                    f"reading: its fields do not stack into {self._reading_what}: {err}"
                ) from None
        _vector_into(self._y, "reading", reading, self._reading_what)
        _vector_into(self._goal, "goal", goal, self._goal_what)
        if self._k_limit is not None and self._k >= self._k_limit:
            raise ValueError(
                f"step: the detector's time-varying moments cover the scenario's "
                f"{self._k_limit} steps; for an open-ended loop calibrate with "
                "fdi.moments = 'static', or reset()"
            )
        counters = self._state.detector.counters[0]
        self._counts = (int(counters["events"]), int(counters["dropouts"]))
        status = self._kernel(self._model, self._state, self._work, self._out, self._k,
                              self._goal, self._buffer, self._saved)  # fmt: skip
        if status != STEP_OK:
            raise self._refusal(status)
        self._k += 1
        return self._mu_u.copy()

    def step_diagnosed(
        self, reading: Reading | Array, goal: Array
    ) -> tuple[Array, StepDiagnosis | None]:
        """:meth:`step`, and what the detector found at it (None without a detector)."""
        u = self.step(reading, goal)
        return u, self.diagnosis

    @property
    def diagnosis(self) -> StepDiagnosis | None:
        """The last step's :class:`StepDiagnosis` (None without a detector or before a step)."""
        if self._model.config.fdi_mode == FDI_OFF or self._k == 0:
            return None
        dec, det, out = self._work.decision, self._state.detector, self._out.detector
        alarms: dict[str, bool] = {TESTS[t]: bool(dec.alarms[t]) for t in range(3) if dec.active[t]}
        counters = det.counters[0]
        isolated = None
        if int(counters["events"]) > self._counts[0] and self._counts[0] < out.event_step.shape[1]:
            e = self._counts[0]
            channel = int(out.event_channel[0, e])
            isolated = (SENSORS[int(out.event_sensor[0, e])], None if channel < 0 else channel)
        log = out.dropouts
        new = range(self._counts[1], min(int(counters["dropouts"]), log.step.shape[1]))
        dropouts = tuple((SENSORS[int(log.sensor[0, r])], int(log.channel[0, r])) for r in new)
        missing = tuple(self._channel_name(int(i)) for i in np.flatnonzero(det.dropout_row[0] >= 0))
        label = LABELS[int(counters["label"])] if self._model.fdi.disturbance.enabled else None
        return StepDiagnosis(any(alarms.values()), alarms, isolated, dropouts, missing,
                             label == "disturbance", label)  # fmt: skip

    @property
    def isolation_count(self) -> int:
        """Isolations since :meth:`reset`: a loop that reacts only to isolations reads
        :attr:`diagnosis` when this grows, not at every step (building it costs a quarter
        of the Panda's step)."""
        return int(self._state.detector.counters[0]["events"])

    def _channel_name(self, i: int) -> tuple[str, int]:
        """(sensor, channel) of stacked channel i of [y_q, y_q̇, y_v]."""
        n = self._n
        sensor = 0 if i < n else (1 if i < 2 * n else 2)
        return SENSORS[sensor], int(i - sensor * n)

    def _refusal(self, status: int) -> ValueError:
        """The error of a step the compiled step refused (the state is as it was)."""
        if status == STEP_BAD_GOAL:
            return ValueError(f"goal: expected finite numbers, got {self._goal.tolist()}")
        if status == STEP_BAD_PRECISION:
            return ValueError(f"precision: expected finite weights >= 0, got {self._prec.tolist()}")
        return ValueError(
            f"step: the belief or the torque came out non-finite (u = {self._mu_u.tolist()}): "
            "a reading, goal or precision far outside the arm's range? The step was undone"
        )


def _in_one_buffer(state):  # noqa: ANN001, ANN202 - a TrialState of (1, ...) arrays
    """The same state with its float arrays moved into views of one buffer (the others, a
    few ints and flags, stay as they are); returns (state, buffer)."""
    leaves = [a for sub in state for a in sub if isinstance(a, np.ndarray) and a.dtype == float]
    buffer = np.zeros(sum(a.size for a in leaves))
    offset = 0

    def moved(a):  # noqa: ANN001, ANN202
        nonlocal offset
        if not (isinstance(a, np.ndarray) and a.dtype == float):
            return a
        view = buffer[offset : offset + a.size].reshape(a.shape)
        view[...] = a
        offset += a.size
        return view

    return type(state)(*(type(sub)(*(moved(a) for a in sub)) for sub in state)), buffer


#: the step object's old name (before it was renamed to tell it from ftaic.inference.UAIC)
UAIC = UAICStepper
