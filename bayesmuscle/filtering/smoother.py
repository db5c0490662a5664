r"""The RTS smoother of a forward pass, by a parallel prefix scan, and derived tracks.

Why a module of its own: the smoother only reads the arrays of a forward pass
(:class:`~bayesmuscle.filtering.forward._Forward`); it is filterpy's
``rts_smoother`` with the cross-covariances kept from the forward pass, the gains
computed for all samples at once and the backward recursion composed by a
parallel prefix scan (Hillis-Steele, ``log2 N`` vectorised steps instead of ``N``
Python steps). :func:`_tracks` turns means and covariances into the user-facing
tracks of ``q, q', n, beta, f, c`` with their sds.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..model import beta_from_n
from .forward import _Forward
from .types import _DIM, _IC, _IL, _IN, _IP, _IQ, Tracks

__all__: list[str] = []


def _sym(a: NDArray) -> NDArray:
    return 0.5 * (a + np.swapaxes(a, -1, -2))


def _smooth(fw: _Forward, n_valid: int) -> tuple[NDArray, NDArray]:
    """RTS smoother (filterpy's ``rts_smoother``) over the first ``n_valid`` samples.

    With ``Pb_k = P_prior[k+1]``, ``C_k = cross[k]``: gain :math:`G_k = C_k Pb_k^{-1}`,
    :math:`x^s_k = x_k + G_k (x^s_{k+1} - x^-_{k+1})`,
    :math:`P^s_k = P_k + G_k (P^s_{k+1} - Pb_k) G_k^T`.
    """
    N = n_valid
    xf = fw.x_post[:N]
    Pf = _sym(fw.P_post[:N])
    xs = xf.copy()
    Ps = Pf.copy()
    if N < 2:
        return xs, Ps
    Pb = _sym(fw.P_prior[1:N])
    xb = fw.x_prior[1:N]
    C = fw.cross[: N - 1]
    with np.errstate(all="ignore"):
        # G = C Pb^-1 solved in correlation scale (the raw Pb mixes metres with
        # dimensionless n: condition numbers of 1e13 and more)
        d = np.sqrt(np.abs(np.diagonal(Pb, axis1=-2, axis2=-1)))
        d = np.where(d > 0, d, 1.0)
        Pc = Pb / (d[:, :, None] * d[:, None, :])
        Cs = np.swapaxes(C / d[:, None, :], -1, -2)
        try:
            G = np.swapaxes(np.linalg.solve(Pc, Cs), -1, -2) / d[:, None, :]
        except np.linalg.LinAlgError:
            G = np.swapaxes(np.linalg.pinv(Pc, hermitian=True) @ Cs, -1, -2) / d[:, None, :]
        # affine backward maps x^s_k = a_k + G_k x^s_{k+1},
        # P^s_k = B_k + G_k P^s_{k+1} G_k^T (B_k = P_k - G_k Pb_k G_k^T, the
        # covariance of x_k given x_{k+1}), composed by a parallel prefix scan
        # (Hillis-Steele, log2 N vectorised steps) instead of N Python steps; the
        # terminal map is the constant (x_N, P_N). B_k are covariances, so the scan
        # only adds positive semi-definite terms.
        A = np.zeros((N, _DIM, _DIM))
        A[:-1] = G
        xs[:-1] -= (G @ xb[..., None])[..., 0]
        Ps[:-1] -= G @ Pb @ np.swapaxes(G, -1, -2)
        d = 1
        while d < N:
            Ak = A[:-d]
            AkT = np.swapaxes(Ak, -1, -2)
            xs[:-d] += (Ak @ xs[d:, :, None])[..., 0]
            Ps[:-d] += Ak @ Ps[d:] @ AkT
            A[:-d] = Ak @ A[d:]
            d *= 2
    return xs, _sym(Ps)


def _valid_length(fw: _Forward) -> int:
    """Samples before the first non-finite or non-positive innovation variance."""
    S = fw.innovation_var[:, 0]
    ok = np.isfinite(S) & (S > 0) & np.isfinite(fw.innovation[:, 0])
    ok &= np.all(np.isfinite(fw.x_post), axis=1) & np.all(np.isfinite(fw.P_post), axis=(1, 2))
    bad = np.flatnonzero(~ok)
    return int(bad[0]) if bad.size else int(S.size)


def _tracks(x: NDArray, P: NDArray) -> Tracks:
    """Tracks of ``q, q', n, beta, f, c`` with sds (delta method for beta and f)."""
    with np.errstate(all="ignore"):
        var = np.diagonal(P, axis1=-2, axis2=-1)
        sd = np.sqrt(np.maximum(var, 0.0))
        n = x[:, _IN]
        ell = x[:, _IL]
        ok = np.isfinite(n) & (n > 0) & (n < 1)
        beta = np.full(n.shape, np.nan)
        if np.any(ok):
            beta[ok] = beta_from_n(n[ok])  # 2 pi n / sqrt(1 - n^2)
        one_m = 1.0 - n * n
        beta_sd = np.where(ok, 2.0 * math.pi / one_m**1.5 * sd[:, _IN], np.nan)
        # f = sqrt(1 - n^2) exp(-l) / (2 pi)  (ModeParameters.f_hz with omega_n = e^-l)
        f = np.where(ok, np.sqrt(np.abs(one_m)) * np.exp(-ell) / (2.0 * math.pi), np.nan)
        df_dn = -n * np.exp(-ell) / (2.0 * math.pi * np.sqrt(np.abs(one_m)))
        df_dl = -f
        fvar = (
            df_dn**2 * P[:, _IN, _IN]
            + 2.0 * df_dn * df_dl * P[:, _IN, _IL]
            + df_dl**2 * P[:, _IL, _IL]
        )
        f_sd = np.sqrt(np.maximum(fvar, 0.0))
    arrays = (
        x[:, _IQ],
        sd[:, _IQ],
        x[:, _IP],
        sd[:, _IP],
        n,
        sd[:, _IN],
        beta,
        beta_sd,
        f,
        f_sd,
        x[:, _IC],
        sd[:, _IC],
    )
    out = []
    for a in arrays:
        a = np.array(a, dtype=float)
        a.setflags(write=False)
        out.append(a)
    return Tracks(*out)
