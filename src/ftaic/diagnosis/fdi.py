"""Fault detection, isolation and recovery in the closed loop (paper §IV), batched over
trials: the reference path's detector (docs/conventions.md#fault-detection,
docs/conventions.md#isolation-and-recovery).

Per step: the controlling estimator's innovation is tested (C); the isolation estimators
F_p (encoders + velocity sensors + prior) and F_v (camera + prior) take their own
innovations, test them (P, V) and update their beliefs; the shared decision table
(:mod:`ftaic.diagnosis.decision`) names the faulty channel; recovery zeroes its precision
before the controller's belief update of the same step.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ftaic.diagnosis import decision as shared
from ftaic.diagnosis.disturbance import (
    DisturbanceCalibration,
    DisturbanceLog,
    DisturbanceSettings,
    DisturbanceState,
    disturbance_model,
)
from ftaic.diagnosis.disturbance_rule import DisturbanceRule
from ftaic.diagnosis.dropout import (
    MAX_DROPOUTS,
    DropoutLog,
    dropout_step,
    new_dropout_log,
    new_dropout_state,
)
from ftaic.diagnosis.isolation import NONE, WHOLE_SENSOR, IsolationSettings, decide_by_test
from ftaic.diagnosis.moments import ResidualMoments
from ftaic.diagnosis.residual_test import ResidualTest, TestOutcome
from ftaic.diagnosis.sequential import new_cusums, reset_cusums, sequential_test_step
from ftaic.errors import NotCalibratedError
from ftaic.inference.estimator import BeliefEstimator, EstimatorSettings
from ftaic.inference.precision import SensoryPrecision
from ftaic.robots.base import Array
from ftaic.sensors.reading import Reading
from ftaic.vocabulary import RECOVERIES, SENSORS, TESTS

TEST_NAMES = TESTS
SENSOR_NAMES = SENSORS


@dataclass(frozen=True)
class FDISettings:
    """Settings of the detector, the isolation estimators and recovery (scenario ``[fdi]``)."""

    alpha: float = 0.05
    moments: str = "time_varying"
    threshold_form: str = "squared"
    recovery: str = "channel"  # "channel" | "sensor" | "none"
    run_level: str = "none"  # "none" | "max"
    tests: tuple[str, ...] = TEST_NAMES
    isolation: IsolationSettings = field(default_factory=IsolationSettings)
    refractory_steps: int = 200
    method: str = "chebyshev"  # "chebyshev" | "static_spe"
    static_thresholds: tuple[float, float, float] = (np.inf, np.inf, np.inf)
    # isolation estimators' own settings
    kappa_mu: float = 200.0
    prop_encoder: float = 0.02
    prop_velocity: float = 1.0
    visual_camera: float = 0.5
    visual_prediction: str = "controller"  # "controller" | "dynamics"
    prior: float = 1.0
    dropout_samples: int = 3  # consecutive expected samples missing: a dropout
    detector: str = "per_step"  # "per_step" | "sequential" (docs/fdi.md#the-sequential-test)
    sequential_drifts: tuple[float, ...] = (0.5, 2.0)
    variance_ratio: float = 2.0
    scale_quantile: float = 0.95
    #: the disturbance rule (docs/fdi.md#disturbances); None: not run
    disturbance: DisturbanceSettings | None = None


@dataclass(frozen=True)
class Calibration:
    """Healthy moments of each test's residual, the run-level levels per test, and for the
    sequential test each test's scales (L + 1, d) per family and channel and its union
    level (the largest normalised statistic of the threshold runs)."""

    moments: dict[str, ResidualMoments]
    levels: dict[str, float] = field(default_factory=dict)
    union_level: float = 1.0
    scales: dict[str, Array] = field(default_factory=dict)
    sequential_level: float = 1.0
    disturbance: DisturbanceCalibration | None = None


@dataclass(frozen=True)
class FDIState:
    """Run state: isolation-estimator beliefs and precisions, the channels excluded from
    every test after an isolation (B, D), the decision's counters (B,), and the dropout
    rule's missing runs, open dropouts (B, D) and log (:mod:`ftaic.diagnosis.dropout`), the
    sequential test's accumulators (B, 3, 2L + 1, D) and their running maxima (B, 3, L + 1,
    D) (:mod:`ftaic.diagnosis.sequential`)."""

    mu_p: Array
    mu_v: Array
    prec_p: SensoryPrecision
    prec_v: SensoryPrecision
    excluded: Array
    counters: Array
    missing_run: Array
    dropout_row: Array
    dropouts: DropoutLog
    cusum: Array
    cusum_max: Array
    disturbance: DisturbanceState
    disturbance_log: DisturbanceLog


@dataclass(frozen=True)
class FDIStep:
    """What the FDI found at one step (per trial)."""

    outcomes: dict[str, TestOutcome]
    alarm: Array
    sensor: Array  # NONE, or 0 encoder, 1 velocity, 2 camera
    channel: Array  # WHOLE_SENSOR or the channel index
    residuals: dict[str, Array]
    #: the test that decided each isolation (its code in TESTS; NONE where none); None: the
    #: controller's test (a detector of one statistic)
    test: Array | None = None
    #: the disturbance rule's residuals (B, C) ("monitor", docs/fdi.md#disturbances); None
    #: when the rule does not run (its label is in the state's counters)
    disturbance_residual: Array | None = None


class FDISystem:
    """Detector + isolation estimators + decision + recovery, batched over trials."""

    def __init__(
        self,
        settings: FDISettings,
        estimator_settings: EstimatorSettings,
        camera,
        robot,
        n: int,
        m: int,
        camera_enabled: bool,
        calibration: Calibration | None,
        camera_period: int = 1,
    ) -> None:
        self.settings = settings
        self.camera_period = camera_period
        self.n, self.m = n, m
        self.camera_enabled = camera_enabled
        es = replace(
            estimator_settings, kappa_mu=settings.kappa_mu, prec_x=np.full(2 * n, settings.prior)
        )
        self.est_p = BeliefEstimator(es, None, robot)
        es_v = (
            es if settings.visual_prediction == "controller" else replace(es, prediction="dynamics")
        )
        self.est_v = BeliefEstimator(es_v, camera, robot) if camera_enabled else None
        D = 2 * n + m
        self.channels = {
            "controller": tuple(range(D if camera_enabled else 2 * n)),
            "proprioceptive": tuple(range(2 * n)),
            "visual": tuple(range(2 * n, D)),
        }
        self.active_tests = tuple(t for t in settings.tests if camera_enabled or t != "visual")
        self.sequential = settings.method == "chebyshev" and settings.detector == "sequential"
        self.drifts = np.asarray(settings.sequential_drifts, dtype=float)
        self.tests: dict[str, ResidualTest] = {}
        self.sequential_scales = np.zeros((3, self.drifts.size + 1, D))
        if calibration is not None and settings.method == "chebyshev":
            self.tests = self._tests(calibration)
            if self.sequential:
                self.sequential_scales = self._sequential_scales(calibration)
        dist = settings.disturbance if settings.method == "chebyshev" else None
        model = disturbance_model(dist, None if calibration is None else calibration.disturbance,
                                  self.drifts, settings.variance_ratio, estimator_settings.dt,
                                  n, m)  # fmt: skip
        self.rule = DisturbanceRule(model, robot, camera if camera_enabled else None, n, m,
                                    estimator_settings.dt, camera_period)  # fmt: skip

    def _tests(self, calibration: Calibration) -> dict[str, ResidualTest]:
        s, tests = self.settings, {}
        for name in self.active_tests:
            if name not in calibration.moments:
                raise NotCalibratedError(f"the calibration has no moments for the {name} test")
            run_level = s.run_level == "max" and not self.sequential
            level = max(1.0, s.alpha * calibration.union_level) if run_level else 1.0
            tests[name] = ResidualTest(
                name, calibration.moments[name], self.channels[name], s.alpha, s.threshold_form,
                level,
            )  # fmt: skip
        return tests

    def _sequential_scales(self, calibration: Calibration) -> Array:
        """Per test, family and channel the scale × the union level (3, L + 1, D): the
        sequential test alarms when a statistic exceeds it (zero: not tested)."""
        out = np.zeros((3, self.drifts.size + 1, 2 * self.n + self.m))
        for name in self.active_tests:
            if name not in calibration.scales:
                raise NotCalibratedError(
                    f"the calibration has no sequential scales for the {name} test: "
                    "recalibrate with fdi.detector = 'sequential'"
                )
            scale = np.asarray(calibration.scales[name], dtype=float)
            out[TESTS.index(name), :, : scale.shape[1]] = scale * calibration.sequential_level
        return out

    @property
    def needs_calibration(self) -> bool:
        return self.settings.method == "chebyshev"

    @property
    def recovery(self) -> str:
        return self.settings.recovery

    def start(self, q0: Array, dq0: Array) -> FDIState:
        B, n, m = q0.shape[0], self.n, self.m
        mu0 = np.concatenate([q0, dq0], axis=-1).astype(float)
        s = self.settings
        missing_run, dropout_row = new_dropout_state(B, 2 * n + m)
        cusum, cusum_max = new_cusums(B, self.drifts.size, 2 * n + m)
        disturbance, disturbance_log = self.rule.start(q0, dq0)
        return FDIState(
            mu_p=mu0.copy(),
            mu_v=mu0.copy(),
            prec_p=SensoryPrecision.uniform(n, m, s.prop_encoder, s.prop_velocity, 0.0, (B,)),
            prec_v=SensoryPrecision.uniform(n, m, 0.0, 0.0, s.visual_camera, (B,)),
            excluded=np.zeros((B, 2 * n + m), dtype=bool),
            counters=shared.new_counters(B),
            missing_run=missing_run,
            dropout_row=dropout_row,
            dropouts=new_dropout_log(B, MAX_DROPOUTS),
            cusum=cusum,
            cusum_max=cusum_max,
            disturbance=disturbance,
            disturbance_log=disturbance_log,
        )

    def step(
        self,
        k: int,
        state: FDIState,
        reading: Reading,
        innovation,  # noqa: ANN001 - the controller's Innovation (its residual)
        u_applied: Array,
        mode: str = "on",
    ) -> tuple[FDIState, FDIStep]:
        """Steps 3–4 of the loop's step. ``mode``: ``"on"`` tests and isolates; ``"test"``
        tests only (no isolation, so no channel is ever excluded: the healthy statistic's
        own distribution); ``"monitor"`` only runs the estimators (calibration). In "on"
        mode the dropout rule reads the step's reading first."""
        if mode == "on":
            state = self._dropout_step(k, state, reading)
        innov_p = self.est_p.innovation(state.mu_p, reading, u_applied)
        mu_p = self.est_p.update(innov_p, reading, state.prec_p)
        residuals = {"controller": innovation.residual, "proprioceptive": innov_p.residual}
        mu_v = state.mu_v
        if self.est_v is not None:
            innov_v = self.est_v.innovation(state.mu_v, reading, u_applied)
            mu_v = self.est_v.update(innov_v, reading, state.prec_v)
            residuals["visual"] = innov_v.residual
        B = innovation.residual.shape[0]
        new_state = replace(state, mu_p=mu_p, mu_v=mu_v)
        none = np.full(B, NONE)
        y, rule = np.asarray(reading.stacked(), dtype=float), self.rule
        if mode == "monitor":
            if not rule.model.enabled:
                return new_state, FDIStep({}, np.zeros(B, bool), none, none.copy(), residuals)
            dist = rule.residuals(k, state.disturbance, y, u_applied)
            return replace(new_state, disturbance=dist), FDIStep(
                {}, np.zeros(B, bool), none, none.copy(), residuals,
                disturbance_residual=dist.residual.copy(),
            )  # fmt: skip
        if self.settings.method == "static_spe":
            return self._static_step(new_state, innovation.residual, residuals)
        if not self.tests:
            raise NotCalibratedError(
                "the detector has no healthy moments: run `ftaic calibrate` or pass a calibration"
            )
        outcomes = {
            name: test.evaluate(k, residuals[name], state.excluded)
            for name, test in self.tests.items()
        }
        if self.sequential:
            outcomes, new_state = self._sequential_step(k, new_state, outcomes, mode == "on")
        alarm = np.zeros(B, dtype=bool)
        for o in outcomes.values():
            alarm |= o.alarm
        may_isolate = np.ones(B, dtype=bool)
        if rule.model.enabled:
            dist, log, counters, may_isolate = rule.step(
                k, new_state.disturbance, new_state.disturbance_log, new_state.counters, y,
                u_applied, alarm,
            )  # fmt: skip
            new_state = replace(new_state, disturbance=dist, disturbance_log=log,
                                counters=counters)  # fmt: skip
        if mode == "test":
            return new_state, FDIStep(outcomes, alarm, none, none.copy(), residuals)
        sensor, channel, test, new_state = self._isolation(k, new_state, outcomes, may_isolate)
        return new_state, FDIStep(outcomes, alarm, sensor, channel, residuals, test)

    def _dropout_step(self, k: int, state: FDIState, reading: Reading) -> FDIState:
        """The shared dropout rule on each trial's reading (on copies of the state's)."""
        y = np.ascontiguousarray(reading.stacked(), dtype=float)
        camera_due = self.camera_enabled and k % self.camera_period == 0
        expected_missing = ~np.isfinite(y[:, : y.shape[1] if camera_due else 2 * self.n])
        if not (
            expected_missing.any() or state.missing_run.any() or (state.dropout_row >= 0).any()
        ):
            return state  # nothing missing, nothing open: the rule changes nothing (no copies)
        missing_run, dropout_row = state.missing_run.copy(), state.dropout_row.copy()
        log = DropoutLog(*(a.copy() for a in state.dropouts))
        counters = state.counters.copy()
        for b in range(y.shape[0]):
            dropout_step(y[b], k, self.n, camera_due, self.settings.dropout_samples,
                         missing_run[b], dropout_row[b], DropoutLog(*(a[b] for a in log)),
                         counters[b])  # fmt: skip
        return replace(state, missing_run=missing_run, dropout_row=dropout_row, dropouts=log,
                       counters=counters)  # fmt: skip

    def _sequential_step(self, k: int, state: FDIState, outcomes: dict[str, TestOutcome],
                         rest: bool) -> tuple[dict[str, TestOutcome], FDIState]:  # fmt: skip
        """The sequential test on each test's z-scores, trial by trial (the shared
        :func:`~ftaic.diagnosis.sequential.sequential_test_step`): its normalised statistic,
        alarm (above 1: the scales carry the union level) and per-channel evidence replace
        the per-step test's (d² stays) until the trial's first isolation, after which its
        per-step test decides (docs/fdi.md#after-an-isolation). With ``rest`` a trial
        within its refractory rest starts afresh."""
        g, maxima = state.cusum.copy(), state.cusum_max.copy()
        B, D = g.shape[0], g.shape[-1]
        if rest:
            for b in np.flatnonzero(k < state.counters["refractory_until"]):
                reset_cusums(g[b])
        ratio, new = self.settings.variance_ratio, {}
        rows = np.flatnonzero(state.counters["events"] == 0)
        for name, o in outcomes.items():
            t, width = TESTS.index(name), o.z.shape[1]
            z = np.zeros((B, D))
            z[:, :width] = o.z
            threshold, norm = o.threshold.copy(), o.normalized.copy()
            for b in rows:  # z[b] becomes the channels' evidence
                norm[b] = sequential_test_step(g[b, t], z[b], self.sequential_scales[t],
                                               maxima[b, t], width, self.drifts, ratio, z[b])  # fmt: skip
                threshold[b] = np.nan
            alarm = np.where(state.counters["events"] == 0, norm > 1.0, o.alarm)
            new[name] = replace(o, threshold=threshold, normalized=norm, alarm=alarm,
                                z=z[:, :width])  # fmt: skip
        return new, replace(state, cusum=g, cusum_max=maxima)

    def _isolation(self, k: int, state: FDIState, outcomes: dict[str, TestOutcome],
                   may_isolate: Array):  # fmt: skip
        """The shared decision table and, per isolating trial, the shared isolation; a
        trial the disturbance rule holds back (``may_isolate`` False) is not decided on."""
        n, m, B = self.n, self.m, may_isolate.shape[0]
        zero_b = np.zeros(B, dtype=bool)
        alarms = np.stack([outcomes[t].alarm if t in outcomes else zero_b for t in TESTS], 1)
        norms = np.stack(
            [
                np.nan_to_num(outcomes[t].normalized) if t in outcomes else np.zeros(B)
                for t in TESTS
            ],
            axis=1,
        )
        z_c = outcomes["controller"].z if "controller" in outcomes else np.zeros((B, 2 * n))
        z_p = outcomes["proprioceptive"].z if "proprioceptive" in outcomes else np.zeros((B, 2 * n))
        z_v = outcomes["visual"].z if "visual" in outcomes else np.zeros((B, m))
        counters = state.counters.copy()
        sensor, channel, test = decide_by_test(
            k, alarms, norms, z_c, z_p, z_v, counters, n, self.settings.isolation, may_isolate
        )
        rows = np.flatnonzero(sensor != NONE)
        recovery = RECOVERIES.index(self.settings.recovery)
        excluded, prec_p, prec_v = state.excluded, state.prec_p.values, state.prec_v.values
        if rows.size:
            excluded, prec_p, prec_v = excluded.copy(), prec_p.copy(), prec_v.copy()
        for b in rows:
            shared.isolate(excluded[b], prec_p[b], prec_v[b], counters[b], k, int(sensor[b]),
                           int(channel[b]), recovery, self.settings.refractory_steps,
                           n)  # fmt: skip
            counters["events"][b] += 1  # as the compiled record_event counts them
            if self.sequential:
                reset_cusums(state.cusum[b])  # this step's own copy (_sequential_step)
        state = replace(
            state,
            excluded=excluded,
            prec_p=SensoryPrecision(prec_p, n),
            prec_v=SensoryPrecision(prec_v, n),
            counters=counters,
        )
        return sensor, channel, test, state

    def _static_step(self, state: FDIState, residual: Array, residuals: dict[str, Array]):
        """The earlier work's detector: ε_sᵀ ε_s > ψ_s per sensor (P_s = I, static); the
        shared decision names the sensor with the largest ratio."""
        n, B = self.n, residual.shape[0]
        r = np.nan_to_num(residual)
        spe = np.stack(
            [
                np.sum(r[:, :n] ** 2, 1),
                np.sum(r[:, n : 2 * n] ** 2, 1),
                np.sum(r[:, 2 * n :] ** 2, 1),
            ],
            axis=1,
        )
        thresholds = np.asarray(self.settings.static_thresholds, dtype=float)
        decisions = [shared.static_spe_decision(row, thresholds) for row in spe]
        alarm = np.array([d[0] for d in decisions], dtype=bool)
        sensor = np.where(alarm, [d[1] for d in decisions], NONE)
        ratio = np.array([d[2] for d in decisions], dtype=float)
        outcome = TestOutcome(spe.sum(1), np.full(B, residual.shape[1]), np.full(B, np.nan),
                              ratio, alarm, np.zeros_like(r))  # fmt: skip
        channel = np.full(B, WHOLE_SENSOR)
        test = np.where(alarm, shared.CONTROLLER, NONE)
        return state, FDIStep({"controller": outcome}, alarm, sensor, channel, residuals, test)

    def global_channels(self, sensor: int, channel: int, whole: bool) -> list[int]:
        """Indices in the stacked residual of one isolated channel (or its whole sensor)."""
        base, width = shared.sensor_channels(sensor, self.n, self.m)
        if whole or channel == WHOLE_SENSOR:
            return list(range(base, base + width))
        return [base + channel]


def apply_recovery(
    precision: SensoryPrecision, sensor: Array, channel: Array, mode: str
) -> SensoryPrecision:
    """Recovery, P_fs = 0: zero the isolated channel (``"channel"``) or the whole sensor
    (``"sensor"``, the paper's literal P_yq = 0) in the controlling estimator, per trial."""
    return precision.recovered(sensor, channel, mode)
