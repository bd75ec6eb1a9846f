"""Figures readable in print: labelled axes with units, legends, events marked.

Figures are drawn on :class:`matplotlib.figure.Figure` objects and saved directly, without
pyplot, so importing ftaic never changes the matplotlib backend of the caller.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ftaic.sim.result import SimulationResult

COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink")


def plot_response(
    result: SimulationResult, path: Path, fault_times: list[float] | None = None
) -> None:
    """Joints with beliefs and goals, torques and F over time (``response.png``)."""
    fig = Figure(figsize=(8, 8.5), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    t = result.t
    ax = axes[0]
    many = result.n > 3  # one legend entry per joint, the line styles said once
    for j in range(result.n):
        c = COLORS[j % len(COLORS)]
        ax.plot(
            t, result.q[:, j], color=c, lw=1.6, label=f"$q_{j + 1}$" + ("" if many else " (true)")
        )
        belief = f"$\\mu_{{q,{j + 1}}}$ (belief)"
        ax.plot(t, result.mu_q[:, j], color=c, lw=1.0, ls="--", label=None if many else belief)
        goal = f"$\\mu_{{d,{j + 1}}}$ (goal)"
        ax.plot(t, result.goal[:, j], color=c, lw=0.9, ls=":", label=None if many else goal)
    ax.set_ylabel("joint angle (rad)")
    if many:
        ax.plot([], [], color="k", lw=1.6, label="true")
        ax.plot([], [], color="k", lw=1.0, ls="--", label="belief")
        ax.plot([], [], color="k", lw=0.9, ls=":", label="goal")
        ax.legend(ncol=5, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.08))
    else:
        ax.legend(ncol=result.n, fontsize=8, loc="best")
    ax.set_title(
        f"{result.scenario_name}: {result.controller.upper()} response, seed {result.seeds[0]}"
    )
    ax = axes[1]
    for j in range(result.n):
        ax.plot(t, result.u[:, j], color=COLORS[j % len(COLORS)], lw=1.0, label=f"$u_{j + 1}$")
    ax.set_ylabel("applied torque (N·m)")
    ax.legend(fontsize=8, ncol=1 if result.n <= 3 else 4)
    ax = axes[2]
    f = result.F - np.nanmin(result.F) + 1e-12
    ax.semilogy(t, f, color="k", lw=0.8, label="$F - \\min F$")
    ax.set_ylabel("free energy (nats, shifted)")
    ax.set_xlabel("time (s)")
    ax.legend(fontsize=8)
    for tf in fault_times or []:
        for a in axes:
            a.axvline(tf, color="tab:red", lw=1.0, ls="-.", alpha=0.8)
        axes[0].text(tf, axes[0].get_ylim()[1], " fault", color="tab:red", va="top", fontsize=8)
    for a in axes:
        a.grid(alpha=0.3)
    fig.savefig(path, dpi=150)
