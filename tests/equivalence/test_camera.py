"""The camera and the controller's observation model: barrel distortion, the exact camera
map, the GP's kernel (Eq. 13), its mean and Jacobian (Eq. 14), the tabulated GP and the
dispatch ``observation_model_into`` (reference :mod:`ftaic.sensors.camera`, :mod:`ftaic.gp`,
:func:`ftaic.inference.base.camera_prediction`; compiled :mod:`ftaic.fast.camera`)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ftaic.fast.camera import (
    barrel_distortion_into,
    exact_camera_into,
    gp_mean_and_jacobian_into,
    gp_table_into,
    observation_model_into,
    se_kernel_into,
)
from ftaic.inference.base import camera_prediction
from ftaic.linalg import matmul
from ftaic.sensors.camera import barrel_distortion, barrel_distortion_jacobian, camera_frame

from .helpers import (
    PLANAR_CAMERAS,
    angles,
    check,
    check_bound,
    distortion,
    examples,
    floats,
    gp_error_bound,
    matrices,
    planar,
    planar_camera,
    vectors,
)

#: the same products and sums in the same order (a zero term added for a 3-D point's
#: depth): equal to the last bit in practice; 1e-14 leaves room for a fused multiply-add
DISTORTION_TOL = 1e-14
#: the exact camera map: the planar forward kinematics' cos/sin (NumPy vs libm, an ulp)
#: then the distortion: 1e-12
CAMERA_TOL = 1e-12
#: the kernel: the same quadratic form, then exp (NumPy's and libm's differ by an ulp):
#: 1e-13 relative to σ_f²
KERNEL_TOL = 1e-13
#: the GP's mean and Jacobian: sums over N = 512 training points of k_i α_i, NumPy pairwise
#: and the compiled loop sequential, with |α| up to ~340 cancelling to O(1). No fixed
#: tolerance fits (measured: 1.3e-11 in 5000 draws over ±π, most of it outside the training
#: box where the terms reach 1e5): the difference is held to GP_FACTOR times the sum's
#: rounding bound ε·s·Σ|k_i α_i| (helpers.gp_error_bound; measured ≤ 0.83 of it)
GP_FACTOR = 8.0
#: the table: the same 16 Hermite terms in the same order (NumPy evaluates t² as t*t, the
#: compiled code as t**2, an ulp): 1e-12
TABLE_TOL = 1e-12

COEFFICIENTS = st.tuples(floats(-1e-2, 1e-2), floats(-1e-4, 1e-4), floats(-1e-6, 1e-6))


@examples(80)
@given(
    m=st.sampled_from([2, 3]),
    n=st.sampled_from([2, 7]),
    data=st.data(),
    coeffs=st.one_of(st.just((-1.5e-3, 5e-6, 0.0)), COEFFICIENTS),
    want_jac=st.booleans(),
)
def test_barrel_distortion(m, n, data, coeffs, want_jac):
    """barrel_distortion and barrel_distortion_jacobian · J ↔ barrel_distortion_into, in
    the image plane of a planar (m = 2) or 3-D (m = 3) end effector."""
    p = data.draw(vectors(m, -2.5, 2.5), label="p")
    J = data.draw(matrices(m, n, -3.0, 3.0), label="J")
    g, Jc = p.copy(), J.copy()
    barrel_distortion_into(np.asarray(coeffs, dtype=float), want_jac, g, Jc)
    check(
        "barrel_distortion ↔ barrel_distortion_into",
        barrel_distortion(p, coeffs),
        g,
        DISTORTION_TOL,
    )
    if want_jac:
        ref = matmul(barrel_distortion_jacobian(p, coeffs), J)
        check("barrel_distortion_jacobian ↔ barrel_distortion_into", ref, Jc, DISTORTION_TOL)
    else:
        assert np.all(Jc == 0.0)


@examples(80)
@given(q=angles(2), want_jac=st.booleans())
def test_exact_camera(q, want_jac):
    """DistortedCamera.mean_and_jacobian ↔ exact_camera_into (the planar arm)."""
    camera, _, _ = planar_camera("exact")
    _, model, work = planar()
    g, J = np.empty(2), np.empty((2, 2))
    exact_camera_into(model, work, np.asarray(distortion()), camera_frame(None, None), q,
                      want_jac, g, J)  # fmt: skip
    mean, jac = camera.mean_and_jacobian(q)
    check("DistortedCamera.mean ↔ exact_camera_into", mean, g, CAMERA_TOL)
    if want_jac:
        check("DistortedCamera.jacobian ↔ exact_camera_into", jac, J, CAMERA_TOL)


@examples(80)
@given(q=angles(2))
def test_se_kernel(q):
    """Eq. (13): GPCameraModel.kernel_vector ↔ se_kernel_into (the planar GP, N = 512)."""
    gp, obs, _ = planar_camera("gp")
    k = np.empty(gp.x_train.shape[0])
    se_kernel_into(obs, q, k)
    check(
        "GPCameraModel.kernel_vector ↔ se_kernel_into",
        gp.kernel_vector(q),
        k,
        KERNEL_TOL,
        floor=gp.signal_var,
    )


@examples(80)
@given(q=angles(2), want_jac=st.booleans())
def test_gp_mean_and_jacobian(q, want_jac):
    """Eq. (14): GPCameraModel.mean_and_jacobian ↔ gp_mean_and_jacobian_into."""
    gp, obs, _ = planar_camera("gp")
    g, J, k = np.empty(2), np.full((2, 2), np.nan), np.empty(gp.x_train.shape[0])
    gp_mean_and_jacobian_into(obs, q, want_jac, g, J, k)
    mean, jac = gp.mean_and_jacobian(q)
    bound_g, bound_J = gp_error_bound(gp, q)
    check_bound("GPCameraModel.mean ↔ gp_mean_and_jacobian_into", mean, g, bound_g, GP_FACTOR)
    if want_jac:
        check_bound("GPCameraModel.jacobian ↔ gp_mean_and_jacobian_into", jac, J, bound_J,
                    GP_FACTOR)  # fmt: skip
    else:
        assert np.all(J == 0.0)


@examples(80)
@given(q=angles(2), want_jac=st.booleans())
def test_gp_table(q, want_jac):
    """TabulatedGP.mean_and_jacobian ↔ gp_table_into inside the table's box; outside, the
    compiled table declines (False) and the reference falls back to the exact GP."""
    table, obs, _ = planar_camera("gp_table")
    g, J = np.full(2, np.nan), np.full((2, 2), np.nan)
    inside = gp_table_into(obs, q, want_jac, g, J)
    G = table.nodes.shape[0]
    u = (q - table.low) / table.step
    assert inside == bool(np.all((u >= 0) & (u <= G - 1)))
    if inside:
        mean, jac = table.mean_and_jacobian(q)
        check("TabulatedGP.mean ↔ gp_table_into", mean, g, TABLE_TOL)
        if want_jac:
            check("TabulatedGP.jacobian ↔ gp_table_into", jac, J, TABLE_TOL)
        else:
            assert np.all(J == 0.0)


OBS_TOL = {"exact": CAMERA_TOL, "none": 0.0}


@pytest.mark.parametrize("kind", PLANAR_CAMERAS)
@examples(40)
@given(q=angles(2), want_jac=st.booleans())
def test_observation_model_dispatch(kind, q, want_jac):
    """observation_model_into for each kind ↔ the reference camera model's
    mean_and_jacobian (camera_prediction; zeros without a camera model). The table
    outside its box is the exact GP in both paths (hence the GP's tolerance)."""
    camera, obs, observer = planar_camera(kind)
    _, model, work = planar()
    g, J = np.full(2, np.nan), np.full((2, 2), np.nan)
    observation_model_into(obs, model, work, q, want_jac, g, J, observer.gp_k)
    mean, jac = camera_prediction(camera, q, 2)
    if kind in OBS_TOL:
        check(f"observation_model_into[{kind}] (g)", mean, g, OBS_TOL[kind])
        if want_jac:
            check(f"observation_model_into[{kind}] (J)", jac, J, OBS_TOL[kind])
    else:  # the GP, or the table (inside its box: the table, exact; outside: the GP)
        gp = camera if kind == "gp" else camera.exact
        bound_g, bound_J = gp_error_bound(gp, q)
        check_bound(f"observation_model_into[{kind}] (g)", mean, g, bound_g, GP_FACTOR)
        if want_jac:
            check_bound(f"observation_model_into[{kind}] (J)", jac, J, bound_J, GP_FACTOR)
    if not want_jac:
        assert np.all(J == 0.0)


def test_strategy_reaches_outside_the_table():
    """The drawn angles (±π) cover the table's box (±(π/2 + 0.3)) and beyond."""
    table, _, _ = planar_camera("gp_table")
    assert np.all(-math.pi < table.low)
    assert np.all(table.low + table.step * (table.nodes.shape[0] - 1) < math.pi)
