r"""Cohort runs: every muscle state of a manifest, on local processes or a Dask cluster.

A study lists its taps in a manifest, ``MANIFEST.csv``, one tap file per row::

    subject,muscle,side,session,state,file
    S01,gastrocnemius,L,2024-05-01,relaxed,S01/gm_L/relaxed_01.csv
    S01,gastrocnemius,L,2024-05-01,tensed,S01/gm_L/tensed_01.csv
    ...

``file`` is relative to the manifest's folder (or absolute), ``state`` is ``relaxed``
or ``tensed``, ``side`` may be empty; other columns are ignored; blank lines and
lines starting with ``#`` are skipped. The rows of one ``(subject, muscle, side,
session)`` form one *analysis*: the muscle-state posterior of its relaxed with its
tensed taps (:func:`~bayesmuscle.inference.state.analyze_state`).

One function, two executors
    The work of an analysis is :func:`run_analysis`, a top-level function of one
    picklable :class:`AnalysisTask` (file paths, model, seed, sampler settings,
    output folder). It reads the taps, runs the analysis, writes the netCDF
    posterior and a small JSON record, and returns the record (a plain dict); it
    never raises for a bad analysis (the error is in the record). :func:`run_batch`
    hands the tasks to a local :class:`concurrent.futures.ProcessPoolExecutor`
    (default) or to a ``dask.distributed`` cluster (``scheduler=``); nothing else
    changes. Workers run one analysis at a time, single-threaded for BLAS:
    ``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS`` and ``MKL_NUM_THREADS`` are set to
    1 in the environment the local workers are started with (so the 'spawn' and
    'forkserver' start methods import NumPy with them), and again by the worker
    initializer (with ``threadpoolctl``, if installed, also limiting libraries
    already loaded, as after 'fork'). Dask's nanny sets the same variables
    (``distributed.nanny.pre-spawn-environ``). With Dask, the tap files and the
    results folder must be reachable by the workers under the same paths (a
    shared file system).

Seeds
    Analysis ``(subject, muscle, side, session)`` gets the integer seed

    .. math:: s = \lfloor \mathrm{SeedSequence}([s_0, w_1, \dots, w_8])
              .\mathrm{generate\_state}(1, \mathrm{uint64}) / 2 \rfloor

    where :math:`s_0` is the batch seed and :math:`w_1..w_8` the eight
    little-endian 32-bit words of the SHA-256 of ``subject``, ``muscle``, ``side``,
    ``session`` joined by ``\x1f`` (:func:`analysis_seed`). It depends on nothing
    else, so the same batch seed gives the same numbers whichever executor ran the
    analysis, on how many workers, in whatever order, and whether it ran in the
    first pass or after a resume. ``analyze_state(..., rng=s)`` on the same taps
    reproduces an analysis on its own.

Results folder
    ``RESULTS_DIR/analyses/<stem>.nc`` (the posterior,
    :func:`~bayesmuscle.inference.state.save_state_result`) and
    ``RESULTS_DIR/analyses/<stem>.json`` (the record) per analysis, ``<stem>``
    made of the analysis' names, model and a hash of its key;
    ``RESULTS_DIR/results.csv`` (and ``results.parquet`` if :mod:`pyarrow` is
    importable), one row per analysis in manifest order (:data:`RESULT_COLUMNS`),
    rebuilt from the records at the end of every run.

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

Failures
    An analysis that fails (a manifest group without tensed taps, fewer than two
    usable taps of a state, any exception inside the analysis, a worker that died)
    gets a record with its ``error`` (and a row in the table); the others go on.
    Tap files that cannot be read are left out like taps that cannot be analysed,
    and listed in ``rejected``.

Store (``db=``)
    With a store (:mod:`bayesmuscle.store`, created if missing), every finished
    analysis is also added to it (:func:`~bayesmuscle.store.add_session`, given the
    posterior just computed instead of recomputing it; the manifest's ``session``
    must then be an ISO 8601 timestamp and ``side`` L/R/left/right or empty). An
    analysis missing from the results folder but found in the store (same session,
    muscle, model, seed and tap files) is taken from the store instead of being
    recomputed. A failed store addition is recorded as ``db_error`` (the analysis
    itself is kept and is not recomputed) and retried on the next run.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import difflib
import hashlib
import json
import math
import os
import re
import socket
import sys
import time
import traceback
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ._json import jsonable
from ._parallel import BLAS_THREAD_VARIABLES, START_METHODS, cores, limit_threads, local_pool
from ._random import labelled_seed
from ._version import __version__
from .errors import InputError
from .inference import state as _state
from .inference.sampling import SamplerConfig
from .recording import (
    DEFAULT_TAP_DURATION_S,
    atomic_write_text,
    data_lines,
    header_error,
    read_tap_csv,
    read_text,
)

__all__ = [
    "BLAS_THREAD_VARIABLES",
    "MANIFEST_COLUMNS",
    "RECORD_SCHEMA",
    "RESULT_COLUMNS",
    "STATES",
    "AnalysisTask",
    "BatchSummary",
    "ManifestRow",
    "analysis_seed",
    "plan_batch",
    "read_manifest",
    "read_record",
    "results_table",
    "run_analysis",
    "run_batch",
    "write_results",
]

#: Columns a manifest must have (others are ignored).
MANIFEST_COLUMNS = ("subject", "muscle", "side", "session", "state", "file")
#: Tap states of a manifest.
STATES = ("relaxed", "tensed")
#: Environment variables set to 1 in workers (single-threaded BLAS / OpenMP).
#: Version of the JSON record written per analysis.
RECORD_SCHEMA = 1

_KEY = ("subject", "muscle", "side", "session")
_ANALYSES = "analyses"
#: Summaries in the table: (column prefix, path into ``StateResult.to_dict()``).
_SUMMARY_COLUMNS = (
    ("Pi_d", ("Pi_d",)),
    ("Pi_T", ("Pi_T",)),
    ("Pi_T_decrement", ("Pi_T_decrement",)),
    ("Pi_T_frequency", ("Pi_T_frequency",)),
    ("r_alpha", ("r_alpha",)),
    ("beta_relaxed", ("relaxed", "beta")),
    ("f_hz_relaxed", ("relaxed", "f_hz")),
    ("beta_tensed", ("tensed", "beta")),
    ("f_hz_tensed", ("tensed", "f_hz")),
)
_STATS = ("mean", "sd", "hdi95_low", "hdi95_high")


def _summary_columns(prefix: str) -> list[str]:
    return [f"{prefix}_{s}" for s in _STATS]


#: Columns of ``results.csv``: the issue's columns first, then the extras. Summaries
#: are posterior mean, sd and 95 % HDI; ``Pi_*`` and ``r_alpha`` dimensionless,
#: ``beta_*`` dimensionless, ``f_hz_*`` [Hz]; ``elapsed_s`` [s] is the analysis'
#: wall time in its worker.
RESULT_COLUMNS: tuple[str, ...] = (
    *_KEY,
    "model",
    *_summary_columns("Pi_d"),
    *_summary_columns("Pi_T"),
    "converged",
    "error",
    *(c for prefix, _ in _SUMMARY_COLUMNS[2:] for c in _summary_columns(prefix)),
    "ess_bulk_min",
    "rhat_max",
    "n_taps_relaxed",
    "n_taps_tensed",
    "n_rejected",
    "rejected",
    "seed",
    "netcdf",
    "elapsed_s",
    "db_analysis_id",
    "db_error",
)


# ---------------------------------------------------------------------------
# manifest
# ---------------------------------------------------------------------------


class ManifestRow(NamedTuple):
    """One tap of a manifest.

    Attributes
    ----------
    line : int
        1-based line number in the manifest.
    subject, muscle, side, session : str
        The analysis the tap belongs to (stripped; ``side`` may be empty).
    state : str
        ``"relaxed"`` or ``"tensed"``.
    file : str
        The file as written in the manifest.
    path : pathlib.Path
        The file resolved against the manifest's folder (absolute).
    """

    line: int
    subject: str
    muscle: str
    side: str
    session: str
    state: str
    file: str
    path: Path


def _listing(items: Sequence[str], limit: int = 20) -> str:
    shown = "; ".join(items[:limit])
    return shown + (f"; and {len(items) - limit} more" if len(items) > limit else "")


def read_manifest(path: str | os.PathLike[str]) -> tuple[ManifestRow, ...]:
    """Read and validate a batch manifest (module docstring for the format).

    Parameters
    ----------
    path : str or path-like
        ``MANIFEST.csv`` with the columns :data:`MANIFEST_COLUMNS` (any order, case
        insensitive, extra columns ignored).

    Returns
    -------
    tuple of ManifestRow
        In file order.

    Raises
    ------
    InputError
        For a missing, empty or binary file, missing columns (with suggestions for
        misspelt ones), a manifest without rows, a row with the wrong number of
        cells or an empty subject, muscle, session, state or file, an unknown state,
        a file listed twice, and tap files that do not exist (all of them listed,
        with their lines).
    """
    where = str(path)
    text = read_text(path, "a batch manifest")
    lines = data_lines(text)
    if not lines:
        raise InputError(
            where,
            "the file has no header or rows",
            f"give a CSV with the header {','.join(MANIFEST_COLUMNS)}",
        )
    header = [h.strip().lower() for h in next(csv.reader([lines[0][1]]))]
    if any(c not in header for c in MANIFEST_COLUMNS):
        raise header_error(where, header, MANIFEST_COLUMNS)
    col = {name: header.index(name) for name in MANIFEST_COLUMNS}
    if len(lines) == 1:
        raise InputError(
            where,
            "the manifest lists no taps (header only)",
            "add one row per tap file: " + ",".join(MANIFEST_COLUMNS),
        )
    base = Path(path).resolve().parent
    rows: list[ManifestRow] = []
    bad_states: list[str] = []
    for lineno, line in lines[1:]:
        cells = next(csv.reader([line]))
        if len(cells) != len(header):
            raise InputError(
                f"{where} line {lineno}",
                f"expected {len(header)} comma-separated cells, found {len(cells)}",
                "give one value per column (quote values that contain commas)",
            )
        value = {name: cells[i].strip() for name, i in col.items()}
        for name in ("subject", "muscle", "session", "state", "file"):
            if not value[name]:
                raise InputError(
                    f"{where} line {lineno}",
                    f"the {name} is empty",
                    f"fill in the {name} of every row",
                )
        state = value["state"].lower()
        if state not in STATES:
            close = difflib.get_close_matches(state, STATES, n=1, cutoff=0.5)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            bad_states.append(f"line {lineno}: {value['state']!r}{hint}")
        file_path = Path(value["file"]).expanduser()
        if not file_path.is_absolute():
            file_path = base / file_path
        rows.append(
            ManifestRow(
                lineno,
                value["subject"],
                value["muscle"],
                value["side"],
                value["session"],
                state,
                value["file"],
                Path(os.path.normpath(file_path)),
            )
        )
    if bad_states:
        raise InputError(
            where,
            f"unknown state(s): {_listing(bad_states)}",
            "give the state of each tap as relaxed or tensed",
        )
    seen: dict[Path, int] = {}
    for r in rows:
        if r.path in seen:
            raise InputError(
                f"{where} line {r.line}",
                f"the file {r.file} is already listed on line {seen[r.path]}",
                "list every tap file once",
            )
        seen[r.path] = r.line
    missing = [f"line {r.line}: {r.file}" for r in rows if not r.path.is_file()]
    if missing:
        raise InputError(
            where,
            f"{len(missing)} tap file(s) not found: {_listing(missing)}",
            f"check the paths (relative paths are relative to {base})",
        )
    return tuple(rows)


# ---------------------------------------------------------------------------
# tasks
# ---------------------------------------------------------------------------


def analysis_seed(base_seed: int, subject: str, muscle: str, side: str, session: str) -> int:
    r"""The seed of one analysis, from the batch seed and the analysis' names.

    :math:`\lfloor \mathrm{SeedSequence}([s_0, w_1..w_8]).\mathrm{generate\_state}(1,
    \mathrm{uint64})_0 / 2\rfloor` with :math:`w_i` the little-endian 32-bit words of
    ``sha256("\x1f".join((subject, muscle, side, session)))`` (module docstring).

    Parameters
    ----------
    base_seed : int
        The batch seed (non-negative).
    subject, muscle, side, session : str
        The analysis' names as in the manifest (stripped).

    Returns
    -------
    int
        A seed in ``[0, 2**63)``, for ``analyze_state(..., rng=seed)``.
    """
    return labelled_seed(base_seed, subject, muscle, side, session)


@dataclasses.dataclass(frozen=True)
class AnalysisTask:
    """Everything one analysis needs, picklable (for process pools and Dask).

    Attributes
    ----------
    subject, muscle, side, session : str
    relaxed, tensed : tuple of str
        Absolute paths of the tap files.
    labels : tuple of (str, str)
        ``(absolute path, file as named in the manifest)`` of every tap (for
        messages and the table).
    lines : tuple of int
        Manifest lines of the taps.
    model : str
        ``"joint"``, ``"shared"`` or ``"decrement"``.
    seed : int
        The analysis' seed (:func:`analysis_seed`).
    base_seed : int
        The batch seed it was derived from.
    config : SamplerConfig
        emcee settings (progress bars off).
    tap_duration_s : float
        Duration of the tap force [s] for reading the files.
    out_dir : str
        The results folder (absolute).
    stem : str
        File name stem of the analysis' netCDF and JSON record.
    fingerprint : str
        SHA-256 of the request (files as named, model, seeds, settings); a record
        with another fingerprint is recomputed.
    """

    subject: str
    muscle: str
    side: str
    session: str
    relaxed: tuple[str, ...]
    tensed: tuple[str, ...]
    labels: tuple[tuple[str, str], ...]
    lines: tuple[int, ...]
    model: str
    seed: int
    base_seed: int
    config: SamplerConfig
    tap_duration_s: float
    out_dir: str
    stem: str
    fingerprint: str

    def __post_init__(self) -> None:
        if self.model not in _state.MODELS:
            raise ValueError(f"model must be one of {', '.join(_state.MODELS)}")
        if not (0 <= self.seed < 2**63 and self.base_seed >= 0):
            raise ValueError("seeds must be non-negative (the analysis seed below 2**63)")
        if not (self.tap_duration_s > 0 and self.stem and Path(self.out_dir).is_absolute()):
            raise ValueError("need a positive tap duration, a stem and an absolute out_dir")
        if dict(self.labels).keys() != {*self.relaxed, *self.tensed}:
            raise ValueError("labels must name exactly the relaxed and tensed files")

    @property
    def key(self) -> tuple[str, str, str, str]:
        """``(subject, muscle, side, session)``."""
        return (self.subject, self.muscle, self.side, self.session)

    @property
    def name(self) -> str:
        """A readable name: ``subject muscle side session``."""
        return " ".join(x for x in self.key if x)

    @property
    def netcdf_path(self) -> Path:
        """Where the posterior is written."""
        return Path(self.out_dir) / _ANALYSES / f"{self.stem}.nc"

    @property
    def record_path(self) -> Path:
        """Where the JSON record is written."""
        return Path(self.out_dir) / _ANALYSES / f"{self.stem}.json"

    def label(self, path: str) -> str:
        """The file as named in the manifest (the path itself if unknown)."""
        return dict(self.labels).get(path, path)


def _safe(text: str, limit: int = 40) -> str:
    return re.sub(r"[^A-Za-z0-9.+-]+", "-", text).strip("-.")[:limit] or "x"


def _stem(key: Sequence[str], model: str) -> str:
    digest = hashlib.sha256("\x1f".join(key).encode("utf-8")).hexdigest()[:10]
    return "_".join([*(_safe(k) for k in key if k), model, digest])


def _check_model(model: str) -> None:
    if model not in _state.MODELS:
        raise InputError(
            "model", f"{model!r} is not a model", f"give one of {', '.join(_state.MODELS)}"
        )


def _check_seed(seed: Any) -> int:
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise InputError("seed", f"{seed!r} is not a non-negative integer", "give e.g. --seed 0")
    return int(seed)


def plan_batch(
    rows: Sequence[ManifestRow],
    out_dir: str | os.PathLike[str],
    *,
    model: str = "joint",
    seed: int = 0,
    config: SamplerConfig | None = None,
    tap_duration_s: float = DEFAULT_TAP_DURATION_S,
) -> list[AnalysisTask]:
    """Group manifest rows into analyses, one per ``(subject, muscle, side, session)``.

    Parameters
    ----------
    rows : sequence of ManifestRow
        From :func:`read_manifest`.
    out_dir : str or path-like
        The results folder.
    model : {"joint", "shared", "decrement"}, default "joint"
    seed : int, default 0
        The batch seed; each analysis gets :func:`analysis_seed` of it.
    config : SamplerConfig, optional
        emcee settings (default
        :data:`~bayesmuscle.inference.state.STATE_SAMPLER_CONFIG`); progress bars are
        turned off.
    tap_duration_s : float, default 0.015
        Duration of the tap force [s].

    Returns
    -------
    list of AnalysisTask
        In order of each analysis' first row; taps in manifest order.
    """
    _check_model(model)
    seed = _check_seed(seed)
    if not (tap_duration_s > 0 and math.isfinite(tap_duration_s)):
        raise InputError(
            "tap duration",
            f"{tap_duration_s!r} is not a positive duration",
            "give the tap duration in seconds, e.g. 0.015",
        )
    cfg = config if config is not None else _state.STATE_SAMPLER_CONFIG
    cfg = dataclasses.replace(cfg, progress=False)
    cfg_dict = dataclasses.asdict(cfg)
    out = str(Path(out_dir).resolve())
    groups: dict[tuple[str, ...], list[ManifestRow]] = {}
    for r in rows:
        groups.setdefault((r.subject, r.muscle, r.side, r.session), []).append(r)
    tasks = []
    for key, members in groups.items():
        request = {
            "key": list(key),
            "model": model,
            "base_seed": seed,
            "relaxed": [r.file for r in members if r.state == "relaxed"],
            "tensed": [r.file for r in members if r.state == "tensed"],
            "config": cfg_dict,
            "tap_duration_s": float(tap_duration_s),
        }
        fingerprint = hashlib.sha256(json.dumps(request, sort_keys=True).encode()).hexdigest()
        tasks.append(
            AnalysisTask(
                *key,
                relaxed=tuple(str(r.path) for r in members if r.state == "relaxed"),
                tensed=tuple(str(r.path) for r in members if r.state == "tensed"),
                labels=tuple((str(r.path), r.file) for r in members),
                lines=tuple(r.line for r in members),
                model=model,
                seed=analysis_seed(seed, *key),
                base_seed=seed,
                config=cfg,
                tap_duration_s=float(tap_duration_s),
                out_dir=out,
                stem=_stem(key, model),
                fingerprint=fingerprint,
            )
        )
    return tasks


# ---------------------------------------------------------------------------
# one analysis (runs in a worker)
# ---------------------------------------------------------------------------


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


def _init_worker() -> None:
    """Initializer of local workers: single-threaded BLAS/OpenMP, heavy imports done.

    :func:`bayesmuscle._parallel.limit_threads`, then emcee and ArviZ are imported,
    so that the first analysis' ``elapsed_s`` is not inflated by them.
    """
    limit_threads()
    import emcee  # noqa: F401

    _state.arviz()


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
                model=task.model,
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


# ---------------------------------------------------------------------------
# results table
# ---------------------------------------------------------------------------


def _get(d: Mapping[str, Any] | None, path: Sequence[str]) -> Any:
    for k in path:
        if not isinstance(d, Mapping):
            return None
        d = d.get(k)
    return d


def _row(record: Mapping[str, Any]) -> dict[str, Any]:
    nan = math.nan
    row: dict[str, Any] = {k: record.get(k) for k in (*_KEY, "model")}
    result = record.get("result")
    for prefix, path in _SUMMARY_COLUMNS:
        s = _get(result, path)
        lo, hi = s["hdi95"] if s else (None, None)
        for stat, v in zip(_STATS, (_get(s, ("mean",)), _get(s, ("sd",)), lo, hi), strict=True):
            row[f"{prefix}_{stat}"] = nan if v is None else float(v)
    diag = _get(result, ("diagnostics",)) or {}
    rejected = record.get("rejected") or []
    db = record.get("db") or {}
    row.update(
        {
            "converged": record.get("converged"),
            "error": record.get("error"),
            "ess_bulk_min": diag.get("ess_bulk_min"),
            "rhat_max": diag.get("rhat_max"),
            "n_taps_relaxed": record.get("n_taps_relaxed"),
            "n_taps_tensed": record.get("n_taps_tensed"),
            "n_rejected": len(rejected),
            "rejected": "; ".join(f"{r['file']}: {r['error']}" for r in rejected) or None,
            "seed": record.get("seed"),
            "netcdf": record.get("netcdf"),
            "elapsed_s": record.get("elapsed_s"),
            "db_analysis_id": db.get("analysis_id"),
            "db_error": record.get("db_error"),
        }
    )
    return row


def results_table(records: Sequence[Mapping[str, Any]]):
    """The tidy results table, one row per analysis record.

    Parameters
    ----------
    records : sequence of dict
        Records of :func:`run_analysis` (or :func:`read_record`).

    Returns
    -------
    pandas.DataFrame
        Columns :data:`RESULT_COLUMNS`; a failed analysis has ``error`` set, NaN
        summaries and ``converged`` missing.
    """
    import pandas as pd

    df = pd.DataFrame([_row(r) for r in records], columns=list(RESULT_COLUMNS))
    for c in ("n_taps_relaxed", "n_taps_tensed", "n_rejected", "seed", "db_analysis_id"):
        df[c] = df[c].astype("Int64")
    for c in ("ess_bulk_min", "rhat_max", "elapsed_s"):
        df[c] = pd.to_numeric(df[c], errors="coerce").astype(float)
    df["converged"] = df["converged"].astype("boolean")
    for c in (*_KEY, "model", "error", "rejected", "netcdf", "db_error"):
        df[c] = df[c].astype("string")
    return df


def _have_pyarrow() -> bool:
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return False
    return True


def write_results(out_dir: str | os.PathLike[str], records: Sequence[Mapping[str, Any]]):
    """Write ``results.csv`` (and ``results.parquet`` with pyarrow), atomically.

    Parameters
    ----------
    out_dir : str or path-like
        The results folder.
    records : sequence of dict
        One per analysis, in table order.

    Returns
    -------
    (pathlib.Path, pathlib.Path or None)
        The CSV and the Parquet file (``None`` without pyarrow).
    """
    out = Path(out_dir)
    df = results_table(records)
    csv_path = out / "results.csv"
    atomic_write_text(csv_path, df.to_csv(index=False))
    if not _have_pyarrow():
        return csv_path, None
    pq_path = out / "results.parquet"
    tmp = out / f".{pq_path.name}.{os.getpid()}.tmp"
    try:
        df.to_parquet(tmp, index=False)
        os.replace(tmp, pq_path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
    return csv_path, pq_path


# ---------------------------------------------------------------------------
# store adapter
# ---------------------------------------------------------------------------


class _Store:
    """The one place batch talks to :mod:`bayesmuscle.store` (its public API only).

    Runs in the driver process: SQLite in WAL mode needs a local file system, which
    Dask workers may not share.
    """

    def __init__(self, db: str | os.PathLike[str], tasks: Sequence[AnalysisTask]) -> None:
        from . import store  # imported only when a store is used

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
                self.db, task.subject, task.muscle, side=task.side, model=task.model,
                source="taps",
            )  # fmt: skip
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


# ---------------------------------------------------------------------------
# executors
# ---------------------------------------------------------------------------


class _Executor(NamedTuple):
    submit: Callable[[AnalysisTask], Any]
    as_completed: Callable[[Sequence[Any]], Iterator[Any]]
    description: str


@contextlib.contextmanager
def _executor(workers: int | None, scheduler: Any, start_method: str, n_tasks: int):
    """The executor of a batch: a local process pool or a dask.distributed client."""
    if scheduler is None:
        from concurrent.futures import as_completed

        n = max(1, min(workers or cores(), n_tasks))
        with local_pool(n, start_method, _init_worker) as pool:
            yield _Executor(
                lambda t: pool.submit(run_analysis, t),
                as_completed,
                f"{n} local worker process{'es' if n > 1 else ''}",
            )
        return
    try:
        import distributed
    except ImportError:
        raise InputError(
            "--scheduler",
            "needs dask.distributed, which is not installed",
            "install it (pip install 'bayesmuscle[dask]') or run without --scheduler",
        ) from None
    own = isinstance(scheduler, str)
    if own:
        try:
            client = distributed.Client(scheduler)  # timeout: distributed.comm.timeouts.connect
        except (OSError, TimeoutError, ValueError) as exc:
            raise InputError(
                "--scheduler",
                f"cannot connect to {scheduler} ({exc})",
                "check the address (tcp://HOST:PORT) and that the scheduler runs",
            ) from None
    else:
        client = scheduler
    submitted: list[Any] = []

    def submit(task: AnalysisTask):
        submitted.append(client.submit(run_analysis, task, pure=False))
        return submitted[-1]

    address = getattr(getattr(client, "scheduler", None), "address", scheduler)
    try:
        yield _Executor(submit, distributed.as_completed, f"dask scheduler {address}")
    except BaseException:
        client.cancel(submitted)
        raise
    finally:
        if own:
            client.close()


# ---------------------------------------------------------------------------
# the batch
# ---------------------------------------------------------------------------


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


def _progress_bar(show: bool, total: int, skipped: int):
    from tqdm.auto import tqdm

    return tqdm(
        total=total,
        desc=f"batch ({skipped} skipped)",
        unit="analysis",
        disable=not show,
        file=sys.stderr,
        dynamic_ncols=True,
    )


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
) -> BatchSummary:
    """Analyse every muscle state of a manifest; resumable (module docstring).

    Parameters
    ----------
    manifest : str or path-like
        ``MANIFEST.csv`` (:func:`read_manifest`).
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

    Returns
    -------
    BatchSummary

    Raises
    ------
    InputError
        For a bad manifest (:func:`read_manifest`), model, seed, worker count, both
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
    _check_model(model)
    seed = _check_seed(seed)
    rows = read_manifest(manifest)
    tasks = plan_batch(
        rows, out_dir, model=model, seed=seed, config=config, tap_duration_s=tap_duration_s
    )
    out = Path(tasks[0].out_dir)
    folder = out / _ANALYSES
    folder.mkdir(parents=True, exist_ok=True)
    _remove_stale_temporaries(folder)
    store = _Store(db, tasks) if db is not None else None

    records: dict[int, dict[str, Any]] = {}
    todo: list[int] = []
    status: dict[int, str] = {}
    for i, task in enumerate(tasks):
        record = read_record(task)
        if _reusable(task, record):
            records[i], status[i] = record, "skipped"
            continue
        found = store.find(task) if store is not None else None
        if found is not None:
            result, analysis_id = found
            record = _base_record(task)
            _state.save_state_result(result, task.netcdf_path)
            _fill_from_result(record, task, result)
            record.update(
                worker=None,
                db={
                    "path": str(store.db),
                    "analysis_id": analysis_id,
                    "status": "taken from the store",
                },
            )
            _write_record(task, record)
            records[i], status[i] = record, "skipped"
            continue
        todo.append(i)

    def finish(i: int, record: dict[str, Any]) -> None:
        task = tasks[i]
        if store is not None and record.get("error") is None and not store.recorded(record):
            try:
                record["db"], record["db_error"] = store.add(task, record), None
            except Exception as exc:  # a store problem must not stop the batch
                record["db_error"] = f"{type(exc).__name__}: {exc}"
            _write_record(task, record)
        records[i] = record

    for i in list(records):  # all skipped so far: add them to the store if needed
        finish(i, records[i])

    show = sys.stderr.isatty() if progress is None else bool(progress)
    description = "nothing to run"
    try:
        if todo:
            with (
                _executor(workers, scheduler, start_method, len(todo)) as ex,
                _progress_bar(show, len(todo), len(tasks) - len(todo)) as bar,
            ):
                description = ex.description
                futures: dict[Any, int] = {}
                for i in todo:
                    futures[ex.submit(tasks[i])] = i
                n_failed = 0
                for fut in ex.as_completed(list(futures)):
                    i = futures[fut]
                    try:
                        record = fut.result()
                    except Exception as exc:  # worker died, cancelled, not importable, ...
                        record = _failure_record(
                            tasks[i],
                            f"{type(exc).__name__}: {exc} (the worker failed outside the "
                            "analysis; rerun the batch to retry)",
                        )
                        _write_record(tasks[i], record)
                    finish(i, record)
                    status[i] = "failed" if record.get("error") else "done"
                    n_failed += record.get("error") is not None
                    bar.set_postfix(failed=n_failed, refresh=False)
                    bar.update(1)
    finally:
        table = [records[i] if i in records else _latest_record(t) for i, t in enumerate(tasks)]
        csv_path, pq_path = write_results(out, table)

    failures = tuple(
        (tasks[i].name, r.get("error") or f"store: {r.get('db_error')}")
        for i, r in enumerate(table)
        if r.get("error") or r.get("db_error")
    )
    n_skipped = sum(s == "skipped" for s in status.values())
    return BatchSummary(
        n_analyses=len(tasks),
        n_done=sum(1 for i, s in status.items() if s == "done" and not table[i].get("db_error")),
        n_skipped=sum(
            1 for i, s in status.items() if s == "skipped" and not table[i].get("db_error")
        ),
        n_failed=len(failures),
        failures=failures,
        results_csv=csv_path,
        results_parquet=pq_path,
        elapsed_s=time.perf_counter() - t0,
        executor=description if todo else f"nothing to run ({n_skipped} skipped)",
        records=tuple(table),
    )
