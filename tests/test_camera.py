"""The distorted camera (docs/conventions.md#sensors): Brown radial barrel distortion and its exact
Jacobian."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from ftaic.robots.planar2dof import Planar2DOF
from ftaic.sensors.camera import DistortedCamera, barrel_distortion, barrel_distortion_jacobian

from .conftest import central_difference

DEFAULT_K = (-1.5e-3, 5e-6, 0.0)  # docs/conventions.md#sensors
FD_RTOL = 1e-5
FD_ATOL_SCALE = 1e-7  # atol = FD_ATOL_SCALE * ||J||
PROPERTY = settings(max_examples=200, deadline=None, derandomize=True, database=None)

ROBOT = Planar2DOF()


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    """Nothing here should touch a cache, but never let it be ~/.cache."""
    monkeypatch.setenv("FTAIC_CACHE_DIR", str(tmp_path / "cache"))


def assert_matches_fd(jac: np.ndarray, fd: np.ndarray) -> None:
    atol = FD_ATOL_SCALE * max(float(np.max(np.linalg.norm(jac, axis=(-2, -1)))), 1.0)
    np.testing.assert_allclose(jac, fd, rtol=FD_RTOL, atol=atol)


# -- the distortion formula -----------------------------------------------------------------
@pytest.mark.parametrize(
    ("p", "k", "expected"),
    [
        # r = 1: factor 1 - 1.5e-3 + 5e-6 = 0.998505
        ((1.0, 0.0), DEFAULT_K, (0.998505, 0.0)),
        ((0.6, 0.8), DEFAULT_K, (0.6 * 0.998505, 0.8 * 0.998505)),
        # r = 2: r² = 4, r⁴ = 16: factor 1 - 6e-3 + 8e-5 = 0.99408
        ((1.2, -1.6), DEFAULT_K, (1.192896, -1.590528)),
        # r = 5: r² = 25, r⁴ = 625, r⁶ = 15625: 1 + 2.5 + 6.25 + 15.625 = 25.375
        ((3.0, 4.0), (0.1, 0.01, 0.001), (76.125, 101.5)),
        # K3 alone, r = 2: r⁶ = 64: factor 1.064
        ((0.0, 2.0), (0.0, 0.0, 1e-3), (0.0, 2.128)),
        # K2 alone, r² = 2, r⁴ = 4: factor 1 + 4·0.25 = 2
        ((-1.0, 1.0), (0.0, 0.25, 0.0), (-2.0, 2.0)),
        # the centre does not move
        ((0.0, 0.0), (0.3, -0.2, 0.1), (0.0, 0.0)),
    ],
)
def test_barrel_distortion_hand_computed(p, k, expected):
    out = barrel_distortion(np.array(p), k)
    assert out.shape == (2,)
    np.testing.assert_allclose(out, expected, rtol=1e-13, atol=1e-15)


def test_barrel_distortion_batched_equals_pointwise():
    rng = np.random.default_rng(7)
    p = rng.uniform(-2.5, 2.5, size=(4, 5, 2))
    k = (-0.02, 3e-3, -1e-4)
    out = barrel_distortion(p, k)
    assert out.shape == p.shape
    for idx in np.ndindex(p.shape[:-1]):
        r2 = p[idx] @ p[idx]
        np.testing.assert_allclose(
            out[idx], p[idx] * (1 + k[0] * r2 + k[1] * r2**2 + k[2] * r2**3), rtol=1e-14
        )
    jac = barrel_distortion_jacobian(p, k)
    assert jac.shape == (4, 5, 2, 2)
    for idx in np.ndindex(p.shape[:-1]):
        np.testing.assert_array_equal(jac[idx], barrel_distortion_jacobian(p[idx], k))


coefficients = st.tuples(
    st.floats(-0.1, 0.1), st.floats(-0.01, 0.01), st.floats(-1e-3, 1e-3)
) | st.just(DEFAULT_K)


@PROPERTY
@given(
    p=arrays(np.float64, (2,), elements=st.floats(-3.0, 3.0)),
    k=coefficients,
)
def test_barrel_distortion_jacobian_matches_finite_differences(p, k):
    jac = barrel_distortion_jacobian(p, k)
    assert jac.shape == (2, 2)
    assert_matches_fd(jac, central_difference(lambda x: barrel_distortion(x, k), p))


joint_angles = arrays(np.float64, (2,), elements=st.floats(-np.pi - 0.5, np.pi + 0.5))


@PROPERTY
@given(q=joint_angles, k=coefficients)
def test_camera_jacobian_matches_finite_differences(q, k):
    camera = DistortedCamera(ROBOT, k)
    mean, jac = camera.mean_and_jacobian(q)
    assert mean.shape == (2,) and jac.shape == (2, 2)
    np.testing.assert_array_equal(mean, camera.mean(q))
    assert_matches_fd(jac, central_difference(camera.mean, q))


@PROPERTY
@given(
    q=arrays(
        np.float64,
        st.tuples(st.integers(1, 4), st.integers(1, 3), st.just(2)),
        elements=st.floats(-np.pi, np.pi),
    )
)
def test_camera_batched_matches_pointwise(q):
    camera = DistortedCamera(ROBOT, DEFAULT_K)
    mean, jac = camera.mean_and_jacobian(q)
    assert mean.shape == q.shape and jac.shape == q.shape + (2,)
    for idx in np.ndindex(q.shape[:-1]):
        m1, j1 = camera.mean_and_jacobian(q[idx])
        np.testing.assert_allclose(mean[idx], m1, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(jac[idx], j1, rtol=1e-14, atol=1e-15)
    assert_matches_fd(jac, central_difference(camera.mean, q))


# -- limits and qualitative behaviour ---------------------------------------------------------
def test_zero_coefficients_give_forward_kinematics():
    rng = np.random.default_rng(11)
    q = rng.uniform(-np.pi, np.pi, size=(500, 2))
    camera = DistortedCamera(ROBOT, (0.0, 0.0, 0.0))
    mean, jac = camera.mean_and_jacobian(q)
    np.testing.assert_array_equal(camera.mean(q), ROBOT.end_effector_position(q))
    np.testing.assert_array_equal(mean, ROBOT.end_effector_position(q))
    np.testing.assert_array_equal(jac, ROBOT.end_effector_jacobian(q))
    # and the forward kinematics of docs/conventions.md#the-planar-arm written out
    p = ROBOT.params
    x = p.L1 * np.cos(q[:, 0]) + p.L2 * np.cos(q[:, 0] + q[:, 1])
    z = p.L1 * np.sin(q[:, 0]) + p.L2 * np.sin(q[:, 0] + q[:, 1])
    np.testing.assert_allclose(mean, np.stack([x, z], axis=-1), rtol=0, atol=1e-14)
    # hanging straight down: the end effector is at (0, -(L1 + L2))
    np.testing.assert_allclose(
        camera.mean(np.array([-np.pi / 2, 0.0])), [0.0, -(p.L1 + p.L2)], atol=1e-15
    )


def test_default_camera_uses_spec_coefficients():
    assert DistortedCamera(ROBOT).distortion == DEFAULT_K


def test_distortion_is_barrel():
    """K1 < 0 pulls points towards the base, more so the farther out; direction is kept."""
    rng = np.random.default_rng(3)
    q = rng.uniform(-np.pi, np.pi, size=(2000, 2))
    p = ROBOT.end_effector_position(q)
    r = np.linalg.norm(p, axis=-1)
    keep = r > 1e-3  # away from the singular centre, where the ratio is undefined
    p, r = p[keep], r[keep]
    pd = DistortedCamera(ROBOT, DEFAULT_K).mean(q[keep])
    rd = np.linalg.norm(pd, axis=-1)
    assert np.all(rd < r)  # shrinks every reachable radius (K1 r² + K2 r⁴ < 0 for r² < 300)
    # same direction: zero cross product, positive dot product
    np.testing.assert_allclose(p[:, 0] * pd[:, 1] - p[:, 1] * pd[:, 0], 0.0, atol=1e-15)
    assert np.all(np.sum(p * pd, axis=-1) > 0)
    # the relative shrink grows with the radius (d(ratio)/d(r²) = K1 + 2 K2 r² < 0 here)
    order = np.argsort(r)
    ratio = (rd / r)[order]
    assert np.all(np.diff(ratio) <= 1e-15)
    np.testing.assert_allclose(rd / r, 1 + DEFAULT_K[0] * r**2 + DEFAULT_K[1] * r**4, rtol=1e-14)
    # the magnitude at full reach (r ≈ 2.06 m): about 13 mm inwards
    reach = ROBOT.params.L1 + ROBOT.params.L2
    full = barrel_distortion(np.array([reach, 0.0]), DEFAULT_K)
    assert 0.012 < reach - full[0] < 0.014
    # a positive K1 is pincushion: radii grow
    pin = barrel_distortion(p, (1.5e-3, 0.0, 0.0))
    assert np.all(np.linalg.norm(pin, axis=-1) > r)
