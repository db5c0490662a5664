"""A site's repeated sessions across the store: between-session variance, reliability.

Why a module of its own: calibrated change (:func:`~bayesmuscle.store.
compare_sessions`) and ``bayesmuscle reliability --db`` both need every session of
one site (muscle name and side) and quantity, of **all** subjects: its value and
its own variance (:func:`site_sessions`). From them :func:`site_between_session`
estimates the between-session variance (or takes the published prior,
:mod:`bayesmuscle.reliability.change`) and :func:`reliability_sessions` builds the
sessions table of a reliability design.

Values
    Device quantities (``F_hz``, ``S_n_per_m``, ``D``, ``R_ms``, ``C``): the stored
    conditions (:mod:`~bayesmuscle.store.conditions`), the mean of the taps and the
    variance of its Student-t posterior (the variance its draws add to a
    comparison; the between-session variance is the part of the sessions' spread
    beyond it, so nothing is counted twice). Posterior quantities (``Pi_T``,
    ``Pi_d``): the latest analysis of each session and muscle (of the source and,
    if given, the model compared), its posterior mean and variance.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from typing import Any

from .._random import RNGLike
from ..errors import InputError
from ..reliability.change import BetweenSession, between_session_variance
from ..reliability.session import DEFAULT_RESOLUTION, DEVICE_QUANTITIES
from .conditions import condition_values
from .connection import _open
from .names import _side_label
from .schema import SOURCES

__all__ = ["reliability_sessions", "site_between_session", "site_sessions"]


def _condition_rows(conn, muscle: str | None = None, side: str | None = None):
    sql = (
        "SELECT su.name, mu.name, mu.side, s.timestamp, d.id, d.operator, d.measurement_id, "
        "d.summaries FROM device_conditions d JOIN muscles mu ON mu.id = d.muscle_id "
        "JOIN subjects su ON su.id = mu.subject_id JOIN sessions s ON s.id = d.session_id"
    )
    args: tuple = ()
    if muscle is not None:
        sql, args = sql + " WHERE mu.name = ? AND mu.side = ?", (muscle, side or "")
    return conn.execute(sql + " ORDER BY s.timestamp, d.id", args).fetchall()


def _analysis_rows(conn, source: str, muscle: str | None, side: str | None, model: str | None):
    """(subject, muscle, side, session, id, summaries) of the latest analysis per session."""
    table = "analyses" if source == SOURCES[0] else "device_analyses"
    sql = (
        f"SELECT su.name, mu.name, mu.side, s.timestamp, a.id, a.summaries FROM {table} a "
        "JOIN muscles mu ON mu.id = a.muscle_id JOIN subjects su ON su.id = mu.subject_id "
        "JOIN sessions s ON s.id = a.session_id WHERE a.id IN (SELECT max(id) FROM "
        f"{table} x WHERE (? IS NULL OR x.model = ?) GROUP BY x.session_id, x.muscle_id)"
    )
    args: tuple = (model, model)
    if muscle is not None:
        sql, args = sql + " AND mu.name = ? AND mu.side = ?", (*args, muscle, side or "")
    return conn.execute(sql + " ORDER BY s.timestamp, a.id", args).fetchall()


def site_sessions(
    conn,
    muscle: str,
    side: str | None,
    quantity: str,
    *,
    source: str | None = None,
    model: str | None = None,
) -> list[tuple[str, str, float, float]]:
    """Every session of a site and quantity: ``(subject, session, value, own variance)``.

    Parameters
    ----------
    conn : sqlite3.Connection
    muscle : str
    side : {"L", "R", ""} or None
    quantity : str
        A device quantity or a posterior summary (``Pi_T``, ``Pi_d``).
    source, model : str, optional
        For posterior quantities: the table (default both) and model.

    Returns
    -------
    list of tuple
    """
    out = []
    if quantity in DEVICE_QUANTITIES:
        for subj, _, _, ts, _, _, _, summ in _condition_rows(conn, muscle, side):
            v = condition_values(summ).get(quantity)
            if v is not None and v.dof > 0:
                # the variance a comparison adds for the session (its posterior's):
                # what the between-session variance is estimated beyond, so the
                # two add up to the spread of the sessions, counted once
                out.append((subj, ts, v.mean, v.posterior_var))
        return out
    for src in SOURCES if source is None else (source,):
        for subj, _, _, ts, _, summ in _analysis_rows(conn, src, muscle, side, model):
            s = json.loads(summ).get(quantity)
            if s and s.get("mean") is not None and s.get("sd") is not None:
                out.append((subj, ts, float(s["mean"]), float(s["sd"]) ** 2))
    return out


def site_between_session(
    conn,
    muscle: str,
    side: str | None,
    quantity: str,
    *,
    reference_value: float,
    reference_within_var: float,
    source: str | None = None,
    model: str | None = None,
    leave_out: str | None = None,
    rng: RNGLike = None,
) -> BetweenSession:
    """The between-session variance of a site's quantity from its subjects' sessions.

    ``leave_out`` (the subject compared) is not part of the estimate: a true change
    of its own would otherwise widen the noise it is weighed against.
    """
    rows = site_sessions(conn, muscle, side, quantity, source=source, model=model)
    rows = [r for r in rows if r[0] != leave_out]
    if not rows:
        rows = [("", "", reference_value, reference_within_var)]
    subj, _, values, var = zip(*rows, strict=True)
    return between_session_variance(
        values,
        subj,
        var,
        quantity,
        reference_value=reference_value,
        reference_within_var=reference_within_var,
        rng=rng,
    )


def _occasions(df):
    """Visit number of each session of a subject at a site (1, 2, ... by time)."""
    order = df.sort_values(["session", "id"])
    return order.groupby(["site", "subject", "parameter"]).cumcount().reindex(df.index) + 1


def reliability_sessions(
    db: str | os.PathLike[str], by: str = "date", *, subjects: Sequence[str] | None = None
):
    """The sessions table of a reliability design (:mod:`bayesmuscle.reliability.design`).

    Parameters
    ----------
    db : str or path-like
    by : {"date", "multiscan", "rater"}
        ``"date"``: each subject's sessions of a site in time order are its
        occasions (device quantities and ``Pi_T`` of the stored analyses);
        ``"multiscan"``: the multiscans of each stored condition; ``"rater"``: the
        conditions' operators.
    subjects : sequence of str, optional
        Only these subjects.

    Returns
    -------
    pandas.DataFrame
        The columns of :func:`~bayesmuscle.reliability.design.sessions_from_export`;
        the site is the muscle and its side (``pattern`` the muscle's name).

    Raises
    ------
    InputError
        A design the stored sessions do not allow.
    """
    import pandas as pd

    from ..reliability.design import DESIGNS, check_design, multiscan_within_var

    if by not in DESIGNS:
        raise InputError("--by", f"{by!r} is not a design", f"give one of {', '.join(DESIGNS)}")
    rows: list[dict[str, Any]] = []
    with _open(db) as conn:
        for subj, muscle, side, ts, cid, operator, mid, summ in _condition_rows(conn):
            s = json.loads(summ)
            base = {
                "subject": subj,
                "pattern": muscle,
                "side": _side_label(side) or "",
                "session": ts,
                "id": cid,
                "operator": operator,
                "measurement_id": mid,
            }
            if by == "multiscan":
                res = s.get("resolution", {})
                for q, ms in s.get("multiscans", {}).items():
                    for m, mean, var, n in ms:
                        rows.append(
                            {
                                **base,
                                "parameter": q,
                                "multiscan": int(m),
                                "value": float(mean),
                                "var": var,
                                "count": int(n),
                                "step": res.get(q) or DEFAULT_RESOLUTION[q],
                            }
                        )
                continue
            for q, v in condition_values(s).items():
                if v.dof > 0:
                    rows.append(
                        {**base, "parameter": q, "value": v.mean, "within_var": v.within_var}
                    )
        if by == "date":
            for src in SOURCES:
                for subj, muscle, side, ts, aid, summ in _analysis_rows(
                    conn, src, None, None, None
                ):
                    p = json.loads(summ).get("Pi_T")
                    if p and p.get("mean") is not None and p.get("sd") is not None:
                        rows.append(
                            {
                                "subject": subj,
                                "pattern": muscle,
                                "side": _side_label(side) or "",
                                "session": ts,
                                "id": -aid,
                                "operator": "",
                                "measurement_id": "",
                                "parameter": "Pi_T",
                                "value": float(p["mean"]),
                                "within_var": float(p["sd"]) ** 2,
                            }
                        )
    s = pd.DataFrame(rows)
    if s.empty:
        raise InputError(
            str(db),
            "holds no device conditions or analyses",
            "store exports with 'bayesmuscle myoton EXPORT --db DB'",
        )
    if subjects:
        s = s[s["subject"].isin(subjects)]
        if s.empty:
            raise InputError(
                "--subject",
                "none of these subjects is in the store",
                "give subjects as stored (bayesmuscle db history)",
            )
    s["site"] = list(zip(s["pattern"], s["side"], strict=True))
    if by == "multiscan":
        s = s.assign(unit=s["subject"] + " " + s["session"], occasion=s["multiscan"])
        parts = []
        for (_q, step), g in s.groupby(["parameter", "step"]):
            parts.append(g.assign(within_var=multiscan_within_var(g, ["site"], float(step))))
        s = pd.concat(parts).sort_index()
    elif by == "date":
        s = s.assign(unit=s["subject"], occasion=_occasions(s))
    else:
        s = s.assign(unit=s["subject"], occasion=s["operator"])
    s = s.reset_index(drop=True)
    check_design(s, by, str(db))
    return s
