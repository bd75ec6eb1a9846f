"""Free energies of the u-AIC (paper Eq. 11) and the AIC (Eq. 6) and their analytic gradients.

Every analytic gradient in :mod:`ftaic.inference.free_energy` is compared with central finite
differences of the corresponding free energy, where all prediction errors are recomputed from
the beliefs (so the test also checks the signs and the chain rule through g_v and f*). The exact
distorted camera stands in for the GP: it has the same ``mean``/``mean_and_jacobian`` interface.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from ftaic.inference.free_energy import (
    action_gradient_aic,
    free_energy_aic,
    free_energy_uaic,
    grad_free_energy_aic,
    grad_free_energy_uaic_mu_u,
    grad_free_energy_uaic_mu_x,
    log_det_term,
    model_prediction_errors_aic,
    predict_state_constant_velocity,
    quadratic_term,
    sensory_prediction_error,
)
from ftaic.robots import Planar2DOF
from ftaic.sensors import DistortedCamera

ROBOT = Planar2DOF()
CAMERA = DistortedCamera(ROBOT)
N, M = 2, 2
FD_STEP = 1e-6
RTOL = 1e-6
# measured max relative errors, reported by test_report_measured_gradient_errors
MEASURED: dict[str, float] = {}

PROPERTY = settings(max_examples=150, deadline=None, derandomize=True, database=None)


def vec(size: int, low: float, high: float):
    return hnp.arrays(np.float64, (size,), elements=st.floats(low, high, allow_nan=False))


def mat(low: float, high: float):
    return hnp.arrays(np.float64, (N, N), elements=st.floats(low, high, allow_nan=False))


def central_difference(fun, x: np.ndarray, h: float = FD_STEP) -> np.ndarray:
    grad = np.empty_like(x)
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h
        grad[i] = (fun(x + e) - fun(x - e)) / (2.0 * h)
    return grad


def check_gradient(name: str, analytic: np.ndarray, fd: np.ndarray, f_value: float) -> None:
    """rtol 1e-6 plus a small atol: 1e-7 of the gradient norm, and the FD round-off of F."""
    scale = max(float(np.linalg.norm(analytic)), 1.0)
    atol = 1e-7 * scale + 1e-9 * (1.0 + abs(f_value))
    np.testing.assert_allclose(analytic, fd, rtol=RTOL, atol=atol, err_msg=name)
    rel = float(np.max(np.abs(analytic - fd)) / scale)
    MEASURED[name] = max(MEASURED.get(name, 0.0), rel)


# --------------------------------------------------------------------------------------------
# u-AIC, Eq. (11), gradients Eq. (15)-(16)
# --------------------------------------------------------------------------------------------
class LinearFStar:
    """f*(μ_x) = Kp (μ_d − μ_q) − Kd μ_q̇ + c, so ∂f*/∂μ_x = [−Kp, −Kd]."""

    def __init__(self, kp: np.ndarray, kd: np.ndarray, c: np.ndarray, mu_d: np.ndarray):
        self.kp, self.kd, self.c, self.mu_d = kp, kd, c, mu_d

    def __call__(self, mu_x: np.ndarray) -> np.ndarray:
        return self.kp @ (self.mu_d - mu_x[:N]) - self.kd @ mu_x[N:] + self.c

    @property
    def jacobian(self) -> np.ndarray:
        return np.hstack([-self.kp, -self.kd])


def uaic_problem(draw):
    mu_x = draw(vec(2 * N, -1.5, 1.5))
    mu_u = draw(vec(N, -3.0, 3.0))
    y_q = mu_x[:N] + draw(vec(N, -0.5, 0.5))
    y_dq = mu_x[N:] + draw(vec(N, -0.5, 0.5))
    y_v = CAMERA.mean(mu_x[:N]) + draw(vec(M, -0.3, 0.3))
    x_hat = mu_x + draw(vec(2 * N, -0.5, 0.5))
    prec = {
        "yq": draw(vec(N, 0.05, 5.0)),
        "ydq": draw(vec(N, 0.05, 5.0)),
        "yv": draw(vec(M, 0.05, 5.0)),
        "x": draw(vec(2 * N, 0.05, 5.0)),
        "u": draw(vec(N, 0.05, 2.0)),
    }
    fstar = LinearFStar(
        draw(mat(-3.0, 3.0)), draw(mat(-3.0, 3.0)), draw(vec(N, -1.0, 1.0)), draw(vec(N, -1, 1))
    )
    return mu_x, mu_u, (y_q, y_dq, y_v), x_hat, prec, fstar


uaic_problems = st.composite(uaic_problem)


def uaic_errors(mu_x, mu_u, readings, x_hat, fstar):
    y_q, y_dq, y_v = readings
    return (
        y_q - mu_x[:N],
        y_dq - mu_x[N:],
        y_v - CAMERA.mean(mu_x[:N]),
        mu_x - x_hat,
        mu_u - fstar(mu_x),
    )


def uaic_F(mu_x, mu_u, readings, x_hat, prec, fstar, prec_u=None) -> float:
    p_u = prec["u"] if prec_u is None else prec_u
    terms = free_energy_uaic(
        *uaic_errors(mu_x, mu_u, readings, x_hat, fstar),
        prec["yq"],
        prec["ydq"],
        prec["yv"],
        prec["x"],
        p_u,
    )
    return float(terms.total)


@PROPERTY
@given(uaic_problems())
def test_uaic_gradient_mu_x_with_coupling_matches_finite_differences(problem):
    mu_x, mu_u, readings, x_hat, prec, fstar = problem
    e_q, e_dq, e_v, e_x, e_u = uaic_errors(mu_x, mu_u, readings, x_hat, fstar)
    _, jac_v = CAMERA.mean_and_jacobian(mu_x[:N])
    analytic = grad_free_energy_uaic_mu_x(
        e_q,
        e_dq,
        e_v,
        jac_v,
        e_x,
        prec["yq"],
        prec["ydq"],
        prec["yv"],
        prec["x"],
        eps_u=e_u,
        dfstar_dmu_x=fstar.jacobian,
        prec_u=prec["u"],
    )
    fd = central_difference(lambda m: uaic_F(m, mu_u, readings, x_hat, prec, fstar), mu_x)
    check_gradient(
        "uaic dF/dmu_x (with coupling)",
        analytic,
        fd,
        uaic_F(mu_x, mu_u, readings, x_hat, prec, fstar),
    )


@PROPERTY
@given(uaic_problems())
def test_uaic_gradient_mu_x_without_coupling_matches_finite_differences(problem):
    """With P_u = 0 the action term drops out of F, and the controller's gradient (no ε_u
    argument) is the exact gradient."""
    mu_x, mu_u, readings, x_hat, prec, fstar = problem
    zero_u = np.zeros(N)
    e_q, e_dq, e_v, e_x, _ = uaic_errors(mu_x, mu_u, readings, x_hat, fstar)
    _, jac_v = CAMERA.mean_and_jacobian(mu_x[:N])
    analytic = grad_free_energy_uaic_mu_x(
        e_q, e_dq, e_v, jac_v, e_x, prec["yq"], prec["ydq"], prec["yv"], prec["x"]
    )
    F = lambda m: uaic_F(m, mu_u, readings, x_hat, prec, fstar, prec_u=zero_u)  # noqa: E731
    fd = central_difference(F, mu_x)
    check_gradient("uaic dF/dmu_x (P_u = 0)", analytic, fd, F(mu_x))
    # with μ_u = f* (ε_u = 0, the controller's kappa_u = inf case) the coupling term vanishes
    coupled = grad_free_energy_uaic_mu_x(
        e_q,
        e_dq,
        e_v,
        jac_v,
        e_x,
        prec["yq"],
        prec["ydq"],
        prec["yv"],
        prec["x"],
        eps_u=np.zeros(N),
        dfstar_dmu_x=fstar.jacobian,
        prec_u=prec["u"],
    )
    np.testing.assert_allclose(coupled, analytic, rtol=0, atol=1e-15)


@PROPERTY
@given(uaic_problems())
def test_uaic_gradient_mu_u_matches_finite_differences(problem):
    mu_x, mu_u, readings, x_hat, prec, fstar = problem
    e_u = mu_u - fstar(mu_x)
    analytic = grad_free_energy_uaic_mu_u(e_u, prec["u"])
    F = lambda u: uaic_F(mu_x, u, readings, x_hat, prec, fstar)  # noqa: E731
    fd = central_difference(F, mu_u)
    check_gradient("uaic dF/dmu_u", analytic, fd, F(mu_u))
    # the minimiser of F in μ_u is f* (paper: "setting this to zero ... equal to f*")
    np.testing.assert_allclose(grad_free_energy_uaic_mu_u(np.zeros(N), prec["u"]), 0.0)


def test_uaic_free_energy_term_by_term():
    """Eq. (11) written out by hand, including −½ ln|P_u P_yq P_yq̇ P_yv P_x|."""
    rng = np.random.default_rng(11)
    eps = [rng.normal(size=s) for s in (N, N, M, 2 * N, N)]
    prec = [rng.uniform(0.2, 3.0, size=s) for s in (N, N, M, 2 * N, N)]
    terms = free_energy_uaic(*eps, *prec)
    expected_quad = [0.5 * float(e @ np.diag(p) @ e) for e, p in zip(eps, prec, strict=True)]
    got = [terms.yq, terms.ydq, terms.yv, terms.prior, terms.action]
    np.testing.assert_allclose(got, expected_quad, rtol=1e-14)
    log_det = -0.5 * np.log(np.prod([np.prod(p) for p in prec]))
    np.testing.assert_allclose(terms.log_det, log_det, rtol=1e-13)
    np.testing.assert_allclose(terms.total, sum(expected_quad) + log_det, rtol=1e-13)


def test_log_det_drops_missing_and_zero_precision_channels():
    prec = np.array([2.0, 0.0, 3.0])
    present = np.array([True, True, False])
    assert log_det_term(prec) == pytest.approx(-0.5 * np.log(6.0), rel=1e-15)
    assert log_det_term(prec, present) == pytest.approx(-0.5 * np.log(2.0), rel=1e-15)
    assert np.isfinite(log_det_term(np.zeros(3)))
    assert log_det_term(np.zeros(3)) == 0.0


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_sensory_prediction_error_drops_missing_channels(bad):
    y = np.array([1.0, bad, 3.0])
    eps, present = sensory_prediction_error(y, np.array([0.5, 0.5, 0.5]))
    np.testing.assert_array_equal(present, [True, False, True])
    np.testing.assert_array_equal(eps, [0.5, 0.0, 2.5])
    assert quadratic_term(eps, np.ones(3)) == pytest.approx(0.5 * (0.25 + 6.25), rel=1e-15)


def test_constant_velocity_prediction_is_eq_12():
    dt = 1e-3
    mu_x = np.array([[0.1, -0.2, 3.0, -4.0], [1.0, 2.0, 0.0, 0.5]])
    a = np.block([[np.eye(N), dt * np.eye(N)], [np.zeros((N, N)), np.eye(N)]])
    np.testing.assert_allclose(
        predict_state_constant_velocity(mu_x, dt), mu_x @ a.T, rtol=0, atol=1e-15
    )


# --------------------------------------------------------------------------------------------
# standard AIC, Eq. (6), gradient of Eq. (7), action gradient of Eq. (8)
# --------------------------------------------------------------------------------------------
@st.composite
def aic_problems(draw):
    mu, mu_p, mu_pp = (draw(vec(N, -1.5, 1.5)) for _ in range(3))
    mu_d = draw(vec(N, -1.0, 1.0))
    y_q = mu + draw(vec(N, -0.5, 0.5))
    y_dq = mu_p + draw(vec(N, -0.5, 0.5))
    y_v = CAMERA.mean(mu) + draw(vec(M, -0.3, 0.3))
    prec = {
        "yq": draw(vec(N, 0.05, 5.0)),
        "ydq": draw(vec(N, 0.05, 5.0)),
        "yv": draw(vec(M, 0.05, 5.0)),
        "mu": draw(vec(N, 0.05, 5.0)),
        "mu_p": draw(vec(N, 0.05, 5.0)),
    }
    return np.concatenate([mu, mu_p, mu_pp]), mu_d, (y_q, y_dq, y_v), prec


def aic_errors(mu_tilde, mu_d, readings):
    mu, mu_p, mu_pp = mu_tilde[:N], mu_tilde[N : 2 * N], mu_tilde[2 * N :]
    y_q, y_dq, y_v = readings
    return (y_q - mu, y_dq - mu_p, y_v - CAMERA.mean(mu), mu_p + mu - mu_d, mu_pp + mu_p)


def aic_F(mu_tilde, mu_d, readings, prec) -> float:
    terms = free_energy_aic(
        *aic_errors(mu_tilde, mu_d, readings),
        prec["yq"],
        prec["ydq"],
        prec["yv"],
        prec["mu"],
        prec["mu_p"],
    )
    return float(terms.total)


@PROPERTY
@given(aic_problems())
def test_aic_gradient_matches_finite_differences(problem):
    mu_tilde, mu_d, readings, prec = problem
    e_q, e_dq, e_v, e_mu, e_mu_p = aic_errors(mu_tilde, mu_d, readings)
    # the library's model prediction errors are the paper's ε_μ = μ′ + μ − μ_d, ε_μ′ = μ″ + μ′
    lib_mu, lib_mu_p = model_prediction_errors_aic(
        mu_tilde[:N], mu_tilde[N : 2 * N], mu_tilde[2 * N :], mu_d
    )
    np.testing.assert_array_equal(lib_mu, e_mu)
    np.testing.assert_array_equal(lib_mu_p, e_mu_p)
    _, jac_v = CAMERA.mean_and_jacobian(mu_tilde[:N])
    analytic = np.concatenate(
        grad_free_energy_aic(
            e_q,
            e_dq,
            e_v,
            jac_v,
            e_mu,
            e_mu_p,
            prec["yq"],
            prec["ydq"],
            prec["yv"],
            prec["mu"],
            prec["mu_p"],
        )
    )
    F = lambda m: aic_F(m, mu_d, readings, prec)  # noqa: E731
    fd = central_difference(F, mu_tilde)
    f0 = F(mu_tilde)
    for name, block in (
        ("mu", slice(0, N)),
        ("mu'", slice(N, 2 * N)),
        ("mu''", slice(2 * N, None)),
    ):
        check_gradient(f"aic dF/d{name}", analytic[block], fd[block], f0)


@PROPERTY
@given(aic_problems())
def test_aic_action_gradient_is_chain_rule_with_linear_dy_du(problem):
    """Eq. (8): ∂F/∂u = Σ_s (∂F/∂y_s)(∂y_s/∂u) with ∂y_q/∂u ≈ ∂y_q̇/∂u ≈ I, ∂y_v/∂u ≈ J_v;
    ∂F/∂y_s is taken by finite differences of F in the readings."""
    mu_tilde, mu_d, readings, prec = problem
    y_q, y_dq, y_v = readings
    f0 = aic_F(mu_tilde, mu_d, readings, prec)
    dF_dyq = central_difference(lambda y: aic_F(mu_tilde, mu_d, (y, y_dq, y_v), prec), y_q)
    dF_dydq = central_difference(lambda y: aic_F(mu_tilde, mu_d, (y_q, y, y_v), prec), y_dq)
    dF_dyv = central_difference(lambda y: aic_F(mu_tilde, mu_d, (y_q, y_dq, y), prec), y_v)
    _, jac_v = CAMERA.mean_and_jacobian(mu_tilde[:N])
    expected = dF_dyq + dF_dydq + jac_v.T @ dF_dyv
    e_q, e_dq, e_v, _, _ = aic_errors(mu_tilde, mu_d, readings)
    analytic = action_gradient_aic(e_q, e_dq, e_v, jac_v, prec["yq"], prec["ydq"], prec["yv"])
    check_gradient("aic dF/du (chain rule)", analytic, expected, f0)
    # without the camera, only the proprioceptive terms remain
    no_cam = action_gradient_aic(e_q, e_dq, e_v, None, prec["yq"], prec["ydq"], prec["yv"])
    check_gradient("aic dF/du (no camera)", no_cam, dF_dyq + dF_dydq, f0)


def test_aic_free_energy_term_by_term():
    rng = np.random.default_rng(12)
    eps = [rng.normal(size=s) for s in (N, N, M, N, N)]
    prec = [rng.uniform(0.2, 3.0, size=s) for s in (N, N, M, N, N)]
    present = (np.array([True, False]), np.array([True, True]), np.array([False, False]))
    eps[0][1] = 0.0  # a missing channel has its error zeroed (sensory_prediction_error)
    eps[2][:] = 0.0
    terms = free_energy_aic(*eps, *prec, present)
    quad = sum(0.5 * float(np.sum(p * e * e)) for e, p in zip(eps, prec, strict=True))
    used = [prec[0][:1], prec[1], prec[3], prec[4]]  # the camera is missing entirely
    log_det = -0.5 * sum(float(np.sum(np.log(p))) for p in used)
    np.testing.assert_allclose(terms.total, quad + log_det, rtol=1e-13)
    assert terms.action == 0.0


@pytest.mark.parametrize("batch", [(), (3,)])
def test_gradients_broadcast_over_batches(batch):
    """The gradient functions accept a leading trial axis and act row by row."""
    rng = np.random.default_rng(13)
    B = batch[0] if batch else 1
    e = [rng.normal(size=(B, s)) for s in (N, N, M, 2 * N)]
    jac = rng.normal(size=(B, M, N))
    p = [rng.uniform(0.5, 2.0, size=(B, s)) for s in (N, N, M, 2 * N)]
    eu, dfs, pu = rng.normal(size=(B, N)), rng.normal(size=(B, N, 2 * N)), rng.uniform(1, 2, (B, N))
    full = grad_free_energy_uaic_mu_x(e[0], e[1], e[2], jac, e[3], *p, eu, dfs, pu)
    for b in range(B):
        row = grad_free_energy_uaic_mu_x(
            e[0][b], e[1][b], e[2][b], jac[b], e[3][b], *(x[b] for x in p), eu[b], dfs[b], pu[b]
        )
        expected_q = -p[0][b] * e[0][b] - jac[b].T @ (p[2][b] * e[2][b])
        expected = np.concatenate([expected_q, -p[1][b] * e[1][b]]) + p[3][b] * e[3][b]
        expected = expected - dfs[b].T @ (pu[b] * eu[b])
        np.testing.assert_allclose(full[b], row, rtol=1e-15, atol=1e-15)
        np.testing.assert_allclose(row, expected, rtol=1e-13, atol=1e-13)


def test_report_measured_gradient_errors(capsys):
    """Prints the largest relative gradient error seen by the property tests (run with -s)."""
    if not MEASURED:
        pytest.skip("run together with the property tests")
    with capsys.disabled():
        for name, value in sorted(MEASURED.items()):
            print(f"\n  max rel. error {name}: {value:.2e}", end="")
    assert all(v < RTOL for v in MEASURED.values())
