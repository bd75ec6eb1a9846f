"""The calibration cache key (docs/conventions.md#fault-detection): it changes with every
setting that changes what a calibration stores and with no other.

The settings are walked from the schema: every leaf field of a scenario gets a value other
than the base scenario's (derived from its type, or from :data:`OTHER_VALUES` where the type
does not give one), so a field added to the schema is tested without being listed here, and
an ``[fdi]`` field that :mod:`ftaic.diagnosis.calibration` does not classify fails
:func:`test_every_fdi_field_is_classified`.
"""

from __future__ import annotations

import dataclasses
import shutil
from collections.abc import Iterator
from typing import Any, Literal, get_args, get_origin

import numpy as np
import pytest

from ftaic.calibration import calibrate, calibration_for
from ftaic.config.fdi_schema import FDI
from ftaic.config.fields import Section
from ftaic.diagnosis.calibration import (
    KEY_FDI_FIELDS,
    NOT_KEY_FDI_FIELDS,
    NOT_KEY_SCENARIO_FIELDS,
    cached_calibration_path,
    calibration_key,
    calibration_problem,
    load_calibration,
    save_calibration,
)
from ftaic.errors import ConfigError
from ftaic.scenario import Scenario, scenario_from_dict

pytestmark = pytest.mark.filterwarnings("ignore:.*belief update oscillates:UserWarning")

#: values for the leaves whose type gives none (an optional field, a list of tables)
OTHER_VALUES: dict[str, Any] = {
    "fdi.sequential.variance_ratio": 3.0,
    "fdi.disturbance.quiet_steps": 300,
    "sensors.camera.rate_hz": 100.0,
    "sensors.camera.gp_box_joints": [[-1.0, 1.0], [-1.0, 1.0]],
    "sensors.camera.gp_sigma": 0.01,
    "controller.kappa_u": 10.0,
    "controller.action_prior": {"kind": "gravity"},
    "targets": [{"t": 0.0, "q": [-0.2, 0.5]}, {"t": 0.1, "q": [0.1, 0.3]}],
    "faults": [{"sensor": "encoder", "kind": "freeze", "channels": [0], "t_start": 0.1}],
    "disturbances": [{"kind": "block", "t_start": 0.05, "duration": 0.05}],
    "fdi.calibration": "another.npz",
    "controller.pid.kp": [500.0, 250.0],
    "controller.pid.kd": [30.0, 15.0],
    "controller.pid.ki": [1000.0, 600.0],
    "controller.pid.i_max": [0.3, 0.2],
}
#: a URDF arm's fields: a planar base takes none of them (test_the_key_changes_with_a_urdf_field;
#: plant.engine = "mujoco", its model error and obstacles need a URDF arm: tests/test_mujoco_plant.py
#: and tests/test_obstacles.py key them; the camera's placement needs a 3-D arm: keyed in
#: test_the_key_changes_with_a_camera_placement)
URDF_LEAVES = ("robot.urdf", "robot.end_effector", "robot.locked_joints", "robot.armature",
               "plant.engine", "plant.model_error.mass", "plant.model_error.inertia",
               "plant.model_error.damping", "plant.model_error.seed", "plant.calibrate_on",
               "obstacles", "sensors.camera.position", "sensors.camera.rpy")  # fmt: skip
#: leaves whose other value needs another field changed with it: gravity from the encoders
#: needs robot.gravity_compensation = true (tests/test_gravity_encoders.py keys it)
COMPANION_LEAVES = ("robot.gravity_compensation_from",)


def base_scenario(**changes: Any) -> Scenario:
    """0.2 s of the planar arm, exact camera, the paper's per-step test (not ``[fdi]``'s
    default, docs/fdi.md#defaults) on with few calibration runs."""
    s = scenario_from_dict(
        {
            "sensors": {"camera": {"model": "exact"}},
            "fdi": {"enabled": True, "calibration_runs": 10, "threshold_runs": 10,
                    "detector": "per_step", "disturbance": {"enabled": False}},
            "targets": [{"t": 0.0, "q": [-0.2, 0.5]}],
            "simulation": {"duration": 0.2},
        }
    )
    return s.updated(changes) if changes else s


def _section(annotation: Any) -> type[Section] | None:
    return annotation if isinstance(annotation, type) and issubclass(annotation, Section) else None


def _literals(annotation: Any) -> list[Any]:
    if get_origin(annotation) is Literal:
        return list(get_args(annotation))
    return [x for arg in get_args(annotation) for x in _literals(arg)]


def leaves(model: type[Section], values: dict, prefix: str = "") -> Iterator[tuple[str, Any, Any]]:
    """(dotted path, annotation, current value) of every field that is not a table."""
    for name, info in model.model_fields.items():
        path = f"{prefix}{name}"
        section = _section(info.annotation)
        if section is not None:
            yield from leaves(section, values[name], path + ".")
        else:
            yield path, info.annotation, values[name]


def other_value(path: str, annotation: Any, value: Any) -> Any:
    """A valid value other than ``value``: another choice of a Literal, the negation of a
    bool, an int + 7, half a float; else :data:`OTHER_VALUES` (None when neither applies)."""
    if path in OTHER_VALUES:
        return OTHER_VALUES[path]
    choices = _literals(annotation)
    if isinstance(value, bool):
        return not value
    if isinstance(value, str) and choices:  # a choice (None: the only one)
        return next((x for x in choices if x != value), None)
    if isinstance(value, str):  # free text
        return value + " (other)"
    if isinstance(value, int):
        return value + 7
    if isinstance(value, float):
        return value / 2 if value else 0.5
    if isinstance(value, list) and value and all(isinstance(x, str) for x in value):
        return value[:-1]
    if isinstance(value, list) and value and all(isinstance(x, float) for x in value):
        return [x / 2 if x else 0.5 for x in value]
    return None


def nested(path: str, value: Any) -> dict:
    """``"a.b.c", v`` → ``{"a": {"b": {"c": v}}}``."""
    for part in reversed(path.split(".")):
        value = {part: value}
    return value


def in_key(path: str) -> bool:
    """The module's classification: does the leaf at ``path`` change the calibration?"""
    parts = path.split(".")
    if parts[0] == "fdi":
        return parts[1] in KEY_FDI_FIELDS
    return not any(path == p or path.startswith(p + ".") for p in NOT_KEY_SCENARIO_FIELDS)


LEAVES = [leaf for leaf in leaves(Scenario, base_scenario().model_dump())
          if leaf[0] not in URDF_LEAVES + COMPANION_LEAVES]  # fmt: skip
KEYED = [path for path, _, _ in LEAVES if in_key(path)]
NOT_KEYED = [path for path, _, _ in LEAVES if not in_key(path)]


def change_of(path: str) -> dict:
    """The nested change that gives the leaf at ``path`` its other value."""
    annotation, value = next((a, v) for p, a, v in LEAVES if p == path)
    return nested(path, other_value(path, annotation, value))


def changed(path: str) -> Scenario:
    return base_scenario().updated(change_of(path))


def test_every_fdi_field_is_classified():
    keyed, not_keyed = set(KEY_FDI_FIELDS), set(NOT_KEY_FDI_FIELDS)
    assert not keyed & not_keyed, "a field is in both lists"
    unclassified = set(FDI.model_fields) - keyed - not_keyed
    assert not unclassified, (
        f"fdi fields {sorted(unclassified)}: add each to KEY_FDI_FIELDS (it changes what a "
        "calibration stores) or NOT_KEY_FDI_FIELDS, with the reason"
    )
    assert keyed | not_keyed == set(FDI.model_fields), "a classified field left the schema"


def test_the_fields_outside_the_key_exist():
    paths = {path for path, _, _ in LEAVES}
    for name in NOT_KEY_SCENARIO_FIELDS:
        assert name in paths, name


@pytest.mark.parametrize(("path", "annotation", "value"), LEAVES, ids=[x[0] for x in LEAVES])
def test_every_leaf_has_another_value(path, annotation, value):
    other = other_value(path, annotation, value)
    assert other is not None and other != value, f"give {path} a value in OTHER_VALUES"


@pytest.mark.parametrize("path", KEYED)
def test_the_key_changes_with(path):
    assert calibration_key(changed(path)) != calibration_key(base_scenario())


@pytest.mark.parametrize("path", NOT_KEYED)
def test_the_key_ignores(path):
    assert calibration_key(changed(path)) == calibration_key(base_scenario())


def ur5_base() -> Scenario:
    """The base scenario on the UR5 (a URDF arm, a 3-D camera)."""
    arm = {"model": "urdf", "urdf": "ur5_robot", "end_effector": "tool0", "q0": [0.0] * 6,
           "dq0": [0.0] * 6}  # fmt: skip
    sized = {"targets": [{"t": 0.0, "q": [0.1] * 6}], "controller": {"precision": {"prior": 0.1}}}
    return base_scenario().updated({"robot": arm, **sized})


@pytest.mark.parametrize(
    ("field", "value"),
    [("urdf", "ur5_joint_limited_robot"), ("end_effector", "ee_link"), ("armature", 0.2)],
)
def test_the_key_changes_with_a_urdf_field(field, value, tmp_path):
    """A URDF arm's file (its name or its content), end effector and armature are keyed."""
    pytest.importorskip("pinocchio", reason="URDF arms need the panda extra")
    from ftaic.robots.urdf import find_urdf

    base = ur5_base()
    assert calibration_key(base.updated({"robot": {field: value}})) != calibration_key(base)
    copy = tmp_path / "arm.urdf"
    copy.write_text(find_urdf("ur5_robot").read_text())
    mine = base.updated({"robot": {"urdf": str(copy)}})
    key = calibration_key(mine)
    copy.write_text(copy.read_text().replace('name="ur5"', 'name="ur5b"', 1))
    assert calibration_key(mine) != key  # the same path, another content


def test_the_key_changes_with_a_camera_placement():
    """A camera's position and rpy change its readings, so the calibration: each is keyed
    (left out, neither is in the key: the key from before the fields existed)."""
    pytest.importorskip("pinocchio", reason="URDF arms need the panda extra")
    base = ur5_base()
    keys = {calibration_key(base)}
    for change in ({"position": [0.0, 0.0, 1.0]}, {"rpy": [3.14, 0.0, 0.0]},
                   {"position": [0.0, 0.0, 1.0], "rpy": [3.14, 0.0, 0.0]}):  # fmt: skip
        keys.add(calibration_key(base.updated({"sensors": {"camera": change}})))
    assert len(keys) == 4


def test_keyed_changes_give_distinct_keys():
    keys = {calibration_key(changed(path)) for path in KEYED}
    assert len(keys) == len(KEYED)


# -- the classification against real calibrations ----------------------------------------


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("FTAIC_CACHE_DIR", str(tmp_path / "cache"))


def _calibrate(s: Scenario):
    return calibrate(s, workers=1, reference=True)[0]


@pytest.fixture(scope="module")
def base_calibration():
    return _calibrate(base_scenario())


def test_every_setting_outside_the_key_leaves_the_calibration_as_it_is(base_calibration):
    s = base_scenario()
    for path in NOT_KEYED:  # all at once
        s = s.updated(change_of(path))
    assert calibration_key(s) == calibration_key(base_scenario())
    cal = _calibrate(s)
    assert set(cal.moments) == set(base_calibration.moments)
    for name, m in base_calibration.moments.items():
        assert np.array_equal(cal.moments[name].mean, m.mean)
        assert np.array_equal(cal.moments[name].cov, m.cov)
    # the levels are max d²/n_r: α enters as ·α then /α, equal to rounding
    assert cal.levels == pytest.approx(base_calibration.levels, rel=1e-12)
    assert cal.union_level == pytest.approx(base_calibration.union_level, rel=1e-12)


def test_threshold_form_changes_the_stored_levels(base_calibration):
    literal = _calibrate(base_scenario(fdi={"threshold_form": "paper_literal"}))
    for name, m in base_calibration.moments.items():
        assert np.array_equal(literal.moments[name].cov, m.cov)  # the moments do not change
        n_r = m.mean.shape[-1]  # every channel is read at every step here
        # max d/n_r = sqrt(max d²/n_r · n_r)/n_r: another number under the same moments
        expected = np.sqrt(base_calibration.levels[name] * n_r) / n_r
        assert literal.levels[name] == pytest.approx(expected, rel=1e-9)
        assert literal.levels[name] != pytest.approx(base_calibration.levels[name], rel=1e-3)


# -- a cache entry is checked on load (issue #13) ------------------------------------------


def test_another_scenarios_calibration_in_the_cache_is_said_and_recomputed():
    """A readable, valid calibration of another set-up copied over the cache entry (a wrong
    but well-formed file): detected by its key, said in one line, recomputed; the result is
    what a clean cache gives."""
    s, other = base_scenario(), base_scenario(simulation={"duration": 0.3})
    clean = calibration_for(s)
    path = cached_calibration_path(s)
    calibration_for(other)
    shutil.copy(cached_calibration_path(other), path)
    said: list[str] = []
    again = calibration_for(s, announce=said.append)
    assert any("is not this scenario's" in line and "another set-up" in line for line in said)
    for name, m in clean.moments.items():
        assert np.array_equal(again.moments[name].mean, m.mean)
        assert np.array_equal(again.moments[name].cov, m.cov)
    assert calibration_problem(*load_calibration(path), s) is None  # the entry is rewritten


@pytest.mark.parametrize("damage", ["nan", "shape"])
def test_a_calibration_file_with_its_key_but_damaged_moments_is_refused(tmp_path, damage):
    """The key matches but the moments are not finite or not of the scenario's shape."""
    s = base_scenario()
    cal, meta = calibrate(s, workers=1)
    m = cal.moments["controller"]
    bad = m.mean.copy()
    if damage == "nan":
        bad[3, 0] = np.nan
    else:
        bad = bad[:-1]
    moments = dict(cal.moments, controller=dataclasses.replace(m, mean=bad))
    path = tmp_path / "cal.npz"
    save_calibration(dataclasses.replace(cal, moments=moments), meta, path)
    with pytest.raises(ConfigError, match="fdi.calibration: .* controller moments"):
        calibration_for(s.updated({"fdi": {"calibration": str(path)}}))


@pytest.mark.parametrize("camera", [True, False])
def test_a_scenarios_own_cached_calibration_is_used_as_it_is(camera):
    """The load check accepts the scenario's own entry, with or without a camera: the
    second call is a cache hit (nothing said, the same moments)."""
    s = base_scenario(sensors={"camera": {"enabled": camera}})
    first = calibration_for(s)
    said: list[str] = []
    again = calibration_for(s, announce=said.append)
    assert said == []
    assert set(again.moments) == set(first.moments) == (
        {"controller", "proprioceptive", "visual"} if camera else {"controller", "proprioceptive"}
    )
    for name, m in first.moments.items():
        assert np.array_equal(again.moments[name].mean, m.mean)
