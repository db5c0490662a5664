"""The driver of a batch: plan, skip what is done, run the rest, write the table.

Why a module of its own: :func:`run_batch` joins the other modules: the manifest
(:mod:`~bayesmuscle.batch.manifest`), the tasks (:mod:`~bayesmuscle.batch.tasks`),
the workers' records (:mod:`~bayesmuscle.batch.worker`), the executors
(:mod:`~bayesmuscle.batch.executors`), the store
(:mod:`~bayesmuscle.batch.store_adapter`) and the table
(:mod:`~bayesmuscle.batch.results`).

Atomicity and resume
    Every file is written to a temporary name in its folder and renamed into place,
    the netCDF before the record, so a record exists only for a complete analysis
    and an interrupted batch (Ctrl-C, a killed job, a crash) loses at most the
    analyses in flight. A rerun skips every analysis whose record says it succeeded
    for the same request -- the same files (as named in the manifest), model,
    seeds, sampler settings and tap duration (the record's ``fingerprint``) -- and
    whose netCDF exists; failed analyses are run again (after a bad tap file has
    been fixed, for example); changed requests are run again and overwrite. A
    tap file changed in place under the same name is not noticed: delete its
    analysis' record to recompute it. Leftover temporary files from an interrupted
    run are removed at the start of the next, so run one batch per results folder
    at a time.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from pathlib import Path
from typing import Any, NamedTuple

from .._parallel import START_METHODS
from ..errors import InputError
from ..inference import state as _state
from ..inference.sampling import SamplerConfig
from ..recording import DEFAULT_TAP_DURATION_S
from .executors import _executor, _progress_bar
from .manifest import read_batch_manifest
from .results import write_results
from .store_adapter import _Store
from .tasks import _ANALYSES, AnalysisTask, _check_model, _check_seed, plan_batch
from .worker import (
    _base_record,
    _failure_record,
    _fill_from_result,
    _reusable,
    _write_record,
    read_record,
)

__all__ = ["BatchSummary", "run_batch"]


class BatchSummary(NamedTuple):
    """What :func:`run_batch` did.

    Attributes
    ----------
    n_analyses : int
        Analyses in the manifest.
    n_done, n_skipped, n_failed : int
        Analysed now (successfully), skipped (already in the results folder or the
        store), failed (analysis or store error; recorded).
    failures : tuple of (str, str)
        ``(analysis name, error)`` of the failed analyses.
    results_csv : pathlib.Path
    results_parquet : pathlib.Path or None
    elapsed_s : float
        Wall time of the batch [s].
    executor : str
        What ran the analyses.
    records : tuple of dict
        The records of all analyses, in table order.
    """

    n_analyses: int
    n_done: int
    n_skipped: int
    n_failed: int
    failures: tuple[tuple[str, str], ...]
    results_csv: Path
    results_parquet: Path | None
    elapsed_s: float
    executor: str
    records: tuple[dict[str, Any], ...]

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary (without the records)."""
        return {
            "analyses": self.n_analyses,
            "done": self.n_done,
            "skipped": self.n_skipped,
            "failed": self.n_failed,
            "failures": [{"analysis": a, "error": e} for a, e in self.failures],
            "results_csv": str(self.results_csv),
            "results_parquet": str(self.results_parquet) if self.results_parquet else None,
            "elapsed_s": self.elapsed_s,
            "executor": self.executor,
        }


def _latest_record(task: AnalysisTask) -> dict[str, Any]:
    """The task's record if it is of this request (a worker may have just written it)."""
    record = read_record(task)
    if record is not None and record.get("fingerprint") == task.fingerprint:
        return record
    return _failure_record(task, "not run (the batch was interrupted)")


def _remove_stale_temporaries(folder: Path) -> None:
    for p in (*folder.glob(".*.tmp"), *folder.parent.glob(".results.*.tmp")):
        with contextlib.suppress(OSError):
            p.unlink()


def run_batch(
    manifest: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    *,
    workers: int | None = None,
    scheduler: Any = None,
    db: str | os.PathLike[str] | None = None,
    model: str = "joint",
    seed: int = 0,
    config: SamplerConfig | None = None,
    tap_duration_s: float = DEFAULT_TAP_DURATION_S,
    progress: bool | None = None,
    start_method: str = "spawn",
    root: str | os.PathLike[str] | None = None,
) -> BatchSummary:
    """Analyse every muscle state of a manifest; resumable (module docstring).

    Parameters
    ----------
    manifest : str or path-like
        ``MANIFEST.csv`` (:func:`read_batch_manifest`).
    out_dir : str or path-like
        The results folder (created if missing).
    workers : int, optional
        Local worker processes (default: the usable cores; never more than the
        analyses to run). Not with ``scheduler``.
    scheduler : str or distributed.Client, optional
        Run on a Dask cluster instead: its scheduler address (``tcp://HOST:PORT``) or
        a connected ``distributed.Client``. Needs the ``dask`` extra.
    db : str or path-like, optional
        Also add every analysis to this store (created if missing).
    model : {"joint", "shared", "decrement"}, default "joint"
    seed : int, default 0
        The batch seed (:func:`analysis_seed`).
    config : SamplerConfig, optional
        emcee settings (default
        :data:`~bayesmuscle.inference.state.STATE_SAMPLER_CONFIG`).
    tap_duration_s : float, default 0.015
        Duration of the tap force [s].
    progress : bool or None
        Progress bar with counts and ETA on stderr; ``None``: only on a terminal.
    start_method : {"spawn", "forkserver", "fork"}, default "spawn"
        How local workers are started ('spawn' and 'forkserver' import NumPy with
        single-threaded BLAS; 'fork' limits it only if threadpoolctl is installed).
    root : str or path-like, optional
        Every tap file of the manifest must lie inside this folder
        (:func:`read_batch_manifest`).

    Returns
    -------
    BatchSummary

    Raises
    ------
    InputError
        For a bad manifest (:func:`read_batch_manifest`), model, seed, worker count, both
        ``workers`` and ``scheduler``, a missing dask, an unreachable scheduler, a
        bad store, or sessions that are not timestamps when ``db`` is given. Failed
        analyses do not raise: they are in the summary and the table.
    KeyboardInterrupt
        After cancelling what had not started, terminating the local workers and
        writing the table of what is finished.

    Notes
    -----
    Local workers are started with 'spawn' by default, so a script calling this
    function must do so under ``if __name__ == "__main__":`` (Python's rule for
    spawned processes; the ``bayesmuscle`` command does). With ``db``, each finished
    analysis is added to the store by this (driver) process, one at a time: the
    store re-reads the posterior and writes its own copy, about 0.5 s per analysis
    here, which limits a large cluster's throughput.
    """
    t0 = time.perf_counter()
    _check_arguments(workers, scheduler, start_method)
    _check_model(model)
    seed = _check_seed(seed)
    rows = read_batch_manifest(manifest, root=root)
    tasks = plan_batch(
        rows, out_dir, model=model, seed=seed, config=config, tap_duration_s=tap_duration_s
    )
    out = Path(tasks[0].out_dir)
    folder = out / _ANALYSES
    folder.mkdir(parents=True, exist_ok=True)
    _remove_stale_temporaries(folder)
    store = _Store(db, tasks) if db is not None else None

    records, status, todo = _reuse_finished(tasks, store)
    for i in list(records):  # all skipped so far: add them to the store if needed
        records[i] = _finish(tasks[i], records[i], store)

    show = sys.stderr.isatty() if progress is None else bool(progress)
    description = "nothing to run"
    try:
        if todo:
            description = _run_pending(
                tasks, todo, records, status, store, workers, scheduler, start_method, show
            )
    finally:
        table = [records[i] if i in records else _latest_record(t) for i, t in enumerate(tasks)]
        csv_path, pq_path = write_results(out, table)
    return _summary(tasks, table, status, (csv_path, pq_path), t0, description, bool(todo))


def _check_arguments(workers: int | None, scheduler: Any, start_method: str) -> None:
    """The executor arguments of :func:`run_batch`."""
    if scheduler is not None and workers is not None:
        raise InputError(
            "--workers",
            "cannot be combined with --scheduler",
            "give --workers N for local processes or --scheduler for Dask",
        )
    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, int) or workers < 1
    ):
        raise InputError("--workers", f"{workers!r} is not a positive integer", "give e.g. 2")
    if start_method not in START_METHODS:
        raise ValueError(f"start_method must be one of {', '.join(START_METHODS)}")


def _reuse_finished(
    tasks: list[AnalysisTask], store: _Store | None
) -> tuple[dict[int, dict[str, Any]], dict[int, str], list[int]]:
    """Records of the tasks already done (results folder or store), and the rest to run.

    Returns ``(records, status, todo)``: the reused records and their status
    (``"skipped"``) by task index, and the indices of the tasks to run.
    """
    records: dict[int, dict[str, Any]] = {}
    status: dict[int, str] = {}
    todo: list[int] = []
    for i, task in enumerate(tasks):
        record = read_record(task)
        if not _reusable(task, record):
            found = store.find(task) if store is not None else None
            record = None if found is None else _record_from_store(task, store, *found)
        if record is None:
            todo.append(i)
        else:
            records[i], status[i] = record, "skipped"
    return records, status, todo


def _record_from_store(task: AnalysisTask, store: Any, result: Any, analysis_id: int):
    """Write the netCDF and record of a task whose analysis was found in the store."""
    record = _base_record(task)
    _state.save_state_result(result, task.netcdf_path)
    _fill_from_result(record, task, result)
    record.update(
        worker=None,
        db={"path": str(store.db), "analysis_id": analysis_id, "status": "taken from the store"},
    )
    _write_record(task, record)
    return record


def _finish(task: AnalysisTask, record: dict[str, Any], store: _Store | None) -> dict[str, Any]:
    """A finished task's record, added to the store first if it is not there yet."""
    if store is not None and record.get("error") is None and not store.recorded(record):
        try:
            record["db"], record["db_error"] = store.add(task, record), None
        except Exception as exc:  # a store problem must not stop the batch
            record["db_error"] = f"{type(exc).__name__}: {exc}"
        _write_record(task, record)
    return record


def _run_pending(
    tasks: list[AnalysisTask],
    todo: list[int],
    records: dict[int, dict[str, Any]],
    status: dict[int, str],
    store: _Store | None,
    workers: int | None,
    scheduler: Any,
    start_method: str,
    show: bool,
) -> str:
    """Run the tasks ``todo``, filling ``records`` and ``status`` as each one finishes.

    Returns the executor's description. ``records`` holds every finished task even
    when this is interrupted (the caller writes the table of what is finished).
    """
    with (
        _executor(workers, scheduler, start_method, len(todo)) as ex,
        _progress_bar(show, len(todo), len(tasks) - len(todo)) as bar,
    ):
        futures = {ex.submit(tasks[i]): i for i in todo}
        n_failed = 0
        for fut in ex.as_completed(list(futures)):
            i = futures[fut]
            record = _finish(tasks[i], _collect(fut, tasks[i]), store)
            records[i] = record
            status[i] = "failed" if record.get("error") else "done"
            n_failed += record.get("error") is not None
            bar.set_postfix(failed=n_failed, refresh=False)
            bar.update(1)
        return ex.description


def _collect(fut: Any, task: AnalysisTask) -> dict[str, Any]:
    """The record a finished future returned, or a failure record if the worker failed."""
    try:
        return fut.result()
    except Exception as exc:  # worker died, cancelled, not importable, ...
        record = _failure_record(
            task,
            f"{type(exc).__name__}: {exc} (the worker failed outside the "
            "analysis; rerun the batch to retry)",
        )
        _write_record(task, record)
        return record


def _summary(
    tasks: list[AnalysisTask],
    table: list[dict[str, Any]],
    status: dict[int, str],
    files: tuple[Path, Path | None],
    t0: float,
    description: str,
    ran: bool,
) -> BatchSummary:
    """The :class:`BatchSummary` of a finished batch (``ran``: anything was run)."""
    failures = tuple(
        (tasks[i].name, r.get("error") or f"store: {r.get('db_error')}")
        for i, r in enumerate(table)
        if r.get("error") or r.get("db_error")
    )
    n_skipped = sum(s == "skipped" for s in status.values())

    def count(kind: str) -> int:
        return sum(1 for i, s in status.items() if s == kind and not table[i].get("db_error"))

    return BatchSummary(
        n_analyses=len(tasks),
        n_done=count("done"),
        n_skipped=count("skipped"),
        n_failed=len(failures),
        failures=failures,
        results_csv=files[0],
        results_parquet=files[1],
        elapsed_s=time.perf_counter() - t0,
        executor=description if ran else f"nothing to run ({n_skipped} skipped)",
        records=tuple(table),
    )
