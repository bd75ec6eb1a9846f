"""Scenario files (SPEC §10): a validated description of one run, loaded from TOML.

Field names are a contract: fields may be added, never renamed. Every error is one line that
names the file, the field path, the value received and what is expected (``ConfigError``).
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import tomli_w
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from ftaic.errors import ConfigError

PositiveFloat = Annotated[float, Field(gt=0)]
NonNegFloat = Annotated[float, Field(ge=0)]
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
    model: Literal["planar2dof", "heavy"] = "planar2dof"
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
    gp_restarts: Annotated[int, Field(ge=0, le=50)] = 3
    #: noise of the GP's training readings; None: the camera's sigma
    gp_sigma: NonNegFloat | None = None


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
            raise ValueError("precisions are relative weights: use finite numbers >= 0")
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
            raise ValueError('kappa_u must be > 0 or "inf"')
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


def _path(loc: tuple) -> str:
    parts: list[str] = []
    for item in loc:
        if isinstance(item, int):
            parts.append(f"[{item}]")
        else:
            parts.append(("." if parts else "") + str(item))
    return "".join(parts)


def _lookup(data: Any, loc: tuple) -> Any:
    for item in loc:
        try:
            data = data[item]
        except (KeyError, IndexError, TypeError):
            return None
    return data


def _format_validation_error(exc: ValidationError, source: str, data: dict) -> str:
    err = exc.errors()[0]
    # drop pydantic's union-member tags (e.g. 'float', 'list[float]') from the location
    loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and ("[" in p or p in _TYPE_TAGS)))
    field = _path(loc) or "<top level>"
    kind = err["type"]
    if kind == "extra_forbidden":
        return f"{source}: {field}: unknown key; remove it or check its spelling against SPEC §10"
    if kind == "missing":
        return f"{source}: {field}: required field is missing; add it"
    value = _lookup(data, loc)
    msg = err["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
    return f"{source}: {field}: got {value!r}; {msg[0].lower() + msg[1:]}"


_TYPE_TAGS = {"float", "int", "str", "bool", "literal['inf']", "list"}


def scenario_from_dict(data: dict, source: str = "<dict>") -> Scenario:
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
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such scenario file; check the path") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read the scenario file ({exc})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}; fix the syntax") from None
    return scenario_from_dict(data, source=str(path))


def _length_ok(value: Any, allowed: tuple[int, ...]) -> bool:
    return not isinstance(value, list) or len(value) in allowed


def check_consistency(s: Scenario, source: str) -> None:
    """Checks that need more than one field: lengths against n, times against the run."""
    n = 2  # the planar arm; a robot registry will set this per model
    m = 2
    sim = s.simulation

    def fail(field: str, value: Any, expected: str) -> None:
        raise ConfigError(f"{source}: {field}: got {value!r}; {expected}")

    if s.n_steps < 1:
        fail("simulation.duration", sim.duration, f"expected at least one step of dt = {sim.dt}")
    for name in ("q0", "dq0"):
        value = getattr(s.robot, name)
        if len(value) != n:
            fail(f"robot.{name}", value, f"expected a list of {n} numbers (one per joint)")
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
            fail(
                f"controller.precision.{name}",
                getattr(prec, name),
                f"expected a number or a list of {allowed[0]} numbers",
            )
    prior_len = (2 * n,) if s.controller.type == "uaic" else (n,)
    if not _length_ok(prec.prior, prior_len):
        fail(
            "controller.precision.prior",
            prec.prior,
            f"expected a number or a list of {prior_len[0]} numbers for the {s.controller.type}",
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
        fail("controller.pid.i_max", pid.i_max, f"expected a number or a list of {n} numbers")
    i_max = pid.i_max if isinstance(pid.i_max, list) else [pid.i_max]
    if any(x < 0 for x in i_max):
        fail("controller.pid.i_max", pid.i_max, "expected limits >= 0")
    ap = s.controller.action_prior
    if ap is not None:
        if ap.kind == "constant" and (ap.u is None or len(ap.u) != n):
            fail(
                "controller.action_prior.u",
                ap.u,
                f"expected a list of {n} torques for kind = 'constant'",
            )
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
    if cam.rate_hz is not None:
        period = 1.0 / (cam.rate_hz * sim.dt)
        if period < 1 - 1e-9:
            fail(
                "sensors.camera.rate_hz", cam.rate_hz, f"expected at most 1/dt = {1 / sim.dt:g} Hz"
            )
    last = -1.0
    for i, tgt in enumerate(s.targets):
        if len(tgt.q) != n:
            fail(f"targets[{i}].q", tgt.q, f"expected a list of {n} joint angles")
        if tgt.t >= sim.duration:
            fail(
                f"targets[{i}].t",
                tgt.t,
                f"expected a time before the end of the run ({sim.duration} s)",
            )
        if tgt.t <= last and i > 0:
            fail(f"targets[{i}].t", tgt.t, "expected targets in increasing time order")
        last = tgt.t
    if s.step_of(s.targets[0].t) != 0:
        fail("targets[0].t", s.targets[0].t, "expected the first target at t = 0")
    dims = {"encoder": n, "velocity": n, "camera": m}
    for i, f in enumerate(s.faults):
        if f.t_start >= sim.duration:
            fail(
                f"faults[{i}].t_start",
                f.t_start,
                f"expected a time within the run (< {sim.duration} s)",
            )
        if f.t_end is not None and not (f.t_start < f.t_end <= sim.duration):
            fail(f"faults[{i}].t_end", f.t_end, f"expected t_start < t_end <= {sim.duration} s")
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
            fail(f"faults[{i}].{need}", None, f"a '{f.kind}' fault needs '{need}'")
        if f.sensor == "camera" and not cam.enabled:
            fail(
                f"faults[{i}].sensor",
                f.sensor,
                "the camera is disabled; enable it or drop the fault",
            )
    for i, d in enumerate(s.disturbances):
        if d.t_start >= sim.duration:
            fail(
                f"disturbances[{i}].t_start",
                d.t_start,
                f"expected a time within the run (< {sim.duration} s)",
            )


def scenario_gp_box(s: Scenario) -> tuple[tuple[float, ...], tuple[float, ...]]:
    lo, hi = s.sensors.camera.gp_box
    n = len(s.robot.q0)
    return (lo,) * n, (hi,) * n


def as_vector(value: float | list[float], size: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    return np.broadcast_to(arr, (size,)).copy() if arr.ndim == 0 or arr.size == 1 else arr
