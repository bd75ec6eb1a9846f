"""From a :class:`~ftaic.sim.build.RunSetup` to the compiled loop's read-only model, by name.

Each ``pack_*`` reads the public settings of one component and fills one layout of
:mod:`ftaic.fast.layouts`; :data:`NOT_PACKED` lists every settings field the compiled loop
does not read, with the reason; :data:`PACKED` names where each field it reads goes
(``tests/test_fast_pack.py`` fails when a settings field is in neither, and when changing a
packed field leaves its layout field unchanged).
Components the run does not have are packed as placeholders of the right types.
"""

from __future__ import annotations

import numpy as np

from ftaic import vocabulary as V
from ftaic.diagnosis.disturbance import disturbance_model
from ftaic.fast.chain import pack_chain
from ftaic.fast.layouts import (
    CHAIN,
    CHEBYSHEV,
    ESTIMATOR_AIC,
    ESTIMATOR_UAIC,
    ESTIMATOR_UKF,
    JOINT,
    NIS,
    PLANAR,
    STATIC_SPE,
    AICModel,
    Chain,
    EstimatorModel,
    FDIModel,
    LoopConfig,
    LoopModel,
    ObservationModel,
    PlanarArm,
    ResidualTestModel,
    RobotModel,
    SensorModel,
    UAICModel,
    UKFModel,
)
from ftaic.plants.gravity import compensates_from_encoders, plant_robot
from ftaic.sensors.injection import fault_table

#: every field of the settings the packers read → the LoopModel field it is packed into
PACKED: dict[str, str] = {
    "UAICSettings.pid": "uaic.kp",
    "UAICSettings.kappa_mu": "estimator.kappa_mu",
    "UAICSettings.kappa_u": "uaic.kappa_u",
    "UAICSettings.prec_x": "estimator.prec_x",
    "UAICSettings.prec_u": "uaic.prec_u",
    "UAICSettings.prediction": "estimator.prediction",
    "UAICSettings.belief_start": "estimator.belief_start",
    "UAICSettings.belief_steps": "estimator.belief_steps",
    "UAICSettings.action_prior": "uaic.action_prior",
    "UAICSettings.torque_limit": "uaic.torque_limit",
    "PIDGains.kp": "uaic.kp",
    "PIDGains.kd": "uaic.kd",
    "PIDGains.ki": "uaic.ki",
    "PIDGains.i_max": "uaic.i_max",
    "PIDGains.i_clamp": "uaic.i_clamp_upper",
    "ActionPrior.kind": "uaic.action_prior",
    "ActionPrior.precision": "uaic.prior_precision",
    "ActionPrior.u": "uaic.prior_u",
    "AICSettings.kappa_mu": "aic.kappa_mu",
    "AICSettings.kappa_a": "aic.kappa_a",
    "AICSettings.prec_mu": "aic.prec_mu",
    "AICSettings.prec_mu_p": "aic.prec_mu_p",
    "AICSettings.torque_limit": "aic.torque_limit",
    "EstimatorSettings.kappa_mu": "estimator.kappa_mu",
    "EstimatorSettings.prec_x": "estimator.prec_x",
    "EstimatorSettings.prediction": "estimator.prediction",
    "EstimatorSettings.belief_start": "estimator.belief_start",
    "EstimatorSettings.belief_steps": "estimator.belief_steps",
    "FDISettings.alpha": "fdi.alpha",
    "FDISettings.threshold_form": "fdi.literal",
    "FDISettings.recovery": "fdi.recovery",
    "FDISettings.isolation": "fdi.exclusion_steps",
    "FDISettings.refractory_steps": "fdi.refractory_steps",
    "FDISettings.method": "fdi.method",
    "FDISettings.static_thresholds": "fdi.static_thresholds",
    "FDISettings.kappa_mu": "fdi.estimator.kappa_mu",
    "FDISettings.prop_encoder": "fdi.prec_p",
    "FDISettings.prop_velocity": "fdi.prec_p",
    "FDISettings.visual_camera": "fdi.prec_v",
    "FDISettings.visual_prediction": "fdi.estimator_v.prediction",
    "FDISettings.prior": "fdi.estimator.prec_x",
    "FDISettings.dropout_samples": "fdi.dropout_samples",
    "FDISettings.detector": "fdi.sequential",
    "FDISettings.sequential_drifts": "fdi.drifts",
    "FDISettings.variance_ratio": "fdi.variance_ratio",
    "FDISettings.disturbance": "fdi.disturbance.enabled",
    "DisturbanceSettings.observer_bandwidth": "fdi.disturbance.gain_q",
    "DisturbanceSettings.window": "fdi.disturbance.window",
    "DisturbanceSettings.lookback_steps": "fdi.disturbance.lookback",
    "DisturbanceSettings.decision_steps": "fdi.disturbance.decision_steps",
    "DisturbanceSettings.quiet_steps": "fdi.disturbance.quiet_steps",
    "IsolationSettings.exclusion_steps": "fdi.exclusion_steps",
    "IsolationSettings.dominance": "fdi.dominance",
    "UKFSettings.alpha": "ukf.Wm",
    "UKFSettings.beta": "ukf.Wc",
    "UKFSettings.kappa": "ukf.lam",
    "UKFSettings.process_std_q": "ukf.q_diag",
    "UKFSettings.process_std_dq": "ukf.q_diag",
    "UKFSettings.sigma_q": "ukf.r_diag",
    "UKFSettings.sigma_dq": "ukf.r_diag",
    "UKFSettings.sigma_v": "ukf.r_diag",
    "SensorSuite.sigma_q": "sensors.sigma_q",
    "SensorSuite.sigma_dq": "sensors.sigma_dq",
    "SensorSuite.sigma_v": "sensors.sigma_v",
    "SensorSuite.camera": "sensors.camera_on",
    "SensorSuite.camera_period": "sensors.camera_period",
    "SensorSuite.faults": "faults.kind",
}

#: the settings fields the compiled loop does not read, and why
NOT_PACKED: dict[str, str] = {
    "UAICSettings.n": "the sizes come from the robot",
    "UAICSettings.camera_dim": "the sizes come from the robot",
    "UAICSettings.dt": "the loop's Δt is the scenario's (the same value)",
    "UAICSettings.control_delay_steps": "the loop's delay is the scenario's (the same value)",
    "UAICSettings.integrator": "the loop's integrator is the scenario's (the same value)",
    "EstimatorSettings.n": "the sizes come from the robot",
    "EstimatorSettings.camera_dim": "the sizes come from the robot",
    "EstimatorSettings.dt": "the loop's Δt is the scenario's (the same value)",
    "EstimatorSettings.integrator": "the loop's integrator is the scenario's (the same value)",
    "AICSettings.n": "the sizes come from the robot",
    "AICSettings.camera_dim": "the sizes come from the robot",
    "AICSettings.dt": "the loop's Δt is the scenario's (the same value)",
    "FDISettings.moments": "the calibrated moments carry their kind (ResidualTest.moments)",
    "FDISettings.run_level": "applied in each test's level (ResidualTest.level)",
    "FDISettings.tests": "the active tests are the calibrated ones (FDISystem.tests)",
    "FDISettings.scale_quantile": "a calibration setting: the packed scales carry it "
    "(FDISystem.sequential_scales)",
    "SensorSuite.robot": "packed as the robot (pack_robot)",
    "SensorSuite.dt": "the loop's Δt is the scenario's (the same value)",
}


def pack_robot(robot) -> RobotModel:  # noqa: ANN001 - a ftaic.robots.Robot
    """The planar arm's parameters or a Pinocchio chain; ``ValueError`` for a robot the
    compiled path cannot run."""
    from ftaic.robots import Planar2DOF

    if isinstance(robot, Planar2DOF):
        if robot.task_dim != 2:
            raise ValueError("the planar arm's camera sees 2 coordinates")
        p = robot.params
        arm = PlanarArm(p.I1z, p.I2z, p.m1, p.m2, p.L1, p.L2, p.Lg1, p.Lg2, p.g, p.d1, p.d2)
        return RobotModel(PLANAR, arm, _no_chain())
    from ftaic.robots.pinocchio_robot import PinocchioRobot

    if isinstance(robot, PinocchioRobot):
        if robot.task_dim != 3:
            raise ValueError("the fast path's chains have a 3-D end effector (task_dim = 3)")
        return RobotModel(CHAIN, PlanarArm(*([0.0] * 11)), pack_chain(robot))
    raise ValueError("the fast path runs the planar arm and Pinocchio serial chains")


def _no_chain() -> Chain:
    """The placeholder chain of the planar arm."""
    return Chain(0, 0, np.zeros(3), np.zeros(0, dtype=JOINT), np.zeros((3, 3)), np.zeros(3))


def pack_observation(camera, n: int, m: int) -> ObservationModel:  # noqa: ANN001
    """The controller's camera model: a TabulatedGP, a GPCameraModel, the exact
    DistortedCamera, or None."""
    from ftaic.gp import GPCameraModel, TabulatedGP
    from ftaic.sensors.camera import DistortedCamera, camera_frame

    exact = camera.exact if isinstance(camera, TabulatedGP) else camera
    if isinstance(camera, TabulatedGP):
        kind, table = V.code("camera_model", "gp_table"), (camera.low, camera.step, camera.nodes)
    else:
        table = (np.zeros(2), np.ones(2), np.zeros((2, 2, m, 4)))
        kind = V.code("camera_model", "gp" if isinstance(camera, GPCameraModel) else "none")
    distortion, frame = np.zeros(3), camera_frame(None, None)
    if isinstance(camera, DistortedCamera):
        kind, distortion = V.code("camera_model", "exact"), np.asarray(camera.distortion, float)
        frame = camera.frame
    if isinstance(exact, GPCameraModel):
        gp = (np.ascontiguousarray(exact.x_train.T), np.ascontiguousarray(exact.alpha.T),
              np.ascontiguousarray(exact.alpha_x), exact.theta, float(exact.signal_var),
              exact.y_mean, exact.y_scale)  # fmt: skip
    else:
        gp = (np.zeros((n, 1)), np.zeros((m, 1)), np.zeros((m, n, 1)), np.zeros(n), 0.0,
              np.zeros(m), np.zeros(m))  # fmt: skip
    return ObservationModel(kind, distortion, frame, *gp, *table)


def pack_sensors(sensors, distortion) -> SensorModel:  # noqa: ANN001 - a SensorSuite
    """Noise levels, the camera's distortion, frame period and frame (the base frame
    without a camera)."""
    from ftaic.sensors.camera import camera_frame

    return SensorModel(
        sensors.sigma_q,
        sensors.sigma_dq,
        sensors.sigma_v,
        sensors.camera is not None,
        sensors.camera_period,
        np.asarray(distortion, dtype=float),
        camera_frame(None, None) if sensors.camera is None else sensors.camera.frame,
    )


def pack_estimator(settings) -> EstimatorModel:  # noqa: ANN001 - an EstimatorSettings
    """A belief estimator's prediction, starting point, steps, κ_μ and P_x."""
    return EstimatorModel(
        V.code("prediction", settings.prediction),
        V.code("belief_start", settings.belief_start),
        int(settings.belief_steps),
        float(settings.kappa_mu),
        np.asarray(settings.prec_x, dtype=float),
    )


def pack_uaic(settings, n: int, ukf: bool = False) -> UAICModel:  # noqa: ANN001
    """f*'s gains, P_u, κ_u, the action prior and τ̄ of a UAICSettings (``ukf``: the UKF
    baseline's u = f*, no prior and κ_u = ∞)."""
    pid, prior = settings.pid, None if ukf else settings.action_prior
    kind = "none" if prior is None else prior.kind
    zeros = np.zeros(n)
    return UAICModel(
        pid.kp,
        pid.kd,
        pid.ki,
        np.asarray(pid.i_max, dtype=float),
        pid.i_clamp == "upper",
        np.asarray(settings.prec_u, dtype=float),
        float("inf") if ukf else float(settings.kappa_u),
        V.code("action_prior", kind),
        zeros if prior is None else np.asarray(prior.precision, dtype=float),
        zeros if prior is None or prior.u is None else np.asarray(prior.u, dtype=float),
        packed_torque_limit(settings.torque_limit, n),
    )


def packed_torque_limit(limit, n: int) -> np.ndarray:  # noqa: ANN001 - (n,) or None
    """τ̄ as n finite-or-∞ floats (None: ∞ everywhere, no limit)."""
    if limit is None:
        return np.full(n, np.inf)
    packed = np.asarray(limit, dtype=float).reshape(-1)
    if packed.shape != (n,) or np.isnan(packed).any() or (packed <= 0).any():
        raise ValueError(f"torque_limit: expected {n} limits > 0, got {packed}")
    return packed


def pack_aic(settings) -> AICModel:  # noqa: ANN001 - an AICSettings
    n = len(settings.prec_mu)
    return AICModel(
        float(settings.kappa_mu),
        float(settings.kappa_a),
        np.asarray(settings.prec_mu, dtype=float),
        np.asarray(settings.prec_mu_p, dtype=float),
        packed_torque_limit(settings.torque_limit, n),
    )


def pack_ukf(settings, alpha: float, n: int, m: int) -> UKFModel:  # noqa: ANN001
    """The UKF's weights, λ, diag Q, diag R and χ²_{1−α}(dof) for dof = 0..D."""
    from ftaic.baselines.ukf import nis_threshold

    Wm, Wc = settings.weights(2 * n)
    thresholds = np.array([nis_threshold(d, alpha) for d in range(2 * n + m + 1)])
    return UKFModel(Wm, Wc, float(settings.lam(2 * n)), settings.process_noise_diag(n),
                    settings.measurement_noise_diag(n, m), thresholds)  # fmt: skip


def no_test() -> ResidualTestModel:
    """An inactive test (placeholder arrays of the right types)."""
    return ResidualTestModel(False, False, 1.0, np.zeros(1, dtype=np.int64), np.zeros((1, 1)),
                             np.zeros((1, 1, 1)), np.zeros((1, 1, 1)), np.zeros((1, 1)),
                             np.zeros(1, dtype=np.bool_), np.ones(2))  # fmt: skip


def pack_test(test) -> ResidualTestModel:  # noqa: ANN001 - a ResidualTest
    """A calibrated residual test: channels, moments, whitening, σ, level, and the bound
    b(n_r) of its threshold form for n_r = 0..d (computed here by the reference's
    ResidualTest.bounds, so the compiled loop only looks it up)."""
    mo = test.moments
    return ResidualTestModel(
        True,
        mo.kind == "static",
        float(test.level),
        np.asarray(test.channels, dtype=np.int64),
        mo.mean,
        mo.cov,
        test.whiten,
        test.sd,
        np.isfinite(test.chol[:, 0, 0]),
        np.ascontiguousarray(test.bounds(np.arange(len(test.channels) + 1)), dtype=float),
    )


def pack_detector(setup, fdi_mode: str) -> tuple[FDIModel, tuple]:  # noqa: ANN001
    """The detector (FDISystem, or the UKF baseline's NIS test) and its three tests; a
    placeholder when the run has none or ``fdi_mode`` is "off"."""
    n, m = setup.robot.n, setup.robot.task_dim
    D = 2 * n + m
    fdi = setup.fdi if fdi_mode != "off" else None
    placeholder = EstimatorModel(0, 0, 1, 0.0, np.ones(2 * n))
    tests = (no_test(), no_test(), no_test())
    if fdi is None or not hasattr(fdi, "est_p"):  # none, or the UKF's NIS test
        recovery = V.code("recovery", fdi.recovery) if fdi is not None else 0
        alpha = fdi.alpha if fdi is not None else 0.05
        refractory = fdi.refractory_steps if fdi is not None else 0
        dominance = fdi.dominance if fdi is not None else 1.0
        model = FDIModel(NIS if fdi is not None else CHEBYSHEV, recovery, False, alpha, 0,
                         refractory, dominance, np.zeros(3), placeholder, np.zeros(D),
                         np.zeros(D), placeholder, 0, False, np.zeros(1), 2.0,
                         np.zeros((3, 2, D)),
                         disturbance_model(None, None, np.zeros(1), 2.0, 1.0, n, m))  # fmt: skip
        return model, tests
    fs = fdi.settings
    prec_p = np.concatenate([np.full(n, fs.prop_encoder), np.full(n, fs.prop_velocity),
                             np.zeros(m)])  # fmt: skip
    prec_v = np.concatenate([np.zeros(2 * n), np.full(m, fs.visual_camera)])
    model = FDIModel(
        STATIC_SPE if fs.method == "static_spe" else CHEBYSHEV,
        V.code("recovery", fs.recovery),
        fs.threshold_form == "paper_literal",
        float(fs.alpha),
        int(fs.isolation.exclusion_steps),
        int(fs.refractory_steps),
        float(fs.isolation.dominance),
        np.asarray(fs.static_thresholds, dtype=float),
        pack_estimator(fdi.est_p.settings),
        prec_p,
        prec_v,
        pack_estimator((fdi.est_v or fdi.est_p).settings),
        int(fs.dropout_samples),
        bool(fdi.sequential),
        np.array(fdi.drifts, dtype=float),
        float(fs.variance_ratio),
        np.ascontiguousarray(fdi.sequential_scales, dtype=float),
        fdi.rule.model,
    )
    packed = [pack_test(fdi.tests[name]) if name in fdi.tests else no_test() for name in V.TESTS]
    if fdi_mode == "monitor":  # the controller's monitored channels
        channels = np.asarray(fdi.channels["controller"], dtype=np.int64)
        packed[V.code("test", "controller")] = no_test()._replace(channels=channels)
    return model, tuple(packed)


def controller_code(controller) -> int:  # noqa: ANN001
    """The estimator code of a setup's controller (u-AIC, AIC or the UKF baseline)."""
    return {"uaic": ESTIMATOR_UAIC, "aic": ESTIMATOR_AIC, "ukf": ESTIMATOR_UKF}[controller.kind]


def pack_controller(setup) -> tuple[EstimatorModel, UAICModel, AICModel, UKFModel]:  # noqa: ANN001
    """The controlling estimator's layouts (the others as placeholders)."""
    ctrl, n, m = setup.controller, setup.robot.n, setup.robot.task_dim
    zn, znn = np.zeros(n), np.zeros((n, n))
    no_limit = packed_torque_limit(None, n)
    no_uaic = UAICModel(znn, znn, znn, zn, False, np.ones(n), float("inf"), 0, zn, zn, no_limit)
    no_aic = AICModel(0.0, 0.0, zn, zn, no_limit)
    no_ukf = UKFModel(np.zeros(1), np.zeros(1), 0.0, np.zeros(2 * n), np.zeros(2 * n + m),
                      np.zeros(1))  # fmt: skip
    if ctrl.kind == "uaic":
        return pack_estimator(ctrl.estimator.settings), pack_uaic(ctrl.settings, n), no_aic, no_ukf
    if ctrl.kind == "aic":
        est = EstimatorModel(0, 0, 1, float(ctrl.settings.kappa_mu), np.ones(2 * n))
        return est, no_uaic, pack_aic(ctrl.settings), no_ukf
    est = EstimatorModel(0, 0, 1, 0.0, np.ones(2 * n))
    alpha = setup.fdi.alpha if setup.fdi is not None else 0.05
    return est, pack_uaic(ctrl.uaic, n, ukf=True), no_aic, pack_ukf(ctrl.settings, alpha, n, m)


def pack_plant_robot(setup) -> RobotModel:  # noqa: ANN001
    """The arm the plant integrates: the controller's (``LoopModel.robot``), but with gravity
    when compensated from the encoders (:func:`ftaic.plants.gravity.plant_robot`). Passed
    beside the model, not in it: a field more in the model slowed the planar loop."""
    return pack_robot(plant_robot(setup.scenario.robot, setup.robot))


def pack_model(setup, fdi_mode: str, split: int, sweep: np.ndarray) -> LoopModel:  # noqa: ANN001
    """The whole loop's model for ``setup`` run in ``fdi_mode``."""
    s, robot, ctrl = setup.scenario, setup.robot, setup.controller
    n, m = robot.n, robot.task_dim
    estimator, uaic, aic, ukf = pack_controller(setup)
    fdi, tests = pack_detector(setup, fdi_mode)
    free_energy = ctrl.kind == "aic" or (ctrl.kind == "uaic" and ctrl.free_energy)
    config = LoopConfig(
        n, m, setup.n_steps, float(s.simulation.dt), int(s.simulation.control_delay_steps),
        V.code("integrator", s.simulation.integrator), controller_code(ctrl),
        V.code("fdi_mode", fdi_mode), int(split), bool(free_energy),
        compensates_from_encoders(s.robot),
    )  # fmt: skip
    return LoopModel(
        config=config,
        robot=pack_robot(robot),
        sensors=pack_sensors(setup.sensors, s.sensors.camera.distortion),
        faults=fault_table(setup.sensors.faults, n, m),
        camera=pack_observation(ctrl.camera, n, m),
        estimator=estimator,
        uaic=uaic,
        aic=aic,
        ukf=ukf,
        fdi=fdi,
        tests=tests,
        goals=np.ascontiguousarray(setup.goals, dtype=float),
        blocked=np.ascontiguousarray(setup.blocked, dtype=np.bool_),
        sweep=np.asarray(sweep, dtype=float),
    )
