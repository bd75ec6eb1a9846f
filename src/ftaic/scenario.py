"""Scenario files (SPEC §10): a validated description of one run, loaded from TOML.

Field names are a contract: fields may be added, never renamed. Every error is one line that
names the file, the field path, the value received and what is expected (``ConfigError``).
"""

from __future__ import annotations

import difflib
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import tomli_w
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from ftaic.errors import ConfigError
from ftaic.robots import ROBOT_DIMS

#: finite (a duration, step or time of inf or nan is always a mistake)
PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Vector = list[float]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class Simulation(_Section):
    duration: PositiveFloat = 20.0
    dt: PositiveFloat = 0.001
    seed: Annotated[int, Field(ge=0)] = 1
    integrator: Literal["euler", "semi_implicit", "rk4"] = "euler"
    control_delay_steps: Annotated[int, Field(ge=0, le=100)] = 1


class RobotSection(_Section):
    model: Literal["planar2dof", "heavy", "panda"] = "planar2dof"
    #: the torque interface adds G(q) to the command (the Panda's does; see robots.make_robot)
    gravity_compensation: bool = False
    q0: Vector = Field(default_factory=lambda: [-math.pi / 2, 0.0])
    dq0: Vector = Field(default_factory=lambda: [0.0, 0.0])


class Encoder(_Section):
    sigma: NonNegFloat = 1e-3


class Velocity(_Section):
    sigma: NonNegFloat = 1e-3


class Camera(_Section):
    enabled: bool = True
    sigma: NonNegFloat = 0.01
    distortion: Annotated[Vector, Field(min_length=3, max_length=3)] = Field(
        default_factory=lambda: [-1.5e-3, 5e-6, 0.0]
    )
    #: camera frame rate; None: a frame every step
    rate_hz: PositiveFloat | None = None
    #: observation model of the controller: the fitted GP (paper) or the exact camera map
    model: Literal["gp", "exact"] = "gp"
    gp_points: Annotated[int, Field(ge=10, le=5000)] = 512
    gp_design: Literal["sobol", "uniform"] = "sobol"
    gp_seed: Annotated[int, Field(ge=0)] = 12345
    gp_box: Annotated[Vector, Field(min_length=2, max_length=2)] = Field(
        default_factory=lambda: [-math.pi / 2 - 0.3, math.pi / 2 + 0.3]
    )
    #: one [low, high] box per joint (rad), overriding gp_box: the task's workspace of an
    #: arm with many joints, where one box for all of them would waste the training points
    gp_box_joints: list[Annotated[Vector, Field(min_length=2, max_length=2)]] | None = None
    gp_restarts: Annotated[int, Field(ge=0, le=50)] = 3
    #: noise of the GP's training readings; None: the camera's sigma
    gp_sigma: NonNegFloat | None = None
    #: how the fitted GP is evaluated: "exact" (Eq. 14, N kernel terms) or "table"
    #: (bicubic interpolation on a gp_table_points² grid over gp_box; error in docs)
    gp_evaluation: Literal["exact", "table"] = "exact"
    gp_table_points: Annotated[int, Field(ge=8, le=2048)] = 128


class Sensors(_Section):
    encoder: Encoder = Field(default_factory=Encoder)
    velocity: Velocity = Field(default_factory=Velocity)
    camera: Camera = Field(default_factory=Camera)


ScalarOrVector = float | list[float]


class Precision(_Section):
    encoder: ScalarOrVector = 1.0
    velocity: ScalarOrVector = 1.0
    camera: ScalarOrVector = 1.0
    #: P_x of the u-AIC (length 1 or 2n); P_μ and P_μ′ of the AIC (length 1 or n)
    prior: ScalarOrVector = 1.0
    #: P_u, the precision of the action prediction error (u-AIC)
    action: ScalarOrVector = 1.0

    @field_validator("encoder", "velocity", "camera", "prior", "action")
    @classmethod
    def _non_negative(cls, v: ScalarOrVector) -> ScalarOrVector:
        values = v if isinstance(v, list) else [v]
        if any(x < 0 or not math.isfinite(x) for x in values):
            raise ValueError("precisions are relative weights: expected finite numbers >= 0")
        return v


Matrix = list[list[float]]


class PID(_Section):
    kp: float | Vector | Matrix = Field(default_factory=lambda: [600.0, 300.0])
    kd: float | Vector | Matrix = Field(default_factory=lambda: [40.0, 20.0])
    ki: float | Vector | Matrix = Field(default_factory=lambda: [1500.0, 800.0])
    i_max: float | Vector = Field(default_factory=lambda: [0.2, 0.1])
    i_clamp: Literal["symmetric", "upper"] = "symmetric"


class ActionPriorSection(_Section):
    kind: Literal["constant", "gravity"] = "constant"
    u: Vector | None = None
    precision: ScalarOrVector = 1.0


class Controller(_Section):
    type: Literal["uaic", "aic"] = "uaic"
    kappa_mu: PositiveFloat = 200.0
    kappa_u: float | Literal["inf"] = "inf"
    kappa_a: PositiveFloat = 500.0
    prediction: Literal["constant_velocity", "dynamics"] = "constant_velocity"
    belief_start: Literal["prediction", "previous"] = "prediction"
    belief_steps: Annotated[int, Field(ge=1, le=1000)] = 1
    precision: Precision = Field(default_factory=Precision)
    pid: PID = Field(default_factory=PID)
    action_prior: ActionPriorSection | None = None

    @field_validator("kappa_u")
    @classmethod
    def _kappa_u_positive(cls, v: float | str) -> float | str:
        if not isinstance(v, str) and not v > 0:
            raise ValueError('expected a number > 0 or "inf"')
        return v


class Target(_Section):
    t: NonNegFloat
    q: Vector


class FaultSection(_Section):
    sensor: Literal["encoder", "velocity", "camera"]
    kind: Literal["freeze", "bias", "drift", "gain", "noise", "dropout"]
    channels: list[Annotated[int, Field(ge=0)]] | None = None
    t_start: NonNegFloat
    t_end: NonNegFloat | None = None
    value: float | None = None
    rate: float | None = None
    sigma: NonNegFloat | None = None


class Disturbance(_Section):
    kind: Literal["block"]
    t_start: NonNegFloat
    duration: PositiveFloat


class ProprioceptiveEstimator(_Section):
    """F_p (Eq. 25): encoders + velocity sensors + prior, its own precisions (SPEC §9)."""

    encoder: NonNegFloat = 0.02
    velocity: NonNegFloat = 1.0


class VisualEstimator(_Section):
    """F_v (Eq. 26): camera + prior, its own precision."""

    camera: NonNegFloat = 0.5


class StaticThresholds(_Section):
    """ψ_s of the earlier work's static test on ε_sᵀ ε_s (method = "static_spe")."""

    encoder: PositiveFloat = 1e9
    velocity: PositiveFloat = 1e9
    camera: PositiveFloat = 1e9


TestName = Literal["controller", "proprioceptive", "visual"]
_ALL_TESTS: tuple[TestName, ...] = ("controller", "proprioceptive", "visual")


class FDI(_Section):
    enabled: bool = False
    alpha: Annotated[float, Field(gt=0, le=1)] = 0.05
    moments: Literal["time_varying", "static"] = "time_varying"
    threshold_form: Literal["squared", "paper_literal"] = "squared"
    recovery: Literal["channel", "sensor", "none"] = "channel"
    #: run-level false-alarm control: "max" raises the threshold to the largest normalised
    #: statistic of `threshold_runs` healthy runs (per-run false-alarm rate ~ 1/(runs+1))
    run_level: Literal["none", "max"] = "none"
    method: Literal["chebyshev", "static_spe"] = "chebyshev"
    tests: list[TestName] = Field(default_factory=lambda: list(_ALL_TESTS))
    calibration_runs: Annotated[int, Field(ge=10, le=100000)] = 200
    threshold_runs: Annotated[int, Field(ge=10, le=100000)] = 200
    #: a calibration file written by `ftaic calibrate` (else: computed on demand, cached)
    calibration: str | None = None
    kappa_mu: PositiveFloat = 200.0
    prior: NonNegFloat = 1.0
    exclusion_steps: Annotated[int, Field(ge=1)] = 10
    refractory_steps: Annotated[int, Field(ge=0)] = 200
    dominance: Annotated[float, Field(ge=1)] = 3.0
    proprioceptive: ProprioceptiveEstimator = Field(default_factory=ProprioceptiveEstimator)
    visual: VisualEstimator = Field(default_factory=VisualEstimator)
    static_thresholds: StaticThresholds = Field(default_factory=StaticThresholds)


class Scenario(_Section):
    name: str = "scenario"
    description: str = ""
    simulation: Simulation = Field(default_factory=Simulation)
    robot: RobotSection = Field(default_factory=RobotSection)
    sensors: Sensors = Field(default_factory=Sensors)
    controller: Controller = Field(default_factory=Controller)
    targets: list[Target] = Field(default_factory=list, min_length=1)
    faults: list[FaultSection] = Field(default_factory=list)
    disturbances: list[Disturbance] = Field(default_factory=list)
    fdi: FDI = Field(default_factory=FDI)

    # -- convenience -------------------------------------------------------------------
    @property
    def n_steps(self) -> int:
        return round(self.simulation.duration / self.simulation.dt)

    def step_of(self, t: float) -> int:
        """Event time → step index, once (SPEC §0)."""
        return round(t / self.simulation.dt)

    def to_toml(self) -> str:
        return tomli_w.dumps(_drop_none(self.model_dump()))

    def updated(self, changes: dict[str, Any]) -> Scenario:
        """A validated copy with nested changes, e.g. ``{"sensors": {"camera": {"sigma": 0}}}``."""
        data = _deep_merge(self.model_dump(), changes)
        return scenario_from_dict(data, source="<updated>")


def _drop_none(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _drop_none(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, list):
        return [_drop_none(v) for v in obj]
    return obj


def _deep_merge(base: dict, changes: dict) -> dict:
    out = dict(base)
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = value
    return out


#: joints and camera coordinates in the type-error hints below (the planar arm's; the
#: consistency checks use the scenario's own robot, ROBOT_DIMS)
_N = 2
_M = 2

_WEIGHTS = f"a number >= 0 or a list of {_N} numbers >= 0 (one per joint)"
_GAIN = f"a number, a list of {_N} numbers or a {_N}x{_N} matrix"

#: What a field accepts, keyed by its path (list indices written ``[]``). Used for type errors
#: on these fields: for a union type pydantic only reports why its first member failed (e.g.
#: "input should be a valid number" for a bad matrix), which does not say what to write.
_HINTS: dict[str, str] = {
    "controller.pid.kp": _GAIN,
    "controller.pid.kd": _GAIN,
    "controller.pid.ki": _GAIN,
    "controller.pid.i_max": _WEIGHTS.replace("(one per joint)", "(integral limits, rad·s)"),
    "controller.kappa_u": 'a number > 0 or "inf"',
    "controller.precision.encoder": _WEIGHTS,
    "controller.precision.velocity": _WEIGHTS,
    "controller.precision.camera": f"a number >= 0 or a list of {_M} numbers >= 0 "
    "(one per image coordinate)",
    "controller.precision.prior": f"a number >= 0 or a list of numbers >= 0 ({2 * _N} for the "
    f"uaic: q then dq; {_N} for the aic)",
    "controller.precision.action": _WEIGHTS,
    "controller.action_prior.precision": _WEIGHTS,
    "controller.action_prior.u": f"a list of {_N} torques (N·m)",
    "sensors.camera.distortion": "a list of 3 numbers [K1, K2, K3]",
    "sensors.camera.gp_box": "a list [low, high] of joint angles (rad)",
    "sensors.camera.rate_hz": "a frame rate in Hz > 0 (omit the key for a frame every step)",
    "robot.q0": f"a list of {_N} joint angles (rad)",
    "robot.dq0": f"a list of {_N} joint velocities (rad/s)",
    "targets": "at least one [[targets]] table, the first with t = 0.0",
    "targets[].q": f"a list of {_N} joint angles (rad)",
    "faults[].channels": "a list of 0-based channel indices, e.g. [0]",
}

#: What to write for a required key that is missing
_REQUIRED: dict[str, str] = {
    "targets[].t": "the time in s from which the goal holds",
    "targets[].q": f"a list of {_N} joint angles (rad)",
    "faults[].sensor": "'encoder', 'velocity' or 'camera'",
    "faults[].kind": "'freeze', 'bias', 'drift', 'gain', 'noise' or 'dropout'",
    "faults[].t_start": "the onset time in s",
    "disturbances[].kind": "'block'",
    "disturbances[].t_start": "the onset time in s",
    "disturbances[].duration": "the duration in s",
}

#: pydantic error type -> what is expected (types whose message needs no context)
_EXPECTED: dict[str, str] = {
    "float_type": "a number",
    "float_parsing": "a number (without quotes)",
    "finite_number": "a finite number",
    "int_type": "an integer",
    "int_parsing": "an integer (without quotes)",
    "int_from_float": "an integer",
    "bool_type": "true or false",
    "bool_parsing": "true or false",
    "string_type": 'a string in quotes, e.g. "text"',
    "list_type": "a list [...]",
    "model_type": "a table (a [section] or {key = value, ...})",
    "model_attributes_type": "a table (a [section] or {key = value, ...})",
    "dict_type": "a table (a [section] or {key = value, ...})",
}


def _is_union_tag(item: Any) -> bool:
    """pydantic's location tag of a union member, e.g. 'float', 'list[float]', "literal['inf']"."""
    return isinstance(item, str) and ("[" in item or item in {"float", "int", "str", "bool"})


def _path(loc: tuple) -> str:
    parts: list[str] = []
    for item in loc:
        if isinstance(item, int):
            parts.append(f"[{item}]")
        else:
            parts.append(("." if parts else "") + str(item))
    return "".join(parts)


def _key(loc: tuple) -> str:
    """The path with list indices as ``[]``, the key of ``_HINTS``."""
    return "".join(
        "[]" if isinstance(p, int) else ("." if i else "") + str(p) for i, p in enumerate(loc)
    )


def _lookup(data: Any, loc: tuple) -> Any:
    for item in loc:
        try:
            data = data[item]
        except (KeyError, IndexError, TypeError):
            return None
    return data


def _show(value: Any, width: int = 70) -> str:
    """The value received, as one short line."""
    text = repr(value)
    return text if len(text) <= width else text[: width - 3] + "..."


def _strip_optional(annotation: Any) -> Any:
    while True:
        origin = typing.get_origin(annotation)
        if origin is Annotated:
            annotation = typing.get_args(annotation)[0]
        elif origin in (typing.Union, types.UnionType):
            members = [a for a in typing.get_args(annotation) if a is not type(None)]
            if len(members) != 1:
                return annotation
            annotation = members[0]
        else:
            return annotation


def _section_at(loc: tuple, root: type[BaseModel] | None = None) -> type[BaseModel] | None:
    """The section model that the location ``loc`` points into, from ``root`` (default the
    scenario; the campaign file passes its own model); None if not a section."""
    annotation: Any = Scenario if root is None else root
    for item in loc:
        annotation = _strip_optional(annotation)
        if isinstance(item, int):
            if typing.get_origin(annotation) is not list:
                return None
            annotation = typing.get_args(annotation)[0]
        elif isinstance(annotation, type) and issubclass(annotation, BaseModel):
            field = annotation.model_fields.get(str(item))
            if field is None:
                return None
            annotation = field.annotation
        else:
            return None
    annotation = _strip_optional(annotation)
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    return None


def _unknown_key(source: str, loc: tuple, data: dict) -> str:
    key = str(loc[-1])
    where = _path(loc)
    section = _section_at(loc[:-1])
    allowed = list(section.model_fields) if section is not None else []
    close = difflib.get_close_matches(key, allowed, n=1, cutoff=0.6)
    got = f"got {key} = {_show(_lookup(data, loc), 50)}"
    if close:
        fix = f"did you mean {close[0]!r}? Fix the spelling or remove the key"
    else:
        fix = "remove it" + (f" (keys allowed here: {', '.join(allowed)})" if allowed else "")
    return f"{source}: {where}: unknown key ({got}); {fix}"


def _expected(err: Any) -> str:
    """What a field expects, from one pydantic error (without the leading 'expected ')."""
    kind, ctx = err["type"], err.get("ctx") or {}
    if kind in _EXPECTED:
        return _EXPECTED[kind]
    if kind == "greater_than":
        return f"a number > {ctx['gt']}"
    if kind == "greater_than_equal":
        return f"a number >= {ctx['ge']}"
    if kind == "less_than":
        return f"a number < {ctx['lt']}"
    if kind == "less_than_equal":
        return f"a number <= {ctx['le']}"
    if kind == "literal_error":
        return f"one of {ctx['expected']}"
    if kind == "too_short":
        return f"at least {ctx['min_length']} item(s)"
    if kind == "too_long":
        return f"at most {ctx['max_length']} item(s)"
    msg = str(err["msg"])
    for prefix in ("Value error, ", "Input should be "):
        if msg.startswith(prefix):
            msg = msg[len(prefix) :]
    return msg[0].lower() + msg[1:] if msg else msg


#: errors on a field's value (not its type): their own message is the precise one
_BOUND_ERRORS = {"greater_than", "greater_than_equal", "less_than", "less_than_equal"}


def _format_validation_error(exc: ValidationError, source: str, data: dict) -> str:
    """One line: file, field path, value received, what is expected (first problem only)."""
    errors = exc.errors()
    # a misspelt key also makes the key it should have been "missing": report the typo
    err = next((e for e in errors if e["type"] == "extra_forbidden"), errors[0])
    raw = tuple(err["loc"])
    if err["type"] == "extra_forbidden":
        return _unknown_key(source, raw, data)
    # a union member's tag (e.g. 'list[float]') and what follows it belong to that member's
    # attempt: report the field itself
    cut = next((i for i, p in enumerate(raw) if _is_union_tag(p)), len(raw))
    loc = raw[:cut]
    field = _path(loc) or "<top level>"
    key = _key(loc)
    if err["type"] == "missing":
        what = _REQUIRED.get(key, _HINTS.get(key, "a value"))
        return f"{source}: {field}: required key is missing; add {loc[-1]} = <{what}>"
    value = _lookup(data, loc)
    if err["type"] in ("value_error", "assertion_error"):
        text = _expected(err)  # our validators' messages say what is expected
    elif key in _HINTS and err["type"] not in _BOUND_ERRORS:
        text = f"expected {_HINTS[key]}"
    else:
        text = f"expected {_expected(err)}"
    return f"{source}: {field}: got {_show(value)}; {text}"


def scenario_from_dict(data: dict, source: str = "<dict>") -> Scenario:
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: <top level>: got {_show(data)}; expected a table of keys")
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_format_validation_error(exc, source, data)) from None
    check_consistency(scenario, source)
    return scenario


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file; every problem is a one-line ``ConfigError``."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such scenario file; check the path") from None
    except IsADirectoryError:
        raise ConfigError(
            f"{path}: is a directory, not a scenario file; give the path of a .toml file"
        ) from None
    except PermissionError:
        raise ConfigError(f"{path}: permission denied; make the scenario file readable") from None
    except OSError as exc:
        reason = exc.strerror or str(exc)
        raise ConfigError(
            f"{path}: cannot read the scenario file ({reason}); check the path"
        ) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(
            f"{path}: line {line}: not UTF-8 text (got byte 0x{raw[exc.start]:02x}); "
            "save the file with UTF-8 encoding"
        ) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        reason = " ".join(str(exc).split())
        raise ConfigError(f"{path}: not valid TOML: {reason}; fix the syntax there") from None
    return scenario_from_dict(data, source=str(path))


def _length_ok(value: Any, allowed: tuple[int, ...]) -> bool:
    return not isinstance(value, list) or len(value) in allowed


def check_consistency(s: Scenario, source: str) -> None:
    """Checks that need more than one field: lengths against n, times against the run."""
    n, m = ROBOT_DIMS[s.robot.model]
    sim = s.simulation

    def fail(field: str, value: Any, expected: str) -> None:
        raise ConfigError(f"{source}: {field}: got {_show(value)}; {expected}")

    def missing(field: str, expected: str) -> None:
        raise ConfigError(f"{source}: {field}: required key is missing; {expected}")

    if s.n_steps < 1:
        fail(
            "simulation.duration",
            sim.duration,
            f"expected at least one step of dt = {sim.dt} s (duration >= dt)",
        )
    if not s.targets:
        missing("targets", "add a [[targets]] table with t = 0.0 and q = [<q1>, <q2>]")
    for name in ("q0", "dq0"):
        value = getattr(s.robot, name)
        if len(value) != n:
            unit = "angles (rad)" if name == "q0" else "velocities (rad/s)"
            fail(f"robot.{name}", value, f"expected a list of {n} joint {unit}")
        if not all(math.isfinite(x) for x in value):
            fail(f"robot.{name}", value, "expected finite numbers")
    prec = s.controller.precision
    for name, allowed in (
        ("encoder", (n,)),
        ("velocity", (n,)),
        ("camera", (m,)),
        ("action", (n,)),
    ):
        if not _length_ok(getattr(prec, name), allowed):
            per = "image coordinate" if name == "camera" else "joint"
            fail(
                f"controller.precision.{name}",
                getattr(prec, name),
                f"expected a number >= 0 or a list of {allowed[0]} numbers >= 0 (one per {per})",
            )
    uaic = s.controller.type == "uaic"
    prior_len = (2 * n,) if uaic else (n,)
    if not _length_ok(prec.prior, prior_len):
        fail(
            "controller.precision.prior",
            prec.prior,
            f"expected a number >= 0 or a list of {prior_len[0]} numbers >= 0 for the "
            f"{s.controller.type} ({'q then dq' if uaic else 'one per joint'})",
        )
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
            fail(
                f"controller.pid.{name}",
                value,
                f"expected a number, a list of {n} numbers or a {n}x{n} matrix",
            )
    if not _length_ok(pid.i_max, (n,)):
        fail(
            "controller.pid.i_max",
            pid.i_max,
            f"expected a number >= 0 or a list of {n} numbers >= 0 (integral limits, rad·s)",
        )
    i_max = pid.i_max if isinstance(pid.i_max, list) else [pid.i_max]
    if any(x < 0 for x in i_max):
        fail("controller.pid.i_max", pid.i_max, "expected limits >= 0")
    ap = s.controller.action_prior
    if ap is not None:
        if ap.kind == "constant" and ap.u is None:
            missing(
                "controller.action_prior.u",
                f"kind = 'constant' needs u = [<u1>, <u2>] ({n} torques, N·m)",
            )
        if ap.u is not None and len(ap.u) != n:
            fail("controller.action_prior.u", ap.u, f"expected a list of {n} torques (N·m)")
        if not _length_ok(ap.precision, (n,)):
            fail(
                "controller.action_prior.precision",
                ap.precision,
                f"expected a number or a list of {n} numbers",
            )
    if s.controller.type == "aic" and s.controller.prediction != "constant_velocity":
        fail(
            "controller.prediction",
            s.controller.prediction,
            "the AIC has no state prediction; remove the key or use type = 'uaic'",
        )
    cam = s.sensors.camera
    if cam.gp_box[0] >= cam.gp_box[1]:
        fail("sensors.camera.gp_box", cam.gp_box, "expected [low, high] with low < high")
    if cam.gp_box_joints is not None:
        boxes = cam.gp_box_joints
        if len(boxes) != n or any(lo >= hi for lo, hi in boxes):
            fail(
                "sensors.camera.gp_box_joints",
                boxes,
                f"expected {n} boxes [low, high] (rad), one per joint, each with low < high",
            )
    if cam.rate_hz is not None:
        period = 1.0 / (cam.rate_hz * sim.dt)
        if period < 1 - 1e-9:
            fail(
                "sensors.camera.rate_hz", cam.rate_hz, f"expected at most 1/dt = {1 / sim.dt:g} Hz"
            )
    last = -1.0
    for i, tgt in enumerate(s.targets):
        if len(tgt.q) != n:
            fail(f"targets[{i}].q", tgt.q, f"expected a list of {n} joint angles (rad)")
        if not all(math.isfinite(x) for x in tgt.q):
            fail(f"targets[{i}].q", tgt.q, "expected finite joint angles (rad)")
        if tgt.t >= sim.duration:
            fail(
                f"targets[{i}].t",
                tgt.t,
                f"expected a time before the end of the run ({sim.duration} s)",
            )
        if tgt.t <= last and i > 0:
            fail(
                f"targets[{i}].t",
                tgt.t,
                f"expected targets in increasing time order (after targets[{i - 1}].t = {last})",
            )
        last = tgt.t
    if s.step_of(s.targets[0].t) != 0:
        fail(
            "targets[0].t",
            s.targets[0].t,
            "expected the first target at t = 0.0 (the goal in force from the start)",
        )
    dims = {"encoder": n, "velocity": n, "camera": m}
    for i, f in enumerate(s.faults):
        if f.t_start >= sim.duration:
            fail(
                f"faults[{i}].t_start",
                f.t_start,
                f"expected a time within the run (< {sim.duration} s)",
            )
        if f.t_end is not None and not (f.t_start < f.t_end <= sim.duration):
            fail(
                f"faults[{i}].t_end",
                f.t_end,
                f"expected t_start ({f.t_start} s) < t_end <= duration ({sim.duration} s); "
                "omit t_end for a fault until the end of the run",
            )
        if f.channels is not None:
            bad = [c for c in f.channels if c >= dims[f.sensor]]
            if bad or not f.channels:
                fail(
                    f"faults[{i}].channels",
                    f.channels,
                    f"expected indices 0..{dims[f.sensor] - 1} of the {f.sensor}",
                )
        need = {"bias": "value", "gain": "value", "drift": "rate", "noise": "sigma"}.get(f.kind)
        if need is not None and getattr(f, need) is None:
            what = {"value": "a number", "rate": "a rate per s", "sigma": "a std. dev. >= 0"}
            missing(
                f"faults[{i}].{need}",
                f"a '{f.kind}' fault needs it: add {need} = <{what[need]}>",
            )
        if f.sensor == "camera" and not cam.enabled:
            fail(
                f"faults[{i}].sensor",
                f.sensor,
                "the camera is disabled (sensors.camera.enabled = false); "
                "set it to true or remove this fault",
            )
    for i, d in enumerate(s.disturbances):
        if d.t_start >= sim.duration:
            fail(
                f"disturbances[{i}].t_start",
                d.t_start,
                f"expected a time within the run (< {sim.duration} s)",
            )


def scenario_gp_box(s: Scenario) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The GP's training box: ``gp_box_joints`` if given, else ``gp_box`` on every joint."""
    cam = s.sensors.camera
    if cam.gp_box_joints is not None:
        return tuple(b[0] for b in cam.gp_box_joints), tuple(b[1] for b in cam.gp_box_joints)
    lo, hi = cam.gp_box
    n = len(s.robot.q0)
    return (lo,) * n, (hi,) * n


def as_vector(value: float | list[float], size: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    return np.broadcast_to(arr, (size,)).copy() if arr.ndim == 0 or arr.size == 1 else arr
