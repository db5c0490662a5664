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
