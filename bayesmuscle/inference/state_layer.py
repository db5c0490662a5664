r"""The exact three-element layer of a mode: the oscillating root of its cubic.

Per unit physical mass ``M`` (PHYSICS.md sections 1 and 7, erratum E1), mode ``j`` of
a muscle on the standard linear solid obeys

.. math:: m\ddot q = -\omega_j^2 q - s, \qquad B\dot s + s = d\,\dot q,
          \qquad m = 1 + dB,

with :math:`\omega_j^2 = (k + j^2\pi^2T/L^2)/M`, :math:`d = 2\alpha` the paper's
damping per unit ``M`` and ``B`` the layer's relaxation time (so that the paper's
small-``B`` expansion gives exactly :math:`\ddot q + d\dot q + \omega_j^2 q = 0`). With
``x = lambda / omega_0`` (``omega_0^2 = k / M``), :math:`u = B\omega_0`,
:math:`\Pi_d = \alpha/\omega_0` and :math:`\kappa_j = \omega_j^2/\omega_0^2 = 1 + j^2
\Pi_T` the characteristic equation is the cubic

.. math:: m u\, x^3 + m\, x^2 + (\kappa_j u + 2\Pi_d)\, x + \kappa_j = 0,
          \qquad m = 1 + 2\Pi_d u,

which is the cubic of PHYSICS.md section 7 divided by ``m B`` (Vieta: the roots sum
to ``-1/u``). It has an oscillating pair and a real root near ``-1/u``; as ``u -> 0``
the pair tends to the second-order mode :math:`x = -\Pi_d \pm i\sqrt{\kappa_j -
\Pi_d^2}`, which is used exactly below :data:`SMALL_U`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["SMALL_U", "layer_root"]

#: Below this ``u = B omega_0`` the second-order root is used (its error is
#: O(u Pi_d) relative, < 1e-7).
SMALL_U = 1e-7


def layer_root(Pi_d: ArrayLike, u: ArrayLike, kappa: ArrayLike) -> NDArray[np.complex128]:
    r"""The oscillating root (positive imaginary part) of the layer's cubic (module docstring).

    Parameters
    ----------
    Pi_d : array_like
        :math:`\Pi_d = d/(2\sqrt{Mk})` (dimensionless, in (0, 1)).
    u : array_like
        :math:`B\omega_0`, the layer's relaxation time in units of ``1/omega_0``
        (>= 0; its sign is ignored).
    kappa : array_like
        :math:`\omega_j^2/\omega_0^2 = 1 + j^2\Pi_T` (> 0).

    Returns
    -------
    numpy.ndarray of complex
        ``x = lambda / omega_0`` broadcast over the inputs; ``nan`` where the mode
        does not oscillate. The mode's damping ratio is ``-x.real / |x|`` and its
        natural frequency ``omega_0 |x|``.
    """
    n0, uu, kap = np.broadcast_arrays(
        np.asarray(Pi_d, dtype=float),
        np.abs(np.asarray(u, dtype=float)),
        np.asarray(kappa, dtype=float),
    )
    shape = n0.shape
    n0, uu, kap = n0.ravel(), uu.ravel(), kap.ravel()
    out = np.full(n0.shape, np.nan + 0j)
    small = uu < SMALL_U
    disc = kap - n0 * n0
    osc = small & (disc > 0)
    out[osc] = -n0[osc] + 1j * np.sqrt(disc[osc])
    big = np.flatnonzero(~small)
    if big.size:
        out[big] = _cubic_root(n0[big], uu[big], kap[big])
    return out.reshape(shape)


#: Newton steps on the cubic from the second-order root; rows whose relative
#: residual stays above :data:`_NEWTON_TOL` are solved by the companion matrix.
_NEWTON_STEPS = 8
_NEWTON_TOL = 1e-11


def _cubic_root(n: NDArray, w: NDArray, k: NDArray) -> NDArray[np.complex128]:
    """Oscillating root for ``u >= SMALL_U``: Newton from the second-order root."""
    m = 1.0 + 2.0 * n * w
    c3, c2, c1, c0 = m * w, m, k * w + 2.0 * n, k
    with np.errstate(all="ignore"):
        x = -n + 1j * np.sqrt(np.maximum(k - n * n, 1e-12))
        for _ in range(_NEWTON_STEPS):
            p = ((c3 * x + c2) * x + c1) * x + c0
            dp = (3.0 * c3 * x + 2.0 * c2) * x + c1
            x = x - p / dp
        p = ((c3 * x + c2) * x + c1) * x + c0
        scale = np.abs(c3 * x**3) + np.abs(c2 * x * x) + np.abs(c1 * x) + np.abs(c0)
        bad = ~(np.abs(p) <= _NEWTON_TOL * scale) | ~(x.imag > 1e-12)
    if bad.any():
        x[bad] = _companion_root(n[bad], w[bad], k[bad])
    return x


def _companion_root(n: NDArray, w: NDArray, k: NDArray) -> NDArray[np.complex128]:
    """Oscillating root from the eigenvalues of the cubic's companion matrix."""
    m = 1.0 + 2.0 * n * w
    # monic cubic x^3 + a2 x^2 + a1 x + a0
    a2 = 1.0 / w
    a1 = (k * w + 2.0 * n) / (m * w)
    a0 = k / (m * w)
    comp = np.zeros((n.size, 3, 3))
    comp[:, 0, :] = -np.stack([a2, a1, a0], axis=1)
    comp[:, 1, 0] = 1.0
    comp[:, 2, 1] = 1.0
    with np.errstate(all="ignore"):
        roots = np.linalg.eigvals(comp)
    r = roots[np.arange(n.size), np.argmax(roots.imag, axis=1)]
    return np.where(r.imag > 1e-12, r, np.nan + 0j)
