"""The UKF baseline: against filterpy, its numba twins, and the calibration of its NIS test."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from dataclasses import replace

import numpy as np
import pytest
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from ftaic.baselines.ukf import UKF, UKFSettings, nis_threshold
from ftaic.fast import ukf as uk
from ftaic.fast.layouts import UKFModel
from ftaic.fast.workspace import ukf_work
from ftaic.robots.integrators import euler_step
from ftaic.robots.planar2dof import PLANAR_PID, Planar2DOF
from ftaic.scenario import Camera, Encoder, RobotSection, Simulation, Velocity
from ftaic.sensors.camera import DistortedCamera

DT = Simulation().dt
SIGMAS = np.array([Encoder().sigma] * 2 + [Velocity().sigma] * 2 + [Camera().sigma] * 2)
GOAL = np.array([-0.2, 0.5])  # paper_healthy's first target
P0 = np.diag([1e-6, 1e-6, 1e-6, 1e-6])


@pytest.fixture(scope="module")
def robot() -> Planar2DOF:
    return Planar2DOF.from_preset(RobotSection().model)


@pytest.fixture(scope="module")
def camera(robot) -> DistortedCamera:
    return DistortedCamera(robot, tuple(Camera().distortion))


def simulate(robot, camera, steps: int, seed: int, bias_from: int | None = None):
    """PD with gravity compensation (on the true state) to GOAL from the scenario's q0.

    Returns x0 (4,), the torques u (steps, 2) and the readings y (steps, 6) of x_0..x_{steps-1};
    from step ``bias_from`` on the camera reads +0.04 m on both coordinates.
    """
    rng = np.random.default_rng(seed)
    kp, kd = np.asarray(PLANAR_PID["kp"]), np.asarray(PLANAR_PID["kd"])  # the planar tuning
    q, dq = np.asarray(RobotSection().q0), np.asarray(RobotSection().dq0)
    x0 = np.concatenate([q, dq])
    us, ys = np.empty((steps, 2)), np.empty((steps, 6))
    for k in range(steps):
        ys[k] = np.concatenate([q, dq, camera.mean(q)]) + SIGMAS * rng.standard_normal(6)
        if bias_from is not None and k >= bias_from:
            ys[k, 4:] += 0.04
        us[k] = robot.gravity_torque(q) + kp * (GOAL - q) - kd * dq
        q, dq = euler_step(robot, q, dq, us[k], DT)
    return x0, us, ys


def assert_cov_close(P, P_ref, rtol):
    """P_ij to rtol·sqrt(P_ii P_jj) (relative to the correlation scale, not to a round-off 0)."""
    sd = np.sqrt(np.diag(P_ref))
    assert np.all(np.abs(P - P_ref) <= rtol * np.outer(sd, sd)), (P - P_ref) / np.outer(sd, sd)


def assert_belief_close(x, P, x_ref, P_ref, rtol):
    """x to rtol (relative to |x| and to its std. dev.); P by :func:`assert_cov_close`."""
    sd = np.sqrt(np.diag(P_ref))
    assert np.all(np.abs(x - x_ref) <= rtol * np.maximum(np.abs(x_ref), sd)), x - x_ref
    assert_cov_close(P, P_ref, rtol)


def filterpy_ukf(robot, camera, settings: UKFSettings, x0, rows) -> UnscentedKalmanFilter:
    """filterpy's UKF with the same f, Q, sigma points and (the given rows of) h and R."""
    rows = np.asarray(rows)

    def fx(x, dt, u):
        return np.concatenate(euler_step(robot, x[:2], x[2:], u, dt))

    def hx(x):
        return np.concatenate([x[:2], x[2:], camera.mean(x[:2])])[rows]

    points = MerweScaledSigmaPoints(
        4, alpha=settings.alpha, beta=settings.beta, kappa=settings.kappa
    )
    f = UnscentedKalmanFilter(dim_x=4, dim_z=rows.size, dt=DT, hx=hx, fx=fx, points=points)
    f.x, f.P = x0.copy(), P0.copy()
    f.Q = np.diag(settings.process_noise_diag(2))
    f.R = np.diag(settings.measurement_noise_diag(2, 2)[rows])
    return f


# -- the NumPy UKF against filterpy ------------------------------------------------------


def test_settings_weights_match_filterpy():
    s = UKFSettings()
    wm, wc = s.weights(4)
    ref = MerweScaledSigmaPoints(4, alpha=s.alpha, beta=s.beta, kappa=s.kappa)
    np.testing.assert_array_equal(wm, ref.Wm)
    np.testing.assert_array_equal(wc, ref.Wc)
    assert np.all(wc >= 0), "the defaults keep every covariance weight non-negative"
    assert nis_threshold(2, 0.05) == pytest.approx(5.991464547107979)
    assert np.isnan(nis_threshold(0, 0.05))


def test_ukf_equals_filterpy_all_channels(robot, camera):
    settings = UKFSettings()
    x0, us, ys = simulate(robot, camera, 200, seed=3)
    ours = UKF(robot, camera, DT, settings, x0, P0)
    ref = filterpy_ukf(robot, camera, settings, x0, np.arange(6))
    worst = 0.0
    for k in range(1, 200):
        ours.predict(us[k - 1])
        ref.predict(u=us[k - 1])
        assert_belief_close(ours.x, ours.P, ref.x, ref.P, 1e-9)
        inn = ours.update(ys[k])
        ref.update(ys[k])
        assert_belief_close(ours.x, ours.P, ref.x, ref.P, 1e-9)
        assert inn.dof == 6 and np.all(inn.used)
        np.testing.assert_allclose(inn.nu, ref.y, rtol=1e-9, atol=1e-15)
        assert_cov_close(inn.S, ref.S, 1e-9)
        assert inn.nis == pytest.approx(ref.mahalanobis**2, rel=1e-9)
        sd = np.sqrt(np.diag(ref.P))
        worst = max(worst, np.max(np.abs(ours.P - ref.P) / np.outer(sd, sd)))
    print(f"UKF vs filterpy, 200 steps: max |ΔP_ij|/sqrt(P_ii P_jj) = {worst:.1e}")


@pytest.mark.parametrize("dropped", [[0], [3], [4], [4, 5], [1, 2, 5]])
def test_missing_rows_equal_the_reduced_model(robot, camera, dropped):
    """A NaN row (or a masked one) gives the update of a filter whose h and R lack the row."""
    settings = UKFSettings()
    x0, us, ys = simulate(robot, camera, 60, seed=4)
    kept = [r for r in range(6) if r not in dropped]
    nan_ukf = UKF(robot, camera, DT, settings, x0, P0)
    mask_ukf = UKF(robot, camera, DT, settings, x0, P0)
    ref = filterpy_ukf(robot, camera, settings, x0, kept)
    mask = np.ones(6, dtype=bool)
    mask[dropped] = False
    for k in range(1, 60):
        for f in (nan_ukf, mask_ukf):
            f.predict(us[k - 1])
        ref.predict(u=us[k - 1])
        y_nan = ys[k].copy()
        y_nan[dropped] = np.nan
        inn = nan_ukf.update(y_nan)
        inn_mask = mask_ukf.update(ys[k], mask)
        ref.update(ys[k, kept])
        assert_belief_close(nan_ukf.x, nan_ukf.P, ref.x, ref.P, 1e-9)
        np.testing.assert_array_equal(mask_ukf.x, nan_ukf.x)
        np.testing.assert_array_equal(mask_ukf.P, nan_ukf.P)
        assert inn.dof == len(kept) and inn_mask.dof == len(kept)
        assert np.all(np.isnan(inn.nu[dropped]))
        np.testing.assert_allclose(inn.nu[kept], ref.y, rtol=1e-9, atol=1e-15)
        assert inn.nis == pytest.approx(ref.mahalanobis**2, rel=1e-9)
        assert inn_mask.nis == inn.nis


def test_block_nis_and_no_camera_model(robot, camera):
    settings = UKFSettings()
    x0, us, ys = simulate(robot, camera, 20, seed=5)
    with_cam = UKF(robot, camera, DT, settings, x0, P0)
    without = UKF(robot, None, DT, settings, x0, P0)
    for k in range(1, 20):
        with_cam.predict(us[k - 1])
        without.predict(us[k - 1])
        y = ys[k].copy()
        y[1] = np.nan
        inn = with_cam.update(y)
        # a filter without a camera model ignores the camera rows even when they are read
        inn_without = without.update(y)
    np.testing.assert_array_equal(inn.block_dof, [1, 2, 2])
    np.testing.assert_array_equal(inn_without.block_dof, [1, 2, 0])
    assert np.isnan(inn_without.block_nis[2]) and inn_without.dof == 3
    nu = inn.nu[inn.used]
    for b, sl in enumerate([slice(0, 1), slice(1, 3), slice(3, 5)]):
        S_b = inn.S[sl, sl]
        assert inn.block_nis[b] == pytest.approx(nu[sl] @ np.linalg.solve(S_b, nu[sl]), rel=1e-10)
    assert inn.nis == pytest.approx(nu @ np.linalg.solve(inn.S, nu), rel=1e-10)
    # no usable row: the belief is unchanged and there is no test
    x, P = with_cam.x.copy(), with_cam.P.copy()
    empty = with_cam.update(np.full(6, np.nan))
    assert empty.dof == 0 and np.isnan(empty.nis) and not empty.alarm()
    np.testing.assert_array_equal(with_cam.x, x)
    np.testing.assert_array_equal(with_cam.P, P)


# -- the numba twins ---------------------------------------------------------------------


class KernelUKF:
    """The numba kernels driven as the closed-loop caller will: f and h at the sigma points
    are evaluated by the caller (here the NumPy class's own ``transition`` and ``measure``)
    into the UKF's work space (:class:`~ftaic.fast.workspace.UKFWork`)."""

    def __init__(self, ref: UKF):
        nx, nz = ref.nx, ref.nz
        s = ref.settings
        self.ref = ref
        self.wm, self.wc = np.empty(2 * nx + 1), np.empty(2 * nx + 1)
        self.lam = uk.weights(nx, s.alpha, s.beta, s.kappa, self.wm, self.wc)
        thresholds = np.array([nis_threshold(d, 0.05) for d in range(nz + 1)])
        self.model = UKFModel(
            self.wm,
            self.wc,
            self.lam,
            s.process_noise_diag(ref.n),
            s.measurement_noise_diag(ref.n, ref.m),
            thresholds,
        )
        self.work = ukf_work(ref.n, nz)

    def predict(self, x, P, u):
        """In place on (x, P)."""
        w = self.work
        assert uk.sigma_points_into(x, P, self.lam, w.X, w.L_x)
        Y = self.ref.transition(w.X, u)
        uk.unscented_mean_cov_into(Y, self.model.Wm, self.model.Wc, self.model.q_diag, x, P)

    def update(self, x, P, y, mask) -> float:
        """In place on (x, P); returns the NIS (ν, block NIS/dof, S in the work space)."""
        w = self.work
        assert uk.sigma_points_into(x, P, self.lam, w.X, w.L_x)
        np.testing.assert_allclose(w.X, self.ref.sigma_points(x, P), rtol=1e-15, atol=1e-15)
        w.Z[...] = self.ref.measure(w.X)
        w.used[...] = mask
        return uk.ukf_correct_into(self.model, w, x, P, y)


#: a free-running kernel-only filter drifts from the NumPy one by accumulated round-off: P is
#: carried by sigma-point spreads of ~2σ ≈ 4e-4 on values ~1 (≈ 12 significant digits);
#: measured 5.5e-12 over the 200 steps (step by step the twins agree to ~4e-16)
FREE_RTOL = 1e-10


def test_numba_twins_equal_the_numpy_ukf(robot, camera):
    """Step by step (the kernels from the NumPy filter's own belief, 1e-12) and free-running
    (a kernel-only filter over 200 steps, within FREE_RTOL), with random missing and masked
    rows and one step with none usable."""
    settings = UKFSettings()
    x0, us, ys = simulate(robot, camera, 200, seed=6)
    rng = np.random.default_rng(7)
    ref = UKF(robot, camera, DT, settings, x0, P0)
    kern = KernelUKF(ref)
    np.testing.assert_array_equal(kern.wm, ref.Wm)
    np.testing.assert_array_equal(kern.wc, ref.Wc)
    assert kern.lam == ref.lam
    x_free, P_free = x0.copy(), P0.copy()
    worst_step, worst_free, worst_nis = 0.0, 0.0, 0.0

    def scaled(P, P_ref):
        sd = np.sqrt(np.diag(P_ref))
        return float(np.max(np.abs(P - P_ref) / np.outer(sd, sd)))

    for k in range(200):
        y = ys[k].copy()
        y[rng.random(6) < 0.2] = np.nan
        mask = rng.random(6) > 0.15
        if k == 50:
            mask[:] = False  # nothing usable
        x, P = ref.x.copy(), ref.P.copy()
        inn = ref.update(y, mask)
        nis = kern.update(x, P, y, mask)
        assert_belief_close(x, P, ref.x, ref.P, 1e-12)
        np.testing.assert_array_equal(kern.work.block_dof, inn.block_dof)
        np.testing.assert_array_equal(np.isnan(kern.work.nu), np.isnan(inn.nu))
        if inn.dof:
            # ν = y − ẑ cancels digits: compare it on the scale of its std. dev. √S_rr
            sd_nu = np.sqrt(np.diag(inn.S))
            assert np.all(np.abs(kern.work.nu[inn.used] - inn.nu[inn.used]) <= 1e-12 * sd_nu)
            assert_cov_close(kern.work.S[: inn.dof, : inn.dof], inn.S, 1e-12)
            worst_nis = max(worst_nis, abs(nis - inn.nis) / inn.nis)
        # NIS are χ²-scaled (O(1)): 1e-12 relative, or absolute for a near-zero one
        np.testing.assert_allclose(nis, inn.nis, rtol=1e-12, atol=1e-12, equal_nan=True)
        np.testing.assert_allclose(
            kern.work.block_nis, inn.block_nis, rtol=1e-12, atol=1e-12, equal_nan=True
        )
        worst_step = max(worst_step, scaled(P, ref.P))
        kern.update(x_free, P_free, y, mask)
        assert_belief_close(x_free, P_free, ref.x, ref.P, FREE_RTOL)

        x, P = ref.x.copy(), ref.P.copy()
        ref.predict(us[k])
        kern.predict(x, P, us[k])
        assert_belief_close(x, P, ref.x, ref.P, 1e-12)
        worst_step = max(worst_step, scaled(P, ref.P))
        kern.predict(x_free, P_free, us[k])
        assert_belief_close(x_free, P_free, ref.x, ref.P, FREE_RTOL)
        worst_free = max(worst_free, scaled(P_free, ref.P))
    print(
        f"numba vs NumPy UKF, 200 steps: step-by-step max |ΔP_ij|/sqrt(P_ii P_jj) = "
        f"{worst_step:.1e}, NIS rel. {worst_nis:.1e}; free-running {worst_free:.1e}, "
        f"max |Δx| {np.max(np.abs(x_free - ref.x)):.1e}"
    )
    assert not uk.sigma_points_into(x, -P, kern.lam, kern.work.X, kern.work.L_x)  # not PD


def test_numba_kernels_do_not_allocate():
    """Counted with numba's NRT statistics (enabled only in a child interpreter)."""
    code = textwrap.dedent(
        """
        import numpy as np
        from numba import njit
        from numba.core.runtime import rtsys
        from ftaic.fast import ukf as uk
        from ftaic.fast.layouts import UKFModel
        from ftaic.fast.workspace import ukf_work

        nx, nz, ns = 4, 6, 9
        wm, wc = np.empty(ns), np.empty(ns)
        lam = uk.weights(nx, 1.0, 2.0, 0.0, wm, wc)
        model = UKFModel(wm, wc, lam, np.full(nx, 1e-8), np.full(nz, 1e-6), np.full(nz + 1, 12.6))
        x, P = np.array([0.1, 0.2, 0.0, 0.0]), np.eye(nx) * 1e-6
        y = np.full(nz, 0.1)
        work = ukf_work(nx // 2, nz)
        work.used[:] = True

        @njit
        def steps(count, model, work, x, P, y):
            # a closed-loop caller: compiled, so no boxing of the arguments either
            for _ in range(count):
                uk.sigma_points_into(x, P, model.lam, work.X, work.L_x)
                work.Y[:] = work.X
                uk.unscented_mean_cov_into(work.Y, model.Wm, model.Wc, model.q_diag, x, P)
                uk.sigma_points_into(x, P, model.lam, work.X, work.L_x)
                work.Z[:, :nx] = work.X
                work.Z[:, nx:] = work.X[:, :2]
                uk.ukf_correct_into(model, work, x, P, y)

        def allocations(count):
            before = rtsys.get_allocation_stats().alloc
            steps(count, model, work, x, P, y)
            return rtsys.get_allocation_stats().alloc - before

        allocations(1)  # compile
        # the call itself boxes its arguments (a fixed count); the loop must add none
        print(allocations(100) - allocations(0), np.isfinite(P).all())
        """
    )
    env = dict(os.environ, NUMBA_NRT_STATS="1")
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    assert out.stdout.split() == ["0", "True"], out.stdout + out.stderr


# -- calibration of the NIS test ---------------------------------------------------------


def test_nis_is_calibrated_and_detects_a_camera_bias(robot, camera):
    settings = UKFSettings()
    steps = 5000
    x0, us, ys = simulate(robot, camera, steps, seed=11)
    f = UKF(robot, camera, DT, settings, x0, P0)
    nis, block = np.empty(steps), np.empty((steps, 3))
    for k in range(steps):
        inn = f.update(ys[k])
        nis[k], block[k] = inn.nis, inn.block_nis
        f.predict(us[k])
    rate = np.mean(nis > nis_threshold(6, 0.05))
    block_rate = np.mean(block > nis_threshold(2, 0.05), axis=0)
    print(
        f"healthy, {steps} steps: mean NIS {nis.mean():.3f} (dof 6), rate > χ²_0.95 {rate:.4f}; "
        f"blocks mean {np.round(block.mean(0), 3)} (dof 2), rate {np.round(block_rate, 4)}"
    )
    assert abs(nis.mean() - 6) <= 0.2 * 6
    assert rate <= 0.08
    assert np.all(np.abs(block.mean(0) - 2) <= 0.2 * 2)
    assert np.all(block_rate <= 0.08)

    # +0.04 m on both camera coordinates from 0.2 s (mid-motion)
    onset, window = 200, round(0.05 / DT)
    x0, us, ys = simulate(robot, camera, onset + window, seed=12, bias_from=onset)
    f = UKF(robot, camera, DT, settings, x0, P0)
    cam_alarm = np.empty(onset + window, dtype=bool)
    for k in range(onset + window):
        cam_alarm[k] = f.update(ys[k]).block_alarms(0.05)[2]
        f.predict(us[k])
    first = onset + int(np.argmax(cam_alarm[onset:]))
    print(
        f"camera bias: first camera-block alarm {(first - onset) * DT * 1e3:.0f} ms after onset,"
        f" alarm rate in the first 50 ms {cam_alarm[onset:].mean():.2f}"
        f" (before: {cam_alarm[:onset].mean():.3f})"
    )
    assert cam_alarm[onset:].any()
    assert cam_alarm[onset:].mean() >= 0.9  # not a chance alarm: the test has power


def test_large_process_noise_makes_the_test_pessimistic(robot, camera):
    """Documents the tuning trade-off: σ_wq̇ = 1e-3 rad/s per step deflates the velocity NIS."""
    settings = replace(UKFSettings(), process_std_dq=1e-3)
    x0, us, ys = simulate(robot, camera, 1000, seed=13)
    f = UKF(robot, camera, DT, settings, x0, P0)
    vel = np.empty(1000)
    for k in range(1000):
        vel[k] = f.update(ys[k]).block_nis[1]
        f.predict(us[k])
    assert vel[200:].mean() < 0.7 * 2
