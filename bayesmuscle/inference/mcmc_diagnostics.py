r"""Convergence diagnostics of many parameters at once: ArviZ's and emcee's formulas, vectorised.

:func:`~bayesmuscle.inference.sampling.sample` checks every run (and every extension of
it) with the rank-normalised split R-hat, the bulk and tail effective sample sizes of
Vehtari et al. (2021) and emcee's integrated autocorrelation time. ArviZ and emcee
compute these one parameter (and, for emcee, one walker) at a time, with Python
overhead that dominates for the short chains of bayesmuscle's samplers. The functions
here compute the same quantities for all parameters in one pass of array operations:

* :func:`ess_bulk`, :func:`ess_tail` -- ``arviz.ess(x, method="bulk" | "tail")``: split
  chains, rank-normalised (Blom's offset 3/8, average ranks for ties) for the bulk;
  indicators of the 5 % and 95 % quantiles (type-7) for the tail; autocovariances by
  FFT; Geyer's initial positive and monotone sequences.
* :func:`rhat_rank` -- ``arviz.rhat(x)`` (rank method): the larger of the split R-hat
  of the rank-normalised draws and of their folded version :math:`|x - \mathrm{median}|`.
* :func:`integrated_time` -- ``emcee.autocorr.integrated_time(x, c=5, tol=0)``: the
  walker-averaged normalised autocorrelation function, summed up to Sokal's window
  :math:`M \ge c\,\hat\tau(M)`.

Every function takes draws of shape ``(n_chains, n_draws, n_params)`` (the integrated
time ``(n_steps, n_walkers, n_params)`` as emcee) and returns one value per parameter.
The test suite checks them against ArviZ and emcee themselves.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.fft import next_fast_len
from scipy.special import ndtri

__all__ = ["ess_bulk", "ess_tail", "integrated_time", "rhat_rank"]

#: ArviZ treats draws whose range is below this as constant (ESS = number of draws).
_CONSTANT_RANGE = float(np.finfo(float).resolution)


def _average_ranks(x: NDArray) -> NDArray:
    """Ranks 1..n of each row of ``x`` (shape ``(rows, n)``), ties given their average."""
    rows, n = x.shape
    order = np.argsort(x, axis=1)
    xs = np.take_along_axis(x, order, axis=1)
    new = np.ones((rows, n), dtype=bool)
    new[:, 1:] = xs[:, 1:] != xs[:, :-1]  # a new group of equal values starts
    gid = np.cumsum(new.ravel()) - 1  # groups never span two rows (each row starts one)
    counts = np.bincount(gid)
    first = np.cumsum(counts) - counts  # flat position of each group's first value
    avg = (first % n) + 1 + 0.5 * (counts - 1)
    ranks = np.empty((rows, n))
    np.put_along_axis(ranks, order, avg[gid].reshape(rows, n), axis=1)
    return ranks


def _z_scale(x: NDArray) -> NDArray:
    """Rank-normalised draws (ArviZ ``_z_scale``) of each parameter of ``(C, N, d)``."""
    c, n, d = x.shape
    ranks = _average_ranks(x.reshape(c * n, d).T)
    z = ndtri((ranks - 0.375) / (c * n + 0.25))
    return z.T.reshape(c, n, d)


def _split(x: NDArray) -> NDArray:
    """First and last halves of every chain as chains (an odd chain's middle draw dropped)."""
    half = x.shape[1] // 2
    return np.concatenate([x[:, :half], x[:, x.shape[1] - half :]], axis=0)


def _ess(x: NDArray) -> NDArray:
    """ArviZ's ``_ess`` of each parameter of ``(C, N, d)``."""
    x = np.asarray(x, dtype=float)
    c, n, d = x.shape
    out = np.full(d, math.nan)
    m = next_fast_len(2 * n)
    centred = x - x.mean(axis=1, keepdims=True)
    spec = np.fft.rfft(centred, n=m, axis=1)
    acov = np.fft.irfft(spec * np.conjugate(spec), n=m, axis=1)[:, :n] / n  # (C, N, d)
    acov_mean = acov.mean(axis=0)  # (N, d)
    chain_mean = x.mean(axis=1)  # (C, d)
    mean_var = acov_mean[0] * n / (n - 1.0)
    var_plus = mean_var * (n - 1.0) / n
    if c > 1:
        var_plus = var_plus + np.var(chain_mean, axis=0, ddof=1)
    span = x.max(axis=(0, 1)) - x.min(axis=(0, 1))
    for j in range(d):
        if np.isnan(x[..., j]).any():
            continue
        if span[j] < _CONSTANT_RANGE:
            out[j] = c * n
            continue
        out[j] = _geyer(acov_mean[:, j].tolist(), float(mean_var[j]), float(var_plus[j]), c * n)
    return out


def _geyer(acov: list[float], mean_var: float, var_plus: float, size: int) -> float:
    """ESS from chain-averaged autocovariances (Geyer's sequences, ArviZ's ``_ess`` steps)."""
    n = len(acov)
    rho = [0.0] * n
    rho_even = 1.0
    rho[0] = rho_even
    rho_odd = 1.0 - (mean_var - acov[1]) / var_plus
    rho[1] = rho_odd
    t = 1
    while t < (n - 3) and (rho_even + rho_odd) > 0.0:
        rho_even = 1.0 - (mean_var - acov[t + 1]) / var_plus
        rho_odd = 1.0 - (mean_var - acov[t + 2]) / var_plus
        if (rho_even + rho_odd) >= 0:
            rho[t + 1] = rho_even
            rho[t + 2] = rho_odd
        t += 2
    max_t = t - 2
    if rho_even > 0:
        rho[max_t + 1] = rho_even
    t = 1
    while t <= max_t - 2:
        if (rho[t + 1] + rho[t + 2]) > (rho[t - 1] + rho[t]):
            rho[t + 1] = (rho[t - 1] + rho[t]) / 2.0
            rho[t + 2] = rho[t + 1]
        t += 2
    # ArviZ's sums: rho[: max_t + 1] (a negative stop counts from the end) and one more
    tau = -1.0 + 2.0 * float(np.sum(rho[: max_t + 1])) + float(np.sum(rho[max_t + 1 : max_t + 2]))
    tau = max(tau, 1.0 / math.log10(size))
    if any(math.isnan(r) for r in rho):
        return math.nan
    return size / tau


def ess_bulk(x: NDArray) -> NDArray:
    """Bulk effective sample size of each parameter (``arviz.ess(method="bulk")``).

    Parameters
    ----------
    x : numpy.ndarray
        Draws, shape ``(n_chains, n_draws, n_params)``.

    Returns
    -------
    numpy.ndarray
        Shape ``(n_params,)``.
    """
    x = np.asarray(x, dtype=float)
    if x.shape[1] < 4:
        return np.full(x.shape[-1], math.nan)
    return _ess(_z_scale(_split(x)))


def ess_tail(x: NDArray, prob: tuple[float, float] = (0.05, 0.95)) -> NDArray:
    r"""Tail effective sample size of each parameter (``arviz.ess(method="tail")``).

    The smaller of the ESS of the indicators :math:`x \le q_{0.05}` and
    :math:`x \le q_{0.95}` (quantiles of type 7 over all draws).

    Parameters
    ----------
    x : numpy.ndarray
        Draws, shape ``(n_chains, n_draws, n_params)``.
    prob : (float, float)
        The two tail probabilities.
    """
    x = np.asarray(x, dtype=float)
    c, n, d = x.shape
    if n < 4:
        return np.full(d, math.nan)
    q = np.quantile(x.reshape(c * n, d), prob, axis=0)  # (2, d)
    low = _ess(_split((x <= q[0]).astype(float)))
    high = _ess(_split((x <= q[1]).astype(float)))
    return np.minimum(low, high)


def _rhat(x: NDArray) -> NDArray:
    n = x.shape[1]
    between = n * np.var(x.mean(axis=1), axis=0, ddof=1)
    within = np.mean(np.var(x, axis=1, ddof=1), axis=0)
    return np.sqrt((between / within + n - 1) / n)


def rhat_rank(x: NDArray) -> NDArray:
    """Rank-normalised split R-hat of each parameter (``arviz.rhat(method="rank")``).

    Parameters
    ----------
    x : numpy.ndarray
        Draws, shape ``(n_chains, n_draws, n_params)``, at least 2 chains of 4 draws
        (else ``nan``).
    """
    x = np.asarray(x, dtype=float)
    if x.shape[0] < 2 or x.shape[1] < 4:
        return np.full(x.shape[-1], math.nan)
    s = _split(x)
    with np.errstate(invalid="ignore", divide="ignore"):
        bulk = _rhat(_z_scale(s))
        folded = np.abs(s - np.median(s.reshape(-1, s.shape[-1]), axis=0))
        tail = _rhat(_z_scale(folded))
    out = np.maximum(bulk, tail)
    out[np.isnan(x).any(axis=(0, 1))] = math.nan
    return out


def _next_pow_two(n: int) -> int:
    return 1 << max(0, (n - 1).bit_length())


def integrated_time(x: NDArray, c: float = 5.0) -> NDArray:
    r"""Integrated autocorrelation time of each parameter [steps] (emcee's estimator).

    ``emcee.autocorr.integrated_time(x, c=c, tol=0)``: the normalised autocorrelation
    function of each walker (FFT), averaged over walkers, :math:`\hat\tau(M) = 1 + 2
    \sum_{t=1}^{M} \hat\rho(t)` at the smallest window :math:`M \ge c\,\hat\tau(M)`.
    A constant walker makes the estimate ``nan``.

    Parameters
    ----------
    x : numpy.ndarray
        One ensemble's chain, shape ``(n_steps, n_walkers, n_params)``.
    c : float, default 5
        Window factor.
    """
    x = np.asarray(x, dtype=float)
    s = x.shape[0]
    n = 2 * _next_pow_two(s)
    spec = np.fft.rfft(x - x.mean(axis=0), n=n, axis=0)
    acf = np.fft.irfft(spec * np.conjugate(spec), n=n, axis=0)[:s]
    with np.errstate(invalid="ignore", divide="ignore"):
        acf = acf / acf[0]
    f = acf.mean(axis=1)  # (S, d)
    taus = 2.0 * np.cumsum(f, axis=0) - 1.0
    inside = np.arange(s)[:, None] < c * taus
    window = np.where(inside.any(axis=0), np.argmin(inside, axis=0), s - 1)
    return taus[window, np.arange(taus.shape[1])]
