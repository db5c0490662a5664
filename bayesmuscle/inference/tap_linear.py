r"""The linear part of the tap model family, integrated out: prewhitening, g-prior, conditionals.

For a :class:`~bayesmuscle.inference.tap_family.TapModel` at nonlinear parameters
:math:`\phi`, the window is linear in the amplitudes of its geometric components
(:func:`~bayesmuscle.inference.tap_family.family_roots`) and the offset.

Linear parameters: one mixture of g-priors per term, integrated out
    The offset :math:`c` has a flat prior (it is in every model, so its constant cancels
    in every Bayes factor) and :math:`\sigma` Jeffreys' :math:`1/\sigma` (likewise common).
    The other ``p`` coefficients (the models differ in them) get one Zellner g-prior per
    term ``j`` (mode 1, mode 3, relaxation, creep, in this order), each on the part of
    the term's columns orthogonal to the terms before it, each ``g_j`` with the
    hyper-g/n prior (Liang, Paulo, Molina, Clyde and Berger 2008, *JASA* 103:410; block
    g-priors: Som, Hans and MacEachern 2016, *Biometrika* 103:993). In the whitened
    coordinates :math:`w = L^T D b` of the centred normal equations
    (:math:`\tilde X_c^T\tilde X_c = D L L^T D`):

    .. math:: w_j \mid \sigma, g_j \sim \mathcal N(0,\; g_j\,\sigma^2 I_{p_j}), \qquad
              p(g_j) = \frac{a-2}{2N}\Big(1 + \frac{g_j}N\Big)^{-a/2}, \quad a = 3.

    Why this prior: it is proper, so evidences of models with different numbers of
    linear terms compare; scaled to the data and invariant to the units of ``y`` and to
    each mode's phase convention; the mixture over ``g`` adapts each term's scale to
    its own size. A single fixed ``g`` would not do: at the signal-to-noise ratios of
    taps (:math:`R^2 \to 1`) the shrinkage term of the unit-information ``g = N`` rivals
    the residual sum of squares and widens the 30 dB posterior sd of :math:`\beta` by a
    third (Liang et al.'s information paradox); one ``g`` shared by all terms takes
    mode 1's scale for a relaxation term of a few per cent and over-penalises it (by
    about :math:`\tfrac12\ln(\hat g_1/\hat g_j)`, 4-5 nats). Under this prior the
    posterior of :math:`\phi` is that of flat amplitude priors to within 0.2 % of its
    sd. With :math:`u = L^{-1}D^{-1}\tilde X_c^T\tilde y_c`, the terms' sequential
    explained sums of squares :math:`R_j = |u_j|^2`, the residual sum of squares
    :math:`R_{ss} = S_0 - \sum_j R_j` (:math:`S_0 = \tilde y_c^T\tilde y_c`) and
    :math:`S(g) = R_{ss} + \sum_j R_j/(1+g_j)`, integrating :math:`c`, ``b`` and
    :math:`\sigma` gives

    .. math::

        \ln p(y \mid \phi, g) = \ln\Gamma\!\big(\tfrac{N-1}{2}\big) - \ln 2
          - \tfrac{N-1}{2}\ln\pi + \tfrac12\ln(1-\rho^2) - \tfrac12\ln(1^T Q 1)
          - \sum_j \tfrac{p_j}2 \ln(1+g_j) - \tfrac{N-1}{2}\ln S(g)

    (:func:`g_prior_log_marginal` for one common ``g``). Integrating the ``g_j``:
    :math:`\ln S(g)` is linearised about :math:`\ln R_{ss}` (where the integrand has its
    mass, :math:`R_j/(1+g_j) \sim R_{ss}/N`, so the error is about :math:`2/N` nats),
    which makes the integral a product of one-dimensional ones, each by the trapezoid
    rule in :math:`\ln g_j` (:func:`family_log_marginal`). The conditionals are exact:
    each :math:`g_j` from its weights on the nodes, :math:`\sigma^2 \mid g, \phi, y \sim
    \text{Inv-Gamma}((N-1)/2, S(g)/2)`, :math:`w_j \mid \sigma, g_j \sim \mathcal
    N(\tfrac{g_j}{1+g_j} u_j, \tfrac{g_j}{1+g_j}\sigma^2 I)`, :math:`b = D^{-1}L^{-T}w`,
    :math:`c \mid b, \sigma \sim \mathcal N((1^TQ(y - Xb))/(1^TQ1), \sigma^2/(1^TQ1))`
    (:func:`draw_linear`). :math:`\tilde y = P y`, :math:`P` the AR(1) prewhitening
    matrix, :math:`P^T P = Q`, :math:`|P| = \sqrt{1-\rho^2}` (:math:`Q = I`: white).

Closed forms after prewhitening
    :math:`Q` is tridiagonal (:math:`Q_{00} = Q_{N-1,N-1} = 1`, :math:`1+\rho^2` inside,
    :math:`-\rho` off the diagonal), so for geometric columns :math:`u_k = z_a^k`,
    :math:`v_k = z_b^k` with :math:`q = z_a z_b`

    .. math::

        u^T Q v = (1+\rho^2) S_N(q) - \rho^2 (1 + q^{N-1}) - \rho (z_a + z_b) S_{N-1}(q),
        \qquad S_n(q) = \sum_{k<n} q^k = \frac{\operatorname{expm1}(n\ln q)}
        {\operatorname{expm1}(\ln q)},

    and with :math:`H(z) = \sum_k y_k z^k` (one blocked matrix product per root, shared
    by every :math:`\rho`)

    .. math::

        u^T Q y = (1+\rho^2) H - \rho^2 (y_0 + z^{N-1} y_{N-1})
                  - \rho \big(z^{-1}(H - y_0) + z (H - z^{N-1} y_{N-1})\big),

    :math:`y^TQy = (1+\rho^2)\sum y_k^2 - \rho^2(y_0^2 + y_{N-1}^2) - 2\rho\sum
    y_ky_{k+1}`. Real and imaginary parts of :math:`z^k` follow from :math:`u^TQv` and
    :math:`u^TQ\bar v`. Cost per parameter point: ``O(sqrt N)`` exponentials per root and
    a ``p x p`` Cholesky factorisation, vectorised over batches of points.
"""

from __future__ import annotations

import itertools
import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import gammaln

from .tap_data import TapData
from .tap_family import TapModel, family_roots

__all__ = [
    "HYPER_G_A",
    "FamilyConditional",
    "draw_linear",
    "family_conditional",
    "family_log_marginal",
    "family_mean_signal",
    "g_prior_log_marginal",
    "innovations",
]

_TWO_PI = 2.0 * math.pi


def _qform(
    lq: NDArray, ea: NDArray, eb: NDArray, la_last: NDArray, rho: NDArray, n: int
) -> NDArray:
    r""":math:`u^T Q v` for :math:`u_k = z_a^k`, :math:`v_k = z_b^k` (module docstring).

    ``lq`` is :math:`\ln(z_a z_b)`, ``ea``, ``eb`` are :math:`z_a, z_b` and ``la_last``
    :math:`(z_a z_b)^{N-1}`; ``rho`` broadcasts against them.
    """
    den = np.expm1(lq)
    zero = den == 0
    safe = np.where(zero, 1.0, den)
    q = den + 1.0
    geo_n1 = np.where(zero, n - 1, (la_last - 1.0) / safe)  # sum_{k<N-1} q^k
    geo_n = 1.0 + q * geo_n1
    r2 = rho * rho
    return (1.0 + r2) * geo_n - r2 * (1.0 + la_last) - rho * (ea + eb) * geo_n1


def _powers(ls: NDArray, data: TapData) -> tuple[NDArray, NDArray]:
    """:func:`~bayesmuscle.inference.tap_data.block_powers` by running products.

    Two exponentials per root instead of ``B + J``; the running products lose at most
    ``(B + J)`` ulps.
    """
    bn, jn = data.block.shape
    zr = np.empty((ls.size, bn), dtype=complex)
    zr[:, 0] = 1.0
    zr[:, 1:] = np.exp(ls)[:, None]
    np.cumprod(zr, axis=1, out=zr)
    zj = np.empty((ls.size, jn), dtype=complex)
    zj[:, 0] = 1.0
    zj[:, 1:] = np.exp(bn * ls)[:, None]
    np.cumprod(zj, axis=1, out=zj)
    return zr, zj


class _Normal(NamedTuple):
    """Prewhitened normal equations at a batch of points (offset column last)."""

    gram: NDArray  # (K, m, m)
    rhs: NDArray  # (K, m)
    yqy: NDArray  # (K,)
    rho: NDArray  # (K,)
    ok: NDArray  # (K,) bool


class _Layout(NamedTuple):
    """Index maps from root pairs to the Gram matrix of one model (offset last)."""

    pa: NDArray  # root index a of each pair a <= b (offset root = n_roots)
    pb: NDArray
    dest: NDArray  # flat destinations in the (m, m) matrix of the 4 combinations
    src: NDArray  # source columns in the stacked (4 * n_pairs) combinations
    cols: NDArray  # kept columns of the (2 R) real/imaginary layout
    m: int


_LAYOUTS: dict[tuple[bool, ...], _Layout] = {}


def _layout(is_c: tuple[bool, ...]) -> _Layout:
    if is_c in _LAYOUTS:
        return _LAYOUTS[is_c]
    flags = (*is_c, False)  # the offset is a real root z = 1
    r = len(flags)
    # kept columns: Re of every root, Im of oscillating ones; position in the model order
    order = []
    for a, c in enumerate(flags):
        order.append(2 * a)
        if c:
            order.append(2 * a + 1)
    pos = {col: i for i, col in enumerate(order)}
    m = len(order)
    pa, pb, dest, src = [], [], [], []
    n_pairs = r * (r + 1) // 2
    k = 0
    for a in range(r):
        for b in range(a, r):
            pa.append(a)
            pb.append(b)
            # combinations: 0 ReRe, 1 ReIm, 2 ImRe, 3 ImIm (rows a, columns b)
            for comb, (da, db) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
                ra, cb = 2 * a + da, 2 * b + db
                if ra in pos and cb in pos:
                    for i, j in {(pos[ra], pos[cb]), (pos[cb], pos[ra])}:
                        dest.append(i * m + j)
                        src.append(comb * n_pairs + k)
            k += 1
    out = _Layout(np.array(pa), np.array(pb), np.array(dest), np.array(src), np.array(order), m)
    _LAYOUTS[is_c] = out
    return out


def _normal_equations(model: TapModel, phi: NDArray, data: TapData) -> _Normal:
    s, rho = family_roots(model, phi)
    k_pts, n_roots = s.shape
    n, dt = data.n, data.dt_s
    is_c = model.root_is_complex
    lay = _layout(is_c)
    ok = np.all(np.isfinite(s), axis=1) & (np.abs(rho) < 1.0)
    ok &= np.all((s.imag * dt < math.pi) & ((s.imag > 0) | ~np.array(is_c)), axis=1)
    ok &= np.all(-s.real * dt * n < 700.0, axis=1) & np.all(s.real <= 0, axis=1)
    s = np.where(ok[:, None], s, -1.0 + 1.0j)
    ls = s * dt  # ln z
    zr, zj = _powers(ls.ravel(), data)
    h = np.sum(zj * (zr @ data.block), axis=1).reshape(k_pts, n_roots)  # sum_k y_k z^k
    y0, yl = float(data.acceleration_m_s2[0]), float(data.acceleration_m_s2[-1])
    r2 = (rho * rho)[:, None]
    r1 = rho[:, None]
    z = np.exp(ls)
    zl = np.exp((n - 1) * ls)
    t = (1 + r2) * h - r2 * (y0 + zl * yl) - r1 * ((h - y0) / z + z * (h - zl * yl))
    h1 = (1 - rho) ** 2 * data.y_sum + rho * (1 - rho) * (y0 + yl)  # offset: z = 1
    rhs2 = np.empty((k_pts, 2 * n_roots + 2))
    rhs2[:, 0:-2:2] = t.real
    rhs2[:, 1:-2:2] = t.imag
    rhs2[:, -2] = h1
    rhs2[:, -1] = 0.0
    ls_all = np.concatenate([ls, np.zeros((k_pts, 1), complex)], axis=1)
    z_all = np.concatenate([z, np.ones((k_pts, 1))], axis=1)
    zl_all = np.concatenate([zl, np.ones((k_pts, 1))], axis=1)
    la, lb = ls_all[:, lay.pa], ls_all[:, lay.pb]
    za, zb = z_all[:, lay.pa], z_all[:, lay.pb]
    wa, wb = zl_all[:, lay.pa], zl_all[:, lay.pb]
    both = _qform(
        np.concatenate([la + lb, la + np.conj(lb)], 1),
        np.concatenate([za, za], 1),
        np.concatenate([zb, np.conj(zb)], 1),
        np.concatenate([wa * wb, wa * np.conj(wb)], 1),
        rho[:, None],
        n,
    )
    p, pc = np.split(both, 2, axis=1)
    combs = 0.5 * np.concatenate(
        [p.real + pc.real, p.imag - pc.imag, p.imag + pc.imag, pc.real - p.real], axis=1
    )
    gram = np.empty((k_pts, lay.m * lay.m))
    gram[:, lay.dest] = combs[:, lay.src]
    yqy = (1 + rho * rho) * data.yy - rho * rho * (y0 * y0 + yl * yl) - 2 * rho * data.y_lag1
    return _Normal(gram.reshape(k_pts, lay.m, lay.m), rhs2[:, lay.cols], yqy, rho, ok)


class _Centred(NamedTuple):
    a11: NDArray  # (K,) 1^T Q 1
    ax: NDArray  # (K, p) X^T Q 1
    chol: NDArray  # (K, p, p) Cholesky factor of the scaled centred Gram matrix
    scale: NDArray  # (K, p) column scales
    bhat: NDArray  # (K, p) least-squares coefficients of the centred problem
    s0: NDArray  # (K,)
    explained: NDArray  # (K,) R
    ok: NDArray  # (K,)
    u: NDArray  # (K, p) whitened right-hand side L^-1 D^-1 h_c


def _centre(ne: _Normal) -> _Centred:
    with np.errstate(divide="ignore", invalid="ignore"):
        return _centre_unchecked(ne)


def _centre_unchecked(ne: _Normal) -> _Centred:
    gram, rhs = ne.gram, ne.rhs
    a11 = gram[:, -1, -1]
    ax = gram[:, :-1, -1]
    ac = gram[:, :-1, :-1] - ax[:, :, None] * ax[:, None, :] / a11[:, None, None]
    hc = rhs[:, :-1] - ax * (rhs[:, -1] / a11)[:, None]
    s0 = ne.yqy - rhs[:, -1] ** 2 / a11
    ok = ne.ok & (a11 > 0)
    diag = np.einsum("kii->ki", ac)
    ok &= np.all(diag > 0, axis=1)
    scale = np.sqrt(np.where(ok[:, None], diag, 1.0))
    acs = ac / (scale[:, :, None] * scale[:, None, :])
    p = acs.shape[1]
    acs = np.where(ok[:, None, None], acs, np.eye(p))
    try:
        chol = np.linalg.cholesky(acs)
    except np.linalg.LinAlgError:
        chol = np.empty_like(acs)
        for i in range(acs.shape[0]):
            try:
                chol[i] = np.linalg.cholesky(acs[i])
            except np.linalg.LinAlgError:
                chol[i] = np.eye(p)
                ok[i] = False
    hs = hc / scale
    u = _solve_lower(chol, hs)
    explained = np.sum(u * u, axis=1)
    bs = _solve_upper(chol, u)
    return _Centred(a11, ax, chol, scale, bs / scale, s0, explained, ok & (s0 > 0), u)


def _solve_lower(chol: NDArray, b: NDArray) -> NDArray:
    return np.linalg.solve(chol, b[..., None])[..., 0]


def _solve_upper(chol: NDArray, b: NDArray) -> NDArray:
    return np.linalg.solve(np.swapaxes(chol, -1, -2), b[..., None])[..., 0]


#: ``a`` of the hyper-g/n prior on ``g`` (Liang et al. 2008: ``a = 3``).
HYPER_G_A = 3.0
#: Trapezoid rule in :math:`u = \ln g`: spacing and window around the integrand's peak.
_LN_G_STEP = 0.5
_LN_G_WINDOW = np.arange(-8.0, 12.0 + 1e-9, _LN_G_STEP)


def _block_sizes(model: TapModel) -> tuple[int, ...]:
    """Coefficients per term, in column order: mode 1, [mode 3], [relaxation], [creep]."""
    return tuple(2 if c else 1 for c in model.root_is_complex)


def _g_integrand(
    r_block: NDArray, rss: NDArray, p_block: NDArray, p_total: int, n: int, nodes: bool = True
) -> tuple[NDArray, NDArray | None]:
    r"""Log integrand over :math:`u = \ln g` of each term's hyper-g/n mixture and its nodes' ``g``.

    .. math:: \int_0^\infty (1+g)^{-p_j/2}\,
              \exp\!\Big(-\frac{N-1}{2}\,\frac{R_j}{(1+g)\,R_{ss}}\Big)\,p(g)\,dg

    with :math:`p(g) = \frac{a-2}{2N}(1 + g/N)^{-a/2}`, by the trapezoid rule in ``u``
    (spacing 0.5) over ``[-8, 12]`` around the local empirical-Bayes
    :math:`\hat g = \max(F_j - 1, e^{-2})`, :math:`F_j = \frac{R_j/p_j}{R_{ss}/(N-1-p)}`
    (Liang et al., sec. 2.3), per point and term. ``r_block`` has shape ``(K, J)``
    (``J`` terms of sizes ``p_block``), ``rss`` ``(K,)``; the outputs ``(K, J, G)``. All
    terms in one pass: the batches of a fit are small, so the cost is per call.
    ``nodes=False``: no ``g`` (``None``; the marginal likelihood needs only the integrand).
    """
    rss_c = rss[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        f = (r_block / p_block) / (np.maximum(rss_c, 1e-300) / max(n - 1 - p_total, 1))
        u0 = np.log(np.maximum(f - 1.0, math.exp(-2.0)))
    u0 = np.clip(np.where(np.isfinite(u0), u0, 0.0), -2.0, 600.0)
    u = u0[..., None] + _LN_G_WINDOW
    g = np.exp(u) if nodes else None
    a = HYPER_G_A
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        lg1 = np.logaddexp(0.0, u)  # ln(1 + g) without overflow
        logw = math.log((a - 2) / (2 * n)) - 0.5 * a * np.logaddexp(0.0, u - math.log(n))
        quad = (0.5 * (n - 1)) * (r_block / rss_c)[..., None] * np.exp(-lg1)
        val = (-0.5 * p_block)[:, None] * lg1 - quad + logw + u + math.log(_LN_G_STEP)
    return np.where(np.isfinite(val), val, -np.inf), g


def _logsumexp_rows(x: NDArray) -> NDArray:
    m = np.max(x, axis=-1)
    safe = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore"):
        return safe + np.log(np.sum(np.exp(x - safe[..., None]), axis=-1))


class _Blocks(NamedTuple):
    rss: NDArray  # (K,) full least-squares residual sum of squares
    r: NDArray  # (K, n_blocks) sequential explained sums of squares R_j
    log_int: NDArray  # (K, n_blocks, G) log integrands
    g: NDArray | None  # (K, n_blocks, G) nodes (None: not computed)


def _blocks(model: TapModel, c: _Centred, n: int, nodes: bool = True) -> _Blocks:
    """Per-term explained sums of squares (sequential, in column order) and g-integrands."""
    sizes = _block_sizes(model)
    edges = np.cumsum((0, *sizes))
    r = np.stack([np.sum(c.u[:, a:b] ** 2, axis=1) for a, b in itertools.pairwise(edges)], 1)
    rss = c.s0 - c.explained
    val, g = _g_integrand(r, rss, np.array(sizes, dtype=float), model.n_linear, n, nodes)
    return _Blocks(rss, r, val, g)


def family_log_marginal(model: TapModel, phi: ArrayLike, data: TapData) -> NDArray[np.float64]:
    r"""Log marginal likelihood :math:`\ln p(y \mid \phi)` of a family member (module docstring).

    The offset (flat), the other linear coefficients (a g-prior per term, each ``g`` with
    the hyper-g/n prior) and the noise sd (Jeffreys) are integrated out; the constant
    depends on ``N`` only, so values of different models on the same window compare.

    Parameters
    ----------
    model : TapModel
    phi : array_like, shape ``(K, dim)`` or ``(dim,)``
        Nonlinear parameters in the order of :attr:`TapModel.names`.
    data : TapData

    Returns
    -------
    numpy.ndarray
        Shape ``(K,)``; ``-inf`` where the parameters are invalid (beyond Nyquist,
        ``|rho| >= 1``, a degenerate basis).
    """
    x = np.atleast_2d(np.asarray(phi, dtype=float))
    if x.shape[1] != model.dim:
        raise ValueError(f"phi must have {model.dim} columns for {model.descriptor}")
    ne = _normal_equations(model, x, data)
    c = _centre(ne)
    n = data.n
    out = np.full(x.shape[0], -np.inf)
    blk = _blocks(model, c, n, nodes=False)
    ok = c.ok & (blk.rss > 0)
    if not ok.any():
        return out
    const = gammaln(0.5 * (n - 1)) - math.log(2.0) - 0.5 * (n - 1) * math.log(math.pi)
    rho = ne.rho[ok]
    with np.errstate(divide="ignore", invalid="ignore"):
        val = const + 0.5 * np.log1p(-rho * rho) - 0.5 * np.log(c.a11[ok])
        val -= 0.5 * (n - 1) * np.log(blk.rss[ok])
        val = val + np.sum(_logsumexp_rows(blk.log_int[ok]), axis=1)
    out[ok] = np.where(np.isfinite(val), val, -np.inf)
    return out


def g_prior_log_marginal(
    model: TapModel, phi: ArrayLike, data: TapData, g: float
) -> NDArray[np.float64]:
    r""":math:`\ln p(y \mid \phi, g)` with one fixed ``g`` for every term (module docstring).

    Exact (no linearisation); exposed for checks against brute-force integration.
    """
    x = np.atleast_2d(np.asarray(phi, dtype=float))
    ne = _normal_equations(model, x, data)
    c = _centre(ne)
    n = data.n
    s = c.s0 - g / (1.0 + g) * c.explained
    const = gammaln(0.5 * (n - 1)) - math.log(2.0) - 0.5 * (n - 1) * math.log(math.pi)
    with np.errstate(divide="ignore", invalid="ignore"):
        val = const + 0.5 * np.log1p(-(ne.rho**2)) - 0.5 * np.log(c.a11)
        val = val - 0.5 * model.n_linear * math.log1p(g) - 0.5 * (n - 1) * np.log(s)
    return np.where(c.ok & (s > 0), val, -np.inf)


class FamilyConditional(NamedTuple):
    r"""The exact conditional of the linear parameters, the g's and the noise given :math:`\phi`.

    In the whitened coordinates :math:`w = L^T D\,b` of the centred normal equations
    (:math:`\tilde X_c^T\tilde X_c = D L L^T D`, columns in term order), term ``j``'s block
    is :math:`w_j \mid \sigma, g_j \sim \mathcal N(\tfrac{g_j}{1+g_j} u_j,
    \tfrac{g_j}{1+g_j}\sigma^2 I)`, :math:`u = L^{-1}D^{-1}h_c`.

    Attributes
    ----------
    coef : numpy.ndarray
        Posterior mean of the linear coefficients given :math:`\phi`, shape ``(K, p+1)``,
        order :attr:`TapModel.linear_names` (offset last) [m/s^2].
    scale_s : numpy.ndarray
        :math:`S = R_{ss} + \sum_j (1-\bar s_j) R_j` at the posterior means
        :math:`\bar s_j` of :math:`g_j/(1+g_j)`, shape ``(K,)`` (about :math:`R_{ss}`).
    dof : int
        ``N - 1``: :math:`\sigma^2 \mid g \sim \text{Inv-Gamma}(\text{dof}/2, S(g)/2)`.
    shrink : numpy.ndarray
        :math:`\bar s_j` per coefficient, shape ``(K, p)``.
    chol, scale, a11, ax, rhs_offset, u : numpy.ndarray
        Factors of the centred normal equations, for :func:`draw_linear`.
    bhat, rss, r_blocks : numpy.ndarray
        Least-squares coefficients ``(K, p)``, residual sum of squares ``(K,)`` and the
        terms' sequential explained sums of squares ``(K, n_terms)``.
    log_w_g, g_nodes : numpy.ndarray
        Normalised log posterior weights of each term's ``g`` nodes and the nodes,
        ``(K, n_terms, G)``.
    block : numpy.ndarray
        Term of each coefficient, shape ``(p,)``.
    rho : numpy.ndarray
        AR(1) coefficient per point (zeros for white noise).
    """

    coef: NDArray[np.float64]
    scale_s: NDArray[np.float64]
    dof: int
    shrink: NDArray[np.float64]
    chol: NDArray[np.float64]
    scale: NDArray[np.float64]
    a11: NDArray[np.float64]
    ax: NDArray[np.float64]
    rhs_offset: NDArray[np.float64]
    u: NDArray[np.float64]
    bhat: NDArray[np.float64]
    rss: NDArray[np.float64]
    r_blocks: NDArray[np.float64]
    log_w_g: NDArray[np.float64]
    g_nodes: NDArray[np.float64]
    block: NDArray[np.intp]
    rho: NDArray[np.float64]


def family_conditional(model: TapModel, phi: ArrayLike, data: TapData) -> FamilyConditional:
    """The exact conditional of the linear part at each point (:class:`FamilyConditional`)."""
    x = np.atleast_2d(np.asarray(phi, dtype=float))
    ne = _normal_equations(model, x, data)
    c = _centre(ne)
    blk = _blocks(model, c, data.n)
    assert blk.g is not None
    log_w = blk.log_int - _logsumexp_rows(blk.log_int)[..., None]
    frac_nodes = blk.g / (1.0 + blk.g)
    shrink_b = np.sum(np.exp(log_w) * frac_nodes, axis=-1)  # (K, n_blocks)
    block = np.repeat(np.arange(len(_block_sizes(model))), _block_sizes(model))
    shrink = shrink_b[:, block]
    b = _solve_upper(c.chol, shrink * c.u) / c.scale
    offset = (ne.rhs[:, -1] - np.sum(c.ax * b, axis=1)) / c.a11
    s = blk.rss + np.sum((1.0 - shrink_b) * blk.r, axis=1)
    return FamilyConditional(
        np.concatenate([b, offset[:, None]], axis=1),
        s,
        data.n - 1,
        shrink,
        c.chol,
        c.scale,
        c.a11,
        c.ax,
        ne.rhs[:, -1],
        c.u,
        c.bhat,
        blk.rss,
        blk.r,
        log_w,
        blk.g,
        block,
        ne.rho,
    )


def draw_linear(
    cond: FamilyConditional, gen: np.random.Generator
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    r"""Exact draws of the ``g``'s, the innovation sd and the linear coefficients per point.

    Each term's :math:`g_j` from its posterior weights on the nodes, then
    :math:`\sigma^2 \sim \text{Inv-Gamma}((N-1)/2, S(g)/2)`, the whitened blocks
    :math:`w_j` (:class:`FamilyConditional`), :math:`b = D^{-1}L^{-T}w`, then the offset.

    Returns
    -------
    sigma : numpy.ndarray
        Innovation sd :math:`\sigma` [m/s^2], shape ``(K,)`` (the noise sd for white
        noise; the stationary sd is :math:`\sigma/\sqrt{1-\rho^2}`).
    coef : numpy.ndarray
        Shape ``(K, p+1)``, offset last [m/s^2].
    """
    k, n_blocks, n_nodes = cond.log_w_g.shape
    p = cond.chol.shape[1]
    cdf = np.cumsum(np.exp(cond.log_w_g), axis=-1)
    u_rand = np.asarray(gen.random(size=(k, n_blocks)))
    idx = np.minimum(np.sum(cdf < (u_rand * cdf[..., -1])[..., None], axis=-1), n_nodes - 1)
    g = np.take_along_axis(cond.g_nodes, idx[..., None], axis=-1)[..., 0]
    frac_b = g / (1.0 + g)
    s = cond.rss + np.sum((1.0 - frac_b) * cond.r_blocks, axis=1)
    sigma2 = s / gen.chisquare(cond.dof, size=k)
    frac = frac_b[:, cond.block]
    w = frac * cond.u + np.sqrt(frac * sigma2[:, None]) * gen.standard_normal((k, p))
    b = _solve_upper(cond.chol, w) / cond.scale
    mean_c = (cond.rhs_offset - np.sum(cond.ax * b, axis=1)) / cond.a11
    c = mean_c + np.sqrt(sigma2 / cond.a11) * gen.standard_normal(k)
    return np.sqrt(sigma2), np.concatenate([b, c[:, None]], axis=1)


def family_mean_signal(
    model: TapModel, phi: ArrayLike, coef: ArrayLike, data: TapData
) -> NDArray[np.float64]:
    """The model's noise-free window at each point: shape ``(K, N)`` [m/s^2].

    Parameters
    ----------
    model : TapModel
    phi : array_like, shape ``(K, dim)``
    coef : array_like, shape ``(K, p+1)``
        Linear coefficients, offset last (:attr:`TapModel.linear_names`).
    data : TapData
    """
    x = np.atleast_2d(np.asarray(phi, dtype=float))
    b = np.atleast_2d(np.asarray(coef, dtype=float))
    s, _ = family_roots(model, x)
    k_pts = x.shape[0]
    bn, jn = data.block.shape
    mu = np.zeros((k_pts, jn, bn))
    col = 0
    for j, is_c in enumerate(model.root_is_complex):
        w = b[:, col] - 1j * b[:, col + 1] if is_c else b[:, col] + 0j
        col += 2 if is_c else 1
        zr, zj = _powers(s[:, j] * data.dt_s, data)
        u = w[:, None] * zj
        mu += u.real[:, :, None] * zr.real[:, None, :]
        mu -= u.imag[:, :, None] * zr.imag[:, None, :]
    out = mu.reshape(k_pts, -1)[:, : data.n]
    out += b[:, -1:]
    return out


def innovations(residual: ArrayLike, rho: float) -> NDArray[np.float64]:
    r"""Prewhitened residuals :math:`e_0 = \sqrt{1-\rho^2}\,r_0`, :math:`e_k = r_k-\rho r_{k-1}`.

    Independent :math:`\mathcal N(0, \sigma^2)` under the AR(1) model (``rho = 0``:
    the residuals themselves). Works on the last axis.
    """
    r = np.asarray(residual, dtype=float)
    e = np.empty_like(r)
    e[..., 0] = math.sqrt(1.0 - rho * rho) * r[..., 0]
    e[..., 1:] = r[..., 1:] - rho * r[..., :-1]
    return e
