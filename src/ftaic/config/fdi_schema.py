"""The scenario's ``[fdi]`` section: detection, isolation and recovery
(docs/conventions.md#fault-detection, docs/conventions.md#isolation-and-recovery)."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from ftaic.config.fields import NonNegFloat, PositiveFloat, Section
from ftaic.vocabulary import (
    TESTS,
    DetectionMethod,
    DetectorName,
    MomentKind,
    RecoveryName,
    RunLevel,
    TestName,
    ThresholdForm,
    VisualPrediction,
)

_ALL_TESTS: tuple[TestName, ...] = TESTS


class ProprioceptiveEstimator(Section):
    """F_p (the paper's Eq. 25): encoders + velocity sensors + prior, its own precisions
    (docs/conventions.md#isolation-and-recovery)."""

    encoder: NonNegFloat = Field(
        default=0.02, description="F_p's encoder precision (relative weight)"
    )
    velocity: NonNegFloat = Field(
        default=1.0, description="F_p's velocity sensor precision (relative weight)"
    )


class VisualEstimator(Section):
    """F_v (Eq. 26): camera + prior, its own precision and prediction (docs/fdi.md)."""

    camera: NonNegFloat = Field(default=0.5, description="F_v's camera precision (relative weight)")
    prediction: VisualPrediction = Field(
        default="controller",
        description="F_v's prediction x̂: controller (as the controller's; with the paper's "
        "constant_velocity F_v's velocity belief never moves, neither the camera nor the prior "
        "reach it) or dynamics (the robot model with the applied torque: the velocity belief "
        "follows the arm)",
    )


class SequentialTest(Section):
    """The CUSUMs of ``detector = "sequential"`` (docs/fdi.md#the-sequential-test)."""

    drifts: Annotated[list[PositiveFloat], Field(min_length=1, max_length=4)] = Field(
        default_factory=lambda: [0.5, 2.0],
        description="drifts ν of the two-sided mean CUSUMs on each channel's z-score, "
        "g⁺ = max(0, g⁺ + z − ν); each is tuned to a mean shift of 2ν σ",
    )
    variance_ratio: Annotated[float, Field(gt=1)] = Field(
        default=2.0, description="λ of each channel's variance CUSUM (σ → λσ)"
    )
    scale_quantile: Annotated[float, Field(gt=0, lt=1)] = Field(
        default=0.95,
        description="each statistic's scale: this quantile of its per-run maxima over the "
        "calibration runs",
    )


class PrecisionLearning(Section):
    """``recovery = "learned"``: each channel's precision weight learned online by descending
    its free energy (docs/fdi.md#precision-learning). Reference path only."""

    rate: PositiveFloat = Field(
        default=20.0,
        description="κ_λ (1/s): λ ← λ − Δt κ_λ ½(e^λ z² − 1) per step, on each channel's "
        "z-score z against the controller test's healthy moments",
    )
    floor: Annotated[float, Field(gt=0, le=1)] = Field(
        default=1e-3, description="w_min: the learned weight e^λ stays in [w_min, 1]"
    )


class DisturbanceRule(Section):
    """Disturbances told from sensor faults (docs/fdi.md#disturbances)."""

    enabled: bool = Field(
        default=True,
        description="classify each alarm of the Chebyshev tests as a disturbance (an external "
        "torque: reported, nothing isolated) or a sensor fault (isolated); calibrated on "
        "healthy runs without disturbances; static_spe and the UKF's NIS test ignore it",
    )
    observer_bandwidth: PositiveFloat = Field(
        default=10.0, description="ω (rad/s) of the encoder-only observer E"
    )
    window: Annotated[int, Field(ge=1, le=1000)] = Field(
        default=10, description="W: steps over which Kv compares encoders and velocity sensors"
    )
    lookback_steps: Annotated[int, Field(ge=0)] = Field(
        default=20, description="H: E and Vel count if they crossed this many steps before the alarm"
    )
    decision_steps: Annotated[int, Field(ge=1)] = Field(
        default=100,
        description="T: an alarm not explained as a disturbance within this many steps is a "
        "sensor fault",
    )
    quiet_steps: Annotated[int, Field(ge=1)] | None = Field(
        default=None,
        description="Q: a disturbance ends after this many steps without the alarm, E or Vel; "
        "omitted: 500 with static moments, never with time-varying ones (a disturbance delays "
        "the motion, and per-step moments no longer describe the rest of the run)",
    )


class StaticThresholds(Section):
    """ψ_s of the earlier work's static test on ε_sᵀ ε_s (method = "static_spe")."""

    encoder: PositiveFloat = Field(default=1e9, description="ψ of the encoders' ε_qᵀ ε_q (rad²)")
    velocity: PositiveFloat = Field(
        default=1e9, description="ψ of the velocity sensors' ε_q̇ᵀ ε_q̇ (rad²/s²)"
    )
    camera: PositiveFloat = Field(default=1e9, description="ψ of the camera's ε_vᵀ ε_v (m²)")


class FDI(Section):
    """``[fdi]``: fault detection, isolation and recovery (docs/fdi.md)."""

    enabled: bool = Field(default=False, description="run the detector, isolation and recovery")
    alpha: Annotated[float, Field(gt=0, le=1)] = Field(
        default=0.05, description="the per-step false-alarm bound α: alarm when d² > n_r/α"
    )
    moments: MomentKind = Field(
        default="time_varying",
        description="healthy residual moments per time step (the paper's) or static (pooled)",
    )
    threshold_form: ThresholdForm = Field(
        default="squared",
        description="squared: d² > n_r/α (Chebyshev); paper_literal: the unsquared d_M > n_r/α; "
        "finite_sample: d² above the threshold whose bound is α with moments estimated from "
        "calibration_runs runs (needs calibration_runs > n_r/α)",
    )
    recovery: RecoveryName = Field(
        default="channel",
        description="on isolation, zero the precision of the channel, of the whole sensor (the "
        "paper's P = 0), or none; learned: no zeroing, every channel's precision is learned "
        "online ([fdi.learning], docs/fdi.md#precision-learning; reference path only)",
    )
    run_level: RunLevel = Field(
        default="none",
        description="run-level false-alarm control: max raises the threshold to the largest "
        "normalised statistic of threshold_runs healthy runs (per-run rate ~ 1/(runs+1))",
    )
    method: DetectionMethod = Field(
        default="chebyshev",
        description="chebyshev (the paper's test) or static_spe (the earlier work's threshold "
        "ψ_s on ε_sᵀ ε_s per sensor)",
    )
    detector: DetectorName = Field(
        default="sequential",
        description="sequential (the default, docs/fdi.md#defaults): CUSUMs on each channel's "
        "whitened residual, thresholded for a per-run false-alarm rate ≤ 1/(threshold_runs + 1) "
        "(docs/fdi.md#the-sequential-test); per_step: the paper's test on each step's d²",
    )
    sequential: SequentialTest = Field(
        default_factory=SequentialTest, description="the sequential test's CUSUMs"
    )
    learning: PrecisionLearning = Field(
        default_factory=PrecisionLearning,
        description="the precision learning of recovery = 'learned'",
    )
    disturbance: DisturbanceRule = Field(
        default_factory=DisturbanceRule,
        description="disturbances told from sensor faults (docs/fdi.md#disturbances)",
    )
    tests: list[TestName] = Field(
        default_factory=lambda: list(_ALL_TESTS),
        description="the residual tests run: the controlling estimator's, F_p's, F_v's",
    )
    calibration_runs: Annotated[int, Field(ge=10, le=100000)] = Field(
        default=200, description="healthy runs for the residual moments"
    )
    threshold_runs: Annotated[int, Field(ge=10, le=100000)] = Field(
        default=200, description="further healthy runs for run_level = 'max'"
    )
    calibration: str | None = Field(
        default=None, description="a file of `ftaic calibrate`; omitted: computed on demand, cached"
    )
    kappa_mu: PositiveFloat = Field(
        default=200.0, description="learning rate κ_μ of the isolation estimators F_p and F_v"
    )
    prior: NonNegFloat = Field(
        default=1.0, description="prior precision of F_p and F_v (relative weight)"
    )
    exclusion_steps: Annotated[int, Field(ge=1)] = Field(
        default=10,
        description="steps F_p and F_v must stay silent after the controller's alarm for the "
        "camera to be isolated by exclusion",
    )
    dropout_samples: Annotated[int, Field(ge=1)] = Field(
        default=3,
        description="consecutive expected samples a channel must miss to be reported as a "
        "dropout (docs/fdi.md#dropouts); its next reading ends it",
    )
    refractory_steps: Annotated[int, Field(ge=0)] = Field(
        default=200, description="steps after an isolation during which no other isolation is made"
    )
    dominance: Annotated[float, Field(ge=1)] = Field(
        default=3.0,
        description="a channel is named if its |z| is this many times every other's (else the "
        "whole sensor)",
    )
    proprioceptive: ProprioceptiveEstimator = Field(
        default_factory=ProprioceptiveEstimator, description="F_p, proprioceptive"
    )
    visual: VisualEstimator = Field(default_factory=VisualEstimator, description="F_v, visual")
    static_thresholds: StaticThresholds = Field(
        default_factory=StaticThresholds, description="ψ_s per sensor of method = 'static_spe'"
    )
