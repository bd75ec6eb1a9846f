"""The Panda through the whole pipeline (issue #6): the compiled chain against Pinocchio,
gravity compensation, the 3-D camera, the 7-D GP, and the fast path against the reference
closed loop on the Panda."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip(
    "pinocchio", reason="the Panda tests need the panda extra: pip install 'ftaic[panda]'"
)

from ftaic.fast.chain import (  # noqa: E402
    chain_end_effector_into,
    chain_forward_dynamics_crba_into,
    chain_forward_dynamics_into,
    chain_gravity_into,
    chain_mass_matrix_into,
    chain_rnea_into,
    pack_chain,
)
from ftaic.fast.workspace import chain_work  # noqa: E402
from ftaic.gp import GPCameraModel  # noqa: E402
from ftaic.robots import make_robot  # noqa: E402
from ftaic.robots.pinocchio_robot import PinocchioRobot, panda  # noqa: E402
from ftaic.scenario import load_scenario  # noqa: E402
from ftaic.sensors import DistortedCamera  # noqa: E402
from ftaic.sim.build import build_run  # noqa: E402

from .conftest import SCENARIOS, central_difference  # noqa: E402
from .test_fast_path import run_both  # noqa: E402

REL = 1e-9


def rel_err(a, b) -> float:
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))


def random_states(robot: PinocchioRobot, count: int, seed: int):
    rng = np.random.default_rng(seed)
    lo, hi = robot.position_limits
    q = rng.uniform(lo, hi, size=(count, robot.n))
    dq = rng.uniform(-1, 1, size=(count, robot.n)) * robot.velocity_limits
    ddq = rng.uniform(-10, 10, size=(count, robot.n))
    u = rng.uniform(-1, 1, size=(count, robot.n)) * robot.torque_limits
    return q, dq, ddq, u


@pytest.mark.parametrize("compensated", [False, True])
def test_compiled_chain_equals_pinocchio(compensated):
    """RNEA, M (CRBA), forward dynamics (ABA), gravity, end effector and its Jacobian of the
    packed chain against Pinocchio at 200 random states within the URDF limits."""
    errs = chain_errors(panda(gravity_compensation=compensated))
    print(f"compiled chain vs Pinocchio (compensated={compensated}):", errs)
    assert max(errs.values()) <= REL, errs


def chain_errors(robot: PinocchioRobot, count: int = 200) -> dict[str, float]:
    """The largest relative error of each compiled recursion against Pinocchio over ``count``
    random states within the URDF limits."""
    import pinocchio as pin

    model, data, n = robot.pinocchio_model, robot.pinocchio_model.createData(), robot.n
    rp, work = pack_chain(robot), chain_work(n)
    errs = dict.fromkeys(("rnea", "M", "fd", "fd_crba", "G", "p", "J"), 0.0)
    tau, M, ddq_c, g = np.empty(n), np.empty((n, n)), np.empty(n), np.empty(n)
    p, J = np.empty(3), np.empty((3, n))
    for q, dq, ddq, u in zip(*random_states(robot, count, 1), strict=True):
        chain_rnea_into(rp, work, q, dq, ddq, True, tau)
        errs["rnea"] = max(errs["rnea"], rel_err(tau, pin.rnea(model, data, q, dq, ddq)))
        chain_mass_matrix_into(rp, work, q, M)
        errs["M"] = max(errs["M"], rel_err(M, robot.mass_matrix(q)))
        chain_forward_dynamics_into(rp, work, q, dq, u, ddq_c)
        errs["fd"] = max(errs["fd"], rel_err(ddq_c, robot.forward_dynamics(q, dq, u)))
        chain_forward_dynamics_crba_into(rp, work, q, dq, u, ddq_c)  # the previous twin
        errs["fd_crba"] = max(errs["fd_crba"], rel_err(ddq_c, robot.forward_dynamics(q, dq, u)))
        chain_gravity_into(rp, work, q, g)
        errs["G"] = max(errs["G"], rel_err(g, robot.gravity_torque(q)))
        chain_end_effector_into(rp, work, q, True, p, J)
        errs["p"] = max(errs["p"], rel_err(p, robot.end_effector_position(q)))
        errs["J"] = max(errs["J"], rel_err(J, robot.end_effector_jacobian(q)))
    return errs


def test_compiled_jacobian_equals_finite_differences():
    robot = panda()
    rp, work = pack_chain(robot), chain_work(robot.n)
    p, J = np.empty(3), np.empty((3, 7))

    def fk(q):
        out = np.empty(3)
        chain_end_effector_into(rp, work, q, False, out, J)
        return out

    for q in random_states(robot, 20, 2)[0]:
        chain_end_effector_into(rp, work, q, True, p, J)
        assert np.max(np.abs(J - central_difference(fk, q, 1e-6))) <= 1e-8


def test_gravity_compensation_cancels_gravity_exactly():
    """The compensated arm under u is the arm under u + G(q): q̈ equal to 1e-9."""
    plain, compensated = make_robot("panda"), make_robot("panda", gravity_compensation=True)
    q, dq, _, u = random_states(plain, 50, 3)
    with_g = plain.forward_dynamics(q, dq, u + plain.gravity_torque(q))
    assert rel_err(compensated.forward_dynamics(q, dq, u), with_g) <= REL
    assert np.all(compensated.gravity_torque(q) == 0.0)


def test_panda_camera_distorts_the_image_plane_and_passes_depth():
    robot = make_robot("panda", gravity_compensation=True)
    cam = DistortedCamera(robot, (-1.5e-3, 5e-6, 1e-7))
    q = random_states(robot, 30, 4)[0]
    p, y = robot.end_effector_position(q), cam.mean(q)
    r2 = np.sum(p[:, :2] ** 2, axis=1, keepdims=True)
    scale = 1 - 1.5e-3 * r2 + 5e-6 * r2**2 + 1e-7 * r2**3
    np.testing.assert_allclose(y[:, :2], p[:, :2] * scale, rtol=1e-14)
    np.testing.assert_array_equal(y[:, 2], p[:, 2])
    _, J = cam.mean_and_jacobian(q)
    assert np.max(np.abs(J - central_difference(cam.mean, q, 1e-6))) <= 1e-8


def test_gp_on_seven_joints_matches_sklearn_and_finite_differences():
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

    robot = make_robot("panda", gravity_compensation=True)
    cam = DistortedCamera(robot)
    rng = np.random.default_rng(5)
    x = rng.uniform(-0.5, 0.5, size=(80, 7)) + np.asarray(load_panda("healthy").robot.q0)
    y = cam.mean(x) + 1e-3 * rng.standard_normal((80, 3))
    kernel = ConstantKernel() * RBF(np.ones(7), (1e-2, 1e2)) + WhiteKernel(1e-3, (1e-12, 1))
    reg = GaussianProcessRegressor(kernel, normalize_y=True, random_state=0).fit(x, y)
    gp = GPCameraModel.from_sklearn(reg)
    xs = x[:10] + 0.05
    np.testing.assert_allclose(gp.mean(xs), reg.predict(xs), rtol=0, atol=1e-10)
    _, jac = gp.mean_and_jacobian(xs)
    assert np.max(np.abs(jac - central_difference(gp.mean, xs, 1e-5))) <= 1e-7


def load_panda(which: str):
    return load_scenario(SCENARIOS / f"panda_{which}.toml")


def short_panda(which: str, changes: dict | None = None):
    """0.5 s of a Panda scenario with the exact camera map (no GP fit), goal changed at 0.2 s
    so the arm moves; faults moved to 0.3 s."""
    s = load_panda(which)
    data = {
        "simulation": {"duration": 0.5},
        "sensors": {"camera": {"model": "exact"}},
        "targets": [{"t": 0.0, "q": s.targets[0].q}, {"t": 0.2, "q": s.targets[1].q}],
        "faults": [f.model_dump() | {"t_start": 0.3} for f in s.faults],
        "fdi": {"enabled": False},
    }
    return s.updated(data | (changes or {}))


@pytest.mark.parametrize("integrator", ["euler", "semi_implicit", "rk4"])
@pytest.mark.parametrize("which", ["encoder_fault", "camera_fault"])
def test_fast_path_matches_reference_on_the_panda(which, integrator):
    setup = build_run(
        short_panda(which, {"simulation": {"duration": 0.5, "integrator": integrator}})
    )
    ref, _ = run_both(setup, [1, 2], fdi_mode="off")
    assert np.all(np.isfinite(ref.q)) and np.ptp(ref.q[0, :, 1]) > 1e-3


def test_fast_path_matches_reference_with_the_gp_and_detection_on_the_panda():
    """The 7-D GP camera model (64 points), calibrated detector, isolation and recovery: the
    encoder freeze is isolated on both paths at the same step."""
    from ftaic.calibration import calibrate

    s = short_panda(
        "encoder_fault",
        {
            "sensors": {"camera": {"model": "gp", "gp_points": 64, "gp_restarts": 0}},
            "fdi": {"enabled": True, "moments": "static", "run_level": "none"},
        },
    )
    cal, _ = calibrate(s, runs=20, threshold_runs=0, workers=1)
    setup = build_run(s).with_calibration(cal)
    ref, _ = run_both(setup, [1, 2], fdi_mode="on")
    assert all(any(e[1:] == (0, 1) for e in ev) for ev in ref.detector.events)


def test_panda_scenario_with_two_joints_is_one_clear_line(tmp_path):
    import re

    from ftaic.errors import ConfigError

    text = (SCENARIOS / "panda_healthy.toml").read_text()
    path = tmp_path / "bad.toml"
    path.write_text(re.sub(r"(?m)^q0 = \[.*\]$", "q0 = [0.0, -0.78]", text))
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    assert "robot.q0" in str(info.value) and "7 joint angles" in str(info.value)


def test_a_panda_campaign_runs_through_the_command_line(tmp_path):
    """`ftaic campaign` on the Panda: both variants on every trial, none failed, and the
    summary written."""
    import pandas as pd
    from typer.testing import CliRunner

    from ftaic.cli import app

    spec = SCENARIOS.parent / "tests" / "data" / "tiny_panda_campaign.toml"
    result = CliRunner().invoke(app, ["campaign", str(spec), "--out", str(tmp_path / "c")])
    assert result.exit_code == 0, result.output
    table = pd.read_parquet(tmp_path / "c" / "trials.parquet")
    assert len(table) == 8 and set(table["variant"]) == {"uaic_dyn", "ukf_nis"}
    assert (table["status"] == "ok").all(), table["error"].dropna().tolist()
    faulty = table[~table["healthy"]] if "healthy" in table else table
    assert len(faulty) > 0
    assert (tmp_path / "c" / "summary.csv").exists()


def test_step_api_replays_the_reference_commands_on_the_panda():
    from ftaic.control import UAIC
    from ftaic.sim.closed_loop import run_batch

    s = short_panda("healthy")
    ref = run_batch(build_run(s), [3]).trial(0)
    ctrl = UAIC.from_scenario(s)
    commands = np.array(
        [
            ctrl.step(np.concatenate([ref.y_q[k], ref.y_dq[k], ref.y_v[k]]), ref.goal[k]).copy()
            for k in range(len(ref.t))
        ]
    )
    scale = np.maximum(1.0, np.abs(ref.u[1:]))  # one step of control delay
    assert np.max(np.abs(commands[:-1] - ref.u[1:]) / scale) <= 1e-9
