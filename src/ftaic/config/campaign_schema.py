"""The campaign file's schema: one pydantic model per section, every field described.

A campaign names a base scenario, the distributions from which every trial draws its goals,
its sensor fault and its disturbances, and the variants run on every trial. Units: angles
rad, positions m, times s. The loaded campaign (base scenario, merged variants, derived
values) is :class:`ftaic.campaign.spec.Campaign`, a :class:`CampaignFile` with what loading
adds; the checks that need more than one field are :mod:`ftaic.config.campaign_checks`.
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import AfterValidator, Field

from ftaic.config.fields import Section
from ftaic.config.messages import CAMPAIGN_HINTS, CAMPAIGN_REQUIRED, ErrorRules
from ftaic.vocabulary import (
    FAULT_KINDS,
    SENSORS,
    FaultChannels,
    FaultKind,
    FaultOnset,
    SensorName,
    StaticThresholdSource,
    VariantKind,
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


class TrialsSection(Section):
    """``[trials]``: how many trials, and which of them are healthy."""

    count: Annotated[int, Field(ge=1, le=10_000_000)] = Field(
        default=100,
        description="total number of trials (fault + healthy); `ftaic campaign --trials N` "
        "overrides it",
    )
    healthy_every: Annotated[int, Field(ge=0)] = Field(
        default=4,
        description="trial i is healthy (no sensor fault) iff i % healthy_every == "
        "healthy_every - 1; 0: no healthy trial, 1: every trial healthy",
    )


class TargetsSection(Section):
    """``[targets]``: the goal schedule, an initial goal at t = 0 plus ``changes`` changes.

    Goals are uniform in the box [low, high] (rad, per joint). The k change times are uniform
    over the schedules with every gap (from t = 0, between changes, and to the end of the run)
    at least ``min_gap`` s: t_j = j·min_gap + u_(j), u_(1) ≤ … ≤ u_(k) the sorted uniforms on
    [0, T − (k+1)·min_gap].
    """

    low: list[FiniteFloat] = Field(
        default_factory=lambda: [-1.2, -1.2],
        description="lower corner of the goal box, one angle per joint (rad)",
    )
    high: list[FiniteFloat] = Field(
        default_factory=lambda: [1.2, 1.2],
        description="upper corner of the goal box, one angle per joint (rad)",
    )
    changes: Annotated[
        list[Annotated[int, Field(ge=0, le=100)]], _Pair, AfterValidator(_ordered)
    ] = Field(
        default_factory=lambda: [1, 3],
        description="inclusive range [min, max] of the number of goal changes after t = 0 "
        "(uniform)",
    )
    min_gap: _Pos = Field(
        default=3.0,
        description="minimum time between goal times, and from the last change to the end of "
        "the run (s)",
    )


class BiasMagnitude(Section):
    """``bias``: |offset| ranges per sensor (rad, rad/s, m); the sign is random."""

    encoder: NonNegRange = Field(
        default_factory=lambda: [0.005, 0.05], description="|offset| of the encoders (rad)"
    )
    velocity: NonNegRange = Field(
        default_factory=lambda: [0.02, 0.2], description="|offset| of the velocity sensors (rad/s)"
    )
    camera: NonNegRange = Field(
        default_factory=lambda: [0.02, 0.08], description="|offset| of the camera (m)"
    )


class DriftMagnitude(Section):
    """``drift``: |rate| ranges per sensor (rad/s, rad/s², m/s); the sign is random."""

    encoder: NonNegRange = Field(
        default_factory=lambda: [0.01, 0.1], description="|rate| of the encoders (rad/s)"
    )
    velocity: NonNegRange = Field(
        default_factory=lambda: [0.05, 0.5], description="|rate| of the velocity sensors (rad/s²)"
    )
    camera: NonNegRange = Field(
        default_factory=lambda: [0.02, 0.1], description="|rate| of the camera (m/s)"
    )


class GainMagnitude(Section):
    """``gain``: ranges of the factor multiplying the clean signal, per sensor."""

    encoder: PositiveRange = Field(
        default_factory=lambda: [1.05, 1.5], description="factor of the encoders"
    )
    velocity: PositiveRange = Field(
        default_factory=lambda: [1.2, 2.0], description="factor of the velocity sensors"
    )
    camera: PositiveRange = Field(
        default_factory=lambda: [1.05, 1.3], description="factor of the camera"
    )


class NoiseMagnitude(Section):
    """``noise``: ranges of the extra noise standard deviation per sensor (rad, rad/s, m)."""

    encoder: NonNegRange = Field(
        default_factory=lambda: [0.005, 0.05], description="extra noise of the encoders (rad)"
    )
    velocity: NonNegRange = Field(
        default_factory=lambda: [0.01, 0.1],
        description="extra noise of the velocity sensors (rad/s)",
    )
    camera: NonNegRange = Field(
        default_factory=lambda: [0.03, 0.1], description="extra noise of the camera (m)"
    )


class MagnitudeSection(Section):
    """``[faults.magnitude]``: uniform ranges [lo, hi] of each kind's parameter, per sensor.

    ``freeze`` and ``dropout`` have no parameter.
    """

    bias: BiasMagnitude = Field(
        default_factory=BiasMagnitude, description="|value| of a bias (random sign)"
    )
    drift: DriftMagnitude = Field(
        default_factory=DriftMagnitude, description="|rate| of a drift (random sign)"
    )
    gain: GainMagnitude = Field(default_factory=GainMagnitude, description="value of a gain")
    noise: NoiseMagnitude = Field(default_factory=NoiseMagnitude, description="sigma of a noise")


class FaultsSection(Section):
    """``[faults]``: the one sensor fault of every non-healthy trial.

    Sensor and kind are uniform over ``sensors`` and ``kinds``. Onset (``moving_or_rest``): with
    probability ``moving_fraction`` the fault starts ``moving_delay`` s after a goal change
    (uniform over the changes: the arm is moving), else at rest: uniform in
    [t_j + rest_after, t_next − rest_margin] of a goal segment j (uniform over the segments,
    the initial one included; t_next is the next change or the end of the run), never before
    ``earliest``. An explicit onset [a, b] draws t_start uniformly from it.
    """

    sensors: Annotated[list[SensorName], Field(min_length=1)] = Field(
        default_factory=lambda: list(SENSORS), description="sensors a fault may hit (uniform)"
    )
    kinds: Annotated[list[FaultKind], Field(min_length=1)] = Field(
        default_factory=lambda: list(FAULT_KINDS),
        description="fault kinds (uniform), docs/conventions.md#faults-and-disturbances",
    )
    onset: FaultOnset | NonNegRange = Field(
        default="moving_or_rest",
        description='"moving_or_rest", or a range [a, b] (s) from which t_start is drawn uniformly',
    )
    moving_fraction: Fraction = Field(
        default=0.5,
        description='share of faults injected while the arm moves (onset = "moving_or_rest")',
    )
    moving_delay: NonNegRange = Field(
        default_factory=lambda: [0.1, 0.5],
        description="a moving fault starts this long after its goal change, uniform in "
        "[lo, hi] (s)",
    )
    rest_after: _NonNeg = Field(
        default=2.0,
        description="a rest fault starts at least this long after the last goal change (s)",
    )
    rest_margin: _Pos = Field(
        default=0.5,
        description="...and at least this long before the next change or the end of the run (s)",
    )
    earliest: _NonNeg = Field(default=1.0, description="no fault starts before this time (s)")
    permanent_fraction: Fraction = Field(
        default=0.7,
        description="share of permanent faults (until the end of the run); the others last "
        "`duration`",
    )
    duration: PositiveRange = Field(
        default_factory=lambda: [0.5, 4.0],
        description="duration of a non-permanent fault, uniform in [lo, hi] (s); cut at the "
        "end of the run",
    )
    channels: FaultChannels = Field(
        default="one_or_all",
        description='"one_or_all": one random channel or all of the sensor\'s channels '
        '(50/50); or always "one" or always "all"',
    )
    magnitude: MagnitudeSection = Field(
        default_factory=MagnitudeSection, description="ranges of each kind's parameter"
    )


class DisturbancesSection(Section):
    """``[disturbances]``: at most one ``block`` (the arm held still, docs/conventions.md#faults-and-disturbances) per trial.

    With probability ``block_probability`` a trial (healthy or not) gets a block of duration
    uniform in ``block_duration`` starting uniformly in [0, T − duration].
    """

    block_probability: Fraction = Field(
        default=0.1, description="probability that a trial has a block"
    )
    block_duration: PositiveRange = Field(
        default_factory=lambda: [0.2, 1.0], description="duration range of a block (s)"
    )


class Variant(Section):
    """``[[variants]]``: one controller/detector set-up run on every trial.

    The variant's scenario is the base scenario with ``overrides`` deep-merged into it (tables
    merge key by key, any other value replaces). The sampler sets simulation.seed,
    simulation.duration, targets, faults and disturbances of every trial: overriding them is an
    error.
    """

    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$", max_length=64)] = Field(
        description="unique; names the variant's results (letters, digits, '_', '-', '.')"
    )
    label: str = Field(
        default="", description="human-readable label for tables and plots (empty: the name)"
    )
    kind: VariantKind = Field(
        default="scenario",
        description='"scenario": the scenario\'s ftaic controller and detector; "ukf": the '
        "Kalman baseline (a UKF on the same sensors with a NIS test, driving controller.pid; "
        "it reads fdi.enabled, fdi.alpha and fdi.recovery, ignores controller.type and "
        "fdi.method)",
    )
    overrides: dict[str, Any] = Field(
        default_factory=dict,
        description='a table deep-merged into the base scenario, e.g. {controller = {type = "aic"}}',
    )
    static_thresholds: StaticThresholdSource = Field(
        default="scenario",
        description='for fdi.method = "static_spe": "scenario" uses fdi.static_thresholds as '
        'written; "healthy_max" sets each sensor\'s ψ_s to the largest SPE of that sensor in '
        "the campaign's healthy calibration trials (no false alarm on them)",
    )

    @property
    def title(self) -> str:
        """The label, or the name when there is none."""
        return self.label or self.name


class CampaignFile(Section):
    """A campaign file: a base scenario, the distributions of every trial's goals, fault and
    disturbances, and the variants run on every trial (a paired comparison)."""

    name: str = Field(default="campaign", description="name of the campaign (in its outputs)")
    description: str = Field(default="", description="free text")
    base: str = Field(description="path of the base scenario, relative to the campaign file")
    seed: Annotated[int, Field(ge=0)] = Field(
        default=1, description="campaign seed: trial i depends only on (seed, i)"
    )
    duration: _Pos | None = Field(
        default=None,
        description="run duration (s); omitted: the base scenario's simulation.duration",
    )
    trials: TrialsSection = Field(
        default_factory=TrialsSection, description="how many trials, which are healthy"
    )
    targets: TargetsSection = Field(
        default_factory=TargetsSection, description="the goal schedule of every trial"
    )
    faults: FaultsSection = Field(
        default_factory=FaultsSection, description="the sensor fault of every non-healthy trial"
    )
    disturbances: DisturbancesSection = Field(
        default_factory=DisturbancesSection, description="the block disturbances"
    )
    variants: Annotated[list[Variant], Field(min_length=1)] = Field(
        description="the set-ups run on every trial (at least one)"
    )
    calibration_campaign: str | None = Field(
        default=None,
        description="a campaign file (relative to this one) whose calibration trials calibrate "
        "this campaign's variants, each by the variant of the same name there: an "
        "out-of-distribution test (docs/campaigns.md#out-of-distribution); omitted: this "
        "campaign's own",
    )


#: the campaign's error messages (ftaic.config.messages)
CAMPAIGN_ERRORS = ErrorRules(root=CampaignFile, hints=CAMPAIGN_HINTS, required=CAMPAIGN_REQUIRED)
