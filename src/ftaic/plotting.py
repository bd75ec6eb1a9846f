"""Figures readable in print: labelled axes with units, legends, events marked.

Figures are drawn on :class:`matplotlib.figure.Figure` objects and saved directly, without
pyplot, so importing ftaic never changes the matplotlib backend of the caller.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ftaic.files import write_atomically
from ftaic.sim.result import SimulationResult
from ftaic.vocabulary import TESTS, isolation_label

COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink")
#: each residual test's colour and label in the diagnosis panel
TEST_STYLE = {
    "controller": ("k", "C (controller)"),
    "proprioceptive": ("tab:blue", "P ($F_p$)"),
    "visual": ("tab:green", "V ($F_v$)"),
}
#: isolations labelled with their channel in the diagnosis panel (a cascade stays readable)
LABELLED_ISOLATIONS = 6
#: the diagnosis panel draws each statistic's largest value per bin of steps, at most this
#: many bins: at 1 kHz the raw statistics of three tests fill the panel with noise, while
#: the largest values (what crosses the threshold) stay visible
PANEL_BINS = 1000


def plot_response(
    result: SimulationResult, path: Path, fault_times: list[float] | None = None
) -> None:
    """Joints with beliefs and goals, torques and F over time, and with a per-step detector
    record each test's statistic with its alarms and isolations (``response.png``)."""
    diagnosis = has_test_record(result)
    fig = Figure(figsize=(8, 11.0 if diagnosis else 8.5), layout="constrained")
    axes = fig.subplots(4 if diagnosis else 3, 1, sharex=True)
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
    ax.legend(fontsize=8)
    if diagnosis:
        diagnosis_panel(axes[3], result)
    axes[-1].set_xlabel("time (s)")
    for tf in fault_times or []:
        for a in axes:
            a.axvline(tf, color="tab:red", lw=1.0, ls="-.", alpha=0.8)
        axes[0].text(tf, axes[0].get_ylim()[1], " fault", color="tab:red", va="top", fontsize=8)
    for a in axes:
        a.grid(alpha=0.3)
    write_atomically(path, lambda p: fig.savefig(p, dpi=150))


def has_test_record(result: SimulationResult) -> bool:
    """Whether the run kept its tests' per-step statistics (the diagnosis panel's data)."""
    det = result.detector
    return det is not None and det.alarm is not None and bool(det.tests)


def threshold_ratio(result: SimulationResult, test: str) -> np.ndarray:
    """A test's d² over its threshold per step (above 1: the test alarms); a test without a
    threshold on d² (the static test) gives its normalised statistic."""
    assert result.detector is not None
    record = result.detector.tests[test]
    if not np.isfinite(record.threshold).any():
        return np.asarray(record.normalized, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.asarray(record.d2 / record.threshold, dtype=float)


def disturbance_times(result: SimulationResult) -> list[float]:
    """The times of the run's events of kind ``"disturbance"`` (events carrying a kind; the
    isolation events carry none, so today there are none)."""
    return [
        float(result.t[event.step])
        for event in result.isolations
        if getattr(event, "kind", None) == "disturbance"
    ]


def diagnosis_panel(ax, result: SimulationResult) -> None:  # noqa: ANN001 - an Axes
    """Each test's d²/threshold (log scale; the threshold is 1) with its alarms as dots,
    the isolations as triangles on top in the colour of the test that decided them, and
    disturbance events as grey bands."""
    assert result.detector is not None
    t, floor = result.t, 1e-3
    width = max(1, -(-len(t) // PANEL_BINS))
    for name in reversed(TESTS):  # the controller's test, which fuses all, drawn on top
        if name not in result.detector.tests:
            continue
        color, label = TEST_STYLE[name]
        ratio = np.clip(threshold_ratio(result, name), floor, None)
        ax.semilogy(t[::width], bin_max(ratio, width), color=color, lw=0.7, label=label)
        alarm = result.detector.tests[name].alarm
        ax.plot(t[alarm], ratio[alarm], ".", color=color, ms=2.5)
    ax.axhline(1.0, color="tab:red", lw=0.9, ls="--", label="threshold")
    ax.plot([], [], ".", color="gray", label="alarm")
    low, high = ax.get_ylim()
    ax.set_ylim(low, 20.0 * max(high, 1.0))  # room above the data for the isolations
    isolation_markers(ax, result)
    for td in disturbance_times(result):
        ax.axvspan(td, td + 0.05, color="gray", alpha=0.3, lw=0)
    per = "" if width == 1 else f"\n(largest per {width} steps)"
    ax.set_ylabel(f"test statistic $d^2$ / threshold{per}")
    ax.legend(fontsize=7, ncol=6, loc="upper center", bbox_to_anchor=(0.5, -0.2))


def bin_max(values: np.ndarray, width: int) -> np.ndarray:
    """The largest value of each run of ``width`` steps (NaN where a run has none)."""
    pad = -len(values) % width
    bins = np.concatenate([values, np.full(pad, np.nan)]).reshape(-1, width)
    out = np.full(bins.shape[0], np.nan)
    some = np.isfinite(bins).any(axis=1)
    out[some] = np.nanmax(bins[some], axis=1)
    return out


def isolation_markers(ax, result: SimulationResult) -> None:  # noqa: ANN001 - an Axes
    """A triangle on the panel's top edge per isolation, in the colour of the test that
    decided it; a label where the isolated channel changes (the first few), so a cascade
    of the same isolation stays readable."""
    assert result.detector is not None
    top = ax.get_xaxis_transform()  # x in data, y in axes fraction
    labelled, last = 0, ""
    for event in result.isolations:
        color = TEST_STYLE[TESTS[event.test]][0]
        ax.plot(result.t[event.step], 0.97, "v", color=color, ms=6, transform=top)
        text = isolation_label(event.sensor, event.channel)
        if text != last and labelled < LABELLED_ISOLATIONS:
            ax.text(result.t[event.step], 0.9, f"{text} ", transform=top, fontsize=7,
                    rotation=90, ha="right", va="top", color=color)  # fmt: skip
            labelled += 1
        last = text
    count = result.detector.isolation_count()
    if count:
        ax.plot([], [], "v", color="gray", label=f"isolation ({count})")
