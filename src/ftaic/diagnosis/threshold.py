r"""Detection thresholds (paper §IV-C, docs/conventions.md#fault-detection).

The multivariate Chebyshev inequality (Chen 2007) bounds the squared distance:

.. math:: \Pr\big[d_M^2(r) \ge t\big] \le \frac{n_r}{t}
          \quad\Rightarrow\quad \Pr\big[d_M^2 > n_r/\alpha\big] \le \alpha

``threshold_form = "squared"`` (default) alarms when d_M² > n_r/α. The paper's detection
logic (:meth:`ftaic.diagnosis.residual_test.ResidualTest.evaluate`) as printed compares the *unsquared* d_M with n/α (``"paper_literal"``), i.e. d_M² > (n/α)²: a far more
conservative test, whose Chebyshev false-alarm bound is n_r/(n_r/α)² = α²/n_r.
"""

from __future__ import annotations

import numpy as np

from ftaic.robots.base import Array

THRESHOLD_FORMS = ("squared", "paper_literal")


def chebyshev_bound(n_r: Array | int, alpha: float) -> Array:
    r"""The multivariate Chebyshev threshold on the squared distance, Eq. (24):
    :math:`\Pr[d_M^2 \ge n_r/\alpha] \le \alpha`, i.e. the bound n_r/α."""
    return np.asarray(n_r, dtype=float) / alpha


def squared_distance_threshold(n_r: Array | int, alpha: float, form: str = "squared") -> Array:
    """The threshold on d_M² that the test of ``form`` applies.

    ``"squared"``: n_r/α. ``"paper_literal"``: d_M ≤ n/α as printed, i.e. (n_r/α)² on d_M².
    """
    bound = chebyshev_bound(n_r, alpha)
    if form == "paper_literal":
        return bound * bound
    return bound


def chebyshev_false_alarm_bound(alpha: float, n_r: int, form: str = "squared") -> float:
    """The per-step false-alarm probability the test guarantees by Chebyshev."""
    if form == "paper_literal":
        return float(alpha * alpha / n_r)
    return float(alpha)
