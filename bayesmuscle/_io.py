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
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

__all__ = ["atomic_path", "atomic_write_text", "new_file_mode"]


def new_file_mode() -> int:
    """Permission bits of a newly created file under the current umask (e.g. 0o644).

    ``tempfile.mkstemp`` creates files readable by the owner only; files written
    atomically get these ordinary permissions instead, so results stay readable by
    a lab's shared group.
    """
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary path to write to; renamed to ``path`` when the block succeeds.

    The temporary file ``.<name>.<random>.tmp`` is created (empty) in the folder of
    ``path``, which is created if missing. If the ``with`` block raises, the
    temporary file is removed and ``path`` is not touched.

    Parameters
    ----------
    path : str or path-like
        The file to write.

    Yields
    ------
    pathlib.Path
        Where to write the file's content (by name: the file exists and is empty).

    Examples
    --------
    >>> with atomic_path("results/table.csv") as tmp:  # doctest: +SKIP
    ...     df.to_csv(tmp)
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, new_file_mode())
        os.replace(tmp, target)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` atomically (UTF-8, newlines as given)."""
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as fh:
        fh.write(text)
