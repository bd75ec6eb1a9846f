r"""Gaussian-process camera model g_v(μ_q) with closed-form Jacobian (paper §III-B,
docs/conventions.md#gp-camera-model).

Kernel (:meth:`GPCameraModel.kernel_vector`), one squared-exponential ARD kernel shared by
both outputs:

.. math:: k(a, b) = \sigma_f^2 \exp\!\big(-\tfrac12 (a-b)^\top \Theta (a-b)\big) + \sigma_n^2 \delta_{ab},
          \qquad \Theta = \mathrm{diag}(1/\ell^2)

Prediction and Jacobian (:meth:`GPCameraModel.mean_and_jacobian`):

.. math:: g_v(q_*) = k(q_*, Q)^\top \alpha, \qquad \alpha = K^{-1} Y,
          \qquad \frac{\partial g_v}{\partial q_*} = -\Theta \sum_i (q_* - q_i)\, k(q_*, q_i)\, \alpha_i^\top

The paper prints Θ⁻¹ in the Jacobian; with Θ multiplying inside the kernel the derivative
carries Θ (checked against finite differences in the tests).

Hyperparameters are fitted by scikit-learn (maximum marginal likelihood, restarts); the mean
and Jacobian are evaluated by this module's own vectorised code from the fitted values.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import zipfile
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ftaic.robots.base import Array, Robot
from ftaic.sensors.camera import DistortedCamera

GP_FORMAT_VERSION = 1


@dataclass(frozen=True)
class GPSettings:
    """How the camera model's training data are made and fitted (scenario ``sensors.camera``)."""

    n_points: int = 512
    design: str = "sobol"
    box_low: tuple[float, ...] = (-np.pi / 2 - 0.3, -np.pi / 2 - 0.3)
    box_high: tuple[float, ...] = (np.pi / 2 + 0.3, np.pi / 2 + 0.3)
    seed: int = 12345
    sigma: float = 0.01
    distortion: tuple[float, float, float] = (-1.5e-3, 5e-6, 0.0)
    restarts: int = 3
    robot_key: str = "planar2dof"
    #: the camera's placement in the base frame (DistortedCamera); None: the base frame
    camera_position: tuple[float, float, float] | None = None
    camera_rpy: tuple[float, float, float] | None = None

    def cache_key(self) -> str:
        """Hash of the settings, the format and scikit-learn's version; a placement left out
        is left out of the hash too (the key as before the placement existed)."""
        import sklearn

        settings = asdict(self)
        for name in ("camera_position", "camera_rpy"):
            if settings[name] is None:
                settings.pop(name)
        payload = json.dumps(
            {"settings": settings, "format": GP_FORMAT_VERSION, "sklearn": sklearn.__version__},
            sort_keys=True,
        )
        return hashlib.sha256(payload.encode()).hexdigest()[:20]


def training_data(robot: Robot, settings: GPSettings) -> tuple[Array, Array]:
    """Noisy distorted camera readings at N configurations spread uniformly over the box.

    ``design = "sobol"`` (default) takes a scrambled Sobol sequence, ``"uniform"`` i.i.d.
    uniform draws (the earlier default). Both are uniform over the box; the Sobol points
    cover its edges more evenly, which is where the GP errs most (see docs/decisions.md).
    """
    rng = np.random.default_rng(settings.seed)
    low, high = np.asarray(settings.box_low), np.asarray(settings.box_high)
    if settings.design == "sobol":
        import warnings

        from scipy.stats import qmc

        with warnings.catch_warnings():  # balance warning when N is not a power of two
            warnings.simplefilter("ignore", UserWarning)
            unit = qmc.Sobol(robot.n, scramble=True, seed=rng).random(settings.n_points)
        q = low + (high - low) * unit
    else:
        q = rng.uniform(low, high, size=(settings.n_points, robot.n))
    camera = DistortedCamera(robot, settings.distortion, settings.camera_position,
                             settings.camera_rpy)  # fmt: skip
    y = camera.mean(q) + settings.sigma * rng.standard_normal((settings.n_points, robot.task_dim))
    return q, y


@dataclass(frozen=True)
class GPCameraModel:
    """A fitted GP: training inputs, weights α and hyperparameters (learned values only).

    ``x_train`` (N, n); ``alpha`` (N, m) = K⁻¹ (Y − ȳ)/s_y; ``theta`` (n,) = 1/ℓ²;
    ``signal_var`` σ_f²; ``noise_var`` σ_n²; ``y_mean`` ȳ and ``y_scale`` s_y (m,), the output
    normalisation undone in :meth:`mean`.
    """

    x_train: Array
    alpha: Array
    theta: Array
    signal_var: float
    noise_var: float
    y_mean: Array
    y_scale: Array
    log_marginal_likelihood: float = float("nan")

    @property
    def dim(self) -> int:
        return int(self.alpha.shape[1])

    def kernel_vector(self, q: Array) -> Array:
        r"""The squared-exponential ARD kernel between q* and the training inputs Q, Eq. (13):
        :math:`k_i = \sigma_f^2 \exp(-\tfrac12 (q_* - q_i)^\top\Theta(q_* - q_i))`, for q* of
        shape (..., n): shape (..., N) (the white noise is on the training diagonal only).

        The quadratic form is accumulated one input dimension at a time on contiguous
        (..., N) arrays: fast, and the same bits for a trial whatever its batch.
        """
        quad = np.zeros(q.shape[:-1] + (self.x_train.shape[0],))
        for j in range(self.x_train.shape[1]):
            d = q[..., j, None] - self.x_train[:, j]
            quad += self.theta[j] * d * d
        return self.signal_var * np.exp(-0.5 * quad)

    def _weighted_sums(self, k: Array, with_moments: bool) -> tuple[Array, Array | None]:
        """Σ_i k_i α_im (..., m) and, if asked, Σ_i k_i α_im q_ij (..., m, n).

        Each sum is a reduction over the contiguous last axis (batch-invariant bits).
        """
        m, n = self.alpha.shape[1], self.x_train.shape[1]
        k_alpha = np.stack([(k * self.alpha[:, o]).sum(axis=-1) for o in range(m)], axis=-1)
        if not with_moments:
            return k_alpha, None
        weights = self.alpha_x  # (m, n, N): α_im q_ij
        moment = np.stack(
            [
                np.stack([(k * weights[o, j]).sum(axis=-1) for j in range(n)], axis=-1)
                for o in range(m)
            ],
            axis=-2,
        )
        return k_alpha, moment

    @property
    def alpha_x(self) -> Array:
        cached = self.__dict__.get("_alpha_x_cache")
        if cached is None:
            cached = np.ascontiguousarray(
                np.transpose(self.alpha[:, :, None] * self.x_train[:, None, :], (1, 2, 0))
            )
            object.__setattr__(self, "_alpha_x_cache", cached)
        return cached

    def mean(self, q: Array) -> Array:
        """g_v(q*) of :meth:`mean_and_jacobian` without the Jacobian, shape (..., m)."""
        k_alpha, _ = self._weighted_sums(self.kernel_vector(q), with_moments=False)
        return self.y_mean + self.y_scale * k_alpha

    def mean_and_jacobian(self, q: Array) -> tuple[Array, Array]:
        """The GP's prediction and its Jacobian, Eq. (14): g_v(q*) = k(q*, Q)ᵀα and
        ∂g_v/∂q* = −Θ Σ_i (q* − q_i) k(q*, q_i) α_iᵀ, (..., m) and (..., m, n)."""
        k_alpha, moment = self._weighted_sums(self.kernel_vector(q), with_moments=True)
        assert moment is not None
        # Σ_i (q* − q_i)_j k_i α_im = q*_j Σ_i k_i α_im − Σ_i k_i α_im q_ij
        jac = -(q[..., None, :] * k_alpha[..., :, None] - moment) * self.theta
        return self.y_mean + self.y_scale * k_alpha, self.y_scale[:, None] * jac

    # -- fitting -----------------------------------------------------------------------
    @classmethod
    def fit(cls, x: Array, y: Array, restarts: int = 3, seed: int = 0) -> GPCameraModel:
        """Maximum-marginal-likelihood fit with scikit-learn's GaussianProcessRegressor."""
        from sklearn.gaussian_process import GaussianProcessRegressor
        from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

        n = x.shape[1]
        kernel = ConstantKernel(1.0, (1e-3, 1e3)) * RBF(np.ones(n), (1e-2, 1e2)) + WhiteKernel(
            1e-3, (1e-12, 1.0)
        )
        reg = GaussianProcessRegressor(
            kernel=kernel, normalize_y=True, n_restarts_optimizer=restarts, random_state=seed
        )
        from threadpoolctl import threadpool_limits

        with threadpool_limits(1):  # N ≤ a few thousand: threads only contend on 2 cores
            reg.fit(x, y)
        return cls.from_sklearn(reg)

    @classmethod
    def from_sklearn(cls, reg) -> GPCameraModel:  # noqa: ANN001 - a fitted sklearn regressor
        """Read the learned values out of a fitted ``GaussianProcessRegressor``."""
        kern = reg.kernel_
        const, rbf = kern.k1.k1, kern.k1.k2
        length = np.atleast_1d(np.asarray(rbf.length_scale, dtype=float))
        n = reg.X_train_.shape[1]
        if length.size == 1:
            length = np.full(n, float(length[0]))
        alpha = np.asarray(reg.alpha_, dtype=float)
        if alpha.ndim == 1:
            alpha = alpha[:, None]
        m = alpha.shape[1]
        y_mean = np.broadcast_to(np.asarray(reg._y_train_mean, dtype=float), (m,)).copy()
        y_scale = np.broadcast_to(np.asarray(reg._y_train_std, dtype=float), (m,)).copy()
        return cls(
            x_train=np.asarray(reg.X_train_, dtype=float).copy(),
            alpha=alpha,
            theta=1.0 / length**2,
            signal_var=float(const.constant_value),
            noise_var=float(kern.k2.noise_level),
            y_mean=y_mean,
            y_scale=y_scale,
            log_marginal_likelihood=float(reg.log_marginal_likelihood_value_),
        )

    def save(self, path: Path, key: str = "") -> None:
        """Write the fit to ``path``, with the cache ``key`` of its settings (checked on
        load from the cache, :func:`fitted_camera_model`)."""
        path.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(path.parent)
        tmp = path.with_name(path.name + f".tmp{os.getpid()}.npz")
        np.savez(
            tmp,
            key=np.array(key),
            x_train=self.x_train,
            alpha=self.alpha,
            theta=self.theta,
            signal_var=self.signal_var,
            noise_var=self.noise_var,
            y_mean=self.y_mean,
            y_scale=self.y_scale,
            log_marginal_likelihood=self.log_marginal_likelihood,
        )
        os.replace(tmp, path)  # atomic: a concurrent reader never sees half a file

    @classmethod
    def load(cls, path: Path) -> GPCameraModel:
        with np.load(path) as data:
            return cls(
                x_train=data["x_train"],
                alpha=data["alpha"],
                theta=data["theta"],
                signal_var=float(data["signal_var"]),
                noise_var=float(data["noise_var"]),
                y_mean=data["y_mean"],
                y_scale=data["y_scale"],
                log_marginal_likelihood=float(data["log_marginal_likelihood"]),
            )


def model_problem(model: GPCameraModel, robot: Robot, settings: GPSettings) -> str | None:
    """Why a loaded GP is not a fit of ``settings`` for ``robot`` (None: it may be): the
    shapes of its arrays (N training points of n joints, m outputs) and finite values,
    positive variances and scales."""
    N, n, m = settings.n_points, robot.n, robot.task_dim
    shapes = {"x_train": (N, n), "alpha": (N, m), "theta": (n,), "y_mean": (m,), "y_scale": (m,)}
    for name, shape in shapes.items():
        if getattr(model, name).shape != shape:
            return f"its {name} is {getattr(model, name).shape}, expected {shape}"
    values = [model.x_train, model.alpha, model.theta, model.y_mean, model.y_scale,
              np.array([model.signal_var, model.noise_var])]  # fmt: skip
    if not all(np.isfinite(v).all() for v in values):
        return "it holds non-finite values"
    if model.signal_var <= 0 or model.noise_var < 0 or (model.theta <= 0).any() or (
        model.y_scale <= 0
    ).any():
        return "its variances or length scales are not positive"
    return None


def cache_dir() -> Path:
    """``$FTAIC_CACHE_DIR`` or ``~/.cache/ftaic``."""
    env = os.environ.get("FTAIC_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "ftaic"


def remove_stale_temporaries(folder: Path) -> None:
    """Remove the temporaries ``<name>.npz.tmp<pid>.npz`` that ftaic's writers leave when
    killed mid-write, of processes that are gone; a live writer's are left alone."""
    import re

    for tmp in folder.glob("*.npz.tmp*.npz"):
        match = re.fullmatch(r".+\.npz\.tmp(\d+)\.npz", tmp.name)
        if match is None:
            continue
        try:
            os.kill(int(match.group(1)), 0)
        except ProcessLookupError:
            tmp.unlink(missing_ok=True)
        except (PermissionError, OverflowError):
            continue  # alive (another user's), or not a pid


def write_to_cache(write: Callable[[], None], what: str) -> None:
    """Run a cache write; a cache that cannot be written (read-only, under a regular file,
    a full disk) is said in one line on stderr and the result is used uncached."""
    try:
        write()
    except OSError as exc:
        print(f"ftaic: the {what} is not cached: cannot write to {cache_dir()} "
              f"({exc.strerror or exc}); set FTAIC_CACHE_DIR to a writable folder",
              file=sys.stderr)  # fmt: skip


def fitted_camera_model(
    robot: Robot, settings: GPSettings, use_cache: bool = True
) -> GPCameraModel:
    """The GP camera model for these settings, from the disk cache or fitted now."""
    path = cache_dir() / "gp" / f"{settings.cache_key()}.npz"
    if use_cache and path.exists():
        try:
            model = GPCameraModel.load(path)
            with np.load(path) as data:  # an entry of an earlier version has no key
                stored = str(data["key"]) if "key" in data.files else settings.cache_key()
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            pass  # a corrupt (empty, truncated, garbage) cache entry is refitted and overwritten
        else:
            problem = model_problem(model, robot, settings)
            if stored != settings.cache_key():
                problem = "it was fitted for other settings"
            if problem is None:
                return model
            # a readable entry that is not this fit (another set-up's, a NaN weight): said
            print(f"ftaic: the cached GP {path.name} is refitted: {problem}", file=sys.stderr)
    x, y = training_data(robot, settings)
    model = GPCameraModel.fit(x, y, restarts=settings.restarts, seed=settings.seed)
    if use_cache:
        write_to_cache(lambda: model.save(path, settings.cache_key()), "GP camera model")
    return model


def _hermite(t: Array) -> tuple[Array, Array, Array, Array, Array, Array, Array, Array]:
    """Cubic Hermite basis h00, h10, h01, h11 at t and their derivatives in t."""
    t2, t3 = t * t, t * t * t
    return (
        2 * t3 - 3 * t2 + 1,
        t3 - 2 * t2 + t,
        -2 * t3 + 3 * t2,
        t3 - t2,
        6 * t2 - 6 * t,
        3 * t2 - 4 * t + 1,
        -6 * t2 + 6 * t,
        3 * t2 - 2 * t,
    )


@dataclass(frozen=True)
class TabulatedGP:
    """The fitted GP's mean tabulated on a G×G grid over its box, evaluated by bicubic
    Hermite interpolation of the exact nodal values f, ∂f/∂q1, ∂f/∂q2, ∂²f/∂q1∂q2 (so the
    Jacobian is the exact derivative of the interpolant). Outside the box the exact GP is
    used. Two joints only (the planar arm). The interpolation error against the exact GP is
    measured by :meth:`max_error` and reported in docs/performance.md."""

    exact: GPCameraModel
    low: Array  # (2,)
    step: Array  # (2,)
    nodes: Array  # (G, G, m, 4): f, f_q1, f_q2, f_q1q2 at the grid nodes

    @property
    def dim(self) -> int:
        return self.exact.dim

    @classmethod
    def build(cls, exact: GPCameraModel, low, high, points: int = 128) -> TabulatedGP:
        if exact.x_train.shape[1] != 2:
            raise ValueError("the GP table is for two joints")
        low, high = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
        g1, g2 = (np.linspace(low[j], high[j], points) for j in range(2))
        q = np.stack(np.meshgrid(g1, g2, indexing="ij"), axis=-1)  # (G, G, 2)
        k = exact.kernel_vector(q)  # (G, G, N)
        d = q[..., None, :] - exact.x_train  # (G, G, N, 2)
        th = exact.theta
        w1, w2 = -th[0] * d[..., 0], -th[1] * d[..., 1]
        nodes = np.empty((points, points, exact.dim, 4))
        for o in range(exact.dim):
            ka = k * exact.alpha[:, o]
            sc = exact.y_scale[o]
            nodes[..., o, 0] = exact.y_mean[o] + sc * ka.sum(-1)
            nodes[..., o, 1] = sc * (w1 * ka).sum(-1)
            nodes[..., o, 2] = sc * (w2 * ka).sum(-1)
            nodes[..., o, 3] = sc * (w1 * w2 * ka).sum(-1)
        return cls(exact, low, (high - low) / (points - 1), nodes)

    def mean(self, q: Array) -> Array:
        return self.mean_and_jacobian(q)[0]

    def mean_and_jacobian(self, q: Array) -> tuple[Array, Array]:
        G = self.nodes.shape[0]
        u = (q - self.low) / self.step
        inside = np.all((u >= 0) & (u <= G - 1), axis=-1)
        cell = np.clip(np.floor(u).astype(int), 0, G - 2)
        t = u - cell
        i, j = cell[..., 0], cell[..., 1]
        b1, b2 = _hermite(t[..., 0]), _hermite(t[..., 1])
        hx, hy = self.step
        mean = np.zeros(q.shape[:-1] + (self.dim,))
        jac = np.zeros(q.shape[:-1] + (self.dim, 2))
        for a in (0, 1):
            for b in (0, 1):
                node = self.nodes[i + a, j + b]  # (..., m, 4)
                h0x, h1x, d0x, d1x = b1[2 * a], b1[2 * a + 1], b1[4 + 2 * a], b1[5 + 2 * a]
                h0y, h1y, d0y, d1y = b2[2 * b], b2[2 * b + 1], b2[4 + 2 * b], b2[5 + 2 * b]
                f, fx, fy, fxy = (node[..., c] for c in range(4))
                mean += (
                    f * (h0x * h0y)[..., None]
                    + fx * (hx * h1x * h0y)[..., None]
                    + fy * (hy * h0x * h1y)[..., None]
                    + fxy * (hx * hy * h1x * h1y)[..., None]
                )
                jac[..., 0] += (
                    f * (d0x * h0y / hx)[..., None]
                    + fx * (d1x * h0y)[..., None]
                    + fy * (hy * d0x * h1y / hx)[..., None]
                    + fxy * (hy * d1x * h1y)[..., None]
                )
                jac[..., 1] += (
                    f * (h0x * d0y / hy)[..., None]
                    + fx * (hx * h1x * d0y / hy)[..., None]
                    + fy * (h0x * d1y)[..., None]
                    + fxy * (hx * h1x * d1y)[..., None]
                )
        if not np.all(inside):
            em, ej = self.exact.mean_and_jacobian(q)
            mean = np.where(inside[..., None], mean, em)
            jac = np.where(inside[..., None, None], jac, ej)
        return mean, jac

    def max_error(self, samples: int = 20000, seed: int = 0) -> tuple[float, float]:
        """Largest |mean − exact mean| (m) and |J − exact J| (m/rad) at uniform points."""
        rng = np.random.default_rng(seed)
        high = self.low + self.step * (self.nodes.shape[0] - 1)
        q = rng.uniform(self.low, high, size=(samples, 2))
        m, j = self.mean_and_jacobian(q)
        em, ej = self.exact.mean_and_jacobian(q)
        return float(np.abs(m - em).max()), float(np.abs(j - ej).max())
