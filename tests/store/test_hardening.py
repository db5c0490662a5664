"""Hardening of the store: pipes read once, renamed stores, notes, identity, stale files."""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import subprocess
import sys
import threading
import time
import unicodedata
from pathlib import Path

import pytest

from bayesmuscle import store
from bayesmuscle.cli import main
from bayesmuscle.errors import InputError
from tests.store.helpers import _scan, fake_analyze


@pytest.fixture(scope="module")
def scan(tmp_path_factory):
    """One simulated session: 3 relaxed and 3 tensed tap files."""
    return _scan(tmp_path_factory.mktemp("scan"), 3.0, 7)


@pytest.fixture
def db(tmp_path):
    path = tmp_path / "cohort.db"
    store.init_store(path)
    return path


def _add(db, relaxed=(), tensed=(), **kw):
    kw.setdefault("analyze", fake_analyze)
    kw.setdefault("subject", "S01")
    kw.setdefault("session", "2024-05-01T09:30")
    subject, session = kw.pop("subject"), kw.pop("session")
    return store.add_session(
        db, subject, "biceps", session, side="L", relaxed=list(relaxed), tensed=list(tensed), **kw
    )


def _rows(db, sql):
    with sqlite3.connect(db) as conn:
        return conn.execute(sql).fetchall()


# ------------------------------------------------------------------ pipes
def test_a_tap_from_a_pipe_is_stored_with_its_bytes(db, scan):
    data = Path(scan[0][0]).read_bytes()
    r, w = os.pipe()
    writer = threading.Thread(target=lambda: (os.write(w, data), os.close(w)))
    writer.start()
    try:
        res = _add(db, relaxed=[f"/dev/fd/{r}"])
    finally:
        writer.join()
        os.close(r)
    assert res.new_taps["relaxed"] == 1
    ((content, sha),) = _rows(db, "SELECT content, sha256 FROM measurements")
    assert content == data and sha == store.sessions.content_sha256(data)
    assert store.check_store(db).ok


def test_check_reports_empty_stored_taps(db, scan):
    _add(db, relaxed=scan[0][:1])
    with sqlite3.connect(db) as conn:  # what older versions stored from a pipe
        conn.execute("UPDATE measurements SET content = x''")
    res = store.check_store(db)
    assert not res.ok and res.empty_taps == (scan[0][0],)


# ------------------------------------------------------- a renamed store
def test_a_store_renamed_with_its_folder_keeps_its_posteriors(db, scan, tmp_path):
    res = _add(db, *scan)
    assert res.analysis_id is not None
    new = tmp_path / "renamed.db"
    shutil.move(db, new)
    shutil.move(store.posteriors_dir(db), store.posteriors_dir(new))
    check = store.check_store(new)
    assert check.ok and check.missing_posteriors == () and check.unreferenced_files == ()
    assert store.load_draws(new, res.analysis_id, "Pi_T").size > 0


# ------------------------------------------------------------------ notes
def test_a_note_that_is_part_of_another_is_kept(db, scan):
    _add(db, relaxed=scan[0][:1], notes="warm-up before the test")
    _add(db, relaxed=scan[0][1:2], notes="warm-up")
    _add(db, relaxed=scan[0][1:2], notes="warm-up")  # the same note again: once
    ((notes,),) = _rows(db, "SELECT notes FROM sessions")
    assert notes.split("\n") == ["warm-up before the test", "warm-up"]


# --------------------------------------------------------------- identity
def test_names_are_one_subject_in_nfc_and_nfd(db, scan):
    nfc, nfd = unicodedata.normalize("NFC", "José"), unicodedata.normalize("NFD", "José")
    assert nfc != nfd
    _add(db, relaxed=scan[0][:1], subject=nfc)
    _add(db, relaxed=scan[0][1:2], subject=nfd)
    assert _rows(db, "SELECT name FROM subjects") == [(nfc,)]


def test_aware_session_times_are_instants(db, scan):
    _add(db, relaxed=scan[0][:1], session="2024-05-01T09:30+02:00")
    _add(db, relaxed=scan[0][1:2], session="2024-05-01T07:30:00Z")
    assert _rows(db, "SELECT timestamp FROM sessions") == [("2024-05-01T07:30:00+00:00",)]
    with sqlite3.connect(db) as conn:  # a store written before: the offset as given
        conn.execute("UPDATE sessions SET timestamp = '2024-05-01T09:30:00+02:00'")
    _add(db, relaxed=scan[0][2:3], session="2024-05-01T08:30+01:00")
    assert _rows(db, "SELECT count(*) FROM sessions") == [(1,)]
    assert _rows(db, "SELECT count(*) FROM measurements") == [(3,)]


def test_sides_have_one_spelling(db, scan, capsys):
    assert store.normalize_side("right") == "R" and store.normalize_side(" l ") == "L"
    with pytest.raises(InputError, match="not a side"):
        store.normalize_side("middle")
    args = [
        "db",
        "add",
        "--db",
        str(db),
        "--subject",
        "S02",
        "--muscle",
        "biceps",
        "--session",
        "2024-05-02",
        "--relaxed",
        scan[0][0],
    ]
    assert main([*args, "--side", "right", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["side"] == "R"
    with pytest.raises(SystemExit) as exit_:
        main([*args, "--side", "middle"])
    assert exit_.value.code == 2


def test_seeds_beyond_64_bits_are_refused(db, scan):
    with pytest.raises(InputError, match="below 2\\^63"):
        _add(db, *scan, seed=2**63)
    assert _rows(db, "SELECT count(*) FROM measurements") == [(0,)]


# ------------------------------------------------------------ stale files
def test_check_repair_removes_pending_files_of_dead_adds_only(db, scan):
    folder = store.posteriors_dir(db)
    folder.mkdir(exist_ok=True)
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    )
    host = os.uname().nodename
    stale = folder / f".pending-{'a' * 32}-{dead.stdout.strip()}-{host}.nc"
    running = folder / f".pending-{'b' * 32}-{os.getpid()}-{host}.nc"
    old = folder / f".pending-{'c' * 32}.nc"  # an older version's name: by its age
    young = folder / f".pending-{'d' * 32}.nc"
    for f in (stale, running, old, young):
        f.write_bytes(b"x")
    past = time.time() - store.STALE_PENDING_S - 60
    os.utime(old, (past, past))
    res = store.check_store(db)
    assert not res.ok
    assert {Path(p).name for p in res.stale_pending} == {stale.name, old.name}
    assert res.unreferenced_files == ()  # pending files are not called unreferenced
    assert main(["db", "check", "--db", str(db), "--repair"]) == 0
    assert sorted(p.name for p in folder.iterdir()) == sorted([running.name, young.name])


def test_add_refuses_a_single_path_where_a_list_is_expected(db, scan):
    with pytest.raises(InputError, match="single path"):
        store.add_session(db, "S01", "biceps", "2024-05-01", relaxed=scan[0][0])
    assert _rows(db, "SELECT count(*) FROM measurements") == [(0,)]
