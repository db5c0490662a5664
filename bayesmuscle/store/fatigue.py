r"""Fatigue curves over a stored history: a muscle's sessions as a probe series.

Why a module of its own: the store keeps each session's ``Pi_T`` posterior; a
history whose sessions follow a fatigue protocol is a probe series
(:func:`history_series`), and :func:`fit_history_fatigue` fits the fatigue and
recovery curves to it with :func:`bayesmuscle.fatigue.posterior.fit_fatigue`. It
reads the store through :func:`~bayesmuscle.store.queries.history` and imports
the fatigue package, never the reverse (imports point down only).
:func:`history_trend` follows a muscle's ``Pi_T`` (or the device's F, S) over its
sessions with the state-space model of :mod:`bayesmuscle.fatigue.trend`.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .._random import RNGLike
from ..errors import InputError
from .names import _time_key
from .queries import History, history

__all__ = [
    "TREND_QUANTITIES",
    "HistorySeries",
    "fit_history_fatigue",
    "history_series",
    "history_trend",
]

#: Quantities ``db trend`` follows: the analyses' Pi_T, the device conditions' F and S.
TREND_QUANTITIES = ("Pi_T", "F_hz", "S_n_per_m")


class HistorySeries(NamedTuple):
    """A quantity over the analysed sessions of a history (the fatigue-fit hook).

    Attributes
    ----------
    time_s : numpy.ndarray
        Session times [s] after the first analysed session.
    mean, sd : numpy.ndarray
        Posterior mean and sd of the quantity (dimensionless).
    sessions : tuple of str
    analysis_ids : tuple of int
    """

    time_s: NDArray[np.float64]
    mean: NDArray[np.float64]
    sd: NDArray[np.float64]
    sessions: tuple[str, ...]
    analysis_ids: tuple[int, ...]


def history_series(hist: History, quantity: str = "Pi_T") -> HistorySeries:
    """Times [s], means and sds of ``Pi_T`` (or ``Pi_d``) over a history's analysed sessions.

    With the protocol's activation this is what
    :class:`bayesmuscle.fatigue.series.ProbeSeries` takes (``time_s``,
    ``Pi_T_mean``, ``Pi_T_sd``) for a fit of the fatigue and recovery curves.
    Timestamps with a time zone are taken in UTC, naive ones as they are.

    Parameters
    ----------
    hist : History
    quantity : {"Pi_T", "Pi_d"}, default "Pi_T"

    Returns
    -------
    HistorySeries
        Sessions without an analysis are left out.
    """
    if quantity not in ("Pi_T", "Pi_d"):
        raise ValueError("quantity must be 'Pi_T' or 'Pi_d'")
    rows = [r for r in hist.rows if getattr(r, quantity) is not None]
    keys = [_time_key(r.session) for r in rows]
    t = np.array([(k - keys[0]).total_seconds() for k in keys]) if rows else np.zeros(0)
    mean = np.array([getattr(r, quantity).mean for r in rows])
    sd = np.array([getattr(r, quantity).sd for r in rows])
    for a in (t, mean, sd):
        a.setflags(write=False)
    ids = tuple(int(r.analysis_id) for r in rows if r.analysis_id is not None)
    return HistorySeries(t, mean, sd, tuple(r.session for r in rows), ids)


def fit_history_fatigue(
    db: str | os.PathLike[str],
    subject: str,
    muscle: str,
    activation: Sequence[float],
    *,
    side: str | None = None,
    model: str | None = None,
    source: str | None = None,
    endurance=None,
    rng: RNGLike = 0,
    **fit_kwargs: Any,
):
    r"""Fit the fatigue and recovery curves to a history whose sessions follow a protocol.

    Each analysed session is taken as a maximal-effort probe at its time (seconds
    after the first session); its stored ``Pi_T`` posterior (mean, sd) is the
    probe's measurement, and ``activation[i]`` (0..1) is the effort from session
    ``i`` until session ``i + 1``. The series goes to
    :func:`bayesmuscle.fatigue.posterior.fit_fatigue`, so the result's intervals carry
    the sessions' uncertainty.

    Parameters
    ----------
    db : str or path-like
    subject, muscle : str
    activation : sequence of float
        One effort per analysed session, in session order (the last one is not used).
    side, model, source : str, optional
        As in :func:`history`.
    endurance : EnduranceTrials, optional
        Fresh holds to failure (for ``b0_s`` and ``b1``).
    rng : numpy.random.Generator, int or None
    **fit_kwargs
        Passed to :func:`~bayesmuscle.fatigue.posterior.fit_fatigue` (``prior``,
        ``config``).

    Returns
    -------
    bayesmuscle.fatigue.posterior.FatigueResult

    Raises
    ------
    InputError
        If the history has fewer than 3 analysed sessions or ``activation`` does not
        give one effort per session.
    """
    from ..fatigue.posterior import fit_fatigue
    from ..fatigue.series import ProbeSeries

    hist = history(db, subject, muscle, side=side, model=model, source=source)
    series = history_series(hist, "Pi_T")
    where = f"{subject} {muscle} history"
    if series.time_s.size < 3:
        raise InputError(
            where,
            f"only {series.time_s.size} analysed session(s)",
            "a fatigue fit needs at least 3 sessions with relaxed and tensed taps",
        )
    act = np.asarray(activation, dtype=float).ravel()
    if act.size != series.time_s.size:
        raise InputError(
            "activation",
            f"{act.size} effort(s) given for {series.time_s.size} analysed sessions "
            f"({', '.join(series.sessions)})",
            "give one effort (0..1) per session, in session order",
        )
    probes = ProbeSeries(series.time_s, act, series.mean, series.sd, source=where)
    return fit_fatigue(probes, endurance, rng=rng, **fit_kwargs)


def _device_series(hist: History, quantity: str) -> tuple[list[str], list[float], list[float]]:
    """Sessions, posterior means and sds of a device quantity over the stored conditions."""
    sessions, means, sds = [], [], []
    for r in hist.rows:
        v = (r.quantities or {}).get(quantity) if r.kind == "condition" else None
        if v is None or not v.dof > 2:
            continue
        post = v.posterior
        sessions.append(r.session)
        means.append(float(post.mean))
        sds.append(float(post.sd))
    return sessions, means, sds


def history_trend(
    db: str | os.PathLike[str],
    subject: str,
    muscle: str,
    *,
    quantity: str = "Pi_T",
    side: str | None = None,
    model: str | None = None,
    source: str | None = None,
    load=None,
    tolerance: float = 0.02,
):
    r"""The fatigue trend of a muscle over its stored sessions, with a recovery forecast.

    The per-session posterior (mean, sd) of ``Pi_T`` (the latest analysis of each
    session) or of the device's ``F_hz`` / ``S_n_per_m`` (its stored conditions) is
    the measurement of a state-space model over sessions
    (:func:`bayesmuscle.fatigue.trend.fit_trend`), driven by the training ``load``.

    Parameters
    ----------
    db : str or path-like
    subject, muscle : str
    quantity : {"Pi_T", "F_hz", "S_n_per_m"}, default "Pi_T"
    side, model, source : str, optional
        As in :func:`history`.
    load : TrainingLoad, optional
        From :func:`bayesmuscle.fatigue.trend.read_load`.
    tolerance : float, default 0.02
        Relative deviation counted as back at baseline.

    Returns
    -------
    bayesmuscle.fatigue.trend.TrendResult

    Raises
    ------
    InputError
        Unknown subject or muscle (from :func:`history`), fewer than 3 sessions with
        the quantity.
    """
    from ..fatigue.trend import fit_trend, session_times

    if quantity not in TREND_QUANTITIES:
        raise InputError(
            "quantity",
            f"{quantity!r} cannot be trended",
            f"choose one of {', '.join(TREND_QUANTITIES)}",
        )
    hist = history(db, subject, muscle, side=side, model=model, source=source)
    if quantity == "Pi_T":
        hs = history_series(hist, "Pi_T")
        sessions, means, sds = list(hs.sessions), hs.mean.tolist(), hs.sd.tolist()
    else:
        sessions, means, sds = _device_series(hist, quantity)
    where = f"{subject} {muscle} history"
    if len(sessions) < 3:
        raise InputError(
            where,
            f"only {len(sessions)} session(s) with {quantity}",
            "a trend needs at least 3 analysed sessions"
            + (" (device conditions with 4 or more taps)" if quantity != "Pi_T" else ""),
        )
    order = np.argsort([_time_key(s) for s in sessions], kind="stable")
    sessions = [sessions[i] for i in order]
    return fit_trend(
        session_times(tuple(sessions)),
        np.array(means)[order],
        np.array(sds)[order],
        quantity=quantity,
        sessions=tuple(sessions),
        load=load,
        tolerance=tolerance,
    )
