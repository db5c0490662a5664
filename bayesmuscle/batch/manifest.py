r"""The batch manifest: one tap file per row, grouped into analyses.

Why a module of its own: ``MANIFEST.csv`` is a file format users write by hand;
:func:`read_batch_manifest` checks all of it at once (every missing file listed, with
its line) before anything runs.

A study lists its taps in a manifest, ``MANIFEST.csv``, one tap file per row::

    subject,muscle,side,session,state,file
    S01,gastrocnemius,L,2024-05-01,relaxed,S01/gm_L/relaxed_01.csv
    S01,gastrocnemius,L,2024-05-01,tensed,S01/gm_L/tensed_01.csv
    ...

``file`` is relative to the manifest's folder (or absolute), ``state`` is ``relaxed``
or ``tensed``, ``side`` may be empty; other columns are ignored; blank lines and
lines starting with ``#`` are skipped. Names are normalised as the store does
(Unicode NFC; sides ``L``/``R``, with ``left``/``right`` read as those), so the same
muscle spelt two ways is one analysis. With ``root``, every tap file must lie
inside that folder (after following symlinks): a manifest cannot make a batch read
``/etc/passwd``. The rows of one ``(subject, muscle, side,
session)`` form one *analysis*: the muscle-state posterior of its relaxed with its
tensed taps (:func:`~bayesmuscle.inference.state.analyze_state`).
"""

from __future__ import annotations

import difflib
import os
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

from .._io import excerpt, header_error, read_table
from ..errors import InputError
from ..vocabulary import MULTISCAN_STATES

__all__ = [
    "BATCH_MANIFEST_COLUMNS",
    "MANIFEST_COLUMNS",
    "STATES",
    "ManifestRow",
    "read_batch_manifest",
    "read_manifest",
]

#: Columns a batch manifest must have (others are ignored).
BATCH_MANIFEST_COLUMNS = ("subject", "muscle", "side", "session", "state", "file")
#: The former name of :data:`BATCH_MANIFEST_COLUMNS` (a fatigue protocol's
#: manifest has :data:`bayesmuscle.fatigue.PROBE_MANIFEST_COLUMNS`).
MANIFEST_COLUMNS = BATCH_MANIFEST_COLUMNS
#: Tap states of a batch manifest.
STATES = MULTISCAN_STATES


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


def read_batch_manifest(
    path: str | os.PathLike[str], *, root: str | os.PathLike[str] | None = None
) -> tuple[ManifestRow, ...]:
    """Read and validate a batch manifest (module docstring for the format).

    Parameters
    ----------
    path : str or path-like
        ``MANIFEST.csv`` with the columns :data:`BATCH_MANIFEST_COLUMNS` (any order, case
        insensitive, extra columns ignored).
    root : str or path-like, optional
        A folder every tap file must lie in (symlinks followed); default: anywhere.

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
        a file listed twice, a bad side, tap files outside ``root``, and tap files
        that do not exist (all of them listed, with their lines).
    """
    from ..store.names import normalize_name, normalize_side

    where = str(path)
    top = _root(root)
    table = read_table(path, "a batch manifest")
    if not table.header_line:
        raise InputError(
            where,
            "the file has no header or rows",
            f"give a CSV with the header {','.join(BATCH_MANIFEST_COLUMNS)}",
        )
    header = [h.strip().lower() for h in table.header]
    if any(c not in header for c in BATCH_MANIFEST_COLUMNS):
        raise header_error(where, header, BATCH_MANIFEST_COLUMNS)
    col = {name: header.index(name) for name in BATCH_MANIFEST_COLUMNS}
    if not table.rows:
        raise InputError(
            where,
            "the manifest lists no taps (header only)",
            "add one row per tap file: " + ",".join(BATCH_MANIFEST_COLUMNS),
        )
    base = Path(path).resolve().parent
    rows: list[ManifestRow] = []
    bad_states: list[str] = []
    for lineno, cells in table.rows:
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
        try:
            value["subject"] = normalize_name(value["subject"], "subject")
            value["muscle"] = normalize_name(value["muscle"], "muscle")
            value["side"] = normalize_side(value["side"])
        except InputError as exc:
            raise InputError(f"{where} line {lineno}", exc.problem, exc.fix) from None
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
    if top is not None:
        outside = [f"line {r.line}" for r in rows if not _inside(r.path, top)]
        if outside:
            raise InputError(
                where,
                f"{len(outside)} tap file(s) lie outside --root {top}: {_listing(outside)}",
                "list only files inside the root folder, or give another --root",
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
    missing = [
        f"line {r.line}: {excerpt(r.file, 120, quote=False)}" for r in rows if not r.path.is_file()
    ]
    if missing:
        raise InputError(
            where,
            f"{len(missing)} tap file(s) not found: {_listing(missing)}",
            f"check the paths (relative paths are relative to {base})",
        )
    return tuple(rows)


def _root(root: str | os.PathLike[str] | None) -> Path | None:
    if root is None:
        return None
    top = Path(root).expanduser().resolve()
    if not top.is_dir():
        raise InputError("--root", f"{root} is not a folder", "give the folder of the tap files")
    return top


def _inside(path: Path, top: Path) -> bool:
    """Whether ``path`` (symlinks followed) lies inside the folder ``top``."""
    return path.resolve().is_relative_to(top)


#: The former name of :func:`read_batch_manifest` (a fatigue protocol's manifest is
#: read by :func:`bayesmuscle.fatigue.read_probe_manifest`).
read_manifest = read_batch_manifest
