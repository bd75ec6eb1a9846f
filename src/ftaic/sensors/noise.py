"""Seeded standard-normal streams, one per trial, handed out one step at a time.

Each trial owns a :class:`numpy.random.Generator`; rows are drawn in fixed-size blocks so a
trial's noise depends only on its own seed, never on the batch it runs in
(docs/conventions.md#seeds-and-random-streams).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ftaic.robots.base import Array
from ftaic.seeds import child_seed, trial_generators

__all__ = ["BLOCK_ROWS", "BatchNormalStream", "child_seed", "trial_generators"]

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
