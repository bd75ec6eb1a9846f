"""Gravity compensated from the encoders (``robot.gravity_compensation_from = "encoders"``,
src/ftaic/plants/gravity.py, docs/panda.md#gravity-compensation-from-the-encoders): the option's
validation and calibration key, the torque the plant receives (u + G(ŷ_q), checked against
Pinocchio's ``computeGeneralizedGravity`` on a model built here from the URDF), the healthy
motion against the true-angle variant, the compiled path and the MuJoCo plant against the
reference loop."""

from __future__ import annotations

import numpy as np
import pytest

pin = pytest.importorskip(
    "pinocchio", reason="the Panda needs the panda extra: pip install 'ftaic[panda]'"
)

from ftaic.diagnosis.calibration import calibration_key  # noqa: E402
from ftaic.errors import ConfigError  # noqa: E402
from ftaic.plants import plant_for  # noqa: E402
from ftaic.robots import make_robot  # noqa: E402
from ftaic.robots.pinocchio_robot import panda_urdf  # noqa: E402
from ftaic.sim.build import build_run  # noqa: E402
from ftaic.sim.reference_loop import run_batch  # noqa: E402

from .test_fast_path import assert_close, run_both  # noqa: E402
from .test_panda import load_panda, short_panda  # noqa: E402

ENCODERS = {"robot": {"gravity_compensation_from": "encoders"}}
#: measured: 3.1e-13 N·m (the finite difference of q̇ over dt, times M)
TORQUE_ABS = 1e-8
#: measured: max |q_encoders − q_true_angles| 2.5e-5 rad over 0.5 s (healthy, σ_q = 1 mrad)
HEALTHY_RAD = 1e-4
#: measured: 2.2e-16 rad, MuJoCo against the internal plant and the step loop against the
#: reference loop (0.5 s)
MUJOCO_RAD = 1e-12


def independent_gravity(q: np.ndarray) -> np.ndarray:
    """G(q) (K, 7) by Pinocchio on the Panda's URDF, fingers locked at 0, gravity −9.81 z."""
    full = pin.buildModelFromUrdf(str(panda_urdf()))
    locked = [full.getJointId(name) for name in ("panda_finger_joint1", "panda_finger_joint2")]
    model = pin.buildReducedModel(full, locked, pin.neutral(full))
    data = model.createData()
    return np.array([pin.computeGeneralizedGravity(model, data, qk).copy() for qk in q])


def plant_torque_error(r, b: int = 0) -> np.ndarray:
    """The torque the plant received beyond the command, δτ_k = τ_k − u_k (K − 1, 7), from
    trial b's record: Euler's q̇_{k+1} = q̇_k + dt q̈_k gives q̈_k, and the arm without gravity
    needs τ_k − G(q_k) = M q̈_k + C q̇_k + D q̇_k for it (with τ_k = u_k + G(ŷ_q,k): δτ_k =
    G(ŷ_q,k) − G(q_k), minus the gravity torque error the arm is left with)."""
    free = make_robot("panda", gravity_compensation=True)
    dt = float(r.t[1] - r.t[0])
    q, dq, u = r.q[b, :-1], r.dq[b, :-1], r.u[b, :-1]
    ddq = (r.dq[b, 1:] - dq) / dt
    return free.inverse_dynamics(q, dq, ddq) - u


@pytest.mark.parametrize(
    ("robot", "expected"),
    [
        ({"gravity_compensation": True, "gravity_compensation_from": "encoder"},
         "expected one of 'true_angles' or 'encoders'"),
        ({"gravity_compensation": False, "gravity_compensation_from": "encoders"},
         "expected it only with robot.gravity_compensation = true"),
    ],
)  # fmt: skip
def test_a_bad_source_is_one_line_naming_the_field(robot, expected):
    with pytest.raises(ConfigError) as err:
        load_panda("healthy").updated({"robot": robot})
    message = str(err.value)
    assert "\n" not in message and "robot.gravity_compensation_from" in message, message
    assert expected in message, message


def test_the_source_keys_the_calibration_and_the_default_keeps_the_old_key():
    """The encoders change the residuals (a new calibration); the default true_angles is the
    key of a scenario without the field (every shipped scenario's cache stays valid)."""
    s = load_panda("healthy")
    explicit = s.updated({"robot": {"gravity_compensation_from": "true_angles"}})
    assert calibration_key(explicit) == calibration_key(s)
    assert calibration_key(s.updated(ENCODERS)) != calibration_key(s)


def test_a_frozen_encoder_leaves_the_gravity_torque_error_at_the_frozen_angle():
    """Encoder of joint 2 frozen at 0.3 s while the arm moves: after it the plant receives
    u + G(y_frozen), so the arm is left with G(q) − G(y_frozen) (Pinocchio's, independently),
    and before it G(y_q) − G(q) of the noisy healthy reading."""
    s = short_panda("encoder_fault", ENCODERS)
    r = run_batch(build_run(s), [1], fdi_mode="off")
    err = plant_torque_error(r)
    y_q = r.y_q[0, :-1]
    assert np.ptp(y_q[300:, 1]) == 0.0 and np.ptp(r.q[0, 300:, 1]) > 1e-3  # frozen, moving
    expected = independent_gravity(y_q) - independent_gravity(r.q[0, :-1])
    assert np.abs(err - expected).max() <= TORQUE_ABS
    gravity_error = -err[300:]  # G(q) − G(y_frozen)
    assert np.abs(gravity_error).max() > 5.0  # N·m: measured 10.2 on joint 2


def test_healthy_encoders_move_the_arm_as_the_true_angles_do():
    """With healthy encoders the compensation's error is G(y_q) − G(q) ≈ G′(q)(y_q − q), of
    the order of |G′(q)| σ_q (σ_q = 1 mrad), and the motion stays close to the true-angle
    variant's (same seed: the same sensor noise)."""
    s = short_panda("healthy")
    true_angles = run_batch(build_run(s), [1], fdi_mode="off")
    encoders = run_batch(build_run(s.updated(ENCODERS)), [1], fdi_mode="off")
    err = plant_torque_error(encoders)
    q, y_q, h = encoders.q[0, :-1], encoders.y_q[0, :-1], 1e-6
    jac = np.stack([(independent_gravity(q + h * e) - independent_gravity(q - h * e)) / (2 * h)
                    for e in np.eye(7)], axis=-1)  # fmt: skip
    linear = np.einsum("kij,kj->ki", jac, y_q - q)
    assert np.abs(err - linear).max() <= 0.01 * np.abs(linear).max()  # measured 0.0023
    sigma_q = s.sensors.encoder.sigma
    scale = np.abs(jac).sum(axis=-1).max() * sigma_q  # |G′(q)| σ_q, N·m
    assert 0.5 * scale < np.abs(err).max() < 5 * scale  # measured 0.116 N·m, 2.5 × scale
    gap = np.abs(encoders.q - true_angles.q).max()
    assert 0.0 < gap <= HEALTHY_RAD, gap


@pytest.mark.parametrize("which", ["encoder_fault", "camera_fault"])
def test_the_compiled_path_equals_the_reference_with_encoder_compensation(which):
    """States within 1e-9 (test_fast_path's tolerances), a freeze and an encoder dropout
    (the servo holds the last finite reading) included."""
    dropout = [{"sensor": "encoder", "kind": "dropout", "channels": [1, 3], "t_start": 0.25,
                "t_end": 0.35}]  # fmt: skip
    faults = {"faults": dropout} if which == "camera_fault" else {}
    setup = build_run(short_panda(which, {**ENCODERS, **faults}))
    ref, fast = run_both(setup, [1, 2], fdi_mode="off")
    assert np.isfinite(ref.q).all() and np.ptp(ref.q[0, :, 1]) > 1e-3
    assert_close("q (encoders)", ref.q, fast.q, 1e-9)


def test_the_true_angle_variant_is_the_plant_without_gravity():
    """gravity_compensation = true alone keeps its meaning: the plant is the arm without
    gravity and nothing is added to the command."""
    s = short_panda("healthy")
    plant = plant_for(s, build_run(s).robot)
    assert np.all(plant.robot.gravity_torque(np.asarray(s.robot.q0)) == 0.0)  # type: ignore[attr-defined]
    compensated = plant_for(s.updated(ENCODERS), build_run(s).robot)
    assert np.abs(compensated.robot.gravity_torque(np.asarray(s.robot.q0))).max() > 1.0  # type: ignore[attr-defined]


def test_the_mujoco_plant_and_the_step_loop_compensate_from_the_encoders():
    """MuJoCo with gravity on and the servo's G(ŷ_q) added: the reference loop agrees with the
    internal plant, the step loop (``step_loop``) with the reference loop; a gravity-free
    MuJoCo plant is refused by the step loop in one line."""
    pytest.importorskip("mujoco", reason="the MuJoCo plant needs mujoco: pip install mujoco")
    from ftaic.control import UAICStepper
    from ftaic.plants.mujoco_plant import MujocoPlant
    from ftaic.sim.mujoco_loop import step_loop

    internal = short_panda("encoder_fault", {**ENCODERS, "simulation": {
        "duration": 0.5, "integrator": "semi_implicit"}})  # fmt: skip
    on_mujoco = internal.updated({"plant": {"engine": "mujoco"}})
    ref = run_batch(build_run(internal), [1], fdi_mode="off")
    mj = run_batch(build_run(on_mujoco), [1], fdi_mode="off")
    assert np.abs(mj.q - ref.q).max() <= MUJOCO_RAD
    setup = build_run(on_mujoco)
    stepped = step_loop(on_mujoco, UAICStepper.from_scenario(on_mujoco),
                        plant_for(on_mujoco, setup.robot))  # type: ignore[arg-type]  # fmt: skip
    assert np.abs(stepped.q - mj.q[0]).max() <= MUJOCO_RAD
    free = MujocoPlant.for_robot(setup.robot, 0.001, "semi_implicit")
    with pytest.raises(ConfigError, match="needs a plant with gravity"):
        step_loop(on_mujoco, UAICStepper.from_scenario(on_mujoco), free)


def test_a_missing_reading_holds_the_last_finite_one():
    """ŷ_q: q_0 before any reading, then each finite channel of the step's reading; a NaN
    channel (a dropout) keeps the last finite value, so G is taken there."""
    from ftaic.plants.gravity import encoder_gravity

    s = load_panda("healthy").updated(ENCODERS)
    q0 = np.asarray(s.robot.q0)[None]
    servo = encoder_gravity(s.robot, make_robot("panda", gravity_compensation=True), q0)
    assert servo is not None
    nothing = np.full_like(q0, np.nan)
    np.testing.assert_allclose(servo.torque(nothing), independent_gravity(q0), atol=1e-12)
    first = q0 + 0.1
    np.testing.assert_allclose(servo.torque(first), independent_gravity(first), atol=1e-12)
    missing = first + 0.2
    missing[0, [1, 3]] = np.nan
    held = np.where(np.isnan(missing), first, missing)
    np.testing.assert_allclose(servo.torque(missing), independent_gravity(held), atol=1e-12)
    np.testing.assert_array_equal(servo.held, held)
    assert encoder_gravity(load_panda("healthy").robot, servo.robot, q0) is None
