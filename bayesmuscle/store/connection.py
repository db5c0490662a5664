"""Opening a store: connections, transactions, identity checks, migration, folders.

Why a module of its own: every function of the store opens the database the same
way (:func:`_open`: the file checked, identified as a bayesmuscle store of a known
schema, migrated if older, SQLite errors turned into located messages) and writes
in the same short ``BEGIN IMMEDIATE`` transactions (:func:`_transaction`);
posteriors are written beside the database under a temporary name and renamed
into place inside the transaction (:func:`_write_pending`, :func:`_place_posterior`).

Layout
    ``cohort.sqlite`` and ``cohort_posteriors/analysis_000001.nc, ...`` (the folder is
    ``<database stem>_posteriors``; the database stores paths relative to its own
    folder, so the two move together).

Concurrency
    The database runs in WAL mode (readers never block the writer) with foreign
    keys on and a busy timeout of :data:`BUSY_TIMEOUT_S`. WAL needs a local file
    system (not a network share).

``SCHEMA_VERSION`` is read from :mod:`~bayesmuscle.store.schema` when a store is
opened (not imported by value), so there is one place that says which schema this
code writes.
"""

from __future__ import annotations

import contextlib
import os
import sqlite3
import uuid
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

from .._version import __version__
from ..errors import InputError
from . import schema as _schema
from .schema import _SCHEMA_V1, APPLICATION_ID, _apply_migrations

if TYPE_CHECKING:
    from ..inference.state import StateResult


def save_state_result(result: StateResult, path: str | os.PathLike[str]) -> Path:
    """:func:`bayesmuscle.inference.state.save_state_result`, imported when first used.

    Opening or creating a store must not import the analyses (``db init`` starts at
    once).
    """
    from ..inference.state import save_state_result as save

    return save(result, path)


__all__ = ["BUSY_TIMEOUT_S", "StoreInfo", "init_store", "posteriors_dir", "store_info"]

#: How long a connection waits for another process's write lock [s].
BUSY_TIMEOUT_S = 60.0
_SQLITE_HEADER = b"SQLite format 3\x00"
_NOT_A_STORE_FIX = "give the path of a store made by 'bayesmuscle db init PATH'"


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def posteriors_dir(db: str | os.PathLike[str]) -> Path:
    """The folder of a store's netCDF posteriors: ``<db stem>_posteriors`` beside it.

    Parameters
    ----------
    db : str or path-like
        The database file.

    Returns
    -------
    pathlib.Path
    """
    p = Path(db)
    return p.parent / f"{p.stem}_posteriors"


def posterior_file(db: str | os.PathLike[str], stored: str) -> Path:
    """The file of a stored posterior path, in the store's *current* posteriors folder.

    Rows hold ``<stem>_posteriors/<file>``; only ``<file>`` is used, so a store
    renamed together with its folder (``a.db`` and ``a_posteriors`` to ``b.db`` and
    ``b_posteriors``) keeps every posterior.
    """
    return posteriors_dir(db) / Path(str(stored).replace("\\", "/")).name


#: Prefix of a posterior being written by an add (renamed into place at commit).
PENDING_PREFIX = ".pending-"
#: A pending file older than this [s] is stale whatever wrote it: no add runs that long.
STALE_PENDING_S = 24 * 3600.0


def _pending_name() -> str:
    """``.pending-<uuid>-<pid>-<host>.nc``: who writes it, to tell a dead add's file."""
    import socket

    return f"{PENDING_PREFIX}{uuid.uuid4().hex}-{os.getpid()}-{socket.gethostname()}.nc"


def pending_is_stale(file: Path, now_s: float | None = None) -> bool:
    """Whether a ``.pending-*`` file was left by an add that no longer runs.

    Stale when its writer ran on this host and its process is gone, or when it is
    older than :data:`STALE_PENDING_S` (files of older versions carry no writer).
    """
    import socket
    import time

    now_s = time.time() if now_s is None else now_s
    try:
        age_s = now_s - file.stat().st_mtime
    except FileNotFoundError:
        return False
    if age_s > STALE_PENDING_S:
        return True
    parts = file.name[len(PENDING_PREFIX) : -len(".nc")].split("-", 2)
    if len(parts) != 3 or not parts[1].isdigit() or parts[2] != socket.gethostname():
        return False
    try:
        os.kill(int(parts[1]), 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # alive, another user's
        return False
    return False


@contextlib.contextmanager
def _connect(path: Path, *, create: bool = False) -> Iterator[sqlite3.Connection]:
    """A connection in autocommit mode (transactions are explicit), foreign keys on."""
    uri = f"{path.resolve().as_uri()}?mode={'rwc' if create else 'rw'}"
    try:
        conn = sqlite3.connect(uri, uri=True, timeout=BUSY_TIMEOUT_S, isolation_level=None)
    except sqlite3.Error as exc:
        raise InputError(str(path), f"cannot be opened ({exc})", _NOT_A_STORE_FIX) from None
    try:
        conn.execute("PRAGMA foreign_keys = ON")
        conn.execute(f"PRAGMA busy_timeout = {int(BUSY_TIMEOUT_S * 1000)}")
        yield conn
    finally:
        conn.close()


@contextlib.contextmanager
def _transaction(conn: sqlite3.Connection) -> Iterator[sqlite3.Connection]:
    """``BEGIN IMMEDIATE`` ... ``COMMIT``; rolled back on any exception."""
    conn.execute("BEGIN IMMEDIATE")
    committed = False
    try:
        yield conn
        conn.execute("COMMIT")
        committed = True
    finally:
        if not committed and conn.in_transaction:
            conn.execute("ROLLBACK")


def _check_file(db: str | os.PathLike[str]) -> Path:
    path = Path(db)
    if not path.exists():
        raise InputError(str(path), "no such store", "create it with 'bayesmuscle db init PATH'")
    if path.is_dir():
        raise InputError(str(path), "is a directory, not a store", _NOT_A_STORE_FIX)
    try:
        with path.open("rb") as fh:
            head = fh.read(len(_SQLITE_HEADER))
    except OSError as exc:
        raise InputError(
            str(path), f"cannot be read ({exc.strerror})", "check permissions"
        ) from None
    if not head:
        raise InputError(str(path), "is an empty file, not a store", _NOT_A_STORE_FIX)
    if head != _SQLITE_HEADER:
        raise InputError(str(path), "is not an SQLite database", _NOT_A_STORE_FIX)
    return path


def _identity(path: Path, conn: sqlite3.Connection) -> tuple[int, int, int]:
    """``(application_id, user_version, number of tables)`` of an open database."""
    try:
        app = conn.execute("PRAGMA application_id").fetchone()[0]
        version = conn.execute("PRAGMA user_version").fetchone()[0]
        n_tables = conn.execute("SELECT count(*) FROM sqlite_master").fetchone()[0]
    except sqlite3.DatabaseError as exc:
        raise InputError(
            str(path), f"cannot be read as an SQLite database ({exc})", _NOT_A_STORE_FIX
        ) from None
    return int(app), int(version), int(n_tables)


def _check_identity(path: Path, app: int, version: int) -> None:
    if app != APPLICATION_ID:
        raise InputError(
            str(path), "is an SQLite database but not a bayesmuscle store", _NOT_A_STORE_FIX
        )
    if version > _schema.SCHEMA_VERSION:
        raise InputError(
            str(path),
            f"was written by a newer bayesmuscle (store schema v{version}; this is "
            f"bayesmuscle {__version__}, which knows schema v{_schema.SCHEMA_VERSION} at most)",
            "upgrade bayesmuscle (pip install -U bayesmuscle) to read it",
        )
    if version < 1:
        raise InputError(str(path), "has no schema version", _NOT_A_STORE_FIX)


def _backup(path: Path, version: int) -> Path:
    """Copy the committed store to ``PATH.v<version>.bak`` (a new name if taken)."""
    target = path.with_name(f"{path.name}.v{version}.bak")
    k = 2
    while target.exists():
        target = path.with_name(f"{path.name}.v{version}-{k}.bak")
        k += 1
    with _connect(path) as src, contextlib.closing(sqlite3.connect(target)) as dst:
        src.backup(dst)
    return target


def _migrate(path: Path, conn: sqlite3.Connection) -> None:
    """Bring the store to ``SCHEMA_VERSION`` in WAL mode: a backup, then all steps at once.

    The backup and the steps (one per version) run in one ``BEGIN IMMEDIATE``
    transaction, so concurrent openers migrate the store once.
    """
    conn.execute("PRAGMA journal_mode = WAL")
    with _transaction(conn):
        version = conn.execute("PRAGMA user_version").fetchone()[0]
        if version >= _schema.SCHEMA_VERSION:
            return  # another process migrated it meanwhile
        _backup(path, version)
        _apply_migrations(conn, version)


@contextlib.contextmanager
def _open(db: str | os.PathLike[str]) -> Iterator[sqlite3.Connection]:
    """Open an existing store (checked, migrated if older) and yield its connection.

    SQLite's operational errors (locked beyond the busy timeout, read-only file, disk
    full or damaged) become :class:`InputError`; constraint violations stay errors.
    """
    path = _check_file(db)
    try:
        with _connect(path) as conn:
            app, version, _ = _identity(path, conn)
            _check_identity(path, app, version)
            if version < _schema.SCHEMA_VERSION:
                _migrate(path, conn)
            yield conn
    except (sqlite3.IntegrityError, sqlite3.ProgrammingError, sqlite3.InterfaceError):
        raise
    except sqlite3.DatabaseError as exc:
        raise InputError(
            str(path),
            f"database error ({exc}); nothing was changed",
            "check that the file is writable, on a local disk, and not locked by another program",
        ) from exc


class StoreInfo(NamedTuple):
    """What a store holds.

    Attributes
    ----------
    path : pathlib.Path
        The database file.
    schema_version : int
    counts : dict of str to int
        Rows of ``subjects``, ``muscles``, ``sessions``, ``measurements``, ``analyses``,
        ``device_analyses``, ``device_conditions``.
    created : bool
        Whether :func:`init_store` created it (``False``: it existed).
    """

    path: Path
    schema_version: int
    counts: dict[str, int]
    created: bool = False

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict."""
        return {
            "db": str(self.path),
            "schema_version": self.schema_version,
            "counts": dict(self.counts),
            "created": self.created,
            "posteriors": str(posteriors_dir(self.path)),
        }


_TABLES = (
    "subjects",
    "muscles",
    "sessions",
    "measurements",
    "analyses",
    "device_analyses",
    "device_conditions",
)


def _info(path: Path, conn: sqlite3.Connection, created: bool) -> StoreInfo:
    counts = {t: conn.execute(f"SELECT count(*) FROM {t}").fetchone()[0] for t in _TABLES}
    version = conn.execute("PRAGMA user_version").fetchone()[0]
    return StoreInfo(path, int(version), counts, created)


def init_store(db: str | os.PathLike[str]) -> StoreInfo:
    """Create a store (or open and migrate an existing one).

    Writes the version-1 schema and migrates it to ``SCHEMA_VERSION`` (so every
    new store goes through the same migrations as old ones), in WAL mode, and
    creates the posteriors folder beside it.

    Parameters
    ----------
    db : str or path-like
        The database file; its folder is created if missing. An existing store is
        left as it is (migrated if older); an empty file or an empty SQLite
        database is initialised.

    Returns
    -------
    StoreInfo

    Raises
    ------
    InputError
        If the path is a folder, a non-SQLite file, another application's SQLite
        database, or a store of a newer schema (it is never overwritten).
    """
    path = Path(db)
    if path.is_dir():
        raise InputError(str(path), "is a directory", "give the path of the database file")
    if path.exists() and path.stat().st_size > 0:
        with path.open("rb") as fh:
            if fh.read(len(_SQLITE_HEADER)) != _SQLITE_HEADER:
                raise InputError(
                    str(path),
                    "exists and is not an SQLite database (not overwritten)",
                    "give a new path for the store",
                )
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(
            str(path.parent), f"cannot be created ({exc.strerror})", "give a writable folder"
        ) from None
    created = False
    with _connect(path, create=True) as conn:
        app, version, n_tables = _identity(path, conn)
        if not (app == 0 and version == 0 and n_tables == 0):
            _check_identity(path, app, version)
        else:
            conn.execute("PRAGMA journal_mode = WAL")
            with _transaction(conn):
                app, version, n_tables = _identity(path, conn)
                if app == 0 and version == 0 and n_tables == 0:  # nobody else did it meanwhile
                    for statement in _SCHEMA_V1:
                        conn.execute(statement)
                    conn.execute(f"PRAGMA application_id = {APPLICATION_ID}")
                    conn.execute("PRAGMA user_version = 1")
                    _apply_migrations(conn, 1)  # a new store is an old one, migrated
                    created = True
            app, version, _ = _identity(path, conn)
            _check_identity(path, app, version)
        if version < _schema.SCHEMA_VERSION:
            _migrate(path, conn)
        posteriors_dir(path).mkdir(exist_ok=True)
        return _info(path, conn, created)


def store_info(db: str | os.PathLike[str]) -> StoreInfo:
    """Schema version and row counts of an existing store (migrating it if older).

    Parameters
    ----------
    db : str or path-like

    Returns
    -------
    StoreInfo

    Raises
    ------
    InputError
        For a missing file, a file that is not a store, or a store of a newer schema.
    """
    with _open(db) as conn:
        return _info(Path(db), conn, False)


def _unlink(path: Path | None) -> None:
    if path is not None:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()


def _write_pending(folder: Path, result: StateResult) -> Path:
    """Save ``result`` as ``<folder>/.pending-<uuid>.nc`` (removed again if that fails)."""
    folder.mkdir(exist_ok=True)
    pending = folder / _pending_name()
    try:
        save_state_result(result, pending)
    except BaseException:
        _unlink(pending)
        raise
    return pending


def _place_posterior(
    conn, path: Path, folder: Path, table: str, stem: str, analysis_id: int, pending: Path
) -> Path:
    """Set the row's posterior path ``<folder>/<stem>_<id>.nc`` and rename ``pending`` to it.

    Inside the transaction, as its last write: the netCDF goes into place just before
    the commit.
    """
    rel = f"{folder.name}/{stem}_{analysis_id:06d}.nc"
    conn.execute(f"UPDATE {table} SET posterior_path = ? WHERE id = ?", (rel, analysis_id))
    final = posterior_file(path, rel)
    os.replace(pending, final)
    return final
