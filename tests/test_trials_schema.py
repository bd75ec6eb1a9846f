"""The campaign's trials table is declared once (ftaic.campaign.columns): the declaration is what a
real campaign writes, the writer refuses rows that do not match it (naming the column), the
α'-swept names round-trip, and docs/campaigns.md lists the declared columns."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow.parquet as pq
import pytest

from ftaic.campaign import columns, runner
from ftaic.campaign.columns import (
    ALPHAS,
    COLUMNS,
    NAMES,
    SWEEPS,
    TrialsTableError,
    alpha_column,
    check_row,
    column_alpha,
    conform,
    frame,
)
from ftaic.campaign.columns_doc import REGENERATE, document_block, render_markdown
from ftaic.campaign.spec import load_campaign

from .conftest import ROOT

TINY = Path(__file__).parent / "data" / "tiny_campaign.toml"
DOC = ROOT / "docs" / "campaigns.md"


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> tuple[Path, list[dict[str, Any]]]:
    """A real campaign of 4 trials (3 with a fault, 1 healthy) by 2 variants (u-AIC +
    Chebyshev, AIC + static threshold), 4 s runs: its folder and the rows trial.py built."""
    out = tmp_path_factory.mktemp("schema") / "tiny"
    seen: list[dict[str, Any]] = []
    real = columns.frame

    def spy(rows):
        rows = list(rows)
        seen.extend(dict(r) for r in rows)
        return real(rows)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(columns, "frame", spy)  # the parts are written in this process
        runner.run_campaign(load_campaign(TINY).with_trials(4), out, workers=1)
    assert len(seen) == 8
    return out, seen


def test_the_written_table_has_the_declared_columns_and_types(tiny):
    out, _ = tiny
    schema = pq.read_schema(out / "trials.parquet")
    assert schema.names == list(NAMES)
    assert [(f.name, f.type) for f in schema] == [(c.name, c.type) for c in COLUMNS]
    df = pd.read_parquet(out / "trials.parquet")
    assert {c: str(t) for c, t in df.dtypes.items()} == {
        c.name: str(columns.pandas_dtype(c)) for c in COLUMNS
    }
    required = [c.name for c in COLUMNS if not c.nullable]
    assert not df[required].isna().any().any()
    for part in (out / "parts").glob("part-*.parquet"):
        assert pq.read_schema(part).names == list(NAMES)


def test_every_declared_column_is_one_trial_py_builds_in_the_declared_order(tiny):
    """The rows' keys in order of first appearance, trial and variant first (what the table
    was before the declaration), then the columns appended since, are the declared columns:
    none missing, none dead."""
    _, rows = tiny
    first_seen = list(dict.fromkeys(k for row in rows for k in row))
    lead = ["trial", "variant"]
    appended = [c.name for c in COLUMNS if c.group in columns.APPENDED]
    built = [k for k in first_seen if k not in lead and k not in appended]
    assert lead + built + [k for k in first_seen if k in appended] == list(NAMES)
    assert {r["status"] for r in rows} == {"ok"}
    for row in rows:
        check_row(row)


def test_the_isolation_columns_count_the_faults_isolations(tiny):
    """A fault trial's isolations after onset: one at least exactly when it has a first
    isolation (``isolated_sensor``), more than one is flagged; a healthy trial has none."""
    _, rows = tiny
    fault_rows = [r for r in rows if not r["healthy"]]
    assert fault_rows
    for row in rows:
        if row["healthy"]:
            assert row.get("n_isolations") is None and row.get("multiple_isolations") is None
            continue
        n = row["n_isolations"]
        assert n == row["events"] - row["false_isolations"]
        assert (n >= 1) == (row["isolated_sensor"] is not None)
        assert row["multiple_isolations"] == (n > 1)


def test_the_declaration_is_complete():
    assert len(set(NAMES)) == len(NAMES)
    assert NAMES[:2] == ("trial", "variant")
    for c in COLUMNS:
        assert c.type in (columns.INT, columns.FLOAT, columns.BOOL, columns.STRING), c
        assert c.description and "\n" not in c.description, c.name
        assert isinstance(c.unit, str) and c.group, c.name
    swept = {c.name for c in COLUMNS if c.sweep is not None}
    assert swept == {alpha_column(s, a) for s in SWEEPS for a in ALPHAS}


@pytest.mark.parametrize("sweep", list(SWEEPS))
@pytest.mark.parametrize("alpha", ALPHAS)
def test_alpha_and_column_name_round_trip(sweep: str, alpha: float):
    name = alpha_column(sweep, alpha)
    assert column_alpha(name) == (sweep, alpha)
    assert name in NAMES
    assert columns.column(name).alpha == alpha and columns.column(name).sweep == sweep


def test_alpha_column_names():
    assert alpha_column("fa_step", 0.05) == "fa_step_a0.05"
    assert alpha_column("fa_step_test", 0.01) == "fa_step_test_a0.01"
    assert alpha_column("fa_run_test", 0.1) == "fa_run_test_a0.1"
    assert [a for a, _ in columns.sweep_columns("fa_step")] == list(ALPHAS)
    with pytest.raises(ValueError, match="0.03"):
        alpha_column("fa_step", 0.03)
    with pytest.raises(KeyError, match="fa_rate"):
        alpha_column("fa_rate", 0.05)
    with pytest.raises(KeyError, match="fa_steps"):
        column_alpha("fa_steps")


def _ok_row(rows: list[dict[str, Any]]) -> dict[str, Any]:
    return dict(next(r for r in rows if not r["healthy"]))


@pytest.mark.parametrize(
    ("change", "named"),
    [
        ({"seed": None}, "'seed'"),  # required, None
        ({"status": None}, "'status'"),
        ({"bogus": 1.0}, "'bogus'"),  # undeclared
        ({"fa_step_a0.03": 0.0}, "'fa_step_a0.03'"),  # an α' that is not swept
        ({"delay_s": "fast"}, "'delay_s'"),  # a string in a float column
        ({"healthy": 1}, "'healthy'"),  # an int in a bool column
        ({"detected": math.nan}, "'detected'"),
        ({"trial": 1.5}, "'trial'"),  # a float in an int column
        ({"e_ss": True}, "'e_ss'"),  # a bool in a float column
        ({"fault_kind": 3}, "'fault_kind'"),
    ],
)
def test_a_mismatched_row_is_refused_naming_the_column(tiny, tmp_path, change, named):
    _, rows = tiny
    row = _ok_row(rows)
    row.update(change)
    with pytest.raises(TrialsTableError, match=named):
        check_row(row)
    with pytest.raises(TrialsTableError, match=named):
        frame([_ok_row(rows), row])
    (tmp_path / "parts").mkdir()
    with pytest.raises(TrialsTableError, match=named):
        runner._write_part(tmp_path, [0], [row])
    assert not list((tmp_path / "parts").iterdir())  # nothing written


@pytest.mark.parametrize("required", [c.name for c in COLUMNS if not c.nullable])
def test_a_row_without_a_required_column_is_refused(tiny, required: str):
    _, rows = tiny
    row = _ok_row(rows)
    del row[required]
    with pytest.raises(TrialsTableError, match=f"'{required}'.* is missing"):
        check_row(row)


def test_a_nullable_column_left_out_is_null(tiny):
    """A failed run has only the trial's columns, its status and error."""
    _, rows = tiny
    head = {k: rows[0][k] for k in NAMES[:13]}
    failed = {**head, "variant": "x", "status": "failed", "error": "RuntimeError: boom (f.py:1)"}
    df = frame([rows[0], failed])
    assert list(df.columns) == list(NAMES)
    assert df["status"].tolist() == ["ok", "failed"]
    assert pd.isna(df.loc[1, "e_ss"]) and pd.isna(df.loc[1, "detected"])


def test_a_part_of_an_earlier_version_is_conformed(tiny):
    """Parts written before the declaration (pandas' guessed dtypes, all-null columns missing
    or typed object) merge into the declared table; an undeclared or mistyped column is
    refused."""
    _, rows = tiny
    old = pd.DataFrame([{k: v for k, v in r.items() if v is not None} for r in rows[:3]])
    assert len(old.columns) < len(NAMES)
    pd.testing.assert_frame_equal(conform(old), frame(rows[:3]), check_exact=True)
    with pytest.raises(TrialsTableError, match="'bogus'"):
        conform(old.assign(bogus=1))
    with pytest.raises(TrialsTableError, match="'e_ss'"):
        conform(old.assign(e_ss="large"))
    with pytest.raises(TrialsTableError, match="'seed'"):
        conform(old.drop(columns="seed"))


def test_the_document_lists_the_declared_columns():
    block = document_block(DOC.read_text(encoding="utf-8"))
    assert block == render_markdown(), (
        f"{DOC.relative_to(ROOT)} is out of date with ftaic.campaign.columns: regenerate it "
        f"with `{REGENERATE}` (from the repository's root)"
    )
    for c in COLUMNS:
        shown = f"`{c.sweep}_a<α'>`" if c.sweep else f"`{c.name}`"
        assert f"| {shown} | {c.type} |" in block, c.name
