"""Names, sides and session times of the store, and the rows they identify.

Why a module of its own: every entry point of the store checks the names it is
given the same way (:func:`_name`, :func:`_side`, :func:`parse_session_time`,
:func:`_check_model`, :func:`_check_seed`), finds stored subjects and muscles with a
"did you mean" hint (:func:`_subject_id`, :func:`_muscle_id`), and creates the rows
of a new subject, muscle or session (:func:`_get_or_create`).

Identity
    Names are stripped and normalised to Unicode NFC, so "José" typed with a
    combining accent (NFD) is the same subject as "José" typed precomposed. Sides
    have one spelling, ``L`` or ``R`` (``l``, ``left``, ``r``, ``right`` are read as
    those; :func:`normalize_side`). Session timestamps are parsed with
    :meth:`datetime.datetime.fromisoformat` and stored in its canonical
    ``isoformat()`` form, so ``2024-05-01T09:30`` and ``2024-05-01 09:30:00`` are the
    same session; a timestamp with a UTC offset is an instant, stored in UTC, so
    ``09:30+02:00`` and ``07:30Z`` are one session (stores written before kept the
    offset as given: :func:`_same_instant` finds those). Times sort in UTC
    (:func:`_time_key`).
"""

from __future__ import annotations

import difflib
import sqlite3
import unicodedata
from collections.abc import Sequence
from datetime import UTC, datetime
from typing import Any

from .._validate import check_model, check_seed
from ..errors import InputError
from ..recording import excerpt
from .connection import _now

__all__ = ["normalize_name", "normalize_side", "parse_session_time"]

_SIDES = {"l": "L", "left": "L", "r": "R", "right": "R"}


def _check_model(model: str | None, *, allow_none: bool = False) -> None:
    check_model(model, allow_none=allow_none)


def _check_seed(seed: Any) -> int | None:
    """A seed as a Python ``int`` in ``[0, 2^63)`` (``None`` stays ``None``: unseeded)."""
    return check_seed(seed, allow_none=True)


def normalize_name(value: Any, what: str = "name") -> str:
    """A subject's or muscle's name as stored: stripped, Unicode NFC, printable.

    Raises
    ------
    InputError
        For an empty or non-printable name, or one longer than 200 characters.
    """
    return _name(value, what)


def _name(value: Any, what: str) -> str:
    text = unicodedata.normalize("NFC", str(value).strip()) if value is not None else ""
    if not text or any(not (c.isprintable()) for c in text) or len(text) > 200:
        raise InputError(
            what,
            f"{value!r} is not a usable name",
            "give a non-empty printable name (at most 200 characters)",
        )
    return text


def normalize_side(value: str | None) -> str:
    """The one spelling of a side: ``'L'``, ``'R'`` or ``''`` (no side).

    ``l``/``left`` and ``r``/``right`` in any case are read as ``L`` and ``R``.

    Raises
    ------
    InputError
        For anything else.
    """
    return _side(value)


def _side(value: str | None) -> str:
    """``'L'``, ``'R'`` or ``''`` (no side) from a user's side."""
    if value is None or str(value).strip() == "":
        return ""
    side = _SIDES.get(str(value).strip().lower())
    if side is None:
        raise InputError("side", f"{value!r} is not a side", "give L or R (or leave it out)")
    return side


def parse_session_time(text: str | datetime) -> tuple[str, datetime]:
    """Parse a session timestamp (ISO 8601) into its canonical text and datetime.

    Parameters
    ----------
    text : str or datetime.datetime
        E.g. ``"2024-05-01"``, ``"2024-05-01T09:30"``, ``"2024-05-01 09:30:00+02:00"``.

    Returns
    -------
    (str, datetime.datetime)
        ``datetime.isoformat()`` of the parsed value (the form stored) and the value;
        a timestamp with a UTC offset is converted to UTC first (an instant).

    Raises
    ------
    InputError
        If it is not an ISO 8601 date or date-time.
    """
    if isinstance(text, datetime):
        dt = text
    else:
        s = str(text).strip()
        try:
            dt = datetime.fromisoformat(s)
        except ValueError:
            raise InputError(
                "session",
                f"{excerpt(s, 40)} is not an ISO 8601 timestamp",
                "give e.g. 2024-05-01T09:30 or 2024-05-01",
            ) from None
    if dt.tzinfo is not None and dt.utcoffset() is not None:
        dt = dt.astimezone(UTC)
    return dt.isoformat(), dt


def _same_instant(conn: sqlite3.Connection, subject: str, canonical: str) -> str:
    """The stored timestamp of ``subject`` at the instant of ``canonical``, else it.

    Stores written before times were kept in UTC hold aware times with their own
    offset; the same instant must still be the same session.
    """
    dt = datetime.fromisoformat(canonical)
    if dt.tzinfo is None:
        return canonical
    rows = conn.execute(
        "SELECT s.timestamp FROM sessions s JOIN subjects su ON su.id = s.subject_id "
        "WHERE su.name = ?",
        (subject,),
    )
    for (text,) in rows:
        other = datetime.fromisoformat(text)
        if other.tzinfo is not None and other == dt:
            return str(text)
    return canonical


def _time_key(canonical: str) -> datetime:
    """Sort key of a stored timestamp: aware times in UTC, naive ones taken as UTC."""
    dt = datetime.fromisoformat(canonical)
    return dt.astimezone(UTC).replace(tzinfo=None) if dt.tzinfo else dt


def _side_label(side: str) -> str | None:
    return side or None


def _subject_id(conn: sqlite3.Connection, subject: str) -> int:
    row = conn.execute("SELECT id FROM subjects WHERE name = ?", (subject,)).fetchone()
    if row is None:
        known = [r[0] for r in conn.execute("SELECT name FROM subjects ORDER BY name")]
        raise InputError(
            f"subject {subject!r}",
            "is not in the store" + _hint(subject, known),
            "check the name (or add a session for it)",
        )
    return int(row[0])


def _hint(name: str, known: Sequence[str]) -> str:
    close = difflib.get_close_matches(name, known, n=3, cutoff=0.5)
    if close:
        return f" (did you mean {', '.join(map(repr, close))}?)"
    if known:
        shown = ", ".join(map(repr, known[:8])) + (", ..." if len(known) > 8 else "")
        return f" (stored: {shown})"
    return " (the store is empty)"


def _muscle_id(conn: sqlite3.Connection, subject: str, muscle: str, side: str | None) -> tuple:
    """``(subject_id, muscle_id, side)``; ``side=None`` means "no side, or the only one"."""
    sid = _subject_id(conn, subject)
    rows = conn.execute(
        "SELECT id, side FROM muscles WHERE subject_id = ? AND name = ?", (sid, muscle)
    ).fetchall()
    where = f"muscle {muscle!r} of subject {subject!r}"
    if not rows:
        known = sorted(
            {r[0] for r in conn.execute("SELECT name FROM muscles WHERE subject_id = ?", (sid,))}
        )
        raise InputError(where, "is not in the store" + _hint(muscle, known), "check the name")
    by_side = {r[1]: int(r[0]) for r in rows}
    if side is None:
        if "" in by_side:
            return sid, by_side[""], ""
        if len(by_side) == 1:
            ((s, mid),) = by_side.items()
            return sid, mid, s
        raise InputError(
            where, f"is stored for sides {', '.join(sorted(by_side))}", "give --side L or --side R"
        )
    s = _side(side)
    if s not in by_side:
        stored = ", ".join(x or "none" for x in sorted(by_side))
        raise InputError(where, f"has no side {s or 'none'} (stored: {stored})", "check --side")
    return sid, by_side[s], s


def _one(conn: sqlite3.Connection, sql: str, args: tuple) -> Any:
    rows = conn.execute(sql, args).fetchall()
    return rows[0][0] if rows else None


def _get_or_create(conn, subject, muscle, side, session, notes) -> tuple[int, int, int]:
    now = _now()
    conn.execute("INSERT OR IGNORE INTO subjects (name, created) VALUES (?, ?)", (subject, now))
    sid = _one(conn, "SELECT id FROM subjects WHERE name = ?", (subject,))
    conn.execute(
        "INSERT OR IGNORE INTO muscles (subject_id, name, side) VALUES (?, ?, ?)",
        (sid, muscle, side),
    )
    mid = _one(
        conn,
        "SELECT id FROM muscles WHERE subject_id = ? AND name = ? AND side = ?",
        (sid, muscle, side),
    )
    row = conn.execute(
        "SELECT id, notes FROM sessions WHERE subject_id = ? AND timestamp = ?", (sid, session)
    ).fetchone()
    if row is None:
        cur = conn.execute(
            "INSERT INTO sessions (subject_id, timestamp, notes) VALUES (?, ?, ?)",
            (sid, session, notes or ""),
        )
        return sid, mid, int(cur.lastrowid)
    sesid, old = row
    if notes and not _has_note(old, notes):  # notes are kept: new ones are appended
        conn.execute(
            "UPDATE sessions SET notes = ? WHERE id = ?",
            (f"{old}\n{notes}" if old else notes, sesid),
        )
    return sid, mid, int(sesid)


def _has_note(old: str, notes: str) -> bool:
    """Whether ``notes`` already is one of the session's notes (whole lines, not a part)."""
    have, new = (old or "").split("\n"), notes.split("\n")
    return any(have[i : i + len(new)] == new for i in range(len(have) - len(new) + 1))


def _condition_label(state: str, pattern: str) -> str:
    """``"State / Pattern"`` of an export condition (the non-empty parts)."""
    return " / ".join(x for x in (state, pattern) if x) or "-"
