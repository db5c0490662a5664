r"""Fatigue laws: the capacity ``c(t)`` of a muscle to produce its fresh maximal force.

The capacity ``c`` (dimensionless, in ``(0, 1]``, ``c = 1`` fresh) scales the
contractile element's maximal isometric force (``hill.py``) and so the active
tension ``T`` and the complex ``Pi_T`` a maximal-effort probe measures
(``docs/physics.md`` section 6). It is driven by the *effort* ``u`` in
``[0, 1]``: the demanded force as a fraction of the fresh maximal force, ``u = 1``
a maximal effort, ``u = 0`` rest.

The three phenomenological curves (:class:`FatigueCurves`)
------------------------------------------------------------
* Fatigue curve, sustained maximal effort (``u = 1``):

  .. math:: \dot c = -(c - c_\infty) / \tau_F, \qquad
            c(t) = c_\infty + (c_0 - c_\infty)\, e^{-t/\tau_F}

* Recovery curve, rest (``u = 0``):

  .. math:: \dot c = (1 - c) / \tau_R, \qquad c(t) = 1 - (1 - c_0)\, e^{-t/\tau_R}

* Endurance function (Frey-Law & Avin 2010 power form): a fresh muscle holds the
  relative load ``u`` for

  .. math:: ET(u) = b_0\, u^{b_1} \quad [s], \qquad b_0 > 0,\ b_1 < 0.

  **Task failure** is defined as the capacity falling to the load, ``c = u``: from
  then on the muscle cannot produce the demanded fraction ``u`` of its fresh
  maximal force even with maximal effort.

The incremental law (the load-matched relaxation law)
-----------------------------------------------------
For every effort ``u`` the capacity relaxes exponentially to an equilibrium
``c_eq(u)`` at a rate ``k(u)`` [1/s]:

.. math:: \dot c = -k(u)\,[c - c_{eq}(u)]

so over an interval of constant ``u`` of length ``Δ`` the solution is exact and
closed-form, :math:`c(t_0 + Δ) = c_{eq} + (c(t_0) - c_{eq})\, e^{-k Δ}`. The two
functions are

* ``u = 0`` (recovery curve): ``c_eq = 1``, ``k = 1 / tau_R_s``;
* ``u_lo <= u <= u_hi`` (matched to the endurance function):

  .. math:: c_{eq}(u) = c_\infty u, \qquad
            k(u) = \frac{1}{ET(u)} \ln\frac{1 - c_\infty u}{(1 - c_\infty)\, u}

* ``u_hi < u < 1`` (blend to the fatigue curve): ``c_eq = c_inf u``,
  :math:`\ln k = (1 - s) \ln k(u_{hi}) + s \ln(1/\tau_F)`;
* ``u = 1`` (fatigue curve): ``c_eq = c_inf``, ``k = 1 / tau_F_s``;
* ``0 < u < u_lo`` (blend to the recovery curve):
  :math:`c_{eq} = 1 - s (1 - c_\infty u_{lo})`,
  :math:`\ln k = (1 - s) \ln(1/\tau_R) + s \ln k(u_{lo})`;

with ``s = u / u_lo`` below and ``s = (u - u_hi) / (1 - u_hi)`` above the matched
range ``[u_lo, u_hi] =`` :data:`EXACT_LOAD_RANGE` ``= [0.05, 0.95]``. The code works
with the time constant ``tau(u) = 1 / k(u)`` [s] (:func:`capacity_law`), so that
``u = 1`` and ``u = 0`` use ``tau_F_s`` and ``tau_R_s`` bit for bit.

Why this form
    * At ``u = 0`` and ``u = 1`` it *is* the recovery and the fatigue curve (the
      code takes these two branches exactly, not through the interpolation).
    * A fresh hold at ``u`` fails when ``c_eq + (1 - c_eq) e^{-kT} = u``, i.e.
      :math:`T = \ln[(1 - c_{eq}) / (u - c_{eq})] / k`. In the matched range ``k(u)``
      is *defined* from this equation with ``T = ET(u)``, so the law's endurance
      equals the power law exactly (to rounding; :func:`endurance_time_s` checks it
      by root finding on the trajectory).
    * ``c_eq(u) = c_inf u`` lies below ``u`` for every ``u`` in ``(0, 1)`` and every
      ``c_inf`` in ``(0, 1)``, so every load fails eventually, as the power law
      (which has no endurance limit) demands, and there is **no feasibility
      constraint** between ``c_inf`` and the loads. (The obvious alternative
      ``c_eq = c_inf`` for all ``u`` can only fail loads ``u > c_inf``, which rules
      out ``u = 0.15`` for typical ``c_inf`` of 0.1-0.4.) It also joins the fatigue
      curve's asymptote continuously at ``u = 1``.
    * The law is continuous in ``u`` on ``[0, 1]`` (the Hill model drives it with a
      continuous activation that only tends to 0 during rest, so this matters).

ET(1), ``tau_F_s`` and ``c_inf``
    With failure at ``c = u`` a fresh maximal effort "fails" at once, so any law
    with bounded rates has :math:`ET_{law}(u) \to 0` as ``u -> 1``, whereas the
    power law gives ``ET(1) = b0_s`` (it is a fit to holds of roughly 10-90 % of
    MVC; its value at 100 % is an extrapolation). Matching ``ET(u)`` up to ``u -> 1``
    would need ``k(u) -> 0``, discontinuous with ``1 / tau_F_s`` at ``u = 1``; the law
    therefore matches ``ET`` on ``[u_lo, u_hi]`` and blends ``ln k`` to the fatigue
    curve over ``(u_hi, 1]``, where its endurance falls from ``ET(u_hi)`` to 0.
    Likewise below ``u_lo`` it blends to the recovery curve: holds below
    ``u* = u_lo / (1 + u_lo (1 - c_inf))`` (about 0.048) never fail. The law's
    endurance decreases strictly with the load whenever
    ``tau_F_s < e / k(u_hi)`` (checked numerically). For the published power laws
    ``1 / k(u_hi)`` is 300-700 s at ``c_inf = 0.05`` and 70-170 s at ``c_inf = 0.8``,
    so this holds for ``tau_F_s`` below about 3-30 min, which covers physiological
    fatigue curves.
    A physiological consistency condition, *not* required by the law and not
    enforced: a submaximal hold should last at least as long as a maximal effort
    stays above the load, :math:`ET(u) \ge \tau_F \ln[(1 - c_\infty)/(u - c_\infty)]`
    for ``u > c_inf``. Posterior priors may wish to impose it.

Three-compartment model (Xia & Frey-Law 2008)
---------------------------------------------
An alternative, mechanistic law: :class:`ThreeCompartmentParameters`,
:func:`simulate_three_compartment` (see their docstrings). Under maximal effort it
gives exactly the fatigue curve with ``c_inf = R / (F + R)`` and
``tau_F_s = 1 / (F + R)``, and at rest the recovery curve with
``tau_R_s = 1 / (r R)`` (in the limit of a fast controller), which
:meth:`ThreeCompartmentParameters.to_fatigue_curves` uses.

Observation link
----------------
A maximal-effort probe at time ``t`` measures :math:`\Pi_T = \Pi_{T,max}\, c(t)`
(:func:`probe_pi_t`); the probe itself is instantaneous and does not change ``c``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from types import MappingProxyType
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from ..model import _scalar_or_array

__all__ = [
    "ENDURANCE_POWER_LAW",
    "EXACT_LOAD_RANGE",
    "REST_RECOVERY_MULTIPLIER",
    "THREE_COMPARTMENT_FR",
    "CapacityLaw",
    "FatigueCurves",
    "ThreeCompartmentParameters",
    "ThreeCompartmentResult",
    "capacity_law",
    "capacity_rate",
    "endurance_time_s",
    "probe_pi_t",
    "simulate_capacity",
    "simulate_three_compartment",
]

#: Efforts ``[u_lo, u_hi]`` over which the incremental law reproduces the endurance
#: function ``ET(u) = b0_s u**b1`` exactly (dimensionless, fractions of fresh MVC).
EXACT_LOAD_RANGE: tuple[float, float] = (0.05, 0.95)
_U_LO, _U_HI = EXACT_LOAD_RANGE

#: Endurance-time power model ``ET = b0_s * f**b1`` (ET in s, f the fraction of MVC),
#: per joint region, ``(b0_s, b1)``: Frey-Law L.A., Avin K.G. (2010) "Endurance time
#: is joint-specific: a modelling and meta-analysis investigation", Ergonomics
#: 53(1):109-129 (194 studies); values as in ``docs/physics.md`` section 6.
ENDURANCE_POWER_LAW: Mapping[str, tuple[float, float]] = MappingProxyType(
    {
        "general": (21.92, -1.98),
        "ankle": (34.71, -2.06),
        "trunk": (22.69, -2.27),
        "elbow": (17.98, -2.21),
        "grip": (33.55, -1.61),
        "knee": (19.38, -1.88),
        "shoulder": (14.86, -1.83),
    }
)

#: Three-compartment model fatigue and recovery rates ``(F, R)`` [1/s] per joint:
#: Frey-Law L.A., Looft J.M., Heitsman J. (2012) "A three-compartment muscle fatigue
#: model accurately predicts joint-specific maximum endurance times for sustained
#: isometric tasks", J Biomech 45(10):1803-1808; values as in ``docs/physics.md`` section 6.
THREE_COMPARTMENT_FR: Mapping[str, tuple[float, float]] = MappingProxyType(
    {
        "ankle": (0.00589, 0.00058),
        "knee": (0.01500, 0.00149),
        "trunk": (0.00755, 0.00075),
        "shoulder": (0.01820, 0.00168),
        "elbow": (0.00912, 0.00094),
        "grip": (0.00980, 0.00064),
        "general": (0.00970, 0.00091),
    }
)

#: Rest-recovery multiplier ``r`` (dimensionless) of the three-compartment model,
#: applied to ``R`` while the target load is zero: Looft J.M., Herkert N.,
#: Frey-Law L. (2018) "Modification of a three-compartment muscle fatigue model to
#: predict peak torque decline during intermittent tasks", J Biomech 77:16-25.
REST_RECOVERY_MULTIPLIER: Mapping[str, float] = MappingProxyType(
    {"ankle": 15.0, "knee": 15.0, "elbow": 15.0, "grip": 30.0}
)


def _finite_float(value: float, name: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a number, got {value!r}") from exc
    if not math.isfinite(x):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return x


def _float_array(x: ArrayLike, name: str) -> NDArray[np.float64]:
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a number or an array of numbers") from exc
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite")
    return arr


def _check_effort(u: NDArray[np.float64], name: str = "activation") -> None:
    if not ((u >= 0.0) & (u <= 1.0)).all():
        raise ValueError(f"{name} must lie in [0, 1], got values from {u.min()} to {u.max()}")


# ---------------------------------------------------------------------------
# the three curves
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class FatigueCurves:
    r"""The three phenomenological inputs of the fatigue law.

    Parameters
    ----------
    c_inf : float
        Asymptotic capacity under sustained maximal effort, dimensionless,
        ``0 < c_inf < 1``.
    tau_F_s : float
        Time constant of the fatigue curve [s], ``> 0``:
        :math:`c(t) = c_\infty + (1 - c_\infty) e^{-t/\tau_F}` from fresh.
    tau_R_s : float
        Time constant of the recovery curve [s], ``> 0``:
        :math:`\dot c = (1 - c)/\tau_R` at rest.
    b0_s : float
        Endurance-function scale [s], ``> 0``: :math:`ET(u) = b_0 u^{b_1}`
        (Frey-Law & Avin 2010; :data:`ENDURANCE_POWER_LAW` has their per-joint values).
    b1 : float
        Endurance-function exponent, dimensionless, ``< 0``.

    Raises
    ------
    ValueError
        If a parameter is outside its range or not finite.

    Notes
    -----
    There is no further constraint between the parameters: for every valid set
    the incremental law (module docstring) reproduces ``ET(u)`` exactly on
    :data:`EXACT_LOAD_RANGE`. Equality compares the five numbers.

    Examples
    --------
    >>> curves = FatigueCurves(c_inf=0.3, tau_F_s=60.0, tau_R_s=120.0, b0_s=21.92, b1=-1.98)
    >>> round(curves.endurance_s(0.5), 2)
    86.47
    >>> round(float(endurance_time_s(0.5, curves)), 2)  # the incremental law's own
    86.47
    """

    c_inf: float
    tau_F_s: float
    tau_R_s: float
    b0_s: float
    b1: float

    def __post_init__(self) -> None:
        for name in ("c_inf", "tau_F_s", "tau_R_s", "b0_s", "b1"):
            object.__setattr__(self, name, _finite_float(getattr(self, name), name))
        if not 0.0 < self.c_inf < 1.0:
            raise ValueError(f"c_inf must lie in (0, 1), got {self.c_inf}")
        for name in ("tau_F_s", "tau_R_s", "b0_s"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.b1 >= 0.0:
            raise ValueError(f"b1 must be negative (endurance falls with load), got {self.b1}")

    @classmethod
    def for_joint(cls, joint: str, *, r: float | None = None) -> FatigueCurves:
        """Published-number curves for a joint region.

        ``(b0_s, b1)`` from :data:`ENDURANCE_POWER_LAW`; ``c_inf``, ``tau_F_s`` and
        ``tau_R_s`` from the three-compartment model's ``(F, R)``
        (:data:`THREE_COMPARTMENT_FR`) via
        :meth:`ThreeCompartmentParameters.to_fatigue_curves`.

        Parameters
        ----------
        joint : str
            One of ``general, ankle, knee, trunk, shoulder, elbow, grip``.
        r : float, optional
            Rest-recovery multiplier; default :data:`REST_RECOVERY_MULTIPLIER` for
            the joint where Looft et al. (2018) give one, else 1.

        Returns
        -------
        FatigueCurves
        """
        params = ThreeCompartmentParameters.for_joint(joint, r=r)
        b0_s, b1 = ENDURANCE_POWER_LAW[joint]
        return params.to_fatigue_curves(b0_s=b0_s, b1=b1)

    def fatigue_curve(self, t_s: ArrayLike, c0: float = 1.0) -> float | NDArray[np.float64]:
        r"""Capacity under sustained maximal effort, closed form.

        .. math:: c(t) = c_\infty + (c_0 - c_\infty)\, e^{-t/\tau_F}

        Parameters
        ----------
        t_s : array_like
            Time since the start of the effort [s], ``>= 0``.
        c0 : float, default 1.0
            Capacity at ``t = 0`` (dimensionless).

        Returns
        -------
        float or numpy.ndarray
            Capacity (dimensionless), the shape of ``t_s``.
        """
        t = _float_array(t_s, "t_s")
        return _scalar_or_array(self.c_inf + (c0 - self.c_inf) * np.exp(-t / self.tau_F_s))

    def recovery_curve(self, t_s: ArrayLike, c0: float) -> float | NDArray[np.float64]:
        r"""Capacity during rest, closed form.

        .. math:: c(t) = 1 - (1 - c_0)\, e^{-t/\tau_R}

        Parameters
        ----------
        t_s : array_like
            Time since the start of the rest [s], ``>= 0``.
        c0 : float
            Capacity at the start of the rest (dimensionless).

        Returns
        -------
        float or numpy.ndarray
            Capacity (dimensionless), the shape of ``t_s``.
        """
        t = _float_array(t_s, "t_s")
        return _scalar_or_array(1.0 - (1.0 - c0) * np.exp(-t / self.tau_R_s))

    def endurance_s(self, u: ArrayLike) -> float | NDArray[np.float64]:
        r"""Endurance function: how long a fresh muscle holds the relative load ``u``.

        .. math:: ET(u) = b_0\, u^{b_1}

        Parameters
        ----------
        u : array_like
            Relative load (fraction of fresh MVC), in ``(0, 1]``.

        Returns
        -------
        float or numpy.ndarray
            Endurance time [s].
        """
        arr = _float_array(u, "u")
        if np.any(arr <= 0.0) or np.any(arr > 1.0):
            raise ValueError("relative load u must lie in (0, 1]")
        return _scalar_or_array(self.b0_s * arr**self.b1)

    @cached_property
    def _blend(self) -> tuple[float, float, float, float]:
        """``ln`` of the law's time constants ``1/k`` at ``u_lo``, ``u_hi``, 0 and 1 [ln s]."""
        ln_tau = []
        for u in (_U_LO, _U_HI):
            ce = self.c_inf * u
            et_s = self.b0_s * u**self.b1
            ln_tau.append(math.log(et_s / math.log((1.0 - ce) / (u - ce))))
        return ln_tau[0], ln_tau[1], math.log(self.tau_R_s), math.log(self.tau_F_s)


# ---------------------------------------------------------------------------
# the incremental law
# ---------------------------------------------------------------------------


class CapacityLaw(NamedTuple):
    r"""The incremental law at an effort: :math:`\dot c = -(c - c_{eq}) / \tau`."""

    c_eq: float | NDArray[np.float64]
    """Equilibrium capacity the muscle relaxes to (dimensionless)."""
    tau_s: float | NDArray[np.float64]
    """Relaxation time constant ``1 / k`` [s]."""


def _law(u: NDArray[np.float64], cv: FatigueCurves) -> tuple[NDArray, NDArray]:
    """Vectorised ``(c_eq(u), tau(u) = 1/k(u))``; ``u`` already checked to lie in [0, 1]."""
    is_one = u == 1.0
    is_zero = u == 0.0
    if (is_one | is_zero).all():  # the protocol's usual case: maximal effort and rest
        return np.where(is_one, cv.c_inf, 1.0), np.where(is_one, cv.tau_F_s, cv.tau_R_s)
    ln_tau_lo, ln_tau_hi, ln_tau_rest, ln_tau_max = cv._blend
    ci = cv.c_inf
    uc = np.clip(u, _U_LO, _U_HI)
    ce = ci * uc
    tau = cv.b0_s * uc**cv.b1 / np.log((1.0 - ce) / (uc - ce))
    above = u > _U_HI
    below = u < _U_LO
    if above.any():
        s = (u[above] - _U_HI) / (1.0 - _U_HI)
        tau[above] = np.exp((1.0 - s) * ln_tau_hi + s * ln_tau_max)
    if below.any():
        s = u[below] / _U_LO
        tau[below] = np.exp((1.0 - s) * ln_tau_rest + s * ln_tau_lo)
    c_eq = np.where(below, 1.0 - (u / _U_LO) * (1.0 - ci * _U_LO), ci * u)
    tau[is_one] = cv.tau_F_s
    tau[is_zero] = cv.tau_R_s
    c_eq[is_one] = ci
    c_eq[is_zero] = 1.0
    return c_eq, tau


def capacity_law(u: ArrayLike, curves: FatigueCurves) -> CapacityLaw:
    r"""Equilibrium and time constant of the incremental law at effort ``u``.

    .. math:: \dot c = -[c - c_{eq}(u)] / \tau(u), \qquad \tau = 1 / k

    with ``c_eq`` and ``k`` as given in the module docstring; ``u = 1`` gives
    ``(c_inf, tau_F_s)``, ``u = 0`` gives ``(1, tau_R_s)`` (exactly).

    Parameters
    ----------
    u : array_like
        Effort (demanded fraction of the fresh maximal force), in ``[0, 1]``.
    curves : FatigueCurves

    Returns
    -------
    CapacityLaw
        ``(c_eq, tau_s)``, floats for a scalar ``u``, arrays otherwise.
    """
    arr = _float_array(u, "u")
    _check_effort(arr, "u")
    c_eq, tau = _law(np.atleast_1d(arr), curves)
    if arr.ndim == 0:
        return CapacityLaw(float(c_eq[0]), float(tau[0]))
    return CapacityLaw(c_eq.reshape(arr.shape), tau.reshape(arr.shape))


def capacity_rate(
    c: ArrayLike, u: ArrayLike, curves: FatigueCurves
) -> float | NDArray[np.float64]:
    r"""Rate of change of the capacity, the incremental law's right-hand side.

    .. math:: \dot c = -k(u)\,[c - c_{eq}(u)] = -[c - c_{eq}(u)] / \tau(u)

    It equals :math:`-(c - c_\infty)/\tau_F` at ``u = 1`` and
    :math:`(1 - c)/\tau_R` at ``u = 0`` exactly.

    Parameters
    ----------
    c : array_like
        Capacity (dimensionless).
    u : array_like
        Effort in ``[0, 1]``, broadcast against ``c``.
    curves : FatigueCurves

    Returns
    -------
    float or numpy.ndarray
        :math:`\dot c` [1/s].
    """
    c_arr = _float_array(c, "c")
    u_arr = _float_array(u, "u")
    _check_effort(u_arr, "u")
    c_b, u_b = np.broadcast_arrays(c_arr, u_arr)
    c_eq, tau = _law(np.atleast_1d(u_b).ravel(), curves)
    rate = -(np.atleast_1d(c_b).ravel() - c_eq) / tau
    return _scalar_or_array(rate.reshape(c_b.shape))


def _check_protocol(
    times_s: ArrayLike, activation: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    t = _float_array(times_s, "times_s")
    u = _float_array(activation, "activation")
    if t.ndim != 1 or t.size == 0:
        raise ValueError("times_s must be a non-empty 1-D array")
    if u.shape != t.shape:
        raise ValueError(f"activation must have the shape of times_s {t.shape}, got {u.shape}")
    if t.size > 1 and not (t[1:] > t[:-1]).all():
        raise ValueError("times_s must strictly increase")
    _check_effort(u)
    return t, u


def simulate_capacity(
    times_s: ArrayLike,
    activation: ArrayLike,
    curves: FatigueCurves,
    c0: float = 1.0,
    *,
    at_s: ArrayLike | None = None,
) -> NDArray[np.float64]:
    r"""Capacity under a piecewise-constant effort, exact closed form per interval.

    ``activation[i]`` holds on ``[times_s[i], times_s[i + 1])`` (the last one from
    ``times_s[-1]`` on), as in a SERIES.csv file, and the capacity is ``c0`` at
    ``times_s[0]``. Per interval of length ``Δ``,

    .. math:: c_{i+1} = c_{eq}(u_i) + [c_i - c_{eq}(u_i)]\, e^{-k(u_i) Δ_i}

    which is exact for the incremental law (no ODE solver, no discretisation).

    Parameters
    ----------
    times_s : array_like
        Breakpoints [s], 1-D, strictly increasing.
    activation : array_like
        Effort ``u`` in ``[0, 1]`` from each breakpoint on, same shape.
    curves : FatigueCurves
    c0 : float, default 1.0
        Capacity at ``times_s[0]``, in ``(0, 1]`` (1 = fresh).
    at_s : array_like, optional
        Evaluate the capacity at these times [s] (any order, all
        ``>= times_s[0]``) instead of at the breakpoints; for dense curves.

    Returns
    -------
    numpy.ndarray
        Capacity (dimensionless) at ``times_s`` (or at ``at_s``).

    Notes
    -----
    Cost: about 20 µs for 30 breakpoints of maximal effort and rest (one
    vectorised law evaluation and a loop over the intervals); intermediate
    efforts add about 20 µs.
    """
    t, u = _check_protocol(times_s, activation)
    c0 = _finite_float(c0, "c0")
    if not 0.0 < c0 <= 1.0:
        raise ValueError(f"c0 must lie in (0, 1], got {c0}")
    c_eq, tau = _law(u, curves)
    # a plain loop over floats is faster than numpy for the ~30 intervals of a protocol
    tl, ce, taul = t.tolist(), c_eq.tolist(), tau.tolist()
    exp = math.exp
    c = [c0]
    ci = c0
    for i in range(len(tl) - 1):
        e = ce[i]
        ci = e + (ci - e) * exp(-(tl[i + 1] - tl[i]) / taul[i])
        c.append(ci)
    c_at_breaks = np.array(c)
    if at_s is None:
        return c_at_breaks
    at = _float_array(at_s, "at_s")
    if np.any(at < t[0]):
        raise ValueError("at_s must not precede times_s[0]")
    idx = np.searchsorted(t, at, side="right") - 1
    return c_eq[idx] + (c_at_breaks[idx] - c_eq[idx]) * np.exp(-(at - t[idx]) / tau[idx])


def endurance_time_s(
    u: ArrayLike, curves: FatigueCurves, c0: float = 1.0
) -> float | NDArray[np.float64]:
    """Time to task failure of a hold at load ``u``, from the incremental law.

    Task failure is the capacity falling to the load, ``c(T) = u``. ``T`` is found
    by root finding (Brent) on the law's trajectory under constant effort ``u``,
    independent of the formula that defines ``k(u)``; on
    :data:`EXACT_LOAD_RANGE` it equals :math:`ET(u) = b_0 u^{b_1}` for a fresh
    muscle.

    Parameters
    ----------
    u : array_like
        Relative load in ``[0, 1]``.
    curves : FatigueCurves
    c0 : float, default 1.0
        Capacity at the start of the hold (1 = fresh).

    Returns
    -------
    float or numpy.ndarray
        Endurance time [s]: ``0`` if ``c0 <= u`` (for a fresh muscle at ``u = 1``),
        ``inf`` if the hold never fails (``u = 0``, or ``u`` below about 0.048
        where the law blends to recovery).
    """
    arr = _float_array(u, "u")
    _check_effort(arr, "u")
    c0 = _finite_float(c0, "c0")
    if not 0.0 < c0 <= 1.0:
        raise ValueError(f"c0 must lie in (0, 1], got {c0}")
    flat = np.atleast_1d(arr).ravel()
    c_eq, tau = _law(flat, curves)
    out = np.empty(flat.size)
    for i, (ui, ei, ti) in enumerate(zip(flat.tolist(), c_eq.tolist(), tau.tolist(), strict=True)):
        if c0 <= ui:
            out[i] = 0.0
            continue
        if ei >= ui:
            out[i] = math.inf
            continue

        def excess(t: float, ui: float = ui, ei: float = ei, ti: float = ti) -> float:
            return ei + (c0 - ei) * math.exp(-t / ti) - ui

        t_hi = ti
        while excess(t_hi) > 0.0:
            t_hi *= 2.0
        out[i] = brentq(excess, 0.0, t_hi, xtol=1e-12 * t_hi, rtol=4 * np.finfo(float).eps)
    return _scalar_or_array(out.reshape(arr.shape))


def probe_pi_t(
    times_s: ArrayLike,
    activation: ArrayLike,
    curves: FatigueCurves,
    Pi_T_max: float,
    c0: float = 1.0,
) -> NDArray[np.float64]:
    r"""Predicted ``Pi_T`` of maximal-effort probes at the breakpoints of a protocol.

    .. math:: \Pi_T(t_i) = \Pi_{T,max}\, c(t_i)

    the observation link of the fatigue model: the probe's active tension is the fresh one
    scaled by the capacity (``Pi_T`` is proportional to ``T``, ``docs/physics.md``
    section 1). ``c`` from :func:`simulate_capacity`.

    Parameters
    ----------
    times_s, activation : array_like
        The protocol, as in :func:`simulate_capacity` (one probe per row).
    curves : FatigueCurves
    Pi_T_max : float
        ``Pi_T`` of the fresh muscle at maximal effort (dimensionless), ``> 0``.
    c0 : float, default 1.0
        Capacity at ``times_s[0]``.

    Returns
    -------
    numpy.ndarray
        Predicted ``Pi_T`` (dimensionless) at each time.
    """
    Pi_T_max = _finite_float(Pi_T_max, "Pi_T_max")
    if Pi_T_max <= 0.0:
        raise ValueError(f"Pi_T_max must be positive, got {Pi_T_max}")
    return Pi_T_max * simulate_capacity(times_s, activation, curves, c0)


# ---------------------------------------------------------------------------
# three-compartment model (Xia & Frey-Law 2008)
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ThreeCompartmentParameters:
    r"""Parameters of the three-compartment controller fatigue model.

    Motor units are active ``M_A``, resting ``M_R`` or fatigued ``M_F`` (fractions
    of the muscle, summing to 1); for a target load ``TL`` (fraction of MVC)

    .. math::
        \dot M_A = C - F M_A, \quad \dot M_R = -C + R_r M_F, \quad
        \dot M_F = F M_A - R_r M_F

    with the controller

    .. math::
        C = \begin{cases}
        L_D (TL - M_A) & M_A < TL,\ M_R > TL - M_A \\
        L_D M_R & M_A < TL,\ M_R \le TL - M_A \\
        L_R (TL - M_A) & M_A \ge TL
        \end{cases}

    and ``R_r = r R`` while ``TL = 0`` (rest), ``R`` otherwise (Xia & Frey-Law 2008,
    J Biomech 41:3046-3052; ``r``: Looft et al. 2018). Task failure: ``M_A + M_R < TL``.

    Parameters
    ----------
    F_per_s : float
        Fatigue rate ``F`` [1/s], ``> 0``.
    R_per_s : float
        Recovery rate ``R`` [1/s], ``> 0``.
    LD_per_s : float, default 10.0
        Controller gain for developing force [1/s] (10 is the usual value).
    LR_per_s : float, default 10.0
        Controller gain for relaxing force [1/s].
    r : float, default 1.0
        Rest-recovery multiplier (dimensionless, ``>= 1`` usually; 1 = original model).

    Notes
    -----
    :data:`THREE_COMPARTMENT_FR` holds Frey-Law et al.'s (2012) per-joint ``(F, R)``,
    :data:`REST_RECOVERY_MULTIPLIER` Looft et al.'s ``r``.
    """

    F_per_s: float
    R_per_s: float
    LD_per_s: float = 10.0
    LR_per_s: float = 10.0
    r: float = 1.0

    def __post_init__(self) -> None:
        for name in ("F_per_s", "R_per_s", "LD_per_s", "LR_per_s", "r"):
            value = _finite_float(getattr(self, name), name)
            if value <= 0.0:
                raise ValueError(f"{name} must be positive, got {value}")
            object.__setattr__(self, name, value)

    @classmethod
    def for_joint(cls, joint: str, *, r: float | None = None) -> ThreeCompartmentParameters:
        """Frey-Law et al. (2012) ``(F, R)`` for a joint region.

        Parameters
        ----------
        joint : str
            One of the keys of :data:`THREE_COMPARTMENT_FR`.
        r : float, optional
            Rest-recovery multiplier; default Looft et al.'s (2018) value
            (:data:`REST_RECOVERY_MULTIPLIER`) where published, else 1.

        Returns
        -------
        ThreeCompartmentParameters
        """
        if joint not in THREE_COMPARTMENT_FR:
            raise ValueError(
                f"unknown joint {joint!r}; choose one of {', '.join(THREE_COMPARTMENT_FR)}"
            )
        F, R = THREE_COMPARTMENT_FR[joint]
        if r is None:
            r = REST_RECOVERY_MULTIPLIER.get(joint, 1.0)
        return cls(F_per_s=F, R_per_s=R, r=r)

    @property
    def threshold(self) -> float:
        """Largest target load held forever, :math:`TL^* = R / (F + R)`.

        It is also the asymptotic capacity ``M_A + M_R`` under sustained maximal
        effort (dimensionless).
        """
        return self.R_per_s / (self.F_per_s + self.R_per_s)

    def endurance_time_s(self, target_load: ArrayLike) -> float | NDArray[np.float64]:
        r"""Closed-form endurance time of a sustained fresh hold (ideal controller).

        .. math:: ET = -\ln\left(1 - \frac{R (1 - TL)}{F\, TL}\right) / R

        (``M_A = TL`` throughout; failure when ``M_R`` is exhausted).

        Parameters
        ----------
        target_load : array_like
            Target load ``TL`` in ``(0, 1]``.

        Returns
        -------
        float or numpy.ndarray
            Endurance time [s]; ``inf`` for ``TL <= threshold``; 0 at ``TL = 1``.
        """
        tl = _float_array(target_load, "target_load")
        if np.any(tl <= 0.0) or np.any(tl > 1.0):
            raise ValueError("target_load must lie in (0, 1]")
        F, R = self.F_per_s, self.R_per_s
        x = np.atleast_1d(R * (1.0 - tl) / (F * tl))
        out = np.full(x.shape, np.inf)
        ok = x < 1.0
        out[ok] = -np.log1p(-x[ok]) / R
        return _scalar_or_array(out.reshape(tl.shape))

    def to_fatigue_curves(self, b0_s: float, b1: float) -> FatigueCurves:
        r"""The fatigue and recovery curves this model implies, with an endurance law.

        In the limit of a fast controller, maximal effort drains ``M_R`` at once and
        :math:`\dot M_F = F (1 - M_F) - R M_F`, so the capacity ``1 - M_F`` follows
        the fatigue curve with ``c_inf = R / (F + R)``, ``tau_F_s = 1 / (F + R)``;
        at rest :math:`\dot M_F = -r R M_F`, the recovery curve with
        ``tau_R_s = 1 / (r R)``.

        Parameters
        ----------
        b0_s, b1 : float
            Endurance function (the three-compartment ``ET`` is not a power law).

        Returns
        -------
        FatigueCurves
        """
        F, R = self.F_per_s, self.R_per_s
        return FatigueCurves(
            c_inf=R / (F + R), tau_F_s=1.0 / (F + R), tau_R_s=1.0 / (self.r * R), b0_s=b0_s, b1=b1
        )


class ThreeCompartmentResult(NamedTuple):
    """Output of :func:`simulate_three_compartment` (all arrays at ``time_s``)."""

    time_s: NDArray[np.float64]
    """Output times [s]."""
    target_load: NDArray[np.float64]
    """Target load in force at each output time (dimensionless)."""
    M_A: NDArray[np.float64]
    """Active fraction of the muscle (dimensionless)."""
    M_R: NDArray[np.float64]
    """Resting fraction."""
    M_F: NDArray[np.float64]
    """Fatigued fraction."""
    capacity: NDArray[np.float64]
    """Residual capacity ``M_A + M_R = 1 - M_F``: the maximal force fraction available."""
    failure_time_s: float
    """First time ``M_A + M_R`` fell below a positive target load [s]; ``inf`` if never."""


def _three_compartment_rhs(
    _t: float, y: NDArray[np.float64], tl: float, F: float, R: float, LD: float, LR: float
) -> list[float]:
    m_a, m_r, m_f = y
    if m_a >= tl:  # relax towards the target
        drive = LR * (tl - m_a)
    elif m_r > tl - m_a:  # recruit towards the target
        drive = LD * (tl - m_a)
    else:  # recruit every resting unit left
        drive = LD * m_r
    return [drive - F * m_a, -drive + R * m_f, F * m_a - R * m_f]


def _three_compartment_failure(_t: float, y: NDArray[np.float64], tl: float, *_: float) -> float:
    return y[0] + y[1] - tl


_three_compartment_failure.terminal = False  # type: ignore[attr-defined]
_three_compartment_failure.direction = -1.0  # type: ignore[attr-defined]


def simulate_three_compartment(
    times_s: ArrayLike,
    target_load: ArrayLike,
    params: ThreeCompartmentParameters,
    *,
    at_s: ArrayLike | None = None,
    state0: tuple[float, float, float] = (0.0, 1.0, 0.0),
    rtol: float = 1e-9,
    atol: float = 1e-12,
) -> ThreeCompartmentResult:
    """Simulate the three-compartment model for a piecewise-constant target load.

    ``target_load[i]`` holds on ``[times_s[i], times_s[i + 1])`` (the last one on
    ``[times_s[-1], max(at_s)]``). Each interval is integrated with
    :func:`scipy.integrate.solve_ivp` (LSODA; the controller makes the system
    mildly stiff), with an event for task failure ``M_A + M_R = TL`` (falling)
    while ``TL > 0``. Not built for speed (a few ms per interval).

    Parameters
    ----------
    times_s : array_like
        Breakpoints [s], strictly increasing.
    target_load : array_like
        Target load ``TL`` in ``[0, 1]`` from each breakpoint on.
    params : ThreeCompartmentParameters
    at_s : array_like, optional
        Output times [s], ``>= times_s[0]``; default the breakpoints.
    state0 : tuple of float, default (0, 1, 0)
        ``(M_A, M_R, M_F)`` at ``times_s[0]``, non-negative, summing to 1 (fresh).
    rtol, atol : float
        Solver tolerances.

    Returns
    -------
    ThreeCompartmentResult
    """
    t, tl = _check_protocol(times_s, target_load)
    out_t = t.copy() if at_s is None else np.sort(_float_array(at_s, "at_s").ravel())
    if out_t.size == 0 or out_t[0] < t[0]:
        raise ValueError("at_s must be non-empty and not precede times_s[0]")
    y = np.array([_finite_float(v, "state0") for v in state0])
    if y.shape != (3,) or np.any(y < 0.0) or abs(y.sum() - 1.0) > 1e-9:
        raise ValueError("state0 must be three non-negative fractions summing to 1")
    ends = np.append(t[1:], max(out_t[-1], t[-1]))
    F, R, LD, LR = params.F_per_s, params.R_per_s, params.LD_per_s, params.LR_per_s
    states = np.empty((out_t.size, 3))
    failure = math.inf
    for i, (ta, tb, load) in enumerate(zip(t, ends, tl, strict=True)):
        in_seg = (out_t >= ta) & ((out_t < tb) | (i == t.size - 1))
        if tb <= ta:
            states[in_seg] = y
            continue
        Rr = params.r * R if load == 0.0 else R

        if load > 0.0 and math.isinf(failure) and y[0] + y[1] < load:
            failure = float(ta)
        sol = solve_ivp(
            _three_compartment_rhs,
            (float(ta), float(tb)),
            y,
            method="LSODA",
            args=(float(load), F, Rr, LD, LR),
            rtol=rtol,
            atol=atol,
            dense_output=True,
            events=_three_compartment_failure if load > 0.0 else None,
        )
        if not sol.success:  # pragma: no cover - LSODA does not fail on this system
            raise RuntimeError(f"three-compartment integration failed: {sol.message}")
        if load > 0.0 and math.isinf(failure):
            if sol.t_events[0].size:
                failure = float(sol.t_events[0][0])
            elif sol.y[0, -1] + sol.y[1, -1] < load:
                failure = float(ta)  # started exactly at the limit and fell below at once
        if np.any(in_seg):
            states[in_seg] = sol.sol(out_t[in_seg]).T
        y = sol.y[:, -1]
    idx = np.searchsorted(t, out_t, side="right") - 1
    return ThreeCompartmentResult(
        time_s=out_t,
        target_load=tl[idx],
        M_A=states[:, 0],
        M_R=states[:, 1],
        M_F=states[:, 2],
        capacity=states[:, 0] + states[:, 1],
        failure_time_s=failure,
    )
