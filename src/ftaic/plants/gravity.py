"""The robot's torque interface compensating gravity (``robot.gravity_compensation``), from the
true joint angles or from its own encoders (``robot.gravity_compensation_from``;
docs/panda.md#gravity-compensation-from-the-encoders).

- ``"true_angles"`` (the default, as before the field existed): the interface adds G(q) at the
  true angles, which cancels the arm's own G(q), so the plant is the arm without gravity,
  M q̈ + C q̇ + D q̇ = u (:func:`ftaic.robots.make_robot`).
- ``"encoders"``: the plant has gravity and the interface adds G at the servo's encoder
  reading ŷ_q,k of the step the torque is applied in (step 6 of
  docs/conventions.md#one-step-of-the-closed-loop),

      M(q) q̈ + C(q, q̇) q̇ + D q̇ + G(q) = u_{k−d} + G(ŷ_q,k),

  ŷ_q,k = y_q,k (noise and faults included) on each finite channel, else the channel's last
  finite reading (q_0 before any): a frozen encoder leaves the torque error G(q) − G(y_frozen),
  a dropout G(q) − G(last reading). The reading is the step's own, not delayed by
  ``control_delay_steps``: the robot's servo reads its encoders at its own rate.

The controller's model is the same either way: the arm without gravity (it believes gravity
compensated). G of the interface is the controller's arm with gravity on (the robot's own
model, not a MuJoCo plant's perturbed one).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ftaic.robots.base import Array, Robot

if TYPE_CHECKING:
    from ftaic.config.scenario_schema import RobotSection

__all__ = ["EncoderGravity", "compensates_from_encoders", "encoder_gravity", "plant_robot"]


def compensates_from_encoders(section: RobotSection) -> bool:
    """Whether the scenario's ``[robot]`` compensates gravity at the encoders' readings."""
    return section.gravity_compensation and section.gravity_compensation_from == "encoders"


def plant_robot(section: RobotSection, robot: Robot) -> Robot:
    """The arm the plant integrates: the controller's ``robot`` (gravity off when compensated
    at the true angles), or, compensating from the encoders, the same arm with gravity."""
    if not compensates_from_encoders(section):
        return robot
    from ftaic.robots import robot_from_section

    return robot_from_section(section.model_copy(update={"gravity_compensation": False}))


@dataclass(eq=False)
class EncoderGravity:
    """The servo's gravity torque G(ŷ_q) of (B, n) trials; ``held`` is ŷ_q, the last finite
    reading of each channel (updated by :meth:`torque`)."""

    robot: Robot  # the arm with gravity
    held: Array  # (B, n)

    def torque(self, y_q: Array) -> Array:
        """G(ŷ_q,k) (B, n) after taking step k's reading y_q (B, n): ŷ_q = y_q where finite."""
        self.held = np.where(np.isfinite(y_q), y_q, self.held)
        return self.robot.gravity_torque(self.held)


def encoder_gravity(section: RobotSection, robot: Robot, q0: Array) -> EncoderGravity | None:
    """The servo's compensation for trials starting at ``q0`` (B, n), or None when nothing is
    added to the command (no compensation, or the true angles': the plant has no gravity)."""
    if not compensates_from_encoders(section):
        return None
    return EncoderGravity(plant_robot(section, robot), np.array(q0, dtype=float))
