"""Which blocks the disturbance rule reports, by the arm's speed at the block's onset
(docs/fdi.md#disturbances).

    PYTHONPATH=src .venv/bin/python benchmarks/block_speeds.py CAMPAIGN.toml OUT VARIANT

Reruns each healthy blocked trial of the campaign's finished output OUT with VARIANT's saved
calibration (OUT/calibration), and prints per trial the largest |q̇| over the joints at the
step before the onset, whether any test alarmed (`fa_run`), the delay of the disturbance
report (`disturbance_delay_s`) and the trial's false isolations, sorted by speed.
"""

from __future__ import annotations

import pickle
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from ftaic.calibration import variant_setup
from ftaic.campaign.sampling import sample_trial, trial_scenario
from ftaic.campaign.spec import load_campaign
from ftaic.sim.dispatch import run


def main() -> None:
    spec, out, name = sys.argv[1], Path(sys.argv[2]), sys.argv[3]
    campaign = load_campaign(spec)
    variant = campaign.variant(name)
    saved = [pickle.loads(p.read_bytes())["calibration"]
             for p in (out / "calibration").glob("*.pkl")]  # fmt: skip
    calibration = next(c for c in saved if c.calibration is not None
                       and c.calibration.disturbance is not None)  # fmt: skip
    base = variant_setup(campaign, variant, calibration)
    df = pd.read_parquet(out / "trials.parquet")
    rows = []
    for _, row in df[(df.variant == name) & df.healthy & df.blocked].iterrows():
        trial = sample_trial(campaign, int(row.trial))
        s = trial_scenario(campaign, variant, trial)
        r = run(base.for_scenario(s), [s.simulation.seed], fdi_mode="on", record=("dq",),
                workers=1).trial(0)  # fmt: skip
        k0 = s.step_of(trial.disturbances[0]["t_start"])
        rows.append((float(np.abs(r.dq[k0 - 1]).max()), int(row.trial), bool(row.fa_run),
                     row.disturbance_delay_s, int(row.false_isolations)))  # fmt: skip
    print("| speed at onset (rad/s) | trial | alarm | reported after (ms) | false isolations |")
    print("|---|---|---|---|---|")
    for speed, trial, alarm, delay, iso in sorted(rows):
        shown = "–" if np.isnan(delay) else f"{1000 * delay:.0f}"
        print(f"| {speed:.4f} | {trial} | {'yes' if alarm else 'no'} | {shown} | {iso} |")


if __name__ == "__main__":
    main()
