r"""Unscented Kalman filter on the arm's sensors, with a χ² test on the NIS (the FDI baseline).

State and model
---------------
The state is :math:`x = [q, \dot q] \in \mathbb{R}^{2n}`; the process model is one explicit
Euler step of the arm (the plant's default integrator, :func:`ftaic.robots.integrators.euler_step`)

.. math:: q_{k+1} = q_k + \Delta t\,\dot q_k, \qquad
          \dot q_{k+1} = \dot q_k + \Delta t\, M(q_k)^{-1}\big(u_k - C\dot q_k - D\dot q_k - G(q_k)\big)

plus white process noise :math:`w_k \sim N(0, Q)`, :math:`Q = \mathrm{diag}(\sigma_{wq}^2 1_n,
\sigma_{w\dot q}^2 1_n)`. The measurement is the stacked reading

.. math:: y = [y_q,\ y_{\dot q},\ y_v] = h(x) + v, \qquad h(x) = [q,\ \dot q,\ g(q)], \qquad
          v \sim N(0, R),\ R = \mathrm{diag}(\sigma_q^2 1_n, \sigma_{\dot q}^2 1_n, \sigma_v^2 1_m)

with :math:`g` the camera model (the GP or the exact distorted camera, length m = 2).

Scaled unscented transform (van der Merwe)
------------------------------------------
With :math:`L = 2n`, :math:`\lambda = \alpha^2 (L + \kappa) - L` and :math:`S S^\top = (L+\lambda) P`
(lower Cholesky factor, columns :math:`s_i`), the :math:`2L+1` sigma points are
:math:`\mathcal X_0 = x`, :math:`\mathcal X_i = x + s_i`, :math:`\mathcal X_{L+i} = x - s_i`, with weights

.. math:: W^m_0 = \frac{\lambda}{L+\lambda}, \quad W^c_0 = W^m_0 + 1 - \alpha^2 + \beta, \quad
          W^m_i = W^c_i = \frac{1}{2(L+\lambda)}\ (i \ge 1).

For sigma points :math:`\mathcal Y_i` the transform gives :math:`\bar y = \sum_i W^m_i \mathcal Y_i`
and :math:`P_{yy} = \sum_i W^c_i (\mathcal Y_i - \bar y)(\mathcal Y_i - \bar y)^\top + N`.

Predict: :math:`\mathcal X` from :math:`(x, P)`, :math:`\mathcal Y_i = f(\mathcal X_i, u)`, then
:math:`(x, P) \leftarrow (\bar y, P_{yy})` with :math:`N = Q`.

Update (used rows only): :math:`\mathcal X` is redrawn from the predicted :math:`(x, P)` (as
filterpy does), :math:`\mathcal Z_i = h(\mathcal X_i)`, :math:`\hat z = \sum W^m_i \mathcal Z_i`,

.. math:: S = \sum_i W^c_i (\mathcal Z_i - \hat z)(\mathcal Z_i - \hat z)^\top + R, \quad
          P_{xz} = \sum_i W^c_i (\mathcal X_i - x)(\mathcal Z_i - \hat z)^\top, \quad
          K = P_{xz} S^{-1},

.. math:: \nu = y - \hat z, \quad x \leftarrow x + K\nu, \quad P \leftarrow P - K S K^\top
          \ (\text{then } P \leftarrow \tfrac12 (P + P^\top)), \quad
          \mathrm{NIS} = \nu^\top S^{-1} \nu \sim \chi^2_{\mathrm{dof}}.

Per-sensor NIS (for isolation) uses the sensor's own block of ν and S:
:math:`\mathrm{NIS}_s = \nu_s^\top S_{ss}^{-1} \nu_s \sim \chi^2_{\dim s}` under the healthy hypothesis.

Missing readings (NaN) and channels excluded by the fault-recovery logic (``mask`` False) are
dropped: the update is exactly the one of a filter whose measurement model lacks those rows.

Order within a control step k: ``update(y_k, mask_k)`` (the reading of x_k), then
``predict(u_k)`` (the torque applied over step k). ``x0, P0`` is the prior of x_0.

The numba twins of these equations, for the closed-loop kernel, are in
:mod:`ftaic.fast.ukf`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_factor, cho_solve
from scipy.stats import chi2

from ftaic.errors import NumericalError
from ftaic.inference.base import CameraModel
from ftaic.robots.base import Array, Robot
from ftaic.robots.integrators import euler_step

#: the three sensor blocks of the stacked reading, in order
SENSOR_BLOCKS = ("encoder", "velocity", "camera")


@dataclass(frozen=True)
class UKFSettings:
    r"""Sigma-point parameters, process noise (tuning) and sensor noise (the
    sensors' defaults, docs/conventions.md#sensors).

    Sigma points: ``alpha = 1, beta = 2, kappa = 0``. Then :math:`\lambda = 0`,
    :math:`W^m_0 = 0`, :math:`W^c_0 = 2` and every other weight is :math:`1/(2L) = 1/8` for the
    4-D state: all covariance weights are non-negative, so :math:`P_{yy}` is a sum of
    positive semi-definite terms plus Q (or R) and stays positive definite in floating point,
    and the posterior :math:`P - K S K^\top` is the Schur complement of a PSD joint covariance
    (PSD too): positive definiteness holds by construction. The often-quoted
    ``alpha = 1e-3`` gives :math:`W^m_0 \approx W^c_0 \approx -10^6`: the mean is then a sum of
    terms 10⁶ times larger than itself (~6 of 16 digits lost), the sigma points sit
    2e-3·σ from it (x + s keeps ~9 digits of the spread) and P is PSD only through
    cancellation. On this arm it still works (measured: P within 1e-10 relative of
    ``alpha = 1``, the same mean NIS to 9 digits), so the choice buys guaranteed PD and the
    digit budget, not accuracy. The price of ``alpha = 1`` is a spread of
    :math:`\sqrt{L}\,\sigma = 2\sigma`; with σ(q) ≲ 1e-3 rad the arm's dynamics and camera are
    linear over that spread to far below the sensor noise, so nothing is lost.

    Process noise (per 1 ms step, **tuning**, not a property of the plant): ``process_std_q``
    = 1e-6 rad (the Euler position update is exact given q̇, so only a small floor) and
    ``process_std_dq`` = 1e-4 rad/s, i.e. 0.1 rad/s² of unexplained acceleration, ≈ 0.16 N·m
    of white torque model error on the distal joint (M₂₂ ≈ 1.6 kg·m²): unmodelled friction,
    payload and integrator error. On the healthy simulated plant (model = plant) this keeps
    the NIS calibrated (tests/test_ukf.py, 5000 steps: mean 5.9 for dof 6, 4.8 % above
    χ²₀.₉₅). The often-suggested 1e-3 rad/s (≈ 1.6 N·m) makes the filter pessimistic there:
    the predicted P_q̇ ≈ 1.6 σ_q̇², the velocity-block NIS averages ≈ 1.1 instead of 2 and the test loses
    power; much smaller values let any real model error inflate the NIS into false alarms.
    Tune both to the plant's actual model error.

    Measurement noise: the sensors' standard deviations (docs/conventions.md#sensors
    defaults).
    """

    alpha: float = 1.0
    beta: float = 2.0
    kappa: float = 0.0
    process_std_q: float = 1e-6
    process_std_dq: float = 1e-4
    sigma_q: float = 1e-3
    sigma_dq: float = 1e-3
    sigma_v: float = 1e-2

    def lam(self, nx: int) -> float:
        """λ = α²(L + κ) − L for a state of dimension L = ``nx``."""
        return self.alpha**2 * (nx + self.kappa) - nx

    def weights(self, nx: int) -> tuple[Array, Array]:
        """Mean and covariance weights (W^m, W^c), each of length 2L + 1."""
        lam = self.lam(nx)
        if not nx + lam > 0:
            raise ValueError(f"UKF: L + λ = {nx + lam} must be > 0 (check alpha and kappa)")
        wm = np.full(2 * nx + 1, 0.5 / (nx + lam))
        wc = wm.copy()
        wm[0] = lam / (nx + lam)
        wc[0] = wm[0] + 1.0 - self.alpha**2 + self.beta
        return wm, wc

    def process_noise_diag(self, n: int) -> Array:
        """diag Q, length 2n: [σ_wq² …, σ_wq̇² …]."""
        return np.concatenate(
            [np.full(n, self.process_std_q**2), np.full(n, self.process_std_dq**2)]
        )

    def measurement_noise_diag(self, n: int, m: int) -> Array:
        """diag R, length 2n + m: [σ_q² …, σ_q̇² …, σ_v² …]."""
        return np.concatenate(
            [np.full(n, self.sigma_q**2), np.full(n, self.sigma_dq**2), np.full(m, self.sigma_v**2)]
        )


def nis_threshold(dof: int, alpha: float = 0.05) -> float:
    """The χ² test's threshold: chi2.ppf(1 − alpha, dof) (NaN for dof = 0)."""
    if dof <= 0:
        return float("nan")
    return float(chi2.ppf(1.0 - alpha, dof))


@dataclass(frozen=True)
class Innovation:
    """What one UKF update saw: innovation, its covariance and the NIS statistics.

    ``nu`` (2n + m,) is y − ẑ on the used rows, NaN elsewhere; ``used`` marks those rows;
    ``S`` (dof, dof) is the innovation covariance on the used rows, in order; ``nis`` =
    νᵀS⁻¹ν with ``dof`` = number of used rows (NaN when none). ``block_nis`` and
    ``block_dof`` (3,) are the same for the encoder, velocity and camera blocks, each with
    its own diagonal block S_ss (NaN when a block has no used row).
    """

    nu: Array
    S: Array
    used: Array
    nis: float
    dof: int
    block_nis: Array
    block_dof: Array

    def alarm(self, alpha: float = 0.05) -> bool:
        """NIS > χ²_{1−α}(dof) (False when nothing was used)."""
        return bool(self.dof > 0 and self.nis > nis_threshold(self.dof, alpha))

    def block_alarms(self, alpha: float = 0.05) -> Array:
        """Per-sensor NIS_s > χ²_{1−α}(dof_s), (3,) bool (False for an unused block)."""
        return np.array(
            [
                bool(d > 0 and v > nis_threshold(int(d), alpha))
                for v, d in zip(self.block_nis, self.block_dof, strict=True)
            ]
        )


def _nis(cho: tuple[Array, bool], nu: Array) -> float:
    return float(nu @ cho_solve(cho, nu))


class UKF:
    """One trial's UKF on [q, q̇] with encoder, velocity and camera readings (see module doc).

    ``camera_model`` is g(q) (``mean(q)`` on a batch of configurations); ``None`` drops the
    camera rows from every update. ``x0`` (2n,) and ``P0`` (2n, 2n) are the prior of x_0.
    """

    def __init__(
        self,
        robot: Robot,
        camera_model: CameraModel | None,
        dt: float,
        settings: UKFSettings,
        x0: Array,
        P0: Array,
    ) -> None:
        self.robot = robot
        self.camera_model = camera_model
        self.dt = float(dt)
        self.settings = settings
        self.n = robot.n
        self.nx = 2 * self.n
        self.m = camera_model.dim if camera_model is not None else robot.task_dim
        self.nz = 2 * self.n + self.m
        self.x = np.array(x0, dtype=float).reshape(self.nx)
        self.P = np.array(P0, dtype=float).reshape(self.nx, self.nx)
        self.lam = settings.lam(self.nx)
        self.Wm, self.Wc = settings.weights(self.nx)
        self.Q = np.diag(settings.process_noise_diag(self.n))
        self.R_diag = settings.measurement_noise_diag(self.n, self.m)
        n = self.n
        #: index ranges of the encoder, velocity and camera blocks in the stacked reading
        self.blocks = ((0, n), (n, 2 * n), (2 * n, self.nz))

    # -- the pieces ---------------------------------------------------------------------
    def sigma_points(self, x: Array, P: Array) -> Array:
        """(2L+1, L): x, x + s_i, x − s_i with S Sᵀ = (L + λ) P (lower Cholesky)."""
        try:
            s = np.linalg.cholesky((self.nx + self.lam) * P)
        except np.linalg.LinAlgError as exc:
            raise NumericalError("UKF: the state covariance is not positive definite") from exc
        return np.vstack([x, x + s.T, x - s.T])

    def transition(self, X: Array, u: Array) -> Array:
        """f applied to each sigma point (row): one explicit Euler step of the arm."""
        q, dq = X[:, : self.n], X[:, self.n :]
        u_b = np.broadcast_to(np.asarray(u, dtype=float), q.shape)
        q1, dq1 = euler_step(self.robot, q, dq, u_b, self.dt)
        return np.hstack([q1, dq1])

    def measure(self, X: Array) -> Array:
        """h applied to each sigma point: [q, q̇, g(q)], camera columns NaN without a model."""
        q = X[:, : self.n]
        if self.camera_model is None:
            cam = np.full((X.shape[0], self.m), np.nan)
        else:
            cam = np.asarray(self.camera_model.mean(q), dtype=float)
        return np.hstack([q, X[:, self.n :], cam])

    def unscented_transform(self, Y: Array, noise: Array) -> tuple[Array, Array]:
        """ȳ = Σ W^m_i Y_i and Σ W^c_i (Y_i − ȳ)(Y_i − ȳ)ᵀ + noise."""
        mean = self.Wm @ Y
        d = Y - mean
        return mean, d.T @ (self.Wc[:, None] * d) + noise

    def used_rows(self, y: Array, mask: Array | None = None) -> Array:
        """Rows that enter the update: finite, not masked, and (camera) with a model."""
        used = np.isfinite(y)
        if mask is not None:
            used &= np.asarray(mask, dtype=bool)
        if self.camera_model is None:
            used[2 * self.n :] = False
        return used

    # -- the filter ---------------------------------------------------------------------
    def predict(self, u: Array) -> None:
        """(x, P) ← unscented transform of f(·, u) over the sigma points of (x, P), plus Q."""
        Y = self.transition(self.sigma_points(self.x, self.P), u)
        self.x, self.P = self.unscented_transform(Y, self.Q)

    def update(self, y: Array, mask: Array | None = None) -> Innovation:
        """Correct (x, P) with the reading y = [y_q, y_q̇, y_v] (NaN = missing).

        ``mask`` (2n + m,) bool: False excludes a channel (fault recovery). Returns the
        :class:`Innovation`; with no usable row the state is unchanged and the NIS is NaN.
        """
        y = np.asarray(y, dtype=float).reshape(self.nz)
        used = self.used_rows(y, mask)
        dof = int(used.sum())
        nu_full = np.full(self.nz, np.nan)
        block_dof = np.array([int(used[a:b].sum()) for a, b in self.blocks])
        block_nis = np.full(3, np.nan)
        if dof == 0:
            return Innovation(
                nu_full, np.zeros((0, 0)), used, float("nan"), 0, block_nis, block_dof
            )

        X = self.sigma_points(self.x, self.P)
        Z = self.measure(X)[:, used]
        z_hat, S = self.unscented_transform(Z, np.diag(self.R_diag[used]))
        Pxz = (X - self.x).T @ (self.Wc[:, None] * (Z - z_hat))
        nu = y[used] - z_hat

        try:
            cho = cho_factor(S, lower=True)
        except np.linalg.LinAlgError as exc:
            raise NumericalError("UKF: the innovation covariance is not positive definite") from exc
        K = cho_solve(cho, Pxz.T).T
        self.x = self.x + K @ nu
        P = self.P - K @ S @ K.T
        self.P = 0.5 * (P + P.T)

        # per-sensor NIS: the used rows of each block are contiguous in the compacted order
        start = 0
        for s, d in enumerate(block_dof):
            if d > 0:
                sl = slice(start, start + d)
                block_nis[s] = _nis(cho_factor(S[sl, sl], lower=True), nu[sl])
            start += d
        nu_full[used] = nu
        return Innovation(nu_full, S, used, _nis(cho, nu), dof, block_nis, block_dof)
