"""Statistics of a Monte Carlo campaign: intervals for rates, medians and means, ROC points.

Pure functions over plain arrays (numpy + scipy only); every random draw comes from
``np.random.default_rng(seed)``, so a call reruns bit for bit from its seed.

* :func:`wilson_interval` — Wilson score interval of a binomial proportion (a false-alarm or
  detection rate over runs);
* :func:`rate_summary` — ``k``, ``n``, ``k/n`` and its Wilson interval from per-run flags;
* :func:`bootstrap_median_interval`, :func:`bootstrap_mean_interval` — percentile-bootstrap
  intervals of the median and the mean of a per-run metric;
* :func:`roc_points` — per-run false-alarm and detection rates over a sweep of thresholds.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable
from typing import Any, TypedDict

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

Array = NDArray[Any]

#: bootstrap resamples are drawn in blocks of at most this many indices (32 MB of int64), so
#: memory stays bounded for large campaigns; the result does not depend on the block size
#: (``Generator.integers`` fills consecutive blocks from the same stream).
_BOOTSTRAP_BLOCK_ELEMENTS = 1 << 22


class RateSummary(TypedDict):
    """A rate over runs: ``k`` of ``n`` runs, ``rate = k/n`` and its Wilson interval."""

    k: int
    n: int
    rate: float
    low: float
    high: float


def _check_confidence(confidence: float) -> float:
    confidence = float(confidence)
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    return confidence


def _as_count(value: Any, name: str) -> int:
    try:
        count = operator.index(value)
    except TypeError:
        raise TypeError(f"{name} must be an integer, got {value!r}") from None
    if count < 0:
        raise ValueError(f"{name} must be >= 0, got {count}")
    return count


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    r"""Wilson score interval of a binomial proportion ``p`` from ``successes`` of ``n`` trials.

    With :math:`\hat p = k/n` and :math:`z = \Phi^{-1}\big(\tfrac{1 + c}{2}\big)` (``c`` the
    confidence), the interval is the set of ``p`` whose score test does not reject,

    .. math::
        \frac{\hat p + \frac{z^2}{2n}}{1 + \frac{z^2}{n}}
        \;\pm\;
        \frac{z}{1 + \frac{z^2}{n}}\sqrt{\frac{\hat p(1-\hat p)}{n} + \frac{z^2}{4n^2}}.

    It is exactly ``[0, ·]`` for ``k = 0`` and ``[·, 1]`` for ``k = n`` (no clipping needed
    mathematically; the ends are set exactly to remove rounding), and always contains
    :math:`\hat p`.

    Returns ``(low, high)``; ``(nan, nan)`` when ``n = 0``. Raises :class:`ValueError` for
    negative counts, ``successes > n`` or ``confidence`` outside (0, 1).
    """
    k = _as_count(successes, "successes")
    n = _as_count(n, "n")
    if k > n:
        raise ValueError(f"successes must be <= n, got successes={k} > n={n}")
    confidence = _check_confidence(confidence)
    if n == 0:
        return (math.nan, math.nan)
    z = float(stats.norm.ppf(0.5 + 0.5 * confidence))
    z2 = z * z
    p_hat = k / n
    denom = 1.0 + z2 / n
    center = (p_hat + z2 / (2.0 * n)) / denom
    half = z * math.sqrt(p_hat * (1.0 - p_hat) / n + z2 / (4.0 * n * n)) / denom
    low = 0.0 if k == 0 else min(max(center - half, 0.0), p_hat)
    high = 1.0 if k == n else max(min(center + half, 1.0), p_hat)
    return (low, high)


def rate_summary(flags: ArrayLike, confidence: float = 0.95) -> RateSummary:
    r"""Count, rate and Wilson interval of per-run boolean ``flags`` (e.g. "false alarm").

    ``flags`` holds ``True``/``False`` (or 1/0); ``None`` and NaN entries (runs without a
    verdict) are excluded from ``n``. Returns ``{"k": k, "n": n, "rate": k/n, "low", "high"}``
    with ``(low, high) = wilson_interval(k, n, confidence)``; ``rate`` is NaN when ``n = 0``.
    """
    try:
        values = np.asarray(flags, dtype=float).ravel()
    except (TypeError, ValueError) as exc:
        raise ValueError(f"flags must be booleans, 0/1, None or NaN: {exc}") from None
    valid = values[~np.isnan(values)]
    bad = valid[(valid != 0.0) & (valid != 1.0)]
    if bad.size:
        raise ValueError(f"flags must be booleans, 0/1, None or NaN, got {bad[0]!r}")
    k = int(np.count_nonzero(valid))
    n = int(valid.size)
    low, high = wilson_interval(k, n, confidence)
    return {"k": k, "n": n, "rate": k / n if n else math.nan, "low": low, "high": high}


def _sample(values: ArrayLike) -> Array:
    """The finite-or-infinite, non-NaN values of a 1-D sample as floats."""
    x = np.atleast_1d(np.asarray(values, dtype=float))
    if x.ndim != 1:
        raise ValueError(f"values must be one-dimensional, got shape {x.shape}")
    return x[~np.isnan(x)]


def _percentile_bootstrap(
    values: ArrayLike,
    statistic: Callable[..., Array],
    confidence: float,
    resamples: int,
    seed: int | np.random.SeedSequence,
) -> tuple[float, float, float]:
    r"""``(θ̂, low, high)`` of ``statistic`` by the percentile bootstrap (see the callers)."""
    confidence = _check_confidence(confidence)
    resamples = _as_count(resamples, "resamples")
    if resamples == 0:
        raise ValueError("resamples must be >= 1, got 0")
    x = _sample(values)
    n = x.size
    if n == 0:
        return (math.nan, math.nan, math.nan)
    estimate = float(statistic(x, axis=-1))
    if n == 1:
        return (estimate, estimate, estimate)
    rng = np.random.default_rng(seed)
    block = max(1, _BOOTSTRAP_BLOCK_ELEMENTS // n)
    replicates = np.empty(resamples)
    for start in range(0, resamples, block):  # blocks of resamples, each one vectorised
        stop = min(start + block, resamples)
        index = rng.integers(0, n, size=(stop - start, n))
        replicates[start:stop] = statistic(x[index], axis=-1)
    alpha = 1.0 - confidence
    low, high = np.quantile(replicates, [alpha / 2.0, 1.0 - alpha / 2.0])
    return (estimate, float(low), float(high))


def bootstrap_median_interval(
    values: ArrayLike,
    confidence: float = 0.95,
    resamples: int = 2000,
    seed: int | np.random.SeedSequence = 0,
) -> tuple[float, float, float]:
    r"""The median of ``values`` and its percentile-bootstrap confidence interval.

    NaNs are dropped first, leaving :math:`x_1..x_n`. Each of the ``B = resamples`` replicates
    draws ``n`` indices uniformly with replacement (``np.random.default_rng(seed)``) and takes
    the median :math:`\tilde\theta^*_b`; with :math:`\alpha = 1 - c`,

    .. math::
        \hat\theta = \operatorname{median}(x), \qquad
        [\text{low}, \text{high}] = \big[Q_{\alpha/2}(\tilde\theta^*),\;
        Q_{1-\alpha/2}(\tilde\theta^*)\big],

    with :math:`Q` the linearly interpolated empirical quantile (``np.quantile``). This is the
    same estimator as ``scipy.stats.bootstrap(..., method="percentile")``; fed the same
    generator state, the two return identical numbers.

    Returns ``(median, low, high)``: ``(nan, nan, nan)`` for an empty (or all-NaN) sample and
    ``(v, v, v)`` for a single value. Reproducible for a given ``seed``.
    """
    return _percentile_bootstrap(values, np.median, confidence, resamples, seed)


def bootstrap_mean_interval(
    values: ArrayLike,
    confidence: float = 0.95,
    resamples: int = 2000,
    seed: int | np.random.SeedSequence = 0,
) -> tuple[float, float, float]:
    r"""The mean of ``values`` and its percentile-bootstrap confidence interval.

    As :func:`bootstrap_median_interval` with the statistic :math:`\bar x = \frac1n\sum_i x_i`:
    :math:`[\text{low}, \text{high}] = [Q_{\alpha/2}(\bar x^*), Q_{1-\alpha/2}(\bar x^*)]`
    over ``resamples`` bootstrap means :math:`\bar x^*_b`.

    Returns ``(mean, low, high)``; ``(nan, nan, nan)`` for an empty sample, ``(v, v, v)`` for a
    single value.
    """
    return _percentile_bootstrap(values, np.mean, confidence, resamples, seed)


def _maxima(values: ArrayLike, name: str) -> Array:
    x = np.atleast_1d(np.asarray(values, dtype=float))
    if x.ndim != 1:
        raise ValueError(f"{name} must be one-dimensional, got shape {x.shape}")
    return np.where(np.isnan(x), -np.inf, x)  # NaN: the statistic never fired, no alarm


def _exceedance_rate(maxima: Array, thresholds: Array) -> Array:
    """Fraction of ``maxima`` strictly above each threshold (NaN if there are no runs)."""
    if maxima.size == 0:
        return np.full(thresholds.shape, np.nan)
    at_or_below = np.searchsorted(np.sort(maxima), thresholds, side="right")
    return (maxima.size - at_or_below) / maxima.size


def roc_points(
    healthy_max: ArrayLike, fault_max: ArrayLike, thresholds: ArrayLike
) -> tuple[Array, Array]:
    r"""Per-run false-alarm and detection rates of a threshold sweep (the points of a ROC).

    ``healthy_max[i]`` is the maximum of the normalised statistic over healthy run ``i``,
    ``fault_max[j]`` its maximum after the fault onset of fault run ``j``; a run raises an
    alarm at threshold :math:`h` when its maximum exceeds it. For each ``h`` in
    ``thresholds`` (non-decreasing),

    .. math::
        \mathrm{FAR}(h) = \frac{1}{N_0}\sum_i [m^0_i > h], \qquad
        \mathrm{DR}(h) = \frac{1}{N_1}\sum_j [m^1_j > h].

    NaN maxima count as no alarm (they stay in the denominators). Both rates are
    non-increasing in ``h``. Returns ``(false_alarm_rate, detection_rate)``, arrays shaped like
    ``thresholds``; a rate is NaN throughout when its set of runs is empty.
    """
    healthy = _maxima(healthy_max, "healthy_max")
    fault = _maxima(fault_max, "fault_max")
    h = np.atleast_1d(np.asarray(thresholds, dtype=float))
    if h.ndim != 1:
        raise ValueError(f"thresholds must be one-dimensional, got shape {h.shape}")
    if np.isnan(h).any():
        raise ValueError("thresholds must not contain NaN")
    if np.any(np.diff(h) < 0):
        raise ValueError("thresholds must be non-decreasing; sort them first")
    return _exceedance_rate(healthy, h), _exceedance_rate(fault, h)
