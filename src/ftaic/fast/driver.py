"""Pack a :class:`~ftaic.sim.build.RunSetup` into arrays, run the compiled loop, unpack.

``run_batch_fast`` takes the same arguments as :func:`ftaic.sim.closed_loop.run_batch` and
returns the same :class:`~ftaic.sim.result.SimulationResult`. With ``ukf=UKFSettings(...)``
it runs the Kalman-filter baseline instead (the reference is
:func:`ftaic.baselines.ukf_loop.run_ukf_loop`).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from ftaic.baselines.ukf import UKFSettings, nis_threshold
from ftaic.baselines.ukf_loop import initial_belief
from ftaic.diagnosis.fdi import TEST_NAMES
from ftaic.diagnosis.streaming import STREAM_SWEEP, split_step
from ftaic.errors import ConfigError, NotCalibratedError, NumericalError
from ftaic.gp import GPCameraModel, TabulatedGP
from ftaic.inference import AIC, UAIC
from ftaic.robots import Planar2DOF, Robot
from ftaic.sensors.camera import DistortedCamera
from ftaic.sensors.faults import FAULT_KINDS, SENSORS
from ftaic.sensors.noise import BLOCK_ROWS, child_seed
from ftaic.sensors.suite import FAULT_NOISE_STREAM, SENSOR_NOISE_STREAM
from ftaic.sim.build import RunSetup
from ftaic.sim.result import SimulationResult

CHUNK = 64
SEGMENT = 8 * BLOCK_ROWS  # steps per kernel call: noise is drawn a segment at a time
MAX_EVENTS = 4096  # isolation events kept per run
MODES = {"off": 0, "monitor": 1, "test": 2, "on": 3}
INTEGRATORS = {"euler": 0, "semi_implicit": 1, "rk4": 2}
TRAJ = ("q", "dq", "mu_q", "mu_dq", "u", "y_q", "y_dq")


def _blocks(g: np.random.Generator, rows: int, D: int) -> np.ndarray:
    """The next ``rows`` rows the reference's BatchNormalStream hands out for one trial
    (blocks of BLOCK_ROWS; ``rows`` is a multiple of it except at the run's end)."""
    blocks = -(-rows // BLOCK_ROWS)
    return np.concatenate([g.standard_normal((BLOCK_ROWS, D)) for _ in range(blocks)])[:rows]


def supported(setup: RunSetup) -> str | None:
    """None if the fast path runs this set-up, else the reason it does not."""
    try:
        robot_vector(setup.robot)
    except ValueError as exc:
        return str(exc)
    return None


def robot_vector(robot: Robot) -> np.ndarray:
    """The robot as the kernels read it: ``[0, planar parameters]`` or a packed chain
    (:mod:`ftaic.fast.chain`); ``ValueError`` for a robot the compiled path cannot run."""
    if isinstance(robot, Planar2DOF):
        if robot.task_dim != 2:
            raise ValueError("the planar arm's camera sees 2 coordinates")
        p = robot.params
        values = [p.I1z, p.I2z, p.m1, p.m2, p.L1, p.L2, p.Lg1, p.Lg2, p.g, p.d1, p.d2]
        return np.array([0.0, *values])
    from ftaic.robots.pinocchio_robot import PinocchioRobot

    if isinstance(robot, PinocchioRobot):
        from ftaic.fast.chain import pack_chain

        if robot.task_dim != 3:
            raise ValueError("the fast path's chains have a 3-D end effector (task_dim = 3)")
        return pack_chain(robot)
    raise ValueError("the fast path runs the planar arm and Pinocchio serial chains")


def _pack(setup: RunSetup, fdi_mode: str):
    s = setup.scenario
    robot, ctrl = setup.robot, setup.controller
    rp = robot_vector(robot)
    n, m = robot.n, robot.task_dim
    cam = ctrl.camera
    no_table = (np.zeros(2), np.ones(2), np.zeros((2, 2, m, 4)))
    if isinstance(cam, TabulatedGP):
        cam_code, exact = 2, cam.exact
        table = (cam.low, cam.step, cam.nodes)
    elif isinstance(cam, GPCameraModel):
        cam_code, exact, table = 0, cam, no_table
    else:
        cam_code = 1 if isinstance(cam, DistortedCamera) else -1
        exact, table = None, no_table
    if exact is not None:
        gp = (
            exact.x_train,
            exact.alpha,
            exact._alpha_x,
            exact.theta,
            np.array([exact.signal_var]),
            exact.y_mean,
            exact.y_scale,
        ) + table
    else:
        gp = (
            np.zeros((1, n)),
            np.zeros((1, m)),
            np.zeros((m, n, 1)),
            np.zeros(n),
            np.zeros(1),
            np.zeros(m),
            np.zeros(m),
        ) + table
    sens = setup.sensors
    fdi = setup.fdi if fdi_mode != "off" else None
    ci = np.zeros(22, dtype=np.int64)
    cf = np.zeros(16)
    ci[0], ci[1] = setup.n_steps, s.simulation.control_delay_steps
    ci[2] = INTEGRATORS[s.simulation.integrator]
    ci[3], ci[4] = int(sens.camera is not None), sens.camera_period
    c = s.controller
    ci[7], ci[8] = (0 if c.belief_start == "prediction" else 1), c.belief_steps
    ci[11] = cam_code
    ci[21] = m
    cf[0], cf[1], cf[2], cf[3] = s.simulation.dt, sens.sigma_q, sens.sigma_dq, sens.sigma_v
    cf[7:10] = s.sensors.camera.distortion
    zeros_n, zeros_nn = np.zeros(n), np.zeros((n, n))
    if isinstance(ctrl, UAIC):
        st = ctrl.settings
        ci[5], ci[6] = 0, (1 if st.prediction == "dynamics" else 0)
        ci[9] = 1 if st.pid.i_clamp == "upper" else 0
        ap = st.action_prior
        ci[10] = -1 if ap is None else (1 if ap.kind == "gravity" else 0)
        ci[12] = int(ctrl.free_energy)
        cf[4], cf[5] = st.kappa_mu, st.kappa_u
        ctrl_arrays = [
            st.prec_x,
            st.prec_u,
            st.pid.kp,
            st.pid.kd,
            st.pid.ki,
            st.pid.i_max,
            zeros_n if ap is None else np.asarray(ap.precision, float),
            zeros_n if ap is None or ap.u is None else np.asarray(ap.u, float),
            zeros_n,
            zeros_n,
        ]
    else:
        assert isinstance(ctrl, AIC)
        sa = ctrl.settings
        ci[5], ci[10], ci[12] = 1, -1, 1
        cf[4], cf[6] = sa.kappa_mu, sa.kappa_a
        ctrl_arrays = [
            np.ones(2 * n),
            np.ones(n),
            zeros_nn,
            zeros_nn,
            zeros_nn,
            zeros_n,
            zeros_n,
            zeros_n,
            sa.prec_mu,
            sa.prec_mu_p,
        ]
    D = 2 * n + m
    dummy = (
        np.zeros(1, dtype=np.int64),
        np.zeros((1, 1)),
        np.zeros((1, 1, 1)),
        np.zeros((1, 1, 1)),
        np.zeros((1, 1)),
        np.zeros(1, dtype=np.bool_),
    )
    tests = [dummy, dummy, dummy]
    test_on = np.zeros(3, dtype=np.bool_)
    test_static = np.zeros(3, dtype=np.bool_)
    test_level = np.ones(3)
    if fdi is not None:
        fs = fdi.settings
        ci[13] = MODES[fdi_mode]
        ci[14] = 1 if fs.method == "static_spe" else 0
        ci[15] = {"channel": 0, "sensor": 1, "none": 2}[fs.recovery]
        ci[16] = int(fs.threshold_form == "paper_literal")
        ci[17], ci[18] = fs.isolation.exclusion_steps, fs.refractory_steps
        ci[19] = 1 if fdi.est_p.settings.prediction == "dynamics" else 0
        cf[10], cf[11], cf[12] = fs.alpha, fs.isolation.dominance, fs.kappa_mu
        cf[13:16] = fs.static_thresholds
        ctrl_arrays += [
            fdi.est_p.settings.prec_x,
            np.concatenate(
                [np.full(n, fs.prop_encoder), np.full(n, fs.prop_velocity), np.zeros(m)]
            ),
            np.concatenate([np.zeros(2 * n), np.full(m, fs.visual_camera)]),
        ]
        for t, name in enumerate(TEST_NAMES):
            test = fdi.tests.get(name)
            if test is not None:
                mo = test.moments
                tests[t] = (
                    np.asarray(test.channels, dtype=np.int64),
                    mo.mean,
                    mo.cov,
                    test._whiten,
                    test._sd,
                    np.isfinite(test._chol[:, 0, 0]),
                )
                test_on[t] = True
                test_static[t] = mo.kind == "static"
                test_level[t] = test.level
        if fdi_mode == "monitor":  # the controller's monitored channels
            tests[0] = (np.asarray(fdi.channels["controller"], dtype=np.int64),) + dummy[1:]
    else:
        ctrl_arrays += [np.ones(2 * n), np.zeros(D), np.zeros(D)]
    faults = sens.faults
    f_int = np.zeros((len(faults), 4), dtype=np.int64)
    f_flt = np.zeros((len(faults), 3))
    f_ch = np.zeros((len(faults), max(n, m)), dtype=np.bool_)
    for i, f in enumerate(faults):
        f_int[i] = SENSORS.index(f.sensor), FAULT_KINDS.index(f.kind), f.k_start, f.k_end
        f_flt[i] = f.value, f.rate, f.sigma
        f_ch[i, list(f.channels)] = True
    prec0 = np.concatenate([setup.precision.yq, setup.precision.ydq, setup.precision.yv])
    return (
        ci,
        cf,
        rp,
        gp,
        f_int,
        f_flt,
        f_ch,
        tuple(ctrl_arrays),
        prec0,
        tuple(tests),
        test_on,
        test_static,
        test_level,
    )


def _pack_ukf(setup: RunSetup, settings: UKFSettings, alpha: float) -> tuple[np.ndarray, ...]:
    """(Wm, Wc, [λ], diag Q, diag R, χ²_{1−α}(dof) for dof = 0..D) of kernels.run_trial_ukf."""
    n, m = setup.robot.n, setup.robot.task_dim
    Wm, Wc = settings.weights(2 * n)
    thresholds = np.array([nis_threshold(d, alpha) for d in range(2 * n + m + 1)])
    return (
        Wm,
        Wc,
        np.array([settings.lam(2 * n)]),
        settings.process_noise_diag(n),
        settings.measurement_noise_diag(n, m),
        thresholds,
    )


def _initial_state(
    setup: RunSetup, packed, B: int, ukf: UKFSettings | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The kernel's trial state (see kernels.state_views) at k = 0, one row per trial; with
    ``ukf`` the UKF baseline's belief (kernels.ukf_state_views) from
    :func:`ftaic.baselines.ukf_loop.initial_belief`."""
    from ftaic.fast.kernels import SI_HELD, _base_state_size, float_state_size

    ci, f_int, ctrl, prec0 = packed[0], packed[4], packed[7], packed[8]
    s = setup.scenario
    n, m = setup.robot.n, setup.robot.task_dim
    D, delay, nf = 2 * n + m, int(ci[1]), f_int.shape[0]
    q0 = np.asarray(s.robot.q0, dtype=float)
    dq0 = np.asarray(s.robot.dq0, dtype=float)
    mu = np.concatenate([q0, np.zeros(n) if ci[5] == 1 else dq0])  # the AIC starts at rest
    zeros = np.zeros(n)
    head = [q0, dq0, mu, zeros, zeros, zeros, zeros, np.concatenate([q0, dq0])]
    head += [np.concatenate([q0, dq0]), zeros, prec0, ctrl[11], ctrl[12]]
    row = np.concatenate(head)
    size = int(float_state_size(n, m, delay, nf))
    sf = np.zeros((B, size))
    sf[:, : row.size] = row
    if ukf is not None:
        x0, P0 = initial_belief(setup, ukf)
        o = int(_base_state_size(n, m, delay, nf))
        sf[:, o : o + 2 * n] = x0
        sf[:, o + 2 * n : o + 2 * n + 4 * n * n] = P0.ravel()
    si = np.zeros((B, SI_HELD + max(nf, 1) + D), dtype=np.int64)
    return sf, si


def run_batch_fast(
    setup: RunSetup,
    seeds: Sequence[Any],
    progress: Callable[[int, int], None] | None = None,
    fdi_mode: str = "on",
    record: Sequence[str] | None = None,
    workers: int | None = None,
    fdi_steps: bool = True,
    sweep: Sequence[float] = STREAM_SWEEP,
    ukf: UKFSettings | None = None,
) -> SimulationResult:
    """The compiled twin of :func:`ftaic.sim.closed_loop.run_batch`; ``workers`` threads
    (default: the machine's cores) run chunks of trials in parallel.

    With ``record=()`` and ``fdi_steps=False`` nothing per step is kept: the detector's
    summary (``extra["fdi_stream"]``, :class:`ftaic.diagnosis.streaming.StreamSummary`) is
    streamed and memory stays flat in run length (noise is drawn segment by segment).

    ``ukf``: run the Kalman-filter baseline (twin of
    :func:`ftaic.baselines.ukf_loop.run_ukf_loop`): the UKF replaces the u-AIC as the
    controlling estimator, u = the u-AIC's PID f* on its corrected estimate, and its χ² NIS
    test (α = ``setup.fdi.settings.alpha``) replaces the detector; no calibration is needed.
    ``fdi_mode``: "on" tests, isolates and recovers, "test" only tests, "off" runs the
    controller alone ("monitor" has no meaning here). The result: ``mu_q``/``mu_dq`` the
    corrected estimate, ``F`` NaN, ``residual`` the innovation ν (NaN on unused rows), the
    per-step NIS under the test name "controller" (``d2_controller`` = NIS,
    ``threshold_controller`` = χ²_{1−α}(dof), ``norm_controller`` = NIS / threshold,
    ``alarm_controller``, ``alarm``), the streamed summary's controller and detector rows
    (ratio = NIS / threshold) and, in "on" mode, ``extra["events"]``;
    ``result.controller == "ukf"``."""
    from ftaic.diagnosis.streaming import StreamSummary, empty_summary
    from ftaic.fast.kernels import CI_CAM_MODEL, CI_PRIOR, run_batch_kernel, run_batch_ukf_kernel

    workers = (os.cpu_count() or 1) if workers is None else workers
    reason = supported(setup)
    if reason is not None:
        raise ConfigError(f"fast path: {reason}; run with --reference")
    s = setup.scenario
    if ukf is not None:
        if not isinstance(setup.controller, UAIC):
            raise ConfigError("the UKF baseline uses the u-AIC's PID: the set-up needs a u-AIC")
        if fdi_mode == "monitor":
            raise ConfigError(
                "the UKF baseline has no monitor mode (its test needs no calibration)"
            )
    if setup.fdi is None:
        fdi_mode = "off"
    elif (
        ukf is None
        and fdi_mode in ("test", "on")
        and setup.fdi.needs_calibration
        and not setup.fdi.tests
    ):
        raise NotCalibratedError(
            "the detector has no healthy moments: run `ftaic calibrate` or pass a calibration"
        )
    K, n, m = setup.n_steps, setup.robot.n, setup.robot.task_dim
    D, B = 2 * n + m, len(seeds)
    packed = _pack(setup, fdi_mode)
    (ci, cf, rp, gp, f_int, f_flt, f_ch, ctrl, prec0, tests, test_on, test_static, test_level) = (
        packed
    )
    split = split_step(setup)
    ci = ci.copy()
    ci[20] = split
    umodel: tuple[np.ndarray, ...] = ()
    if ukf is not None:
        alpha = setup.fdi.settings.alpha if setup.fdi is not None else 0.05
        umodel = _pack_ukf(setup, ukf, alpha)
        ci[CI_PRIOR] = -1  # u = f*: no action prior, κ_u = ∞
        cf = cf.copy()
        cf[5] = np.inf
        if ci[CI_CAM_MODEL] < 0 and setup.controller.camera is not None:
            raise ConfigError("fast path: the UKF baseline needs a GP or exact camera model")
    sweep_arr = np.asarray(sweep, dtype=float)
    model: tuple[Any, ...] = (ci, cf, rp, gp, setup.goals, setup.blocked, f_int, f_flt, f_ch)
    model += (ctrl, tests, test_on, test_static, test_level, sweep_arr)
    start = time.perf_counter()
    keep = set(
        ("q", "dq", "mu_q", "mu_dq", "u", "F", "residual", "y_q", "y_dq", "y_v")
        if record is None
        else record
    )
    keep_traj = bool(keep & {"q", "dq", "mu_q", "mu_dq", "u", "y_q", "y_dq", "y_v"})
    Kt = K if keep_traj else 1
    Kd = K if fdi_steps else 1
    out_traj = np.empty((B, 8, Kt, max(n, m)))
    out_F = np.empty((B, K if "F" in keep else 1))
    out_res = np.empty((B, K if "residual" in keep else 1, D))
    out_fdi = np.full((B, 3, 4, Kd), np.nan)
    out_alarm = np.zeros((B, Kd), dtype=np.bool_)
    out_mon = np.full((B, 3, K if fdi_mode == "monitor" else 1, D), np.nan)
    events = np.zeros((B, min(K, MAX_EVENTS) if fdi_mode == "on" else 1, 3), dtype=np.int64)
    summ = empty_summary(B, sweep_arr.size)
    sf, si = _initial_state(setup, packed, B, ukf)
    has_extra = any(f.kind == "noise" for f in setup.sensors.faults)
    threads = max(1, min(workers, B))

    def chunk(sl: slice) -> None:
        gens = [np.random.default_rng(child_seed(sd, SENSOR_NOISE_STREAM)) for sd in seeds[sl]]
        fgens = [np.random.default_rng(child_seed(sd, FAULT_NOISE_STREAM)) for sd in seeds[sl]]
        out = tuple(a[sl] for a in (out_traj, out_F, out_res, out_fdi, out_alarm, out_mon))
        out = out + (events[sl],)
        for k0 in range(0, K, SEGMENT):
            k1 = min(k0 + SEGMENT, K)
            z = np.stack([_blocks(g, k1 - k0, D) for g in gens])
            if has_extra:
                extra = np.stack([_blocks(g, k1 - k0, D) for g in fgens])
            else:
                extra = np.zeros((z.shape[0], 1, D))
            if ukf is None:
                run_batch_kernel(model, k0, k1, sf[sl], si[sl], z, extra, out, summ[sl])
            else:
                try:
                    run_batch_ukf_kernel(
                        model, umodel, k0, k1, sf[sl], si[sl], z, extra, out, summ[sl]
                    )
                except FloatingPointError as exc:
                    raise NumericalError(str(exc)) from exc

    # chunks of at most CHUNK trials bound the noise of one segment (CHUNK × SEGMENT × D)
    size = max(1, min(CHUNK, -(-B // threads)))
    slices = [slice(i, min(i + size, B)) for i in range(0, B, size)]
    done = 0
    if threads == 1:
        for sl in slices:
            chunk(sl)
            done += sl.stop - sl.start
            if progress is not None:
                progress(done, B)
    else:  # the kernel releases the GIL: threads use every core, sharing the outputs
        with ThreadPoolExecutor(max_workers=threads) as pool:
            for sl, _ in zip(slices, pool.map(chunk, slices), strict=True):
                done += sl.stop - sl.start
                if progress is not None:
                    progress(done, B)
    wall = time.perf_counter() - start
    from ftaic.fast.kernels import SI_EVENTS

    n_events = si[:, SI_EVENTS]
    arrays: dict[str, np.ndarray] = {}
    empty = np.empty((B, 0, n))
    for i, name in enumerate(TRAJ):
        arrays[name] = out_traj[:, i, :, :n].copy() if name in keep else empty
    arrays["y_v"] = out_traj[:, 7, :, :m].copy() if "y_v" in keep else empty
    arrays["F"] = out_F if "F" in keep else empty
    arrays["residual"] = out_res if "residual" in keep else empty
    extra_out: dict[str, Any] = {}
    fdi = setup.fdi if fdi_mode != "off" else None
    if fdi is not None:
        if fdi_mode == "monitor":
            extra_out["residual_p"] = out_mon[:, 1, :, : 2 * n].copy()
            if fdi.est_v is not None:
                extra_out["residual_v"] = out_mon[:, 2, :, :m].copy()
            nc = len(fdi.channels["controller"])
            extra_out["residual_c"] = out_mon[:, 0, :, :nc].copy()
        else:
            names = ["controller"] if ukf is not None else (list(fdi.tests) or ["controller"])
            if fdi_steps:
                for name in names:
                    t = TEST_NAMES.index(name)
                    extra_out[f"d2_{name}"] = out_fdi[:, t, 0].copy()
                    extra_out[f"threshold_{name}"] = out_fdi[:, t, 1].copy()
                    extra_out[f"norm_{name}"] = out_fdi[:, t, 2].copy()
                    extra_out[f"alarm_{name}"] = out_fdi[:, t, 3] == 1.0
                extra_out["alarm"] = out_alarm
            extra_out["fdi_stream"] = StreamSummary(summ, split, sweep_arr, tuple(names))
            if fdi_mode == "on":
                # the first MAX_EVENTS events are kept (the static ε_sᵀε_s test, which has
                # no refractory period, can isolate at every step); the count is exact
                ev = np.array([None] * B, dtype=object)
                for b in range(B):
                    kept = events[b, : min(int(n_events[b]), events.shape[1])]
                    ev[b] = [tuple(int(x) for x in row) for row in kept]
                extra_out["events"] = ev
                extra_out["event_count"] = n_events.astype(np.int64).copy()
    from ftaic.sim.closed_loop import _seed_id

    goal = np.broadcast_to(setup.goals, (B, K, n))
    return SimulationResult(
        t=np.arange(K, dtype=float) * s.simulation.dt,
        # without trajectories nothing per step and trial is kept: one shared, read-only view
        goal=goal if not keep_traj else goal.copy(),
        seeds=tuple(_seed_id(x) for x in seeds),
        scenario_name=s.name,
        controller="ukf" if ukf is not None else setup.controller.kind,
        wall_time_s=wall,
        extra=extra_out,
        **arrays,
    )


def warm_up(setup: RunSetup, ukf: UKFSettings | None = None) -> None:
    """Compile the kernels (or load them from numba's cache) on a two-step run (with ``ukf``:
    the UKF baseline's)."""
    from dataclasses import replace

    short = replace(setup, n_steps=2, goals=setup.goals[:2], blocked=setup.blocked[:2])
    run_batch_fast(short, [0], fdi_mode="off", workers=1, ukf=ukf)
