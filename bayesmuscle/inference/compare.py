r"""Posterior probability that a quantity changed between two posteriors.

Why a module of its own: the statistics of change detection are pure functions of
two sets of posterior draws; the store (:func:`bayesmuscle.store.compare_sessions`)
and anyone holding draws use them, and they know nothing of persistence.

Change detection (:func:`change_probability`, :func:`compare_sessions`)
    For a quantity ``X`` (``Pi_T``, ``Pi_d``, ...) of two sessions A and B, treating
    their posteriors as independent, with threshold ``t``:
    :math:`P(|X_B - X_A| > t|X_A|)` (that is :math:`P(|X_B/X_A - 1| > t)`),
    :math:`P(X_B > X_A + t|X_A|)` and :math:`P(X_B < X_A - t|X_A|)` (for positive
    ``X``: :math:`X_B > X_A(1+t)` and :math:`X_B < X_A(1-t)`). Each probability is
    estimated over **all** pairs of stored draws (a two-sample U-statistic, computed
    exactly by sorting; no random pairing, so no seed dependence), with a Monte
    Carlo standard error from its Hoeffding projections,
    :math:`\mathrm{MCSE}^2 = \mathrm{MCSE}(\psi_A)^2 + \mathrm{MCSE}(\psi_B)^2`,
    :math:`\psi_A(a) = P(h(a, X_B))`, :math:`\psi_B(b) = P(h(X_A, b))`, each the
    ArviZ MCSE of the mean of the projection over the chains (so autocorrelated
    draws count as what they are worth), never below the value for independent
    draws. The posterior of the ratio :math:`X_B/X_A` is summarised from draws
    paired after a random permutation of each session's draws (seeded ``rng``;
    ``min(n_A, n_B)`` pairs), with its 95 % HDI.

Calibrated change (:func:`calibrated_change`)
    A session's posterior describes that session's value :math:`\theta`, which
    differs from the muscle's *true underlying value* :math:`x` by the
    between-session variation :math:`\theta = x + \delta`, :math:`\delta \sim
    N(0, \sigma_\delta^2)` (docs/physics.md section 8: what reliability studies call
    SEM and MDC; :mod:`bayesmuscle.reliability.change` estimates
    :math:`\sigma_\delta^2` from repeated sessions or takes a published prior).
    With a flat prior on :math:`x`, its posterior in a session is the session's
    posterior convolved with :math:`N(0, \sigma_\delta^2)`; the two sessions share
    :math:`\sigma_\delta^2`, whose own posterior is integrated over. The events of
    :func:`change_probability` are then evaluated for :math:`x_A, x_B`: Monte Carlo
    over ``n_draws`` joint draws :math:`(\theta_A, \theta_B, \sigma_\delta^2,
    \delta_A, \delta_B)`; at ``threshold = 0`` Rao-Blackwellised,
    :math:`P(x_B > x_A) = E[\Phi((\theta_B - \theta_A)/(\sqrt2\,\sigma_\delta))]`.
    MCSE: the sd of the estimator's terms over the square root of the smaller of
    ``n_draws`` and the ESS of each session's draws. On sessions of an unchanged
    subject the 95 % interval of :math:`x_B - x_A` then excludes 0 in 5 % of
    comparisons (fewer where :math:`\sigma_\delta^2` is uncertain).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._random import RNGLike, as_generator
from ..errors import InputError
from ..vocabulary import flatten_summaries
from .sampling import Summary, arviz, summarize

__all__ = ["CALIBRATED_DRAWS", "Change", "calibrated_change", "change_probability"]

#: Joint Monte Carlo draws of :func:`calibrated_change`.
CALIBRATED_DRAWS = 40000


class Change(NamedTuple):
    r"""Posterior probability that a quantity changed between two sessions.

    Attributes
    ----------
    threshold : float
        Relative change ``t`` (dimensionless).
    p_change, p_increase, p_decrease : float
        :math:`P(|X_B - X_A| > t|X_A|)`, :math:`P(X_B > X_A + t|X_A|)`,
        :math:`P(X_B < X_A - t|X_A|)` (module docstring).
    mcse_change, mcse_increase, mcse_decrease : float
        Their Monte Carlo standard errors.
    ratio : Summary
        Posterior of :math:`X_B / X_A` (95 % HDI).
    from_summary, to_summary : Summary
        Posteriors of :math:`X_A` and :math:`X_B`.
    n_from, n_to : int
        Draws of each session.
    fraction_nonpositive_from : float
        Share of the draws of :math:`X_A` that are :math:`\le 0` (where a relative
        change means little; the events use :math:`|X_A|`).
    change : Summary, optional
        Posterior of :math:`x_B - x_A`, the change of the true underlying value
        (calibrated changes; ``from_summary``/``to_summary`` stay the sessions' own
        posteriors, ``true_from``/``true_to`` are those of :math:`x_A`, :math:`x_B`).
    calibration : dict, optional
        How the between-session variance was obtained (:func:`calibrated_change`).
    mdc95 : Summary, optional
        The site's MDC95 of the quantity.
    exceeds_mdc95 : bool, optional
        Whether the difference of the two sessions' posterior means exceeds the
        posterior mean MDC95.
    """

    threshold: float
    p_change: float
    p_increase: float
    p_decrease: float
    mcse_change: float
    mcse_increase: float
    mcse_decrease: float
    ratio: Summary
    from_summary: Summary
    to_summary: Summary
    n_from: int
    n_to: int
    fraction_nonpositive_from: float
    change: Summary | None = None
    calibration: dict[str, Any] | None = None
    mdc95: Summary | None = None
    exceeds_mdc95: bool | None = None
    true_from: Summary | None = None
    true_to: Summary | None = None

    def to_row(self) -> dict[str, Any]:
        """The change as one flat table row (``Comparison.to_frame`` of the store).

        ``threshold``, ``p_change``, ``p_increase``, ``p_decrease``, their
        ``mcse_*``, the summaries ``ratio``, ``from``, ``to``, ``change``, ``true_from``,
        ``true_to``, ``mdc95`` (four columns each, NaN where absent), ``n_from``,
        ``n_to``, ``fraction_nonpositive_from`` and ``exceeds_mdc95``.
        """
        summaries = {
            "ratio": self.ratio,
            "from": self.from_summary,
            "to": self.to_summary,
            "change": self.change,
            "true_from": self.true_from,
            "true_to": self.true_to,
            "mdc95": self.mdc95,
        }
        return {
            "threshold": self.threshold,
            "p_change": self.p_change,
            "p_increase": self.p_increase,
            "p_decrease": self.p_decrease,
            "mcse_change": self.mcse_change,
            "mcse_increase": self.mcse_increase,
            "mcse_decrease": self.mcse_decrease,
            **flatten_summaries(summaries, tuple(summaries), missing=math.nan),
            "n_from": self.n_from,
            "n_to": self.n_to,
            "fraction_nonpositive_from": self.fraction_nonpositive_from,
            "exceeds_mdc95": self.exceeds_mdc95,
        }

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict (summaries as ``{"mean", "sd", "hdi95"}``).

        A calibrated change also has ``"change"``, ``"true_from"``, ``"true_to"``,
        ``"calibration"``, ``"mdc95"`` and ``"exceeds_mdc95"``.
        """
        extra: dict[str, Any] = {}
        if self.calibration is not None:

            def d(x: Summary | None) -> dict[str, Any] | None:
                return x.to_dict() if x is not None else None

            extra = {
                "change": d(self.change),
                "true_from": d(self.true_from),
                "true_to": d(self.true_to),
                "calibration": dict(self.calibration),
                "mdc95": d(self.mdc95),
                "exceeds_mdc95": self.exceeds_mdc95,
            }
        return extra | {
            "threshold": self.threshold,
            "p_change": self.p_change,
            "p_increase": self.p_increase,
            "p_decrease": self.p_decrease,
            "mcse": {
                "change": self.mcse_change,
                "increase": self.mcse_increase,
                "decrease": self.mcse_decrease,
            },
            "ratio": self.ratio.to_dict(),
            "from": self.from_summary.to_dict(),
            "to": self.to_summary.to_dict(),
            "n_draws": {"from": self.n_from, "to": self.n_to},
            "fraction_nonpositive_from": self.fraction_nonpositive_from,
        }


def _check_threshold(threshold: Any) -> float:
    if not (
        isinstance(threshold, int | float | np.floating)
        and math.isfinite(threshold)
        and threshold >= 0
    ):
        raise InputError(
            "threshold", f"{threshold!r} is not a relative change >= 0", "give e.g. 0.1 for 10 %"
        )
    return float(threshold)


def _ess(x: NDArray[np.float64]) -> float:
    """Bulk ESS of (chains, draws) draws (their number for short or constant chains)."""
    if x.shape[1] < 4 or float(np.std(x)) == 0.0:
        return float(x.size)
    e = float(np.asarray(arviz().ess(x, method="bulk")))
    return min(e, float(x.size)) if math.isfinite(e) else float(x.size)


def _chains(x: ArrayLike, what: str) -> NDArray[np.float64]:
    try:
        a = np.array(x, dtype=float)
    except (TypeError, ValueError):
        raise InputError(what, "is not numeric", "give posterior draws as numbers") from None
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.size < 4:
        raise InputError(
            what, f"has shape {a.shape}", "give draws as (draws,) or (chains, draws), at least 4"
        )
    if not np.all(np.isfinite(a)):
        raise InputError(what, "contains NaN or infinite draws", "give finite draws")
    return a


def _mcse_mean(psi: NDArray) -> float:
    """MCSE of the mean of a (chains, draws) series, at least its iid value."""
    sd = float(np.std(psi, ddof=1))
    if sd == 0.0:
        return 0.0
    iid = sd / math.sqrt(psi.size)
    m = float(np.asarray(arviz().mcse(psi, method="mean"))) if psi.shape[1] >= 4 else iid
    return max(m, iid) if math.isfinite(m) else iid


def change_probability(
    draws_from: ArrayLike, draws_to: ArrayLike, threshold: float = 0.1, *, rng: RNGLike = None
) -> Change:
    r"""Posterior probability that ``X`` changed by more than ``threshold`` from A to B.

    The two posteriors are taken as independent. Probabilities are U-statistics over
    all pairs of draws with their MCSE; the ratio's posterior comes from draws paired
    after a random permutation (module docstring, "Change detection").

    Parameters
    ----------
    draws_from, draws_to : array_like
        Draws of ``X`` in sessions A and B, shape ``(draws,)`` or ``(chains, draws)``
        (the chain layout enters the MCSE).
    threshold : float, default 0.1
        Relative change ``t >= 0`` (0.1 = 10 %).
    rng : numpy.random.Generator, int or None
        For the permutation pairing of the ratio's draws.

    Returns
    -------
    Change
    """
    t = _check_threshold(threshold)
    a2, b2 = _chains(draws_from, "draws_from"), _chains(draws_to, "draws_to")
    a, b = a2.ravel(), b2.ravel()
    n, m = a.size, b.size
    up, dn = a + t * np.abs(a), a - t * np.abs(a)
    bs = np.sort(b)
    psi_a_up = (m - np.searchsorted(bs, up, side="right")) / m  # P(X_B > up(a))
    psi_a_dn = np.searchsorted(bs, dn, side="left") / m  # P(X_B < dn(a))
    psi_b_up = np.searchsorted(np.sort(up), b, side="left") / n  # P(up(X_A) < b)
    psi_b_dn = (n - np.searchsorted(np.sort(dn), b, side="right")) / n  # P(dn(X_A) > b)
    out = []
    for pa, pb in (
        (psi_a_up + psi_a_dn, psi_b_up + psi_b_dn),
        (psi_a_up, psi_b_up),
        (psi_a_dn, psi_b_dn),
    ):
        mcse = math.hypot(_mcse_mean(pa.reshape(a2.shape)), _mcse_mean(pb.reshape(b2.shape)))
        out.append((float(pa.mean()), mcse))
    gen = as_generator(rng)
    k = min(n, m)
    ia, ib = gen.permutation(n)[:k], gen.permutation(m)[:k]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = b[ib] / a[ia]
    return Change(
        t,
        out[0][0],
        out[1][0],
        out[2][0],
        out[0][1],
        out[1][1],
        out[2][1],
        summarize(ratio),
        summarize(a),
        summarize(b),
        n,
        m,
        float(np.mean(a <= 0)),
    )


def calibrated_change(
    draws_from: ArrayLike,
    draws_to: ArrayLike,
    between_var: ArrayLike,
    threshold: float = 0.1,
    *,
    calibration: dict[str, Any] | None = None,
    mdc95: Summary | None = None,
    n_draws: int = CALIBRATED_DRAWS,
    rng: RNGLike = None,
) -> Change:
    r"""Probability that the true underlying value changed (module docstring, "Calibrated").

    Parameters
    ----------
    draws_from, draws_to : array_like
        Posterior draws of the two sessions' values, ``(draws,)`` or ``(chains,
        draws)``.
    between_var : array_like
        Draws of the between-session variance :math:`\sigma_\delta^2` [unit^2]
        (a single value: known).
    threshold : float, default 0.1
        Relative change ``t >= 0``; 0 gives :math:`P(x_B > x_A)` and
        :math:`P(x_B < x_A)`.
    calibration : dict, optional
        Where the variance comes from (stored in the result and its JSON).
    mdc95 : Summary, optional
        The site's MDC95, for :attr:`Change.exceeds_mdc95`.
    n_draws : int
        Joint Monte Carlo draws.
    rng : numpy.random.Generator, int or None

    Returns
    -------
    Change
        ``from_summary``/``to_summary`` are the sessions' own posteriors,
        ``true_from``/``true_to`` those of :math:`x_A`, :math:`x_B`, ``change`` that
        of :math:`x_B - x_A`; ``ratio`` is :math:`x_B / x_A`.
    """
    t = _check_threshold(threshold)
    a2, b2 = _chains(draws_from, "draws_from"), _chains(draws_to, "draws_to")
    a, b = a2.ravel(), b2.ravel()
    var = np.atleast_1d(np.asarray(between_var, dtype=float)).ravel()
    if var.size == 0 or not np.all(np.isfinite(var)) or np.any(var < 0):
        raise InputError(
            "between_var", "needs finite draws >= 0", "give the between-session variance [unit^2]"
        )
    gen = as_generator(rng)
    n = int(n_draws)
    ta, tb = a[gen.integers(0, a.size, n)], b[gen.integers(0, b.size, n)]
    s = np.sqrt(var[gen.integers(0, var.size, n)])
    xa = ta + s * gen.standard_normal(n)
    xb = tb + s * gen.standard_normal(n)
    n_eff = max(min(float(n), _ess(a2), _ess(b2)), 2.0)
    if t == 0.0:
        from scipy.special import ndtr

        scale = s * math.sqrt(2.0)
        d = tb - ta
        up = np.where(scale > 0, ndtr(d / np.where(scale > 0, scale, 1.0)), (d > 0) * 1.0)
        dn = np.where(scale > 0, 1.0 - up, (d < 0) * 1.0)
    else:
        margin = t * np.abs(xa)
        up, dn = (xb > xa + margin) * 1.0, (xb < xa - margin) * 1.0
    out = []
    for terms in (up + dn, up, dn):
        sd = float(np.std(terms, ddof=1))
        out.append((float(terms.mean()), sd / math.sqrt(n_eff)))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = xb / xa
    exceeds = None if mdc95 is None else bool(abs(float(b.mean() - a.mean())) > mdc95.mean)
    return Change(
        t,
        out[0][0],
        out[1][0],
        out[2][0],
        out[0][1],
        out[1][1],
        out[2][1],
        summarize(ratio[np.isfinite(ratio)]),
        summarize(a),
        summarize(b),
        a.size,
        b.size,
        float(np.mean(a <= 0)),
        summarize(xb - xa),
        dict(calibration or {}),
        mdc95,
        exceeds,
        summarize(xa),
        summarize(xb),
    )
