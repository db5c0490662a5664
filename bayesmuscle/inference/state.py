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
    exported values (:func:`estimates_from_device`). Stage 1 chooses each tap's model
    from the tap model family (third mode, relaxation, creep, AR(1) noise) and
    carries the third mode's frequency where the tap has one; stage 2 uses it.

Quality control and robustness
    Taps flagged by stage 1's checks (the device's categories: insufficient
    oscillation, probe jump-off, excessive noise) are left out while two unflagged
    taps remain in their state, and listed with their reasons (``TapUse``). Every
    used tap gets an outlier check (posterior predictive tail probability of its
    distance from the state, and its PSIS-LOO Pareto k); the Student-t tap scatter
    bounds the pull of any one tap (a tap placed elsewhere is not flagged by QC but
    is down-weighted by the scatter and reported as an outlier).

Choice of model
    ``model="auto"`` fits ``joint`` and ``sls`` and keeps ``sls`` unless ``joint``'s LOO
    ELPD is higher by more than 2 (a decay-rate change the layer cannot explain);
    ``bayesmuscle state`` does this by default.

Models, priors and the tap likelihood: :mod:`bayesmuscle.inference.state_models`;
the result, its JSON and its file: :mod:`bayesmuscle.inference.state_result`; the
figure: :mod:`bayesmuscle.inference.state_plot`.
"""

from __future__ import annotations

import dataclasses
import json
import os
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._random import RNGLike, as_generator, seed_of
from ..errors import InputError
from ..recording import (
    DEFAULT_TAP_DURATION_S,
    Recording,
    check_duration_s,
    read_tap_csv,
    tap_inputs,
)
from .sampling import (
    SamplerConfig,
    arviz,
    laplace,
    sample,
    summarize,
    to_inference_data,
)
from .state_models import (
    AUTO_CANDIDATES,
    AUTO_ELPD_MARGIN,
    FIT_MODELS,
    MIN_TAPS_PER_STATE_SCATTER,
    MODELS,
    StateModel,
    StatePrior,
    _compile,
    _derived,
    _initial_theta,
    _log_posterior_factory,
    _pointwise,
    _predictive,
    _Spec,
    _tap_terms,
)
from .state_plot import plot_state
from .state_result import (
    _SINGLE_VARS,
    SUMMARY_VARS,
    StateResult,
    TapUse,
    load_state_result,
    save_state_result,
)
from .tap import TapPrior
from .tap_estimate import (
    DEVICE_ROUNDING,
    TapEstimate,
    estimate_tap,
    estimates_from_device,
)

__all__ = [
    "AUTO_CANDIDATES",
    "DEVICE_ROUNDING",
    "FIT_MODELS",
    "MIN_TAPS_PER_STATE_SCATTER",
    "MODELS",
    "STATE_SAMPLER_CONFIG",
    "StateModel",
    "StatePrior",
    "StateResult",
    "TapEstimate",
    "TapInput",
    "TapUse",
    "analyze_condition",
    "analyze_state",
    "estimate_tap",
    "estimates_from_device",
    "load_state_result",
    "plot_state",
    "save_state_result",
]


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


def _split_flagged(
    est: list[TapEstimate], exclude: bool
) -> tuple[list[TapEstimate], list[TapEstimate]]:
    """Used and excluded taps: flagged taps are left out while 2 unflagged remain."""
    clean = [t for t in est if not t.flags]
    if not exclude or len(clean) < 2 or len(clean) == len(est):
        return list(est), []
    return clean, [t for t in est if t.flags]


def _tap_checks(
    idata: Any, spec: _Spec, samples: NDArray, loo: Any = None, n_draws: int = 400
) -> tuple[NDArray, NDArray]:
    """Per used tap: posterior predictive tail probability of its distance, Pareto k."""
    from scipy.stats import f as f_dist  # here: the CLI's start-up stays light

    flat = samples.reshape(-1, samples.shape[-1])
    step = max(1, flat.shape[0] // n_draws)
    m2, _, dim = _tap_terms(flat[::step], spec)
    p = np.mean(f_dist.sf(m2 / dim, dim, spec.nu), axis=0)
    az = arviz()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            loo = loo if loo is not None else az.loo(idata, var_name="taps", pointwise=True)
            k = np.asarray(loo.pareto_k)
    except Exception:  # a diagnostic only: never fail the analysis for it
        k = np.full(p.size, np.nan)
    return p, k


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
    exclude_flagged: bool = True,
    mode3: bool = True,
) -> StateResult:
    r"""Posterior of ``Pi_d`` and ``Pi_T`` from relaxed and tensed multiscans.

    Parameters
    ----------
    relaxed, tensed : sequence of Recording, TapEstimate or path
        Taps of the relaxed and of the tensed muscle: recordings, or tap CSV paths
        (read with :func:`~bayesmuscle.recording.read_tap_csv`), go through stage 1
        (:func:`estimate_tap`); estimates, e.g. from :func:`estimates_from_device`, are
        used as they are. Taps that cannot be read or analysed are left out and listed
        in ``rejected`` with the problem.
    model : {"joint", "shared", "decrement", "sls", "auto"}, default "joint"
        Muscle-level model (:mod:`~bayesmuscle.inference.state_models`); ``"auto"``
        fits ``joint`` and ``sls`` and keeps ``sls`` unless ``joint``'s LOO ELPD is
        higher by more than
        :data:`~bayesmuscle.inference.state_models.AUTO_ELPD_MARGIN` (``requested_model``
        then says ``"auto"``, ``auto_loo`` gives the ELPDs).
    prior : StatePrior, optional
    tap_prior : TapPrior, optional
        Search box of stage 1.
    config : SamplerConfig, optional
        emcee settings (default :data:`STATE_SAMPLER_CONFIG`).
    compare : bool, default False
        Also fit the other models and store each model's LOO ELPD in ``loo``.
    tap_duration_s : float, default 0.015
        Duration of the tap force [s] for taps given as paths.
    rng : numpy.random.Generator, int or None
        The models' samplers use independent child streams of it, so a model's
        draws do not depend on whether the others were fitted.
    exclude_flagged : bool, default True
        Leave out taps that stage 1's quality checks flagged (device categories:
        insufficient oscillation, probe jump-off, excessive noise) as long as two
        unflagged taps remain in their state; they are listed in ``taps`` with
        ``used = False`` and their reasons.
    mode3 : bool, default True
        Use the third mode of tensed taps whose model has one: the ratio of its
        natural frequency to mode 1's is :math:`\sqrt{(1 + 9\Pi_T)/(1 + \Pi_T)}`
        (the paper's string; in ``sls`` from the layer's cubic).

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
    gens = dict(zip(FIT_MODELS, as_generator(rng).spawn(len(FIT_MODELS)), strict=True))
    all_r, bad_r = _estimates_from(relaxed, "relaxed", tap_prior, tap_duration_s)
    all_t, bad_t = _estimates_from(tensed, "tensed", tap_prior, tap_duration_s)
    rejected = tuple(bad_r + bad_t)
    _check_usable("relaxed", all_r, bad_r)
    _check_usable("tensed", all_t, bad_t)
    est_r, out_r = _split_flagged(all_r, exclude_flagged)
    est_t, out_t = _split_flagged(all_t, exclude_flagged)
    cfg = config or STATE_SAMPLER_CONFIG
    # the other models only serve the LOO comparison: a shorter cap on their extensions
    others = dataclasses.replace(cfg, max_steps=max(cfg.n_steps, cfg.max_steps // 2))
    first = AUTO_CANDIDATES if model == "auto" else (model,)
    fits = {m: _fit(est_r, est_t, m, prior, cfg, gens[m], mode3) for m in first}
    if compare:
        fits.update(
            {
                m: _fit(est_r, est_t, m, prior, others, gens[m], mode3)
                for m in FIT_MODELS
                if m not in fits
            }
        )
    az = arviz()
    elpd: dict[str, float] = {}
    loos: dict[str, Any] = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for m in fits if (compare or model == "auto") else ():
            loos[m] = az.loo(fits[m][0], var_name="taps", pointwise=True)
            elpd[m] = float(loos[m].elpd_loo)
    auto_loo = None
    chosen = model
    if model == "auto":
        auto_loo = {m: elpd[m] for m in AUTO_CANDIDATES}
        chosen = "joint" if auto_loo["joint"] > auto_loo["sls"] + AUTO_ELPD_MARGIN else "sls"
    idata, diag, spec, samples = fits[chosen]
    loo = {m: elpd[m] for m in FIT_MODELS} if compare else None
    if loo is not None:
        idata.posterior.attrs["loo"] = json.dumps(loo)
    summaries = {v: summarize(idata.posterior[v].values) for v in SUMMARY_VARS}
    p, k = _tap_checks(idata, spec, samples, loos.get(chosen))
    used3 = set((spec.taps[0][0].size + spec.mode3_idx).tolist())
    taps = []
    for i, (st, t) in enumerate(
        [*(("relaxed", t) for t in est_r), *(("tensed", t) for t in est_t)]
    ):
        ki = float(k[i]) if np.isfinite(k[i]) else None
        taps.append(_use(st, t, True, i in used3, float(p[i]), ki))
    taps += [_use("relaxed", t, False) for t in out_r] + [_use("tensed", t, False) for t in out_t]
    idata.posterior.attrs.update(
        {"model": chosen, "seed": -1 if seed is None else seed, "rejected": json.dumps(rejected)}
    )
    return StateResult(
        chosen,
        idata,
        summaries,
        diag,
        tuple(est_r),
        tuple(est_t),
        rejected,
        loo,
        seed,
        tuple(taps),
        model,
        auto_loo,
    )


def _use(
    state: str,
    t: TapEstimate,
    used: bool,
    mode3: bool = False,
    p: float | None = None,
    k: float | None = None,
) -> TapUse:
    return TapUse(
        state, t.source, t.tap_model, t.flags, t.reasons, used, mode3, t.beta, t.f_hz, p, k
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
    idata, diag, _, _ = _fit(est, [], "single", prior, config, as_generator(rng))
    summaries = {v: summarize(idata.posterior[v].values) for v in _SINGLE_VARS}
    idata.posterior.attrs.update(
        {"model": "single", "seed": -1 if seed is None else seed, "rejected": json.dumps(bad)}
    )
    return StateResult("single", idata, summaries, diag, tuple(est), (), tuple(bad), None, seed)


def _fit(est_r, est_t, model, prior, config, gen, mode3=True):
    """One model's posterior: ``(idata, diagnostics, spec, samples)``."""
    spec = _compile(est_r, est_t, model, prior, mode3)
    log_prob = _log_posterior_factory(spec)
    x0 = _initial_theta(est_r, est_t, spec)
    if not np.isfinite(log_prob(x0[None])[0]):  # e.g. a tensed start that does not oscillate
        x0[2] = 0.0
        if model == "joint":
            x0[3] = 0.0
    approx = laplace(log_prob, x0, bounds=(spec.lo, spec.hi), max_var=1.0)
    if model == "sls":  # the layer's u: a second start (a visible layer, or none)
        x1 = _initial_theta(est_r, est_t, spec, layer_u=0.02)
        if np.isfinite(log_prob(x1[None])[0]):
            alt = laplace(log_prob, x1, bounds=(spec.lo, spec.hi), max_var=1.0)
            if log_prob(alt.mode[None])[0] > log_prob(approx.mode[None])[0]:
                approx = alt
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
        # observed and replicated taps share names, so arviz.plot_ppc pairs them
        observed_data={
            "tap_beta": np.array([t.beta for t in taps]),
            "tap_f_hz": np.array([t.f_hz for t in taps]),
        },
        constant_data={
            "y": y,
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
            "tap_beta": ["tap"],
            "tap_f_hz": ["tap"],
            "y": ["tap", "coord"],
            "y_cov": ["tap", "coord", "coord2"],
            "tensed": ["tap"],
        },
        attrs={"state_prior": json.dumps(prior.to_dict())},
    )
    return idata, res.diagnostics, spec, res.samples
