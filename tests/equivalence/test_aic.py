"""The standard AIC's equations: the model prediction errors (Eq. 5), the free energy's
gradients and the action's chain rule, the belief law (Eq. 7), the action law (Eq. 8) and
the free energy (Eq. 6) (reference :mod:`ftaic.inference.free_energy`,
:mod:`ftaic.inference.aic`; compiled :mod:`ftaic.fast.aic`). n joints, m camera
coordinates: the planar arm's 2 and 2, the Panda's 7 and 3."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ftaic.fast import aic as fa
from ftaic.fast.pack import pack_aic
from ftaic.fast.workspace import ActionWork, InnovationWork
from ftaic.inference import aic as ia
from ftaic.inference import free_energy as fe

from .helpers import (
    angles,
    check,
    examples,
    floats,
    masks,
    matrices,
    positive_precisions,
    precisions,
    vectors,
)

#: the same elementwise operations in the same order (the camera's Jᵀ P ε over m ≤ 3 terms
#: summed in the same order too): equal in practice; 1e-14 relative leaves room for a
#: fused multiply-add
ELEMENTWISE_TOL = 1e-14
#: sums of ≤ 17 terms and logarithms (NumPy's log vs libm's, an ulp): 1e-13 relative
FREE_ENERGY_TOL = 1e-13

SIZES = [(2, 2), (7, 3)]
IDS = ["planar", "panda"]


@st.composite
def aic_inputs(draw, n: int, m: int):
    """A belief [μ, μ′], μ″, a goal, sensory errors, J_v, precisions and the AIC's model."""
    D = 2 * n + m
    from ftaic.inference.aic import AICSettings

    settings = AICSettings(n=n, camera_dim=m, dt=1e-3, kappa_mu=draw(floats(1.0, 300.0)),
                           kappa_a=draw(floats(1.0, 1000.0)), prec_mu=draw(positive_precisions(n)),
                           prec_mu_p=draw(positive_precisions(n)))  # fmt: skip
    return {
        "settings": settings,
        "mu": draw(vectors(n, -3.2, 3.2)),
        "mu_p": draw(vectors(n, -3.0, 3.0)),
        "mu_pp": draw(vectors(n, -50.0, 50.0)),
        "goal": draw(angles(n)),
        "eps": draw(vectors(D, -1.0, 1.0)),
        "J": draw(matrices(m, n, -3.0, 3.0)),
        "prec": draw(precisions(D)),
        "present": draw(masks(D)),
        "u": draw(vectors(n, -100.0, 100.0)),
        "dt": draw(floats(1e-4, 1e-2)),
    }


def split(v: np.ndarray, n: int):
    return v[:n], v[n : 2 * n], v[2 * n :]


def action_work(n: int) -> ActionWork:
    def e():
        return np.full(n, np.nan)

    return ActionWork(
        u_new=e(), f_star=e(), u_applied=e(), u_ff=e(), d_mu=e(), d_mu_p=e(), du=e(),
        eps_mu_p=e(), ones=np.ones(2 * n, dtype=np.bool_),
    )  # fmt: skip


def fast_gradients(x, n, m, use_cam):
    innov = InnovationWork(np.empty(2 * n), np.empty(m), x["J"], x["eps"], np.ones(2 * n + m, bool),
                           np.empty(2 * n + m))  # fmt: skip
    work = action_work(n)
    mu = np.concatenate([x["mu"], x["mu_p"]])
    fa.aic_gradients_into(pack_aic(x["settings"]), innov, x["prec"], mu, x["mu_pp"], x["goal"],
                          use_cam, work)  # fmt: skip
    return mu, work


def reference_gradients(x, n, use_cam):
    s = x["settings"]
    eps_mu, eps_mu_p = fe.model_prediction_errors_aic(x["mu"], x["mu_p"], x["mu_pp"], x["goal"])
    pq, pdq, pv = split(x["prec"], n)
    grads = fe.grad_free_energy_aic(*split(x["eps"], n), x["J"], eps_mu, eps_mu_p, pq, pdq, pv,
                                    s.prec_mu, s.prec_mu_p)  # fmt: skip
    du = fe.action_gradient_aic(*split(x["eps"], n), x["J"] if use_cam else None, pq, pdq, pv)
    return grads, du


@pytest.mark.parametrize(("n", "m"), SIZES, ids=IDS)
@examples(60)
@given(data=st.data())
def test_model_prediction_errors(n, m, data):
    """Eq. (5): model_prediction_errors_aic ↔ aic_model_errors (per joint)."""
    x = data.draw(aic_inputs(n, m))
    ref = fe.model_prediction_errors_aic(x["mu"], x["mu_p"], x["mu_pp"], x["goal"])
    mu = np.concatenate([x["mu"], x["mu_p"]])
    fast = np.array([fa.aic_model_errors(mu, x["mu_pp"], x["goal"], i) for i in range(n)]).T
    check("model_prediction_errors_aic ↔ aic_model_errors", np.stack(ref), fast, ELEMENTWISE_TOL)


@pytest.mark.parametrize(("n", "m"), SIZES, ids=IDS)
@examples(60)
@given(data=st.data(), use_cam=st.booleans())
def test_gradients(n, m, data, use_cam):
    """grad_free_energy_aic (∂F/∂μ, ∂F/∂μ′, ∂F/∂μ″ = P_μ′ ε_μ′) and action_gradient_aic
    (∂F/∂u, with the camera's term only with a camera) ↔ aic_gradients_into."""
    x = data.draw(aic_inputs(n, m))
    (d_mu, d_mu_p, d_mu_pp), du = reference_gradients(x, n, use_cam)
    _, work = fast_gradients(x, n, m, use_cam)
    check("grad_free_energy_aic ↔ aic_gradients_into (∂F/∂μ)", d_mu, work.d_mu, ELEMENTWISE_TOL)
    check(
        "grad_free_energy_aic ↔ aic_gradients_into (∂F/∂μ′)", d_mu_p, work.d_mu_p, ELEMENTWISE_TOL
    )
    check("grad_free_energy_aic ↔ aic_gradients_into (∂F/∂μ″)", d_mu_pp,
          x["settings"].prec_mu_p * work.eps_mu_p, ELEMENTWISE_TOL)  # fmt: skip
    check("action_gradient_aic ↔ aic_gradients_into (∂F/∂u)", du, work.du, ELEMENTWISE_TOL)


@pytest.mark.parametrize(("n", "m"), SIZES, ids=IDS)
@examples(60)
@given(data=st.data(), use_cam=st.booleans())
def test_belief_update(n, m, data, use_cam):
    """Eq. (7): inference.aic.aic_belief_update ↔ fast.aic.aic_belief_update, each from its
    own path's gradients."""
    x = data.draw(aic_inputs(n, m))
    s, dt = x["settings"], x["dt"]
    (d_mu, d_mu_p, d_mu_pp), _ = reference_gradients(x, n, use_cam)
    ref = ia.aic_belief_update(
        x["mu"], x["mu_p"], x["mu_pp"], d_mu, d_mu_p, d_mu_pp, dt, s.kappa_mu
    )
    mu, work = fast_gradients(x, n, m, use_cam)
    mu_pp = x["mu_pp"].copy()
    fa.aic_belief_update(pack_aic(s), mu, mu_pp, work, dt)
    check("aic_belief_update ↔ aic_belief_update (compiled) (μ, μ′)", np.concatenate(ref[:2]), mu,
          ELEMENTWISE_TOL)  # fmt: skip
    check("aic_belief_update ↔ aic_belief_update (compiled) (μ″)", ref[2], mu_pp, ELEMENTWISE_TOL)


@pytest.mark.parametrize(("n", "m"), SIZES, ids=IDS)
@examples(60)
@given(data=st.data(), use_cam=st.booleans())
def test_action_update(n, m, data, use_cam):
    """Eq. (8): inference.aic.aic_action_update ↔ fast.aic.aic_action_update."""
    x = data.draw(aic_inputs(n, m))
    s, dt = x["settings"], x["dt"]
    _, du = reference_gradients(x, n, use_cam)
    ref = ia.aic_action_update(x["u"], du, dt, s.kappa_a)
    _, work = fast_gradients(x, n, m, use_cam)
    u = x["u"].copy()
    fa.aic_action_update(pack_aic(s), u, work, dt)
    check("aic_action_update ↔ aic_action_update (compiled)", ref, u, ELEMENTWISE_TOL)


@pytest.mark.parametrize(("n", "m"), SIZES, ids=IDS)
@examples(60)
@given(data=st.data())
def test_free_energy(n, m, data):
    """Eq. (6): free_energy_aic(...).total ↔ the compiled free_energy_aic, missing channels
    (ε = 0, out of the log-determinant) and zero precisions among them."""
    x = data.draw(aic_inputs(n, m))
    s = x["settings"]
    eps = np.where(x["present"], x["eps"], 0.0)
    eps_mu, eps_mu_p = fe.model_prediction_errors_aic(x["mu"], x["mu_p"], x["mu_pp"], x["goal"])
    ref = fe.free_energy_aic(*split(eps, n), eps_mu, eps_mu_p, *split(x["prec"], n), s.prec_mu,
                             s.prec_mu_p, split(x["present"], n)).total  # fmt: skip
    mu = np.concatenate([x["mu"], x["mu_p"]])
    fast = fa.free_energy_aic(pack_aic(s), x["prec"], eps, x["present"], mu, x["mu_pp"], x["goal"])
    check("free_energy_aic ↔ free_energy_aic (compiled)", ref, fast, FREE_ENERGY_TOL)
