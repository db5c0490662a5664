"""Pairing conditions for a study: how to pair when not told, and what to say when nothing pairs.

Why a module of its own: the command line (``myoton --population``, ``db
population``) pairs a reference and a loaded condition by State or by Pattern
(:func:`bayesmuscle.export.find_pairs`); :func:`guess_pair_by` chooses which when the
user did not say, and :func:`pairing_error` turns a pairing that matches nothing into
an :class:`~bayesmuscle.errors.InputError` naming the closest State or Pattern.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

from ..errors import InputError

__all__ = ["guess_pair_by", "pairing_error"]


def _close_hint(value: str, known: Sequence[str]) -> str:
    """`` (did you mean 'X'?)`` for the closest known text (case ignored first)."""
    import difflib

    lower = {k.lower(): k for k in known}
    hit = lower.get(value.lower())
    if hit is None:
        words = sorted({w for k in known for w in k.split()})
        close = difflib.get_close_matches(value, [*known, *words], n=1, cutoff=0.5)
        hit = close[0] if close else None
    return f" (did you mean {hit!r}?)" if hit else ""


def guess_pair_by(table, reference: str) -> Literal["state", "pattern"]:
    """How to pair when the user did not say: by State if ``reference`` is one, else by Pattern.

    ``table`` is a taps or conditions table with ``state`` and ``pattern`` columns.
    Falls back to ``"state"`` (whose error then lists the States) when no Pattern
    contains ``reference`` either and the table has several States.
    """
    states = {str(v) for v in table["state"].fillna("")} if "state" in table else set()
    if reference in states:
        return "state"
    patterns = {str(v) for v in table["pattern"].fillna("")} if "pattern" in table else set()
    if any(reference and reference in p for p in patterns) or len(states) <= 1:
        return "pattern"  # with one State only, only Patterns can be paired
    return "state"


def pairing_error(conditions, pair_by: str, reference: str, loaded: str) -> InputError:
    """The error for a reference -> loaded pairing that matches no pair, with a hint.

    Names the closest State or Pattern text of the table (``did you mean``), and
    lists what the table has.
    """
    col = "State" if pair_by == "state" else "Pattern"
    values = (
        sorted({str(v) for v in conditions[pair_by].fillna("")} - {""})
        if pair_by in conditions
        else []
    )
    more = f" and {len(values) - 8} more" if len(values) > 8 else ""
    listed = (", ".join(repr(v) for v in values[:8]) + more) or "none"
    has_ref = reference in values if pair_by == "state" else any(reference in v for v in values)
    if not has_ref:
        how = "" if pair_by == "state" else " containing"
        problem = f"no {col}{how} {reference!r}{_close_hint(reference, values)}"
    else:
        want = loaded
        if pair_by == "pattern":
            ref = next(v for v in values if reference in v)
            want = ref.replace(reference, loaded)
        problem = (
            f"no {col} {want!r} to pair with the reference {reference!r} "
            f"(same subject, site and date){_close_hint(want, values)}"
        )
    return InputError(
        f"pairing by {pair_by} ({reference!r} -> {loaded!r})",
        f"{problem}; the {col}s: {listed}",
        "give --reference and --loaded exactly as the export writes them (case and "
        "punctuation count), or --pair-by state/pattern",
    )
