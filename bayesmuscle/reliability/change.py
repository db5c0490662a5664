r"""The between-session variance of a site's quantity, for calibrated change.

A session's value (a condition's mean F, a pair's ``Pi_T``) varies from session
to session more than its own posterior says: the probe is placed again, the
muscle's tone differs from day to day. That *between-session* variance
:math:`\sigma_\delta^2` (:mod:`~bayesmuscle.reliability.variance`) is what turns
"the two posteriors differ" into "the muscle changed" (the SEM and MDC of
reliability studies, PHYSICS.md section 8).

Estimated (:func:`between_session_variance`)
    From the repeated sessions of all subjects at the site, for the quantity, with
    the one-way model (sessions nested in subjects; each session's own variance
    known), when at least :data:`MIN_REPEATED_SUBJECTS` subjects have two or more
    sessions.

A stated prior otherwise (:data:`PUBLISHED_SEM`)
    The SEM of a session's value, relative to the value, is log-normal with the
    median and 95 % range below; the between-session variance is then
    :math:`\max(\mathrm{SEM}^2 - \bar v, 0)` (published SEMs include each
    session's own noise, :math:`\bar v` the mean own variance of the two sessions
    compared). Sources (PHYSICS.md sections 4 and 8): MDC95 of F of MyotonPRO
    0.8-2.2 Hz depending on the site (the Myotones protocol study, Sci. Rep.
    12:13654, 2022), that is SEM = MDC95 / 2.77 = 0.3-0.8 Hz, 2-5 % of a relaxed F
    of 12-18 Hz; for S, D, R and C, whose MDCs the notes do not give, the
    tap-to-tap CV of 3-11 % reported for F, S and D, as a wider band; for
    ``Pi_T`` (relative to :math:`1 + \Pi_T`, since :math:`1 + \Pi_T \approx
    (f_1/f_0)^2`) twice the relative SEM of F for each of the two conditions,
    :math:`2\sqrt2 \times 3.5\,\% \approx 10\,\%`; ``Pi_d`` (a damping ratio,
    :math:`\approx D/2\pi`) as D.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._random import RNGLike, as_generator
from ..inference.sampling import Summary, summarize
from .variance import MDC_FACTOR, variance_components

__all__ = [
    "MIN_REPEATED_SUBJECTS",
    "PUBLISHED_SEM",
    "BetweenSession",
    "between_session_variance",
    "prior_between_session",
]

#: Subjects with two or more sessions needed to estimate the between-session variance
#: from the data (fewer: the published prior).
MIN_REPEATED_SUBJECTS = 3
#: Published relative SEM of a session's value: (median, 95 % low, 95 % high, what it
#: is relative to, source). Module docstring.
PUBLISHED_SEM: dict[str, tuple[float, float, float, str, str]] = {
    "F_hz": (
        0.035,
        0.017,
        0.07,
        "F",
        "MDC95 of F 0.8-2.2 Hz (Myotones protocol study, Sci. Rep. 12:13654, 2022)",
    ),
    "S_n_per_m": (0.06, 0.03, 0.12, "S", "tap-to-tap CV of F, S, D 3-11 % (MyotonPRO)"),
    "D": (0.06, 0.03, 0.12, "D", "tap-to-tap CV of F, S, D 3-11 % (MyotonPRO)"),
    "R_ms": (0.06, 0.03, 0.12, "R", "tap-to-tap CV of F, S, D 3-11 % (MyotonPRO)"),
    "C": (0.06, 0.03, 0.12, "C", "tap-to-tap CV of F, S, D 3-11 % (MyotonPRO)"),
    "Pi_T": (
        0.10,
        0.05,
        0.20,
        "1 + Pi_T",
        "twice the relative SEM of F per condition (MDC95 of F, Sci. Rep. 2022)",
    ),
    "Pi_d": (0.06, 0.03, 0.12, "Pi_d", "as D (tap-to-tap CV 3-11 %)"),
}
_PRIOR_DRAWS = 8000


class BetweenSession(NamedTuple):
    r"""The between-session variance of one quantity at one site, and where it is from.

    Attributes
    ----------
    var_draws : numpy.ndarray
        Draws of :math:`\sigma_\delta^2` [unit^2], 1-D.
    source : str
        ``"estimated"`` (from the repeated sessions) or ``"prior"``
        (:data:`PUBLISHED_SEM`).
    n_subjects : int
        Subjects with repeated sessions used (0 for the prior).
    detail : str
        One sentence for the output (what it was estimated from, or the prior).
    mdc95 : Summary
        MDC95 of a session's value, :math:`1.96\sqrt2\sqrt{\sigma_\delta^2 + \bar v}`.
    """

    var_draws: NDArray[np.float64]
    source: str
    n_subjects: int
    detail: str
    mdc95: Summary

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly (without the draws)."""
        return {
            "source": self.source,
            "n_subjects": self.n_subjects,
            "detail": self.detail,
            "between_session_sd": summarize(np.sqrt(self.var_draws)).to_dict(),
            "mdc95": self.mdc95.to_dict(),
        }


def prior_between_session(
    quantity: str, value: float, within_var: float, *, rng: RNGLike = None
) -> BetweenSession:
    r"""The published prior of the between-session variance (module docstring).

    Parameters
    ----------
    quantity : str
        A key of :data:`PUBLISHED_SEM`.
    value : float
        The quantity's typical value at the site (e.g. the mean of the two
        sessions compared), its unit.
    within_var : float
        The sessions' own variance :math:`\bar v` [unit^2].
    rng : numpy.random.Generator, int or None

    Returns
    -------
    BetweenSession
    """
    if quantity not in PUBLISHED_SEM:
        raise ValueError(f"no published SEM for {quantity!r}")
    median, lo, hi, rel_to, source = PUBLISHED_SEM[quantity]
    ref = abs(1.0 + value) if quantity == "Pi_T" else abs(value)
    sigma = (math.log(hi) - math.log(lo)) / (2 * 1.96)
    rel = median * np.exp(sigma * as_generator(rng).standard_normal(_PRIOR_DRAWS))
    sem2 = (rel * ref) ** 2
    var = np.maximum(sem2 - within_var, 0.0)
    detail = (
        f"prior: SEM {100 * median:.1f} % of {rel_to} (95 % {100 * lo:.1f}-{100 * hi:.0f} "
        f"%; {source}); too few repeated sessions to estimate it"
    )
    return BetweenSession(var, "prior", 0, detail, summarize(MDC_FACTOR * np.sqrt(sem2)))


def between_session_variance(
    values: ArrayLike,
    subjects: Sequence[Any],
    within_var: ArrayLike,
    quantity: str,
    *,
    reference_value: float | None = None,
    reference_within_var: float | None = None,
    rng: RNGLike = None,
) -> BetweenSession:
    """The between-session variance of a site's quantity: estimated, or the prior.

    Parameters
    ----------
    values, subjects, within_var : array_like
        Every session of the site and quantity (all subjects): its value, subject
        and own variance.
    quantity : str
        For the prior (:data:`PUBLISHED_SEM`).
    reference_value, reference_within_var : float, optional
        Typical value and own variance for the prior (default: the sessions').
    rng : numpy.random.Generator, int or None

    Returns
    -------
    BetweenSession
    """
    y = np.asarray(values, dtype=float)
    v = np.asarray(within_var, dtype=float)
    subj = np.asarray([str(s) for s in subjects])
    gen_fit, gen_prior = as_generator(rng).spawn(2)
    counts = {s: int(np.sum(subj == s)) for s in set(subj.tolist())}
    repeated = sum(c >= 2 for c in counts.values())
    if repeated >= MIN_REPEATED_SUBJECTS:
        vc = variance_components(y, subj, None, v, rng=gen_fit, label=f"{quantity} sessions")
        if vc.converged:
            detail = (
                f"estimated from {repeated} subject(s) with repeated sessions ({y.size} sessions)"
            )
            return BetweenSession(
                vc.sigma2_between.ravel(), "estimated", repeated, detail, summarize(vc.mdc95())
            )
    ref = float(np.mean(y)) if reference_value is None else float(reference_value)
    vbar = float(np.mean(v)) if reference_within_var is None else float(reference_within_var)
    return prior_between_session(quantity, ref, vbar, rng=gen_prior)
