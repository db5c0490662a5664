"""The one emcee/ArviZ wrapper every posterior in bayesmuscle uses.

A model is just a function: ``log_prob(theta) -> float`` (or, vectorised,
``log_prob(thetas[k, ndim]) -> array[k]``). :func:`sample` runs it with emcee and
checks convergence; :func:`to_inference_data` turns the result into an ArviZ
:class:`~arviz.InferenceData`; :func:`summarize` gives the JSON summaries.

Independent ensembles
    Walkers of one affine-invariant ensemble are not independent chains, so R-hat
    over walkers says little. :func:`sample` runs ``n_ensembles`` independent
    ensembles from independently dispersed starts; R-hat (rank-normalised, split) is
    computed with one chain per *ensemble*, its draws the ensemble's walkers in step
    order. ESS (bulk and tail, ArviZ) is computed with one chain per walker, and the
    integrated autocorrelation time (emcee) per ensemble.

Convergence
    A run is *converged* when R-hat <= ``rhat_max``, bulk and tail ESS >=
    ``min_ess``, and the kept steps are at least ``iat_factor`` times the largest
    integrated autocorrelation time (emcee's advice). A run that is not converged is
    extended (doubling its kept steps) up to ``max_steps``; if it still fails, a
    :class:`~bayesmuscle.errors.ConvergenceWarning` is issued and the result's
    ``diagnostics.converged`` is ``False``.

Box bounds
    A model whose prior is a box (``bounds=(lower, upper)`` given to :func:`sample`)
    is also not converged when its posterior piles up on a bound
    (:func:`boundary_pileup`): the data then push the parameter out of the box, and
    the interval reports the prior's edge, not the data.

Randomness
    emcee's internal ``RandomState`` of each ensemble is seeded from the ``rng``
    generator, and walkers start from draws of it; the global NumPy state is never
    touched, so the same seed gives the same draws.
"""

from __future__ import annotations

import json
import math
import os
import sys
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._io import atomic_path
from .._random import RNGLike, as_generator
from ..errors import ConvergenceWarning, InputError

__all__ = [
    "Diagnostics",
    "LaplaceApproximation",
    "MCMCResult",
    "SamplerConfig",
    "Summary",
    "arviz",
    "boundary_pileup",
    "compact_inference_data",
    "compute_diagnostics",
    "diagnostics_of",
    "fold_walkers",
    "laplace",
    "load_netcdf",
    "sample",
    "save_netcdf",
    "summarize",
    "to_inference_data",
    "units_of",
]


def arviz():
    """Import and return :mod:`arviz`, silencing its import-time refactor notice."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        import arviz as az
    return az


@dataclass(frozen=True)
class SamplerConfig:
    """Settings of an emcee run (immutable; use :func:`dataclasses.replace`).

    Parameters
    ----------
    n_walkers : int, default 16
        Walkers per ensemble (at least ``2 * ndim``; raised automatically if less).
    n_ensembles : int, default 4
        Independent ensembles (the chains of R-hat).
    n_warmup : int, default 400
        Steps discarded at the start of each ensemble.
    n_steps : int, default 800
        Steps kept per ensemble in the first pass.
    max_steps : int, default 6400
        Largest number of kept steps per ensemble after extensions.
    n_keep : int, default 4000
        Largest number of draws kept in total (across all walkers); the chain is
        thinned to about its bulk ESS within ``[STORED_MIN_DRAWS,
        min(n_keep, STORED_MAX_DRAWS)]``. Diagnostics use the unthinned chain.
    min_ess : float, default 400
        Required bulk and tail effective sample size (smallest over parameters).
    rhat_max : float, default 1.01
        Largest acceptable R-hat across ensembles.
    iat_factor : float, default 50
        Required ratio of kept steps to the integrated autocorrelation time.
    moves : {"stretch", "de", "independence"}, default "stretch"
        emcee proposal: the affine-invariant stretch move, differential
        evolution (80 % ``DEMove``, 20 % ``DESnookerMove``), or ``"independence"``:
        80 % independence Metropolis-Hastings proposals from a multivariate
        Student-t (5 degrees of freedom) centred on the ``approximation`` given to
        :func:`sample` with its covariance scaled by 1.3^2 (nearly independent
        draws when the posterior is close to that Gaussian; the heavier tails keep
        the chain uniformly ergodic), plus 20 % stretch moves for robustness where it
        is not.
    progress : bool or None, default None
        Show a progress bar; ``None`` means only when stderr is a terminal.
    min_draws_per_chain : int, default 100
        Thinning to ``n_keep`` keeps at least this many draws per ensemble (the
        chains of the ArviZ ``InferenceData``, for ArviZ's per-chain diagnostics).
    adapt : bool, default False
        With ``moves="independence"``: after the warm-up, re-fit each ensemble's
        proposal to the mean and covariance of the second half of its own warm-up
        (the ensembles stay independent; the proposal is fixed while draws are kept,
        so the kept chain is a valid Markov chain). Helps where the Laplace
        approximation is poor (skewed scatter parameters with few taps).
    """

    n_walkers: int = 16
    n_ensembles: int = 4
    n_warmup: int = 400
    n_steps: int = 800
    max_steps: int = 6400
    n_keep: int = 4000
    min_ess: float = 400.0
    rhat_max: float = 1.01
    iat_factor: float = 50.0
    moves: str = "stretch"
    progress: bool | None = None
    min_draws_per_chain: int = 100
    adapt: bool = False

    def __post_init__(self) -> None:
        for name in (
            "n_walkers",
            "n_ensembles",
            "n_warmup",
            "n_steps",
            "max_steps",
            "n_keep",
            "min_draws_per_chain",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                raise TypeError(f"{name} must be an integer")
        if self.n_walkers < 2 or self.n_ensembles < 1 or self.n_steps < 10:
            raise ValueError("need n_walkers >= 2, n_ensembles >= 1, n_steps >= 10")
        if self.n_warmup < 0 or self.max_steps < self.n_steps or self.n_keep < 1:
            raise ValueError("need n_warmup >= 0, max_steps >= n_steps, n_keep >= 1")
        if self.moves not in ("stretch", "de", "independence"):
            raise ValueError("moves must be 'stretch', 'de' or 'independence'")
        if self.min_draws_per_chain < 1:
            raise ValueError("min_draws_per_chain must be >= 1")
        if not (self.min_ess >= 0 and self.rhat_max >= 1 and self.iat_factor >= 0):
            raise ValueError("need min_ess >= 0, rhat_max >= 1, iat_factor >= 0")


class Diagnostics(NamedTuple):
    """Convergence diagnostics of an MCMC run.

    Attributes
    ----------
    ess_bulk_min, ess_tail_min : float
        Smallest bulk / tail ESS over the parameters (one chain per walker).
    rhat_max : float
        Largest rank-normalised split R-hat over the parameters, one chain per
        independent ensemble (``nan`` with a single ensemble).
    iat_max_steps : float
        Largest integrated autocorrelation time [steps] over ensembles and
        parameters.
    n_steps : int
        Kept steps per ensemble (before thinning).
    converged : bool
        All criteria of :class:`SamplerConfig` met.
    reasons : tuple of str
        Why the run is not converged (empty if it is).
    """

    ess_bulk_min: float
    ess_tail_min: float
    rhat_max: float
    iat_max_steps: float
    n_steps: int
    converged: bool
    reasons: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict (``nan`` becomes ``None``)."""
        return {
            "ess_bulk_min": _finite_or_none(self.ess_bulk_min),
            "ess_tail_min": _finite_or_none(self.ess_tail_min),
            "rhat_max": _finite_or_none(self.rhat_max),
            "iat_max_steps": _finite_or_none(self.iat_max_steps),
            "n_steps": int(self.n_steps),
            "converged": bool(self.converged),
            "reasons": list(self.reasons),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Diagnostics:
        """Inverse of :meth:`to_dict`."""

        def number(key: str) -> float:
            value = d.get(key)
            return math.nan if value is None else float(value)

        return cls(
            number("ess_bulk_min"),
            number("ess_tail_min"),
            number("rhat_max"),
            number("iat_max_steps"),
            int(d.get("n_steps", 0)),
            bool(d.get("converged", False)),
            tuple(d.get("reasons", ())),
        )

    @staticmethod
    def combine(items: Sequence[Diagnostics]) -> Diagnostics:
        """Worst case over several runs (for analyses made of several samplers)."""
        if not items:
            raise ValueError("nothing to combine")
        return Diagnostics(
            min(d.ess_bulk_min for d in items),
            min(d.ess_tail_min for d in items),
            max(d.rhat_max for d in items),
            max(d.iat_max_steps for d in items),
            min(d.n_steps for d in items),
            all(d.converged for d in items),
            tuple(r for d in items for r in d.reasons),
        )


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


class MCMCResult(NamedTuple):
    """Draws of an emcee run.

    Attributes
    ----------
    samples : numpy.ndarray
        Shape ``(n_chains, n_draws, n_dim)``: one chain per walker, ordered
        ensemble-major (chain ``c`` belongs to ensemble ``c // n_walkers``), after
        warm-up and thinning.
    log_prob : numpy.ndarray
        Shape ``(n_chains, n_draws)``: log posterior density of each draw.
    names : tuple of str
        Parameter names, one per dimension.
    n_ensembles, n_walkers : int
        Layout of the chains.
    thin : int
        Thinning applied to the stored draws (at least
        ``SamplerConfig.min_draws_per_chain`` draws per ensemble are kept where the
        chain is that long).
    acceptance : numpy.ndarray
        Acceptance fraction per chain.
    iat_steps : numpy.ndarray
        Integrated autocorrelation time per parameter [steps] (max over ensembles).
    diagnostics : Diagnostics
    """

    samples: NDArray[np.float64]
    log_prob: NDArray[np.float64]
    names: tuple[str, ...]
    n_ensembles: int
    n_walkers: int
    thin: int
    acceptance: NDArray[np.float64]
    iat_steps: NDArray[np.float64]
    diagnostics: Diagnostics

    def draws(self, name: str) -> NDArray[np.float64]:
        """Draws of one parameter, shape ``(n_chains, n_draws)``."""
        return self.samples[..., self.names.index(name)]

    def flat(self) -> NDArray[np.float64]:
        """All draws, shape ``(n_chains * n_draws, n_dim)``."""
        return self.samples.reshape(-1, self.samples.shape[-1])


#: Draws :func:`sample` keeps (and a result stores): the run's smallest bulk ESS, at
#: least :data:`STORED_MIN_DRAWS` and at most :data:`STORED_MAX_DRAWS` (and
#: ``n_keep``). The chain is thinned to it: thinning a chain to its ESS loses little
#: of the ESS, and the stored draws are the summarised ones.
STORED_MIN_DRAWS = 1000
STORED_MAX_DRAWS = 2000

LogProb = Callable[[NDArray[np.float64]], Any]
Initial = ArrayLike | Callable[[np.random.Generator, int], NDArray[np.float64]]


def _initial_walkers(
    initial: Initial,
    init_scale: ArrayLike | None,
    n: int,
    ndim: int,
    gen: np.random.Generator,
) -> NDArray[np.float64]:
    if callable(initial):
        p0 = np.asarray(initial(gen, n), dtype=float)
        if p0.shape != (n, ndim):
            raise ValueError(f"initial(rng, {n}) must return shape ({n}, {ndim}), got {p0.shape}")
        return p0
    center = np.asarray(initial, dtype=float)
    if center.ndim == 2:
        if center.shape[1] != ndim or center.shape[0] < 1:
            raise ValueError("an initial array of points must have shape (k, ndim)")
        idx = gen.integers(0, center.shape[0], n)
        center = center[idx]
    scale = np.full(ndim, 1e-3) if init_scale is None else np.asarray(init_scale, dtype=float)
    return center + scale * gen.standard_normal((n, ndim))


def _evaluate(log_prob: LogProb, p: NDArray, vectorize: bool) -> NDArray[np.float64]:
    if vectorize:
        return np.asarray(log_prob(p), dtype=float).reshape(p.shape[0])
    return np.array([float(log_prob(x)) for x in p])


#: Degrees of freedom and scale inflation of the ``"independence"`` proposal.
_INDEPENDENCE_DOF = 5.0
_INDEPENDENCE_INFLATION = 1.3


class _StudentTProposal:
    """Independence proposal: multivariate Student-t around a Gaussian approximation.

    For emcee's ``MHMove``: returns the proposed points and the log proposal
    ratio ``log q(x) - log q(x')`` of an independence Metropolis-Hastings step.
    With several approximations (one per independent ensemble run side by side in
    one emcee sampler, walkers ensemble-major), walker ``k`` uses approximation
    ``k // (n_walkers / n_blocks)``.
    """

    def __init__(self, mean: ArrayLike, cov: ArrayLike) -> None:
        means = np.atleast_2d(np.asarray(mean, dtype=float))
        covs = np.asarray(cov, dtype=float)
        covs = covs[None] if covs.ndim == 2 else covs
        b, d = means.shape
        if covs.shape != (b, d, d) or not np.all(np.isfinite(covs)):
            raise ValueError(f"approximation covariance must be a finite ({d}, {d}) matrix")
        c = covs * _INDEPENDENCE_INFLATION**2
        try:
            self.chol = np.linalg.cholesky(c)
        except np.linalg.LinAlgError:
            raise ValueError("approximation covariance must be positive definite") from None
        self.mean = means
        self.prec = np.linalg.inv(c)

    def _blocks(self, x: NDArray) -> NDArray:
        b = self.mean.shape[0]
        return x.reshape(b, x.shape[0] // b, x.shape[1])

    def log_q(self, x: NDArray) -> NDArray:
        dx = self._blocks(x) - self.mean[:, None, :]
        q = np.einsum("bki,bij,bkj->bk", dx, self.prec, dx).ravel()
        return -0.5 * (_INDEPENDENCE_DOF + self.mean.shape[1]) * np.log1p(q / _INDEPENDENCE_DOF)

    def __call__(self, x0: NDArray, random) -> tuple[NDArray, NDArray]:
        n, d = x0.shape
        b = self.mean.shape[0]
        z = np.einsum("bkj,bij->bki", random.standard_normal((b, n // b, d)), self.chol)
        g = random.chisquare(_INDEPENDENCE_DOF, n) / _INDEPENDENCE_DOF
        x1 = self.mean.repeat(n // b, axis=0) + z.reshape(n, d) / np.sqrt(g)[:, None]
        return x1, self.log_q(x0) - self.log_q(x1)


def _block_stretch_move(n_blocks: int, a: float = 2.0):
    """Stretch move of emcee (Goodman & Weare, scale ``a``) within each of ``n_blocks``.

    The walkers (ensemble-major) form ``n_blocks`` independent ensembles run in one
    emcee sampler: each ensemble is split at random into two halves, and a walker
    moves along the line to a random walker of the other half of *its own* ensemble
    (``z ~ g(z) ∝ 1/sqrt(z)`` on ``[1/a, a]``, acceptance ``z^(d-1) p(x')/p(x)``),
    so the ensembles never exchange information and stay independent chains. With
    one block this is :class:`emcee.moves.StretchMove` exactly, vectorised.
    """
    import emcee

    class BlockStretchMove(emcee.moves.Move):
        def propose(self, model, state):
            n, d = state.coords.shape
            w = n // n_blocks
            h = w // 2
            rnd = model.random
            # a random balanced split of each ensemble (w is even)
            perm = np.argsort(rnd.rand(n_blocks, w), axis=1) + (np.arange(n_blocks) * w)[:, None]
            halves = (perm[:, :h], perm[:, h:])
            accepted = np.zeros(n, dtype=bool)
            for split in (0, 1):
                s_idx, c_idx = halves[split], halves[1 - split]
                s = state.coords[s_idx]  # (blocks, h, d)
                z = ((a - 1.0) * rnd.rand(n_blocks, h) + 1.0) ** 2 / a
                partner = state.coords[
                    np.take_along_axis(c_idx, rnd.randint(h, size=(n_blocks, h)), 1)
                ]
                q = (partner - (partner - s) * z[..., None]).reshape(-1, d)
                new_lp, _ = model.compute_log_prob_fn(q)
                idx = s_idx.ravel()
                lnpdiff = (d - 1.0) * np.log(z.ravel()) + new_lp - state.log_prob[idx]
                ok = lnpdiff > np.log(rnd.rand(idx.size))
                state.coords[idx[ok]] = q[ok]
                state.log_prob[idx[ok]] = new_lp[ok]
                accepted[idx[ok]] = True
            return state, accepted

    return BlockStretchMove()


def _moves(name: str, approximation=None, n_blocks: int = 1):
    """The emcee moves of ``name`` for ``n_blocks`` ensembles side by side in one sampler.

    ``approximation`` is ``(mean, cov)`` or ``(means, covs)`` with one per block.
    ``"de"`` (differential evolution mixes the walkers it is given) needs one block.
    """
    import emcee

    if name == "de":
        if n_blocks != 1:
            raise ValueError("differential-evolution moves run one ensemble per sampler")
        return [(emcee.moves.DEMove(), 0.8), (emcee.moves.DESnookerMove(), 0.2)]
    stretch = _block_stretch_move(n_blocks)
    if name == "independence":
        if approximation is None:
            raise ValueError("moves='independence' needs approximation=(mean, cov)")
        mean, cov = (np.asarray(x, dtype=float) for x in approximation)
        if mean.ndim == 1:
            mean = np.broadcast_to(mean, (n_blocks, mean.size))
            cov = np.broadcast_to(cov, (n_blocks, *cov.shape))
        proposal = _StudentTProposal(mean, cov)
        return [(emcee.moves.MHMove(proposal), 0.8), (stretch, 0.2)]
    return [(stretch, 1.0)]


def _sampler_class():
    """The emcee ``EnsembleSampler`` with a lean vectorised ``compute_log_prob``."""
    import emcee

    class Sampler(emcee.EnsembleSampler):
        # emcee converts a vectorised log_prob to scalars walker by walker (looking
        # for blobs, which bayesmuscle never returns): the same checks, as arrays
        def compute_log_prob(self, coords):
            if not self.vectorize or self.params_are_named:
                return super().compute_log_prob(coords)
            if np.any(np.isinf(coords)):
                raise ValueError("At least one parameter value was infinite")
            if np.any(np.isnan(coords)):
                raise ValueError("At least one parameter value was NaN")
            log_prob = np.asarray(self.log_prob_fn(coords), dtype=float).reshape(len(coords))
            if np.any(np.isnan(log_prob)):
                raise ValueError("Probability function returned NaN")
            return log_prob, None

        # emcee copies the Mersenne-Twister state (2.5 kB) into every step's State
        # for resuming; bayesmuscle resumes only through last_sample(), so the copy
        # is made there once
        @property
        def random_state(self):
            return None

        @random_state.setter
        def random_state(self, state):
            if state is not None:
                self._random.set_state(state)

        def last_sample(self):
            """The last state, with the generator's state to continue from."""
            state = self.get_last_sample()
            state.random_state = self._random.get_state()
            return state

    return Sampler


def sample(
    log_prob: LogProb,
    initial: Initial,
    *,
    names: Sequence[str],
    config: SamplerConfig | None = None,
    init_scale: ArrayLike | None = None,
    vectorize: bool = False,
    rng: RNGLike = None,
    label: str = "mcmc",
    warn: bool = True,
    approximation: tuple[ArrayLike, ArrayLike] | None = None,
    bounds: tuple[ArrayLike, ArrayLike] | None = None,
) -> MCMCResult:
    """Sample a posterior with emcee in independent ensembles and check convergence.

    Parameters
    ----------
    log_prob : callable
        Log posterior density up to a constant. ``log_prob(theta[ndim]) -> float``,
        or with ``vectorize=True`` ``log_prob(thetas[k, ndim]) -> array[k]``.
        Return ``-inf`` outside the support.
    initial : array_like or callable
        Where walkers start: a point ``(ndim,)`` (walkers are dispersed around it
        with ``init_scale``), an array of points ``(k, ndim)`` (each walker picks one
        and is dispersed), or a callable ``initial(rng, n) -> (n, ndim)`` drawing
        starts (for example from the prior or a Laplace approximation).
    names : sequence of str
        Parameter names (length ``ndim``).
    config : SamplerConfig, optional
        Run settings; defaults to ``SamplerConfig()``.
    init_scale : array_like, optional
        Dispersion of the starts around ``initial`` (default ``1e-3``).
    vectorize : bool, default False
        ``log_prob`` takes a batch of points (much faster for NumPy models).
    rng : numpy.random.Generator, int or None
        Source of all randomness (starts and emcee's internal state).
    label : str
        Shown on the progress bar and in warnings.
    warn : bool, default True
        Issue a :class:`ConvergenceWarning` if the run is not converged.
    approximation : (array_like, array_like), optional
        ``(mean, cov)`` of a Gaussian approximation of the posterior (for example
        Laplace's at the mode), required by ``config.moves == "independence"``.
    bounds : (array_like, array_like), optional
        ``(lower, upper)`` of the prior's box, ``-inf``/``inf`` where a parameter is
        unbounded: a posterior piling up on one of them (:func:`boundary_pileup`)
        is not converged.

    Returns
    -------
    MCMCResult
    """
    import emcee

    cfg = config or SamplerConfig()
    names = tuple(names)
    ndim = len(names)
    if ndim < 1:
        raise ValueError("need at least one parameter name")
    gen = as_generator(rng)
    n_walkers = max(cfg.n_walkers, 2 * ndim + 2)
    n_walkers += n_walkers % 2
    progress = sys.stderr.isatty() if cfg.progress is None else bool(cfg.progress)

    # the independent ensembles run side by side in one emcee sampler (block moves
    # that never mix them): one vectorised log_prob call and one emcee step serve
    # all of them; differential evolution needs one sampler per ensemble
    blocks = 1 if cfg.moves == "de" else cfg.n_ensembles
    _Sampler = _sampler_class()

    def new_sampler(approx):
        return _Sampler(
            n_walkers * blocks,
            ndim,
            log_prob,
            vectorize=vectorize,
            moves=_moves(cfg.moves, approx, blocks),
        )

    starts = []
    for _ in range(cfg.n_ensembles):
        p0 = _initial_walkers(initial, init_scale, n_walkers, ndim, gen)
        if p0.shape != (n_walkers, ndim):
            raise ValueError(f"initial must give points of dimension {ndim}")
        lp = _evaluate(log_prob, p0, vectorize)
        for _ in range(200):
            bad = ~np.isfinite(lp)
            if not bad.any():
                break
            p0[bad] = _initial_walkers(initial, init_scale, int(bad.sum()), ndim, gen)
            lp[bad] = _evaluate(log_prob, p0[bad], vectorize)
        else:
            raise ValueError(
                f"{label}: could not find starting points with finite log-probability; "
                "check the initial point and the priors"
            )
        starts.append((p0, lp))
    samplers = []
    for k in range(0, cfg.n_ensembles, blocks):
        state = emcee.State(
            np.concatenate([p for p, _ in starts[k : k + blocks]]),
            log_prob=np.concatenate([lp for _, lp in starts[k : k + blocks]]),
            random_state=np.random.RandomState(gen.integers(2**32)).get_state(),
        )
        samplers.append((new_sampler(approximation), state))

    def desc(g: int, what: str) -> str:
        if blocks > 1:
            return f"{label} {what} ({cfg.n_ensembles} ensembles)"
        return f"{label} {what} {g + 1}/{cfg.n_ensembles}"

    # warm-up, then production samplers continuing from the last warm-up state (and
    # random state), with the independence proposal re-fitted to the warm-up if asked
    if cfg.n_warmup > 0:
        for g, (sampler, state) in enumerate(samplers):
            _run(sampler, state, cfg.n_warmup, progress, desc(g, "warm-up"))
        production = []
        for sampler, _ in samplers:
            approx = approximation
            if cfg.adapt and cfg.moves == "independence":
                warm = sampler.get_chain()
                fits = [
                    _moment_match(warm[:, b * n_walkers : (b + 1) * n_walkers], approximation)
                    for b in range(blocks)
                ]
                approx = (np.stack([f[0] for f in fits]), np.stack([f[1] for f in fits]))
            production.append((new_sampler(approx), sampler.last_sample()))
        samplers = production

    def per_ensemble(x: NDArray) -> NDArray:
        # (S, blocks * W, ...) of one sampler -> (blocks, S, W, ...)
        x = x.reshape(x.shape[0], blocks, n_walkers, *x.shape[2:])
        return np.moveaxis(x, 1, 0)

    n_kept = 0
    target = cfg.n_steps
    while True:
        for g, (sampler, state) in enumerate(samplers):
            # the first pass starts from the state, extensions continue the chain
            _run(
                sampler,
                state if n_kept == 0 else None,
                target - n_kept,
                progress,
                desc(g, "ensemble"),
            )
        n_kept = target
        chains = np.concatenate([per_ensemble(s.get_chain()) for s, _ in samplers])  # G,S,W,d
        diag, iat = compute_diagnostics(chains, cfg)
        if diag.converged or target >= cfg.max_steps:
            break
        target = min(2 * target, cfg.max_steps)
    if bounds is not None:  # after the extensions: a longer chain does not leave a bound
        pileup = boundary_pileup(chains, bounds, names)
        if pileup:
            diag = diag._replace(converged=False, reasons=(*diag.reasons, *pileup))

    lps = np.concatenate([per_ensemble(s.get_log_prob()) for s, _ in samplers])  # G,S,W
    thin = _thinning(chains.shape[1], cfg.n_ensembles * n_walkers, diag.ess_bulk_min, cfg)
    # (G, S, W, d) -> (G*W, S, d), ensemble-major chains
    samples = np.transpose(chains[:, ::thin], (0, 2, 1, 3)).reshape(
        cfg.n_ensembles * n_walkers, -1, ndim
    )
    log_p = np.transpose(lps[:, ::thin], (0, 2, 1)).reshape(cfg.n_ensembles * n_walkers, -1)
    acceptance = np.concatenate([s.acceptance_fraction for s, _ in samplers])
    if warn and not diag.converged:
        warnings.warn(
            f"{label}: MCMC did not converge ({'; '.join(diag.reasons)}); "
            "treat the intervals with caution or run longer",
            ConvergenceWarning,
            stacklevel=2,
        )
    return MCMCResult(
        samples, log_p, names, cfg.n_ensembles, n_walkers, thin, acceptance, iat, diag
    )


def _thinning(n_steps: int, n_chains: int, ess: float, cfg: SamplerConfig) -> int:
    """Stride over steps keeping about the run's ESS of draws (module docstring).

    The kept draws number at most the target ``clip(ess, STORED_MIN_DRAWS,
    min(n_keep, STORED_MAX_DRAWS))`` and at least ``min_draws_per_chain`` per ensemble
    where the chain is that long, so that what is stored is what was summarised.
    """
    cap = min(cfg.n_keep, STORED_MAX_DRAWS)
    target = min(max(ess, STORED_MIN_DRAWS), cap) if math.isfinite(ess) else cap
    steps = max(1, int(target) // n_chains)
    walkers = n_chains // cfg.n_ensembles
    steps = max(steps, math.ceil(cfg.min_draws_per_chain / walkers))
    return max(1, math.ceil(n_steps / steps))


def _run(sampler, state, n: int, progress: bool, desc: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        sampler.run_mcmc(
            state,
            n,
            progress=progress,
            progress_kwargs={"desc": desc},
            skip_initial_state_check=True,
        )


def _moment_match(warm: NDArray, fallback: tuple[ArrayLike, ArrayLike] | None):
    """Mean and covariance of the second half of a warm-up chain (steps, walkers, d).

    ``fallback`` where there are fewer than ``4 d`` points or the covariance is not
    finite and positive definite.
    """
    x = warm[warm.shape[0] // 2 :].reshape(-1, warm.shape[-1])
    if x.shape[0] < 4 * x.shape[1]:
        return fallback
    cov = np.atleast_2d(np.cov(x, rowvar=False))
    if not np.all(np.isfinite(cov)):
        return fallback
    try:
        np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        return fallback
    return x.mean(axis=0), cov


#: A posterior piles up on a bound when more than :data:`PILEUP_FRACTION` of its
#: draws lie within :data:`PILEUP_BAND_SD` posterior sd of it. For a Gaussian
#: posterior truncated by the bound that happens when its mode is within about
#: 1.3 sd of the bound (the fraction is about ``0.1 phi(d)``); a half-normal piled
#: on the bound gives about 0.05, a posterior squeezed onto it nearly 1.
PILEUP_BAND_SD = 0.1
PILEUP_FRACTION = 0.02


def boundary_pileup(
    draws: ArrayLike,
    bounds: tuple[ArrayLike, ArrayLike],
    names: Sequence[str] | None = None,
) -> list[str]:
    r"""Reasons a posterior piles up on its prior box's bounds (empty if it does not).

    For each parameter :math:`j` with a finite bound :math:`b_j`, the share of
    draws with :math:`|\theta_j - b_j| < 0.1\,\mathrm{sd}(\theta_j)`
    (:data:`PILEUP_BAND_SD`) must not exceed :data:`PILEUP_FRACTION` (2 %).

    Parameters
    ----------
    draws : array_like
        Shape ``(..., n_dim)``: draws of the sampled parameters.
    bounds : (array_like, array_like)
        Lower and upper bounds, shape ``(n_dim,)`` each (``-inf``/``inf`` where
        unbounded).
    names : sequence of str, optional
        Parameter names for the messages.

    Returns
    -------
    list of str
    """
    x = np.asarray(draws, dtype=float)
    x = x.reshape(-1, x.shape[-1])
    d = x.shape[1]
    lo = np.broadcast_to(np.asarray(bounds[0], dtype=float), (d,))
    hi = np.broadcast_to(np.asarray(bounds[1], dtype=float), (d,))
    labels = list(names) if names is not None else [f"parameter {j}" for j in range(d)]
    sd = np.std(x, axis=0)
    reasons = []
    for j in range(d):
        band = PILEUP_BAND_SD * sd[j]
        for bound, side in ((lo[j], "lower"), (hi[j], "upper")):
            if not math.isfinite(bound):
                continue
            share = float(np.mean(np.abs(x[:, j] - bound) <= band))
            if share > PILEUP_FRACTION:
                reasons.append(
                    f"the posterior of {labels[j]} piles up on its prior's {side} bound "
                    f"{bound:.4g} ({share:.0%} of draws within {PILEUP_BAND_SD:g} sd of it)"
                )
    return reasons


def compute_diagnostics(
    chains: NDArray[np.float64],
    config: SamplerConfig | None = None,
    *,
    bounds: tuple[ArrayLike, ArrayLike] | None = None,
    names: Sequence[str] | None = None,
) -> tuple[Diagnostics, NDArray[np.float64]]:
    """Convergence diagnostics of ensemble chains.

    Parameters
    ----------
    chains : numpy.ndarray
        Shape ``(n_ensembles, n_steps, n_walkers, n_dim)`` (emcee's
        ``get_chain()`` of each independent ensemble, stacked).
    config : SamplerConfig, optional
        Thresholds (defaults of :class:`SamplerConfig`).
    bounds : (array_like, array_like), optional
        The prior's box: a pile-up on it is a reason (:func:`boundary_pileup`).
    names : sequence of str, optional
        Parameter names for the messages.

    Returns
    -------
    Diagnostics, numpy.ndarray
        The diagnostics and the integrated autocorrelation time per parameter
        [steps] (max over ensembles).
    """
    from .mcmc_diagnostics import ess_bulk as _ess_bulk
    from .mcmc_diagnostics import ess_tail as _ess_tail
    from .mcmc_diagnostics import integrated_time, rhat_rank

    cfg = config or SamplerConfig()
    G, S, W, d = chains.shape
    iat = np.zeros(d)
    for g in range(G):
        tau = integrated_time(chains[g])
        iat = np.maximum(iat, np.nan_to_num(tau, nan=np.inf))
    walker_chains = np.transpose(chains, (0, 2, 1, 3)).reshape(G * W, S, d)
    ensemble_chains = chains.reshape(G, S * W, d)
    # a parameter that never moved has no ESS and an infinite R-hat
    stuck = np.ptp(walker_chains.reshape(-1, d), axis=0) == 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ess_b = np.where(stuck, 0.0, _ess_bulk(walker_chains))
        ess_t = np.where(stuck, 0.0, _ess_tail(walker_chains))
        rhat = np.where(stuck, math.inf, rhat_rank(ensemble_chains)) if G > 1 else None
    ess_bulk, ess_tail = float(np.min(ess_b)), float(np.min(ess_t))
    rhat_max = float(np.max(rhat)) if rhat is not None else math.nan
    iat_max = float(np.max(iat))
    reasons = []
    if G > 1 and not rhat_max <= cfg.rhat_max:
        reasons.append(f"R-hat {rhat_max:.3f} > {cfg.rhat_max}")
    if not ess_bulk >= cfg.min_ess:
        reasons.append(f"bulk ESS {ess_bulk:.0f} < {cfg.min_ess:.0f}")
    if not ess_tail >= cfg.min_ess:
        reasons.append(f"tail ESS {ess_tail:.0f} < {cfg.min_ess:.0f}")
    if not cfg.iat_factor * iat_max <= S:
        reasons.append(f"{S} steps < {cfg.iat_factor:.0f} x autocorrelation time {iat_max:.1f}")
    if bounds is not None:
        reasons += boundary_pileup(chains, bounds, names)
    diag = Diagnostics(ess_bulk, ess_tail, rhat_max, iat_max, int(S), not reasons, tuple(reasons))
    return diag, iat


# ---------------------------------------------------------------------------
# ArviZ
# ---------------------------------------------------------------------------


#: Units of the variables bayesmuscle's models store, by exact name ("1": dimensionless).
UNITS: dict[str, str] = {
    "Pi_d": "1",
    "Pi_T": "1",
    "Pi_T_decrement": "1",
    "Pi_T_frequency": "1",
    "r_alpha": "1",
    "beta": "1",
    "beta_0": "1",
    "n": "1",
    "n_0": "1",
    "f": "Hz",
    "f_0": "Hz",
    "omega": "rad/s",
    "omega_0": "rad/s",
    "lp": "log density (nats)",
    "acceptance_rate": "1",
}

#: Units implied by a name's ending (checked longest first).
_UNIT_SUFFIXES: tuple[tuple[str, str], ...] = (
    ("_n_per_m", "N/m"),
    ("_per_s", "1/s"),
    ("_rad_s", "rad/s"),
    ("_m_s2", "m/s^2"),
    ("_ms", "ms"),
    ("_hz", "Hz"),
    ("_s", "s"),
)


def units_of(name: str, units: Mapping[str, str] | None = None) -> str | None:
    """Units of a stored variable: ``units[name]``, :data:`UNITS`, or the name's ending.

    Log-scale variables (``log_``/``ln_``/``log1p_`` prefixes) and the tap scatter
    (``sigma_*``, sd of a log) are marked as logs; unknown names give ``None``.
    """
    if units and name in units:
        return units[name]
    if name in UNITS:
        return UNITS[name]
    base = name
    for suffix in ("_obs", "_rep"):
        if base.endswith(suffix):
            base = base[: -len(suffix)]
    if base in UNITS:
        return UNITS[base]
    for prefix in ("log1p_", "log_", "ln_"):
        if base.startswith(prefix):
            inner = units_of(base[len(prefix) :])
            return f"{prefix.rstrip('_')} of {inner}" if inner else prefix.rstrip("_")
    if base.startswith("sigma_"):
        return "1 (sd of a natural log)"
    for suffix, unit in _UNIT_SUFFIXES:
        if base.endswith(suffix):
            return unit
    return None


def fold_walkers(x: ArrayLike, n_ensembles: int, n_walkers: int) -> NDArray:
    """Walker chains ``(n_ensembles * n_walkers, n_steps, ...)`` as ensemble chains.

    Returns shape ``(n_ensembles, n_walkers * n_steps, ...)``: draw ``w * n_steps + s``
    of chain ``g`` is step ``s`` of walker ``w`` of ensemble ``g`` (walker-major, so that
    ArviZ's autocorrelation-based ESS of a chain sees each walker's own sequence).
    """
    x = np.asarray(x)
    if x.ndim < 2 or x.shape[0] != n_ensembles * n_walkers:
        raise ValueError(
            f"expected {n_ensembles * n_walkers} walker chains first, got shape {x.shape}"
        )
    return x.reshape(n_ensembles, n_walkers * x.shape[1], *x.shape[2:])


def _dataset(
    arrays: Mapping[str, ArrayLike],
    dims: Mapping[str, Sequence[str]],
    coords: Mapping[str, ArrayLike],
    *,
    sampled: bool,
    units: Mapping[str, str] | None,
    attrs: Mapping[str, Any],
):
    """An ``xarray.Dataset`` of one group, built directly (``az.from_dict`` is slow).

    ArviZ's conventions: dimensions ``chain``, ``draw``, and ``<name>_dim_<i>`` for the
    unnamed ones.
    """
    import xarray as xr

    data_vars: dict[str, Any] = {}
    used: dict[str, int] = {}
    for name, value in arrays.items():
        a = np.asarray(value)
        lead = ["chain", "draw"] if sampled else []
        own = list(dims.get(name, ()))
        n_own = a.ndim - len(lead)
        own += [f"{name}_dim_{i}" for i in range(len(own), n_own)]
        names = [*lead, *own[:n_own]]
        for dim, size in zip(names, a.shape, strict=True):
            used[dim] = size
        unit = units_of(name, units)
        data_vars[name] = xr.Variable(names, a, attrs={"units": unit} if unit else None)
    coord_values = {
        dim: np.asarray(coords[dim]) if dim in coords else np.arange(size)
        for dim, size in used.items()
    }
    return xr.Dataset(data_vars, coords=coord_values, attrs=dict(attrs))


def to_inference_data(
    result: MCMCResult,
    *,
    transform: Callable[[NDArray[np.float64]], Mapping[str, NDArray]] | None = None,
    log_likelihood: Mapping[str, NDArray] | None = None,
    posterior_predictive: Mapping[str, NDArray] | None = None,
    observed_data: Mapping[str, ArrayLike] | None = None,
    constant_data: Mapping[str, ArrayLike] | None = None,
    coords: Mapping[str, ArrayLike] | None = None,
    dims: Mapping[str, Sequence[str]] | None = None,
    attrs: Mapping[str, Any] | None = None,
    units: Mapping[str, str] | None = None,
):
    """Build an ArviZ ``InferenceData`` from an :class:`MCMCResult`.

    Chains
        Each independent ensemble is one ArviZ chain, its walkers' draws folded into
        the chain's draws (:func:`fold_walkers`): ``az.summary`` gives R-hat across
        ensembles, ``az.plot_trace`` draws one line per ensemble. Arrays given with
        one leading row per walker chain (``result.samples.shape[:2]``) are folded
        the same way. Draws are float32 (observed and constant data unchanged).

    Parameters
    ----------
    result : MCMCResult
    transform : callable, optional
        ``transform(samples) -> {name: array}`` mapping the sampled parameters
        ``(n_chains, n_draws, n_dim)`` to the posterior variables to store (for
        example physical quantities and derived ones). Arrays must have leading
        shape ``(n_chains, n_draws)``. Default: the sampled parameters by name.
    log_likelihood : mapping, optional
        Pointwise log-likelihood arrays ``(n_chains, n_draws, n_obs...)`` for
        ``az.loo``.
    posterior_predictive, observed_data, constant_data : mapping, optional
        Further groups. ArviZ pairs an observed variable with the predictive one of
        the same name (``az.plot_ppc``).
    coords, dims : mapping, optional
        As in :func:`arviz.from_dict`.
    attrs : mapping, optional
        Extra attributes (str, int, float) stored on the posterior group.
    units : mapping, optional
        Units of variables (``attrs["units"]``), over :func:`units_of`'s defaults.

    Returns
    -------
    arviz.InferenceData
        ``sample_stats`` holds ``lp`` and ``acceptance_rate`` (of each draw's walker);
        the posterior's attributes hold the run layout and the diagnostics
        (``diagnostics`` as JSON, also ``converged`` as 0/1).
    """
    az = arviz()
    G, W = int(result.n_ensembles), int(result.n_walkers)

    def fold(group: Mapping[str, ArrayLike] | None) -> dict[str, NDArray]:
        # float32 draws: 7 significant digits, far below any Monte Carlo error, and
        # what is stored is what is summarised
        out = {}
        for k, v in (group or {}).items():
            x = fold_walkers(v, G, W)
            out[k] = x.astype(np.float32) if x.dtype == np.float64 else x
        return out

    if transform is None:
        posterior = {name: result.draws(name) for name in result.names}
    else:
        posterior = dict(transform(result.samples))
    n_steps = result.log_prob.shape[1]
    sample_stats = {
        "lp": result.log_prob,
        "acceptance_rate": np.broadcast_to(result.acceptance[:, None], (G * W, n_steps)),
    }
    diag = result.diagnostics
    all_attrs: dict[str, Any] = {
        "inference_library": "emcee",
        "bayesmuscle_version": _version(),
        "n_ensembles": int(result.n_ensembles),
        "n_walkers_per_ensemble": int(result.n_walkers),
        "thin": int(result.thin),
        "draw_layout": _FOLDED,
        "sampled_parameters": ",".join(result.names),
        "diagnostics": json.dumps(diag.to_dict()),
        "converged": int(diag.converged),
    }
    all_attrs.update(attrs or {})
    dims_ = dims or {}
    coords_ = coords or {}
    stamp = {"created_at": _now_iso(), "arviz_version": az.__version__}
    groups: dict[str, Any] = {
        "posterior": _dataset(
            fold(posterior), dims_, coords_, sampled=True, units=units, attrs=stamp | all_attrs
        ),
        "sample_stats": _dataset(
            fold(sample_stats), dims_, coords_, sampled=True, units=units, attrs=stamp
        ),
    }
    for name, group in (
        ("log_likelihood", log_likelihood),
        ("posterior_predictive", posterior_predictive),
    ):
        if group:
            groups[name] = _dataset(
                fold(group), dims_, coords_, sampled=True, units=units, attrs=stamp
            )
    for name, group in (("observed_data", observed_data), ("constant_data", constant_data)):
        if group:
            groups[name] = _dataset(group, dims_, coords_, sampled=False, units=units, attrs=stamp)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return az.InferenceData(**groups)


#: ``draw_layout`` of InferenceData written by :func:`to_inference_data`: one chain per
#: ensemble. Files without it (earlier versions) have one chain per walker and are
#: folded by :func:`load_netcdf`.
_FOLDED = "ensemble chains, draw = walker * n_steps + step"


def _now_iso() -> str:
    from datetime import UTC, datetime

    return datetime.now(UTC).isoformat()


def diagnostics_of(idata) -> Diagnostics:
    """The :class:`Diagnostics` stored in an InferenceData by :func:`to_inference_data`."""
    raw = idata.posterior.attrs.get("diagnostics")
    if raw is None:
        raise ValueError("this InferenceData carries no bayesmuscle diagnostics")
    return Diagnostics.from_dict(json.loads(raw))


def _version() -> str:
    from .._version import __version__

    return __version__


#: Groups whose draws are stored as float32 (7 significant digits, far below the
#: Monte Carlo error of any summary).
_FLOAT32_GROUPS = ("posterior", "log_likelihood", "posterior_predictive", "sample_stats")
_ZLIB = {"zlib": True, "complevel": 4, "shuffle": True}
#: Smaller arrays are stored as they are (a compressed array needs a chunk index).
_COMPRESS_MIN_BYTES = 1024


def compact_inference_data(idata, *, predictive: bool = False, max_draws: int = STORED_MAX_DRAWS):
    """A small copy of an InferenceData for storage (the caller's object is untouched).

    * At most ``max_draws`` draws (a stride in every chain; :func:`sample` already
      keeps about the run's ESS, at most :data:`STORED_MAX_DRAWS`).
    * Draws as float32 (as :func:`to_inference_data` makes them); observed and
      constant data as they are.
    * No ``posterior_predictive`` group unless ``predictive``; ``sample_stats`` keeps
      ``lp`` only (``acceptance_rate`` repeats one number per walker).

    The posterior's attributes record ``stored_thin`` (the stride, 1 for results of
    :func:`sample`).
    """
    groups = {}
    post = idata.posterior
    n_total = int(post.sizes.get("chain", 1)) * int(post.sizes.get("draw", 1))
    stride = max(1, math.ceil(n_total / max(max_draws, 1)))
    for name in idata.groups():
        if name == "posterior_predictive" and not predictive:
            continue
        ds = getattr(idata, name)
        if name == "sample_stats" and "acceptance_rate" in ds:
            ds = ds.drop_vars("acceptance_rate")
        if "draw" in ds.dims and stride > 1:
            ds = ds.isel(draw=slice(None, None, stride))
        if name in _FLOAT32_GROUPS:
            ds = ds.map(_as_float32)
        groups[name] = ds
    groups["posterior"] = groups["posterior"].assign_attrs(stored_thin=int(stride))
    return type(idata)(**groups)


def _as_float32(v):
    return v.astype(np.float32) if v.dtype == np.float64 else v


def save_netcdf(
    idata,
    path: str | os.PathLike[str],
    *,
    compact: bool = True,
    predictive: bool = False,
) -> Path:
    """Save an InferenceData as netCDF (h5netcdf), atomically (temporary file + rename).

    Parameters
    ----------
    idata : arviz.InferenceData
    path : str or path-like
    compact : bool, default True
        Store :func:`compact_inference_data` of it (float32 draws thinned to the ESS,
        no predictive draws unless ``predictive``); ``False``: every group and draw
        as it is. Either way arrays are compressed (zlib, byte shuffle) and the file
        is in HDF5's latest format (:func:`_write_groups`).
    predictive : bool, default False
        Keep the ``posterior_predictive`` group in a compact file.

    Returns
    -------
    pathlib.Path
    """
    p = Path(path)
    if compact:
        idata = compact_inference_data(idata, predictive=predictive)
    # the free disk space is checked first: HDF5 crashes the process on a full disk
    with atomic_path(p, expected_bytes=_nbytes(idata)) as tmp:
        _write_groups(idata, tmp)
    return p


def _write_groups(idata, path: Path) -> None:
    """Every group of ``idata`` into one netCDF-4 file, in one HDF5 session.

    As ``InferenceData.to_netcdf`` (one netCDF group per ArviZ group, read back by
    ``az.from_netcdf``), with zlib and byte shuffle on every array of at least 1 kB,
    and HDF5's latest file format (readable by HDF5 >= 1.10): its compact object
    headers and chunk indices halve the overhead of a file of a few dozen small
    arrays, which is most of a stored analysis.
    """
    import h5netcdf
    from xarray.backends import H5NetCDFStore

    with h5netcdf.File(path, "w", libver="latest") as f:
        for group in idata.groups():
            ds = getattr(idata, group)
            encoding = {
                k: dict(_ZLIB)
                for k, v in ds.variables.items()
                if v.ndim > 0 and v.dtype.kind in "fiub" and v.nbytes >= _COMPRESS_MIN_BYTES
            }
            ds.dump_to_store(H5NetCDFStore(f, group=group, mode="a"), encoding=encoding)


def _nbytes(idata) -> int:
    """Uncompressed size of an InferenceData's arrays [bytes] (a netCDF's upper bound)."""
    total = 0
    for group in idata.groups():
        ds = getattr(idata, group)
        total += sum(int(v.nbytes) for v in ds.variables.values())
    return total


def _fold_old_layout(idata):
    """An InferenceData of an earlier version (one chain per walker) with ensemble chains."""
    attrs = idata.posterior.attrs
    if "draw_layout" in attrs:
        return idata
    g = int(attrs.get("n_ensembles", 0))
    w = int(attrs.get("n_walkers_per_ensemble", 1))
    if w <= 1 or g < 1 or idata.posterior.sizes.get("chain") != g * w:
        return idata
    import xarray as xr

    def fold(ds):
        if "chain" not in ds.dims:
            return ds
        out = {}
        for k, v in ds.data_vars.items():
            x = np.asarray(v.values)
            out[k] = xr.Variable(v.dims, fold_walkers(x, g, w), attrs=v.attrs)
        coords = {c: ds.coords[c] for c in ds.coords if c not in ("chain", "draw")}
        n_draw = w * ds.sizes["draw"]
        coords |= {"chain": np.arange(g), "draw": np.arange(n_draw)}
        return xr.Dataset(out, coords=coords, attrs=ds.attrs)

    groups = {name: fold(getattr(idata, name)) for name in idata.groups()}
    groups["posterior"] = groups["posterior"].assign_attrs(draw_layout=_FOLDED)
    return type(idata)(**groups)


def load_netcdf(path: str | os.PathLike[str]):
    """Load an InferenceData saved by :func:`save_netcdf`.

    Files of earlier versions, with one chain per emcee walker, are returned with one
    chain per ensemble (:func:`fold_walkers`), as new ones are.

    Raises
    ------
    InputError
        If the file is missing or not a netCDF InferenceData.
    """
    az = arviz()
    p = Path(path)
    if not p.is_file():
        raise InputError(str(p), "no such file", "give the path of a saved .nc result")
    try:
        idata = az.from_netcdf(p)
    except Exception as exc:  # h5py/xarray raise many types for a bad file
        raise InputError(
            str(p),
            f"is not a readable netCDF result ({type(exc).__name__})",
            "give a file written by bayesmuscle (--save RESULT.nc)",
        ) from exc
    if "posterior" not in idata.groups():
        raise InputError(str(p), "has no posterior group", "give a bayesmuscle result file")
    # load into memory and close the file so it can be replaced or deleted
    idata = idata.map(lambda ds: ds.load(), inplace=False)
    for group in idata.groups():
        getattr(idata, group).close()
    return _fold_old_layout(idata)


# ---------------------------------------------------------------------------
# summaries
# ---------------------------------------------------------------------------


class Summary(NamedTuple):
    """Posterior summary of one scalar quantity.

    Attributes
    ----------
    mean, sd : float
        Posterior mean and standard deviation.
    hdi_low, hdi_high : float
        Bounds of the highest-density interval (95 % unless stated).
    """

    mean: float
    sd: float
    hdi_low: float
    hdi_high: float

    def to_dict(self) -> dict[str, Any]:
        """``{"mean": .., "sd": .., "hdi95": [low, high]}``, the JSON SUMMARY."""
        return {
            "mean": float(self.mean),
            "sd": float(self.sd),
            "hdi95": [float(self.hdi_low), float(self.hdi_high)],
        }


def summarize(draws: ArrayLike, hdi_prob: float = 0.95) -> Summary:
    """Mean, sd and highest-density interval of posterior draws of a scalar.

    Parameters
    ----------
    draws : array_like
        Draws of one scalar quantity, any shape (flattened), or an
        ``xarray.DataArray``.
    hdi_prob : float, default 0.95
        Probability mass of the HDI (ArviZ ``az.hdi`` on the pooled draws).

    Returns
    -------
    Summary
    """
    x = np.asarray(draws, dtype=float).ravel()
    x = x[np.isfinite(x)]
    if x.size < 2:
        raise ValueError("need at least two finite draws to summarise")
    az = arviz()
    lo, hi = az.hdi(x, hdi_prob=hdi_prob)
    return Summary(float(x.mean()), float(x.std(ddof=1)), float(lo), float(hi))


# ---------------------------------------------------------------------------
# Laplace approximation (starts and independence proposals)
# ---------------------------------------------------------------------------


class LaplaceApproximation(NamedTuple):
    """Gaussian approximation of a posterior at its mode.

    Attributes
    ----------
    mode : numpy.ndarray
        The maximiser of the log posterior, shape ``(ndim,)``.
    cov : numpy.ndarray
        Inverse of the negative Hessian of the log posterior at the mode (its
        eigenvalues clipped to ``[min_var, max_var]`` so that it is positive
        definite), shape ``(ndim, ndim)``.
    log_prob : float
        Log posterior density at the mode.
    """

    mode: NDArray[np.float64]
    cov: NDArray[np.float64]
    log_prob: float


def _fd_derivatives(log_prob: LogProb, x: NDArray, h: NDArray) -> tuple[float, NDArray, NDArray]:
    """Log density, central-difference gradient and Hessian at ``x`` in one batched call."""
    d = x.size
    E = np.diag(h)
    pairs = [(i, j) for i in range(d) for j in range(i + 1, d)]
    pts = [x, *(x + E[i] for i in range(d)), *(x - E[i] for i in range(d))]
    for i, j in pairs:
        pts += [x + E[i] + E[j], x + E[i] - E[j], x - E[i] + E[j], x - E[i] - E[j]]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        f = np.asarray(log_prob(np.array(pts)), dtype=float).ravel()
    f0, fp, fm = f[0], f[1 : d + 1], f[d + 1 : 2 * d + 1]
    # a point outside the support (-inf) makes a difference NaN: laplace() checks it
    with np.errstate(invalid="ignore", over="ignore"):
        g = (fp - fm) / (2 * h)
        H = np.diag((fp - 2 * f0 + fm) / h**2)
        k = 2 * d + 1
        for i, j in pairs:
            H[i, j] = H[j, i] = (f[k] - f[k + 1] - f[k + 2] + f[k + 3]) / (4 * h[i] * h[j])
            k += 4
    return float(f0), g, H


def laplace(
    log_prob: LogProb,
    x0: ArrayLike,
    *,
    bounds: tuple[ArrayLike, ArrayLike] | None = None,
    rel_step: float = 1e-4,
    min_var: float = 1e-8,
    max_var: float | None = None,
    maxiter: int = 40,
) -> LaplaceApproximation:
    r"""Laplace approximation: the mode and the inverse negative Hessian there.

    The mode: damped Newton steps from ``x0`` on finite-difference derivatives (step
    :math:`h_i = \text{rel\_step} \cdot \max(1, |x_i|)`; gradient and Hessian from one
    vectorised call of :math:`1 + 2d + 4 d(d-1)/2` points), each step taken through
    the negative Hessian with the absolute values of its eigenvalues (a safeguard
    where it is not yet concave), halved until the log density increases and kept
    inside ``bounds``; L-BFGS-B from there if Newton has not settled after
    ``maxiter`` steps. The approximation is :math:`N(\hat x, (-H)^{-1})`, for the
    starts and the ``"independence"`` moves of :func:`sample`.

    Parameters
    ----------
    log_prob : callable
        Vectorised log posterior, ``log_prob(thetas[k, ndim]) -> array[k]`` (as for
        ``sample(..., vectorize=True)``); ``-inf`` outside the support.
    x0 : array_like
        Start of the search, shape ``(ndim,)``, with finite ``log_prob``.
    bounds : (array_like, array_like), optional
        Lower and upper bounds of the support (``-inf``/``inf`` where open); the
        search stays strictly inside.
    rel_step : float, default 1e-4
        Relative finite-difference step.
    min_var, max_var : float, optional
        Bounds on the eigenvalues of the covariance (``max_var`` keeps the proposal
        reasonable along directions the posterior hardly constrains). Directions
        of non-negative curvature get the variance ``max_var`` (1 if not given).
    maxiter : int, default 40
        Newton step limit.

    Returns
    -------
    LaplaceApproximation
        If the Hessian is not finite, the covariance falls back to ``1e-2`` times
        the identity.
    """
    from scipy.optimize import minimize

    x = np.asarray(x0, dtype=float).ravel().copy()
    d = x.size
    lo = np.full(d, -np.inf) if bounds is None else np.asarray(bounds[0], dtype=float)
    hi = np.full(d, np.inf) if bounds is None else np.asarray(bounds[1], dtype=float)
    span = np.where(np.isfinite(hi - lo), hi - lo, 1.0)
    lo_in = np.where(np.isfinite(lo), lo + 1e-6 * span, -np.inf)
    hi_in = np.where(np.isfinite(hi), hi - 1e-6 * span, np.inf)
    x = np.clip(x, lo_in, hi_in)

    def value(z: NDArray) -> float:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return float(np.asarray(log_prob(z[None]), dtype=float).ravel()[0])

    def steps(z: NDArray) -> NDArray:
        return rel_step * np.maximum(1.0, np.abs(z))

    f, g, H = _fd_derivatives(log_prob, x, steps(x))
    settled = False
    for _ in range(maxiter):
        if not (math.isfinite(f) and np.all(np.isfinite(g)) and np.all(np.isfinite(H))):
            break
        w, V = np.linalg.eigh(-0.5 * (H + H.T))
        step = V @ ((V.T @ g) / np.maximum(np.abs(w), 1e-3))
        t, x_new, f_new = 1.0, x, f
        for _ in range(30):
            x_new = np.clip(x + t * step, lo_in, hi_in)
            f_new = value(x_new)
            if math.isfinite(f_new) and f_new >= f - 1e-12:
                break
            t *= 0.5
        else:
            break
        dx = float(np.max(np.abs(x_new - x) / np.maximum(1.0, np.abs(x))))
        x, gain = x_new, f_new - f
        f, g, H = _fd_derivatives(log_prob, x, steps(x))
        if dx < 1e-8 or (gain < 1e-9 and dx < 1e-4):
            settled = True
            break
    if not settled:

        def neg(z: NDArray) -> tuple[float, NDArray]:
            h = steps(z)
            pts = np.vstack([z, z + np.diag(h), z - np.diag(h)])
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                v = np.asarray(log_prob(pts), dtype=float).ravel()
            if not np.isfinite(v[0]):
                return 1e300, np.zeros(d)
            gr = (v[1 : d + 1] - v[d + 1 :]) / (2 * h)
            return -float(v[0]), -np.where(np.isfinite(gr), gr, 0.0)

        box = [
            (float(a) if np.isfinite(a) else None, float(b) if np.isfinite(b) else None)
            for a, b in zip(lo_in, hi_in, strict=True)
        ]
        res = minimize(
            neg,
            x,
            jac=True,
            method="L-BFGS-B",
            bounds=box,
            options={"maxiter": 500, "ftol": 1e-12, "gtol": 1e-6},
        )
        f_res = value(res.x)
        if math.isfinite(f_res) and f_res >= f:  # else f, g, H are still those at x
            x = res.x
            f, g, H = _fd_derivatives(log_prob, x, steps(x))
    cov = np.eye(d) * 1e-2
    if np.all(np.isfinite(H)):
        w, V = np.linalg.eigh(-0.5 * (H + H.T))
        var = np.clip(1.0 / np.clip(w, 1e-300, None), min_var, max_var)
        var = np.where(w > 0, var, 1.0 if max_var is None else max_var)
        cov = (V * var) @ V.T
        cov = 0.5 * (cov + cov.T)
    return LaplaceApproximation(x, cov, float(f))
