"""The reproduction's figures: labelled axes with units, legends, events marked.

Drawn on :class:`matplotlib.figure.Figure` objects without pyplot: the caller's matplotlib
backend is left alone.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ftaic.files import write_atomically

TEST_LABELS = {
    "controller": "controlling u-AIC (all sensors)",
    "proprioceptive": "$F_p$ (encoders + velocity)",
    "visual": "$F_v$ (camera)",
}
TEST_COLORS = {"controller": "tab:blue", "proprioceptive": "tab:green", "visual": "tab:purple"}
CHANNELS = (
    "$y_{q,1}$",
    "$y_{q,2}$",
    "$y_{\\dot q,1}$",
    "$y_{\\dot q,2}$",
    "$y_{v,x}$",
    "$y_{v,z}$",
)


def fig_normalised_statistic(case: dict[str, Any], path: Path, title: str) -> None:
    """d²/(n_r/α) of each test around the fault: median and 10–90 % band over seeds, and the
    first seed's trace; an alarm is above the threshold line."""
    t = np.asarray(case["window_t"])
    fig = Figure(figsize=(8, 4.5), layout="constrained")
    ax = fig.subplots()
    for z, test in enumerate(("visual", "proprioceptive", "controller")):
        key = f"norm_{test}"
        if key not in case:
            continue
        x = np.asarray(case[key])
        c = TEST_COLORS[test]
        lo, hi = np.nanpercentile(x, [10, 90], axis=0)
        ax.fill_between(t, np.maximum(lo, 1e-4), hi, color=c, alpha=0.12, lw=0, zorder=z)
        ax.semilogy(t, np.maximum(x[0], 1e-4), color=c, lw=0.6, alpha=0.8, zorder=z + 0.5)
        ax.semilogy(
            t,
            np.nanmedian(x, axis=0),
            color=c,
            lw=1.8,
            zorder=z + 0.6,
            label=f"{TEST_LABELS[test]}: median of {x.shape[0]} seeds (thin: seed 1)",
        )
    ax.axhline(1.0, color="k", lw=1.0, ls="--", label="Chebyshev threshold $n_r/\\alpha$ (= 1)")
    level = case.get("level", 1.0)
    if level > 1.0:
        ax.axhline(
            level, color="tab:red", lw=1.0, ls=":", label=f"run-level threshold ({level:.2f})"
        )
    ax.axvline(8.0, color="tab:red", lw=1.0, ls="-.", label="fault onset (8 s)")
    ax.set_ylim(1e-3, None)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("normalised statistic $d_M^2/(n_r/\\alpha)$ (-)")
    ax.set_title(f"{title}, $\\alpha$ = {case['alpha']} (tests shown without isolation)")
    ax.legend(fontsize=7.5, loc="upper left", framealpha=0.9)
    ax.grid(alpha=0.3, which="both")
    write_atomically(path, lambda p: fig.savefig(p, dpi=150))


def fig_response(with_rec: dict[str, Any], without: dict[str, Any], path: Path, title: str) -> None:
    """Joint response with and without recovery (one seed), goals dotted."""
    fig = Figure(figsize=(8, 6), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    for j, ax in enumerate(axes):
        for case, style, label in (
            (with_rec, "-", "with recovery"),
            (without, "--", "without recovery"),
        ):
            ex = case["example"]
            ax.plot(ex["t"], ex["q"][:, j], ls=style, lw=1.3, label=f"$q_{j + 1}$ {label}")
            ax.plot(
                ex["t"],
                ex["mu_q"][:, j],
                ls=style,
                lw=0.8,
                alpha=0.7,
                label=f"$\\mu_{{q,{j + 1}}}$ {label}",
            )
        ex = with_rec["example"]
        ax.plot(ex["t"], ex["goal"][:, j], color="k", ls=":", lw=1.0, label="goal $\\mu_d$")
        ax.axvline(8.0, color="tab:red", lw=1.0, ls="-.", label="fault onset")
        ax.set_ylabel(f"joint {j + 1} angle (rad)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title(title)
    write_atomically(path, lambda p: fig.savefig(p, dpi=150))


def fig_spe_goal_changes(variants: list[dict[str, Any]], psi_v: float, path: Path) -> None:
    """Noise-normalised SPE |ε|/σ under goal changes, AIC vs u-AIC; the AIC's camera SPE
    against a static threshold ψ_v tight enough to catch the camera bias."""
    names = {
        "aic": "standard AIC",
        "uaic": "u-AIC, constant-velocity prediction (paper)",
        "uaic_dynamics": "u-AIC, dynamics prediction (ours)",
    }
    fig = Figure(figsize=(8, 2.6 * (len(variants) + 1)), layout="constrained")
    axes = fig.subplots(len(variants) + 1, 1, sharex=True)
    for ax, v in zip(axes, variants, strict=False):
        spe = np.asarray(v["spe"])
        for c in range(spe.shape[1]):
            ax.semilogy(v["t"], np.maximum(spe[:, c], 1e-3), lw=0.7, label=CHANNELS[c])
        ax.set_ylabel("|SPE| / $\\sigma$ (-)")
        ax.set_title(names[v["variant"]], fontsize=9)
        ax.set_ylim(1e-2, None)
    ax = axes[-1]
    aic = next(v for v in variants if v["variant"] == "aic")
    ax.semilogy(
        aic["t"],
        aic["spe_sq_camera"],
        color="tab:purple",
        lw=0.8,
        label="AIC camera SPE $\\varepsilon_v^\\top\\varepsilon_v$, no fault",
    )
    ax.axhline(
        psi_v,
        color="tab:red",
        ls="--",
        lw=1.0,
        label=f"static threshold $\\psi_v$ = {psi_v:.2g} m² (catches the bias)",
    )
    ax.set_ylabel("SPE (m²)")
    ax.set_title("earlier work's static threshold on the AIC camera SPE", fontsize=9)
    for a in axes:
        for tc in aic["changes_t"]:
            a.axvline(tc, color="k", lw=0.8, ls=":")
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=7, ncol=3, loc="upper right")
    axes[-1].set_xlabel("time (s); dotted: goal changes")
    write_atomically(path, lambda p: fig.savefig(p, dpi=150))
