"""Sensor faults (docs/conventions.md#faults-and-disturbances): freeze, bias, drift, gain,
noise and dropout, per sensor and channel.

Faults act between the true measurement and the controller. Several may overlap; they are
applied in the order listed (:mod:`ftaic.sensors.injection`, shared by both paths). Times
are converted to step indices once (docs/conventions.md#event-times).
"""

from __future__ import annotations

from dataclasses import dataclass

from ftaic.vocabulary import FAULT_KINDS, SENSORS

__all__ = ["FAULT_KINDS", "SENSORS", "ScheduledFault"]


@dataclass(frozen=True)
class ScheduledFault:
    """A fault with its active steps ``k_start <= k < k_end``.

    ``channels`` are 0-based indices into the sensor's channels; ``value`` is the bias offset
    or the gain factor, ``rate`` the drift rate per second, ``sigma`` the extra noise level.
    """

    sensor: str
    kind: str
    channels: tuple[int, ...]
    k_start: int
    k_end: int
    value: float = 0.0
    rate: float = 0.0
    sigma: float = 0.0

    def active(self, k: int) -> bool:
        return self.k_start <= k < self.k_end
