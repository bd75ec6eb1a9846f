"""The plant's sections of the scenario file (docs/scenario-format.md): ``[plant]``, its
``[plant.model_error]``, and the ``[[obstacles]]`` of MuJoCo's scene (docs/urdf.md#obstacles).

Field names are a contract: fields may be added, never renamed. Units: positions and sizes m,
angles rad.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from ftaic.config.fields import PositiveFloat, Section
from ftaic.vocabulary import CalibrationPlant, ObstacleShape, PlantEngine

_Fraction = Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False)]
_Point = Annotated[list[Annotated[float, Field(allow_inf_nan=False)]],
                   Field(min_length=3, max_length=3)]  # fmt: skip


class ModelError(Section):
    """``[plant.model_error]``: the true arm off the controller's model, as a real robot is
    (docs/urdf.md#model-error): each link's mass, each link's principal inertias and each
    joint's damping times 1 ± the fraction, the signs drawn with ``seed``. MuJoCo plant only."""

    mass: _Fraction = Field(default=0.0, description="fraction off each link's mass (0.1: ±10 %)")
    inertia: _Fraction = Field(
        default=0.0, description="fraction off each link's principal inertias"
    )
    damping: _Fraction = Field(default=0.0, description="fraction off each joint's damping")
    seed: Annotated[int, Field(ge=0)] = Field(
        default=0, description="seed of the signs (one perturbed arm per seed)"
    )


class Plant(Section):
    """``[plant]``: what steps the true arm; the controller keeps its own model (docs/urdf.md#mujoco-as-the-plant)."""

    engine: PlantEngine = Field(
        default="internal",
        description="internal (the robot model and simulation.integrator) or mujoco (the "
        "URDF compiled by MuJoCo, its Euler or RK4; needs robot.model panda or urdf)",
    )
    model_error: ModelError = Field(
        default_factory=ModelError, description="the true arm's parameters off the model's"
    )
    calibrate_on: CalibrationPlant = Field(
        default="plant",
        description="where the detector's healthy calibration runs: plant (this plant, its model "
        "error and obstacles; with MuJoCo on the reference path) or model (the controller's "
        "model, the internal plant, without obstacles: as a detector calibrated in simulation "
        "meets the real arm; shares the internal twin's cache; docs/urdf.md#obstacles)",
    )


class Obstacle(Section):
    """``[[obstacles]]``: a fixed box or sphere in MuJoCo's scene that the arm's collision
    geometry can hit (docs/urdf.md#obstacles): the contact force is the disturbance, where
    the internal plant needs the scripted ``block``. MuJoCo plant only."""

    shape: ObstacleShape = Field(description="box or sphere")
    position: _Point = Field(description="centre in the robot's base frame, [x, y, z] (m)")
    size: list[PositiveFloat] = Field(
        description="box: its three half-lengths [a, b, c]; sphere: its radius [r] (m)"
    )
    rpy: _Point = Field(
        default=[0.0, 0.0, 0.0],
        description="a box's orientation: roll, pitch, yaw about the base frame's x, y, z (rad)",
    )
