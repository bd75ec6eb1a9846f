"""A sensor fault's size in σ of the channel it hits, and when its deviation reaches 4σ
(issue #12's detection tables, docs/campaigns.md#detection-by-fault-size).

Size, largest over the faulty channels, σ the channel's noise:

- bias |b|/σ; noise: the added σ over σ;
- gain |g − 1|·|signal|/σ, the signal at onset (the true q or q̇; the camera's last reading
  before onset);
- drift |rate|·duration/σ, duration the fault's active span;
- freeze: its observable excursion, max |truth − frozen value|/σ over the fault's span (the
  camera's truth is not recorded: NaN);
- dropout: NaN (a missing reading has no size; dropouts are counted apart).

The 4σ step: a step fault's onset (bias, noise, gain; a gain below 4σ: never); a drift's
when |rate|·t reaches 4σ; a freeze's when the excursion first does.
"""

from __future__ import annotations

import math

import numpy as np

from ftaic.scenario import Scenario
from ftaic.sim.result import SimulationResult

SIZE_SIGMA = 4.0  # the deviation from which detection delays are counted


def _parameter(value: float | None) -> float:
    """A fault's parameter (the scenario's checks make it present for its kind)."""
    assert value is not None
    return float(value)


def _sigma(scenario: Scenario, sensor: str) -> float:
    return max(float(getattr(scenario.sensors, sensor).sigma), 1e-12)


def _signals(result: SimulationResult, sensor: str) -> tuple[np.ndarray, np.ndarray]:
    """(truth, reading) per step of the sensor (empty when not recorded)."""
    if sensor == "encoder":
        return result.q, result.y_q
    if sensor == "velocity":
        return result.dq, result.y_dq
    return np.empty((0, 0)), result.y_v


def _span(scenario: Scenario, i: int) -> tuple[int, int]:
    f = scenario.faults[i]
    k_end = scenario.n_steps if f.t_end is None else scenario.step_of(f.t_end)
    return scenario.step_of(f.t_start), min(k_end, scenario.n_steps)


def _freeze_excursion(result: SimulationResult, scenario: Scenario, i: int) -> np.ndarray:
    """|truth − frozen value| per step of the fault's span (max over its channels), in σ."""
    f = scenario.faults[i]
    truth, reading = _signals(result, f.sensor)
    k0, k1 = _span(scenario, i)
    if truth.shape[0] < k1 or reading.shape[0] <= k0:
        return np.full(0, np.nan)
    channels = f.channels if f.channels is not None else list(range(truth.shape[1]))
    gap = np.abs(truth[k0:k1, channels] - reading[k0, channels]).max(axis=1)
    return gap / _sigma(scenario, f.sensor)


def fault_size_sigma(result: SimulationResult, scenario: Scenario, i: int) -> float:
    """Fault i's size in σ of its channel (module doc); NaN when it has none."""
    f = scenario.faults[i]
    sigma, (k0, k1) = _sigma(scenario, f.sensor), _span(scenario, i)
    dt = scenario.simulation.dt
    if f.kind in ("bias", "noise"):
        return abs(_parameter(f.value if f.kind == "bias" else f.sigma)) / sigma
    if f.kind == "drift":
        return abs(_parameter(f.rate)) * (k1 - k0) * dt / sigma
    if f.kind == "gain":
        truth, reading = _signals(result, f.sensor)
        source, k = (reading, k0 - 1) if f.sensor == "camera" else (truth, k0)
        if source.shape[0] <= max(k, 0):
            return math.nan
        channels = f.channels if f.channels is not None else list(range(source.shape[1]))
        gain = abs(_parameter(f.value) - 1.0)
        return gain * float(np.abs(source[max(k, 0), channels]).max()) / sigma
    if f.kind == "freeze":
        excursion = _freeze_excursion(result, scenario, i)
        return float(excursion.max()) if excursion.size else math.nan
    return math.nan


def four_sigma_step(result: SimulationResult, scenario: Scenario, i: int) -> int | None:
    """The first step at which fault i's deviation reaches 4σ (module doc); None: never
    (or a dropout, which has no deviation)."""
    f = scenario.faults[i]
    k0, k1 = _span(scenario, i)
    size = fault_size_sigma(result, scenario, i)
    if f.kind == "dropout" or not size >= SIZE_SIGMA:
        return None
    if f.kind == "drift":
        rate = abs(_parameter(f.rate))
        steps = SIZE_SIGMA * _sigma(scenario, f.sensor) / rate / scenario.simulation.dt
        return k0 + math.ceil(steps - 1e-9)
    if f.kind == "freeze":
        idx = np.flatnonzero(_freeze_excursion(result, scenario, i) >= SIZE_SIGMA)
        return None if idx.size == 0 else k0 + int(idx[0])
    return k0
