r"""Mahalanobis distances of residuals, squared and unsquared kept apart (paper Eq. 23).

.. math:: d_M^2(r) = (r - \bar r)^\top C_r^{-1} (r - \bar r), \qquad d_M = \sqrt{d_M^2}

computed with the Cholesky factor L of C_r (C_r = L Lᵀ): d_M² = ‖L⁻¹(r − r̄)‖², never an
explicit inverse.
"""

from __future__ import annotations

import numpy as np

from ftaic.errors import NumericalError
from ftaic.linalg import dot
from ftaic.robots.base import Array


def covariance_cholesky(cov: Array, what: str = "residual covariance") -> Array:
    """Lower Cholesky factor of a (stack of) covariance matrices, symmetrised first."""
    sym = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    try:
        return np.linalg.cholesky(sym)
    except np.linalg.LinAlgError as exc:
        raise NumericalError(
            f"{what} is not positive definite: calibrate with more healthy runs or check that "
            "every sensor used by the test has noise (sigma > 0)"
        ) from exc


def forward_substitution(chol: Array, b: Array) -> Array:
    """z with L z = b for lower-triangular L (..., n, n) and b (..., n)."""
    n = b.shape[-1]
    z = np.empty(np.broadcast_shapes(chol.shape[:-1], b.shape))
    for i in range(n):
        z[..., i] = (b[..., i] - dot(chol[..., i, :i], z[..., :i])) / chol[..., i, i]
    return z


def forward_substitution_matrix(chol: Array, b: Array) -> Array:
    """Z with L Z = B column by column, for L (..., n, n) and B (..., n, c); NaN stays NaN."""
    cols = [forward_substitution(chol, b[..., :, j]) for j in range(b.shape[-1])]
    return np.stack(cols, axis=-1)


def mahalanobis_sq(r: Array, mean: Array, chol: Array) -> Array:
    """Squared Mahalanobis distance d_M² of Eq. (23) by a Cholesky solve, shape (...)."""
    z = forward_substitution(chol, r - mean)
    return dot(z, z)


def mahalanobis(r: Array, mean: Array, chol: Array) -> Array:
    """The unsquared Mahalanobis distance d_M = √(d_M²) of :func:`mahalanobis_sq`."""
    return np.sqrt(mahalanobis_sq(r, mean, chol))
