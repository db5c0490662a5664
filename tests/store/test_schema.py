"""The store's schema: a new store, the frozen v1 schema, migration, bad stores."""

from __future__ import annotations

import hashlib
import json
import sqlite3

import pytest

from bayesmuscle import store
from bayesmuscle._version import __version__
from bayesmuscle.errors import InputError
from bayesmuscle.inference.state import (
    save_state_result,
)
from tests.store.helpers import _add, _dump, fake_analyze


def test_init_writes_current_schema_in_wal_mode(db):
    with sqlite3.connect(db) as conn:
        assert conn.execute("PRAGMA user_version").fetchone()[0] == store.SCHEMA_VERSION == 4
        assert conn.execute("PRAGMA application_id").fetchone()[0] == store.APPLICATION_ID
        assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        names = {r[0] for r in conn.execute("SELECT name FROM sqlite_master")}
    assert {
        "subjects",
        "muscles",
        "sessions",
        "measurements",
        "analyses",
        "analysis_taps",
        "measurements_by_session",
        "analyses_by_session",
        "device_analyses",
    } <= names
    assert store.posteriors_dir(db).is_dir()
    again = store.init_store(db)
    assert not again.created and again.schema_version == 4
    assert not list(db.parent.glob("*.bak"))


#: The version-1 schema as released (a frozen copy: the store must keep migrating it).
V1_SCHEMA = """
CREATE TABLE subjects (id INTEGER PRIMARY KEY, name TEXT NOT NULL UNIQUE
  CHECK (length(name) > 0), created TEXT NOT NULL);
CREATE TABLE muscles (id INTEGER PRIMARY KEY, subject_id INTEGER NOT NULL REFERENCES
  subjects (id), name TEXT NOT NULL CHECK (length(name) > 0), side TEXT NOT NULL DEFAULT ''
  CHECK (side IN ('', 'L', 'R')), UNIQUE (subject_id, name, side));
CREATE TABLE sessions (id INTEGER PRIMARY KEY, subject_id INTEGER NOT NULL REFERENCES
  subjects (id), timestamp TEXT NOT NULL, notes TEXT NOT NULL DEFAULT '',
  UNIQUE (subject_id, timestamp));
CREATE TABLE measurements (id INTEGER PRIMARY KEY, session_id INTEGER NOT NULL REFERENCES
  sessions (id), muscle_id INTEGER NOT NULL REFERENCES muscles (id), state TEXT NOT NULL
  CHECK (state IN ('relaxed', 'tensed', 'probe')), sha256 TEXT NOT NULL UNIQUE
  CHECK (length(sha256) = 64), original_path TEXT NOT NULL, content BLOB NOT NULL,
  added TEXT NOT NULL);
CREATE TABLE analyses (id INTEGER PRIMARY KEY, session_id INTEGER NOT NULL REFERENCES
  sessions (id), muscle_id INTEGER NOT NULL REFERENCES muscles (id), model TEXT NOT NULL,
  seed INTEGER, package_version TEXT NOT NULL, created TEXT NOT NULL, summaries TEXT NOT
  NULL, converged INTEGER NOT NULL CHECK (converged IN (0, 1)), posterior_path TEXT NOT
  NULL UNIQUE);
CREATE TABLE analysis_taps (analysis_id INTEGER NOT NULL REFERENCES analyses (id),
  measurement_id INTEGER NOT NULL REFERENCES measurements (id),
  PRIMARY KEY (analysis_id, measurement_id)) WITHOUT ROWID;
"""


def _normalised(sql: str) -> str:
    return " ".join(sql.replace("(", " ( ").replace(")", " ) ").replace(",", " , ").split())


def test_frozen_v1_schema_is_the_modules(tmp_path):
    """The module's v1 statements create exactly the tables of the frozen copy."""
    frozen = sqlite3.connect(tmp_path / "a.sqlite")
    frozen.executescript(V1_SCHEMA)
    ours = sqlite3.connect(tmp_path / "b.sqlite")
    for statement in store._SCHEMA_V1:
        ours.execute(statement)
    sql = "SELECT name, sql FROM sqlite_master ORDER BY name"
    a = {n: _normalised(s) for n, s in frozen.execute(sql) if s}
    b = {n: _normalised(s) for n, s in ours.execute(sql) if s}
    assert a == b


def test_v1_store_migrates_with_backup(tmp_path, scans):
    path = tmp_path / "old.sqlite"
    rel, ten = scans[0]
    conn = sqlite3.connect(path)
    conn.executescript(V1_SCHEMA)
    conn.execute(f"PRAGMA application_id = {store.APPLICATION_ID}")
    conn.execute("PRAGMA user_version = 1")
    conn.execute("INSERT INTO subjects VALUES (1, 'S01', '2024-01-01T00:00:00+00:00')")
    conn.execute("INSERT INTO muscles VALUES (1, 1, 'gastrocnemius', 'L')")
    conn.execute("INSERT INTO sessions VALUES (1, 1, '2024-05-01T09:30:00', 'v1 notes')")
    taps = []
    for k, (state, f) in enumerate([("relaxed", f) for f in rel] + [("tensed", f) for f in ten]):
        with open(f, "rb") as fh:
            content = fh.read()
        sha = hashlib.sha256(content).hexdigest()
        taps.append((state, sha))
        conn.execute(
            "INSERT INTO measurements VALUES (?, 1, 1, ?, ?, ?, ?, 'then')",
            (k + 1, state, sha, f, content),
        )
    result = fake_analyze(
        [store.read_tap_file(f, "relaxed").recording for f in rel],
        [store.read_tap_file(f, "tensed").recording for f in ten],
        rng=0,
    )
    folder = store.posteriors_dir(path)
    save_state_result(result, folder / "analysis_000001.nc")
    conn.execute(
        "INSERT INTO analyses VALUES (1, 1, 1, 'joint', 0, ?, 'then', ?, 1, ?)",
        (__version__, json.dumps(result.to_dict()), f"{folder.name}/analysis_000001.nc"),
    )
    conn.executemany("INSERT INTO analysis_taps VALUES (1, ?)", [(k + 1,) for k in range(6)])
    conn.commit()
    conn.close()
    before = _dump(path)

    info = store.store_info(path)
    assert info.schema_version == 4 and info.counts["measurements"] == 6
    backup = tmp_path / "old.sqlite.v1.bak"
    assert _dump(backup) == before  # the copy is the v1 store as it was
    with sqlite3.connect(path) as c:
        assert c.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert {r[0] for r in c.execute("SELECT tap_duration_s FROM measurements")} == {0.015}
        (tap_set,) = c.execute("SELECT tap_set_sha256 FROM analyses").fetchone()
        names = {r[0] for r in c.execute("SELECT name FROM sqlite_master")}
    assert tap_set == store._tap_set_hash(taps)
    assert {"measurements_by_session", "analyses_by_session"} <= names
    # the migrated store works: history, and the v1 analysis is recognised as identical
    hist = store.history(path, "S01", "gastrocnemius")
    assert hist.rows[0].analysis_id == 1 and hist.rows[0].notes == "v1 notes"
    again = _add(path, scans[0])
    assert again.status == "already analysed" and again.analysis_id == 1
    assert sum(again.duplicate_taps.values()) == 6 and sum(again.new_taps.values()) == 0


def test_newer_schema_is_refused(db):
    with sqlite3.connect(db) as conn:
        conn.execute("PRAGMA user_version = 99")
    before = _dump(db)
    with pytest.raises(InputError, match=r"newer bayesmuscle.*schema v99"):
        store.store_info(db)
    with pytest.raises(InputError, match="newer"):
        store.init_store(db)
    assert _dump(db) == before


def test_files_that_are_not_stores_are_clear_errors(tmp_path):
    text = tmp_path / "notes.txt"
    text.write_text("hello\n")
    empty = tmp_path / "empty.sqlite"
    empty.touch()
    other = tmp_path / "other.sqlite"
    with sqlite3.connect(other) as conn:
        conn.execute("CREATE TABLE t (x)")
    cases = [
        (tmp_path / "missing.sqlite", "no such store"),
        (tmp_path, "is a directory"),
        (text, "not an SQLite database"),
        (empty, "empty file"),
        (other, "not a bayesmuscle store"),
    ]
    for path, message in cases:
        with pytest.raises(InputError, match=message):
            store.history(path, "S01", "gastrocnemius")
    assert not (tmp_path / "missing.sqlite").exists()  # never created by a read
    with pytest.raises(InputError, match="not overwritten"):
        store.init_store(text)
    assert text.read_text() == "hello\n"
    with pytest.raises(InputError, match="not a bayesmuscle store"):
        store.init_store(other)
    assert store.init_store(empty).created  # an empty file is a new database
