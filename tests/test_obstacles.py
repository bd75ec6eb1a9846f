"""Real collisions (issue #15 item 4, docs/urdf.md#obstacles): ``[[obstacles]]`` in MuJoCo's
scene push the arm back through contacts, touch nothing else of the plant, and the per-run
diagnosis reports the contact as a disturbance, never as a sensor fault."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pinocchio", reason="URDF arms need the panda extra: pip install 'ftaic[panda]'")
mujoco = pytest.importorskip("mujoco", reason="the MuJoCo plant needs mujoco: pip install mujoco")

from ftaic.diagnosis.calibration import calibration_key, healthy_scenario  # noqa: E402
from ftaic.errors import ConfigError  # noqa: E402
from ftaic.plants.mujoco_plant import MujocoPlant, obstacle_name  # noqa: E402
from ftaic.robots import robot_from_section  # noqa: E402
from ftaic.scenario import Scenario, load_scenario  # noqa: E402

from .conftest import SCENARIOS  # noqa: E402

SEEDS = list(range(1, 21))


@pytest.fixture(scope="module")
def scene() -> Scenario:
    return load_scenario(SCENARIOS / "ur5_obstacle.toml")


def plant_of(s: Scenario) -> MujocoPlant:
    return MujocoPlant.for_scenario(s, robot_from_section(s.robot))


def sphere_at(s: Scenario, q: np.ndarray, radius: float = 0.03) -> Scenario:
    """The scene with one sphere centred on the end effector at q."""
    centre = robot_from_section(s.robot).end_effector_position(q)
    return s.updated({"obstacles": [{"shape": "sphere", "position": centre.tolist(),
                                     "size": [radius]}]})  # fmt: skip


def test_the_shipped_scene_has_its_sphere_and_only_arm_obstacle_contacts(scene):
    plant = plant_of(scene)
    geom = mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_GEOM, obstacle_name(0))
    assert plant.model.geom_type[geom] == mujoco.mjtGeom.mjGEOM_SPHERE
    np.testing.assert_allclose(plant.model.geom_pos[geom], scene.obstacles[0].position)
    assert plant.model.geom_size[geom][0] == scene.obstacles[0].size[0]
    arm = np.arange(plant.model.ngeom) != geom
    assert (plant.model.geom_contype[arm] == 1).all() and (plant.model.geom_conaffinity[arm] == 0).all()
    assert not plant.model.jnt_limited.any(), "joint limits stay off, as on the internal plant"


def test_a_box_is_turned_by_its_rpy(scene):
    s = scene.updated({"obstacles": [{"shape": "box", "position": [0.5, 0.0, 0.2],
                                      "size": [0.1, 0.05, 0.02], "rpy": [0.0, 0.0, np.pi / 2]}]})  # fmt: skip
    plant = plant_of(s)
    mujoco.mj_kinematics(plant.model, plant.data)
    geom = mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_GEOM, obstacle_name(0))
    yaw = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(plant.data.geom_xmat[geom].reshape(3, 3), yaw, atol=1e-12)
    np.testing.assert_allclose(plant.model.geom_size[geom], [0.1, 0.05, 0.02])


def test_an_arm_at_rest_touches_nothing_without_an_obstacle_in_reach(scene):
    """No self-collision: the UR5's adjacent links overlap at q0, yet no contact."""
    far = scene.updated({"obstacles": [{"shape": "sphere", "position": [3.0, 3.0, 3.0],
                                        "size": [0.1]}]})  # fmt: skip
    plant = plant_of(far)
    q0 = np.asarray(far.robot.q0)
    plant.observe(q0, np.zeros_like(q0))
    plant.advance(np.zeros_like(q0))
    assert plant.data.ncon == 0 and plant.contact_force() == 0.0


def test_an_untouched_obstacle_changes_no_step(scene):
    """Contacts on but none made: the same steps as the scene without obstacles."""
    free = plant_of(scene.updated({"obstacles": [], "plant": {"engine": "mujoco"}}))
    far = plant_of(scene.updated({"obstacles": [{"shape": "box", "position": [3.0, 0.0, 0.0],
                                                 "size": [0.1, 0.1, 0.1]}]}))  # fmt: skip
    rng = np.random.default_rng(0)
    for _ in range(20):
        q, dq, u = rng.uniform(-1, 1, (3, 6))
        for a, b in zip(free.step_one(q, dq, u), far.step_one(q, dq, u), strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_an_obstacle_pushes_back_and_a_step_has_no_memory(scene):
    """The wrist driven into a sphere at its end effector: a contact force, and the push
    stopped; the same step repeated after another one is identical (no warm start)."""
    q0 = np.asarray(scene.robot.q0)
    plant = plant_of(sphere_at(scene, q0))
    dq = np.full(6, 0.5)
    q1, dq1 = plant.step_one(q0, dq, np.zeros(6))
    assert plant.data.ncon > 0 and plant.contact_force() > 0.0
    free = plant_of(scene.updated({"obstacles": []}))
    _, dq_free = free.step_one(q0, dq, np.zeros(6))
    assert np.linalg.norm(dq1) < np.linalg.norm(dq_free)
    plant.step_one(q0 + 0.3, -dq, np.ones(6))
    again = plant.step_one(q0, dq, np.zeros(6))
    np.testing.assert_array_equal(again[0], q1)
    np.testing.assert_array_equal(again[1], dq1)


def test_the_closed_loop_runs_into_an_obstacle(scene):
    """simulate (the reference path, MuJoCo in step 6): 0.3 s toward the first goal with a
    sphere on the end effector's path stops the arm short of where it goes in free space."""
    from ftaic.simulation import simulate

    short = scene.updated({"simulation": {"duration": 0.3}, "fdi": {"enabled": False},
                           "targets": [scene.targets[0].model_dump()]})  # fmt: skip
    free = simulate(short.updated({"obstacles": []}))
    ahead = free.q[150]  # where the free arm is at 0.15 s: the sphere sits at its wrist
    blocked = simulate(sphere_at(short, ahead, radius=0.02))
    moved = np.linalg.norm(free.q[-1] - free.q[0]), np.linalg.norm(blocked.q[-1] - blocked.q[0])
    print(f"moved {moved[0]:.3f} rad free, {moved[1]:.3f} rad with the sphere")
    assert moved[1] < 0.9 * moved[0], moved
    # the push is recorded and written to trajectory.csv; a scene without obstacles has none
    force = blocked.contact_force
    assert force is not None and force[0] == 0.0 and force.max() > 1.0, force
    assert free.contact_force is None and "contact_force" not in free.to_frame()
    frame = blocked.to_frame()
    assert frame.columns[-1] == "contact_force"
    assert np.array_equal(frame["contact_force"].to_numpy(), force)


@pytest.mark.parametrize(
    ("change", "field"),
    [({"plant": {"engine": "internal"}}, "obstacles[0]"),
     ({"obstacles": [{"shape": "box", "position": [0.5, 0.0, 0.2], "size": [0.1]}]},
      "obstacles[0].size"),
     ({"obstacles": [{"shape": "sphere", "position": [0.5, 0.0, 0.2], "size": [0.1, 0.1]}]},
      "obstacles[0].size"),
     ({"obstacles": [{"shape": "cone", "position": [0.5, 0.0, 0.2], "size": [0.1]}]},
      "obstacles[0].shape"),
     ({"obstacles": [{"shape": "sphere", "position": [0.5, 0.0], "size": [0.1]}]},
      "obstacles[0].position")],
)  # fmt: skip
def test_a_bad_obstacle_is_one_line_naming_its_field(scene, change, field):
    with pytest.raises(ConfigError) as err:
        scene.updated(change)
    message = str(err.value)
    assert field in message and "\n" not in message, message


def test_calibration_runs_have_no_obstacles_and_the_key_ignores_them(scene):
    """With the disturbance rule (the default) the calibration is the healthy arm's without
    obstacles; with the rule off they stay in its runs and in its key (calibrated on the
    plant, the field's default)."""
    on_plant = scene.updated({"plant": {"calibrate_on": "plant"}})
    assert healthy_scenario(on_plant).obstacles == []
    empty = on_plant.updated({"obstacles": []})
    assert calibration_key(on_plant) == calibration_key(empty)
    off = {"fdi": {"disturbance": {"enabled": False}}}
    assert calibration_key(on_plant.updated(off)) != calibration_key(empty.updated(off))
    assert healthy_scenario(on_plant.updated(off)).obstacles == scene.obstacles


def test_a_scene_calibrated_on_the_model_shares_the_internal_twins_calibration(scene):
    """plant.calibrate_on = "model": the healthy runs on the internal plant without
    obstacles, under the key of the same scenario on the internal plant (one cache)."""
    twin = scene.updated({"plant": {"engine": "internal"}, "obstacles": []})
    on_model = scene.updated({"plant": {"calibrate_on": "model"},
                              "fdi": {"disturbance": {"enabled": False}}})  # fmt: skip
    healthy = healthy_scenario(on_model)
    assert healthy.plant.engine == "internal" and healthy.obstacles == []
    assert calibration_key(on_model) == calibration_key(
        twin.updated({"fdi": {"disturbance": {"enabled": False}}}))
    assert calibration_key(scene.updated({"plant": {"calibrate_on": "model"}})) == calibration_key(twin)
    on_plant = scene.updated({"plant": {"calibrate_on": "plant"}})
    assert calibration_key(on_plant) != calibration_key(twin), "on MuJoCo: a calibration of its own"


@pytest.mark.slow
def test_a_collision_is_reported_as_a_disturbance_never_a_sensor_fault(scene):
    """Issue #15's acceptance on 20 seeds: the UR5 on MuJoCo runs into the sphere; ≥ 19/20
    runs report a disturbance within 50 ms of the first contact, 0/20 isolate a sensor. The
    step API's detector is calibrated on the controller's model (``plant.calibrate_on``)."""
    from ftaic.control import UAICStepper
    from ftaic.sim.mujoco_loop import step_loop

    ctrl, plant = UAICStepper.from_scenario(scene), plant_of(scene)  # calibrate_on = "model"
    reported, isolated, late = 0, 0, []
    for seed in SEEDS:
        r = step_loop(scene, ctrl, plant, seed, diagnose_every_step=True)
        assert r.contact_force is not None and r.disturbance is not None
        onset = int(np.flatnonzero(r.contact_force > 0)[0])
        first = np.flatnonzero(r.disturbance)
        in_time = first.size > 0 and onset <= first[0] <= onset + 50
        reported += in_time
        late += [] if in_time else [(seed, onset, first[:1].tolist())]
        isolated += bool(r.isolations)
    print(f"obstacle: {reported}/20 disturbances within 50 ms, {isolated}/20 isolations, late {late}")
    assert reported >= 19 and isolated == 0
