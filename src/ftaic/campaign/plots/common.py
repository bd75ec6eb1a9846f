"""What every campaign figure shares: the rows it counts, columns as floats, the variants in
order with their labels and colours, and the "no data" panel."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.axes import Axes

#: one colour per variant, in order of first appearance (cycled)
COLORS = (
    "tab:blue",
    "tab:orange",
    "tab:green",
    "tab:red",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:gray",
    "tab:olive",
    "tab:cyan",
)


def ok_rows(df: pd.DataFrame) -> pd.DataFrame:
    """The rows of successful runs (all rows when the table has no ``status`` column)."""
    if "status" not in df.columns:
        return df
    return df[df["status"] == "ok"]


def truth(values: Any) -> np.ndarray:
    """A column of True/False/None/NaN (any dtype) as floats 1.0/0.0/NaN."""
    return np.array([math.nan if pd.isna(v) else float(bool(v)) for v in values], dtype=float)


def numbers(df: pd.DataFrame, column: str) -> np.ndarray:
    """A numeric column as floats (None → NaN); all NaN when the column is absent."""
    if column not in df.columns:
        return np.full(len(df), math.nan)
    return pd.to_numeric(df[column], errors="coerce").to_numpy(dtype=float)


def healthy_mask(df: pd.DataFrame) -> np.ndarray:
    """Rows of healthy trials."""
    return truth(df["healthy"]) == 1.0


def fault_mask(df: pd.DataFrame) -> np.ndarray:
    """Rows of fault trials."""
    return truth(df["healthy"]) == 0.0


def variant_order(df: pd.DataFrame) -> list[str]:
    """Variant names in the order of first appearance."""
    return [str(v) for v in pd.unique(df["variant"])] if "variant" in df.columns else []


def display_label(variant: str, labels: Mapping[str, str] | None) -> str:
    """The label a figure shows for a variant (``labels``, else its name)."""
    return str(labels.get(variant, variant)) if labels else variant


def has_values(df: pd.DataFrame, columns: list[str]) -> bool:
    """Whether any of ``columns`` has a finite value."""
    return any(np.isfinite(numbers(df, c)).any() for c in columns)


def no_data(ax: Axes, what: str) -> None:
    """An empty panel that says "no data" and why."""
    ax.text(
        0.5,
        0.5,
        f"no data\n({what})",
        ha="center",
        va="center",
        transform=ax.transAxes,
        fontsize=11,
        color="0.4",
    )
    ax.set_xticks([])
    ax.set_yticks([])


def variant_colors(df: pd.DataFrame) -> dict[str, str]:
    """One colour per variant (order of first appearance), the same in every figure."""
    return {v: COLORS[i % len(COLORS)] for i, v in enumerate(variant_order(df))}
