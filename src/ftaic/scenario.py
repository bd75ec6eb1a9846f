"""Scenario files (docs/scenario-format.md): a validated description of one run, loaded from TOML.

Field names are a contract: fields may be added, never renamed. Every error is one line that
names the file, the field path, the value received and what is expected (``ConfigError``).
The format, field by field: ``ftaic schema scenario`` or ``docs/scenario-format.md``.

This module is where users import scenarios from; the code is in :mod:`ftaic.config`
(schema, checks, messages, TOML, converters).
"""

from __future__ import annotations

from pydantic import BaseModel, ValidationError

from ftaic.config import merge as _merge
from ftaic.config import messages as _messages
from ftaic.config import scenario_checks as _checks
from ftaic.config import scenario_schema as _schema
from ftaic.config import toml_io as _toml_io
from ftaic.config.convert import as_vector, scenario_gp_box
from ftaic.config.fdi_schema import FDI, ProprioceptiveEstimator, StaticThresholds, VisualEstimator
from ftaic.config.fields import Matrix, NonNegFloat, PositiveFloat, ScalarOrVector, Vector
from ftaic.config.scenario_checks import check_consistency
from ftaic.config.scenario_load import load_scenario, scenario_from_dict
from ftaic.config.scenario_schema import (
    PID,
    SCENARIO_ERRORS,
    ActionPriorSection,
    Camera,
    Controller,
    Disturbance,
    Encoder,
    FaultSection,
    Precision,
    RobotSection,
    Scenario,
    Sensors,
    Simulation,
    Target,
    Velocity,
)
from ftaic.errors import ConfigError
from ftaic.robots import ROBOT_DIMS
from ftaic.vocabulary import TestName

__all__ = [
    "FDI",
    "PID",
    "ROBOT_DIMS",
    "ActionPriorSection",
    "Camera",
    "ConfigError",
    "Controller",
    "Disturbance",
    "Encoder",
    "FaultSection",
    "Matrix",
    "NonNegFloat",
    "PositiveFloat",
    "Precision",
    "ProprioceptiveEstimator",
    "RobotSection",
    "ScalarOrVector",
    "Scenario",
    "Sensors",
    "Simulation",
    "StaticThresholds",
    "Target",
    "TestName",
    "Vector",
    "Velocity",
    "VisualEstimator",
    "as_vector",
    "check_consistency",
    "load_scenario",
    "scenario_from_dict",
    "scenario_gp_box",
]

# Private names that were this module's own before the code moved to ftaic.config: not the
# public interface, kept for the scripts that import them.
_Section = _schema._Section
_ALL_TESTS = _schema._ALL_TESTS
_deep_merge = _merge.deep_merge
_drop_none = _toml_io.drop_none
_length_ok = _checks._length_ok
_N, _M = _messages._N, _messages._M
_WEIGHTS, _GAIN = _messages._WEIGHTS, _messages._GAIN
_HINTS = _messages.SCENARIO_HINTS
_REQUIRED = _messages.SCENARIO_REQUIRED  # what to write after "add <key> = "
_EXPECTED = _messages._EXPECTED
_BOUND_ERRORS = _messages._BOUND_ERRORS
_is_union_tag = _messages._is_union_tag
_path = _messages._path
_key = _messages._key
_lookup = _messages._lookup
_show = _messages.show
_strip_optional = _messages._strip_optional
_expected = _messages._expected


def _section_at(loc: tuple, root: type[BaseModel] | None = None) -> type[BaseModel] | None:
    """The section model that ``loc`` points into, from ``root`` (default the scenario)."""
    return _messages._section_at(loc, Scenario if root is None else root)


def _unknown_key(source: str, loc: tuple, data: dict) -> str:
    return _messages._unknown_key(source, loc, data, Scenario)


def _format_validation_error(exc: ValidationError, source: str, data: dict) -> str:
    """One line: file, field path, value received, what is expected (first problem only)."""
    return _messages.format_validation_error(exc, source, data, SCENARIO_ERRORS)
