r"""Muscle state: posteriors of ``Pi_d`` and ``Pi_T`` from relaxed and tensed multiscans.

Two stages (the choice, and why)
    emcee's ensemble sampler degrades with dimension, and a joint model of 16 taps
    has 16 x 7 tap-level parameters. Each tap's likelihood, with its amplitudes,
    phase, offset and noise sd integrated out exactly
    (:func:`bayesmuscle.inference.tap.tap_log_marginal`), is a sharp, nearly Gaussian
    function of :math:`(\ln\beta_i, \ln f_i)`: at 20-45 dB its width is 0.1-5 % of
    the value. **Stage 1** replaces it by that Gaussian (Laplace approximation at the
    mode, covariance from the Fisher information) and maps it to
    :math:`y_i = (\ln n_i, \ln\omega_{n,i})` by the delta method, with covariance
    :math:`C_i`. **Stage 2** samples the muscle-level parameters with emcee, the
    tap-level values integrated out against the tap scatter. The approximation is
    tested against the exact per-tap marginal likelihoods integrated numerically
    (``tests/inference/test_state.py``). Device exports (per-tap F and D, no
    signal) enter stage 2 the same way, with :math:`C_i` the rounding variance of the
    exported values (:func:`estimates_from_device`).

Tap scatter (hierarchical, robust)
    Taps of one state scatter about the state's values: tap ``i`` of state ``s``
    has :math:`y_i - \mu_s \sim t_\nu(0, S_s)`, :math:`S_s =
    \operatorname{diag}(\sigma_{n,s}^2, \sigma_{\omega,s}^2)` (log-scale scatter of the
    damping ratio and of the natural frequency, estimated per state; shared by the two
    states when either has fewer than :data:`MIN_TAPS_PER_STATE_SCATTER` taps, whose
    own scatter is barely identified), :math:`\nu = 4`
    so that one outlying tap cannot dominate. With the tap's own uncertainty the
    likelihood of tap ``i`` is :math:`t_\nu(y_i \mid \mu_s, S_s + C_i)` (the sum of a
    Student-t and a much narrower Gaussian approximated by a Student-t of the summed
    scale).

State means (PHYSICS.md section 2; issue models)
    Relaxed: :math:`n_0 = \Pi_d`, :math:`\omega_0 = 2\pi f_0/\sqrt{1 - n_0^2}`.
    Tensed, with :math:`s = \sqrt{1 + \Pi_T}`:

    * ``joint`` (default): :math:`\omega_n = \omega_0 s`,
      :math:`n = r_\alpha \Pi_d / s` -- tension adds stiffness (``k`` and ``M``
      unchanged) and the decay rate may change by the ratio
      :math:`r_\alpha = \alpha_t/\alpha_0` (prior centred on 1). ``Pi_T`` comes from
      the frequencies (:math:`\omega_n^2/\omega_0^2 - 1`).
    * ``shared``: the paper's model exactly, :math:`r_\alpha = 1`: decrements and
      frequencies both inform ``Pi_T``.
    * ``decrement``: the paper's recipe (eqs. 19-20, exact form): :math:`n = \Pi_d /
      s`, the tensed frequency free, so only decrements inform ``Pi_T``.

    All three model the same data (both coordinates of every tap), so their
    pointwise log-likelihoods are comparable by LOO. ``joint`` and ``decrement`` are
    two parametrisations of the same likelihood (each state's mean free) and differ
    in their priors and in which number they call ``Pi_T``; ``shared`` is the
    restricted model. Every model also reports :math:`\Pi_{T,dec} = n_0^2/n^2 - 1`,
    :math:`\Pi_{T,freq} = \omega_n^2/\omega_0^2 - 1` and :math:`r_\alpha`, so users
    see at once whether the paper's assumption holds for their muscle.

Priors (:class:`StatePrior`)
    Relaxed damped frequency ``f0_hz`` log-uniform on [6, 60] Hz; relaxed
    decrement ``beta_0`` log-uniform on [0.1, 3] (as for one tap); :math:`\ln(1 +
    \Pi_T)` uniform on [-1, 3.5] (``Pi_T`` from -0.63 to 32; values below 0 mean the
    "tensed" recording is less tense, and are allowed so that the estimator is not
    biased near 0); :math:`\ln r_\alpha \sim N(0, 0.3^2)`; tensed frequency (decrement
    model) log-uniform on [6, 60] Hz; scatter sds half-normal with scales 0.1 (n) and
    0.05 (omega) on the log scale (device tap-to-tap CVs are 3-11 %).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import os
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.special import gammaln

from .._random import RNGLike, as_generator, seed_of
from .._robust import robust_sd
from ..errors import InputError
from ..model import beta_from_n
from ..recording import (
    DEFAULT_TAP_DURATION_S,
    MAX_FREQUENCY_HZ,
    MIN_FREQUENCY_HZ,
    Recording,
    check_duration_s,
    read_tap_csv,
    tap_inputs,
)
from ..vocabulary import MULTISCAN_STATES, canonical_variable, rename_variables, summary_frame
from .sampling import (
    Diagnostics,
    SamplerConfig,
    Summary,
    arviz,
    diagnostics_of,
    laplace,
    load_netcdf,
    sample,
    save_netcdf,
    summarize,
    to_inference_data,
)
from .tap import TapData, TapPrior
from .tap_estimate import (
    DEVICE_ROUNDING,
    TapEstimate,
    estimate_tap,
    estimates_from_device,
)

__all__ = [
    "DEVICE_ROUNDING",
    "MIN_TAPS_PER_STATE_SCATTER",
    "MODELS",
    "STATE_SAMPLER_CONFIG",
    "StateModel",
    "StatePrior",
    "StateResult",
    "TapEstimate",
    "TapInput",
    "analyze_condition",
    "analyze_state",
    "estimate_tap",
    "estimates_from_device",
    "load_state_result",
    "save_state_result",
]

_TWO_PI = 2.0 * math.pi
StateModel = Literal["joint", "shared", "decrement"]
MODELS: tuple[str, ...] = ("joint", "shared", "decrement")
_STATES = MULTISCAN_STATES

#: emcee settings for stage 2: walkers start from the Laplace approximation of the
#: muscle-level posterior; after the warm-up each ensemble's independence proposal is
#: re-fitted to its own warm-up (``adapt``). The autocorrelation time is then 2-6
#: steps, so 120 kept steps x 4 x 32 walkers give an ESS of thousands; the run is
#: extended if ESS (400), R-hat (1.01) or 20 x IAT fail. Many walkers and few steps,
#: because emcee's cost is per step and the log posterior is vectorised over walkers.
STATE_SAMPLER_CONFIG = SamplerConfig(
    n_walkers=32,
    n_ensembles=4,
    n_warmup=40,
    n_steps=120,
    max_steps=3200,
    n_keep=4000,
    min_ess=400.0,
    rhat_max=1.01,
    iat_factor=20.0,
    moves="independence",
    progress=None,
    min_draws_per_chain=50,
    adapt=True,
)


# ---------------------------------------------------------------------------
# stage 2: the muscle-level model
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class StatePrior:
    r"""Priors of the muscle-state models (module docstring).

    Parameters
    ----------
    f0_hz : (float, float), default (6, 60)
        Bounds of the log-uniform prior of the relaxed damped frequency [Hz] (and of
        the tensed one in the ``decrement`` model).
    beta_0 : (float, float), default (0.1, 3)
        Bounds of the log-uniform prior of the relaxed decrement (dimensionless).
    log1p_Pi_T : (float, float), default (-1, 3.5)
        Bounds of the uniform prior of :math:`\ln(1 + \Pi_T)`.
    r_alpha_log_sd : float, default 0.3
        Standard deviation of the normal prior of :math:`\ln r_\alpha` (mean 0).
    scatter_n_scale, scatter_omega_scale : float, default 0.1, 0.05
        Scales of the half-normal priors of the log-scale tap scatter of ``n`` and of
        ``omega_n``.
    nu : float, default 4
        Degrees of freedom of the Student-t tap scatter.
    """

    f0_hz: tuple[float, float] = (MIN_FREQUENCY_HZ, MAX_FREQUENCY_HZ)
    beta_0: tuple[float, float] = (0.1, 3.0)
    log1p_Pi_T: tuple[float, float] = (-1.0, 3.5)
    r_alpha_log_sd: float = 0.3
    scatter_n_scale: float = 0.1
    scatter_omega_scale: float = 0.05
    nu: float = 4.0

    def __post_init__(self) -> None:
        for name in ("f0_hz", "beta_0", "log1p_Pi_T"):
            lo, hi = (float(v) for v in getattr(self, name))
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(f"{name} must be (low, high) with low < high")
            if name != "log1p_Pi_T" and lo <= 0:
                raise ValueError(f"{name} bounds must be positive")
            object.__setattr__(self, name, (lo, hi))
        for name in ("r_alpha_log_sd", "scatter_n_scale", "scatter_omega_scale", "nu"):
            if not (getattr(self, name) > 0 and math.isfinite(getattr(self, name))):
                raise ValueError(f"{name} must be positive")

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


#: Below this many taps in a state, the two states share one tap scatter (the
#: scatter of two or three taps alone is barely identified, and its posterior mixes
#: badly).
MIN_TAPS_PER_STATE_SCATTER = 4


def _names(model: str, shared_scatter: bool = False) -> tuple[str, ...]:
    if model == "single":
        return ("log_f0_hz", "log_beta_0", "log_sigma_n_relaxed", "log_sigma_omega_relaxed")
    third = {"joint": ("log_r_alpha",), "shared": (), "decrement": ("log_f_t_hz",)}[model]
    scatter = (
        ("log_sigma_n", "log_sigma_omega")
        if shared_scatter
        else (
            "log_sigma_n_relaxed",
            "log_sigma_omega_relaxed",
            "log_sigma_n_tensed",
            "log_sigma_omega_tensed",
        )
    )
    return ("log_f0_hz", "log_beta_0", "log1p_Pi_T", *third, *scatter)


class _Spec(NamedTuple):
    """A compiled stage-2 model: prior constants and per-tap data as flat arrays."""

    model: str
    names: tuple[str, ...]
    lo: NDArray  # box bounds of theta (-inf/inf where unbounded)
    hi: NDArray
    const: float  # log normalising constants of the priors
    r_sd: float  # sd of the normal prior of ln r_alpha (joint only)
    sig: int  # index of the first ln sigma
    sig_scale2: NDArray  # squared half-normal scales of the sigmas
    sig_cols: tuple[int, ...]  # columns of (n, omega) scatter of each state in the block
    nu: float
    t_const: float
    # per state: (y_n, y_w, c00, c01, c11), relaxed then tensed
    taps: tuple[tuple[NDArray, ...], ...]
    sources: tuple[str, ...]


def _compile(
    relaxed: Sequence[TapEstimate], tensed: Sequence[TapEstimate], model: str, prior: StatePrior
) -> _Spec:
    shared_scatter = model != "single" and min(len(relaxed), len(tensed)) < (
        MIN_TAPS_PER_STATE_SCATTER
    )
    names = _names(model, shared_scatter)
    d = len(names)
    lf, lb = np.log(prior.f0_hz), np.log(prior.beta_0)
    lo, hi = np.full(d, -np.inf), np.full(d, np.inf)
    lo[:2], hi[:2] = (lf[0], lb[0]), (lf[1], lb[1])
    const = -math.log(lf[1] - lf[0]) - math.log(lb[1] - lb[0])
    sig = 2
    if model != "single":
        lo[2], hi[2] = prior.log1p_Pi_T
        const -= math.log(prior.log1p_Pi_T[1] - prior.log1p_Pi_T[0])
        sig = 3
        if model == "joint":
            const -= math.log(prior.r_alpha_log_sd * math.sqrt(_TWO_PI))
            sig = 4
        elif model == "decrement":
            lo[3], hi[3] = lf
            const -= math.log(lf[1] - lf[0])
            sig = 4
    n_sig = d - sig
    scales = np.array([prior.scatter_n_scale, prior.scatter_omega_scale] * (n_sig // 2))
    lo[sig:], hi[sig:] = math.log(1e-5), math.log(2.0)
    const += float(np.sum(math.log(2 / math.sqrt(_TWO_PI)) - np.log(scales)))
    nu = prior.nu
    t_const = gammaln((nu + 2) / 2) - gammaln(nu / 2) - math.log(nu * math.pi)
    groups = (relaxed,) if model == "single" else (relaxed, tensed)
    taps = []
    for ts in groups:
        y = np.array([t.mean for t in ts]).reshape(-1, 2)
        c = np.array([t.cov for t in ts]).reshape(-1, 2, 2)
        taps.append((y[:, 0], y[:, 1], c[:, 0, 0], c[:, 0, 1], c[:, 1, 1]))
    sources = tuple(
        f"{st}:{t.source}" for st, ts in zip(_STATES, groups, strict=False) for t in ts
    )
    sig_cols = (0, 1, 0, 1) if shared_scatter or model == "single" else (0, 1, 2, 3)
    return _Spec(
        model,
        names,
        lo,
        hi,
        const,
        prior.r_alpha_log_sd,
        sig,
        scales**2,
        sig_cols,
        nu,
        t_const,
        tuple(taps),
        sources,
    )


def _sigmas(theta: NDArray, spec: _Spec) -> NDArray:
    """Tap scatter ``(sigma_n, sigma_omega)`` of relaxed then tensed, shape (K, 4)."""
    return np.exp(theta[:, spec.sig :])[:, list(spec.sig_cols)]


def _means(theta: NDArray, model: str) -> dict[str, NDArray]:
    r"""State means :math:`(\ln n, \ln\omega_n)` for rows of ``theta`` (shape (K, d))."""
    lf0, lb0 = theta[:, 0], theta[:, 1]
    lq0 = 0.5 * np.log(_TWO_PI**2 + np.exp(2.0 * lb0))
    ln_n0 = lb0 - lq0
    ln_w0 = lf0 + lq0  # omega_0 = f0 sqrt(4 pi^2 + beta0^2)
    out = {"ln_n0": ln_n0, "ln_w0": ln_w0}
    if model == "single":
        return out
    half = 0.5 * theta[:, 2]
    if model == "joint":
        out["ln_nt"] = ln_n0 + theta[:, 3] - half
        out["ln_wt"] = ln_w0 + half
    elif model == "shared":
        out["ln_nt"] = ln_n0 - half
        out["ln_wt"] = ln_w0 + half
    else:  # decrement: n from Pi_T, tensed damped frequency free
        ln_nt = ln_n0 - half
        out["ln_nt"] = ln_nt
        with np.errstate(invalid="ignore", divide="ignore"):
            n2 = np.exp(2.0 * np.minimum(ln_nt, 0.0))
            out["ln_wt"] = theta[:, 3] + math.log(_TWO_PI) - 0.5 * np.log1p(-n2)
    return out


def _pointwise(theta: NDArray, spec: _Spec, m: dict[str, NDArray] | None = None) -> NDArray:
    r"""Per-tap log-likelihood :math:`t_\nu(y_i \mid \mu_s, S_s + C_i)`, shape (K, N).

    ``m`` are the state means of ``theta`` if the caller has them already.
    """
    m = _means(theta, spec.model) if m is None else m
    sig2 = _sigmas(theta, spec) ** 2
    keys = (("ln_n0", "ln_w0"), ("ln_nt", "ln_wt"))
    parts = []
    for s, (y_n, y_w, c00, c01, c11) in enumerate(spec.taps):
        dn = y_n[None, :] - m[keys[s][0]][:, None]
        dw = y_w[None, :] - m[keys[s][1]][:, None]
        a = c00[None, :] + sig2[:, 2 * s, None]
        c = c11[None, :] + sig2[:, 2 * s + 1, None]
        det = a * c - c01 * c01
        m2 = (c * dn * dn - 2.0 * c01 * dn * dw + a * dw * dw) / det
        parts.append(
            spec.t_const - 0.5 * np.log(det) - 0.5 * (spec.nu + 2) * np.log1p(m2 / spec.nu)
        )
    return np.concatenate(parts, axis=1)


def _log_prior(theta: NDArray, spec: _Spec) -> NDArray:
    """Log prior density of rows of theta known to lie in the box."""
    ls = theta[:, spec.sig :]
    lp = spec.const + np.sum(ls - 0.5 * np.exp(2.0 * ls) / spec.sig_scale2, axis=1)
    if spec.model == "joint":
        lp = lp - 0.5 * (theta[:, 3] / spec.r_sd) ** 2
    return lp


def _log_posterior_factory(spec: _Spec):
    """Vectorised log posterior of theta (walkers in rows)."""

    def log_prob(theta: NDArray) -> NDArray:
        theta = np.atleast_2d(theta)
        ok = np.all((theta >= spec.lo) & (theta <= spec.hi), axis=1)
        out = np.full(theta.shape[0], -np.inf)
        if not ok.any():
            return out
        th = theta[ok]
        m = _means(th, spec.model)
        if spec.model != "single":  # the tensed mode must oscillate
            keep = (m["ln_nt"] < 0) & np.isfinite(m["ln_wt"])
            ok[ok] = keep
            th, m = th[keep], {k: v[keep] for k, v in m.items()}
        if th.shape[0]:
            out[ok] = _log_prior(th, spec) + _pointwise(th, spec, m).sum(axis=1)
        return out

    return log_prob


def _initial_theta(
    relaxed: Sequence[TapEstimate], tensed: Sequence[TapEstimate], spec: _Spec
) -> NDArray:
    """A start from per-state medians of the tap estimates (clipped into the box)."""
    b0 = float(np.median([t.beta for t in relaxed]))
    f0 = float(np.median([t.f_hz for t in relaxed]))

    def spread(ts, k):
        v = np.array([t.mean[k] for t in ts])
        mad = robust_sd(v) if v.size > 1 else 0.0
        return math.log(max(mad, 0.005))

    x = [math.log(f0), math.log(b0)]
    sig = [spread(relaxed, 0), spread(relaxed, 1)]
    if spec.model != "single":
        y0 = np.median([t.mean for t in relaxed], axis=0)
        yt = np.median([t.mean for t in tensed], axis=0)
        l1p = 2 * (y0[0] - yt[0]) if spec.model == "decrement" else 2 * (yt[1] - y0[1])
        x.append(l1p)
        if spec.model == "joint":
            x.append(float(yt[0] - y0[0] + 0.5 * l1p))
        elif spec.model == "decrement":
            x.append(math.log(float(np.median([t.f_hz for t in tensed]))))
        if len(spec.names) - spec.sig == 4:
            sig += [spread(tensed, 0), spread(tensed, 1)]
        else:  # one scatter for both states
            sig = [max(sig[0], spread(tensed, 0)), max(sig[1], spread(tensed, 1))]
    start = np.array(x + sig)
    span = np.where(np.isfinite(spec.hi - spec.lo), spec.hi - spec.lo, 1.0)
    return np.clip(start, spec.lo + 1e-3 * span, spec.hi - 1e-3 * span)


# ---------------------------------------------------------------------------
# results
# ---------------------------------------------------------------------------


class StateResult(NamedTuple):
    """Posterior of a muscle's state from relaxed and tensed multiscans.

    Attributes
    ----------
    model : str
        ``"joint"``, ``"shared"`` or ``"decrement"``.
    idata : arviz.InferenceData
        ``posterior`` (``Pi_d``, ``Pi_T``, ``Pi_T_decrement``, ``Pi_T_frequency``,
        ``r_alpha``, ``beta_0``, ``beta``, ``f0_hz``, ``f_hz`` [Hz], ``n_0``, ``n``,
        ``omega_0``, ``omega`` [rad/s], tap scatter ``sigma_*``), ``sample_stats``,
        ``log_likelihood`` (``taps``, one value per tap, for LOO),
        ``posterior_predictive`` (a new tap's ``beta``/``f`` per state and each tap's
        replicate), ``observed_data`` (per-tap stage-1 estimates).
    summaries : dict of str to Summary
        Posterior summaries of the main quantities.
    diagnostics : Diagnostics
    relaxed, tensed : tuple of TapEstimate
        The stage-1 estimates used.
    rejected : tuple of (str, str)
        Taps left out, with the reason.
    loo : dict of str to float or None
        ELPD (LOO) of each model, when the models were compared.
    seed : int or None
        Seed of the run (if given as an int).
    """

    model: str
    idata: Any
    summaries: dict[str, Summary]
    diagnostics: Diagnostics
    relaxed: tuple[TapEstimate, ...]
    tensed: tuple[TapEstimate, ...]
    rejected: tuple[tuple[str, str], ...] = ()
    loo: dict[str, float] | None = None
    seed: int | None = None

    @property
    def converged(self) -> bool:
        """Whether the MCMC run met its convergence criteria."""
        return self.diagnostics.converged

    def draws(self, name: str) -> NDArray[np.float64]:
        """All posterior draws of a scalar quantity, flattened."""
        post = self.idata.posterior
        return np.asarray(post[canonical_variable(name)].values, dtype=float).ravel()

    def summary(self):
        """The posterior summaries as a table, one row per quantity (``pandas.DataFrame``)."""
        return summary_frame(self.summaries)

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of ``bayesmuscle state --json`` (two-state models)."""
        s = self.summaries
        if self.model == "single":
            return {
                "model": "single",
                "Pi_d": s["Pi_d"].to_dict(),
                "beta": s["beta_0"].to_dict(),
                "f_hz": s["f0_hz"].to_dict(),
                "n_taps": len(self.relaxed),
                "diagnostics": self.diagnostics.to_dict(),
                "rejected": [{"file": f, "error": e} for f, e in self.rejected],
            }
        out = {
            "model": self.model,
            "Pi_d": s["Pi_d"].to_dict(),
            "Pi_T": s["Pi_T"].to_dict(),
            "Pi_T_decrement": s["Pi_T_decrement"].to_dict(),
            "Pi_T_frequency": s["Pi_T_frequency"].to_dict(),
            "r_alpha": None if self.model == "shared" else s["r_alpha"].to_dict(),
            "relaxed": {
                "beta": s["beta_0"].to_dict(),
                "f_hz": s["f0_hz"].to_dict(),
                "n_taps": len(self.relaxed),
            },
            "tensed": {
                "beta": s["beta"].to_dict(),
                "f_hz": s["f_hz"].to_dict(),
                "n_taps": len(self.tensed),
            },
            "loo": dict(self.loo) if self.loo is not None else None,
            "diagnostics": self.diagnostics.to_dict(),
            "rejected": [{"file": f, "error": e} for f, e in self.rejected],
        }
        return out


_SUMMARY_VARS = (
    "Pi_d",
    "Pi_T",
    "Pi_T_decrement",
    "Pi_T_frequency",
    "r_alpha",
    "beta_0",
    "beta",
    "f0_hz",
    "f_hz",
    "n_0",
    "n",
)
_SINGLE_VARS = ("Pi_d", "beta_0", "f0_hz", "n_0")


def _to_physical(ln_n: NDArray, ln_w: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """``(n, omega_n, beta, f_hz)`` from log damping ratio and log natural frequency."""
    n = np.exp(np.minimum(ln_n, -1e-12))
    w = np.exp(ln_w)
    return n, w, np.asarray(beta_from_n(n)), w * np.sqrt(1.0 - n * n) / _TWO_PI


def _derived(samples: NDArray, spec: _Spec) -> dict[str, NDArray]:
    """Posterior variables from sampled parameters, shape (chains, draws, d)."""
    shape = samples.shape[:2]
    th = samples.reshape(-1, samples.shape[-1])
    m = _means(th, spec.model)
    n0, w0, b0, f0 = _to_physical(m["ln_n0"], m["ln_w0"])
    sg = _sigmas(th, spec)
    out = {
        "Pi_d": n0,
        "beta_0": b0,
        "f0_hz": f0,
        "n_0": n0,
        "omega_0": w0,
        "sigma_n_relaxed": sg[:, 0],
        "sigma_omega_relaxed": sg[:, 1],
    }
    if spec.model != "single":
        nt, wt, bt, ft = _to_physical(m["ln_nt"], m["ln_wt"])
        pt_freq = wt**2 / w0**2 - 1.0
        pt_dec = n0**2 / nt**2 - 1.0
        out.update(
            {
                "Pi_T": pt_dec if spec.model == "decrement" else pt_freq,
                "Pi_T_decrement": pt_dec,
                "Pi_T_frequency": pt_freq,
                "r_alpha": (nt * wt) / (n0 * w0),
                "beta": bt,
                "f_hz": ft,
                "n": nt,
                "omega": wt,
                "sigma_n_tensed": sg[:, 2],
                "sigma_omega_tensed": sg[:, 3],
            }
        )
    return {k: v.reshape(shape) for k, v in out.items()}


def _predictive(samples: NDArray, spec: _Spec, gen: np.random.Generator) -> dict[str, NDArray]:
    r"""Posterior predictive: a new tap per state, and a replicate of every tap's estimate.

    A new tap: :math:`y \sim t_\nu(\mu_s, S_s)`; a replicate of tap ``i``:
    :math:`y_i^{rep} \sim t_\nu(\mu_s, S_s + C_i)` (the likelihood's own form).
    """
    shape = samples.shape[:2]
    th = samples.reshape(-1, samples.shape[-1])
    K = th.shape[0]
    m = _means(th, spec.model)
    sg = _sigmas(th, spec)
    keys = (("ln_n0", "ln_w0"), ("ln_nt", "ln_wt"))
    out: dict[str, NDArray] = {}
    reps_b, reps_f = [], []
    for si, (y_n, _, c00, c01, c11) in enumerate(spec.taps):
        name = _STATES[si]
        mu_n, mu_w = m[keys[si][0]], m[keys[si][1]]
        sn, sw = sg[:, 2 * si], sg[:, 2 * si + 1]
        g = np.sqrt(gen.chisquare(spec.nu, K) / spec.nu)
        z = gen.standard_normal((K, 2))
        _, _, b, f = _to_physical(mu_n + sn * z[:, 0] / g, mu_w + sw * z[:, 1] / g)
        out[f"beta_new_{name}"] = b.reshape(shape)
        out[f"f_hz_new_{name}"] = f.reshape(shape)
        N = y_n.size
        cov = np.stack([np.stack([c00, c01], -1), np.stack([c01, c11], -1)], -2)
        cov = cov + np.zeros((K, N, 2, 2))
        cov[..., 0, 0] += sn[:, None] ** 2
        cov[..., 1, 1] += sw[:, None] ** 2
        L = np.linalg.cholesky(cov)
        e = np.einsum("knij,knj->kni", L, gen.standard_normal((K, N, 2)))
        gg = np.sqrt(gen.chisquare(spec.nu, (K, N)) / spec.nu)
        _, _, b, f = _to_physical(mu_n[:, None] + e[..., 0] / gg, mu_w[:, None] + e[..., 1] / gg)
        reps_b.append(b)
        reps_f.append(f)
    out["beta_rep"] = np.concatenate(reps_b, axis=1).reshape(*shape, -1)
    out["f_hz_rep"] = np.concatenate(reps_f, axis=1).reshape(*shape, -1)
    return out


TapInput = Recording | TapEstimate | str | os.PathLike
"""One tap as the analyses take it: a recording, a stage-1 estimate, or a tap CSV path."""


def _estimates_from(
    taps: Sequence[TapInput], state: str, prior: TapPrior | None, tap_duration_s: float
) -> tuple[list[TapEstimate], list[tuple[str, str]]]:
    """Stage-1 estimates of the usable taps, and ``(name, problem)`` of the others."""
    good, bad = [], []
    check_duration_s(tap_duration_s)
    for tap in tap_inputs(taps, state, (TapEstimate,)):
        if isinstance(tap, TapEstimate):
            good.append(tap)
            continue
        name = str(tap) if isinstance(tap, str | os.PathLike) else tap.source or f"{state} tap"
        try:
            if isinstance(tap, str | os.PathLike):
                tap = read_tap_csv(tap, tap_duration_s=tap_duration_s)
            good.append(estimate_tap(tap, prior))
        except InputError as exc:
            bad.append((name, exc.problem))
    return good, bad


def _check_usable(state: str, est: list, bad: list) -> None:
    if len(est) < 2:
        detail = "; ".join(f"{f}: {e}" for f, e in bad) or "none given"
        raise InputError(
            f"{state} multiscan",
            f"only {len(est)} usable tap(s) (rejected: {detail})",
            f"give at least 2 good {state} taps",
        )


def analyze_state(
    relaxed: Sequence[TapInput],
    tensed: Sequence[TapInput],
    *,
    model: StateModel = "joint",
    prior: StatePrior | None = None,
    tap_prior: TapPrior | None = None,
    config: SamplerConfig | None = None,
    compare: bool = False,
    tap_duration_s: float = DEFAULT_TAP_DURATION_S,
    rng: RNGLike = None,
) -> StateResult:
    """Posterior of ``Pi_d`` and ``Pi_T`` from relaxed and tensed multiscans.

    Parameters
    ----------
    relaxed, tensed : sequence of Recording, TapEstimate or path
        Taps of the relaxed and of the tensed muscle: recordings, or tap CSV paths
        (read with :func:`~bayesmuscle.recording.read_tap_csv`), go through stage 1
        (:func:`estimate_tap`); estimates, e.g. from :func:`estimates_from_device`, are
        used as they are. Taps that cannot be read or analysed are left out and listed
        in ``rejected`` with the problem.
    model : {"joint", "shared", "decrement"}, default "joint"
        Muscle-level model (module docstring).
    prior : StatePrior, optional
    tap_prior : TapPrior, optional
        Search box of stage 1.
    config : SamplerConfig, optional
        emcee settings (default :data:`STATE_SAMPLER_CONFIG`).
    compare : bool, default False
        Also fit the other two models and store each model's LOO ELPD in ``loo``.
    tap_duration_s : float, default 0.015
        Duration of the tap force [s] for taps given as paths.
    rng : numpy.random.Generator, int or None
        The models' samplers use independent child streams of it, so a model's
        draws do not depend on whether the others were fitted.

    Returns
    -------
    StateResult

    Raises
    ------
    InputError
        If a state is left with fewer than 2 usable taps (naming the rejected files).
    """
    if model not in MODELS:
        raise ValueError(f"model must be one of {', '.join(MODELS)}, got {model!r}")
    prior = prior or StatePrior()
    seed = seed_of(rng)
    gens = dict(zip(MODELS, as_generator(rng).spawn(len(MODELS)), strict=True))
    est_r, bad_r = _estimates_from(relaxed, "relaxed", tap_prior, tap_duration_s)
    est_t, bad_t = _estimates_from(tensed, "tensed", tap_prior, tap_duration_s)
    rejected = tuple(bad_r + bad_t)
    _check_usable("relaxed", est_r, bad_r)
    _check_usable("tensed", est_t, bad_t)
    cfg = config or STATE_SAMPLER_CONFIG
    # the other models only serve the LOO comparison: a shorter cap on their extensions
    others = dataclasses.replace(cfg, max_steps=max(cfg.n_steps, cfg.max_steps // 2))
    fits: dict[str, Any] = {model: _fit(est_r, est_t, model, prior, cfg, gens[model])}
    if compare:
        fits.update(
            {m: _fit(est_r, est_t, m, prior, others, gens[m]) for m in MODELS if m != model}
        )
    idata, diag = fits[model]
    loo = None
    if compare:
        az = arviz()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            loo = {m: float(az.loo(fits[m][0], var_name="taps").elpd_loo) for m in MODELS}
        idata.posterior.attrs["loo"] = json.dumps(loo)
    summaries = {v: summarize(idata.posterior[v].values) for v in _SUMMARY_VARS}
    idata.posterior.attrs.update(
        {"model": model, "seed": -1 if seed is None else seed, "rejected": json.dumps(rejected)}
    )
    return StateResult(
        model, idata, summaries, diag, tuple(est_r), tuple(est_t), rejected, loo, seed
    )


def analyze_condition(
    taps: Sequence[TapInput],
    *,
    prior: StatePrior | None = None,
    tap_prior: TapPrior | None = None,
    config: SamplerConfig | None = None,
    tap_duration_s: float = DEFAULT_TAP_DURATION_S,
    rng: RNGLike = None,
) -> StateResult:
    r"""Posterior of one condition's decrement, frequency and tap scatter (one multiscan).

    The relaxed half of the models above on its own: the condition's
    :math:`(\ln n, \ln\omega_n)` with Student-t tap scatter; ``Pi_d`` is its damping
    ratio when the condition is the relaxed muscle. Used by the device-export path
    for conditions without a partner.

    Parameters
    ----------
    taps : sequence of Recording, TapEstimate or path
    prior, tap_prior, config, tap_duration_s, rng
        As in :func:`analyze_state`.

    Returns
    -------
    StateResult
        With ``model == "single"``, an empty ``tensed`` and only the relaxed-state
        summaries (``Pi_d``, ``beta_0``, ``f0_hz``, ``n_0``).
    """
    prior = prior or StatePrior()
    seed = seed_of(rng)
    est, bad = _estimates_from(taps, "relaxed", tap_prior, tap_duration_s)
    _check_usable("condition", est, bad)
    idata, diag = _fit(est, [], "single", prior, config, as_generator(rng))
    summaries = {v: summarize(idata.posterior[v].values) for v in _SINGLE_VARS}
    idata.posterior.attrs.update(
        {"model": "single", "seed": -1 if seed is None else seed, "rejected": json.dumps(bad)}
    )
    return StateResult("single", idata, summaries, diag, tuple(est), (), tuple(bad), None, seed)


def _fit(est_r, est_t, model, prior, config, gen):
    spec = _compile(est_r, est_t, model, prior)
    log_prob = _log_posterior_factory(spec)
    x0 = _initial_theta(est_r, est_t, spec)
    if not np.isfinite(log_prob(x0[None])[0]):  # e.g. a tensed start that does not oscillate
        x0[2] = 0.0
        if model == "joint":
            x0[3] = 0.0
    approx = laplace(log_prob, x0, bounds=(spec.lo, spec.hi), max_var=1.0)
    mode, cov = approx.mode, approx.cov
    cfg = config or STATE_SAMPLER_CONFIG
    chol = np.linalg.cholesky(cov)

    def initial(g: np.random.Generator, n: int) -> NDArray:
        return mode + g.standard_normal((n, mode.size)) @ chol.T

    res = sample(
        log_prob,
        initial,
        names=spec.names,
        config=cfg,
        vectorize=True,
        rng=gen,
        label=f"state ({model})",
        approximation=(mode, cov) if cfg.moves == "independence" else None,
        bounds=(spec.lo, spec.hi),
    )
    ll = _pointwise(res.flat(), spec).reshape(*res.samples.shape[:2], -1)
    taps = (*est_r, *est_t)
    y = np.array([t.mean for t in taps])
    idata = to_inference_data(
        res,
        transform=lambda smp: _derived(smp, spec),
        log_likelihood={"taps": ll},
        posterior_predictive=_predictive(res.samples, spec, gen),
        observed_data={
            "beta_obs": np.array([t.beta for t in taps]),
            "f_hz_obs": np.array([t.f_hz for t in taps]),
            "y_obs": y,
        },
        constant_data={
            "y_cov": np.array([t.cov for t in taps]),
            "tensed": np.array([0] * len(est_r) + [1] * len(est_t)),
        },
        coords={
            "tap": list(spec.sources),
            "coord": ["ln_n", "ln_omega_n"],
            "coord2": ["ln_n", "ln_omega_n"],
        },
        dims={
            "taps": ["tap"],
            "beta_rep": ["tap"],
            "f_hz_rep": ["tap"],
            "beta_obs": ["tap"],
            "f_hz_obs": ["tap"],
            "y_obs": ["tap", "coord"],
            "y_cov": ["tap", "coord", "coord2"],
            "tensed": ["tap"],
        },
        attrs={"state_prior": json.dumps(prior.to_dict())},
    )
    return idata, res.diagnostics


def save_state_result(result: StateResult, path: str | os.PathLike[str]) -> Path:
    """Save a state result's InferenceData (with its tap estimates) as netCDF.

    The tap estimates travel in the posterior's attributes of a shallow copy: the
    result's own ``idata`` is left as it was.
    """
    idata = copy.copy(result.idata)
    idata.posterior = result.idata.posterior.copy(deep=False)  # its own attrs
    idata.posterior.attrs["tap_estimates"] = json.dumps(
        {
            s: [_est_to_dict(t) for t in ts]
            for s, ts in (("relaxed", result.relaxed), ("tensed", result.tensed))
        }
    )
    return save_netcdf(idata, path)


def _est_to_dict(t: TapEstimate) -> dict[str, Any]:
    return {
        "source": t.source,
        "mean": t.mean.tolist(),
        "cov": t.cov.tolist(),
        "beta": t.beta,
        "f_hz": t.f_hz,
    }


def _est_from_dict(d: Mapping[str, Any]) -> TapEstimate:
    return TapEstimate(d["source"], np.array(d["mean"]), np.array(d["cov"]), d["beta"], d["f_hz"])


def load_state_result(path: str | os.PathLike[str]) -> StateResult:
    """Load a result saved by :func:`save_state_result`."""
    idata = load_netcdf(path)
    attrs = idata.posterior.attrs
    if "model" not in attrs or "tap_estimates" not in attrs:
        raise InputError(str(path), "is not a muscle-state result", "give a file from --save")
    idata.posterior = rename_variables(idata.posterior)  # files written before the vocabulary
    est = json.loads(attrs["tap_estimates"])
    names = _SINGLE_VARS if attrs["model"] == "single" else _SUMMARY_VARS
    summaries = {v: summarize(idata.posterior[v].values) for v in names}
    loo = json.loads(attrs["loo"]) if "loo" in attrs else None
    seed = int(attrs.get("seed", -1))
    return StateResult(
        str(attrs["model"]),
        idata,
        summaries,
        diagnostics_of(idata),
        tuple(_est_from_dict(d) for d in est["relaxed"]),
        tuple(_est_from_dict(d) for d in est["tensed"]),
        tuple(tuple(x) for x in json.loads(attrs.get("rejected", "[]"))),
        loo,
        None if seed < 0 else seed,
    )


# ---------------------------------------------------------------------------
# figure
# ---------------------------------------------------------------------------


def _tap_bands(rec: Recording, est: TapEstimate, gen: np.random.Generator, n_draws: int = 200):
    """Time [s], observed window, and 2.5/50/97.5 % posterior predictive of one tap."""
    from .tap import tap_conditional, tap_mean_signal

    data = TapData.from_recording(rec)
    y = gen.multivariate_normal(est.mean, est.cov, n_draws)
    n, w = np.exp(np.minimum(y[:, 0], -1e-9)), np.exp(y[:, 1])
    alpha, omega_d = n * w, w * np.sqrt(1 - n * n)
    cond = tap_conditional(alpha, omega_d, data)
    sigma2 = cond.rss / gen.chisquare(cond.dof, n_draws)
    coef = np.array(
        [
            gen.multivariate_normal(c, s2 * v)
            for c, v, s2 in zip(cond.coef, cond.cov_unscaled, sigma2, strict=True)
        ]
    )
    mu = tap_mean_signal(alpha, omega_d, coef, data)
    pred = mu + np.sqrt(sigma2)[:, None] * gen.standard_normal(mu.shape)
    q = np.percentile(pred, [2.5, 50, 97.5], axis=0)
    return data.t_start_s + data.time_s, data.acceleration_m_s2, q


def plot_state(
    result: StateResult,
    relaxed: Sequence[Recording] = (),
    tensed: Sequence[Recording] = (),
    *,
    rng: RNGLike = 0,
):
    r"""Figure of a muscle-state result: the universal curve and the signals.

    Left: the posterior of :math:`(x, \Pi_T)`, :math:`x = \beta/\beta_0`, on the exact
    universal curve (at the posterior mean of :math:`\beta_0`) and the paper's; the
    tensed taps' own decrement ratios are marked on the exact curve. Right (when
    recordings are given): the first relaxed and first tensed tap against their 95 %
    posterior predictive bands.

    Parameters
    ----------
    result : StateResult
        A two-state result.
    relaxed, tensed : sequence of Recording, optional
        The recordings analysed (for the signal panels).
    rng : numpy.random.Generator, int or None
        For the predictive draws.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from ..model import universal_curve
    from ..plots import new_figure

    if result.model == "single":
        raise ValueError("plot_state needs a two-state result")
    gen = as_generator(rng)
    post = result.idata.posterior
    x = (post["beta"] / post["beta_0"]).values.ravel()
    pt = post["Pi_T"].values.ravel()
    keep = gen.permutation(x.size)[: min(x.size, 1500)]
    recs = [r for r in (relaxed[:1], tensed[:1]) if r]
    fig = new_figure(width_in=11.0 if recs else 6.4, height_in=4.5)
    axes = fig.subplots(1, 1 + len(recs), squeeze=False)[0]
    ax = axes[0]
    b0 = float(post["beta_0"].mean())
    lo = max(0.05, min(0.3, float(np.percentile(x, 0.5)) * 0.8))
    xs = np.linspace(lo, 1.2, 300)
    ax.plot(xs, universal_curve(xs, beta_0=b0), "k-", lw=1.5, label=f"exact, β₀ = {b0:.2f}")
    ax.plot(xs, universal_curve(xs, method="paper"), "k--", lw=1, label="paper, eq. (20)")
    ax.scatter(x[keep], pt[keep], s=3, alpha=0.25, color="C0", label=f"posterior ({result.model})")
    xt = np.array([t.beta for t in result.tensed]) / b0
    ax.plot(
        xt,
        universal_curve(xt, beta_0=b0),
        "o",
        ms=5,
        mfc="none",
        color="C3",
        label="tensed taps (decrement)",
    )
    s = result.summaries["Pi_T"]
    ax.axhspan(s.hdi_low, s.hdi_high, color="C0", alpha=0.12, label="95 % HDI of Π_T")
    ax.set_xlabel("x = β / β₀")
    ax.set_ylabel("Π_T")
    ax.set_title("Muscle state on the universal curve")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ests = {"relaxed": result.relaxed, "tensed": result.tensed}
    for ax, (label, rec_list) in zip(
        axes[1:],
        [(k, v) for k, v in (("relaxed", relaxed[:1]), ("tensed", tensed[:1])) if v],
        strict=True,
    ):
        rec = rec_list[0]
        est = next((e for e in ests[label] if e.source == (rec.source or "tap")), ests[label][0])
        t, y, q = _tap_bands(rec, est, gen)
        ax.fill_between(t * 1e3, q[0], q[2], color="C1", alpha=0.3, label="95 % predictive")
        ax.plot(t * 1e3, y, "k.", ms=1.5, label="data")
        ax.plot(t * 1e3, q[1], "C1-", lw=1, label="median")
        ax.set_xlabel("time from tap onset [ms]")
        ax.set_ylabel("acceleration [m/s²]")
        ax.set_title(f"{label}: {Path(est.source).name}")
        ax.legend(fontsize=8)
    return fig
