"""The scenario file's schema (docs/scenario-format.md): one pydantic model per section, every field described.

Field names are a contract: fields may be added, never renamed. Units: angles rad, positions m,
times s, torques N·m. The checks that need more than one field (lengths against the robot's
joints, times against the run) are in :mod:`ftaic.config.scenario_checks`; the error messages'
tables in :mod:`ftaic.config.messages`.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import Field, ValidationError, field_validator

from ftaic.config.fdi_schema import FDI
from ftaic.config.fields import (
    Matrix,
    NonNegFloat,
    PositiveFloat,
    ScalarOrVector,
    Section,
    Vector,
    _Pair,
)
from ftaic.config.merge import deep_merge
from ftaic.config.messages import (
    SCENARIO_HINTS,
    SCENARIO_REQUIRED,
    ErrorRules,
    format_validation_error,
    not_a_table,
)
from ftaic.config.plant_schema import Obstacle, Plant
from ftaic.config.toml_io import model_to_toml
from ftaic.errors import ConfigError
from ftaic.vocabulary import (
    TESTS,
    ActionPriorOption,
    BeliefStart,
    CameraModelOption,
    ControllerType,
    DisturbanceKind,
    FaultKind,
    GPDesign,
    GPEvaluation,
    GravitySource,
    IntegralClamp,
    IntegratorName,
    PredictionName,
    RobotModelName,
    SensorName,
    TestName,
    TorqueLimitSource,
)

#: every test, the default of ``fdi.tests``
_ALL_TESTS: tuple[TestName, ...] = TESTS

_Section = Section


class Simulation(Section):
    """``[simulation]``: the run's length, time step, seed and plant integration (docs/conventions.md#time-stepping)."""

    duration: PositiveFloat = Field(default=20.0, description="length of the run (s)")
    dt: PositiveFloat = Field(default=0.001, description="time step of plant and controller (s)")
    seed: Annotated[int, Field(ge=0)] = Field(
        default=1, description="seed of the run's random draws (same seed, same results)"
    )
    integrator: IntegratorName = Field(
        default="euler",
        description="plant integration: euler (the authors'; q from the old velocity), "
        "semi_implicit (q from the new velocity) or rk4",
    )
    control_delay_steps: Annotated[int, Field(ge=0, le=100)] = Field(
        default=1,
        description="steps between computing a torque and applying it: 1 (the authors') "
        "applies u_(k-1) during step k, 0 applies u_k within step k",
    )


class RobotSection(Section):
    """``[robot]``: the arm and its initial state."""

    model: RobotModelName = Field(
        default="planar2dof",
        description="preset arm: planar2dof (docs/conventions.md#the-planar-arm), heavy (its 5 kg link set), panda "
        "(7 joints; needs the panda extra) or urdf (any serial arm: robot.urdf, docs/urdf.md)",
    )
    urdf: str | None = Field(
        default=None,
        description="with model = 'urdf': a URDF file (relative paths from the scenario file) or "
        "the name of an example-robot-data URDF, e.g. ur5_robot or xarm7 (docs/urdf.md)",
    )
    end_effector: str | None = Field(
        default=None, description="with model = 'urdf': the frame whose origin the camera sees"
    )
    locked_joints: list[str] = Field(
        default_factory=list,
        description="with model = 'urdf': joints fixed at 0 (e.g. a gripper's fingers)",
    )
    armature: ScalarOrVector | None = Field(
        default=None,
        description="with model = 'urdf': reflected rotor inertia added to M's diagonal "
        "(kg·m²), a number or one per joint; omitted: 0 (a URDF has none)",
    )
    gravity_compensation: bool = Field(
        default=False, description="the torque interface adds G(q) to the command (as the Panda's)"
    )
    gravity_compensation_from: GravitySource = Field(
        default="true_angles",
        description="with gravity_compensation = true, the angles G is computed at: true_angles "
        "(the plant is the arm without gravity) or encoders (the plant has gravity and the "
        "interface adds G(y_q) of the step's encoder reading, faults included; "
        "docs/panda.md#gravity-compensation-from-the-encoders)",
    )
    torque_limits: TorqueLimitSource | Vector = Field(
        default="model",
        description="the largest |u| the torque interface passes, per joint (N·m): model (the "
        "URDF's effort limits, the Panda's; none for the planar presets), none, or one "
        "number per joint; the action μ_u is saturated there in every path "
        "(docs/urdf.md#torque-limits)",
    )
    q0: Vector = Field(
        default_factory=lambda: [-math.pi / 2, 0.0],
        description="initial joint angles, one per joint (rad, from the horizontal)",
    )
    dq0: Vector = Field(
        default_factory=lambda: [0.0, 0.0], description="initial joint velocities (rad/s)"
    )


class Encoder(Section):
    """``[sensors.encoder]``: the joint encoders, y_q = q + noise."""

    sigma: NonNegFloat = Field(
        default=1e-3, description="standard deviation of the encoder noise (rad); 0: noise-free"
    )


class Velocity(Section):
    """``[sensors.velocity]``: the joint velocity sensors, y_q̇ = q̇ + noise."""

    sigma: NonNegFloat = Field(
        default=1e-3, description="standard deviation of the velocity noise (rad/s); 0: noise-free"
    )


class Camera(Section):
    """``[sensors.camera]``: the camera seeing the end effector, and the controller's model of
    it (a GP fitted to camera readings, docs/conventions.md#gp-camera-model, or the exact map)."""

    enabled: bool = Field(default=True, description="read the camera (false: no camera)")
    sigma: NonNegFloat = Field(
        default=0.01, description="standard deviation of the camera noise (m); 0: noise-free"
    )
    distortion: Annotated[Vector, Field(min_length=3, max_length=3)] = Field(
        default_factory=lambda: [-1.5e-3, 5e-6, 0.0],
        description="radial distortion [K1, K2, K3]: p_d = p (1 + K1 r² + K2 r⁴ + K3 r⁶), r in m",
    )
    rate_hz: PositiveFloat | None = Field(
        default=None,
        description="frame rate (Hz), the reading missing between frames; omitted: a frame "
        "every step",
    )
    position: Annotated[Vector, Field(min_length=3, max_length=3)] | None = Field(
        default=None,
        description="[x, y, z]: the camera frame's origin t_c in the base frame (m), a 3-D arm "
        "only; the reading is distort(R_cᵀ (p − t_c)); omitted: the base's origin",
    )
    rpy: Annotated[Vector, Field(min_length=3, max_length=3)] | None = Field(
        default=None,
        description="[roll, pitch, yaw]: the camera frame's orientation in the base frame (rad, "
        "as URDF: R_c = Rz(yaw) Ry(pitch) Rx(roll); optical axis z, image plane x, y), a 3-D "
        "arm only; omitted: the base's axes",
    )
    model: CameraModelOption = Field(
        default="gp",
        description="observation model of the controller: the fitted GP (paper) or the exact "
        "camera map",
    )
    gp_points: Annotated[int, Field(ge=10, le=5000)] = Field(
        default=512, description="number N of the GP's training configurations"
    )
    gp_design: GPDesign = Field(
        default="sobol",
        description="how the training configurations fill the box: a scrambled Sobol sequence "
        "or uniform draws",
    )
    gp_seed: Annotated[int, Field(ge=0)] = Field(
        default=12345, description="seed of the GP's training configurations and readings"
    )
    gp_box: Annotated[Vector, _Pair] = Field(
        default_factory=lambda: [-math.pi / 2 - 0.3, math.pi / 2 + 0.3],
        description="[low, high] of every joint in the GP's training box (rad)",
    )
    gp_box_joints: list[Annotated[Vector, _Pair]] | None = Field(
        default=None,
        description="one [low, high] per joint (rad), overriding gp_box: the task's workspace "
        "of an arm with many joints, where one box for all would waste the training points",
    )
    gp_restarts: Annotated[int, Field(ge=0, le=50)] = Field(
        default=3, description="restarts of the marginal-likelihood fit of the GP's hyperparameters"
    )
    gp_sigma: NonNegFloat | None = Field(
        default=None, description="noise of the GP's training readings (m); omitted: sigma"
    )
    gp_evaluation: GPEvaluation = Field(
        default="exact",
        description="how the fitted GP is evaluated: exact (Eq. 14, N kernel terms) or table "
        "(bicubic interpolation on a grid over gp_box; two joints; error in docs)",
    )
    gp_table_points: Annotated[int, Field(ge=8, le=2048)] = Field(
        default=128, description="grid points per joint of gp_evaluation = 'table' (a square grid)"
    )


class Sensors(Section):
    """``[sensors]``: the three sensors (docs/conventions.md#sensors)."""

    encoder: Encoder = Field(default_factory=Encoder, description="the joint encoders (y_q)")
    velocity: Velocity = Field(default_factory=Velocity, description="the velocity sensors (y_q̇)")
    camera: Camera = Field(default_factory=Camera, description="the camera (y_v)")


class Precision(Section):
    """``[controller.precision]``: the precisions of the free energy's terms, relative weights
    (a number for every channel, or one per channel)."""

    encoder: ScalarOrVector = Field(
        default=1.0, description="P_yq of the encoder prediction errors: one, or one per joint"
    )
    velocity: ScalarOrVector = Field(
        default=1.0, description="P_yq̇ of the velocity prediction errors: one, or one per joint"
    )
    camera: ScalarOrVector = Field(
        default=1.0, description="P_yv of the camera prediction errors: one, or one per coordinate"
    )
    prior: ScalarOrVector = Field(
        default=1.0,
        description="P_x of the u-AIC (length 1 or 2n: q then q̇); P_μ and P_μ′ of the AIC "
        "(length 1 or n)",
    )
    action: ScalarOrVector = Field(
        default=1.0, description="P_u of the u-AIC's action prediction error: one, or one per joint"
    )

    @field_validator("encoder", "velocity", "camera", "prior", "action")
    @classmethod
    def _non_negative(cls, v: ScalarOrVector) -> ScalarOrVector:
        values = v if isinstance(v, list) else [v]
        if any(x < 0 or not math.isfinite(x) for x in values):
            raise ValueError("precisions are relative weights: expected finite numbers >= 0")
        return v


class PID(Section):
    """``[controller.pid]``: f*, the u-AIC's goal steering, a PID on the beliefs (docs/conventions.md#u-aic):
    u = K_p (μ_d − μ_q) + K_d (q̇_d − μ_q̇) + K_i ι. Gains are a number, one per joint (a
    diagonal) or an n×n matrix. The UKF baseline drives the same PID."""

    kp: float | Vector | Matrix | None = Field(
        default=None,
        description="proportional gain K_p (N·m/rad); omitted: the robot's (docs/urdf.md#defaults)",
    )
    kd: float | Vector | Matrix | None = Field(
        default=None,
        description="derivative gain K_d (N·m·s/rad); omitted: the robot's",
    )
    ki: float | Vector | Matrix | None = Field(
        default=None, description="integral gain K_i (N·m/(rad·s)); omitted: the robot's"
    )
    i_max: float | Vector | None = Field(
        default=None,
        description="limit ι_max of the integral ι of μ_d − μ_q (rad·s): a number or one per "
        "joint; omitted: the robot's",
    )
    i_clamp: IntegralClamp = Field(
        default="symmetric",
        description="symmetric clips ι to [−i_max, i_max]; upper only from above (the authors')",
    )


class ActionPriorSection(Section):
    """``[controller.action_prior]``: a feed-forward prior p(u) = N(u_ff, P_ff⁻¹) on the u-AIC's
    action; without this table there is none."""

    kind: ActionPriorOption = Field(
        default="constant", description="u_ff: constant (the torques u) or gravity (G(μ_d))"
    )
    u: Vector | None = Field(
        default=None, description="u_ff of kind = 'constant', one torque per joint (N·m)"
    )
    precision: ScalarOrVector = Field(
        default=1.0, description="P_ff, relative to P_u: a weight, or one per joint"
    )


class Controller(Section):
    """``[controller]``: the active inference controller (docs/conventions.md#u-aic, docs/conventions.md#standard-aic)."""

    type: ControllerType = Field(
        default="uaic",
        description="uaic: the paper's unbiased AIC; aic: the standard AIC (Pezzato et al. 2020)",
    )
    kappa_mu: PositiveFloat = Field(
        default=200.0,
        description="learning rate κ_μ of the belief's gradient step (dt·κ_μ·λ_max(H) < 2)",
    )
    kappa_u: float | Literal["inf"] = Field(
        default="inf",
        description="learning rate κ_u of the u-AIC's action; \"inf\" (the authors'): μ_u = f*",
    )
    kappa_a: PositiveFloat = Field(
        default=500.0, description="learning rate κ_a of the AIC's action"
    )
    prediction: PredictionName = Field(
        default="constant_velocity",
        description="the u-AIC's state prediction x̂: constant_velocity (Eq. 12, the paper) "
        "or dynamics (the robot model with the applied torque)",
    )
    belief_start: BeliefStart = Field(
        default="prediction",
        description="each step's gradient descent starts at the prediction x̂ (then the "
        "residual is the innovation) or at the previous belief (the authors' C++)",
    )
    belief_steps: Annotated[int, Field(ge=1, le=1000)] = Field(
        default=1, description="gradient steps on the free energy per sample"
    )
    precision: Precision = Field(
        default_factory=Precision, description="precisions of the free energy's terms"
    )
    pid: PID = Field(default_factory=PID, description="the goal-steering PID f* of the u-AIC")
    action_prior: ActionPriorSection | None = Field(
        default=None, description="a feed-forward prior on the action (u-AIC); omitted: none"
    )

    @field_validator("kappa_u")
    @classmethod
    def _kappa_u_positive(cls, v: float | str) -> float | str:
        if not isinstance(v, str) and not v > 0:
            raise ValueError('expected a number > 0 or "inf"')
        return v


class Target(Section):
    """``[[targets]]``: one goal of the schedule, held from its time to the next target's."""

    t: NonNegFloat = Field(description="time from which the goal holds (s)")
    q: Vector = Field(description="the goal μ_d, one joint angle per joint (rad)")


class FaultSection(Section):
    """``[[faults]]``: one sensor fault between the true measurement and the controller
    (docs/conventions.md#faults-and-disturbances); several may overlap."""

    sensor: SensorName = Field(description="the faulty sensor")
    kind: FaultKind = Field(
        description="freeze (holds its value), bias (+ value), drift (+ rate·(t − t_start)), "
        "gain (× value), noise (+ noise of std. dev. sigma), dropout (no reading)"
    )
    channels: list[Annotated[int, Field(ge=0)]] | None = Field(
        default=None, description="0-based channels of the sensor that the fault hits; omitted: all"
    )
    t_start: NonNegFloat = Field(description="onset (s)")
    t_end: NonNegFloat | None = Field(default=None, description="end (s); omitted: end of the run")
    value: float | None = Field(
        default=None, description="offset of a bias (rad, rad/s or m), factor of a gain"
    )
    rate: float | None = Field(default=None, description="slope of a drift (rad/s, rad/s² or m/s)")
    sigma: NonNegFloat | None = Field(
        default=None, description="std. dev. of a noise fault's extra noise (rad, rad/s or m)"
    )


class Disturbance(Section):
    """``[[disturbances]]``: a ``block`` (the authors' collision) holds the arm still, q̇ = 0,
    during the steps with t_start ≤ t_k < t_start + duration."""

    kind: DisturbanceKind = Field(description="block: the arm is held still")
    t_start: NonNegFloat = Field(description="onset (s)")
    duration: PositiveFloat = Field(description="duration (s)")


class Scenario(Section):
    """A scenario file: everything one run needs (docs/conventions.md#scenario-files). Load it with
    :func:`ftaic.scenario.load_scenario`."""

    name: str = Field(default="scenario", description="name of the scenario (in outputs and plots)")
    description: str = Field(default="", description="free text")
    simulation: Simulation = Field(
        default_factory=Simulation, description="length, time step, seed and integration"
    )
    plant: Plant = Field(default_factory=Plant, description="the simulated arm's engine")
    robot: RobotSection = Field(default_factory=RobotSection, description="the arm")
    sensors: Sensors = Field(default_factory=Sensors, description="the sensors")
    controller: Controller = Field(default_factory=Controller, description="the controller")
    targets: list[Target] = Field(
        default_factory=list,
        min_length=1,
        description="the goal schedule: at least one, in increasing time, the first at t = 0",
    )
    faults: list[FaultSection] = Field(default_factory=list, description="the sensor faults")
    disturbances: list[Disturbance] = Field(default_factory=list, description="the disturbances")
    obstacles: list[Obstacle] = Field(
        default_factory=list, description="fixed boxes and spheres the arm can hit (MuJoCo plant)"
    )
    fdi: FDI = Field(default_factory=FDI, description="fault detection, isolation and recovery")

    # -- convenience -------------------------------------------------------------------
    @property
    def n_steps(self) -> int:
        return round(self.simulation.duration / self.simulation.dt)

    def step_of(self, t: float) -> int:
        """Event time → step index, once (docs/conventions.md#event-times)."""
        return round(t / self.simulation.dt)

    def to_toml(self) -> str:
        return model_to_toml(self)

    def updated(self, changes: dict[str, Any]) -> Scenario:
        """A validated copy with nested changes, e.g. ``{"sensors": {"camera": {"sigma": 0}}}``."""
        data = deep_merge(self.model_dump(), changes)
        return scenario_from_dict(data, source="<updated>")


#: the scenario's error messages (ftaic.config.messages)
SCENARIO_ERRORS = ErrorRules(root=Scenario, hints=SCENARIO_HINTS, required=SCENARIO_REQUIRED)


def scenario_from_dict(data: dict, source: str = "<dict>") -> Scenario:
    """Validate a scenario given as a dict (``source`` names it in the messages): the
    schema, then the cross-field checks (:mod:`ftaic.config.scenario_checks`)."""
    from ftaic.config.scenario_checks import check_consistency

    if not isinstance(data, dict):
        raise ConfigError(not_a_table(source, data))
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, source, data, SCENARIO_ERRORS)) from None
    check_consistency(scenario, source)
    return scenario
