"""Campaign files: a validated description of a Monte Carlo study, loaded from TOML.

A campaign names a base scenario (SPEC §10), the distributions from which every trial draws its
goals, its sensor fault (SPEC §3) and its disturbances, and the *variants* (controller and
detector set-ups) that are all run on the same trials (a paired comparison). The sampler is in
:mod:`ftaic.campaign.sampling`. Units: angles rad, positions m, times s.

Like scenario files, campaign files are strict: unknown keys are errors, and every problem is a
one-line :class:`~ftaic.errors.ConfigError` naming the file, the key path, the value received and
the fix. The scenario of every variant (base + overrides) is validated when the campaign is
loaded, so that mistakes appear before any run. Sketch::

    name = "paper_mc"
    base = "../scenarios/paper_healthy.toml"   # relative to the campaign file
    seed = 20261212
    [trials]
    count = 1400
    healthy_every = 4
    [targets]
    low = [-1.2, -1.2]
    high = [1.2, 1.2]
    [faults]
    kinds = ["freeze", "bias"]
    [[variants]]
    name = "aic_static"
    [variants.overrides.controller]
    type = "aic"
"""

from __future__ import annotations

import copy
import difflib
import tomllib
import typing
from pathlib import Path
from typing import Annotated, Any, Literal

import tomli_w
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
)

from ftaic.errors import ConfigError
from ftaic.robots import ROBOT_DIMS
from ftaic.scenario import (
    _BOUND_ERRORS,
    Scenario,
    _deep_merge,
    _drop_none,
    _expected,
    _is_union_tag,
    _key,
    _lookup,
    _path,
    _section_at,
    _show,
    load_scenario,
    scenario_from_dict,
)

SensorName = Literal["encoder", "velocity", "camera"]
FaultKind = Literal["freeze", "bias", "drift", "gain", "noise", "dropout"]

SENSORS: tuple[SensorName, ...] = ("encoder", "velocity", "camera")
FAULT_KINDS: tuple[FaultKind, ...] = ("freeze", "bias", "drift", "gain", "noise", "dropout")
#: the scenario key of each kind's parameter ([[faults]] form, SPEC §3)
FAULT_PARAMETER: dict[str, str] = {
    "bias": "value",
    "drift": "rate",
    "gain": "value",
    "noise": "sigma",
}
#: kinds whose magnitude gets a random sign
SIGNED_KINDS = frozenset({"bias", "drift"})
#: scenario keys that the sampler sets for every trial: a variant may not override them
SAMPLER_KEYS: tuple[tuple[str, ...], ...] = (
    ("simulation", "seed"),
    ("simulation", "duration"),
    ("targets",),
    ("faults",),
    ("disturbances",),
)


def _ordered(v: list) -> list:
    if v[0] > v[1]:
        raise ValueError(f"expected [low, high] with low <= high (got low {v[0]} > high {v[1]})")
    return v


FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
_NonNeg = Annotated[float, Field(ge=0, allow_inf_nan=False)]
_Pos = Annotated[float, Field(gt=0, allow_inf_nan=False)]
_Pair = Field(min_length=2, max_length=2)
#: [low, high] of finite numbers >= 0 (times in s, noise levels, offsets)
NonNegRange = Annotated[list[_NonNeg], _Pair, AfterValidator(_ordered)]
#: [low, high] of finite numbers > 0 (durations in s, gain factors)
PositiveRange = Annotated[list[_Pos], _Pair, AfterValidator(_ordered)]
Fraction = Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class TrialsSection(_Section):
    """``[trials]``: how many trials, and which of them are healthy."""

    #: total number of trials (fault + healthy); ``ftaic campaign --trials N`` overrides it
    count: Annotated[int, Field(ge=1, le=10_000_000)] = 100
    #: trial i is healthy (no sensor fault) iff ``i % healthy_every == healthy_every - 1``;
    #: 0: no healthy trial, 1: every trial healthy
    healthy_every: Annotated[int, Field(ge=0)] = 4


class TargetsSection(_Section):
    """``[targets]``: the goal schedule, an initial goal at t = 0 plus ``changes`` changes.

    Goals are uniform in the box [low, high] (rad, per joint). The k change times are uniform
    over the schedules with every gap (from t = 0, between changes, and to the end of the run)
    at least ``min_gap`` s: t_j = j·min_gap + u_(j), u_(1) ≤ … ≤ u_(k) the sorted uniforms on
    [0, T − (k+1)·min_gap].
    """

    #: lower corner of the goal box, one angle per joint (rad)
    low: list[FiniteFloat] = Field(default_factory=lambda: [-1.2, -1.2])
    #: upper corner of the goal box, one angle per joint (rad)
    high: list[FiniteFloat] = Field(default_factory=lambda: [1.2, 1.2])
    #: inclusive range [min, max] of the number of goal changes after t = 0 (uniform)
    changes: Annotated[
        list[Annotated[int, Field(ge=0, le=100)]], _Pair, AfterValidator(_ordered)
    ] = Field(default_factory=lambda: [1, 3])
    #: minimum time between goal times, and from the last change to the end of the run (s)
    min_gap: _Pos = 3.0


class BiasMagnitude(_Section):
    """``bias``: |offset| ranges per sensor (rad, rad/s, m); the sign is random."""

    encoder: NonNegRange = Field(default_factory=lambda: [0.005, 0.05])
    velocity: NonNegRange = Field(default_factory=lambda: [0.02, 0.2])
    camera: NonNegRange = Field(default_factory=lambda: [0.02, 0.08])


class DriftMagnitude(_Section):
    """``drift``: |rate| ranges per sensor (rad/s, rad/s², m/s); the sign is random."""

    encoder: NonNegRange = Field(default_factory=lambda: [0.01, 0.1])
    velocity: NonNegRange = Field(default_factory=lambda: [0.05, 0.5])
    camera: NonNegRange = Field(default_factory=lambda: [0.02, 0.1])


class GainMagnitude(_Section):
    """``gain``: ranges of the factor multiplying the clean signal, per sensor."""

    encoder: PositiveRange = Field(default_factory=lambda: [1.05, 1.5])
    velocity: PositiveRange = Field(default_factory=lambda: [1.2, 2.0])
    camera: PositiveRange = Field(default_factory=lambda: [1.05, 1.3])


class NoiseMagnitude(_Section):
    """``noise``: ranges of the extra noise standard deviation per sensor (rad, rad/s, m)."""

    encoder: NonNegRange = Field(default_factory=lambda: [0.005, 0.05])
    velocity: NonNegRange = Field(default_factory=lambda: [0.01, 0.1])
    camera: NonNegRange = Field(default_factory=lambda: [0.03, 0.1])


class MagnitudeSection(_Section):
    """``[faults.magnitude]``: uniform ranges [lo, hi] of each kind's parameter, per sensor.

    ``freeze`` and ``dropout`` have no parameter.
    """

    bias: BiasMagnitude = Field(default_factory=BiasMagnitude)
    drift: DriftMagnitude = Field(default_factory=DriftMagnitude)
    gain: GainMagnitude = Field(default_factory=GainMagnitude)
    noise: NoiseMagnitude = Field(default_factory=NoiseMagnitude)


class FaultsSection(_Section):
    """``[faults]``: the one sensor fault of every non-healthy trial.

    Sensor and kind are uniform over ``sensors`` and ``kinds``. Onset (``moving_or_rest``): with
    probability ``moving_fraction`` the fault starts ``moving_delay`` s after a goal change
    (uniform over the changes: the arm is moving), else at rest: uniform in
    [t_j + rest_after, t_next − rest_margin] of a goal segment j (uniform over the segments,
    the initial one included; t_next is the next change or the end of the run), never before
    ``earliest``. An explicit onset [a, b] draws t_start uniformly from it.
    """

    #: sensors a fault may hit (uniform)
    sensors: Annotated[list[SensorName], Field(min_length=1)] = Field(
        default_factory=lambda: list(SENSORS)
    )
    #: fault kinds (uniform), SPEC §3
    kinds: Annotated[list[FaultKind], Field(min_length=1)] = Field(
        default_factory=lambda: list(FAULT_KINDS)
    )
    #: "moving_or_rest", or a range [a, b] (s) from which t_start is drawn uniformly
    onset: Literal["moving_or_rest"] | NonNegRange = "moving_or_rest"
    #: share of faults injected while the arm moves (onset = "moving_or_rest")
    moving_fraction: Fraction = 0.5
    #: a moving fault starts this long after its goal change, uniform in [lo, hi] (s)
    moving_delay: NonNegRange = Field(default_factory=lambda: [0.1, 0.5])
    #: a rest fault starts at least this long after the last goal change (s)
    rest_after: _NonNeg = 2.0
    #: ...and at least this long before the next change or the end of the run (s)
    rest_margin: _Pos = 0.5
    #: no fault starts before this time (s)
    earliest: _NonNeg = 1.0
    #: share of permanent faults (until the end of the run); the others last `duration`
    permanent_fraction: Fraction = 0.7
    #: duration of a non-permanent fault, uniform in [lo, hi] (s); cut at the end of the run
    duration: PositiveRange = Field(default_factory=lambda: [0.5, 4.0])
    #: "one_or_all": one random channel or all of the sensor's channels (50/50); or always
    #: "one" or always "all"
    channels: Literal["one_or_all", "one", "all"] = "one_or_all"
    magnitude: MagnitudeSection = Field(default_factory=MagnitudeSection)


class DisturbancesSection(_Section):
    """``[disturbances]``: at most one ``block`` (the arm held still, SPEC §3) per trial.

    With probability ``block_probability`` a trial (healthy or not) gets a block of duration
    uniform in ``block_duration`` starting uniformly in [0, T − duration].
    """

    block_probability: Fraction = 0.1
    #: duration range of a block (s)
    block_duration: PositiveRange = Field(default_factory=lambda: [0.2, 1.0])


class Variant(_Section):
    """``[[variants]]``: one controller/detector set-up run on every trial.

    The variant's scenario is the base scenario with ``overrides`` deep-merged into it (tables
    merge key by key, any other value replaces). The sampler sets simulation.seed,
    simulation.duration, targets, faults and disturbances of every trial: overriding them is an
    error.
    """

    #: unique; names the variant's results (letters, digits, '_', '-', '.')
    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$", max_length=64)]
    #: human-readable label for tables and plots (empty: the name)
    label: str = ""
    #: "scenario": the scenario's ftaic controller and detector; "ukf": the Kalman baseline
    #: (an unscented Kalman filter on the same sensors with a NIS test, driving the scenario's
    #: PID, controller.pid; it reads fdi.enabled, fdi.alpha and fdi.recovery, and ignores
    #: controller.type and fdi.method)
    kind: Literal["scenario", "ukf"] = "scenario"
    #: a table deep-merged into the base scenario, e.g. {controller = {type = "aic"}}
    overrides: dict[str, Any] = Field(default_factory=dict)
    #: for fdi.method = "static_spe": "scenario" uses fdi.static_thresholds as written;
    #: "healthy_max" sets each sensor's ψ_s to the largest SPE of that sensor seen in the
    #: campaign's healthy calibration trials (no false alarm on them)
    static_thresholds: Literal["scenario", "healthy_max"] = "scenario"

    @property
    def title(self) -> str:
        """The label, or the name when there is none."""
        return self.label or self.name


class Campaign(_Section):
    """A campaign file. Load it with :func:`load_campaign`; sample with
    :func:`ftaic.campaign.sampling.sample_trial`."""

    name: str = "campaign"
    description: str = ""
    #: path of the base scenario, relative to the campaign file
    base: str
    #: campaign seed: trial i depends only on (seed, i)
    seed: Annotated[int, Field(ge=0)] = 1
    #: run duration (s); None: the base scenario's simulation.duration
    duration: _Pos | None = None
    trials: TrialsSection = Field(default_factory=TrialsSection)
    targets: TargetsSection = Field(default_factory=TargetsSection)
    faults: FaultsSection = Field(default_factory=FaultsSection)
    disturbances: DisturbancesSection = Field(default_factory=DisturbancesSection)
    variants: Annotated[list[Variant], Field(min_length=1)]

    _source: str = PrivateAttr(default="<dict>")
    _base_path: Path | None = PrivateAttr(default=None)
    _base_scenario: Scenario | None = PrivateAttr(default=None)
    _variant_data: dict[str, dict[str, Any]] = PrivateAttr(default_factory=dict)
    _variant_scenarios: dict[str, Scenario] = PrivateAttr(default_factory=dict)

    # -- derived values ----------------------------------------------------------------
    @property
    def source(self) -> str:
        """The campaign file (for messages)."""
        return self._source

    @property
    def base_path(self) -> Path:
        """The base scenario's path (the campaign file's folder joined with ``base``)."""
        if self._base_path is None:
            raise RuntimeError("campaign not loaded: use load_campaign or campaign_from_dict")
        return self._base_path

    @property
    def base_scenario(self) -> Scenario:
        """The validated base scenario (as written, before any variant's overrides)."""
        if self._base_scenario is None:
            raise RuntimeError("campaign not loaded: use load_campaign or campaign_from_dict")
        return self._base_scenario

    @property
    def run_duration(self) -> float:
        """T (s): the campaign's duration, else the base scenario's."""
        if self.duration is not None:
            return self.duration
        return self.base_scenario.simulation.duration

    @property
    def n_joints(self) -> int:
        """Joints of the arm (the base scenario's robot)."""
        return len(self.base_scenario.robot.q0)

    def sensor_dim(self, sensor: str) -> int:
        """Number of channels of a sensor."""
        return self.camera_dim if sensor == "camera" else self.n_joints

    @property
    def camera_dim(self) -> int:
        """Coordinates the camera sees (the base scenario's robot)."""
        return ROBOT_DIMS[self.base_scenario.robot.model][1]

    def is_healthy(self, i: int) -> bool:
        """Whether trial i has no sensor fault (the ``healthy_every`` pattern)."""
        every = self.trials.healthy_every
        return every > 0 and i % every == every - 1

    @property
    def n_healthy(self) -> int:
        """How many of the ``trials.count`` trials are healthy."""
        every = self.trials.healthy_every
        return 0 if every == 0 else self.trials.count // every

    def variant(self, name: str) -> Variant:
        for v in self.variants:
            if v.name == name:
                return v
        names = ", ".join(v.name for v in self.variants)
        raise ConfigError(f"{self.source}: no variant {name!r}; variants: {names}")

    def variant_data(self, name: str) -> dict[str, Any]:
        """The variant's scenario as a plain dict (base + overrides + duration), a fresh copy."""
        self.variant(name)
        return copy.deepcopy(self._variant_data[name])

    def variant_scenario(self, name: str) -> Scenario:
        """The variant's validated scenario (with a placeholder goal; no faults/disturbances)."""
        self.variant(name)
        return self._variant_scenarios[name]

    def with_trials(self, count: int) -> Campaign:
        """The same campaign with ``trials.count = count`` (the ``--trials`` option)."""
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise ConfigError(f"--trials: got {count!r}; expected an integer >= 1")
        return self.model_copy(update={"trials": self.trials.model_copy(update={"count": count})})

    def to_toml(self) -> str:
        return tomli_w.dumps(_drop_none(self.model_dump()))


# -- error messages --------------------------------------------------------------------

_TIME_RANGE = "a range [low, high] of times in s with 0 <= low <= high"
_HINTS: dict[str, str] = {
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
    "faults.duration": "a range [low, high] of durations in s with 0 < low <= high",
    "disturbances.block_duration": "a range [low, high] of durations in s with 0 < low <= high",
    "faults.sensors": "a list of sensors among 'encoder', 'velocity', 'camera'",
    "faults.kinds": "a list of kinds among 'freeze', 'bias', 'drift', 'gain', 'noise', 'dropout'",
}
for _kind in ("bias", "drift", "noise"):
    for _sensor in SENSORS:
        _HINTS[f"faults.magnitude.{_kind}.{_sensor}"] = "a range [low, high] with 0 <= low <= high"
for _sensor in SENSORS:
    _HINTS[f"faults.magnitude.gain.{_sensor}"] = "a range [low, high] of factors, 0 < low <= high"

_REQUIRED: dict[str, str] = {
    "base": '"<path of the base scenario, relative to the campaign file>"',
    "variants": '<at least one [[variants]] table, e.g. name = "aic_static">',
    "variants[].name": '"<a unique name, e.g. aic_static>"',
}


def _format_campaign_error(exc: ValidationError, source: str, data: dict) -> str:
    """One line: file, key path, value received, what is expected (first problem only).

    The campaign twin of :func:`ftaic.scenario._format_validation_error` (whose unknown-key
    suggestions and hints are those of the scenario model)."""
    errors = exc.errors()
    err = next((e for e in errors if e["type"] == "extra_forbidden"), errors[0])
    raw = tuple(err["loc"])
    if err["type"] == "extra_forbidden":
        key = str(raw[-1])
        section = _section_at(raw[:-1], Campaign)
        allowed = list(section.model_fields) if section is not None else []
        close = difflib.get_close_matches(key, allowed, n=1, cutoff=0.6)
        got = f"got {key} = {_show(_lookup(data, raw), 50)}"
        if close:
            fix = f"did you mean {close[0]!r}? Fix the spelling or remove the key"
        else:
            fix = "remove it" + (f" (keys allowed here: {', '.join(allowed)})" if allowed else "")
        return f"{source}: {_path(raw)}: unknown key ({got}); {fix}"
    cut = next((i for i, p in enumerate(raw) if _is_union_tag(p)), len(raw))
    loc = raw[:cut]
    field = _path(loc) or "<top level>"
    key = _key(loc)
    if err["type"] == "missing":
        what = _REQUIRED.get(key, "<" + _HINTS.get(key, "a value") + ">")
        return f"{source}: {field}: required key is missing; add {loc[-1]} = {what}"
    value = _lookup(data, loc)
    if err["type"] in ("value_error", "assertion_error"):
        text = _expected(err)
    elif key in _HINTS and err["type"] not in _BOUND_ERRORS:
        text = f"expected {_HINTS[key]}"
    else:
        text = f"expected {_expected(err)}"
    return f"{source}: {field}: got {_show(value)}; {text}"


# -- loading ---------------------------------------------------------------------------


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such campaign file; check the path") from None
    except IsADirectoryError:
        raise ConfigError(
            f"{path}: is a directory, not a campaign file; give the path of a .toml file"
        ) from None
    except OSError as exc:
        reason = exc.strerror or str(exc)
        raise ConfigError(
            f"{path}: cannot read the campaign file ({reason}); check the path"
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
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        reason = " ".join(str(exc).split())
        raise ConfigError(f"{path}: not valid TOML: {reason}; fix the syntax there") from None


def load_campaign(path: str | Path) -> Campaign:
    """Read and validate a campaign TOML file, its base scenario and every variant's scenario.

    Every problem is a one-line ``ConfigError``."""
    path = Path(path)
    data = _read_toml(path)
    return campaign_from_dict(data, source=str(path), base_dir=path.parent)


def campaign_from_dict(
    data: dict[str, Any], source: str = "<dict>", base_dir: str | Path = "."
) -> Campaign:
    """Validate a campaign given as a dict; ``base`` is resolved against ``base_dir``."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: <top level>: got {_show(data)}; expected a table of keys")
    try:
        c = Campaign.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_format_campaign_error(exc, source, data)) from None
    c._source = source
    base_path = Path(base_dir) / c.base
    if not base_path.is_file():
        raise ConfigError(
            f"{source}: base: got {c.base!r}; no scenario file at {base_path}: give the path "
            "of an existing scenario, relative to the campaign file"
        )
    try:
        base = load_scenario(base_path)
    except ConfigError as exc:
        raise ConfigError(f"{source}: base: the base scenario is invalid: {exc}") from None
    c._base_path = base_path
    c._base_scenario = base
    _check_campaign(c, source)
    _check_variants(c, source)
    return c


def _fail(source: str, field: str, value: Any, expected: str) -> typing.NoReturn:
    raise ConfigError(f"{source}: {field}: got {_show(value)}; {expected}")


def _check_campaign(c: Campaign, source: str) -> None:
    """Checks that need more than one field, or the base scenario."""
    T, n = c.run_duration, c.n_joints
    tg, f, d = c.targets, c.faults, c.disturbances
    if c.base_scenario.simulation.dt > T:
        _fail(
            source,
            "duration",
            T,
            f"expected at least one step of dt = {c.base_scenario.simulation.dt} s",
        )
    for name in ("low", "high"):
        value = getattr(tg, name)
        if len(value) != n:
            _fail(
                source,
                f"targets.{name}",
                value,
                f"expected a list of {n} joint angles (rad), one per joint",
            )
    if any(lo > hi for lo, hi in zip(tg.low, tg.high, strict=True)):
        _fail(
            source,
            "targets.high",
            tg.high,
            f"expected high >= low (targets.low = {tg.low}) for every joint",
        )
    k_max = tg.changes[1]
    need = (k_max + 1) * tg.min_gap
    if need > T:
        _fail(
            source,
            "targets.changes",
            tg.changes,
            f"{k_max} goal changes at least min_gap = {tg.min_gap} s apart (and from the end) "
            f"need a run of {need:g} s, the run is {T:g} s: lower changes or targets.min_gap",
        )
    lists: tuple[tuple[str, list[str]], ...] = (
        ("sensors", list(f.sensors)),
        ("kinds", list(f.kinds)),
    )
    for name, values in lists:
        dup = sorted({v for v in values if values.count(v) > 1})
        if dup:
            _fail(source, f"faults.{name}", values, f"each entry once (repeated: {', '.join(dup)})")
    if isinstance(f.onset, list):
        a, b = f.onset
        if a < f.earliest:
            _fail(
                source,
                "faults.onset",
                f.onset,
                f"expected a start >= faults.earliest = {f.earliest} s",
            )
        if b >= T:
            _fail(
                source,
                "faults.onset",
                f.onset,
                f"expected an end before the end of the run ({T:g} s)",
            )
    else:
        if f.moving_fraction > 0:
            if tg.changes[0] < 1:
                _fail(
                    source,
                    "targets.changes",
                    tg.changes,
                    "faults while moving (faults.moving_fraction > 0) need at least one goal "
                    "change: use changes >= 1, or set faults.moving_fraction = 0",
                )
            if f.moving_delay[1] >= tg.min_gap:
                _fail(
                    source,
                    "faults.moving_delay",
                    f.moving_delay,
                    f"expected delays shorter than targets.min_gap = {tg.min_gap} s",
                )
            if tg.min_gap + f.moving_delay[0] < f.earliest:
                _fail(
                    source,
                    "faults.moving_delay",
                    f.moving_delay,
                    f"targets.min_gap + delay must reach faults.earliest = {f.earliest} s",
                )
        if f.moving_fraction < 1 and max(f.rest_after, f.earliest) + f.rest_margin >= tg.min_gap:
            _fail(
                source,
                "faults.rest_after",
                f.rest_after,
                f"rest faults need max(rest_after, earliest) + rest_margin < targets.min_gap "
                f"(= {tg.min_gap} s) so that every goal segment has room for one",
            )
    if d.block_probability > 0 and d.block_duration[1] >= T:
        _fail(
            source,
            "disturbances.block_duration",
            d.block_duration,
            f"expected blocks shorter than the run ({T:g} s)",
        )
    seen: dict[str, int] = {}
    for i, v in enumerate(c.variants):
        if v.name in seen:
            _fail(
                source,
                f"variants[{i}].name",
                v.name,
                f"variant names must be unique (variants[{seen[v.name]}] has it too); rename one",
            )
        seen[v.name] = i


def _check_variants(c: Campaign, source: str) -> None:
    """Merge and validate every variant's scenario (before any run)."""
    base = c.base_scenario.model_dump()
    # the sampler replaces these per trial: a placeholder goal keeps the check independent of
    # the base scenario's own goals and faults
    placeholder: dict[str, Any] = {
        "simulation": {"duration": c.run_duration},
        "targets": [{"t": 0.0, "q": list(c.targets.low)}],
        "faults": [],
        "disturbances": [],
    }
    for i, v in enumerate(c.variants):
        for keys in SAMPLER_KEYS:
            node: Any = v.overrides
            for k in keys:
                node = node.get(k) if isinstance(node, dict) else None
            if node is not None:
                where = ".".join(keys)
                _fail(
                    source,
                    f"variants[{i}].overrides.{where}",
                    node,
                    f"{where} is set by the campaign's sampler for every trial; remove it "
                    "(use the campaign's seed, duration, [targets], [faults], [disturbances])",
                )
        merged = _deep_merge(_deep_merge(base, v.overrides), placeholder)
        marker = "<variant scenario>"
        try:
            scenario = scenario_from_dict(merged, source=marker)
        except ConfigError as exc:
            # "<marker>: controller.typ: ..." → "file: variants[0].overrides.controller.typ: ..."
            rest = str(exc).removeprefix(marker + ": ")
            raise ConfigError(
                f"{source}: variants[{i}].overrides.{rest} (variant {v.name!r}: the base "
                f"scenario {c.base_path} with these overrides)"
            ) from None
        if "camera" in c.faults.sensors and not scenario.sensors.camera.enabled:
            _fail(
                source,
                "faults.sensors",
                c.faults.sensors,
                f"variant {v.name!r} has no camera (sensors.camera.enabled = false): "
                "remove 'camera' from faults.sensors or enable the camera",
            )
        if v.static_thresholds == "healthy_max" and scenario.fdi.method != "static_spe":
            _fail(
                source,
                f"variants[{i}].static_thresholds",
                v.static_thresholds,
                f"'healthy_max' is for fdi.method = 'static_spe' (the variant has "
                f"{scenario.fdi.method!r}); remove the key",
            )
        data = scenario.model_dump()
        for key in ("targets", "faults", "disturbances"):
            data.pop(key)
        data["simulation"].pop("seed")
        c._variant_data[v.name] = data
        c._variant_scenarios[v.name] = scenario
