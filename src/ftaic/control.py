"""A step object for external control loops (e.g. a ROS node at 1 kHz).

>>> ctrl = UAIC.from_scenario("scenarios/paper_healthy.toml")   # doctest: +SKIP
>>> u = ctrl.step(reading, goal)                                 # doctest: +SKIP

Built on the compiled fast path's pieces (:func:`ftaic.fast.kernels.uaic_step`); the
pure, batched reference controller is :class:`ftaic.inference.UAIC`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ftaic.errors import ConfigError
from ftaic.inference import UAIC as ReferenceUAIC
from ftaic.robots.base import Array
from ftaic.scenario import Scenario, load_scenario
from ftaic.sensors.reading import Reading


class UAIC:
    """u-AIC with its state inside: ``u = ctrl.step(reading, goal)``, one trial."""

    def __init__(self, setup) -> None:  # noqa: ANN001 - a ftaic.sim.build.RunSetup
        from ftaic.fast.driver import _pack, supported

        if not isinstance(setup.controller, ReferenceUAIC):
            raise ConfigError("controller.type: the step API runs the u-AIC; set type = 'uaic'")
        reason = supported(setup)
        if reason is not None:
            raise ConfigError(f"step API: {reason}")
        packed = _pack(setup, "off")
        self._ci, self._cf, self._rp, self._gp = packed[0], packed[1], packed[2], packed[3]
        self._ctrl, prec = packed[7], packed[8]
        self.precision = prec.copy()  # [P_yq, P_yq̇, P_yv]: change to recover a channel
        self.n = setup.robot.n
        self._delay = setup.scenario.simulation.control_delay_steps
        s = setup.scenario
        self.reset(np.asarray(s.robot.q0, dtype=float), np.asarray(s.robot.dq0, dtype=float))

    @classmethod
    def from_scenario(cls, scenario: Scenario | str | Path) -> UAIC:
        """From a scenario (or its TOML file): the controller, sensors' set-up and GP."""
        from ftaic.sim.build import build_run

        s = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        return cls(build_run(s, free_energy=False))

    def reset(self, q0: Array, dq0: Array) -> None:
        """μ_x = [q0, q̇0], μ_u = 0, ι = 0, no past actions."""
        self.mu = np.concatenate([q0, dq0]).astype(float)
        self.mu_u = np.zeros(self.n)
        self.iota = np.zeros(self.n)
        self.u_hist = np.zeros((self._delay + 1, self.n))

    def step(self, reading: Reading | Array, goal: Array) -> Array:
        """One control step; ``reading`` is a :class:`Reading` or the stacked
        [y_q, y_q̇, y_v] (NaN where missing). Returns the torque to apply."""
        from ftaic.fast.kernels import uaic_step

        y = reading.stacked() if isinstance(reading, Reading) else reading
        return uaic_step(
            self._ci,
            self._cf,
            self._rp,
            self._gp,
            self._ctrl,
            self.precision,
            self.mu,
            self.mu_u,
            self.iota,
            self.u_hist,
            np.asarray(y, dtype=float),
            np.asarray(goal, dtype=float),
        )
