r"""Locale conventions of exported text files: encodings, dates and decimal marks.

Device software writes its exports in the conventions of the computer it runs on.
The same file can be UTF-8 or a Windows code page, its dates day-first or
month-first, its decimals with a point or a comma. Guessing wrong changes the data
silently (a subject written in Cyrillic becomes two subjects, 2026-03-09 becomes
3 September), so this module decides only where the file itself settles the
question and otherwise refuses, naming the option that decides.

Encodings (:func:`decode_text`)
    A byte-order mark decides (UTF-8, UTF-16). Valid UTF-8 is UTF-8 (text in a
    single-byte code page with letters beyond ASCII is practically never valid
    UTF-8). Otherwise each of :data:`GUESSED_ENCODINGS` is tried and scored by the
    shape of its words: a word mixing Cyrillic and Latin letters, or a Latin word
    made mostly of accented letters (``"Èâàíîâ"`` is ``"Иванов"`` read as
    Windows-1252), counts against the reading, as do control characters. The
    reading without such words is taken and reported as a guess; if none is
    clean, the file is refused.

Dates (:func:`parse_dates`)
    ISO 8601 (``2026-03-09``, ``2026-03-09 10:15:00``, ``2026-03-09T10:15``) and
    year-first ``2026/03/09`` are read as year-month-day. Dotted dates
    (``09.03.2026``) are day-first (no locale writes month-first dates with dots).
    Slashed or dashed dates with the year last (``09/03/2026``) are day-first or
    month-first: the column decides when one of its dates has a first field above
    12 (day-first) or a second field above 12 (month-first); when no date settles
    it, ``dayfirst`` must say which. Dates that contradict each other, or the
    option, are refused.

Decimal marks (:func:`decimal_mark`)
    The mark used by most numeric cells; a cell using the other mark is refused
    (``1.257`` in a file of decimal commas is a thousands separator, not 1.257).
"""

from __future__ import annotations

import codecs
import re
import unicodedata
from collections.abc import Sequence
from datetime import datetime
from typing import NamedTuple

from .errors import InputError

__all__ = [
    "GUESSED_ENCODINGS",
    "DecodedText",
    "decimal_mark",
    "decode_text",
    "parse_dates",
]

#: Single-byte encodings tried, in order, for text that is not UTF-8.
GUESSED_ENCODINGS = ("windows-1252", "windows-1251")
_ENCODING_FIX = "give the file's encoding, e.g. --encoding windows-1251 (or save it as UTF-8)"


class DecodedText(NamedTuple):
    """Text of a file and how it was decoded.

    Attributes
    ----------
    text : str
        The decoded text, NFC-normalised (one spelling of "José").
    encoding : str
        The codec used (Python name, e.g. ``"utf-8"``, ``"windows-1251"``).
    guessed : bool
        Whether the encoding is a guess from the letters (reported to the user).
    """

    text: str
    encoding: str
    guessed: bool


_CONTROL = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\x7f-\x9f\ufffd\ufeff]")


def _control_chars(text: str) -> int:
    """Control characters (other than tab and line ends) and replacement characters."""
    return len(_CONTROL.findall(text))


_WORD = re.compile(r"[^\W\d_]+")


def _bad_words(text: str) -> int:
    """Words whose letters are implausible together.

    A word mixing Cyrillic with other letters, or a word of four or more letters
    that are all accented Latin ones (no ASCII letter), which is how Cyrillic text
    in a Windows-1251 file reads as Windows-1252.
    """
    bad = 0
    for word in _WORD.findall(text):
        if word.isascii():
            continue
        cyr = sum("\u0400" <= c <= "\u04ff" for c in word)
        ascii_ = sum(c.isascii() for c in word)
        accented = sum("\u00c0" <= c <= "\u024f" for c in word)
        if (cyr and cyr < len(word)) or (len(word) >= 4 and accented == len(word) and not ascii_):
            bad += 1
    return bad


def _strict(raw: bytes, encoding: str, source: str) -> str:
    try:
        return raw.decode(encoding)
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise InputError(
            f"{source} line {line}",
            f"is not valid {encoding} text (byte 0x{raw[exc.start]:02x} cannot be decoded)",
            _ENCODING_FIX,
        ) from None


def decode_text(raw: bytes, source: str, encoding: str | None = None) -> DecodedText:
    """Decode a text file's bytes: the given encoding, a BOM, UTF-8, or a reported guess.

    Parameters
    ----------
    raw : bytes
        The file's bytes.
    source : str
        The file (for messages).
    encoding : str, optional
        The encoding to use (any Python codec name, e.g. ``"windows-1251"``,
        ``"cp1252"``, ``"utf-8"``); undecodable bytes are then an error. Default:
        detect (module docstring).

    Returns
    -------
    DecodedText

    Raises
    ------
    InputError
        An unknown encoding, bytes the given encoding cannot decode, control
        characters in the text, or a file none of the tried encodings reads cleanly.
    """
    if encoding is not None:
        try:
            name = codecs.lookup(encoding).name
        except LookupError:
            raise InputError(
                "--encoding",
                f"{encoding!r} is not a known encoding",
                "give e.g. utf-8, windows-1251, windows-1252 or latin-1",
            ) from None
        if name == "utf-8" and raw.startswith(codecs.BOM_UTF8):
            name = "utf-8-sig"
        text, guessed = _strict(raw, name, source), False
    elif raw.startswith(codecs.BOM_UTF8):
        name, text, guessed = "utf-8", _strict(raw[3:], "utf-8", source), False
    elif raw.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
        name, text, guessed = "utf-16", _strict(raw, "utf-16", source), False
    else:
        try:
            name, text, guessed = "utf-8", raw.decode("utf-8"), False
        except UnicodeDecodeError:
            name, text, guessed = _guess(raw, source)
    text = text.removeprefix("\ufeff")
    bad = _control_chars(text)
    if bad:
        where = next(i for i, line in enumerate(text.splitlines(), 1) if _control_chars(line))
        raise InputError(
            f"{source} line {where}",
            f"has {bad} control or undecodable character(s) when read as {name}",
            _ENCODING_FIX if not guessed else "check that the file is a text export",
        )
    return DecodedText(unicodedata.normalize("NFC", text), name, guessed)


def _guess(raw: bytes, source: str) -> tuple[str, str, bool]:
    scored = []
    for enc in GUESSED_ENCODINGS:
        try:
            text = raw.decode(enc)
        except UnicodeDecodeError:
            continue
        scored.append((_control_chars(text) + _bad_words(text), enc, text))
    clean = [s for s in scored if s[0] == 0]
    if not clean:
        raise InputError(
            source,
            "is not UTF-8, and neither "
            + " nor ".join(GUESSED_ENCODINGS)
            + " reads it as plausible text",
            _ENCODING_FIX,
        )
    _, enc, text = clean[0]
    return enc, text, True


# ---------------------------------------------------------------------------
# dates
# ---------------------------------------------------------------------------

_TIME = r"(?:[T ,]+(\d{1,2}):(\d{2})(?::(\d{2})(?:[.,](\d{1,6}))?)?\s*([AaPp][Mm])?)?"
_YMD = re.compile(r"(\d{4})([-/.])(\d{1,2})\2(\d{1,2})" + _TIME)
_XXY = re.compile(r"(\d{1,2})([-/.])(\d{1,2})\2(\d{4}|\d{2})" + _TIME)
_TZ = re.compile(r"(?<=\d)(?:Z|[+-]\d{2}:\d{2}|[+-]\d{4})$")


def _clock(groups: Sequence[str | None]) -> tuple[int, int, int, int]:
    hh, mm, ss, frac, ampm = groups
    if hh is None:
        return 0, 0, 0, 0
    h = int(hh)
    if ampm:
        if not 1 <= h <= 12:
            raise ValueError("hour")
        h = h % 12 + (12 if ampm.lower() == "pm" else 0)
    micro = int((frac or "0").ljust(6, "0")[:6])
    return h, int(mm or 0), int(ss or 0), micro


def parse_dates(
    cells: Sequence[str],
    lines: Sequence[int],
    source: str,
    column: str,
    dayfirst: bool | None = None,
) -> tuple[list[datetime | None], str]:
    """Parse a column of dates (module docstring, "Dates").

    Parameters
    ----------
    cells : sequence of str
        The column's text, one cell per row (empty: no date).
    lines : sequence of int
        The file line of each cell (for messages).
    source : str
        The file.
    column : str
        The column's name in the file.
    dayfirst : bool, optional
        ``True``: ``09/03/2026`` is 9 March; ``False``: 3 September. Needed only
        when no date of the column settles the order; an order the column
        contradicts is an error.

    Returns
    -------
    (list of datetime or None, str)
        Naive datetimes (a time-zone suffix is dropped: the date is the one written
        in the file) and the order used: ``"iso"``, ``"day-first"``,
        ``"month-first"`` or ``""`` (no dates).

    Raises
    ------
    InputError
        Text that is not a date, an impossible date, dates contradicting each
        other, and ambiguous dates without ``dayfirst``.
    """
    parsed: list[tuple[int, tuple] | None] = []
    evidence: dict[str, tuple[int, str]] = {}
    kinds = set()
    for cell, line in zip(cells, lines, strict=True):
        text = cell.strip()
        if ":" in text:  # a time, perhaps with a time-zone suffix
            text = _TZ.sub("", text).strip()
        if not text:
            parsed.append(None)
            continue
        m = _YMD.fullmatch(text)
        if m:
            kinds.add("iso")
            parsed.append((line, ("ymd", int(m[1]), int(m[3]), int(m[4]), m.groups()[4:])))
            continue
        m = _XXY.fullmatch(text)
        if not m:
            raise InputError(
                f"{source} line {line}",
                f"{column} {_short(cell)} is not a date",
                "write dates as YYYY-MM-DD (optionally with a time), or DD/MM/YYYY",
            )
        a, b, year = int(m[1]), int(m[3]), int(m[4])
        year += 2000 if len(m[4]) == 2 else 0
        if m[2] == ".":
            kinds.add("dotted")
            parsed.append((line, ("dmy", year, b, a, m.groups()[4:])))
            continue
        kinds.add("xxy")
        if a > 12:
            evidence.setdefault("day-first", (line, cell.strip()))
        if b > 12:
            evidence.setdefault("month-first", (line, cell.strip()))
        parsed.append((line, ("xxy", year, a, b, m.groups()[4:])))
    order = _date_order(evidence, kinds, parsed, source, column, dayfirst)
    out: list[datetime | None] = []
    for item in parsed:
        if item is None:
            out.append(None)
            continue
        line, (kind, year, x, y, clock) = item
        if kind == "xxy":
            day, month = (x, y) if order == "day-first" else (y, x)
        elif kind == "dmy":
            month, day = x, y
        else:
            month, day = x, y
        try:
            out.append(datetime(year, month, day, *_clock(clock)))
        except ValueError:
            raise InputError(
                f"{source} line {line}",
                f"{column} {cells[lines.index(line)].strip()!r} is not a valid date "
                f"(read {order or 'year-month-day'})",
                "fix the date in the export",
            ) from None
    label = order or ("iso" if "iso" in kinds else ("day-first" if kinds else ""))
    return out, label


def _date_order(evidence, kinds, parsed, source, column, dayfirst) -> str:
    if "xxy" not in kinds:
        return ""
    if len(evidence) == 2:
        (l1, c1), (l2, c2) = evidence["day-first"], evidence["month-first"]
        raise InputError(
            source,
            f"{column} mixes day-first (line {l1}: {c1!r}) and month-first (line {l2}: "
            f"{c2!r}) dates",
            "export the dates in one format",
        )
    if evidence:
        ((order, (line, cell)),) = evidence.items()
        if dayfirst is not None and dayfirst != (order == "day-first"):
            given = "--dayfirst" if dayfirst else "--monthfirst"
            raise InputError(
                f"{source} line {line}",
                f"{column} {_short(cell)} can only be {order}, but {given} was given",
                f"leave out {given}",
            )
        return order
    if dayfirst is None:
        line, (_, year, a, b, _) = next(p for p in parsed if p is not None and p[1][0] == "xxy")
        text = f"{a:02d}/{b:02d}/{year}"
        raise InputError(
            f"{source} line {line}",
            f"{column} {text!r} may be day-first ({a} {_MONTHS[b - 1]}) or month-first "
            f"({b} {_MONTHS[a - 1]}), and no date in the file settles it",
            "give --dayfirst or --monthfirst (dayfirst= in Python)",
        )
    return "day-first" if dayfirst else "month-first"


def _short(text: str, limit: int = 24) -> str:
    """A short, printable, quoted excerpt of a cell for a message (never a whole line)."""
    clean = " ".join("".join(c if c.isprintable() else "?" for c in text).split())
    return repr(clean if len(clean) <= limit else clean[: limit - 3] + "...")


_MONTHS = (
    "January",
    "February",
    "March",
    "April",
    "May",
    "June",
    "July",
    "August",
    "September",
    "October",
    "November",
    "December",
)


# ---------------------------------------------------------------------------
# decimal marks
# ---------------------------------------------------------------------------

_POINT = re.compile(r"[+-]?\d*\.\d+(?:[eE][+-]?\d+)?")
_COMMA = re.compile(r"[+-]?\d*,\d+(?:[eE][+-]?\d+)?")


def decimal_mark(cells: Sequence[tuple[int, str, str]], source: str) -> str:
    """The decimal mark of a file's numeric cells, refusing cells that use the other one.

    Parameters
    ----------
    cells : sequence of (int, str, str)
        ``(line, column, text)`` of every numeric cell.
    source : str

    Returns
    -------
    str
        ``"."`` or ``","`` (``"."`` when no cell has a decimal part).

    Raises
    ------
    InputError
        A cell with both marks (a thousands separator), or a cell using the mark the
        rest of the file does not use.
    """
    point, comma = [], []
    for line, column, text in cells:
        t = text.strip()
        if "." in t and "," in t:
            raise InputError(
                f"{source} line {line}",
                f"{column} value {_short(t)} has both a decimal point and a comma (a thousands "
                "separator?)",
                "export numbers without thousands separators",
            )
        if _POINT.fullmatch(t):
            point.append((line, column, t))
        elif _COMMA.fullmatch(t):
            comma.append((line, column, t))
    if point and comma:
        major, minor = (comma, point) if len(comma) >= len(point) else (point, comma)
        line, column, t = minor[0]
        mark, other = ("comma", "point") if major is comma else ("point", "comma")
        raise InputError(
            f"{source} line {line}",
            f"{column} value {_short(t)} uses a decimal {other} while the file's other "
            f"{len(major)} decimal values use a decimal {mark} (a thousands separator "
            "read as a decimal mark?)",
            "export numbers with one decimal mark and no thousands separators",
        )
    return "," if comma else "."
