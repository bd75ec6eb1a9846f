"""ftaic: fault-tolerant control of robot manipulators with unbiased active inference.

Implements Baioumy, Pezzato, Ferrari, Hernandez Corbato and Hawes, "Fault-tolerant Control of
Robot Manipulators with Sensory Faults using Unbiased Active Inference" (ECC 2021).
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("ftaic")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

from ftaic.errors import ConfigError, FtaicError, NotCalibratedError, NumericalError

__all__ = ["ConfigError", "FtaicError", "NotCalibratedError", "NumericalError", "__version__"]
