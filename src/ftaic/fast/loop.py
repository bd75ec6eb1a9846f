"""The compiled closed loop: one step in the order of
docs/conventions.md#one-step-of-the-closed-loop, for any controlling estimator (u-AIC, AIC,
UKF) and detector, as a short sequence of the functions of :mod:`ftaic.fast` (twin of
:func:`ftaic.sim.reference_loop.run_batch`).

1. the sensors read x_k (:func:`~ftaic.fast.sensors.read_sensors_into`);
2. the controlling estimator predicts and takes its innovation (:func:`controller_prepare`);
3.–4. the detector tests, isolates and recovers (:func:`~ftaic.fast.fdi.fdi_step`);
5. the estimator updates its belief and acts (:func:`controller_update`);
6. the plant integrates step k under the delayed command (:func:`~ftaic.fast.robot.plant_step`),
   plus the servo's G(ŷ_q) when gravity is compensated from the encoders
   (:func:`~ftaic.fast.robot.servo_torque_into`);
7. the step is recorded (:func:`record_step`).

The hot loop allocates nothing (``ftaic.jit.hot``); :func:`run_batch_kernel` allocates a
trial's work space once per segment of steps, whose state lives in the batch's arrays.
Only the loop's top (:func:`decide_step`, :func:`trial_steps`) sees the whole model, state
and work space; every function below takes the parts it reads and writes.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ftaic.diagnosis.disturbance import DisturbanceLog, DisturbanceState
from ftaic.diagnosis.dropout import DropoutLog
from ftaic.fast.aic import aic_action_update, aic_belief_update, aic_gradients_into, free_energy_aic
from ftaic.fast.fdi import all_finite, fdi_step
from ftaic.fast.layouts import (
    CHAIN,
    ESTIMATOR_AIC,
    ESTIMATOR_UAIC,
    FDI_OFF,
    NO_CAMERA,
    ControllerState,
    DetectorOutputs,
    DetectorState,
    Observer,
    PlantState,
    TrajectoryOutputs,
    TrialOutputs,
    TrialState,
)
from ftaic.fast.robot import plant_step, servo_torque_into
from ftaic.fast.sensors import read_sensors_into
from ftaic.fast.uaic import (
    action_update_into,
    belief_update_into,
    errors_at_into,
    free_energy_uaic,
    integral_update_into,
    observe_into,
    pid_action_into,
    predict_into,
    sensory_errors_into,
)
from ftaic.fast.ukf import ukf_correct_step, ukf_predict_into
from ftaic.fast.workspace import make_workspace
from ftaic.jit import hot, hot_loop, inlined


@hot
def copy_into(dst, src):
    for i in range(dst.shape[0]):
        dst[i] = src[i]


@inlined
def uaic_prepare(est, obs, cfg, ctrl, y, use_cam, innov):
    """Step 2 for the u-AIC: the prediction x̂_k and the innovation at the descent's start."""
    predict_into(est, obs.robot, obs.chain, cfg.integrator, ctrl.mu, ctrl.u_prev, cfg.dt,
                 innov.x_hat)  # fmt: skip
    start = innov.x_hat if est.belief_start == 0 else ctrl.mu
    errors_at_into(obs, y, start, True, use_cam, innov)


@inlined
def uaic_update(est, uaic, obs, cfg, ctrl, y, goal, work):
    """Step 5 for the u-AIC: the belief descent, then f* and the action on the updated
    belief; F at the updated belief when asked (else NaN)."""
    use_cam = obs.camera.kind != NO_CAMERA
    innov, aw, dt = work.innov, work.action, cfg.dt
    start = innov.x_hat if est.belief_start == 0 else ctrl.mu
    belief_update_into(est, obs, innov, start, y, ctrl.prec, use_cam, dt, ctrl.mu, work.belief)
    integral_update_into(uaic, ctrl.iota, goal, ctrl.mu, dt)
    pid_action_into(uaic, goal, ctrl.mu, ctrl.iota, aw.f_star)
    action_update_into(uaic, obs.robot, obs.chain, ctrl.mu_u, aw.f_star, goal, dt, aw.u_new,
                       aw.u_ff)  # fmt: skip
    F = np.nan
    if cfg.free_energy:
        fe, n, m = work.fe, cfg.n, cfg.m
        observe_into(obs, ctrl.mu[:n], False, fe.g, fe.J)
        sensory_errors_into(y, ctrl.mu, fe.g, use_cam, n, m, fe.eps, fe.present)
        F = free_energy_uaic(ctrl.prec, fe.eps, fe.present, est.prec_x, ctrl.mu, innov.x_hat,
                             uaic.prec_u, aw.u_new, aw.f_star)  # fmt: skip
    copy_into(ctrl.mu_u, aw.u_new)
    return F


@inlined
def aic_update(aic, obs, cfg, ctrl, y, goal, work):
    """Step 5 for the AIC: gradients at μ̃_{k−1} (the innovation's errors), the belief and
    action laws with the same errors, F at the updated belief."""
    use_cam = obs.camera.kind != NO_CAMERA
    aw, fe, dt, n, m = work.action, work.fe, cfg.dt, cfg.n, cfg.m
    aic_gradients_into(aic, work.innov, ctrl.prec, ctrl.mu, ctrl.mu_pp, goal, use_cam, aw)
    aic_belief_update(aic, ctrl.mu, ctrl.mu_pp, aw, dt)
    aic_action_update(aic, ctrl.mu_u, aw, dt)
    observe_into(obs, ctrl.mu[:n], False, fe.g, fe.J)
    sensory_errors_into(y, ctrl.mu, fe.g, use_cam, n, m, fe.eps, fe.present)
    return free_energy_aic(aic, ctrl.prec, fe.eps, fe.present, ctrl.mu, ctrl.mu_pp, goal)


@inlined
def ukf_update(uaic, obs, cfg, ctrl, goal, aw):
    """Step 5 for the UKF baseline: u = f*, the u-AIC's PID on the corrected estimate."""
    integral_update_into(uaic, ctrl.iota, goal, ctrl.mu, cfg.dt)
    pid_action_into(uaic, goal, ctrl.mu, ctrl.iota, aw.f_star)
    action_update_into(uaic, obs.robot, obs.chain, ctrl.mu_u, aw.f_star, goal, cfg.dt, aw.u_new,
                       aw.u_ff)  # fmt: skip
    copy_into(ctrl.mu_u, aw.u_new)
    return np.nan


@inlined
def controller_prepare(model, obs, state, work, k):
    """Step 2: the controlling estimator's prediction and innovation r_k from y_k (the
    UKF: its prediction and correction; returns its (NIS, dof), else (NaN, 0))."""
    cfg, ctrl, y = model.config, state.controller, work.sensor.y
    if cfg.estimator == ESTIMATOR_UAIC:
        uaic_prepare(model.estimator, obs, cfg, ctrl, y, obs.camera.kind != NO_CAMERA,
                     work.innov)  # fmt: skip
    elif cfg.estimator == ESTIMATOR_AIC:  # no prediction: the errors at μ̃_{k−1}
        copy_into(work.innov.x_hat, ctrl.mu)
        errors_at_into(obs, y, work.innov.x_hat, True, obs.camera.kind != NO_CAMERA, work.innov)
    else:
        if k > 0:
            ukf_predict_into(model.ukf, obs, cfg.dt, ctrl, work.ukf)
        return ukf_correct_step(model.ukf, obs, ctrl, state.detector.excluded, y, work.ukf,
                                work.sensor.g, work.sensor.J)  # fmt: skip
    return np.nan, 0


@inlined
def controller_update(model, obs, state, work, goal):
    """Step 5: the controlling estimator's update and action (into ``mu_u``); returns F."""
    cfg, ctrl, y = model.config, state.controller, work.sensor.y
    if cfg.estimator == ESTIMATOR_UAIC:
        return uaic_update(model.estimator, model.uaic, obs, cfg, ctrl, y, goal, work)
    if cfg.estimator == ESTIMATOR_AIC:
        return aic_update(model.aic, obs, cfg, ctrl, y, goal, work)
    return ukf_update(model.uaic, obs, cfg, ctrl, goal, work.action)


@inlined
def push_command(ctrl, u_applied, delay):
    """commands[j] = u_{k−j}: shift, push u_k = μ_u; the applied torque is u_{k−delay}, and
    it is what the next step's predictions integrate (``ctrl.u_prev``)."""
    commands, newest = ctrl.commands, 0
    for j in range(delay, 0, -1):
        copy_into(commands[j], commands[j - 1])
    copy_into(commands[newest], ctrl.mu_u)
    copy_into(u_applied, commands[delay])
    copy_into(ctrl.u_prev, u_applied)


@inlined
def decide_step(model, state, work, out, k, goal):
    """Steps 2–5 on the reading in ``work.sensor.y``: prediction and innovation, the
    detector, the belief update and the action, the delayed command; returns F. The step
    API runs exactly this."""
    obs = Observer(model.camera, model.robot, work.chain, work.gp_k)
    nis_dof = controller_prepare(model, obs, state, work, k)
    if model.config.fdi_mode != FDI_OFF:
        fdi_step(model, obs, state, work, out.detector, k, nis_dof)
    F = controller_update(model, obs, state, work, goal)
    push_command(state.controller, work.action.u_applied, model.config.control_delay)
    return F


@inlined
def record_step(out, k, plant, mu, u, y, F, residual):
    """Step 7: the step's state, belief, applied torque, reading, F and residual (the
    UKF's: its innovation ν); an output with a step axis of length 1 is not kept."""
    n, m = plant.q.shape[0], out.y_v.shape[1]
    if out.q.shape[0] > 1:
        for j in range(n):
            out.q[k, j], out.dq[k, j] = plant.q[j], plant.dq[j]
            out.mu_q[k, j], out.mu_dq[k, j] = mu[j], mu[n + j]
            out.u[k, j], out.y_q[k, j], out.y_dq[k, j] = u[j], y[j], y[n + j]
        for c in range(m):
            out.y_v[k, c] = y[2 * n + c]
    if out.F.shape[0] > 1:
        out.F[k] = F
    if out.residual.shape[0] > 1:
        for c in range(2 * n + m):
            out.residual[k, c] = residual[c]


@hot_loop
def trial_steps(model, plant_robot, state, work, out, k_begin, k_end, noise, fault_noise):
    """Steps [k_begin, k_end) of one trial; ``noise``/``fault_noise`` rows are the steps'
    standard-normal draws from k_begin (``fault_noise``: one row when no fault needs it);
    ``plant_robot`` the arm the plant integrates (:func:`ftaic.fast.pack.pack_plant_robot`)."""
    cfg, plant, ctrl = model.config, state.plant, state.controller
    last = fault_noise.shape[0] - 1
    ukf = cfg.estimator != ESTIMATOR_UAIC and cfg.estimator != ESTIMATOR_AIC
    residual = work.ukf.nu if ukf else work.innov.residual
    for k in range(k_begin, k_end):
        kz = k - k_begin
        read_sensors_into(
            model.sensors,
            model.faults,
            model.robot,
            work.chain,
            cfg.dt,
            plant,
            k,
            noise[kz],
            fault_noise[min(kz, last)],
            work.sensor,
        )  # 1.
        F = decide_step(model, state, work, out, k, model.goals[k])  # 2.–5.
        u = work.action.u_applied
        record_step(out.trajectory, k, plant, ctrl.mu, u, work.sensor.y, F, residual)  # 7.
        if cfg.gravity_from_encoders:  # u_{k−d} + G(ŷ_q), after the record's u_{k−d}
            servo_torque_into(plant_robot, work.chain, work.sensor.y, plant.held, u,
                              work.action.u_ff)  # fmt: skip
        plant_step(plant_robot, work.chain, cfg.integrator, model.blocked[k], plant.q,
                   plant.dq, u, cfg.dt)  # 6.  # fmt: skip


@inlined
def trial_state(batch, b):
    """Trial b's views of the batch's state arrays (inlined: a compiled function cannot
    return the counters' record)."""
    p, c, d, z = batch.plant, batch.controller, batch.detector, batch.detector.disturbance
    return TrialState(
        PlantState(p.q[b], p.dq[b], p.held[b], p.held_set[b]),
        ControllerState(c.mu[b], c.mu_pp[b], c.mu_u[b], c.iota[b], c.prec[b], c.commands[b],
                        c.u_prev[b], c.ukf_x[b], c.ukf_P[b]),
        DetectorState(d.mu_p[b], d.mu_v[b], d.prec_p[b], d.prec_v[b], d.excluded[b],
                      d.counters[b], d.missing_run[b], d.dropout_row[b], d.cusum[b],
                      d.cusum_max[b],
                      DisturbanceState(z.observer[b], z.previous[b], z.ring_q[b], z.ring_dq[b],
                                       z.accel[b], z.camera[b], z.residual[b], z.z[b], z.g[b],
                                       z.maxima[b], z.groups[b], z.group_max[b],
                                       z.still[b])),
    )  # fmt: skip


@inlined
def trial_outputs(batch, b):
    """Trial b's views of the batch's output arrays."""
    t, d = batch.trajectory, batch.detector
    return TrialOutputs(
        TrajectoryOutputs(t.q[b], t.dq[b], t.mu_q[b], t.mu_dq[b], t.u[b], t.y_q[b], t.y_dq[b],
                          t.y_v[b], t.F[b], t.residual[b]),
        DetectorOutputs(d.d2[b], d.threshold[b], d.normalized[b], d.test_alarm[b], d.alarm[b],
                        d.monitor_c[b], d.monitor_p[b], d.monitor_v[b], d.event_step[b],
                        d.event_sensor[b], d.event_channel[b], d.event_test[b],
                        d.summary[b], DropoutLog(d.dropouts.step[b], d.dropouts.sensor[b],
                                                 d.dropouts.channel[b], d.dropouts.end[b]),
                        d.monitor_d[b],
                        DisturbanceLog(d.disturbances.start[b], d.disturbances.end[b])),
    )  # fmt: skip


@njit(cache=True)
def new_workspace(model):
    """A trial's work space for this model."""
    cfg = model.config
    chain_joints = cfg.n if model.robot.kind == CHAIN else 0
    return make_workspace(cfg.n, cfg.m, model.camera.x_train_t.shape[1], chain_joints)


@njit(cache=True, nogil=True)
def run_batch_kernel(model, plant_robot, state, out, k_begin, k_end, noise, fault_noise):
    """Steps [k_begin, k_end) of trials one after another, without the GIL (the driver runs
    chunks in threads); every leading axis of ``state``, ``out`` and the noise is the trial."""
    for b in range(noise.shape[0]):
        work = new_workspace(model)
        trial_steps(model, plant_robot, trial_state(state, b), work, trial_outputs(out, b),
                    k_begin, k_end, noise[b], fault_noise[b])  # fmt: skip


STEP_OK, STEP_BAD_GOAL, STEP_BAD_PRECISION, STEP_NOT_FINITE = 0, 1, 2, 3


@hot
def step_kernel(model, state, work, out, k, goal, buffer, saved):
    """One step of the step API (ftaic.control): steps 2–5 on the reading in
    ``work.sensor.y`` for trial 0 of the batch ``state``, whose float arrays are views of
    ``buffer``; the command u_k is then in the state's μ_u. Returns STEP_OK, or refuses a
    non-finite goal or a precision not finite and ≥ 0 before the step, or undoes a step
    whose state came out non-finite (from ``saved``), with the code saying which."""
    st = trial_state(state, 0)
    prec = st.controller.prec
    if not all_finite(goal):
        return STEP_BAD_GOAL
    for i in range(prec.shape[0]):
        if not (np.isfinite(prec[i]) and prec[i] >= 0.0):
            return STEP_BAD_PRECISION
    copy_into(saved, buffer)
    decide_step(model, st, work, trial_outputs(out, 0), k, goal)
    if not all_finite(buffer):
        copy_into(buffer, saved)
        return STEP_NOT_FINITE
    return STEP_OK
