r"""The results table of a batch: one row per analysis, as CSV and Parquet.

Why a module of its own: ``results.csv`` is a file format other people's scripts
read (its columns, :data:`RESULT_COLUMNS`, are kept, new ones added at the end,
and a renamed one is listed in ``CHANGELOG.md``); it is rebuilt from the records
alone.

Results folder
    ``RESULTS_DIR/analyses/<stem>.nc`` (the posterior,
    :func:`~bayesmuscle.inference.state.save_state_result`) and
    ``RESULTS_DIR/analyses/<stem>.json`` (the record) per analysis, ``<stem>``
    made of the analysis' names, model and a hash of its key;
    ``RESULTS_DIR/results.csv`` (and ``results.parquet`` if :mod:`pyarrow` is
    importable), one row per analysis in manifest order (:data:`RESULT_COLUMNS`),
    rebuilt from the records at the end of every run.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from .._io import atomic_path, atomic_write_text, spreadsheet_safe_frame
from ..vocabulary import STATE_SUMMARY_COLUMNS, flatten_summaries, summary_columns
from .tasks import _KEY

__all__ = ["RESULT_COLUMNS", "results_table", "write_results"]

#: Columns of ``results.csv``: the key, the model, ``Pi_d``, ``Pi_T``, ``converged``
#: and ``error`` first, then the extras. Summaries are posterior mean, sd and 95 % HDI
#: (:data:`~bayesmuscle.vocabulary.STATE_SUMMARY_COLUMNS`): ``Pi_*`` and ``r_alpha``
#: dimensionless, ``beta_0`` and ``beta`` (relaxed, tensed) dimensionless,
#: ``f0_hz`` and ``f_hz`` (relaxed, tensed) [Hz]; ``elapsed_s`` [s] is the analysis'
#: wall time in its worker.
RESULT_COLUMNS: tuple[str, ...] = (
    *_KEY,
    "model",
    *summary_columns("Pi_d"),
    *summary_columns("Pi_T"),
    "converged",
    "error",
    *(c for prefix, _ in STATE_SUMMARY_COLUMNS[2:] for c in summary_columns(prefix)),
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


def _get(d: Mapping[str, Any] | None, path: Sequence[str]) -> Any:
    for k in path:
        if not isinstance(d, Mapping):
            return None
        d = d.get(k)
    return d


def _row(record: Mapping[str, Any]) -> dict[str, Any]:
    row: dict[str, Any] = {k: record.get(k) for k in (*_KEY, "model")}
    result = record.get("result")
    row.update(flatten_summaries(result or {}, missing=math.nan))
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

    The CSV's text cells are spreadsheet-safe (a leading ``'`` before ``=``, ``+``,
    ``-``, ``@``: :func:`bayesmuscle._io.spreadsheet_safe_frame`); Parquet keeps
    the text as it is.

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
    atomic_write_text(csv_path, spreadsheet_safe_frame(df).to_csv(index=False))
    if not _have_pyarrow():
        return csv_path, None
    pq_path = out / "results.parquet"
    with atomic_path(pq_path) as tmp:
        df.to_parquet(tmp, index=False)
    return csv_path, pq_path
