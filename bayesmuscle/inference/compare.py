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
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._random import RNGLike, as_generator
from ..errors import InputError
from .sampling import Summary, arviz, summarize

__all__ = ["Change", "change_probability"]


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

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict (summaries as ``{"mean", "sd", "hdi95"}``)."""
        return {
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
    if not (
        isinstance(threshold, int | float | np.floating)
        and math.isfinite(threshold)
        and threshold >= 0
    ):
        raise InputError(
            "threshold", f"{threshold!r} is not a relative change >= 0", "give e.g. 0.1 for 10 %"
        )
    t = float(threshold)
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
