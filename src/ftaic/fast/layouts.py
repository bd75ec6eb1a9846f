"""The compiled loop's data, declared once: read-only models, per-trial state, work, outputs.

Every structure is a ``typing.NamedTuple`` of scalars and arrays: numba passes it at no run-time
cost (a struct), compiled code reads its fields by name (``model.uaic.kappa_u``) and the compile
cache keeps working. As in Pinocchio's Model/Data split, the **models** (robot, sensors, faults,
observation model, estimators, detector, tests) are constants built once per set-up by
:mod:`ftaic.fast.pack`; a **trial's state** (beliefs, precisions, counters) survives from one
segment of steps to the next; its **work** buffers are scratch, allocated once per trial
(:mod:`ftaic.fast.workspace`); its **outputs** are views of the batch's result arrays (a
length-1 step axis means "not kept"). Codes are the indices of :mod:`ftaic.vocabulary`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ftaic.diagnosis.disturbance import (  # the disturbance rule's, shared by both paths
    DisturbanceLog,
    DisturbanceModel,
    DisturbanceState,
)
from ftaic.diagnosis.dropout import DropoutLog  # the dropouts' log, shared by both paths
from ftaic.sensors.injection import FaultTable  # the faults' layout, shared by both paths

# -- robots ------------------------------------------------------------------------------


class PlanarArm(NamedTuple):
    """The planar 2-DOF arm's parameters (:class:`ftaic.robots.Planar2DOFParameters`)."""

    I1z: float
    I2z: float
    m1: float
    m2: float
    L1: float
    L2: float
    Lg1: float
    Lg2: float
    g: float
    d1: float
    d2: float


JOINT = np.dtype(
    [
        ("rotation", "f8", (3, 3)),  # placement in the parent
        ("translation", "f8", (3,)),
        ("axis", "f8", (3,)),
        ("mass", "f8"),
        ("com", "f8", (3,)),  # centre of mass in the joint's frame
        ("inertia", "f8", (3, 3)),  # rotational inertia about the centre of mass
        ("spatial_inertia", "f8", (6, 6)),  # about the joint's origin (Inertia.matrix())
        ("damping", "f8"),
        ("armature", "f8"),
    ]
)
"""One joint of a chain as Pinocchio parsed it (a structured record: one array per chain)."""


class Chain(NamedTuple):
    """A serial chain of revolute joints (:mod:`ftaic.fast.chain`): its joints, the end
    effector's frame on joint ``frame_joint``, gravity in the world."""

    n: int
    frame_joint: int
    gravity: np.ndarray  # (3,)
    joints: np.ndarray  # (n,) JOINT
    frame_rotation: np.ndarray  # (3, 3)
    frame_translation: np.ndarray  # (3,)


class RobotModel(NamedTuple):
    """The plant and the controller's dynamics model: ``kind`` 0 the planar arm, 1 a chain
    (the other field then holds a placeholder)."""

    kind: int
    planar: PlanarArm
    chain: Chain


PLANAR, CHAIN = 0, 1

# -- sensors and faults ------------------------------------------------------------------


class SensorModel(NamedTuple):
    """Noise levels, the camera's distortion (K1, K2, K3), frame period (steps) and frame
    in the base frame (rows 0-2 R_c, row 3 t_c; the identity and zero: the base frame)."""

    sigma_q: float
    sigma_dq: float
    sigma_v: float
    camera_on: bool
    camera_period: int
    distortion: np.ndarray  # (3,)
    camera_frame: np.ndarray  # (4, 3)


# -- the controller's observation model of the camera ----------------------------------


class ObservationModel(NamedTuple):
    """g_v(μ_q) and its Jacobian: ``kind`` is a code of :data:`ftaic.vocabulary.CAMERA_MODELS`
    (the GP, the tabulated GP, the exact camera map, none). GP fields: training inputs,
    weights α = K⁻¹Y, α_x = αᵀ X per output and joint, Θ = diag(1/ℓ²), σ_f², the output
    normalisation (inputs and α stored by joint and by output, contiguous over the points,
    for the vector kernel); table fields: the grid's origin, step and Hermite nodes."""

    kind: int
    distortion: np.ndarray  # (3,) of the exact camera map
    camera_frame: np.ndarray  # (4, 3) of the exact camera map: rows 0-2 R_c, row 3 t_c
    x_train_t: np.ndarray  # (n, N): the inputs by joint, contiguous over the points
    alpha_t: np.ndarray  # (m, N)
    alpha_x: np.ndarray  # (m, n, N)
    theta: np.ndarray  # (n,)
    signal_var: float
    y_mean: np.ndarray  # (m,)
    y_scale: np.ndarray  # (m,)
    table_low: np.ndarray  # (2,)
    table_step: np.ndarray  # (2,)
    table_nodes: np.ndarray  # (G, G, m, 4)


GP, GP_TABLE, EXACT_CAMERA, NO_CAMERA = 0, 1, 2, 3

# -- estimators --------------------------------------------------------------------------


class EstimatorModel(NamedTuple):
    """A belief estimator (the controlling u-AIC's, F_p's and F_v's): prediction code
    (:data:`ftaic.vocabulary.PREDICTIONS`), where the descent starts
    (:data:`~ftaic.vocabulary.BELIEF_STARTS`), its gradient steps, κ_μ and P_x."""

    prediction: int
    belief_start: int
    belief_steps: int
    kappa_mu: float
    prec_x: np.ndarray  # (2n,)


class UAICModel(NamedTuple):
    """f* (the PID on the beliefs), the action's precision P_u and step κ_u (inf: μ_u is the
    optimum), the action prior p(u) (code of :data:`ftaic.vocabulary.ACTION_PRIORS`) and
    the effort limits τ̄ (∞: none)."""

    kp: np.ndarray  # (n, n)
    kd: np.ndarray  # (n, n)
    ki: np.ndarray  # (n, n)
    i_max: np.ndarray  # (n,)
    i_clamp_upper: bool
    prec_u: np.ndarray  # (n,)
    kappa_u: float
    action_prior: int
    prior_precision: np.ndarray  # (n,)
    prior_u: np.ndarray  # (n,)
    torque_limit: np.ndarray  # (n,)


class AICModel(NamedTuple):
    """The standard AIC's step sizes, the precisions of its model prediction errors and the
    effort limits τ̄ (∞: none)."""

    kappa_mu: float
    kappa_a: float
    prec_mu: np.ndarray  # (n,)
    prec_mu_p: np.ndarray  # (n,)
    torque_limit: np.ndarray  # (n,)


class UKFModel(NamedTuple):
    """The UKF baseline: sigma-point weights, λ, diag Q, diag R and χ²_{1−α}(dof) for
    dof = 0..D (NaN at 0)."""

    Wm: np.ndarray  # (2L + 1,)
    Wc: np.ndarray  # (2L + 1,)
    lam: float
    q_diag: np.ndarray  # (2n,)
    r_diag: np.ndarray  # (D,)
    thresholds: np.ndarray  # (D + 1,)


ESTIMATOR_UAIC, ESTIMATOR_AIC, ESTIMATOR_UKF = 0, 1, 2

# -- the detector ------------------------------------------------------------------------


class ResidualTestModel(NamedTuple):
    """One residual test (controller, F_p or F_v): its channels of the stacked residual,
    the healthy moments per step (one row when static) with their whitening L⁻¹, the
    channels' standard deviations, where the Cholesky factor exists, its alarm level, and
    the bound b(n_r) its statistic is divided by for n_r = 0..d channels present
    (ResidualTest.bounds: n_r/α, or the finite-sample threshold)."""

    active: bool
    static: bool
    level: float
    channels: np.ndarray  # (d,) int64
    mean: np.ndarray  # (K | 1, d)
    cov: np.ndarray  # (K | 1, d, d)
    whiten: np.ndarray  # (K | 1, d, d)
    sd: np.ndarray  # (K | 1, d)
    ok: np.ndarray  # (K | 1,) bool
    bounds: np.ndarray  # (d + 1,) b(n_r), b(0) = b(1)


class FDIModel(NamedTuple):
    """Detection method (0 Chebyshev, 1 the static ε_sᵀε_s test, 2 the UKF's NIS test),
    recovery code (:data:`ftaic.vocabulary.RECOVERIES`), threshold form, isolation settings,
    and the isolation estimators F_p, F_v (their estimators and starting precisions; F_v's
    differs from F_p's in its prediction with ``fdi.visual.prediction = "dynamics"``)."""

    method: int
    recovery: int
    literal: bool
    alpha: float
    exclusion_steps: int
    refractory_steps: int
    dominance: float
    static_thresholds: np.ndarray  # (3,) ψ of encoder, velocity, camera
    estimator: EstimatorModel  # F_p's
    prec_p: np.ndarray  # (D,) F_p's precisions at the start
    prec_v: np.ndarray  # (D,) F_v's
    estimator_v: EstimatorModel  # F_v's
    dropout_samples: int  # consecutive expected samples missing: a dropout
    sequential: bool  # fdi.detector = "sequential" (docs/fdi.md#the-sequential-test)
    drifts: np.ndarray  # (L,) the mean CUSUMs' drifts ν
    variance_ratio: float  # λ of the variance CUSUMs
    sequential_scales: np.ndarray  # (3, L + 1, D) scale × union level per family, channel
    disturbance: DisturbanceModel  # the disturbance rule (docs/fdi.md#disturbances)


CHEBYSHEV, STATIC_SPE, NIS = 0, 1, 2
FDI_OFF, FDI_MONITOR, FDI_TEST, FDI_ON = 0, 1, 2, 3

# -- the whole loop ----------------------------------------------------------------------


class LoopConfig(NamedTuple):
    """Sizes and the run's scalars: joints n, camera coordinates m, steps, Δt, control
    delay, integrator and estimator codes, FDI mode, the streamed summary's split step
    (healthy before it), whether F is evaluated, whether the plant's torque adds the
    servo's G(ŷ_q) (gravity compensated from the encoders, :mod:`ftaic.plants.gravity`)."""

    n: int
    m: int
    n_steps: int
    dt: float
    control_delay: int
    integrator: int
    estimator: int
    fdi_mode: int
    split: int
    free_energy: bool
    gravity_from_encoders: bool


class LoopModel(NamedTuple):
    """Everything constant over a batch of trials (the arm the plant integrates is passed
    beside it: :func:`ftaic.fast.pack.pack_plant_robot`)."""

    config: LoopConfig
    robot: RobotModel
    sensors: SensorModel
    faults: FaultTable
    camera: ObservationModel
    estimator: EstimatorModel
    uaic: UAICModel
    aic: AICModel
    ukf: UKFModel
    fdi: FDIModel
    tests: tuple  # (controller, proprioceptive, visual) ResidualTestModel
    goals: np.ndarray  # (K, n) μ_d in force at each step
    blocked: np.ndarray  # (K,) bool: the block disturbance holds the arm
    sweep: np.ndarray  # (S,) levels of the streamed summary's sweep counts


# -- one trial's state (views of the batch's state arrays) -------------------------------


class PlantState(NamedTuple):
    """The simulated arm, what its sensors' faults hold, and in the last row of ``held`` the
    servo's last finite encoder reading ŷ_q (its gravity compensation from the encoders). A
    row, not a field: a first version with a field more here, a buffer more in the work space
    and the plant's robot in the model made the paper run 1.2 times as long."""

    q: np.ndarray  # (n,) true joint angles
    dq: np.ndarray  # (n,)
    held: np.ndarray  # (F + 1, max(n, m)) what each freeze holds; the last row ŷ_q (n first)
    held_set: np.ndarray  # (F,) int64: 1 once the freeze has taken its value


class ControllerState(NamedTuple):
    """The controlling estimator's belief, action, precisions and command history."""

    mu: np.ndarray  # (2n,) μ_x (u-AIC), [μ, μ′] (AIC), the UKF's corrected estimate
    mu_pp: np.ndarray  # (n,) μ″ of the AIC
    mu_u: np.ndarray  # (n,) the action: μ_u (u-AIC, UKF), u (AIC)
    iota: np.ndarray  # (n,) the PID's integral
    prec: np.ndarray  # (D,) sensory precisions [P_yq, P_yq̇, P_yv]
    commands: np.ndarray  # (delay + 1, n) commands[j] = u_{k−j} after the step's push
    u_prev: np.ndarray  # (n,) the torque applied over the last step
    ukf_x: np.ndarray  # (2n,) the UKF's belief
    ukf_P: np.ndarray  # (2n, 2n)


class DetectorState(NamedTuple):
    """The isolation estimators, the channels excluded after isolation, the counters, the
    dropout rule's runs and the sequential test's CUSUMs."""

    mu_p: np.ndarray  # (2n,) F_p's belief
    mu_v: np.ndarray  # (2n,) F_v's belief
    prec_p: np.ndarray  # (D,) F_p's precisions
    prec_v: np.ndarray  # (D,) F_v's
    excluded: np.ndarray  # (D,) bool: dropped from every test (the UKF: from its correction)
    counters: np.ndarray | np.void  # COUNTERS records: (B,) in the batch, one trial's record a view
    missing_run: np.ndarray  # (D,) int64: consecutive expected samples missing
    dropout_row: np.ndarray  # (D,) int64: the log row of the channel's open dropout, −1
    cusum: np.ndarray  # (3, 2L + 1, D) the sequential test's accumulators
    cusum_max: np.ndarray  # (3, L + 1, D) their families' running maxima
    disturbance: DisturbanceState  # the disturbance rule's (ftaic.diagnosis.disturbance)


class TrialState(NamedTuple):
    """What a trial carries from step to step (and from one segment to the next); the
    batch's state is the same layout over (B, ...) arrays."""

    plant: PlantState
    controller: ControllerState
    detector: DetectorState


# -- one trial's outputs (views of the batch's result arrays) -----------------------------


class TrajectoryOutputs(NamedTuple):
    """Per step k: the step's state, belief, applied torque, reading, F and residual (a
    first axis of length 1: not kept)."""

    q: np.ndarray  # (Kt, n)
    dq: np.ndarray
    mu_q: np.ndarray
    mu_dq: np.ndarray
    u: np.ndarray
    y_q: np.ndarray
    y_dq: np.ndarray
    y_v: np.ndarray  # (Kt, m)
    F: np.ndarray  # (Kf,)
    residual: np.ndarray  # (Kr, D)


class DetectorOutputs(NamedTuple):
    """Per step the tests' statistics and alarms, the calibration residuals, the isolation
    events kept, the streamed summary."""

    d2: np.ndarray  # (3, Kd) per test
    threshold: np.ndarray  # (3, Kd)
    normalized: np.ndarray  # (3, Kd)
    test_alarm: np.ndarray  # (3, Kd) bool
    alarm: np.ndarray  # (Kd,) bool: the detector's
    monitor_c: np.ndarray  # (Km, D) the controller's tested channels (calibration)
    monitor_p: np.ndarray  # (Km, 2n) F_p's residual
    monitor_v: np.ndarray  # (Km, m) F_v's residual
    event_step: np.ndarray  # (E,) int64: isolation events kept
    event_sensor: np.ndarray  # (E,) int64
    event_channel: np.ndarray  # (E,) int64
    event_test: np.ndarray  # (E,) int64: the test that decided (a code of TESTS)
    summary: np.ndarray  # (4, columns) the streamed summary (ftaic.diagnosis.streaming)
    dropouts: DropoutLog  # (E,) each: the dropouts kept (ftaic.diagnosis.dropout)
    monitor_d: np.ndarray  # (Km, C) the disturbance rule's residuals (calibration)
    disturbances: DisturbanceLog  # (E,) each: the disturbances kept


class TrialOutputs(NamedTuple):
    trajectory: TrajectoryOutputs
    detector: DetectorOutputs


class Observer(NamedTuple):
    """What evaluating the controller's g_v needs: the observation model, the robot (the
    exact camera map), a trial's chain work and GP kernel buffer."""

    camera: ObservationModel
    robot: RobotModel
    chain: object  # ftaic.fast.workspace.ChainWork
    gp_k: np.ndarray
