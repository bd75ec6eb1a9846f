"""``ftaic bench``: the reference and the compiled path side by side, as a table."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

if TYPE_CHECKING:
    from rich.table import Table


def bench(
    json_out: Annotated[
        Path | None, typer.Option("--json", help="Also write the figures to this JSON file.")
    ] = None,
    scenario: Annotated[
        Path, typer.Option("--scenario", help="The run to time (u-AIC + F_p + F_v + GP + FDI).")
    ] = Path("scenarios/paper_encoder_fault.toml"),
    quick: Annotated[bool, typer.Option("--quick", help="Batches up to 100 runs only.")] = False,
) -> None:
    """Reference vs compiled path, batches, compile times, step API, memory (side by side)."""
    from ftaic.scenario import load_scenario

    load_scenario(scenario)  # a bad file fails fast, with its one-line message
    from rich.console import Console

    from ftaic.bench import bench as run
    from ftaic.bench import write_json

    err = Console(stderr=True)
    r = run(
        str(scenario),
        (1, 10, 100) if quick else (1, 10, 100, 1000),
        progress=lambda text: err.print(f"[dim]{text} ...[/dim]"),
    )
    Console().print(result_table(r))
    if json_out is not None:
        write_json(r, json_out)


def result_table(r: dict[str, Any]) -> Table:
    """The figures of :func:`ftaic.bench.bench` as a two-column table (measure, value)."""
    from rich.table import Table

    table = Table(
        title=f"ftaic bench: {r['scenario']}, {r['steps']} steps, "
        f"{r['machine']['cpu']} ({r['machine']['cores']} cores)"
    )
    table.add_column("measure")
    table.add_column("value", justify="right")
    table.add_row(
        "reference path, one run",
        f"{r['reference_run_s']:.2f} s ({r['reference_us_per_step']:.0f} µs/step)",
    )
    table.add_row(
        "fast path, one run (1 core)",
        f"{r['fast_run_s'] * 1e3:.0f} ms ({r['fast_us_per_step']:.1f} µs/step)",
    )
    table.add_row("speed-up", f"{r['speedup']:.0f}×")
    table.add_row(
        "fast path, tabulated GP, no F, no record",
        f"{r['fast_table_run_s'] * 1e3:.0f} ms ({r['speedup_table']:.0f}× the reference)",
    )
    limits = r.get("limits", {})
    table.add_row(
        f"fast path, exact GP (N = {r['gp_points']}), no F, no record",
        f"{r['fast_exact_gp_run_s'] * 1e3:.0f} ms ({r['fast_exact_gp_us_per_step']:.1f} µs/step;"
        f" limit {limits.get('planar_exact_gp_run_s', float('nan')) * 1e3:.0f} ms)",
    )
    table.add_row(
        "GP mean + Jacobian, one call: vector / previous kernel",
        f"{r['gp_evaluation_us']:.2f} / {r['gp_evaluation_scalar_us']:.2f} µs "
        f"({r['gp_evaluation_scalar_us'] / r['gp_evaluation_us']:.1f}×)",
    )
    table.add_row("faster than real time", f"{r['real_time_factor_fast']:.0f}×")
    for row in r["batches"]:
        table.add_row(
            f"batch of {row['B']} (all cores, tabulated GP)", f"{row['runs_per_s']:.1f} runs/s"
        )
    table.add_row("runs per minute, all cores", f"{r['runs_per_min_all_cores']:.0f}")
    table.add_row("compile, cold cache", f"{r['compile_cold_s']:.1f} s")
    table.add_row("compile, warm cache", f"{r['compile_warm_s']:.2f} s")
    table.add_row("step API, per call", f"{r['step_api_us']:.1f} µs")
    table.add_row("peak memory", f"{r['peak_rss_mb']:.0f} MB")
    if "panda_fast_run_s" in r:
        table.add_row(
            f"Panda, one 20 s run with FDI (1 core, GP N = {r['panda_gp_points']})",
            f"{r['panda_fast_run_s'] * 1e3:.0f} ms ({r['panda_fast_us_per_step']:.1f} µs/step;"
            f" limit {limits.get('panda_us_per_step', float('nan')):.0f} µs/step)",
        )
        table.add_row(
            "Panda GP (7-D) mean + Jacobian, one call: vector / previous kernel",
            f"{r['panda_gp_evaluation_us']:.2f} / {r['panda_gp_evaluation_scalar_us']:.2f} µs "
            f"({r['panda_gp_evaluation_scalar_us'] / r['panda_gp_evaluation_us']:.1f}×)",
        )
        table.add_row(
            "Panda, reference path",
            f"{r['panda_reference_us_per_step']:.0f} µs/step ({r['panda_speedup']:.0f}× slower)",
        )
        table.add_row(
            "Panda forward dynamics: compiled ABA / previous CRBA + Cholesky / pin.aba from Python",
            f"{r['panda_forward_dynamics_compiled_us']:.2f} / "
            f"{r['panda_forward_dynamics_crba_us']:.2f} / "
            f"{r['panda_aba_pinocchio_python_us']:.2f} µs",
        )
    else:
        table.add_row("Panda", str(r.get("panda", "skipped")))
    if "mujoco_panda_run_s" in r:
        table.add_row(
            "MuJoCo Panda, one 20 s step-API run with FDI (1 core)",
            f"{r['mujoco_panda_run_s']:.2f} s ({r['mujoco_panda_us_per_step']:.0f} µs/step; "
            f"limit {limits.get('mujoco_panda_run_s', float('nan')):.1f} s)",
        )
    elif "mujoco_panda" in r:
        table.add_row("MuJoCo Panda", str(r["mujoco_panda"]))
    return table
