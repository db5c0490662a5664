"""Storing device exports: the conditions and reference/loaded pairs of an analysis.

Why a module of its own: a device export (per-tap F and D, no raw signals) is
stored differently from tap files, one row per condition pair in
``device_analyses`` (:func:`store_export`), under the muscle named after its site
(:func:`export_muscle_name`), and one row per condition in ``device_conditions``
(:mod:`~bayesmuscle.store.conditions`).

Device exports (:func:`store_export`)
    The result of :func:`bayesmuscle.export.analyze_export` (per-tap F and D, no
    raw signals) is stored one row per reference/loaded **pair** (with its
    posterior netCDF) and one row per **condition**, paired or not (the device's
    F, S, D, R and C). Each pair's muscle is its site, named by
    :func:`export_muscle_name` (Object, Location and the words the two Patterns
    share, e.g. ``"Lumbar Fascia Central F. TLB L2-3"`` for the pair ``"F. TLB
    Prone L2-3"`` -> ``"F. TLB Sit. L2-3"``), with the side from the export's
    Left/Right; its session is the subject's visit on the reference condition's
    date (``2026-03-19T00:00:00``, the form ``--session 2026-03-19`` gives; a
    condition is one date), so all pairs measured on one day share a session, and
    a session may hold tap files too. A pair is identified by the export file's
    SHA-256, muscle, session, the two conditions, the reference's measurement ID
    and operator, model and seed (a unique index): storing the same export again
    adds nothing. One export is one transaction: all its pairs and conditions are
    stored, or none. The export is checked to be the file analysed (the SHA-256 of
    the bytes the analysis read; for a table made by hand, its conditions and tap
    counts). :func:`history`, :func:`export_csv` and :func:`compare_sessions`
    include these analyses, marked by their ``source`` (:data:`SOURCES`); their ids
    are those of ``device_analyses`` (give ``source="device export"`` to
    :func:`load_draws` and :func:`load_analysis`).
"""

from __future__ import annotations

import difflib
import hashlib
import json
import math
import os
import uuid
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple

from .._json import jsonable
from .._version import __version__
from ..errors import InputError
from ..inference.state import StateResult
from ..recording import read_device_export
from .conditions import StoredCondition, _plan_conditions, _store_conditions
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
    _condition_label,
    _get_or_create,
    _name,
    _one,
    _side,
    _side_label,
    parse_session_time,
)
from .sessions import _read_bytes

__all__ = ["ExportStoreResult", "StoredPair", "export_muscle_name", "store_export"]


def export_muscle_name(
    object_: str, location: str, reference_pattern: str, loaded_pattern: str
) -> str:
    """The store's muscle name of a device export's reference/loaded pair (its site).

    The words of the Object, the Location and the words the two Patterns share (in
    order: the matching blocks of :class:`difflib.SequenceMatcher` over words), that
    is the Pattern without the reference and loaded texts; when the two Patterns are
    the same (pairing by State) the Pattern is kept whole. Whitespace is collapsed.
    The side is not part of the name (it is the muscle's side).

    Parameters
    ----------
    object_, location : str
        The export's Object and Location of the site (may be empty).
    reference_pattern, loaded_pattern : str
        The Patterns of the two conditions (may be empty).

    Returns
    -------
    str
        E.g. ``"Lumbar Fascia Central F. TLB L2-3"`` for ``("Lumbar Fascia",
        "Central", "F. TLB Prone L2-3", "F. TLB Sit. L2-3")``; ``"unnamed site"`` if
        every part is empty.
    """
    ref, load = str(reference_pattern).split(), str(loaded_pattern).split()
    if ref == load:
        shared = ref
    else:
        matcher = difflib.SequenceMatcher(None, ref, load, autojunk=False)
        shared = [w for b in matcher.get_matching_blocks() for w in ref[b.a : b.a + b.size]]
    words = [*str(object_).split(), *str(location).split(), *shared]
    return " ".join(words) or "unnamed site"


class StoredPair(NamedTuple):
    """One reference/loaded pair of a device export, as stored (:func:`store_export`).

    Attributes
    ----------
    subject, muscle : str
        The muscle is the site (:func:`export_muscle_name`).
    side : str or None
        ``"L"``, ``"R"`` or ``None``.
    session : str
        Canonical ISO 8601 timestamp (the reference condition's measurement date).
    reference, loaded : str
        The two conditions, ``"State / Pattern"``.
    status : str
        ``"added"`` or ``"already stored"`` (the same export, model and seed).
    analysis_id : int
        Its id in ``device_analyses``.
    converged : bool
    posterior_path : pathlib.Path
        Its netCDF file.
    """

    subject: str
    muscle: str
    side: str | None
    session: str
    reference: str
    loaded: str
    status: str
    analysis_id: int
    converged: bool
    posterior_path: Path

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict."""
        return {**self._asdict(), "posterior_path": str(self.posterior_path)}


class ExportStoreResult(NamedTuple):
    """What :func:`store_export` stored.

    Attributes
    ----------
    db : pathlib.Path
    export_sha256 : str
        SHA-256 of the export file's bytes (hex).
    added : int
        Pairs stored now.
    already_stored : int
        Pairs that were stored before (same export, muscle, session, conditions,
        model and seed).
    pairs : int
        Reference/loaded pairs of the analysis (``added + already_stored``).
    unpaired : int
        Conditions of the analysis without a pair (stored as conditions).
    rows : tuple of StoredPair
        The pairs, in the order of the analysis' ``pairs`` table.
    conditions_added, conditions_already_stored : int
        Conditions (:mod:`~bayesmuscle.store.conditions`) stored now, and before.
    condition_rows : tuple of StoredCondition
    """

    db: Path
    export_sha256: str
    added: int
    already_stored: int
    pairs: int
    unpaired: int
    rows: tuple[StoredPair, ...]
    conditions_added: int = 0
    conditions_already_stored: int = 0
    condition_rows: tuple[StoredCondition, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict (the ``"db"`` object of ``bayesmuscle myoton --db --json``)."""
        return {
            "db": str(self.db),
            "export_sha256": self.export_sha256,
            "added": self.added,
            "already_stored": self.already_stored,
            "pairs": self.pairs,
            "unpaired": self.unpaired,
            "rows": [r.to_dict() for r in self.rows],
            "conditions_added": self.conditions_added,
            "conditions_already_stored": self.conditions_already_stored,
            "conditions": [r.to_dict() for r in self.condition_rows],
        }


class _DevicePair(NamedTuple):
    subject: str
    muscle: str
    side: str  # "L", "R" or ""
    session: str
    object: str
    location: str
    reference_state: str
    reference_pattern: str
    loaded_state: str
    loaded_pattern: str
    n_taps_reference: int
    n_taps_loaded: int
    pi_t_device: float | None
    result: StateResult
    measurement_id: str
    operator: str
    device_summaries: str


_FIX = "give the export file the analysis was made from (or analyse it again)"


def _check_source_file(analysis, source: str) -> str:
    """The SHA-256 of the export file, checked to be the file the analysis read.

    An analysis that read the file carries the SHA-256 of the bytes it read; one of
    a table made by hand is checked by reading the file again and comparing its
    conditions and tap counts.
    """
    from ..export import CONDITION_KEYS, condition_keys

    content = _read_bytes(Path(source), "give the export file that was analysed")
    sha = hashlib.sha256(content).hexdigest()
    analysed = analysis.source.get("sha256") if hasattr(analysis, "source") else None
    if analysed is not None:
        if analysed != sha:
            raise InputError(source, "is not the file the analysis read (its bytes differ)", _FIX)
        return sha
    df = condition_keys(read_device_export(source))
    counts = df.groupby(list(CONDITION_KEYS)).size().to_dict()
    for key, values in analysis.device.items():
        n = next(iter(values.values())).n_taps
        what = f"{source}: {' '.join(v for v in key if v)}"
        if key not in counts:
            raise InputError(what, "the file has no taps of this condition", _FIX)
        if counts[key] != n:
            raise InputError(
                what, f"the file has {counts[key]} taps of it, the analysis {n}", _FIX
            )
    return sha


def _pair_device_summaries(row: Mapping[str, Any]) -> str:
    """JSON of a pair's loaded-minus-reference F and S and P(loaded > reference)."""
    out: dict[str, Any] = {}
    for q in ("F_hz", "S_n_per_m"):
        got = [row.get(f"delta_{q}_{c}") for c in ("mean", "sd", "hdi95_low", "hdi95_high")]
        vals = [float(v) for v in got if isinstance(v, int | float) and math.isfinite(v)]
        if len(vals) == 4:
            out[f"delta_{q}"] = {"mean": vals[0], "sd": vals[1], "hdi95": vals[2:]}
            out[f"p_loaded_gt_reference_{q}"] = float(row[f"p_loaded_gt_reference_{q}"])
    return json.dumps(out, allow_nan=False)


def _plan_export(analysis, source: str) -> list[_DevicePair]:
    """The pairs of an :class:`~bayesmuscle.export.ExportAnalysis`, checked."""
    from ..export import CONDITION_KEYS

    planned = []
    pairs = analysis.pairs
    keys = list(getattr(analysis, "pair_keys", ()))
    records = [] if len(pairs) == 0 else pairs.to_dict(orient="records")
    if len(keys) != len(records):
        raise ValueError("the analysis' pair_keys do not match its pairs table")
    for row, (ref, load) in zip(records, keys, strict=True):
        result = analysis.results.get((ref, load))
        if not isinstance(result, StateResult):
            raise ValueError(f"the analysis has no StateResult for the pair {ref} -> {load}")
        k = dict(zip(CONDITION_KEYS, ref, strict=True))
        subject, obj, location, side = k["subject"], k["object"], k["location"], k["side"]
        what = (
            f"{source}: {subject} {obj} {location} {side} "
            f"{_condition_label(*ref[4:6])} -> {_condition_label(*load[4:6])}"
        )
        day = k["date"]
        if not day:
            raise InputError(
                what,
                "the reference condition has no measurement time",
                "export the Measurement time column (the session date)",
            )
        try:
            side_ = _side(side)
        except InputError:
            raise InputError(
                what,
                f"side {side!r} is not Left or Right",
                "give Left, Right (or nothing) as the Side",
            ) from None
        muscle = export_muscle_name(obj, location, k["pattern"], load[5])
        pi_t_device = row.get("Pi_T_device")
        pi_t_device = (
            float(pi_t_device)
            if pi_t_device is not None and math.isfinite(float(pi_t_device))
            else None
        )
        planned.append(
            _DevicePair(
                _name(subject, "subject"),
                _name(muscle, "muscle"),
                side_,
                parse_session_time(day)[0],
                obj,
                location,
                ref[4],
                ref[5],
                load[4],
                load[5],
                int(row["n_taps_reference"]),
                int(row["n_taps_loaded"]),
                pi_t_device,
                result,
                k["measurement_id"],
                k["operator"],
                _pair_device_summaries(row),
            )
        )
    return planned


_DEVICE_IDENTITY = (
    "SELECT d.id FROM device_analyses d JOIN muscles mu ON mu.id = d.muscle_id "
    "JOIN subjects su ON su.id = mu.subject_id JOIN sessions s ON s.id = d.session_id "
    "WHERE su.name = ? AND mu.name = ? AND mu.side = ? AND s.timestamp = ? "
    "AND d.export_sha256 = ? AND d.object = ? AND d.location = ? AND d.reference_state = ? "
    "AND d.reference_pattern = ? AND d.loaded_state = ? AND d.loaded_pattern = ? "
    "AND d.measurement_id = ? AND d.operator = ? AND d.model = ? AND d.seed IS ?"
)


def _device_existing(conn, sha: str, p: _DevicePair, model: str, seed: int | None):
    return _one(
        conn,
        _DEVICE_IDENTITY,
        (
            p.subject,
            p.muscle,
            p.side,
            p.session,
            sha,
            p.object,
            p.location,
            p.reference_state,
            p.reference_pattern,
            p.loaded_state,
            p.loaded_pattern,
            p.measurement_id,
            p.operator,
            model,
            seed,
        ),
    )


def _insert_device_analysis(
    conn,
    path: Path,
    folder: Path,
    sha: str,
    source: str,
    p: _DevicePair,
    model: str,
    seed: int | None,
    pending: Path,
) -> tuple[int, Path]:
    """Insert one pair's row and rename its netCDF into place (inside the transaction)."""
    sid, mid, sesid = _get_or_create(conn, p.subject, p.muscle, p.side, p.session, None)
    summaries = json.dumps(jsonable(p.result.to_dict()), allow_nan=False)
    cur = conn.execute(
        "INSERT INTO device_analyses (subject_id, muscle_id, session_id, export_sha256, "
        "export_path, object, location, reference_state, reference_pattern, loaded_state, "
        "loaded_pattern, n_taps_reference, n_taps_loaded, model, seed, package_version, "
        "created, summaries, converged, pi_t_device, posterior_path, measurement_id, "
        "operator, device_summaries) "
        "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        (
            sid,
            mid,
            sesid,
            sha,
            source,
            p.object,
            p.location,
            p.reference_state,
            p.reference_pattern,
            p.loaded_state,
            p.loaded_pattern,
            p.n_taps_reference,
            p.n_taps_loaded,
            model,
            seed,
            __version__,
            _now(),
            summaries,
            int(bool(p.result.converged)),
            p.pi_t_device,
            f"{folder.name}/.inserting-{uuid.uuid4().hex}",
            p.measurement_id,
            p.operator,
            p.device_summaries,
        ),
    )
    analysis_id = int(cur.lastrowid)
    return analysis_id, _place_posterior(
        conn, path, folder, "device_analyses", "device_analysis", analysis_id, pending
    )


def store_export(
    db: str | os.PathLike[str],
    export_analysis: Any,
    *,
    source: str | os.PathLike[str],
    seed: int | None,
) -> ExportStoreResult:
    """Store the conditions and reference/loaded pairs of a device-export analysis.

    Each pair of ``export_analysis.pairs`` becomes one row of ``device_analyses``
    with its :class:`~bayesmuscle.inference.state.StateResult` (summaries as JSON,
    posterior as netCDF), under its subject, its site as the muscle
    (:func:`export_muscle_name`, side ``L``/``R`` from the export's Left/Right) and
    the session of the reference condition's measurement date (module docstring,
    "Device exports"). **Every condition**, paired or not, becomes one row of
    ``device_conditions`` (:mod:`~bayesmuscle.store.conditions`: F, S, D, R, C) under
    its own site and date. Subjects, muscles and sessions are created if new.

    The whole export is one transaction: either every new row is stored or, on any
    error, none is and their netCDF files are removed. The posteriors are written
    before the transaction (``.pending-<uuid>.nc``) and renamed into place inside it,
    as in :func:`add_session`. Pairs already stored from the same file (SHA-256 of
    its bytes), muscle, session, conditions, model and seed are recognised and not
    stored again (whatever the package version and the path of the file).

    Parameters
    ----------
    db : str or path-like
        An existing store (:func:`init_store`).
    export_analysis : bayesmuscle.export.ExportAnalysis
        The result of :func:`~bayesmuscle.export.analyze_export`.
    source : str or path-like
        The export file that was analysed: it is hashed (and must be the bytes the
        analysis read) and stored as the export path.
    seed : int or None
        The ``rng`` seed given to ``analyze_export`` (``None``: unseeded), recorded.
        Each pair's fit used a child stream of it, which also depends on which
        conditions were analysed together (the selection).

    Returns
    -------
    ExportStoreResult

    Raises
    ------
    InputError
        For a missing or bad store, an unreadable or bad export file, a file that is
        not the one analysed, a condition without a measurement time, a side that is
        not Left/Right, a bad seed.
        Nothing is stored then.
    """
    path = _check_file(db)
    for attr in ("pairs", "conditions", "results", "model"):
        if not hasattr(export_analysis, attr):
            raise TypeError("export_analysis must be an ExportAnalysis (from analyze_export)")
    model = export_analysis.model
    _check_model(model)
    seed = _check_seed(seed)
    source = str(source)
    sha = _check_source_file(export_analysis, source)
    planned = _plan_export(export_analysis, source)
    planned_conditions = _plan_conditions(export_analysis, source)
    cond = export_analysis.conditions
    unpaired = (
        int((~cond["paired"].astype(bool)).sum()) if len(cond) and "paired" in cond.columns else 0
    )
    folder = posteriors_dir(path)
    pending: dict[int, Path] = {}
    finals: list[Path] = []
    with _open(path) as conn:
        try:
            for i, p in enumerate(planned):  # the slow writes, outside the transaction
                if _device_existing(conn, sha, p, model, seed) is None:
                    pending[i] = _write_pending(folder, p.result)
            with _transaction(conn):
                done = []
                for i, p in enumerate(planned):
                    existing = _device_existing(conn, sha, p, model, seed)
                    if existing is not None:
                        done.append((int(existing), "already stored"))
                        continue
                    if i not in pending:  # not there when planned, stored and gone since
                        pending[i] = _write_pending(folder, p.result)
                    analysis_id, final = _insert_device_analysis(
                        conn, path, folder, sha, source, p, model, seed, pending[i]
                    )
                    finals.append(final)
                    done.append((analysis_id, "added"))
                stored_conditions = _store_conditions(conn, sha, source, planned_conditions)
                rows = []
                for p, (analysis_id, status) in zip(planned, done, strict=True):
                    rel, conv = conn.execute(
                        "SELECT posterior_path, converged FROM device_analyses WHERE id = ?",
                        (analysis_id,),
                    ).fetchone()
                    rows.append(
                        StoredPair(
                            p.subject,
                            p.muscle,
                            _side_label(p.side),
                            p.session,
                            _condition_label(p.reference_state, p.reference_pattern),
                            _condition_label(p.loaded_state, p.loaded_pattern),
                            status,
                            analysis_id,
                            bool(conv),
                            posterior_file(path, rel),
                        )
                    )
            added = sum(r.status == "added" for r in rows)
            c_added = sum(r.status == "added" for r in stored_conditions)
            return ExportStoreResult(
                path,
                sha,
                added,
                len(rows) - added,
                len(rows),
                unpaired,
                tuple(rows),
                c_added,
                len(stored_conditions) - c_added,
                tuple(stored_conditions),
            )
        except BaseException:
            for f in finals:  # the transaction was rolled back: its netCDFs go too
                _unlink(f)
            raise
        finally:
            for f in pending.values():
                _unlink(f)
