"""ftaic: fault-tolerant control of robot manipulators with unbiased active inference.

Implements Baioumy, Pezzato, Ferrari, Hernandez Corbato and Hawes, "Fault-tolerant Control of
Robot Manipulators with Sensory Faults using Unbiased Active Inference" (ECC 2021).

The public API: ``from ftaic import load_scenario, simulate, UAICStepper, ...`` (see
``__all__``). Those names are imported on first use (PEP 562), so ``import ftaic`` stays
cheap: it does not load numba, pandas or the GP.
"""

from __future__ import annotations

from importlib import import_module as _import_module
from importlib.metadata import PackageNotFoundError as _PackageNotFoundError
from importlib.metadata import version as _version
from typing import Any as _Any

try:
    __version__ = _version("ftaic")
except _PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

from ftaic.errors import ConfigError, FtaicError, NotCalibratedError, NumericalError

#: public name -> the module that defines it, imported on first access. The one place to
#: update when a module moves.
_LAZY: dict[str, str] = {
    "Scenario": "ftaic.scenario",
    "load_scenario": "ftaic.scenario",
    "simulate": "ftaic.simulation",
    "simulate_batch": "ftaic.simulation",
    "SimulationResult": "ftaic.sim.result",
    "calibrate": "ftaic.calibration",
    "UAICStepper": "ftaic.control",
}

__all__ = [
    "ConfigError",
    "FtaicError",
    "NotCalibratedError",
    "NumericalError",
    "__version__",
    *_LAZY,
]


def __getattr__(name: str) -> _Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(_import_module(module), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
