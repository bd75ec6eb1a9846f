"""Sensor faults (SPEC §3): freeze, bias, drift, gain, noise and dropout, per sensor and channel.

Faults act between the true measurement and the controller. Several may overlap; they are
applied in the order listed. Times are converted to step indices once (SPEC §0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ftaic.robots.base import Array

SENSORS = ("encoder", "velocity", "camera")
FAULT_KINDS = ("freeze", "bias", "drift", "gain", "noise", "dropout")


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


def apply_fault(
    fault: ScheduledFault,
    k: int,
    dt: float,
    clean: Array,
    noisy: Array,
    held: Array | None,
    extra_noise: Array | None,
) -> tuple[Array, Array | None]:
    """Apply one fault to one sensor's reading at step k.

    ``clean`` is the noise-free signal, ``noisy`` the reading so far (after noise and any
    earlier fault), both (..., channels). Returns the new reading and the freeze memory.
    """
    if not fault.active(k):
        return noisy, held
    ch = list(fault.channels)
    out = noisy.copy()
    if fault.kind == "freeze":
        if held is None or k == fault.k_start:
            held = noisy[..., ch].copy()
        out[..., ch] = held
    elif fault.kind == "bias":
        out[..., ch] += fault.value
    elif fault.kind == "drift":
        out[..., ch] += fault.rate * (k - fault.k_start) * dt
    elif fault.kind == "gain":
        out[..., ch] += (fault.value - 1.0) * clean[..., ch]
    elif fault.kind == "noise":
        assert extra_noise is not None  # the sensor suite always provides it for noise faults
        out[..., ch] += fault.sigma * extra_noise[..., ch]
    elif fault.kind == "dropout":
        out[..., ch] = np.nan
    return out, held
