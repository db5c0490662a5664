"""The store's schema: tables, the first schema as released, and the migrations.

Why a module of its own: the schema is the store's file format. The first
schema (:data:`_SCHEMA_V1`) is kept exactly as first released and every later
change is a migration step (:data:`_MIGRATIONS`), so a new store goes through the
same steps as an old one and a store made by any release can be read.

Tables (schema version 4, :data:`SCHEMA_VERSION`)
    ``subjects`` (name), ``muscles`` (subject, name, side ``L``/``R`` or none),
    ``sessions`` (subject, ISO 8601 timestamp, notes) -- a session is one visit of a
    subject, in which several muscles may be measured --, ``measurements`` (one tap
    file: session, muscle, state ``relaxed``/``tensed``/``probe``, SHA-256 of its
    bytes, original path, the bytes themselves, tap duration [s]), ``analyses``
    (session, muscle, model, seed, package version, creation time (UTC), the JSON of
    :meth:`~bayesmuscle.inference.state.StateResult.to_dict`, converged flag, path
    of the netCDF posterior, SHA-256 of the tap set), ``analysis_taps`` (which
    taps each analysis used) and ``device_analyses`` (the reference/loaded pairs of
    a device export, :func:`store_export`: subject, muscle, session, SHA-256 and
    path of the export file, the two conditions' Object, Location, State and
    Pattern and tap counts, model, seed, package version, creation time, the JSON
    of the pair's ``StateResult.to_dict()``, converged flag, the device-style
    ``Pi_T`` and the path of the netCDF posterior; from v4 also the measurement ID
    and operator of the reference condition and ``device_summaries``, the JSON of
    the pair's loaded-minus-reference F and S) and ``device_conditions`` (every
    condition of a device export, paired or not: subject, muscle, session, export
    SHA-256 and path, Object, Location, State, Pattern, measurement ID, operator,
    tap and multiscan counts, package version, creation time, and the JSON of its
    device quantities F, S, D, R, C -- mean, sd, CV, Student-t posterior, the
    multiscans' means -- and of its decrement/frequency posterior summaries). The
    file is marked with
    ``PRAGMA application_id =`` :data:`APPLICATION_ID` and versioned with ``PRAGMA
    user_version``; opening an older store migrates it step by step (``v1 -> v2``:
    tap durations, tap-set hashes of the analyses, indexes; ``v2 -> v3``: the
    ``device_analyses`` table; ``v3 -> v4``: ``device_conditions`` and the new
    columns of ``device_analyses``) in one transaction, after saving a copy
    ``PATH.v<N>.bak`` of the store as it was.
"""

from __future__ import annotations

import hashlib
import sqlite3
from collections.abc import Callable, Sequence

from ..recording import DEFAULT_TAP_DURATION_S
from ..vocabulary import STORED_STATES

__all__ = ["APPLICATION_ID", "SCHEMA_VERSION", "SOURCES", "STATES"]

#: Schema version written by this code (``PRAGMA user_version``).
SCHEMA_VERSION = 4
#: ``PRAGMA application_id`` of a bayesmuscle store (ASCII "BMST").
APPLICATION_ID = 0x424D5354
#: Measurement states (the states a stored tap may have).
STATES = STORED_STATES
#: Where an analysis comes from: tap files (table ``analyses``, :func:`add_session`)
#: or a device export (table ``device_analyses``, :func:`store_export`).
SOURCES = ("taps", "device export")


#: The first schema (version 1), exactly as first released; never edit it, add a
#: migration instead.
_SCHEMA_V1 = (
    """CREATE TABLE subjects (
        id INTEGER PRIMARY KEY,
        name TEXT NOT NULL UNIQUE CHECK (length(name) > 0),
        created TEXT NOT NULL
    )""",
    """CREATE TABLE muscles (
        id INTEGER PRIMARY KEY,
        subject_id INTEGER NOT NULL REFERENCES subjects (id),
        name TEXT NOT NULL CHECK (length(name) > 0),
        side TEXT NOT NULL DEFAULT '' CHECK (side IN ('', 'L', 'R')),
        UNIQUE (subject_id, name, side)
    )""",
    """CREATE TABLE sessions (
        id INTEGER PRIMARY KEY,
        subject_id INTEGER NOT NULL REFERENCES subjects (id),
        timestamp TEXT NOT NULL,
        notes TEXT NOT NULL DEFAULT '',
        UNIQUE (subject_id, timestamp)
    )""",
    """CREATE TABLE measurements (
        id INTEGER PRIMARY KEY,
        session_id INTEGER NOT NULL REFERENCES sessions (id),
        muscle_id INTEGER NOT NULL REFERENCES muscles (id),
        state TEXT NOT NULL CHECK (state IN ('relaxed', 'tensed', 'probe')),
        sha256 TEXT NOT NULL UNIQUE CHECK (length(sha256) = 64),
        original_path TEXT NOT NULL,
        content BLOB NOT NULL,
        added TEXT NOT NULL
    )""",
    """CREATE TABLE analyses (
        id INTEGER PRIMARY KEY,
        session_id INTEGER NOT NULL REFERENCES sessions (id),
        muscle_id INTEGER NOT NULL REFERENCES muscles (id),
        model TEXT NOT NULL,
        seed INTEGER,
        package_version TEXT NOT NULL,
        created TEXT NOT NULL,
        summaries TEXT NOT NULL,
        converged INTEGER NOT NULL CHECK (converged IN (0, 1)),
        posterior_path TEXT NOT NULL UNIQUE
    )""",
    """CREATE TABLE analysis_taps (
        analysis_id INTEGER NOT NULL REFERENCES analyses (id),
        measurement_id INTEGER NOT NULL REFERENCES measurements (id),
        PRIMARY KEY (analysis_id, measurement_id)
    ) WITHOUT ROWID""",
)


def _tap_set_hash(taps: Sequence[tuple[str, str]]) -> str:
    """SHA-256 identifying a set of ``(state, sha256)`` taps (order does not matter)."""
    text = "\n".join(sorted(f"{state}:{sha}" for state, sha in taps))
    return hashlib.sha256(text.encode()).hexdigest()


def _migrate_1_to_2(conn: sqlite3.Connection) -> None:
    """v1 -> v2: tap durations, tap-set hashes of the analyses, lookup indexes.

    v1 read every tap with the default tap duration, so existing taps get it; the
    tap-set hash of each existing analysis is computed from ``analysis_taps``.
    """
    conn.execute(
        "ALTER TABLE measurements ADD COLUMN tap_duration_s REAL NOT NULL "
        f"DEFAULT {DEFAULT_TAP_DURATION_S!r} CHECK (tap_duration_s > 0)"
    )
    conn.execute("ALTER TABLE analyses ADD COLUMN tap_set_sha256 TEXT")
    ids = [r[0] for r in conn.execute("SELECT id FROM analyses")]
    for analysis_id in ids:
        taps = conn.execute(
            "SELECT m.state, m.sha256 FROM analysis_taps t "
            "JOIN measurements m ON m.id = t.measurement_id WHERE t.analysis_id = ?",
            (analysis_id,),
        ).fetchall()
        conn.execute(
            "UPDATE analyses SET tap_set_sha256 = ? WHERE id = ?",
            (_tap_set_hash(taps), analysis_id),
        )
    conn.execute("CREATE INDEX measurements_by_session ON measurements (session_id, muscle_id)")
    conn.execute("CREATE INDEX analyses_by_session ON analyses (session_id, muscle_id, model)")


def _migrate_2_to_3(conn: sqlite3.Connection) -> None:
    """v2 -> v3: ``device_analyses``, the reference/loaded pairs of device exports.

    A new table only: existing rows are not touched. Its identity is a unique index
    (a seed of ``NULL``, an unseeded run, counts as one value).
    """
    conn.execute(
        """CREATE TABLE device_analyses (
        id INTEGER PRIMARY KEY,
        subject_id INTEGER NOT NULL REFERENCES subjects (id),
        muscle_id INTEGER NOT NULL REFERENCES muscles (id),
        session_id INTEGER NOT NULL REFERENCES sessions (id),
        export_sha256 TEXT NOT NULL CHECK (length(export_sha256) = 64),
        export_path TEXT NOT NULL,
        object TEXT NOT NULL DEFAULT '',
        location TEXT NOT NULL DEFAULT '',
        reference_state TEXT NOT NULL DEFAULT '',
        reference_pattern TEXT NOT NULL DEFAULT '',
        loaded_state TEXT NOT NULL DEFAULT '',
        loaded_pattern TEXT NOT NULL DEFAULT '',
        n_taps_reference INTEGER NOT NULL CHECK (n_taps_reference > 0),
        n_taps_loaded INTEGER NOT NULL CHECK (n_taps_loaded > 0),
        model TEXT NOT NULL,
        seed INTEGER CHECK (seed IS NULL OR seed >= 0),
        package_version TEXT NOT NULL,
        created TEXT NOT NULL,
        summaries TEXT NOT NULL,
        converged INTEGER NOT NULL CHECK (converged IN (0, 1)),
        pi_t_device REAL,
        posterior_path TEXT NOT NULL UNIQUE,
        CHECK (reference_state != loaded_state OR reference_pattern != loaded_pattern)
    )"""
    )
    conn.execute(
        "CREATE UNIQUE INDEX device_analyses_identity ON device_analyses (export_sha256, "
        "muscle_id, session_id, object, location, reference_state, reference_pattern, "
        "loaded_state, loaded_pattern, model, ifnull(seed, -1))"
    )
    conn.execute(
        "CREATE INDEX device_analyses_by_session ON device_analyses (session_id, muscle_id, model)"
    )


def _migrate_3_to_4(conn: sqlite3.Connection) -> None:
    """v3 -> v4: ``device_conditions`` (every condition of an export), pair columns.

    Existing pairs get an empty measurement ID and operator (the conditions of v3
    were keyed without them) and no ``device_summaries``; their identity index is
    rebuilt with the two new columns.
    """
    conn.execute(
        """CREATE TABLE device_conditions (
        id INTEGER PRIMARY KEY,
        subject_id INTEGER NOT NULL REFERENCES subjects (id),
        muscle_id INTEGER NOT NULL REFERENCES muscles (id),
        session_id INTEGER NOT NULL REFERENCES sessions (id),
        export_sha256 TEXT NOT NULL CHECK (length(export_sha256) = 64),
        export_path TEXT NOT NULL,
        object TEXT NOT NULL DEFAULT '',
        location TEXT NOT NULL DEFAULT '',
        state TEXT NOT NULL DEFAULT '',
        pattern TEXT NOT NULL DEFAULT '',
        measurement_id TEXT NOT NULL DEFAULT '',
        operator TEXT NOT NULL DEFAULT '',
        n_taps INTEGER NOT NULL CHECK (n_taps > 0),
        n_multiscans INTEGER NOT NULL CHECK (n_multiscans > 0),
        package_version TEXT NOT NULL,
        created TEXT NOT NULL,
        summaries TEXT NOT NULL
    )"""
    )
    conn.execute(
        "CREATE UNIQUE INDEX device_conditions_identity ON device_conditions (export_sha256, "
        "muscle_id, session_id, object, location, state, pattern, measurement_id, operator)"
    )
    conn.execute(
        "CREATE INDEX device_conditions_by_session ON device_conditions (session_id, muscle_id)"
    )
    for column in ("measurement_id", "operator"):
        conn.execute(f"ALTER TABLE device_analyses ADD COLUMN {column} TEXT NOT NULL DEFAULT ''")
    conn.execute("ALTER TABLE device_analyses ADD COLUMN device_summaries TEXT")
    conn.execute("DROP INDEX device_analyses_identity")
    conn.execute(
        "CREATE UNIQUE INDEX device_analyses_identity ON device_analyses (export_sha256, "
        "muscle_id, session_id, object, location, reference_state, reference_pattern, "
        "loaded_state, loaded_pattern, measurement_id, operator, model, ifnull(seed, -1))"
    )


#: ``_MIGRATIONS[v]`` turns a version-``v`` store into a version-``v + 1`` one.
_MIGRATIONS: dict[int, Callable[[sqlite3.Connection], None]] = {
    1: _migrate_1_to_2,
    2: _migrate_2_to_3,
    3: _migrate_3_to_4,
}


def _apply_migrations(conn: sqlite3.Connection, version: int) -> None:
    """Run the steps from ``version`` to :data:`SCHEMA_VERSION` (inside a transaction)."""
    while version < SCHEMA_VERSION:
        _MIGRATIONS[version](conn)
        version += 1
        conn.execute(f"PRAGMA user_version = {version}")
