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
    return scenario_from_dict(read_toml(path, "scenario"), source=str(path))
