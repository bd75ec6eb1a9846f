"""The plant: what steps the true arm from (q_k, q̇_k) and the applied torque to
(q_{k+1}, q̇_{k+1}) in step 6 of the closed loop (docs/conventions.md#one-step-of-the-closed-loop).

``[plant] engine = "internal"`` (the default) integrates the robot model with
``simulation.integrator``; ``"mujoco"`` steps the same URDF compiled by MuJoCo
(:mod:`ftaic.plants.mujoco_plant`, docs/urdf.md#mujoco-as-the-plant). Either way the controller
keeps its own model. With ``robot.gravity_compensation_from = "encoders"`` the plant has
gravity and the loop adds the servo's G(ŷ_q) to the applied torque
(:mod:`ftaic.plants.gravity`). A plant holds no state between steps: the loop hands it (q, q̇) each
step, so the `block` disturbance (q̇ = 0) and batches of trials need nothing of it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from ftaic.robots.base import Array, Robot
from ftaic.robots.integrators import Integrator, get_integrator

if TYPE_CHECKING:
    from ftaic.config.scenario_schema import Scenario

__all__ = ["InternalPlant", "Plant", "plant_for"]


class Plant(Protocol):
    def step(self, q: Array, dq: Array, u: Array, dt: float) -> tuple[Array, Array]:
        """(q_{k+1}, q̇_{k+1}) from (q_k, q̇_k) of shape (B, n) under the torque u_k held over dt."""
        ...


@dataclass(frozen=True)
class InternalPlant:
    """The robot model integrated by ``simulation.integrator`` (docs/conventions.md#plant-integrators)."""

    robot: Robot
    integrate: Integrator

    def step(self, q: Array, dq: Array, u: Array, dt: float) -> tuple[Array, Array]:
        return self.integrate(self.robot, q, dq, u, dt)


def plant_for(scenario: Scenario, robot: Robot) -> Plant:
    """The plant of a scenario's ``[plant]`` for its ``robot`` (the controller's model); with
    gravity compensated from the encoders, of that arm with gravity
    (:func:`ftaic.plants.gravity.plant_robot`: the loop adds the servo's G(ŷ_q))."""
    from ftaic.plants.gravity import plant_robot

    robot = plant_robot(scenario.robot, robot)
    if scenario.plant.engine == "mujoco":
        from ftaic.plants.mujoco_plant import MujocoPlant

        return MujocoPlant.for_scenario(scenario, robot)
    return InternalPlant(robot, get_integrator(scenario.simulation.integrator))
