r"""The UKF baseline as a controlling estimator and detector of the one closed loop
(:func:`ftaic.sim.reference_loop.run_batch`; compiled twin in :mod:`ftaic.fast.ukf`).

The Kalman filter of :mod:`ftaic.baselines.ukf` replaces the u-AIC as the controlling
estimator; the action is the u-AIC's PID law on the filter's corrected estimate and its χ²
test on the NIS replaces the Chebyshev detector. Per step k, in the loop's order
(docs/conventions.md#one-step-of-the-closed-loop):

1. the sensors read y_k (the run's sensors: same noise, faults and camera rate);
2. :meth:`UKFController.prepare`: the UKF predicts :math:`\hat x_{k|k-1}` from the last
   posterior with the torque applied over step k − 1 (one Euler step of the arm; the prior at
   k = 0) and corrects it with y_k on the usable rows: finite, not excluded by recovery,
   camera rows only when the set-up has a camera model;
3. :meth:`NISDetector.step`: alarm when :math:`\mathrm{NIS}_k > \chi^2_{1-\alpha}(\mathrm{dof}_k)`
   (dof = the number of used rows; no test at dof 0);
4. in ``fdi_mode = "on"``, an alarm outside the refractory rest (``refractory_steps`` after the
   last isolation) isolates the sensor block with the largest NIS_s / χ²_{1−α}(dim s) and its
   channel (the shared :func:`ftaic.diagnosis.decision.ukf_block_isolation`); recovery
   (:meth:`UKFController.recover`) excludes the channel (the whole camera for −1), or its
   whole sensor, from every later correction;
5. :meth:`UKFController.step`: u_k = f* = K_p(μ_d − x̂_q) + K_d(−x̂_q̇) + K_i ι (the u-AIC's
   PID settings; κ_u = ∞, no action prior), delayed by the control delay as in the u-AIC loop;
6. the plant steps.

Prior of x_0 (:meth:`UKFController.initial_belief`): x = [q0, q̇0], P0 = diag(σ_q² 1_n,
σ_q̇² 1_n) with the filter's own sensor noise.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ftaic.baselines.ukf import UKF, UKFSettings, nis_threshold
from ftaic.diagnosis import decision as shared
from ftaic.diagnosis.fdi import FDIStep
from ftaic.diagnosis.residual_test import TestOutcome
from ftaic.inference.base import StepDiagnostics, saturated_action
from ftaic.inference.pid import integral_update, pid_action
from ftaic.robots.base import Array
from ftaic.vocabulary import NO_SENSOR, WHOLE_SENSOR


@dataclass(frozen=True)
class UKFState:
    """Run state: one filter per trial (mutated in place by :meth:`UKFController.prepare`:
    the loop never reuses an earlier state), the corrected estimates, the action, the PID's
    integral, the last actions (u_hist[j] = u_{k−1−j}), the rows excluded by recovery."""

    filters: tuple[UKF, ...]
    mu_x: Array
    mu_u: Array
    iota: Array
    u_hist: Array
    excluded: Array
    started: bool = False


@dataclass(frozen=True)
class UKFInnovation:
    """One step's corrections, per trial: the innovation ν (NaN on unused rows: the
    residual), the NIS and its dof, the per-block NIS and dof, the rows used and the
    innovation covariance on them."""

    residual: Array
    nis: Array
    dof: Array
    block_nis: Array
    block_dof: Array
    used: Array
    S: tuple[Array, ...]


class UKFController:
    """The UKF baseline: ``state, u, diag = ukf.step(state, reading, goal)``, batched."""

    kind = "ukf"

    def __init__(self, settings: UKFSettings, uaic_controller, robot) -> None:  # noqa: ANN001
        """The baseline of a u-AIC controller: its PID (u = f*), camera model, Δt and
        control delay; the filter's ``settings``."""
        self.settings = settings
        self.uaic = uaic_controller.settings
        self.camera = uaic_controller.camera
        self.robot = robot
        self.delay = self.uaic.control_delay_steps
        self.dt = self.uaic.dt

    def initial_belief(self, q0: Array, dq0: Array) -> tuple[Array, Array]:
        """The prior of x_0: x = [q0, q̇0] (the scenario's initial state, from which the
        u-AIC's belief starts too) and P0 = diag(σ_q² 1_n, σ_q̇² 1_n) with the filter's own
        sensor noise: one reading's worth of uncertainty."""
        n, s = self.robot.n, self.settings
        x0 = np.concatenate([np.asarray(q0, float), np.asarray(dq0, float)])
        var = np.concatenate([np.full(n, s.sigma_q**2), np.full(n, s.sigma_dq**2)])
        return x0, np.diag(var)

    def initial_state(self, q0: Array, dq0: Array, precision=None) -> UKFState:  # noqa: ANN001
        B, n = q0.shape[0], self.robot.n
        filters = []
        for b in range(B):
            x0, P0 = self.initial_belief(q0[b], dq0[b])
            filters.append(UKF(self.robot, self.camera, self.dt, self.settings, x0, P0))
        D = 2 * n + self.robot.task_dim
        zeros = np.zeros((B, n))
        return UKFState(
            tuple(filters), np.concatenate([q0, dq0], axis=-1).astype(float), zeros,
            zeros.copy(), np.zeros((B, self.delay + 1, n)), np.zeros((B, D), dtype=bool),
        )  # fmt: skip

    def prepare(self, state: UKFState, reading) -> UKFInnovation:  # noqa: ANN001
        """Step 2: predict (after the first step) and correct with the reading."""
        y = reading.stacked()
        rows = []
        for b, f in enumerate(state.filters):
            if state.started:
                f.predict(state.u_hist[b, self.delay])
            rows.append(f.update(y[b], ~state.excluded[b]))
        return UKFInnovation(
            np.stack([r.nu for r in rows]), np.array([r.nis for r in rows]),
            np.array([r.dof for r in rows]), np.stack([r.block_nis for r in rows]),
            np.stack([r.block_dof for r in rows]), np.stack([r.used for r in rows]),
            tuple(r.S for r in rows),
        )  # fmt: skip

    def step(self, state: UKFState, reading, goal: Array, prepared: UKFInnovation | None = None):  # noqa: ANN001
        """Step 5: u = f*, the u-AIC's PID on the corrected estimate."""
        innov = self.prepare(state, reading) if prepared is None else prepared
        n, pid = self.robot.n, self.uaic.pid
        x_post = np.stack([f.x for f in state.filters])
        error = goal - x_post[:, :n]
        iota = integral_update(state.iota, error, self.dt, pid)
        u = saturated_action(pid_action(error, -x_post[:, n:], iota, pid), self.uaic.torque_limit)
        u_hist = np.concatenate([u[:, None, :], state.u_hist[:, :-1, :]], axis=1)
        new = replace(state, mu_x=x_post, mu_u=u, iota=iota, u_hist=u_hist, started=True)
        nan = np.full(innov.residual.shape, np.nan)
        return new, u, StepDiagnostics(innov.residual, nan, nan, nan, nan, nan, None)

    def recover(self, state: UKFState, sensor: Array, channel: Array, recovery: str) -> UKFState:
        """Exclude each isolated channel (the whole sensor for −1 or ``"sensor"``) from every
        later correction; ``"none"`` excludes nothing."""
        rows = np.flatnonzero(np.asarray(sensor) >= 0)
        if rows.size == 0 or recovery == "none":
            return state
        excluded = state.excluded.copy()
        n, m = self.robot.n, self.robot.task_dim
        for b in rows:
            whole = channel[b] < 0 or recovery == "sensor"
            shared.exclude_channels(excluded[b], int(sensor[b]), -1 if whole else int(channel[b]),
                                    n, m)  # fmt: skip
        return replace(state, excluded=excluded)


@dataclass(frozen=True)
class NISState:
    counters: Array


class NISDetector:
    """The UKF's χ² test on the NIS, at level α, with its block isolation."""

    needs_calibration = False
    tests: dict = {}

    def __init__(self, alpha: float, recovery: str, refractory_steps: int, dominance: float,
                 n: int, m: int) -> None:  # fmt: skip
        self.alpha, self.recovery = alpha, recovery
        self.refractory_steps, self.dominance = refractory_steps, dominance
        self.n, self.m = n, m
        self.thresholds = np.array([nis_threshold(d, alpha) for d in range(2 * n + m + 1)])

    def start(self, q0: Array, dq0: Array) -> NISState:
        return NISState(shared.new_counters(q0.shape[0]))

    def step(self, k: int, state: NISState, reading, innov: UKFInnovation, u_applied, mode="on"):  # noqa: ANN001
        """Steps 3–4: the test on each trial's NIS and, in "on" mode, the isolation."""
        B = innov.nis.shape[0]
        threshold = self.thresholds[innov.dof]
        alarm = (innov.dof > 0) & (innov.nis > threshold)
        with np.errstate(invalid="ignore"):
            normalized = innov.nis / threshold
        outcome = TestOutcome(innov.nis, innov.dof, threshold, normalized, alarm,
                              np.zeros_like(innov.residual))  # fmt: skip
        sensor, channel = np.full(B, NO_SENSOR), np.full(B, WHOLE_SENSOR)
        counters = state.counters.copy()
        if mode == "on":
            for b in np.flatnonzero(alarm & (k >= counters["refractory_until"])):
                sensor[b], channel[b] = self._isolate(innov, int(b))
                if sensor[b] >= 0:
                    counters["refractory_until"][b] = k + self.refractory_steps
        test = np.where(sensor != NO_SENSOR, shared.CONTROLLER, NO_SENSOR)  # the NIS test
        step = FDIStep({"controller": outcome}, alarm, sensor, channel, {}, test)
        return NISState(counters), step

    def _isolate(self, innov: UKFInnovation, b: int) -> tuple[int, int]:
        idx = np.flatnonzero(innov.used[b]).astype(np.int64)
        z = np.zeros(innov.residual.shape[1])
        return shared.ukf_block_isolation(
            innov.residual[b], innov.S[b], idx, innov.block_nis[b].astype(float),
            innov.block_dof[b].astype(np.int64), z, self.thresholds, self.n, self.m,
            self.dominance,
        )  # fmt: skip
