"""``ftaic bench``: the reference and the compiled path side by side, in one run.

Batches run the fast path with the tabulated GP and nothing recorded (a campaign's set-up);
the single-run rows give both GP evaluations.

Everything is measured on the machine it runs on, which the output names; ratios are
measured side by side in the same process.
"""

from __future__ import annotations

import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from ftaic.files import write_text_atomically
from ftaic.scenario import load_scenario

COMPILE_SNIPPET = (
    "import time, sys; from ftaic.scenario import load_scenario; "
    "from ftaic.sim.build import build_run; s = load_scenario(sys.argv[1]); "
    "setup = build_run(s); from ftaic.fast.driver import warm_up; t = time.perf_counter(); "
    "warm_up(setup); print(time.perf_counter() - t)"
)


def machine() -> dict[str, Any]:
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import numba
    import sklearn

    from ftaic import __version__

    return {
        "cpu": model,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "scikit_learn": sklearn.__version__,
        "ftaic": __version__,
    }


def _compile_time(scenario_path: str, cache: str) -> float:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    out = subprocess.run(
        [sys.executable, "-c", COMPILE_SNIPPET, scenario_path],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return float(out.stdout.strip().splitlines()[-1])


def _best_of(repeats: int, fn) -> float:
    """The shortest wall time of ``repeats`` calls."""
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def bench(
    scenario_path: str, batches: tuple[int, ...] = (1, 10, 100, 1000), progress=None
) -> dict[str, Any]:
    from ftaic.calibration import calibration_for
    from ftaic.sim.build import build_run

    def say(text: str) -> None:
        if progress:
            progress(text)

    s = load_scenario(scenario_path)
    say("calibration (cached after the first time)")
    cal = calibration_for(s)
    setup = build_run(s).with_calibration(cal)
    K = setup.n_steps
    cold, warm = _compile_times(scenario_path, say)
    single = _single_runs(s, setup, cal, say)
    rows = _batches(single.pop("table_setup"), batches, say)
    say("step API")
    step_us = _step_api_us(s)
    say("GP evaluation, vector and scalar kernels")
    gp_us = gp_evaluation_us(setup.controller.camera, setup.robot.n, setup.robot.task_dim)
    panda = panda_bench(Path(scenario_path).parent / "panda_encoder_fault.toml", say)
    panda.update(mujoco_bench(Path(scenario_path).parent / "panda_encoder_fault.toml", say))
    ref, fast, fast_table = single["ref"], single["fast"], single["fast_table"]
    return {
        **panda,
        "scenario": s.name,
        "steps": K,
        "reference_run_s": ref,
        "reference_us_per_step": ref / K * 1e6,
        "fast_run_s": fast,
        "fast_us_per_step": fast / K * 1e6,
        "speedup": ref / fast,
        "fast_table_run_s": fast_table,
        "speedup_table": ref / fast_table,
        "fast_exact_gp_run_s": single["fast_exact"],
        "fast_exact_gp_us_per_step": single["fast_exact"] / K * 1e6,
        "gp_points": single["gp_points"],
        "gp_evaluation_us": gp_us["vector"],
        "gp_evaluation_scalar_us": gp_us["scalar"],
        "limits": LIMITS,
        "real_time_factor_fast": (K * s.simulation.dt) / fast,
        "batches": rows,
        "runs_per_min_all_cores": 60 * rows[-1]["runs_per_s"] if rows else None,
        "compile_cold_s": cold,
        "compile_warm_s": warm,
        "step_api_us": step_us,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "machine": machine(),
    }


def _compile_times(scenario_path: str, say) -> tuple[float, float]:  # noqa: ANN001
    """The compile time of the fast path in a fresh process, cold then warm numba cache."""
    with tempfile.TemporaryDirectory() as cache:
        say("compile, cold numba cache")
        cold = _compile_time(scenario_path, cache)
        say("compile, warm numba cache")
        warm = _compile_time(scenario_path, cache)
    return cold, warm


def _single_runs(s, setup, cal, say) -> dict[str, Any]:  # noqa: ANN001
    """One run on each path (s): the reference, the fast path as the scenario says, the fast
    path with the tabulated and the exact GP, no F, nothing recorded (best of 3); and the
    tabulated set-up the batches reuse (``table_setup``)."""
    from ftaic.fast.driver import run_batch_fast, warm_up
    from ftaic.sim.build import build_run
    from ftaic.sim.reference_loop import run_batch

    warm_up(setup)
    say("reference path, one 20 s run")
    t = time.perf_counter()
    run_batch(setup, [1])
    ref = time.perf_counter() - t
    say("fast path, one 20 s run (best of 3)")
    fast = _best_of(3, lambda: run_batch_fast(setup, [1], workers=1))
    say("fast path with the tabulated GP, no F, nothing recorded (best of 3)")
    table_s = s.updated({"sensors": {"camera": {"gp_evaluation": "table"}}})
    table_setup = build_run(table_s, free_energy=False).with_calibration(cal)

    def lean(run_setup) -> None:  # noqa: ANN001 - nothing kept per step: a campaign set-up
        run_batch_fast(run_setup, [1], workers=1, record=(), fdi_steps=False)

    fast_table = _best_of(3, lambda: lean(table_setup))
    say("fast path with the exact GP, no F, nothing recorded (best of 3)")
    exact_s = s.updated({"sensors": {"camera": {"gp_evaluation": "exact"}}})
    exact_setup = build_run(exact_s, free_energy=False).with_calibration(cal)
    fast_exact = _best_of(3, lambda: lean(exact_setup))
    return {
        "ref": ref,
        "fast": fast,
        "fast_table": fast_table,
        "fast_exact": fast_exact,
        "gp_points": exact_setup.scenario.sensors.camera.gp_points,
        "table_setup": table_setup,
    }


def _batches(table_setup, batches: tuple[int, ...], say) -> list[dict[str, Any]]:  # noqa: ANN001
    """Runs per second of batches of B runs on all cores (tabulated GP, nothing recorded)."""
    from ftaic.fast.driver import run_batch_fast

    cores = os.cpu_count() or 1
    rows = []
    for B in batches:
        say(f"batch of {B} runs on {cores} cores")
        t = time.perf_counter()
        for start in range(0, B, 100):  # 100 at a time keeps the FDI records small
            seeds = list(range(start, min(start + 100, B)))
            run_batch_fast(table_setup, seeds, workers=cores, record=(), fdi_steps=False)
        wall = time.perf_counter() - t
        rows.append({"B": B, "wall_s": wall, "runs_per_s": B / wall})
    return rows


def _step_api_us(s) -> float:  # noqa: ANN001
    """µs per call of the step API (ftaic.control.UAIC), after 200 warm-up calls."""
    from ftaic.control import UAIC as StepUAIC

    ctrl = StepUAIC.from_scenario(s)
    y = np.concatenate([s.robot.q0, s.robot.dq0, [0.5, -1.9]])
    goal = np.asarray(s.targets[0].q)
    for _ in range(200):
        ctrl.step(y, goal)
    t = time.perf_counter()
    calls = 5000
    for _ in range(calls):
        ctrl.step(y, goal)
    return (time.perf_counter() - t) / calls * 1e6


#: what the arithmetic needs (issue #14; docs/performance.md#what-the-arithmetic-needs): the
#: Panda's step with the 7-D exact GP at N = 512, the planar exact GP's step and 20 s run
LIMITS = {"panda_us_per_step": 10.0, "planar_exact_gp_us_per_step": 3.0, "planar_exact_gp_run_s": 0.060,
          "mujoco_panda_run_s": 2.0}  # issue #15 item 2: a MuJoCo Panda 20 s run on one core


def gp_evaluation_us(camera, n: int, m: int) -> dict[str, float]:  # noqa: ANN001 - a GP model
    """µs per call of the GP's mean and Jacobian inside compiled code at the middle of the
    training box: the vector kernel and the previous (scalar) one, side by side."""
    from ftaic.fast.camera import repeat_gp_evaluation
    from ftaic.fast.pack import pack_observation

    gp = getattr(camera, "exact", camera)
    obs = pack_observation(gp, n, m)
    q = np.asarray(gp.x_train.mean(axis=0), dtype=float)
    g, J, k = np.empty(m), np.empty((m, n)), np.empty(gp.x_train.shape[0])
    out, calls = {}, 20_000
    for name, scalar in (("vector", False), ("scalar", True)):
        repeat_gp_evaluation(obs, q, g, J, k, 10, scalar)
        best = _best_of(5, lambda s=scalar: repeat_gp_evaluation(obs, q, g, J, k, calls, s))
        out[name] = best / calls * 1e6
    return out


def panda_bench(path: Path, say) -> dict[str, Any]:  # noqa: ANN001 - a progress callback
    """The Panda (issue #6), if the ``panda`` extra is installed and ``path`` exists: a 20 s
    run with FDI on one core, its reference on the first 2 s (per-step costs side by side),
    and one forward-dynamics call compiled (inside numba) and through Pinocchio's Python API."""
    try:
        import pinocchio as pin
    except ImportError:
        return {"panda": "skipped: pip install 'ftaic[panda]'"}
    if not path.exists():
        return {"panda": f"skipped: no {path}"}
    from ftaic.calibration import calibration_for
    from ftaic.fast.chain import pack_chain, repeat_forward_dynamics
    from ftaic.fast.driver import run_batch_fast, warm_up
    from ftaic.fast.workspace import chain_work
    from ftaic.sim.build import build_run
    from ftaic.sim.reference_loop import run_batch

    s = load_scenario(path)
    say("Panda: calibration (cached after the first time)")
    calibration = calibration_for(s)
    setup = build_run(s).with_calibration(calibration)
    warm_up(setup)
    say("Panda: fast path, one 20 s run with FDI on one core (best of 3)")
    fast = _best_of(3, lambda: run_batch_fast(setup, [1], workers=1))
    say("Panda: reference path, the first 2 s")
    short = s.updated(
        {"simulation": {"duration": 2.0}, "targets": [s.targets[0].model_dump()], "faults": []}
    )
    short_setup = build_run(short).with_calibration(calibration)
    t = time.perf_counter()
    run_batch(short_setup, [1])
    ref_step = (time.perf_counter() - t) / short_setup.n_steps
    from ftaic.robots.pinocchio_robot import PinocchioRobot

    robot = setup.robot
    assert isinstance(robot, PinocchioRobot)
    chain, work = pack_chain(robot), chain_work(robot.n)
    q, dq, u = np.asarray(s.robot.q0), np.full(robot.n, 0.3), np.full(robot.n, 1.0)
    ddq = np.empty(robot.n)
    calls, compiled = 100_000, {}
    for crba in (False, True):  # the ABA, and the previous CRBA + Cholesky
        repeat_forward_dynamics(chain, work, q, dq, u, ddq, 10, crba)
        compiled[crba] = _best_of(
            3, lambda c=crba: repeat_forward_dynamics(chain, work, q, dq, u, ddq, calls, c)
        ) / calls
    model = robot.pinocchio_model
    data = model.createData()
    python_calls = 20_000
    tau = u - np.asarray(model.damping) * dq

    def through_python() -> None:
        for _ in range(python_calls):
            pin.aba(model, data, q, dq, tau)

    pinocchio_call = _best_of(3, through_python) / python_calls
    K = setup.n_steps
    gp_us = gp_evaluation_us(setup.controller.camera, robot.n, robot.task_dim)
    return {
        "panda_gp_evaluation_us": gp_us["vector"],
        "panda_gp_evaluation_scalar_us": gp_us["scalar"],
        "panda_scenario": s.name,
        "panda_fast_run_s": fast,
        "panda_fast_us_per_step": fast / K * 1e6,
        "panda_reference_us_per_step": ref_step * 1e6,
        "panda_speedup": ref_step * K / fast,
        "panda_gp_points": s.sensors.camera.gp_points,
        "panda_forward_dynamics_compiled_us": compiled[False] * 1e6,
        "panda_forward_dynamics_crba_us": compiled[True] * 1e6,
        "panda_aba_pinocchio_python_us": pinocchio_call * 1e6,
    }


def mujoco_bench(path: Path, say) -> dict[str, Any]:  # noqa: ANN001 - a progress callback
    """The Panda on MuJoCo (issue #15 item 2), if pinocchio and mujoco are installed: a 20 s
    run of the scenario with ``[plant] engine = "mujoco"`` as the step API drives it from
    Python (:func:`ftaic.sim.mujoco_loop.step_loop`: sensors, ``step``, ``mj_step``) with FDI
    on one core, best of 3 (wall time; its CPU time beside it), and one MuJoCo step alone. The detector's calibration
    is the internal plant's (docs/urdf.md#mujoco-as-the-plant)."""
    try:
        import mujoco  # noqa: F401
        import pinocchio  # noqa: F401
    except ImportError:
        return {"mujoco_panda": "skipped: pip install mujoco 'ftaic[panda]'"}
    from ftaic.control import UAICStepper
    from ftaic.plants.mujoco_plant import MujocoPlant
    from ftaic.robots import robot_from_section
    from ftaic.sim.mujoco_loop import step_loop

    s = load_scenario(path)
    say("MuJoCo Panda: the step API and its calibration (cached after the first time)")
    ctrl = UAICStepper.from_scenario(s)
    on_mujoco = s.updated({"plant": {"engine": "mujoco"}})
    sim = on_mujoco.simulation
    plant = MujocoPlant.for_robot(robot_from_section(on_mujoco.robot), sim.dt, sim.integrator)
    say("MuJoCo Panda: one 20 s run of the step-API loop on MuJoCo (best of 3)")
    runs: list[Any] = []
    cpu: list[float] = []  # the process's CPU time too: the machine may be shared

    def one_run() -> None:
        start = time.process_time()
        runs.append(step_loop(on_mujoco, ctrl, plant))
        cpu.append(time.process_time() - start)

    best = _best_of(3, one_run)
    q, dq, u = np.asarray(s.robot.q0), np.full(plant.model.nv, 0.3), np.full(plant.model.nv, 1.0)
    calls = 20_000
    one_step = _best_of(3, lambda: [plant.step_one(q, dq, u) for _ in range(calls)]) / calls
    K = on_mujoco.n_steps
    return {
        "mujoco_panda_scenario": f"{s.name} with [plant] engine = 'mujoco'",
        "mujoco_panda_run_s": best,
        "mujoco_panda_us_per_step": best / K * 1e6,
        "mujoco_panda_cpu_s": min(cpu),
        "mujoco_panda_isolations": [list(e) for e in runs[-1].isolations],
        "mujoco_step_us": one_step * 1e6,
    }


def write_json(result: dict[str, Any], path: Path) -> None:
    write_text_atomically(path, json.dumps(result, indent=2) + "\n")
