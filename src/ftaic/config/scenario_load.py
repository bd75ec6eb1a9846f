"""A scenario from a TOML file or a dict: schema (pydantic), then the cross-field checks.

Every problem is a one-line ``ConfigError`` naming the file, the field path, the value
received and what is expected.
"""

from __future__ import annotations

from pathlib import Path

from pydantic import ValidationError

from ftaic.config.messages import format_validation_error, not_a_table
from ftaic.config.scenario_checks import check_consistency
from ftaic.config.scenario_schema import SCENARIO_ERRORS, Scenario
from ftaic.config.toml_io import read_toml
from ftaic.errors import ConfigError


def scenario_from_dict(data: dict, source: str = "<dict>") -> Scenario:
    """Validate a scenario given as a dict (``source`` names it in the messages)."""
    if not isinstance(data, dict):
        raise ConfigError(not_a_table(source, data))
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, source, data, SCENARIO_ERRORS)) from None
    check_consistency(scenario, source)
    return scenario


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file; every problem is a one-line ``ConfigError``."""
    path = Path(path)
    return scenario_from_dict(read_toml(path, "scenario"), source=str(path))
