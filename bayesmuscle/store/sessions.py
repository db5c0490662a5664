"""Adding a session's taps of one muscle and the analysis of all its taps.

Why a module of its own: this is the store's write path for tap files
(:func:`add_session`, :func:`store_analysis`): tap files are read and hashed
(:func:`read_tap_file`), planned against what is stored, analysed outside any
transaction and inserted in one short transaction.

Identity and duplicates
    A tap is identified by the SHA-256 of its file's bytes: adding a file that is
    already stored for the same session, muscle and state is recognised and not
    duplicated; the same bytes given for another session, muscle or state are
    refused (a tap is measured once). Session timestamps are parsed with
    :meth:`datetime.datetime.fromisoformat` and stored in its canonical
    ``isoformat()`` form, so ``2024-05-01T09:30`` and ``2024-05-01 09:30:00`` are the
    same session. An analysis is identified by its session, muscle, model, seed,
    package version and tap set; an identical analysis is not run again.

What is analysed
    Each ``add`` analyses **every** relaxed and tensed tap stored for the session and
    muscle (those stored earlier and those given now) with
    :func:`~bayesmuscle.inference.state.analyze_state`; the state analysis needs at
    least :data:`MIN_TAPS_PER_STATE` taps of each state. With fewer (for example
    relaxed taps only), the taps are stored, no analysis is made, and the result
    says so (``status == "not analysed"`` and the ``reason``); adding the tensed taps
    later to the same session analyses them together. ``probe`` taps are stored
    and never analysed.

Atomicity and concurrency
    The analysis (seconds) runs **outside** any transaction, so several processes
    can analyse at once; its netCDF is written to a temporary name
    ``.pending-<uuid>.nc``. Then one short ``BEGIN IMMEDIATE`` transaction re-reads
    the session: if its tap set is still the one analysed, the rows are inserted,
    the netCDF is renamed into place, and the transaction commits; if another
    process changed the session meanwhile, the transaction is rolled back and the
    add starts again (at most :data:`MAX_ADD_ATTEMPTS` times); if another process
    made the identical analysis, ours is discarded. On any error the transaction is
    rolled back and the netCDF removed, so a failing analysis or a bad file leaves
    the store as it was. The database runs in WAL mode (readers never block the
    writer) with foreign keys on and a busy timeout of
    :data:`~bayesmuscle.store.connection.BUSY_TIMEOUT_S`. A crash between the rename
    and the commit can leave an unreferenced netCDF (never a row without its file);
    :func:`~bayesmuscle.store.queries.check_store` lists such files. WAL needs a
    local file system (not a network share).
"""

from __future__ import annotations

import json
import math
import os
import secrets
import uuid
from collections.abc import Callable, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any, NamedTuple

from .._json import jsonable
from .._version import __version__
from ..errors import InputError
from ..inference.sampling import SamplerConfig
from ..inference.state import StateResult, analyze_state
from ..recording import (
    DEFAULT_TAP_DURATION_S,
    Recording,
    content_sha256,
    parse_tap_csv,
    read_input_bytes,
    tap_inputs,
)
from .connection import (
    _check_file,
    _now,
    _open,
    _place_posterior,
    _transaction,
    _unlink,
    _write_pending,
    posterior_file,
    posteriors_dir,
)
from .names import (
    _check_model,
    _check_seed,
    _get_or_create,
    _has_note,
    _name,
    _one,
    _same_instant,
    _side,
    _side_label,
    parse_session_time,
)
from .schema import STATES, _tap_set_hash

__all__ = [
    "MAX_ADD_ATTEMPTS",
    "MIN_TAPS_PER_STATE",
    "AddResult",
    "TapFile",
    "add_session",
    "read_tap_file",
    "store_analysis",
]

#: How often :func:`add_session` starts again when another process changed the session.
MAX_ADD_ATTEMPTS = 5
#: Taps of each state the state analysis needs.
MIN_TAPS_PER_STATE = 2


class TapFile(NamedTuple):
    """A tap file read for storing.

    Attributes
    ----------
    state : str
        ``"relaxed"``, ``"tensed"`` or ``"probe"``.
    path : str
        The path as given (stored as the original path).
    sha256 : str
        SHA-256 of the file's bytes (hex).
    content : bytes
        The file's bytes (stored in the database).
    tap_duration_s : float
        Duration of the tap force [s] used to read it.
    recording : Recording
    """

    state: str
    path: str
    sha256: str
    content: bytes
    tap_duration_s: float
    recording: Recording


def read_tap_file(
    path: str | os.PathLike[str], state: str, *, tap_duration_s: float = DEFAULT_TAP_DURATION_S
) -> TapFile:
    """Read and check a tap CSV for the store (:func:`~bayesmuscle.recording.read_tap_csv`).

    Parameters
    ----------
    path : str or path-like
    state : {"relaxed", "tensed", "probe"}
        Probe taps are only checked for their format, not for a usable oscillation.
    tap_duration_s : float, default 0.015
        Duration of the tap force [s].

    Returns
    -------
    TapFile

    Raises
    ------
    InputError
        Every problem of :func:`~bayesmuscle.recording.read_tap_csv`, naming the file.
    """
    if state not in STATES:
        raise ValueError(f"state must be one of {', '.join(STATES)}, got {state!r}")
    if not (
        isinstance(tap_duration_s, int | float)
        and tap_duration_s > 0
        and math.isfinite(tap_duration_s)
    ):
        raise InputError(
            "tap duration",
            f"{tap_duration_s!r} is not a positive duration",
            "give the tap duration in seconds, e.g. 0.015",
        )
    # read once: the bytes parsed are the bytes hashed and stored (a pipe cannot be
    # read twice, and a file changing between two reads would store another tap)
    content = read_input_bytes(path, "a tap CSV")
    rec = parse_tap_csv(
        content, str(path), tap_duration_s=float(tap_duration_s), check=state != "probe"
    )
    return TapFile(state, str(path), content_sha256(content), content, float(tap_duration_s), rec)


def _read_bytes(path: str | os.PathLike[str], fix: str) -> bytes:
    """The bytes of a file read once (:func:`~bayesmuscle.recording.read_input_bytes`)."""
    content = read_input_bytes(path, "the file")
    if not content:
        raise InputError(str(path), "is empty (a pipe can be read only once)", fix)
    return content


def _recording_from_content(content: bytes, source: str, tap_duration_s: float) -> Recording:
    """A stored tap's recording (its stored bytes parsed as ``read_tap_csv`` would)."""
    try:
        return parse_tap_csv(content, source, tap_duration_s=tap_duration_s)
    except InputError as exc:
        raise InputError(f"stored tap {source}", exc.problem, exc.fix) from None


class AddResult(NamedTuple):
    """What :func:`add_session` stored.

    Attributes
    ----------
    subject, muscle : str
    side : str or None
        ``"L"``, ``"R"`` or ``None``.
    session : str
        Canonical ISO 8601 timestamp of the session.
    session_id : int
    new_taps, duplicate_taps, total_taps : dict of str to int
        Per state: taps stored now, taps given that were already stored, and all
        taps of the session and muscle.
    status : str
        ``"analysed"`` (a new analysis stored), ``"already analysed"`` (an identical
        analysis exists) or ``"not analysed"`` (see ``reason``).
    analysis_id : int or None
        The new or existing analysis.
    reason : str or None
        Why there is no analysis.
    summaries : dict or None
        The analysis' :meth:`~bayesmuscle.inference.state.StateResult.to_dict`.
    posterior_path : pathlib.Path or None
        Its netCDF file.
    """

    subject: str
    muscle: str
    side: str | None
    session: str
    session_id: int
    new_taps: dict[str, int]
    duplicate_taps: dict[str, int]
    total_taps: dict[str, int]
    status: str
    analysis_id: int | None
    reason: str | None
    summaries: dict[str, Any] | None
    posterior_path: Path | None

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of ``bayesmuscle db add --json``."""
        return {
            "subject": self.subject,
            "muscle": self.muscle,
            "side": self.side,
            "session": self.session,
            "session_id": self.session_id,
            "taps": {
                s: {
                    "new": self.new_taps[s],
                    "duplicate": self.duplicate_taps[s],
                    "total": self.total_taps[s],
                }
                for s in STATES
            },
            "status": self.status,
            "analysis_id": self.analysis_id,
            "reason": self.reason,
            "posterior": str(self.posterior_path) if self.posterior_path else None,
            "result": self.summaries,
        }


class _Stored(NamedTuple):
    measurement_id: int
    state: str
    sha256: str
    original_path: str
    tap_duration_s: float


class _Plan(NamedTuple):
    session_id: int | None
    notes: str | None
    stored: tuple[_Stored, ...]  # taps of this session and muscle already stored
    new: tuple[TapFile, ...]
    duplicates: tuple[TapFile, ...]
    tap_set: str  # hash of the relaxed and tensed taps, stored and new
    counts: dict[str, int]  # relaxed/tensed/probe, stored and new
    existing_analysis: int | None


def _plan(conn, subject, muscle, side, session, taps, model, seed) -> _Plan:
    sid = _one(conn, "SELECT id FROM subjects WHERE name = ?", (subject,))
    mid = sesid = notes = None
    if sid is not None:
        mid = _one(
            conn,
            "SELECT id FROM muscles WHERE subject_id = ? AND name = ? AND side = ?",
            (sid, muscle, side),
        )
        row = conn.execute(
            "SELECT id, notes FROM sessions WHERE subject_id = ? AND timestamp = ?", (sid, session)
        ).fetchone()
        if row is not None:
            sesid, notes = row
    stored: tuple[_Stored, ...] = ()
    if sesid is not None and mid is not None:
        stored = tuple(
            _Stored(*r)
            for r in conn.execute(
                "SELECT id, state, sha256, original_path, tap_duration_s FROM measurements "
                "WHERE session_id = ? AND muscle_id = ? ORDER BY id",
                (sesid, mid),
            )
        )
    here = {t.sha256: t.state for t in stored}
    new, dup = [], []
    for tap in taps:
        if tap.sha256 in here:
            if here[tap.sha256] != tap.state:
                raise InputError(
                    tap.path,
                    f"is already stored as a {here[tap.sha256]} tap of "
                    f"this session (same content)",
                    "give each tap file once, under its state",
                )
            dup.append(tap)
            continue
        row = conn.execute(
            "SELECT m.state, s.timestamp, su.name, mu.name, mu.side FROM measurements m "
            "JOIN sessions s ON s.id = m.session_id JOIN subjects su ON su.id = s.subject_id "
            "JOIN muscles mu ON mu.id = m.muscle_id WHERE m.sha256 = ?",
            (tap.sha256,),
        ).fetchone()
        if row is not None:
            where = f"{row[2]} {row[3]}{' ' + row[4] if row[4] else ''} session {row[1]}"
            raise InputError(
                tap.path,
                f"has the same content as a {row[0]} tap already stored "
                f"for {where} (SHA-256 {tap.sha256[:12]}...)",
                "a tap belongs to one measurement: give the right file",
            )
        new.append(tap)
    counts = dict.fromkeys(STATES, 0)
    for s in (*(t.state for t in stored), *(t.state for t in new)):
        counts[s] += 1
    analysed = [(t.state, t.sha256) for t in (*stored, *new) if t.state != "probe"]
    tap_set = _tap_set_hash(analysed)
    existing = None
    if sesid is not None and mid is not None:
        existing = _one(
            conn,
            "SELECT id FROM analyses WHERE session_id = ? AND muscle_id = ? AND model = ? "
            "AND seed = ? AND package_version = ? AND tap_set_sha256 = ? ORDER BY id DESC",
            (sesid, mid, model, seed, __version__, tap_set),
        )
    return _Plan(sesid, notes, stored, tuple(new), tuple(dup), tap_set, counts, existing)


def _stored_recordings(conn, stored: Sequence[_Stored], state: str) -> list[Recording]:
    out = []
    for t in stored:
        if t.state == state:
            content = _one(
                conn, "SELECT content FROM measurements WHERE id = ?", (t.measurement_id,)
            )
            out.append(_recording_from_content(content, t.original_path, t.tap_duration_s))
    return out


#: Signature of the analysis :func:`add_session` runs (that of ``analyze_state``).
Analyze = Callable[..., StateResult]


def add_session(
    db: str | os.PathLike[str],
    subject: str,
    muscle: str,
    session: str | datetime,
    *,
    side: str | None = None,
    relaxed: Sequence[str | os.PathLike[str] | TapFile] = (),
    tensed: Sequence[str | os.PathLike[str] | TapFile] = (),
    probe: Sequence[str | os.PathLike[str] | TapFile] = (),
    notes: str | None = None,
    model: str = "joint",
    seed: int | None = 0,
    tap_duration_s: float = DEFAULT_TAP_DURATION_S,
    config: SamplerConfig | None = None,
    analyze: Analyze = analyze_state,
) -> AddResult:
    """Store a session's taps of one muscle and the analysis of all its taps.

    One add is one transaction (module docstring): either everything is stored
    (subject, muscle and session if new, the new taps, the analysis and its netCDF)
    or nothing is.

    Parameters
    ----------
    db : str or path-like
        An existing store (:func:`init_store`).
    subject, muscle : str
        Names (created if new).
    session : str or datetime.datetime
        ISO 8601 timestamp of the session (:func:`parse_session_time`).
    side : {"L", "R"} or None
        Side of the muscle (``None``: the muscle has no side).
    relaxed, tensed, probe : sequence of path or TapFile
        Tap CSVs of each state. Files already stored for this session and muscle
        (same SHA-256) are recognised and not stored again.
    notes : str, optional
        Notes of the session (appended to existing notes).
    model : {"joint", "shared", "decrement"}, default "joint"
    seed : int or None, default 0
        Seed of the analysis (``None``: a random seed, recorded).
    tap_duration_s : float, default 0.015
        Duration of the tap force [s] for reading the new taps.
    config : SamplerConfig, optional
        emcee settings passed to the analysis.
    analyze : callable, default :func:`~bayesmuscle.inference.state.analyze_state`
        The analysis, called as ``analyze(relaxed, tensed, model=, config=, rng=seed)``
        with lists of :class:`~bayesmuscle.recording.Recording`.

    Returns
    -------
    AddResult

    Raises
    ------
    InputError
        For a missing or bad store, a bad name, side, timestamp, model or seed, a
        tap file that cannot be read (naming it), a tap stored elsewhere, and an
        analysis that rejects the taps. Nothing is stored then.
    """
    path = _check_file(db)
    subject, muscle = _name(subject, "subject"), _name(muscle, "muscle")
    side_ = _side(side)
    canonical, _ = parse_session_time(session)
    _check_model(model)
    seed = _check_seed(secrets.randbits(32) if seed is None else seed)
    if notes is not None:
        notes = str(notes).strip() or None
    taps: list[TapFile] = []
    seen: dict[str, TapFile] = {}
    for state, files in (("relaxed", relaxed), ("tensed", tensed), ("probe", probe)):
        files = tap_inputs(files, state, (TapFile,))
        if any(isinstance(f, Recording) for f in files):
            raise InputError(
                state, "holds Recordings; the store keeps tap files", "pass the tap CSV paths"
            )
        for f in files:
            tap = (
                f
                if isinstance(f, TapFile)
                else read_tap_file(f, state, tap_duration_s=tap_duration_s)
            )
            if tap.state != state:
                raise ValueError(f"{tap.path} was read as {tap.state}, given as {state}")
            if tap.sha256 in seen:
                if seen[tap.sha256].state != state:
                    raise InputError(
                        tap.path,
                        f"has the same content as {seen[tap.sha256].path}"
                        f", given as {seen[tap.sha256].state}",
                        "give each tap file once, under its state",
                    )
                continue
            seen[tap.sha256] = tap
            taps.append(tap)
    if not taps:
        raise InputError("taps", "no tap files given", "give --relaxed and/or --tensed files")

    with _open(path) as conn:
        canonical = _same_instant(conn, subject, canonical)
        for _attempt in range(MAX_ADD_ATTEMPTS):
            plan = _plan(conn, subject, muscle, side_, canonical, taps, model, seed)
            result = _add_attempt(
                conn,
                path,
                plan,
                taps,
                subject,
                muscle,
                side_,
                canonical,
                notes,
                model,
                seed,
                config,
                analyze,
            )
            if result is not None:
                return result
        raise InputError(
            str(path),
            f"the session kept changing while being added ({MAX_ADD_ATTEMPTS} attempts)",
            "add it again",
        )


def store_analysis(
    db: str | os.PathLike[str],
    subject: str,
    muscle: str,
    session: str | datetime,
    result: StateResult,
    *,
    side: str | None = None,
    relaxed: Sequence[str | os.PathLike[str] | TapFile] = (),
    tensed: Sequence[str | os.PathLike[str] | TapFile] = (),
    probe: Sequence[str | os.PathLike[str] | TapFile] = (),
    notes: str | None = None,
    model: str = "joint",
    seed: int | None = 0,
    tap_duration_s: float = DEFAULT_TAP_DURATION_S,
) -> AddResult:
    """Store a session's taps of one muscle with an analysis already made of them.

    :func:`add_session` with the analysis given instead of run (for example by a
    batch run, which analyses in worker processes and stores in the driver). The
    store analyses every relaxed and tensed tap of the session, so ``result`` is
    stored only if those are exactly the taps given (by path); an identical
    analysis already stored (same taps, model, seed and package version) is kept
    and ``result`` is not stored again.

    Parameters
    ----------
    db, subject, muscle, session, side, relaxed, tensed, probe, notes, tap_duration_s
        As in :func:`add_session`.
    result : StateResult
        The analysis of the relaxed and tensed taps given
        (:func:`~bayesmuscle.inference.state.analyze_state`).
    model : {"joint", "shared", "decrement"}, default "joint"
        The model ``result`` was made with.
    seed : int or None, default 0
        The seed ``result`` was made with.

    Returns
    -------
    AddResult

    Raises
    ------
    InputError
        As :func:`add_session`, and when the session already holds relaxed or
        tensed taps other than those given. Nothing is stored then.
    """
    if not isinstance(result, StateResult):
        raise TypeError(f"result must be a StateResult, got {type(result).__name__}")

    def _path(f: str | os.PathLike[str] | TapFile) -> str:
        return f.path if isinstance(f, TapFile) else str(f)

    given = {"relaxed": sorted(map(_path, relaxed)), "tensed": sorted(map(_path, tensed))}
    name = " ".join(x for x in (str(subject), str(muscle), str(side or ""), str(session)) if x)

    def given_result(
        relaxed_recs: Sequence[Recording], tensed_recs: Sequence[Recording], **_kwargs: Any
    ) -> StateResult:
        used = {
            "relaxed": sorted(r.source or "" for r in relaxed_recs),
            "tensed": sorted(r.source or "" for r in tensed_recs),
        }
        if used != given:
            raise InputError(
                f"store {db}",
                f"it already holds other taps of {name} than those given",
                "use another store, or give the same taps",
            )
        return result

    return add_session(
        db,
        subject,
        muscle,
        session,
        side=side,
        relaxed=relaxed,
        tensed=tensed,
        probe=probe,
        notes=notes,
        model=model,
        seed=seed,
        tap_duration_s=tap_duration_s,
        analyze=given_result,
    )


def _add_attempt(
    conn, path, plan, taps, subject, muscle, side, session, notes, model, seed, config, analyze
) -> AddResult | None:
    """One attempt of :func:`add_session`; ``None`` if the session changed meanwhile."""
    reason = None
    if plan.counts["relaxed"] < MIN_TAPS_PER_STATE or plan.counts["tensed"] < MIN_TAPS_PER_STATE:
        reason = (
            f"the state analysis (Pi_d, Pi_T) needs at least {MIN_TAPS_PER_STATE} relaxed "
            f"and {MIN_TAPS_PER_STATE} tensed taps; this session has "
            f"{plan.counts['relaxed']} relaxed and {plan.counts['tensed']} tensed. The "
            "taps are stored: add the missing ones to the same session to analyse it"
        )
    needs_analysis = reason is None and plan.existing_analysis is None
    names = (subject, muscle, side, session)
    new_notes = bool(notes) and not _has_note(plan.notes or "", notes)
    if not (plan.new or needs_analysis or new_notes):  # nothing to write
        status = "not analysed" if reason else "already analysed"
        return _result(
            conn, path, plan, plan.session_id, (), status, plan.existing_analysis, reason, names
        )
    folder = posteriors_dir(path)
    state_result = pending = final = None
    try:
        if needs_analysis:
            rel = _stored_recordings(conn, plan.stored, "relaxed")
            ten = _stored_recordings(conn, plan.stored, "tensed")
            rel += [t.recording for t in plan.new if t.state == "relaxed"]
            ten += [t.recording for t in plan.new if t.state == "tensed"]
            state_result = analyze(rel, ten, model=model, config=config, rng=seed)
            pending = _write_pending(folder, state_result)
        with _transaction(conn):
            now = _plan(conn, subject, muscle, side, session, taps, model, seed)
            if now.tap_set != plan.tap_set:
                raise _SessionChanged
            _, mid, sesid = _get_or_create(conn, subject, muscle, side, session, notes)
            for t in now.new:
                conn.execute(
                    "INSERT INTO measurements (session_id, muscle_id, state, sha256, "
                    "original_path, content, added, tap_duration_s) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                    (sesid, mid, t.state, t.sha256, t.path, t.content, _now(), t.tap_duration_s),
                )
            analysis_id, status = now.existing_analysis, "already analysed"
            if reason is not None:
                status = "not analysed"
            elif state_result is not None and analysis_id is None:
                analysis_id, final = _insert_analysis(
                    conn,
                    path,
                    folder,
                    sesid,
                    mid,
                    model,
                    seed,
                    state_result,
                    plan.tap_set,
                    pending,
                )
                status = "analysed"
            result = _result(conn, path, now, sesid, now.new, status, analysis_id, reason, names)
        return result
    except _SessionChanged:
        return None
    except BaseException:
        _unlink(final)  # the transaction was rolled back: its netCDF goes too
        raise
    finally:
        _unlink(pending)


class _SessionChanged(Exception):
    """Another process changed the session's taps while this add analysed them."""


def _insert_analysis(
    conn, path, folder, sesid, mid, model, seed, result, tap_set, pending
) -> tuple[int, Path]:
    """Insert an analysis and its taps and rename its netCDF into place (in the transaction)."""
    summaries = json.dumps(jsonable(result.to_dict()), allow_nan=False)
    cur = conn.execute(
        "INSERT INTO analyses (session_id, muscle_id, model, seed, package_version, created, "
        "summaries, converged, posterior_path, tap_set_sha256) "
        "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        (
            sesid,
            mid,
            model,
            seed,
            __version__,
            _now(),
            summaries,
            int(bool(result.converged)),
            f"{folder.name}/.inserting-{uuid.uuid4().hex}",
            tap_set,
        ),
    )
    analysis_id = int(cur.lastrowid)
    conn.execute(
        "INSERT INTO analysis_taps (analysis_id, measurement_id) SELECT ?, id FROM measurements "
        "WHERE session_id = ? AND muscle_id = ? AND state IN ('relaxed', 'tensed')",
        (analysis_id, sesid, mid),
    )
    return analysis_id, _place_posterior(
        conn, path, folder, "analyses", "analysis", analysis_id, pending
    )


def _result(conn, path, plan, sesid, new, status, analysis_id, reason, names) -> AddResult:
    """The :class:`AddResult` of an add (``plan``: the session as it is after the add)."""
    new_n = {s: sum(t.state == s for t in new) for s in STATES}
    dup = {s: sum(t.state == s for t in plan.duplicates) for s in STATES}
    summaries = post = None
    if analysis_id is not None:
        row = conn.execute(
            "SELECT summaries, posterior_path FROM analyses WHERE id = ?", (analysis_id,)
        ).fetchall()[0]
        summaries, post = json.loads(row[0]), posterior_file(path, row[1])
    subject, muscle, side, session = names
    return AddResult(
        subject,
        muscle,
        _side_label(side),
        session,
        int(sesid),
        new_n,
        dup,
        dict(plan.counts),
        status,
        analysis_id,
        reason,
        summaries,
        post,
    )
