"""Plant integrators (docs/conventions.md#plant-integrators).

Each takes the state (q_k, q̇_k) and the torque applied during step k and returns
(q_{k+1}, q̇_{k+1}). All accept leading batch axes.
"""

from __future__ import annotations

from collections.abc import Callable

from ftaic.errors import ConfigError
from ftaic.robots.base import Array, Robot

Integrator = Callable[[Robot, Array, Array, Array, float], tuple[Array, Array]]


def euler_step(robot: Robot, q: Array, dq: Array, u: Array, dt: float) -> tuple[Array, Array]:
    """Explicit Euler, as the authors' Matlab: q_{k+1} = q_k + dt q̇_k (old velocity)."""
    ddq = robot.forward_dynamics(q, dq, u)
    return q + dt * dq, dq + dt * ddq


def semi_implicit_step(
    robot: Robot, q: Array, dq: Array, u: Array, dt: float
) -> tuple[Array, Array]:
    """Semi-implicit (symplectic) Euler: q_{k+1} = q_k + dt q̇_{k+1}."""
    dq_next = dq + dt * robot.forward_dynamics(q, dq, u)
    return q + dt * dq_next, dq_next


def rk4_step(robot: Robot, q: Array, dq: Array, u: Array, dt: float) -> tuple[Array, Array]:
    """Classical fourth-order Runge–Kutta with the torque held over the step."""
    k1q, k1v = dq, robot.forward_dynamics(q, dq, u)
    k2q = dq + 0.5 * dt * k1v
    k2v = robot.forward_dynamics(q + 0.5 * dt * k1q, k2q, u)
    k3q = dq + 0.5 * dt * k2v
    k3v = robot.forward_dynamics(q + 0.5 * dt * k2q, k3q, u)
    k4q = dq + dt * k3v
    k4v = robot.forward_dynamics(q + dt * k3q, k4q, u)
    q_next = q + dt / 6.0 * (k1q + 2 * k2q + 2 * k3q + k4q)
    dq_next = dq + dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return q_next, dq_next


INTEGRATORS: dict[str, Integrator] = {
    "euler": euler_step,
    "semi_implicit": semi_implicit_step,
    "rk4": rk4_step,
}


def get_integrator(name: str) -> Integrator:
    try:
        return INTEGRATORS[name]
    except KeyError:
        raise ConfigError(
            f"simulation.integrator: unknown integrator {name!r}; expected one of "
            f"{sorted(INTEGRATORS)}"
        ) from None
