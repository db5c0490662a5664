"""Writes go to what the user named: through symlinks and pipes, never over devices; full disks."""

from __future__ import annotations

import errno
import os
import sqlite3
import threading
import time
from collections import namedtuple
from pathlib import Path

import pytest

from bayesmuscle import _io, store
from bayesmuscle.cli import main
from bayesmuscle.errors import InputError
from tests.store.helpers import _scan

_Usage = namedtuple("_Usage", "total used free")


def test_a_symlink_is_written_through(tmp_path):
    target = tmp_path / "real.csv"
    target.write_text("old\n")
    link = tmp_path / "link.csv"
    link.symlink_to(target)
    _io.atomic_write_text(link, "new\n")
    assert link.is_symlink() and target.read_text() == "new\n"
    dangling = tmp_path / "dangling.csv"
    dangling.symlink_to(tmp_path / "sub" / "made.csv")
    _io.atomic_write_text(dangling, "x\n")
    assert dangling.is_symlink() and (tmp_path / "sub" / "made.csv").read_text() == "x\n"


def test_a_named_pipe_is_written_into(tmp_path):
    fifo = tmp_path / "out.fifo"
    os.mkfifo(fifo)
    got: list[bytes] = []

    def reader():  # blocks in open() until the writer comes
        with open(fifo, "rb") as fh:
            got.append(fh.read())

    thread = threading.Thread(target=reader)
    thread.start()
    for _ in range(100):  # the reader may not have reached open() yet
        try:
            _io.atomic_write_text(fifo, "a,b\n1,2\n")
            break
        except InputError:
            time.sleep(0.05)
    thread.join(10)
    assert got == [b"a,b\n1,2\n"] and fifo.is_fifo()
    with pytest.raises(InputError, match="nothing reads"):
        _io.atomic_write_text(fifo, "again\n")  # the reader is gone: refused, no hang


@pytest.mark.parametrize(
    ("name", "match"),
    [
        ("/dev/null", "device"),
        ("{tmp}", "directory"),
        ("{tmp}/out/", "folder, not a file"),
        ("{tmp}/a_file/x.csv", "under a file"),
    ],
)
def test_devices_folders_and_paths_under_files_are_refused(tmp_path, name, match):
    (tmp_path / "a_file").write_text("x")
    with pytest.raises(InputError, match=match):
        _io.atomic_write_text(name.format(tmp=tmp_path), "x\n")
    assert (tmp_path / "a_file").read_text() == "x"


def _write(path, expected_bytes=None, error=None):
    with _io.atomic_path(path, expected_bytes=expected_bytes) as tmp:
        tmp.write_text("half")
        if error is not None:
            raise error


def test_a_full_disk_is_found_before_a_large_write(tmp_path, monkeypatch):
    monkeypatch.setattr(_io.shutil, "disk_usage", lambda _: _Usage(10**9, 10**9, 1000))
    with pytest.raises(InputError, match="not enough free disk space"):
        _write(tmp_path / "big.nc", expected_bytes=10**6, error=AssertionError("started"))
    assert list(tmp_path.iterdir()) == []


def test_a_full_disk_during_a_write_leaves_the_target(tmp_path):
    target = tmp_path / "t.csv"
    target.write_text("kept\n")
    with pytest.raises(InputError, match="disk is full"):
        _write(target, error=OSError(errno.ENOSPC, "No space left on device"))
    assert target.read_text() == "kept\n" and sorted(tmp_path.iterdir()) == [target]


def _dump(db) -> list[str]:
    with sqlite3.connect(db) as conn:
        return list(conn.iterdump())


@pytest.mark.parametrize("how", ["free space", "write"])
def test_db_add_on_a_full_disk_exits_2_and_keeps_the_store(tmp_path, monkeypatch, capsys, how):
    import bayesmuscle.inference.state as state_module
    from tests.store.helpers import fake_analyze

    db = tmp_path / "s.db"
    store.init_store(db)
    rel, ten = _scan(tmp_path / "scan", 3.0, 5)
    before = _dump(db)
    monkeypatch.setattr(state_module, "analyze_state", fake_analyze)
    if how == "free space":
        monkeypatch.setattr(_io.shutil, "disk_usage", lambda _: _Usage(10**9, 10**9, 1000))
    else:
        from bayesmuscle.inference import sampling

        def full(*args, **kwargs):
            raise OSError(errno.ENOSPC, "No space left on device")

        # the writer every stored analysis goes through
        monkeypatch.setattr(sampling, "_write_groups", full)
    args = [
        "db",
        "add",
        "--db",
        str(db),
        "--subject",
        "S",
        "--muscle",
        "m",
        "--session",
        "2024-05-01",
        "--relaxed",
        *rel,
        "--tensed",
        *ten,
    ]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert ("not enough free disk space" if how == "free space" else "disk is full") in err
    assert "Traceback" not in err
    assert _dump(db) == before
    folder = store.posteriors_dir(db)
    assert not folder.exists() or list(folder.iterdir()) == []


def test_db_export_through_a_symlink_and_not_over_a_device(tmp_path, capsys):
    db = tmp_path / "s.db"
    store.init_store(db)
    real = tmp_path / "real.csv"
    real.write_text("")
    link = tmp_path / "link.csv"
    link.symlink_to(real)
    assert main(["db", "export", "--db", str(db), str(link)]) == 0
    assert link.is_symlink() and real.read_text().startswith("subject,")
    assert main(["db", "export", "--db", str(db), "/dev/null"]) == 2
    assert Path("/dev/null").is_char_device()
