"""Issue #12's disturbance acceptance table from a campaign's trials
(docs/campaigns.md#disturbances-told-from-sensor-faults).

    PYTHONPATH=src .venv/bin/python benchmarks/disturbance_tables.py OUT VARIANT [VARIANT ...]

OUT is a campaign's output folder. Per variant: healthy trials that isolate a sensor (a
sensor-fault alarm; with and without a block), the blocks reported as a disturbance (within
50 ms of the onset, at all; of all blocks and of the blocks some test alarms on), the blocks
with an isolation during them, the unblocked fault trials with a disturbance reported during
the fault, and faults ≥ 4σ sustained ≥ 0.1 s detected and isolated correctly. Wilson 95 %
intervals. Prints Markdown.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd

from detection_tables import SUSTAINED_S, share, trials  # type: ignore[import-not-found]

WITHIN_S = 0.05


def rows(g: pd.DataFrame) -> list[tuple[str, str]]:
    healthy = g[g.healthy]
    blocks = healthy[healthy.blocked]
    seen = blocks[blocks.fa_run.astype(bool)]
    faults = g[~g.healthy & ~g.blocked]
    sustained = (g.fault_t_end.fillna(np.inf) - g.fault_t_start) >= SUSTAINED_S
    big = g[~g.healthy & (g.fault_size_sigma >= 4) & g.observable.fillna(False) & sustained]
    rule = "disturbances" in g and bool(g.disturbances.notna().any())  # null without the rule
    reported = blocks.disturbance_delay_s.notna() if rule else None
    out = [
        ("healthy trials isolating a sensor", share(int((healthy.false_isolations > 0).sum()),
                                                    len(healthy))),
        ("… of them with a block", share(int((blocks.false_isolations > 0).sum()), len(blocks))),
        ("… without a block", share(int((healthy[~healthy.blocked].false_isolations > 0).sum()),
                                    int((~healthy.blocked).sum()))),
    ]
    if reported is not None:
        fast = blocks.disturbance_delay_s <= WITHIN_S
        out += [
            ("blocks reported as disturbance ≤ 50 ms", share(int(fast.sum()), len(blocks))),
            ("… of the blocks some test alarms on", share(int(fast[seen.index].sum()), len(seen))),
            ("blocks reported as disturbance at all", share(int(reported.sum()), len(blocks))),
            ("blocks with an isolation during them", share(int((blocks.block_isolations > 0).sum()),
                                                            len(blocks))),
            ("unblocked faults reported as disturbance",
             share(int(faults.fault_as_disturbance.fillna(False).astype(bool).sum()), len(faults))),
        ]
    out += [
        ("faults ≥ 4σ detected", share(int(big.detected.sum()), len(big))),
        ("… median delay from 4σ (ms)", f"{1000 * big.delay_4sigma_s.median():.0f}"),
        ("… isolated correctly", share(int(big.isolation_correct.fillna(False).astype(bool).sum()),
                                       len(big))),
    ]
    return out


def main() -> None:
    out, variants = Path(sys.argv[1]), sys.argv[2:]
    df = trials(out)
    table = {v: dict(rows(df[df.variant == v])) for v in variants}
    names = list(dict.fromkeys(k for t in table.values() for k in t))
    print("| | " + " | ".join(f"`{v}`" for v in variants) + " |")
    print("|---|" + "---|" * len(variants))
    for name in names:
        print(f"| {name} | " + " | ".join(table[v].get(name, "–") for v in variants) + " |")


if __name__ == "__main__":
    main()
