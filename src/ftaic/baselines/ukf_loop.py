r"""The UKF baseline in the closed loop: one readable trial (the oracle of the fast path's
``run_batch_fast(..., ukf=settings)``, :func:`ftaic.fast.kernels.run_trial_ukf`).

The Kalman filter of :mod:`ftaic.baselines.ukf` replaces the u-AIC as the controlling
estimator; the action is the u-AIC's PID law on the filter's corrected estimate and its χ²
test on the NIS replaces the Chebyshev detector. Per step k, in the order of SPEC §13:

1. the sensors read y_k (the run's sensors: same noise, faults and camera rate);
2. the UKF corrects its prediction :math:`\hat x_{k|k-1}` (from the previous step's
   predict; the prior at k = 0) with y_k on the usable rows: finite, not excluded by
   recovery, camera rows only when the set-up has a camera model;
3. the test: alarm when :math:`\mathrm{NIS}_k > \chi^2_{1-\alpha}(\mathrm{dof}_k)`
   (α = ``setup.fdi.settings.alpha``, dof = the number of used rows; no test at dof 0);
4. in ``fdi_mode = "on"``, an alarm outside the refractory window (``refractory_steps``
   of the FDI settings after the last isolation) isolates the sensor block (encoder,
   velocity, camera) with the largest :math:`\mathrm{NIS}_s / \chi^2_{1-\alpha}(\dim s)`
   and, in it, for the encoder or velocity block the row with the largest
   :math:`|\nu_i| / \sqrt{S_{ii}}`, for the camera the whole camera (−1) unless one axis
   dominates the other by the isolation ``dominance`` factor (then that axis). The event
   (k, sensor, channel) is recorded; recovery ``"channel"`` excludes the isolated channel
   (the whole camera for −1), ``"sensor"`` its whole sensor, from every later update;
   ``"none"`` excludes nothing;
5. :math:`u_k = f^* = K_p(\mu_d - \hat x_q) + K_d(-\hat x_{\dot q}) + K_i \iota` with
   :math:`\iota \leftarrow \mathrm{clamp}(\iota + \Delta t(\mu_d - \hat x_q))` (the u-AIC's PID
   settings ``controller.settings.pid``; κ_u = ∞, no action prior), delayed by the control
   delay as in the u-AIC loop; the UKF predicts :math:`\hat x_{k+1|k}` with the applied
   torque (one Euler step of the arm);
6. the plant steps (its own integrator, the ``block`` disturbance).

Prior of x_0 (:func:`initial_belief`): x = [q0, q̇0], P0 = diag(σ_q² 1_n, σ_q̇² 1_n) with the
filter's own sensor noise. :func:`matched_settings` gives the filter the scenario's sensor
noise (the defaults are SPEC §2's).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from ftaic.baselines.ukf import UKF, UKFSettings, nis_threshold
from ftaic.diagnosis.isolation import dominant_channel
from ftaic.errors import ConfigError
from ftaic.inference import UAIC
from ftaic.inference.pid import integral_update, pid_action
from ftaic.robots.integrators import get_integrator
from ftaic.sim.build import RunSetup

#: the keys of :func:`run_ukf_loop`'s result holding one row per step
STEP_KEYS = (
    "q",
    "dq",
    "mu_q",
    "mu_dq",
    "u",
    "y_q",
    "y_dq",
    "y_v",
    "residual",
    "nis",
    "threshold",
    "norm",
    "alarm",
)


def matched_settings(setup: RunSetup, base: UKFSettings | None = None) -> UKFSettings:
    """``base`` (default :class:`UKFSettings`) with R from the run's sensors' σ."""
    sens = setup.sensors
    return replace(
        base or UKFSettings(), sigma_q=sens.sigma_q, sigma_dq=sens.sigma_dq, sigma_v=sens.sigma_v
    )


def initial_belief(setup: RunSetup, settings: UKFSettings) -> tuple[np.ndarray, np.ndarray]:
    """The prior of x_0: x = [q0, q̇0] (the scenario's initial state, from which the u-AIC's
    belief starts too) and P0 = diag(σ_q² 1_n, σ_q̇² 1_n) with the filter's own sensor noise
    (``settings.sigma_q``, ``settings.sigma_dq``): one reading's worth of uncertainty."""
    s, n = setup.scenario, setup.robot.n
    x0 = np.concatenate([np.asarray(s.robot.q0, float), np.asarray(s.robot.dq0, float)])
    var = np.concatenate([np.full(n, settings.sigma_q**2), np.full(n, settings.sigma_dq**2)])
    return x0, np.diag(var)


def isolate_block(
    nu: np.ndarray,
    S: np.ndarray,
    used: np.ndarray,
    block_nis: np.ndarray,
    block_dof: np.ndarray,
    thresholds: np.ndarray,
    n: int,
    dominance: float,
) -> tuple[int, int]:
    """(sensor, channel) of step 4 (see the module doc); (−1, −1) when no block was used.

    ``thresholds[d]`` = χ²_{1−α}(d); ties go to the first block / channel."""
    sensor, best = -1, -np.inf
    for b in range(3):
        if block_dof[b] > 0:
            ratio = block_nis[b] / thresholds[block_dof[b]]
            if ratio > best:
                sensor, best = b, ratio
    if sensor < 0:
        return -1, -1
    z = np.zeros(nu.shape[0])
    z[used] = np.abs(nu[used]) / np.sqrt(np.diag(S))
    if sensor == 2:
        return 2, int(dominant_channel(z[None, 2 * n :], dominance)[0])
    lo = 0 if sensor == 0 else n
    return sensor, int(np.argmax(z[lo : lo + n]))


def run_ukf_loop(
    setup: RunSetup, seed: Any, settings: UKFSettings, fdi_mode: str = "on"
) -> dict[str, Any]:
    """One trial of the UKF baseline (module doc); ``seed`` as for ``setup.sensors.start``.

    ``fdi_mode``: "on" (test, isolate, recover), "test" (test only) or "off" (no isolation;
    the NIS is still returned). Returns arrays of :data:`STEP_KEYS`, one row per step:
    q, dq, the corrected estimate mu_q, mu_dq, the applied torque u, the readings y_q, y_dq,
    y_v, the innovation ``residual`` (D,) (NaN on unused rows), nis, threshold
    (χ²_{1−α}(dof), NaN at dof 0), norm = nis / threshold and alarm; plus ``events`` (the
    isolations (k, sensor, channel), empty unless "on") and the final belief ``x``, ``P``.
    """
    if fdi_mode not in ("on", "test", "off"):
        raise ConfigError(f"run_ukf_loop: fdi_mode must be 'on', 'test' or 'off', not {fdi_mode!r}")
    ctrl = setup.controller
    if not isinstance(ctrl, UAIC):
        raise ConfigError("the UKF baseline uses the u-AIC's PID: the set-up needs a u-AIC")
    s = setup.scenario
    robot, dt = setup.robot, s.simulation.dt
    integrate = get_integrator(s.simulation.integrator)
    delay = s.simulation.control_delay_steps
    pid = ctrl.settings.pid
    K, n, m = setup.n_steps, robot.n, robot.task_dim
    D = 2 * n + m
    fdi = setup.fdi.settings if setup.fdi is not None else None
    isolating = fdi is not None and fdi_mode == "on"
    alpha = fdi.alpha if fdi is not None else 0.05
    thresholds = np.array([nis_threshold(d, alpha) for d in range(D + 1)])
    x0, P0 = initial_belief(setup, settings)
    ukf = UKF(robot, ctrl.camera, dt, settings, x0, P0)
    sensors = setup.sensors.start([seed])
    q = np.asarray(s.robot.q0, dtype=float)[None]
    dq = np.asarray(s.robot.dq0, dtype=float)[None]
    commands = np.zeros((delay + 1, n))  # commands[j] = u_{k−j} after this step's push
    iota = np.zeros(n)
    excluded = np.zeros(D, dtype=bool)
    refractory_until = 0
    events: list[tuple[int, int, int]] = []
    widths = {"y_v": m, "residual": D, "nis": 0, "threshold": 0, "norm": 0, "alarm": 0}
    rec: dict[str, Any] = {}
    for key in STEP_KEYS:
        w = widths.get(key, n)
        rec[key] = np.zeros(K, dtype=bool) if key == "alarm" else np.empty((K, w) if w else K)
    for k in range(K):
        reading = sensors.read(k, q, dq)  # 1.
        y = np.concatenate([reading.y_q[0], reading.y_dq[0], reading.y_v[0]])
        inn = ukf.update(y, ~excluded)  # 2.
        x_post = ukf.x.copy()
        threshold = thresholds[inn.dof]  # 3.
        alarm = bool(inn.dof > 0 and inn.nis > threshold)
        if isolating and alarm and k >= refractory_until:  # 4.
            assert fdi is not None
            sensor, channel = isolate_block(
                inn.nu,
                inn.S,
                inn.used,
                inn.block_nis,
                inn.block_dof,
                thresholds,
                n,
                fdi.isolation.dominance,
            )
            if sensor >= 0:
                events.append((k, sensor, channel))
                refractory_until = k + fdi.refractory_steps
                lo, hi = ukf.blocks[sensor]
                if fdi.recovery == "sensor" or (fdi.recovery == "channel" and channel < 0):
                    excluded[lo:hi] = True
                elif fdi.recovery == "channel":
                    excluded[lo + channel] = True
        goal = setup.goals[k]  # 5.
        error = goal - x_post[:n]
        iota = integral_update(iota, error, dt, pid)
        u_k = pid_action(error, -x_post[n:], iota, pid)
        commands = np.roll(commands, 1, axis=0)
        commands[0] = u_k
        u_applied = commands[delay].copy()
        ukf.predict(u_applied)
        values = {
            "q": q[0],
            "dq": dq[0],
            "mu_q": x_post[:n],
            "mu_dq": x_post[n:],
            "u": u_applied,
            "y_q": y[:n],
            "y_dq": y[n : 2 * n],
            "y_v": y[2 * n :],
            "residual": inn.nu,
            "nis": inn.nis,
            "threshold": threshold,
            "norm": inn.nis / threshold,
            "alarm": alarm,
        }
        for key, arr in rec.items():
            arr[k] = values[key]
        if setup.blocked[k]:  # 6.
            dq = np.zeros_like(dq)
        else:
            q, dq = integrate(robot, q, dq, u_applied[None], dt)
    return {**rec, "events": events, "x": ukf.x.copy(), "P": ukf.P.copy()}
