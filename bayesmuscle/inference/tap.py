r"""The posterior of one tap: damped modes with their linear parameters integrated out.

Window
    The free oscillation starts where the tap force ends: the samples from
    :attr:`bayesmuscle.recording.Recording.free_start_index` (the first sample at or
    after ``tap_duration_s`` from the tap's onset, 15 ms by default) to the end of
    the recording. While the force acts the probe is driven, not free, so those
    samples are left out. Time in the model is measured from the first sample of the
    window, :math:`t_k = k\,\Delta`, ``k = 0 .. N-1``, :math:`\Delta = 1/f_s`
    (amplitudes and phase refer to that instant).

Model (``docs/physics.md`` sections 1 and 5)
    .. math::

        y_k = e^{-\alpha t_k}\,\bigl(b_1\cos\omega t_k + b_2 \sin\omega t_k\bigr)
              + c + \varepsilon_k, \qquad \varepsilon_k \sim \mathcal N(0, \sigma^2)

    with decay rate :math:`\alpha` [1/s], damped angular frequency
    :math:`\omega = 2\pi f` [rad/s], the cos/sin amplitudes :math:`b_1, b_2`
    [m/s^2] (amplitude :math:`A = \sqrt{b_1^2+b_2^2}`, phase
    :math:`\phi = \operatorname{atan2}(-b_2, b_1)`), offset :math:`c` [m/s^2] and
    noise sd :math:`\sigma` [m/s^2]. In matrix form :math:`y = G(\alpha,\omega)\,b +
    \varepsilon` with the ``N x 3`` basis :math:`G = [e^{-\alpha t}\cos\omega t,\;
    e^{-\alpha t}\sin\omega t,\; 1]`.

Marginalisation (Bretthorst, *Bayesian Spectrum Analysis and Parameter
Estimation*, 1988, ch. 2-3)
    The three linear parameters get a flat prior :math:`p(b) = 1` (for the pair
    :math:`(b_1, b_2)` this is uniform phase and :math:`p(A) \propto A`) and the
    noise sd Jeffreys' prior :math:`p(\sigma) = 1/\sigma`. Both integrals are
    exact:

    .. math::

        p(y \mid \alpha, \omega)
        = \int_0^\infty\!\!\int_{\mathbb R^3} \mathcal N(y \mid G b, \sigma^2 I)\,
          \frac{1}{\sigma}\, db\, d\sigma
        = \frac{\Gamma(m/2)}{2}\,(\pi R)^{-m/2}\,\lvert G^T G\rvert^{-1/2},

    :math:`m = N - 3`, :math:`R = y^T y - h^T (G^T G)^{-1} h` the residual sum of
    squares of the least-squares fit at :math:`(\alpha, \omega)`,
    :math:`h = G^T y`: a Student-t-like density in :math:`(\alpha,\omega)` that
    :func:`tap_log_marginal` evaluates. The priors on ``b`` and ``sigma`` are
    improper, so this is a likelihood of :math:`(\alpha, \omega)` up to a constant
    that does not depend on them (fine for a posterior and for hierarchical models
    built on per-tap marginals, not for Bayes factors between tap models). emcee
    then samples only two dimensions, which mixes far better than seven. The
    choice is to *marginalise*, not to profile: the profile likelihood
    :math:`R^{-N/2}` has the same mode but ignores the uncertainty of the linear
    parameters (the :math:`\lvert G^TG\rvert^{-1/2}` factor and the lost degrees
    of freedom), and the marginal is just as cheap.

    The conditionals are exact too, and are drawn once per stored draw to give the
    pointwise log-likelihood (for ``az.loo``) and the posterior predictive:

    .. math::

        \sigma^2 \mid \alpha,\omega,y \sim \text{Inv-Gamma}(m/2,\, R/2), \qquad
        b \mid \sigma,\alpha,\omega,y \sim \mathcal N(\hat b,\, \sigma^2 (G^TG)^{-1}).

Fast evaluation
    :math:`G^T G` is a sum of geometric series in :math:`z = e^{(-\alpha + i\omega)
    \Delta}`, so it is computed in closed form, :math:`\sum_{k<N} q^k =
    \operatorname{expm1}(N \log q)/\operatorname{expm1}(\log q)` with
    :math:`q \in \{e^{-2\alpha\Delta}, z^2, z\}`. The data term
    :math:`h_1 + i h_2 = \sum_k y_k z^k` is exact too: with ``k = jB + r`` and
    :math:`B \approx \sqrt N`, :math:`\sum_j (z^B)^j \sum_r y_{jB+r} z^r`, one
    ``J x B`` matrix product per batch of parameter points and ``O(sqrt N)``
    complex exponentials per point. The offset is eliminated first (Schur
    complement), which leaves a closed-form 2 x 2 solve.

Priors on :math:`(\beta, f)` (:class:`TapPrior`)
    Independent, on the physiological box: ``beta`` in [0.1, 3] (relaxed muscle
    has 1-1.6, contraction lowers it; ``docs/physics.md`` section 4) and ``f_hz`` in
    [6, 60] Hz (the frequencies the analyses admit, :data:`~bayesmuscle.recording.
    MIN_FREQUENCY_HZ` to :data:`~bayesmuscle.recording.MAX_FREQUENCY_HZ`; devices
    report 12-40 Hz). Default shape log-uniform, :math:`p(\beta, f) \propto
    1/(\beta f)`: both are positive scale quantities spanning more than a decade,
    and the log-uniform (the Jeffreys prior of a scale, truncated to the box) favours
    no scale within it; the box is the only information, weak next to one tap (the
    posterior sd of beta is about 0.0003-0.02 at 20-40 dB). ``shape="uniform"`` gives a
    flat density on the box instead. emcee samples :math:`\theta = (\ln\beta, \ln f)`
    (the log-uniform prior is flat there); with :math:`\beta = 2\pi\alpha/\omega =
    \alpha/f`, :math:`\alpha = \beta f` and :math:`\omega = 2\pi f`.

The one-mode white-noise core and the model family
    The functions above (:func:`tap_log_marginal`, :func:`tap_conditional`,
    :func:`tap_mean_signal`, :func:`tap_laplace`) are the one-mode, white-noise model
    with flat priors on the linear parameters. :func:`analyze_tap` goes further: it
    chooses the tap's model from the tap model family
    (:mod:`~bayesmuscle.inference.tap_family`: a third mode, the exact layer's
    relaxation term, baseline creep, AR(1) noise; proper priors, the linear parts under
    a hyper-g/n mixture of g-priors) by Laplace evidence
    (:mod:`~bayesmuscle.inference.tap_select`), and runs the QC checks
    (:mod:`~bayesmuscle.inference.tap_qc`). On one-mode white-noise taps the family's
    posterior of :math:`(\beta, f)` agrees with the flat-prior one to a few tenths of
    a percent of its standard deviation.

Sampling (:mod:`~bayesmuscle.inference.tap_posterior`)
    The chosen model's posterior of its nonlinear parameters is drawn from its Laplace
    approximation corrected by Pareto-smoothed importance sampling (1500 proposals of a
    multivariate Student-t, one adaptation where :math:`\hat k` is high,
    :mod:`~bayesmuscle.inference.importance`), resampled to 4 x 250 draws; where
    :math:`\hat k` or the weights' ESS fail, emcee runs instead
    (:func:`~bayesmuscle.inference.sampling.sample` with independence proposals built
    on the Laplace approximation and :data:`TAP_SAMPLER_CONFIG`). ``method`` of
    :class:`TapResult` says which; its diagnostics are the weights' ESS and k-hat, or
    emcee's ESS, R-hat and IAT.

Derived per draw
    ``beta``, ``n`` (:func:`~bayesmuscle.model.n_from_beta`), ``f_hz``,
    ``omega_n_rad_s`` :math:`= \omega/\sqrt{1-n^2}`, ``alpha_per_s``,
    ``omega_d_rad_s``, and from the conditional draws ``b_cos_m_s2``,
    ``b_sin_m_s2``, ``offset_m_s2``, ``amplitude_m_s2``, ``phase_rad``,
    ``sigma_m_s2`` (the noise's marginal sd); the chosen model's further terms
    (:data:`EXTRA_VARIABLES`).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import gammaln

from .._random import RNGLike, as_generator
from ..bounds import crb_damped_sinusoid
from ..device import DEFAULT_PROBE_MASS_KG, DeviceParameters, device_parameters
from ..errors import InputError
from ..recording import Recording
from ..vocabulary import summary_frame
from .sampling import (
    Diagnostics,
    MCMCResult,
    SamplerConfig,
    Summary,
    diagnostics_of,
    load_netcdf,
    save_netcdf,
    summarize,
    to_inference_data,
)
from .tap_data import TapData, TapPrior, tap_window
from .tap_data import block_powers as _powers
from .tap_family import FamilyPrior, TapModel
from .tap_posterior import (
    draw_phi,
    pointwise_log_likelihood,
    posterior_variables,
    predictive_draws,
    predictive_p_value,
)
from .tap_qc import TapChecks, quality_checks
from .tap_select import select_model

__all__ = [
    "SAMPLED_NAMES",
    "TAP_SAMPLER_CONFIG",
    "LinearConditional",
    "TapData",
    "TapLaplace",
    "TapPrior",
    "TapResult",
    "analyze_tap",
    "load_tap_result",
    "save_tap_result",
    "tap_conditional",
    "tap_laplace",
    "tap_log_marginal",
    "tap_log_posterior",
    "tap_mean_signal",
]

_TWO_PI = 2.0 * math.pi
#: Names of the two sampled coordinates, :math:`(\ln\beta, \ln f)`.
SAMPLED_NAMES = ("log_beta", "log_f_hz")

#: Default emcee settings for one tap (:class:`~bayesmuscle.inference.sampling.SamplerConfig`).
#: Walkers start from the Laplace approximation at the mode, so a short warm-up
#: suffices; 4 independent ensembles give R-hat; kept steps are extended by the
#: wrapper (doubling, up to ``max_steps``) until ESS, R-hat and IAT pass.
TAP_SAMPLER_CONFIG = SamplerConfig(
    n_walkers=8,
    n_ensembles=4,
    n_warmup=20,
    n_steps=150,
    max_steps=600,
    n_keep=1024,
    min_ess=400.0,
    rhat_max=1.01,
    iat_factor=50.0,
    moves="independence",
    progress=None,
    min_draws_per_chain=20,
)


def _reduced(alpha: NDArray, omega: NDArray, data: TapData):
    r"""Offset-eliminated 2 x 2 normal equations at flat arrays of (alpha, omega).

    Returns ``(a11, a12, a22, det, r1, r2, m1, m2)``: the Schur complement
    :math:`A = M_2 - m m^T / N` of the offset in :math:`G^T G`, its determinant,
    the centred data term :math:`r = h_2 - m \bar y` and :math:`m = (\sum
    e^{-\alpha t}\cos\omega t, \sum e^{-\alpha t}\sin\omega t)`.
    """
    n = data.n
    s = (-alpha + 1j * omega) * data.dt_s
    zr, zj = _powers(s, data)
    hz = np.sum(zj * (zr @ data.block), axis=1)  # sum_k y_k z^k
    # geometric sums sum_{k<N} q^k = expm1(N ln q) / expm1(ln q), q = |z|^2, z^2, z
    ln_q = np.stack([2.0 * s.real + 0j, 2.0 * s, s])
    den = np.expm1(ln_q)
    geo = np.divide(np.expm1(n * ln_q), den, out=np.full_like(den, n), where=den != 0)
    g1, g2, g3 = geo[0].real, geo[1], geo[2]
    m1, m2 = g3.real, g3.imag
    a11 = 0.5 * (g1 + g2.real) - m1 * m1 / n
    a22 = 0.5 * (g1 - g2.real) - m2 * m2 / n
    a12 = 0.5 * g2.imag - m1 * m2 / n
    ybar = data.y_sum / n
    r1 = hz.real - m1 * ybar
    r2 = hz.imag - m2 * ybar
    return a11, a12, a22, a11 * a22 - a12 * a12, r1, r2, m1, m2


def tap_log_marginal(
    alpha_per_s: ArrayLike, omega_d_rad_s: ArrayLike, data: TapData
) -> NDArray[np.float64]:
    r"""Log marginal likelihood of one tap's decay rate and damped frequency.

    .. math::

        \ln p(y\mid\alpha,\omega) = \ln\Gamma(m/2) - \ln 2 - \frac m2 \ln(\pi R)
        - \frac12 \ln\lvert G^T G\rvert, \qquad m = N - 3,

    the amplitudes, phase and offset (flat prior) and the noise sd (Jeffreys)
    integrated out exactly (module docstring).

    Parameters
    ----------
    alpha_per_s : array_like
        Decay rates :math:`\alpha` [1/s] (any shape, broadcast with ``omega_d_rad_s``).
    omega_d_rad_s : array_like
        Damped angular frequencies :math:`\omega` [rad/s], ``0 < omega < pi fs``.
    data : TapData

    Returns
    -------
    numpy.ndarray
        Log marginal likelihood (up to a constant independent of the parameters),
        the broadcast shape; ``-inf`` where the basis is degenerate.
    """
    a, w = np.broadcast_arrays(
        np.asarray(alpha_per_s, dtype=float), np.asarray(omega_d_rad_s, dtype=float)
    )
    shape = a.shape
    a, w = a.ravel(), w.ravel()
    out = np.full(a.size, -np.inf)
    ok = np.isfinite(a) & np.isfinite(w) & (w > 0) & (w * data.dt_s < math.pi)
    ok &= np.abs(a) * data.dt_s * data.n < 700.0
    if ok.any():
        a11, a12, a22, det, r1, r2, _, _ = _reduced(a[ok], w[ok], data)
        n = data.n
        m = n - 3
        quad = np.zeros_like(det)
        good = det > 0
        quad[good] = (a22 * r1 * r1 - 2 * a12 * r1 * r2 + a11 * r2 * r2)[good] / det[good]
        rss = data.yy - data.y_sum**2 / n - quad
        good &= rss > 0
        val = np.full(det.shape, -np.inf)
        const = gammaln(0.5 * m) - math.log(2.0) - 0.5 * m * math.log(math.pi)
        val[good] = const - 0.5 * m * np.log(rss[good]) - 0.5 * (math.log(n) + np.log(det[good]))
        out[ok] = val
    return out.reshape(shape)


class LinearConditional(NamedTuple):
    r"""The linear part of the model given ``(alpha, omega)``.

    Attributes
    ----------
    coef : numpy.ndarray
        Least-squares coefficients :math:`\hat b = (b_1, b_2, c)` [m/s^2], ``(..., 3)``.
    cov_unscaled : numpy.ndarray
        :math:`(G^T G)^{-1}`, ``(..., 3, 3)``; times :math:`\sigma^2` it is the
        conditional covariance of ``b``.
    rss : numpy.ndarray
        Residual sum of squares ``R`` [m^2/s^4], ``(...)``.
    dof : int
        ``m = N - 3``: :math:`\sigma^2 \mid \cdot \sim \text{Inv-Gamma}(m/2, R/2)`.
    """

    coef: NDArray[np.float64]
    cov_unscaled: NDArray[np.float64]
    rss: NDArray[np.float64]
    dof: int


def tap_conditional(
    alpha_per_s: ArrayLike, omega_d_rad_s: ArrayLike, data: TapData
) -> LinearConditional:
    """Least-squares coefficients, their unscaled covariance and the RSS at ``(alpha, omega)``.

    Parameters
    ----------
    alpha_per_s, omega_d_rad_s : array_like
        Decay rates [1/s] and damped angular frequencies [rad/s] (broadcast).
    data : TapData

    Returns
    -------
    LinearConditional
    """
    a, w = np.broadcast_arrays(
        np.asarray(alpha_per_s, dtype=float), np.asarray(omega_d_rad_s, dtype=float)
    )
    shape = a.shape
    a11, a12, a22, det, r1, r2, m1, m2 = _reduced(a.ravel(), w.ravel(), data)
    n = data.n
    i11, i22, i12 = a22 / det, a11 / det, -a12 / det  # A^{-1}
    x1 = i11 * r1 + i12 * r2
    x2 = i12 * r1 + i22 * r2
    c = (data.y_sum - m1 * x1 - m2 * x2) / n
    quad = r1 * x1 + r2 * x2
    rss = data.yy - data.y_sum**2 / n - quad
    # (G^T G)^{-1} by blocks: [[A^-1, -A^-1 m / N], [., 1/N + m^T A^-1 m / N^2]]
    v1 = (i11 * m1 + i12 * m2) / n
    v2 = (i12 * m1 + i22 * m2) / n
    vcc = 1.0 / n + (m1 * v1 + m2 * v2) / n
    cov = np.empty((a11.size, 3, 3))
    cov[:, 0, 0], cov[:, 1, 1], cov[:, 2, 2] = i11, i22, vcc
    cov[:, 0, 1] = cov[:, 1, 0] = i12
    cov[:, 0, 2] = cov[:, 2, 0] = -v1
    cov[:, 1, 2] = cov[:, 2, 1] = -v2
    coef = np.stack([x1, x2, c], axis=-1)
    return LinearConditional(
        coef.reshape(*shape, 3), cov.reshape(*shape, 3, 3), rss.reshape(shape), n - 3
    )


def tap_mean_signal(
    alpha_per_s: ArrayLike, omega_d_rad_s: ArrayLike, coef: ArrayLike, data: TapData
) -> NDArray[np.float64]:
    r"""Model acceleration :math:`e^{-\alpha t_k}(b_1\cos\omega t_k + b_2\sin\omega t_k) + c`.

    Parameters
    ----------
    alpha_per_s, omega_d_rad_s : array_like, shape ``(K,)``
        Decay rates [1/s] and damped angular frequencies [rad/s].
    coef : array_like, shape ``(K, 3)``
        ``(b_1, b_2, c)`` [m/s^2].
    data : TapData

    Returns
    -------
    numpy.ndarray
        Shape ``(K, N)`` [m/s^2], time from the window's first sample.
    """
    a = np.atleast_1d(np.asarray(alpha_per_s, dtype=float))
    w = np.atleast_1d(np.asarray(omega_d_rad_s, dtype=float))
    b = np.asarray(coef, dtype=float).reshape(a.size, 3)
    zr, zj = _powers((-a + 1j * w) * data.dt_s, data)
    u = (b[:, 0] - 1j * b[:, 1])[:, None] * zj  # (K, J): coefficient times (z^B)^j
    mu = u.real[:, :, None] * zr.real[:, None, :]
    mu -= u.imag[:, :, None] * zr.imag[:, None, :]
    mu = mu.reshape(a.size, -1)[:, : data.n]
    mu += b[:, 2:3]
    return mu


# ---------------------------------------------------------------------------
# the posterior of one tap
# ---------------------------------------------------------------------------


def _params(theta: NDArray) -> tuple[NDArray, NDArray]:
    """``(alpha [1/s], omega [rad/s])`` from ``theta = (ln beta, ln f_hz)``."""
    beta = np.exp(theta[..., 0])
    f = np.exp(theta[..., 1])
    return beta * f, _TWO_PI * f


def _grid_seeds(log_prob, prior: TapPrior, n_beta: int = 12, d_log_f: float = 0.01):
    """The two best local maxima over ``ln f`` of a coarse grid over the prior box.

    Returns the seeds (at most two rows of ``theta``) and the grid spacing in
    ``(ln beta, ln f)``. The spacing in ``ln f`` (0.01) resolves the narrowest
    likelihood peak, whose half-width in ``ln f`` is about ``beta / (2 pi)`` (0.016
    at beta = 0.1).
    """
    lb = prior.log_bounds
    lbeta = np.linspace(lb[0, 0], lb[1, 0], n_beta + 2)[1:-1]
    n_f = max(8, math.ceil((lb[1, 1] - lb[0, 1]) / d_log_f))
    lf = np.linspace(lb[0, 1], lb[1, 1], n_f + 2)[1:-1]
    grid = np.stack(np.meshgrid(lbeta, lf, indexing="ij"), -1)  # (n_beta, n_f, 2)
    lp = log_prob(grid.reshape(-1, 2)).reshape(n_beta, n_f)
    best_beta = np.argmax(lp, axis=0)
    profile = lp[best_beta, np.arange(n_f)]
    padded = np.concatenate(([-np.inf], profile, [-np.inf]))
    peaks = np.flatnonzero((profile >= padded[:-2]) & (profile >= padded[2:]))
    peaks = peaks[np.argsort(profile[peaks])[::-1][:2]]
    spacing = np.array([lbeta[1] - lbeta[0], lf[1] - lf[0]])
    return grid[best_beta[peaks], peaks], spacing


_STENCIL = np.stack(np.meshgrid(np.arange(-2, 3), np.arange(-2, 3), indexing="ij"), -1)
_STENCIL = _STENCIL.reshape(-1, 2).astype(float)


def _refine_mode(
    log_prob, x0: NDArray, h0: NDArray, h_min: NDArray, bounds: NDArray
) -> tuple[NDArray, float]:
    """Vectorised pattern search: best of a 5 x 5 stencil, halving it when the centre wins.

    Starts with steps ``h0`` and stops when they are below ``h_min`` (a fraction
    of the Laplace standard deviations) or after 80 stencils.
    """
    x = np.asarray(x0, dtype=float)
    fx = float(log_prob(x[None])[0])
    h = np.asarray(h0, dtype=float).copy()
    for _ in range(80):
        pts = np.clip(x + _STENCIL * h, bounds[0], bounds[1])
        f = log_prob(pts)
        k = int(np.argmax(f))
        if f[k] > fx:
            x, fx = pts[k], float(f[k])
            if np.all(np.abs(_STENCIL[k]) <= 1):
                h = h * 0.5
        else:
            h = h * 0.5
        if np.all(h < h_min):
            break
    return x, fx


def _find_mode(
    log_prob, data: TapData, prior: TapPrior, device: DeviceParameters | None
) -> NDArray[np.float64]:
    """Posterior mode of theta: the best of the device's and the grid's seeds, refined.

    Seeds: ``(ln D, ln F_peak_hz)`` and ``(ln D, ln F_hz)`` of the device-style
    parameters (if available), and the two best local maxima of the coarse grid of
    :func:`_grid_seeds`. Each is refined by :func:`_refine_mode` (initial steps two
    Laplace standard deviations for device seeds, half the grid spacing for grid
    seeds, down to 0.05 of them); the highest log posterior wins.
    """
    lb = prior.log_bounds

    def laplace_sd(x: NDArray) -> NDArray:
        return np.sqrt(np.diag(_laplace_cov(x, data)))

    cands: list[tuple[NDArray, NDArray, NDArray]] = []  # seed, Laplace sd, first steps
    if device is not None:
        for f in (device.F_peak_hz, device.F_hz):
            if math.isfinite(device.D) and device.D > 0 and math.isfinite(f) and f > 0:
                x = np.clip([math.log(device.D), math.log(f)], lb[0], lb[1])
                sd = laplace_sd(x)
                cands.append((x, sd, 2.0 * sd))
    grid, spacing = _grid_seeds(log_prob, prior)
    cands += [(x, laplace_sd(x), 0.5 * spacing) for x in grid]
    best, best_lp = cands[0][0], -np.inf
    for x0, sd, h0 in cands:
        h_min = 0.05 * sd
        x, lp = _refine_mode(log_prob, x0, np.maximum(h0, h_min), h_min, lb)
        if lp > best_lp:
            best, best_lp = x, lp
    return best


def _laplace_cov(theta: NDArray, data: TapData) -> NDArray[np.float64]:
    """Gaussian approximation of the posterior of theta at the mode (Fisher information).

    The ``(alpha, omega)`` block of the inverse Fisher matrix of
    :func:`bayesmuscle.bounds.crb_damped_sinusoid` (fitted amplitude, phase, noise
    sd) mapped to ``(ln beta, ln f)`` with the Jacobian
    ``[[1/alpha, -1/omega], [0, 1/omega]]``.
    """
    a_, w_ = _params(np.asarray(theta, dtype=float))
    a, w = float(a_), float(w_)
    cond = tap_conditional(a, w, data)
    b1, b2, _ = cond.coef
    sigma = math.sqrt(max(float(cond.rss), 1e-300) / cond.dof)
    amp = math.hypot(b1, b2)
    try:
        crb = crb_damped_sinusoid(
            data.time_s,
            amplitude=amp,
            alpha_per_s=a,
            omega_rad_s=w,
            phase_rad=math.atan2(-b2, b1),
            noise_sd=sigma,
        )
        c = crb.covariance[1:3, 1:3]
        jac = np.array([[1.0 / a, -1.0 / w], [0.0, 1.0 / w]])
        cov = jac @ c @ jac.T
        np.linalg.cholesky(cov)
    except (ValueError, np.linalg.LinAlgError):
        cov = np.diag([0.05**2, 0.01**2])
    return cov


class TapLaplace(NamedTuple):
    r"""The Laplace approximation of one tap's posterior in :math:`\theta = (\ln\beta, \ln f)`.

    Attributes
    ----------
    theta : numpy.ndarray
        Posterior mode :math:`(\ln\beta, \ln f)` (``f`` in Hz), shape ``(2,)``.
    cov : numpy.ndarray
        Covariance of :math:`\theta` at the mode (inverse Fisher information),
        shape ``(2, 2)``.
    data : TapData
        The window analysed.
    device : DeviceParameters or None
        Device-style parameters (``None`` if they could not be computed).
    prior : TapPrior
        The prior whose box the mode was searched in.
    """

    theta: NDArray[np.float64]
    cov: NDArray[np.float64]
    data: TapData
    device: DeviceParameters | None
    prior: TapPrior

    @property
    def beta(self) -> float:
        """Decrement at the mode (dimensionless)."""
        return float(math.exp(self.theta[0]))

    @property
    def f_hz(self) -> float:
        """Damped frequency at the mode [Hz]."""
        return float(math.exp(self.theta[1]))


def tap_log_posterior(data: TapData, prior: TapPrior):
    r"""The vectorised log posterior density of :math:`\theta = (\ln\beta, \ln f)`.

    :math:`\ln p(\theta \mid y) = \ln p(\theta) + \ln p(y \mid \alpha = \beta f,
    \omega = 2\pi f)` + const (:meth:`TapPrior.log_density_theta` and
    :func:`tap_log_marginal`).

    Parameters
    ----------
    data : TapData
    prior : TapPrior

    Returns
    -------
    callable
        ``log_prob(theta[k, 2]) -> array[k]``, ``-inf`` outside the prior box.
    """
    lb = prior.log_bounds

    def log_prob(theta: NDArray) -> NDArray:
        theta = np.atleast_2d(theta)
        inside = np.all((theta >= lb[0]) & (theta <= lb[1]), axis=1)
        if inside.all():
            return prior.log_density_theta(theta) + tap_log_marginal(*_params(theta), data)
        lp = prior.log_density_theta(theta)
        if inside.any():
            lp[inside] += tap_log_marginal(*_params(theta[inside]), data)
        return lp

    return log_prob


def tap_laplace(
    recording: Recording,
    *,
    prior: TapPrior | None = None,
    m_probe_kg: float = DEFAULT_PROBE_MASS_KG,
) -> TapLaplace:
    """Mode and Laplace covariance of one tap's posterior (no sampling).

    Checks the recording, computes the device-style parameters, finds the mode
    (:func:`_find_mode`: device seeds and a coarse grid, each refined by a pattern
    search) and takes the inverse Fisher information there (:func:`_laplace_cov`).
    The starting point of :func:`analyze_tap`, and a cheap per-tap summary for
    hierarchical models.

    Parameters
    ----------
    recording : Recording
    prior : TapPrior, optional
        Default ``TapPrior()``.
    m_probe_kg : float, default 0.039
        Probe mass for the device's stiffness S [kg].

    Returns
    -------
    TapLaplace

    Raises
    ------
    InputError
        If the recording cannot be analysed as a tap (too short, flat, clipped,
        sampled too slowly for the prior's frequencies).
    """
    prior = prior or TapPrior()
    data = tap_window(recording, prior)
    try:
        device = device_parameters(recording, m_probe_kg=m_probe_kg)
    except InputError:
        device = None
    mode = _find_mode(tap_log_posterior(data, prior), data, prior, device)
    return TapLaplace(mode, _laplace_cov(mode, data), data, device, prior)


#: Posterior variables beyond mode 1's, summarised in the JSON ``extra`` object when present.
EXTRA_VARIABLES = (
    "rho_noise",
    "f3_hz",
    "omega_n3_rad_s",
    "alpha3_per_s",
    "amplitude3_m_s2",
    "relaxation_rate_per_s",
    "relaxation_amplitude_m_s2",
    "creep_rate_per_s",
    "creep_amplitude_m_s2",
)
_ONE_MODE = TapModel().descriptor


#: Keys of the ``device`` and ``diagnostics`` objects of ``bayesmuscle taps --json``.
_TAP_DEVICE_KEYS = ("F_hz", "D", "S_n_per_m", "R_ms", "C")
_TAP_DIAGNOSTIC_KEYS = ("ess_bulk_min", "rhat_max", "converged")


class TapResult(NamedTuple):
    """The posterior of one tap.

    Attributes
    ----------
    idata : arviz.InferenceData
        Groups ``posterior`` (``beta``, ``n``, ``f_hz``, ``omega_n_rad_s``,
        ``alpha_per_s``, ``omega_d_rad_s``, ``b_cos_m_s2``, ``b_sin_m_s2``,
        ``offset_m_s2``, ``amplitude_m_s2``, ``phase_rad``, ``sigma_m_s2``, and those of
        :data:`EXTRA_VARIABLES` the tap's model has), ``sample_stats``,
        ``log_likelihood`` (``acceleration_m_s2`` per window sample, when computed),
        ``posterior_predictive`` (optional), ``observed_data`` and ``constant_data``
        (``time_s``, model time of the window).
    device : DeviceParameters or None
        Device-style parameters (``None`` if they could not be computed).
    beta, n, f_hz, omega_n_rad_s, alpha_per_s : Summary
        Posterior summaries (mean, sd, 95 % HDI) of mode 1.
    diagnostics : Diagnostics
        Diagnostics of the draws (importance sampling: the weights' ESS and k-hat;
        emcee: ESS, R-hat, IAT).
    prior : TapPrior
    source : str or None
    tap_model : str
        The tap model chosen (:attr:`~bayesmuscle.inference.tap_family.TapModel.descriptor`).
    checks : TapChecks or None
        QC flags with reasons and the residual checks.
    method : str
        ``"psis"`` (Laplace corrected by importance sampling) or ``"emcee"``.
    khat : float
        Pareto k-hat of the importance weights (``nan`` if not run).
    models_tried : tuple of (str, float)
        Models fitted during the selection and their log evidences.
    """

    idata: Any
    device: DeviceParameters | None
    beta: Summary
    n: Summary
    f_hz: Summary
    omega_n_rad_s: Summary
    alpha_per_s: Summary
    diagnostics: Diagnostics
    prior: TapPrior
    source: str | None
    tap_model: str = _ONE_MODE
    checks: TapChecks | None = None
    method: str = "emcee"
    khat: float = math.nan
    models_tried: tuple[tuple[str, float], ...] = ()

    @property
    def converged(self) -> bool:
        """Whether the run met every convergence criterion."""
        return bool(self.diagnostics.converged)

    @property
    def flags(self) -> tuple[str, ...]:
        """QC flags of the tap (empty if none)."""
        return () if self.checks is None else self.checks.flags

    def extra(self) -> dict[str, Summary]:
        """Summaries of the :data:`EXTRA_VARIABLES` the posterior holds."""
        post = self.idata.posterior
        return {k: summarize(np.asarray(post[k])) for k in EXTRA_VARIABLES if k in post}

    def summary(self):
        """The posterior summaries as a table (:func:`~bayesmuscle.vocabulary.summary_frame`).

        Returns
        -------
        pandas.DataFrame
            Rows ``beta``, ``n`` (dimensionless), ``f_hz`` [Hz], ``omega_n_rad_s``
            [rad/s], ``alpha_per_s`` [1/s] and the further coordinates of the tap
            model (:meth:`extra`); columns ``mean``, ``sd``, ``hdi95_low``,
            ``hdi95_high``.
        """
        names = ("beta", "n", "f_hz", "omega_n_rad_s", "alpha_per_s")
        return summary_frame({n: getattr(self, n) for n in names} | self.extra())

    def to_dict(self) -> dict[str, Any]:
        """The CLI's JSON object (without ``file``): device, SUMMARYs, diagnostics, model, QC."""
        # the objects' own JSON, cut to the keys of the tap contract
        dev = self.device.to_dict() if self.device is not None else {}
        diag = self.diagnostics.to_dict()
        out: dict[str, Any] = {
            "device": {k: dev.get(k) for k in _TAP_DEVICE_KEYS},
            "beta": self.beta.to_dict(),
            "n": self.n.to_dict(),
            "f_hz": self.f_hz.to_dict(),
            "diagnostics": {k: diag[k] for k in _TAP_DIAGNOSTIC_KEYS},
            "tap_model": self.tap_model,
            "posterior_method": {
                "method": self.method,
                "khat": None if not math.isfinite(self.khat) else float(self.khat),
            },
            "extra": {k: v.to_dict() for k, v in self.extra().items()},
            "models_tried": [
                {"tap_model": m, "log_evidence": float(e) if math.isfinite(e) else None}
                for m, e in self.models_tried
            ],
        }
        if self.checks is not None:
            chk = self.checks.to_dict()
            out["qc"] = {"flags": chk.pop("flags"), "reasons": chk.pop("reasons")}
            out["residual_checks"] = chk
        return out


def _summaries(post) -> dict[str, Summary]:
    return {
        name: summarize(np.asarray(post[name]))
        for name in ("beta", "n", "f_hz", "omega_n_rad_s", "alpha_per_s")
    }


def analyze_tap(
    recording: Recording,
    *,
    prior: TapPrior | None = None,
    config: SamplerConfig | None = None,
    m_probe_kg: float = DEFAULT_PROBE_MASS_KG,
    pointwise: bool = True,
    predictive: bool = False,
    rng: RNGLike = None,
    warn: bool = True,
    method: str = "auto",
    family: bool = True,
) -> TapResult:
    r"""The posterior of one tap under its chosen model (module docstring).

    Steps: check the recording (:func:`~bayesmuscle.recording.check_tap`); compute the
    device-style parameters; choose the tap's model from the family by its Laplace
    evidence (:func:`~bayesmuscle.inference.tap_select.select_model`); run the QC
    checks (:func:`~bayesmuscle.inference.tap_qc.quality_checks`); draw the nonlinear
    parameters from the Laplace approximation corrected by Pareto-smoothed importance
    sampling, falling back to emcee where k-hat or the ESS say so
    (:func:`~bayesmuscle.inference.tap_posterior.draw_phi`); draw the linear
    parameters, ``g`` and the noise exactly given each draw; compute the posterior
    predictive p-value; build the InferenceData.

    Parameters
    ----------
    recording : Recording
        One tap, time from the tap's onset (``tap_duration_s`` sets the window).
    prior : TapPrior, optional
        Default ``TapPrior()`` (beta in [0.1, 3], f in [6, 60] Hz, log-uniform).
    config : SamplerConfig, optional
        Default :data:`TAP_SAMPLER_CONFIG` (the emcee fallback; its ``min_ess`` also
        applies to the importance draws).
    m_probe_kg : float, default 0.039
        Probe mass for the device's stiffness S [kg].
    pointwise : bool, default True
        Store the pointwise log-likelihood group (``N`` values per draw) for ``az.loo``.
    predictive : bool, default False
        Store posterior-predictive replicates of the window (``N`` per draw).
    rng : numpy.random.Generator, int or None
        Source of all randomness (proposals, resampling, emcee, conditional draws).
    warn : bool, default True
        Issue a :class:`~bayesmuscle.errors.ConvergenceWarning` if not converged
        (the result's ``diagnostics.converged`` is ``False`` either way).
    method : {"auto", "psis", "emcee"}, default "auto"
        How the nonlinear parameters are drawn.
    family : bool, default True
        Choose the model from the family; ``False``: the one-mode white-noise model.

    Returns
    -------
    TapResult

    Raises
    ------
    InputError
        If the recording cannot be analysed as a tap (too short, flat, clipped,
        sampled too slowly for the prior's frequencies).
    """
    prior = prior or TapPrior()
    cfg = config or TAP_SAMPLER_CONFIG
    gen = as_generator(rng)
    data = tap_window(recording, prior)
    try:
        device = device_parameters(recording, m_probe_kg=m_probe_kg)
    except InputError:
        device = None
    fprior = FamilyPrior(mode1=prior)
    selection = select_model(data, fprior, family=family)
    fit = selection.fit
    checks = quality_checks(data, fit)
    where = recording.source or "recording"
    result, used, khat = draw_phi(
        fit, data, fprior, cfg, gen, method=method, label=f"tap {where}", warn=warn
    )
    post, internals = posterior_variables(fit.model, result.samples, data, gen)
    checks = checks._replace(ppp=predictive_p_value(fit.model, internals, data, gen))
    idata = _build_idata(
        result,
        post,
        internals,
        fit.model,
        data,
        prior,
        device,
        gen,
        pointwise,
        predictive,
        {"posterior_method": used, "khat": khat, "checks": checks, "tried": selection.tried},
    )
    return TapResult(
        idata,
        device,
        **_summaries(idata.posterior),
        diagnostics=result.diagnostics,
        prior=prior,
        source=recording.source,
        tap_model=fit.model.descriptor,
        checks=checks,
        method=used,
        khat=khat,
        models_tried=selection.tried,
    )


def _build_idata(
    result: MCMCResult,
    post: dict[str, NDArray],
    internals: dict[str, NDArray],
    model: TapModel,
    data: TapData,
    prior: TapPrior,
    device: DeviceParameters | None,
    gen: np.random.Generator,
    pointwise: bool,
    predictive: bool,
    extra: dict[str, Any],
):
    shape = result.samples.shape[:2]
    log_lik = pp = None
    if pointwise:
        ll = pointwise_log_likelihood(model, internals, data)
        log_lik = {"acceleration_m_s2": ll.reshape(*shape, data.n)}
    if predictive:
        rep = predictive_draws(model, internals, data, gen)
        pp = {"acceleration_m_s2": rep.reshape(*shape, data.n)}
    checks: TapChecks = extra["checks"]
    khat = extra["khat"]
    attrs = {
        "model": "bayesmuscle.inference.tap",
        "prior": json.dumps(prior.to_dict()),
        "device": json.dumps(device._asdict() if device is not None else None),
        "source": data.source or "",
        "window_start_s": data.t_start_s,
        "dt_s": data.dt_s,
        "tap_model": model.descriptor,
        "posterior_method": extra["posterior_method"],
        "khat": float(khat),
        "qc": json.dumps(checks.to_dict()),
        "models_tried": json.dumps(
            [[m, e if math.isfinite(e) else None] for m, e in extra["tried"]]
        ),
    }
    if extra["posterior_method"] == "psis":
        attrs["inference_library"] = "bayesmuscle.inference.importance (PSIS)"
    return to_inference_data(
        result,
        transform=lambda _samples: post,
        log_likelihood=log_lik,
        posterior_predictive=pp,
        observed_data={"acceleration_m_s2": np.asarray(data.acceleration_m_s2)},
        constant_data={"time_s": data.time_s},
        dims={"acceleration_m_s2": ["sample"], "time_s": ["sample"]},
        coords={"sample": np.arange(data.n)},
        attrs=attrs,
    )


def save_tap_result(result: TapResult, path: str | os.PathLike[str]) -> Path:
    """Save a :class:`TapResult` as netCDF (:func:`~bayesmuscle.inference.sampling.save_netcdf`).

    The device parameters, the prior, the tap model and the QC travel in the
    posterior's attributes.
    """
    return save_netcdf(result.idata, path)


def load_tap_result(path: str | os.PathLike[str]) -> TapResult:
    """Load a :class:`TapResult` saved by :func:`save_tap_result`.

    Raises
    ------
    InputError
        If the file is missing, unreadable or not a tap result.
    """
    idata = load_netcdf(path)
    attrs = idata.posterior.attrs
    if attrs.get("model") != "bayesmuscle.inference.tap":
        raise InputError(str(path), "is not a one-tap result", "give a file saved by taps")
    dev = json.loads(attrs.get("device", "null"))
    device = DeviceParameters(**dev) if dev else None
    prior = TapPrior.from_dict(json.loads(attrs["prior"]))
    source = attrs.get("source") or None
    qc = json.loads(attrs.get("qc", "null"))
    checks = None
    if qc is not None:
        checks = TapChecks(
            tuple(qc["flags"]),
            tuple(qc["reasons"]),
            int(qc["n_positive_peaks"]),
            float(qc["snr_db"]),
            float(qc["ljung_box_q"]),
            float(qc["ljung_box_p"]),
            int(qc["ljung_box_lags"]),
            float(qc["max_abs_z"]),
            qc.get("ppp"),
        )
    khat = float(attrs.get("khat", math.nan))
    tried = tuple(
        (str(m), math.nan if e is None else float(e))
        for m, e in json.loads(attrs.get("models_tried", "[]"))
    )
    return TapResult(
        idata,
        device,
        **_summaries(idata.posterior),
        diagnostics=diagnostics_of(idata),
        prior=prior,
        source=source,
        tap_model=str(attrs.get("tap_model", _ONE_MODE)),
        checks=checks,
        method=str(attrs.get("posterior_method", "emcee")),
        khat=khat,
        models_tried=tried,
    )
