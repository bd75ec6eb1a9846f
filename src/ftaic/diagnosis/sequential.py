"""The sequential test, written once for both paths: CUSUMs on each test's whitened residual
(docs/fdi.md#the-sequential-test).

Per channel c of a test, on its z-score z_k = (r_k − r̄_k)/σ_k (zero when the channel is
missing or excluded), for each drift ν of ``drifts`` a two-sided CUSUM on the mean
(Page 1954; Basseville & Nikiforov 1993, §2.2):

    g⁺_k = max(0, g⁺_{k−1} + z_k − ν),    g⁻_k = max(0, g⁻_{k−1} − z_k − ν),

statistic max(g⁺, g⁻) (it is tuned to a shift of 2ν), and a CUSUM on the variance, the
log-likelihood ratio of σ → λσ (λ = ``variance_ratio``), its z² clipped at 25 so that one
outlier cannot decide alone:

    h_k = max(0, h_{k−1} + ½(1 − 1/λ²)·min(z_k², 25) − ln λ).

Each statistic is divided by its *scale* (the 95th percentile of its per-run maxima over the
healthy calibration runs) and the test's normalised statistic is the largest ratio over its
channels and families; it alarms above the *union level*, the largest normalised statistic
of the healthy threshold runs (a new healthy run exceeds it with probability ≤ 1/(R + 1),
docs/fdi.md#the-sequential-test). Per channel the largest ratio is its *evidence*: the
decision table names the channel with the largest.

Arrays of one trial: ``g`` (3 tests, 2L + 1, D) the accumulators (rows 2j, 2j + 1: g⁺, g⁻ of
drift j; row 2L: h), ``scale`` and ``maxima`` (3, L + 1, D) per family (drift j, then the
variance). Pure functions compiled for both paths (the NumPy reference calls them trial by
trial).
"""

from __future__ import annotations

import math

import numpy as np

from ftaic.jit import hot

Z2_CLIP = 25.0  # a variance increment sees at most a 5σ reading


@hot
def mean_cusum_step(g_pos, g_neg, z, drift):
    """One step of the two-sided CUSUM on the mean: (g⁺, g⁻) ← (max(0, g⁺ + z − ν),
    max(0, g⁻ − z − ν))."""
    return max(0.0, g_pos + z - drift), max(0.0, g_neg - z - drift)


@hot
def variance_cusum_step(h, z, ratio):
    """One step of the CUSUM on the variance σ → λσ: h ← max(0, h + ½(1 − 1/λ²)·min(z², 25)
    − ln λ)."""
    increment = 0.5 * (1.0 - 1.0 / (ratio * ratio)) * min(z * z, Z2_CLIP) - math.log(ratio)
    return max(0.0, h + increment)


@hot
def cusum_update(g, z, width, drifts, ratio):
    """Every accumulator of one test's ``width`` channels at one step (``g`` (2L + 1, D))."""
    L = drifts.shape[0]
    for c in range(width):
        for j in range(L):
            g[2 * j, c], g[2 * j + 1, c] = mean_cusum_step(g[2 * j, c], g[2 * j + 1, c], z[c],
                                                          drifts[j])  # fmt: skip
        g[2 * L, c] = variance_cusum_step(g[2 * L, c], z[c], ratio)


@hot
def family_statistic(g, f, c, L):
    """Family f's statistic on channel c: max(g⁺, g⁻) of drift f < L, else the variance's."""
    if f < L:
        return max(g[2 * f, c], g[2 * f + 1, c])
    return g[2 * L, c]


@hot
def sequential_statistic(g, scale, maxima, width, L, evidence):
    """The test's normalised statistic, max over channels and families of statistic/scale
    (a family with no positive scale is not tested); per channel its largest ratio into
    ``evidence``; each family's raw statistic into its running maximum ``maxima``."""
    best = 0.0
    for c in range(width):
        e = 0.0
        for f in range(L + 1):
            stat = family_statistic(g, f, c, L)
            maxima[f, c] = max(maxima[f, c], stat)
            if scale[f, c] > 0.0:
                e = max(e, stat / scale[f, c])
        evidence[c] = e
        best = max(best, e)
    return best


@hot
def sequential_test_step(g, z, scale, maxima, width, drifts, ratio, evidence):
    """One step of the sequential test of one test: the CUSUMs on the z-scores ``z``, then
    its normalised statistic (:func:`sequential_statistic`); ``evidence`` per channel."""
    cusum_update(g, z, width, drifts, ratio)
    return sequential_statistic(g, scale, maxima, width, drifts.shape[0], evidence)


@hot
def reset_cusums(g):
    """Every accumulator of one trial to zero: after an isolation and during its refractory
    rest the tests start afresh (what the fault pushed into them is not evidence of a
    second fault)."""
    for t in range(g.shape[0]):
        for r in range(g.shape[1]):
            for c in range(g.shape[2]):
                g[t, r, c] = 0.0


def new_cusums(trials: int, drifts: int, D: int) -> tuple[np.ndarray, np.ndarray]:
    """Zero accumulators (trials, 3, 2L + 1, D) and running maxima (trials, 3, L + 1, D)."""
    return np.zeros((trials, 3, 2 * drifts + 1, D)), np.zeros((trials, 3, drifts + 1, D))


def scales_from_maxima(maxima: np.ndarray, quantile: float) -> np.ndarray:
    """Per family and channel the ``quantile`` of the per-run maxima (runs, L + 1, d); a
    statistic that never left zero gets scale 0 (not tested)."""
    return np.quantile(maxima, quantile, axis=0, method="higher")
