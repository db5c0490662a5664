"""Studies from the store: the stored conditions and pairs as tables, a subject's report.

Why a module of its own: ``bayesmuscle db population`` and ``bayesmuscle report``
start from a store (:mod:`bayesmuscle.store`) instead of an export, so they need the
stored device conditions and pair analyses in the tables that
:func:`~bayesmuscle.population.cohort.population_effects` and
:func:`~bayesmuscle.population.asymmetry.asymmetry` read
(:func:`stored_conditions`, :func:`stored_pairs`), and a subject's history, latest
changes (against the site's MDC95) and device parameters as a
:class:`~bayesmuscle.population.report.SubjectReport` (:func:`subject_report`).

Conditions and pairs
    Each stored condition (``bayesmuscle myoton EXPORT --db``) is one row: the
    export's Object, Location, State, Pattern, measurement and operator, the side
    as ``Left``/``Right``, the session's date, and per device quantity the taps'
    mean and sd and the Student-t posterior of the true mean
    (:class:`~bayesmuscle.reliability.session.SessionValue`). A condition stored
    from several exports counts once (the latest). Pairs: the latest analysis of
    each session, site and reference/loaded pair (of a model, if given), with the
    posterior mean and sd of ``Pi_T`` and ``r_alpha``.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from .._random import RNGLike, as_generator, labelled_seed
from ..errors import InputError
from .quantities import CONDITION_QUANTITIES, PAIR_QUANTITIES
from .report import DeviceValue, HistoryPoint, SiteChange, SiteReport, SubjectReport, _day

__all__ = ["REPORT_QUANTITIES", "stored_conditions", "stored_pairs", "subject_report"]

#: Quantities a subject's report follows: the device's F, S, D and, where analysed, Pi_T.
REPORT_QUANTITIES = ("F_hz", "S_n_per_m", "D", "Pi_T")
_SIDE_WORD = {"L": "Left", "R": "Right", "": ""}


def _side_word(side: str | None) -> str:
    return _SIDE_WORD.get(side or "", side or "")


def stored_conditions(db: str | os.PathLike[str], *, subjects: Sequence[str] | None = None):
    """Every stored device condition as one row (module docstring).

    Parameters
    ----------
    db : str or path-like
        The store.
    subjects : sequence of str, optional
        Only these subjects.

    Returns
    -------
    pandas.DataFrame
        ``subject``, ``object``, ``location``, ``side``, ``state``, ``pattern``,
        ``date``, ``measurement_id``, ``operator``, ``session``, ``muscle``,
        ``n_taps`` and per device quantity ``{q}_mean``, ``{q}_sd``,
        ``{q}_cv_percent``, ``{q}_posterior_mean``, ``{q}_posterior_sd``,
        ``{q}_posterior_hdi95_low``, ``{q}_posterior_hdi95_high``.
    """
    import pandas as pd

    from ..store.conditions import condition_values
    from ..store.connection import _open

    sql = (
        "SELECT su.name, mu.name, mu.side, s.timestamp, d.id, d.object, d.location, d.state, "
        "d.pattern, d.measurement_id, d.operator, d.n_taps, d.summaries FROM "
        "device_conditions d JOIN muscles mu ON mu.id = d.muscle_id JOIN subjects su ON "
        "su.id = mu.subject_id JOIN sessions s ON s.id = d.session_id ORDER BY d.id"
    )
    with _open(db) as conn:
        rows = conn.execute(sql).fetchall()
    latest: dict[tuple, dict[str, Any]] = {}
    for subject, muscle, side, ts, _, obj, loc, state, pattern, mid, op, n, summ in rows:
        if subjects is not None and subject not in subjects:
            continue
        row: dict[str, Any] = {
            "subject": subject,
            "object": obj,
            "location": loc,
            "side": _side_word(side),
            "state": state,
            "pattern": pattern,
            "date": str(ts)[:10],
            "measurement_id": mid,
            "operator": op,
            "session": ts,
            "muscle": muscle,
            "n_taps": int(n),
        }
        for q, v in condition_values(summ).items():
            post = v.posterior
            row.update(
                {
                    f"{q}_mean": v.mean,
                    f"{q}_sd": v.sd,
                    f"{q}_cv_percent": v.cv_percent,
                    f"{q}_posterior_mean": post.mean,
                    f"{q}_posterior_sd": post.sd,
                    f"{q}_posterior_hdi95_low": post.hdi_low,
                    f"{q}_posterior_hdi95_high": post.hdi_high,
                }
            )
        key = (subject, muscle, side, ts, state, pattern, mid, op)
        latest[key] = row  # ordered by id: the latest stored wins
    return pd.DataFrame(list(latest.values()))


def stored_pairs(db: str | os.PathLike[str], *, model: str | None = None):
    """The latest stored analysis of each device-export pair, as the pairs table.

    Parameters
    ----------
    db : str or path-like
    model : str, optional
        Only analyses of this two-state model.

    Returns
    -------
    pandas.DataFrame
        ``subject``, ``object``, ``location``, ``side``, ``date``, ``session``,
        ``reference_state``, ``reference_pattern``, ``loaded_state``,
        ``loaded_pattern``, ``model`` and ``Pi_T_mean``/``_sd``,
        ``r_alpha_mean``/``_sd`` (NaN where the model has no ``r_alpha``).
    """
    import pandas as pd

    from ..store.connection import _open

    sql = (
        "SELECT su.name, mu.name, mu.side, s.timestamp, d.object, d.location, "
        "d.reference_state, d.reference_pattern, d.loaded_state, d.loaded_pattern, d.model, "
        "d.summaries FROM device_analyses d JOIN muscles mu ON mu.id = d.muscle_id JOIN "
        "subjects su ON su.id = mu.subject_id JOIN sessions s ON s.id = d.session_id "
        "WHERE (? IS NULL OR d.model = ?) ORDER BY d.id"
    )
    with _open(db) as conn:
        rows = conn.execute(sql, (model, model)).fetchall()
    latest: dict[tuple, dict[str, Any]] = {}
    for subject, muscle, side, ts, obj, loc, rs, rp, ls, lp, mdl, summ in rows:
        s = json.loads(summ)
        row: dict[str, Any] = {
            "subject": subject,
            "object": obj,
            "location": loc,
            "side": _side_word(side),
            "date": str(ts)[:10],
            "session": ts,
            "reference_state": rs,
            "reference_pattern": rp,
            "loaded_state": ls,
            "loaded_pattern": lp,
            "model": mdl,
        }
        for q in PAIR_QUANTITIES:
            d = s.get(q) or {}
            row[f"{q}_mean"] = math.nan if d.get("mean") is None else float(d["mean"])
            row[f"{q}_sd"] = math.nan if d.get("sd") is None else float(d["sd"])
        latest[(subject, muscle, side, ts, rs, rp, ls, lp)] = row
    return pd.DataFrame(list(latest.values()))


# ---------------------------------------------------------------------------
# a subject's report
# ---------------------------------------------------------------------------


def _subject_muscles(db, subject: str) -> list[tuple[str, str]]:
    from ..store.connection import _open
    from ..store.names import _name, _subject_id

    with _open(db) as conn:
        sid = _subject_id(conn, _name(subject, "subject"))
        return [
            (str(m), str(s))
            for m, s in conn.execute(
                "SELECT name, side FROM muscles WHERE subject_id = ? ORDER BY name, side", (sid,)
            )
        ]


def _points(hist) -> dict[str, list[HistoryPoint]]:
    """Per quantity, the history's posterior (mean, 95 % HDI) of every session."""
    out: dict[str, list[HistoryPoint]] = {}
    for r in hist.rows:
        if r.kind == "condition":
            for q, v in (r.quantities or {}).items():
                if q in CONDITION_QUANTITIES and v.dof > 0:
                    p = v.posterior
                    out.setdefault(q, []).append(
                        HistoryPoint(r.session, p.mean, p.hdi_low, p.hdi_high)
                    )
        elif r.Pi_T is not None and math.isfinite(r.Pi_T.mean):
            out.setdefault("Pi_T", []).append(
                HistoryPoint(r.session, r.Pi_T.mean, r.Pi_T.hdi_low, r.Pi_T.hdi_high)
            )
    return out


def _latest_changes(db, subject, muscle, side, hist, quantities, gen) -> tuple[list, list]:
    """The change of each quantity from the previous to the latest session, and notes."""
    from ..store import compare_sessions

    changes, notes = [], []
    cond = sorted({r.session for r in hist.rows if r.kind == "condition"})
    analysed = sorted({r.session for r in hist.rows if r.kind != "condition" and r.Pi_T})
    plan = []
    dev_qs = [q for q in quantities if q in CONDITION_QUANTITIES]
    if len(cond) >= 2 and dev_qs:
        plan.append((cond[-2], cond[-1], dev_qs))
    if len(analysed) >= 2 and "Pi_T" in quantities:
        plan.append((analysed[-2], analysed[-1], ["Pi_T"]))
    for a, b, qs in plan:
        last = next(r for r in reversed(hist.rows) if r.session == b)
        have = [q for q in qs if q == "Pi_T" or (last.quantities and q in last.quantities)]
        if not have:
            continue
        try:
            comp = compare_sessions(
                db,
                subject,
                muscle,
                a,
                b,
                side=side or None,
                quantities=have,
                threshold=0.0,
                rng=int(gen.integers(2**62)),
            )
        except InputError as exc:
            notes.append(f"change from {a[:10]} to {b[:10]} not computed: {exc.problem}")
            continue
        for q, c in comp.changes.items():
            if c.change is None:
                continue
            mdc = c.mdc95.mean if c.mdc95 is not None else None
            changes.append(
                SiteChange(q, comp.from_session, comp.to_session, c.change, mdc, c.p_increase)
            )
            if c.calibration and c.calibration.get("detail"):
                notes.append(f"MDC95 of {q}: {c.calibration['detail']}")
    return changes, notes


def _single_session_line(points: dict[str, list[HistoryPoint]]) -> str:
    """Plain words for a site without a change yet: its latest values."""
    from .quantities import quantity

    latest = max((p.session for pts in points.values() for p in pts), default="")
    values = []
    for q, pts in points.items():
        p = max(pts, key=lambda p: p.session)
        meta = quantity(q)
        values.append(f"{meta.symbol} {meta.format(p.mean)}")
    n = len({p.session for pts in points.values() for p in pts})
    when = _day(latest) if latest else "no date"
    if n <= 1:
        return (
            f"One session so far ({when}): {', '.join(values)}; a change needs a second session."
        )
    return f"Latest session {when}: {', '.join(values)}; no change could be computed."


def _device(hist) -> tuple[dict[str, DeviceValue] | None, str | None]:
    rows = [r for r in hist.rows if r.kind == "condition" and r.quantities]
    if not rows:
        return None, None
    last = rows[-1]
    out = {
        q: DeviceValue(v.mean, v.sd, v.cv_percent, v.posterior if v.dof > 0 else None)
        for q, v in (last.quantities or {}).items()
    }
    return out, last.session


def subject_report(
    db: str | os.PathLike[str],
    subject: str,
    *,
    muscles: Sequence[str] | None = None,
    quantities: Sequence[str] = REPORT_QUANTITIES,
    fatigue: dict | None = None,
    rng: RNGLike = 0,
) -> SubjectReport:
    """A subject's report from the store: every site's history, latest change, device values.

    Parameters
    ----------
    db : str or path-like
    subject : str
    muscles : sequence of str, optional
        Only these sites (muscle names as stored); default every one of the subject.
    quantities : sequence of str
        What to follow (:data:`REPORT_QUANTITIES`).
    fatigue : dict, optional
        ``{(muscle, side): FatigueCurve}`` to show with those sites.
    rng : numpy.random.Generator, int or None
        Seeds the comparisons' draws (one labelled seed per site).

    Returns
    -------
    SubjectReport
        One :class:`~bayesmuscle.population.report.SiteReport` per site (muscle and
        side) with a history; the latest change of each quantity (previous to latest
        session) is calibrated against the site's between-session variance, with its
        MDC95 where the store (or the published prior) gives one
        (:func:`bayesmuscle.store.compare_sessions`).
    """
    from ..store import history

    pairs = _subject_muscles(db, subject)
    if muscles is not None:
        known = {m for m, _ in pairs}
        for m in muscles:
            if m not in known:
                from ..store.names import _hint

                raise InputError(
                    f"--muscle {m!r}",
                    f"is not a site of subject {subject!r}" + _hint(m, sorted(known)),
                    "give the muscle as 'bayesmuscle db history' names it",
                )
        pairs = [(m, s) for m, s in pairs if m in muscles]
    base = int(as_generator(rng).integers(2**62)) if not isinstance(rng, int) else rng
    sites = []
    for muscle, side in pairs:
        hist = history(db, subject, muscle, side=side or None)
        points = {q: pts for q, pts in _points(hist).items() if q in quantities}
        if not any(points.values()):
            continue
        gen = np.random.default_rng(labelled_seed(base, "report", subject, muscle, side))
        changes, notes = _latest_changes(db, subject, muscle, side, hist, quantities, gen)
        if not changes:
            notes.insert(0, _single_session_line(points))
        device, when = _device(hist)
        curve = (fatigue or {}).get((muscle, side))
        sites.append(
            SiteReport(
                muscle,
                _side_word(side) or None,
                points,
                tuple(changes),
                device,
                when,
                curve,
                tuple(dict.fromkeys(notes)),
            )
        )
    return SubjectReport(subject, tuple(sites), source=str(db))
