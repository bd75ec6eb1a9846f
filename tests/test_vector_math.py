"""The vector exponential and dot product (:mod:`ftaic.fast.vector_math`) against NumPy, and
the vector GP kernel against its scalar twin (the previous implementation, issue #14)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ftaic.fast.camera import (
    gp_mean_and_jacobian_into,
    gp_mean_and_jacobian_scalar_into,
    se_kernel_into,
    se_kernel_scalar_into,
)
from ftaic.fast.pack import pack_observation
from ftaic.fast.vector_math import EXP_FLOOR, dot, exp_nonpositive_into
from ftaic.gp import GPCameraModel

#: the measured error of exp_nonpositive_into against NumPy's exp is ≤ 2 ulp over 10⁷ points
#: (Estrin's scheme rounds a little more than Horner's 1 ulp); 3 leaves room for NumPy's own
EXP_ULPS = 3.0


def _ulps(got: np.ndarray, ref: np.ndarray) -> np.ndarray:
    return np.abs(got - ref) / np.spacing(ref)


def test_exp_is_within_three_ulps_of_numpy_on_a_dense_grid():
    """−708 < x ≤ 0 on 10⁶ points, dense near 0 where the kernel's values matter."""
    rng = np.random.default_rng(0)
    x = -np.concatenate([rng.uniform(0, 708, 500_000), rng.exponential(1.0, 500_000), [0.0]])
    x = x[x > EXP_FLOOR]
    out = np.empty_like(x)
    exp_nonpositive_into(x, out)
    assert np.max(_ulps(out, np.exp(x))) <= EXP_ULPS


@settings(max_examples=300, deadline=None)
@given(st.floats(min_value=-1e6, max_value=0.0, allow_nan=False))
def test_exp_for_every_nonpositive_float(x):
    """Any x ≤ 0: within 3 ulp of exp, or 0 at and below −708 (where exp is < 3.31e-308)."""
    out = np.empty(1)
    exp_nonpositive_into(np.array([x]), out)
    if x > EXP_FLOOR:
        assert _ulps(out, np.exp(np.array([x])))[0] <= EXP_ULPS
    else:
        assert out[0] == 0.0 and math.exp(x) <= math.exp(EXP_FLOOR) < 3.31e-308


def test_exp_writes_in_place():
    x = -np.linspace(0, 20, 37)
    expected = np.exp(x)
    exp_nonpositive_into(x, x)
    assert np.max(_ulps(x, expected)) <= EXP_ULPS


@settings(max_examples=200, deadline=None)
@given(st.integers(min_value=1, max_value=700), st.integers(min_value=0, max_value=2**31))
def test_dot_is_the_sum_to_its_rounding(n, seed):
    """Reordered into lanes, the sum stays within n ε Σ|a_i b_i| of the exact one."""
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=n) * 300, rng.normal(size=n)
    exact = math.fsum(a * b)
    assert abs(dot(a, b) - exact) <= n * np.finfo(float).eps * np.sum(np.abs(a * b))


def _random_gp(n: int, m: int, N: int, seed: int) -> GPCameraModel:
    """A GP of the camera's shape with weights of the fitted ones' size (|α| ~ 100)."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1.5, 1.5, (N, n))
    return GPCameraModel(
        x_train=x,
        alpha=rng.normal(scale=100.0, size=(N, m)),
        theta=rng.uniform(0.5, 4.0, n),
        signal_var=1.7,
        noise_var=1e-6,
        y_mean=rng.normal(size=m),
        y_scale=rng.uniform(0.1, 1.0, m),
    )


@settings(max_examples=60, deadline=None)
@given(st.sampled_from([(2, 2), (7, 3)]), st.integers(min_value=0, max_value=2**31))
def test_the_vector_gp_equals_its_scalar_twin(shape, seed):
    """The planar (n = 2) and Panda (n = 7) shapes, N = 512, q inside and around the inputs'
    box: kernel within 4 ulp of σ_f² (the two exps: ≤ 2 ulp and ≤ 0.5); mean and Jacobian within 1e-12 of the sums' size
    s Σ_i |k_i α_i| (their rounding scale; the two sums differ only in order)."""
    n, m = shape
    gp = _random_gp(n, m, 512, seed % 1000)
    obs = pack_observation(gp, n, m)
    q = np.random.default_rng(seed).uniform(-2.0, 2.0, n)
    k0, k1 = np.empty(512), np.empty(512)
    se_kernel_scalar_into(obs, q, k0)
    se_kernel_into(obs, q, k1)
    assert np.max(np.abs(k1 - k0)) <= 4 * np.spacing(gp.signal_var)
    g0, g1, J0, J1 = np.empty(m), np.empty(m), np.empty((m, n)), np.empty((m, n))
    gp_mean_and_jacobian_scalar_into(obs, q, True, g0, J0, k0)
    gp_mean_and_jacobian_into(obs, q, True, g1, J1, k1)
    scale = gp.y_scale * (np.abs(k0) @ np.abs(gp.alpha))  # (m,)
    assert np.all(np.abs(g1 - g0) <= 1e-12 * scale + 1e-300)
    jac_scale = scale[:, None] * gp.theta * (np.abs(q) + np.max(np.abs(gp.x_train), axis=0))
    assert np.all(np.abs(J1 - J0) <= 1e-12 * jac_scale + 1e-300)
