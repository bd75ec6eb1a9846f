"""The scenario's checks that need more than one field: lengths against the robot's joints and
camera coordinates, times against the run, a fault's parameter against its kind.

Each check raises the one-line ``ConfigError`` of the first problem; the order of the checks
is the order of the file's sections, so that the first problem reported is the first one met.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, NoReturn

from ftaic.config.messages import show
from ftaic.errors import ConfigError
from ftaic.robots import robot_dims
from ftaic.vocabulary import FAULT_PARAMETER

if TYPE_CHECKING:  # the schema calls these checks: a run-time import would be a cycle
    from ftaic.config.scenario_schema import Scenario


def _fail(source: str, field: str, value: Any, expected: str) -> NoReturn:
    raise ConfigError(f"{source}: {field}: got {show(value)}; {expected}")


def _missing(source: str, field: str, expected: str) -> NoReturn:
    raise ConfigError(f"{source}: {field}: required key is missing; {expected}")


def _length_ok(value: Any, allowed: tuple[int, ...]) -> bool:
    return not isinstance(value, list) or len(value) in allowed


def check_consistency(s: Scenario, source: str) -> None:
    """Checks that need more than one field: lengths against n, times against the run."""
    _check_plant(s, source)
    _check_robot_source(s, source)
    _check_gravity_source(s, source)
    n, m = robot_dims(s.robot)
    _check_run(s, source, n)
    _check_torque_limits(s, source, n)
    _check_precisions(s, source, n, m)
    _check_pid(s, source, n)
    _check_action(s, source, n)
    _check_camera(s, source, n)
    _check_camera_placement(s, source, m)
    _check_targets(s, source, n)
    _check_faults(s, source, {"encoder": n, "velocity": n, "camera": m})
    _check_disturbances(s, source)
    _check_obstacles(s, source)
    _check_learning(s, source)


def _check_learning(s: Scenario, source: str) -> None:
    """Precision learning whitens the u-AIC's innovation with the Chebyshev tests' moments."""
    if s.fdi.recovery != "learned" or not s.fdi.enabled:
        return
    if s.controller.type != "uaic" or s.fdi.method != "chebyshev":
        _fail(source, "fdi.recovery", s.fdi.recovery,
              "'learned' needs controller.type = 'uaic' and fdi.method = 'chebyshev' (it "
              "learns on the tests' z-scores): set recovery to channel, sensor or none")  # fmt: skip
    needed = ["proprioceptive"] + (["controller"] if s.sensors.camera.enabled else [])
    if any(t not in s.fdi.tests for t in needed):
        _fail(source, "fdi.tests", s.fdi.tests,
              f"recovery = 'learned' learns on the {' and '.join(needed)} tests: add them")  # fmt: skip


def _check_plant(s: Scenario, source: str) -> None:
    """MuJoCo compiles a URDF: the arm must be one (the Panda preset or robot.model = 'urdf')."""
    if s.plant.engine == "mujoco" and s.robot.model not in ("panda", "urdf"):
        _fail(source, "plant.engine", s.plant.engine,
              f"MuJoCo needs a URDF arm, not robot.model = {s.robot.model!r}: set robot.model "
              "= 'panda' or 'urdf', or plant.engine = 'internal'")  # fmt: skip
    error = s.plant.model_error
    for name in ("mass", "inertia", "damping"):
        if getattr(error, name) > 0 and s.plant.engine != "mujoco":
            _fail(source, f"plant.model_error.{name}", getattr(error, name),
                  "expected 0 with plant.engine = 'internal' (the internal plant is the "
                  "controller's own model): set plant.engine = 'mujoco'")  # fmt: skip


#: the ``[robot]`` fields only a URDF arm takes (a preset leaves them unset, and its
#: calibration key leaves them out: :func:`ftaic.diagnosis.calibration.calibration_key`)
URDF_FIELDS = ("urdf", "end_effector", "locked_joints", "armature")


def _check_robot_source(s: Scenario, source: str) -> None:
    """A URDF arm names its file and end effector, and both exist; a preset takes no URDF field."""
    robot = s.robot
    if robot.model != "urdf":
        for name in URDF_FIELDS:
            if getattr(robot, name) not in (None, []):
                _fail(source, f"robot.{name}", getattr(robot, name),
                      "expected it only with model = 'urdf' (remove it, or set model = 'urdf')")  # fmt: skip
        return
    from ftaic.robots.urdf import urdf_frame_exists

    try:
        robot_dims(robot)
        if robot.end_effector is None:
            _missing(source, "robot.end_effector",
                     "give the frame the camera sees, a link or frame of the URDF")  # fmt: skip
        if not urdf_frame_exists(robot.urdf or "", robot.end_effector):
            _fail(source, "robot.end_effector", robot.end_effector,
                  f"expected a link or frame of {robot.urdf}")  # fmt: skip
    except ConfigError as exc:
        message = str(exc)
        raise ConfigError(message if message.startswith(source) else f"{source}: {message}"
                          ) from None  # fmt: skip


def _check_gravity_source(s: Scenario, source: str) -> None:
    """Compensating from the encoders is a way of compensating: it needs the compensation on."""
    robot = s.robot
    if robot.gravity_compensation_from == "encoders" and not robot.gravity_compensation:
        _fail(source, "robot.gravity_compensation_from", robot.gravity_compensation_from,
              "expected it only with robot.gravity_compensation = true (set that, or remove "
              "gravity_compensation_from)")  # fmt: skip


def _check_torque_limits(s: Scenario, source: str, n: int) -> None:
    """Limits given as numbers: one per joint, each > 0 (inf: that joint unlimited)."""
    limits = s.robot.torque_limits
    if isinstance(limits, str):
        return
    if not _length_ok(limits, (n,)):
        _fail(source, "robot.torque_limits", limits,
              f"expected {n} values (one per joint), 'model' or 'none'")  # fmt: skip
    if not all(x > 0 for x in limits):
        _fail(source, "robot.torque_limits", limits,
              "expected every limit > 0 (N·m); use inf for a joint without one")  # fmt: skip


def _check_run(s: Scenario, source: str, n: int) -> None:
    """At least one step and one target; the initial state has a value per joint."""
    sim = s.simulation
    if s.n_steps < 1:
        _fail(
            source,
            "simulation.duration",
            sim.duration,
            f"expected at least one step of dt = {sim.dt} s (duration >= dt)",
        )
    if not s.targets:
        _missing(source, "targets", "add a [[targets]] table with t = 0.0 and q = [<q1>, <q2>]")
    for name in ("q0", "dq0"):
        value = getattr(s.robot, name)
        if len(value) != n:
            unit = "angles (rad)" if name == "q0" else "velocities (rad/s)"
            _fail(source, f"robot.{name}", value, f"expected a list of {n} joint {unit}")
        if not all(math.isfinite(x) for x in value):
            _fail(source, f"robot.{name}", value, "expected finite numbers")


def _check_precisions(s: Scenario, source: str, n: int, m: int) -> None:
    """One precision, or one per channel (the prior: per state of the controller)."""
    prec = s.controller.precision
    for name, allowed in (
        ("encoder", (n,)),
        ("velocity", (n,)),
        ("camera", (m,)),
        ("action", (n,)),
    ):
        if not _length_ok(getattr(prec, name), allowed):
            per = "image coordinate" if name == "camera" else "joint"
            _fail(
                source,
                f"controller.precision.{name}",
                getattr(prec, name),
                f"expected a number >= 0 or a list of {allowed[0]} numbers >= 0 (one per {per})",
            )
    uaic = s.controller.type == "uaic"
    prior_len = (2 * n,) if uaic else (n,)
    if not _length_ok(prec.prior, prior_len):
        _fail(
            source,
            "controller.precision.prior",
            prec.prior,
            f"expected a number >= 0 or a list of {prior_len[0]} numbers >= 0 for the "
            f"{s.controller.type} ({'q then dq' if uaic else 'one per joint'})",
        )


def _check_pid(s: Scenario, source: str, n: int) -> None:
    """Gains: a number, n numbers or an n×n matrix; integral limits: n numbers >= 0."""
    pid = s.controller.pid
    for name in ("kp", "kd", "ki"):
        value = getattr(pid, name)
        ok = not isinstance(value, list) or (
            len(value) == n
            and (
                all(not isinstance(v, list) for v in value)
                or all(isinstance(v, list) and len(v) == n for v in value)
            )
        )
        if not ok:
            _fail(
                source,
                f"controller.pid.{name}",
                value,
                f"expected a number, a list of {n} numbers or a {n}x{n} matrix",
            )
    if not _length_ok(pid.i_max, (n,)):
        _fail(
            source,
            "controller.pid.i_max",
            pid.i_max,
            f"expected a number >= 0 or a list of {n} numbers >= 0 (integral limits, rad·s)",
        )
    i_max = pid.i_max if isinstance(pid.i_max, list) else [pid.i_max]
    if any(x is not None and x < 0 for x in i_max):
        _fail(source, "controller.pid.i_max", pid.i_max, "expected limits >= 0")


def _check_action(s: Scenario, source: str, n: int) -> None:
    """The action prior's torques and precision; the AIC has no state prediction."""
    ap = s.controller.action_prior
    if ap is not None:
        if ap.kind == "constant" and ap.u is None:
            _missing(
                source,
                "controller.action_prior.u",
                f"kind = 'constant' needs u = [<u1>, <u2>] ({n} torques, N·m)",
            )
        if ap.u is not None and len(ap.u) != n:
            _fail(
                source, "controller.action_prior.u", ap.u, f"expected a list of {n} torques (N·m)"
            )
        if not _length_ok(ap.precision, (n,)):
            _fail(
                source,
                "controller.action_prior.precision",
                ap.precision,
                f"expected a number or a list of {n} numbers",
            )
    if s.controller.type == "aic" and s.controller.prediction != "constant_velocity":
        _fail(
            source,
            "controller.prediction",
            s.controller.prediction,
            "the AIC has no state prediction; remove the key or use type = 'uaic'",
        )


def _check_camera(s: Scenario, source: str, n: int) -> None:
    """The GP's training box(es), and a frame rate of at most one frame per step."""
    cam, dt = s.sensors.camera, s.simulation.dt
    if cam.gp_box[0] >= cam.gp_box[1]:
        _fail(source, "sensors.camera.gp_box", cam.gp_box, "expected [low, high] with low < high")
    if cam.gp_box_joints is not None:
        boxes = cam.gp_box_joints
        if len(boxes) != n or any(lo >= hi for lo, hi in boxes):
            _fail(
                source,
                "sensors.camera.gp_box_joints",
                boxes,
                f"expected {n} boxes [low, high] (rad), one per joint, each with low < high",
            )
    if cam.rate_hz is not None:
        period = 1.0 / (cam.rate_hz * dt)
        if period < 1 - 1e-9:
            _fail(
                source,
                "sensors.camera.rate_hz",
                cam.rate_hz,
                f"expected at most 1/dt = {1 / dt:g} Hz",
            )


def _check_camera_placement(s: Scenario, source: str, m: int) -> None:
    """A camera placement (position, rpy) is of a 3-D arm's camera: a planar arm's is fixed."""
    cam = s.sensors.camera
    for name in ("position", "rpy"):
        value = getattr(cam, name)
        if value is not None and m != 3:
            _fail(source, f"sensors.camera.{name}", value,
                  f"a camera placement needs a 3-D arm (robot.model = 'panda' or 'urdf'), not "
                  f"robot.model = {s.robot.model!r}: remove the key")  # fmt: skip


def _check_targets(s: Scenario, source: str, n: int) -> None:
    """Goals of n finite angles, in increasing time within the run, the first at t = 0."""
    duration = s.simulation.duration
    last = -1.0
    for i, tgt in enumerate(s.targets):
        if len(tgt.q) != n:
            _fail(source, f"targets[{i}].q", tgt.q, f"expected a list of {n} joint angles (rad)")
        if not all(math.isfinite(x) for x in tgt.q):
            _fail(source, f"targets[{i}].q", tgt.q, "expected finite joint angles (rad)")
        if tgt.t >= duration:
            _fail(
                source,
                f"targets[{i}].t",
                tgt.t,
                f"expected a time before the end of the run ({duration} s)",
            )
        if tgt.t <= last and i > 0:
            _fail(
                source,
                f"targets[{i}].t",
                tgt.t,
                f"expected targets in increasing time order (after targets[{i - 1}].t = {last})",
            )
        last = tgt.t
    if s.step_of(s.targets[0].t) != 0:
        _fail(
            source,
            "targets[0].t",
            s.targets[0].t,
            "expected the first target at t = 0.0 (the goal in force from the start)",
        )


def _check_faults(s: Scenario, source: str, dims: dict[str, int]) -> None:
    """Times within the run, channels of the sensor, the kind's parameter, a camera to hit."""
    duration = s.simulation.duration
    what = {"value": "a number", "rate": "a rate per s", "sigma": "a std. dev. >= 0"}
    for i, f in enumerate(s.faults):
        if f.t_start >= duration:
            _fail(
                source,
                f"faults[{i}].t_start",
                f.t_start,
                f"expected a time within the run (< {duration} s)",
            )
        if f.t_end is not None and not (f.t_start < f.t_end <= duration):
            _fail(
                source,
                f"faults[{i}].t_end",
                f.t_end,
                f"expected t_start ({f.t_start} s) < t_end <= duration ({duration} s); "
                "omit t_end for a fault until the end of the run",
            )
        if f.channels is not None:
            bad = [c for c in f.channels if c >= dims[f.sensor]]
            if bad or not f.channels:
                _fail(
                    source,
                    f"faults[{i}].channels",
                    f.channels,
                    f"expected indices 0..{dims[f.sensor] - 1} of the {f.sensor}",
                )
        need = FAULT_PARAMETER.get(f.kind)
        if need is not None and getattr(f, need) is None:
            _missing(
                source,
                f"faults[{i}].{need}",
                f"a '{f.kind}' fault needs it: add {need} = <{what[need]}>",
            )
        if f.sensor == "camera" and not s.sensors.camera.enabled:
            _fail(
                source,
                f"faults[{i}].sensor",
                f.sensor,
                "the camera is disabled (sensors.camera.enabled = false); "
                "set it to true or remove this fault",
            )


def _check_disturbances(s: Scenario, source: str) -> None:
    """Disturbances start within the run."""
    duration = s.simulation.duration
    for i, d in enumerate(s.disturbances):
        if d.t_start >= duration:
            _fail(
                source,
                f"disturbances[{i}].t_start",
                d.t_start,
                f"expected a time within the run (< {duration} s)",
            )


def _check_obstacles(s: Scenario, source: str) -> None:
    """Obstacles live in MuJoCo's scene; a box has three half-lengths, a sphere one radius."""
    for i, o in enumerate(s.obstacles):
        if s.plant.engine != "mujoco":
            _fail(source, f"obstacles[{i}]", o.shape,
                  "obstacles need MuJoCo's contacts: set plant.engine = 'mujoco' (the internal "
                  "plant has no contacts; its collision is [[disturbances]] kind = 'block')")  # fmt: skip
        want = 3 if o.shape == "box" else 1
        if len(o.size) != want:
            _fail(source, f"obstacles[{i}].size", o.size,
                  "expected [a, b, c], a box's three half-lengths (m)" if want == 3
                  else "expected [r], a sphere's radius (m)")  # fmt: skip
