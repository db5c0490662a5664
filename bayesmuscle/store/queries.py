"""Reading a store back: analyses, posterior draws, histories, and the health check.

Why a module of its own: these are the store's read paths. They open the store
(migrating it if older) but never write rows: :func:`load_draws` and
:func:`load_analysis` read an analysis' netCDF, :func:`history` lists a muscle's
sessions with the latest analysis of each, :func:`check_store` checks the database
and its posterior files.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from collections.abc import Mapping
from datetime import datetime
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..inference.sampling import Summary, load_netcdf
from ..inference.state import StateResult, load_state_result
from ..reliability.session import SessionValue
from ..vocabulary import RELAXED, TENSED, flatten_summaries, summary_columns, variable_spellings
from .conditions import condition_values
from .connection import PENDING_PREFIX, _open, pending_is_stale, posterior_file, posteriors_dir
from .names import (
    _check_model,
    _condition_label,
    _muscle_id,
    _name,
    _one,
    _side_label,
    _time_key,
)
from .schema import SOURCES, STATES

__all__ = [
    "History",
    "HistoryRow",
    "StoreCheck",
    "check_store",
    "history",
    "load_analysis",
    "load_draws",
]


def _check_source(source: str | None, *, allow_none: bool = True) -> str | None:
    if (source is None and allow_none) or source in SOURCES:
        return source
    raise InputError(
        "source", f"{source!r} is not a source", f"give one of {', '.join(map(repr, SOURCES))}"
    )


def _analysis_table(source: str) -> str:
    return "analyses" if source == "taps" else "device_analyses"


def _analysis_name(analysis_id: int, source: str) -> str:
    return f"{'device-export ' if source != 'taps' else ''}analysis {analysis_id}"


def _posterior_file(conn, path: Path, analysis_id: int, source: str = "taps") -> Path:
    rel = _one(
        conn,
        f"SELECT posterior_path FROM {_analysis_table(source)} WHERE id = ?",
        (int(analysis_id),),
    )
    what = _analysis_name(analysis_id, source)
    if rel is None:
        raise InputError(what, "is not in the store", "check the id")
    file = posterior_file(path, rel)
    if not file.is_file():
        raise InputError(
            what,
            f"its posterior file {file} is missing",
            f"restore the folder {posteriors_dir(path).name} beside the store",
        )
    return file


def load_draws(
    db: str | os.PathLike[str], analysis_id: int, name: str, *, source: str = "taps"
) -> NDArray[np.float64]:
    """Posterior draws of one scalar quantity of a stored analysis.

    Parameters
    ----------
    db : str or path-like
    analysis_id : int
    name : str
        A posterior variable (``Pi_d``, ``Pi_T``, ``Pi_T_decrement``, ``r_alpha``,
        ``beta_0``, ``f_0`` [Hz], ...).
    source : {"taps", "device export"}, default "taps"
        Which table ``analysis_id`` is from (:data:`SOURCES`).

    Returns
    -------
    numpy.ndarray
        Shape ``(chains, draws)``.
    """
    source = str(_check_source(source, allow_none=False))
    path = Path(db)  # checked by _open
    with _open(path) as conn:
        file = _posterior_file(conn, path, analysis_id, source)
    return _scalar_draws(load_netcdf(file).posterior, name, _analysis_name(analysis_id, source))


def _scalar_draws(post, name: str, what: str) -> NDArray[np.float64]:
    # a file written before the vocabulary has the former names (f_0 for f0_hz)
    name = next((n for n in variable_spellings(name) if n in post), name)
    if name not in post:
        raise InputError(
            what,
            f"has no posterior variable {name!r}",
            f"give one of {', '.join(sorted(post.data_vars))}",
        )
    arr = np.asarray(post[name].values, dtype=float)
    if arr.ndim != 2:
        raise InputError(
            what,
            f"{name!r} is not a scalar quantity",
            "give a scalar posterior variable such as Pi_T",
        )
    return arr


def load_analysis(
    db: str | os.PathLike[str], analysis_id: int, *, source: str = "taps"
) -> StateResult:
    """The full :class:`~bayesmuscle.inference.state.StateResult` of a stored analysis.

    Parameters
    ----------
    db : str or path-like
    analysis_id : int
    source : {"taps", "device export"}, default "taps"
        Which table ``analysis_id`` is from (:data:`SOURCES`).

    Returns
    -------
    StateResult
        Read from the analysis' netCDF (:func:`~bayesmuscle.inference.state.load_state_result`).

    Raises
    ------
    InputError
        If there is no such analysis or its posterior file is missing.
    """
    source = str(_check_source(source, allow_none=False))
    path = Path(db)  # checked by _open
    with _open(path) as conn:
        file = _posterior_file(conn, path, analysis_id, source)
    return load_state_result(file)


def _summary(d: Mapping[str, Any] | None) -> Summary | None:
    if d is None:
        return None
    lo, hi = d["hdi95"]
    nan = math.nan
    return Summary(*(nan if v is None else float(v) for v in (d["mean"], d["sd"], lo, hi)))


class HistoryRow(NamedTuple):
    """One session of a muscle's history.

    Attributes
    ----------
    session : str
        Canonical ISO 8601 timestamp.
    notes : str
    n_taps : dict of str to int
        Stored taps per state; for a device export, the export's taps of the
        reference (``"relaxed"``) and loaded (``"tensed"``) conditions.
    analysis_id : int or None
        The latest analysis of the session (of the requested model), if any: an id
        of ``analyses`` (source ``"taps"``) or of ``device_analyses``.
    model : str or None
    seed : int or None
    converged : bool or None
    Pi_d, Pi_T : Summary or None
        Posterior summaries (dimensionless), 95 % HDI.
    source : str, default "taps"
        ``"taps"`` or ``"device export"`` (:data:`SOURCES`).
    reference, loaded : str or None
        For a device export: the conditions paired, ``"State / Pattern"`` (for a
        device condition: the condition, ``loaded`` None).
    kind : str, default "analysis"
        ``"analysis"`` (tap or pair analysis) or ``"condition"`` (a stored device
        condition: ``analysis_id`` is its id in ``device_conditions``).
    quantities : dict of str to SessionValue, optional
        A condition's device quantities (F_hz, S_n_per_m, D, R_ms, C).
    device : dict, optional
        A pair's loaded-minus-reference ``delta_F_hz`` and ``delta_S_n_per_m``
        (SUMMARY dicts) and ``p_loaded_gt_reference_F_hz`` / ``_S_n_per_m``.
    measurement_id, operator : str
        Of a device export's (reference) condition.
    """

    session: str
    notes: str
    n_taps: dict[str, int]
    analysis_id: int | None
    model: str | None
    seed: int | None
    converged: bool | None
    Pi_d: Summary | None
    Pi_T: Summary | None
    source: str = "taps"
    reference: str | None = None
    loaded: str | None = None
    kind: str = "analysis"
    quantities: dict[str, SessionValue] | None = None
    device: dict[str, Any] | None = None
    measurement_id: str = ""
    operator: str = ""

    @property
    def timestamp(self) -> datetime:
        """The session time as a :class:`datetime.datetime`."""
        return datetime.fromisoformat(self.session)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict (summaries as ``{"mean", "sd", "hdi95"}``)."""
        return {
            "session": self.session,
            "notes": self.notes,
            "n_taps": dict(self.n_taps),
            "analysis_id": self.analysis_id,
            "model": self.model,
            "seed": self.seed,
            "converged": self.converged,
            "Pi_d": self.Pi_d.to_dict() if self.Pi_d else None,
            "Pi_T": self.Pi_T.to_dict() if self.Pi_T else None,
            "source": self.source,
            "reference": self.reference,
            "loaded": self.loaded,
            "kind": self.kind,
            "quantities": (
                {q: v.to_dict() for q, v in self.quantities.items()}
                if self.quantities is not None
                else None
            ),
            "device": self.device,
            "measurement_id": self.measurement_id,
            "operator": self.operator,
        }


#: Columns of :meth:`History.to_frame`.
_HISTORY_COLUMNS = (
    "subject",
    "muscle",
    "side",
    "session",
    "notes",
    "source",
    "kind",
    "analysis_id",
    "model",
    "seed",
    "converged",
    "n_taps_relaxed",
    "n_taps_tensed",
    *summary_columns("Pi_d"),
    *summary_columns("Pi_T"),
    "reference",
    "loaded",
    "measurement_id",
    "operator",
)


class History(NamedTuple):
    """The sessions of one muscle, oldest first."""

    subject: str
    muscle: str
    side: str | None
    rows: tuple[HistoryRow, ...]

    def to_frame(self):
        """The sessions as a table, one row per session, oldest first.

        Returns
        -------
        pandas.DataFrame
            Columns ``subject``, ``muscle``, ``side``, ``session``, ``notes``,
            ``source``, ``kind``, ``analysis_id``, ``model``, ``seed``,
            ``converged``, ``n_taps_relaxed``, ``n_taps_tensed``, the ``Pi_d`` and
            ``Pi_T`` summaries (``_mean``, ``_sd``, ``_hdi95_low``, ``_hdi95_high``;
            dimensionless), ``reference``, ``loaded``, ``measurement_id`` and
            ``operator``.
        """
        import pandas as pd

        rows = []
        for r in self.rows:
            rows.append(
                {
                    "subject": self.subject,
                    "muscle": self.muscle,
                    "side": self.side,
                    "session": r.session,
                    "notes": r.notes,
                    "source": r.source,
                    "kind": r.kind,
                    "analysis_id": r.analysis_id,
                    "model": r.model,
                    "seed": r.seed,
                    "converged": r.converged,
                    "n_taps_relaxed": r.n_taps.get(RELAXED, 0),
                    "n_taps_tensed": r.n_taps.get(TENSED, 0),
                    **flatten_summaries({"Pi_d": r.Pi_d, "Pi_T": r.Pi_T}, ("Pi_d", "Pi_T")),
                    "reference": r.reference,
                    "loaded": r.loaded,
                    "measurement_id": r.measurement_id,
                    "operator": r.operator,
                }
            )
        return pd.DataFrame(rows, columns=list(_HISTORY_COLUMNS))

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of ``bayesmuscle db history --json``."""
        return {
            "subject": self.subject,
            "muscle": self.muscle,
            "side": self.side,
            "sessions": [r.to_dict() for r in self.rows],
        }


def _latest_analysis(conn, sesid: int, mid: int, model: str | None):
    sql = (
        "SELECT id, model, seed, converged, summaries FROM analyses "
        "WHERE session_id = ? AND muscle_id = ?"
    )
    args: tuple = (sesid, mid)
    if model is not None:
        sql, args = sql + " AND model = ?", (*args, model)
    return conn.execute(sql + " ORDER BY id DESC LIMIT 1", args).fetchone()


def _latest_device(conn, sesid: int, mid: int, model: str | None, pair: tuple | None = None):
    """The latest device-export analysis of a session and muscle (of a model and pair)."""
    sql = (
        "SELECT id, model, seed, converged, summaries, reference_state, reference_pattern, "
        "loaded_state, loaded_pattern, n_taps_reference, n_taps_loaded, device_summaries, "
        "measurement_id, operator FROM device_analyses WHERE session_id = ? AND muscle_id = ?"
    )
    args: tuple = (sesid, mid)
    if model is not None:
        sql, args = sql + " AND model = ?", (*args, model)
    if pair is not None:
        sql += (
            " AND reference_state = ? AND reference_pattern = ? AND loaded_state = ? "
            "AND loaded_pattern = ?"
        )
        args = (*args, *pair)
    return conn.execute(sql + " ORDER BY id DESC LIMIT 1", args).fetchone()


def _history_row(
    ts: str,
    notes: str,
    n_taps: dict[str, int],
    a,
    source: str = SOURCES[0],
    reference: str | None = None,
    loaded: str | None = None,
) -> HistoryRow:
    """A session's row from its latest analysis ``a`` (``None``: not analysed).

    ``a`` starts ``(id, model, seed, converged, summaries)``; ``source``,
    ``reference`` and ``loaded`` are those of a device-export row.
    """
    if a is None:
        return HistoryRow(
            ts, notes, n_taps, None, None, None, None, None, None, source, reference, loaded
        )
    s = json.loads(a[4])
    return HistoryRow(
        ts,
        notes,
        n_taps,
        int(a[0]),
        a[1],
        a[2],
        bool(a[3]),
        _summary(s.get("Pi_d")),
        _summary(s.get("Pi_T")),
        source,
        reference,
        loaded,
    )


def _taps_history(conn, mid: int, model: str | None) -> list[HistoryRow]:
    sessions = conn.execute(
        "SELECT DISTINCT s.id, s.timestamp, s.notes FROM sessions s JOIN measurements m "
        "ON m.session_id = s.id WHERE m.muscle_id = ?",
        (mid,),
    ).fetchall()
    rows = []
    for sesid, ts, notes in sessions:
        n_taps = dict.fromkeys(STATES, 0)
        for state, n in conn.execute(
            "SELECT state, count(*) FROM measurements WHERE "
            "session_id = ? AND muscle_id = ? GROUP BY state",
            (sesid, mid),
        ):
            n_taps[state] = n
        rows.append(_history_row(ts, notes, n_taps, _latest_analysis(conn, sesid, mid, model)))
    return rows


def _device_history(conn, mid: int, model: str | None) -> list[HistoryRow]:
    sessions = conn.execute(
        "SELECT DISTINCT s.id, s.timestamp, s.notes FROM sessions s JOIN device_analyses d "
        "ON d.session_id = s.id WHERE d.muscle_id = ?",
        (mid,),
    ).fetchall()
    rows = []
    for sesid, ts, notes in sessions:
        a = _latest_device(conn, sesid, mid, model)
        any_ = a if a is not None else _latest_device(conn, sesid, mid, None)
        n_taps = {"relaxed": int(any_[9]), "tensed": int(any_[10]), "probe": 0}
        ref, load = _condition_label(any_[5], any_[6]), _condition_label(any_[7], any_[8])
        row = _history_row(ts, notes, n_taps, a, SOURCES[1], ref, load)
        dev = json.loads(any_[11]) if any_[11] else None
        rows.append(row._replace(device=dev, measurement_id=any_[12], operator=any_[13]))
    return rows


def _condition_history(conn, mid: int) -> list[HistoryRow]:
    """One row per stored device condition of the muscle (its device quantities)."""
    rows = []
    for ts, notes, cid, state, pattern, mid_, operator, n, summ in conn.execute(
        "SELECT s.timestamp, s.notes, d.id, d.state, d.pattern, d.measurement_id, d.operator, "
        "d.n_taps, d.summaries FROM device_conditions d JOIN sessions s ON s.id = "
        "d.session_id WHERE d.muscle_id = ? ORDER BY d.id",
        (mid,),
    ):
        post = json.loads(summ).get("posterior") or {}
        rows.append(
            HistoryRow(
                ts,
                notes,
                {"relaxed": int(n), "tensed": 0, "probe": 0},
                int(cid),
                None,
                None,
                post.get("converged"),
                None,
                None,
                SOURCES[1],
                _condition_label(state, pattern),
                None,
                "condition",
                condition_values(summ),
                None,
                mid_,
                operator,
            )
        )
    return rows


def history(
    db: str | os.PathLike[str],
    subject: str,
    muscle: str,
    *,
    side: str | None = None,
    model: str | None = None,
    source: str | None = None,
) -> History:
    """``Pi_d``, ``Pi_T`` and the device quantities of every session of a muscle, oldest first.

    Parameters
    ----------
    db : str or path-like
    subject, muscle : str
    side : {"L", "R"} or None
        ``None``: the muscle without a side, or its only side.
    model : str, optional
        Use the latest analysis of this model (default: the latest of any model).
    source : {"taps", "device export"}, optional
        Only sessions with tap files, or only device-export analyses (default: both).

    Returns
    -------
    History
        One row per session and source (a session with tap files and a device-export
        analysis of the muscle has two rows, the tap row first), from the latest
        analysis of that source; sessions with taps but no analysis have ``None``
        summaries. Stored device conditions of the muscle add one row each
        (``kind="condition"``, their F, S, D, R, C in ``quantities``). Give
        ``source`` for one value per session (for :func:`history_series`).
    """
    _check_model(model, allow_none=True)
    source = _check_source(source)
    with _open(db) as conn:
        _, mid, side_ = _muscle_id(conn, _name(subject, "subject"), _name(muscle, "muscle"), side)
        rows = []
        if source in (None, SOURCES[0]):
            rows += _taps_history(conn, mid, model)
        if source in (None, SOURCES[1]):
            rows += _device_history(conn, mid, model)
            rows += _condition_history(conn, mid)
    rows.sort(key=lambda r: (_time_key(r.session), SOURCES.index(r.source), r.kind))
    return History(subject.strip(), muscle.strip(), _side_label(side_), tuple(rows))


class StoreCheck(NamedTuple):
    """The health of a store (:func:`check_store`).

    Attributes
    ----------
    integrity : str
        ``PRAGMA integrity_check`` (``"ok"`` when sound).
    foreign_key_errors : int
        Rows of ``PRAGMA foreign_key_check``.
    missing_posteriors : tuple of str
        Posterior files the database refers to (tap and device-export analyses)
        that do not exist.
    unreferenced_files : tuple of str
        Files in the posteriors folder no analysis refers to (left by a crash),
        besides the pending ones.
    pending_files : tuple of str
        ``.pending-*`` posteriors of adds: running ones, and stale ones left by a
        killed add (:func:`~bayesmuscle.store.connection.pending_is_stale`).
    stale_pending : tuple of str
        Those of ``pending_files`` that are stale.
    removed : tuple of str
        Stale pending files removed (``check_store(..., repair=True)``).
    empty_taps : tuple of str
        Stored taps with no content (original paths), which can never be analysed
        again (older versions stored a pipe's second, empty read).
    """

    integrity: str
    foreign_key_errors: int
    missing_posteriors: tuple[str, ...]
    unreferenced_files: tuple[str, ...]
    pending_files: tuple[str, ...] = ()
    stale_pending: tuple[str, ...] = ()
    removed: tuple[str, ...] = ()
    empty_taps: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        """Whether nothing is wrong (stale pending files that were removed are fine)."""
        stale = set(self.stale_pending) - set(self.removed)
        return (
            self.integrity == "ok"
            and not self.foreign_key_errors
            and not self.missing_posteriors
            and not self.empty_taps
            and not stale
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict."""
        return {
            "ok": self.ok,
            **{k: list(v) if isinstance(v, tuple) else v for k, v in self._asdict().items()},
        }


def check_store(db: str | os.PathLike[str], *, repair: bool = False) -> StoreCheck:
    """Check the database (integrity, foreign keys), its posterior files and taps.

    Parameters
    ----------
    db : str or path-like
    repair : bool, default False
        Remove stale ``.pending-*`` files (left by a killed add). Nothing else is
        ever removed: an unreferenced posterior is reported, not deleted.

    Returns
    -------
    StoreCheck
        Posteriors are looked up in the store's current posteriors folder
        (:func:`~bayesmuscle.store.connection.posterior_file`), so a store renamed
        with its folder checks clean.
    """
    path = Path(db)  # checked by _open
    with _open(path) as conn:
        integrity = "; ".join(r[0] for r in conn.execute("PRAGMA integrity_check"))
        fk = len(conn.execute("PRAGMA foreign_key_check").fetchall())
        rel = {
            r[0]
            for r in conn.execute(
                "SELECT posterior_path FROM analyses UNION ALL "
                "SELECT posterior_path FROM device_analyses"
            )
        }
        empty = tuple(
            r[0]
            for r in conn.execute(
                "SELECT original_path FROM measurements WHERE length(content) = 0 ORDER BY id"
            )
        )
    missing = tuple(sorted(p for p in rel if not posterior_file(path, p).is_file()))
    folder = posteriors_dir(path)
    names = {posterior_file(path, p).name for p in rel}
    files = sorted(folder.iterdir()) if folder.is_dir() else []
    pending = [f for f in files if f.name.startswith(PENDING_PREFIX)]
    stale = [f for f in pending if pending_is_stale(f)]
    removed = []
    if repair:
        for f in stale:
            with contextlib.suppress(FileNotFoundError):
                f.unlink()
                removed.append(f)
    label = [f"{folder.name}/{f.name}" for f in files]
    unref = tuple(
        x
        for x, f in zip(label, files, strict=True)
        if f.name not in names and not f.name.startswith(PENDING_PREFIX)
    )

    def show(fs: list[Path]) -> tuple[str, ...]:
        return tuple(f"{folder.name}/{f.name}" for f in fs)

    return StoreCheck(
        integrity, fk, missing, unref, show(pending), show(stale), show(removed), empty
    )
