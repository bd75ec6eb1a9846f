"""Scenario files (docs/conventions.md#scenario-files): the shipped scenarios load, round-trip
through TOML, and every malformed file is one line naming the file, the field path, the value
received and the fix (exit code 2 from the command line, no traceback)."""

from __future__ import annotations

import tomllib
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import tomli_w

from ftaic import cli
from ftaic.errors import ConfigError
from ftaic.scenario import Scenario, load_scenario, scenario_from_dict
from ftaic.sim.build import build_run

from .conftest import SCENARIOS, without_progress

SHIPPED = sorted(SCENARIOS.glob("*.toml"))
#: the base of the malformed cases: u-AIC, camera disabled (no GP), 10 s, one target
BASE = SCENARIOS / "authors_matlab_uaic.toml"


def _base() -> dict[str, Any]:
    return tomllib.loads(BASE.read_text(encoding="utf-8"))


# -- shipped scenarios ---------------------------------------------------------------------


def test_the_shipped_scenarios_are_there():
    names = {p.stem for p in SHIPPED}
    assert {"authors_matlab_aic", "authors_matlab_uaic", "paper_healthy"} <= names
    assert len(SHIPPED) >= 7


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_scenario_loads_and_round_trips(path: Path, tmp_path: Path):
    s = load_scenario(path)
    assert s.name
    assert s.n_steps == round(s.simulation.duration / s.simulation.dt)
    text = s.to_toml()
    again = tmp_path / "again.toml"
    again.write_text(text, encoding="utf-8")
    s2 = load_scenario(again)
    assert s2 == s
    assert s2.model_dump() == s.model_dump()
    assert s2.to_toml() == text  # a fixed point
    assert scenario_from_dict(tomllib.loads(text)) == s


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_scenario_builds_with_a_stable_gradient_step(path: Path):
    # the exact camera map instead of the GP keeps this fast; the stability bound is the same
    s = load_scenario(path).updated({"sensors": {"camera": {"model": "exact"}}})
    if s.robot.model == "panda":
        pytest.importorskip(
            "pinocchio", reason="the Panda needs the panda extra: pip install 'ftaic[panda]'"
        )
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the dt·kappa_mu·lambda_max(H) >= 1 warning fails
        setup = build_run(s, source=str(path))
    assert setup.n_steps == s.n_steps


def test_panda_without_the_extra_is_one_line_naming_it(monkeypatch):
    """With Pinocchio missing, a Panda scenario still loads, and building it says what to
    install (the CLI prints that line and exits 2)."""
    import sys

    monkeypatch.setitem(sys.modules, "pinocchio", None)  # import pinocchio -> ImportError
    s = load_scenario(SCENARIOS / "panda_healthy.toml")
    with pytest.raises(ConfigError) as info:
        build_run(s)
    assert "\n" not in str(info.value) and "pip install 'ftaic[panda]'" in str(info.value)


def test_round_trip_with_every_optional_field(tmp_path: Path):
    s = load_scenario(SCENARIOS / "paper_encoder_fault.toml").updated(
        {
            "sensors": {"camera": {"rate_hz": 30.0, "gp_sigma": 0.005}},
            "controller": {
                "kappa_u": 50.0,
                "prediction": "dynamics",
                "pid": {"kd": [[100.0, 0.0], [20.0, 0.0]], "ki": 10.0, "i_max": 0.5},
                "precision": {"prior": [1.0, 1.0, 0.5, 0.5], "camera": [0.2, 0.3]},
                "action_prior": {"kind": "constant", "u": [0.0, 1.0], "precision": 0.1},
            },
            "faults": [
                {"sensor": "encoder", "kind": "drift", "rate": 0.01, "t_start": 1.0, "t_end": 2.5},
                {"sensor": "camera", "kind": "noise", "sigma": 0.02, "t_start": 3.0},
            ],
            "disturbances": [{"kind": "block", "t_start": 2.0, "duration": 2.999}],
        }
    )
    path = tmp_path / "full.toml"
    path.write_text(s.to_toml(), encoding="utf-8")
    assert load_scenario(path) == s
    assert load_scenario(path).faults[1].t_end is None  # None is dropped, then the default


def test_an_integer_where_a_float_is_expected_is_accepted():
    data = _base()
    data["simulation"]["duration"] = 1
    assert scenario_from_dict(data).simulation.duration == 1.0


def test_updated_validates_the_changes():
    s = load_scenario(BASE)
    with pytest.raises(ConfigError, match=r"<updated>: simulation\.dt: got -1\.0"):
        s.updated({"simulation": {"dt": -1.0}})


# -- malformed scenarios -------------------------------------------------------------------

_DELETE = object()


def edit(*changes: tuple[str, Any]) -> Callable[[dict[str, Any]], None]:
    """Set (or, with ``_DELETE``, remove) dotted keys of the base scenario's data."""

    def apply(data: dict[str, Any]) -> None:
        for dotted, value in changes:
            *parents, leaf = dotted.split(".")
            node = data
            for key in parents:
                node = node.setdefault(key, {})
            if value is _DELETE:
                del node[leaf]
            else:
                node[leaf] = value

    return apply


def fault(**fields: Any) -> Callable[[dict[str, Any]], None]:
    return edit(("faults", [{"sensor": "encoder", "kind": "freeze", "t_start": 1.0} | fields]))


def targets(*items: tuple[float, list[float]]) -> Callable[[dict[str, Any]], None]:
    return edit(("targets", [{"t": t, "q": q} for t, q in items]))


GAIN = "expected a number, a list of 2 numbers or a 2x2 matrix"
WEIGHTS = "expected a number >= 0 or a list of 2 numbers >= 0"
Q = [-0.2, 0.3]

# (id, modification of the base scenario, field path, fragments of the message)
CASES: list[tuple[str, Callable[[dict[str, Any]], None], str, tuple[str, ...]]] = [
    # unknown keys: a typo must not pass silently
    (
        "typo-top-level",
        edit(("simulaton", {"duration": 1.0})),
        "simulaton",
        ("unknown key", "got simulaton = {'duration': 1.0}", "did you mean 'simulation'?"),
    ),
    (
        "typo-nested",
        edit(("controller.kapa_mu", 100.0)),
        "controller.kapa_mu",
        ("unknown key", "got kapa_mu = 100.0", "did you mean 'kappa_mu'?"),
    ),
    (
        "typo-deep",
        edit(("controller.pid.kpp", 1.0)),
        "controller.pid.kpp",
        ("did you mean 'kp'?",),
    ),
    (
        "typo-in-list-item",
        fault(kind="bias", valu=0.1),
        "faults[0].valu",
        ("got valu = 0.1", "did you mean 'value'?"),
    ),
    (
        "typo-of-a-required-key",
        edit(("disturbances", [{"kind": "block", "t_start": 1.0, "duraton": 1.0}])),
        "disturbances[0].duraton",
        ("unknown key", "did you mean 'duration'?"),
    ),
    (
        "unknown-section",
        edit(("sensors.lidar", {"sigma": 0.1})),
        "sensors.lidar",
        ("unknown key", "remove it", "keys allowed here: encoder, velocity, camera"),
    ),
    # wrong types
    ("string-for-float", edit(("simulation.dt", "0.001")), "simulation.dt", ("got '0.001'", "expected a number")),
    ("list-for-scalar", edit(("controller.kappa_mu", [200.0])), "controller.kappa_mu", ("got [200.0]", "expected a number")),
    ("float-for-int", edit(("simulation.seed", 1.5)), "simulation.seed", ("got 1.5", "expected an integer")),
    ("string-for-bool", edit(("sensors.camera.enabled", "no")), "sensors.camera.enabled", ("got 'no'", "expected true or false")),
    ("scalar-for-list", edit(("robot.q0", 0.0)), "robot.q0", ("got 0.0", "expected a list of 2 joint angles")),
    ("scalar-for-table", edit(("controller", 3)), "controller", ("got 3", "expected a table")),
    ("number-for-string", edit(("name", 3)), "name", ("got 3", "expected a string")),
    # type errors on union fields say everything that is accepted
    ("kd-string", edit(("controller.pid.kd", "100")), "controller.pid.kd", ("got '100'", GAIN)),
    ("kp-bad-matrix-entry", edit(("controller.pid.kp", [[1.0, "a"], [0.0, 1.0]])), "controller.pid.kp", ("got [[1.0, 'a'], [0.0, 1.0]]", GAIN)),
    ("ki-table", edit(("controller.pid.ki", {"a": 1.0})), "controller.pid.ki", ("got {'a': 1.0}", GAIN)),
    ("kp-bool", edit(("controller.pid.kp", True)), "controller.pid.kp", ("got True", GAIN)),
    ("i_max-string", edit(("controller.pid.i_max", "big")), "controller.pid.i_max", ("got 'big'", WEIGHTS)),
    ("kappa_u-misspelt-inf", edit(("controller.kappa_u", "infinite")), "controller.kappa_u", ("got 'infinite'", 'expected a number > 0 or "inf"')),
    ("kappa_u-list", edit(("controller.kappa_u", [1.0])), "controller.kappa_u", ("got [1.0]", 'expected a number > 0 or "inf"')),
    ("kappa_u-negative", edit(("controller.kappa_u", -1.0)), "controller.kappa_u", ("got -1.0", 'expected a number > 0 or "inf"')),
    ("precision-string", edit(("controller.precision.encoder", "high")), "controller.precision.encoder", ("got 'high'", WEIGHTS)),
    ("precision-matrix", edit(("controller.precision.camera", [[1.0]])), "controller.precision.camera", ("got [[1.0]]", "expected a number >= 0 or a list of 2 numbers >= 0")),
    ("precision-negative", edit(("controller.precision.velocity", -1.0)), "controller.precision.velocity", ("got -1.0", "expected finite numbers >= 0")),
    # wrong lengths
    ("q0-length-3", edit(("robot.q0", [0.0, 0.0, 0.0])), "robot.q0", ("got [0.0, 0.0, 0.0]", "expected a list of 2 joint angles")),
    ("dq0-length-1", edit(("robot.dq0", [0.0])), "robot.dq0", ("got [0.0]", "expected a list of 2 joint velocities")),
    ("target-q-length-3", targets((0.0, [0.0, 0.1, 0.2])), "targets[0].q", ("got [0.0, 0.1, 0.2]", "expected a list of 2 joint angles")),
    ("kd-3-elements", edit(("controller.pid.kd", [1.0, 2.0, 3.0])), "controller.pid.kd", ("got [1.0, 2.0, 3.0]", GAIN)),
    ("kd-3x3", edit(("controller.pid.kd", [[1.0, 0.0, 0.0]] * 3)), "controller.pid.kd", ("got [[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]", GAIN)),
    ("kd-ragged", edit(("controller.pid.kd", [[1.0, 0.0], [0.0]])), "controller.pid.kd", ("got [[1.0, 0.0], [0.0]]", GAIN)),
    ("i_max-length-3", edit(("controller.pid.i_max", [1.0, 1.0, 1.0])), "controller.pid.i_max", ("got [1.0, 1.0, 1.0]", WEIGHTS)),
    ("precision-length-3", edit(("controller.precision.encoder", [1.0, 1.0, 1.0])), "controller.precision.encoder", ("got [1.0, 1.0, 1.0]", WEIGHTS)),
    ("prior-length-2-uaic", edit(("controller.precision.prior", [1.0, 1.0])), "controller.precision.prior", ("got [1.0, 1.0]", "a list of 4 numbers >= 0 for the uaic")),
    ("distortion-length-1", edit(("sensors.camera.distortion", [1e-3])), "sensors.camera.distortion", ("got [0.001]", "expected a list of 3 numbers")),
    # values out of range
    ("negative-sigma-encoder", edit(("sensors.encoder.sigma", -0.001)), "sensors.encoder.sigma", ("got -0.001", "expected a number >= 0")),
    ("negative-sigma-velocity", edit(("sensors.velocity.sigma", -1.0)), "sensors.velocity.sigma", ("got -1.0", "expected a number >= 0")),
    ("zero-dt", edit(("simulation.dt", 0.0)), "simulation.dt", ("got 0.0", "expected a number > 0")),
    ("negative-dt", edit(("simulation.dt", -0.001)), "simulation.dt", ("got -0.001", "expected a number > 0")),
    ("zero-duration", edit(("simulation.duration", 0.0)), "simulation.duration", ("got 0.0", "expected a number > 0")),
    ("negative-duration", edit(("simulation.duration", -5.0)), "simulation.duration", ("got -5.0", "expected a number > 0")),
    ("infinite-duration", edit(("simulation.duration", float("inf"))), "simulation.duration", ("got inf", "expected a finite number")),
    ("duration-below-dt", edit(("simulation.duration", 1e-4)), "simulation.duration", ("got 0.0001", "at least one step")),
    ("negative-seed", edit(("simulation.seed", -1)), "simulation.seed", ("got -1", "expected a number >= 0")),
    # faults
    ("fault-start-after-end", fault(t_start=12.0), "faults[0].t_start", ("got 12.0", "expected a time within the run (< 10.0 s)")),
    ("fault-start-negative", fault(t_start=-1.0), "faults[0].t_start", ("got -1.0", "expected a number >= 0")),
    ("fault-end-after-run", fault(t_end=11.0), "faults[0].t_end", ("got 11.0", "t_end <= duration (10.0 s)")),
    ("fault-end-before-start", fault(t_start=5.0, t_end=4.0), "faults[0].t_end", ("got 4.0", "expected t_start (5.0 s) < t_end")),
    ("fault-channel-out-of-range", fault(channels=[2]), "faults[0].channels", ("got [2]", "expected indices 0..1 of the encoder")),
    ("fault-channel-negative", fault(channels=[-1]), "faults[0].channels[0]", ("got -1", "expected a number >= 0")),
    ("fault-channels-empty", fault(channels=[]), "faults[0].channels", ("got []", "expected indices 0..1")),
    ("bias-without-value", fault(kind="bias"), "faults[0].value", ("required key is missing", "add value = ")),
    ("gain-without-value", fault(kind="gain"), "faults[0].value", ("a 'gain' fault needs it",)),
    ("drift-without-rate", fault(kind="drift"), "faults[0].rate", ("a 'drift' fault needs it", "add rate = ")),
    ("camera-fault-camera-disabled", fault(sensor="camera", kind="bias", value=0.04), "faults[0].sensor", ("got 'camera'", "the camera is disabled", "set it to true or remove this fault")),
    ("fault-without-start", edit(("faults", [{"sensor": "encoder", "kind": "freeze"}])), "faults[0].t_start", ("required key is missing", "add t_start = ")),
    ("unknown-fault-kind", fault(kind="explode"), "faults[0].kind", ("got 'explode'", "expected one of 'freeze', 'bias', 'drift', 'gain', 'noise' or 'dropout'")),
    ("unknown-sensor", fault(sensor="lidar"), "faults[0].sensor", ("got 'lidar'", "expected one of 'encoder', 'velocity' or 'camera'")),
    # targets
    ("target-after-end", targets((0.0, Q), (12.0, Q)), "targets[1].t", ("got 12.0", "expected a time before the end of the run (10.0 s)")),
    ("targets-not-increasing", targets((0.0, Q), (5.0, Q), (3.0, Q)), "targets[2].t", ("got 3.0", "increasing time order (after targets[1].t = 5.0)")),
    ("targets-same-time", targets((0.0, Q), (0.0, Q)), "targets[1].t", ("got 0.0", "increasing time order")),
    ("first-target-not-at-0", targets((1.0, Q)), "targets[0].t", ("got 1.0", "expected the first target at t = 0.0")),
    ("negative-target-time", targets((-1.0, Q)), "targets[0].t", ("got -1.0", "expected a number >= 0")),
    ("no-targets", edit(("targets", _DELETE)), "targets", ("required key is missing", "add a [[targets]] table")),
    ("empty-targets", edit(("targets", [])), "targets", ("got []", "at least one [[targets]] table")),
    ("target-without-q", edit(("targets", [{"t": 0.0}])), "targets[0].q", ("required key is missing", "add q = ")),
    # unknown names of integrators, controllers, models, disturbances
    ("unknown-integrator", edit(("simulation.integrator", "rk45")), "simulation.integrator", ("got 'rk45'", "expected one of 'euler', 'semi_implicit' or 'rk4'")),
    ("unknown-controller-type", edit(("controller.type", "mpc")), "controller.type", ("got 'mpc'", "expected one of 'uaic' or 'aic'")),
    ("unknown-robot-model", edit(("robot.model", "ur5")), "robot.model", ("got 'ur5'", "'planar2dof', 'heavy', 'panda' or 'urdf'")),
    ("unknown-disturbance", edit(("disturbances", [{"kind": "push", "t_start": 1.0, "duration": 1.0}])), "disturbances[0].kind", ("got 'push'", "expected one of 'block'")),
]  # fmt: skip


def _write(tmp_path: Path, modify: Callable[[dict[str, Any]], None]) -> Path:
    data = _base()
    modify(data)
    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    return path


def _check_line(line: str, path: Path, field: str, fragments: tuple[str, ...]) -> None:
    assert "\n" not in line
    assert line.startswith(f"{path}: {field}: "), line
    for fragment in fragments:
        assert fragment in line, f"{fragment!r} not in {line!r}"


@pytest.mark.parametrize(
    ("modify", "field", "fragments"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_malformed_scenario_is_one_clear_line(tmp_path, modify, field, fragments):
    path = _write(tmp_path, modify)
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    _check_line(str(info.value), path, field, fragments)
    err = info.value  # no pydantic error chained to it (its text would be many lines)
    assert err.__cause__ is None and (err.__context__ is None or err.__suppress_context__)


@pytest.mark.parametrize(
    ("modify", "field", "fragments"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_malformed_scenario_exits_2_from_the_cli(tmp_path, capsys, modify, field, fragments):
    path = _write(tmp_path, modify)
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as info:
        cli.main(["simulate", str(path), "--out", str(out)])
    assert info.value.code == 2
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("error: ")
    _check_line(lines[0].removeprefix("error: "), path, field, fragments)
    assert not out.exists()  # nothing written for a bad file


def test_the_cases_cover_every_kind_of_error():
    ids = [c[0] for c in CASES]
    assert len(ids) == len(set(ids))
    data = _base()  # the base itself is valid
    scenario_from_dict(data, source=str(BASE))


# -- problems with the file itself ---------------------------------------------------------


def _syntax(tmp_path: Path) -> Path:
    path = tmp_path / "syntax.toml"
    path.write_text('name = "x"\n[simulation]\nduration 10.0\n', encoding="utf-8")
    return path


def _duplicate_key(tmp_path: Path) -> Path:
    path = tmp_path / "dup.toml"
    path.write_text(
        BASE.read_text(encoding="utf-8") + "\n[simulation]\ndt = 0.002\n", encoding="utf-8"
    )
    return path


def _missing(tmp_path: Path) -> Path:
    return tmp_path / "does_not_exist.toml"


def _directory(tmp_path: Path) -> Path:
    path = tmp_path / "folder.toml"
    path.mkdir()
    return path


def _not_utf8(tmp_path: Path) -> Path:
    path = tmp_path / "latin1.toml"
    path.write_bytes('name = "x"\ndescription = "Gr\u00fc\u00dfe"\n'.encode("latin-1"))
    return path


def _empty(tmp_path: Path) -> Path:
    path = tmp_path / "empty.toml"
    path.write_text("", encoding="utf-8")
    return path


FILE_CASES = [
    ("invalid-toml", _syntax, ("not valid TOML", "line 3", "fix the syntax")),
    ("duplicate-table", _duplicate_key, ("not valid TOML", "fix the syntax")),
    ("missing-file", _missing, ("no such scenario file", "check the path")),
    ("directory", _directory, ("is a directory, not a scenario file", "give the path of a .toml file")),
    ("not-utf8", _not_utf8, ("line 2", "not UTF-8 text (got byte 0xfc)", "save the file with UTF-8 encoding")),
    ("empty-file", _empty, ("targets: required key is missing", "add a [[targets]] table")),
]  # fmt: skip


@pytest.mark.parametrize(
    ("make", "fragments"), [c[1:] for c in FILE_CASES], ids=[c[0] for c in FILE_CASES]
)
def test_unreadable_scenario_file_is_one_clear_line(tmp_path, capsys, make, fragments):
    path = make(tmp_path)
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"{path}: ")
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["simulate", str(path), "--out", str(tmp_path / "out")])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err == f"error: {message}\n"


def test_a_utf8_byte_order_mark_is_accepted(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + BASE.read_bytes())
    assert load_scenario(path) == load_scenario(BASE)


def test_a_dict_that_is_not_a_table():
    with pytest.raises(ConfigError, match=r"<dict>: <top level>: got \[1\]; expected a table"):
        scenario_from_dict([1])  # type: ignore[arg-type]


# -- stability of the belief gradient step (docs/conventions.md#stability-of-the-belief-step) --


def _kappa(kappa_mu: float) -> Scenario:
    # u-AIC, all precisions 1, no camera: lambda_max(H) = 2, so dt·kappa_mu·2 = kappa_mu / 500
    return load_scenario(BASE).updated(
        {"simulation": {"duration": 0.2}, "controller": {"kappa_mu": kappa_mu}}
    )


@pytest.mark.parametrize("kappa_mu", [1000.0, 5000.0])
def test_an_unstable_gradient_step_is_an_error_naming_kappa_mu(kappa_mu):
    with pytest.raises(ConfigError) as info:
        build_run(_kappa(kappa_mu), source="k.toml")
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"k.toml: controller.kappa_mu: got {kappa_mu!r}; ")
    assert ">= 2" in message and "lower kappa_mu" in message


def test_a_marginal_gradient_step_is_a_warning():
    with pytest.warns(UserWarning, match=r"k\.toml: .*kappa_mu.* = 1\.20 >= 1"):
        build_run(_kappa(600.0), source="k.toml")


def test_a_stable_gradient_step_is_silent():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        build_run(_kappa(499.0), source="k.toml")


def test_unstable_step_exits_2_from_the_cli(tmp_path, capsys):
    path = tmp_path / "unstable.toml"
    path.write_text(_kappa(1000.0).to_toml(), encoding="utf-8")
    with pytest.raises(SystemExit) as info:
        cli.main(["simulate", str(path), "--out", str(tmp_path / "out")])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"error: {path}: controller.kappa_mu: got 1000.0; ")
    assert not (tmp_path / "out").exists()


def test_marginal_step_warns_in_one_line_from_the_cli(tmp_path, capsys):
    path = tmp_path / "marginal.toml"
    path.write_text(_kappa(600.0).to_toml(), encoding="utf-8")
    with pytest.raises(SystemExit) as info:
        cli.main(["simulate", str(path), "--out", str(tmp_path / "out")])
    assert info.value.code == 0
    err = without_progress(capsys.readouterr().err)  # a cold compile adds progress lines
    assert err.startswith(f"warning: {path}: ") and err.count("\n") == 1, err
    assert "kappa_mu" in err
    assert (tmp_path / "out" / "trajectory.csv").exists()
