"""Every name the library shares, defined once: sensors, fault kinds, tests, modes, options.

Each vocabulary is a tuple of names; a name's **code** is its index in that tuple, and the
compiled path carries codes where the reference path carries names (``code("sensor",
"camera") == 2``). The ``Literal`` types are what the scenario and campaign schemas accept,
so a new name added here is accepted everywhere at once. The channel numbering of the
stacked reading and residual ``[y_q, y_q̇, y_v]`` is in ``docs/conventions.md``.
"""

from __future__ import annotations

from typing import Literal, get_args

SensorName = Literal["encoder", "velocity", "camera"]
FaultKind = Literal["freeze", "bias", "drift", "gain", "noise", "dropout"]
TestName = Literal["controller", "proprioceptive", "visual"]
EstimatorName = Literal["uaic", "aic", "ukf"]
FDIMode = Literal["off", "monitor", "test", "on"]
IntegratorName = Literal["euler", "semi_implicit", "rk4"]
PredictionName = Literal["constant_velocity", "dynamics"]
BeliefStart = Literal["prediction", "previous"]
RecoveryName = Literal["channel", "sensor", "none", "learned"]
DetectionMethod = Literal["chebyshev", "static_spe"]
ThresholdForm = Literal["squared", "paper_literal", "finite_sample"]
MomentKind = Literal["time_varying", "static"]
CameraModelName = Literal["gp", "gp_table", "exact", "none"]
ActionPriorKind = Literal["none", "constant", "gravity"]

# Options of the scenario and campaign files only (no code in the compiled path). Where an
# option is a subset of a vocabulary above, the file's absence of the key stands for the rest
# (e.g. no [controller.action_prior] table is the "none" of ActionPriorKind).
RobotModelName = Literal["planar2dof", "heavy", "panda", "urdf"]
#: controller.type (the "ukf" of EstimatorName is a campaign variant's kind)
ControllerType = Literal["uaic", "aic"]
#: sensors.camera.model: the controller's observation model ("gp_table" is gp_evaluation)
CameraModelOption = Literal["gp", "exact"]
GPDesign = Literal["sobol", "uniform"]
GPEvaluation = Literal["exact", "table"]
IntegralClamp = Literal["symmetric", "upper"]
#: controller.action_prior.kind (ActionPriorKind without "none")
ActionPriorOption = Literal["constant", "gravity"]
RunLevel = Literal["none", "max"]
#: fdi.detector: the paper's per-step test, or the CUSUMs of docs/fdi.md#the-sequential-test
DetectorName = Literal["per_step", "sequential"]
#: fdi.visual.prediction: F_v's prediction x̂ (docs/fdi.md#f_vs-velocity-belief)
VisualPrediction = Literal["controller", "dynamics"]
DisturbanceKind = Literal["block"]
#: plant.engine: what steps the true arm, the internal model or MuJoCo (docs/urdf.md#mujoco-as-the-plant)
PlantEngine = Literal["internal", "mujoco"]
#: obstacles[].shape: a fixed body of MuJoCo's scene (docs/urdf.md#obstacles)
ObstacleShape = Literal["box", "sphere"]
#: plant.calibrate_on: the detector's calibration on the scenario's plant or on the model's
CalibrationPlant = Literal["plant", "model"]
#: robot.gravity_compensation_from: the angles the torque interface's G(q) is computed at, the
#: true ones (the plant without gravity) or the encoders' readings (docs/panda.md#gravity-compensation-from-the-encoders)
GravitySource = Literal["true_angles", "encoders"]
#: robot.torque_limits given by name: the model's own effort limits (a URDF's, the Panda's;
#: none for the planar presets) or none (docs/urdf.md#torque-limits)
TorqueLimitSource = Literal["model", "none"]
#: a campaign variant's kind, the onset and channels of its faults, its static thresholds
VariantKind = Literal["scenario", "ukf"]
FaultOnset = Literal["moving_or_rest"]
FaultChannels = Literal["one_or_all", "one", "all"]
StaticThresholdSource = Literal["scenario", "healthy_max"]

#: the sensors, in the order of the stacked reading [y_q, y_q̇, y_v]
SENSORS: tuple[SensorName, ...] = get_args(SensorName)
#: fault kinds of ``[[faults]]`` (docs/conventions.md, "Faults")
FAULT_KINDS: tuple[FaultKind, ...] = get_args(FaultKind)
#: the scenario key of each fault kind's parameter ([[faults]]); freeze and dropout have none
FAULT_PARAMETER: dict[str, str] = {
    "bias": "value",
    "drift": "rate",
    "gain": "value",
    "noise": "sigma",
}
#: the residual tests: the controlling estimator's, F_p's (Eq. 25) and F_v's (Eq. 26)
TESTS: tuple[TestName, ...] = get_args(TestName)
#: the controlling estimators the closed loop runs
ESTIMATORS: tuple[EstimatorName, ...] = get_args(EstimatorName)
#: what the loop does with the detector: nothing, record residuals, test, test + isolate
FDI_MODES: tuple[FDIMode, ...] = get_args(FDIMode)
INTEGRATORS: tuple[IntegratorName, ...] = get_args(IntegratorName)
PREDICTIONS: tuple[PredictionName, ...] = get_args(PredictionName)
BELIEF_STARTS: tuple[BeliefStart, ...] = get_args(BeliefStart)
RECOVERIES: tuple[RecoveryName, ...] = get_args(RecoveryName)
DETECTION_METHODS: tuple[DetectionMethod, ...] = get_args(DetectionMethod)
THRESHOLD_FORMS: tuple[ThresholdForm, ...] = get_args(ThresholdForm)
MOMENT_KINDS: tuple[MomentKind, ...] = get_args(MomentKind)
CAMERA_MODELS: tuple[CameraModelName, ...] = get_args(CameraModelName)
ACTION_PRIORS: tuple[ActionPriorKind, ...] = get_args(ActionPriorKind)

#: "no sensor isolated" and "the whole sensor" (instead of one channel) in isolation events
NO_SENSOR = -1
WHOLE_SENSOR = -1

_VOCABULARIES: dict[str, tuple[str, ...]] = {
    "sensor": SENSORS,
    "fault_kind": FAULT_KINDS,
    "test": TESTS,
    "estimator": ESTIMATORS,
    "fdi_mode": FDI_MODES,
    "integrator": INTEGRATORS,
    "prediction": PREDICTIONS,
    "belief_start": BELIEF_STARTS,
    "recovery": RECOVERIES,
    "method": DETECTION_METHODS,
    "threshold_form": THRESHOLD_FORMS,
    "moments": MOMENT_KINDS,
    "camera_model": CAMERA_MODELS,
    "action_prior": ACTION_PRIORS,
}


def code(vocabulary: str, name: str) -> int:
    """The integer code of ``name`` in ``vocabulary`` (its index), as the compiled path
    carries it; ``ValueError`` naming the allowed names for an unknown one."""
    names = _VOCABULARIES[vocabulary]
    try:
        return names.index(name)
    except ValueError:
        raise ValueError(f"unknown {vocabulary} {name!r}; expected one of {names}") from None


def name_of(vocabulary: str, value: int) -> str:
    """The name of code ``value`` in ``vocabulary`` (inverse of :func:`code`)."""
    return _VOCABULARIES[vocabulary][value]


def isolation_label(sensor: int, channel: int) -> str:
    """How an isolation reads in outputs: ``"encoder:0"``, or ``"camera"`` for the whole
    sensor (``trajectory.csv``'s ``isolated`` column)."""
    return SENSORS[sensor] + ("" if channel == WHOLE_SENSOR else f":{channel}")
