"""Issue #12's acceptance tables from a campaign's trials (docs/campaigns.md#detection-by-fault-size).

    PYTHONPATH=src .venv/bin/python benchmarks/detection_tables.py OUT [VARIANT ...]
    PYTHONPATH=src .venv/bin/python benchmarks/detection_tables.py OUT --beside A B

OUT is a campaign's output folder (its trials.parquet, or its parts while it runs). Per
variant: per-run false alarms on healthy trials (with and without block disturbances, Wilson
95 % intervals), then per fault kind × sensor × size bin (2–4σ, 4–8σ, ≥ 8σ; size and delay
as the trials table's `fault_size_sigma` and `delay_4sigma_s`) the detected share, the
median delay and the share isolated correctly, of faults sustained ≥ 0.1 s; the dropouts; the
fault trials isolated more than once. Prints Markdown.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd

from ftaic.campaign.stats import wilson_interval

BINS = ((2.0, 4.0, "2–4σ"), (4.0, 8.0, "4–8σ"), (8.0, np.inf, "≥8σ"))
SUSTAINED_S = 0.1


def trials(out: Path) -> pd.DataFrame:
    table = out / "trials.parquet"
    if table.exists():
        return pd.read_parquet(table)
    return pd.concat([pd.read_parquet(p) for p in sorted((out / "parts").glob("*.parquet"))])


def share(k: int, n: int) -> str:
    if n == 0:
        return "–"
    lo, hi = wilson_interval(k, n)
    return f"{k}/{n} ({100 * k / n:.1f} %, [{100 * lo:.1f}, {100 * hi:.1f}])"


def false_alarms(df: pd.DataFrame) -> list[str]:
    healthy = df[df.healthy]
    rows = ["| healthy trials | alarm (fa_run) | isolation (events > 0) |", "|---|---|---|"]
    for label, part in (("all", healthy), ("with a block", healthy[healthy.blocked]),
                        ("without a block", healthy[~healthy.blocked])):  # fmt: skip
        alarms, isolations = int(part.fa_run.sum()), int((part.events > 0).sum())
        rows.append(f"| {label} | {share(alarms, len(part))} | {share(isolations, len(part))} |")
    return rows


def size_bin(size: float) -> str | None:
    for lo, hi, label in BINS:
        if lo <= size < hi:
            return label
    return None


def sustained_faults(df: pd.DataFrame) -> pd.DataFrame:
    """Fault trials but dropouts whose fault lasts ≥ 0.1 s, with their size bin."""
    faults = df[~df.healthy & (df.fault_kind != "dropout")].copy()
    end = faults.fault_t_end.fillna(np.inf)
    faults = faults[(end - faults.fault_t_start) >= SUSTAINED_S]
    faults["bin"] = faults.fault_size_sigma.map(size_bin)
    return faults


def cell(g: pd.DataFrame) -> str:
    """detected %, median delay from 4σ (ms), isolated correctly % of one group."""
    det = g[g.detected]
    delay = det.delay_4sigma_s.dropna()
    med = f"{1000 * delay.median():.0f}" if len(delay) else "–"
    iso = int(g.isolation_correct.fillna(False).astype(bool).sum())
    return f"{100 * len(det) / len(g):.0f} % | {med} | {100 * iso / len(g):.0f} %"


def detection(df: pd.DataFrame) -> list[str]:
    faults = sustained_faults(df)
    rows = ["| kind | sensor | size | n | detected | median delay (ms) | isolated correctly |",
            "|---|---|---|---|---|---|---|"]  # fmt: skip
    for (kind, sensor, b), g in faults.dropna(subset=["bin"]).groupby(
        ["fault_kind", "fault_sensor", "bin"]
    ):
        rows.append(f"| {kind} | {sensor} | {b} | {len(g)} | {cell(g)} |")
    big = faults[faults.fault_size_sigma >= 4.0]
    n, det = len(big), int(big.detected.sum())
    iso = int(big.isolation_correct.fillna(False).astype(bool).sum())
    delay = big[big.detected].delay_4sigma_s.dropna()
    rows.append("")
    rows.append(f"Faults ≥ 4σ sustained ≥ {SUSTAINED_S} s: detected {share(det, n)}, "
                f"median delay {1000 * delay.median():.0f} ms, isolated correctly "
                f"{share(iso, n)}; below 2σ or unsized (a camera freeze): {int(faults.bin.isna().sum())}.")  # fmt: skip
    return rows


def dropouts(df: pd.DataFrame) -> list[str]:
    d = df[df.fault_kind == "dropout"]
    det = d[d.detected]
    return [f"Dropouts: detected {share(len(det), len(d))}, largest delay "
            f"{1000 * det.delay_s.max():.0f} ms." if len(d) else "Dropouts: none."]  # fmt: skip


def multiple_isolations(df: pd.DataFrame) -> list[str]:
    """Fault trials isolated more than once, by sensor, one faulty channel or several."""
    faults = df[~df.healthy & (df.fault_kind != "dropout")].copy()
    faults["several"] = faults.fault_channels.str.contains(",")
    rows = ["| sensor | channels | n | isolated more than once |", "|---|---|---|---|"]
    for (sensor, several), g in faults.groupby(["fault_sensor", "several"]):
        k = int(g.multiple_isolations.fillna(False).astype(bool).sum())
        rows.append(f"| {sensor} | {'all' if several else 'one'} | {len(g)} | {share(k, len(g))} |")
    return rows


def beside(df: pd.DataFrame, first: str, second: str) -> list[str]:
    """The kind × sensor × size table of two variants side by side (the same trials)."""
    a, b = (sustained_faults(df[df.variant == v]) for v in (first, second))
    keys = ["fault_kind", "fault_sensor", "bin"]
    rows = [f"| kind | sensor | size | n | {first}: detected | delay (ms) | isolated | "
            f"{second}: detected | delay (ms) | isolated |", "|---" * 10 + "|"]  # fmt: skip
    groups_b = dict(list(b.dropna(subset=["bin"]).groupby(keys)))
    for key, g in a.dropna(subset=["bin"]).groupby(keys):
        other = groups_b.get(key)
        right = cell(other) if other is not None else "– | – | –"
        rows.append(f"| {' | '.join(key)} | {len(g)} | {cell(g)} | {right} |")
    return rows


def main(argv: list[str]) -> None:
    if argv[1:2] == ["--beside"]:  # OUT --beside A B
        print("\n".join(beside(trials(Path(argv[0])), argv[2], argv[3])))
        return
    df = trials(Path(argv[0]))
    for variant in argv[1:] or sorted(df.variant.unique()):
        v = df[df.variant == variant]
        print(f"\n## {variant} ({len(v)} trials)\n")
        print("\n".join([*false_alarms(v), "", *detection(v), "", *dropouts(v), "",
                         *multiple_isolations(v)]))  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])
