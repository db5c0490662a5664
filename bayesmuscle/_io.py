"""File input and output: one read of what the user named, one table reader, one atomic write.

Reading
    Every reader takes its input through :func:`read_input_bytes` (or
    :func:`read_text`): a regular file, or a pipe with a writer, read once; a
    directory, a device, a socket or a pipe nobody writes to is refused with an
    :class:`~bayesmuscle.errors.InputError`, as is a binary or empty file. The
    delimited tables (a batch's and a fatigue protocol's ``MANIFEST.csv``,
    ``SERIES.csv``, ``ENDURANCE.csv``, a device export) are split into header and
    rows by :func:`parse_table`; each reader checks them with its own located
    messages (``"<file> line <n>"``). Messages quote file content only as short
    sanitised excerpts (:func:`excerpt`).

Writing
    Results, records, tables, netCDF posteriors and tap files are written so that a
    reader never sees half a file and an interrupted run leaves no broken one. Every
    writer goes through :func:`atomic_path`: the data go to a temporary file in the
    target's folder (so the rename cannot cross file systems), which gets ordinary
    permissions (:func:`new_file_mode`) and is renamed over the target with
    :func:`os.replace` (atomic on POSIX and Windows) only when the writing
    succeeded; on any error the temporary file is removed and the target is left as
    it was. Temporary names are ``.<name>.<random>.tmp``, hidden and recognisable,
    so a run can remove those an earlier crash left behind.

    What is written is what the user named (:func:`output_target`): a symlink is
    written through (its target is replaced, the link stays), a named pipe is
    written into (``/dev/stdout`` piped to another program, ``>(gzip > x)``), and a
    directory, a device or a socket is refused with an
    :class:`~bayesmuscle.errors.InputError`, as is a path ending in ``/``. A full
    disk is an :class:`~bayesmuscle.errors.InputError` too, found before a large
    write where its size is known (``expected_bytes``: HDF5 must never meet a full
    disk, it crashes the process) and otherwise when the write fails.

CSV files for spreadsheets
    A text cell that begins with ``=``, ``+``, ``-`` or ``@`` (or a tab or
    carriage return) is a formula to Excel, LibreOffice and Google Sheets: a
    subject named ``=1+cmd|' /C calc'!A0`` would run when the table is opened.
    Every CSV the package writes for spreadsheets (a batch's ``results.csv``,
    ``db export``, the device-export and demo tables) passes its text cells through
    :func:`spreadsheet_safe`, OWASP's rule: such a cell gets a leading ``'``, which
    the spreadsheet shows as text. Numbers are never changed (``-0.5`` stays a
    number); Parquet and JSON outputs are not escaped.
"""

from __future__ import annotations

import contextlib
import csv
import difflib
import errno
import io
import math
import os
import shutil
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

from .errors import InputError

__all__ = [
    "EXCERPT_CHARS",
    "TextTable",
    "atomic_path",
    "atomic_write_text",
    "data_lines",
    "excerpt",
    "header_error",
    "new_file_mode",
    "output_target",
    "parse_float",
    "parse_table",
    "read_input_bytes",
    "read_table",
    "read_text",
    "spreadsheet_safe",
    "spreadsheet_safe_frame",
]

# ---------------------------------------------------------------------------
# reading inputs: one read of what the user named, shared by every reader
# ---------------------------------------------------------------------------

#: Longest excerpt of a file's content an error message quotes [characters].
EXCERPT_CHARS = 24


def excerpt(text: str | bytes, limit: int = EXCERPT_CHARS, *, quote: bool = True) -> str:
    """A short, sanitised excerpt of file content for an error message.

    Control and other non-printable characters become ``?``, runs of white space
    one space, and text longer than ``limit`` characters is cut with ``...``: a
    message never echoes whole lines of a file that may not be what it claims to be.
    Quoted with :func:`repr` unless ``quote=False``.
    """
    if isinstance(text, bytes):
        text = text.decode("latin-1")
    clean = " ".join("".join(c if c.isprintable() else "?" for c in text).split())
    if len(clean) > limit:
        clean = clean[: max(limit - 3, 1)] + "..."
    return repr(clean) if quote else clean


def _special_file_error(p: Path, mode: int, what: str) -> InputError:
    kind = (
        "a character device"
        if stat.S_ISCHR(mode)
        else "a block device"
        if stat.S_ISBLK(mode)
        else "a socket"
        if stat.S_ISSOCK(mode)
        else "not a regular file"
    )
    return InputError(str(p), f"is {kind}, not a file", f"give the path of {what}")


def _open_input(path: str | os.PathLike[str], what: str) -> tuple[io.BufferedIOBase, bool]:
    """Open an input for reading once, refusing what could block or never end.

    Regular files are opened as usual. A pipe (``-`` is not special: use
    ``/dev/stdin``; ``<(...)`` and ``/dev/stdin`` are pipes) is opened without
    blocking: if nothing writes to it, it is refused instead of waiting forever.
    Directories, devices and sockets are refused before opening.

    Returns
    -------
    file, bool
        The binary file and whether it is a pipe.
    """
    p = Path(path)
    try:
        mode = os.stat(p).st_mode
    except FileNotFoundError:
        raise InputError(str(p), "no such file", f"check the path of {what}") from None
    except OSError as exc:
        raise InputError(str(p), f"cannot be read ({exc.strerror})", "check the path") from None
    if stat.S_ISDIR(mode):
        raise InputError(str(p), "is a directory, not a file", f"give the path of {what}")
    if stat.S_ISREG(mode):
        try:
            return open(p, "rb"), False
        except OSError as exc:
            raise InputError(
                str(p), f"cannot be read ({exc.strerror})", "check permissions"
            ) from None
    if not stat.S_ISFIFO(mode):
        raise _special_file_error(p, mode, what)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as exc:
        raise InputError(str(p), f"cannot be read ({exc.strerror})", "check permissions") from None
    try:
        first = os.read(fd, 1)
    except BlockingIOError:  # a writer is there and has not written yet: wait for it
        first = None
    except OSError as exc:
        os.close(fd)
        raise InputError(str(p), f"cannot be read ({exc.strerror})", "check the pipe") from None
    if first == b"":
        os.close(fd)
        raise InputError(
            str(p),
            "is a pipe with nothing written to it (no program is writing, or it wrote nothing)",
            f"give the path of {what}, or start the program that writes it first",
        )
    os.set_blocking(fd, True)
    fh = io.BufferedReader(_Prefixed(fd, first or b""))
    return fh, True


class _Prefixed(io.RawIOBase):
    """A raw reader of a file descriptor that first returns bytes already read."""

    def __init__(self, fd: int, prefix: bytes) -> None:
        self._fd, self._prefix = fd, prefix

    def readable(self) -> bool:
        return True

    def readinto(self, buf) -> int:
        if self._prefix:
            n = min(len(buf), len(self._prefix))
            buf[:n] = self._prefix[:n]
            self._prefix = self._prefix[n:]
            return n
        data = os.read(self._fd, len(buf))
        buf[: len(data)] = data
        return len(data)

    def close(self) -> None:
        if not self.closed:
            os.close(self._fd)
        super().close()


def read_input_bytes(path: str | os.PathLike[str], what: str) -> bytes:
    """The bytes of one input, read once (a regular file or a pipe with a writer).

    Callers that parse, hash and store an input use these same bytes, so a pipe
    (``/dev/stdin``, ``<(...)``) is read once and a file that changes meanwhile
    cannot give a stored copy that differs from what was analysed.

    Raises
    ------
    InputError
        A missing file, a directory, a device or socket, a pipe nobody writes to,
        or a read error.
    """
    fh, _ = _open_input(path, what)
    try:
        with fh:
            return fh.read()
    except OSError as exc:
        raise InputError(str(path), f"cannot be read ({exc.strerror})", "check the file") from None


def _decode(raw: bytes, p: str, what: str) -> str:
    if b"\x00" in raw[:65536]:
        raise InputError(
            p, "is not a text file (it contains binary data)", f"give {what} as CSV text"
        )
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
        if sum(not (c.isprintable() or c.isspace()) for c in text[:4096]) > 8:
            raise InputError(
                p, "is not a text file (undecodable bytes)", f"give {what} as CSV text"
            ) from None
        return text


def read_text(path: str | os.PathLike[str], what: str) -> str:
    """Read a text file for a reader, with clear errors for missing/binary/empty files.

    Parameters
    ----------
    path : str or path-like
        The file (a regular file or a pipe with a writer; see :func:`read_input_bytes`).
    what : str
        What the file should be (used in messages), e.g. ``"a tap CSV"``.

    Returns
    -------
    str
        The file's text (UTF-8, a leading BOM removed; Latin-1 accepted as fallback).
    """
    raw = read_input_bytes(path, what)
    if not raw.strip():
        raise InputError(str(path), "the file is empty", f"give {what} with a header and data")
    return _decode(raw, str(path), what)


def header_error(path: str, found: list[str], expected: tuple[str, ...]) -> InputError:
    """An :class:`InputError` for a wrong CSV header, suggesting the closest names.

    Column names are quoted only as short sanitised excerpts (:func:`excerpt`), and
    a first line with no name close to any expected one is not quoted at all
    (it may be a line of a file that is not a table).
    """
    close_any = any(
        difflib.get_close_matches(name, expected, n=1, cutoff=0.6) or name in expected
        for name in found
    )
    missing = [name for name in expected if name not in found]
    if not close_any:
        problem = f"the first line is not the header {','.join(expected)}"
        if missing:
            problem += f"; missing column(s) {', '.join(missing)}"
        return InputError(path, problem, f"give a CSV whose header line is {','.join(expected)}")
    hints = []
    for name in found:
        if name not in expected:
            close = difflib.get_close_matches(name, expected, n=1, cutoff=0.6)
            hints.append(
                f"{excerpt(name)} (did you mean {close[0]!r}?)" if close else excerpt(name)
            )
    shown = ",".join(n if n in expected else excerpt(n, quote=False) for n in found[:8])
    problem = f"the header is {shown or '(empty)'}{',...' if len(found) > 8 else ''}"
    if missing:
        problem += f"; missing column(s) {', '.join(missing)}"
    if hints:
        problem += f"; unexpected {', '.join(hints[:4])}"
    return InputError(path, problem, f"use the header line {','.join(expected)}")


def parse_float(text: str, path: str, line: int, column: str) -> float:
    """Parse one numeric CSV cell (decimal point or comma) with a located error."""
    s = text.strip().replace(",", ".")
    try:
        value = float(s)
    except ValueError:
        raise InputError(
            f"{path} line {line}",
            f"{column} value {excerpt(text.strip())} is not a number",
            "fix or remove that row",
        ) from None
    if not math.isfinite(value):
        raise InputError(
            f"{path} line {line}",
            f"{column} value {excerpt(text.strip())} is NaN or infinite",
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


class TextTable(NamedTuple):
    """The cells of a delimited text table (:func:`read_table`, :func:`parse_table`).

    Attributes
    ----------
    source : str
        The file, as messages name it.
    header_line : int
        1-based line of the header (0 when the table has no lines).
    header : list of str
        The header's cells as written (empty when the table has no lines).
    rows : list of (int, list of str)
        Each data row's 1-based first line and its cells as written.
    """

    source: str
    header_line: int
    header: list[str]
    rows: list[tuple[int, list[str]]]

    def where(self, line: int) -> str:
        """``"<source> line <line>"``, the place a located message names."""
        return f"{self.source} line {line}"


def parse_table(
    text: str, source: str, *, delimiter: str = ",", comments: bool = True
) -> TextTable:
    """The header and rows of a delimited text (:mod:`csv` quoting), blank rows left out.

    Parameters
    ----------
    text : str
    source : str
        The file, as messages name it.
    delimiter : str, default ","
    comments : bool, default True
        Leave out lines starting with ``#`` (then every row is one line); without
        comments a quoted cell may span lines (a device export's notes).

    Returns
    -------
    TextTable
        The first row is the header; the callers check it and the rows, with their
        own located messages (:meth:`TextTable.where`).
    """
    if comments:
        rows = [(n, next(csv.reader([line], delimiter=delimiter))) for n, line in data_lines(text)]
    else:
        reader = csv.reader(io.StringIO(text), delimiter=delimiter)
        rows, first = [], 1
        for cells in reader:
            if any(c.strip() for c in cells):
                rows.append((first, cells))
            first = reader.line_num + 1
    if not rows:
        return TextTable(source, 0, [], [])
    return TextTable(source, rows[0][0], rows[0][1], rows[1:])


def read_table(
    path: str | os.PathLike[str], what: str, *, delimiter: str = ",", comments: bool = True
) -> TextTable:
    """Read a delimited text file into a :class:`TextTable` (:func:`parse_table`).

    Parameters
    ----------
    path : str or path-like
    what : str
        What the file should be (for messages), e.g. ``"a batch manifest"``.
    delimiter, comments
        As :func:`parse_table`.

    Raises
    ------
    InputError
        For a missing, binary or empty file (:func:`read_text`).
    """
    return parse_table(read_text(path, what), str(path), delimiter=delimiter, comments=comments)


# ---------------------------------------------------------------------------
# atomic writes
# ---------------------------------------------------------------------------

#: Errors of a full disk or quota.
_FULL = (errno.ENOSPC, errno.EDQUOT)


def _is_full(exc: OSError) -> bool:
    """A full disk, also as HDF5 reports it (an OSError whose text carries errno 28)."""
    return exc.errno in _FULL or "No space left on device" in str(exc)


#: Free space [bytes] kept beyond a write's expected size.
FREE_MARGIN_BYTES = 1 << 20


def new_file_mode() -> int:
    """Permission bits of a newly created file under the current umask (e.g. 0o644).

    ``tempfile.mkstemp`` creates files readable by the owner only; files written
    atomically get these ordinary permissions instead, so results stay readable by
    a lab's shared group.
    """
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def output_target(path: str | os.PathLike[str]) -> tuple[Path, bool]:
    """What writing to ``path`` writes: the file (symlinks followed) and if it is a pipe.

    Returns
    -------
    pathlib.Path, bool
        The real file to replace (or the pipe), and ``True`` for a named pipe.

    Raises
    ------
    InputError
        For a path ending in ``/``, a directory, a device or a socket, or a path
        under an existing file.
    """
    text = os.fspath(path)
    if text == "" or text.endswith(("/", os.sep)):
        raise InputError(text or "''", "names a folder, not a file", "give a file name")
    target = Path(os.path.realpath(text)) if os.path.islink(text) else Path(text)
    try:
        mode = os.stat(target).st_mode
    except FileNotFoundError:
        return target, False
    except NotADirectoryError:
        raise InputError(
            text, "lies under a file, not a folder", "give a path in a folder"
        ) from None
    if stat.S_ISREG(mode):
        return target, False
    if stat.S_ISFIFO(mode):
        return target, True
    kind = "a directory" if stat.S_ISDIR(mode) else "a device or socket, not a regular file"
    raise InputError(text, f"is {kind}", "give the name of a file to write")


def _check_space(folder: Path, expected_bytes: int | None, name: str) -> None:
    if not expected_bytes:
        return
    try:
        free = shutil.disk_usage(folder).free
    except OSError:  # cannot tell: the write itself will say
        return
    need = 2 * int(expected_bytes) + FREE_MARGIN_BYTES
    if free < need:
        raise InputError(
            name,
            f"not enough free disk space: about {need / 1e6:.1f} MB needed, "
            f"{free / 1e6:.1f} MB free in {folder}",
            "free some space or write elsewhere; nothing was written",
        )


def _full_disk(name: str, exc: OSError) -> InputError:
    return InputError(
        name,
        f"the disk is full ({exc.strerror or 'no space left'})",
        "free some space or write elsewhere; nothing was written",
    )


@contextlib.contextmanager
def atomic_path(
    path: str | os.PathLike[str], *, expected_bytes: int | None = None
) -> Iterator[Path]:
    """A temporary path to write to; renamed to ``path`` when the block succeeds.

    The temporary file ``.<name>.<random>.tmp`` is created (empty) in the folder of
    the file written (:func:`output_target`: a symlink's target), which is created
    if missing. If the ``with`` block raises, the temporary file is removed and
    ``path`` is not touched. For a named pipe the temporary file is in the system's
    temporary folder and its bytes are written into the pipe at the end.

    Parameters
    ----------
    path : str or path-like
        The file to write.
    expected_bytes : int, optional
        About how large the file will be: the write is refused beforehand when the
        disk has less than twice that free (plus :data:`FREE_MARGIN_BYTES`).

    Yields
    ------
    pathlib.Path
        Where to write the file's content (by name: the file exists and is empty).

    Raises
    ------
    InputError
        For what :func:`output_target` refuses, a folder that cannot be created or
        written, a pipe nobody reads, and a full disk. Nothing is written then.

    Examples
    --------
    >>> with atomic_path("results/table.csv") as tmp:  # doctest: +SKIP
    ...     df.to_csv(tmp)
    """
    import tempfile

    name = os.fspath(path)
    target, is_pipe = output_target(path)
    folder = Path(tempfile.gettempdir()) if is_pipe else target.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
        _check_space(folder, expected_bytes, name)
        fd, tmp_name = tempfile.mkstemp(dir=folder, prefix=f".{target.name}.", suffix=".tmp")
    except FileExistsError:
        raise InputError(
            name, "lies under a file, not a folder", "give a path in a folder"
        ) from None
    except OSError as exc:
        if _is_full(exc):
            raise _full_disk(name, exc) from None
        raise InputError(
            name,
            f"cannot be written in {folder} ({exc.strerror})",
            "give a path in a folder you can write to",
        ) from None
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        try:
            yield tmp
        except OSError as exc:
            if _is_full(exc):
                raise _full_disk(name, exc) from None
            raise
        if is_pipe:
            _into_pipe(tmp, target, name)
        else:
            os.chmod(tmp, new_file_mode())
            try:
                os.replace(tmp, target)
            except OSError as exc:
                raise InputError(
                    name,
                    f"cannot be replaced ({exc.strerror})",
                    "check the permissions of its folder",
                ) from None
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def _into_pipe(tmp: Path, pipe: Path, name: str) -> None:
    """Copy a finished temporary file into a named pipe (refused if nobody reads it)."""
    try:
        fd = os.open(pipe, os.O_WRONLY | os.O_NONBLOCK)
    except OSError as exc:
        if exc.errno == errno.ENXIO:
            raise InputError(
                name, "is a pipe that nothing reads", "start the program that reads it first"
            ) from None
        raise InputError(name, f"cannot be written ({exc.strerror})", "check the pipe") from None
    os.set_blocking(fd, True)
    with open(fd, "wb", closefd=True) as out, open(tmp, "rb") as src:
        shutil.copyfileobj(src, out)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` atomically (UTF-8, newlines as given)."""
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as fh:
        fh.write(text)


#: First characters that make a spreadsheet cell a formula (OWASP, CSV injection).
FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")


def spreadsheet_safe(value: object) -> object:
    """A CSV cell that a spreadsheet shows as text: ``'`` before a formula's start.

    Only strings are changed, and only those beginning with one of
    :data:`FORMULA_STARTS` (module docstring); numbers and other values are
    returned as they are.
    """
    if isinstance(value, str) and value.startswith(FORMULA_STARTS):
        return "'" + value
    return value


def spreadsheet_safe_frame(df):
    """A copy of a :class:`pandas.DataFrame` with every text cell :func:`spreadsheet_safe`.

    Columns of numbers are untouched; text (object or string) columns are mapped.
    """
    from pandas.api.types import is_object_dtype, is_string_dtype

    out = df.copy()
    for name in out.columns:
        col = out[name]
        if is_object_dtype(col) or is_string_dtype(col):
            out[name] = col.astype(object).map(spreadsheet_safe)
    return out
