"""The result of a closed-loop run: named arrays, one row per recorded step."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from ftaic.robots.base import Array


@dataclass(frozen=True)
class SimulationResult:
    """Recorded trajectories. Single runs have shape (K, ·); batches (B, K, ·).

    ``u`` is the torque applied during each step; ``mu_dq`` is μ′ for the AIC; ``residual``
    the stacked innovation [ε_yq, ε_yq̇, ε_yv] (NaN where missing); ``F`` the free energy.
    """

    t: Array
    q: Array
    dq: Array
    mu_q: Array
    mu_dq: Array
    u: Array
    goal: Array
    F: Array
    residual: Array
    y_q: Array
    y_dq: Array
    y_v: Array
    seeds: tuple[int, ...]
    scenario_name: str
    controller: str
    wall_time_s: float
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.q.shape[-1])

    @property
    def batched(self) -> bool:
        return self.q.ndim == 3

    def trial(self, i: int) -> SimulationResult:
        """The i-th trial of a batch as a single-run result."""
        if not self.batched:
            raise ValueError("not a batch result")
        names = ("q", "dq", "mu_q", "mu_dq", "u", "goal", "F", "residual", "y_q", "y_dq", "y_v")
        return SimulationResult(
            t=self.t,
            **{k: getattr(self, k)[i] for k in names},
            seeds=(self.seeds[i],),
            scenario_name=self.scenario_name,
            controller=self.controller,
            wall_time_s=self.wall_time_s,
            extra={k: _trial_of(v, i) for k, v in self.extra.items()},
        )

    def to_frame(self, every: int = 1) -> pd.DataFrame:
        """The SPEC §11 ``trajectory.csv`` columns: t, q, dq, mu_q, mu_dq, u, goal, F."""
        if self.batched:
            raise ValueError("to_frame() takes a single run; use result.trial(i)")
        sl = slice(None, None, every)
        cols: dict[str, Array] = {"t": self.t[sl]}
        for prefix, arr in (
            ("q", self.q),
            ("dq", self.dq),
            ("mu_q", self.mu_q),
            ("mu_dq", self.mu_dq),
            ("u", self.u),
            ("goal", self.goal),
        ):
            for j in range(self.n):
                cols[f"{prefix}{j + 1}"] = arr[sl, j]
        cols["F"] = self.F[sl]
        cols.update(self._fdi_columns(sl))
        return pd.DataFrame(cols)

    def _fdi_columns(self, sl: slice) -> dict[str, Any]:
        """SPEC §11's FDI columns: d2, d2_threshold, alarm, isolated, d2_p, d2_v (+ ours)."""
        x = self.extra
        if "alarm" not in x:
            return {}
        cols: dict[str, Any] = {}
        for suffix, test in (("", "controller"), ("_p", "proprioceptive"), ("_v", "visual")):
            if f"d2_{test}" in x:
                cols[f"d2{suffix}"] = x[f"d2_{test}"][sl]
                if suffix == "":
                    cols["d2_threshold"] = x[f"threshold_{test}"][sl]
                    cols["alarm"] = x["alarm"][sl].astype(int)
                    cols["isolated"] = self._isolated_column()[sl]
        for suffix, test in (("_p", "proprioceptive"), ("_v", "visual")):
            if f"threshold_{test}" in x:
                cols[f"d2{suffix}_threshold"] = x[f"threshold_{test}"][sl]
        return cols

    def _isolated_column(self) -> np.ndarray:
        from ftaic.diagnosis.fdi import SENSOR_NAMES

        col = np.full(len(self.t), "", dtype=object)
        for k, sensor, channel in self.extra.get("events", []) or []:
            col[k] = SENSOR_NAMES[sensor] + ("" if channel < 0 else f":{channel}")
        return col


def _trial_of(value: Any, i: int) -> Any:
    """Trial i of a per-trial extra (arrays, and summaries with a ``trial`` method)."""
    if isinstance(value, np.ndarray):
        return value[i]
    if hasattr(value, "trial"):
        return value.trial(i)
    return value
