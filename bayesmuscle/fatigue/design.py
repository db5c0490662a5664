r"""Protocol design: probe times that minimise the expected posterior sd of tau_F_s and tau_R_s.

Why a module of its own: researchers plan a protocol before they measure. Given a
planned hold and rest (:class:`~bayesmuscle.fatigue.protocols.Protocol`) and a probe
budget, :func:`design_probes` chooses the probe times; :func:`expected_posterior`
scores any schedule.

Criterion (Laplace approximation at the prior's typical values)
    In the prior's normal coordinates :math:`\phi` (:mod:`~bayesmuscle.fatigue.wls`)
    the prior is exactly Gaussian with precision
    :math:`\Lambda_0 = \operatorname{diag}(1/s_k^2)`; a probe at ``t`` of sd
    :math:`\sigma(t) = r\,\Pi_{T,max} c(t)` (relative sd ``r``) adds the Fisher
    information :math:`g(t) g(t)^T` with
    :math:`g(t) = \partial(\Pi_{T,max} c(t)/\sigma(t))/\partial\phi`, and
    endurance trials add theirs. The expected posterior covariance at a parameter
    point :math:`\phi_m` is

    .. math:: \Sigma(\phi_m) = \Big(\Lambda_0 + \sum_{t \in T} g_m(t) g_m(t)^T
              + J_{E}^T J_{E}\Big)^{-1}

    and the design criterion is the mean over the points :math:`\phi_m` (the prior
    median and ``n_draws`` prior draws) of
    :math:`\Sigma_{\ln\tau_F} + \Sigma_{\ln\tau_R}`: the squared relative sds of
    ``tau_F_s`` and ``tau_R_s`` (a Bayesian A-optimal design on these two). ``c(t)``
    at a time depends only on the effort schedule, not on which other times are
    probed, so each candidate's :math:`g_m(t)` is computed once.

Greedy selection
    The probes the format needs (the start, every change of effort, the end of the
    rest) are always taken; the remaining budget is filled one probe at a time with
    the candidate (a grid of spacing ``min_gap_s``, at least ``min_gap_s`` from every
    chosen probe) that lowers the criterion most. Information only adds, so
    the expected sd never rises with a further probe (tested).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .._random import RNGLike, as_generator
from .capacity import simulate_capacity
from .prior import FatiguePrior
from .protocols import Protocol, schedule
from .wls import curves_from_phi, residual_jacobian

__all__ = ["DesignResult", "design_probes", "expected_posterior"]

_SD_NAMES = ("Pi_T_max", "c_inf", "tau_F_s", "tau_R_s", "b0_s", "b1")


def _points(prior: FatiguePrior, n_draws: int, rng: RNGLike) -> NDArray[np.float64]:
    """Prior median and ``n_draws`` prior draws, in the normal coordinates phi."""
    loc, sc = prior.location(), prior.scale()
    g = as_generator(rng)
    z = np.clip(g.standard_normal((int(n_draws), 6)), -2.0, 2.0)
    return np.vstack([loc[None], loc + z * sc])


def _effort_at(time_s: NDArray, base_t: NDArray, base_u: NDArray) -> NDArray:
    idx = np.searchsorted(base_t, time_s, side="right") - 1
    return base_u[np.clip(idx, 0, None)]


def _information_rows(
    phi: NDArray, cand_t: NDArray, base_t: NDArray, base_u: NDArray, rel_sd: float
) -> NDArray:
    """Per-candidate Fisher vectors g(t), shape (n_cand, 6), at one point phi."""
    t = np.union1d(base_t, cand_t)
    u = _effort_at(t, base_t, base_u)
    pi_max, cv = curves_from_phi(phi)
    sd = rel_sd * pi_max * simulate_capacity(t, u, cv)
    # the sd is held at its value at phi: the expected information of a Gaussian
    # with known sd (a relative sd's own dependence on phi carries no information
    # the design can use)
    J = residual_jacobian(phi, t, u, sd)
    return J[np.searchsorted(t, cand_t)]


class DesignResult(NamedTuple):
    """A proposed schedule (:func:`design_probes`)."""

    time_s: NDArray[np.float64]
    """Probe times [s]."""
    activation: NDArray[np.float64]
    """Effort from each probe until the next (SERIES.csv ``activation``)."""
    expected_sd: dict[str, float]
    """Expected posterior sd of each parameter, relative for the positive ones
    (sd of the log) and of ``logit c_inf`` and ``ln(-b1)``."""
    baseline_time_s: NDArray[np.float64]
    """The evenly spaced schedule of the same budget (for comparison)."""
    baseline_sd: dict[str, float]
    """Its expected sds."""
    path: tuple[float, ...]
    """Criterion after each greedy addition (non-increasing)."""

    def to_dict(self) -> dict[str, Any]:
        """JSON object of ``bayesmuscle fatigue design --json``."""
        return {
            "time_s": [float(x) for x in self.time_s],
            "activation": [float(x) for x in self.activation],
            "n_probes": int(self.time_s.size),
            "expected_sd": dict(self.expected_sd),
            "baseline": {
                "time_s": [float(x) for x in self.baseline_time_s],
                "expected_sd": dict(self.baseline_sd),
            },
            "criterion_path": [float(x) for x in self.path],
        }


def _base(protocol: Protocol) -> tuple[NDArray, NDArray, NDArray]:
    """Effort breakpoints (times, efforts) and the mandatory probe times of a protocol."""
    t, u = schedule(protocol)
    keep = np.concatenate([[True], np.diff(u) != 0.0])
    keep[-1] = True  # the end of the rest
    return t[keep], u[keep], t[keep]


def expected_posterior(
    time_s: NDArray[np.float64],
    protocol: Protocol,
    *,
    probe_rel_sd: float = 0.05,
    prior: FatiguePrior | None = None,
    loads: NDArray[np.float64] | None = None,
    n_draws: int = 8,
    rng: RNGLike = 0,
) -> dict[str, float]:
    """Expected posterior sds (module docstring) of a schedule of probe times.

    Parameters
    ----------
    time_s : numpy.ndarray
        Probe times [s] (the protocol's effort changes are added if missing).
    protocol : Protocol
        Gives the effort at each time.
    probe_rel_sd : float, default 0.05
    prior : FatiguePrior, optional
    loads : numpy.ndarray, optional
        Relative loads of planned endurance trials.
    n_draws : int, default 8
        Prior draws averaged besides the prior median.
    rng : numpy.random.Generator, int or None, default 0

    Returns
    -------
    dict of str to float
        Root-mean expected variance per parameter (in the normal coordinates).
    """
    prior = prior or FatiguePrior()
    base_t, base_u, must = _base(protocol)
    t = np.union1d(np.asarray(time_s, dtype=float), must)
    var = np.zeros(6)
    pts = _points(prior, n_draws, rng)
    prec0 = np.diag(1.0 / prior.scale() ** 2)
    for phi in pts:
        G = _information_rows(phi, t, base_t, base_u, probe_rel_sd)
        A = prec0 + G.T @ G + _endurance_info(phi, loads, prior.endurance_log_sd)
        var += np.diag(np.linalg.inv(A))
    return {n: float(math.sqrt(v / len(pts))) for n, v in zip(_SD_NAMES, var, strict=True)}


def _endurance_info(phi: NDArray, loads: NDArray | None, et_sd: float) -> NDArray:
    if loads is None or len(loads) == 0:
        return np.zeros((6, 6))
    lu = np.log(np.asarray(loads, dtype=float))
    J = np.zeros((lu.size, 6))
    J[:, 4] = 1.0 / et_sd
    J[:, 5] = -math.exp(phi[5]) * lu / et_sd
    return J.T @ J


def design_probes(
    protocol: Protocol,
    n_probes: int,
    *,
    min_gap_s: float = 5.0,
    probe_rel_sd: float = 0.05,
    prior: FatiguePrior | None = None,
    loads: NDArray[np.float64] | None = None,
    n_draws: int = 8,
    rng: RNGLike = 0,
) -> DesignResult:
    """Greedy choice of ``n_probes`` probe times for a planned protocol (module docstring).

    Parameters
    ----------
    protocol : Protocol
        The planned effort schedule (hold or intermittent phase, then rest);
        its ``probe_interval_s`` only sets the baseline's spacing.
    n_probes : int
        Probe budget, including the probes the format needs (start, effort changes,
        end of the rest).
    min_gap_s : float, default 5.0
        Shortest time between two probes [s] (also the candidate grid).
    probe_rel_sd : float, default 0.05
        Relative sd of a probe.
    prior : FatiguePrior, optional
        Default ``FatiguePrior()``.
    loads : numpy.ndarray, optional
        Relative loads of planned endurance trials.
    n_draws : int, default 8
        Prior draws averaged besides the median (robustness to the unknown truth).
    rng : numpy.random.Generator, int or None, default 0

    Returns
    -------
    DesignResult

    Raises
    ------
    ValueError
        If the budget is smaller than the probes the protocol needs.
    """
    prior = prior or FatiguePrior()
    if not min_gap_s > 0:
        raise ValueError("min_gap_s must be positive")
    base_t, base_u, must = _base(protocol)
    n_probes = int(n_probes)
    if n_probes < must.size:
        raise ValueError(
            f"the protocol needs at least {must.size} probes (start, effort changes, end)"
        )
    end = float(base_t[-1])
    grid = np.arange(0.0, end + 1e-9, float(min_gap_s))
    cand = np.union1d(grid, must)
    pts = _points(prior, n_draws, rng)
    prec0 = np.diag(1.0 / prior.scale() ** 2)
    G = [_information_rows(phi, cand, base_t, base_u, probe_rel_sd) for phi in pts]
    chosen = np.isin(cand, must)
    covs = []
    for phi, g in zip(pts, G, strict=True):
        A = prec0 + g[chosen].T @ g[chosen] + _endurance_info(phi, loads, prior.endurance_log_sd)
        covs.append(np.linalg.inv(A))

    def crit(cs: list[NDArray]) -> float:
        return float(np.mean([c[2, 2] + c[3, 3] for c in cs]))

    path = [crit(covs)]
    while chosen.sum() < n_probes:
        taken = cand[chosen]
        free = ~chosen & (
            np.min(np.abs(cand[:, None] - taken[None, :]), axis=1) >= min_gap_s - 1e-9
        )
        if not free.any():
            break
        idx = np.flatnonzero(free)
        # Sherman-Morrison: the criterion after adding candidate j, for every j at once
        score = np.zeros(idx.size)
        for c, g in zip(covs, G, strict=True):
            v = g[idx] @ c  # (n, 6)
            denom = 1.0 + np.einsum("ij,ij->i", v, g[idx])
            score += c[2, 2] + c[3, 3] - (v[:, 2] ** 2 + v[:, 3] ** 2) / denom
        best = int(idx[int(np.argmin(score))])
        chosen[best] = True
        for k, g in enumerate(G):
            v = covs[k] @ g[best]
            covs[k] = covs[k] - np.outer(v, v) / (1.0 + g[best] @ v)
        path.append(crit(covs))
    t = cand[chosen]
    sd = expected_posterior(
        t, protocol, probe_rel_sd=probe_rel_sd, prior=prior, loads=loads, n_draws=n_draws, rng=rng
    )
    base = np.unique(
        np.concatenate([must, np.linspace(0.0, end, max(int(n_probes) - must.size, 2))])
    )
    base_sd = expected_posterior(
        base,
        protocol,
        probe_rel_sd=probe_rel_sd,
        prior=prior,
        loads=loads,
        n_draws=n_draws,
        rng=rng,
    )
    return DesignResult(t, _effort_at(t, base_t, base_u), sd, base, base_sd, tuple(path))
