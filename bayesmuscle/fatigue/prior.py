r"""Priors of the fatigue-curve parameters and the sampled space.

Why a module of its own: the prior (:class:`FatiguePrior`), the published curves it
is centred on (:func:`reference_curves`) and the map from the sampled space to the
natural parameters (:func:`natural_parameters`) are used by the fit
(:mod:`~bayesmuscle.fatigue.posterior`), by the probe manifests and by the command
line, without any of the sampling machinery.

Parameters and the sampled space
    The six parameters ``Pi_T_max`` (fresh maximal-effort ``Pi_T``, dimensionless),
    ``c_inf`` (asymptotic capacity under maximal effort, dimensionless), ``tau_F_s``
    and ``tau_R_s`` (fatigue and recovery time constants [s]), ``b0_s`` [s] and ``b1``
    (endurance function :math:`ET(u) = b_0 u^{b_1}`) of
    :class:`~bayesmuscle.fatigue.capacity.FatigueCurves` (``docs/physics.md`` section 6)
    are sampled as

    .. math:: \theta = (\ln\Pi_{T,max},\ c_\infty,\ \ln\tau_F,\ \ln\tau_R,\
              \ln b_0,\ b_1),

    unconstrained except ``0 < c_inf < 1`` and ``b1 < 0`` (their log priors carry
    the Jacobians of the logit and of :math:`\ln(-b_1)`). Why these two on their own
    scale: when the hold ends far from the asymptote the likelihood is flat as
    ``c_inf -> 0``, so in logit coordinates the posterior has the prior's long left
    tail, bent along ``tau_F_s``, which Gaussian (independence) proposals hardly
    reach; on the ``c_inf`` scale that tail is squeezed against 0 and the posterior
    is close to Gaussian (measured autocorrelation time 5-20 steps instead of
    20-200). And the endurance data constrain :math:`\ln b_0 + b_1 \ln u`, linear in
    :math:`(\ln b_0, b_1)` but curved in :math:`(\ln b_0, \ln(-b_1))`.

Priors (:class:`FatiguePrior`; independent normals of the log/logit transforms)
    ============  ==============================  ===========  ======================
    parameter     median                          sd           95 % prior interval
    ============  ==============================  ===========  ======================
    Pi_T_max      3                               1.5 (ln)     0.16-57
    c_inf         0.25                            1.4 (logit)  0.02-0.85
    tau_F_s       94.3 s                          0.8 (ln)     20-450 s
    tau_R_s       73.3 s                          1.2 (ln)     7-770 s
    b0_s          21.92 s                         0.6 (ln)     7-71 s
    b1            -1.98                           0.3 (ln -)   -3.6 to -1.1
    ============  ==============================  ===========  ======================

    Medians. ``tau_F_s = 1/(F+R)`` and ``tau_R_s = 1/(r R)`` of the three-compartment
    model with Frey-Law et al.'s (2012) "general" ``(F, R) = (0.00970, 0.00091)/s``
    and the rest-recovery multiplier ``r = 15`` of Looft et al. (2018) (their value
    for ankle, knee and elbow; the original ``r = 1`` makes rest recovery 10-30 times
    too slow, which is why they introduced it), through
    :meth:`FatigueCurves.for_joint`; ``(b0_s, b1)`` is Frey-Law & Avin's (2010)
    general power law. ``c_inf`` is *not* the three-compartment ``R/(F+R)`` (0.04-0.14
    per joint): that number is fitted to endurance times of submaximal holds, while
    a sustained maximal effort is commonly reported to level off at roughly 20-40 %
    of the fresh MVC after a few minutes; 0.25 sits between the two.

    Widths (weakly informative). Each 95 % interval spans the published per-joint
    values several times over (per joint: ``tau_F_s`` 50-155 s, ``tau_R_s`` 45-115 s
    with Looft's ``r`` and 600-1700 s with ``r = 1``, ``b0_s`` 15-35 s, ``b1`` -2.3 to
    -1.6), so that a protocol that informs a parameter is not pulled towards the
    "general" joint: ``tau_R_s``'s interval reaches the ``r = 1`` values,
    ``c_inf``'s covers the three-compartment and the sustained-MVC plateaus, and
    ``Pi_T_max`` (always well measured by the first probes) is nearly flat. Wider
    priors cost nothing where the data inform a parameter and are honest where
    they do not (the fit then says so, :mod:`~bayesmuscle.fatigue.identify`).
    :meth:`FatiguePrior.for_joint` centres ``tau_F_s``, ``tau_R_s``, ``b0_s`` and
    ``b1`` on another joint; every number can be overridden. For numerical safety
    the support is truncated at 12 prior sd from the median (mass
    :math:`< 10^{-32}`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._random import RNGLike, as_generator
from .capacity import ENDURANCE_POWER_LAW, REST_RECOVERY_MULTIPLIER, FatigueCurves

__all__ = [
    "DEFAULT_C_INF",
    "DEFAULT_REST_MULTIPLIER",
    "FATIGUE_PARAMETERS",
    "FatiguePrior",
    "natural_parameters",
    "reference_curves",
]

#: The six fitted parameters, in the order of the JSON output.
FATIGUE_PARAMETERS: tuple[str, ...] = ("Pi_T_max", "c_inf", "tau_F_s", "tau_R_s", "b0_s", "b1")
_SAMPLED = ("ln_Pi_T_max", "c_inf", "ln_tau_F_s", "ln_tau_R_s", "ln_b0_s", "b1")

#: Rest-recovery multiplier ``r`` used for joints without a published one (Looft
#: et al. 2018 give 15 for ankle, knee and elbow, 30 for grip).
DEFAULT_REST_MULTIPLIER = 15.0

#: Prior support: this many prior sd either side of the median (keeps exp finite).
_SUPPORT_SD = 12.0

_LN_2PI = math.log(2.0 * math.pi)


def _check_pair(name: str, pair: Any) -> tuple[float, float]:
    try:
        median, sd = (float(v) for v in pair)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a pair (median, sd)") from None
    if not (math.isfinite(median) and math.isfinite(sd) and sd > 0):
        raise ValueError(f"{name}: need a finite median and a positive sd, got {pair!r}")
    return median, sd


def reference_curves(joint: str = "general", *, r: float | None = None) -> FatigueCurves:
    """The published-number curves the priors are centred on, for a joint region.

    :meth:`FatigueCurves.for_joint` with the rest-recovery multiplier ``r`` of
    Looft et al. (2018) where published and :data:`DEFAULT_REST_MULTIPLIER`
    otherwise (``general``, ``trunk``, ``shoulder``).

    Parameters
    ----------
    joint : str, default "general"
        One of ``general, ankle, knee, trunk, shoulder, elbow, grip``.
    r : float, optional
        Override the rest-recovery multiplier (dimensionless).

    Returns
    -------
    FatigueCurves
    """
    if joint not in ENDURANCE_POWER_LAW:
        raise ValueError(
            f"unknown joint {joint!r}; choose one of {', '.join(ENDURANCE_POWER_LAW)}"
        )
    if r is None:
        r = REST_RECOVERY_MULTIPLIER.get(joint, DEFAULT_REST_MULTIPLIER)
    return FatigueCurves.for_joint(joint, r=r)


_GENERAL = reference_curves("general")

#: Prior median of ``c_inf`` (module docstring: between the three-compartment
#: ``R/(F+R)`` and the plateau of a sustained maximal effort).
DEFAULT_C_INF = 0.25


@dataclass(frozen=True)
class FatiguePrior:
    r"""Priors of the fatigue posterior (module docstring), immutable.

    Each parameter's prior is a normal distribution of its transform in the sampled
    space, given as ``(median, sd)``: the median on the natural scale, the sd on the
    transformed scale.

    Parameters
    ----------
    Pi_T_max : (float, float), default (3.0, 1.5)
        Median (dimensionless, ``> 0``) and sd of :math:`\ln\Pi_{T,max}`.
    c_inf : (float, float), default (0.25, 1.4)
        Median (in ``(0, 1)``) and sd of :math:`\operatorname{logit} c_\infty`.
    tau_F_s : (float, float), default (94.3, 0.8)
        Median [s] and sd of :math:`\ln\tau_F`.
    tau_R_s : (float, float), default (73.3, 1.2)
        Median [s] and sd of :math:`\ln\tau_R`.
    b0_s : (float, float), default (21.92, 0.6)
        Median [s] and sd of :math:`\ln b_0`.
    b1 : (float, float), default (-1.98, 0.3)
        Median (``< 0``) and sd of :math:`\ln(-b_1)`.
    endurance_log_sd : float, default 0.08
        Log-scale scatter ``s`` of endurance trials about :math:`b_0 u^{b_1}` (fixed,
        not estimated; module docstring).

    Examples
    --------
    >>> FatiguePrior().tau_F_s[0] == FatiguePrior.for_joint("general").tau_F_s[0]
    True
    >>> FatiguePrior(tau_R_s=(60.0, 0.5)).tau_R_s
    (60.0, 0.5)
    """

    Pi_T_max: tuple[float, float] = (3.0, 1.5)
    c_inf: tuple[float, float] = (DEFAULT_C_INF, 1.4)
    tau_F_s: tuple[float, float] = (_GENERAL.tau_F_s, 0.8)
    tau_R_s: tuple[float, float] = (_GENERAL.tau_R_s, 1.2)
    b0_s: tuple[float, float] = (_GENERAL.b0_s, 0.6)
    b1: tuple[float, float] = (_GENERAL.b1, 0.3)
    endurance_log_sd: float = 0.08

    def __post_init__(self) -> None:
        for name in FATIGUE_PARAMETERS:
            object.__setattr__(self, name, _check_pair(name, getattr(self, name)))
        if not 0.0 < self.c_inf[0] < 1.0:
            raise ValueError(f"the c_inf median must lie in (0, 1), got {self.c_inf[0]}")
        for name in ("Pi_T_max", "tau_F_s", "tau_R_s", "b0_s"):
            if getattr(self, name)[0] <= 0.0:
                raise ValueError(f"the {name} median must be positive")
        if self.b1[0] >= 0.0:
            raise ValueError(f"the b1 median must be negative, got {self.b1[0]}")
        s = float(self.endurance_log_sd)
        if not (math.isfinite(s) and s > 0.0):
            raise ValueError(f"endurance_log_sd must be positive, got {self.endurance_log_sd}")
        object.__setattr__(self, "endurance_log_sd", s)

    @classmethod
    def for_joint(cls, joint: str, *, r: float | None = None, **overrides: Any) -> FatiguePrior:
        """Priors centred on a joint region's published numbers (default widths).

        ``tau_F_s``, ``tau_R_s``, ``b0_s`` and ``b1`` follow the joint; ``c_inf``
        keeps :data:`DEFAULT_C_INF` (module docstring).

        Parameters
        ----------
        joint : str
            One of ``general, ankle, knee, trunk, shoulder, elbow, grip``.
        r : float, optional
            Rest-recovery multiplier for ``tau_R_s = 1/(r R)``; default Looft et al.'s
            value where published (:data:`~bayesmuscle.fatigue.capacity.REST_RECOVERY_MULTIPLIER`),
            else :data:`DEFAULT_REST_MULTIPLIER`.
        **overrides
            Further fields of :class:`FatiguePrior` (e.g. ``Pi_T_max=(5.0, 1.0)``).

        Returns
        -------
        FatiguePrior
        """
        cv = reference_curves(joint, r=r)
        base = cls()
        fields: dict[str, Any] = {
            "tau_F_s": (cv.tau_F_s, base.tau_F_s[1]),
            "tau_R_s": (cv.tau_R_s, base.tau_R_s[1]),
            "b0_s": (cv.b0_s, base.b0_s[1]),
            "b1": (cv.b1, base.b1[1]),
        }
        fields.update(overrides)
        return cls(**fields)

    def location(self) -> NDArray[np.float64]:
        r"""Prior means of the six normals (the log/logit medians).

        In the order :math:`(\ln\Pi_{T,max}, \operatorname{logit} c_\infty, \ln\tau_F,
        \ln\tau_R, \ln b_0, \ln(-b_1))`.
        """
        c = self.c_inf[0]
        return np.array(
            [
                math.log(self.Pi_T_max[0]),
                math.log(c / (1.0 - c)),
                math.log(self.tau_F_s[0]),
                math.log(self.tau_R_s[0]),
                math.log(self.b0_s[0]),
                math.log(-self.b1[0]),
            ]
        )

    def scale(self) -> NDArray[np.float64]:
        """Prior sds of the six normals (same order as :meth:`location`)."""
        return np.array([getattr(self, n)[1] for n in FATIGUE_PARAMETERS])

    def log_density(self, theta: ArrayLike) -> NDArray[np.float64]:
        r"""Log prior density of sampled-space rows ``theta`` (module docstring).

        Includes the Jacobians :math:`-\ln c_\infty - \ln(1 - c_\infty)` of the
        logit and :math:`-\ln(-b_1)` of the log (``c_inf`` and ``b1`` are sampled
        directly); ``-inf`` outside the support.
        """
        return _log_prior(
            np.atleast_2d(np.asarray(theta, dtype=float)), self.location(), self.scale()
        )

    def sample(self, n: int, rng: RNGLike = None) -> dict[str, NDArray[np.float64]]:
        """Draw ``n`` parameter sets from the prior.

        Parameters
        ----------
        n : int
            Number of draws.
        rng : numpy.random.Generator, int or None

        Returns
        -------
        dict of str to numpy.ndarray
            The six parameters (natural units) keyed as :data:`FATIGUE_PARAMETERS`.
        """
        gen = as_generator(rng)
        z = np.clip(gen.standard_normal((int(n), 6)), -_SUPPORT_SD, _SUPPORT_SD)
        return natural_parameters(_sampled_from_normal(self.location() + z * self.scale()))

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict (``(median, sd)`` pairs as lists)."""
        out: dict[str, Any] = {n: list(getattr(self, n)) for n in FATIGUE_PARAMETERS}
        out["endurance_log_sd"] = self.endurance_log_sd
        return out


def _sampled_from_normal(x: NDArray) -> NDArray:
    """Prior-normal coordinates (logit c_inf, ln(-b1)) to the sampled ones (c_inf, b1)."""
    th = np.array(x, dtype=float)
    th[..., 1] = 1.0 / (1.0 + np.exp(-th[..., 1]))
    th[..., 5] = -np.exp(th[..., 5])
    return th


def _log_prior(th: NDArray, loc: NDArray, scale: NDArray) -> NDArray:
    """Log prior density in the sampled space, rows of ``th`` (K, 6)."""
    c, b1 = th[:, 1], th[:, 5]
    inside = (c > 0.0) & (c < 1.0) & (b1 < 0.0)
    x = th.copy()
    with np.errstate(divide="ignore", invalid="ignore"):
        x[:, 1] = np.where(inside, np.log(c) - np.log1p(-c), 0.0)
        x[:, 5] = np.where(inside, np.log(-b1), 0.0)
        jac = np.where(inside, -np.log(c) - np.log1p(-c) - x[:, 5], 0.0)
    z = (x - loc) / scale
    lp = -0.5 * np.sum(z * z, axis=1) - float(np.sum(np.log(scale))) - 3.0 * _LN_2PI + jac
    ok = inside & np.all(np.abs(z) <= _SUPPORT_SD, axis=1)  # False for NaN too
    return np.where(ok, lp, -np.inf)


def natural_parameters(theta: ArrayLike) -> dict[str, NDArray[np.float64]]:
    r"""The six parameters from sampled-space rows ``theta`` (..., 6).

    Parameters
    ----------
    theta : array_like
        :math:`(\ln\Pi_{T,max}, c_\infty, \ln\tau_F, \ln\tau_R, \ln b_0, b_1)` in
        the last axis.

    Returns
    -------
    dict of str to numpy.ndarray
    """
    th = np.asarray(theta, dtype=float)
    return {
        "Pi_T_max": np.exp(th[..., 0]),
        "c_inf": th[..., 1].copy(),
        "tau_F_s": np.exp(th[..., 2]),
        "tau_R_s": np.exp(th[..., 3]),
        "b0_s": np.exp(th[..., 4]),
        "b1": th[..., 5].copy(),
    }
