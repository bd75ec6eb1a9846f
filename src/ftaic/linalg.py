"""Small batched linear algebra whose result for one trial never depends on the batch.

BLAS-backed ``@`` and ``einsum`` pick different kernels (and summation orders) for different
batch sizes, so trial i of a batch would differ from the same trial run alone in the last
bits. These helpers multiply elementwise and reduce over a fixed axis instead, which gives
the same bits whatever the leading batch shape (tested in ``tests/test_closed_loop.py``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

Array = np.ndarray[Any, Any]


def matvec(a: Array, x: Array) -> Array:
    """A x for A (..., r, c) and x (..., c): shape (..., r)."""
    return (a * x[..., None, :]).sum(axis=-1)


def rmatvec(a: Array, x: Array) -> Array:
    """Aᵀ x for A (..., r, c) and x (..., r): shape (..., c)."""
    return (a * x[..., :, None]).sum(axis=-2)


def dot(a: Array, b: Array) -> Array:
    """Σ_j a_j b_j over the last axis."""
    return (a * b).sum(axis=-1)


def matmul(a: Array, b: Array) -> Array:
    """A B for A (..., r, k) and B (..., k, c): shape (..., r, c)."""
    return (a[..., :, :, None] * b[..., None, :, :]).sum(axis=-2)
