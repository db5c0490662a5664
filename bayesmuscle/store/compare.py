"""Comparing two stored sessions: whether a muscle's state has changed.

Why a module of its own: :func:`compare_sessions` resolves the two sessions and
their analyses in the store (same model, source and condition pair) and reads
their posterior draws; the statistics are
:func:`bayesmuscle.inference.compare.change_probability`, which knows nothing of
the store.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

from .._random import RNGLike, spawn
from ..errors import InputError
from ..inference.compare import Change, change_probability
from ..inference.sampling import load_netcdf
from .connection import _open
from .names import (
    _check_model,
    _condition_label,
    _muscle_id,
    _name,
    _side_label,
    _time_key,
    parse_session_time,
)
from .queries import (
    _analysis_name,
    _check_source,
    _latest_analysis,
    _latest_device,
    _posterior_file,
    _scalar_draws,
)
from .schema import SOURCES

__all__ = ["Comparison", "compare_sessions"]


class Comparison(NamedTuple):
    """Change of a muscle's state between two stored sessions (:func:`compare_sessions`).

    Attributes
    ----------
    subject, muscle : str
    side : str or None
    model : str
    from_session, to_session : str
        Canonical timestamps of sessions A and B.
    from_analysis, to_analysis : int
        The analyses compared.
    converged : (bool, bool)
        Whether each analysis converged.
    changes : dict of str to Change
        Per quantity.
    source : str, default "taps"
        ``"taps"`` or ``"device export"``: the table of the analysis ids.
    reference, loaded : str or None
        For device exports: the pair compared (``"State / Pattern"``).
    """

    subject: str
    muscle: str
    side: str | None
    model: str
    from_session: str
    to_session: str
    from_analysis: int
    to_analysis: int
    converged: tuple[bool, bool]
    changes: dict[str, Change]
    source: str = "taps"
    reference: str | None = None
    loaded: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of ``bayesmuscle db compare --json``.

        A comparison of device-export analyses also has ``"source"``,
        ``"reference"`` and ``"loaded"``.
        """
        out = {
            "subject": self.subject,
            "muscle": self.muscle,
            "side": self.side,
            "model": self.model,
            "from": {
                "session": self.from_session,
                "analysis_id": self.from_analysis,
                "converged": self.converged[0],
            },
            "to": {
                "session": self.to_session,
                "analysis_id": self.to_analysis,
                "converged": self.converged[1],
            },
            "quantities": {q: c.to_dict() for q, c in self.changes.items()},
        }
        if self.source != SOURCES[0]:
            out.update(source=self.source, reference=self.reference, loaded=self.loaded)
        return out


def _resolve_session(
    conn, sid: int, mid: int, text: str, what: str, source: str | None = None
) -> tuple[int, str]:
    """A session of the muscle from its timestamp (any ISO form) or a unique prefix."""
    rows = []
    for src in SOURCES if source is None else (source,):
        rows += conn.execute(
            f"SELECT DISTINCT s.id, s.timestamp FROM sessions s JOIN "
            f"{'measurements' if src == SOURCES[0] else 'device_analyses'} m ON "
            "m.session_id = s.id WHERE s.subject_id = ? AND m.muscle_id = ?",
            (sid, mid),
        ).fetchall()
    rows = list(dict.fromkeys(map(tuple, rows)))
    query = str(text).strip()
    with contextlib.suppress(InputError):
        canonical, _ = parse_session_time(query)
        exact = [r for r in rows if r[1] == canonical]
        if exact:
            return int(exact[0][0]), exact[0][1]
    prefix = query.replace(" ", "T", 1)
    hits = [r for r in rows if r[1].startswith(prefix)] if prefix else []
    stored = ", ".join(sorted((r[1] for r in rows), key=_time_key)) or "none"
    if len(hits) == 1:
        return int(hits[0][0]), hits[0][1]
    if not hits:
        raise InputError(
            what,
            f"no session of this muscle matches {query!r} (sessions: {stored})",
            "give a session timestamp or a unique prefix",
        )
    raise InputError(
        what,
        f"{query!r} matches {len(hits)} sessions ({', '.join(r[1] for r in hits)})",
        "give a longer prefix",
    )


def compare_sessions(
    db: str | os.PathLike[str],
    subject: str,
    muscle: str,
    from_session: str,
    to_session: str,
    *,
    side: str | None = None,
    quantities: Sequence[str] = ("Pi_d", "Pi_T"),
    threshold: float = 0.1,
    model: str | None = None,
    source: str | None = None,
    rng: RNGLike = 0,
) -> Comparison:
    """Posterior probability that a muscle's ``Pi_T`` / ``Pi_d`` changed between two sessions.

    Parameters
    ----------
    db : str or path-like
    subject, muscle : str
    from_session, to_session : str
        Sessions A and B: timestamps (any ISO 8601 form of the stored one) or unique
        prefixes such as a date.
    side : {"L", "R"} or None
    quantities : sequence of str, default ("Pi_d", "Pi_T")
        Scalar posterior variables to compare.
    threshold : float, default 0.1
        Relative change (dimensionless).
    model : str, optional
        Compare analyses of this model (default: that of A's latest analysis; B's
        latest analysis of the same model is used).
    source : {"taps", "device export"}, optional
        Compare analyses of tap files or of device exports (default: A's tap
        analysis if it has one, else its device-export analysis). B's analysis is of
        the same source, and for device exports of the same pair of conditions.
    rng : numpy.random.Generator, int or None, default 0
        For the ratio's draw pairing (one child generator per quantity).

    Returns
    -------
    Comparison
    """
    _check_model(model, allow_none=True)
    qs = list(dict.fromkeys(quantities))
    if not qs:
        raise InputError("quantity", "none given", "give Pi_T and/or Pi_d")
    source = _check_source(source)
    path = Path(db)  # checked by _open
    with _open(path) as conn:
        sid, mid, side_ = _muscle_id(
            conn, _name(subject, "subject"), _name(muscle, "muscle"), side
        )
        sa, ta = _resolve_session(conn, sid, mid, from_session, "--from", source)
        sb, tb = _resolve_session(conn, sid, mid, to_session, "--to", source)
        if sa == sb:
            raise InputError("--from/--to", f"both name session {ta}", "give two sessions")
        a, src = None, source or SOURCES[0]
        if src == SOURCES[0]:
            a = _latest_analysis(conn, sa, mid, model)
        if a is None and source in (None, SOURCES[1]):
            a, src = _latest_device(conn, sa, mid, model), SOURCES[1]
        if a is None:
            of = f" of model {model}" if model else ""
            kind = "device-export analysis" if source == SOURCES[1] else "analysis"
            raise InputError(
                f"session {ta}",
                f"has no {kind}{of}",
                "add its relaxed and tensed taps first (or store a device "
                "export with bayesmuscle myoton --db)",
            )
        pair = labels = None
        if src == SOURCES[0]:
            b = _latest_analysis(conn, sb, mid, a[1])
        else:
            pair = tuple(a[5:9])
            labels = (_condition_label(*pair[:2]), _condition_label(*pair[2:]))
            b = _latest_device(conn, sb, mid, a[1], pair)
        if b is None:
            kind = "device-export analysis" if labels else "analysis"
            what = f" of the pair {labels[0]} -> {labels[1]}" if labels else ""
            raise InputError(
                f"session {tb}",
                f"has no {kind} of model {a[1]}{what}",
                "compare analyses of one model, source and pair (see --model and --source)",
            )
        files = [_posterior_file(conn, path, x[0], src) for x in (a, b)]
    posts = [load_netcdf(f).posterior for f in files]
    changes = {}
    for q, gen in zip(qs, spawn(rng, len(qs)), strict=True):
        xa, xb = (
            _scalar_draws(p, q, _analysis_name(x[0], src))
            for p, x in zip(posts, (a, b), strict=True)
        )
        changes[q] = change_probability(xa, xb, threshold, rng=gen)
    return Comparison(
        subject.strip(),
        muscle.strip(),
        _side_label(side_),
        a[1],
        ta,
        tb,
        int(a[0]),
        int(b[0]),
        (bool(a[3]), bool(b[3])),
        changes,
        src,
        *(labels or (None, None)),
    )
