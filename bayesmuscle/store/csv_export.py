"""A tidy CSV of every analysis in a store, one row per analysis.

Why a module of its own: the CSV is a file format other people's scripts read
(its columns, :data:`EXPORT_COLUMNS`, are kept; new ones are added at the end); it
is made from the stored JSON summaries without reading any posterior file.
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
from .connection import _open
from .names import _condition_label, _time_key
from .queries import _analysis_table, _summary
from .schema import SOURCES

__all__ = ["EXPORT_COLUMNS", "ExportResult", "export_csv"]


#: Summaries in the export (posterior variable, column prefix, key path in the JSON).
_EXPORT_SUMMARIES = (
    ("Pi_d", ("Pi_d",)),
    ("Pi_T", ("Pi_T",)),
    ("Pi_T_decrement", ("Pi_T_decrement",)),
    ("Pi_T_frequency", ("Pi_T_frequency",)),
    ("r_alpha", ("r_alpha",)),
    ("beta_0", ("relaxed", "beta")),
    ("f_0_hz", ("relaxed", "f_hz")),
    ("beta", ("tensed", "beta")),
    ("f_hz", ("tensed", "f_hz")),
)

#: Columns of :func:`export_csv`, one row per analysis.
EXPORT_COLUMNS: tuple[str, ...] = (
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
    *(f"{p}_{s}" for p, _ in _EXPORT_SUMMARIES for s in ("mean", "sd", "hdi95_low", "hdi95_high")),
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
    for prefix, keys in _EXPORT_SUMMARIES:
        d: Any = s
        for k in keys:
            d = d.get(k) if isinstance(d, dict) else None
        summ = _summary(d)
        for suffix, v in zip(
            ("mean", "sd", "hdi95_low", "hdi95_high"), summ or (None,) * 4, strict=True
        ):
            row[f"{prefix}_{suffix}"] = v
    return row


def export_csv(db: str | os.PathLike[str], out: str | os.PathLike[str]) -> ExportResult:
    """Write every analysis as one row of a tidy CSV (:data:`EXPORT_COLUMNS`).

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
    writer = csv.DictWriter(buf, fieldnames=EXPORT_COLUMNS, lineterminator="\n")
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
