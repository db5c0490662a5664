"""Recordings of single taps and device exports: the types and the file formats.

Tap CSV
    One tap per file, header ``time_s,acceleration_m_s2``, one row per sample,
    time in seconds from the tap's onset, acceleration in m/s^2. Lines starting
    with ``#`` before the header are ignored (comments). Sampling must be uniform:
    every interval may differ from the mean interval by at most
    :data:`SAMPLING_TOLERANCE` (1 %) of it, which admits times rounded to a few
    microseconds but not dropped samples.

Device export
    The per-tap CSV exported by MyotonPRO-style software (``PHYSICS.md`` section 4),
    comma- or semicolon-separated, decimal point or decimal comma. Read by
    :func:`read_device_export` into a tidy :class:`pandas.DataFrame`.

Every problem with a file raises :class:`bayesmuscle.errors.InputError` naming the
file, the problem and the fix.
"""

from __future__ import annotations

import csv
import difflib
import io
import math
import os
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import InputError

__all__ = [
    "DEFAULT_FS_HZ",
    "DEFAULT_TAP_DURATION_S",
    "EXPORT_COLUMNS",
    "EXPORT_RANGES",
    "MAX_DECREMENT",
    "MAX_FREQUENCY_HZ",
    "MIN_DECREMENT",
    "MIN_FREQUENCY_HZ",
    "SAMPLING_TOLERANCE",
    "TAP_CSV_HEADER",
    "Recording",
    "check_tap",
    "read_device_export",
    "read_tap_csv",
    "write_tap_csv",
]

TAP_CSV_HEADER = ("time_s", "acceleration_m_s2")
DEFAULT_TAP_DURATION_S = 0.015
DEFAULT_FS_HZ = 3200.0
#: Lowest oscillation frequency the analyses admit [Hz]; a tap must hold two of
#: its periods after the tap force ends.
MIN_FREQUENCY_HZ = 6.0
#: Highest oscillation frequency the analyses admit [Hz]; sampling must be at
#: least four times faster.
MAX_FREQUENCY_HZ = 60.0
#: Largest allowed relative deviation of a sampling interval from the mean one.
SAMPLING_TOLERANCE = 0.01
#: A run of samples pinned at the signal's extreme longer than this [s] (and at
#: least 4 samples) is taken as clipping at the sensor's rail.
CLIP_RUN_S = 0.002


@dataclass(frozen=True, eq=False)
class Recording:
    """One tap: uniformly sampled probe acceleration from the tap's onset.

    Parameters
    ----------
    acceleration_m_s2 : array_like
        Acceleration samples [m/s^2], 1-D, finite. Stored as a read-only copy.
    fs_hz : float
        Sampling rate [Hz].
    t0_s : float, default 0.0
        Time of the first sample relative to the tap's onset [s].
    tap_duration_s : float, default 0.015
        Duration of the tap force [s]; the free oscillation starts after it.
    source : str, optional
        Where the recording came from (a file path), used in error messages.
    metadata : mapping, optional
        Free-form information (device, muscle, ...). Stored read-only.
    truth : object, optional
        For simulated recordings, the simulator's ground truth
        (:class:`bayesmuscle.simulate.TapTruth`).
    """

    acceleration_m_s2: NDArray[np.float64]
    fs_hz: float
    t0_s: float = 0.0
    tap_duration_s: float = DEFAULT_TAP_DURATION_S
    source: str | None = None
    metadata: Mapping[str, Any] = field(default_factory=dict)
    truth: Any = None

    def __post_init__(self) -> None:
        where = self.source or "recording"
        try:
            acc = np.array(self.acceleration_m_s2, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InputError(
                where, "acceleration is not numeric", "pass an array of numbers in m/s^2"
            ) from exc
        if acc.ndim != 1:
            raise InputError(
                where,
                f"acceleration must be one-dimensional, got shape {acc.shape}",
                "pass one tap at a time",
            )
        if acc.size < 2:
            raise InputError(where, "fewer than 2 samples", "record the whole tap")
        if not np.all(np.isfinite(acc)):
            bad = int(np.flatnonzero(~np.isfinite(acc))[0])
            raise InputError(
                where,
                f"acceleration has NaN or inf values (first at sample {bad})",
                "remove or re-export the damaged samples",
            )
        acc.setflags(write=False)
        object.__setattr__(self, "acceleration_m_s2", acc)
        for name in ("fs_hz", "t0_s", "tap_duration_s"):
            value = float(getattr(self, name))
            if not math.isfinite(value):
                raise InputError(where, f"{name} is not finite", f"give a finite {name}")
            object.__setattr__(self, name, value)
        if self.fs_hz <= 0:
            raise InputError(where, f"fs_hz must be positive, got {self.fs_hz}", "fix fs_hz")
        if self.tap_duration_s < 0:
            raise InputError(
                where, "tap_duration_s must be >= 0", "give the tap duration in seconds"
            )
        object.__setattr__(self, "metadata", MappingProxyType(dict(self.metadata)))

    @property
    def n_samples(self) -> int:
        """Number of samples."""
        return int(self.acceleration_m_s2.size)

    @property
    def dt_s(self) -> float:
        """Sampling interval [s]."""
        return 1.0 / self.fs_hz

    @property
    def time_s(self) -> NDArray[np.float64]:
        """Sample times from the tap's onset [s] (a new array on each call)."""
        return self.t0_s + np.arange(self.n_samples) / self.fs_hz

    @property
    def duration_s(self) -> float:
        """Time spanned by the samples, ``n_samples / fs_hz`` [s]."""
        return self.n_samples / self.fs_hz

    @property
    def free_start_index(self) -> int:
        """Index of the first sample at or after the end of the tap force."""
        k = math.ceil((self.tap_duration_s - self.t0_s) * self.fs_hz - 1e-9)
        return int(min(max(k, 0), self.n_samples))

    def free_oscillation(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Time [s] and acceleration [m/s^2] of the samples after the tap force ends."""
        k = self.free_start_index
        return self.time_s[k:], self.acceleration_m_s2[k:]

    def replace(self, **changes: Any) -> Recording:
        """A copy with some fields changed (the recording itself is immutable)."""
        fields = {
            "acceleration_m_s2": self.acceleration_m_s2,
            "fs_hz": self.fs_hz,
            "t0_s": self.t0_s,
            "tap_duration_s": self.tap_duration_s,
            "source": self.source,
            "metadata": dict(self.metadata),
            "truth": self.truth,
        }
        unknown = set(changes) - set(fields)
        if unknown:
            raise TypeError(f"unknown Recording fields: {sorted(unknown)}")
        fields.update(changes)
        return Recording(**fields)


def check_tap(recording: Recording) -> Recording:
    """Check that a recording can be analysed as a tap; return it unchanged.

    Checks, each with its own :class:`~bayesmuscle.errors.InputError`:

    * sampling at least ``4 * MAX_FREQUENCY_HZ`` (240 Hz);
    * at least two periods of the slowest admitted oscillation
      (:data:`MIN_FREQUENCY_HZ`, 6 Hz) after the tap force ends;
    * a signal that is not flat (constant) after the tap;
    * no clipping: no run of more than ``CLIP_RUN_S`` (2 ms, at least 4 samples)
      pinned at the signal's maximum or minimum.

    Parameters
    ----------
    recording : Recording

    Returns
    -------
    Recording
        The same object.
    """
    where = recording.source or "recording"
    if recording.fs_hz < 4 * MAX_FREQUENCY_HZ:
        raise InputError(
            where,
            f"sampling rate {recording.fs_hz:.1f} Hz is too low for oscillations up to "
            f"{MAX_FREQUENCY_HZ:.0f} Hz",
            f"record at {4 * MAX_FREQUENCY_HZ:.0f} Hz or faster (devices use 3200 Hz)",
        )
    _, acc = recording.free_oscillation()
    need_s = 2.0 / MIN_FREQUENCY_HZ
    have_s = acc.size / recording.fs_hz
    if have_s + 0.5 / recording.fs_hz < need_s:
        raise InputError(
            where,
            f"only {acc.size} samples ({have_s * 1e3:.0f} ms) after the tap force ends; two "
            f"periods of the slowest admitted oscillation ({MIN_FREQUENCY_HZ:.0f} Hz) need "
            f"{math.ceil(need_s * recording.fs_hz)} samples ({need_s * 1e3:.0f} ms)",
            "record for longer after the tap (devices record 0.4 s)",
        )
    full = recording.acceleration_m_s2
    span = float(np.ptp(acc))
    scale = max(float(np.max(np.abs(full))), 1e-300)
    if span <= 1e-9 * scale or span == 0.0:
        raise InputError(
            where,
            "the signal is flat (constant) after the tap",
            "check that the accelerometer was connected and the probe touched the skin",
        )
    run_limit = max(4, round(CLIP_RUN_S * recording.fs_hz))
    tol = 1e-9 * float(np.ptp(full))
    for extreme, label in ((full.max(), "maximum"), (full.min(), "minimum")):
        run = _longest_run(np.abs(full - extreme) <= tol)
        if run > run_limit:
            raise InputError(
                where,
                f"the signal is clipped: {run} consecutive samples sit at its {label} "
                f"({extreme:.6g} m/s^2), a flat top at the sensor's rail",
                "repeat the tap with a smaller pre-load or a sensor range that fits",
            )
    return recording


def _longest_run(mask: NDArray[np.bool_]) -> int:
    if not mask.any():
        return 0
    padded = np.concatenate(([0], mask.astype(np.int8), [0]))
    edges = np.flatnonzero(np.diff(padded))
    return int(np.max(edges[1::2] - edges[0::2]))


# ---------------------------------------------------------------------------
# text-file helpers shared by every reader
# ---------------------------------------------------------------------------


def read_text(path: str | os.PathLike[str], what: str) -> str:
    """Read a text file for a reader, with clear errors for missing/binary/empty files.

    Parameters
    ----------
    path : str or path-like
        The file.
    what : str
        What the file should be (used in messages), e.g. ``"a tap CSV"``.

    Returns
    -------
    str
        The file's text (UTF-8, a leading BOM removed; Latin-1 accepted as fallback).
    """
    p = Path(path)
    if not p.exists():
        raise InputError(str(p), "no such file", f"check the path of {what}")
    if p.is_dir():
        raise InputError(str(p), "is a directory, not a file", f"give the path of {what}")
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise InputError(str(p), f"cannot be read ({exc.strerror})", "check permissions") from exc
    if not raw.strip():
        raise InputError(str(p), "the file is empty", f"give {what} with a header and data")
    if b"\x00" in raw[:65536]:
        raise InputError(
            str(p), "is not a text file (it contains binary data)", f"give {what} as CSV text"
        )
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
        if sum(not (c.isprintable() or c.isspace()) for c in text[:4096]) > 8:
            raise InputError(
                str(p), "is not a text file (undecodable bytes)", f"give {what} as CSV text"
            ) from None
    return text


def header_error(path: str, found: list[str], expected: tuple[str, ...]) -> InputError:
    """An :class:`InputError` for a wrong CSV header, suggesting the closest names."""
    hints = []
    for name in found:
        if name not in expected:
            close = difflib.get_close_matches(name, expected, n=1, cutoff=0.6)
            hints.append(f"{name!r} (did you mean {close[0]!r}?)" if close else repr(name))
    missing = [name for name in expected if name not in found]
    problem = f"the header is {','.join(found) or '(empty)'}"
    if missing:
        problem += f"; missing column(s) {', '.join(missing)}"
    if hints:
        problem += f"; unexpected {', '.join(hints)}"
    return InputError(path, problem, f"use the header line {','.join(expected)}")


def parse_float(text: str, path: str, line: int, column: str) -> float:
    """Parse one numeric CSV cell (decimal point or comma) with a located error."""
    s = text.strip().replace(",", ".")
    try:
        value = float(s)
    except ValueError:
        raise InputError(
            f"{path} line {line}",
            f"{column} value {text.strip()!r} is not a number",
            "fix or remove that row",
        ) from None
    if not math.isfinite(value):
        raise InputError(
            f"{path} line {line}",
            f"{column} value {text.strip()!r} is NaN or infinite",
            "fix or remove that row",
        )
    return value


def data_lines(text: str) -> list[tuple[int, str]]:
    """Non-blank, non-comment lines of a file with their 1-based line numbers."""
    return [
        (i, line)
        for i, line in enumerate(text.splitlines(), start=1)
        if line.strip() and not line.lstrip().startswith("#")
    ]


# ---------------------------------------------------------------------------
# tap CSV
# ---------------------------------------------------------------------------


def read_tap_csv(
    path: str | os.PathLike[str],
    *,
    tap_duration_s: float = DEFAULT_TAP_DURATION_S,
    check: bool = True,
) -> Recording:
    """Read one tap from a CSV file with header ``time_s,acceleration_m_s2``.

    Parameters
    ----------
    path : str or path-like
        The tap CSV (see the module docstring for the format).
    tap_duration_s : float, default 0.015
        Duration of the tap force [s] (the file does not carry it).
    check : bool, default True
        Also run :func:`check_tap` (length, flat and clipped signal).

    Returns
    -------
    Recording
        With ``fs_hz`` from the mean sampling interval and ``t0_s`` the first time.

    Raises
    ------
    InputError
        For a missing file, a binary or empty file, a missing or misspelt header,
        non-numeric, NaN or infinite values (with the line number), time that does
        not increase or is not uniformly sampled, and (with ``check``) the problems
        of :func:`check_tap`.
    """
    where = str(path)
    text = read_text(path, "a tap CSV")
    lines = data_lines(text)
    if not lines:
        raise InputError(where, "the file has no header or data", "give a tap CSV")
    header = [h.strip().strip('"').lower() for h in lines[0][1].split(",")]
    if tuple(header) != TAP_CSV_HEADER:
        raise header_error(where, header, TAP_CSV_HEADER)
    rows = lines[1:]
    if not rows:
        raise InputError(where, "the file has a header but no samples", "export the tap again")
    t = np.empty(len(rows))
    a = np.empty(len(rows))
    for k, (lineno, line) in enumerate(rows):
        cells = line.split(",")
        if len(cells) != 2:
            raise InputError(
                f"{where} line {lineno}",
                f"expected 2 comma-separated values, found {len(cells)}",
                "use a decimal point and one comma between time and acceleration",
            )
        t[k] = parse_float(cells[0], where, lineno, "time_s")
        a[k] = parse_float(cells[1], where, lineno, "acceleration_m_s2")
    if t.size < 2:
        raise InputError(where, "only one sample", "export the whole tap")
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.flatnonzero(dt <= 0)[0])
        raise InputError(
            f"{where} line {rows[k + 1][0]}",
            f"time does not increase ({t[k]:.9g} s followed by {t[k + 1]:.9g} s)",
            "sort the samples by time and remove duplicates",
        )
    dt_mean = (t[-1] - t[0]) / (t.size - 1)
    dev = np.abs(dt - dt_mean) / dt_mean
    if np.any(dev > SAMPLING_TOLERANCE):
        k = int(np.argmax(dev))
        raise InputError(
            f"{where} line {rows[k + 1][0]}",
            f"time is not uniformly sampled: an interval of {dt[k] * 1e3:.4g} ms against "
            f"a mean of {dt_mean * 1e3:.4g} ms (tolerance {SAMPLING_TOLERANCE:.0%})",
            "export without dropped samples, or resample to a uniform grid",
        )
    rec = Recording(
        a,
        fs_hz=1.0 / dt_mean,
        t0_s=float(t[0]),
        tap_duration_s=tap_duration_s,
        source=where,
    )
    return check_tap(rec) if check else rec


def write_tap_csv(recording: Recording, path: str | os.PathLike[str]) -> Path:
    """Write a recording as a tap CSV (atomically: a temporary file, then rename).

    Parameters
    ----------
    recording : Recording
    path : str or path-like

    Returns
    -------
    pathlib.Path
        The written file.
    """
    p = Path(path)
    buf = io.StringIO()
    buf.write(",".join(TAP_CSV_HEADER) + "\n")
    for ti, ai in zip(recording.time_s, recording.acceleration_m_s2, strict=True):
        buf.write(f"{ti:.9g},{ai:.10g}\n")
    atomic_write_text(p, buf.getvalue())
    return p


def new_file_mode() -> int:
    """Permission bits of a newly created file under the current umask (e.g. 0o644).

    ``tempfile.mkstemp`` creates files readable by the owner only; files written
    atomically get these ordinary permissions instead, so results stay readable by
    a lab's shared group.
    """
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
        os.chmod(tmp, new_file_mode())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


# ---------------------------------------------------------------------------
# device export
# ---------------------------------------------------------------------------

#: Canonical column names of :func:`read_device_export`, keyed by the export's names.
EXPORT_COLUMNS: dict[str, str] = {
    "Measurement ID": "measurement_id",
    "Measurement time": "measurement_time",
    "Iteration": "iteration",
    "Subject ID": "subject_id",
    "Subject": "subject",
    "Pattern": "pattern",
    "Object": "object",
    "Location": "location",
    "Position": "position",
    "Side": "side",
    "State": "state",
    "Frequency": "F_hz",
    "Stiffness": "S_n_per_m",
    "Decrement": "D",
    "Relaxation": "R_ms",
    "Creep": "C",
    "Taptime": "tap_time_ms",
    "Operator": "operator",
    "Rater": "operator",
    "Examiner": "operator",
    "Assessor": "operator",
    "Tester": "operator",
}
_EXPORT_REQUIRED = ("Subject", "Frequency", "Decrement")
_EXPORT_NUMERIC = ("Frequency", "Stiffness", "Decrement", "Relaxation", "Creep", "Taptime")
#: Lowest and highest logarithmic decrement D the analyses admit (dimensionless): the
#: tap path's prior box of beta (``inference.tap.TapPrior``).
MIN_DECREMENT = 0.1
MAX_DECREMENT = 3.0
#: Admitted range of each numeric export column (open at 0). F and D: the tap path's
#: ranges; S, R and C: wide physical bounds that catch unit and separator mistakes
#: (a factor of 1000) without touching real data (relaxed adults: S 220-380 N/m,
#: tendons up to about 1500 N/m, R 14-30 ms, C 1-2; PHYSICS.md section 4).
EXPORT_RANGES: dict[str, tuple[float, float, str]] = {
    "Frequency": (MIN_FREQUENCY_HZ, MAX_FREQUENCY_HZ, "Hz"),
    "Decrement": (MIN_DECREMENT, MAX_DECREMENT, ""),
    "Stiffness": (10.0, 10000.0, "N/m"),
    "Relaxation": (1.0, 500.0, "ms"),
    "Creep": (0.05, 20.0, ""),
    "Taptime": (1.0, 100.0, "ms"),
}


def _export_bytes(path: str | os.PathLike[str]) -> bytes:
    """The bytes of an export file, read once, with clear errors for what is not one."""
    p = Path(path)
    what = "a device export CSV"
    if not p.exists():
        raise InputError(str(p), "no such file", f"check the path of {what}")
    if p.is_dir():
        raise InputError(str(p), "is a directory, not a file", f"give the path of {what}")
    if not p.is_file():
        raise InputError(
            str(p), "is not a regular file (a pipe or device)", f"save {what} to a file first"
        )
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise InputError(str(p), f"cannot be read ({exc.strerror})", "check permissions") from exc
    if not raw.strip():
        raise InputError(str(p), "the file is empty", f"give {what} with a header and data")
    if b"\x00" in raw[:65536] and not raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise InputError(
            str(p), "is not a text file (it contains binary data)", f"give {what} as CSV text"
        )
    return raw


def _delimiter(first: str) -> str:
    counts = {d: first.count(d) for d in (";", "\t", ",")}
    return max(counts, key=lambda d: (counts[d], d == ","))


def _check_range(name: str, value: float, cell: str, where: str) -> None:
    lo, hi, unit = EXPORT_RANGES[name]
    if lo <= value <= hi:
        return
    u = f" {unit}" if unit else ""
    hint = ""
    decimals = cell.replace(",", ".").split(".")
    if value < lo and len(decimals) == 2 and len(decimals[1]) == 3:
        hint = " (a thousands separator read as a decimal mark?)"
    raise InputError(
        where,
        f"{name} {cell!r} is outside the admitted range {lo:g}-{hi:g}{u}{hint}",
        "check the export's units and separators, or remove the rejected tap",
    )


def read_device_export(
    path: str | os.PathLike[str],
    *,
    encoding: str | None = None,
    dayfirst: bool | None = None,
):
    """Read a myotonometer's per-tap export into a tidy table, one row per tap.

    Parameters
    ----------
    path : str or path-like
        The export CSV: comma-, semicolon- or tab-separated (detected from the
        header), decimal point or decimal comma (``"25,7"`` quoted in comma files,
        bare in semicolon files); one decimal mark per file.
    encoding : str, optional
        The file's text encoding (e.g. ``"windows-1251"``). Default: a byte-order
        mark, else UTF-8, else a guess among Windows-1252 and Windows-1251 from the
        shape of the words, reported in ``attrs`` (:func:`bayesmuscle.textio.
        decode_text`); text that no encoding reads cleanly is refused.
    dayfirst : bool, optional
        How to read dates such as ``09/03/2026`` when no date of the file settles it
        (``True``: 9 March). ISO dates (``2026-03-09``) are always year-month-day
        (:func:`bayesmuscle.textio.parse_dates`).

    Returns
    -------
    pandas.DataFrame
        Columns renamed per :data:`EXPORT_COLUMNS` (``F_hz`` the damped frequency
        [Hz], ``S_n_per_m`` stiffness [N/m], ``D`` the one-period logarithmic
        decrement, ``R_ms`` relaxation time [ms], ``C`` creep, ``tap_time_ms``;
        an Operator/Rater/Examiner column as ``operator``), ``measurement_time``
        parsed (naive datetimes) with ``date`` its ISO date (``"2026-03-09"``, empty
        if none), other columns kept as NFC-normalised text with snake_case names,
        plus ``row`` (the 1-based line in the file). ``attrs`` holds ``source``,
        ``sha256`` (of the bytes read), ``encoding``, ``encoding_guessed``,
        ``date_order`` (``"iso"``, ``"day-first"``, ``"month-first"`` or ``""``),
        ``decimal_mark`` and ``resolution`` (the smallest step written of each
        numeric column, e.g. ``{"F_hz": 0.1, "D": 0.01}``).

    Raises
    ------
    InputError
        Missing required columns (Subject, Frequency, Decrement), a column given
        twice, an empty, binary or undecodable file, a row with the wrong number of
        fields, a non-numeric or non-positive F or D, a value outside
        :data:`EXPORT_RANGES` (F 6-60 Hz and D 0.1-3 as on the tap path), mixed
        decimal marks, dates that are not dates or whose day/month order is
        ambiguous (with the line).
    """
    import hashlib

    import pandas as pd

    from .textio import decimal_mark, decode_text, parse_dates

    where = str(path)
    raw = _export_bytes(path)
    decoded = decode_text(raw, where, encoding)
    text = decoded.text
    delimiter = _delimiter(text.splitlines()[0])
    reader = csv.reader(io.StringIO(text), delimiter=delimiter)
    try:
        header = [h.strip() or f"column {i}" for i, h in enumerate(next(reader), start=1)]
    except StopIteration:  # pragma: no cover - _export_bytes rejects empty files
        raise InputError(where, "the file is empty", "give a device export") from None
    _check_header(header, where)
    records = []
    for row in reader:
        lineno = reader.line_num
        if not any(cell.strip() for cell in row):
            continue
        if len(row) != len(header):
            raise InputError(
                f"{where} line {lineno}",
                f"expected {len(header)} fields, found {len(row)}",
                "check the separator and quoting of decimal commas",
            )
        records.append((lineno, row))
    if not records:
        raise InputError(where, "the export has a header but no taps", "export the taps again")
    numeric = [i for i, name in enumerate(header) if name in _EXPORT_NUMERIC]
    mark = decimal_mark([(ln, header[i], row[i]) for ln, row in records for i in numeric], where)
    columns: dict[str, list[Any]] = {name: [] for name in header}
    columns["row"] = []
    decimals = dict.fromkeys((header[i] for i in numeric), 0)
    for lineno, row in records:
        columns["row"].append(lineno)
        for name, cell in zip(header, row, strict=True):
            cell = cell.strip()
            if name not in _EXPORT_NUMERIC:
                columns[name].append(cell)
                continue
            value = math.nan if cell == "" else parse_float(cell, where, lineno, name)
            if name in ("Frequency", "Decrement") and not value > 0:
                raise InputError(
                    f"{where} line {lineno}",
                    f"{name} must be a positive number, got {cell!r}",
                    "remove the rejected tap from the export",
                )
            if cell:
                _check_range(name, value, cell, f"{where} line {lineno}")
                if mark in cell:
                    decimals[name] = max(decimals[name], len(cell.split(mark)[-1]))
            columns[name].append(value)
    df = pd.DataFrame(columns)
    df = df.rename(columns={c: EXPORT_COLUMNS.get(c, _snake(c)) for c in header})
    date_order = ""
    if "measurement_time" in df:
        col = next(c for c in header if EXPORT_COLUMNS.get(c) == "measurement_time")
        cells, lines = list(df["measurement_time"]), list(df["row"])
        times, date_order = parse_dates(cells, lines, where, col, dayfirst)
        df["measurement_time"] = pd.to_datetime(pd.Series(times, dtype=object), errors="raise")
        df["date"] = [t.date().isoformat() if t is not None else "" for t in times]
    else:
        df["date"] = ""
    if "iteration" in df:
        df["iteration"] = pd.to_numeric(df["iteration"], errors="coerce")
    df.attrs.update(
        source=where,
        sha256=hashlib.sha256(raw).hexdigest(),
        encoding=decoded.encoding,
        encoding_guessed=decoded.guessed,
        date_order=date_order,
        decimal_mark=mark,
        resolution={EXPORT_COLUMNS[c]: 10.0**-n for c, n in decimals.items()},
    )
    return df


def _check_header(header: list[str], where: str) -> None:
    """Required columns present, and no column (or canonical name) given twice."""
    missing = [c for c in _EXPORT_REQUIRED if c not in header]
    if missing:
        close = {m: difflib.get_close_matches(m, header, n=1, cutoff=0.6) for m in missing}
        hint = "; ".join(f"{m} (found {c[0]!r}?)" if c else m for m, c in close.items())
        raise InputError(
            where,
            f"missing column(s) {hint}",
            "export the per-tap table with Subject, Frequency and Decrement columns",
        )
    seen: dict[str, int] = {}
    for i, name in enumerate(header, start=1):
        canonical = EXPORT_COLUMNS.get(name, _snake(name))
        if canonical in seen:
            first = header[seen[canonical] - 1]
            same = "appears twice" if first == name else f"and {first!r} are the same column"
            raise InputError(
                where,
                f"column {name!r} {same} (columns {seen[canonical]} and {i} of the header)",
                "export each column once (remove or rename the duplicate)",
            )
        seen[canonical] = i


def _snake(name: str) -> str:
    out = "".join(ch.lower() if ch.isalnum() else "_" for ch in name.strip())
    return "_".join(part for part in out.split("_") if part)
