r"""The state-space model of a muscle quantity over sessions, and its exact Kalman inference.

Why a module of its own: the model (state, dynamics, measurement) and the exact
linear-Gaussian inference (Kalman filter, Rauch-Tung-Striebel smoother, marginal
likelihood) are tested against independent oracles (filterpy and brute-force
Gaussian conditioning); the fit of the model's parameters, the forecast and the
command line (:mod:`~bayesmuscle.fatigue.trend`) sit on top.

Model (``PHYSICS.md`` section 6: fatigue accumulates with load and recovers
exponentially; Banister-type impulse response over days)
    The session value ``y_k`` (e.g. ``ln Pi_T``, ``ln F``) at time ``t_k`` [days] is

    .. math:: y_k = b + x(t_k) + v_k, \qquad v_k \sim N(0, \sigma_k^2 + \sigma_d^2)

    with ``b`` the subject's baseline (constant; a diffuse Gaussian prior),
    ``x`` the fatigue deviation from it, ``sigma_k`` the session's posterior sd
    and ``sigma_d`` the day-to-day scatter of a muscle at rest (the SEM of
    reliability studies, ``PHYSICS.md`` section 8). Between sessions ``x`` recovers
    with time constant ``tau_d`` [days] and is driven by the training load
    :math:`L_j \ge 0` (arbitrary units) at times ``s_j``, with gain ``g`` per unit
    load, plus an Ornstein-Uhlenbeck disturbance of stationary sd ``q``:

    .. math::
        x(t_{k+1}) = a_k x(t_k) + g \sum_{t_k < s_j \le t_{k+1}} L_j e^{-(t_{k+1} - s_j)/\tau_d}
        + w_k, \quad a_k = e^{-\Delta_k/\tau_d}, \quad w_k \sim N(0, q^2 (1 - a_k^2)).

    The state is :math:`s = (b, x)`, linear-Gaussian, so the filter, the smoother and
    the likelihood below are exact. A load at a session's own time counts before
    that session's measurement only if strictly earlier (a session measures the
    muscle before the day's training).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "KalmanOutput",
    "TrendParameters",
    "kalman_filter",
    "log_likelihood",
    "rts_smoother",
    "simulate_history",
    "state_space",
]

_LN_2PI = math.log(2.0 * math.pi)


class TrendParameters(NamedTuple):
    """Parameters of the session model (module docstring)."""

    tau_days: float
    """Recovery time constant of the deviation [days], ``> 0``."""
    gain: float
    """Deviation per unit training load (units of ``y`` per load unit)."""
    q: float
    """Stationary sd of the disturbance of the deviation (units of ``y``), ``>= 0``."""
    sigma_day: float
    """Day-to-day scatter added to each session's sd (units of ``y``), ``>= 0``."""


class StateSpace(NamedTuple):
    """Time-varying matrices of the linear-Gaussian model, one per session."""

    F: NDArray[np.float64]  # (n, 2, 2): transition from session k-1 to k (F[0] unused)
    u: NDArray[np.float64]  # (n, 2): deterministic input (load response) into session k
    Q: NDArray[np.float64]  # (n, 2, 2): process noise into session k
    R: NDArray[np.float64]  # (n,): measurement variance of session k
    H: NDArray[np.float64]  # (2,): measurement row, y = H s + v
    m0: NDArray[np.float64]  # (2,): prior mean of the state at the first session
    P0: NDArray[np.float64]  # (2, 2): its covariance


def _load_index(
    t_days: NDArray, load_t: NDArray
) -> tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.bool_]]:
    """For each load: the session it arrives before, its lead time [days], and whether used.

    A load at ``s`` counts into session ``k`` if ``t_{k-1} <= s < t_k`` (any ``s < t_0``
    for the first session); loads at or after the last session are not used.
    """
    k = np.searchsorted(t_days, load_t, side="right")
    used = k < t_days.size
    kk = np.minimum(k, t_days.size - 1)
    return kk, t_days[kk] - load_t, used


def _load_drive(
    t_days: NDArray, load_t: NDArray, load: NDArray, tau_days: float
) -> NDArray[np.float64]:
    """Decayed load arriving between consecutive sessions, and before the first."""
    if load.size == 0:
        return np.zeros(t_days.size)
    k, lead, used = _load_index(t_days, load_t)
    w = np.where(used, load * np.exp(-lead / tau_days), 0.0)
    return np.bincount(k, weights=w, minlength=t_days.size).astype(float)


def state_space(
    t_days: NDArray[np.float64],
    sd: NDArray[np.float64],
    params: TrendParameters,
    *,
    load_t_days: NDArray[np.float64] | None = None,
    load: NDArray[np.float64] | None = None,
    baseline_prior: tuple[float, float] = (0.0, 1e3),
) -> StateSpace:
    """The model's matrices for sessions at ``t_days`` with posterior sds ``sd``.

    Parameters
    ----------
    t_days : numpy.ndarray
        Session times [days], increasing.
    sd : numpy.ndarray
        Sessions' posterior sds (units of ``y``).
    params : TrendParameters
    load_t_days, load : numpy.ndarray, optional
        Training loads and their times [days] (same clock as ``t_days``).
    baseline_prior : (float, float), default (0, 1000)
        Mean and sd of the baseline ``b`` (diffuse by default).

    Returns
    -------
    StateSpace
        The deviation starts at its stationary law ``N(0, q^2)`` plus the response
        to loads before the first session.
    """
    t = np.asarray(t_days, dtype=float)
    n = t.size
    lt = np.zeros(0) if load_t_days is None else np.asarray(load_t_days, dtype=float)
    lv = np.zeros(0) if load is None else np.asarray(load, dtype=float)
    tau = float(params.tau_days)
    drive = _load_drive(t, lt, lv, tau)
    F = np.zeros((n, 2, 2))
    Q = np.zeros((n, 2, 2))
    u = np.zeros((n, 2))
    F[:, 0, 0] = 1.0
    dt = np.diff(t, prepend=t[0])
    a = np.exp(-dt / tau)
    F[:, 1, 1] = a
    Q[:, 1, 1] = params.q**2 * (1.0 - a * a)
    u[:, 1] = params.gain * drive
    R = np.asarray(sd, dtype=float) ** 2 + params.sigma_day**2
    m0 = np.array([baseline_prior[0], params.gain * drive[0]])
    P0 = np.diag([baseline_prior[1] ** 2, params.q**2])
    return StateSpace(F, u, Q, R, np.array([1.0, 1.0]), m0, P0)


class KalmanOutput(NamedTuple):
    """Filtered (and predicted) moments of the state at each session, and the likelihood."""

    m_pred: NDArray[np.float64]  # (n, 2) E[s_k | y_<k]
    P_pred: NDArray[np.float64]  # (n, 2, 2)
    m_filt: NDArray[np.float64]  # (n, 2) E[s_k | y_<=k]
    P_filt: NDArray[np.float64]  # (n, 2, 2)
    log_likelihood: float
    r""":math:`\log p(y_1, ..., y_n)` (the first term with the diffuse baseline prior)."""


def kalman_filter(y: NDArray[np.float64], ss: StateSpace) -> KalmanOutput:
    r"""Exact Kalman filter of the model (module docstring).

    Predict :math:`m^- = F m + u`, :math:`P^- = F P F^T + Q`; update with
    :math:`S = H P^- H^T + R`, :math:`K = P^- H^T / S`.

    Parameters
    ----------
    y : numpy.ndarray
        Session values, shape (n,).
    ss : StateSpace

    Returns
    -------
    KalmanOutput
    """
    y = np.asarray(y, dtype=float)
    n = y.size
    H = ss.H
    mp = np.zeros((n, 2))
    Pp = np.zeros((n, 2, 2))
    mf = np.zeros((n, 2))
    Pf = np.zeros((n, 2, 2))
    ll = 0.0
    m, P = ss.m0, ss.P0
    for k in range(n):
        if k > 0:
            m = ss.F[k] @ m + ss.u[k]
            P = ss.F[k] @ P @ ss.F[k].T + ss.Q[k]
        mp[k], Pp[k] = m, P
        S = float(H @ P @ H) + ss.R[k]
        K = P @ H / S
        e = y[k] - float(H @ m)
        ll += -0.5 * (_LN_2PI + math.log(S) + e * e / S)
        m = m + K * e
        P = P - np.outer(K, H @ P)
        P = 0.5 * (P + P.T)
        mf[k], Pf[k] = m, P
    return KalmanOutput(mp, Pp, mf, Pf, ll)


def log_likelihood(
    y: NDArray[np.float64],
    t_days: NDArray[np.float64],
    sd: NDArray[np.float64],
    params: TrendParameters,
    *,
    load_t_days: NDArray[np.float64] | None = None,
    load: NDArray[np.float64] | None = None,
    baseline_prior: tuple[float, float] = (0.0, 1e3),
) -> float:
    r""":math:`\log p(y)` of the model, the filter of :func:`kalman_filter` in scalars.

    The same recursion written out for the two-state model (no matrices), about ten
    times faster; used by the parameter fit. Tested equal to :func:`kalman_filter`.
    """
    t = np.asarray(t_days, dtype=float)
    lt = np.zeros(0) if load_t_days is None else np.asarray(load_t_days, dtype=float)
    lv = np.zeros(0) if load is None else np.asarray(load, dtype=float)
    tau, g, q2 = float(params.tau_days), float(params.gain), float(params.q) ** 2
    d = (g * _load_drive(t, lt, lv, tau)).tolist()
    a_all = np.exp(-np.diff(t, prepend=t[0]) / tau).tolist()
    R = (np.asarray(sd, dtype=float) ** 2 + float(params.sigma_day) ** 2).tolist()
    yl = np.asarray(y, dtype=float).tolist()
    b, x = float(baseline_prior[0]), d[0]
    p00, p01, p11 = float(baseline_prior[1]) ** 2, 0.0, q2
    ll = 0.0
    log = math.log
    for k in range(len(yl)):
        if k > 0:
            a = a_all[k]
            x = a * x + d[k]
            p01 = a * p01
            p11 = a * a * p11 + q2 * (1.0 - a * a)
        S = p00 + 2.0 * p01 + p11 + R[k]
        k0 = (p00 + p01) / S
        k1 = (p01 + p11) / S
        e = yl[k] - b - x
        ll -= 0.5 * (_LN_2PI + log(S) + e * e / S)
        b += k0 * e
        x += k1 * e
        p00 -= S * k0 * k0
        p01 -= S * k0 * k1
        p11 -= S * k1 * k1
    return ll


def rts_smoother(
    kf: KalmanOutput, ss: StateSpace
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    r"""Rauch-Tung-Striebel smoother: :math:`E[s_k | y_{1..n}]` and its covariance.

    .. math:: C_k = P_k F_{k+1}^T (P^-_{k+1})^{-1}, \quad
              m^s_k = m_k + C_k (m^s_{k+1} - m^-_{k+1}), \quad
              P^s_k = P_k + C_k (P^s_{k+1} - P^-_{k+1}) C_k^T

    Returns
    -------
    m_smooth, P_smooth : numpy.ndarray
        Shapes (n, 2) and (n, 2, 2).
    """
    n = kf.m_filt.shape[0]
    ms = kf.m_filt.copy()
    Ps = kf.P_filt.copy()
    for k in range(n - 2, -1, -1):
        C = kf.P_filt[k] @ ss.F[k + 1].T @ np.linalg.pinv(kf.P_pred[k + 1])
        ms[k] = kf.m_filt[k] + C @ (ms[k + 1] - kf.m_pred[k + 1])
        Ps[k] = kf.P_filt[k] + C @ (Ps[k + 1] - kf.P_pred[k + 1]) @ C.T
        Ps[k] = 0.5 * (Ps[k] + Ps[k].T)
    return ms, Ps


def simulate_history(
    t_days: NDArray[np.float64],
    sd: NDArray[np.float64],
    params: TrendParameters,
    baseline: float,
    *,
    load_t_days: NDArray[np.float64] | None = None,
    load: NDArray[np.float64] | None = None,
    rng=None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Draw a history from the model: ``(y, truth)`` with truth ``b + x(t_k)``.

    The deviation starts from its stationary law; ``rng`` as in
    :func:`bayesmuscle._random.as_generator`.
    """
    from .._random import as_generator

    g = as_generator(rng)
    ss = state_space(t_days, sd, params, load_t_days=load_t_days, load=load)
    n = len(t_days)
    x = np.zeros(n)
    xk = ss.m0[1] + params.q * g.standard_normal()
    for k in range(n):
        if k > 0:
            xk = ss.F[k, 1, 1] * xk + ss.u[k, 1] + math.sqrt(ss.Q[k, 1, 1]) * g.standard_normal()
        x[k] = xk
    truth = baseline + x
    y = truth + np.sqrt(ss.R) * g.standard_normal(n)
    return y, truth
