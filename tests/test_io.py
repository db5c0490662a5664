"""Atomic writes: the target appears whole or not at all, with ordinary permissions."""

from __future__ import annotations

import os
import stat

import pytest

from bayesmuscle._io import atomic_path, atomic_write_text, new_file_mode
from bayesmuscle.recording import atomic_write_text as recording_atomic_write_text


def test_atomic_path_renames_into_place_with_ordinary_permissions(tmp_path):
    target = tmp_path / "sub" / "table.csv"  # the folder is created
    with atomic_path(target) as tmp:
        assert tmp.parent == target.parent and tmp.name.startswith(".table.csv.")
        assert tmp.name.endswith(".tmp") and tmp.exists() and not target.exists()
        tmp.write_text("a,b\n1,2\n")
    assert target.read_text() == "a,b\n1,2\n"
    assert stat.S_IMODE(os.stat(target).st_mode) == new_file_mode()
    assert [p.name for p in target.parent.iterdir()] == ["table.csv"]


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "record.json"
    target.write_text("old")

    def write_half() -> None:
        with atomic_path(target) as tmp:
            tmp.write_text("half a rec")
            raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        write_half()
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["record.json"]


def test_text_writers_keep_newlines_and_utf8(tmp_path):
    for write in (atomic_write_text, recording_atomic_write_text):
        target = tmp_path / f"{write.__module__}.txt"
        write(target, "Π_T\r\nline 2\n")
        assert target.read_bytes() == "Π_T\r\nline 2\n".encode()


def test_the_table_reader_splits_header_and_rows_with_their_lines(tmp_path):
    from bayesmuscle._io import parse_table, read_table

    text = '# a comment\n\ntime_s,state,file\n0,relaxed,"a,1.csv"\n\n# late\n60,probe,b.csv\n'
    t = parse_table(text, "m.csv")
    assert (t.header_line, t.header) == (3, ["time_s", "state", "file"])
    assert t.rows == [(4, ["0", "relaxed", "a,1.csv"]), (7, ["60", "probe", "b.csv"])]
    assert t.where(7) == "m.csv line 7"
    (tmp_path / "m.csv").write_text(text)
    assert read_table(tmp_path / "m.csv", "a manifest") == t._replace(
        source=str(tmp_path / "m.csv")
    )
    # without comments a quoted cell spans lines; a row is named by its first line
    export = 'Subject;Notes\nS01;"two\nlines"\n\nS02;x\n'
    e = parse_table(export, "e.csv", delimiter=";", comments=False)
    assert e.rows == [(2, ["S01", "two\nlines"]), (5, ["S02", "x"])]
    assert parse_table("# only\n\n", "x").header_line == 0
