"""Every condition of a device export in the store: the device's own quantities.

Why a module of its own: most users have only exports, and the quantities they
track are the device's own (F, S, D, R, C). A *condition* (one subject, site,
State, Pattern, date, measurement and operator; :data:`bayesmuscle.export.
CONDITION_KEYS`) is stored whether or not it has a reference/loaded partner, one
row of ``device_conditions`` each, with no posterior file: its values are closed
form (:class:`~bayesmuscle.reliability.session.SessionValue`: mean, sd, CV and the
Student-t posterior of the true mean; and the multiscans' means for reliability
``--by multiscan``).

Muscle and session
    The muscle is the condition's site, :func:`condition_muscle_name` (Object,
    Location, Pattern, and the State unless it is empty or ``Relaxed``), with the
    side from the export's Left/Right; the session is the subject's visit on the
    condition's date (``2026-03-19T00:00:00``), so one export date is one session.
    A condition is identified by the export file's SHA-256, muscle, session and
    its key (a unique index): its values do not depend on a seed, so storing the
    same export again adds nothing.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any, NamedTuple

from .._json import jsonable
from .._version import __version__
from ..errors import InputError
from ..inference.sampling import Summary
from ..reliability.session import SessionValue
from .connection import _now
from .names import _condition_label, _get_or_create, _name, _one, _side, parse_session_time

__all__ = ["StoredCondition", "condition_muscle_name"]


def condition_muscle_name(object_: str, location: str, pattern: str, state: str) -> str:
    """The store's muscle name of one export condition (its site).

    Parameters
    ----------
    object_, location, pattern, state : str
        The condition's Object, Location, Pattern and State (may be empty).

    Returns
    -------
    str
        The words of Object, Location and Pattern, then the State unless it is empty
        or ``Relaxed`` (the usual state: e.g. ``"Lumbar Fascia Central F. TLB Prone
        L2-3"``; ``"Biceps Central Contracted"``); ``"unnamed site"`` if all are
        empty. For a pair by State the relaxed condition's muscle is the pair's
        (:func:`~bayesmuscle.store.export_muscle_name` with equal Patterns).
    """
    words = [*str(object_).split(), *str(location).split(), *str(pattern).split()]
    if str(state).strip() and str(state).strip().lower() != "relaxed":
        words += str(state).split()
    return " ".join(words) or "unnamed site"


class StoredCondition(NamedTuple):
    """One condition of a device export, as stored.

    Attributes
    ----------
    subject, muscle : str
    side : str or None
    session : str
        Canonical ISO 8601 timestamp (the condition's date).
    condition : str
        ``"State / Pattern"``.
    measurement_id, operator : str
    n_taps : int
    status : str
        ``"added"`` or ``"already stored"``.
    condition_id : int
        Its id in ``device_conditions``.
    """

    subject: str
    muscle: str
    side: str | None
    session: str
    condition: str
    measurement_id: str
    operator: str
    n_taps: int
    status: str
    condition_id: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict."""
        return self._asdict()


class _Planned(NamedTuple):
    subject: str
    muscle: str
    side: str
    session: str
    object: str
    location: str
    state: str
    pattern: str
    measurement_id: str
    operator: str
    n_taps: int
    n_multiscans: int
    summaries: str


def _posterior_summaries(row: Mapping[str, Any]) -> dict[str, Any] | None:
    """The condition's decrement/frequency posterior summaries from its table row."""
    out: dict[str, Any] = {}
    for name in ("beta", "f_hz", "n", "Pi_d"):
        got = [row.get(f"{name}_{c}") for c in ("mean", "sd", "hdi95_low", "hdi95_high")]
        vals = [float(v) for v in got if isinstance(v, int | float) and math.isfinite(v)]
        if len(vals) == 4:
            out[name] = Summary(*vals).to_dict()
    if not out:
        return None
    out["converged"] = bool(row.get("converged"))
    return out


def _plan_conditions(analysis, source: str) -> list[_Planned]:
    """Every condition of an :class:`~bayesmuscle.export.ExportAnalysis`, checked."""
    from ..export import CONDITION_KEYS

    rows = {}
    cond = analysis.conditions
    for r in [] if len(cond) == 0 else cond.to_dict(orient="records"):
        rows[tuple(str(r[k]) for k in CONDITION_KEYS)] = r
    planned = []
    resolution = dict(analysis.source.get("resolution", {}))
    for key, values in analysis.device.items():
        k = dict(zip(CONDITION_KEYS, key, strict=True))
        what = f"{source}: {' '.join(v for v in key if v)}"
        if not k["date"]:
            raise InputError(
                what,
                "the condition has no measurement time",
                "export the Measurement time column (the session date)",
            )
        try:
            side = _side(k["side"])
        except InputError:
            raise InputError(
                what,
                f"side {k['side']!r} is not Left or Right",
                "give Left, Right (or nothing) as the Side",
            ) from None
        muscle = condition_muscle_name(k["object"], k["location"], k["pattern"], k["state"])
        first = next(iter(values.values()))
        summaries = {
            "quantities": {q: v.to_dict() for q, v in values.items()},
            "multiscans": {
                q: [list(m) for m in ms] for q, ms in analysis.multiscans.get(key, {}).items()
            },
            "resolution": {q: resolution.get(q) for q in values},
            "posterior": _posterior_summaries(rows.get(key, {})),
        }
        planned.append(
            _Planned(
                _name(k["subject"], "subject"),
                _name(muscle, "muscle"),
                side,
                parse_session_time(k["date"])[0],
                k["object"],
                k["location"],
                k["state"],
                k["pattern"],
                k["measurement_id"],
                k["operator"],
                first.n_taps,
                max(first.n_multiscans, 1),
                json.dumps(jsonable(summaries), allow_nan=False),
            )
        )
    return planned


_IDENTITY = (
    "SELECT d.id FROM device_conditions d JOIN muscles mu ON mu.id = d.muscle_id "
    "JOIN subjects su ON su.id = mu.subject_id JOIN sessions s ON s.id = d.session_id "
    "WHERE su.name = ? AND mu.name = ? AND mu.side = ? AND s.timestamp = ? "
    "AND d.export_sha256 = ? AND d.object = ? AND d.location = ? AND d.state = ? "
    "AND d.pattern = ? AND d.measurement_id = ? AND d.operator = ?"
)


def _existing(conn, sha: str, c: _Planned) -> int | None:
    return _one(
        conn,
        _IDENTITY,
        (
            c.subject,
            c.muscle,
            c.side,
            c.session,
            sha,
            c.object,
            c.location,
            c.state,
            c.pattern,
            c.measurement_id,
            c.operator,
        ),
    )


def _insert(conn, sha: str, source: str, c: _Planned) -> int:
    sid, mid, sesid = _get_or_create(conn, c.subject, c.muscle, c.side, c.session, None)
    cur = conn.execute(
        "INSERT INTO device_conditions (subject_id, muscle_id, session_id, export_sha256, "
        "export_path, object, location, state, pattern, measurement_id, operator, n_taps, "
        "n_multiscans, package_version, created, summaries) "
        "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        (
            sid,
            mid,
            sesid,
            sha,
            source,
            c.object,
            c.location,
            c.state,
            c.pattern,
            c.measurement_id,
            c.operator,
            c.n_taps,
            c.n_multiscans,
            __version__,
            _now(),
            c.summaries,
        ),
    )
    return int(cur.lastrowid)


def _store_conditions(conn, sha: str, source: str, planned) -> list[StoredCondition]:
    """Insert the new conditions (inside the caller's transaction)."""
    from .names import _side_label

    out = []
    for c in planned:
        existing = _existing(conn, sha, c)
        status = "already stored" if existing is not None else "added"
        cid = int(existing) if existing is not None else _insert(conn, sha, source, c)
        out.append(
            StoredCondition(
                c.subject,
                c.muscle,
                _side_label(c.side),
                c.session,
                _condition_label(c.state, c.pattern),
                c.measurement_id,
                c.operator,
                c.n_taps,
                status,
                cid,
            )
        )
    return out


def condition_values(summaries: str | Mapping[str, Any]) -> dict[str, SessionValue]:
    """The :class:`SessionValue` of each quantity of a stored condition's JSON."""
    s = json.loads(summaries) if isinstance(summaries, str) else summaries
    return {q: SessionValue.from_dict(q, d) for q, d in s.get("quantities", {}).items()}


def _latest_condition(conn, sesid: int, mid: int):
    """The latest condition row of a session and muscle (``None`` if none)."""
    return conn.execute(
        "SELECT id, state, pattern, measurement_id, operator, n_taps, summaries "
        "FROM device_conditions WHERE session_id = ? AND muscle_id = ? ORDER BY id DESC "
        "LIMIT 1",
        (sesid, mid),
    ).fetchone()
