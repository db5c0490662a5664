"""Comparing two stored sessions: whether a muscle's state has changed.

Why a module of its own: :func:`compare_sessions` resolves the two sessions and
their analyses (same model, source and condition pair) or device conditions in the
store and reads their posterior draws; the statistics are
:func:`bayesmuscle.inference.compare.calibrated_change` (and, uncalibrated,
:func:`~bayesmuscle.inference.compare.change_probability`), which know nothing of
the store.

Calibration
    By default every quantity is compared as a change of the *true underlying
    value*: each session's posterior is widened by the between-session variance of
    the site and quantity, estimated from the sessions of that site of every other
    subject in the store (the subject compared is left out: its own change is not
    noise), or the published prior where they are too few
    (:func:`bayesmuscle.store.repeated.site_between_session`), or from a
    reliability study's MDC95 given by the user; the result says which, and
    whether the change exceeds the site's MDC95.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from collections.abc import Mapping, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from .._random import RNGLike, spawn
from ..errors import InputError
from ..inference.compare import Change, calibrated_change, change_probability
from ..inference.sampling import load_netcdf, summarize
from ..reliability.change import BetweenSession
from ..reliability.session import DEVICE_QUANTITIES
from ..reliability.variance import MDC_FACTOR
from .conditions import _latest_condition, condition_values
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
from .repeated import site_between_session
from .schema import SOURCES

__all__ = ["Comparison", "compare_sessions"]
#: Posterior draws of a device quantity's Student-t per session.
_DEVICE_DRAWS = 8000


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
        For device exports: the pair compared (``"State / Pattern"``), or for device
        conditions the condition (``loaded`` None).
    kind : str, default "analysis"
        ``"condition"`` when every quantity is a device quantity of the stored
        conditions (the ids are then those of ``device_conditions``).
    """

    subject: str
    muscle: str
    side: str | None
    model: str | None
    from_session: str
    to_session: str
    from_analysis: int
    to_analysis: int
    converged: tuple[bool, bool]
    changes: dict[str, Change]
    source: str = "taps"
    reference: str | None = None
    loaded: str | None = None
    kind: str = "analysis"

    def to_frame(self):
        """The comparison as a table, one row per quantity (:meth:`Change.to_row`).

        Returns
        -------
        pandas.DataFrame
            Index ``quantity``; the columns of :meth:`Change.to_row` after
            ``subject``, ``muscle``, ``side``, ``model``, ``from_session``,
            ``to_session``, ``from_analysis``, ``to_analysis``.
        """
        import pandas as pd

        key = {k: getattr(self, k) for k in self._fields[:8]}
        rows = [key | c.to_row() for c in self.changes.values()]
        return pd.DataFrame(rows, index=pd.Index(list(self.changes), name="quantity"))

    def summary(self):
        """The comparison's table (:meth:`to_frame`)."""
        return self.to_frame()

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of ``bayesmuscle db compare --json``.

        A comparison of device-export analyses also has ``"source"``,
        ``"reference"`` and ``"loaded"``; one of device conditions ``"kind":
        "condition"``.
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
        if self.kind != "analysis":
            out["kind"] = self.kind
        return out


def _instant_equal(stored: str, when: datetime) -> bool:
    """Whether a stored aware timestamp is the aware instant ``when``."""
    other = datetime.fromisoformat(stored)
    return when.tzinfo is not None and other.tzinfo is not None and other == when


def _resolve_session(
    conn, sid: int, mid: int, text: str, what: str, source: str | None = None
) -> tuple[int, str]:
    """A session of the muscle from its timestamp (any ISO form) or a unique prefix."""
    rows = []
    tables = {SOURCES[0]: ("measurements",), SOURCES[1]: ("device_analyses", "device_conditions")}
    for src in SOURCES if source is None else (source,):
        for table in tables[src]:
            rows += conn.execute(
                f"SELECT DISTINCT s.id, s.timestamp FROM sessions s JOIN {table} m ON "
                "m.session_id = s.id WHERE s.subject_id = ? AND m.muscle_id = ?",
                (sid, mid),
            ).fetchall()
    rows = list(dict.fromkeys(map(tuple, rows)))
    query = str(text).strip()
    with contextlib.suppress(InputError):
        canonical, when = parse_session_time(query)
        exact = [r for r in rows if r[1] == canonical or _instant_equal(r[1], when)]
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


def _posterior_pair(conn, path, sa, sb, ta, tb, mid, model, source):
    """The two sessions' analyses (same model, source, pair) and their posterior files."""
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
    return a, b, src, labels, files


def _conditions_pair(conn, sid, mid, sa, sb, ta, tb, muscle):
    """The two sessions' latest device conditions of the muscle."""
    rows = []
    for ses, ts in ((sa, ta), (sb, tb)):
        c = _latest_condition(conn, ses, mid)
        if c is None:
            names = [
                r[0]
                for r in conn.execute(
                    "SELECT DISTINCT mu.name FROM device_conditions d JOIN muscles mu ON "
                    "mu.id = d.muscle_id WHERE mu.subject_id = ?",
                    (sid,),
                )
            ]
            listed = ", ".join(sorted(names)[:6]) or "none"
            raise InputError(
                f"session {ts}",
                f"has no device condition of {muscle!r} (the device quantities F, S, D, R, C "
                f"are stored per condition; this subject's condition sites: {listed})",
                "give --muscle of a condition (a pair's conditions are its reference and "
                "loaded sites), or compare Pi_T / Pi_d",
            )
        rows.append(c)
    return rows


def _given_between(mdc95: float, vbar: float, quantity: str) -> BetweenSession:
    """The between-session variance from a reliability study's MDC95 [unit]."""
    if not (isinstance(mdc95, int | float) and math.isfinite(mdc95) and mdc95 > 0):
        raise InputError(
            "--mdc95",
            f"{mdc95!r} is not a positive MDC95",
            f"give the site's MDC95 of {quantity} in its unit",
        )
    sem = float(mdc95) / MDC_FACTOR
    var = np.full(2, max(sem**2 - vbar, 0.0))  # a known value (two draws: summaries)
    detail = f"given: MDC95 {mdc95:g} of a reliability study (SEM {sem:.4g})"
    return BetweenSession(var, "given", 0, detail, summarize(np.full(2, float(mdc95))))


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
    calibrate: bool = True,
    mdc95: float | Mapping[str, float] | None = None,
    rng: RNGLike = 0,
) -> Comparison:
    """Probability that a muscle's quantity changed between two sessions (module docstring).

    Parameters
    ----------
    db : str or path-like
    subject, muscle : str
    from_session, to_session : str
        Sessions A and B: timestamps (any ISO 8601 form of the stored one) or unique
        prefixes such as a date.
    side : {"L", "R"} or None
    quantities : sequence of str, default ("Pi_d", "Pi_T")
        Scalar posterior variables of the analyses (``Pi_T``, ``Pi_d``, ...) and/or
        device quantities of the stored conditions (``F_hz``, ``S_n_per_m``, ``D``,
        ``R_ms``, ``C``).
    threshold : float, default 0.1
        Relative change (dimensionless); 0: ``p_increase`` and ``p_decrease`` of the
        true underlying value.
    model : str, optional
        Compare analyses of this model (default: that of A's latest analysis; B's
        latest analysis of the same model is used).
    source : {"taps", "device export"}, optional
        Compare analyses of tap files or of device exports (default: A's tap
        analysis if it has one, else its device-export analysis). B's analysis is of
        the same source, and for device exports of the same pair of conditions.
    calibrate : bool, default True
        Compare the true underlying values (module docstring); ``False``: the two
        sessions' posteriors as they are (the within-session uncertainty only).
    mdc95 : float or mapping, optional
        A reliability study's MDC95 of the quantity (or ``{quantity: MDC95}``) [its
        unit], used instead of the store's sessions.
    rng : numpy.random.Generator, int or None, default 0
        One child generator per quantity.

    Returns
    -------
    Comparison
    """
    _check_model(model, allow_none=True)
    qs = list(dict.fromkeys(quantities))
    if not qs:
        raise InputError("quantity", "none given", "give Pi_T and/or Pi_d")
    if mdc95 is not None and not isinstance(mdc95, Mapping):
        if len(qs) != 1:
            raise InputError(
                "--mdc95",
                "one MDC95 for several quantities",
                "compare one --quantity with --mdc95",
            )
        mdc95 = {qs[0]: mdc95}
    source = _check_source(source)
    dev_qs = [q for q in qs if q in DEVICE_QUANTITIES]
    post_qs = [q for q in qs if q not in DEVICE_QUANTITIES]
    if dev_qs and source == SOURCES[0]:
        raise InputError(
            "--source", "device quantities come from device exports", "leave out --source taps"
        )
    path = Path(db)  # checked by _open
    gens = dict(zip(qs, spawn(rng, len(qs)), strict=True))
    draws: dict[str, tuple[Any, Any]] = {}
    with _open(path) as conn:
        sid, mid, side_ = _muscle_id(
            conn, _name(subject, "subject"), _name(muscle, "muscle"), side
        )
        sa, ta = _resolve_session(conn, sid, mid, from_session, "--from", source)
        sb, tb = _resolve_session(conn, sid, mid, to_session, "--to", source)
        if sa == sb:
            raise InputError("--from/--to", f"both name session {ta}", "give two sessions")
        a = b = labels = None
        src = SOURCES[1]
        if post_qs:
            a, b, src, labels, files = _posterior_pair(
                conn, path, sa, sb, ta, tb, mid, model, source
            )
            posts = [load_netcdf(f).posterior for f in files]
            for q in post_qs:
                draws[q] = (
                    _scalar_draws(posts[0], q, _analysis_name(a[0], src)),
                    _scalar_draws(posts[1], q, _analysis_name(b[0], src)),
                )
        conds = None
        if dev_qs:
            conds = _conditions_pair(conn, sid, mid, sa, sb, ta, tb, muscle.strip())
            values = [condition_values(c[6]) for c in conds]
            for q in dev_qs:
                if (
                    q not in values[0]
                    or q not in values[1]
                    or not (values[0][q].dof > 0 and values[1][q].dof > 0)
                ):
                    raise InputError(
                        f"{muscle} {q}",
                        "a session has no such values",
                        "compare quantities both exports have",
                    )
                g1, g2 = gens[q].spawn(2)
                draws[q] = (
                    values[0][q].draws(_DEVICE_DRAWS, g1),
                    values[1][q].draws(_DEVICE_DRAWS, g2),
                )
        between = {}
        if calibrate:
            for q in qs:
                xa, xb = draws[q]
                ref = float(np.mean([np.mean(xa), np.mean(xb)]))
                vbar = float(np.mean([np.var(xa), np.var(xb)]))
                if mdc95 and q in mdc95:
                    between[q] = _given_between(mdc95[q], vbar, q)
                else:
                    between[q] = site_between_session(
                        conn,
                        muscle.strip(),
                        side_,
                        q,
                        reference_value=ref,
                        reference_within_var=vbar,
                        source=src if q in post_qs else None,
                        model=a[1] if a is not None else None,
                        leave_out=_name(subject, "subject"),
                        rng=gens[q],
                    )
    changes = {}
    for q in qs:
        xa, xb = draws[q]
        if calibrate:
            bs = between[q]
            changes[q] = calibrated_change(
                xa,
                xb,
                bs.var_draws,
                threshold,
                calibration=bs.to_dict(),
                mdc95=bs.mdc95,
                rng=gens[q],
            )
        else:
            changes[q] = change_probability(xa, xb, threshold, rng=gens[q])
    if a is not None and b is not None:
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
    if conds is None:  # pragma: no cover - a quantity is always one or the other
        raise ValueError("no analysis and no condition compared")
    conv = [bool((json.loads(c[6]).get("posterior") or {}).get("converged", True)) for c in conds]
    return Comparison(
        subject.strip(),
        muscle.strip(),
        _side_label(side_),
        None,
        ta,
        tb,
        int(conds[0][0]),
        int(conds[1][0]),
        (conv[0], conv[1]),
        changes,
        SOURCES[1],
        _condition_label(conds[0][1], conds[0][2]),
        None,
        "condition",
    )
