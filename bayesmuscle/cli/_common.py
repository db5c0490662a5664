"""Helpers shared by the subcommand modules (argument conventions, JSON, tables).

Everything a subcommand checks before it starts working lives here: the seed
(:func:`check_seed`), durations and finite numbers (:func:`check_tap_ms`,
:func:`check_finite`), worker counts (:func:`check_workers`) and output paths
(:func:`check_output_file`, :func:`check_output_dir`), so a bad argument is
reported before any analysis runs. This module imports nothing heavy: the
subcommands import the analysis code when they run.
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import sys
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .._json import jsonable
from .._validate import MAX_SEED
from ..errors import InputError


def add_seed(parser: argparse.ArgumentParser, default: int | None = 0) -> None:
    """Add ``--seed N`` (the seed of every random choice of the command)."""
    parser.add_argument(
        "--seed",
        type=int,
        default=default,
        metavar="N",
        help=f"random seed; the same seed gives the same numbers (default {default})",
    )


def add_json(parser: argparse.ArgumentParser) -> None:
    """Add ``--json`` (machine-readable output on stdout)."""
    parser.add_argument("--json", action="store_true", help="print JSON to stdout")


def add_progress(parser: argparse.ArgumentParser) -> None:
    """Add ``--progress/--no-progress`` and ``--quiet`` (default: bars only on a terminal)."""
    parser.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="show progress bars on stderr (default: only when stderr is a terminal)",
    )
    parser.add_argument(
        "--quiet",
        dest="progress",
        action="store_const",
        const=False,
        help="no progress bars (as --no-progress)",
    )


def example(text: str) -> str:
    """An epilog block ``example:`` for a subcommand's ``--help``."""
    return "example:\n  " + "\n  ".join(text.strip().splitlines())


def save_figure(fig, path, dpi: int = 120) -> Path:
    """Write a matplotlib figure (creating the folder); a clear error if it cannot be written."""
    out = check_output_file(path, "figure", FIGURE_SUFFIXES) or Path(path)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=dpi)
    except (OSError, ValueError) as exc:
        raise InputError(
            str(out),
            f"the figure cannot be written ({exc})",
            "give a writable path ending .png, .pdf or .svg",
        ) from None
    return out


def check_seed(args: argparse.Namespace) -> None:
    """Reject a ``--seed`` outside ``[0, 2^63)`` (seeds are stored as 64-bit integers)."""
    seed = getattr(args, "seed", None)
    if seed is not None and not 0 <= seed <= MAX_SEED:
        raise InputError(
            "--seed",
            f"must be a non-negative integer below 2^63, got {seed}",
            "give e.g. --seed 0",
        )


class LazyChoices(Sequence[str]):
    """Choices of an option read from a module only when needed (help or parsing).

    ``LazyChoices("bayesmuscle.inference.state", "MODELS")`` lists that module's
    ``MODELS`` without importing the module when the parser is built, so that
    ``--help`` of other commands stays fast and the choices have one source.
    """

    def __init__(self, module: str, name: str) -> None:
        self._where = (module, name)
        self._items: tuple[str, ...] | None = None

    def _load(self) -> tuple[str, ...]:
        if self._items is None:
            module, name = self._where
            self._items = tuple(getattr(importlib.import_module(module), name))
        return self._items

    def __getitem__(self, i):
        return self._load()[i]

    def __len__(self) -> int:
        return len(self._load())

    def __iter__(self) -> Iterator[str]:
        return iter(self._load())

    def __contains__(self, value: object) -> bool:
        return value in self._load()

    def __repr__(self) -> str:
        return repr(self._load())


#: The state models (``--model``), from :data:`bayesmuscle.inference.state.MODELS`.
STATE_MODELS = LazyChoices("bayesmuscle.inference.state", "MODELS")

#: Longest tap force admitted by ``--tap-ms`` [ms]; a myotonometer's lasts 15 ms.
MAX_TAP_MS = 1000.0


def check_finite(
    value: float,
    option: str,
    *,
    positive: bool = False,
    non_negative: bool = False,
    example: str = "",
) -> float:
    """A finite number (and positive or non-negative if asked), or an InputError."""
    ok = math.isfinite(value) and (not positive or value > 0) and (not non_negative or value >= 0)
    if not ok:
        need = (
            "positive finite" if positive else "non-negative finite" if non_negative else "finite"
        )
        raise InputError(
            option,
            f"must be a {need} number, got {value!r}",
            f"give e.g. {option} {example}".rstrip(),
        )
    return float(value)


def check_tap_ms(value: float, option: str = "--tap-ms") -> float:
    """The tap duration [ms] of ``--tap-ms``: positive, finite, at most :data:`MAX_TAP_MS`."""
    if not (math.isfinite(value) and 0 < value <= MAX_TAP_MS):
        raise InputError(
            option,
            f"must be a tap duration in (0, {MAX_TAP_MS:.0f}] ms, got {value!r}",
            f"give the tap duration in milliseconds, e.g. {option} 15",
        )
    return float(value)


def check_workers(value: int | None, option: str = "--workers") -> int | None:
    """A worker count: ``None`` (one per core) or a positive integer capped at the cores.

    ``--workers 0`` is refused as in every command; more workers than cores only
    slow each other down, so the count is capped at the cores this process may use.
    """
    if value is None:
        return None
    if value < 1:
        raise InputError(option, f"must be at least 1, got {value}", f"give e.g. {option} 2")
    from .._parallel import cores

    return min(int(value), cores())


#: Image formats ``--plot``/``-o`` accept (those matplotlib writes; checked without
#: importing it).
FIGURE_SUFFIXES = (
    ".png",
    ".pdf",
    ".svg",
    ".svgz",
    ".jpg",
    ".jpeg",
    ".tif",
    ".tiff",
    ".webp",
    ".eps",
    ".ps",
    ".pgf",
)


def _nearest_existing(path: Path) -> Path:
    p = path
    while not os.path.lexists(p) and p != p.parent:
        p = p.parent
    return p


def check_output_file(
    path: str | os.PathLike[str] | None, option: str, suffixes: Sequence[str] = ()
) -> Path | None:
    """Check an output file's path before any work; return it (``None`` passes).

    Refused, each with a clear :class:`InputError`, what
    :func:`bayesmuscle._io.output_target` refuses (a path ending in ``/``, a
    directory, a device or socket; a symlink is followed, a named pipe is written
    into), a path under an existing *file* (``FILE/x.csv``), a folder that cannot be
    created or written, and a suffix not in ``suffixes`` (when given). Missing
    folders are created when the file is written.
    """
    if path is None:
        return None
    from .._io import output_target

    text = os.fspath(path)
    fix_name = f"give a file name{' ending ' + ' or '.join(suffixes) if suffixes else ''}"
    if text == "" or text.endswith(("/", os.sep)):
        raise InputError(
            option,
            f"{text!r} names a folder, not a file",
            f"{fix_name}, e.g. {text or './'}out{suffixes[0] if suffixes else ''}",
        )
    p = Path(text)
    if suffixes and p.suffix.lower() not in suffixes:
        raise InputError(
            option, f"{text} has the unsupported extension {p.suffix or '(none)'!r}", fix_name
        )
    try:
        target, is_pipe = output_target(p)
    except InputError as exc:
        raise InputError(option, f"{text} {exc.problem}", fix_name) from None
    if not is_pipe:
        _check_parent(target.parent, option)
    return p


def check_output_dir(path: str | os.PathLike[str] | None, option: str) -> Path | None:
    """Check an output folder's path before any work: a folder, or creatable as one."""
    if path is None:
        return None
    p = Path(path)
    if os.path.lexists(p) and not p.is_dir():
        raise InputError(
            option, f"{p} exists and is not a folder", "give a new or existing folder"
        )
    _check_parent(p, option)
    return p


def _check_parent(folder: Path, option: str) -> None:
    """The nearest existing ancestor of ``folder`` is a writable directory."""
    base = _nearest_existing(folder if str(folder) else Path("."))
    if not base.is_dir():
        raise InputError(
            option,
            f"{base} is a file, so nothing can be written under it",
            "give a path in a folder",
        )
    if not os.access(base, os.W_OK | os.X_OK):
        raise InputError(
            option,
            f"the folder {base} is not writable",
            "give a path in a folder you can write to",
        )


def print_json(obj: Any) -> None:
    """Print ``obj`` as JSON (NaN/inf become null) to stdout."""
    import json

    json.dump(jsonable(obj), sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")


def fmt(x: Any, digits: int = 4) -> str:
    """Format a number for a table (``-`` for None/NaN)."""
    if x is None:
        return "-"
    if isinstance(x, float | np.floating):
        return "-" if not math.isfinite(float(x)) else f"{float(x):.{digits}g}"
    return str(x)


def format_table(rows: Iterable[Sequence[Any]], header: Sequence[str]) -> str:
    """A plain aligned text table."""
    body = [[fmt(c) for c in row] for row in rows]
    widths = [
        max(len(h), *(len(r[i]) for r in body)) if body else len(h) for i, h in enumerate(header)
    ]
    lines = ["  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in body]
    return "\n".join(lines)


def summary_text(summary: dict[str, Any] | None, digits: int = 4) -> str:
    """``mean ± sd [low, high]`` from a JSON SUMMARY dict."""
    if summary is None:
        return "-"
    lo, hi = summary["hdi95"]
    return (
        f"{fmt(summary['mean'], digits)} ± {fmt(summary['sd'], 2)} "
        f"[{fmt(lo, digits)}, {fmt(hi, digits)}]"
    )
