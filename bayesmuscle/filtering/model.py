r"""The filter's state-space model: the exact oscillator step and the measurement.

Why a module of its own: the model is what the filter assumes about a tap; the
forward pass (:mod:`~bayesmuscle.filtering.forward`) evaluates it in scalar form,
the filterpy reference (:mod:`~bayesmuscle.filtering.reference`) in the array form
below, and the tests check it against closed forms.

State and model (``docs/physics.md`` sections 1, 2)
-----------------------------------------------
The first mode obeys the paper's eq. (13) in dimensionless time
:math:`\tau = t / T_*`,

.. math:: q'' + 2 n q' + q = 0,

so that the probe's acceleration (physical time) is
:math:`\ddot q = q'' / T_*^2 = -(q + 2 n q') / T_*^2`. The filter's state is

.. math:: x = (q, \; q' = dq/d\tau, \; n, \; \ell = \ln(T_* / 1\,\mathrm{s}), \; c)

with ``q`` and ``q'`` in metres (the acceleration is ``q_tt`` exactly, which fixes the
amplitude scale), ``n`` the damping ratio and ``l`` the log time scale
(dimensionless), and ``c`` the accelerometer offset [m/s^2] (a constant state,
zero process noise: the offset is estimated by the filter, not beforehand). The
measurement of sample ``k`` is

.. math:: z_k = -(q + 2 n q') \, e^{-2\ell} + c + v_k, \qquad v_k \sim N(0, \sigma_z^2).

Transition: over one sampling interval ``h = 1 / fs`` the oscillator is propagated
*exactly* for the sigma point's own ``(n, l)``: with :math:`\Delta\tau = h e^{-\ell}`
and :math:`w = \sqrt{1 - n^2}`,

.. math:: \begin{pmatrix} q \\ q' \end{pmatrix}_{k+1} = e^{-n\Delta\tau}
    \begin{pmatrix} \cos w\Delta\tau + \frac{n}{w}\sin w\Delta\tau &
    \frac{1}{w}\sin w\Delta\tau \\ -\frac{1}{w}\sin w\Delta\tau &
    \cos w\Delta\tau - \frac{n}{w}\sin w\Delta\tau \end{pmatrix}
    \begin{pmatrix} q \\ q' \end{pmatrix}_k

(``w`` is floored at ``sqrt(W2_MIN)``, which only matters for sigma points that stray
to ``|n| >= 1``). ``n`` and ``l`` are random walks (Wiener processes) with diffusion
``sigma_n`` and ``sigma_log_T`` [s^-1/2]: :math:`Var(n_{k+1} - n_k) = \sigma_n^2 h`.
"""

from __future__ import annotations

import math
from math import cos, exp, sin, sqrt

import numpy as np
from numpy.typing import NDArray

from .types import _DIM, _IC, _IL, _IN, _IP, _IQ, W2_MIN

__all__: list[str] = []


def _transition(sig: NDArray, out: NDArray, log_h: float) -> NDArray:
    """Exact one-step propagation of sigma points ``sig[..., 5]`` (module docstring)."""
    q = sig[..., _IQ]
    p = sig[..., _IP]
    n = sig[..., _IN]
    w = np.sqrt(np.maximum(1.0 - n * n, W2_MIN))
    dtau = np.exp(log_h - sig[..., _IL])
    e = np.exp(-(n * dtau))
    wt = w * dtau
    ec = e * np.cos(wt)
    es = e * np.sin(wt) / w
    out[..., _IQ] = ec * q + es * (n * q + p)
    out[..., _IP] = ec * p - es * (q + n * p)
    out[..., _IN:] = sig[..., _IN:]
    return out


def _measurement(sig: NDArray) -> NDArray:
    r"""Acceleration :math:`-(q + 2 n q') e^{-2\ell} + c` of sigma points [m/s^2]."""
    n2 = sig[..., _IN] + sig[..., _IN]
    return sig[..., _IC] - (sig[..., _IQ] + n2 * sig[..., _IP]) * np.exp(-2.0 * sig[..., _IL])


def _fx_point(x: NDArray, dt: float) -> NDArray:
    """filterpy-style ``fx(x, dt)`` for one state (used by :func:`reference_filterpy`)."""
    return _transition(np.asarray(x, dtype=float), np.empty(_DIM), math.log(dt))


def _hx_point(x: NDArray) -> NDArray:
    """filterpy-style ``hx(x)`` for one state."""
    return np.atleast_1d(_measurement(np.asarray(x, dtype=float)))


def _step_qp(q: float, p: float, n: float, ell: float, log_h: float) -> tuple[float, float]:
    """:func:`_transition` of ``(q, q')`` for one point, in scalar arithmetic (fast path)."""
    w2 = 1.0 - n * n
    w = sqrt(w2 if w2 > W2_MIN else W2_MIN)
    dtau = exp(log_h - ell)
    e = exp(-(n * dtau))
    wt = w * dtau
    ec = e * cos(wt)
    es = e * sin(wt) / w
    return ec * q + es * (n * q + p), ec * p - es * (q + n * p)
