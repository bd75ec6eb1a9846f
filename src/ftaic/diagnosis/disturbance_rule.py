"""The disturbance rule on the reference path, batched over trials: q̈ and g_v with the
NumPy robot and camera model, then the shared functions of
:mod:`ftaic.diagnosis.disturbance` trial by trial (docs/fdi.md#disturbances)."""

from __future__ import annotations

import numpy as np

from ftaic.diagnosis.disturbance import (
    SENSOR_FAULT,
    DisturbanceLog,
    DisturbanceModel,
    DisturbanceState,
    disturbance_step,
    new_disturbance_log,
    new_disturbance_state,
    residuals_step,
)


def copied(state: DisturbanceState) -> DisturbanceState:
    return DisturbanceState(*(a.copy() for a in state))


class DisturbanceRule:
    """Residuals, statistics and decision of the rule for a batch; ``model.enabled`` False:
    it never runs (every trial is free to isolate)."""

    def __init__(self, model: DisturbanceModel, robot, camera, n: int, m: int,  # noqa: ANN001
                 dt: float, camera_period: int) -> None:  # fmt: skip
        self.model, self.robot, self.camera = model, robot, camera
        self.n, self.m, self.dt, self.camera_period = n, m, dt, camera_period

    def start(self, q0: np.ndarray, dq0: np.ndarray) -> tuple[DisturbanceState, DisturbanceLog]:
        st = new_disturbance_state(q0, dq0, self.m, self.model.window,
                                   self.model.drifts.shape[0])  # fmt: skip
        return st, new_disturbance_log(q0.shape[0])

    def inputs(self, st: DisturbanceState, y: np.ndarray, u_prev: np.ndarray, k: int) -> None:
        """q̈ at the observer and at the last readings (NaN where those are missing) and
        g_v at the encoder readings (NaN off the camera's frames or without them), into
        ``st.accel`` and ``st.camera``."""
        n = self.n
        st.accel[:, 0] = self.robot.forward_dynamics(st.observer[:, :n], st.observer[:, n:],
                                                     u_prev)  # fmt: skip
        last = np.isfinite(st.previous).all(axis=1)
        prev = np.where(last[:, None], st.previous, 0.0)
        st.accel[:, 1] = np.where(last[:, None],
                                  self.robot.forward_dynamics(prev[:, :n], prev[:, n:], u_prev),
                                  np.nan)  # fmt: skip
        st.camera[:] = np.nan
        if self.camera is None or k % self.camera_period != 0:
            return
        seen = np.isfinite(y[:, :n]).all(axis=1)
        if seen.any():
            st.camera[seen] = self.camera.mean(y[seen, :n])

    def residuals(self, k: int, st: DisturbanceState, y: np.ndarray,
                  u_prev: np.ndarray) -> DisturbanceState:  # fmt: skip
        """Calibration ("monitor"): the step's residuals only (``st.residual``)."""
        st = copied(st)
        self.inputs(st, y, u_prev, k)
        for b in range(y.shape[0]):
            residuals_step(self.model, DisturbanceState(*(a[b] for a in st)), y[b], self.n,
                           self.dt, k)  # fmt: skip
        return st

    def step(self, k: int, st: DisturbanceState, log: DisturbanceLog, counters: np.ndarray,
             y: np.ndarray, u_prev: np.ndarray, alarm: np.ndarray):  # noqa: ANN201
        """The rule at step k on copies: (state, log, counters, whether each trial may
        isolate: its label is SENSOR_FAULT)."""
        st, log, counters = copied(st), DisturbanceLog(*(a.copy() for a in log)), counters.copy()
        self.inputs(st, y, u_prev, k)
        labels = np.empty(y.shape[0], dtype=np.int64)
        for b in range(y.shape[0]):
            labels[b] = disturbance_step(self.model, DisturbanceState(*(a[b] for a in st)),
                                         counters[b], DisturbanceLog(*(a[b] for a in log)),
                                         y[b], bool(alarm[b]), self.n, self.dt, k)  # fmt: skip
        return st, log, counters, labels == SENSOR_FAULT
