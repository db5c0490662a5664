r"""Bayesian variance components of repeated sessions: ICC(2,1), ICC(3,1), SEM, MDC95.

Model
    Session :math:`c` of subject :math:`i` on occasion :math:`j` (a day, a
    multiscan, a rater) has an observed value :math:`y_c` (the session mean) with a
    known within-session variance :math:`v_c` (its own measurement uncertainty,
    :attr:`~bayesmuscle.reliability.session.SessionValue.within_var`):

    .. math::

        y_c = \mu + a_i + b_j + \delta_c + e_c,\quad a_i \sim N(0, \sigma_s^2),\;
        b_j \sim N(0, \sigma_o^2),\; \delta_c \sim N(0, \sigma_\delta^2),\;
        e_c \sim N(0, v_c).

    :math:`\sigma_\delta^2` is the *between-session* variance beyond each
    session's own uncertainty (day-to-day variation, repositioning of the probe,
    the spread of multiscans). Without occasions (``occasion=None``) the
    sessions are nested in subjects and :math:`b_j` is absent (the one-way model
    of a longitudinal store, whose dates are not shared by the subjects).

Quantities (docs/physics.md section 8)
    With the residual variance of a session mean :math:`\sigma_e^2 =
    \sigma_\delta^2 + \bar v` (:math:`\bar v` the mean of :math:`v_c`):
    ICC(2,1) :math:`= \sigma_s^2/(\sigma_s^2 + \theta_o^2 + \sigma_e^2)` (absolute
    agreement) with :math:`\theta_o^2 = \sum_j (b_j - \bar b)^2/(k-1)` the
    variance of the study's own occasion effects (McGraw and Wong 1996, case A:
    the estimator is the same whether the occasions are taken as random or fixed;
    with the 2-3 occasions of a test-retest study the variance of a population of
    occasions is not identified -- one degree of freedom -- while that of the
    occasions measured is), ICC(3,1) :math:`= \sigma_s^2/(\sigma_s^2 + \sigma_e^2)`
    (consistency), SEM :math:`= \sigma_e` (the root mean square error, Weir 2005),
    MDC95 :math:`= 1.96\sqrt2\,\mathrm{SEM}`. For balanced data with equal
    :math:`v_c` these are the quantities that pingouin's ANOVA estimates
    (``ICC2``, ``ICC3``, :math:`\sqrt{MS_E}`).

Prior
    :math:`\mu` flat; for the subjects and the sessions the reference prior of Box
    and Tiao (Bayesian Inference in Statistical Analysis, 1973, ch. 5) written for
    unbalanced data,

    .. math::

        p(\sigma_s^2, \sigma_\delta^2) \propto
        \frac{1}{(\sigma_e^2 + \bar k\sigma_s^2)\,\sigma_e^2},

    :math:`\bar k` the mean number of sessions per subject: for balanced data with
    :math:`v_c = 0` it is :math:`1/(\theta_1\theta_3)` on the expected mean
    squares, whose posterior is the classical one (:math:`SS_R/\theta_1 \sim
    \chi^2_{n-1}`, :math:`SS_E/\theta_3 \sim \chi^2_{(n-1)(k-1)}` under
    :math:`\theta_1 \ge \theta_3`), so the posterior means sit close to the ANOVA
    estimates and the intervals have close to nominal frequentist coverage
    (checked by simulation in the tests and ``benchmarks/bench_reliability.py``);
    it is invariant to the unit of the data and proper near zero variances. The
    occasions' population sd :math:`\sigma_o` (which only sets how much the
    :math:`b_j` shrink) has a half-normal prior with the data's sd as scale.

Computation
    :math:`\mu`, :math:`a` and :math:`b` are integrated out exactly: the subjects'
    effects by the rank-one (Sherman-Morrison) form of each subject's covariance,
    then :math:`(\mu, b)` as a Gaussian of dimension :math:`1 + k`. The remaining
    log posterior of :math:`(\ln\sigma_s^2, \ln\sigma_o^2, \ln\sigma_\delta^2)`
    (vectorised over walkers, data standardised) is sampled with emcee through
    :func:`bayesmuscle.inference.sampling.sample`, with its convergence checks.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._random import RNGLike, as_generator
from ..errors import ConvergenceWarning, InputError
from ..inference.sampling import (
    Diagnostics,
    SamplerConfig,
    Summary,
    arviz,
    laplace,
    sample,
    summarize,
)
from ..vocabulary import summary_frame

__all__ = [
    "MDC_FACTOR",
    "VARIANCE_SAMPLER_CONFIG",
    "VarianceComponents",
    "variance_components",
]

#: MDC95 / SEM: :math:`1.96\sqrt 2` (docs/physics.md section 8).
MDC_FACTOR = 1.96 * math.sqrt(2.0)
#: emcee settings of the variance components (a smooth posterior of 2-3 dimensions).
VARIANCE_SAMPLER_CONFIG = SamplerConfig(
    n_walkers=16, n_ensembles=4, n_warmup=300, n_steps=500, max_steps=4000, n_keep=4000
)
#: Bounds of the standardised log variances [ln of (data sd)^2 units]: a box holding
#: every posterior with non-negligible mass (the tails decay at least like
#: exp(-x/2)); it only keeps walkers out of floating-point trouble.
_LOG_VAR_BOUND = 25.0
#: Scale of the half-normal prior of the occasions' sd, in units of the data's sd.
_OCCASION_PRIOR_SCALE = 1.0


class VarianceComponents(NamedTuple):
    r"""Posterior of the variance components (module docstring), in the data's unit squared.

    Attributes
    ----------
    sigma2_subject : numpy.ndarray
        Draws of :math:`\sigma_s^2`, shape ``(chains, draws)``.
    sigma2_occasion : numpy.ndarray or None
        Draws of the occasions' own variance :math:`\theta_o^2 = \sum_j (b_j -
        \bar b)^2/(k - 1)` (``None`` without occasions; module docstring).
    sigma2_between : numpy.ndarray
        Draws of :math:`\sigma_\delta^2`, the between-session variance beyond the
        sessions' own uncertainty.
    within_var_mean : float
        :math:`\bar v`, the mean known within-session variance.
    n_subjects, n_occasions, n_sessions : int
        Subjects and occasions with at least one session; sessions (cells).
    diagnostics : Diagnostics
    """

    sigma2_subject: NDArray[np.float64]
    sigma2_occasion: NDArray[np.float64] | None
    sigma2_between: NDArray[np.float64]
    within_var_mean: float
    n_subjects: int
    n_occasions: int
    n_sessions: int
    diagnostics: Diagnostics
    inflation: float = 1.0

    @property
    def converged(self) -> bool:
        """Whether the sampler met its convergence criteria."""
        return bool(self.diagnostics.converged)

    @property
    def sigma2_error(self) -> NDArray[np.float64]:
        r""":math:`\sigma_e^2 = \sigma_\delta^2 + \bar v`: residual variance of a session."""
        return self.sigma2_between + self.within_var_mean

    def icc_2_1(self) -> NDArray[np.float64]:
        """Draws of ICC(2,1), absolute agreement (one-way model: ICC(1,1))."""
        occ = 0.0 if self.sigma2_occasion is None else self.sigma2_occasion
        s = self.sigma2_subject
        return s / (s + occ + self.sigma2_error)

    def icc_3_1(self) -> NDArray[np.float64]:
        """Draws of ICC(3,1), consistency."""
        s = self.sigma2_subject
        return s / (s + self.sigma2_error)

    def sem(self) -> NDArray[np.float64]:
        r"""Draws of the SEM :math:`\sigma_e` [data unit]."""
        return np.sqrt(self.sigma2_error)

    def mdc95(self) -> NDArray[np.float64]:
        r"""Draws of MDC95 :math:`= 1.96\sqrt2\,\sigma_e` [data unit]."""
        return MDC_FACTOR * self.sem()

    def summaries(self) -> dict[str, Summary]:
        """``icc``, ``icc_3_1``, ``sem``, ``mdc95`` and ``between_sd`` summaries."""
        return {
            "icc": summarize(self.icc_2_1()),
            "icc_3_1": summarize(self.icc_3_1()),
            "sem": summarize(self.sem()),
            "mdc95": summarize(self.mdc95()),
            "between_sd": summarize(np.sqrt(self.sigma2_between)),
        }

    def summary(self):
        """:meth:`summaries` as a table, one row per quantity (``pandas.DataFrame``)."""
        return summary_frame(self.summaries())

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly: the summaries, the counts and the diagnostics."""
        return {
            **{k: v.to_dict() for k, v in self.summaries().items()},
            "n_subjects": self.n_subjects,
            "n_occasions": self.n_occasions,
            "n_sessions": self.n_sessions,
            "within_var_mean": self.within_var_mean,
            "diagnostics": self.diagnostics.to_dict(),
        }


class _Groups(NamedTuple):
    """Segment sums over the sessions of each group (subjects, occasions, cells)."""

    order: NDArray[np.intp] | None  # None: the sessions are already in group order
    starts: NDArray[np.intp]
    ids: NDArray[np.intp] | None  # None: every group has sessions, in order
    m: int

    def sum(self, a: NDArray[np.float64]) -> NDArray[np.float64]:
        """Sums of ``a`` (B, N) over each group's sessions, shape (B, m)."""
        if self.order is not None:
            a = a[:, self.order]
        sums = np.add.reduceat(a, self.starts, axis=1)
        if self.ids is None:
            return sums
        out = np.zeros((a.shape[0], self.m))
        out[:, self.ids] = sums
        return out


def _groups(codes: NDArray[np.intp], m: int) -> _Groups:
    order = np.argsort(codes, kind="stable")
    sorted_codes = codes[order]
    starts = np.flatnonzero(np.r_[True, sorted_codes[1:] != sorted_codes[:-1]])
    ids = sorted_codes[starts]
    return _Groups(
        None if np.array_equal(order, np.arange(codes.size)) else order,
        starts,
        None if np.array_equal(ids, np.arange(m)) else ids,
        m,
    )


class _Design(NamedTuple):
    """Standardised data and the indicator matrices the collapsed likelihood needs."""

    y: NDArray[np.float64]  # (N,) centred, divided by scale
    v: NDArray[np.float64]  # (N,) within variances / scale^2
    subject: NDArray[np.intp]
    occasion: NDArray[np.intp] | None
    n: int
    k: int
    g_subject: _Groups
    g_occasion: _Groups | None
    g_cell: _Groups | None  # subject * k + occasion
    scale: float
    k_bar: float  # sessions per subject


def _codes(labels: ArrayLike) -> tuple[NDArray[np.intp], int]:
    arr = np.asarray(labels, dtype=object).ravel()
    _, codes = np.unique(arr.astype(str), return_inverse=True)
    return codes.astype(np.intp), int(codes.max()) + 1 if codes.size else 0


def _design(value, subject, occasion, within_var) -> _Design:
    y = np.asarray(value, dtype=float).ravel()
    if y.size == 0 or not np.all(np.isfinite(y)):
        raise InputError("values", "need finite session values", "remove empty sessions")
    v = np.zeros_like(y) if within_var is None else np.asarray(within_var, dtype=float).ravel()
    if v.shape != y.shape or not np.all(np.isfinite(v)) or np.any(v < 0):
        raise InputError(
            "within_var",
            "need one finite variance >= 0 per session",
            "give each session's squared standard error",
        )
    s, n = _codes(subject)
    if s.size != y.size:
        raise ValueError("subject must give one label per value")
    repeated = int(np.sum(np.bincount(s, minlength=n) >= 2))
    if repeated < 2:
        raise InputError(
            "reliability design",
            f"{repeated} subject(s) with repeated sessions",
            "at least 2 subjects need 2 or more sessions each",
        )
    o, k, zo, zc = None, 1, None, None
    if occasion is not None:
        o, k = _codes(occasion)
        if o.size != y.size:
            raise ValueError("occasion must give one label per value")
        if k < 2:
            raise InputError(
                "reliability design", "only one occasion", "give sessions of 2 or more occasions"
            )
        zo, zc = _groups(o, k), _groups(s * k + o, n * k)
    scale = float(np.std(y))
    if not scale > 0:
        scale = max(float(np.sqrt(np.mean(v))), abs(float(np.mean(y))) * 1e-6, 1e-12)
    y = (y - np.mean(y)) / scale
    return _Design(y, v / scale**2, s, o, n, k, _groups(s, n), zo, zc, scale, y.size / n)


def _collapsed(x: NDArray[np.float64], d: _Design):
    r"""Log likelihood of the log variances ``x`` (B, 2 or 3), mu, a and b integrated out.

    Also returns, for the crossed model, the precision ``A`` and ``h`` of the
    Gaussian of :math:`(\mu, b/\sigma_o)` given the variances (else ``None``).
    """
    x = np.atleast_2d(x)
    crossed = d.occasion is not None
    s2 = np.exp(x[:, 0])
    b2 = np.exp(x[:, -1])
    u = 1.0 / (b2[:, None] + d.v[None, :])  # (B, N) precisions of the cells
    uy = u * d.y
    W, Y = d.g_subject.sum(u), d.g_subject.sum(uy)  # (B, n)
    sh = s2[:, None] / (1.0 + s2[:, None] * W)  # Sherman-Morrison factors
    quad = uy @ d.y - np.sum(sh * Y * Y, axis=1)
    logdet = np.sum(np.log(b2[:, None] + d.v), axis=1) + np.sum(np.log1p(s2[:, None] * W), 1)
    a_mm = np.sum(u, axis=1) - np.sum(sh * W * W, axis=1)
    h_m = np.sum(uy, axis=1) - np.sum(sh * W * Y, axis=1)
    if not crossed:
        ok = a_mm > 1e-12 * np.sum(u, axis=1)  # mu unidentified when subjects are unbounded
        a_mm = np.where(ok, a_mm, 1.0)
        loglik = -0.5 * (logdet + quad - h_m**2 / a_mm + np.log(a_mm))
        return np.where(ok, loglik, -np.inf), None, None
    k, n = d.k, d.n
    g_cell, g_occ = d.g_cell, d.g_occasion
    if g_cell is None or g_occ is None:  # pragma: no cover - crossed designs have both
        raise ValueError("a crossed design needs its occasion groups")
    U = g_cell.sum(u).reshape(-1, n, k)  # (B, n, k) precision per subject and occasion
    uo = g_occ.sum(u)  # (B, k)
    shU = sh[:, :, None] * U
    a_mo = uo - np.einsum("bi,bij->bj", W, shU)
    a_oo = uo[:, :, None] * np.eye(k) - np.einsum("bij,bil->bjl", shU, U)
    h_o = g_occ.sum(uy) - np.einsum("bi,bij->bj", Y, shU)
    so = np.exp(0.5 * x[:, 1])[:, None]  # b scaled by sigma_o: stable as sigma_o -> 0
    A = np.empty((x.shape[0], k + 1, k + 1))
    A[:, 0, 0] = a_mm
    A[:, 0, 1:] = a_mo * so
    A[:, 1:, 0] = a_mo * so
    A[:, 1:, 1:] = a_oo * so[:, :, None] * so[:, None, :] + np.eye(k)
    h = np.concatenate([h_m[:, None], h_o * so], axis=1)
    sign, logdet_b = np.linalg.slogdet(A)
    ok = (sign > 0) & (logdet_b > np.log(1e-12) + np.log(np.maximum(a_mm, 1e-300)))
    A[~ok] = np.eye(k + 1)  # numerically singular: outside the posterior's support
    quad_b = np.einsum("bi,bi->b", h, np.linalg.solve(A, h[:, :, None])[:, :, 0])
    loglik = -0.5 * (logdet + quad - quad_b + logdet_b)
    return np.where(ok, loglik, -np.inf), A, h


def _log_posterior(x: NDArray[np.float64], d: _Design) -> NDArray[np.float64]:
    """Log posterior of the log variances (module docstring, "Prior"), up to a constant."""
    x = np.atleast_2d(x)
    loglik = _collapsed(x, d)[0]
    s2, b2 = np.exp(x[:, 0]), np.exp(x[:, -1])
    e2 = b2 + float(np.mean(d.v))
    logprior = x[:, 0] + x[:, -1] - np.log(e2 + d.k_bar * s2) - np.log(e2)
    if d.occasion is not None:  # half-normal sigma_o (scale: the data's sd, 1 here)
        logprior += 0.5 * x[:, 1] - 0.5 * np.exp(x[:, 1]) / _OCCASION_PRIOR_SCALE**2
    out = loglik + logprior
    inside = np.all(np.abs(x) <= _LOG_VAR_BOUND, axis=1)
    return np.where(inside & np.isfinite(out), out, -np.inf)


def _occasion_spread(x: NDArray[np.float64], d: _Design, gen: np.random.Generator):
    r"""Draws of the occasions' own variance :math:`\sum_j (b_j - \bar b)^2/(k - 1)`.

    Given each draw of the variances, :math:`(\mu, b/\sigma_o)` is Gaussian with
    precision ``A`` and mean ``A^{-1} h``; one exact draw of it per variance draw.
    """
    out = np.empty(x.shape[0])
    for lo in range(0, x.shape[0], 2000):
        xb = x[lo : lo + 2000]
        _, A, h = _collapsed(xb, d)
        chol = np.linalg.cholesky(A)
        mean = np.linalg.solve(A, h[:, :, None])[:, :, 0]
        z = gen.standard_normal(mean.shape)
        # beta = mean + L^{-T} z has covariance A^{-1}
        beta = mean + np.linalg.solve(np.swapaxes(chol, 1, 2), z[:, :, None])[:, :, 0]
        b = beta[:, 1:] * np.exp(0.5 * xb[:, 1])[:, None]
        out[lo : lo + 2000] = np.var(b, axis=1, ddof=1)
    return out


def _start(d: _Design) -> NDArray[np.float64]:
    """Rough log variances (standardised) to start the walkers from."""
    y, s = d.y, d.subject
    counts = np.bincount(s, minlength=d.n)
    means = np.bincount(s, weights=y, minlength=d.n) / np.maximum(counts, 1)
    resid = y - means[s]
    x_occ: list[float] = []
    if d.occasion is not None:
        occ = np.bincount(d.occasion, weights=resid, minlength=d.k) / np.maximum(
            np.bincount(d.occasion, minlength=d.k), 1
        )
        resid = resid - occ[d.occasion]
        x_occ = [math.log(max(float(np.var(occ)), 1e-3))]
    df = max(y.size - d.n - (d.k - 1 if d.occasion is not None else 0), 1)
    e2 = max(float(np.sum(resid**2)) / df, 1e-3)
    s2 = max(float(np.var(means[counts > 0])) - e2 / d.k_bar, 1e-2)
    b2 = max(e2 - float(np.mean(d.v)), 1e-3 * e2)
    return np.array([math.log(s2), *x_occ, math.log(b2)])


#: Proposal draws of the importance sampler, and its Pareto-k limit (Vehtari et al.,
#: Pareto smoothed importance sampling, 2024: k <= 0.7 is reliable).
IMPORTANCE_DRAWS = 10000
PARETO_K_MAX = 0.7
#: Degrees of freedom and scale inflation of the multivariate-t proposal.
_PROPOSAL_DOF = 4.0
_PROPOSAL_INFLATION = 1.5


def _t_draws(mean, cov, n: int, gen: np.random.Generator):
    """Multivariate-t draws and their log density (up to a constant)."""
    d = mean.size
    chol = np.linalg.cholesky(cov)
    z = gen.standard_normal((n, d))
    g = gen.chisquare(_PROPOSAL_DOF, n) / _PROPOSAL_DOF
    x = mean + (z @ chol.T) / np.sqrt(g)[:, None]
    q = np.sum(np.linalg.solve(chol, (x - mean).T) ** 2, axis=0)
    return x, -0.5 * (_PROPOSAL_DOF + d) * np.log1p(q / _PROPOSAL_DOF)


def _importance(d: _Design, n_keep: int, gen: np.random.Generator):
    """Posterior draws by Pareto-smoothed importance sampling from a t around the mode.

    Returns ``(draws (n_keep, dim), Diagnostics, (mean, cov) of the proposal)``. The
    proposal is a multivariate t (4 degrees of freedom) with the Laplace covariance
    inflated 1.5 times, refitted once to the weighted moments of a first pass.
    """

    def lp(x):  # in blocks: the arrays stay small
        return np.concatenate([_log_posterior(x[i : i + 2000], d) for i in range(0, len(x), 2000)])

    box = np.full(_start(d).size, _LOG_VAR_BOUND - 1.0)
    lap = laplace(lp, _start(d), bounds=(-box, box), max_var=25.0)
    mean, cov = lap.mode, lap.cov * _PROPOSAL_INFLATION**2
    az = arviz()
    for final in (False, True):
        x, logq = _t_draws(mean, cov, IMPORTANCE_DRAWS, gen)
        logw = lp(x) - logq
        ok = np.isfinite(logw)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            lw, k = az.psislw(np.where(ok, logw, -np.inf))
        w = np.exp(np.asarray(lw) - np.max(lw))
        w /= w.sum()
        if not final:
            mean = w @ x
            dx = x - mean
            cov = (dx * w[:, None]).T @ dx * _PROPOSAL_INFLATION**2 + 1e-9 * np.eye(mean.size)
    ess = float(1.0 / np.sum(w**2))
    k = float(k)
    reasons = []
    if not k <= PARETO_K_MAX:
        reasons.append(f"Pareto k {k:.2f} > {PARETO_K_MAX}")
    if ess < VARIANCE_SAMPLER_CONFIG.min_ess:
        reasons.append(f"importance ESS {ess:.0f} < {VARIANCE_SAMPLER_CONFIG.min_ess:.0f}")
    diag = Diagnostics(ess, ess, math.nan, math.nan, IMPORTANCE_DRAWS, not reasons, tuple(reasons))
    # systematic resampling: n_keep draws with the weights
    u = (gen.random() + np.arange(n_keep)) / n_keep
    idx = np.minimum(np.searchsorted(np.cumsum(w), u), w.size - 1)
    return x[idx], diag, (mean, cov)


#: Finite-difference step of the per-subject scores [standardised log variance].
_SCORE_STEP = 1e-3


def _subject_loglik(x: NDArray[np.float64], d: _Design, r: NDArray[np.float64]):
    r"""Each subject's log likelihood given :math:`(\mu, b)`, shape ``(B, n)``.

    ``r`` are the residuals :math:`y - \mu - b_j` at the fixed effects' posterior
    mean; the subject's effect is integrated out by the Sherman-Morrison form.
    """
    x = np.atleast_2d(x)
    s2 = np.exp(x[:, 0])[:, None]
    tot = np.exp(x[:, -1])[:, None] + d.v[None, :]
    u = 1.0 / tot
    ur = u * r
    W, R = d.g_subject.sum(u), d.g_subject.sum(ur)
    Q, L = d.g_subject.sum(ur * r), d.g_subject.sum(np.log(tot))
    return -0.5 * (L + np.log1p(s2 * W) + Q - s2 / (1.0 + s2 * W) * R * R)


def _sandwich(x_hat: NDArray[np.float64], d: _Design) -> NDArray[np.float64] | None:
    r"""The widening map of the subjects' and the between-session log variances.

    Heavy-tailed subjects or sessions make the variance components vary from study
    to study more than a normal model says: the curvature :math:`H` of the log
    likelihood no longer equals the variance :math:`J` of its per-subject scores
    (the information identity holds only for the true model). The sandwich
    (Godambe) covariance :math:`H^{-1} J H^{-1}` is the sampling covariance either
    way (Mueller, Econometrica 81:1805, 2013, on the sandwich-adjusted posterior;
    Ribatet, Cooley and Davison, Stat. Sinica 22:813, 2012, on the linear
    adjustment of posterior draws). The posterior of the two log variances is
    widened -- never narrowed: the scores of a normal study scatter around
    :math:`H` -- to :math:`V = H^{-1} + [H^{-1} J H^{-1} - H^{-1}]_+` (the positive
    part of the difference) by the linear map :math:`C = L_V L_H^{-1}` (Cholesky
    factors) applied to the draws about their mean. Returns ``C`` (2 x 2), or
    ``None`` where the curvature is not positive definite (a variance at zero).
    """
    crossed = d.occasion is not None
    xh = np.asarray(x_hat, dtype=float)[None, :]
    _, A, h = _collapsed(xh, d)
    if crossed:
        if A is None or h is None:  # pragma: no cover - crossed designs return both
            return None
        beta = np.linalg.solve(A[0], h[0])
        b = beta[1:] * math.exp(0.5 * xh[0, 1])
        r = d.y - beta[0] - b[d.occasion]
    else:
        s2, b2 = math.exp(xh[0, 0]), math.exp(xh[0, -1])
        u = 1.0 / (b2 + d.v)
        W, Y = d.g_subject.sum(u[None, :])[0], d.g_subject.sum((u * d.y)[None, :])[0]
        sh = s2 / (1.0 + s2 * W)
        r = d.y - (np.sum(u * d.y) - np.sum(sh * W * Y)) / (np.sum(u) - np.sum(sh * W * W))
    dims = (0, xh.shape[1] - 1)
    eps = _SCORE_STEP
    pts = [xh[0].copy()]
    for i in dims:
        for sgn in (1.0, -1.0):
            p = xh[0].copy()
            p[i] += sgn * eps
            pts.append(p)
    for sa, sb in ((1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)):
        p = xh[0].copy()
        p[dims[0]] += sa * eps
        p[dims[1]] += sb * eps
        pts.append(p)
    ll = _subject_loglik(np.array(pts), d, r)  # (9, n)
    scores = np.stack([(ll[1] - ll[2]) / (2 * eps), (ll[3] - ll[4]) / (2 * eps)], axis=1)
    tot = ll.sum(axis=1)
    H = np.empty((2, 2))
    H[0, 0] = -(tot[1] - 2 * tot[0] + tot[2]) / eps**2
    H[1, 1] = -(tot[3] - 2 * tot[0] + tot[4]) / eps**2
    H[0, 1] = H[1, 0] = -(tot[5] - tot[6] - tot[7] + tot[8]) / (4 * eps**2)
    n = d.n
    sc = scores - scores.mean(axis=0)
    J = sc.T @ sc * n / max(n - 2, 1)  # small-sample factor of two estimated variances
    if not (np.all(np.isfinite(H)) and np.all(np.linalg.eigvalsh(H) > 1e-8 * np.trace(H))):
        return None
    VH = np.linalg.inv(H)
    diff = VH @ J @ VH - VH
    lam, vec = np.linalg.eigh(0.5 * (diff + diff.T))
    V = VH + (vec * np.maximum(lam, 0.0)) @ vec.T
    return np.linalg.cholesky(V) @ np.linalg.inv(np.linalg.cholesky(VH))


def variance_components(
    value: ArrayLike,
    subject: ArrayLike,
    occasion: ArrayLike | None = None,
    within_var: ArrayLike | None = None,
    *,
    method: str = "auto",
    robust: bool = True,
    config: SamplerConfig | None = None,
    rng: RNGLike = None,
    label: str = "variance components",
) -> VarianceComponents:
    """Posterior of the variance components of repeated sessions (module docstring).

    Parameters
    ----------
    value : array_like
        One observed value per session (the session mean), any unit.
    subject : array_like
        The subject of each session (any labels).
    occasion : array_like, optional
        The occasion of each session (day, multiscan number, rater): the crossed
        model with ICC(2,1) and ICC(3,1). ``None``: sessions nested in subjects.
    within_var : array_like, optional
        Each session's own known variance (squared standard error of its mean),
        unit squared; default 0.
    method : {"auto", "importance", "mcmc"}, default "auto"
        ``"importance"``: Pareto-smoothed importance sampling from a multivariate t
        around the Laplace approximation (fast; diagnosed by Pareto k and the
        importance ESS). ``"mcmc"``: emcee through
        :func:`~bayesmuscle.inference.sampling.sample` (independence moves from
        the same proposal). ``"auto"``: importance sampling, and emcee where its
        diagnostics fail.
    config : SamplerConfig, optional
        emcee settings (default :data:`VARIANCE_SAMPLER_CONFIG`).
    rng : numpy.random.Generator, int or None
    label : str
        Shown in convergence warnings.

    Returns
    -------
    VarianceComponents

    Raises
    ------
    InputError
        Non-finite values, negative variances, fewer than 2 subjects with repeated
        sessions, fewer than 2 occasions.
    """
    if method not in ("auto", "importance", "mcmc"):
        raise ValueError("method must be 'auto', 'importance' or 'mcmc'")
    d = _design(value, subject, occasion, within_var)
    occ = ("log_sigma2_occasion",) if d.occasion is not None else ()
    names = ("log_sigma2_subject", *occ, "log_sigma2_between")
    cfg = config or VARIANCE_SAMPLER_CONFIG
    gen_is, gen_mc, gen_b = as_generator(rng).spawn(3)
    flat, diag, approx = _importance(d, cfg.n_keep, gen_is)
    shape = (1, flat.shape[0])
    if method == "mcmc" or (method == "auto" and not diag.converged):
        mean, cov = approx

        def lp(x):
            return _log_posterior(x, d)

        cfg = dataclasses.replace(cfg, moves="independence")
        res = sample(
            lp,
            lambda g, n: _t_draws(mean, cov, n, g)[0],
            names=names,
            config=cfg,
            vectorize=True,
            rng=gen_mc,
            label=label,
            approximation=approx,
        )
        flat, diag, shape = (
            res.samples.reshape(-1, len(names)),
            res.diagnostics,
            res.samples.shape[:2],
        )
    elif not diag.converged:
        why = "; ".join(diag.reasons)
        warnings.warn(
            f"{label}: importance sampling unreliable ({why})", ConvergenceWarning, stacklevel=2
        )
    widen = _sandwich(flat.mean(axis=0), d) if robust else None
    if widen is not None:
        dims = [0, flat.shape[1] - 1]
        centre = flat[:, dims].mean(axis=0)
        flat = flat.copy()
        flat[:, dims] = centre + (flat[:, dims] - centre) @ widen.T
        inflation = float(math.sqrt(abs(np.linalg.det(widen))))
    else:
        inflation = 1.0
    scale2 = d.scale**2
    draws = {name: np.exp(flat[:, i]).reshape(shape) * scale2 for i, name in enumerate(names)}
    spread = None
    if d.occasion is not None:
        spread = _occasion_spread(flat, d, gen_b).reshape(shape) * scale2
    return VarianceComponents(
        draws["log_sigma2_subject"],
        spread,
        draws["log_sigma2_between"],
        float(np.mean(d.v)) * scale2,
        d.n,
        d.k if d.occasion is not None else 0,
        int(d.y.size),
        diag,
        inflation,
    )
