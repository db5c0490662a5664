"""One analysis of a batch, as it runs in a worker, and its JSON record.

Why a module of its own: :func:`run_analysis` is the one function both executors
run (a top-level function of one picklable task); it never raises for a bad
analysis but writes a record saying what happened, which the driver reads back
(:func:`read_record`) to resume.

Failures
    An analysis that fails (a manifest group without tensed taps, fewer than two
    usable taps of a state, any exception inside the analysis, a worker that died)
    gets a record with its ``error`` (and a row in the table); the others go on.
    Tap files that cannot be read are left out like taps that cannot be analysed,
    and listed in ``rejected``.
"""

from __future__ import annotations

import json
import os
import socket
import time
import traceback
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any, cast

from .._json import jsonable
from .._version import __version__
from ..errors import InputError
from ..inference import state as _state
from ..recording import atomic_write_text, read_tap_csv
from .tasks import _ANALYSES, AnalysisTask

__all__ = ["RECORD_SCHEMA", "read_record", "run_analysis"]

#: Version of the JSON record written per analysis.
RECORD_SCHEMA = 1


def _base_record(task: AnalysisTask) -> dict[str, Any]:
    return {
        "schema": RECORD_SCHEMA,
        "subject": task.subject,
        "muscle": task.muscle,
        "side": task.side,
        "session": task.session,
        "model": task.model,
        "seed": task.seed,
        "base_seed": task.base_seed,
        "fingerprint": task.fingerprint,
        "files": {
            "relaxed": [task.label(p) for p in task.relaxed],
            "tensed": [task.label(p) for p in task.tensed],
        },
        "manifest_lines": list(task.lines),
        "n_taps_relaxed": None,
        "n_taps_tensed": None,
        "rejected": [],
        "unreadable": [],
        "result": None,
        "converged": None,
        "error": None,
        "traceback": None,
        "warnings": [],
        "netcdf": None,
        "elapsed_s": None,
        "worker": f"{socket.gethostname()}:{os.getpid()}",
        "version": __version__,
        "db": None,
        "db_error": None,
    }


def _fill_from_result(record: dict[str, Any], task: AnalysisTask, result) -> None:
    """Put a StateResult's numbers into a record (worker and store paths alike)."""
    record["n_taps_relaxed"] = len(result.relaxed)
    record["n_taps_tensed"] = len(result.tensed)
    record["rejected"] += [{"file": task.label(f), "error": e} for f, e in result.rejected]
    record["result"] = jsonable(result.to_dict())
    record["converged"] = bool(result.converged)
    record["netcdf"] = f"{_ANALYSES}/{task.netcdf_path.name}"


def _write_record(task: AnalysisTask, record: Mapping[str, Any]) -> None:
    text = json.dumps(jsonable(dict(record)), indent=1, allow_nan=False) + "\n"
    atomic_write_text(task.record_path, text)


def run_analysis(task: AnalysisTask) -> dict[str, Any]:
    """Run one analysis, write its netCDF and JSON record, return the record.

    The one function both executors run. Tap files that cannot be read are left out
    (listed in ``rejected`` and ``unreadable``); then
    :func:`~bayesmuscle.inference.state.analyze_state` runs with the task's model,
    sampler settings and seed; its posterior is saved to ``task.netcdf_path`` and
    the record to ``task.record_path``, each atomically, the netCDF first.

    Parameters
    ----------
    task : AnalysisTask

    Returns
    -------
    dict
        The JSON record: names, ``model``, ``seed``, ``files``, ``n_taps_relaxed`` /
        ``n_taps_tensed`` (taps used), ``rejected`` (``[{"file", "error"}]``),
        ``result`` (:meth:`~bayesmuscle.inference.state.StateResult.to_dict`),
        ``converged``, ``error`` (``None`` on success), ``warnings``, ``netcdf``
        (relative to the results folder), ``elapsed_s`` [s], ``worker`` and
        ``fingerprint``. A failed analysis has ``error`` set and no ``result``; this
        function does not raise for it.
    """
    t0 = time.perf_counter()
    record = _base_record(task)
    caught: list[warnings.WarningMessage] = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            recordings: dict[str, list] = {}
            for state, files in (("relaxed", task.relaxed), ("tensed", task.tensed)):
                if not files:
                    raise InputError(
                        f"{task.name}",
                        f"the manifest lists no {state} taps for it",
                        f"add its {state} tap files to the manifest",
                    )
                recordings[state] = []
                for f in files:
                    try:
                        recordings[state].append(
                            read_tap_csv(f, tap_duration_s=task.tap_duration_s)
                        )
                    except InputError as exc:
                        record["rejected"].append({"file": task.label(f), "error": exc.problem})
                        record["unreadable"].append(task.label(f))
            result = _state.analyze_state(
                recordings["relaxed"],
                recordings["tensed"],
                model=cast(Any, task.model),  # checked by plan_batch
                config=task.config,
                rng=task.seed,
            )
            _state.save_state_result(result, task.netcdf_path)
            _fill_from_result(record, task, result)
    except InputError as exc:
        record["error"] = str(exc)
        if record["unreadable"]:
            record["error"] += " Unreadable: " + "; ".join(
                f"{r['file']}: {r['error']}"
                for r in record["rejected"]
                if r["file"] in record["unreadable"]
            )
    except Exception as exc:  # one analysis must not stop the batch
        record["error"] = f"{type(exc).__name__}: {exc}"
        record["traceback"] = traceback.format_exc()
    if record["error"] is not None:
        record.update(result=None, converged=None, netcdf=None)
    record["warnings"] = sorted({f"{w.category.__name__}: {w.message}" for w in caught})
    record["elapsed_s"] = time.perf_counter() - t0
    _write_record(task, record)
    return record


def _failure_record(task: AnalysisTask, error: str) -> dict[str, Any]:
    """A record made by the driver for a task without one of its own (not run, worker died)."""
    return _base_record(task) | {"worker": None, "error": error}


def read_record(task: AnalysisTask) -> dict[str, Any] | None:
    """The task's JSON record in the results folder, or ``None`` if missing or unreadable."""
    try:
        record = json.loads(task.record_path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) else None


def _reusable(task: AnalysisTask, record: Mapping[str, Any] | None) -> bool:
    """Whether a record is a finished, successful analysis of exactly this request."""
    return bool(
        record is not None
        and record.get("schema") == RECORD_SCHEMA
        and record.get("fingerprint") == task.fingerprint
        and record.get("error") is None
        and record.get("netcdf")
        and (Path(task.out_dir) / record["netcdf"]).is_file()
    )
