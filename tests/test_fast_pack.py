"""Every settings field reaches the compiled loop, or is declared not to (ftaic.fast.pack).

For each settings class the packers read, its fields are exactly those of ``PACKED`` and
``NOT_PACKED``; and changing any packed field (to another valid value) changes the layout field
``PACKED`` names, so a field cannot be declared packed and silently ignored.
"""

from __future__ import annotations

import dataclasses
from functools import cache
from typing import get_args

import numpy as np
import pytest

from ftaic import vocabulary as V
from ftaic.baselines.ukf import UKFSettings
from ftaic.diagnosis.disturbance import DisturbanceSettings
from ftaic.diagnosis.fdi import FDISettings, FDISystem
from ftaic.diagnosis.isolation import IsolationSettings
from ftaic.fast.pack import NOT_PACKED, PACKED, pack_model
from ftaic.inference import AIC, UAIC, ActionPrior, AICSettings, PIDGains, UAICSettings
from ftaic.inference.estimator import EstimatorSettings
from ftaic.scenario import load_scenario
from ftaic.sensors.faults import ScheduledFault
from ftaic.sensors.suite import SensorSuite
from ftaic.sim.build import build_run

from .conftest import SCENARIOS, shortened

CLASSES = (UAICSettings, PIDGains, ActionPrior, AICSettings, EstimatorSettings, FDISettings,
           IsolationSettings, DisturbanceSettings, UKFSettings, SensorSuite)  # fmt: skip
CHOICES = {"prediction": V.PREDICTIONS, "belief_start": V.BELIEF_STARTS,
           "recovery": V.RECOVERIES, "method": V.DETECTION_METHODS,
           "threshold_form": V.THRESHOLD_FORMS, "i_clamp": ("symmetric", "upper"),
           "kind": ("constant", "gravity"),
           "visual_prediction": get_args(V.VisualPrediction),
           "detector": get_args(V.DetectorName)}  # fmt: skip


@cache
def setup(name: str = "paper_healthy"):
    s = shortened(load_scenario(SCENARIOS / f"{name}.toml"), 0.05)
    s = s.updated({"sensors": {"camera": {"model": "exact"}}, "fdi": {"enabled": True}})
    return build_run(s)


def packed(run_setup):
    return pack_model(run_setup, "on", run_setup.n_steps, np.ones(1))


def layout_value(model, path: str):
    value = model
    for part in path.split("."):
        value = getattr(value, part)
    return value


def other(name: str, value):
    """Another valid value of a settings field."""
    if name in CHOICES:
        return next(c for c in CHOICES[name] if c != value)
    if isinstance(value, bool):
        return not value
    if isinstance(value, int):
        return value + 1
    if isinstance(value, float):
        return 7.0 if not np.isfinite(value) else value * 1.37 + 0.11
    if isinstance(value, np.ndarray):
        return value * 1.37 + 0.5
    if isinstance(value, tuple) and value and isinstance(value[0], float):
        return tuple(x * 1.37 + 0.11 if np.isfinite(x) else 7.0 for x in value)
    if name == "torque_limit":  # None on the planar presets: no limit
        return np.array([5.0, 3.0]) if value is None else value * 0.5
    if name == "faults":
        return (ScheduledFault("encoder", "bias", (0,), 1, 10, 0.1),)
    if name == "camera":
        return None
    raise AssertionError(f"no other value for {name} = {value!r}")


def perturbed_setup(cls, field: str):
    """The set-up with one field of one settings object changed."""
    base = setup()
    ctrl, fdi = base.controller, base.fdi
    if cls is UAICSettings:
        if field == "pid":
            value = dataclasses.replace(ctrl.settings.pid, kp=ctrl.settings.pid.kp + 1.0)
        elif field == "action_prior":
            value = ActionPrior("gravity", np.ones(2))
        else:
            value = other(field, getattr(ctrl.settings, field))
        new = UAIC(dataclasses.replace(ctrl.settings, **{field: value}), ctrl.camera, ctrl.robot)
        return base, dataclasses.replace(base, controller=new)
    if cls is PIDGains:
        pid = ctrl.settings.pid
        new_pid = dataclasses.replace(pid, **{field: other(field, getattr(pid, field))})
        new = UAIC(dataclasses.replace(ctrl.settings, pid=new_pid), ctrl.camera, ctrl.robot)
        return base, dataclasses.replace(base, controller=new)
    if cls is ActionPrior:
        prior = ActionPrior("constant", np.ones(2), np.full(2, 0.5))
        with_prior = dataclasses.replace(
            base,
            controller=UAIC(
                dataclasses.replace(ctrl.settings, action_prior=prior), ctrl.camera, ctrl.robot
            ),  # fmt: skip
        )
        changed = dataclasses.replace(prior, **{field: other(field, getattr(prior, field))})
        new = UAIC(dataclasses.replace(ctrl.settings, action_prior=changed), ctrl.camera,
                   ctrl.robot)  # fmt: skip
        return with_prior, dataclasses.replace(base, controller=new)
    if cls is AICSettings:
        aic_base = setup("authors_matlab_aic")
        s = aic_base.controller.settings
        new = AIC(dataclasses.replace(s, **{field: other(field, getattr(s, field))}),
                  aic_base.controller.camera)  # fmt: skip
        return aic_base, dataclasses.replace(aic_base, controller=new)
    if cls is EstimatorSettings:  # the isolation estimators' (the controller's: UAICSettings)
        est = fdi.est_p.settings
        changed = dataclasses.replace(est, **{field: other(field, getattr(est, field))})
        new = FDISystem(fdi.settings, changed, ctrl.camera, ctrl.robot, fdi.n, fdi.m, True, None)
        if field in ("kappa_mu", "prec_x"):  # FDISystem sets them from its own settings
            return None
        return base, dataclasses.replace(base, fdi=new)
    if cls is DisturbanceSettings:  # the rule's: on in both, one field changed
        rule = DisturbanceSettings()
        changed = dataclasses.replace(rule, **{field: other(field, getattr(rule, field))})
        on, new = (FDISystem(dataclasses.replace(fdi.settings, disturbance=r), fdi.est_p.settings,
                             ctrl.camera, ctrl.robot, fdi.n, fdi.m, True, None)
                   for r in (rule, changed))  # fmt: skip
        return dataclasses.replace(base, fdi=on), dataclasses.replace(base, fdi=new)
    if cls in (FDISettings, IsolationSettings):
        fs = fdi.settings
        if cls is IsolationSettings:
            iso = dataclasses.replace(
                fs.isolation, **{field: other(field, getattr(fs.isolation, field))}
            )
            fs2 = dataclasses.replace(fs, isolation=iso)
        elif field == "isolation":
            fs2 = dataclasses.replace(fs, isolation=IsolationSettings(exclusion_steps=99))
        elif field == "disturbance":
            fs2 = dataclasses.replace(fs, disturbance=DisturbanceSettings())
        else:
            fs2 = dataclasses.replace(fs, **{field: other(field, getattr(fs, field))})
        new = FDISystem(fs2, fdi.est_p.settings, ctrl.camera, ctrl.robot, fdi.n, fdi.m, True, None)
        return base, dataclasses.replace(base, fdi=new)
    if cls is UKFSettings:
        u = UKFSettings()
        return base.with_ukf(u), base.with_ukf(
            dataclasses.replace(u, **{field: other(field, getattr(u, field))})
        )
    if cls is SensorSuite:
        sens = base.sensors
        changed = dataclasses.replace(sens, **{field: other(field, getattr(sens, field))})
        return base, dataclasses.replace(base, sensors=changed)
    raise AssertionError(cls)


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
def test_every_settings_field_is_packed_or_declared_not_to_be(cls):
    fields = {f"{cls.__name__}.{f.name}" for f in dataclasses.fields(cls)}
    declared = {k for k in (*PACKED, *NOT_PACKED) if k.startswith(cls.__name__ + ".")}
    assert fields == declared, (sorted(fields - declared), sorted(declared - fields))
    assert not set(PACKED) & set(NOT_PACKED)


@pytest.mark.parametrize("key", sorted(PACKED))
def test_changing_a_packed_field_changes_the_packed_model(key):
    name, field = key.split(".")
    cls = next(c for c in CLASSES if c.__name__ == name)
    pair = perturbed_setup(cls, field)
    if pair is None:
        pytest.skip(f"{key}: set by the detector's own settings (FDISettings.{field} is tested)")
    path = PACKED[key]
    if cls is EstimatorSettings:  # the same packer as the controller's, into fdi.estimator
        path = "fdi." + path
    before, after = (layout_value(packed(s), path) for s in pair)
    assert not np.array_equal(np.asarray(before), np.asarray(after)), key
