r"""Moments of healthy residuals, r̄ = E[r] and C_r = Cov[r] (paper §IV-C,
docs/conventions.md#fault-detection).

``"time_varying"``: per step k across healthy Monte Carlo runs (the paper's reading: a time-
varying ellipsoid). ``"static"``: pooled over all steps and runs. Accumulated streaming, one
batch of runs at a time, so memory does not grow with the number of runs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ftaic.diagnosis.mahalanobis import covariance_cholesky
from ftaic.errors import NumericalError
from ftaic.robots.base import Array

MOMENT_KINDS = ("time_varying", "static")


class MomentAccumulator:
    """Σ r, Σ r rᵀ and the counts, per step, over batches of runs (NaN = missing)."""

    def __init__(self, n_steps: int, dim: int) -> None:
        self.count = np.zeros((n_steps, dim, dim))
        self.sum = np.zeros((n_steps, dim, dim))  # Σ r_i over runs where i and j present
        self.sum_outer = np.zeros((n_steps, dim, dim))
        self.runs = 0

    def add(self, residuals: Array) -> None:
        """Add a batch of runs, residuals of shape (B, K, dim)."""
        present = np.isfinite(residuals)
        r = np.where(present, residuals, 0.0)
        both = present[..., :, None] & present[..., None, :]
        self.count += both.sum(axis=0)
        self.sum += (r[..., :, None] * both).sum(axis=0)
        self.sum_outer += (r[..., :, None] * r[..., None, :]).sum(axis=0)
        self.runs += residuals.shape[0]

    def moments(self, kind: str = "time_varying", window: int = 0) -> ResidualMoments:
        """Mean and covariance; ``window`` pools steps k−w..k+w for time-varying moments."""
        count, s, so = self.count, self.sum, self.sum_outer
        if kind == "static":
            count, s, so = (a.sum(axis=0, keepdims=True) for a in (count, s, so))
        elif window > 0:
            count, s, so = (_box_filter(a, window) for a in (count, s, so))
        with np.errstate(invalid="ignore", divide="ignore"):
            mean_ij = s / count  # mean of r_i over the runs where r_j is present too
            diag_count = np.diagonal(count, axis1=-2, axis2=-1)
            mean = np.diagonal(s, axis1=-2, axis2=-1) / diag_count
            cov = (so - count * mean_ij * np.swapaxes(mean_ij, -1, -2)) / (count - 1)
        return ResidualMoments(kind=kind, mean=mean, cov=cov, runs=self.runs)


def _box_filter(a: Array, w: int) -> Array:
    c = np.cumsum(np.concatenate([np.zeros_like(a[:1]), a], axis=0), axis=0)
    k = np.arange(a.shape[0])
    lo, hi = np.clip(k - w, 0, a.shape[0]), np.clip(k + w + 1, 0, a.shape[0])
    return c[hi] - c[lo]


@dataclass(frozen=True)
class ResidualMoments:
    """r̄ (K, d) and C_r (K, d, d) per step, or (1, d) and (1, d, d) when static."""

    kind: str
    mean: Array
    cov: Array
    runs: int

    @property
    def dim(self) -> int:
        return int(self.mean.shape[-1])

    def at(self, k: int) -> tuple[Array, Array]:
        i = 0 if self.kind == "static" else k
        return self.mean[i], self.cov[i]

    def cholesky_full(self) -> Array:
        """Cholesky factors for the steps where every channel is present (NaN elsewhere)."""
        out = np.full(self.cov.shape, np.nan)
        ok = np.all(np.isfinite(self.cov), axis=(-1, -2))
        if ok.any():
            cov = self.cov[ok] + _jitter(self.cov[ok])
            try:
                out[ok] = np.linalg.cholesky(0.5 * (cov + np.swapaxes(cov, -1, -2)))
            except np.linalg.LinAlgError:
                for i in np.flatnonzero(ok):
                    out[i] = covariance_cholesky(self.cov[i] + _jitter(self.cov[i]))
        return out


def _jitter(cov: Array) -> Array:
    """A tiny diagonal loading (1e-12 of the mean variance) against round-off."""
    d = cov.shape[-1]
    scale = np.trace(cov, axis1=-2, axis2=-1)[..., None, None] / d
    return 1e-12 * scale * np.eye(d) + 1e-300 * np.eye(d)


def sub_cholesky(cov: Array, channels: Array) -> Array:
    """Cholesky factor of the covariance of a subset of channels (missing ones dropped)."""
    sub = cov[np.ix_(channels, channels)]
    if not np.all(np.isfinite(sub)):
        raise NumericalError(
            "no healthy moments for this set of residual channels: calibrate on runs with the "
            "same sensor set-up (frame rate, enabled sensors)"
        )
    return covariance_cholesky(sub + _jitter(sub))
