"""The isolation estimators' free energies, Eq. (25) F_p and Eq. (26) F_v, exist only in the
reference (:func:`ftaic.inference.free_energy.free_energy_proprioceptive`,
:func:`~ftaic.inference.free_energy.free_energy_visual`); the compiled loop runs them as the
u-AIC's belief law with their own precisions ([P_q, P_q̇, 0] for F_p, [0, 0, P_v] for F_v,
:func:`ftaic.fast.fdi.isolation_estimator_step`). Here one compiled gradient step
(belief_update_into) must equal μ − Δt κ_μ ∂F/∂μ with ∂F/∂μ by central differences of the
reference F_p (resp. F_v) in ε_x = μ − x̂ and the sensory errors at μ; and recovery, Eq.
(27), zeroes exactly the isolated channel(s) of the stacked precisions."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ftaic.diagnosis.decision import (
    RECOVER_CHANNEL,
    RECOVER_LEARNED,
    RECOVER_NONE,
    RECOVER_SENSOR,
    recover,
    zero_precision,
)
from ftaic.fast.layouts import EstimatorModel
from ftaic.fast.uaic import belief_update_into
from ftaic.fast.workspace import BeliefWork, InnovationWork
from ftaic.inference.free_energy import free_energy_proprioceptive, free_energy_visual
from ftaic.inference.precision import SensoryPrecision
from ftaic.vocabulary import RECOVERIES, SENSORS

from .helpers import (
    angles,
    check,
    check_equal,
    examples,
    floats,
    planar,
    planar_camera,
    positive_precisions,
    stable_kappa,
    vectors,
    velocities,
)

#: ∂F/∂μ by central differences with Richardson extrapolation (steps h and h/2, h = 1e-3),
#: whose own error bounds the comparison: rounding ε |F| / h ≈ 4e-10 with |F| up to ~1e3
#: (the prior term at |μ − x̂| ~ 2π), truncation O(h⁴) on the GP and O(h |Δf''|) where a step
#: straddles an edge of the table's C¹ cells (0.029 rad): measured 3e-12 (F_p, quadratic),
#: 2e-10 (GP), 1e-9 (table). The implied gradient (start − μ)/(Δt κ_μ) of the compiled step
#: to 1e-8 relative (to max(1, |∂F/∂μ|))
FD_TOL = 1e-8
H = 1e-3

N, M = 2, 2
D = 2 * N + M
DT = 1e-3


def central_gradient(F, mu: np.ndarray) -> np.ndarray:
    """∂F/∂μ by Richardson-extrapolated central differences."""

    def cd(h):
        out = np.empty(mu.shape[0])
        for j in range(mu.shape[0]):
            e = np.zeros(mu.shape[0])
            e[j] = h
            out[j] = (F(mu + e) - F(mu - e)) / (2 * h)
        return out

    return (4 * cd(H / 2) - cd(H)) / 3


def compiled_step(observer, est: EstimatorModel, start, x_hat, y, prec, use_cam, camera):
    """One belief_update_into step from ``start`` with the innovation there (F_p: no camera,
    g_v and J_v zero as its work space)."""
    if use_cam:
        g, J = (np.array(a, dtype=float) for a in camera.mean_and_jacobian(start[:N]))
    else:
        g, J = np.zeros(M), np.zeros((M, N))
    pred = np.concatenate([start, g])
    eps = np.where(np.isfinite(y), y - pred, 0.0)
    if not use_cam:
        eps[2 * N :] = 0.0
    innov = InnovationWork(x_hat.copy(), g, J, eps, np.isfinite(y), eps.copy())
    bw = BeliefWork(np.empty(2 * N), np.empty(M), np.empty((M, N)), np.empty(D),
                    np.empty(D, dtype=np.bool_))  # fmt: skip
    mu = np.empty(2 * N)
    belief_update_into(est, observer, innov, start.copy(), y, prec, use_cam, DT, mu, bw)
    return mu


def beliefs():
    return st.tuples(angles(N), velocities(N)).map(np.concatenate)


@examples(60)
@given(start=beliefs(), x_hat=beliefs(), y=beliefs(), prec_q=positive_precisions(N),
       prec_dq=positive_precisions(N), prec_x=positive_precisions(2 * N), stability=floats(0.01, 1.99))  # fmt: skip
def test_fp_gradient_step(start, x_hat, y, prec_q, prec_dq, prec_x, stability):
    """Eq. (25): belief_update_into with F_p's precisions [P_q, P_q̇, 0] (no camera) is
    μ − Δt κ_μ ∂F_p/∂μ, F_p = free_energy_proprioceptive(y_q − μ_q, y_q̇ − μ_q̇, μ − x̂, …)."""
    _, _, observer = planar_camera("none")
    prec = np.concatenate([prec_q, prec_dq, np.zeros(M)])
    kappa = stable_kappa(stability, DT, prec, prec_x, 0.0)
    est = EstimatorModel(0, 0, 1, kappa, prec_x)
    reading = np.concatenate([y, np.full(M, np.nan)])  # F_p ignores the camera anyway
    mu = compiled_step(observer, est, start, x_hat, reading, prec, False, None)

    def F_p(m):
        return free_energy_proprioceptive(y[:N] - m[:N], y[N:] - m[N:], m - x_hat, prec_q, prec_dq,
                                          prec_x)  # fmt: skip

    grad = central_gradient(F_p, start)
    check("F_p: belief_update_into ↔ μ − Δt κ ∂F_p/∂μ (central differences)", grad,
          (start - mu) / (DT * kappa), FD_TOL)  # fmt: skip


@pytest.mark.parametrize("camera_kind", ["gp_table", "gp", "exact"])
@examples(40)
@given(start=beliefs(), x_hat=beliefs(), proprio=beliefs(), offset=vectors(M, -0.1, 0.1),
       prec_v=positive_precisions(M), prec_x=positive_precisions(2 * N), stability=floats(0.01, 1.99))  # fmt: skip
def test_fv_gradient_step(camera_kind, start, x_hat, proprio, offset, prec_v, prec_x, stability):
    """Eq. (26): belief_update_into with F_v's precisions [0, 0, P_v] (the camera model at
    μ_q) is μ − Δt κ_μ ∂F_v/∂μ, F_v = free_energy_visual(y_v − g_v(μ_q), μ − x̂, …); the
    camera reading within 0.1 m of g_v."""
    robot, _, _ = planar()
    camera, _, observer = planar_camera(camera_kind)
    prec = np.concatenate([np.zeros(2 * N), prec_v])
    kappa = stable_kappa(stability, DT, prec, prec_x, robot.max_task_jacobian_gram_eigenvalue())
    est = EstimatorModel(0, 0, 1, kappa, prec_x)
    y_v = camera.mean(start[:N]) + offset
    mu = compiled_step(observer, est, start, x_hat, np.concatenate([proprio, y_v]), prec, True,
                       camera)  # fmt: skip

    def F_v(m):
        return free_energy_visual(y_v - camera.mean(m[:N]), m - x_hat, prec_v, prec_x)

    grad = central_gradient(F_v, start)
    check(f"F_v: belief_update_into ↔ μ − Δt κ ∂F_v/∂μ (central differences) [{camera_kind}]",
          grad, (start - mu) / (DT * kappa), FD_TOL)  # fmt: skip


# -- recovery ----------------------------------------------------------------------------


def stack_channels(sensor: int, channel: int, n: int, m: int) -> list[int]:
    """docs/conventions.md#channel-numbering: encoder j at j, velocity j at n + j, camera c
    at 2n + c; channel −1 the whole sensor."""
    base, width = (0, n) if sensor == 0 else ((n, n) if sensor == 1 else (2 * n, m))
    return list(range(base, base + width)) if channel < 0 else [base + channel]


@st.composite
def isolations(draw):
    n, m = draw(st.integers(1, 7)), draw(st.integers(1, 3))
    sensor = draw(st.integers(0, 2))
    width = m if sensor == 2 else n
    channel = draw(st.integers(-1, width - 1))
    prec = draw(vectors(2 * n + m, 0.1, 10.0))
    return n, m, sensor, channel, prec


@examples(150)
@given(iso=isolations(), trials=st.integers(1, 3), data=st.data())
def test_zero_precision(iso, trials, data):
    """Eq. (27): zero_precision sets P = 0 on exactly the isolated channel (or the whole
    sensor) per the channel numbering, and nothing else; SensoryPrecision.with_channel_zeroed
    (by sensor name, channel None = whole) agrees, on the batch rows it is given."""
    n, m, sensor, channel, prec = iso
    out = prec.copy()
    zero_precision(out, sensor, channel, n, m)
    expected = prec.copy()
    expected[stack_channels(sensor, channel, n, m)] = 0.0
    check_equal("zero_precision ↔ docs/conventions.md#channel-numbering", expected, out)
    batch = np.tile(prec, (trials, 1))
    rows = data.draw(st.lists(st.integers(0, trials - 1), unique=True, max_size=trials))
    zeroed = SensoryPrecision(batch, n).with_channel_zeroed(
        SENSORS[sensor], None if channel < 0 else channel, trials=rows if rows else None)  # fmt: skip
    for b in range(trials):
        want = out if (not rows or b in rows) else prec
        check_equal("SensoryPrecision.with_channel_zeroed ↔ zero_precision", want, zeroed.values[b])
    check_equal("with_channel_zeroed leaves its input", np.tile(prec, (trials, 1)), batch)


@pytest.mark.parametrize("mode", RECOVERIES)
@examples(60)
@given(iso=isolations())
def test_recovery_modes(mode, iso):
    """The controller's recovery of an isolation (Eq. 27 per ``fdi.recovery``): "channel"
    zeroes the channel, "sensor" the whole sensor, "none" and "learned" nothing (precision
    learning sets the latter's precisions); SensoryPrecision.recovered (the reference's batch
    form) agrees with the shared ``recover``."""
    n, m, sensor, channel, prec = iso
    code = RECOVERIES.index(mode)
    assert (RECOVER_CHANNEL, RECOVER_SENSOR, RECOVER_NONE, RECOVER_LEARNED)[code] == code
    out = prec.copy()
    recover(out, code, sensor, channel, n, m)
    expected = prec.copy()
    if mode not in ("none", "learned"):
        expected[stack_channels(sensor, -1 if mode == "sensor" else channel, n, m)] = 0.0
    check_equal(f"recover [{mode}] ↔ docs/conventions.md#channel-numbering", expected, out)
    rec = SensoryPrecision(prec[None], n).recovered(np.array([sensor]), np.array([channel]), mode)
    check_equal(f"SensoryPrecision.recovered [{mode}] ↔ recover", out, rec.values[0])
