"""A tidy CSV of every analysis in a store, one row per analysis.

Why a module of its own: the CSV is a file format other people's scripts read
(its columns, :data:`STORE_CSV_COLUMNS`, are kept, new ones added at the end, and a
renamed one is listed in ``CHANGELOG.md``); it is made from the stored JSON
summaries without reading any posterior file.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import sqlite3
from pathlib import Path
from typing import Any, NamedTuple

from .._io import spreadsheet_safe
from ..errors import InputError
from ..recording import atomic_write_text
from ..vocabulary import STATE_SUMMARY_COLUMNS, flatten_summaries, summary_columns
from .connection import _open
from .names import _condition_label, _time_key
from .queries import _analysis_table
from .schema import SOURCES

__all__ = ["EXPORT_COLUMNS", "STORE_CSV_COLUMNS", "ExportResult", "export_csv"]


#: Columns of :func:`export_csv`, one row per analysis.
STORE_CSV_COLUMNS: tuple[str, ...] = (
    "subject",
    "muscle",
    "side",
    "session",
    "notes",
    "analysis_id",
    "model",
    "seed",
    "package_version",
    "created",
    "converged",
    "n_taps_relaxed",
    "n_taps_tensed",
    "n_rejected",
    *(c for prefix, _ in STATE_SUMMARY_COLUMNS for c in summary_columns(prefix)),
    "ess_bulk_min",
    "rhat_max",
    "posterior_path",
    "source",
    "reference",
    "loaded",
    "Pi_T_device",
    "export_path",
    "export_sha256",
)

#: The former name of :data:`STORE_CSV_COLUMNS` (kept for scripts that import it;
#: :data:`bayesmuscle.recording.DEVICE_EXPORT_COLUMNS` is the device export's header).
EXPORT_COLUMNS = STORE_CSV_COLUMNS


class ExportResult(NamedTuple):
    """The CSV written by :func:`export_csv` and its number of rows (analyses)."""

    path: Path
    n_rows: int


def _export_row(r: sqlite3.Row, source: str) -> dict[str, Any]:
    s = json.loads(r["summaries"])
    device = source != SOURCES[0]
    row: dict[str, Any] = {
        "subject": r["subject"],
        "muscle": r["muscle"],
        "side": r["side"],
        "session": r["timestamp"],
        "notes": r["notes"],
        "analysis_id": r["id"],
        "model": r["model"],
        "seed": r["seed"],
        "package_version": r["package_version"],
        "created": r["created"],
        "converged": bool(r["converged"]),
        "n_taps_relaxed": s.get("relaxed", {}).get("n_taps"),
        "n_taps_tensed": s.get("tensed", {}).get("n_taps"),
        "n_rejected": len(s.get("rejected", [])),
        "ess_bulk_min": s.get("diagnostics", {}).get("ess_bulk_min"),
        "rhat_max": s.get("diagnostics", {}).get("rhat_max"),
        "posterior_path": r["posterior_path"],
        "source": source,
        "reference": _condition_label(r["reference_state"], r["reference_pattern"])
        if device
        else None,
        "loaded": _condition_label(r["loaded_state"], r["loaded_pattern"]) if device else None,
        "Pi_T_device": r["pi_t_device"] if device else None,
        "export_path": r["export_path"] if device else None,
        "export_sha256": r["export_sha256"] if device else None,
    }
    row.update(flatten_summaries(s))
    return row


def export_csv(db: str | os.PathLike[str], out: str | os.PathLike[str]) -> ExportResult:
    """Write every analysis as one row of a tidy CSV (:data:`STORE_CSV_COLUMNS`).

    Tap analyses and device-export analyses (``source`` ``"taps"`` or ``"device
    export"``; ``analysis_id`` is the row of ``analyses`` or ``device_analyses``);
    ``reference``, ``loaded`` (``"State / Pattern"``), ``Pi_T_device`` (the
    device-style ``Pi_T`` from the mean decrements), ``export_path`` and
    ``export_sha256`` are those of device exports (empty for taps); for a device
    export ``n_taps_relaxed``/``n_taps_tensed`` are the reference/loaded taps used.
    Rows are sorted by subject, muscle, side, session time, source and analysis id;
    empty cells are missing values (``r_alpha`` of the shared model, a muscle
    without a side). The file is written atomically; text cells that a spreadsheet
    would take for a formula get a leading ``'``
    (:func:`bayesmuscle._io.spreadsheet_safe`).

    Parameters
    ----------
    db : str or path-like
    out : str or path-like
        The CSV file.

    Returns
    -------
    ExportResult
    """
    with _open(db) as conn:
        conn.row_factory = sqlite3.Row
        rows = []
        for source in SOURCES:
            rows += [
                (source, r)
                for r in conn.execute(
                    f"SELECT a.*, su.name AS subject, mu.name AS muscle, mu.side AS side, "
                    f"s.timestamp, s.notes FROM {_analysis_table(source)} a JOIN sessions s ON "
                    "s.id = a.session_id JOIN subjects su ON su.id = s.subject_id "
                    "JOIN muscles mu ON mu.id = a.muscle_id"
                )
            ]
        rows.sort(
            key=lambda x: (
                x[1]["subject"],
                x[1]["muscle"],
                x[1]["side"],
                _time_key(x[1]["timestamp"]),
                SOURCES.index(x[0]),
                x[1]["id"],
            )
        )
        table = [_export_row(r, source) for source, r in rows]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=STORE_CSV_COLUMNS, lineterminator="\n")
    writer.writeheader()
    for row in table:
        writer.writerow({k: _csv_cell(v) for k, v in row.items()})
    p = Path(out)
    try:
        atomic_write_text(p, buf.getvalue())
    except OSError as exc:
        raise InputError(
            str(p), f"cannot be written ({exc.strerror})", "give a writable path"
        ) from None
    return ExportResult(p, len(table))


def _csv_cell(v: Any) -> Any:
    """A cell of the CSV: empty for missing, floats in full, text spreadsheet-safe."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    if isinstance(v, float):
        return repr(v)
    return spreadsheet_safe(v)
