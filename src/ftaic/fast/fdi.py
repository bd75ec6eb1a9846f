"""The detector in the compiled loop, steps 3–4 of the closed loop's step
(docs/conventions.md#one-step-of-the-closed-loop): the isolation estimators F_p and F_v, the
residual tests, the decision and recovery (twin of :class:`ftaic.diagnosis.fdi.FDISystem`;
the decision table and recovery are the shared :mod:`ftaic.diagnosis.decision`), the
earlier work's static test, and the UKF baseline's NIS test.
"""

from __future__ import annotations

import numpy as np

from ftaic.diagnosis.decision import (
    CONTROLLER,
    PROPRIOCEPTIVE,
    VISUAL,
    exclude_channels,
    isolate,
    isolation_decision,
    recover,
    static_spe_decision,
    ukf_block_isolation,
)
from ftaic.diagnosis.disturbance import SENSOR_FAULT, disturbance_step, residuals_step
from ftaic.diagnosis.dropout import dropout_step
from ftaic.diagnosis.sequential import reset_cusums, sequential_test_step
from ftaic.diagnosis.streaming import stream_tests_step
from ftaic.fast.camera import fill
from ftaic.fast.layouts import CHEBYSHEV, FDI_MONITOR, FDI_ON, STATIC_SPE
from ftaic.fast.residual_tests import BIG, evaluate_test_into, static_spe_into
from ftaic.fast.robot import forward_dynamics_into
from ftaic.fast.uaic import belief_update_into, errors_at_into, observe_into, predict_into
from ftaic.jit import hot, inlined

RECOVER_NONE, RECOVER_SENSOR = 2, 1  # codes of ftaic.vocabulary.RECOVERIES
ENCODER, VELOCITY, CAMERA = 0, 1, 2  # codes of ftaic.vocabulary.SENSORS


@inlined
def isolation_estimator_step(est, obs, cfg, mu, prec, u_prev, y, use_cam, innov, bw):
    """One isolation estimator (F_p on the proprioceptive sensors, F_v on the camera): its
    prediction with the torque applied over the last step, its innovation (its residual)
    and belief update, with its own precisions."""
    predict_into(est, obs.robot, obs.chain, cfg.integrator, mu, u_prev, cfg.dt, innov.x_hat)
    start = innov.x_hat if est.belief_start == 0 else mu
    errors_at_into(obs, y, start, use_cam, use_cam, innov)
    belief_update_into(est, obs, innov, start, y, prec, use_cam, cfg.dt, mu, bw)


@inlined
def isolation_estimators_step(fdi, obs, cfg, det, u_prev, y, camera_on, iso, bw):
    """F_p on the encoders and velocity sensors; F_v on the camera when it is on, each with
    its own estimator (``fdi.estimator``, ``fdi.estimator_v``)."""
    isolation_estimator_step(fdi.estimator, obs, cfg, det.mu_p, det.prec_p, u_prev, y, False,
                             iso.p, bw)  # fmt: skip
    for c in range(iso.v.residual.shape[0]):
        iso.v.residual[c] = np.nan
    if camera_on:
        isolation_estimator_step(fdi.estimator_v, obs, cfg, det.mu_v, det.prec_v, u_prev, y,
                                 True, iso.v, bw)  # fmt: skip


@inlined
def record_monitor(channels, residual, iso, out, k):
    """Calibration ("monitor"): the residuals the tests would see at step k, no test."""
    n2, m = out.monitor_p.shape[1], out.monitor_v.shape[1]
    for c in range(channels.shape[0]):
        out.monitor_c[k, c] = residual[channels[c]]
    for c in range(n2):
        out.monitor_p[k, c] = iso.p.residual[c]
    for c in range(m):
        out.monitor_v[k, c] = iso.v.residual[n2 + c]


@inlined
def record_test(out, t, k, d2, threshold, normalized, alarm):
    """Test t's statistic at step k (kept only when the record has a step axis)."""
    kf = k if out.d2.shape[1] > 1 else 0
    out.d2[t, kf], out.threshold[t, kf], out.normalized[t, kf] = d2, threshold, normalized
    out.test_alarm[t, kf] = alarm


@inlined
def record_alarm(out, dec, k, split, sweep, alarm):
    """The detector's alarm at step k, and the step folded into the streamed summary."""
    out.alarm[k if out.alarm.shape[0] > 1 else 0] = alarm
    stream_tests_step(out.summary, k, split, sweep, dec.normalized, dec.levels, dec.alarms,
                      dec.active, alarm)  # fmt: skip


@inlined
def record_event(out, counters, k, sensor, channel, test):
    """An isolation event and the test that decided it (the first ``len(out.event_step)``
    are kept; all are counted)."""
    ne = counters.events
    if ne < out.event_step.shape[0]:
        out.event_step[ne], out.event_sensor[ne], out.event_channel[ne] = k, sensor, channel
        out.event_test[ne] = test
    counters.events = ne + 1


@inlined
def sequential_outcome(fdi, det, t, width, dec):
    """The sequential test of test t on its z-scores ``dec.z[t]`` (the shared
    :func:`~ftaic.diagnosis.sequential.sequential_test_step`): (NaN threshold on d², its
    normalised statistic, alarm above 1); ``dec.z[t]`` becomes the channels' evidence."""
    z = dec.z[t]
    nz = sequential_test_step(det.cusum[t], z, fdi.sequential_scales[t], det.cusum_max[t],
                              width, fdi.drifts, fdi.variance_ratio, z)  # fmt: skip
    return np.nan, nz, nz > 1.0


@inlined
def run_test(test, t, residual, excluded, fdi, det, k, tw, dec, out):
    """Residual test t (0 controller, 1 F_p, 2 F_v) at step k, into the decision's row t:
    the per-step test, or with ``fdi.sequential`` until the run's first isolation the
    sequential test on its z-scores (docs/fdi.md#after-an-isolation)."""
    dec.alarms[t], dec.norms[t], dec.active[t] = False, 0.0, test.active
    dec.levels[t], dec.normalized[t] = test.level, np.nan
    if not test.active:
        return
    d2, nr, threshold, nz, alarm = evaluate_test_into(
        test, k, residual, excluded, fdi.literal, tw, dec.z[t]
    )
    if fdi.sequential and det.counters.events == 0:  # after an isolation: the per-step test
        threshold, nz, alarm = sequential_outcome(fdi, det, t, test.channels.shape[0], dec)
    record_test(out, t, k, d2, threshold, nz, alarm)
    dec.alarms[t], dec.normalized[t] = alarm, nz
    dec.norms[t] = 0.0 if np.isnan(nz) else min(nz, BIG)  # as np.nan_to_num


@hot
def all_finite(x):
    """Whether every entry of the vector ``x`` is finite."""
    for i in range(x.shape[0]):
        if not np.isfinite(x[i]):
            return False
    return True


@inlined
def disturbance_inputs(obs, st, y, u_prev, n, camera_due, J):
    """What the disturbance rule's residuals need at this step: q̈ at the observer and at
    the last readings (NaN where those are missing), g_v at the encoder readings (NaN off
    the camera's frames or without them), into ``st.accel`` and ``st.camera`` (the
    reference: :meth:`ftaic.diagnosis.disturbance_rule.DisturbanceRule.inputs`)."""
    forward_dynamics_into(obs.robot, obs.chain, st.observer[:n], st.observer[n:], u_prev,
                          st.accel[0])  # fmt: skip
    if all_finite(st.previous):
        forward_dynamics_into(obs.robot, obs.chain, st.previous[:n], st.previous[n:], u_prev,
                              st.accel[1])  # fmt: skip
    else:
        fill(st.accel[1], np.nan)
    if camera_due and all_finite(y[:n]):
        observe_into(obs, y[:n], False, st.camera, J)
    else:
        fill(st.camera, np.nan)


@inlined
def disturbance_rule_step(model, obs, det, u_prev, work, out, k, alarm):
    """The disturbance rule at step k (docs/fdi.md#disturbances): in "monitor" mode its
    residuals only, recorded; else the shared :func:`disturbance_step`. Returns whether
    the trial may isolate (its label is a sensor fault, or the rule does not run)."""
    rule, cfg, y = model.fdi.disturbance, model.config, work.sensor.y
    if not rule.enabled:
        return True
    st = det.disturbance
    camera_due = model.sensors.camera_on and k % model.sensors.camera_period == 0
    disturbance_inputs(obs, st, y, u_prev, cfg.n, camera_due, work.fe.J)
    if cfg.fdi_mode == FDI_MONITOR:
        residuals_step(rule, st, y, cfg.n, cfg.dt, k)
        for c in range(st.residual.shape[0]):
            out.monitor_d[k, c] = st.residual[c]
        return False
    label = disturbance_step(rule, st, det.counters, out.disturbances, y, alarm, cfg.n, cfg.dt, k)
    return label == SENSOR_FAULT


@inlined
def isolate_and_recover(fdi, det, prec, dec, n, m, k, out):
    """The decision table at step k and, if it names a channel, its isolation (excluded,
    F_p and F_v zeroed, the refractory rest), the event and the controller's recovery."""
    sensor, channel, test = isolation_decision(dec, det.counters, k, n, m,
                                               fdi.exclusion_steps, fdi.dominance)  # fmt: skip
    if sensor < 0:
        return
    isolate(det.excluded, det.prec_p, det.prec_v, det.counters, k, sensor, channel,
            fdi.recovery, fdi.refractory_steps, n)  # fmt: skip
    record_event(out, det.counters, k, sensor, channel, test)
    recover(prec, fdi.recovery, sensor, channel, n, m)
    if fdi.sequential:
        reset_cusums(det.cusum)


@inlined
def chebyshev_step(model, obs, det, prec, u_prev, work, out, k):
    """The three residual tests, the disturbance rule; in "on" mode the decision table,
    isolation and recovery, unless the rule holds it back (the sequential test starts
    afresh within an isolation's refractory rest)."""
    tests, fdi, cfg, dec, tw = model.tests, model.fdi, model.config, work.decision, work.test
    C, P, V = CONTROLLER, PROPRIOCEPTIVE, VISUAL
    if fdi.sequential and cfg.fdi_mode == FDI_ON and k < det.counters.refractory_until:
        reset_cusums(det.cusum)
    run_test(tests[C], C, work.innov.residual, det.excluded, fdi, det, k, tw, dec, out)
    run_test(tests[P], P, work.iso.p.residual, det.excluded, fdi, det, k, tw, dec, out)
    run_test(tests[V], V, work.iso.v.residual, det.excluded, fdi, det, k, tw, dec, out)
    alarms = dec.alarms
    alarm = alarms[C] or alarms[P] or alarms[V]
    record_alarm(out, dec, k, cfg.split, model.sweep, alarm)
    may_isolate = disturbance_rule_step(model, obs, det, u_prev, work, out, k, alarm)
    if cfg.fdi_mode == FDI_ON and may_isolate:  # held back: no decision at all
        isolate_and_recover(fdi, det, prec, dec, cfg.n, cfg.m, k, out)


@inlined
def single_test_step(dec, out, k, split, sweep, d2, threshold, normalized, alarm):
    """A detector of one statistic (the static test, the NIS test) as the controller's
    test row."""
    for t in range(3):
        dec.active[t], dec.alarms[t], dec.levels[t], dec.normalized[t] = False, False, 1.0, np.nan
    C = CONTROLLER
    dec.active[C], dec.alarms[C], dec.normalized[C] = True, alarm, normalized
    record_test(out, C, k, d2, threshold, normalized, alarm)
    record_alarm(out, dec, k, split, sweep, alarm)


@inlined
def static_spe_step(fdi, cfg, sweep, det, prec, residual, dec, out, k):
    """The earlier work's static test on ε_sᵀε_s of the controller's residual; an alarm
    isolates the sensor with the largest ratio (whole sensor), without a refractory rest."""
    static_spe_into(residual, cfg.n, dec.spe)
    alarm, best, ratio = static_spe_decision(dec.spe, fdi.static_thresholds)
    spe_sum = dec.spe[ENCODER] + dec.spe[VELOCITY] + dec.spe[CAMERA]
    single_test_step(dec, out, k, cfg.split, sweep, spe_sum, np.nan, ratio, alarm)
    if alarm and cfg.fdi_mode == FDI_ON:
        record_event(out, det.counters, k, best, -1, CONTROLLER)  # its one statistic
        recover(prec, fdi.recovery, best, -1, cfg.n, cfg.m)


@inlined
def nis_step(fdi, cfg, sweep, thresholds, det, uw, dec, out, k, nis_dof):
    """The UKF baseline's χ² test on the NIS; in "on" mode an alarm outside the refractory
    rest isolates a block and channel (the shared ``ukf_block_isolation``), and its recovery
    excludes them from later corrections. ``nis_dof``: (NIS, dof) of the step."""
    nis, dof = nis_dof
    threshold = thresholds[dof]
    alarm = dof > 0 and nis > threshold
    single_test_step(dec, out, k, cfg.split, sweep, nis, threshold, nis / threshold, alarm)
    if not (cfg.fdi_mode == FDI_ON and alarm and k >= det.counters.refractory_until):
        return
    sensor, channel = ukf_block_isolation(uw.nu, uw.S, uw.idx, uw.block_nis, uw.block_dof,
                                          uw.z_iso, thresholds, cfg.n, cfg.m, fdi.dominance)  # fmt: skip
    if sensor < 0:
        return
    det.counters.refractory_until = k + fdi.refractory_steps
    record_event(out, det.counters, k, sensor, channel, CONTROLLER)  # the NIS test
    if fdi.recovery != RECOVER_NONE:  # channel, or the whole sensor
        whole = channel < 0 or fdi.recovery == RECOVER_SENSOR
        exclude_channels(det.excluded, sensor, -1 if whole else channel, cfg.n, cfg.m)


@inlined
def dropouts_step(model, det, y, out, k):
    """The dropout rule (the shared :func:`ftaic.diagnosis.dropout.dropout_step`) on step
    k's reading ``y``; the camera is expected at its frames."""
    sensors = model.sensors
    camera_due = sensors.camera_on and k % sensors.camera_period == 0
    dropout_step(y, k, model.config.n, camera_due, model.fdi.dropout_samples, det.missing_run,
                 det.dropout_row, out.dropouts, det.counters)  # fmt: skip


@inlined
def fdi_step(model, obs, state, work, out, k, nis_dof):
    """Steps 3–4: the detector of ``model.fdi.method`` tests step k's residuals (after F_p
    and F_v have taken theirs) and, in "on" mode, isolates and recovers before the
    controller's belief update."""
    fdi, cfg, det, prec = model.fdi, model.config, state.detector, state.controller.prec
    if fdi.method != CHEBYSHEV and fdi.method != STATIC_SPE:
        nis_step(fdi, cfg, model.sweep, model.ukf.thresholds, det, work.ukf, work.decision, out,
                 k, nis_dof)  # fmt: skip
        return
    if cfg.fdi_mode == FDI_ON:
        dropouts_step(model, det, work.sensor.y, out, k)
    isolation_estimators_step(fdi, obs, cfg, det, state.controller.u_prev,
                              work.sensor.y, model.sensors.camera_on, work.iso, work.belief)  # fmt: skip
    u_prev = state.controller.u_prev
    if cfg.fdi_mode == FDI_MONITOR:
        record_monitor(model.tests[CONTROLLER].channels, work.innov.residual, work.iso, out, k)
        disturbance_rule_step(model, obs, det, u_prev, work, out, k, False)
    elif fdi.method == STATIC_SPE:
        static_spe_step(fdi, cfg, model.sweep, det, prec, work.innov.residual, work.decision,
                        out, k)  # fmt: skip
    else:
        chebyshev_step(model, obs, det, prec, u_prev, work, out, k)
