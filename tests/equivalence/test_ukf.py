"""The UKF baseline: sigma points, the unscented transform, the correction (the NIS and its
blocks), and the prediction and correction steps as the loop runs them (reference
:class:`ftaic.baselines.ukf.UKF`; compiled :mod:`ftaic.fast.ukf`), on the planar arm with
random positive-definite covariances (standard deviations 1e-4 to 0.1, correlated), random
masks and missing readings.

Differences are scaled by the quantity's own spread, as in ``tests/test_ukf.py``: a
covariance entry on √(P_ii P_jj), a sigma point or a state on the prior's standard
deviations, an innovation on √S_rr (y − ẑ and P − K S Kᵀ cancel digits: an absolute
comparison would measure the cancellation, not the equations).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ftaic.baselines.ukf import UKF, UKFSettings
from ftaic.fast import ukf as fk
from ftaic.fast.layouts import ControllerState
from ftaic.fast.pack import pack_ukf
from ftaic.fast.workspace import ukf_work

from .helpers import (
    angles,
    check,
    check_equal,
    check_scaled,
    examples,
    few,
    floats,
    masks,
    planar,
    planar_camera,
    spd_matrices,
    torques,
    vectors,
    velocities,
)

#: the sigma points: the compiled Cholesky factor of (L + λ)P against LAPACK's (the same
#: unblocked recursion on 4 × 4, sums in another order), then x ± s: 1e-12 of the spread
SIGMA_TOL = 1e-12
#: the unscented transform: weighted sums over 2L + 1 = 9 points, BLAS against a loop; the
#: covariance of points ~1 apart by ≥ 2e-4 loses log10(|Y|/spread) ≲ 4.5 digits to the
#: mean's rounding: 1e-10 of √(P_ii P_jj) (measured ~1e-13)
UT_TOL = 1e-10
#: the correction: S's Cholesky factor and the gain's solves, LAPACK's cho_factor/cho_solve
#: against the compiled loops, and P − K S Kᵀ cancelling up to ~4 digits where a reading
#: shrinks P: 1e-10 of the spreads (measured ~1e-13); the NIS, a χ² statistic, 1e-10 relative
CORRECT_TOL = 1e-10

N, M = 2, 2
NX, D = 2 * N, 2 * N + M
DT = 1e-3
CAMERAS = ("gp_table", "exact", "none")

SETTINGS = st.builds(
    UKFSettings,
    alpha=st.one_of(st.just(1.0), floats(0.6, 1.0)),
    kappa=st.one_of(st.just(0.0), floats(0.0, 3.0)),
)


def states():
    return st.tuples(angles(N), velocities(N)).map(np.concatenate)


def sd_outer(P: np.ndarray) -> np.ndarray:
    sd = np.sqrt(np.diag(P))
    return np.outer(sd, sd)


def filters(camera_kind: str, settings: UKFSettings, x: np.ndarray, P: np.ndarray):
    """The reference filter at (x, P), and the compiled model and work space."""
    robot, _, _ = planar()
    camera, _, observer = planar_camera(camera_kind)
    ref = UKF(robot, camera, DT, settings, x, P)
    return ref, pack_ukf(settings, 0.05, N, M), ukf_work(N, D), observer


@examples(60)
@given(x=states(), P=spd_matrices(NX), settings=SETTINGS)
def test_sigma_points(x, P, settings):
    """UKF.sigma_points ↔ sigma_points_into: x, x + s_i, x − s_i, S Sᵀ = (L + λ) P."""
    ref_ukf, model, work, _ = filters("none", settings, x, P)
    ref = ref_ukf.sigma_points(x, P)
    assert fk.sigma_points_into(x, P, model.lam, work.X, work.L_x)
    spread = np.sqrt((NX + model.lam) * np.diag(P))
    check_scaled("UKF.sigma_points ↔ sigma_points_into", ref, work.X, spread[None, :], SIGMA_TOL)
    assert not fk.sigma_points_into(x, -P, model.lam, work.X, work.L_x)  # not PD: refused


@examples(60)
@given(x=states(), P=spd_matrices(NX), settings=SETTINGS, noise=vectors(NX, 0.0, 1e-6),
       u=torques(N))  # fmt: skip
def test_unscented_transform(x, P, settings, noise, u):
    """UKF.unscented_transform ↔ unscented_mean_cov_into, on sigma points pushed through
    the arm's Euler step (the prediction's transform)."""
    ref_ukf, model, work, _ = filters("none", settings, x, P)
    Y = ref_ukf.transition(ref_ukf.sigma_points(x, P), u)
    mean_ref, cov_ref = ref_ukf.unscented_transform(Y, np.diag(noise))
    mean, cov = np.empty(NX), np.empty((NX, NX))
    fk.unscented_mean_cov_into(np.ascontiguousarray(Y), model.Wm, model.Wc, noise, mean, cov)
    sd = np.sqrt(np.diag(cov_ref))
    check_scaled("UKF.unscented_transform ↔ unscented_mean_cov_into (mean)", mean_ref, mean, sd,
                 UT_TOL)  # fmt: skip
    check_scaled("UKF.unscented_transform ↔ unscented_mean_cov_into (cov)", cov_ref, cov,
                 sd_outer(cov_ref), UT_TOL)  # fmt: skip


@st.composite
def corrections(draw, camera_kind: str, within: float = np.pi):
    """A predicted belief (x, P) with |q| ≤ ``within``, the UKF's settings, a reading around
    h(x) (some rows missing) and the recovery mask (False = excluded)."""
    x = np.concatenate([draw(vectors(N, -within, within)), draw(velocities(N))])
    P, settings = draw(spd_matrices(NX)), draw(SETTINGS)
    camera, _, _ = planar_camera(camera_kind)
    g = camera.mean(x[:N]) if camera is not None else np.zeros(M)
    offsets = draw(vectors(D, -3.0, 3.0)) * np.sqrt(
        settings.measurement_noise_diag(N, M) + np.pad(np.diag(P), (0, M), constant_values=1e-4)
    )
    y = np.concatenate([x, g]) + offsets
    y[draw(st.one_of(few(D, 3), masks(D)))] = np.nan  # a few missing, or any pattern
    return x, P, settings, y, ~draw(few(D, 2))  # a few rows excluded by recovery


def compare_innovations(label, ref_ukf, inn, x_prior, P_prior, x, P, nis, work):
    """The posterior, ν, S, NIS and per-block NIS/dof of one correction."""
    sd = np.sqrt(np.diag(P_prior))
    check_scaled(f"{label} (x)", ref_ukf.x, x, sd, CORRECT_TOL)
    check_scaled(f"{label} (P)", ref_ukf.P, P, sd_outer(ref_ukf.P), CORRECT_TOL)
    check_equal(f"{label} (block dof)", inn.block_dof, work.block_dof)
    if inn.dof:
        s_rr = np.full(D, np.nan)
        s_rr[inn.used] = np.sqrt(np.diag(inn.S))
        check_scaled(f"{label} (ν)", inn.nu, work.nu, np.where(np.isnan(s_rr), 1.0, s_rr),
                     CORRECT_TOL)  # fmt: skip
        check_scaled(f"{label} (S)", inn.S, work.S[: inn.dof, : inn.dof], sd_outer(inn.S),
                     CORRECT_TOL)  # fmt: skip
    else:
        assert np.all(np.isnan(work.nu))
    check(f"{label} (NIS)", inn.nis, nis, CORRECT_TOL)
    check(f"{label} (block NIS)", inn.block_nis, work.block_nis, CORRECT_TOL)


@pytest.mark.parametrize("camera_kind", CAMERAS)
@examples(40)
@given(data=st.data())
def test_update(camera_kind, data):
    """UKF.update ↔ ukf_correct_into on the reference's own sigma points and measurement
    sigma points h(X_i): the posterior x and P, ν (NaN on unused rows), S, the NIS and the
    per-block NIS and dof; rows used iff finite, not masked and (camera) with a model."""
    x_prior, P_prior, settings, y, mask = data.draw(corrections(camera_kind))
    ref_ukf, model, work, _ = filters(camera_kind, settings, x_prior, P_prior)
    X = ref_ukf.sigma_points(x_prior, P_prior)
    Z = ref_ukf.measure(X)
    inn = ref_ukf.update(y, mask)
    work.X[...], work.Z[...] = X, Z
    work.used[...] = mask & ((np.arange(D) < 2 * N) | (camera_kind != "none"))
    x, P = x_prior.copy(), P_prior.copy()
    nis = fk.ukf_correct_into(model, work, x, P, y)
    compare_innovations(f"UKF.update ↔ ukf_correct_into [{camera_kind}]", ref_ukf, inn, x_prior,
                        P_prior, x, P, nis, work)  # fmt: skip


def controller_state(x, P, u):
    z = np.zeros(N)
    return ControllerState(np.zeros(NX), z, z.copy(), z.copy(), np.ones(D), np.zeros((2, N)),
                           np.array(u, dtype=float), x.copy(), P.copy())  # fmt: skip


#: |q| of the end-to-end correction: its sigma points (spread ≤ √7 · 0.1 rad) stay inside
#: the GP table's box (±1.87 rad), where the table is the same arithmetic in both paths.
#: Outside it the exact GP is evaluated at each sigma point, with the GP sums' rounding
#: (~1e-11, test_camera) divided by the sigma points' spread (~1e-4) in P_xz: ~4e-10 of P's
#: spread measured, a rounding effect, not the equations (test_update compares the
#: correction itself on identical measurement sigma points)
INSIDE_TABLE = 1.5


@pytest.mark.parametrize("camera_kind", CAMERAS)
@examples(30)
@given(data=st.data())
def test_correct_step(camera_kind, data):
    """UKF.update (sigma points, h, correction) ↔ ukf_correct_step as the loop runs it (its
    own sigma points, the camera at each through the observation model, the recovery's
    exclusions), its corrected belief in ctrl.mu, (NIS, dof)."""
    x_prior, P_prior, settings, y, mask = data.draw(corrections(camera_kind, INSIDE_TABLE))
    ref_ukf, model, work, observer = filters(camera_kind, settings, x_prior, P_prior)
    inn = ref_ukf.update(y, mask)
    ctrl = controller_state(x_prior, P_prior, np.zeros(N))
    g, J = np.empty(M), np.empty((M, N))
    nis, dof = fk.ukf_correct_step(model, observer, ctrl, ~mask, y, work, g, J)
    check_equal(f"UKF.update ↔ ukf_correct_step [{camera_kind}] (dof)", inn.dof, dof)
    compare_innovations(f"UKF.update ↔ ukf_correct_step [{camera_kind}]", ref_ukf, inn, x_prior,
                        P_prior, ctrl.ukf_x, ctrl.ukf_P, nis, work)  # fmt: skip
    check(f"UKF.update ↔ ukf_correct_step [{camera_kind}] (μ)", ctrl.ukf_x, ctrl.mu, 0.0)


@examples(40)
@given(x=states(), P=spd_matrices(NX), settings=SETTINGS, u=torques(N))
def test_predict(x, P, settings, u):
    """UKF.predict ↔ ukf_predict_into: the sigma points through one Euler step of the arm
    under the applied torque, their mean and covariance plus Q."""
    ref_ukf, model, work, observer = filters("none", settings, x, P)
    ref_ukf.predict(u)
    ctrl = controller_state(x, P, u)
    fk.ukf_predict_into(model, observer, DT, ctrl, work)
    sd = np.sqrt(np.diag(ref_ukf.P))
    check_scaled("UKF.predict ↔ ukf_predict_into (x)", ref_ukf.x, ctrl.ukf_x, sd, UT_TOL)
    check_scaled("UKF.predict ↔ ukf_predict_into (P)", ref_ukf.P, ctrl.ukf_P, sd_outer(ref_ukf.P),
                 UT_TOL)  # fmt: skip
