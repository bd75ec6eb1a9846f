"""The GP camera model (docs/conventions.md#gp-camera-model): agreement with scikit-learn,
Jacobian, accuracy and cache."""

from __future__ import annotations

import dataclasses
import os
import shutil

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel
from threadpoolctl import threadpool_limits

from ftaic.gp import GPCameraModel, GPSettings, cache_dir, fitted_camera_model, training_data
from ftaic.robots.planar2dof import Planar2DOF
from ftaic.sensors.camera import DistortedCamera

from .conftest import central_difference

ROBOT = Planar2DOF()
DEFAULT = GPSettings()
LOW, HIGH = np.asarray(DEFAULT.box_low), np.asarray(DEFAULT.box_high)
MARGIN = 0.3  # "a bit beyond the training box"

SKLEARN_ATOL = 1e-8  # m, our mean vs GaussianProcessRegressor.predict
RMSE_LIMIT = 3e-3  # m, held-out RMSE of the default model
FD_RTOL = 1e-5
FD_ATOL_SCALE = 1e-7  # atol = FD_ATOL_SCALE * ||J||
PROPERTY = settings(max_examples=100, deadline=None, derandomize=True, database=None)

# small fits for the cache tests (a fraction of a second each)
SMALL = GPSettings(n_points=40, restarts=0, seed=3)


@pytest.fixture(scope="module", autouse=True)
def cache_env(tmp_path_factory):
    """$FTAIC_CACHE_DIR -> a fresh directory for this module: never ~/.cache."""
    root = tmp_path_factory.mktemp("ftaic_cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FTAIC_CACHE_DIR", str(root))
        yield root


@pytest.fixture(scope="module", autouse=True)
def single_thread_blas():
    """The LML optimisation is several times slower with a threaded BLAS on small VMs."""
    with threadpool_limits(limits=1):
        yield


@pytest.fixture(scope="module")
def default_model(cache_env, single_thread_blas) -> GPCameraModel:
    """The default camera model (512 Sobol points, 3 restarts), fitted once for the module."""
    return fitted_camera_model(ROBOT, DEFAULT)


def sklearn_kernel(n: int):
    """The kernel of GPCameraModel.fit: σ_f² · SE-ARD + σ_n²."""
    return ConstantKernel(1.0, (1e-3, 1e3)) * RBF(np.ones(n), (1e-2, 1e2)) + WhiteKernel(
        1e-3, (1e-12, 1.0)
    )


@pytest.fixture(scope="module", params=[True, False], ids=["normalize_y", "raw_y"])
def sklearn_fit(request, single_thread_blas):
    """A regressor fitted by scikit-learn itself, and our model read from it."""
    x, y = training_data(ROBOT, GPSettings(n_points=200, design="uniform", seed=7))
    reg = GaussianProcessRegressor(
        kernel=sklearn_kernel(2),
        normalize_y=request.param,
        n_restarts_optimizer=1,
        random_state=0,
    ).fit(x, y)
    return reg, GPCameraModel.from_sklearn(reg), y


def uniform_points(n: int, seed: int, margin: float = 0.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(LOW - margin, HIGH + margin, size=(n, 2))


def assert_matches_fd(jac: np.ndarray, fd: np.ndarray) -> None:
    atol = FD_ATOL_SCALE * float(np.max(np.linalg.norm(jac, axis=(-2, -1))))
    np.testing.assert_allclose(jac, fd, rtol=FD_RTOL, atol=atol)


def assert_same_model(a: GPCameraModel, b: GPCameraModel) -> None:
    for name in ("x_train", "alpha", "theta", "y_mean", "y_scale"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.signal_var == b.signal_var
    assert a.noise_var == b.noise_var
    assert a.log_marginal_likelihood == b.log_marginal_likelihood


# -- 1. agreement with scikit-learn ------------------------------------------------------------
def test_mean_equals_sklearn_predict(sklearn_fit):
    reg, model, _ = sklearn_fit
    q = uniform_points(1000, seed=101, margin=MARGIN)
    expected = reg.predict(q)
    assert expected.shape == (1000, 2)
    mean = model.mean(q)
    mean_j, _ = model.mean_and_jacobian(q)
    err = max(np.max(np.abs(mean - expected)), np.max(np.abs(mean_j - expected)))
    print(f"\nmax |mean - sklearn| (normalize_y={reg.normalize_y}): {err:.2e} m")
    np.testing.assert_allclose(mean, expected, rtol=0, atol=SKLEARN_ATOL)
    np.testing.assert_allclose(mean_j, expected, rtol=0, atol=SKLEARN_ATOL)
    # single points (no batch axis) agree too
    for qi in q[:5]:
        np.testing.assert_allclose(model.mean(qi), reg.predict(qi[None])[0], atol=SKLEARN_ATOL)


def test_from_sklearn_reads_the_learned_values(sklearn_fit):
    reg, model, y = sklearn_fit
    kern = reg.kernel_
    np.testing.assert_array_equal(model.theta, 1.0 / np.asarray(kern.k1.k2.length_scale) ** 2)
    assert model.signal_var == kern.k1.k1.constant_value
    assert model.noise_var == kern.k2.noise_level
    np.testing.assert_array_equal(model.x_train, reg.X_train_)
    np.testing.assert_array_equal(model.alpha, reg.alpha_)
    assert model.log_marginal_likelihood == reg.log_marginal_likelihood_value_
    assert model.dim == 2
    if reg.normalize_y:
        np.testing.assert_allclose(model.y_mean, y.mean(axis=0), rtol=1e-14)
        np.testing.assert_allclose(model.y_scale, y.std(axis=0), rtol=1e-14)
    else:  # sklearn keeps mean 0 and scale 1: nothing to undo
        np.testing.assert_array_equal(model.y_mean, [0.0, 0.0])
        np.testing.assert_array_equal(model.y_scale, [1.0, 1.0])


def test_single_output_regressor(single_thread_blas):
    """A 1-D target (one output) is read as m = 1."""
    x, y = training_data(ROBOT, GPSettings(n_points=80, design="uniform", seed=8))
    reg = GaussianProcessRegressor(
        kernel=sklearn_kernel(2), normalize_y=True, n_restarts_optimizer=0, random_state=0
    ).fit(x, y[:, 1])
    model = GPCameraModel.from_sklearn(reg)
    assert model.dim == 1
    q = uniform_points(500, seed=102, margin=MARGIN)
    np.testing.assert_allclose(model.mean(q)[:, 0], reg.predict(q), rtol=0, atol=SKLEARN_ATOL)


def test_default_model_equals_sklearn_at_its_hyperparameters(default_model):
    """The whole pipeline (fit, read, cache) against sklearn with the same fixed kernel."""
    x, y = training_data(ROBOT, DEFAULT)
    np.testing.assert_array_equal(default_model.x_train, x)
    length = 1.0 / np.sqrt(default_model.theta)
    kernel = ConstantKernel(default_model.signal_var, "fixed") * RBF(length, "fixed") + WhiteKernel(
        default_model.noise_var, "fixed"
    )
    reg = GaussianProcessRegressor(kernel=kernel, normalize_y=True, optimizer=None).fit(x, y)
    q = uniform_points(600, seed=103, margin=MARGIN)
    err = np.max(np.abs(default_model.mean(q) - reg.predict(q)))
    print(f"\nmax |default model - sklearn at fixed hyperparameters|: {err:.2e} m")
    assert err <= SKLEARN_ATOL
    np.testing.assert_allclose(
        default_model.log_marginal_likelihood, reg.log_marginal_likelihood_value_, rtol=1e-9
    )


# -- 2. the closed-form Jacobian ---------------------------------------------------------------
def box_coordinate(i: int):
    return st.floats(float(LOW[i] - MARGIN), float(HIGH[i] + MARGIN))


@PROPERTY
@given(q1=box_coordinate(0), q2=box_coordinate(1))
def test_jacobian_matches_finite_differences(default_model, q1, q2):
    q = np.array([q1, q2])
    mean, jac = default_model.mean_and_jacobian(q)
    assert mean.shape == (2,) and jac.shape == (2, 2)
    np.testing.assert_allclose(mean, default_model.mean(q), rtol=0, atol=1e-12)
    assert_matches_fd(jac, central_difference(default_model.mean, q))


def batch_of_points(shape):
    return arrays(
        np.float64,
        shape,
        elements=st.floats(float(LOW.min() - MARGIN), float(HIGH.max() + MARGIN)),
    )


@PROPERTY
@given(
    data=st.data(),
    shape=st.one_of(
        st.tuples(st.integers(1, 6), st.just(2)),
        st.tuples(st.integers(1, 4), st.integers(1, 3), st.just(2)),
    ),
)
def test_jacobian_batched(default_model, data, shape):
    q = data.draw(batch_of_points(shape))
    mean, jac = default_model.mean_and_jacobian(q)
    assert mean.shape == shape and jac.shape == shape + (2,)
    np.testing.assert_allclose(mean, default_model.mean(q), rtol=0, atol=1e-12)
    assert_matches_fd(jac, central_difference(default_model.mean, q))
    for idx in np.ndindex(shape[:-1]):  # each batch entry is the single-point answer
        m1, j1 = default_model.mean_and_jacobian(q[idx])
        np.testing.assert_allclose(mean[idx], m1, rtol=0, atol=1e-12)
        np.testing.assert_allclose(jac[idx], j1, rtol=1e-10, atol=1e-12)


def test_jacobian_max_error_on_a_grid(default_model):
    """Measured figure: the worst FD mismatch over 2000 random points (in and beyond the box)."""
    q = uniform_points(2000, seed=104, margin=MARGIN)
    _, jac = default_model.mean_and_jacobian(q)
    # h = 1e-4, not the default 1e-5: the mean of 512 points with large weights carries a
    # few 1e-12 of rounding, which h = 1e-5 turns into FD errors of 3e-7 (1e-6: 3e-6); at
    # 1e-4 the largest FD error is 4.6e-8, truncation and rounding balanced (measured on
    # the default fit, theta 0.23, 0.23)
    fd = central_difference(default_model.mean, q, h=1e-4)
    rel = np.max(np.abs(jac - fd)) / np.max(np.abs(jac))
    print(f"\nmax |J - J_fd| / max |J| over 2000 points: {rel:.2e}")
    assert_matches_fd(jac, fd)


# -- 3. accuracy against the noise-free camera ----------------------------------------------------
def held_out_rmse(model: GPCameraModel, n: int = 4000, seed: int = 2024) -> tuple[float, float]:
    q = uniform_points(n, seed=seed)
    err = model.mean(q) - DistortedCamera(ROBOT, DEFAULT.distortion).mean(q)
    return float(np.sqrt(np.mean(err**2))), float(np.max(np.abs(err)))


def test_default_model_rmse(default_model):
    rmse, max_err = held_out_rmse(default_model)
    print(f"\nheld-out RMSE (default GPSettings, 4000 points): {1e3 * rmse:.3f} mm")
    print(f"held-out max abs error: {1e3 * max_err:.3f} mm")
    print(
        f"hyperparameters: length scales {1 / np.sqrt(default_model.theta)}, "
        f"sigma_f {np.sqrt(default_model.signal_var):.3f}, "
        f"sigma_n {np.sqrt(default_model.noise_var):.2e}"
    )
    assert rmse <= RMSE_LIMIT
    # well below the camera's own noise, σ_v = 10 mm
    assert rmse < 0.5 * DEFAULT.sigma


# -- 4. the disk cache ---------------------------------------------------------------------------
def cache_path(s: GPSettings):
    return cache_dir() / "gp" / f"{s.cache_key()}.npz"


def forbid_fit(monkeypatch):
    def _no_fit(*args, **kwargs):
        raise AssertionError("GPCameraModel.fit called: the cache was not used")

    monkeypatch.setattr(GPCameraModel, "fit", classmethod(_no_fit))


def count_fits(monkeypatch) -> list[int]:
    calls: list[int] = []
    original = GPCameraModel.fit.__func__

    def _counting(cls, *args, **kwargs):
        calls.append(1)
        return original(cls, *args, **kwargs)

    monkeypatch.setattr(GPCameraModel, "fit", classmethod(_counting))
    return calls


def test_cache_written_and_reloaded(default_model, cache_env, monkeypatch):
    path = cache_path(DEFAULT)
    assert path.parent == cache_env / "gp"
    assert path.is_file() and path.suffix == ".npz"
    assert not [p for p in path.parent.iterdir() if ".tmp" in p.name]  # no temp file left
    forbid_fit(monkeypatch)
    loaded = fitted_camera_model(ROBOT, DEFAULT)
    assert loaded is not default_model
    assert_same_model(loaded, default_model)
    q = uniform_points(500, seed=105, margin=MARGIN)
    np.testing.assert_array_equal(loaded.mean(q), default_model.mean(q))
    m1, j1 = loaded.mean_and_jacobian(q)
    m0, j0 = default_model.mean_and_jacobian(q)
    np.testing.assert_array_equal(m1, m0)
    np.testing.assert_array_equal(j1, j0)


def test_cache_never_in_home(cache_env):
    assert cache_dir() == cache_env
    assert os.path.realpath(cache_dir()) != os.path.realpath(
        os.path.join(os.path.expanduser("~"), ".cache", "ftaic")
    )


def test_cache_key_depends_on_every_setting():
    base = DEFAULT.cache_key()
    assert base == GPSettings().cache_key()  # deterministic
    variants = [
        GPSettings(seed=DEFAULT.seed + 1),
        GPSettings(n_points=300),
        GPSettings(design="uniform"),
        GPSettings(box_low=(-1.0, -1.0)),
        GPSettings(box_high=(1.0, 1.0)),
        GPSettings(sigma=0.02),
        GPSettings(distortion=(0.0, 0.0, 0.0)),
        GPSettings(restarts=5),
        GPSettings(robot_key="heavy"),
    ]
    keys = [v.cache_key() for v in variants]
    assert base not in keys
    assert len(set(keys)) == len(keys)


def test_different_settings_different_files(tmp_path, monkeypatch, single_thread_blas):
    monkeypatch.setenv("FTAIC_CACHE_DIR", str(tmp_path))
    a = fitted_camera_model(ROBOT, SMALL)
    b = fitted_camera_model(ROBOT, GPSettings(n_points=41, restarts=0, seed=3))
    c = fitted_camera_model(ROBOT, GPSettings(n_points=40, restarts=0, seed=4))
    files = sorted(p.name for p in (tmp_path / "gp").iterdir())
    assert len(files) == 3
    assert a.x_train.shape == (40, 2) and b.x_train.shape == (41, 2)
    assert not np.array_equal(a.x_train, c.x_train)
    # and each loads back as itself
    forbid_fit(monkeypatch)
    assert_same_model(fitted_camera_model(ROBOT, SMALL), a)
    assert_same_model(fitted_camera_model(ROBOT, GPSettings(n_points=40, restarts=0, seed=4)), c)


@pytest.mark.parametrize("corruption", ["garbage", "truncated", "empty", "missing_key"])
def test_corrupt_cache_is_refitted(tmp_path, monkeypatch, single_thread_blas, corruption):
    monkeypatch.setenv("FTAIC_CACHE_DIR", str(tmp_path))
    original = fitted_camera_model(ROBOT, SMALL)
    path = cache_path(SMALL)
    good = path.read_bytes()
    if corruption == "garbage":
        path.write_bytes(b"this is not an npz file" * 10)
    elif corruption == "truncated":
        path.write_bytes(good[: len(good) // 2])
    elif corruption == "empty":
        path.write_bytes(b"")
    else:  # a valid npz without the model's arrays
        np.savez(path.with_suffix(""), something=np.zeros(3))  # savez appends .npz
    calls = count_fits(monkeypatch)
    refitted = fitted_camera_model(ROBOT, SMALL)
    assert calls == [1]
    q = uniform_points(500, seed=106, margin=MARGIN)
    np.testing.assert_allclose(refitted.mean(q), original.mean(q), rtol=0, atol=1e-10)
    # the entry was overwritten with a good one: the next call loads it
    forbid_fit(monkeypatch)
    assert_same_model(fitted_camera_model(ROBOT, SMALL), refitted)


def test_use_cache_false_neither_reads_nor_writes(tmp_path, monkeypatch, single_thread_blas):
    monkeypatch.setenv("FTAIC_CACHE_DIR", str(tmp_path))
    calls = count_fits(monkeypatch)
    fitted_camera_model(ROBOT, SMALL, use_cache=False)
    assert calls == [1]
    assert not (tmp_path / "gp").exists()
    fitted_camera_model(ROBOT, SMALL)  # writes
    fitted_camera_model(ROBOT, SMALL, use_cache=False)  # fits again regardless
    assert calls == [1, 1, 1]


def test_save_load_round_trip(tmp_path, default_model):
    path = tmp_path / "sub" / "model.npz"
    default_model.save(path)
    assert_same_model(GPCameraModel.load(path), default_model)


@pytest.mark.parametrize("wrong", ["nan_alpha", "other_settings", "other_shape"])
def test_a_readable_but_wrong_cache_entry_is_said_and_refitted(
    tmp_path, monkeypatch, single_thread_blas, capfd, wrong
):
    """A well-formed file that is not this fit (issue #13): a NaN weight, another set-up's fit
    of the same shape under this entry's name, another shape; said in one line on stderr,
    refitted, and the result is a clean cache's."""
    monkeypatch.setenv("FTAIC_CACHE_DIR", str(tmp_path))
    original = fitted_camera_model(ROBOT, SMALL)
    path = cache_path(SMALL)
    if wrong == "nan_alpha":
        alpha = original.alpha.copy()
        alpha[0, 0] = np.nan
        dataclasses.replace(original, alpha=alpha).save(path, SMALL.cache_key())
    else:
        other = GPSettings(n_points=40 if wrong == "other_settings" else 41, restarts=0, seed=9)
        fitted_camera_model(ROBOT, other)
        shutil.copy(cache_path(other), path)
    capfd.readouterr()
    calls = count_fits(monkeypatch)
    refitted = fitted_camera_model(ROBOT, SMALL)
    assert calls == [1]
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and "is refitted" in err
    assert_same_model(refitted, original)


def test_a_killed_writers_temporary_is_removed_and_a_live_ones_kept(
    tmp_path, monkeypatch, single_thread_blas
):
    """Issue #13: the ``*.npz.tmp<pid>.npz`` a killed process left in the cache goes at the
    next write there; one of a live process (this one) stays."""
    import subprocess
    import sys

    monkeypatch.setenv("FTAIC_CACHE_DIR", str(tmp_path))
    folder = tmp_path / "gp"
    folder.mkdir()
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()  # fmt: skip
    stale = folder / f"entry.npz.tmp{gone}.npz"
    live = folder / f"entry.npz.tmp{os.getpid()}.npz"
    other = folder / f"notes.tmp{gone}"  # not ftaic's naming: never touched
    for path in (stale, live, other):
        path.write_bytes(b"partial")
    fitted_camera_model(ROBOT, SMALL)
    assert not stale.exists() and live.exists() and other.exists()


def test_a_cache_that_cannot_be_written_is_said_and_the_fit_used(
    tmp_path, monkeypatch, single_thread_blas, capfd
):
    """A cache write refused (a read-only folder, a full disk: simulated here, the tests run
    as root) is one line on stderr; the fit is returned and nothing is written (issue #13)."""
    monkeypatch.setenv("FTAIC_CACHE_DIR", str(tmp_path))
    clean = fitted_camera_model(ROBOT, SMALL, use_cache=False)

    def refuse(self, path, key=""):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(GPCameraModel, "save", refuse)
    capfd.readouterr()
    model = fitted_camera_model(ROBOT, SMALL)
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and "is not cached" in err and "FTAIC_CACHE_DIR" in err
    assert_same_model(model, clean)
    assert not cache_path(SMALL).exists()
