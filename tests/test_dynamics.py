"""Dynamics of the planar 2-DOF arm (docs/conventions.md#the-planar-arm) checked against
independent references.

* An independent MuJoCo model of the same arm, generated from the parameter table, must give the
  same q̈, M(q), C(q, q̇) q̇ + G(q), D q̇, end-effector position and Jacobian.
* Energy balance: without damping the change of energy equals the work of the applied torque
  (checks C against M, and G against the potential).
* Linear algebra, batching, and the integrators of docs/conventions.md#plant-integrators.
"""

from __future__ import annotations

import dataclasses

import hypothesis.strategies as st
import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis.extra import numpy as hnp

from ftaic.errors import NumericalError
from ftaic.robots.base import cholesky_solve
from ftaic.robots.integrators import euler_step, rk4_step, semi_implicit_step
from ftaic.robots.planar2dof import PRESETS, Planar2DOF, Planar2DOFParameters

# ----------------------------------------------------------------------------------------------
# 1. Independent MuJoCo model
# ----------------------------------------------------------------------------------------------

#: principal inertia about each link's long axis (x): tiny but positive. The third principal
#: inertia (about z) equals I_iz so that MuJoCo's triangle inequality A + B ≥ C holds (a slender
#: rod); neither enters planar motion, where the angular velocity is always along the joint axis.
TINY_INERTIA = 1e-6


def mujoco_xml(p: Planar2DOFParameters) -> str:
    """MJCF of the arm: hinges about −y, so a positive q turns the link from +x towards +z.

    A rotation by θ about +y maps x to (cos θ, 0, −sin θ); about −y it maps x to
    (cos θ, 0, sin θ), which is the convention of docs/conventions.md#units-and-angles
    (angles from the horizontal, z up).
    """
    return f"""
<mujoco model="planar2dof_reference">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option gravity="0 0 {-p.g!r}" integrator="RK4">
    <flag contact="disable" constraint="disable"/>
  </option>
  <worldbody>
    <body name="link1" pos="0 0 0">
      <joint name="j1" type="hinge" axis="0 -1 0" pos="0 0 0" damping="{p.d1!r}"
             armature="0" frictionloss="0" limited="false"/>
      <inertial pos="{p.Lg1!r} 0 0" mass="{p.m1!r}"
                diaginertia="{TINY_INERTIA!r} {p.I1z!r} {p.I1z!r}"/>
      <body name="link2" pos="{p.L1!r} 0 0">
        <joint name="j2" type="hinge" axis="0 -1 0" pos="0 0 0" damping="{p.d2!r}"
               armature="0" frictionloss="0" limited="false"/>
        <inertial pos="{p.Lg2!r} 0 0" mass="{p.m2!r}"
                  diaginertia="{TINY_INERTIA!r} {p.I2z!r} {p.I2z!r}"/>
        <site name="ee" pos="{p.L2!r} 0 0"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def mujoco_reference(model: mujoco.MjModel, data: mujoco.MjData, q, dq, u) -> dict:
    """Everything MuJoCo computes at one state (q, q̇) under the joint torque u."""
    data.qpos[:] = q
    data.qvel[:] = dq
    data.qfrc_applied[:] = u
    data.ctrl[:] = 0.0
    mujoco.mj_forward(model, data)
    mass = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, mass)
    site = model.site("ee").id
    jacp = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jacp, None, site)
    return {
        "qacc": data.qacc.copy(),
        "mass": mass,
        "bias": data.qfrc_bias.copy(),  # C q̇ + G (damping is not part of it)
        "passive": data.qfrc_passive.copy(),  # −D q̇
        "site": data.site_xpos[site].copy(),
        "jacp": jacp,
    }


@pytest.fixture(params=sorted(PRESETS), ids=lambda name: f"preset={name}")
def arm_and_mujoco(request):
    robot = Planar2DOF.from_preset(request.param)
    model = mujoco.MjModel.from_xml_string(mujoco_xml(robot.params))
    return robot, model, mujoco.MjData(model)


def test_mujoco_model_is_the_arm_of_the_table(arm_and_mujoco):
    """The generated model has exactly the table's inertial data and no extra terms."""
    robot, model, _ = arm_and_mujoco
    p = robot.params
    assert model.nq == model.nv == 2
    np.testing.assert_array_equal(model.body_mass[1:], [p.m1, p.m2])
    np.testing.assert_array_equal(model.body_inertia[1:, 1], [p.I1z, p.I2z])
    np.testing.assert_array_equal(model.body_ipos[1:, 0], [p.Lg1, p.Lg2])
    np.testing.assert_array_equal(model.dof_damping, [p.d1, p.d2])
    np.testing.assert_array_equal(model.dof_armature, [0.0, 0.0])
    np.testing.assert_array_equal(model.dof_frictionloss, [0.0, 0.0])
    np.testing.assert_array_equal(model.opt.gravity, [0.0, 0.0, -p.g])


def test_mujoco_qpos_equals_our_q(arm_and_mujoco):
    """Hanging straight down at q = [−π/2, 0], horizontal at 0, and x–z forward kinematics."""
    robot, model, data = arm_and_mujoco
    p = robot.params
    zero = np.zeros(2)
    down = mujoco_reference(model, data, [-np.pi / 2, 0.0], zero, zero)["site"]
    np.testing.assert_allclose(down, [0.0, 0.0, -(p.L1 + p.L2)], rtol=0, atol=1e-12)
    flat = mujoco_reference(model, data, [0.0, 0.0], zero, zero)["site"]
    np.testing.assert_allclose(flat, [p.L1 + p.L2, 0.0, 0.0], rtol=0, atol=1e-12)
    up = mujoco_reference(model, data, [0.0, np.pi / 2], zero, zero)["site"]
    np.testing.assert_allclose(up, [p.L1, 0.0, p.L2], rtol=0, atol=1e-12)


N_STATES = 200


def random_states(seed: int, count: int):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, size=(count, 2))
    dq = rng.uniform(-6.0, 6.0, size=(count, 2))
    u = rng.uniform(-80.0, 80.0, size=(count, 2))
    return q, dq, u


def test_forward_dynamics_matches_mujoco(arm_and_mujoco):
    robot, model, data = arm_and_mujoco
    q, dq, u = random_states(seed=20240611, count=N_STATES)
    ref = [mujoco_reference(model, data, q[i], dq[i], u[i]) for i in range(N_STATES)]

    ours_ddq = robot.forward_dynamics(q, dq, u)
    ours_mass = robot.mass_matrix(q)
    ours_cg = np.einsum("bij,bj->bi", robot.coriolis_matrix(q, dq), dq) + robot.gravity_torque(q)
    ours_damp = dq @ robot.damping_matrix().T
    ours_ee = robot.end_effector_position(q)
    ours_jac = robot.end_effector_jacobian(q)

    mj = {key: np.stack([r[key] for r in ref]) for key in ref[0]}
    np.testing.assert_allclose(ours_ddq, mj["qacc"], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(ours_mass, mj["mass"], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(ours_cg, mj["bias"], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(-ours_damp, mj["passive"], rtol=1e-6, atol=1e-9)
    # the whole bias torque C q̇ + D q̇ + G of our model, as MuJoCo splits it
    np.testing.assert_allclose(
        robot.bias_torque(q, dq), mj["bias"] - mj["passive"], rtol=1e-6, atol=1e-9
    )
    np.testing.assert_allclose(ours_ee, mj["site"][:, [0, 2]], rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(mj["site"][:, 1], 0.0, atol=1e-12)
    np.testing.assert_allclose(ours_jac, mj["jacp"][:, [0, 2], :], rtol=1e-6, atol=1e-12)


def test_gravity_matches_mujoco_at_rest(arm_and_mujoco):
    """At q̇ = 0 MuJoCo's bias force is G alone: isolates G from C."""
    robot, model, data = arm_and_mujoco
    q, _, _ = random_states(seed=7, count=N_STATES)
    zero = np.zeros(2)
    mj_g = np.stack([mujoco_reference(model, data, qi, zero, zero)["bias"] for qi in q])
    np.testing.assert_allclose(robot.gravity_torque(q), mj_g, rtol=1e-6, atol=1e-9)
    # hanging straight down is an equilibrium
    np.testing.assert_allclose(robot.gravity_torque(np.array([-np.pi / 2, 0.0])), 0.0, atol=1e-12)


# ----------------------------------------------------------------------------------------------
# 2. Energy balance without damping
# ----------------------------------------------------------------------------------------------

#: Each energy run is 10 s at dt = 1 ms (10 000 RK4 steps, ≈ 4.5 s). dt = 0.1 ms would take
#: ≈ 45 s per run (≈ 0.45 ms per batched RK4 step); it is not needed because the work per step
#: is computed exactly (below), so the only error left is RK4's truncation error.
ENERGY_DT = 1e-3
ENERGY_T = 10.0
ENERGY_BATCH = 4


def smooth_torque(seed: int, batch: int, amplitude: float):
    """u(t) = Σ_j a_j sin(ω_j t + φ_j) per trial and joint, seeded; returns a function of t."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(0.2, 1.0, size=(3, batch, 2)) * amplitude / 3
    w = rng.uniform(0.3, 3.0, size=(3, batch, 2))
    phi = rng.uniform(0.0, 2 * np.pi, size=(3, batch, 2))
    return lambda t: np.sum(a * np.sin(w * t + phi), axis=0)


def energy_balance(robot: Planar2DOF, energy, seed: int, amplitude: float):
    """Integrate with RK4 and return E_k − E_0, the exact work and the trapezoid work."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, size=(ENERGY_BATCH, 2))
    dq = rng.uniform(-1.0, 1.0, size=(ENERGY_BATCH, 2))
    torque = smooth_torque(seed + 1, ENERGY_BATCH, amplitude)
    steps = round(ENERGY_T / ENERGY_DT)
    e0 = energy(q, dq)
    delta_e = np.empty((steps, ENERGY_BATCH))
    work_exact = np.empty((steps, ENERGY_BATCH))
    work_trapz = np.empty((steps, ENERGY_BATCH))
    w_exact = np.zeros(ENERGY_BATCH)
    w_trapz = np.zeros(ENERGY_BATCH)
    for k in range(steps):
        u = torque(k * ENERGY_DT)  # held constant over step k
        q_next, dq_next = rk4_step(robot, q, dq, u, ENERGY_DT)
        # With u constant over the step, ∫ q̇ᵀu dt = uᵀ (q_{k+1} − q_k) exactly.
        w_exact += np.sum(u * (q_next - q), axis=-1)
        w_trapz += 0.5 * ENERGY_DT * np.sum(u * (dq + dq_next), axis=-1)
        q, dq = q_next, dq_next
        delta_e[k] = energy(q, dq) - e0
        work_exact[k] = w_exact
        work_trapz[k] = w_trapz
    return delta_e, work_exact, work_trapz


def relative_balance_error(delta_e, work):
    """max_k |ΔE_k − W_k| over the range of the energy excursion, per trial."""
    scale = np.max(np.abs(delta_e), axis=0)
    return np.max(np.abs(delta_e - work), axis=0) / scale


def test_kinetic_energy_change_equals_work_without_damping_and_gravity():
    robot = Planar2DOF(Planar2DOFParameters(d1=0.0, d2=0.0, g=0.0))
    delta_e, work_exact, work_trapz = energy_balance(
        robot, robot.kinetic_energy, seed=11, amplitude=6.0
    )
    # the test is meaningful only if the torque really changes the energy
    assert np.all(np.max(np.abs(delta_e), axis=0) > 0.5)
    assert np.max(relative_balance_error(delta_e, work_exact)) < 1e-3
    assert np.max(relative_balance_error(delta_e, work_trapz)) < 1e-3
    # the exact work leaves only RK4's truncation error: far below the requested 1e-3
    assert np.max(relative_balance_error(delta_e, work_exact)) < 1e-7


def test_total_energy_change_equals_work_with_gravity_without_damping():
    robot = Planar2DOF(Planar2DOFParameters(d1=0.0, d2=0.0))

    def total_energy(q, dq):
        return robot.kinetic_energy(q, dq) + robot.potential_energy(q)

    delta_e, work_exact, work_trapz = energy_balance(robot, total_energy, seed=12, amplitude=20.0)
    assert np.all(np.max(np.abs(delta_e), axis=0) > 0.5)
    assert np.max(relative_balance_error(delta_e, work_exact)) < 1e-3
    assert np.max(relative_balance_error(delta_e, work_trapz)) < 1e-3
    assert np.max(relative_balance_error(delta_e, work_exact)) < 1e-7


def test_potential_energy_gradient_is_gravity_torque():
    robot = Planar2DOF()
    q, _, _ = random_states(seed=3, count=50)
    h = 1e-6
    grad = np.stack(
        [
            (robot.potential_energy(q + h * e) - robot.potential_energy(q - h * e)) / (2 * h)
            for e in np.eye(2)
        ],
        -1,
    )
    np.testing.assert_allclose(grad, robot.gravity_torque(q), rtol=1e-7, atol=1e-7)


def test_mass_matrix_derivative_minus_twice_coriolis_is_skew():
    """Ṁ − 2C is skew-symmetric (the structural property behind energy conservation)."""
    robot = Planar2DOF()
    q, dq, _ = random_states(seed=5, count=50)
    h = 1e-6
    m_dot = (robot.mass_matrix(q + h * dq) - robot.mass_matrix(q - h * dq)) / (2 * h)
    n = m_dot - 2 * robot.coriolis_matrix(q, dq)
    np.testing.assert_allclose(n, -np.swapaxes(n, -1, -2), rtol=0, atol=1e-7)


# ----------------------------------------------------------------------------------------------
# 3. Cholesky solve
# ----------------------------------------------------------------------------------------------


@st.composite
def spd_systems(draw):
    n = draw(st.integers(1, 6))
    lead = draw(hnp.array_shapes(min_dims=0, max_dims=2, min_side=1, max_side=4))
    finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False, width=64)
    a = draw(hnp.arrays(np.float64, (*lead, n, n), elements=finite))
    rhs = draw(hnp.arrays(np.float64, (*lead, n), elements=st.floats(-100.0, 100.0, width=64)))
    matrix = a @ np.swapaxes(a, -1, -2) + 0.5 * np.eye(n)  # SPD, λ_min ≥ 0.5
    return matrix, rhs


@settings(max_examples=300, deadline=None)
@given(spd_systems())
def test_cholesky_solve_equals_numpy_solve(system):
    matrix, rhs = system
    x = cholesky_solve(matrix, rhs)
    expected = np.linalg.solve(matrix, rhs[..., None])[..., 0]
    assert x.shape == rhs.shape
    scale = max(1.0, float(np.max(np.abs(expected), initial=0.0)))
    np.testing.assert_allclose(x, expected, rtol=1e-9, atol=1e-9 * scale)


def test_cholesky_solve_batched_stack():
    rng = np.random.default_rng(2)
    a = rng.normal(size=(64, 3, 3))
    matrix = a @ np.swapaxes(a, -1, -2) + 0.1 * np.eye(3)
    rhs = rng.normal(size=(64, 3))
    expected = np.linalg.solve(matrix, rhs[..., None])[..., 0]
    np.testing.assert_allclose(cholesky_solve(matrix, rhs), expected, rtol=1e-10, atol=1e-10)


def test_cholesky_solve_rejects_indefinite_matrix():
    with pytest.raises(NumericalError):
        cholesky_solve(np.array([[1.0, 2.0], [2.0, 1.0]]), np.ones(2))


# ----------------------------------------------------------------------------------------------
# 4. Batched calls equal per-sample calls
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_batched_calls_equal_per_sample_calls(preset):
    robot = Planar2DOF.from_preset(preset)
    q, dq, u = random_states(seed=99, count=5)
    assert q.shape == (5, 2)
    cases = {
        "mass_matrix": (robot.mass_matrix, (q,)),
        "coriolis_matrix": (robot.coriolis_matrix, (q, dq)),
        "gravity_torque": (robot.gravity_torque, (q,)),
        "forward_dynamics": (robot.forward_dynamics, (q, dq, u)),
        "bias_torque": (robot.bias_torque, (q, dq)),
        "end_effector_position": (robot.end_effector_position, (q,)),
        "end_effector_jacobian": (robot.end_effector_jacobian, (q,)),
        "kinetic_energy": (robot.kinetic_energy, (q, dq)),
        "potential_energy": (robot.potential_energy, (q,)),
    }
    for name, (fn, args) in cases.items():
        batched = fn(*args)
        looped = np.stack([fn(*(arg[i] for arg in args)) for i in range(5)])
        assert batched.shape == looped.shape, name
        np.testing.assert_allclose(batched, looped, rtol=1e-13, atol=1e-13, err_msg=name)
        # and two leading axes, (B1, B2, n)
        args2 = tuple(arg.reshape(1, 5, 2) for arg in args)
        np.testing.assert_allclose(
            fn(*args2)[0], batched, rtol=1e-13, atol=1e-13, err_msg=f"{name} (1, 5, 2)"
        )


def test_inverse_dynamics_inverts_forward_dynamics():
    robot = Planar2DOF()
    q, dq, u = random_states(seed=4, count=50)
    ddq = robot.forward_dynamics(q, dq, u)
    np.testing.assert_allclose(robot.inverse_dynamics(q, dq, ddq), u, rtol=1e-10, atol=1e-9)


# ----------------------------------------------------------------------------------------------
# 5. Integrators (docs/conventions.md#plant-integrators)
# ----------------------------------------------------------------------------------------------


def reference_acceleration(robot: Planar2DOF, q, dq, u):
    """q̈ = M⁻¹(u − C q̇ − D q̇ − G) written out independently with numpy.linalg.solve."""
    mass = robot.mass_matrix(q)
    rhs = (
        u
        - np.einsum("...ij,...j->...i", robot.coriolis_matrix(q, dq), dq)
        - dq @ robot.damping_matrix().T
        - robot.gravity_torque(q)
    )
    return np.linalg.solve(mass, rhs[..., None])[..., 0]


def test_euler_step_is_spec_euler_with_old_velocity():
    robot = Planar2DOF()
    q, dq, u = random_states(seed=21, count=20)
    dt = 1e-3
    q_next, dq_next = euler_step(robot, q, dq, u, dt)
    np.testing.assert_array_equal(q_next, q + dt * dq)  # old velocity, exactly
    ddq = reference_acceleration(robot, q, dq, u)
    np.testing.assert_allclose(dq_next, dq + dt * ddq, rtol=1e-12, atol=1e-12)


def test_semi_implicit_step_uses_new_velocity():
    robot = Planar2DOF()
    q, dq, u = random_states(seed=22, count=20)
    dt = 1e-3
    q_next, dq_next = semi_implicit_step(robot, q, dq, u, dt)
    ddq = reference_acceleration(robot, q, dq, u)
    np.testing.assert_allclose(dq_next, dq + dt * ddq, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(q_next, q + dt * dq_next)
    # and it differs from Euler's position update by dt² q̈
    q_euler, _ = euler_step(robot, q, dq, u, dt)
    np.testing.assert_allclose(q_next - q_euler, dt * dt * ddq, rtol=1e-6, atol=1e-15)


def integrate(step, robot, q, dq, u, dt, t_end):
    for _ in range(round(t_end / dt)):
        q, dq = step(robot, q, dq, u, dt)
    return np.concatenate([q, dq], -1)


@pytest.mark.parametrize(
    "params",
    [Planar2DOFParameters(), Planar2DOFParameters(d1=0.0, d2=0.0)],
    ids=["damped", "undamped"],
)
def test_rk4_converges_at_fourth_order(params):
    robot = Planar2DOF(params)
    rng = np.random.default_rng(31)
    q0 = rng.uniform(-np.pi, np.pi, size=(4, 2))
    dq0 = rng.uniform(-2.0, 2.0, size=(4, 2))
    u = rng.uniform(-30.0, 30.0, size=(4, 2))  # constant: no input-sampling error
    t_end, dt = 0.2, 2e-3
    reference = integrate(rk4_step, robot, q0, dq0, u, dt / 16, t_end)
    err_dt = np.max(np.abs(integrate(rk4_step, robot, q0, dq0, u, dt, t_end) - reference))
    err_half = np.max(np.abs(integrate(rk4_step, robot, q0, dq0, u, dt / 2, t_end) - reference))
    ratio = err_dt / err_half
    assert err_half > 1e-13  # above round-off, so the ratio means something
    assert 10.0 < ratio < 24.0, ratio
    # for contrast, Euler is first order (ratio ≈ 2)
    e_dt = np.max(np.abs(integrate(euler_step, robot, q0, dq0, u, dt, t_end) - reference))
    e_half = np.max(np.abs(integrate(euler_step, robot, q0, dq0, u, dt / 2, t_end) - reference))
    assert 1.6 < e_dt / e_half < 2.5


# ----------------------------------------------------------------------------------------------
# 6. λ_max(JᵀJ) bound of the step-stability check (docs/conventions.md#stability-of-the-belief-step)
# ----------------------------------------------------------------------------------------------


def brute_force_gram_max(robot: Planar2DOF, points: int = 181) -> float:
    grid = np.linspace(-np.pi, np.pi, points)
    q1, q2 = np.meshgrid(grid, grid, indexing="ij")
    q = np.stack([q1.ravel(), q2.ravel()], -1)
    jac = robot.end_effector_jacobian(q)
    return float(np.linalg.eigvalsh(np.swapaxes(jac, -1, -2) @ jac).max())


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_max_task_jacobian_gram_eigenvalue(preset):
    robot = Planar2DOF.from_preset(preset)
    p = robot.params
    value = robot.max_task_jacobian_gram_eigenvalue()
    assert 5.2 <= value <= 5.3
    # brute force over both joints (an odd number of points contains q2 = 0, the maximiser)
    brute = brute_force_gram_max(robot)
    np.testing.assert_allclose(value, brute, rtol=1e-12)
    # verified, not assumed: at q2 = 0, JᵀJ has rank one with eigenvalue (L1 + L2)² + L2²
    np.testing.assert_allclose(value, (p.L1 + p.L2) ** 2 + p.L2**2, rtol=1e-12)
    # and it bounds λ_max(JᵀJ) at random configurations
    rng = np.random.default_rng(41)
    q = rng.uniform(-10.0, 10.0, size=(10_000, 2))
    jac = robot.end_effector_jacobian(q)
    assert np.linalg.eigvalsh(np.swapaxes(jac, -1, -2) @ jac).max() <= value * (1 + 1e-12)


def test_end_effector_jacobian_matches_finite_differences():
    robot = Planar2DOF()
    q, _, _ = random_states(seed=8, count=50)
    h = 1e-6
    fd = np.stack(
        [
            (robot.end_effector_position(q + h * e) - robot.end_effector_position(q - h * e))
            / (2 * h)
            for e in np.eye(2)
        ],
        -1,
    )
    np.testing.assert_allclose(robot.end_effector_jacobian(q), fd, rtol=1e-7, atol=1e-8)


def test_parameters_are_frozen_defaults_of_spec():
    p = Planar2DOFParameters()
    assert dataclasses.astuple(p) == (
        1.0209,
        1.0218,
        2.1368,
        2.2418,
        1.0446,
        1.0111,
        0.5451,
        0.5075,
        9.81,
        101.519,
        103.8566,
    )
    assert PRESETS["heavy"] == dataclasses.replace(p, m1=5.1368, m2=5.2418)
