"""From a validated scenario to the objects of a run: robot, sensors, controller, schedule."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ftaic.diagnosis.disturbance import QUIET_STEPS, DisturbanceSettings
from ftaic.diagnosis.fdi import Calibration, FDISettings, FDISystem
from ftaic.diagnosis.isolation import IsolationSettings
from ftaic.errors import ConfigError
from ftaic.gp import GPSettings, TabulatedGP, fitted_camera_model
from ftaic.inference import (
    AIC,
    UAIC,
    ActionPrior,
    AICSettings,
    CameraModel,
    PIDGains,
    SensoryPrecision,
    UAICSettings,
)
from ftaic.inference.estimator import EstimatorSettings
from ftaic.robots import Robot, robot_from_section
from ftaic.scenario import Scenario, as_vector, scenario_gp_box
from ftaic.sensors import DistortedCamera, ScheduledFault, SensorSuite


@dataclass(frozen=True)
class RunSetup:
    """Everything a closed-loop run needs, built once from a scenario."""

    scenario: Scenario
    robot: Robot
    sensors: SensorSuite
    controller: Any  # UAIC | AIC | the UKF baseline (with_ukf)
    precision: SensoryPrecision
    goals: np.ndarray  # (K, n): μ_d in force at each step
    blocked: np.ndarray  # (K,) bool: the `block` disturbance holds the arm
    n_steps: int
    fdi: Any = None  # FDISystem | the UKF's NISDetector | None

    def for_scenario(self, s: Scenario) -> RunSetup:
        """The same robot, controller, camera model and detector on another scenario that
        differs only in its seed, targets, faults and disturbances (campaign trials): no GP,
        controller or calibration is rebuilt."""
        sensors, goals, blocked = schedule(s, self.robot)
        return replace(
            self, scenario=s, sensors=sensors, goals=goals, blocked=blocked, n_steps=s.n_steps
        )

    def with_calibration(self, calibration: Calibration | None) -> RunSetup:
        """The same set-up with the detector's healthy moments (``None``: uncalibrated)."""
        return replace(self, fdi=build_fdi(self.scenario, self.robot, self.controller, calibration))

    def with_ukf(self, settings=None) -> RunSetup:  # noqa: ANN001 - a UKFSettings
        """The UKF baseline in place of the u-AIC (:mod:`ftaic.baselines.ukf_estimator`):
        the filter (default :class:`~ftaic.baselines.ukf.UKFSettings`) with the u-AIC's PID
        and camera model, and its NIS test at the detector's α, recovery, refractory rest
        and dominance (none when the scenario has no detector)."""
        from ftaic.baselines.ukf import UKFSettings
        from ftaic.baselines.ukf_estimator import NISDetector, UKFController

        if not isinstance(self.controller, UAIC):
            raise ConfigError("the UKF baseline uses the u-AIC's PID: the set-up needs a u-AIC")
        if self.scenario.fdi.enabled and self.scenario.fdi.recovery == "learned":
            raise ConfigError("fdi.recovery: got 'learned'; the UKF baseline's NIS test "
                              "recovers by zeroing: set recovery to channel, sensor or none")  # fmt: skip
        ctrl = UKFController(settings or UKFSettings(), self.controller, self.robot)
        detector = None
        if self.fdi is not None:
            fs = self.fdi.settings
            detector = NISDetector(fs.alpha, fs.recovery, fs.refractory_steps,
                                   fs.isolation.dominance, self.robot.n, self.robot.task_dim)  # fmt: skip
        return replace(self, controller=ctrl, fdi=detector)


def placement(value: list[float] | None) -> tuple[float, float, float] | None:
    """A ``[sensors.camera]`` position or rpy as a tuple (None when left out)."""
    return None if value is None else tuple(value)  # type: ignore[return-value]


def plant_camera(s: Scenario, robot: Robot) -> DistortedCamera:
    """The exact camera map of ``[sensors.camera]``: its distortion and placement."""
    cam = s.sensors.camera
    return DistortedCamera(robot, tuple(cam.distortion), placement(cam.position),  # type: ignore[arg-type]
                           placement(cam.rpy))  # fmt: skip


def build_camera_model(s: Scenario, robot: Robot) -> CameraModel | None:
    cam = s.sensors.camera
    if not cam.enabled:
        return None
    distortion = tuple(cam.distortion)
    if cam.model == "exact":
        return plant_camera(s, robot)
    low, high = gp_box(s, robot)
    settings = GPSettings(
        n_points=cam.gp_points,
        design=cam.gp_design,
        box_low=low,
        box_high=high,
        seed=cam.gp_seed,
        sigma=cam.sigma if cam.gp_sigma is None else cam.gp_sigma,
        distortion=distortion,  # type: ignore[arg-type]
        restarts=cam.gp_restarts,
        robot_key=robot_key(s),
        camera_position=placement(cam.position),
        camera_rpy=placement(cam.rpy),
    )
    model = fitted_camera_model(robot, settings)
    if cam.gp_evaluation == "table":
        if robot.n != 2:
            raise ConfigError(
                "sensors.camera.gp_evaluation: 'table' is for two joints; use 'exact'"
            )
        return TabulatedGP.build(model, low, high, cam.gp_table_points)
    return model


def pid_gains(s: Scenario, robot: Robot) -> dict[str, Any]:
    """``[controller.pid]``'s gains, each one left out taken from the robot: the planar
    arms' tuning, a Pinocchio arm's critically damped PD (docs/urdf.md#defaults)."""
    from ftaic.robots import pid_with_defaults

    pid = s.controller.pid
    given = {k: getattr(pid, k) for k in ("kp", "kd", "ki", "i_max")}
    return pid_with_defaults(given, s.robot, robot)


def gp_box(
    s: Scenario, robot: Robot, goals: list[list[float]] | None = None
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The GP's training box: the scenario's, or a URDF arm's task box (docs/urdf.md#defaults)
    over q0 and ``goals`` (default the scenario's targets; a campaign gives its goals' box)
    within the robot's joint limits."""
    from ftaic.robots.urdf import task_gp_box

    if s.robot.model == "urdf" and s.sensors.camera.gp_box_joints is None:
        limits = robot.position_limits  # type: ignore[attr-defined]
        goals = [t.q for t in s.targets] if goals is None else goals
        return task_gp_box(s.robot.q0, goals, limits)
    return scenario_gp_box(s)


def robot_key(s: Scenario) -> str:
    """What names the arm's kinematics in the GP cache: the preset, or the URDF's content,
    locked joints and end effector."""
    from ftaic.robots.urdf import find_urdf, urdf_digest

    r = s.robot
    if r.model != "urdf":
        return r.model
    return f"urdf-{urdf_digest(find_urdf(r.urdf or ''))}-{r.end_effector}-{'+'.join(r.locked_joints)}"


def torque_limit(s: Scenario, robot: Robot) -> np.ndarray | None:
    """τ̄ of ``robot.torque_limits``, one per joint (∞: none); None when no joint has one."""
    given = s.robot.torque_limits
    if given == "none":
        return None
    limits = robot.torque_limits if given == "model" else np.asarray(given, dtype=float)
    return None if np.all(np.isinf(limits)) else limits


def build_controller(
    s: Scenario, robot: Robot, camera: CameraModel | None, free_energy: bool = True
) -> UAIC | AIC:
    c, n, dt = s.controller, robot.n, s.simulation.dt
    m = robot.task_dim
    if c.type == "aic":
        prior = as_vector(c.precision.prior, n)
        return AIC(
            AICSettings(
                n=n,
                camera_dim=m,
                dt=dt,
                kappa_mu=c.kappa_mu,
                kappa_a=c.kappa_a,
                prec_mu=prior,
                prec_mu_p=prior.copy(),
                torque_limit=torque_limit(s, robot),
            ),
            camera,
        )
    gains = pid_gains(s, robot)
    pid = PIDGains(
        kp=PIDGains.as_matrix(gains["kp"], n),
        kd=PIDGains.as_matrix(gains["kd"], n),
        ki=PIDGains.as_matrix(gains["ki"], n),
        i_max=as_vector(gains["i_max"], n),
        i_clamp=c.pid.i_clamp,
    )
    action_prior = None
    if c.action_prior is not None:
        action_prior = ActionPrior(
            kind=c.action_prior.kind,
            precision=as_vector(c.action_prior.precision, n),
            u=None if c.action_prior.u is None else np.asarray(c.action_prior.u, dtype=float),
        )
    settings = UAICSettings(
        n=n,
        camera_dim=m,
        dt=dt,
        pid=pid,
        kappa_mu=c.kappa_mu,
        kappa_u=float("inf") if c.kappa_u == "inf" else float(c.kappa_u),
        prec_x=as_vector(c.precision.prior, 2 * n),
        prec_u=as_vector(c.precision.action, n),
        prediction=c.prediction,
        belief_start=c.belief_start,
        belief_steps=c.belief_steps,
        control_delay_steps=s.simulation.control_delay_steps,
        integrator=s.simulation.integrator,
        action_prior=action_prior,
        torque_limit=torque_limit(s, robot),
    )
    return UAIC(settings, camera, robot, free_energy=free_energy)


def schedule(s: Scenario, robot: Robot) -> tuple[SensorSuite, np.ndarray, np.ndarray]:
    """What changes from run to run of one set-up: the sensors with their scheduled faults,
    the goal in force at each step and the steps the `block` disturbance holds the arm."""
    n, dt, steps = robot.n, s.simulation.dt, s.n_steps
    cam = s.sensors.camera
    faults = tuple(
        ScheduledFault(
            sensor=f.sensor,
            kind=f.kind,
            channels=tuple(f.channels)
            if f.channels is not None
            else tuple(range(robot.task_dim if f.sensor == "camera" else n)),
            k_start=s.step_of(f.t_start),
            k_end=steps if f.t_end is None else s.step_of(f.t_end),
            value=0.0 if f.value is None else f.value,
            rate=0.0 if f.rate is None else f.rate,
            sigma=0.0 if f.sigma is None else f.sigma,
        )
        for f in s.faults
    )
    sensors = SensorSuite(
        robot=robot,
        dt=dt,
        sigma_q=s.sensors.encoder.sigma,
        sigma_dq=s.sensors.velocity.sigma,
        sigma_v=cam.sigma,
        camera=plant_camera(s, robot) if cam.enabled else None,
        camera_period=camera_period(s),
        faults=faults,
    )
    goals = np.empty((steps, n))
    for tgt in s.targets:
        goals[s.step_of(tgt.t) :] = tgt.q
    blocked = np.zeros(steps, dtype=bool)
    for d in s.disturbances:
        k0 = s.step_of(d.t_start)
        blocked[k0 : s.step_of(d.t_start + d.duration)] = True
    return sensors, goals, blocked


def build_run(s: Scenario, source: str = "scenario", free_energy: bool = True) -> RunSetup:
    """Build and check a run; an unstable gradient step is a ConfigError
    (docs/conventions.md#stability-of-the-belief-step).

    ``free_energy=False`` skips evaluating F each step (Monte Carlo runs that need only
    residuals and trajectories; the u-AIC then records F as NaN)."""
    robot = robot_from_section(s.robot)
    n, steps = robot.n, s.n_steps
    camera_model = build_camera_model(s, robot)
    controller = build_controller(s, robot, camera_model, free_energy)
    p = s.controller.precision
    precision = SensoryPrecision.uniform(n, robot.task_dim, p.encoder, p.velocity, p.camera)
    stability = controller.stability_number(robot.max_task_jacobian_gram_eigenvalue(), precision)
    if stability >= 2.0:
        raise ConfigError(
            f"{source}: controller.kappa_mu: got {s.controller.kappa_mu!r}; the belief gradient "
            f"step is unstable (dt·kappa_mu·lambda_max(H) = {stability:.2f} >= 2): lower "
            "kappa_mu, dt or the precisions"
        )
    if stability >= 1.0:
        warnings.warn(
            f"{source}: dt·kappa_mu·lambda_max(H) = {stability:.2f} >= 1: the belief update "
            "oscillates; lower kappa_mu or the precisions",
            stacklevel=2,
        )
    sensors, goals, blocked = schedule(s, robot)
    setup = RunSetup(s, robot, sensors, controller, precision, goals, blocked, steps)
    if s.fdi.enabled:
        setup = setup.with_calibration(None)
    return setup


def fdi_settings(s: Scenario) -> FDISettings:
    f = s.fdi
    st = f.static_thresholds
    return FDISettings(
        alpha=f.alpha,
        moments=f.moments,
        threshold_form=f.threshold_form,
        recovery=f.recovery,
        run_level=f.run_level,
        tests=tuple(f.tests),
        isolation=IsolationSettings(exclusion_steps=f.exclusion_steps, dominance=f.dominance),
        refractory_steps=f.refractory_steps,
        method=f.method,
        static_thresholds=(st.encoder, st.velocity, st.camera),
        kappa_mu=f.kappa_mu,
        prop_encoder=f.proprioceptive.encoder,
        prop_velocity=f.proprioceptive.velocity,
        visual_camera=f.visual.camera,
        visual_prediction=f.visual.prediction,
        prior=f.prior,
        dropout_samples=f.dropout_samples,
        detector=f.detector,
        sequential_drifts=tuple(f.sequential.drifts),
        variance_ratio=f.sequential.variance_ratio,
        scale_quantile=f.sequential.scale_quantile,
        disturbance=disturbance_settings(s),
    )


def disturbance_settings(s: Scenario) -> DisturbanceSettings | None:
    """``[fdi.disturbance]`` when it is enabled (docs/fdi.md#disturbances)."""
    d = s.fdi.disturbance
    if not d.enabled:
        return None
    quiet = d.quiet_steps
    if quiet is None:  # docs/fdi.md#disturbances: per-step moments do not outlast one
        quiet = QUIET_STEPS if s.fdi.moments == "static" else s.n_steps + 1
    return DisturbanceSettings(d.observer_bandwidth, d.window, d.lookback_steps,
                               d.decision_steps, quiet)  # fmt: skip


def camera_period(s: Scenario) -> int:
    """Steps between camera frames (1: every step)."""
    rate = s.sensors.camera.rate_hz
    return 1 if rate is None else max(1, round(1.0 / (rate * s.simulation.dt)))


def build_fdi(
    s: Scenario, robot: Robot, controller: UAIC | AIC, calibration: Calibration | None
) -> FDISystem:
    """The FDI of a scenario; F_p and F_v predict as the controller does (u-AIC) or with
    constant velocity (AIC), F_v with the dynamics if ``fdi.visual.prediction = "dynamics"``."""
    c = s.controller
    n, m, dt = robot.n, robot.task_dim, s.simulation.dt
    est = EstimatorSettings(
        n=n,
        camera_dim=m,
        dt=dt,
        prediction=c.prediction if c.type == "uaic" else "constant_velocity",
        belief_start=c.belief_start,
        belief_steps=c.belief_steps,
        integrator=s.simulation.integrator,
    )
    return FDISystem(
        fdi_settings(s),
        est,
        controller.camera,
        robot,
        n,
        m,
        s.sensors.camera.enabled,
        calibration,
        camera_period(s),
    )
