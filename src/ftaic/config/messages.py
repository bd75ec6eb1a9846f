"""A pydantic validation error → one line: file, key path, value received, what is expected.

The engine is the same for every file format; what differs is the root model (where unknown
keys are looked up, for "did you mean" suggestions) and two tables of text written for
people, an :class:`ErrorRules`: what a field accepts (used for type errors, because for a
union type pydantic only reports why its first member failed, e.g. "input should be a valid
number" for a bad matrix, which does not say what to write) and what to write for a missing
required key. Both are keyed by the field's path with list indices written ``[]``
(``faults[].kind``). The tables of the scenario and campaign formats are at the end of this
module; the schema modules bind them to their root models (``SCENARIO_ERRORS``,
``CAMPAIGN_ERRORS``).
"""

from __future__ import annotations

import difflib
import types
import typing
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Annotated, Any, get_args

from pydantic import BaseModel, ValidationError

from ftaic.vocabulary import FAULT_KINDS, SENSORS, DisturbanceKind


@dataclass(frozen=True)
class ErrorRules:
    """What the messages of one file format know about it."""

    #: the model of the whole file (the scenario's, the campaign's)
    root: type[BaseModel]
    #: what a field accepts, e.g. ``"a list of 2 joint angles (rad)"``
    hints: Mapping[str, str] = field(default_factory=dict)
    #: what to write after ``add <key> = `` for a missing required key, e.g. ``"<the onset
    #: time in s>"``; a key not listed gets ``<its hint>``, else ``<a value>``
    required: Mapping[str, str] = field(default_factory=dict)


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

#: errors on a field's value (not its type): their own message is the precise one
_BOUND_ERRORS = {"greater_than", "greater_than_equal", "less_than", "less_than_equal"}


def one_of(names: Iterable[str]) -> str:
    """``'a', 'b' or 'c'``: names as pydantic lists a Literal's values."""
    quoted = [repr(n) for n in names]
    return quoted[0] if len(quoted) == 1 else ", ".join(quoted[:-1]) + " or " + quoted[-1]


def _is_union_tag(item: Any) -> bool:
    """pydantic's location tag of a union member, e.g. 'float', 'list[float]', "literal['inf']"."""
    return isinstance(item, str) and ("[" in item or item in {"float", "int", "str", "bool"})


def _path(loc: tuple) -> str:
    """A location as people write it: ``faults[0].value``."""
    parts: list[str] = []
    for item in loc:
        if isinstance(item, int):
            parts.append(f"[{item}]")
        else:
            parts.append(("." if parts else "") + str(item))
    return "".join(parts)


def _key(loc: tuple) -> str:
    """The path with list indices as ``[]``, the key of the hint tables."""
    return "".join(
        "[]" if isinstance(p, int) else ("." if i else "") + str(p) for i, p in enumerate(loc)
    )


def _lookup(data: Any, loc: tuple) -> Any:
    """The value at ``loc`` in the data as read (None if there is none)."""
    for item in loc:
        try:
            data = data[item]
        except (KeyError, IndexError, TypeError):
            return None
    return data


def show(value: Any, width: int = 70) -> str:
    """The value received, as one short line."""
    text = repr(value)
    return text if len(text) <= width else text[: width - 3] + "..."


def _strip_optional(annotation: Any) -> Any:
    """``X`` of ``Annotated[X, ...]`` and of ``X | None`` (other unions are kept)."""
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


def _section_at(loc: tuple, root: type[BaseModel]) -> type[BaseModel] | None:
    """The section model that the location ``loc`` points into, from the file's model
    ``root``; None if not a section."""
    annotation: Any = root
    for item in loc:
        annotation = _strip_optional(annotation)
        if isinstance(item, int):
            if typing.get_origin(annotation) is not list:
                return None
            annotation = typing.get_args(annotation)[0]
        elif isinstance(annotation, type) and issubclass(annotation, BaseModel):
            model_field = annotation.model_fields.get(str(item))
            if model_field is None:
                return None
            annotation = model_field.annotation
        else:
            return None
    annotation = _strip_optional(annotation)
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    return None


def _unknown_key(source: str, loc: tuple, data: dict, root: type[BaseModel]) -> str:
    """An unknown key, with the closest allowed key of its section (or the allowed keys)."""
    key = str(loc[-1])
    where = _path(loc)
    section = _section_at(loc[:-1], root)
    allowed = list(section.model_fields) if section is not None else []
    close = difflib.get_close_matches(key, allowed, n=1, cutoff=0.6)
    got = f"got {key} = {show(_lookup(data, loc), 50)}"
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


def format_validation_error(
    exc: ValidationError, source: str, data: dict, rules: ErrorRules
) -> str:
    """One line: file, field path, value received, what is expected (first problem only)."""
    errors = exc.errors()
    # a misspelt key also makes the key it should have been "missing": report the typo
    err = next((e for e in errors if e["type"] == "extra_forbidden"), errors[0])
    raw = tuple(err["loc"])
    if err["type"] == "extra_forbidden":
        return _unknown_key(source, raw, data, rules.root)
    # a union member's tag (e.g. 'list[float]') and what follows it belong to that member's
    # attempt: report the field itself
    cut = next((i for i, p in enumerate(raw) if _is_union_tag(p)), len(raw))
    loc = raw[:cut]
    where = _path(loc) or "<top level>"
    key = _key(loc)
    if err["type"] == "missing":
        what = rules.required.get(key, "<" + rules.hints.get(key, "a value") + ">")
        return f"{source}: {where}: required key is missing; add {loc[-1]} = {what}"
    value = _lookup(data, loc)
    if err["type"] in ("value_error", "assertion_error"):
        text = _expected(err)  # our validators' messages say what is expected
    elif key in rules.hints and err["type"] not in _BOUND_ERRORS:
        text = f"expected {rules.hints[key]}"
    else:
        text = f"expected {_expected(err)}"
    return f"{source}: {where}: got {show(value)}; {text}"


def not_a_table(source: str, data: Any) -> str:
    """The line for a file (or dict) whose top level is not a table."""
    return f"{source}: <top level>: got {show(data)}; expected a table of keys"


# -- the scenario's tables ---------------------------------------------------------------

#: joints and camera coordinates in the type-error hints below (the planar arm's; the
#: consistency checks use the scenario's own robot, ROBOT_DIMS)
_N = 2
_M = 2

_WEIGHTS = f"a number >= 0 or a list of {_N} numbers >= 0 (one per joint)"
_GAIN = f"a number, a list of {_N} numbers or a {_N}x{_N} matrix"

#: what a scenario field accepts (ErrorRules.hints)
SCENARIO_HINTS: dict[str, str] = {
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
    "sensors.camera.position": "a list of 3 numbers [x, y, z] (m; omit the key for the "
    "base's origin)",
    "sensors.camera.rpy": "a list of 3 angles [roll, pitch, yaw] (rad; omit the key for the "
    "base's axes)",
    "sensors.camera.gp_box": "a list [low, high] of joint angles (rad)",
    "sensors.camera.rate_hz": "a frame rate in Hz > 0 (omit the key for a frame every step)",
    "robot.q0": f"a list of {_N} joint angles (rad)",
    "robot.dq0": f"a list of {_N} joint velocities (rad/s)",
    "targets": "at least one [[targets]] table, the first with t = 0.0",
    "targets[].q": f"a list of {_N} joint angles (rad)",
    "faults[].channels": "a list of 0-based channel indices, e.g. [0]",
}

#: what to write for a missing required key of a scenario (ErrorRules.required)
SCENARIO_REQUIRED: dict[str, str] = {
    "targets[].t": "<the time in s from which the goal holds>",
    "targets[].q": f"<a list of {_N} joint angles (rad)>",
    "faults[].sensor": f"<{one_of(SENSORS)}>",
    "faults[].kind": f"<{one_of(FAULT_KINDS)}>",
    "faults[].t_start": "<the onset time in s>",
    "disturbances[].kind": f"<{one_of(get_args(DisturbanceKind))}>",
    "disturbances[].t_start": "<the onset time in s>",
    "disturbances[].duration": "<the duration in s>",
}


# -- the campaign's tables ---------------------------------------------------------------

_TIME_RANGE = "a range [low, high] of times in s with 0 <= low <= high"
_DURATION_RANGE = "a range [low, high] of durations in s with 0 < low <= high"

#: what a campaign field accepts
CAMPAIGN_HINTS: dict[str, str] = {
    "base": 'the path of the base scenario, relative to the campaign file, e.g. "../scenarios/paper_healthy.toml"',
    "variants": "at least one [[variants]] table with a name",
    "variants[].name": "a name of letters, digits, '_', '-' or '.' (it names the results), "
    'e.g. "aic_static"',
    "variants[].overrides": "a table merged into the base scenario, e.g. "
    '{controller = {type = "aic"}}',
    "targets.low": "a list of joint angles (rad), one per joint",
    "targets.high": "a list of joint angles (rad), one per joint",
    "targets.changes": "a range [min, max] of integers >= 0, e.g. [1, 3]",
    "faults.onset": f'"moving_or_rest" or {_TIME_RANGE}, e.g. [5.0, 15.0]',
    "faults.moving_delay": _TIME_RANGE,
    "faults.duration": _DURATION_RANGE,
    "disturbances.block_duration": _DURATION_RANGE,
    "faults.sensors": f"a list of sensors among {', '.join(map(repr, SENSORS))}",
    "faults.kinds": f"a list of kinds among {', '.join(map(repr, FAULT_KINDS))}",
}
for _kind in ("bias", "drift", "noise"):
    for _sensor in SENSORS:
        CAMPAIGN_HINTS[f"faults.magnitude.{_kind}.{_sensor}"] = (
            "a range [low, high] with 0 <= low <= high"
        )
for _sensor in SENSORS:
    CAMPAIGN_HINTS[f"faults.magnitude.gain.{_sensor}"] = (
        "a range [low, high] of factors, 0 < low <= high"
    )

#: what to write for a missing required key of a campaign
CAMPAIGN_REQUIRED: dict[str, str] = {
    "base": '"<path of the base scenario, relative to the campaign file>"',
    "variants": '<at least one [[variants]] table, e.g. name = "aic_static">',
    "variants[].name": '"<a unique name, e.g. aic_static>"',
}
