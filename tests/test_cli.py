"""The command line (docs/conventions.md#command-line-and-exit-codes): exit codes, one-line
errors, and the files of ``ftaic simulate`` (docs/conventions.md#output-files).

The command line runs in a subprocess (``python -m ftaic``) as a user runs it; the exit code 1
of an internal error is checked in-process, where a bug can be planted.
"""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

import ftaic
from ftaic import cli
from ftaic.errors import NumericalError
from ftaic.scenario import Scenario, load_scenario

from .conftest import SCENARIOS, SPEC_COLUMNS, SUMMARY_KEYS, without_progress

COLUMNS = SPEC_COLUMNS
#: the raw readings, appended after the spec's columns (camera disabled here: NaN)
READINGS = ["y_q1", "y_q2", "y_dq1", "y_dq2", "y_v1", "y_v2"]
DURATION = 0.5  # s: 500 steps of the authors' AIC example, camera disabled (no GP fit)


def run_cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, FTAIC_CACHE_DIR=str(cwd / "cache"), COLUMNS="200")
    return subprocess.run(
        [sys.executable, "-m", "ftaic", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def assert_one_line_error(proc: subprocess.CompletedProcess[str], *fragments: str) -> str:
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = without_progress(proc.stderr).splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("error: ")
    for fragment in fragments:
        assert fragment in lines[0], f"{fragment!r} not in {lines[0]!r}"
    return lines[0]


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("cli")


@pytest.fixture(scope="module")
def short(work: Path) -> Path:
    """The authors' AIC example cut to DURATION s (comments and layout of the shipped file)."""
    text = (SCENARIOS / "authors_matlab_aic.toml").read_text(encoding="utf-8")
    assert "duration = 10.0\n" in text
    path = work / "short.toml"
    path.write_text(text.replace("duration = 10.0\n", f"duration = {DURATION}\n"), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def short_scenario(short: Path) -> Scenario:
    s = load_scenario(short)
    assert not s.sensors.camera.enabled and s.simulation.seed == 1
    return s


# -- version, usage errors -----------------------------------------------------------------


def test_version(tmp_path):
    proc = run_cli("--version", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == f"ftaic {ftaic.__version__}\n"
    assert ftaic.__version__ != "0.0.0+unknown"  # the installed package's version


@pytest.mark.parametrize(
    ("option", "fragments"),
    [
        (["--every", "0"], ("'--every'", "got 0", "expected an integer >= 1")),
        (["--every", "-3"], ("'--every'", "got -3", "expected an integer >= 1")),
        (["--every", "ten"], ("'--every'", "integer")),
        (["--seed", "-1"], ("'--seed'", "got -1", "expected an integer >= 0")),
        (["--seed", "1.5"], ("'--seed'", "integer")),
        (["--bogus"], ("--bogus",)),
    ],
    ids=["every-0", "every-negative", "every-text", "seed-negative", "seed-float", "unknown"],
)
def test_bad_option_value_is_one_line_and_exit_2(tmp_path, short, option, fragments):
    out = tmp_path / "out"
    proc = run_cli("simulate", str(short), "--out", str(out), *option, cwd=tmp_path)
    line = assert_one_line_error(proc, *fragments)
    assert "ftaic simulate --help" in line
    assert not out.exists()


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["simulate"], "Missing argument"),
        (["simulate", "SCENARIO_PLACEHOLDER"], "Missing option '--out'"),
        (["simulate", "SCENARIO_PLACEHOLDER", "--out"], "'--out' requires an argument"),
        (["frobnicate"], "No such command 'frobnicate'"),
    ],
    ids=["no-scenario", "no-out", "out-without-value", "unknown-command"],
)
def test_missing_argument_is_one_line_and_exit_2(tmp_path, short, args, fragment):
    args = [str(short) if a == "SCENARIO_PLACEHOLDER" else a for a in args]
    proc = run_cli(*args, cwd=tmp_path)
    assert_one_line_error(proc, fragment)


def test_no_arguments_prints_the_help(tmp_path):
    proc = run_cli(cwd=tmp_path)
    assert proc.returncode == 2
    assert "simulate" in proc.stdout and "Traceback" not in proc.stderr


def test_help_exits_0(tmp_path):
    proc = run_cli("simulate", "--help", cwd=tmp_path)
    assert proc.returncode == 0 and "--every" in proc.stdout and proc.stderr == ""


# -- malformed scenario files, as a user meets them ----------------------------------------


def _typo(tmp: Path, short: Path) -> Path:
    path = tmp / "typo.toml"
    path.write_text(
        short.read_text(encoding="utf-8").replace("[simulation]", "[simulaton]"), encoding="utf-8"
    )
    return path


def _bad_gain(tmp: Path, short: Path) -> Path:
    path = tmp / "gain.toml"
    text = short.read_text(encoding="utf-8").replace('type = "aic"', 'type = "uaic"')
    path.write_text(text + '\n[controller.pid]\nkd = "high"\n', encoding="utf-8")
    return path


def _latin1(tmp: Path, short: Path) -> Path:
    path = tmp / "latin1.toml"
    lines = short.read_bytes().split(b"\n")
    lines[4] += " caf\u00e9".encode("latin-1")  # line 5
    path.write_bytes(b"\n".join(lines))
    return path


def _unstable(tmp: Path, short: Path) -> Path:
    path = tmp / "unstable.toml"
    path.write_text(
        short.read_text(encoding="utf-8").replace("kappa_mu = 200.0", "kappa_mu = 800.0"),
        encoding="utf-8",
    )
    return path


@pytest.mark.parametrize(
    ("make", "fragments"),
    [
        (_typo, ("typo.toml: simulaton: unknown key", "did you mean 'simulation'?")),
        (_bad_gain, ("gain.toml: controller.pid.kd: got 'high'", "a list of 2 numbers or a 2x2 matrix")),
        (_latin1, ("latin1.toml: line 5: not UTF-8 text (got byte 0xe9)", "save the file with UTF-8 encoding")),
        (_unstable, ("unstable.toml: controller.kappa_mu: got 800.0", "unstable", "lower kappa_mu")),
        (lambda tmp, short: tmp / "nowhere.toml", ("nowhere.toml: no such scenario file",)),
        (lambda tmp, short: tmp, ("is a directory, not a scenario file",)),
    ],
    ids=["unknown-key", "union-type", "not-utf8", "unstable-step", "missing-file", "directory"],
)  # fmt: skip
def test_malformed_scenario_file_exits_2_without_traceback(tmp_path, short, make, fragments):
    path = make(tmp_path, short)
    out = tmp_path / "out"
    proc = run_cli("simulate", str(path), "--out", str(out), cwd=tmp_path)
    assert_one_line_error(proc, str(path), *fragments)
    assert proc.stdout == ""
    assert not out.exists()


def test_out_that_is_a_file_is_a_user_error(tmp_path, short):
    out = tmp_path / "taken"
    out.write_text("not a folder")
    proc = run_cli("simulate", str(short), "--out", str(out), cwd=tmp_path)
    assert_one_line_error(proc, "--out", "it is a file, expected a folder")


# -- ftaic simulate: the output files ------------------------------------------------------


@pytest.fixture(scope="module")
def plotted(work: Path, short: Path) -> Path:
    """One run with --every 10 --plot and the scenario's own seed."""
    out = work / "plotted"
    proc = run_cli("simulate", str(short), "--out", str(out), "--every", "10", "--plot", cwd=work)
    assert proc.returncode == 0, proc.stderr
    # no warning and no progress bar off a terminal; a phase that runs past 2 s logs its
    # progress as lines (docs/campaigns.md#progress), as a loaded machine makes this one do
    assert without_progress(proc.stderr) == "", proc.stderr
    assert proc.stdout.startswith(f"wrote {out}/trajectory.csv") and "response.png" in proc.stdout
    return out


@pytest.fixture(scope="module")
def seeded(work: Path, short: Path) -> dict[str, Path]:
    """Runs with --seed 7 (twice) and --seed 8, every step, no plot."""
    outs = {}
    for name, seed in (("a7", "7"), ("b7", "7"), ("c8", "8")):
        out = work / name
        proc = run_cli("simulate", str(short), "--out", str(out), "--seed", seed, cwd=work)
        assert proc.returncode == 0, proc.stderr
        outs[name] = out
    return outs


def _rows(path: Path) -> tuple[list[str], list[list[float]]]:
    with path.open(newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader)
        rows = [[float(x) if x else math.nan for x in row] for row in reader]  # empty: NaN
    return header, rows


def test_trajectory_has_the_spec_columns_in_order(plotted):
    header, rows = _rows(plotted / "trajectory.csv")
    assert header == COLUMNS + READINGS  # the spec's columns first, new ones appended
    assert all(len(r) == len(header) for r in rows)
    assert all(math.isfinite(x) for r in rows for x in r[: len(COLUMNS) + 4])
    assert all(math.isnan(x) for r in rows for x in r[len(COLUMNS) + 4 :])  # no camera


def test_every_thins_the_rows(plotted, seeded, short_scenario):
    steps = short_scenario.n_steps
    assert steps == 500
    _, thinned = _rows(plotted / "trajectory.csv")
    assert len(thinned) == math.ceil(steps / 10) == 50
    dt = short_scenario.simulation.dt
    assert [r[0] for r in thinned] == pytest.approx([10 * k * dt for k in range(50)], abs=1e-12)
    _, full = _rows(seeded["a7"] / "trajectory.csv")
    assert len(full) == steps
    assert full[-1][0] == pytest.approx((steps - 1) * dt)


def test_trajectory_starts_at_the_initial_state_and_goal(plotted, short_scenario):
    header, rows = _rows(plotted / "trajectory.csv")
    first = dict(zip(header, rows[0], strict=True))
    assert first["t"] == 0.0
    assert [first["q1"], first["q2"]] == pytest.approx(short_scenario.robot.q0, abs=1e-9)
    assert [first["u1"], first["u2"]] == [0.0, 0.0]  # one step of control delay: u_{-1} = 0
    assert [first["goal1"], first["goal2"]] == pytest.approx(short_scenario.targets[0].q)


def test_summary_has_the_spec_keys(plotted, short_scenario):
    summary = json.loads((plotted / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(summary)
    assert summary["seed"] == short_scenario.simulation.seed == 1
    assert summary["ftaic_version"] == ftaic.__version__
    assert len(summary["e_ss"]) == 2 and len(summary["rmse_belief"]) == 2
    assert summary["wall_time_s"] > 0
    assert summary["detections"] == []  # no FDI, no fault


def test_saved_scenario_loads_and_equals_the_one_used(plotted, seeded, short_scenario):
    assert load_scenario(plotted / "scenario.toml") == short_scenario
    for name, seed in (("a7", 7), ("c8", 8)):
        saved = load_scenario(seeded[name] / "scenario.toml")
        assert saved.simulation.seed == seed
        assert saved == short_scenario.updated({"simulation": {"seed": seed}})
        assert json.loads((seeded[name] / "summary.json").read_text())["seed"] == seed


def test_plot_writes_a_png(plotted, seeded):
    png = plotted / "response.png"
    assert png.stat().st_size > 1000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not (seeded["a7"] / "response.png").exists()  # only with --plot


def test_same_seed_is_bit_identical_and_seeds_differ(seeded):
    a, b, c = ((seeded[k] / "trajectory.csv").read_bytes() for k in ("a7", "b7", "c8"))
    assert a == b
    assert a != c
    _, rows_a = _rows(seeded["a7"] / "trajectory.csv")
    _, rows_c = _rows(seeded["c8"] / "trajectory.csv")
    q_a = [r[1] for r in rows_a]
    q_c = [r[1] for r in rows_c]
    assert q_a[0] == q_c[0]  # the same initial state ...
    assert q_a != q_c  # ... then different noise


# -- exit code 1: internal errors (in-process, a planted bug) ------------------------------


def test_an_internal_error_exits_1_with_a_traceback(monkeypatch, capsys, tmp_path, short):
    def boom(path):
        raise ZeroDivisionError("planted bug")

    monkeypatch.setattr("ftaic.scenario.load_scenario", boom)
    monkeypatch.setattr(sys, "argv", ["ftaic", "simulate", str(short), "--out", str(tmp_path)])
    with pytest.raises(SystemExit) as info:
        cli.main()
    assert info.value.code == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and "ZeroDivisionError: planted bug" in err
    assert err.rstrip().splitlines()[-1].startswith("error: internal error")


def test_a_user_error_from_the_library_exits_2(monkeypatch, capsys, tmp_path, short):
    def fails(path):
        raise NumericalError("x.toml: controller.kappa_mu: got 1e9; lower it")

    monkeypatch.setattr("ftaic.scenario.load_scenario", fails)
    with pytest.raises(SystemExit) as info:
        cli.main(["simulate", str(short), "--out", str(tmp_path / "o")])
    assert info.value.code == 2
    assert capsys.readouterr().err == "error: x.toml: controller.kappa_mu: got 1e9; lower it\n"


def test_main_exits_0_on_success_in_process(capsys, tmp_path, short):
    with pytest.raises(SystemExit) as info:
        cli.main(["simulate", str(short), "--out", str(tmp_path / "o"), "--every", "100"])
    assert info.value.code == 0
    assert "wrote" in capsys.readouterr().out
    _, rows = _rows(tmp_path / "o" / "trajectory.csv")
    assert len(rows) == 5


def test_a_run_that_goes_non_finite_says_so_with_exit_code_3(tmp_path):
    """Issue #13: a run whose state or belief turns non-finite (a velocity bias of 1e200) is
    never a quiet exit 0: one line, exit 3, the outputs written with `non_finite_time`."""
    s = load_scenario(SCENARIOS / "paper_healthy.toml").updated({
        "simulation": {"duration": 0.5},
        "targets": [{"t": 0.0, "q": [-0.2, 0.5]}],
        "sensors": {"camera": {"model": "exact"}},
        "faults": [{"sensor": "velocity", "kind": "bias", "channels": [0], "value": 1e200,
                    "t_start": 0.2}],
    })  # fmt: skip
    path = tmp_path / "blowup.toml"
    path.write_text(s.to_toml())
    res = run_cli("simulate", str(path), "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert res.returncode == 3, res.stderr
    last = res.stderr.splitlines()[-1]  # (numpy's overflow warnings may come before it)
    assert res.stderr.count("error:") == 1 and last.startswith("error: the run went non-finite")
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert 0.2 <= summary["non_finite_time"] < 0.25
    healthy = tmp_path / "healthy.toml"
    healthy.write_text(s.updated({"faults": []}).to_toml())
    ok = run_cli("simulate", str(healthy), "--out", str(tmp_path / "ok"), cwd=tmp_path)
    assert ok.returncode == 0, ok.stderr
    assert json.loads((tmp_path / "ok" / "summary.json").read_text())["non_finite_time"] is None


def test_a_file_size_limit_leaves_no_file_cut_short(tmp_path):
    """Issue #13: trajectory.csv cut mid-row by a file-size limit (a full disk alike). Every
    output goes to a temporary name and is renamed: the run fails in one line (exit 2),
    leaving no cut file and no temporary behind."""
    import resource

    s = load_scenario(SCENARIOS / "paper_healthy.toml").updated({
        "simulation": {"duration": 0.5},
        "targets": [{"t": 0.0, "q": [-0.2, 0.5]}],
        "sensors": {"camera": {"model": "exact"}},
    })  # fmt: skip
    path = tmp_path / "short.toml"
    path.write_text(s.to_toml())
    out = tmp_path / "out"
    limit = 64 * 1024  # trajectory.csv of 500 steps is ~150 kB

    def small_files() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    env = dict(os.environ, FTAIC_CACHE_DIR=str(tmp_path / "cache"))
    res = subprocess.run([sys.executable, "-m", "ftaic", "simulate", str(path), "--out", str(out)],
                         capture_output=True, text=True, env=env, timeout=120,
                         preexec_fn=small_files)  # fmt: skip
    assert res.returncode == 2, res.stderr
    err = without_progress(res.stderr)
    assert err.count("\n") == 1 and "cannot write into" in err
    assert not (out / "trajectory.csv").exists() and not (out / "summary.json").exists()
    assert not [p for p in out.iterdir() if ".tmp" in p.name]


# -- progress off a terminal (issue #14 item 5) --------------------------------------------


def test_progress_lines_say_each_tenth_of_a_long_task_only():
    import io

    from ftaic.commands.common import ProgressLines

    now = [0.0]
    out = io.StringIO()
    lines = ProgressLines("campaign tiny", after=2.0, clock=lambda: now[0], out=out)
    quick = lines.add_task("trials", total=10)
    for k in range(11):
        lines.update(quick, completed=k)  # done within a second: nothing said
    slow = lines.add_task("calibration", total=200)
    for k in range(0, 201, 5):
        now[0] += 0.1
        lines.update(slow, completed=k)
    said = out.getvalue().splitlines()
    assert said[0] == "ftaic: campaign tiny: calibration 95/200 (40 %), 2 s"  # first after 2 s
    assert said[-1] == "ftaic: campaign tiny: calibration 200/200 (100 %), 4 s"
    assert len(said) == 7  # 40 %, 50 %, ..., 100 %


def test_a_terminals_bars_are_labelled_with_the_command_and_the_task():
    import io

    from rich.console import Console
    from rich.progress import Progress, TextColumn

    from ftaic.commands.common import LabelledBars

    console = Console(file=io.StringIO(), force_terminal=True, width=80)
    bars = LabelledBars("campaign [tiny]", Progress(TextColumn("{task.description}",
                                                             markup=False), console=console))  # fmt: skip
    with bars:
        task = bars.add_task("calibration", total=4)
        bars.update(task, completed=2, description="calibration (healthy runs)")
        assert bars.progress.tasks[task].description == "campaign [tiny]: calibration (healthy runs)"
    assert "campaign [tiny]: calibration (healthy runs)" in console.file.getvalue()
