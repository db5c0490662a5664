"""Atomic file writes: one context manager for every file the package writes.

Why a module of its own: results, records, tables, netCDF posteriors and tap
files are written so that a reader never sees half a file and an interrupted
run leaves no broken one. Every writer goes through :func:`atomic_path`: the
data go to a temporary file in the target's folder (so the rename cannot cross
file systems), which gets ordinary permissions (:func:`new_file_mode`) and is
renamed over the target with :func:`os.replace` (atomic on POSIX and Windows) only
when the writing succeeded; on any error the temporary file is removed and the
target is left as it was. Temporary names are ``.<name>.<random>.tmp``, hidden
and recognisable, so a run can remove those an earlier crash left behind.

What is written is what the user named (:func:`output_target`): a symlink is
written through (its target is replaced, the link stays), a named pipe is written
into (``/dev/stdout`` piped to another program, ``>(gzip > x)``), and a directory,
a device or a socket is refused with an
:class:`~bayesmuscle.errors.InputError`, as is a path ending in ``/``. A full disk
is an :class:`~bayesmuscle.errors.InputError` too, found before a large write
where its size is known (``expected_bytes``: HDF5 must never meet a full disk, it
crashes the process) and otherwise when the write fails.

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
import errno
import os
import shutil
import stat
from collections.abc import Iterator
from pathlib import Path

from .errors import InputError

__all__ = [
    "atomic_path",
    "atomic_write_text",
    "new_file_mode",
    "output_target",
    "spreadsheet_safe",
    "spreadsheet_safe_frame",
]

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
