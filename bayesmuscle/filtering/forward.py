r"""The forward pass of the unscented Kalman filter, in scalar arithmetic.

Why a module of its own: this is the filter's inner loop, about 95 % of its time.
It is filterpy's algorithm (``UnscentedKalmanFilter`` with
``MerweScaledSigmaPoints``: sigma points of the posterior are propagated, the prior
is their unscented transform plus ``Q``, and the update redraws sigma points from
the prior), written out in scalar arithmetic that uses the structure of the sigma
points: about 20 ms of CPU per 1232 samples instead of 0.3-1 s for filterpy's
per-sigma-point Python calls. :func:`~bayesmuscle.filtering.reference.reference_filterpy`
runs the plain filterpy objects; the test suite checks that both agree to 1e-9.

One sample is :func:`_predict` (skipped at the first sample) then :func:`_update`;
:func:`_forward_fast` runs them over a recording and :func:`_pack_fast` stores
the rows as the arrays of a :class:`_Forward`.

Structure used (state ordered ``(q, q', n, l, c)``, ``L`` the lower Cholesky
factor of ``P`` times :math:`g = \sqrt{d + \lambda}`): the points
:math:`x \pm L_{:,j}` share ``q`` for ``j >= 1``, ``q'`` for ``j >= 2``, ``n`` for
``j >= 3`` and ``l`` for ``j = 4``; ``n, l, c`` pass through the transition, so
their moments are those of ``P`` (plus ``Q``); the cross-covariances of a pair
reduce to :math:`L_{:,j} (f^+_j - f^-_j)^T`. The per-sample work is a few hundred
float operations instead of some sixty NumPy calls on 11 x 5 arrays.

Covariances travel as the 15 lower-triangle entries in row-major order (``P00,
P10, P11, P20, ...``); only the lower triangle is read by the Cholesky
factorisation :func:`_cholesky5`. A factorisation that fails falls back to
eigenvalue clipping in correlation scale (:func:`_clipped_cholesky`, counted in
``repairs``); a pass that breaks down (overflow, a non-positive innovation
variance) stops, and the samples after it are NaN.
"""

from __future__ import annotations

import math
from math import exp, isfinite, sqrt
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .model import _step_qp
from .types import _DIM, _IL, _IN, UKFConfig

__all__: list[str] = []

#: A state as 5 floats and a covariance as its 15 lower-triangle floats.
_State = tuple[float, float, float, float, float]
_Lower = tuple[float, ...]

_LI, _LJ = np.tril_indices(_DIM)  # the lower triangle in row-major order


class _Forward(NamedTuple):
    """Arrays of one forward pass (NaN after a numerical breakdown)."""

    x_post: NDArray  # (N, 5) posterior means
    P_post: NDArray  # (N, 5, 5)
    x_prior: NDArray  # (N, 5) prior at k; x_prior[0] = x0
    P_prior: NDArray
    cross: NDArray  # (N - 1, 5, 5): cross[k] = Cov(x_k, x_{k+1} | z_0..z_k)
    innovation: NDArray  # (N, 1)
    innovation_var: NDArray  # (N, 1)
    predicted: NDArray  # (N, 1) predicted measurement
    repairs: int


class _Constants(NamedTuple):
    """Numbers fixed for one pass: sigma-point weights and spread, step, noise."""

    wm0: float  # mean weight of the centre point
    wm1: float  # mean weight of the other ten
    wc0: float  # covariance weight of the centre point
    wc1: float  # covariance weight of the other ten
    g: float  # sigma-point spread sqrt(d + lambda)
    log_h: float  # ln of the sampling interval [ln s]
    qn: float  # process variance of n per step
    ql: float  # process variance of ln T_* per step
    R: float  # measurement variance [m^2/s^4]


def _lower(P: NDArray) -> list[float]:
    """The 15 lower-triangle entries of ``P`` in row-major order, as floats."""
    return [float(v) for v in P[_LI, _LJ]]


def _full(lower: NDArray) -> NDArray:
    """Symmetric matrices ``(..., 5, 5)`` from lower-triangle rows ``(..., 15)``."""
    out = np.empty((*lower.shape[:-1], _DIM, _DIM))
    out[..., _LI, _LJ] = lower
    out[..., _LJ, _LI] = lower
    return out


def _clipped_cholesky(a: NDArray) -> NDArray:
    """Lower Cholesky factor of ``a`` after eigenvalue clipping in correlation scale.

    ``a`` is symmetrised and scaled to unit diagonal; eigenvalues below ``1e-12``
    times the largest are raised to it, which gives a positive-definite matrix
    closest (in Frobenius norm, in that scale) to ``a``. Non-finite input gives NaN.
    """
    if not np.all(np.isfinite(a)):
        return np.full_like(a, np.nan)
    a = 0.5 * (a + a.T)
    d = np.sqrt(np.maximum(np.abs(np.diag(a)), 1e-300))
    c = a / np.outer(d, d)
    w, v = np.linalg.eigh(c)
    w = np.maximum(w, 1e-12 * max(float(w[-1]), 1e-300))
    c = (v * w) @ v.T
    c = 0.5 * (c + c.T)
    try:
        lc = np.linalg.cholesky(c)
    except np.linalg.LinAlgError:  # pragma: no cover - clipped matrix is PD
        lc = v * np.sqrt(w)
    return d[:, None] * lc


def _cholesky5(P: _Lower, g: float) -> _Lower | None:
    """``g`` times the lower Cholesky factor of a 5 x 5 ``P``, or None if not PD.

    ``P`` and the factor are the 15 lower-triangle entries in row-major order.
    """
    P00, P10, P11, P20, P21, P22, P30, P31, P32, P33, P40, P41, P42, P43, P44 = P
    if not P00 > 0.0:
        return None
    a00 = sqrt(P00)
    i0 = 1.0 / a00
    a10, a20, a30, a40 = P10 * i0, P20 * i0, P30 * i0, P40 * i0
    d = P11 - a10 * a10
    if not d > 0.0:
        return None
    a11 = sqrt(d)
    i1 = 1.0 / a11
    a21 = (P21 - a20 * a10) * i1
    a31 = (P31 - a30 * a10) * i1
    a41 = (P41 - a40 * a10) * i1
    d = P22 - a20 * a20 - a21 * a21
    if not d > 0.0:
        return None
    a22 = sqrt(d)
    i2 = 1.0 / a22
    a32 = (P32 - a30 * a20 - a31 * a21) * i2
    a42 = (P42 - a40 * a20 - a41 * a21) * i2
    d = P33 - a30 * a30 - a31 * a31 - a32 * a32
    if not d > 0.0:
        return None
    a33 = sqrt(d)
    a43 = (P43 - a40 * a30 - a41 * a31 - a42 * a32) / a33
    d = P44 - a40 * a40 - a41 * a41 - a42 * a42 - a43 * a43
    if not d > 0.0:
        return None
    return (
        g * a00,
        g * a10,
        g * a11,
        g * a20,
        g * a21,
        g * a22,
        g * a30,
        g * a31,
        g * a32,
        g * a33,
        g * a40,
        g * a41,
        g * a42,
        g * a43,
        g * sqrt(d),
    )


def _repaired_cholesky5(P: _Lower, g: float, repairs: list[int]) -> _Lower:
    """:func:`_cholesky5` of the nearest positive-definite matrix (counted in ``repairs``)."""
    repairs[0] += 1
    c = _clipped_cholesky(_full(np.asarray(P, dtype=float)))
    return tuple(float(v) for v in (g * c)[_LI, _LJ])


def _predict(
    x: _State, P: _Lower, c: _Constants, repairs: list[int]
) -> tuple[_State, _Lower, _Lower]:
    r"""Prior of the next sample: its mean, covariance and cross-covariance.

    The sigma points :math:`x \pm L_{:,j}` of the posterior go through the exact
    oscillator step (the points :math:`\pm L_{:,4}` equal the centre in
    ``(q, q', n, l)``, so ``L44`` is not needed). Returns the prior mean, the prior
    covariance (15 lower entries, ``Q`` added) and the cross-covariance of ``x_k``
    with ``(q, q')_{k+1}`` as ``(C0q, C0p, C1q, C1p, ..., C4p)``.
    """
    wm0, wm1, wc0, wc1, g, log_h, qn, ql, _ = c
    u = _cholesky5(P, g) or _repaired_cholesky5(P, g, repairs)
    u00, u10, u11, u20, u21, u22, u30, u31, u32, u33, u40, u41, u42, u43, _ = u
    x0, x1, x2, x3, x4 = x
    fq0, fp0 = _step_qp(x0, x1, x2, x3, log_h)
    fqa, fpa = _step_qp(x0 + u00, x1 + u10, x2 + u20, x3 + u30, log_h)
    fqA, fpA = _step_qp(x0 - u00, x1 - u10, x2 - u20, x3 - u30, log_h)
    fqb, fpb = _step_qp(x0, x1 + u11, x2 + u21, x3 + u31, log_h)
    fqB, fpB = _step_qp(x0, x1 - u11, x2 - u21, x3 - u31, log_h)
    fqc, fpc = _step_qp(x0, x1, x2 + u22, x3 + u32, log_h)
    fqC, fpC = _step_qp(x0, x1, x2 - u22, x3 - u32, log_h)
    fqd, fpd = _step_qp(x0, x1, x2, x3 + u33, log_h)
    fqD, fpD = _step_qp(x0, x1, x2, x3 - u33, log_h)
    mq = wm0 * fq0 + wm1 * (fqa + fqA + fqb + fqB + fqc + fqC + fqd + fqD + fq0 + fq0)
    mp = wm0 * fp0 + wm1 * (fpa + fpA + fpb + fpB + fpc + fpC + fpd + fpD + fp0 + fp0)
    q0, p0 = fq0 - mq, fp0 - mp
    qa, pa, qA, pA = fqa - mq, fpa - mp, fqA - mq, fpA - mp
    qb, pb, qB, pB = fqb - mq, fpb - mp, fqB - mq, fpB - mp
    qc, pc, qC, pC = fqc - mq, fpc - mp, fqC - mq, fpC - mp
    qd, pd, qD, pD = fqd - mq, fpd - mp, fqD - mq, fpD - mp
    # sums in the order of the unscented transform (points a, A, ..., D, then +-u4)
    sqq = qa * qa + qA * qA + qb * qb + qB * qB + qc * qc + qC * qC + qd * qd + qD * qD
    sqp = qa * pa + qA * pA + qb * pb + qB * pB + qc * pc + qC * pC + qd * pd + qD * pD
    spp = pa * pa + pA * pA + pb * pb + pB * pB + pc * pc + pC * pC + pd * pd + pD * pD
    Pqq = wc0 * q0 * q0 + wc1 * (sqq + 2.0 * q0 * q0)
    Pqp = wc0 * q0 * p0 + wc1 * (sqp + 2.0 * q0 * p0)
    Ppp = wc0 * p0 * p0 + wc1 * (spp + 2.0 * p0 * p0)
    Daq, Dap = wc1 * (fqa - fqA), wc1 * (fpa - fpA)
    Dbq, Dbp = wc1 * (fqb - fqB), wc1 * (fpb - fpB)
    Dcq, Dcp = wc1 * (fqc - fqC), wc1 * (fpc - fpC)
    Ddq, Ddp = wc1 * (fqd - fqD), wc1 * (fpd - fpD)
    C2q = u20 * Daq + u21 * Dbq + u22 * Dcq
    C2p = u20 * Dap + u21 * Dbp + u22 * Dcp
    C3q = u30 * Daq + u31 * Dbq + u32 * Dcq + u33 * Ddq
    C3p = u30 * Dap + u31 * Dbp + u32 * Dcp + u33 * Ddp
    C4q = u40 * Daq + u41 * Dbq + u42 * Dcq + u43 * Ddq
    C4p = u40 * Dap + u41 * Dbp + u42 * Dcp + u43 * Ddp
    C0q, C0p = u00 * Daq, u00 * Dap
    C1q, C1p = u10 * Daq + u11 * Dbq, u10 * Dap + u11 * Dbp
    _, _, _, _, _, P22, _, _, P32, P33, _, _, P42, P43, P44 = P
    # tuple displays of names (no intermediate tuples: this is the inner loop)
    prior_P = (Pqq, Pqp, Ppp, C2q, C2p, P22 + qn, C3q, C3p, P32, P33 + ql, C4q, C4p, P42, P43, P44)
    cross = (C0q, C0p, C1q, C1p, C2q, C2p, C3q, C3p, C4q, C4p)
    return (mq, mp, x2, x3, x4), prior_P, cross


def _measurement_moments(x: _State, v: _Lower, c: _Constants) -> tuple[float, ...]:
    r"""Predicted measurement, its variance and the cross-covariance weights.

    The 11 sigma points :math:`x \pm v_{:,j}` of the prior (``v`` its scaled
    factor) give the accelerations :math:`h = -(q + 2 n q') e^{-2\ell} + c`; returns
    ``zm`` (their mean), ``S`` (their variance plus ``R``) and ``Da..De``, the
    weighted differences :math:`w_c (h^+_j - h^-_j)` of each pair (column 4 only
    moves ``c``), which give the state-measurement covariance ``v Da``.
    """
    wm0, wm1, wc0, wc1, _, _, _, _, R = c
    x0, x1, x2, x3, x4 = x
    v00, v10, v11, v20, v21, v22, v30, v31, v32, v33, v40, v41, v42, v43, v44 = v
    E0 = exp(-2.0 * x3)
    h0 = x4 - (x0 + 2.0 * x2 * x1) * E0
    r = exp(-2.0 * v30)
    ha = (x4 + v40) - ((x0 + v00) + 2.0 * (x2 + v20) * (x1 + v10)) * (E0 * r)
    hA = (x4 - v40) - ((x0 - v00) + 2.0 * (x2 - v20) * (x1 - v10)) * (E0 / r)
    r = exp(-2.0 * v31)
    hb = (x4 + v41) - (x0 + 2.0 * (x2 + v21) * (x1 + v11)) * (E0 * r)
    hB = (x4 - v41) - (x0 + 2.0 * (x2 - v21) * (x1 - v11)) * (E0 / r)
    r = exp(-2.0 * v32)
    hc = (x4 + v42) - (x0 + 2.0 * (x2 + v22) * x1) * (E0 * r)
    hC = (x4 - v42) - (x0 + 2.0 * (x2 - v22) * x1) * (E0 / r)
    r = exp(-2.0 * v33)
    hd = (x4 + v43) - (x0 + 2.0 * x2 * x1) * (E0 * r)
    hD = (x4 - v43) - (x0 + 2.0 * x2 * x1) * (E0 / r)
    zm = wm0 * h0 + wm1 * (ha + hA + hb + hB + hc + hC + hd + hD + h0 + h0)
    e0, ea, eA, eb, eB = h0 - zm, ha - zm, hA - zm, hb - zm, hB - zm
    ec, eC, ed, eD = hc - zm, hC - zm, hd - zm, hD - zm
    e4p, e4m = e0 + v44, e0 - v44
    s = ea * ea + eA * eA + eb * eb + eB * eB + ec * ec + eC * eC + ed * ed + eD * eD
    S = wc0 * e0 * e0 + wc1 * (s + e4p * e4p + e4m * e4m) + R
    Da, Db, Dc = wc1 * (ha - hA), wc1 * (hb - hB), wc1 * (hc - hC)
    return zm, S, Da, Db, Dc, wc1 * (hd - hD), wc1 * (2.0 * v44)


def _update(
    x: _State, P: _Lower, z: float, c: _Constants, repairs: list[int]
) -> tuple[_State, _Lower, tuple[float, float, float]] | None:
    """Posterior given the measurement ``z`` [m/s^2]: mean, covariance, ``(y, S, zm)``.

    Sigma points redrawn from the prior ``(x, P)``; ``y`` is the innovation, ``S`` its
    variance and ``zm`` the predicted measurement. None if ``S`` is not positive
    and finite (the pass stops there).
    """
    v = _cholesky5(P, c[4]) or _repaired_cholesky5(P, c[4], repairs)
    v00, v10, v11, v20, v21, v22, v30, v31, v32, v33, v40, v41, v42, v43, v44 = v
    zm, S, Da, Db, Dc, Dd, De = _measurement_moments(x, v, c)
    if not (S > 0.0 and isfinite(S)):
        return None
    X0 = v00 * Da
    X1 = v10 * Da + v11 * Db
    X2 = v20 * Da + v21 * Db + v22 * Dc
    X3 = v30 * Da + v31 * Db + v32 * Dc + v33 * Dd
    X4 = v40 * Da + v41 * Db + v42 * Dc + v43 * Dd + v44 * De
    y = z - zm
    iS = 1.0 / S
    k0, k1, k2, k3, k4 = X0 * iS, X1 * iS, X2 * iS, X3 * iS, X4 * iS
    x0, x1, x2, x3, x4 = x
    P00, P10, P11, P20, P21, P22, P30, P31, P32, P33, P40, P41, P42, P43, P44 = P
    post_x = (x0 + k0 * y, x1 + k1 * y, x2 + k2 * y, x3 + k3 * y, x4 + k4 * y)
    post_P = (
        P00 - k0 * X0,
        P10 - k1 * X0,
        P11 - k1 * X1,
        P20 - k2 * X0,
        P21 - k2 * X1,
        P22 - k2 * X2,
        P30 - k3 * X0,
        P31 - k3 * X1,
        P32 - k3 * X2,
        P33 - k3 * X3,
        P40 - k4 * X0,
        P41 - k4 * X1,
        P42 - k4 * X2,
        P43 - k4 * X3,
        P44 - k4 * X4,
    )
    return post_x, post_P, (y, S, zm)


def _constants(qdiag: NDArray, R: float, dt_s: float, config: UKFConfig) -> _Constants:
    """The :class:`_Constants` of a pass (``qdiag`` the diagonal of ``Q`` per step)."""
    wm, wc = config.weights()
    return _Constants(
        wm0=float(wm[0]),
        wm1=float(wm[1]),
        wc0=float(wc[0]),
        wc1=float(wc[1]),
        g=math.sqrt(_DIM + config.lambda_),
        log_h=math.log(dt_s),
        qn=float(qdiag[_IN]),
        ql=float(qdiag[_IL]),
        R=float(R),
    )


def _run(
    z: NDArray, x0: NDArray, P0: NDArray, c: _Constants, keep: bool
) -> tuple[list[float], int]:
    """The loop over the samples: :func:`_predict` then :func:`_update`.

    Returns the floats of every sample filtered (53 per sample in the order of
    :func:`_pack_fast` if ``keep``, else only ``(y, S, zm)``) and the number of
    repaired factorisations. Stops at a breakdown.
    """
    c = tuple(c)  # type: ignore[assignment]  # a plain tuple unpacks faster in the steps
    repairs = [0]
    x: _State = tuple(float(v) for v in x0)  # type: ignore[assignment]
    P: _Lower = tuple(_lower(P0))
    cross: _Lower = (0.0,) * 10
    values: list[float] = []
    extend = values.extend
    try:
        for k, zk in enumerate(z.tolist()):
            if k:
                x, P, cross = _predict(x, P, c, repairs)
            post = _update(x, P, zk, c, repairs)
            if post is None:
                break
            x_post, P_post, obs = post
            if keep:
                extend(x_post)
                extend(P_post)
                extend(x)
                extend(P)
                extend(cross)
            extend(obs)
            x, P = x_post, P_post
    except (OverflowError, ValueError, ZeroDivisionError):
        pass  # the values so far are the samples filtered before the breakdown
    return values, repairs[0]


def _forward_fast(
    z: NDArray,
    x0: NDArray,
    P0: NDArray,
    qdiag: NDArray,
    R: float,
    dt_s: float,
    config: UKFConfig,
) -> _Forward:
    r"""The forward pass of one filter over the measurements ``z`` [m/s^2].

    Mathematically the same operations as filterpy's ``predict`` and ``update``
    (:func:`~bayesmuscle.filtering.reference.reference_filterpy`): the first
    sample is an update of ``(x0, P0)``, then :func:`_predict` and :func:`_update`
    per sample. ``qdiag`` is the diagonal of ``Q`` per step, ``R`` the measurement
    variance [m^2/s^4], ``dt_s`` the sampling interval [s].
    """
    values, repairs = _run(z, x0, P0, _constants(qdiag, R, dt_s, config), keep=True)
    return _pack_fast(values, z.size, repairs)


def _innovations_fast(
    z: NDArray,
    x0: NDArray,
    P0: NDArray,
    qdiag: NDArray,
    R: float,
    dt_s: float,
    config: UKFConfig,
) -> tuple[NDArray, NDArray]:
    """Innovations and their variances of :func:`_forward_fast` (NaN after a breakdown).

    The same pass without storing the moments: what the likelihood needs.
    """
    values, _ = _run(z, x0, P0, _constants(qdiag, R, dt_s, config), keep=False)
    a = np.full((z.size, 3), np.nan)
    if values:
        n = len(values) // 3
        a[:n] = np.array(values, dtype=float).reshape(n, 3)
    return a[:, 0], a[:, 1]


def _pack_fast(values: list[float], N: int, repairs: int) -> _Forward:
    """Arrays of a :class:`_Forward` from the pass's values (NaN after a breakdown).

    Per sample filtered, 53 floats: the posterior mean (5) and covariance (15 lower
    entries), the prior mean (5) and covariance (15), the cross-covariance (10,
    see :func:`_predict`), the innovation, its variance and the predicted
    measurement.
    """
    a = np.full((N, 53), np.nan)
    if values:
        n = len(values) // 53
        a[:n] = np.array(values, dtype=float).reshape(n, 53)
    x_post = a[:, 0:5]
    P_post = _full(a[:, 5:20])
    x_prior = a[:, 20:25]
    P_prior = _full(a[:, 25:40])
    cross = np.empty((max(N - 1, 1), _DIM, _DIM))
    if N > 1:
        cross[:, :, :2] = a[1:, 40:50].reshape(N - 1, _DIM, 2)
        cross[:, :, 2:] = P_post[:-1, :, 2:]
    innov = a[:, 50:51]
    svar = a[:, 51:52]
    pred = a[:, 52:53]
    return _Forward(x_post, P_post, x_prior, P_prior, cross, innov, svar, pred, repairs)
