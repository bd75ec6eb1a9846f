"""Figures and figures-of-merit quoted in docs/ (run: `.venv/bin/python docs/make_figures.py`).

Writes docs/figures/unbiased_beliefs.png and prints the numbers the docs quote.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ftaic.scenario import load_scenario  # noqa: E402
from ftaic.simulation import simulate_batch  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SEEDS = [11, 12, 13]


def unbiased_beliefs() -> None:
    s = load_scenario(ROOT / "scenarios" / "paper_healthy.toml")
    runs = {"u-AIC": simulate_batch(s, SEEDS),
            "standard AIC": simulate_batch(s.updated({"controller": {"type": "aic"}}), SEEDS)}
    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True, constrained_layout=True)
    for name, r in runs.items():
        err = np.abs(r.mu_q - r.q)
        for j, ax in enumerate(axes):
            ax.semilogy(r.t, np.maximum(err[0, :, j], 1e-7), lw=0.8, label=name)
        for k in (0, 7500):
            m = err[:, k : k + 2000].mean(axis=(0, 1))
            print(f"{name}: mean |mu_q - q| over 2 s after t = {k / 1000:.1f} s: {m} rad")
    for j, ax in enumerate(axes):
        ax.axvline(7.5, color="k", ls=":", lw=0.8)
        ax.set_ylabel(f"|μ_q{j + 1} − q{j + 1}| (rad)")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    axes[0].set_title("Belief error on paper_healthy (seed 11); goal changes at 0 and 7.5 s")
    axes[-1].set_xlabel("time (s)")
    out = ROOT / "docs" / "figures" / "unbiased_beliefs.png"
    fig.savefig(out, dpi=130)
    print(f"wrote {out}")


if __name__ == "__main__":
    unbiased_beliefs()
