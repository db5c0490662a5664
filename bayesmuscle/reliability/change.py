r"""The between-session variance of a site's quantity, for calibrated change.

A session's value (a condition's mean F, a pair's ``Pi_T``) varies from session
to session more than its own posterior says: the probe is placed again, the
muscle's tone differs from day to day. That *between-session* variance
:math:`\sigma_\delta^2` (:mod:`~bayesmuscle.reliability.variance`) is what turns
"the two posteriors differ" into "the muscle changed" (the SEM and MDC of
reliability studies, docs/physics.md section 8).

Estimated (:func:`between_session_variance`, robust to true changes)
    From the repeated sessions of all subjects at the site, for the quantity, when
    at least :data:`MIN_REPEATED_SUBJECTS` subjects have two or more sessions. A
    store holds intervention data too: a subject whose muscle really changed
    between two sessions is not measurement error, and a model without changes
    would count it as such (four subjects of forty with a change of 1.5 MDC inflate
    its MDC by about 40 %). So the sessions of a subject are reduced to their
    orthonormal (Helmert) contrasts, free of the subject's level, :math:`z =
    \sum_c h_c y_c`, and each contrast is either noise, :math:`N(0, \sigma_\delta^2
    + w)` with :math:`w = \sum_c h_c^2 v_c` (the sessions' own variances), or noise
    plus a true change (a step), :math:`\tfrac12 N(\pm m\sigma_\delta, \sigma_\delta^2
    + w)`, with probability :math:`\pi` (a spike-and-slab prior on the true changes;
    :math:`\pi` on :data:`CHANGE_SHARE_GRID` with a Beta(1, 9) prior -- a change in
    one contrast of ten on average --, the step :math:`m` uniform on
    :data:`CHANGE_SCALE_GRID`, 2 to 10 noise sds). The joint posterior of
    :math:`(\ln\sigma_\delta^2, \pi, m)` is computed on a grid
    (exact up to the grid) with the prior :math:`p(\sigma_\delta^2) \propto
    1/(\sigma_\delta^2 + \bar w)` of :mod:`~bayesmuscle.reliability.variance`, and
    :math:`\sigma_\delta^2` drawn from its margin: the variance of sessions whose
    muscle did not change, which is what a comparison must weigh a change
    against. The estimate is a property of the site's data: its draws are seeded
    from the data themselves, so the same sessions always give the same draws (and
    one process computes them once: they are cached).

A stated prior otherwise (:data:`PUBLISHED_SEM`)
    The SEM of a session's value, relative to the value, is log-normal with the
    median and 95 % range below; the between-session variance is then
    :math:`\max(\mathrm{SEM}^2 - \bar v, 0)` (published SEMs include each
    session's own noise, :math:`\bar v` the mean own variance of the two sessions
    compared). Sources (docs/physics.md sections 4 and 8): MDC95 of F of MyotonPRO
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

import functools
import hashlib
import itertools
import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._random import RNGLike, as_generator
from ..inference.sampling import Summary, summarize
from .variance import MDC_FACTOR

__all__ = [
    "CHANGE_SCALE_GRID",
    "CHANGE_SHARE_GRID",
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


#: Share of contrasts holding a true change (grid of the spike-and-slab prior).
CHANGE_SHARE_GRID = (0.0, 0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5)
#: Size of a true change (a step in a contrast) in units of the noise sd (grid).
CHANGE_SCALE_GRID = (2.0, 3.0, 4.0, 6.0, 10.0)
_LOG_VAR_POINTS = 400
_DRAWS = 8000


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
    change_share : Summary, optional
        Posterior of the share :math:`\pi` of contrasts holding a true change
        (estimated variances only).
    """

    var_draws: NDArray[np.float64]
    source: str
    n_subjects: int
    detail: str
    mdc95: Summary
    change_share: Summary | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly (without the draws)."""
        out = {
            "source": self.source,
            "n_subjects": self.n_subjects,
            "detail": self.detail,
            "between_session_sd": summarize(np.sqrt(self.var_draws)).to_dict(),
            "mdc95": self.mdc95.to_dict(),
        }
        if self.change_share is not None:
            out["change_share"] = self.change_share.to_dict()
        return out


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
        For the prior's draws (an estimate is seeded by its data, module docstring).

    Returns
    -------
    BetweenSession
    """
    y = np.asarray(values, dtype=float)
    v = np.asarray(within_var, dtype=float)
    subj = np.asarray([str(s) for s in subjects])
    counts = {s: int(np.sum(subj == s)) for s in set(subj.tolist())}
    repeated = sum(c >= 2 for c in counts.values())
    if repeated >= MIN_REPEATED_SUBJECTS:
        key = (quantity, tuple(y.tolist()), tuple(subj.tolist()), tuple(v.tolist()))
        estimated = _estimated(*key, repeated)
        if estimated is not None:
            return estimated
    ref = float(np.mean(y)) if reference_value is None else float(reference_value)
    vbar = float(np.mean(v)) if reference_within_var is None else float(reference_within_var)
    return prior_between_session(quantity, ref, vbar, rng=rng)


def _contrasts(y, subj, v) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Helmert contrasts of each subject's sessions and their known variances."""
    z, w = [], []
    order = np.argsort(subj, kind="stable")
    ys, ss, vs = y[order], subj[order], v[order]
    starts = np.flatnonzero(np.r_[True, ss[1:] != ss[:-1], True])
    for a, b in itertools.pairwise(starts):
        for j in range(1, b - a):
            h = np.r_[np.full(j, 1.0), -float(j)] / math.sqrt(j * (j + 1))
            z.append(float(h @ ys[a : a + j + 1]))
            w.append(float(h**2 @ vs[a : a + j + 1]))
    return np.array(z), np.array(w)


def _grid_posterior(z, w, seed: int):
    """Draws of sigma_delta^2 and of the change share from the grid posterior."""
    scale2 = max(float(np.median(z**2)), float(np.mean(w)), 1e-300)
    lv = np.linspace(math.log(scale2) - 14.0, math.log(scale2) + 5.0, _LOG_VAR_POINTS)
    s2 = np.exp(lv)[:, None]  # (G, 1)
    noise = s2 + w[None, :]  # (G, M) variance of each contrast without a change
    log_noise = -0.5 * (np.log(2 * math.pi * noise) + z**2 / noise)
    shares = np.asarray(CHANGE_SHARE_GRID)
    log_prior_share = 8.0 * np.log1p(-np.minimum(shares, 1 - 1e-12))  # Beta(1, 9)
    logpost = np.empty((shares.size, len(CHANGE_SCALE_GRID), lv.size))
    for b, m in enumerate(CHANGE_SCALE_GRID):
        shift = m * np.sqrt(s2)
        log_slab = (
            np.logaddexp(-0.5 * (z - shift) ** 2 / noise, -0.5 * (z + shift) ** 2 / noise)
            - math.log(2.0)
            - 0.5 * np.log(2 * math.pi * noise)
        )
        for a, share in enumerate(shares):
            if share == 0.0:
                ll = log_noise.sum(axis=1)
            else:
                ll = np.logaddexp(np.log1p(-share) + log_noise, math.log(share) + log_slab)
                ll = ll.sum(axis=1)
            logpost[a, b] = ll + log_prior_share[a]
    logpost += lv - np.log(np.exp(lv) + np.mean(w))  # p(s2) ~ 1/(s2 + w), log scale
    logpost -= logpost.max()
    p = np.exp(logpost).ravel()
    p /= p.sum()
    gen = np.random.default_rng(seed)
    cells = gen.choice(p.size, size=_DRAWS, p=p)
    i_share, rest = np.divmod(cells, len(CHANGE_SCALE_GRID) * lv.size)
    i_v = rest % lv.size
    step = lv[1] - lv[0]
    log_var = lv[i_v] + step * (gen.random(_DRAWS) - 0.5)
    edge = float(p.reshape(logpost.shape)[:, :, -3:].sum())
    return np.exp(log_var), shares[i_share], edge


@functools.lru_cache(maxsize=256)
def _estimated(quantity, y, subj, v, repeated) -> BetweenSession | None:
    """The robust estimate from the data (module docstring), seeded by the data."""
    digest = hashlib.sha256(repr((quantity, y, subj, v)).encode()).digest()
    seed = int.from_bytes(digest[:8], "little")
    ya, sa, va = np.asarray(y, dtype=float), np.asarray(subj), np.asarray(v, dtype=float)
    z, w = _contrasts(ya, sa, va)
    var, share, edge = _grid_posterior(z, w, seed)
    if edge > 1e-3:  # mass at the top of the grid: the data say nothing useful
        return None
    var.setflags(write=False)
    detail = (
        f"estimated from {repeated} subject(s) with repeated sessions ({len(y)} "
        "sessions; robust to true changes)"
    )
    mdc = summarize(MDC_FACTOR * np.sqrt(var + float(np.mean(va))))
    return BetweenSession(var, "estimated", repeated, detail, mdc, summarize(share))
