r"""Weighted least squares of the closed-form fatigue curves: the frequentist reference.

Why a module of its own: the posterior (:mod:`~bayesmuscle.fatigue.posterior`) is
judged against a plain weighted least-squares fit of the same curves on the same
series, the protocol designer (:mod:`~bayesmuscle.fatigue.design`) needs the same
residual Jacobian (the Fisher information of a series), and the posterior's
identifiability check needs the curvature of the likelihood alone. None of this needs
the sampler.

The fit minimises

.. math:: S(\phi) = \sum_i \left(\frac{\Pi^{obs}_{T,i} - \Pi_{T,max} c(t_i)}{\sigma_i}\right)^2
          + \sum_j \left(\frac{\ln ET^{obs}_j - \ln b_0 - b_1 \ln u_j}{s}\right)^2

(the posterior's log-likelihood times -2, :mod:`~bayesmuscle.fatigue.posterior`)
over the unconstrained coordinates

.. math:: \phi = (\ln\Pi_{T,max},\ \operatorname{logit} c_\infty,\ \ln\tau_F,\
          \ln\tau_R,\ \ln b_0,\ \ln(-b_1))

(the prior's normal coordinates, :meth:`FatiguePrior.location`), with
:func:`scipy.optimize.least_squares` (trust-region reflective) from the best of a
small grid of starts. The covariance is the Gauss-Newton
:math:`(J^T J)^{-1}` of the whitened residuals at the optimum (the stated ``sigma_i``
and ``s`` taken as exact, ``absolute_sigma``); Wald intervals are formed in
:math:`\phi` and mapped back, so they respect ``0 < c_inf < 1`` and ``b1 < 0``.
Parameters the data do not inform (no endurance trials: ``b0_s``, ``b1``) are held at
the given reference values and get no interval.
"""

from __future__ import annotations

import math
import warnings
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from .capacity import FatigueCurves, simulate_capacity
from .series import EnduranceTrials, ProbeSeries

__all__ = ["PHI_NAMES", "WLSFit", "curves_from_phi", "fit_wls", "residual_jacobian"]

#: Names of the unconstrained coordinates ``phi`` (module docstring).
PHI_NAMES = ("ln_Pi_T_max", "logit_c_inf", "ln_tau_F_s", "ln_tau_R_s", "ln_b0_s", "ln_neg_b1")
_PARAMS = ("Pi_T_max", "c_inf", "tau_F_s", "tau_R_s", "b0_s", "b1")
#: Box on ``phi`` keeping the curves finite: |logit| <= 12, time constants 0.1 s-30 days.
_LOWER = np.array([-12.0, -12.0, math.log(0.1), math.log(0.1), -12.0, -6.0])
_UPPER = np.array([12.0, 12.0, math.log(2.6e6), math.log(2.6e6), 12.0, 4.0])
_Z95 = 1.959963984540054


def curves_from_phi(phi: NDArray[np.float64]) -> tuple[float, FatigueCurves]:
    """``(Pi_T_max, FatigueCurves)`` of one vector of unconstrained coordinates."""
    p = np.asarray(phi, dtype=float)
    c_inf = 1.0 / (1.0 + math.exp(-p[1]))
    c_inf = min(max(c_inf, 1e-12), 1.0 - 1e-12)
    return math.exp(p[0]), FatigueCurves(
        c_inf, math.exp(p[2]), math.exp(p[3]), math.exp(p[4]), -math.exp(p[5])
    )


def _natural(phi: NDArray[np.float64]) -> NDArray[np.float64]:
    p = np.asarray(phi, dtype=float)
    return np.array(
        [
            np.exp(p[..., 0]),
            1.0 / (1.0 + np.exp(-p[..., 1])),
            np.exp(p[..., 2]),
            np.exp(p[..., 3]),
            np.exp(p[..., 4]),
            -np.exp(p[..., 5]),
        ]
    )


def _residuals(
    phi: NDArray, series: ProbeSeries, endurance: EnduranceTrials | None, et_sd: float
) -> NDArray:
    pi_max, cv = curves_from_phi(phi)
    c = simulate_capacity(series.time_s, series.activation, cv)
    r = (series.Pi_T_mean - pi_max * c) / series.Pi_T_sd
    if endurance is None:
        return r
    pred = phi[4] - math.exp(phi[5]) * np.log(endurance.relative_load)
    return np.concatenate([r, (np.log(endurance.endurance_s) - pred) / et_sd])


def residual_jacobian(
    phi: NDArray[np.float64],
    time_s: NDArray[np.float64],
    activation: NDArray[np.float64],
    Pi_T_sd: NDArray[np.float64],
    *,
    loads: NDArray[np.float64] | None = None,
    et_sd: float = 0.08,
    rel_step: float = 1e-6,
) -> NDArray[np.float64]:
    r"""Jacobian of the whitened model predictions with respect to ``phi``, central differences.

    Row ``i`` is :math:`\partial(\Pi_{T,max} c(t_i)/\sigma_i)/\partial\phi`; with
    ``loads`` the endurance rows :math:`\partial((\ln b_0 + b_1 \ln u_j)/s)/\partial\phi`
    follow. :math:`J^T J` is the Fisher information of the series about ``phi``.

    Parameters
    ----------
    phi : numpy.ndarray
        Point (module docstring's coordinates), shape (6,).
    time_s, activation, Pi_T_sd : numpy.ndarray
        The protocol (SERIES.csv columns) and the probes' sds.
    loads : numpy.ndarray, optional
        Relative loads of endurance trials.
    et_sd : float, default 0.08
        Log-scale scatter of endurance times.
    rel_step : float, default 1e-6
        Finite-difference step (absolute, in ``phi``, times ``max(1, |phi_k|)``).

    Returns
    -------
    numpy.ndarray
        Shape ``(n_probes + n_trials, 6)``.
    """
    phi = np.asarray(phi, dtype=float)
    t, u, sd = (np.asarray(a, dtype=float) for a in (time_s, activation, Pi_T_sd))

    def pred(p: NDArray) -> NDArray:
        pi_max, cv = curves_from_phi(p)
        out = pi_max * simulate_capacity(t, u, cv) / sd
        if loads is None:
            return out
        return np.concatenate([out, (p[4] - math.exp(p[5]) * np.log(loads)) / et_sd])

    cols = []
    for k in range(phi.size):
        h = rel_step * max(1.0, abs(phi[k]))
        up, dn = phi.copy(), phi.copy()
        up[k] += h
        dn[k] -= h
        cols.append((pred(up) - pred(dn)) / (2.0 * h))
    return np.column_stack(cols)


class WLSFit(NamedTuple):
    """Result of :func:`fit_wls` (natural units unless named ``phi``)."""

    estimate: dict[str, float]
    """The six parameters at the least-squares optimum."""
    ci95: dict[str, tuple[float, float]]
    """Wald 95 % intervals (in ``phi``, mapped back); ``(nan, nan)`` if not estimated."""
    phi: NDArray[np.float64]
    """Optimum in the unconstrained coordinates."""
    cov_phi: NDArray[np.float64]
    """Gauss-Newton covariance of ``phi`` (6 x 6; NaN rows for fixed parameters)."""
    chi2: float
    """Minimum of the weighted sum of squares."""
    success: bool
    """Whether the optimiser reported convergence."""


def fit_wls(
    series: ProbeSeries,
    endurance: EnduranceTrials | None = None,
    *,
    reference: ArrayLike | None = None,
    et_sd: float = 0.08,
) -> WLSFit:
    """Weighted least-squares fit of the closed-form curves (module docstring).

    Parameters
    ----------
    series : ProbeSeries
    endurance : EnduranceTrials, optional
        Without, ``b0_s`` and ``b1`` are held at ``reference``'s values.
    reference : sequence of float, optional
        ``phi`` of the centre of the start grid (and the fixed endurance
        parameters); default the prior's location
        (:meth:`~bayesmuscle.fatigue.prior.FatiguePrior.location`).
    et_sd : float, default 0.08
        Log-scale scatter of the endurance times.

    Returns
    -------
    WLSFit
    """
    # far from the optimum the curves' exponentials overflow harmlessly (to inf or
    # 0) while the optimiser explores; the result is checked, not the path
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return _fit_wls(series, endurance, reference, et_sd)


def _fit_wls(
    series: ProbeSeries,
    endurance: EnduranceTrials | None,
    reference: ArrayLike | None,
    et_sd: float,
) -> WLSFit:
    from .prior import FatiguePrior  # the reference point only

    ref = np.asarray(FatiguePrior().location() if reference is None else reference, dtype=float)
    free = np.ones(6, dtype=bool)
    if endurance is None:
        free[4:] = False
    pos = series.Pi_T_mean[series.Pi_T_mean > 0]
    ref = ref.copy()
    ref[0] = math.log(float(series.Pi_T_mean[0]) if series.Pi_T_mean[0] > 0 else float(pos.max()))

    def resid(x: NDArray) -> NDArray:
        p = ref.copy()
        p[free] = x
        return _residuals(p, series, endurance, et_sd)

    lo, hi = _LOWER[free], _UPPER[free]
    best = None
    for dc in (-1.5, 0.0, 1.5):
        for df in (-1.0, 0.0, 1.0):
            for dr in (-1.0, 0.0, 1.0):
                x0 = ref.copy()
                x0[1:4] += (dc, df, dr)
                x0 = np.clip(x0[free], lo + 1e-6, hi - 1e-6)
                s = float(np.sum(resid(x0) ** 2))
                if best is None or s < best[0]:
                    best = (s, x0)
    assert best is not None
    sol = least_squares(resid, best[1], bounds=(lo, hi), method="trf", x_scale=1.0)
    phi = ref.copy()
    phi[free] = sol.x
    J = sol.jac
    cov_free = np.linalg.pinv(J.T @ J)
    cov = np.full((6, 6), np.nan)
    cov[np.ix_(free, free)] = cov_free
    est = _natural(phi)
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    lo_n = _natural(phi - _Z95 * np.nan_to_num(sd, nan=0.0))
    hi_n = _natural(phi + _Z95 * np.nan_to_num(sd, nan=0.0))
    ci = {}
    for k, name in enumerate(_PARAMS):
        if not free[k]:
            ci[name] = (math.nan, math.nan)
        else:
            a, b = float(lo_n[k]), float(hi_n[k])
            ci[name] = (min(a, b), max(a, b))
    return WLSFit(
        {n: float(v) for n, v in zip(_PARAMS, est, strict=True)},
        ci,
        phi,
        cov,
        float(2.0 * sol.cost),
        bool(sol.success),
    )
