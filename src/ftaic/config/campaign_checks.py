"""The campaign's checks that need more than one field, the base scenario or a variant's
merged scenario: that the distributions can be drawn from within the run, that names are
unique, that a variant leaves the sampler's keys alone and has what the campaign asks of it.

Each check raises the one-line ``ConfigError`` of the first problem, in the order of the
file's sections.
"""

from __future__ import annotations

from typing import Any, NoReturn

from ftaic.config.campaign_schema import CampaignFile, Variant
from ftaic.config.messages import show
from ftaic.config.scenario_schema import Scenario
from ftaic.errors import ConfigError

#: scenario keys that the sampler sets for every trial: a variant may not override them
SAMPLER_KEYS: tuple[tuple[str, ...], ...] = (
    ("simulation", "seed"),
    ("simulation", "duration"),
    ("targets",),
    ("faults",),
    ("disturbances",),
)


def _fail(source: str, field: str, value: Any, expected: str) -> NoReturn:
    raise ConfigError(f"{source}: {field}: got {show(value)}; {expected}")


def check_campaign(c: CampaignFile, base: Scenario, run_duration: float, source: str) -> None:
    """Checks that need more than one field, or the base scenario (``run_duration``: T, the
    campaign's duration or the base scenario's)."""
    T = run_duration
    if base.simulation.dt > T:
        _fail(source, "duration", T, f"expected at least one step of dt = {base.simulation.dt} s")
    _check_targets(c, len(base.robot.q0), T, source)
    _check_fault_lists(c, source)
    if isinstance(c.faults.onset, list):
        _check_onset_range(c, T, source)
    else:
        _check_moving_or_rest(c, source)
    d = c.disturbances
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


def _check_targets(c: CampaignFile, n: int, T: float, source: str) -> None:
    """A goal box of n joints with low <= high; the goal changes fit in the run."""
    tg = c.targets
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


def _check_fault_lists(c: CampaignFile, source: str) -> None:
    """Each sensor and kind at most once."""
    f = c.faults
    lists: tuple[tuple[str, list[str]], ...] = (
        ("sensors", list(f.sensors)),
        ("kinds", list(f.kinds)),
    )
    for name, values in lists:
        dup = sorted({v for v in values if values.count(v) > 1})
        if dup:
            _fail(source, f"faults.{name}", values, f"each entry once (repeated: {', '.join(dup)})")


def _check_onset_range(c: CampaignFile, T: float, source: str) -> None:
    """An explicit onset [a, b]: not before ``earliest``, before the end of the run."""
    f = c.faults
    assert isinstance(f.onset, list)
    a, b = f.onset
    if a < f.earliest:
        _fail(
            source, "faults.onset", f.onset, f"expected a start >= faults.earliest = {f.earliest} s"
        )
    if b >= T:
        _fail(
            source, "faults.onset", f.onset, f"expected an end before the end of the run ({T:g} s)"
        )


def _check_moving_or_rest(c: CampaignFile, source: str) -> None:
    """Onset "moving_or_rest": a goal change to move after, room for a rest fault."""
    tg, f = c.targets, c.faults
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


def check_overrides(i: int, v: Variant, source: str) -> None:
    """The variant ``variants[i]`` overrides none of the keys the sampler sets."""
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


def check_variant(c: CampaignFile, i: int, scenario: Scenario, source: str) -> None:
    """The merged scenario of ``variants[i]`` has a camera if faults may hit it, and the
    detector its static thresholds are for."""
    v = c.variants[i]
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
