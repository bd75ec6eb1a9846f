"""Seeds and random streams (docs/conventions.md#seeds-and-random-streams).

A trial's seed is an ``int`` or a :class:`numpy.random.SeedSequence`; each trial derives its
own child streams from it, one per use, so a trial's noise depends only on its own seed,
never on the batch it runs in, and the same seed gives bit-identical results.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

Seed = int | np.random.SeedSequence

#: index of each trial's child streams
SENSOR_NOISE_STREAM = 0
FAULT_NOISE_STREAM = 1
STREAMS = 3


def seed_id(seed: Seed) -> int:
    """The integer a result reports for a seed (a SeedSequence's entropy; −1 if none)."""
    if isinstance(seed, np.random.SeedSequence):
        return int(seed.entropy) if isinstance(seed.entropy, int) else -1  # type: ignore[arg-type]
    return int(seed)


def child_seed(seed: Seed, stream: int) -> np.random.SeedSequence:
    """Child ``stream`` of a trial's seed, derived without ``ss.spawn()``: spawn() mutates
    the caller's SeedSequence, so a reused (or twice-consulted) seed would give new noise."""
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    return np.random.SeedSequence(
        ss.entropy, spawn_key=(*ss.spawn_key, stream), pool_size=ss.pool_size
    )


def trial_generators(seeds: Sequence[Seed], stream: int) -> list[np.random.Generator]:
    """One Generator per trial for child stream ``stream`` of each trial's seed."""
    if not 0 <= stream < STREAMS:
        raise ValueError(f"stream {stream} out of range for {STREAMS} streams")
    return [np.random.default_rng(child_seed(seed, stream)) for seed in seeds]
