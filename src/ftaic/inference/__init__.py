"""Active inference: prediction errors, free energies, the AIC and the u-AIC."""

from ftaic.inference.aic import AIC, AICSettings, AICState
from ftaic.inference.base import CameraModel, StepDiagnostics
from ftaic.inference.pid import PIDGains
from ftaic.inference.precision import SensoryPrecision
from ftaic.inference.uaic import UAIC, ActionPrior, UAICSettings, UAICState

__all__ = [
    "AIC",
    "UAIC",
    "AICSettings",
    "AICState",
    "ActionPrior",
    "CameraModel",
    "PIDGains",
    "SensoryPrecision",
    "StepDiagnostics",
    "UAICSettings",
    "UAICState",
]
