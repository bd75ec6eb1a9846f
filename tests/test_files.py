"""Output files are written to a temporary name and renamed (issue #13): a write that fails
leaves the earlier file and no temporary."""

from __future__ import annotations

import pytest

from ftaic.files import write_atomically, write_text_atomically


def test_a_write_replaces_the_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "report.md"
    path.write_text("old")
    write_text_atomically(path, "new")
    assert path.read_text() == "new" and [p.name for p in tmp_path.iterdir()] == ["report.md"]


def test_a_failing_write_keeps_the_earlier_file_and_no_temporary(tmp_path):
    path = tmp_path / "trials.parquet"
    path.write_text("finished results")

    def half_then_fail(tmp):
        tmp.write_text("half a ta")
        raise OSError(28, "No space left on device")

    with pytest.raises(OSError, match="No space"):
        write_atomically(path, half_then_fail)
    assert path.read_text() == "finished results"
    assert [p.name for p in tmp_path.iterdir()] == ["trials.parquet"]


def test_the_temporary_keeps_the_suffix_writers_read_the_format_from(tmp_path):
    seen = []
    write_atomically(tmp_path / "fig.png", lambda tmp: (seen.append(tmp.suffix), tmp.touch()))
    assert seen == [".png"] and (tmp_path / "fig.png").exists()
