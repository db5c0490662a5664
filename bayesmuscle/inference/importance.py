r"""Posterior draws from a Laplace approximation corrected by Pareto-smoothed importance sampling.

Where a posterior is nearly Gaussian, draws of its Laplace approximation :math:`q`
(mode :math:`\hat\theta`, covariance :math:`\Sigma`) reweighted by
:math:`w_s \propto p(\theta_s \mid y) / q(\theta_s)` are exact-posterior draws in the
limit, at the cost of one vectorised evaluation of the log posterior per draw.

Proposal
    A multivariate Student-t with :data:`PROPOSAL_DOF` degrees of freedom centred on
    the mode, scale :math:`(\text{PROPOSAL_INFLATION})^2\,\Sigma`: heavier tails than
    any near-Gaussian target, so the weights stay bounded in the tails. Where
    :math:`\hat k` is too high (a skewed or heavier-tailed coordinate), one adaptation:
    a new proposal from the smoothed weights' mean and covariance, inflated by
    :data:`ADAPT_INFLATION` and with :data:`ADAPT_DOF` degrees of freedom, replaces the
    first (:func:`adaptive_importance`).

Proposals outside the target's support (the prior box) are replaced by new ones: this
is importance sampling from the proposal truncated to the support, whose normalising
constant cancels in the self-normalised weights.

Pareto smoothing and its diagnostic (Vehtari, Simpson, Gelman, Yao and Gabry 2024,
*JMLR* 25(72))
    The largest weights are replaced by the expected order statistics of a generalised
    Pareto fit to the upper tail (``arviz.psislw``); the fitted shape :math:`\hat k`
    says whether the estimate is reliable. With ``S`` draws the threshold is
    :math:`\min(1 - 1/\log_{10} S,\ 0.7)` (0.7 for ``S >= 2000``); above it the
    importance-sampling estimate is not trusted and the caller falls back to MCMC.
    The effective sample size of the weights is :math:`(\sum w)^2 / \sum w^2`.

Resampling
    Unweighted draws (for ArviZ summaries, LOO and predictive checks) are taken by
    systematic resampling of the smoothed weights; with ``n`` resampled out of ``S``
    proposals, duplicates are rare where the weights are even, and the effective
    sample size reported is that of the weights, never more than ``n``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import gammaln

from .._random import RNGLike, as_generator
from .sampling import arviz

__all__ = [
    "PROPOSAL_DOF",
    "PROPOSAL_INFLATION",
    "ImportanceDraws",
    "adaptive_importance",
    "khat_threshold",
    "laplace_importance",
    "systematic_resample",
]

#: Degrees of freedom of the Student-t proposal.
PROPOSAL_DOF = 10.0
#: Scale of the proposal relative to the Laplace standard deviations.
PROPOSAL_INFLATION = 1.15
#: Rounds of replacing proposals that fall outside the target's support.
MAX_REFILLS = 3
#: Degrees of freedom and inflation of the adapted proposal.
ADAPT_DOF = 5.0
ADAPT_INFLATION = 1.3


class ImportanceDraws(NamedTuple):
    """Proposal draws and their Pareto-smoothed importance weights.

    Attributes
    ----------
    draws : numpy.ndarray
        Shape ``(S, d)``.
    log_weights : numpy.ndarray
        Normalised smoothed log weights, shape ``(S,)`` (``-inf`` where the target is 0).
    log_target : numpy.ndarray
        Log posterior density of each draw (up to a constant), shape ``(S,)``.
    khat : float
        Pareto shape of the weights' upper tail.
    ess : float
        Effective sample size of the weights.
    threshold : float
        :func:`khat_threshold` for ``S``.
    """

    draws: NDArray[np.float64]
    log_weights: NDArray[np.float64]
    log_target: NDArray[np.float64]
    khat: float
    ess: float
    threshold: float

    @property
    def reliable(self) -> bool:
        """``khat`` at or below the threshold (the estimate can be trusted)."""
        return bool(self.khat <= self.threshold)

    def moments(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Weighted mean ``(d,)`` and covariance ``(d, d)`` of the draws."""
        w = np.exp(self.log_weights)
        w = w / w.sum()
        mean = w @ self.draws
        dx = self.draws - mean
        return mean, (dx * w[:, None]).T @ dx


def khat_threshold(n_draws: int) -> float:
    r"""Largest reliable :math:`\hat k` for ``S`` draws: :math:`\min(1 - 1/\log_{10}S, 0.7)`."""
    return float(min(1.0 - 1.0 / math.log10(max(n_draws, 11)), 0.7))


def _student_t(
    mean: NDArray, chol: NDArray, n: int, gen: np.random.Generator, nu: float = PROPOSAL_DOF
) -> tuple[NDArray, NDArray]:
    """Draws of the multivariate t proposal and their log density."""
    d = mean.size
    z = gen.standard_normal((n, d))
    u = gen.chisquare(nu, n) / nu
    x = mean + (z @ chol.T) / np.sqrt(u)[:, None]
    sol = np.linalg.solve(chol, (x - mean).T).T
    q = np.sum(sol * sol, axis=1)
    log_det = float(np.sum(np.log(np.diag(chol))))
    log_q = (
        gammaln(0.5 * (nu + d))
        - gammaln(0.5 * nu)
        - 0.5 * d * math.log(nu * math.pi)
        - log_det
        - 0.5 * (nu + d) * np.log1p(q / nu)
    )
    return x, log_q


def laplace_importance(
    log_prob: Callable[[NDArray], NDArray],
    mode: ArrayLike,
    cov: ArrayLike,
    n_draws: int = 2000,
    rng: RNGLike = None,
    *,
    dof: float = PROPOSAL_DOF,
    inflation: float = PROPOSAL_INFLATION,
) -> ImportanceDraws:
    """Importance draws of a posterior from its Laplace approximation (module docstring).

    Parameters
    ----------
    log_prob : callable
        Vectorised log posterior density ``log_prob(theta[S, d]) -> array[S]`` (up to a
        constant; ``-inf`` outside the support).
    mode, cov : array_like
        The Laplace approximation: mode ``(d,)`` and covariance ``(d, d)``.
    n_draws : int, default 2000
        Proposal draws ``S``.
    rng : numpy.random.Generator, int or None
    dof, inflation : float
        Degrees of freedom and scale of the Student-t proposal.

    Returns
    -------
    ImportanceDraws
    """
    gen = as_generator(rng)
    mean = np.asarray(mode, dtype=float).ravel()
    c = np.asarray(cov, dtype=float) * inflation**2
    chol = np.linalg.cholesky(0.5 * (c + c.T))
    n_draws = int(n_draws)
    x, log_q = _student_t(mean, chol, n_draws, gen, dof)
    log_p = np.asarray(log_prob(x), dtype=float)
    # proposals outside the support are replaced by new ones: importance sampling from
    # the proposal truncated to the support, whose normalising constant cancels in the
    # self-normalised weights
    for _ in range(MAX_REFILLS):
        ok = np.isfinite(log_p)
        n_ok = int(ok.sum())
        if n_ok >= n_draws or n_ok == 0:
            break
        extra = int(min(4 * n_draws, math.ceil(1.2 * (n_draws - n_ok) * x.shape[0] / n_ok)))
        x2, lq2 = _student_t(mean, chol, extra, gen, dof)
        lp2 = np.asarray(log_prob(x2), dtype=float)
        keep = np.isfinite(lp2)
        x = np.concatenate([x[ok], x2[keep]])[:n_draws]
        log_q = np.concatenate([log_q[ok], lq2[keep]])[:n_draws]
        log_p = np.concatenate([log_p[ok], lp2[keep]])[:n_draws]
    raw = np.where(np.isfinite(log_p), log_p - log_q, -np.inf)
    finite = np.isfinite(raw)
    if finite.sum() < 10:
        return ImportanceDraws(x, raw, log_p, math.inf, 0.0, khat_threshold(x.shape[0]))
    az = arviz()
    lw = np.full(raw.shape, -np.inf)
    smoothed, khat = az.psislw(raw[finite] - raw[finite].max())
    lw[finite] = smoothed
    w = np.exp(lw)
    ess = float(w.sum() ** 2 / np.sum(w * w))
    return ImportanceDraws(x, lw, log_p, float(khat), ess, khat_threshold(x.shape[0]))


def adaptive_importance(
    log_prob: Callable[[NDArray], NDArray],
    mode: ArrayLike,
    cov: ArrayLike,
    n_draws: int = 2000,
    rng: RNGLike = None,
) -> ImportanceDraws:
    """:func:`laplace_importance`, adapted once where k-hat is too high (module docstring)."""
    gen = as_generator(rng)
    first = laplace_importance(log_prob, mode, cov, n_draws, gen)
    if first.reliable or not np.isfinite(first.khat) or first.ess < 10:
        return first
    mean, c = first.moments()
    try:
        second = laplace_importance(
            log_prob, mean, c, n_draws, gen, dof=ADAPT_DOF, inflation=ADAPT_INFLATION
        )
    except np.linalg.LinAlgError:
        return first
    return second if second.khat < first.khat else first


def systematic_resample(log_weights: ArrayLike, n: int, rng: RNGLike = None) -> NDArray[np.intp]:
    """Indices of ``n`` draws by systematic resampling of normalised log weights, shuffled."""
    gen = as_generator(rng)
    w = np.exp(np.asarray(log_weights, dtype=float))
    cdf = np.cumsum(w / w.sum())
    cdf[-1] = 1.0
    u = (gen.random() + np.arange(n)) / n
    idx = np.searchsorted(cdf, u, side="right")
    return gen.permutation(np.minimum(idx, w.size - 1))
