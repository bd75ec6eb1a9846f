"""A scenario from a TOML file or a dict: schema (pydantic), then the cross-field checks.

Every problem is a one-line ``ConfigError`` naming the file, the field path, the value
received and what is expected.
"""

from __future__ import annotations

from pathlib import Path

from ftaic.config.scenario_schema import Scenario, scenario_from_dict
from ftaic.config.toml_io import read_toml

__all__ = ["load_scenario", "scenario_from_dict"]


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file; every problem is a one-line ``ConfigError``."""
    path = Path(path)
    data = read_toml(path, "scenario")
    anchor_urdf(data, path.parent)
    return scenario_from_dict(data, source=str(path))


def anchor_urdf(data: dict, folder: Path) -> None:
    """A relative ``robot.urdf`` found beside the scenario file becomes its absolute path
    (a name of example-robot-data stays a name)."""
    robot = data.get("robot")
    urdf = robot.get("urdf") if isinstance(robot, dict) else None
    if isinstance(urdf, str) and not Path(urdf).is_absolute() and (folder / urdf).is_file():
        data["robot"]["urdf"] = str((folder / urdf).resolve())
