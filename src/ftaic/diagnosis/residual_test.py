"""One probabilistically robust residual test: distance, threshold and decision apart."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ftaic.diagnosis.mahalanobis import forward_substitution_matrix, mahalanobis_sq
from ftaic.diagnosis.moments import ResidualMoments, sub_cholesky
from ftaic.diagnosis.threshold import (
    finite_sample_alpha_floor,
    finite_sample_threshold,
    normalising_bound,
)
from ftaic.errors import ConfigError
from ftaic.linalg import dot, matvec
from ftaic.robots.base import Array


@dataclass(frozen=True)
class TestOutcome:
    """Per trial: d_M² (NaN when no channel is present), the number of channels tested n_r,
    the threshold on d_M², the normalised statistic (d²/(n_r/α), d/(n_r/α) for the
    paper-literal form, d²/t_N(n_r, α) for the finite-sample form; an alarm is above
    ``level``), the alarm, and per-channel z-scores."""

    d2: Array
    n_r: Array
    threshold: Array
    normalized: Array
    alarm: Array
    z: Array


@dataclass
class ResidualTest:
    """Alarm when the residual leaves the healthy ellipsoid: d_M² > n_r/α.

    ``channels`` are the indices of this test's residual in the stacked residual
    [ε_yq, ε_yq̇, ε_yv]; ``level`` ≥ 1 raises the threshold for run-level control.
    ``form = "finite_sample"`` alarms above the finite-sample threshold t_N(n_r, α) with
    N = ``moments.runs`` (:func:`ftaic.diagnosis.threshold.finite_sample_threshold`); it
    needs N > n_r/α for the test's full channel set (ConfigError otherwise).
    """

    name: str
    moments: ResidualMoments
    channels: tuple[int, ...]
    alpha: float
    form: str = "squared"
    level: float = 1.0
    chol: Array = field(init=False, repr=False)
    whiten: Array = field(init=False, repr=False)
    sd: Array = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.chol = self.moments.cholesky_full()
        # L⁻¹ per step, once: then d_M² = ‖L⁻¹(r − r̄)‖² is one product per step
        d = self.chol.shape[-1]
        eye = np.broadcast_to(np.eye(d), self.chol.shape)
        self.whiten = forward_substitution_matrix(self.chol, eye)
        self.sd = np.sqrt(np.diagonal(self.moments.cov, axis1=-2, axis2=-1))
        if self.form == "finite_sample":
            self._check_finite_sample_threshold_exists()

    def _check_finite_sample_threshold_exists(self) -> None:
        d, runs = len(self.channels), self.moments.runs
        if np.isfinite(finite_sample_threshold(d, runs, self.alpha)):
            return
        floor = float(finite_sample_alpha_floor(d, runs))
        raise ConfigError(
            f"fdi.threshold_form = 'finite_sample': with {runs} calibration runs no threshold "
            f"bounds the {self.name} test's false-alarm rate by fdi.alpha = {self.alpha:g} "
            f"(its {d} channels allow no less than n_r/N = {floor:.3g}); raise "
            f"fdi.calibration_runs above {d / self.alpha:g} or fdi.alpha above {floor:.3g}"
        )

    def bounds(self, n_r: Array) -> Array:
        """The bound b(n_r) the statistic is divided by, for n_r channels present (n_r = 0
        counts as 1): n_r/α, or the finite-sample threshold for N = ``moments.runs``."""
        return normalising_bound(np.maximum(n_r, 1), self.alpha, self.form, self.moments.runs)

    def z_scores(self, k: int, residual: Array) -> Array:
        """Each channel's z-score (r − r̄_k)/σ_k at step k, (B, d) of the test's channels;
        NaN where the reading is missing or the healthy σ is 0 (no scale to measure it on).
        Exclusions do not apply: precision learning reads an isolated channel too."""
        r = residual[:, list(self.channels)]
        mean, _ = self.moments.at(k)
        sd = self.sd[0 if self.moments.kind == "static" else k]
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(sd > 0, (r - mean) / sd, np.nan)

    def evaluate(self, k: int, residual: Array, excluded: Array | None = None) -> TestOutcome:
        """The detection logic, Eq. (22), at step k: alarm when the normalised statistic
        d_M²/(n_r/α) (the paper-literal form: d_M/(n_r/α)) exceeds the level. ``residual``
        (B, D) stacked; ``excluded`` (B, D) drops channels."""
        r = residual[:, list(self.channels)]
        present = np.isfinite(r)
        if excluded is not None:
            present &= ~excluded[:, list(self.channels)]
        mean, cov = self.moments.at(k)
        B, d = r.shape
        d2 = np.full(B, np.nan)
        full = present.all(axis=1)
        i = 0 if self.moments.kind == "static" else k
        chol_ok = bool(np.isfinite(self.chol[i, 0, 0]))
        if chol_ok and full.all():
            z = matvec(self.whiten[i], r - mean)
            d2 = dot(z, z)
        elif chol_ok and full.any():
            z = matvec(self.whiten[i], r[full] - mean)
            d2[full] = dot(z, z)
        partial = ~full & present.any(axis=1)
        if partial.any() or (full.any() and not chol_ok):
            rows = np.flatnonzero(partial | (full & (not chol_ok)))
            patterns = {tuple(present[i]) for i in rows}
            for pat in patterns:
                idx = np.flatnonzero(np.asarray(pat))
                sel = rows[np.all(present[rows] == np.asarray(pat), axis=1)]
                d2[sel] = mahalanobis_sq(r[np.ix_(sel, idx)], mean[idx], sub_cholesky(cov, idx))
        n_r = present.sum(axis=1)
        # the level multiplies the normalised statistic: d²/b > level (squared and finite-
        # sample forms), d/b > level (literal form, i.e. d² > (level·n_r/α)²)
        bound = self.bounds(n_r)
        with np.errstate(invalid="ignore"):
            if self.form == "paper_literal":
                threshold = bound * bound * self.level**2
                normalized = np.sqrt(d2) / bound
            else:
                threshold = bound * self.level
                normalized = d2 / bound
            alarm = np.nan_to_num(normalized, nan=0.0) > self.level
            zs = np.where(present, (r - mean) / self.sd[i], 0.0)
        return TestOutcome(d2, n_r, threshold, normalized, alarm, np.nan_to_num(zs))
