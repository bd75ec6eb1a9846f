"""F_v's prediction, ``fdi.visual.prediction`` (docs/fdi.md#f_vs-velocity-belief).

With the controller's constant-velocity prediction (Eq. 12) F_v's velocity belief never
moves: neither its camera term nor its prior reach μ_q̇. With ``"dynamics"`` F_v predicts with
the robot model and the applied torque, so its velocity belief follows the arm. The reference
detector (:class:`ftaic.diagnosis.fdi.FDISystem`) is driven here with the exact, noise-free
readings of the arm under a known torque; the compiled path is held to the reference in
``tests/test_fast_path.py`` (variant ``visual_dynamics``).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from ftaic.config.fdi_schema import VisualEstimator
from ftaic.errors import ConfigError
from ftaic.robots.integrators import get_integrator
from ftaic.scenario import scenario_from_dict
from ftaic.sensors.reading import Reading
from ftaic.sim.build import build_run

STEPS = 300  # 0.3 s from rest under a constant torque
PUSH = np.array([150.0, 75.0])  # N·m beyond gravity: the damped arm reaches ~1.3 rad/s


def scenario(prediction: str | None):
    data: dict = {
        "sensors": {"camera": {"model": "exact"}},
        "controller": {"precision": {"camera": 0.2}},
        "fdi": {"enabled": True, "detector": "per_step", "disturbance": {"enabled": False}},  # the paper's test
        "targets": [{"t": 0.0, "q": [-0.2, 0.5]}],
        "simulation": {"duration": 0.3},
    }
    if prediction is not None:
        data["fdi"]["visual"] = {"prediction": prediction}
    return scenario_from_dict(data)


def drive(prediction: str) -> dict[str, np.ndarray]:
    """F_p's and F_v's beliefs, step by step, on the exact readings of the arm pushed by
    G(q0) + PUSH from rest (the loop's order: the reading of x_k, the torque that led to it)."""
    s = scenario(prediction)
    setup = build_run(s)
    fdi, robot, dt = setup.fdi, setup.robot, s.simulation.dt
    integrate = get_integrator(s.simulation.integrator)
    q, dq = np.array([s.robot.q0]), np.array([s.robot.dq0])
    u = robot.gravity_torque(q) + PUSH
    u_prev = np.zeros_like(u)
    state = fdi.start(q, dq)
    controller = SimpleNamespace(residual=np.zeros((1, 6)))  # monitor mode tests nothing
    out: dict[str, list] = {"q": [], "dq": [], "mu_v": [], "mu_p": []}
    for k in range(STEPS):
        reading = Reading(k * dt, q.copy(), dq.copy(), fdi.est_v.camera.mean(q))
        state, _ = fdi.step(k, state, reading, controller, u_prev, mode="monitor")
        for name, value in (("q", q), ("dq", dq), ("mu_v", state.mu_v), ("mu_p", state.mu_p)):
            out[name].append(value[0].copy())
        q, dq = integrate(robot, q, dq, u, dt)
        u_prev = u
    return {name: np.array(v) for name, v in out.items()}


@pytest.fixture(scope="module")
def runs() -> dict[str, dict[str, np.ndarray]]:
    return {p: drive(p) for p in ("controller", "dynamics")}


def test_the_default_is_the_controllers_prediction():
    assert VisualEstimator().prediction == "controller"
    fdi = build_run(scenario(None)).fdi
    assert fdi.settings.visual_prediction == "controller"
    assert fdi.est_v.settings.prediction == fdi.est_p.settings.prediction == "constant_velocity"


def test_dynamics_changes_f_v_only():
    fdi = build_run(scenario("dynamics")).fdi
    assert fdi.est_v.settings.prediction == "dynamics"
    assert fdi.est_p.settings.prediction == "constant_velocity"


def test_with_the_constant_velocity_prediction_f_vs_velocity_belief_never_moves(runs):
    r = runs["controller"]
    assert np.abs(r["dq"]).max() > 1.0  # the arm moves
    assert np.all(r["mu_v"][:, 2:] == 0.0)  # F_v's μ_q̇ stays at dq0 = 0, exactly
    assert np.abs(r["mu_v"][:, :2] - r["q"]).max() > 5e-3  # so its position lags (1.3e-2 rad)


def test_with_the_dynamics_f_vs_belief_follows_the_arm(runs):
    """The model, the torque and the camera are exact and F_v starts at the true state:
    its prediction is the true next state, the camera error 0, so it tracks to rounding."""
    r = runs["dynamics"]
    assert np.abs(r["mu_v"][:, 2:] - r["dq"]).max() < 1e-9
    assert np.abs(r["mu_v"][:, :2] - r["q"]).max() < 1e-9


def test_f_p_is_the_same_whatever_f_vs_prediction(runs):
    assert np.array_equal(runs["controller"]["mu_p"], runs["dynamics"]["mu_p"])


def test_an_unknown_prediction_is_a_config_error():
    with pytest.raises(ConfigError, match="prediction"):
        scenario("differentiated")
