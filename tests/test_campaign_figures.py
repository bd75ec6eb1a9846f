"""Campaign report figures (ftaic.campaign.figures): the tables behind them against hand counts,
and every figure written as a PNG (also from empty and all-failed tables).

Synthetic trials tables only; no simulation runs.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from PIL import Image

from ftaic.campaign import figures
from ftaic.campaign.figures import (
    ISOLATED,
    SENSORS,
    confusion_table,
    delay_table,
    fa_vs_alpha_table,
    roc_table,
    write_all,
)
from ftaic.campaign.stats import wilson_interval

ALPHAS = (0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2)
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _row(trial: int, variant: str, healthy: bool, **kw: Any) -> dict[str, Any]:
    """A trials-table row with the non-applicable columns at None/NaN."""
    row: dict[str, Any] = {
        "trial": trial,
        "variant": variant,
        "status": "ok",
        "healthy": healthy,
        "fault_sensor": None,
        "fault_kind": "healthy",
        "fault_channels": None,
        "moving": None,
        "detected": None,
        "delay_s": math.nan,
        "isolated_sensor": None,
        "isolated_channel": None,
        "isolation_correct": None,
        "fa_run": False,
        "fa_rate_step": 0.0,
        "max_ratio_pre": -math.inf,
        "max_ratio_post": -math.inf,
    }
    row.update(kw)
    return row


def synthetic_table(n_trials: int = 40, seed: int = 1) -> pd.DataFrame:
    """Three Chebyshev variants (with test-mode columns), a static one (closed-loop sweep only)
    and a UKF one (no sweep, no ratios); healthy and fault trials, failed rows, NaNs."""
    rng = np.random.default_rng(seed)
    kinds = ("freeze", "bias", "drift", "gain", "noise", "dropout")
    rows = []
    for i in range(n_trials):
        healthy = i % 3 == 0
        sensor = SENSORS[int(rng.integers(len(SENSORS)))]
        kind = kinds[int(rng.integers(len(kinds)))]
        for j, v in enumerate(("cheb_a", "cheb_b", "cheb_c", "static", "ukf")):
            if (i + j) % 11 == 5:  # a failed run: only the trial columns and the error
                rows.append(
                    {
                        "trial": i,
                        "variant": v,
                        "status": "failed",
                        "healthy": healthy,
                        "fault_kind": "healthy" if healthy else kind,
                        "error": "boom",
                    }
                )
                continue
            kw: dict[str, Any] = {}
            if v != "ukf":
                for a in ALPHAS:
                    kw[f"fa_step_a{a:g}"] = float(rng.uniform(0, 2 * a))
                kw["max_ratio_pre"] = float(rng.lognormal(-1.0, 1.0))
            if healthy and v.startswith("cheb"):
                for a in ALPHAS:
                    kw[f"fa_step_test_a{a:g}"] = float(rng.uniform(0, 2 * a)) if a > 0.005 else 0.0
                    kw[f"fa_run_test_a{a:g}"] = bool(rng.uniform() < 20 * a)
            if not healthy:
                detected = bool(rng.uniform() < 0.8)
                iso = (*SENSORS, None)[rng.choice(4, p=[0.2, 0.2, 0.2, 0.4])] if detected else None
                kw.update(
                    fault_sensor=sensor,
                    fault_kind=kind,
                    fault_channels="0,1" if i % 2 else "0",
                    moving=bool(i % 2),
                    detected=detected,
                    delay_s=float(rng.lognormal(-3.0, 1.0)) if detected else math.nan,
                    isolated_sensor=iso,
                    isolation_correct=None if iso is None else bool(iso == sensor),
                )
                if v != "ukf":
                    kw["max_ratio_post"] = float(rng.lognormal(1.0, 1.5)) if detected else 0.5
            if v == "ukf":
                kw["max_ratio_pre"] = kw["max_ratio_post"] = math.nan
            rows.append(_row(i, v, healthy, **kw))
    df = pd.DataFrame(rows)
    first = df.index[(df["status"] == "ok") & (df["detected"] == True)][0]  # noqa: E712
    df.loc[first, "delay_s"] = 0.0  # an alarm at the onset step (drawn at the log-axis floor)
    return df


@pytest.fixture(scope="module")
def table() -> pd.DataFrame:
    return synthetic_table()


# --------------------------------------------------------------------------- tables by hand


def _fa_example() -> pd.DataFrame:
    """Variant A: test-mode columns; B: closed loop only; α ∈ {0.01, 0.1}."""
    A = "A"
    rows = [
        _row(
            0,
            A,
            True,
            **{
                "fa_step_test_a0.01": 0.0,
                "fa_step_test_a0.1": 0.1,
                "fa_run_test_a0.01": False,
                "fa_run_test_a0.1": True,
            },
        ),
        _row(
            1,
            A,
            True,
            **{
                "fa_step_test_a0.01": 0.02,
                "fa_step_test_a0.1": 0.3,
                "fa_run_test_a0.01": True,
                "fa_run_test_a0.1": True,
            },
        ),
        _row(
            2,
            A,
            True,
            **{
                "fa_step_test_a0.01": math.nan,
                "fa_step_test_a0.1": 0.2,
                "fa_run_test_a0.01": None,
                "fa_run_test_a0.1": False,
            },
        ),
        # excluded: a failed run, and a fault trial
        {
            **_row(
                3,
                A,
                True,
                **{
                    "fa_step_test_a0.01": 1.0,
                    "fa_step_test_a0.1": 1.0,
                    "fa_run_test_a0.01": True,
                    "fa_run_test_a0.1": True,
                },
            ),
            "status": "failed",
        },
        _row(4, A, False, **{"fa_step_test_a0.01": 1.0, "fa_step_test_a0.1": 1.0}),
        _row(0, "B", True, **{"fa_step_a0.01": 0.0, "fa_step_a0.1": 0.05}),
        _row(1, "B", True, **{"fa_step_a0.01": 0.01, "fa_step_a0.1": 0.15}),
    ]
    df = pd.DataFrame(rows)
    for c in ("fa_step_a0.01", "fa_step_a0.1"):
        df.loc[df["variant"] == "A", c] = 0.5  # closed loop of A: not used (A has test mode)
    return df


def test_fa_vs_alpha_table_by_hand() -> None:
    t = fa_vs_alpha_table(_fa_example())
    # B has no test-mode columns while A has: B is not a Chebyshev variant with test mode
    assert list(t["variant"]) == ["A", "A"]
    assert list(t["mode"]) == ["test", "test"]
    assert list(t["alpha"]) == [0.01, 0.1]
    a01, a1 = t.iloc[0], t.iloc[1]
    # per step: mean of the per-trial rates of the ok healthy rows (NaN left out)
    assert a01["n_step"] == 2 and a01["rate_step"] == pytest.approx(0.01)
    assert a1["n_step"] == 3 and a1["rate_step"] == pytest.approx(0.2)
    # per run: α = 0.01 → 1 of 2 (None left out); α = 0.1 → 2 of 3
    assert (a01["k_run"], a01["n_run"], a01["rate_run"]) == (1, 2, 0.5)
    assert (a1["k_run"], a1["n_run"]) == (2, 3) and a1["rate_run"] == pytest.approx(2 / 3)
    assert (a1["run_low"], a1["run_high"]) == pytest.approx(wilson_interval(2, 3))


def test_fa_vs_alpha_table_falls_back_to_closed_loop() -> None:
    df = _fa_example()
    df = df.drop(columns=[c for c in df.columns if "_test_" in c])
    t = fa_vs_alpha_table(df)
    assert list(t["variant"]) == ["A", "A", "B", "B"]
    assert set(t["mode"]) == {"closed_loop"}
    b = t[t["variant"] == "B"].set_index("alpha")
    assert b.loc[0.01, "rate_step"] == pytest.approx(0.005)
    assert b.loc[0.1, "rate_step"] == pytest.approx(0.1)
    # any alarm in the run ⇔ a positive per-step rate
    assert (b.loc[0.01, "k_run"], b.loc[0.01, "n_run"]) == (1, 2)
    assert (b.loc[0.1, "k_run"], b.loc[0.1, "n_run"]) == (2, 2)
    a = t[t["variant"] == "A"].set_index("alpha")
    assert a.loc[0.01, "rate_step"] == pytest.approx(0.5) and a.loc[0.01, "n_step"] == 3


def test_roc_table_by_hand() -> None:
    rows = [
        _row(0, "V", True, max_ratio_pre=0.5),
        _row(1, "V", True, max_ratio_pre=2.0),
        _row(2, "V", True, max_ratio_pre=math.nan),  # no alarm, stays in the denominator
        _row(3, "V", True, max_ratio_pre=-math.inf),  # nothing tested
        {**_row(4, "V", True, max_ratio_pre=50.0), "status": "failed"},
        _row(5, "V", False, max_ratio_pre=9.0, max_ratio_post=3.0),
        _row(6, "V", False, max_ratio_post=0.8),
        _row(7, "V", False, max_ratio_post=1.0),  # not strictly above c = 1
        _row(0, "none", True, max_ratio_pre=math.nan),  # no ratio at all: skipped
        _row(5, "none", False, max_ratio_post=math.nan),
    ]
    t = roc_table(pd.DataFrame(rows), factors=[10.0, 0.1, 1.0])
    assert list(t["variant"]) == ["V"] * 3
    assert list(t["c"]) == [0.1, 1.0, 10.0]
    assert list(t["false_alarm"]) == [0.5, 0.25, 0.0]
    assert t["detection"].to_numpy() == pytest.approx([1.0, 1 / 3, 0.0])
    assert set(t["n_healthy"]) == {4} and set(t["n_fault"]) == {3}


def test_roc_default_grid_contains_the_operating_point() -> None:
    c = figures.ROC_FACTORS
    assert c[0] == pytest.approx(0.1) and c[-1] == pytest.approx(1e4)
    assert np.all(np.diff(c) > 0) and np.count_nonzero(c == 1.0) == 1


def test_roc_operating_point_equals_direct_rates(table: pd.DataFrame) -> None:
    t = roc_table(table)
    assert list(pd.unique(t["variant"])) == ["cheb_a", "cheb_b", "cheb_c", "static"]  # no ukf
    ok = table[table["status"] == "ok"]
    for v, sub in ok.groupby("variant"):
        if v == "ukf":
            continue
        h = sub[sub["healthy"]]["max_ratio_pre"].to_numpy(dtype=float)
        f = sub[~sub["healthy"].astype(bool)]["max_ratio_post"].to_numpy(dtype=float)
        op = t[(t["variant"] == v) & (t["c"] == 1.0)].iloc[0]
        assert op["false_alarm"] == pytest.approx(np.mean(np.nan_to_num(h, nan=-1) > 1.0))
        assert op["detection"] == pytest.approx(np.mean(np.nan_to_num(f, nan=-1) > 1.0))
        assert (op["n_healthy"], op["n_fault"]) == (h.size, f.size)
    # rates are non-increasing in c
    for _, g in t.groupby("variant"):
        assert np.all(np.diff(g["false_alarm"]) <= 0) and np.all(np.diff(g["detection"]) <= 0)


def test_confusion_table_by_hand() -> None:
    rows = [
        _row(0, "X", False, fault_sensor="encoder", isolated_sensor="encoder"),
        _row(1, "X", False, fault_sensor="encoder", isolated_sensor="encoder"),
        _row(2, "X", False, fault_sensor="encoder", isolated_sensor="camera"),
        _row(3, "X", False, fault_sensor="velocity", isolated_sensor=None),
        _row(4, "X", False, fault_sensor="velocity", isolated_sensor=math.nan),
        _row(5, "X", False, fault_sensor="camera", isolated_sensor="velocity"),
        {
            **_row(6, "X", False, fault_sensor="camera", isolated_sensor="camera"),
            "status": "failed",
        },
        _row(7, "X", True, isolated_sensor="encoder"),  # healthy: not a fault trial
        _row(0, "Y", False, fault_sensor="camera", isolated_sensor="camera"),
    ]
    t = confusion_table(pd.DataFrame(rows))
    assert list(t.columns) == list(ISOLATED)
    assert list(t.index) == [(v, s) for v in ("X", "Y") for s in SENSORS]
    expected_x = [[2, 0, 1, 0], [0, 0, 0, 2], [0, 1, 0, 0]]
    assert t.loc["X"].to_numpy().tolist() == expected_x
    assert t.loc["Y"].to_numpy().tolist() == [[0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 1, 0]]


def test_confusion_counts_of_the_synthetic_table(table: pd.DataFrame) -> None:
    t = confusion_table(table)
    ok = table[(table["status"] == "ok") & (~table["healthy"].astype(bool))]
    for (v, s), row in t.iterrows():
        sub = ok[(ok["variant"] == v) & (ok["fault_sensor"] == s)]
        iso = sub["isolated_sensor"].where(sub["isolated_sensor"].notna(), "none")
        assert row.to_dict() == {i: int((iso == i).sum()) for i in ISOLATED}
    assert int(t.to_numpy().sum()) == len(ok)


def test_delay_table_keeps_detected_ok_fault_trials(table: pd.DataFrame) -> None:
    d = delay_table(table)
    ok = table[(table["status"] == "ok") & (~table["healthy"].astype(bool))]
    detected = ok[ok["detected"].astype(bool)]
    assert len(d) == len(detected) > 0
    assert d["delay_ms"].to_numpy() == pytest.approx(1e3 * detected["delay_s"].to_numpy())
    assert set(d["fault_kind"]) <= set(figures.FAULT_KINDS)


def test_fa_vs_alpha_table_of_the_synthetic_table(table: pd.DataFrame) -> None:
    t = fa_vs_alpha_table(table)
    # static and ukf have no test-mode columns: skipped
    assert list(pd.unique(t["variant"])) == ["cheb_a", "cheb_b", "cheb_c"]
    assert len(t) == 3 * len(ALPHAS) and set(t["mode"]) == {"test"}
    ok = table[(table["status"] == "ok") & table["healthy"].astype(bool)]
    sub = ok[ok["variant"] == "cheb_b"]
    row = t[(t["variant"] == "cheb_b") & (t["alpha"] == 0.05)].iloc[0]
    assert row["rate_step"] == pytest.approx(sub["fa_step_test_a0.05"].mean())
    assert row["k_run"] == int(sub["fa_run_test_a0.05"].astype(bool).sum())
    assert row["n_run"] == len(sub)


# --------------------------------------------------------------------------- figures


def _assert_png(path: Path, out_dir: Path) -> None:
    assert path.parent == out_dir and path.suffix == ".png"
    data = path.read_bytes()
    assert len(data) > 1000 and data[:8] == PNG_MAGIC
    with Image.open(path) as im:
        assert im.info["dpi"] == pytest.approx((150, 150), abs=0.5)


@pytest.mark.parametrize(
    "fn",
    [
        figures.false_alarm_vs_alpha,
        figures.delay_distributions,
        figures.detection_vs_false_alarm,
        figures.isolation_confusion,
    ],
)
def test_each_figure_writes_a_png(fn: Any, table: pd.DataFrame, tmp_path: Path) -> None:
    out = tmp_path / "new" / "figs"  # created
    path = fn(table, out, labels={"cheb_a": "Chebyshev (paper)"})
    _assert_png(path, out)


@pytest.mark.parametrize("which", ["empty", "no_rows", "all_failed", "healthy_only", "faults_only"])
def test_write_all_tolerates_empty_selections(
    which: str, table: pd.DataFrame, tmp_path: Path
) -> None:
    if which == "empty":
        df = pd.DataFrame()
    elif which == "no_rows":
        df = table.iloc[:0]
    elif which == "all_failed":
        df = table.assign(status="failed")
    elif which == "healthy_only":
        df = table[table["healthy"].astype(bool)]
    else:
        df = table[~table["healthy"].astype(bool)]
    paths = write_all(df, tmp_path)
    assert [p.name for p in paths] == list(figures.FILES.values())
    for p in paths:
        _assert_png(p, tmp_path)
    assert plt.get_fignums() == []  # every figure closed


def test_write_all_labels_and_variant_order(
    table: pd.DataFrame, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    seen: dict[str, list[str]] = {}
    save = figures._save

    def spy(fig: Any, out_dir: Any, name: str) -> Path:
        legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
        titles = [ax.get_title() for ax in fig.axes]
        seen[name] = [t.get_text() for lg in legends for t in lg.get_texts()] + titles
        return save(fig, out_dir, name)

    monkeypatch.setattr(figures, "_save", spy)
    labels = {"cheb_a": "Chebyshev A", "static": "static SPE"}
    paths = write_all(table, tmp_path, labels=labels)
    assert len(paths) == 4 and all(p.stat().st_size > 0 for p in paths)
    roc = [t for t in seen["detection_vs_false_alarm.png"] if "runs)" in t]
    assert [t.split(" (")[0] for t in roc] == ["Chebyshev A", "cheb_b", "cheb_c", "static SPE"]
    fa = seen["fa_vs_alpha.png"]
    assert "Chebyshev bound α" in fa
    assert any(t.startswith("Chebyshev A (test mode)") for t in fa)
    assert not any("static" in t or "ukf" in t for t in fa)
    delays = seen["delay_distributions.png"]
    assert delays[:5] == ["Chebyshev A", "cheb_b", "cheb_c", "static SPE", "ukf"]
    confusion = seen["isolation_confusion.png"]
    assert confusion[:5] == ["Chebyshev A", "cheb_b", "cheb_c", "static SPE", "ukf"]
