r"""Posterior of the fatigue-curve parameters from a probe series and endurance trials.

The six parameters, their sampled space and their priors are described in
:mod:`~bayesmuscle.fatigue.prior` (:class:`~bayesmuscle.fatigue.prior.FatiguePrior`).
This module holds the likelihood, the fit (:func:`fit_fatigue`), its result
(:class:`FatigueResult`) and the end-to-end fit of a protocol recorded as tap
files (:func:`fit_protocol_manifest`); the probe manifests live in
:mod:`~bayesmuscle.fatigue.probes`, the figure in :mod:`~bayesmuscle.fatigue.plot`.
Their public names are re-exported here.

Likelihood
    *Probes* (a :class:`~bayesmuscle.fatigue.series.ProbeSeries`): independent
    normals on the measured values,

    .. math:: \Pi_{T,i}^{obs} \sim N(\Pi_{T,max}\, c(t_i),\ \sigma_i^2)

    with ``sigma_i = Pi_T_sd`` and ``c`` from
    :func:`~bayesmuscle.fatigue.capacity.simulate_capacity` (``c = 1`` at the first
    probe). No extra probe-scatter term: the stated ``Pi_T_sd`` is taken as the
    whole uncertainty of a probe (the simulator's and the benchmark's probes have
    exactly that error, and a probe posterior from taps,
    :func:`fit_protocol_manifest`, already includes the tap-to-tap scatter of the
    probe's multiscan); a series whose residuals exceed their sds shows it in the
    posterior predictive plot (:func:`plot_fatigue_fit`).

    *Probes from tap recordings* (a :class:`ProbePosteriors`): a multivariate normal
    in :math:`z_i = \ln(1 + \Pi_{T,i})`,

    .. math:: z \sim N(\ln(1 + \Pi_{T,max}\, c(t)),\ \Sigma),

    see :func:`probe_posteriors` for ``z``'s mean and ``Sigma``.

    *Endurance trials*: a log-normal scatter of fresh holds about the power law,

    .. math:: \ln ET_j^{obs} \sim N(\ln b_0 + b_1 \ln u_j,\ s^2), \qquad s = 0.08

    (``FatiguePrior.endurance_log_sd``). ``s`` is fixed rather than estimated: a
    handful of trials (four in the benchmark) leaves only two residual degrees of
    freedom after ``b0_s`` and ``b1``, too few to inform a scatter parameter, which
    would then mostly reflect its own prior; 0.08 is the within-subject
    repeatability the fatigue benchmark and
    :func:`~bayesmuscle.fatigue.series.simulate_endurance_trials` use. Give your
    laboratory's repeatability if it differs.

What the data inform (``prior_only``)
    With efforts only in ``{0, 1}`` a series informs ``Pi_T_max``, ``c_inf``,
    ``tau_F_s`` and ``tau_R_s``; ``b0_s`` and ``b1`` enter only through endurance
    trials or submaximal efforts (``0 < u < 1``, where the incremental law uses
    the endurance function), otherwise their posterior is their prior and the
    result lists them in ``prior_only`` with a note. Likewise ``c_inf`` without
    any effort before the last probe, ``tau_F_s`` without a maximal one (the law
    uses it only for ``u > 0.95``), and ``tau_R_s`` without rest (``u < 0.05``)
    after an effort.

Protocols the data cannot separate
    After sampling, :func:`~bayesmuscle.fatigue.identify.identifiability` compares
    each parameter's posterior sd with its prior sd and checks the correlation of
    ``ln tau_F_s`` and ``ln tau_R_s``; where the protocol informs fatigue or recovery
    weakly, or only jointly, the fit warns
    (:class:`~bayesmuscle.fatigue.identify.IdentifiabilityWarning`), says how to fix
    the protocol in ``note``, and reports the measures in ``identifiability``.

Sampling
    :func:`bayesmuscle.inference.sampling.sample` with independence proposals
    (:data:`FATIGUE_SAMPLER_CONFIG`), started at the best of a grid around the prior
    medians and the weighted least-squares optimum
    (:func:`~bayesmuscle.fatigue.wls.fit_wls`, so that a truth far from the prior is
    found): the Laplace approximation
    (:func:`~bayesmuscle.inference.sampling.laplace`), refined by two short pilot
    runs to the posterior's moments, gives the proposal and the starts
    (:func:`_approximation`). The log-posterior is vectorised over walkers: the
    capacity of all walkers is computed at once in closed form per run of equal
    effort (about 8 µs per walker for efforts in ``{0, 1}``; other efforts add one
    :func:`~bayesmuscle.fatigue.capacity.capacity_law` call per walker).

Manifest of tap recordings (:func:`fit_protocol_manifest`)
    See :func:`~bayesmuscle.fatigue.probes.read_manifest` for the ``MANIFEST.csv``
    format.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import solve_triangular

from .._random import RNGLike, as_generator, seed_of
from ..inference.sampling import (
    Diagnostics,
    SamplerConfig,
    Summary,
    laplace,
    sample,
    summarize,
    to_inference_data,
)
from ..recording import DEFAULT_TAP_DURATION_S
from .capacity import EXACT_LOAD_RANGE, FatigueCurves, capacity_law, simulate_capacity
from .identify import Identifiability, identifiability
from .plot import plot_fatigue_fit
from .prior import (
    _LN_2PI,
    _SAMPLED,
    DEFAULT_REST_MULTIPLIER,
    FATIGUE_PARAMETERS,
    FatiguePrior,
    _log_prior,
    _sampled_from_normal,
    natural_parameters,
    reference_curves,
)
from .probes import (
    MANIFEST_COLUMNS,
    MANIFEST_STATES,
    ProbeManifest,
    ProbePosteriors,
    probe_posteriors,
    read_manifest,
    simulate_probe_manifest,
)
from .series import EnduranceTrials, ProbeSeries, read_endurance
from .wls import fit_wls

__all__ = [
    "DEFAULT_REST_MULTIPLIER",
    "FATIGUE_PARAMETERS",
    "FATIGUE_SAMPLER_CONFIG",
    "MANIFEST_COLUMNS",
    "MANIFEST_STATES",
    "FatiguePrior",
    "FatigueResult",
    "ProbeManifest",
    "ProbePosteriors",
    "fit_fatigue",
    "fit_protocol_manifest",
    "natural_parameters",
    "plot_fatigue_fit",
    "probe_posteriors",
    "read_manifest",
    "reference_curves",
    "simulate_probe_manifest",
]

#: emcee settings of the fatigue posterior: Laplace start, independence proposals.
FATIGUE_SAMPLER_CONFIG = SamplerConfig(
    n_walkers=16,
    n_ensembles=4,
    n_warmup=100,
    n_steps=640,
    max_steps=5120,
    n_keep=4000,
    min_ess=400.0,
    rhat_max=1.01,
    iat_factor=50.0,
    moves="independence",
    progress=None,
    min_draws_per_chain=50,
)


# ---------------------------------------------------------------------------
# the posterior
# ---------------------------------------------------------------------------


class _Data(NamedTuple):
    time_s: NDArray
    activation: NDArray
    y: NDArray  # observations: Pi_T or z = ln(1 + Pi_T)
    sd: NDArray  # marginal sd of y
    chol: NDArray | None  # lower Cholesky factor L of cov(y) if correlated, else None
    whiten: NDArray | None  # L^-1 (residuals r = L^-1 (y - mu))
    log1p: bool  # observations are z = ln(1 + Pi_T)
    load: NDArray
    ln_et: NDArray
    et_sd: float


def _data(
    probes: ProbeSeries | ProbePosteriors, endurance: EnduranceTrials | None, prior: FatiguePrior
) -> _Data:
    if isinstance(probes, ProbePosteriors):
        s = probes.series
        cov = probes.log1p_cov
        y, sd, chol, log1p = (
            probes.log1p_mean,
            np.sqrt(np.diag(cov)),
            np.linalg.cholesky(cov),
            True,
        )
    elif isinstance(probes, ProbeSeries):
        s = probes
        y, sd, chol, log1p = s.Pi_T_mean, s.Pi_T_sd, None, False
    else:
        raise TypeError("probes must be a ProbeSeries or ProbePosteriors")
    if endurance is not None and not isinstance(endurance, EnduranceTrials):
        raise TypeError("endurance must be EnduranceTrials or None")
    load = endurance.relative_load if endurance is not None else np.empty(0)
    et = endurance.endurance_s if endurance is not None else np.empty(0)
    return _Data(
        s.time_s,
        s.activation,
        np.asarray(y),
        np.asarray(sd),
        chol,
        None if chol is None else solve_triangular(chol, np.eye(chol.shape[0]), lower=True),
        log1p,
        load,
        np.log(et),
        prior.endurance_log_sd,
    )


def _capacities(nat: Mapping[str, NDArray], t: NDArray, u: NDArray, at_s=None) -> NDArray:
    r"""Capacity for each parameter row, shape (K, N) (or (K, len(at_s))).

    The recursion of :func:`~bayesmuscle.fatigue.capacity.simulate_capacity`,
    :math:`c_{i+1} = c_{eq} + (c_i - c_{eq}) e^{-Δ_i/\tau}`, is run for all rows at
    once, in closed form over each run of equal effort. The law's
    :math:`(c_{eq}, \tau)` at each effort is :math:`(c_\infty, \tau_F)` at ``u = 1``
    and :math:`(1, \tau_R)` at ``u = 0`` (the fatigue and recovery curves, taken
    directly), and for other efforts from
    :func:`~bayesmuscle.fatigue.capacity.capacity_law` (one call per row). Tested
    equal to ``simulate_capacity``; for ``at_s`` (dense curves) one
    ``simulate_capacity`` call per row.
    """
    K = nat["c_inf"].shape[0]
    if at_s is not None:
        out = np.empty((K, np.asarray(at_s).size))
        for k, cv in enumerate(_curves(nat)):
            out[k] = simulate_capacity(t, u, cv, at_s=at_s)
        return out
    ub = u[:-1]
    efforts = np.unique(ub)
    c_eq = np.empty((K, efforts.size))
    tau = np.empty((K, efforts.size))
    other = (efforts > 0.0) & (efforts < 1.0)
    c_eq[:, efforts == 1.0] = nat["c_inf"][:, None]
    tau[:, efforts == 1.0] = nat["tau_F_s"][:, None]
    c_eq[:, efforts == 0.0] = 1.0
    tau[:, efforts == 0.0] = nat["tau_R_s"][:, None]
    if other.any():
        for k, cv in enumerate(_curves(nat)):
            law = capacity_law(efforts[other], cv)
            c_eq[k, other] = law.c_eq
            tau[k, other] = law.tau_s
    out = np.empty((K, t.size))
    out[:, 0] = 1.0
    if not ub.size:
        return out
    which = np.searchsorted(efforts, ub)
    edges = [0, *(np.flatnonzero(np.diff(which) != 0) + 1).tolist(), ub.size]
    for i0, i1 in itertools.pairwise(edges):
        ce, ta = c_eq[:, which[i0], None], tau[:, which[i0], None]
        dt = (t[i0 + 1 : i1 + 1] - t[i0])[None, :]
        out[:, i0 + 1 : i1 + 1] = ce + (out[:, i0 : i0 + 1] - ce) * np.exp(-dt / ta)
    return out


def _curves(nat: Mapping[str, NDArray]):
    """One FatigueCurves per parameter row."""
    cols = (nat[k].tolist() for k in ("c_inf", "tau_F_s", "tau_R_s", "b0_s", "b1"))
    for ci, tf, tr, b0, b1 in zip(*cols, strict=True):
        yield FatigueCurves(ci, tf, tr, b0, b1)


def _valid(nat: Mapping[str, NDArray]) -> NDArray[np.bool_]:
    """Rows FatigueCurves accepts (checked before constructing it)."""
    ok = np.ones(nat["c_inf"].shape, dtype=bool)
    for name in FATIGUE_PARAMETERS:
        ok &= np.isfinite(nat[name])
    ok &= (nat["c_inf"] > 0.0) & (nat["c_inf"] < 1.0) & (nat["b1"] < 0.0)
    for name in ("Pi_T_max", "tau_F_s", "tau_R_s", "b0_s"):
        ok &= nat[name] > 0.0
    return ok


def _pointwise(
    theta: NDArray, data: _Data, nat: Mapping[str, NDArray] | None = None
) -> tuple[NDArray, NDArray]:
    r"""Per-probe and per-trial log-likelihoods, shapes (K, N) and (K, M).

    For correlated probes the per-probe terms are the sequential conditional
    densities :math:`\log p(z_i \mid z_{<i})` (they sum to the joint).
    """
    nat = natural_parameters(theta) if nat is None else nat
    c = _capacities(nat, data.time_s, data.activation)
    mu = nat["Pi_T_max"][:, None] * c
    if data.log1p:
        mu = np.log1p(mu)
    resid = data.y[None, :] - mu
    if data.chol is None:
        r = resid / data.sd
        ll_p = -0.5 * r * r - np.log(data.sd) - 0.5 * _LN_2PI
    else:
        r = resid @ data.whiten.T  # type: ignore[union-attr]
        ll_p = -0.5 * r * r - np.log(np.diag(data.chol)) - 0.5 * _LN_2PI
    if data.load.size:
        pred = np.log(nat["b0_s"])[:, None] + nat["b1"][:, None] * np.log(data.load)[None, :]
        e = (data.ln_et[None, :] - pred) / data.et_sd
        ll_e = -0.5 * e * e - math.log(data.et_sd) - 0.5 * _LN_2PI
    else:
        ll_e = np.zeros((theta.shape[0], 0))
    return ll_p, ll_e


def _log_posterior_factory(data: _Data, prior: FatiguePrior):
    loc, scale = prior.location(), prior.scale()

    def log_prob(theta: NDArray) -> NDArray:
        th = np.atleast_2d(np.asarray(theta, dtype=float))
        lp = _log_prior(th, loc, scale)
        ok = np.isfinite(lp)
        out = np.full(th.shape[0], -np.inf)
        if not ok.any():
            return out
        idx = np.flatnonzero(ok)
        nat = natural_parameters(th[idx])
        good = _valid(nat)
        if not good.all():
            idx = idx[good]
            nat = {k: v[good] for k, v in nat.items()}
        if idx.size:
            ll_p, ll_e = _pointwise(th[idx], data, nat)
            out[idx] = lp[idx] + ll_p.sum(axis=1) + ll_e.sum(axis=1)
        return out

    return log_prob


def _prior_only(data: _Data) -> tuple[str, ...]:
    """Parameters the data do not inform (module docstring, 'What the data inform')."""
    u = data.activation[:-1]  # the last row's effort acts after the last probe
    out = []
    if not np.any(u > 0.0):
        out.append("c_inf")
    if not np.any(u > EXACT_LOAD_RANGE[1]):  # tau_F_s acts only above u_hi = 0.95
        out.append("tau_F_s")
    effort_before = np.maximum.accumulate(u) > 0.0 if u.size else np.zeros(0, bool)
    rest_after = np.any((u < EXACT_LOAD_RANGE[0]) & np.concatenate([[False], effort_before[:-1]]))
    if not rest_after:
        out.append("tau_R_s")
    if data.load.size == 0 and not np.any((u > 0.0) & (u < 1.0)):
        out += ["b0_s", "b1"]
    return tuple(n for n in FATIGUE_PARAMETERS if n in out)


def _note(prior_only: tuple[str, ...]) -> str | None:
    if not prior_only:
        return None
    parts = []
    if "b0_s" in prior_only:
        parts.append(
            "b0_s and b1 are their priors: without endurance trials (and with efforts only "
            "0 or 1) the series does not inform the endurance function; give endurance "
            "trials (ENDURANCE.csv) to estimate them"
        )
    if "c_inf" in prior_only:
        parts.append("c_inf is its prior: no effort before the last probe")
    if "tau_F_s" in prior_only:
        parts.append("tau_F_s is its prior: no maximal effort (activation > 0.95)")
    if "tau_R_s" in prior_only:
        parts.append("tau_R_s is its prior: no probe during rest after an effort")
    return "; ".join(parts)


def _start(
    data: _Data,
    prior: FatiguePrior,
    log_prob,
    probes: ProbeSeries | ProbePosteriors | None = None,
    endurance: EnduranceTrials | None = None,
) -> NDArray:
    """Best start of a grid around the prior medians and the least-squares optimum.

    The grid is centred on the prior medians with ``Pi_T_max`` from the first probe;
    the optimum is :func:`~bayesmuscle.fatigue.wls.fit_wls`'s (series only).
    """
    loc, sc = prior.location(), prior.scale()
    first = float(np.expm1(data.y[0]) if data.log1p else data.y[0])
    pos = np.expm1(data.y) if data.log1p else data.y
    pos = pos[pos > 0]
    pi0 = first if first > 0 else (float(np.median(pos)) if pos.size else prior.Pi_T_max[0])
    base = loc.copy()
    base[0] = math.log(pi0)
    steps = np.array([-1.0, 0.0, 1.0])
    grid = np.array(np.meshgrid(steps, steps, steps, indexing="ij")).reshape(3, -1).T
    cand = np.repeat(base[None], grid.shape[0], axis=0)
    cand[:, 1:4] += grid * sc[1:4]
    cand = _sampled_from_normal(cand)
    if isinstance(probes, ProbeSeries):
        # the least-squares optimum: the posterior mode is near it whenever the data
        # inform the curves, however far from the prior medians the truth lies
        try:
            w = fit_wls(probes, endurance, reference=loc, et_sd=prior.endurance_log_sd)
            cand = np.vstack([cand, _sampled_from_normal(w.phi[None])])
        except (ValueError, FloatingPointError, np.linalg.LinAlgError):
            pass
    lp = log_prob(cand)
    if not np.any(np.isfinite(lp)):
        return _sampled_from_normal(loc)
    return cand[int(np.argmax(lp))]


#: Pilot runs choosing the main run's proposal (:func:`_approximation`): the main
#: run's settings, shorter, keeping every draw and checking nothing.
_PILOT_ROUNDS = 2
_PILOT_CONFIG = dataclasses.replace(
    FATIGUE_SAMPLER_CONFIG,
    n_ensembles=2,
    n_steps=200,
    max_steps=200,
    n_keep=100_000,
    min_ess=0.0,
    iat_factor=0.0,
    progress=False,
    min_draws_per_chain=1,
)


def _approximation(log_prob, x0: NDArray, prior: FatiguePrior, cfg: SamplerConfig, gen):
    """Starts and independence proposal of the main run (Laplace, then pilot runs).

    The Laplace approximation at the mode (from ``x0``); then, for
    ``moves="independence"``, :data:`_PILOT_ROUNDS` short pilot runs
    (:data:`_PILOT_CONFIG`), each with independence proposals from the previous
    approximation, whose post-warm-up draws give the next, moment-matched Gaussian
    (mean and covariance). The last one is the main run's proposal and the last
    pilot's draws its starts. Why: the posterior is skewed (``c_inf`` against its
    bound 0, ``tau_F_s`` long-tailed when the hold ends far from the asymptote),
    and the Laplace Gaussian at the mode is too narrow on the long side; two rounds
    of moment matching bring the main run's autocorrelation time to 4-20 steps
    (measured on prior draws; 5-200 with the Laplace proposal alone, 4-60 after
    one round). The main run's proposal is fixed, so it is an exact MCMC (the
    pilots only chose it).
    """
    approx = laplace(log_prob, x0, max_var=float(np.max(prior.scale())) ** 2)
    mode, chol = approx.mode, np.linalg.cholesky(approx.cov)

    def initial(g: np.random.Generator, n: int) -> NDArray:
        return mode + g.standard_normal((n, mode.size)) @ chol.T

    if cfg.moves != "independence":
        return initial, None
    start: Any = initial
    proposal = (mode, approx.cov)
    for k in range(_PILOT_ROUNDS):
        # never longer than the main run (cheap configurations stay cheap)
        steps = min(_PILOT_CONFIG.n_steps, cfg.n_steps)
        warmup = min(_PILOT_CONFIG.n_warmup, cfg.n_warmup) // (k + 1)
        pilot_cfg = dataclasses.replace(
            _PILOT_CONFIG, progress=cfg.progress, n_warmup=warmup, n_steps=steps, max_steps=steps
        )
        pilot = sample(
            log_prob,
            start,
            names=_SAMPLED,
            config=pilot_cfg,
            vectorize=True,
            rng=gen,
            label=f"fatigue pilot {k + 1}",
            warn=False,
            approximation=proposal,
        )
        draws = pilot.flat()
        cov = np.cov(draws.T) + 1e-10 * np.eye(mode.size)
        try:
            np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            break
        start, proposal = draws, (draws.mean(axis=0), cov)
    return start, proposal


class FatigueResult(NamedTuple):
    r"""Posterior of the fatigue-curve parameters.

    Attributes
    ----------
    idata : arviz.InferenceData
        ``posterior``: the six parameters, ``c`` (capacity on ``time_grid_s``) and
        ``Pi_T_probe`` (:math:`\Pi_{T,max} c(t_i)` at the probes);
        ``log_likelihood``: ``probes`` (per probe) and ``endurance`` (per trial, if
        any); ``observed_data`` and ``posterior_predictive`` (a replicate of each),
        under the same names so that ``arviz.plot_ppc`` pairs them: ``probe_Pi_T``
        (each probe's Pi_T [-]) and ``endurance_s`` (each trial's time to failure
        [s]); ``constant_data``: ``time_s``, ``activation``, ``Pi_T_sd``,
        ``relative_load`` (and ``log1p_Pi_T``, ``log1p_Pi_T_cov`` for probes from taps).
    summaries : dict of str to Summary
        The six parameters' posterior summaries.
    diagnostics : Diagnostics
        Of the fatigue MCMC (for a manifest: the worst case over it and every
        probe's muscle-state run).
    prior_only : tuple of str
        Parameters the data do not inform (their posterior is their prior).
    note : str or None
        Why, in words.
    prior : FatiguePrior
    n_probes, n_trials : int
        Number of probes and of endurance trials.
    probes : ProbePosteriors or None
        The per-probe posteriors when fitted from tap recordings.
    seed : int or None
        Seed of the run (if given as an int).
    identifiability : Identifiability or None
        Posterior contraction of each parameter and the correlation of ``tau_F_s``
        and ``tau_R_s`` (:mod:`~bayesmuscle.fatigue.identify`), with warnings where
        the protocol does not separate fatigue from recovery.
    """

    idata: Any
    summaries: dict[str, Summary]
    diagnostics: Diagnostics
    prior_only: tuple[str, ...]
    note: str | None
    prior: FatiguePrior
    n_probes: int
    n_trials: int
    probes: ProbePosteriors | None = None
    seed: int | None = None
    identifiability: Identifiability | None = None

    @property
    def converged(self) -> bool:
        """Whether the MCMC run(s) met the convergence criteria."""
        return self.diagnostics.converged

    def draws(self, name: str) -> NDArray[np.float64]:
        """All posterior draws of a scalar parameter, flattened."""
        return np.asarray(self.idata.posterior[name].values, dtype=float).ravel()

    def summary(self) -> Any:
        """The six parameters' summaries as a pandas DataFrame.

        Index ``quantity``; columns ``mean``, ``sd``, ``hdi95_low``, ``hdi95_high``
        (units of each parameter: ``tau_F_s`` and ``tau_R_s`` in s).

        Examples
        --------
        >>> fit.summary().loc["tau_F_s", "mean"]  # doctest: +SKIP
        """
        from ..vocabulary import summary_frame

        return summary_frame({n: self.summaries[n] for n in FATIGUE_PARAMETERS})

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of ``bayesmuscle fatigue fit --json``.

        ``{"Pi_T_max": SUMMARY, "c_inf": .., "tau_F_s": .., "tau_R_s": .., "b0_s": ..,
        "b1": .., "diagnostics": {..}, "prior_only": [names], "note": str | null,
        "identifiability": {"contraction": {..}, "correlation_tau_F_tau_R": ..,
        "separable": bool, "messages": [..]}}``; each SUMMARY also has the posterior
        ``"median"`` (the point estimate of choice for the skewed time constants).
        """
        out: dict[str, Any] = {}
        for n in FATIGUE_PARAMETERS:
            out[n] = self.summaries[n].to_dict()
            out[n]["median"] = float(np.median(self.draws(n)))
        out["diagnostics"] = self.diagnostics.to_dict()
        out["prior_only"] = list(self.prior_only)
        out["note"] = self.note
        if self.identifiability is not None:
            out["identifiability"] = self.identifiability.to_dict()
        return out


def fit_fatigue(
    probes: ProbeSeries | ProbePosteriors,
    endurance: EnduranceTrials | None = None,
    *,
    prior: FatiguePrior | None = None,
    config: SamplerConfig | None = None,
    n_grid: int = 200,
    rng: RNGLike = None,
    warn_identifiability: bool = True,
) -> FatigueResult:
    r"""Posterior of ``(Pi_T_max, c_inf, tau_F_s, tau_R_s, b0_s, b1)`` (module docstring).

    Parameters
    ----------
    probes : ProbeSeries or ProbePosteriors
        Maximal-effort probes of ``Pi_T`` under a known effort
        (:func:`~bayesmuscle.fatigue.series.read_series`), or per-probe posteriors
        from tap recordings (:func:`probe_posteriors`). The muscle is fresh
        (``c = 1``) at the first probe.
    endurance : EnduranceTrials, optional
        Fresh holds to failure (:func:`~bayesmuscle.fatigue.series.read_endurance`).
    prior : FatiguePrior, optional
        Default ``FatiguePrior()`` (general joint region).
    config : SamplerConfig, optional
        Default :data:`FATIGUE_SAMPLER_CONFIG`.
    n_grid : int, default 200
        Points of the capacity curve ``c`` stored in the posterior (plus the probe
        times), from the first to the last probe.
    rng : numpy.random.Generator, int or None
    warn_identifiability : bool, default True
        Issue an :class:`~bayesmuscle.fatigue.identify.IdentifiabilityWarning` when
        the protocol does not separate fatigue from recovery (the messages are in
        ``result.identifiability`` and ``result.note`` either way).

    Returns
    -------
    FatigueResult
        A :class:`~bayesmuscle.errors.ConvergenceWarning` is issued if the run does
        not converge (``result.converged`` is then ``False``).
    """
    prior = prior or FatiguePrior()
    cfg = config or FATIGUE_SAMPLER_CONFIG
    if int(n_grid) < 2:
        raise ValueError("n_grid must be at least 2")
    seed = seed_of(rng)
    gen = as_generator(rng)
    data = _data(probes, endurance, prior)
    log_prob = _log_posterior_factory(data, prior)
    x0 = _start(data, prior, log_prob, probes, endurance)
    start, approximation = _approximation(log_prob, x0, prior, cfg, gen)
    res = sample(
        log_prob,
        start,
        names=_SAMPLED,
        config=cfg,
        vectorize=True,
        rng=gen,
        label="fatigue",
        approximation=approximation,
    )
    shape = res.samples.shape[:2]
    flat = res.flat()
    nat = natural_parameters(flat)
    ll_p, ll_e = _pointwise(flat, data, nat)
    t = data.time_s
    grid = np.unique(np.concatenate([np.linspace(t[0], t[-1], int(n_grid)), t]))
    c_grid = _capacities(nat, t, data.activation, at_s=grid)
    c_probe = c_grid[:, np.searchsorted(grid, t)]
    pi_probe = nat["Pi_T_max"][:, None] * c_probe
    predictive = _predictive(nat, pi_probe, data, gen)
    series = probes.series if isinstance(probes, ProbePosteriors) else probes

    def transform(samples: NDArray) -> dict[str, NDArray]:
        # samples is res.samples, whose flattening nat already holds
        out = {k: v.reshape(shape) for k, v in nat.items()}
        out["c"] = c_grid.reshape(*shape, -1)
        out["Pi_T_probe"] = pi_probe.reshape(*shape, -1)
        return out

    log_lik = {"probes": ll_p.reshape(*shape, -1)}
    observed: dict[str, ArrayLike] = {"probe_Pi_T": series.Pi_T_mean}
    constant: dict[str, ArrayLike] = {
        "time_s": series.time_s,
        "activation": series.activation,
        "Pi_T_sd": series.Pi_T_sd,
    }
    dims = {
        "c": ["time_grid_s"],
        "Pi_T_probe": ["probe"],
        "probes": ["probe"],
        "probe_Pi_T": ["probe"],
        "time_s": ["probe"],
        "activation": ["probe"],
        "Pi_T_sd": ["probe"],
    }
    if data.log1p:
        # the likelihood's own data (not replicated, so constant rather than observed)
        constant["log1p_Pi_T"] = data.y
        constant["log1p_Pi_T_cov"] = probes.log1p_cov  # type: ignore[union-attr]
        dims |= {"log1p_Pi_T": ["probe"], "log1p_Pi_T_cov": ["probe", "probe2"]}
    coords: dict[str, ArrayLike] = {"probe": np.arange(t.size), "time_grid_s": grid}
    if data.load.size:
        log_lik["endurance"] = ll_e.reshape(*shape, -1)
        observed["endurance_s"] = np.exp(data.ln_et)
        constant["relative_load"] = data.load
        dims |= {
            "endurance": ["trial"],
            "endurance_s": ["trial"],
            "relative_load": ["trial"],
        }
        coords["trial"] = np.arange(data.load.size)
    if data.log1p:
        coords["probe2"] = np.arange(t.size)
    prior_only = _prior_only(data)
    ident = identifiability(nat, prior, prior_only=prior_only, warn=warn_identifiability)
    note = _note(prior_only)
    if ident.messages:
        note = "; ".join([*([note] if note else []), *ident.messages])
    idata = to_inference_data(
        res,
        transform=transform,
        log_likelihood=log_lik,
        posterior_predictive={k: v.reshape(*shape, -1) for k, v in predictive.items()},
        observed_data=observed,
        constant_data=constant,
        coords=coords,
        dims=dims,
        attrs={
            "fatigue_prior": json.dumps(prior.to_dict()),
            "prior_only": ",".join(prior_only),
            "seed": -1 if seed is None else seed,
            "probe_space": "log1p_Pi_T" if data.log1p else "Pi_T",
        },
    )
    summaries = {n: summarize(idata.posterior[n].values) for n in FATIGUE_PARAMETERS}
    diag = res.diagnostics
    if isinstance(probes, ProbePosteriors) and probes.diagnostics:
        diag = Diagnostics.combine([diag, *probes.diagnostics])
    return FatigueResult(
        idata,
        summaries,
        diag,
        prior_only,
        note,
        prior,
        int(t.size),
        int(data.load.size),
        probes if isinstance(probes, ProbePosteriors) else None,
        seed,
        ident,
    )


def _predictive(
    nat: Mapping[str, NDArray], pi_probe: NDArray, data: _Data, gen: np.random.Generator
) -> dict[str, NDArray]:
    """A replicate of every probe and every endurance trial per draw."""
    K, N = pi_probe.shape
    eps = gen.standard_normal((K, N))
    if data.log1p:
        rep = np.expm1(np.log1p(pi_probe) + eps @ data.chol.T)  # type: ignore[union-attr]
    else:
        rep = pi_probe + eps * data.sd
    out = {"probe_Pi_T": rep}
    if data.load.size:
        ln_et = np.log(nat["b0_s"])[:, None] + nat["b1"][:, None] * np.log(data.load)[None, :]
        out["endurance_s"] = np.exp(ln_et + data.et_sd * gen.standard_normal(ln_et.shape))
    return out


def fit_protocol_manifest(
    manifest_csv: str | os.PathLike[str] | ProbeManifest,
    endurance: EnduranceTrials | str | os.PathLike[str] | None = None,
    *,
    prior: FatiguePrior | None = None,
    config: SamplerConfig | None = None,
    state_config: SamplerConfig | None = None,
    model: str = "joint",
    tap_duration_s: float = DEFAULT_TAP_DURATION_S,
    rng: RNGLike = None,
) -> FatigueResult:
    """End to end: tap recordings at known times to the fatigue posterior.

    :func:`read_manifest`, then :func:`probe_posteriors` (a muscle-state posterior
    per probe), then :func:`fit_fatigue` on the probes' Gaussian in
    ``z = ln(1 + Pi_T)`` with their shared-reference covariance, so the credible
    intervals carry both the taps' and the protocol's uncertainty.

    Parameters
    ----------
    manifest_csv : str, path-like or ProbeManifest
        The MANIFEST.csv (format in :func:`read_manifest`).
    endurance : EnduranceTrials, str or path-like, optional
        Endurance trials, or the path of an ENDURANCE.csv.
    prior, config : optional
        As in :func:`fit_fatigue`.
    state_config, model, tap_duration_s : optional
        As in :func:`probe_posteriors`.
    rng : numpy.random.Generator, int or None
        Split into two children: the first for :func:`probe_posteriors` (probe ``i``
        uses its ``i``-th child), the second for the fatigue fit.

    Returns
    -------
    FatigueResult
        With ``probes`` the per-probe posteriors; ``diagnostics`` the worst case over
        the fatigue run and every state run.
    """
    seed = seed_of(rng)
    manifest = (
        manifest_csv if isinstance(manifest_csv, ProbeManifest) else read_manifest(manifest_csv)
    )
    if endurance is not None and not isinstance(endurance, EnduranceTrials):
        endurance = read_endurance(endurance)
    g_probes, g_fit = as_generator(rng).spawn(2)
    probes = probe_posteriors(
        manifest,
        model=model,
        state_config=state_config,
        tap_duration_s=tap_duration_s,
        rng=g_probes,
    )
    res = fit_fatigue(probes, endurance, prior=prior, config=config, rng=g_fit)
    return res._replace(seed=seed)
