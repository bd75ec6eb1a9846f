"""One step of the u-AIC (paper §III, docs/conventions.md#u-aic) and of the standard AIC
(paper §II-A, docs/conventions.md#standard-aic).

The expected values are written out by hand from the paper's equations (never by calling the
library's own helpers): Eq. (12) prediction, Eq. (15) belief descent, Eq. (16) action, the action
prior p(u) of Eq. (17), the AIC's Eq. (7)-(8) with the shift operator D. Also: missing channels
(NaN/±Inf), batching, precision changes between steps, the dynamics-aware prediction and the
step-stability number. The exact distorted camera stands in for the GP camera model.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ftaic.inference import (
    AIC,
    UAIC,
    ActionPrior,
    AICSettings,
    AICState,
    PIDGains,
    SensoryPrecision,
    UAICSettings,
    UAICState,
)
from ftaic.inference.pid import integral_update
from ftaic.robots import Planar2DOF
from ftaic.robots.integrators import euler_step
from ftaic.sensors import DistortedCamera, Reading

ROBOT = Planar2DOF()
CAMERA = DistortedCamera(ROBOT)
N, M, DT = 2, 2, 1e-3
KP = np.array([[250.0, 10.0], [-5.0, 200.0]])
KD = np.array([[100.0, 0.0], [20.0, 0.0]])  # the authors' (non-diagonal) Kd
KI = np.array([[50.0, 0.0], [3.0, 40.0]])
I_MAX = np.array([1.0, 0.1])
TIGHT = {"rtol": 1e-13, "atol": 1e-12}


def gains(i_clamp: str = "symmetric") -> PIDGains:
    return PIDGains(kp=KP, kd=KD, ki=KI, i_max=I_MAX, i_clamp=i_clamp)


def make_uaic(camera=CAMERA, robot=None, **kw) -> UAIC:
    pid = kw.pop("pid", gains())
    return UAIC(UAICSettings(n=N, camera_dim=M, dt=DT, pid=pid, **kw), camera, robot)


def make_aic(camera=CAMERA, **kw) -> AIC:
    return AIC(AICSettings(n=N, camera_dim=M, dt=DT, **kw), camera)


def stacked_precision(yq, ydq, yv) -> SensoryPrecision:
    """The SensoryPrecision of the diagonals P_yq, P_yq̇, P_yv (stacked, ..., 2N + M)."""
    return SensoryPrecision(np.concatenate([yq, ydq, yv], axis=-1), N)


def random_precision(rng, batch=()) -> SensoryPrecision:
    return stacked_precision(
        yq=rng.uniform(0.3, 2.0, batch + (N,)),
        ydq=rng.uniform(0.3, 2.0, batch + (N,)),
        yv=rng.uniform(0.1, 0.5, batch + (M,)),
    )


def random_uaic_state(rng, precision, batch=(), delay: int = 1) -> UAICState:
    q = rng.uniform(-1.2, 1.2, batch + (N,))
    dq = rng.uniform(-1.0, 1.0, batch + (N,))
    return UAICState(
        mu_x=np.concatenate([q, dq], axis=-1),
        mu_u=rng.uniform(-20.0, 20.0, batch + (N,)),
        iota=rng.uniform(-0.05, 0.05, batch + (N,)),
        u_hist=rng.uniform(-20.0, 20.0, batch + (delay + 1, N)),
        precision=precision,
    )


def random_aic_state(rng, precision, batch=()) -> AICState:
    return AICState(
        mu=rng.uniform(-1.2, 1.2, batch + (N,)),
        mu_p=rng.uniform(-1.0, 1.0, batch + (N,)),
        mu_pp=rng.uniform(-1.0, 1.0, batch + (N,)),
        u=rng.uniform(-20.0, 20.0, batch + (N,)),
        precision=precision,
    )


def reading_near(rng, q, dq, batch=(), t: float = 0.0) -> Reading:
    """Readings scattered around (q, q̇) and the camera image of q."""
    return Reading(
        t,
        q + rng.normal(0.0, 0.05, batch + (N,)),
        dq + rng.normal(0.0, 0.05, batch + (N,)),
        CAMERA.mean(q) + rng.normal(0.0, 0.02, batch + (M,)),
    )


def hand_pid(mu_x, iota, goal, i_clamp="symmetric"):
    """ι ← clip(ι + Δt (μ_d − μ_q)) first, then f* = Kp e + Kd (0 − μ_q̇) + Ki ι."""
    e = goal - mu_x[:N]
    iota_new = iota + DT * e
    iota_new = np.minimum(iota_new, I_MAX)
    if i_clamp == "symmetric":
        iota_new = np.maximum(iota_new, -I_MAX)
    return KP @ e + KD @ (-mu_x[N:]) + KI @ iota_new, iota_new


def hand_uaic_belief_gradient(mu, x_hat, reading, prec, prec_x, camera=CAMERA):
    """∂F/∂μ_x of Eq. (11) without the action coupling, written out (Eq. 15)."""
    q, dq = mu[:N], mu[N:]
    g, jac = camera.mean_and_jacobian(q)
    d_q = -prec.yq * (reading.y_q - q) - jac.T @ (prec.yv * (reading.y_v - g))
    d_q = d_q + prec_x[:N] * (q - x_hat[:N])
    d_dq = -prec.ydq * (reading.y_dq - dq) + prec_x[N:] * (dq - x_hat[N:])
    return np.concatenate([d_q, d_dq])


# --------------------------------------------------------------------------------------------
# 3. step semantics, term by term
# --------------------------------------------------------------------------------------------
def test_uaic_step_from_prediction_is_eq_12_and_15_and_f_star_on_updated_belief():
    rng = np.random.default_rng(1)
    prec = random_precision(rng)
    prec_x = rng.uniform(0.5, 2.0, 2 * N)
    ctrl = make_uaic(prec_x=prec_x, belief_steps=1, belief_start="prediction")
    state = random_uaic_state(rng, prec)
    reading = reading_near(rng, state.mu_x[:N], state.mu_x[N:])
    goal = np.array([-0.2, 0.3])
    new, u, diag = ctrl.step(state, reading, goal)

    q, dq = state.mu_x[:N], state.mu_x[N:]
    x_hat = np.concatenate([q + DT * dq, dq])  # Eq. (12)
    g, jac = CAMERA.mean_and_jacobian(x_hat[:N])
    e_q, e_dq, e_v = reading.y_q - x_hat[:N], reading.y_dq - x_hat[N:], reading.y_v - g
    # at the prediction ε_x = 0: only the sensory terms act
    grad = np.concatenate([-prec.yq * e_q - jac.T @ (prec.yv * e_v), -prec.ydq * e_dq])
    mu_x = x_hat - DT * 200.0 * grad
    np.testing.assert_allclose(new.mu_x, mu_x, **TIGHT)
    # the residual is the innovation at the prediction, before the update
    np.testing.assert_allclose(diag.residual, np.concatenate([e_q, e_dq, e_v]), **TIGHT)

    f_star, iota = hand_pid(mu_x, state.iota, goal)
    np.testing.assert_allclose(new.iota, iota, **TIGHT)
    np.testing.assert_allclose(u, f_star, **TIGHT)
    np.testing.assert_array_equal(new.mu_u, u)
    np.testing.assert_array_equal(new.u_hist[0], u)
    np.testing.assert_array_equal(new.u_hist[1], state.u_hist[0])
    # f* with the old integral, or on the belief before the update, would differ
    stale, _ = hand_pid(mu_x, state.iota - DT * (goal - mu_x[:N]), goal)
    assert np.max(np.abs(stale - u)) > 1e-3
    assert np.max(np.abs(hand_pid(x_hat, state.iota, goal)[0] - u)) > 1e-3

    # F at the updated belief, Eq. (11) by hand (ε_u = 0 since μ_u = f*)
    g_new = CAMERA.mean(mu_x[:N])
    eps = [reading.y_q - mu_x[:N], reading.y_dq - mu_x[N:], reading.y_v - g_new, mu_x - x_hat]
    precs = [prec.yq, prec.ydq, prec.yv, prec_x]
    quad = sum(0.5 * np.sum(p * e**2) for e, p in zip(eps, precs, strict=True))
    log_det = -0.5 * sum(np.sum(np.log(p)) for p in [*precs, np.ones(N)])
    np.testing.assert_allclose(diag.F, quad + log_det, **TIGHT)
    np.testing.assert_allclose(diag.eps_prior, mu_x - x_hat, **TIGHT)
    np.testing.assert_allclose(diag.eps_u, 0.0, atol=1e-12)


def test_uaic_step_from_previous_belief_with_several_gradient_steps():
    rng = np.random.default_rng(2)
    prec = random_precision(rng)
    prec_x = rng.uniform(0.5, 2.0, 2 * N)
    ctrl = make_uaic(prec_x=prec_x, belief_steps=3, belief_start="previous", kappa_mu=150.0)
    state = random_uaic_state(rng, prec)
    reading = reading_near(rng, state.mu_x[:N], state.mu_x[N:])
    goal = np.array([0.4, -0.1])
    new, u, diag = ctrl.step(state, reading, goal)

    x_hat = np.concatenate([state.mu_x[:N] + DT * state.mu_x[N:], state.mu_x[N:]])
    mu = state.mu_x.copy()
    g0 = CAMERA.mean(mu[:N])
    residual = np.concatenate([reading.y_q - mu[:N], reading.y_dq - mu[N:], reading.y_v - g0])
    for _ in range(3):
        mu = mu - DT * 150.0 * hand_uaic_belief_gradient(mu, x_hat, reading, prec, prec_x)
    np.testing.assert_allclose(new.mu_x, mu, **TIGHT)
    np.testing.assert_allclose(diag.residual, residual, **TIGHT)  # at the starting point
    np.testing.assert_allclose(u, hand_pid(mu, state.iota, goal)[0], **TIGHT)


def test_uaic_finite_kappa_u_follows_eq_15_16():
    rng = np.random.default_rng(3)
    prec = random_precision(rng)
    prec_u = np.array([0.7, 1.6])
    ctrl = make_uaic(kappa_u=40.0, prec_u=prec_u)
    state = random_uaic_state(rng, prec)
    reading = reading_near(rng, state.mu_x[:N], state.mu_x[N:])
    goal = np.array([0.1, 0.2])
    new, u, diag = ctrl.step(state, reading, goal)
    f_star, _ = hand_pid(new.mu_x, state.iota, goal)
    expected = state.mu_u - DT * 40.0 * prec_u * (state.mu_u - f_star)
    np.testing.assert_allclose(u, expected, **TIGHT)
    np.testing.assert_allclose(diag.eps_u, expected - f_star, **TIGHT)
    assert np.max(np.abs(u - f_star)) > 1.0  # finite κ_u really lags f*
    # ½ ε_uᵀ P_u ε_u is in F
    np.testing.assert_allclose(
        diag.terms.action, 0.5 * np.sum(prec_u * (expected - f_star) ** 2), **TIGHT
    )


@pytest.mark.parametrize("kind", ["constant", "gravity"])
@pytest.mark.parametrize("kappa_u", [float("inf"), 25.0])
def test_uaic_action_prior_blends_f_star_and_feed_forward(kind, kappa_u):
    rng = np.random.default_rng(4)
    prec = random_precision(rng)
    prec_u, prec_ff = np.array([1.0, 0.5]), np.array([2.0, 0.25])
    u_ff_const = np.array([3.0, -1.0])
    prior = ActionPrior(kind, prec_ff, u_ff_const if kind == "constant" else None)
    ctrl = make_uaic(robot=ROBOT, kappa_u=kappa_u, prec_u=prec_u, action_prior=prior)
    state = random_uaic_state(rng, prec)
    reading = reading_near(rng, state.mu_x[:N], state.mu_x[N:])
    goal = np.array([-0.3, 0.6])
    new, u, _ = ctrl.step(state, reading, goal)
    f_star, _ = hand_pid(new.mu_x, state.iota, goal)
    if kind == "constant":
        u_ff = u_ff_const
    else:  # G(μ_d) of docs/conventions.md#the-planar-arm
        p = ROBOT.params
        c1, c12 = np.cos(goal[0]), np.cos(goal[0] + goal[1])
        u_ff = p.g * np.array(
            [p.m1 * p.Lg1 * c1 + p.m2 * (p.Lg2 * c12 + p.L1 * c1), p.m2 * p.Lg2 * c12]
        )
    if np.isinf(kappa_u):
        expected = (prec_u * f_star + prec_ff * u_ff) / (prec_u + prec_ff)
    else:
        grad = prec_u * (state.mu_u - f_star) + prec_ff * (state.mu_u - u_ff)
        expected = state.mu_u - DT * kappa_u * grad
    np.testing.assert_allclose(u, expected, **TIGHT)


@pytest.mark.parametrize("i_clamp", ["symmetric", "upper"])
def test_integral_clamp_symmetric_or_one_sided(i_clamp):
    g = gains(i_clamp)
    iota = np.array([-0.99, 0.0995])
    error = np.array([-50.0, 100.0])  # pushes joint 1 below −ι_max and joint 2 above ι_max
    got = integral_update(iota, error, DT, g)
    low = -1.0 if i_clamp == "symmetric" else -0.99 - 0.05
    np.testing.assert_allclose(got, [low, 0.1], rtol=0, atol=1e-15)
    # inside the band nothing is clipped
    np.testing.assert_allclose(
        integral_update(np.zeros(2), np.array([-1.0, 1.0]), DT, g), [-DT, DT], rtol=0, atol=0
    )
    # and the same through a controller step, with the belief far from the goal
    ctrl = make_uaic(pid=g)
    prec = SensoryPrecision.uniform(N, M, 1.0, 1.0, 0.2)
    rng = np.random.default_rng(5)
    state = replace(random_uaic_state(rng, prec), iota=iota)
    reading = reading_near(rng, state.mu_x[:N], state.mu_x[N:])
    goal = state.mu_x[:N] + np.array([-60.0, 120.0])
    new, u, _ = ctrl.step(state, reading, goal)
    f_star, iota_hand = hand_pid(new.mu_x, iota, goal, i_clamp)
    np.testing.assert_allclose(new.iota, iota_hand, **TIGHT)
    np.testing.assert_allclose(u, f_star, **TIGHT)
    assert new.iota[1] == 0.1
    assert (new.iota[0] == -1.0) == (i_clamp == "symmetric")


def test_aic_step_is_eq_7_and_8_with_pre_update_errors():
    rng = np.random.default_rng(6)
    prec = random_precision(rng)
    prec_mu, prec_mu_p = np.array([0.8, 1.3]), np.array([1.7, 0.6])
    ctrl = make_aic(prec_mu=prec_mu, prec_mu_p=prec_mu_p, kappa_mu=180.0, kappa_a=450.0)
    state = random_aic_state(rng, prec)
    reading = reading_near(rng, state.mu, state.mu_p)
    goal = np.array([-0.2, 0.3])
    new, u, diag = ctrl.step(state, reading, goal)

    mu, mu_p, mu_pp = state.mu, state.mu_p, state.mu_pp
    g, jac = CAMERA.mean_and_jacobian(mu)
    e_q, e_dq, e_v = reading.y_q - mu, reading.y_dq - mu_p, reading.y_v - g
    e_mu, e_mu_p = mu_p + mu - goal, mu_pp + mu_p  # τ = 1
    dF = np.concatenate(
        [
            -prec.yq * e_q - jac.T @ (prec.yv * e_v) + prec_mu * e_mu,
            -prec.ydq * e_dq + prec_mu * e_mu + prec_mu_p * e_mu_p,
            prec_mu_p * e_mu_p,
        ]
    )
    D = np.eye(3 * N, k=N)  # shift operator: D μ̃ = [μ′, μ″, 0]
    mu_tilde = np.concatenate([mu, mu_p, mu_pp])
    expected = mu_tilde + DT * (D @ mu_tilde - 180.0 * dF)
    np.testing.assert_allclose(np.concatenate([new.mu, new.mu_p, new.mu_pp]), expected, **TIGHT)
    du = prec.ydq * e_dq + prec.yq * e_q + jac.T @ (prec.yv * e_v)
    np.testing.assert_allclose(u, state.u - DT * 450.0 * du, **TIGHT)
    np.testing.assert_array_equal(new.u, u)
    np.testing.assert_allclose(diag.residual, np.concatenate([e_q, e_dq, e_v]), **TIGHT)
    np.testing.assert_allclose(new.mu_x, expected[: 2 * N], **TIGHT)
    # action from the updated belief's errors would differ
    g_new = CAMERA.mean(new.mu)
    du_post = (
        prec.ydq * (reading.y_dq - new.mu_p)
        + prec.yq * (reading.y_q - new.mu)
        + CAMERA.mean_and_jacobian(new.mu)[1].T @ (prec.yv * (reading.y_v - g_new))
    )
    assert np.max(np.abs(du_post - du)) > 1e-3


def test_aic_without_camera_ignores_y_v():
    rng = np.random.default_rng(7)
    prec = random_precision(rng)
    ctrl = make_aic(camera=None)
    state = random_aic_state(rng, prec)
    reading = reading_near(rng, state.mu, state.mu_p)
    goal = np.array([0.5, 0.5])
    new, u, diag = ctrl.step(state, reading, goal)
    e_q, e_dq = reading.y_q - state.mu, reading.y_dq - state.mu_p
    np.testing.assert_allclose(u, state.u - DT * 500.0 * (prec.ydq * e_dq + prec.yq * e_q), **TIGHT)
    other = replace(reading, y_v=reading.y_v + 1.0)
    new2, u2, diag2 = ctrl.step(state, other, goal)
    np.testing.assert_array_equal(u2, u)
    np.testing.assert_array_equal(new2.mu, new.mu)
    assert np.all(np.isnan(diag.residual[2 * N :]))


# --------------------------------------------------------------------------------------------
# 2. missing channels (NaN, ±Inf)
# --------------------------------------------------------------------------------------------
CHANNEL_STATUS = st.lists(
    st.sampled_from(["ok", "nan", "inf", "-inf"]), min_size=2 * N + M, max_size=2 * N + M
)
BAD = {"nan": np.nan, "inf": np.inf, "-inf": -np.inf}


def spoil(reading: Reading, status) -> tuple[Reading, np.ndarray]:
    y = reading.stacked().copy()
    missing = np.array([s != "ok" for s in status])
    for i, s in enumerate(status):
        if s != "ok":
            y[i] = BAD[s]
    return Reading(reading.t, y[:N], y[N : 2 * N], y[2 * N :]), missing


def zero_missing(prec: SensoryPrecision, missing: np.ndarray) -> SensoryPrecision:
    keep = ~missing
    return stacked_precision(
        prec.yq * keep[:N], prec.ydq * keep[N : 2 * N], prec.yv * keep[2 * N :]
    )


def strict_step(ctrl, state, reading, goal):
    """A step in which any floating-point warning (invalid, overflow, ...) is an error."""
    with warnings.catch_warnings(), np.errstate(all="raise"):
        warnings.simplefilter("error")
        return ctrl.step(state, reading, goal)


UAIC_VARIANTS = [
    {},
    {"kappa_u": 30.0},
    {"belief_start": "previous", "belief_steps": 2},
    {"prediction": "dynamics"},
]


@settings(max_examples=40, deadline=None, derandomize=True, database=None)
@given(status=CHANNEL_STATUS, seed=st.integers(0, 2**32 - 1))
@pytest.mark.parametrize("variant", UAIC_VARIANTS)
def test_uaic_missing_channels_are_dropped(variant, status, seed):
    rng = np.random.default_rng(seed)
    ctrl = make_uaic(robot=ROBOT, **variant)
    prec = SensoryPrecision.uniform(N, M, 1.0, 1.0, 0.2)
    state = random_uaic_state(rng, prec)
    clean = reading_near(rng, state.mu_x[:N], state.mu_x[N:])
    bad, missing = spoil(clean, status)
    goal = rng.uniform(-1.0, 1.0, N)
    new, u, diag = strict_step(ctrl, state, bad, goal)
    for arr in (new.mu_x, new.mu_u, new.iota, u, diag.F):
        assert np.all(np.isfinite(arr))
    np.testing.assert_array_equal(np.isnan(diag.residual), missing)
    # the same step with the missing channels' precision set to 0 and any finite reading
    ref_state = replace(state, precision=zero_missing(prec, missing))
    ref, u_ref, diag_ref = strict_step(ctrl, ref_state, clean, goal)
    np.testing.assert_array_equal(new.mu_x, ref.mu_x)
    np.testing.assert_array_equal(u, u_ref)
    np.testing.assert_array_equal(new.iota, ref.iota)
    np.testing.assert_allclose(diag.F, diag_ref.F, rtol=1e-15, atol=1e-15)
    np.testing.assert_array_equal(diag.residual[~missing], diag_ref.residual[~missing])
    # a few more steps keep everything finite
    for _ in range(3):
        new, u, diag = strict_step(ctrl, new, bad, goal)
    assert np.all(np.isfinite(new.mu_x)) and np.all(np.isfinite(u))


@settings(max_examples=60, deadline=None, derandomize=True, database=None)
@given(status=CHANNEL_STATUS, seed=st.integers(0, 2**32 - 1))
def test_aic_missing_channels_are_dropped(status, seed):
    rng = np.random.default_rng(seed)
    ctrl = make_aic()
    prec = SensoryPrecision.uniform(N, M, 1.0, 1.0, 0.2)
    state = random_aic_state(rng, prec)
    clean = reading_near(rng, state.mu, state.mu_p)
    bad, missing = spoil(clean, status)
    goal = rng.uniform(-1.0, 1.0, N)
    new, u, diag = strict_step(ctrl, state, bad, goal)
    for arr in (new.mu, new.mu_p, new.mu_pp, u, diag.F):
        assert np.all(np.isfinite(arr))
    np.testing.assert_array_equal(np.isnan(diag.residual), missing)
    ref, u_ref, diag_ref = strict_step(
        ctrl, replace(state, precision=zero_missing(prec, missing)), clean, goal
    )
    for a, b in ((new.mu, ref.mu), (new.mu_p, ref.mu_p), (new.mu_pp, ref.mu_pp), (u, u_ref)):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(diag.F, diag_ref.F, rtol=1e-15, atol=1e-15)
    for _ in range(3):
        new, u, diag = strict_step(ctrl, new, bad, goal)
    assert np.all(np.isfinite(new.mu_x)) and np.all(np.isfinite(u))


def test_uaic_missing_encoder_equals_zero_precision_on_that_channel():
    """The brief's example: y_q[0] = NaN is the step with P_yq[0] = 0."""
    rng = np.random.default_rng(8)
    ctrl = make_uaic()
    prec = SensoryPrecision.uniform(N, M, 1.0, 1.0, 0.2)
    state = random_uaic_state(rng, prec)
    clean = reading_near(rng, state.mu_x[:N], state.mu_x[N:])
    bad = replace(clean, y_q=np.array([np.nan, clean.y_q[1]]))
    new, u, diag = ctrl.step(state, bad, np.zeros(N))
    ref, u_ref, _ = ctrl.step(
        replace(state, precision=prec.with_channel_zeroed("encoder", 0)), clean, np.zeros(N)
    )
    np.testing.assert_array_equal(new.mu_x, ref.mu_x)
    np.testing.assert_array_equal(u, u_ref)
    assert np.isnan(diag.residual[0]) and np.all(np.isfinite(diag.residual[1:]))
    # and it is not the step that uses the channel
    full, _, _ = ctrl.step(state, clean, np.zeros(N))
    assert np.max(np.abs(full.mu_x - new.mu_x)) > 1e-6


# --------------------------------------------------------------------------------------------
# 4. batches and precision changes
# --------------------------------------------------------------------------------------------
B = 5


def prec_row(p: SensoryPrecision, b: int) -> SensoryPrecision:
    return stacked_precision(p.yq[b], p.ydq[b], p.yv[b])


def reading_row(r: Reading, b: int) -> Reading:
    return Reading(r.t, r.y_q[b], r.y_dq[b], r.y_v[b])


@pytest.mark.parametrize("variant", [*UAIC_VARIANTS, {"action_prior_gravity": True}])
def test_uaic_batched_step_equals_per_sample_steps(variant):
    rng = np.random.default_rng(9)
    variant = dict(variant)
    if variant.pop("action_prior_gravity", False):
        variant["action_prior"] = ActionPrior("gravity", np.array([0.5, 2.0]))
        variant["kappa_u"] = 20.0
    ctrl = make_uaic(robot=ROBOT, **variant)
    prec = random_precision(rng, (B,))
    prec = prec.with_channel_zeroed("camera", None, trials=[2])
    batch = random_uaic_state(rng, prec, (B,))
    goal = rng.uniform(-1.0, 1.0, (B, N))
    singles = [
        UAICState(batch.mu_x[b], batch.mu_u[b], batch.iota[b], batch.u_hist[b], prec_row(prec, b))
        for b in range(B)
    ]
    for k in range(3):
        reading = reading_near(rng, batch.mu_x[:, :N], batch.mu_x[:, N:], (B,), t=k * DT)
        reading.y_v[3] = np.nan  # a missing frame in one row
        batch, u, diag = ctrl.step(batch, reading, goal)
        for b in range(B):
            singles[b], u_b, diag_b = ctrl.step(singles[b], reading_row(reading, b), goal[b])
            np.testing.assert_array_equal(batch.mu_x[b], singles[b].mu_x)
            np.testing.assert_array_equal(batch.mu_u[b], singles[b].mu_u)
            np.testing.assert_array_equal(batch.iota[b], singles[b].iota)
            np.testing.assert_array_equal(batch.u_hist[b], singles[b].u_hist)
            np.testing.assert_array_equal(u[b], u_b)
            np.testing.assert_array_equal(diag.residual[b], diag_b.residual)
            np.testing.assert_array_equal(diag.F[b], diag_b.F)


def test_aic_batched_step_equals_per_sample_steps():
    rng = np.random.default_rng(10)
    ctrl = make_aic()
    prec = random_precision(rng, (B,)).with_channel_zeroed("encoder", 1, trials=[0, 4])
    batch = random_aic_state(rng, prec, (B,))
    goal = rng.uniform(-1.0, 1.0, (B, N))
    singles = [
        AICState(batch.mu[b], batch.mu_p[b], batch.mu_pp[b], batch.u[b], prec_row(prec, b))
        for b in range(B)
    ]
    for k in range(3):
        reading = reading_near(rng, batch.mu, batch.mu_p, (B,), t=k * DT)
        reading.y_q[1, 0] = np.inf
        batch, u, diag = ctrl.step(batch, reading, goal)
        for b in range(B):
            singles[b], u_b, diag_b = ctrl.step(singles[b], reading_row(reading, b), goal[b])
            for a, s in (
                (batch.mu, singles[b].mu),
                (batch.mu_p, singles[b].mu_p),
                (batch.mu_pp, singles[b].mu_pp),
                (u, u_b),
            ):
                np.testing.assert_array_equal(a[b], s)
            np.testing.assert_array_equal(diag.residual[b], diag_b.residual)
            np.testing.assert_array_equal(diag.F[b], diag_b.F)


def test_with_channel_zeroed_changes_exactly_the_named_channel():
    p = SensoryPrecision.uniform(N, M, 1.0, 2.0, 0.2)
    enc = p.with_channel_zeroed("encoder", 0)
    np.testing.assert_array_equal(enc.yq, [0.0, 1.0])
    np.testing.assert_array_equal(enc.ydq, p.ydq)
    np.testing.assert_array_equal(enc.yv, p.yv)
    np.testing.assert_array_equal(p.yq, [1.0, 1.0])  # the original is untouched
    vel = p.with_channel_zeroed("velocity", 1)
    np.testing.assert_array_equal(vel.ydq, [2.0, 0.0])
    np.testing.assert_array_equal(vel.yq, p.yq)
    cam = p.with_channel_zeroed("camera", None)
    np.testing.assert_array_equal(cam.yv, [0.0, 0.0])
    np.testing.assert_array_equal(cam.yq, p.yq)

    pb = SensoryPrecision.uniform(N, M, 1.0, 2.0, 0.2, batch=(B,))
    rows = pb.with_channel_zeroed("camera", None, trials=[1, 3])
    expected = np.full((B, M), 0.2)
    expected[[1, 3]] = 0.0
    np.testing.assert_array_equal(rows.yv, expected)
    np.testing.assert_array_equal(rows.yq, pb.yq)
    np.testing.assert_array_equal(pb.yv, 0.2)
    one = pb.with_channel_zeroed("encoder", 0, trials=[2])
    expected = np.ones((B, N))
    expected[2, 0] = 0.0
    np.testing.assert_array_equal(one.yq, expected)
    everywhere = pb.with_channel_zeroed("encoder", 0)
    np.testing.assert_array_equal(everywhere.yq[:, 0], 0.0)
    np.testing.assert_array_equal(everywhere.yq[:, 1], 1.0)


READING_FIELD = {"encoder": "y_q", "velocity": "y_dq", "camera": "y_v"}


@pytest.mark.parametrize("kind", ["uaic", "aic"])
@pytest.mark.parametrize(
    ("sensor", "channel"),
    [("encoder", 0), ("encoder", 1), ("velocity", 0), ("camera", 1), ("camera", None)],
)
def test_zero_precision_channel_has_no_influence(kind, sensor, channel):
    rng = np.random.default_rng(11)
    ctrl = make_uaic(kappa_u=30.0) if kind == "uaic" else make_aic()
    prec = SensoryPrecision.uniform(N, M, 1.0, 1.0, 0.2, batch=(B,))
    rows = [1, 3]
    zeroed = prec.with_channel_zeroed(sensor, channel, trials=rows)
    if kind == "uaic":
        state = random_uaic_state(rng, zeroed, (B,))
        mu_q, mu_dq = state.mu_x[:, :N], state.mu_x[:, N:]
    else:
        state = random_aic_state(rng, zeroed, (B,))
        mu_q, mu_dq = state.mu, state.mu_p
    reading = reading_near(rng, mu_q, mu_dq, (B,))
    field = READING_FIELD[sensor]
    changed = getattr(reading, field).copy()
    cols = slice(None) if channel is None else channel
    changed[:, cols] += 0.3
    other = replace(reading, **{field: changed})
    goal = np.array([0.2, -0.4])
    new1, u1, _ = ctrl.step(state, reading, goal)
    new2, u2, _ = ctrl.step(state, other, goal)
    same = np.isin(np.arange(B), rows)
    np.testing.assert_array_equal(new1.mu_x[same], new2.mu_x[same])
    np.testing.assert_array_equal(u1[same], u2[same])
    # in the other rows the channel is used, so the change shows
    assert np.all(np.max(np.abs(new1.mu_x[~same] - new2.mu_x[~same]), axis=-1) > 1e-6)


# --------------------------------------------------------------------------------------------
# 5. prediction = "dynamics"
# --------------------------------------------------------------------------------------------
def hand_euler(q, dq, u):
    """One explicit Euler step of the planar arm (docs/conventions.md#plant-integrators):
    q̈ = M⁻¹(u − C q̇ − D q̇ − G), q with the old q̇."""
    ddq = np.linalg.solve(
        ROBOT.mass_matrix(q),
        u
        - ROBOT.coriolis_matrix(q, dq) @ dq
        - ROBOT.damping_matrix() @ dq
        - ROBOT.gravity_torque(q),
    )
    return np.concatenate([q + DT * dq, dq + DT * ddq])


@pytest.mark.parametrize("delay", [0, 1, 2])
def test_dynamics_prediction_is_one_euler_step_with_applied_torque(delay):
    rng = np.random.default_rng(12)
    ctrl = make_uaic(robot=ROBOT, prediction="dynamics", control_delay_steps=delay)
    prec = SensoryPrecision.uniform(N, M, 1.0, 1.0, 0.2)
    state = random_uaic_state(rng, prec, delay=delay)
    q, dq = state.mu_x[:N], state.mu_x[N:]
    x_hat = hand_euler(q, dq, state.u_hist[delay])  # the torque applied over the last step
    np.testing.assert_allclose(ctrl.predict(state), x_hat, rtol=1e-12, atol=1e-12)
    # a different torque gives a different prediction (the torque is really used)
    assert np.max(np.abs(hand_euler(q, dq, state.u_hist[delay] + 10.0) - x_hat)) > 1e-4
    # and the step's residual is the innovation at that prediction
    reading = reading_near(rng, q, dq)
    _, _, diag = ctrl.step(state, reading, np.zeros(N))
    innovation = np.concatenate(
        [reading.y_q - x_hat[:N], reading.y_dq - x_hat[N:], reading.y_v - CAMERA.mean(x_hat[:N])]
    )
    np.testing.assert_allclose(diag.residual, innovation, rtol=1e-12, atol=1e-12)


def test_dynamics_needs_a_robot():
    with pytest.raises(ValueError, match="robot"):
        make_uaic(prediction="dynamics")


def test_perfect_model_predicts_the_true_next_state_in_closed_loop():
    """Noise-free readings, exact camera, Euler plant with u_{k−1}
    (docs/conventions.md#control-timing): the dynamics prediction is the true state at every step,
    so the innovation stays 0 through goal changes, whereas the constant-velocity prediction's
    does not."""
    dyn = make_uaic(robot=ROBOT, prediction="dynamics", control_delay_steps=1)
    cv = make_uaic(control_delay_steps=1)
    prec = SensoryPrecision.uniform(N, M, 1.0, 1.0, 0.2)
    q, dq = np.array([-np.pi / 2, 0.0]), np.zeros(N)  # at rest: x_{-1} = x_0
    states = {"dyn": dyn.initial_state(q, dq, prec), "cv": cv.initial_state(q, dq, prec)}
    u_applied = np.zeros(N)
    worst = {"dyn": 0.0, "cv": 0.0}
    for k in range(300):
        goal = np.array([-0.2, 0.3]) if k < 150 else np.array([0.5, -0.4])
        reading = Reading(k * DT, q.copy(), dq.copy(), CAMERA.mean(q))
        x_true = np.concatenate([q, dq])
        np.testing.assert_allclose(dyn.predict(states["dyn"]), x_true, rtol=0, atol=1e-12)
        u_k = None
        for name, ctrl in (("dyn", dyn), ("cv", cv)):
            states[name], u, diag = ctrl.step(states[name], reading, goal)
            worst[name] = max(worst[name], float(np.max(np.abs(diag.residual))))
            if name == "dyn":
                u_k = u
                np.testing.assert_allclose(states[name].mu_x, x_true, rtol=0, atol=1e-12)
        q, dq = euler_step(ROBOT, q, dq, u_applied, DT)  # the plant integrates with u_{k−1}
        u_applied = u_k
    assert worst["dyn"] < 1e-12
    assert worst["cv"] > 1e-3
    assert np.max(np.abs(q - np.array([-np.pi / 2, 0.0]))) > 0.1  # the arm did move


# --------------------------------------------------------------------------------------------
# 6. stability number dt κ_μ λ_max(H)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LinearCamera:
    """g_v(q) = s q: J_vᵀ J_v = s² I, so the camera bound P_v s² is attained."""

    scale: float

    @property
    def dim(self) -> int:
        return M

    def mean(self, q):
        return self.scale * q

    def mean_and_jacobian(self, q):
        jac = np.broadcast_to(self.scale * np.eye(M), np.shape(q)[:-1] + (M, N)).copy()
        return self.scale * q, jac


def hessian_by_fd(grad, x, h=1e-5):
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h
        cols.append((grad(x + e) - grad(x - e)) / (2 * h))
    hess = np.stack(cols, axis=1)
    np.testing.assert_allclose(hess, hess.T, rtol=1e-6, atol=1e-6)
    return 0.5 * (hess + hess.T)


def test_uaic_stability_number_authors_tuning():
    ctrl = make_uaic(kappa_mu=200.0)
    prec = SensoryPrecision.uniform(N, M, 1.0, 1.0, 1.0)
    assert ctrl.stability_number(5.25, prec) == pytest.approx(0.2 * (1 + 1 + 5.25), rel=1e-12)
    assert ctrl.stability_number(5.25, prec) == pytest.approx(1.45, rel=1e-12)
    no_cam = make_uaic(camera=None, kappa_mu=200.0)
    assert no_cam.stability_number(5.25, prec) == pytest.approx(0.2 * 2, rel=1e-12)
    # the arm's own bound is (L1 + L2)² + L2² ≈ 5.25
    # (docs/conventions.md#stability-of-the-belief-step)
    p = ROBOT.params
    assert ROBOT.max_task_jacobian_gram_eigenvalue() == pytest.approx(
        (p.L1 + p.L2) ** 2 + p.L2**2, rel=1e-9
    )


def test_uaic_stability_number_matches_hessian_eigenvalue():
    """The step's Jacobian is I − dt κ_μ H with H the Hessian of F in μ_x; with a camera whose
    JᵀJ attains the bound, dt κ_μ λ_max(H) equals the stability number."""
    rng = np.random.default_rng(13)
    scale = np.sqrt(5.25)
    prec = stacked_precision(np.array([1.0, 0.4]), np.array([2.5, 0.7]), np.array([0.3, 0.3]))
    ctrl = make_uaic(camera=LinearCamera(scale), prec_x=np.array([0.5, 1.2, 0.8, 1.1]))
    mu_x = rng.uniform(-1, 1, 2 * N)
    x_hat = mu_x + rng.normal(0, 0.1, 2 * N)
    reading = reading_near(rng, mu_x[:N], mu_x[N:])
    cam, prec_x = ctrl.camera, ctrl.settings.prec_x
    hess = hessian_by_fd(
        lambda m: hand_uaic_belief_gradient(m, x_hat, reading, prec, prec_x, cam), mu_x
    )
    lam = float(np.linalg.eigvalsh(hess).max())
    expected = DT * ctrl.settings.kappa_mu * lam
    assert ctrl.stability_number(5.25, prec) == pytest.approx(expected, rel=1e-6)


def aic_gradient_by_hand(camera, mu_tilde, goal, reading, prec, s: AICSettings):
    mu, mu_p, mu_pp = mu_tilde[:N], mu_tilde[N : 2 * N], mu_tilde[2 * N :]
    e_mu, e_mu_p = mu_p + mu - goal, mu_pp + mu_p
    cam = np.zeros(N)
    if camera is not None:
        g, jac = camera.mean_and_jacobian(mu)
        cam = jac.T @ (prec.yv * (reading.y_v - g))
    return np.concatenate(
        [
            -prec.yq * (reading.y_q - mu) - cam + s.prec_mu * e_mu,
            -prec.ydq * (reading.y_dq - mu_p) + s.prec_mu * e_mu + s.prec_mu_p * e_mu_p,
            s.prec_mu_p * e_mu_p,
        ]
    )


def aic_gradient_from_step(ctrl: AIC, mu_tilde, goal, reading, prec):
    """∂F/∂μ̃ recovered from one controller step: μ̃_new = μ̃ + dt (D μ̃ − κ_μ ∂F/∂μ̃)."""
    state = AICState(
        mu_tilde[:N], mu_tilde[N : 2 * N], mu_tilde[2 * N :], np.zeros(N), precision=prec
    )
    new, _, _ = ctrl.step(state, reading, goal)
    new_tilde = np.concatenate([new.mu, new.mu_p, new.mu_pp])
    d_mu_tilde = np.concatenate([mu_tilde[N:], np.zeros(N)])
    return (d_mu_tilde - (new_tilde - mu_tilde) / ctrl.settings.dt) / ctrl.settings.kappa_mu


@pytest.mark.parametrize("camera", ["none", "linear", "distorted"])
def test_aic_stability_number_against_hessian_eigenvalues(camera):
    rng = np.random.default_rng(14)
    cam = {"none": None, "linear": LinearCamera(np.sqrt(5.25)), "distorted": CAMERA}[camera]
    prec = stacked_precision(np.array([1.0, 0.6]), np.array([1.4, 0.8]), np.array([0.5, 0.5]))
    ctrl = make_aic(camera=cam, prec_mu=np.array([1.0, 2.0]), prec_mu_p=np.array([0.5, 1.5]))
    goal = np.array([-0.2, 0.3])
    mu_tilde = rng.uniform(-1, 1, 3 * N)
    if camera == "distorted":
        mu_tilde[1] = 0.0  # q2 = 0 maximises λ(JᵀJ)
    reading = reading_near(rng, mu_tilde[:N], mu_tilde[N : 2 * N])
    if cam is not None:  # ε_v = 0 at the point: the Hessian is the Gauss-Newton one
        reading = replace(reading, y_v=cam.mean(mu_tilde[:N]))
    # the controller's gradient is the hand-written Eq. (7) gradient
    grad_step = aic_gradient_from_step(ctrl, mu_tilde, goal, reading, prec)
    grad_hand = aic_gradient_by_hand(cam, mu_tilde, goal, reading, prec, ctrl.settings)
    np.testing.assert_allclose(grad_step, grad_hand, rtol=1e-8, atol=1e-8)
    hess = hessian_by_fd(
        lambda m: aic_gradient_by_hand(cam, m, goal, reading, prec, ctrl.settings), mu_tilde
    )
    lam = float(np.linalg.eigvalsh(hess).max())
    measured = DT * ctrl.settings.kappa_mu * lam
    jac_gram = 5.25 if camera != "distorted" else ROBOT.max_task_jacobian_gram_eigenvalue()
    number = ctrl.stability_number(jac_gram, prec)
    if camera == "distorted":
        # JᵀJ ≼ λ_max(JᵀJ) I: the number is an upper bound, and a close one at q2 = 0
        assert measured <= number * (1 + 1e-9)
        assert measured >= 0.8 * number
    else:
        assert number == pytest.approx(measured, rel=1e-6)
