r"""Draws of one tap's posterior under its chosen model, and what is derived from them.

The nonlinear parameters :math:`\phi` of the tap's model (:mod:`~bayesmuscle.inference.
tap_family`) are drawn by the Laplace approximation corrected by Pareto-smoothed
importance sampling (:func:`~bayesmuscle.inference.importance.laplace_importance`),
or by emcee (:func:`~bayesmuscle.inference.sampling.sample`) where :math:`\hat k`
says the correction is unreliable (:func:`draw_phi`). Given each draw the linear
parameters, ``g`` and the noise are drawn exactly from their conditionals
(:func:`~bayesmuscle.inference.tap_family.draw_linear`), which gives the posterior
variables of :func:`posterior_variables`:

``beta``, ``n``, ``f_hz``, ``omega_n_rad_s``, ``alpha_per_s``, ``omega_d_rad_s`` (mode 1),
``b_cos_m_s2``, ``b_sin_m_s2``, ``offset_m_s2``, ``amplitude_m_s2``, ``phase_rad``,
``sigma_m_s2`` (the noise's marginal sd, :math:`\sigma/\sqrt{1-\rho^2}`), and as the model
has them ``rho_noise``, ``f3_hz``, ``omega_n3_rad_s``, ``alpha3_per_s``,
``amplitude3_m_s2``, ``relaxation_rate_per_s``, ``relaxation_amplitude_m_s2``,
``creep_rate_per_s``, ``creep_amplitude_m_s2``.

Pointwise log-likelihood (computed only when asked)
    The AR(1) factorisation :math:`\ln p(y\mid\theta) = \sum_k \ln p(y_k \mid y_{k-1},
    \theta)`: the innovation :math:`e_k` of each sample is :math:`\mathcal N(0,\sigma^2)`
    (``e_0`` with variance :math:`\sigma^2/(1-\rho^2)`); white noise is the case
    :math:`\rho = 0`. Their sum is the joint log-likelihood.

Posterior predictive check (:func:`predictive_p_value`)
    Replicates :math:`y^{rep} = \mu_\theta + \varepsilon^{rep}` with AR(1) noise of the
    draw's :math:`(\rho, \sigma)`; discrepancy :math:`T(y, \theta)` the Ljung-Box
    statistic of the innovations of :math:`y - \mu_\theta` (lags 1-20);
    :math:`p = P(T(y^{rep},\theta) \ge T(y,\theta) \mid y)`. Small values say the
    model leaves structure in the residuals (a term it lacks, a spoiled tap).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..errors import ConvergenceWarning
from .importance import adaptive_importance, systematic_resample
from .sampling import Diagnostics, MCMCResult, SamplerConfig, boundary_pileup, sample
from .tap_data import TapData
from .tap_family import FamilyPrior, TapModel, family_roots
from .tap_linear import draw_linear, family_conditional, family_mean_signal
from .tap_qc import LB_LAGS, ljung_box
from .tap_select import ModelFit, log_posterior_function

__all__ = [
    "N_KEEP",
    "N_PROPOSAL",
    "draw_phi",
    "pointwise_log_likelihood",
    "posterior_variables",
    "predictive_draws",
    "predictive_p_value",
]

_TWO_PI = 2.0 * math.pi
#: Proposal draws of the importance-sampling correction.
N_PROPOSAL = 1500
#: Draws kept (4 chains of 250) after resampling.
N_KEEP = 1000
_N_CHAINS = 4


def _psis_diagnostics(
    khat: float, threshold: float, ess: float, n_kept: int, chains: NDArray, min_ess: float
) -> Diagnostics:
    from .sampling import arviz

    az = arviz()
    rhat = float(np.max([az.rhat(chains[..., j]) for j in range(chains.shape[-1])]))
    ess_eff = float(min(ess, n_kept))
    reasons = []
    if not khat <= threshold:
        reasons.append(f"Pareto k-hat {khat:.2f} > {threshold:.2f}")
    if not ess_eff >= min_ess:
        reasons.append(f"importance ESS {ess_eff:.0f} < {min_ess:.0f}")
    return Diagnostics(ess_eff, ess_eff, rhat, 1.0, N_PROPOSAL, not reasons, tuple(reasons))


def draw_phi(
    fit: ModelFit,
    data: TapData,
    prior: FamilyPrior,
    config: SamplerConfig,
    gen: np.random.Generator,
    *,
    method: str = "auto",
    label: str = "tap",
    warn: bool = True,
) -> tuple[MCMCResult, str, float]:
    r"""Posterior draws of :math:`\phi` (module docstring): PSIS-corrected Laplace or emcee.

    Parameters
    ----------
    fit : ModelFit
        The chosen model's Laplace approximation.
    data : TapData
    prior : FamilyPrior
    config : SamplerConfig
        For the emcee fallback (and ``min_ess`` of the importance draws).
    gen : numpy.random.Generator
    method : {"auto", "psis", "emcee"}
        ``"auto"``: importance sampling, emcee where k-hat or the ESS fail.
    label : str
    warn : bool

    Returns
    -------
    MCMCResult, str, float
        The draws as chains (``(4, 250, d)`` for importance draws), the method used and
        the importance k-hat (``nan`` if importance sampling was not run).
    """
    if method not in ("auto", "psis", "emcee"):
        raise ValueError("method must be 'auto', 'psis' or 'emcee'")
    log_prob = log_posterior_function(fit.model, data, prior)
    names = fit.model.names
    khat = math.nan
    box = prior.bounds(fit.model, data.dt_s)
    if method in ("auto", "psis"):
        imp = adaptive_importance(log_prob, fit.phi, fit.cov, N_PROPOSAL, gen)
        khat = imp.khat
        usable = imp.reliable and imp.ess >= config.min_ess
        if usable or method == "psis":
            idx = systematic_resample(imp.log_weights, N_KEEP, gen)
            chains = imp.draws[idx].reshape(_N_CHAINS, -1, len(names))
            lp = imp.log_target[idx].reshape(_N_CHAINS, -1)
            diag = _psis_diagnostics(
                imp.khat, imp.threshold, imp.ess, N_KEEP, chains, config.min_ess
            )
            if warn and not diag.converged:
                import warnings

                warnings.warn(
                    f"{label}: importance sampling unreliable ({'; '.join(diag.reasons)})",
                    ConvergenceWarning,
                    stacklevel=3,
                )
            result = MCMCResult(
                chains, lp, names, _N_CHAINS, 1, 1, np.ones(_N_CHAINS), np.ones(len(names)), diag
            )
            return _with_pileup(result, box, label, warn), "psis", khat
    chol = np.linalg.cholesky(fit.cov)

    def initial(g: np.random.Generator, n: int) -> NDArray:
        x = fit.phi + g.standard_normal((n, fit.phi.size)) @ chol.T
        return np.clip(x, box[0] + 1e-9, box[1] - 1e-9)

    result = sample(
        log_prob,
        initial,
        names=names,
        config=config,
        vectorize=True,
        rng=gen,
        label=label,
        warn=warn,
        approximation=(fit.phi, fit.cov),
    )
    return _with_pileup(result, box, label, warn), "emcee", khat


#: Coordinates whose pile-up on the prior box makes a tap's posterior unusable: the
#: reported ``(ln beta, ln f)`` of mode 1. A nuisance rate (creep, relaxation) resting
#: on its bound only means the data do not pin it down.
_REPORTED = 2


def _with_pileup(result: MCMCResult, box, label: str, warn: bool) -> MCMCResult:
    """``result`` marked not converged where ``(ln beta, ln f)`` pile up on the prior box."""
    lo, hi = (np.asarray(b, dtype=float)[:_REPORTED] for b in box)
    reasons = boundary_pileup(result.samples[..., :_REPORTED], (lo, hi), result.names[:_REPORTED])
    if not reasons:
        return result
    if warn:
        import warnings

        warnings.warn(f"{label}: {'; '.join(reasons)}", ConvergenceWarning, stacklevel=3)
    diag = result.diagnostics._replace(
        converged=False, reasons=(*result.diagnostics.reasons, *reasons)
    )
    return result._replace(diagnostics=diag)


def posterior_variables(
    model: TapModel, phi: NDArray, data: TapData, gen: np.random.Generator
) -> tuple[dict[str, NDArray], dict[str, NDArray]]:
    """Posterior variables per draw (module docstring) and the internals for the likelihood.

    Parameters
    ----------
    model : TapModel
    phi : numpy.ndarray
        Draws ``(C, D, dim)``.
    data : TapData
    gen : numpy.random.Generator

    Returns
    -------
    post : dict
        Variable name to array ``(C, D)``.
    internals : dict
        ``phi`` ``(S, dim)``, ``coef`` ``(S, p+1)``, ``sigma`` (innovation sd) and
        ``rho``, ``(S,)``, flattened draws.
    """
    shape = phi.shape[:2]
    flat = phi.reshape(-1, phi.shape[-1])
    cond = family_conditional(model, flat, data)
    sigma, coef = draw_linear(cond, gen)
    rho = cond.rho
    names = model.names
    beta = np.exp(flat[:, 0])
    f = np.exp(flat[:, 1])
    alpha = beta * f
    omega = _TWO_PI * f
    n = beta / np.sqrt(_TWO_PI**2 + beta * beta)
    post: dict[str, NDArray] = {
        "beta": beta,
        "n": n,
        "f_hz": f,
        "omega_n_rad_s": np.hypot(alpha, omega),
        "alpha_per_s": alpha,
        "omega_d_rad_s": omega,
        "b_cos_m_s2": coef[:, 0],
        "b_sin_m_s2": coef[:, 1],
        "offset_m_s2": coef[:, -1],
        "amplitude_m_s2": np.hypot(coef[:, 0], coef[:, 1]),
        "phase_rad": np.arctan2(-coef[:, 1], coef[:, 0]),
        "sigma_m_s2": sigma / np.sqrt(1.0 - rho * rho),
    }
    if model.noise == "ar1":
        post["rho_noise"] = rho
    s, _ = family_roots(model, flat)
    col = 2
    j = 1
    if model.mode3 != "no":
        s3 = s[:, j]
        post["f3_hz"] = s3.imag / _TWO_PI
        post["omega_n3_rad_s"] = np.abs(s3)
        post["alpha3_per_s"] = -s3.real
        post["amplitude3_m_s2"] = np.hypot(coef[:, col], coef[:, col + 1])
        col += 2
        j += 1
    if model.relaxation:
        post["relaxation_rate_per_s"] = np.exp(flat[:, names.index("ln_relaxation_rate_per_s")])
        post["relaxation_amplitude_m_s2"] = coef[:, col]
        col += 1
    if model.creep:
        post["creep_rate_per_s"] = np.exp(flat[:, names.index("ln_creep_rate_per_s")])
        post["creep_amplitude_m_s2"] = coef[:, col]
    out = {k: v.reshape(shape) for k, v in post.items()}
    return out, {"phi": flat, "coef": coef, "sigma": sigma, "rho": rho}


def pointwise_log_likelihood(
    model: TapModel, internals: dict[str, NDArray], data: TapData
) -> NDArray[np.float64]:
    """Log density of each sample given the one before, per draw, ``(S, N)`` (module docstring)."""
    mu = family_mean_signal(model, internals["phi"], internals["coef"], data)
    rho, sigma = internals["rho"], internals["sigma"]
    np.subtract(data.acceleration_m_s2, mu, out=mu)
    e = innovations_rows(mu, rho)
    e /= sigma[:, None]
    np.square(e, out=e)
    e *= -0.5
    e -= (np.log(sigma) + 0.5 * math.log(_TWO_PI))[:, None]
    e[:, 0] += 0.5 * np.log1p(-rho * rho)
    return e


def innovations_rows(r: NDArray, rho: NDArray) -> NDArray:
    """:func:`~bayesmuscle.inference.tap_family.innovations` with one ``rho`` per row."""
    if not np.any(rho):
        return r.copy()
    e = np.empty_like(r)
    e[:, 0] = np.sqrt(1.0 - rho * rho) * r[:, 0]
    np.multiply(r[:, :-1], -rho[:, None], out=e[:, 1:])
    e[:, 1:] += r[:, 1:]
    return e


def _ar1_rows(shape: tuple[int, int], rho: NDArray, sigma: NDArray, gen) -> NDArray:
    """Stationary AR(1) noise, one ``(rho, innovation sd)`` per row."""
    from scipy.signal import lfilter  # here: the CLI's start-up stays light

    z = gen.standard_normal(shape) * sigma[:, None]
    z[:, 0] /= np.sqrt(1.0 - rho * rho)
    if not np.any(rho):
        return z
    out = np.empty_like(z)
    for i in range(shape[0]):
        out[i] = lfilter([1.0], [1.0, -rho[i]], z[i])
    return out


def predictive_draws(
    model: TapModel, internals: dict[str, NDArray], data: TapData, gen: np.random.Generator
) -> NDArray[np.float64]:
    """Posterior-predictive replicates of the window, ``(S, N)`` [m/s^2]."""
    mu = family_mean_signal(model, internals["phi"], internals["coef"], data)
    return mu + _ar1_rows(mu.shape, internals["rho"], internals["sigma"], gen)


def predictive_p_value(
    model: TapModel,
    internals: dict[str, NDArray],
    data: TapData,
    gen: np.random.Generator,
    n_draws: int = 100,
) -> float:
    """Posterior predictive p-value of the Ljung-Box discrepancy (module docstring)."""
    s = internals["phi"].shape[0]
    pick = gen.choice(s, size=min(n_draws, s), replace=False)
    sub = {k: v[pick] for k, v in internals.items()}
    mu = family_mean_signal(model, sub["phi"], sub["coef"], data)
    rho = sub["rho"]
    noise = _ar1_rows(mu.shape, rho, sub["sigma"], gen)
    t_obs, _ = ljung_box(innovations_rows(data.acceleration_m_s2 - mu, rho), LB_LAGS)
    t_rep, _ = ljung_box(innovations_rows(noise, rho), LB_LAGS)
    return float(np.mean(t_rep >= t_obs))
