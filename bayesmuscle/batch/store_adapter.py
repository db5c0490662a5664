"""The one place a batch talks to the store (its public API only).

Why a module of its own: with ``db=``, every finished analysis is also added to a
store, and an analysis already in the store is taken from it instead of being
recomputed; this adapter keeps that apart from running analyses.

Store (``db=``)
    With a store (:mod:`bayesmuscle.store`, created if missing), every finished
    analysis is also added to it (:func:`~bayesmuscle.store.store_analysis`, given
    the posterior just computed instead of recomputing it; the manifest's ``session``
    must then be an ISO 8601 timestamp and ``side`` L/R/left/right or empty). An
    analysis missing from the results folder but found in the store (same session,
    muscle, model, seed and tap files) is taken from the store instead of being
    recomputed. A failed store addition is recorded as ``db_error`` (the analysis
    itself is kept and is not recomputed) and retried on the next run.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..inference import state as _state
from .manifest import STATES, _listing
from .tasks import AnalysisTask

__all__: list[str] = []


class _Store:
    """The one place batch talks to :mod:`bayesmuscle.store` (its public API only).

    Runs in the driver process: SQLite in WAL mode needs a local file system, which
    Dask workers may not share.
    """

    def __init__(self, db: str | os.PathLike[str], tasks: Sequence[AnalysisTask]) -> None:
        from .. import store  # imported only when a store is used

        self.store = store
        self.db = Path(db).resolve()
        bad = []
        for t in tasks:
            try:
                store.parse_session_time(t.session)
            except InputError:
                bad.append(f"line {t.lines[0]}: {t.session!r}")
        if bad:
            raise InputError(
                "manifest",
                f"session(s) that are not ISO 8601 timestamps, which "
                f"the store needs: {_listing(bad)}",
                "give sessions as e.g. 2024-05-01 or 2024-05-01T09:30, or run without --db",
            )
        store.init_store(self.db)

    def recorded(self, record: Mapping[str, Any]) -> bool:
        """Whether the record says it is already in this store."""
        db = record.get("db") or {}
        return db.get("path") == str(self.db) and db.get("analysis_id") is not None

    def _usable_files(self, task: AnalysisTask, record: Mapping[str, Any]) -> dict[str, list]:
        unreadable = set(record.get("unreadable") or ())
        return {
            s: [f for f in getattr(task, s) if task.label(f) not in unreadable] for s in STATES
        }

    def find(self, task: AnalysisTask):
        """The stored analysis of exactly this task's taps, model and seed, or ``None``."""
        try:
            hist = self.store.history(
                self.db,
                task.subject,
                task.muscle,
                side=task.side,
                model=task.model,
                source="taps",
            )
        except InputError:  # subject or muscle not stored
            return None
        canonical, _ = self.store.parse_session_time(task.session)
        wanted = {*task.relaxed, *task.tensed}
        for row in hist.rows:
            if row.session == canonical and row.analysis_id is not None and row.seed == task.seed:
                result = self.store.load_analysis(self.db, row.analysis_id)
                used = {t.source for t in (*result.relaxed, *result.tensed)}
                if used | {f for f, _ in result.rejected} == wanted:
                    return result, row.analysis_id
        return None

    def add(self, task: AnalysisTask, record: Mapping[str, Any]) -> dict[str, Any]:
        """Add a finished analysis (its taps and posterior) to the store."""
        files = self._usable_files(task, record)
        netcdf = Path(task.out_dir) / record["netcdf"]
        res = self.store.store_analysis(
            self.db,
            task.subject,
            task.muscle,
            task.session,
            _state.load_state_result(netcdf),
            side=task.side,
            relaxed=files["relaxed"],
            tensed=files["tensed"],
            model=task.model,
            seed=task.seed,
            tap_duration_s=task.tap_duration_s,
        )
        return {"path": str(self.db), "analysis_id": res.analysis_id, "status": res.status}
