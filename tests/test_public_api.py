"""The public API: ``from ftaic import ...`` gives the documented objects, imported lazily, and
the old import paths keep working."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

import ftaic

#: public name -> where it is defined today (the same as ftaic._LAZY, written out again here
#: so that a wrong entry there is caught)
PUBLIC = {
    "load_scenario": "ftaic.scenario",
    "Scenario": "ftaic.scenario",
    "simulate": "ftaic.simulation",
    "simulate_batch": "ftaic.simulation",
    "calibrate": "ftaic.calibration",
    "SimulationResult": "ftaic.sim.result",
    "UAICStepper": "ftaic.control",
}
EAGER = ["ConfigError", "FtaicError", "NotCalibratedError", "NumericalError", "__version__"]


@pytest.mark.parametrize("name", sorted(PUBLIC))
def test_each_public_name_is_the_object_of_its_module(name):
    expected = getattr(importlib.import_module(PUBLIC[name]), name)
    assert getattr(ftaic, name) is expected
    namespace: dict = {}
    exec(f"from ftaic import {name}", namespace)
    assert namespace[name] is expected


def test_the_documented_import_line():
    from ftaic import (  # noqa: F401
        Scenario,
        SimulationResult,
        UAICStepper,
        calibrate,
        load_scenario,
        simulate,
        simulate_batch,
    )
    from ftaic.control import UAICStepper as Stepper

    assert UAICStepper is Stepper


def test_the_table_all_and_dir_agree():
    assert ftaic._LAZY == PUBLIC
    assert set(ftaic.__all__) == set(PUBLIC) | set(EAGER)
    assert len(ftaic.__all__) == len(set(ftaic.__all__))
    assert set(ftaic.__all__) <= set(dir(ftaic))


def test_the_exceptions_and_version_stay_where_they_were():
    from ftaic import errors

    for name in EAGER[:-1]:
        assert getattr(ftaic, name) is getattr(errors, name)
    assert isinstance(ftaic.__version__, str)


def test_an_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'not_a_name'"):
        ftaic.not_a_name  # noqa: B018
    assert not hasattr(ftaic, "UAIC")  # the step object's old name is ftaic.control.UAIC only
    with pytest.raises(ImportError):
        exec("from ftaic import not_a_name", {})


def test_import_ftaic_is_cheap():
    """A fresh interpreter: ``import ftaic`` loads neither numba nor pandas, nor any public
    name's module; the first access to a name loads its module."""
    code = (
        "import sys, ftaic\n"
        "heavy = [m for m in ('numba', 'pandas', 'scipy', 'ftaic.scenario', 'ftaic.control')"
        " if m in sys.modules]\n"
        "assert not heavy, heavy\n"
        "ftaic.load_scenario\n"
        "assert 'ftaic.scenario' in sys.modules\n"
        "print('ok')\n"
    )
    src = str(Path(ftaic.__file__).resolve().parents[1])  # this tree's ftaic, not another
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([src, os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "ok\n"


def test_the_old_paths_still_work():
    from ftaic.calibration import calibrate
    from ftaic.control import UAIC, UAICStepper
    from ftaic.scenario import Scenario, load_scenario
    from ftaic.sim.closed_loop import simulate, simulate_batch
    from ftaic.sim.result import SimulationResult

    assert UAIC is UAICStepper is ftaic.UAICStepper
    assert simulate is ftaic.simulate and simulate_batch is ftaic.simulate_batch
    assert load_scenario is ftaic.load_scenario and Scenario is ftaic.Scenario
    assert calibrate is ftaic.calibrate and SimulationResult is ftaic.SimulationResult
