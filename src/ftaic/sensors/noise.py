"""Seeded standard-normal streams, one per trial, handed out one step at a time.

Each trial owns a :class:`numpy.random.Generator`; rows are drawn in fixed-size blocks so a
trial's noise depends only on its own seed, never on the batch it runs in (SPEC §0).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ftaic.robots.base import Array

BLOCK_ROWS = 1024


class BatchNormalStream:
    """Standard-normal rows of width ``dim`` for B trials: :meth:`next` returns (B, dim)."""

    def __init__(self, generators: Sequence[np.random.Generator], dim: int) -> None:
        self._generators = list(generators)
        self._dim = dim
        self._block: Array = np.empty((len(self._generators), 0, dim))
        self._row = 0

    def next(self) -> Array:
        if self._row >= self._block.shape[1]:
            self._block = np.stack(
                [g.standard_normal((BLOCK_ROWS, self._dim)) for g in self._generators]
            )
            self._row = 0
        row = self._block[:, self._row, :]
        self._row += 1
        return row


def child_seed(seed: int | np.random.SeedSequence, stream: int) -> np.random.SeedSequence:
    """Child ``stream`` of a trial's seed, derived without ``ss.spawn()``: spawn() mutates
    the caller's SeedSequence, so a reused (or twice-consulted) seed would give new noise."""
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    return np.random.SeedSequence(
        ss.entropy, spawn_key=(*ss.spawn_key, stream), pool_size=ss.pool_size
    )


def trial_generators(
    seeds: Sequence[int | np.random.SeedSequence], stream: int, streams: int = 3
) -> list[np.random.Generator]:
    """One Generator per trial for stream ``stream`` of ``streams`` of each trial's seed."""
    if not 0 <= stream < streams:
        raise ValueError(f"stream {stream} out of range for {streams} streams")
    return [np.random.default_rng(child_seed(seed, stream)) for seed in seeds]
