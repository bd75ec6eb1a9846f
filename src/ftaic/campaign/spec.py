"""Campaign files: a validated description of a Monte Carlo study, loaded from TOML.

A campaign names a base scenario (docs/scenario-format.md), the distributions from which every
trial draws its goals, its sensor fault (docs/conventions.md#faults-and-disturbances) and its
disturbances, and the *variants* (controller and
detector set-ups) that are all run on the same trials (a paired comparison). The sampler is in
:mod:`ftaic.campaign.sampling`. Units: angles rad, positions m, times s.

Like scenario files, campaign files are strict: unknown keys are errors, and every problem is a
one-line :class:`~ftaic.errors.ConfigError` naming the file, the key path, the value received and
the fix. The scenario of every variant (base + overrides) is validated when the campaign is
loaded, so that mistakes appear before any run. The format, field by field: ``ftaic schema
campaign`` or ``docs/scenario-format.md``; the schema is :mod:`ftaic.config.campaign_schema`, its
checks :mod:`ftaic.config.campaign_checks`. Sketch::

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
from pathlib import Path
from typing import Any

from pydantic import PrivateAttr, ValidationError

from ftaic import scenario as _scenario
from ftaic.config import campaign_checks as _checks
from ftaic.config import campaign_schema as _schema
from ftaic.config import messages as _messages
from ftaic.config.campaign_checks import (
    SAMPLER_KEYS,
    check_campaign,
    check_overrides,
    check_variant,
)
from ftaic.config.campaign_schema import (
    CAMPAIGN_ERRORS,
    BiasMagnitude,
    CampaignFile,
    DisturbancesSection,
    DriftMagnitude,
    FaultsSection,
    FiniteFloat,
    Fraction,
    GainMagnitude,
    MagnitudeSection,
    NoiseMagnitude,
    NonNegRange,
    PositiveRange,
    TargetsSection,
    TrialsSection,
    Variant,
)
from ftaic.config.merge import deep_merge
from ftaic.config.scenario_load import load_scenario, scenario_from_dict
from ftaic.config.scenario_schema import Scenario
from ftaic.config.toml_io import drop_none, model_to_toml, read_toml
from ftaic.errors import ConfigError
from ftaic.robots import robot_dims
from ftaic.vocabulary import FAULT_KINDS, FAULT_PARAMETER, SENSORS, FaultKind, SensorName

__all__ = [
    "FAULT_KINDS",
    "FAULT_PARAMETER",
    "SAMPLER_KEYS",
    "SENSORS",
    "SIGNED_KINDS",
    "BiasMagnitude",
    "Campaign",
    "CampaignFile",
    "DisturbancesSection",
    "DriftMagnitude",
    "FaultKind",
    "FaultsSection",
    "FiniteFloat",
    "Fraction",
    "GainMagnitude",
    "MagnitudeSection",
    "NoiseMagnitude",
    "NonNegRange",
    "PositiveRange",
    "SensorName",
    "TargetsSection",
    "TrialsSection",
    "Variant",
    "campaign_from_dict",
    "load_campaign",
]

#: kinds whose magnitude gets a random sign
SIGNED_KINDS = frozenset({"bias", "drift"})


class Campaign(CampaignFile):
    """A loaded campaign: the file's fields (:class:`~ftaic.config.campaign_schema.CampaignFile`),
    its validated base scenario and every variant's merged scenario. Load it with
    :func:`load_campaign`; sample with :func:`ftaic.campaign.sampling.sample_trial`."""

    _source: str = PrivateAttr(default="<dict>")
    _base_path: Path | None = PrivateAttr(default=None)
    _base_scenario: Scenario | None = PrivateAttr(default=None)
    _variant_data: dict[str, dict[str, Any]] = PrivateAttr(default_factory=dict)
    _variant_scenarios: dict[str, Scenario] = PrivateAttr(default_factory=dict)
    _calibration_source: Campaign | None = PrivateAttr(default=None)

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
        return robot_dims(self.base_scenario.robot)[1]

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

    @property
    def calibration_source(self) -> Campaign:
        """The campaign whose calibration trials calibrate this one's variants: the file
        of ``calibration_campaign``, else this campaign."""
        source = getattr(self, "_calibration_source", None)  # absent: pickled by an older version
        return self if source is None else source

    def with_trials(self, count: int) -> Campaign:
        """The same campaign with ``trials.count = count`` (the ``--trials`` option)."""
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise ConfigError(f"--trials: got {count!r}; expected an integer >= 1")
        return self.model_copy(update={"trials": self.trials.model_copy(update={"count": count})})

    def to_toml(self) -> str:
        return model_to_toml(self)


# -- loading ---------------------------------------------------------------------------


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
        raise ConfigError(_messages.not_a_table(source, data))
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
    if c.calibration_campaign is not None:
        c._calibration_source = _calibration_campaign(c, Path(base_dir), source)
    return c


def _calibration_campaign(c: Campaign, base_dir: Path, source: str) -> Campaign:
    """The campaign of ``calibration_campaign``, loaded; it must hold every variant."""
    path = base_dir / str(c.calibration_campaign)
    if not path.is_file():
        raise ConfigError(
            f"{source}: calibration_campaign: got {c.calibration_campaign!r}; no campaign file "
            f"at {path}: give the path of an existing campaign, relative to this file"
        )
    other = load_campaign(path)
    if other.calibration_campaign is not None:
        raise ConfigError(f"{source}: calibration_campaign: {path} has a calibration_campaign of "
                          "its own; give the campaign that calibrates on its own trials")  # fmt: skip
    names = {v.name for v in other.variants}
    for v in c.variants:
        if v.name not in names:
            raise ConfigError(
                f"{source}: calibration_campaign: {path} has no variant {v.name!r}; every "
                f"variant must be there (it has {', '.join(sorted(names))})"
            )
    return other


def _read_toml(path: Path) -> dict[str, Any]:
    # campaign files never had the scenario's "permission denied" line: kept as it was
    return read_toml(path, "campaign", permission_hint=False)


def _format_campaign_error(exc: ValidationError, source: str, data: dict) -> str:
    """One line: file, key path, value received, what is expected (first problem only)."""
    return _messages.format_validation_error(exc, source, data, CAMPAIGN_ERRORS)


def _check_campaign(c: Campaign, source: str) -> None:
    """Checks that need more than one field, or the base scenario."""
    check_campaign(c, c.base_scenario, c.run_duration, source)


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
        check_overrides(i, v, source)
        merged = deep_merge(deep_merge(base, v.overrides), placeholder)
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
        check_variant(c, i, scenario, source)
        data = scenario.model_dump()
        for key in ("targets", "faults", "disturbances"):
            data.pop(key)
        data["simulation"].pop("seed")
        c._variant_data[v.name] = data
        c._variant_scenarios[v.name] = scenario


# Private names that were this module's own (or imported from ftaic.scenario) before the schema
# moved to ftaic.config: not the public interface, kept for the scripts that import them.
_Section = _schema.Section
_fail = _checks._fail
_ordered = _schema._ordered
_NonNeg, _Pos, _Pair = _schema._NonNeg, _schema._Pos, _schema._Pair
_TIME_RANGE = _messages._TIME_RANGE
_HINTS = _messages.CAMPAIGN_HINTS
_REQUIRED = _messages.CAMPAIGN_REQUIRED
_BOUND_ERRORS = _messages._BOUND_ERRORS
_deep_merge = deep_merge
_drop_none = drop_none
_expected = _messages._expected
_is_union_tag = _messages._is_union_tag
_key = _messages._key
_lookup = _messages._lookup
_path = _messages._path
_section_at = _scenario._section_at
_show = _messages.show
