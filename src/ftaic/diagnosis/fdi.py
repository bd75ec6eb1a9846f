"""Fault detection, isolation and recovery in the closed loop (paper §IV, SPEC §8–9, §13).

Per step: the controlling estimator's innovation is tested (C); the isolation estimators
F_p (encoders + velocity sensors + prior, Eq. 25) and F_v (camera + prior, Eq. 26) take
their own innovations, test them (P, V) and update their beliefs; the decision table of
:mod:`ftaic.diagnosis.isolation` names the faulty channel; recovery zeroes its precision
(Eq. 27) before the controller's belief update of the same step.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ftaic.diagnosis.isolation import NONE, WHOLE_SENSOR, IsolationSettings, isolate
from ftaic.diagnosis.moments import ResidualMoments
from ftaic.diagnosis.residual_test import ResidualTest, TestOutcome
from ftaic.errors import NotCalibratedError
from ftaic.inference.estimator import BeliefEstimator, EstimatorSettings
from ftaic.inference.precision import SensoryPrecision
from ftaic.robots.base import Array
from ftaic.sensors.reading import Reading

TEST_NAMES = ("controller", "proprioceptive", "visual")
SENSOR_NAMES = ("encoder", "velocity", "camera")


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
    prior: float = 1.0


@dataclass(frozen=True)
class Calibration:
    """Healthy moments of each test's residual, and the run-level levels per test."""

    moments: dict[str, ResidualMoments]
    levels: dict[str, float] = field(default_factory=dict)
    union_level: float = 1.0


@dataclass(frozen=True)
class FDIState:
    """Run state: isolation-estimator beliefs and precisions, excluded channels, counters."""

    mu_p: Array
    mu_v: Array
    prec_p: SensoryPrecision
    prec_v: SensoryPrecision
    excluded: Array  # (B, D) channels dropped from every test after isolation
    exclusion_count: Array
    refractory_until: Array


@dataclass(frozen=True)
class FDIStep:
    """What the FDI found at one step (per trial)."""

    outcomes: dict[str, TestOutcome]
    alarm: Array
    sensor: Array  # NONE, or 0 encoder, 1 velocity, 2 camera
    channel: Array  # WHOLE_SENSOR or the channel index
    residuals: dict[str, Array]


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
    ) -> None:
        self.settings = settings
        self.n, self.m = n, m
        self.camera_enabled = camera_enabled
        es = replace(
            estimator_settings, kappa_mu=settings.kappa_mu, prec_x=np.full(2 * n, settings.prior)
        )
        self.est_p = BeliefEstimator(es, None, robot)
        self.est_v = BeliefEstimator(es, camera, robot) if camera_enabled else None
        D = 2 * n + m
        self.channels = {
            "controller": tuple(range(D if camera_enabled else 2 * n)),
            "proprioceptive": tuple(range(2 * n)),
            "visual": tuple(range(2 * n, D)),
        }
        self.active_tests = tuple(t for t in settings.tests if camera_enabled or t != "visual")
        self.tests: dict[str, ResidualTest] = {}
        if calibration is not None and settings.method == "chebyshev":
            for name in self.active_tests:
                if name not in calibration.moments:
                    raise NotCalibratedError(f"the calibration has no moments for the {name} test")
                level = 1.0
                if settings.run_level == "max":
                    level = max(1.0, settings.alpha * calibration.union_level)
                self.tests[name] = ResidualTest(
                    name,
                    calibration.moments[name],
                    self.channels[name],
                    settings.alpha,
                    settings.threshold_form,
                    level,
                )

    @property
    def needs_calibration(self) -> bool:
        return self.settings.method == "chebyshev"

    def start(self, q0: Array, dq0: Array) -> FDIState:
        B, n, m = q0.shape[0], self.n, self.m
        mu0 = np.concatenate([q0, dq0], axis=-1).astype(float)
        s = self.settings
        return FDIState(
            mu_p=mu0.copy(),
            mu_v=mu0.copy(),
            prec_p=SensoryPrecision.uniform(n, m, s.prop_encoder, s.prop_velocity, 0.0, (B,)),
            prec_v=SensoryPrecision.uniform(n, m, 0.0, 0.0, s.visual_camera, (B,)),
            excluded=np.zeros((B, 2 * n + m), dtype=bool),
            exclusion_count=np.zeros(B, dtype=int),
            refractory_until=np.zeros(B, dtype=int),
        )

    def step(
        self,
        k: int,
        state: FDIState,
        reading: Reading,
        controller_residual: Array,
        u_applied: Array,
        mode: str = "on",
    ) -> tuple[FDIState, FDIStep]:
        """Steps 2–4 of SPEC §13 for the FDI. ``mode``: ``"on"`` tests and isolates;
        ``"test"`` tests only (no isolation, so no channel is ever excluded: the healthy
        statistic's own distribution); ``"monitor"`` only runs the estimators (calibration)."""
        monitor_only = mode == "monitor"
        n = self.n
        innov_p = self.est_p.innovation(state.mu_p, reading, u_applied)
        mu_p = self.est_p.update(innov_p, reading, state.prec_p)
        residuals = {"controller": controller_residual, "proprioceptive": innov_p.residual}
        mu_v = state.mu_v
        if self.est_v is not None:
            innov_v = self.est_v.innovation(state.mu_v, reading, u_applied)
            mu_v = self.est_v.update(innov_v, reading, state.prec_v)
            residuals["visual"] = innov_v.residual
        B = controller_residual.shape[0]
        new_state = replace(state, mu_p=mu_p, mu_v=mu_v)
        none = np.full(B, NONE)
        if monitor_only:
            return new_state, FDIStep({}, np.zeros(B, bool), none, none.copy(), residuals)
        if self.settings.method == "static_spe":
            return self._static_step(state, new_state, controller_residual, residuals)
        if not self.tests:
            raise NotCalibratedError(
                "the detector has no healthy moments: run `ftaic calibrate` or pass a calibration"
            )
        outcomes = {
            name: test.evaluate(k, residuals[name], state.excluded)
            for name, test in self.tests.items()
        }
        zero = np.zeros(B, dtype=bool)
        alarm_c = outcomes["controller"].alarm if "controller" in outcomes else zero
        alarm_p = outcomes["proprioceptive"].alarm if "proprioceptive" in outcomes else zero
        alarm_v = outcomes["visual"].alarm if "visual" in outcomes else zero
        alarm = alarm_c | alarm_p | alarm_v
        z_p = outcomes["proprioceptive"].z if "proprioceptive" in outcomes else np.zeros((B, 2 * n))
        z_v = outcomes["visual"].z if "visual" in outcomes else np.zeros((B, self.m))
        z_c = outcomes["controller"].z if "controller" in outcomes else np.zeros((B, 2 * n))
        z_c_cam = z_c[:, 2 * n :] if z_c.shape[1] > 2 * n else np.zeros((B, self.m))
        norm_p = outcomes["proprioceptive"].normalized if "proprioceptive" in outcomes else zero
        norm_v = outcomes["visual"].normalized if "visual" in outcomes else zero
        if mode == "test":
            return new_state, FDIStep(outcomes, alarm, none, none.copy(), residuals)
        sensor, channel, count = isolate(
            alarm_c,
            alarm_p,
            alarm_v,
            norm_p,
            norm_v,
            z_p,
            z_v,
            z_c_cam,
            state.exclusion_count,
            n,
            self.settings.isolation,
        )
        blocked = k < state.refractory_until
        sensor = np.where(blocked, NONE, sensor)
        new_state = replace(new_state, exclusion_count=count)
        new_state = self._after_isolation(k, new_state, sensor, channel)
        return new_state, FDIStep(outcomes, alarm, sensor, channel, residuals)

    def _static_step(self, state, new_state, residual, residuals):
        """The earlier work's detector: ε_sᵀ P_s ε_s > ψ_s per sensor, P_s = I (static)."""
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
        ratio = spe / np.asarray(self.settings.static_thresholds)
        alarm_s = ratio > 1.0
        alarm = alarm_s.any(axis=1)
        sensor = np.where(alarm, np.argmax(ratio, axis=1), NONE)
        channel = np.full(B, WHOLE_SENSOR)
        outcome = TestOutcome(
            spe.sum(1),
            np.full(B, residual.shape[1]),
            np.full(B, np.nan),
            ratio.max(axis=1),
            alarm,
            np.zeros_like(r),
        )
        return new_state, FDIStep({"controller": outcome}, alarm, sensor, channel, residuals)

    def _after_isolation(self, k: int, state: FDIState, sensor: Array, channel: Array) -> FDIState:
        rows = np.flatnonzero(sensor != NONE)
        if rows.size == 0:
            return state
        excluded = state.excluded.copy()
        prec_p, prec_v = state.prec_p, state.prec_v
        for b in rows:
            chans = self.global_channels(int(sensor[b]), int(channel[b]), whole=False)
            excluded[b, chans] = True
            name = SENSOR_NAMES[int(sensor[b])]
            ch = None if channel[b] == WHOLE_SENSOR else int(channel[b])
            prec_p = prec_p.with_channel_zeroed(name, ch, trials=b)
            prec_v = prec_v.with_channel_zeroed(name, ch, trials=b)
        until = state.refractory_until.copy()
        until[rows] = k + self.settings.refractory_steps
        return replace(
            state, excluded=excluded, prec_p=prec_p, prec_v=prec_v, refractory_until=until
        )

    def global_channels(self, sensor: int, channel: int, whole: bool) -> list[int]:
        """Indices in the stacked residual of one isolated channel (or its whole sensor)."""
        n, m = self.n, self.m
        base, width = ((0, n), (n, n), (2 * n, m))[sensor]
        if whole or channel == WHOLE_SENSOR:
            return list(range(base, base + width))
        return [base + channel]


def apply_recovery(
    precision: SensoryPrecision, sensor: Array, channel: Array, mode: str
) -> SensoryPrecision:
    """Eq. (27), P_fs = 0: zero the isolated channel (``"channel"``) or the whole sensor
    (``"sensor"``, the paper's literal P_yq = 0) in the controlling estimator, per trial."""
    if mode == "none":
        return precision
    for b in np.flatnonzero(sensor != NONE):
        ch = None if (mode == "sensor" or channel[b] == WHOLE_SENSOR) else int(channel[b])
        precision = precision.with_channel_zeroed(SENSOR_NAMES[int(sensor[b])], ch, trials=b)
    return precision
