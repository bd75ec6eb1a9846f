"""A Monte Carlo campaign from Python, and a plot of its results (docs/campaigns.md).

    .venv/bin/python examples/campaign_from_python.py [--out DIR] [--trials N]

Runs examples/small_campaign.toml on two local processes, prints each variant's detection,
isolation and false-alarm rates with their 95 % Wilson intervals, and draws them into
DIR/rates.png. The table is DIR/trials.parquet, one row per trial and variant
(docs/campaigns.md lists its columns); a rerun with the same seed gives the same table.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ftaic.campaign.runner import run_campaign  # noqa: E402
from ftaic.campaign.spec import load_campaign  # noqa: E402
from ftaic.campaign.summary import summarize  # noqa: E402

HERE = Path(__file__).resolve().parent
RATES = {"detected": "detected (fault runs)", "isolation": "isolated right (detected)",
         "fa_run": "false-alarm runs (healthy)"}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results/small_campaign"))
    parser.add_argument("--trials", type=int, default=None, help="override trials.count")
    args = parser.parse_args()
    campaign = load_campaign(HERE / "small_campaign.toml")
    if args.trials is not None:
        campaign = campaign.with_trials(args.trials)
    table = run_campaign(campaign, args.out, workers=2)
    summary = summarize(table, campaign)
    rows = summary[summary["fault_kind"].isin(["all", "healthy"])]
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for i, v in enumerate(campaign.variants):
        mine = rows[rows["variant"] == v.name]
        for j, (rate, label) in enumerate(RATES.items()):
            kind = "healthy" if rate == "fa_run" else "all"
            row = mine[mine["fault_kind"] == kind].iloc[0]
            value, low, high = (row[f"{rate}_rate"], row[f"{rate}_low"], row[f"{rate}_high"])
            print(f"{v.name:12s} {label:28s} {value:.2f} [{low:.2f}, {high:.2f}]")
            x = j + 0.35 * i
            ax.bar(x, value, width=0.35, color=f"C{i}", label=v.title if j == 0 else None)
            ax.errorbar(x, value, yerr=[[value - low], [high - value]], color="k", capsize=3)
    for v in campaign.variants:  # where recovery shows: the belief after the fault
        row = rows[(rows["variant"] == v.name) & (rows["fault_kind"] == "all")].iloc[0]
        print(f"{v.name:12s} belief RMSE after the fault, median: "
              f"{row['rmse_belief_post_median']:.2e} rad")
    ax.set_xticks([j + 0.175 for j in range(len(RATES))], list(RATES.values()))
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("rate (95 % Wilson interval)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.out / "rates.png", dpi=120)
    print("wrote", args.out / "rates.png", "and", args.out / "trials.parquet")


if __name__ == "__main__":
    main()
