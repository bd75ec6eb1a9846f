"""The deterministic trial sampler of a campaign (see :mod:`ftaic.campaign.spec`).

Trial i draws everything from ``trial_rng(seed, i)``, a generator on
``SeedSequence([seed, i])``: it depends only on (campaign seed, i), never on the number of
trials or on the other trials. Within a trial the draws come in a fixed order and in fixed
numbers (the noise seed, then the goals, the disturbance, the fault), so a healthy trial has the
goals and disturbance it would have had with a fault, and the fault of trial i does not depend on
``healthy_every``. Calibration trials (healthy, for the FDI moments and thresholds) come from a
disjoint stream, ``SeedSequence([seed, CALIBRATION_STREAM, j])``, and their noise seeds are odd
where trial seeds are even, so the two never share a seed.

Every variant of a campaign runs trial i with the same noise seed, goals, fault and
disturbance: a paired comparison.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import numpy as np

from ftaic.campaign.spec import FAULT_PARAMETER, SIGNED_KINDS, Campaign, Variant
from ftaic.scenario import Scenario, _deep_merge, scenario_from_dict

#: the second entropy word of the calibration stream
CALIBRATION_STREAM = 1_000_003
#: noise seeds are 2·x (trials) or 2·x + 1 (calibration), x < 2**61: valid TOML integers
_SEED_BOUND = 2**61


def trial_rng(seed: int, i: int) -> np.random.Generator:
    """The generator of trial i of a campaign with this seed."""
    return np.random.default_rng(np.random.SeedSequence([seed, i]))


def calibration_rng(seed: int, j: int) -> np.random.Generator:
    """The generator of calibration trial j (a stream disjoint from the trials')."""
    return np.random.default_rng(np.random.SeedSequence([seed, CALIBRATION_STREAM, j]))


@dataclass(frozen=True)
class Trial:
    """One sampled trial: what every variant runs (times in s, angles in rad)."""

    #: trial index i (or calibration index j)
    index: int
    #: no sensor fault
    healthy: bool
    #: the scenario's noise seed (simulation.seed), the same for every variant
    seed: int
    #: run duration T (s)
    duration: float
    #: goal schedule ((t, q), ...), the first at t = 0
    targets: tuple[tuple[float, tuple[float, ...]], ...]
    #: None, or the fault in the scenario's [[faults]] form: sensor, kind, channels, t_start,
    #: t_end (None: permanent) and value / rate / sigma as the kind needs
    fault: dict[str, Any] | None
    #: whether the fault starts while the arm moves (None: no fault or an explicit onset range)
    moving: bool | None
    #: ({kind = "block", t_start, duration}, ...)
    disturbances: tuple[dict[str, Any], ...]
    #: a calibration trial (from the calibration stream)
    calibration: bool = False

    @property
    def label(self) -> str:
        """``trial00007`` or ``cal00007``."""
        return f"{'cal' if self.calibration else 'trial'}{self.index:05d}"

    def overrides(self) -> dict[str, Any]:
        """The dict to deep-merge into a variant's scenario (a fresh copy)."""
        faults: list[dict[str, Any]] = []
        if self.fault is not None:
            faults.append({k: v for k, v in self.fault.items() if v is not None})
        return {
            "simulation": {"seed": self.seed, "duration": self.duration},
            "targets": [{"t": t, "q": list(q)} for t, q in self.targets],
            "faults": faults,
            "disturbances": [copy.deepcopy(d) for d in self.disturbances],
        }


def sample_trial(campaign: Campaign, i: int) -> Trial:
    """Trial i of the campaign (any i >= 0; ``trials.count`` only says how many are run)."""
    if isinstance(i, bool) or not isinstance(i, int | np.integer) or i < 0:
        raise ValueError(f"trial index: got {i!r}; expected an integer >= 0")
    i = int(i)
    return _sample(campaign, trial_rng(campaign.seed, i), i, campaign.is_healthy(i), False)


def sample_trials(campaign: Campaign) -> list[Trial]:
    """Trials 0 .. trials.count − 1."""
    return [sample_trial(campaign, i) for i in range(campaign.trials.count)]


def calibration_trial(campaign: Campaign, j: int) -> Trial:
    """Healthy calibration trial j: the trials' goal and disturbance distributions, drawn from
    a disjoint stream (its noise seed is never a trial's)."""
    if isinstance(j, bool) or not isinstance(j, int | np.integer) or j < 0:
        raise ValueError(f"calibration index: got {j!r}; expected an integer >= 0")
    j = int(j)
    return _sample(campaign, calibration_rng(campaign.seed, j), j, True, True)


def trial_scenario(campaign: Campaign, variant: Variant | str, trial: Trial) -> Scenario:
    """The concrete, validated scenario of a variant on a trial."""
    name = variant if isinstance(variant, str) else variant.name
    data = _deep_merge(campaign.variant_data(name), trial.overrides())
    _pin_urdf_gp_box(campaign, name, data)
    data["name"] = f"{campaign.name}-{name}-{trial.label}"
    what = "healthy" if trial.fault is None else f"{trial.fault['sensor']} {trial.fault['kind']}"
    data["description"] = f"campaign {campaign.name}, variant {name}, {trial.label} ({what})"
    return scenario_from_dict(data, source=f"{campaign.source}: variant {name}, {trial.label}")


# -- the draws -------------------------------------------------------------------------


def _sample(
    c: Campaign, rng: np.random.Generator, index: int, healthy: bool, calibration: bool
) -> Trial:
    T = c.run_duration
    # 1. noise seed
    seed = 2 * int(rng.integers(0, _SEED_BOUND)) + (1 if calibration else 0)
    # 2. goals
    times, goals = _draw_targets(c, rng, T)
    targets = tuple((t, tuple(float(x) for x in q)) for t, q in zip(times, goals, strict=True))
    # 3. disturbance
    disturbances = _draw_disturbances(c, rng, T)
    # 4. fault (drawn for healthy trials too, then dropped)
    drawn, moving = _draw_fault(c, rng, T, times)
    fault = None if healthy else drawn
    if healthy:
        moving = None
    return Trial(
        index=index,
        healthy=healthy,
        seed=seed,
        duration=T,
        targets=targets,
        fault=fault,
        moving=moving,
        disturbances=disturbances,
        calibration=calibration,
    )


def _draw_targets(
    c: Campaign, rng: np.random.Generator, T: float
) -> tuple[list[float], np.ndarray]:
    tg = c.targets
    k_min, k_max = tg.changes
    k = int(rng.integers(k_min, k_max + 1))
    u = rng.random(k_max)  # fixed number of draws; the first k are used
    q = rng.uniform(np.asarray(tg.low), np.asarray(tg.high), size=(k_max + 1, c.n_joints))
    slack = T - (k + 1) * tg.min_gap  # >= 0 (checked at load)
    offsets = np.sort(u[:k]) * slack
    times = [0.0] + [float((j + 1) * tg.min_gap + offsets[j]) for j in range(k)]
    return times, q[: k + 1]


def _draw_disturbances(
    c: Campaign, rng: np.random.Generator, T: float
) -> tuple[dict[str, Any], ...]:
    d = c.disturbances
    coin = rng.random()
    duration = float(rng.uniform(d.block_duration[0], d.block_duration[1]))
    where = rng.random()
    if coin >= d.block_probability:
        return ()
    return ({"kind": "block", "t_start": float(where * (T - duration)), "duration": duration},)


def _draw_fault(
    c: Campaign, rng: np.random.Generator, T: float, times: list[float]
) -> tuple[dict[str, Any], bool | None]:
    f = c.faults
    sensor = f.sensors[int(rng.integers(len(f.sensors)))]
    kind = f.kinds[int(rng.integers(len(f.kinds)))]
    dim = c.sensor_dim(sensor)
    all_coin = rng.random()
    one = int(rng.integers(dim))
    moving_coin = rng.random()
    pick = rng.random()
    where = rng.random()
    permanent_coin = rng.random()
    length = float(rng.uniform(f.duration[0], f.duration[1]))
    negative = rng.random() < 0.5
    size = rng.random()

    if f.channels == "all" or (f.channels == "one_or_all" and all_coin < 0.5):
        channels = list(range(dim))
    else:
        channels = [one]

    moving: bool | None
    if isinstance(f.onset, list):
        a, b = f.onset
        t_start = a + where * (b - a)
        moving = None
    else:
        changes = times[1:]
        moving = bool(moving_coin < f.moving_fraction) and bool(changes)
        if moving:
            t_change = changes[min(int(pick * len(changes)), len(changes) - 1)]
            lo, hi = f.moving_delay
            t_start = t_change + lo + where * (hi - lo)
        else:
            j = min(int(pick * len(times)), len(times) - 1)
            t_next = times[j + 1] if j + 1 < len(times) else T
            lo = max(times[j] + f.rest_after, f.earliest)
            hi = t_next - f.rest_margin
            t_start = lo + where * (hi - lo)
    t_start = float(t_start)

    t_end: float | None = None
    if permanent_coin >= f.permanent_fraction:
        t_end = float(min(t_start + length, T))

    fault: dict[str, Any] = {
        "sensor": sensor,
        "kind": kind,
        "channels": channels,
        "t_start": t_start,
        "t_end": t_end,
    }
    param = FAULT_PARAMETER.get(kind)
    if param is not None:
        lo, hi = getattr(getattr(f.magnitude, kind), sensor)
        value = float(lo + size * (hi - lo))
        if kind in SIGNED_KINDS and negative:
            value = -value
        fault[param] = value
    return fault, moving


def _pin_urdf_gp_box(campaign: Campaign, variant: str, data: dict) -> None:
    """A URDF arm's default GP box spans the run's goals (docs/urdf.md#defaults); in a
    campaign it spans the goals' box instead, so that every trial shares one GP. The box is
    :func:`ftaic.sim.build.gp_box` of the variant's scenario (the trial's differs only in
    what the box does not read), within the joint limits of the arm the run builds."""
    s = campaign.variant_scenario(variant)
    if s.robot.model != "urdf" or s.sensors.camera.gp_box_joints is not None:
        return
    from ftaic.robots import robot_from_section
    from ftaic.sim.build import gp_box

    goals = [list(campaign.targets.low), list(campaign.targets.high)]
    low, high = gp_box(s, robot_from_section(s.robot), goals)
    data["sensors"]["camera"]["gp_box_joints"] = [
        [lo, hi] for lo, hi in zip(low, high, strict=True)
    ]
