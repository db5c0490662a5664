"""Recordings of single taps and device exports: the types and the file formats.

Tap CSV
    One tap per file, header ``time_s,acceleration_m_s2``, one row per sample,
    time in seconds from the tap's onset, acceleration in m/s^2. Lines starting
    with ``#`` before the header are ignored (comments). Sampling must be uniform:
    every interval may differ from the mean interval by at most
    :data:`SAMPLING_TOLERANCE` (1 %) of it, which admits times rounded to a few
    microseconds but not dropped samples. Times that cannot be from the onset
    (absolute logger timestamps: the first more than :data:`MAX_ONSET_LAG_S` after
    it, or the whole tap before it) are re-referenced to the onset detected in the
    signal (:func:`detect_onset`), and the recording's ``metadata["notes"]`` says
    so. Files are read in chunks (memory about the size of the samples' arrays),
    and only regular files and pipes with a writer are read: devices, sockets and
    FIFOs nobody writes to are refused before anything blocks.

Device export
    The per-tap CSV exported by MyotonPRO-style software (``docs/physics.md`` section 4),
    comma- or semicolon-separated, decimal point or decimal comma. Read by
    :func:`read_device_export` into a tidy :class:`pandas.DataFrame`.

Every problem with a file raises :class:`bayesmuscle.errors.InputError` naming the
file, the problem and the fix.
"""

from __future__ import annotations

import difflib
import io
import math
import numbers
import os
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import _io
from ._io import (  # noqa: F401 - file input, shared by every reader (importable here too)
    EXCERPT_CHARS,
    _open_input,
    data_lines,
    excerpt,
    header_error,
    parse_float,
    read_input_bytes,
    read_text,
)
from ._robust import second_difference_noise_sd
from .errors import InputError

__all__ = [
    "DEFAULT_FS_HZ",
    "DEFAULT_TAP_DURATION_S",
    "DEVICE_EXPORT_COLUMNS",
    "EXPORT_COLUMNS",
    "EXPORT_RANGES",
    "MAX_ABS_ACCELERATION_M_S2",
    "MAX_DECREMENT",
    "MAX_FREQUENCY_HZ",
    "MAX_ONSET_LAG_S",
    "MIN_DECREMENT",
    "MIN_FREQUENCY_HZ",
    "SAMPLING_TOLERANCE",
    "TAP_CSV_HEADER",
    "Recording",
    "check_tap",
    "detect_onset",
    "excerpt",
    "parse_tap_csv",
    "read_device_export",
    "read_input_bytes",
    "read_tap_csv",
    "tap_inputs",
    "unique_by_content",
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
#: Largest plausible delay [s] of a tap's first sample after its onset; a file
#: whose times start later holds absolute timestamps (its free oscillation has
#: died out by then: the slowest admitted tap decays over about 0.1 s).
MAX_ONSET_LAG_S = 0.1
#: Largest acceleration magnitude a recording may hold [m/s^2] (1e8 g, far beyond
#: any accelerometer's range, so a spike may still be found by the analyses; larger
#: values are a unit or scaling error and would overflow the sums of squares).
MAX_ABS_ACCELERATION_M_S2 = 1e9
#: Onset detection: the rise of the tap is where the signal first leaves its
#: initial level by this fraction of its largest excursion ...
ONSET_RISE_FRACTION = 0.1
#: ... and the onset the last sample before it within this many noise sd of it.
ONSET_QUIET_SD = 3.0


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
        raw = self.acceleration_m_s2
        if isinstance(raw, str | bytes | os.PathLike):
            raise InputError(
                where,
                "acceleration is a path or text, not samples",
                "read a tap CSV with read_tap_csv(path), or pass an array of numbers in m/s^2",
            )
        if np.iscomplexobj(raw):
            raise InputError(
                where, "acceleration is complex", "pass the real acceleration in m/s^2"
            )
        try:
            acc = np.array(raw, dtype=float)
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
        big = np.abs(acc) > MAX_ABS_ACCELERATION_M_S2
        if big.any():
            k = int(np.flatnonzero(big)[0])
            raise InputError(
                where,
                f"acceleration {acc[k]:.3g} m/s^2 at sample {k} is beyond any accelerometer's "
                f"range (|a| <= {MAX_ABS_ACCELERATION_M_S2:.0e} m/s^2)",
                "give the acceleration in m/s^2 (check the unit and scaling of the export)",
            )
        acc.setflags(write=False)
        object.__setattr__(self, "acceleration_m_s2", acc)
        for name in ("fs_hz", "t0_s", "tap_duration_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise InputError(
                    where,
                    f"{name} must be a number, got {type(value).__name__} {value!r:.40}",
                    f"give {name} as a number in {'Hz' if name == 'fs_hz' else 'seconds'}",
                )
            value = float(value)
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
        r"""Index of the first sample at or after the end of the tap force.

        :math:`k = \lceil (T_{tap} - t_0) f_s \rceil`, clipped to ``[0, n_samples]``.
        """
        x = (self.tap_duration_s - self.t0_s) * self.fs_hz - 1e-9
        if not x < self.n_samples:  # also an overflow to inf: nothing is free
            return self.n_samples
        return int(max(math.ceil(x), 0))

    def free_oscillation(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Time [s] and acceleration [m/s^2] of the samples after the tap force ends."""
        k = self.free_start_index
        return self.time_s[k:], self.acceleration_m_s2[k:]

    def __reduce__(self) -> tuple[Any, ...]:
        # The read-only metadata view cannot be pickled; rebuild from plain fields so
        # that pickle, copy.deepcopy, joblib, Dask and multiprocessing can take it.
        return (
            Recording,
            (
                np.array(self.acceleration_m_s2),
                self.fs_hz,
                self.t0_s,
                self.tap_duration_s,
                self.source,
                dict(self.metadata),
                self.truth,
            ),
        )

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
    * a first sample at most :data:`MAX_ONSET_LAG_S` after the tap's onset
      (later means the time axis is not from the onset);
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
    if recording.t0_s > MAX_ONSET_LAG_S:
        raise InputError(
            where,
            f"the first sample is {recording.t0_s:.6g} s after the tap's onset, so the tap "
            "is over before the recording starts: the time axis is not from the onset",
            "give t0_s relative to the tap's onset (read_tap_csv detects the onset of a "
            "file with absolute times)",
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
# reading inputs: one read of what the user named, shared by every reader
# ---------------------------------------------------------------------------

#: Bytes read per chunk by the tap reader (its memory besides the samples).
READ_CHUNK_BYTES = 1 << 20


def content_sha256(content: bytes) -> str:
    """SHA-256 (hex) of an input's bytes: the identity of a tap file everywhere."""
    import hashlib  # here: the command line's start-up does not need it

    return hashlib.sha256(content).hexdigest()


def unique_by_content(
    paths: Sequence[str | os.PathLike[str]], what: str = "a tap CSV"
) -> tuple[list[tuple[str, bytes]], list[tuple[str, str]]]:
    """Each input read once, with files of identical content (SHA-256) kept once.

    Parameters
    ----------
    paths : sequence of path
        The inputs, in order.
    what : str
        What each file should be (for messages).

    Returns
    -------
    kept : list of (str, bytes)
        The first file of each content, in order, with its bytes.
    duplicates : list of (str, str)
        ``(duplicate, original)``: files left out because an earlier one has the
        same bytes (the same tap given twice is one tap, not two).
    """
    kept: list[tuple[str, bytes]] = []
    duplicates: list[tuple[str, str]] = []
    seen: dict[str, str] = {}
    for path in paths:
        content = read_input_bytes(path, what)
        sha = content_sha256(content)
        if sha in seen:
            duplicates.append((str(path), seen[sha]))
            continue
        seen[sha] = str(path)
        kept.append((str(path), content))
    return kept, duplicates


def tap_inputs(taps: Any, what: str, allowed: tuple[type, ...] = ()) -> list[Any]:
    """A list of tap inputs (Recordings or tap CSV paths), refusing what is not one.

    Refuses a single path string (iterating it would give its characters), a
    lone Recording, and elements that are neither a :class:`Recording`, a path, nor
    an instance of ``allowed`` (for example numbers or arrays).

    Parameters
    ----------
    taps : sequence
        The inputs.
    what : str
        Their name in messages (``"relaxed"``).
    allowed : tuple of type
        Further accepted element types (e.g. a stage-1 estimate).
    """
    if isinstance(taps, str | bytes | os.PathLike):
        raise InputError(
            what,
            f"is a single path ({excerpt(os.fsdecode(taps), 60)}), not a list of taps",
            f"pass a list: [{os.fsdecode(taps)!r:.60}]",
        )
    if isinstance(taps, Recording) or not isinstance(taps, Iterable):
        raise InputError(
            what,
            f"must be a list of taps, got {type(taps).__name__}",
            "pass a list of Recordings or tap CSV paths",
        )
    out = list(taps)
    for i, tap in enumerate(out):
        if not isinstance(tap, (Recording, str, os.PathLike, *allowed)):
            raise InputError(
                f"{what}[{i}]",
                f"is of type {type(tap).__name__}, not a tap",
                "pass Recordings (bayesmuscle.recording.Recording) or tap CSV paths",
            )
    return out


def check_duration_s(value: Any, name: str = "tap_duration_s") -> float:
    """A duration argument [s]: a real number, finite and positive (not a string)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InputError(
            name,
            f"must be a number of seconds, got {type(value).__name__} {value!r:.40}",
            f"give e.g. {name}=0.015",
        )
    seconds = float(value)
    if not (math.isfinite(seconds) and seconds > 0):
        raise InputError(
            name, f"must be a positive duration, got {value!r}", f"give e.g. {name}=0.015"
        )
    return seconds


# ---------------------------------------------------------------------------
# tap CSV
# ---------------------------------------------------------------------------


def _chunks(fh) -> Iterator[list[bytes]]:
    """Lines of a binary file in chunks of about :data:`READ_CHUNK_BYTES`."""
    while True:
        lines = fh.readlines(READ_CHUNK_BYTES)
        if not lines:
            return
        yield lines


def _rows_slow(lines: list[str], numbers_: NDArray, where: str) -> NDArray[np.float64]:
    """Parse rows one by one: the located error of the first bad row."""
    out = np.empty((len(lines), 2))
    for k, (lineno, line) in enumerate(zip(numbers_, lines, strict=True)):
        cells = line.split(",")
        if len(cells) != 2:
            raise InputError(
                f"{where} line {lineno}",
                f"expected 2 comma-separated values, found {len(cells)}",
                "use a decimal point and one comma between time and acceleration",
            )
        out[k, 0] = parse_float(cells[0], where, int(lineno), "time_s")
        out[k, 1] = parse_float(cells[1], where, int(lineno), "acceleration_m_s2")
    return out


def _parse_rows(lines: list[str], numbers_: NDArray, where: str) -> NDArray[np.float64]:
    """Rows ``time,acceleration`` of one chunk: NumPy's parser, the slow one on errors."""
    try:
        with np.errstate(all="ignore"):
            rows = np.loadtxt(lines, delimiter=",", dtype=float, ndmin=2, comments=None)
    except ValueError:
        return _rows_slow(lines, numbers_, where)
    if rows.shape[1] != 2 or not np.all(np.isfinite(rows)):
        return _rows_slow(lines, numbers_, where)
    return rows


def _tap_table(fh, where: str) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
    """The samples ``(n, 2)`` of a tap CSV stream and their 1-based line numbers."""
    blocks: list[NDArray[np.float64]] = []
    line_blocks: list[NDArray[np.int32]] = []
    header: list[str] | None = None
    base = 0
    seen_bytes = False
    for k, raw_lines in enumerate(_chunks(fh)):
        if k == 0:
            head = b"".join(raw_lines[:2000])[:65536]
            if b"\x00" in head:
                raise InputError(
                    where, "is not a text file (it contains binary data)", "give a tap CSV as text"
                )
            if raw_lines[0].startswith(b"\xef\xbb\xbf"):
                raw_lines[0] = raw_lines[0][3:]
        lines = [b.decode("latin-1") for b in raw_lines]
        keep = [
            i for i, line in enumerate(lines) if line.strip() and not line.lstrip().startswith("#")
        ]
        seen_bytes = seen_bytes or any(b.strip() for b in raw_lines)
        if base + len(lines) >= 2**31:
            raise InputError(where, "has more than 2^31 lines", "cut the recording around the tap")
        numbers_ = np.asarray(keep, dtype=np.int32) + np.int32(base + 1)
        base += len(lines)
        if header is None and keep:
            first = lines[keep[0]]
            header = [h.strip().strip('"').lower() for h in first.split(",")]
            if tuple(header) != TAP_CSV_HEADER:
                raise header_error(where, header, TAP_CSV_HEADER)
            keep, numbers_ = keep[1:], numbers_[1:]
        if keep:
            blocks.append(_parse_rows([lines[i] for i in keep], numbers_, where))
            line_blocks.append(numbers_)
    if not seen_bytes:
        raise InputError(where, "the file is empty", "give a tap CSV with a header and data")
    if header is None:
        raise InputError(where, "the file has no header or data", "give a tap CSV")
    if not blocks:
        raise InputError(where, "the file has a header but no samples", "export the tap again")
    return np.concatenate(blocks), np.concatenate(line_blocks)


def detect_onset(acceleration_m_s2: NDArray[np.float64]) -> int:
    r"""Index of a tap's onset in a recording: the last quiet sample before its rise.

    The rise is the first sample whose excursion from the initial level
    :math:`a_0` exceeds :data:`ONSET_RISE_FRACTION` of the largest excursion (and
    5 noise sd); the onset is the last sample before it within
    :data:`ONSET_QUIET_SD` noise sd of :math:`a_0`, or the first sample when the
    signal rises from its start. :math:`a_0` is the median of the samples before
    the rise (the first sample if there are fewer than 8), and the noise sd
    :math:`\hat\sigma = 1.4826\,\mathrm{MAD}(\Delta^2 a) / \sqrt 6` (second
    differences nearly cancel the smooth oscillation;
    :func:`bayesmuscle._robust.second_difference_noise_sd`).

    Parameters
    ----------
    acceleration_m_s2 : numpy.ndarray
        The samples [m/s^2].

    Returns
    -------
    int
    """
    a = np.asarray(acceleration_m_s2, dtype=float)
    if a.size < 3:
        return 0
    noise_sd = second_difference_noise_sd(a)

    def rise(level: float) -> int:
        x = np.abs(a - level)
        above = np.flatnonzero(x > max(ONSET_RISE_FRACTION * float(x.max()), 5.0 * noise_sd))
        return int(above[0]) if above.size else 0

    level = float(a[0])
    k = rise(level)
    if k >= 8:
        level = float(np.median(a[:k]))
        k = rise(level)
    quiet = np.flatnonzero(np.abs(a[:k] - level) <= ONSET_QUIET_SD * noise_sd)
    return int(quiet[-1]) if quiet.size else 0


def _time_axis(t: NDArray, acc: NDArray, fs_hz: float, tap_duration_s: float):
    """``t0_s`` of a recording and notes: the file's times, or from a detected onset."""
    if t[0] <= MAX_ONSET_LAG_S and t[-1] > tap_duration_s:
        return float(t[0]), ()
    k = detect_onset(acc)
    if k == 0:
        note = (
            f"the times do not start at the tap's onset (the first is {t[0]:.6g} s): time "
            "is measured from the first sample, where the signal already rises, and the "
            "free oscillation taken from tap_duration_s after it"
        )
    else:
        note = (
            f"the times do not start at the tap's onset (the first is {t[0]:.6g} s): time "
            f"is measured from the onset detected in the signal at sample {k} "
            f"({t[k]:.6g} s in the file), and the free oscillation taken from "
            "tap_duration_s after it"
        )
    return -k / fs_hz, (note,)


def parse_tap_csv(
    content: bytes,
    source: str,
    *,
    tap_duration_s: float = DEFAULT_TAP_DURATION_S,
    check: bool = True,
) -> Recording:
    """Parse the bytes of a tap CSV (as :func:`read_tap_csv` reads a file).

    For callers that keep the bytes they analyse (the store hashes and stores
    them): read once with :func:`read_input_bytes`, then parse.
    """
    return _read_tap(io.BytesIO(content), str(source), tap_duration_s, check)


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
        The tap CSV (see the module docstring for the format): a regular file or a
        pipe with a writer.
    tap_duration_s : float, default 0.015
        Duration of the tap force [s] (the file does not carry it).
    check : bool, default True
        Also run :func:`check_tap` (length, flat and clipped signal).

    Returns
    -------
    Recording
        With ``fs_hz`` from the mean sampling interval and ``t0_s`` the first time;
        for a file whose times cannot be from the tap's onset, ``t0_s`` from the
        onset detected in the signal (:func:`detect_onset`) and
        ``metadata["notes"]`` saying so.

    Raises
    ------
    InputError
        For a missing file, a directory, device, socket or idle FIFO, a binary or
        empty file, a missing or misspelt header, non-numeric, NaN or infinite
        values (with the line number), time that does not increase or is not
        uniformly sampled, and (with ``check``) the problems of :func:`check_tap`.
    """
    where = str(path)
    tap_duration_s = check_duration_s(tap_duration_s)
    fh, _ = _open_input(path, "a tap CSV")
    with fh:
        return _read_tap(fh, where, tap_duration_s, check)


def _read_tap(fh, where: str, tap_duration_s: float, check: bool) -> Recording:
    tap_duration_s = check_duration_s(tap_duration_s)
    try:
        table, lines = _tap_table(fh, where)
    except OSError as exc:
        raise InputError(where, f"cannot be read ({exc.strerror})", "check the file") from None
    t, a = table[:, 0], table[:, 1]
    if t.size < 2:
        raise InputError(where, "only one sample", "export the whole tap")
    with np.errstate(over="ignore", invalid="ignore"):
        dt = np.diff(t)
    if np.any(~(dt > 0)):
        k = int(np.flatnonzero(~(dt > 0))[0])
        raise InputError(
            f"{where} line {lines[k + 1]}",
            f"time does not increase ({t[k]:.9g} s followed by {t[k + 1]:.9g} s)",
            "sort the samples by time and remove duplicates",
        )
    dt_mean = (t[-1] - t[0]) / (t.size - 1)
    if not (math.isfinite(dt_mean) and dt_mean > 0):
        raise InputError(where, "the times span no finite interval", "give times in seconds")
    dev = np.abs(np.subtract(dt, dt_mean, out=dt), out=dt)  # in place: files can be large
    dev /= dt_mean
    k = int(np.argmax(dev))
    if dev[k] > SAMPLING_TOLERANCE:
        raise InputError(
            f"{where} line {lines[k + 1]}",
            f"time is not uniformly sampled: an interval of {(t[k + 1] - t[k]) * 1e3:.4g} ms "
            "against "
            f"a mean of {dt_mean * 1e3:.4g} ms (tolerance {SAMPLING_TOLERANCE:.0%})",
            "export without dropped samples, or resample to a uniform grid",
        )
    fs_hz = 1.0 / dt_mean
    t0_s, notes = _time_axis(t, a, fs_hz, tap_duration_s)
    metadata = {"notes": notes, "file_t0_s": float(t[0])} if notes else {}
    rec = Recording(
        a, fs_hz=fs_hz, t0_s=t0_s, tap_duration_s=tap_duration_s, source=where, metadata=metadata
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
    """Permission bits of a newly created file (:func:`bayesmuscle._io.new_file_mode`)."""
    return _io.new_file_mode()


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (:func:`bayesmuscle._io.atomic_path`)."""
    _io.atomic_write_text(path, text)


# ---------------------------------------------------------------------------
# device export
# ---------------------------------------------------------------------------

#: Canonical column names of :func:`read_device_export`, keyed by the export's names.
DEVICE_EXPORT_COLUMNS: dict[str, str] = {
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
#: The former name of :data:`DEVICE_EXPORT_COLUMNS` (kept for scripts that import
#: it; :data:`bayesmuscle.store.STORE_CSV_COLUMNS` is the store's CSV header).
EXPORT_COLUMNS = DEVICE_EXPORT_COLUMNS
_EXPORT_REQUIRED = ("Subject", "Frequency", "Decrement")
_EXPORT_NUMERIC = ("Frequency", "Stiffness", "Decrement", "Relaxation", "Creep", "Taptime")
#: Lowest and highest logarithmic decrement D the analyses admit (dimensionless): the
#: tap path's prior box of beta (``inference.tap.TapPrior``).
MIN_DECREMENT = 0.1
MAX_DECREMENT = 3.0
#: Admitted range of each numeric export column (open at 0). F and D: the tap path's
#: ranges; S, R and C: wide physical bounds that catch unit and separator mistakes
#: (a factor of 1000) without touching real data (relaxed adults: S 220-380 N/m,
#: tendons up to about 1500 N/m, R 14-30 ms, C 1-2; docs/physics.md section 4).
EXPORT_RANGES: dict[str, tuple[float, float, str]] = {
    "Frequency": (MIN_FREQUENCY_HZ, MAX_FREQUENCY_HZ, "Hz"),
    "Decrement": (MIN_DECREMENT, MAX_DECREMENT, ""),
    "Stiffness": (10.0, 10000.0, "N/m"),
    "Relaxation": (1.0, 500.0, "ms"),
    "Creep": (0.05, 20.0, ""),
    "Taptime": (1.0, 100.0, "ms"),
}


def _export_bytes(path: str | os.PathLike[str]) -> bytes:
    """The bytes of an export, read once (:func:`read_input_bytes`), checked to be text."""
    what = "a device export CSV"
    raw = read_input_bytes(path, what)
    if not raw.strip():
        raise InputError(str(path), "the file is empty", f"give {what} with a header and data")
    if b"\x00" in raw[:65536] and not raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise InputError(
            str(path), "is not a text file (it contains binary data)", f"give {what} as CSV text"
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
        f"{name} {excerpt(cell)} is outside the admitted range {lo:g}-{hi:g}{u}{hint}",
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
        Columns renamed per :data:`DEVICE_EXPORT_COLUMNS` (``F_hz`` the damped frequency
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
    # without comments: a quoted cell (the notes) may span lines
    table = _io.parse_table(text, where, delimiter=delimiter, comments=False)
    if not table.header_line:  # pragma: no cover - _export_bytes rejects empty files
        raise InputError(where, "the file is empty", "give a device export")
    header = [h.strip() or f"column {i}" for i, h in enumerate(table.header, start=1)]
    _check_header(header, where)
    records = []
    for lineno, row in table.rows:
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
                    f"{name} must be a positive number, got {excerpt(cell)}",
                    "remove the rejected tap from the export",
                )
            if cell:
                _check_range(name, value, cell, f"{where} line {lineno}")
                if mark in cell:
                    decimals[name] = max(decimals[name], len(cell.split(mark)[-1]))
            columns[name].append(value)
    df = pd.DataFrame(columns)
    df = df.rename(columns={c: DEVICE_EXPORT_COLUMNS.get(c, _snake(c)) for c in header})
    date_order = ""
    if "measurement_time" in df:
        col = next(c for c in header if DEVICE_EXPORT_COLUMNS.get(c) == "measurement_time")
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
        resolution={DEVICE_EXPORT_COLUMNS[c]: 10.0**-n for c, n in decimals.items()},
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
        canonical = DEVICE_EXPORT_COLUMNS.get(name, _snake(name))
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
