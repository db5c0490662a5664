r"""Hill-type muscle–tendon unit under isometric conditions, with fatigue.

The unit (``docs/physics.md`` section 6) is a contractile element (CE) in
parallel with a passive elastic element (PE), both along pennated fibres, in series
with an elastic tendon (SE). All forces are normalised by the CE's maximal
isometric force ``F_max_n``, fibre lengths by the optimal fibre length ``l_opt_m``,
fibre velocities by ``v_max = v_max_lopt_per_s * l_opt_m``, tendon length by the
slack length ``l_slack_m`` (Zajac 1989).

Force balance along the tendon (an equilibrium model with fibre damping,
Millard et al. 2013):

.. math::
    f_T\!\left(\frac{l_T}{l_s} - 1\right) = \Big[a\, c\, f_L(\tilde l)\, f_V(\tilde v)
    + f_{PE}(\tilde l) + \beta \tilde v\Big] \cos\alpha,
    \qquad l_{MT} = l_f \cos\alpha + l_T

with activation ``a``, fatigue capacity ``c`` (``capacity.py``; it scales the CE's
maximal isometric force), ``l~ = l_f / l_opt``, ``v~ = (dl_f/dt) / v_max``, and
constant-thickness pennation ``l_f sin(alpha) = l_opt sin(alpha_0)``. Isometric:
``l_MT`` is fixed, the equation is solved for ``v~`` in closed form (a quadratic
on each branch of ``f_V``) and integrated for ``l_f``.

Relations (defaults and sources in the parameter classes):

* active force–length, Gaussian (Thelen 2003):
  :math:`f_L = \exp(-(\tilde l - 1)^2 / \gamma)`;
* force–velocity, Hill (1938) hyperbola when shortening (``v~ <= 0``) and the
  eccentric branch of Thelen (2003), slope at zero twice the concentric one (Katz
  1939), rising to ``f_len``:

  .. math::
      f_V = \frac{1 + \tilde v}{1 - \tilde v / A_f} \ (\tilde v \le 0), \qquad
      f_V = f_{len} - \frac{f_{len} - 1}{1 + (2 + 2/A_f)\, \tilde v / (f_{len} - 1)}
      \ (\tilde v > 0);

* passive element (Thelen 2003):
  :math:`f_{PE} = (e^{k_{PE} (\tilde l - 1)/\varepsilon_0^M} - 1) / (e^{k_{PE}} - 1)`
  for ``l~ > 1``, else 0;
* tendon, exponential toe and linear region joined with continuous slope
  (Thelen 2003): :math:`f_T = F_{toe} (e^{k_{toe} \varepsilon / \varepsilon_{toe}} - 1)
  / (e^{k_{toe}} - 1)` for ``0 < eps <= eps_toe``,
  :math:`f_T = F_{toe} + k_{lin} (\varepsilon - \varepsilon_{toe})` above, 0 when slack;
  ``f_T(eps0) = 1``;
* activation dynamics, first order with separate activation and deactivation
  time constants (Zajac 1989; Thelen 2003 with constant time constants, i.e.
  without Thelen's activation-dependent factor ``0.5 + 1.5 a``):
  :math:`\dot a = (u - a)/\tau`, ``tau = tau_act_s`` if ``u > a`` else ``tau_deact_s``;
  a step from ``a_0`` to ``u`` gives exactly :math:`a(t) = u + (a_0 - u) e^{-t/\tau}`;
* excitation ``u(t)``: 0.050 s step functions (:func:`step_excitation`);
* fatigue: :math:`\dot c = ` :func:`~bayesmuscle.fatigue.capacity.capacity_rate`
  ``(c, a)``, the incremental law driven by the activation.

References
----------
Zajac F.E. (1989) Muscle and tendon: properties, models, scaling, and application
to biomechanics and motor control. Crit Rev Biomed Eng 17(4):359-411.
Thelen D.G. (2003) Adjustment of muscle mechanics model parameters to simulate
dynamic contractions in older adults. J Biomech Eng 125(1):70-77.
Millard M., Uchida T., Seth A., Delp S.L. (2013) Flexing computational muscle:
modeling and simulation of musculotendon dynamics. J Biomech Eng 135(2):021005.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from ..model import _scalar_or_array
from .capacity import FatigueCurves, _law

__all__ = [
    "STEP_S",
    "ActivationDynamics",
    "ContractileElement",
    "IsometricResult",
    "MuscleTendonUnit",
    "ParallelElasticElement",
    "SeriesTendon",
    "StepExcitation",
    "simulate_isometric",
    "step_excitation",
]

#: Duration of one step of the neural excitation [s] (the seed's 0.050 s steps).
STEP_S = 0.050


def _positive(obj: object, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        try:
            x = float(value)
        except (TypeError, ValueError) as exc:
            raise TypeError(f"{name} must be a number, got {value!r}") from exc
        if not (math.isfinite(x) and x > 0.0):
            raise ValueError(f"{name} must be positive and finite, got {value!r}")
        object.__setattr__(obj, name, x)


# ---------------------------------------------------------------------------
# excitation
# ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class StepExcitation:
    """Piecewise-constant neural excitation: ``levels[i]`` on one step each.

    ``u(t) = levels[i]`` for ``start_s + i step_s <= t < start_s + (i + 1) step_s``,
    and 0 outside ``[start_s, end_s)``.

    Parameters
    ----------
    levels : array_like
        Excitation of each step, dimensionless, in ``[0, 1]``, 1-D, non-empty.
        Stored as a read-only copy.
    step_s : float, default STEP_S (0.050)
        Step duration [s].
    start_s : float, default 0.0
        Start of the first step [s].
    """

    levels: NDArray[np.float64]
    step_s: float = STEP_S
    start_s: float = 0.0

    def __post_init__(self) -> None:
        lv = np.array(self.levels, dtype=float)
        if lv.ndim != 1 or lv.size == 0:
            raise ValueError("levels must be a non-empty 1-D sequence")
        if not ((lv >= 0.0) & (lv <= 1.0)).all():
            raise ValueError("every excitation level must lie in [0, 1]")
        lv.setflags(write=False)
        object.__setattr__(self, "levels", lv)
        _positive(self, "step_s")
        start = float(self.start_s)
        if not math.isfinite(start):
            raise ValueError(f"start_s must be finite, got {self.start_s!r}")
        object.__setattr__(self, "start_s", start)

    @property
    def end_s(self) -> float:
        """End of the last step [s]."""
        return self.start_s + self.levels.size * self.step_s

    def __call__(self, t_s: ArrayLike) -> float | NDArray[np.float64]:
        """Excitation at time(s) ``t_s`` [s] (dimensionless; 0 outside the steps)."""
        t = np.asarray(t_s, dtype=float)
        i = np.floor((t - self.start_s) / self.step_s + 1e-9).astype(int)
        inside = (i >= 0) & (i < self.levels.size)
        out = np.where(inside, self.levels[np.clip(i, 0, self.levels.size - 1)], 0.0)
        return _scalar_or_array(out)

    def segments(self, t_end_s: float | None = None) -> list[tuple[float, float, float]]:
        """Maximal runs of constant excitation as ``(t_start_s, t_end_s, level)``.

        From ``start_s`` to ``t_end_s`` (default ``end_s``; beyond ``end_s`` the
        excitation is 0).
        """
        t_end = self.end_s if t_end_s is None else float(t_end_s)
        out: list[tuple[float, float, float]] = []
        edges = self.start_s + self.step_s * np.arange(self.levels.size + 1)
        pieces = [
            (float(edges[i]), float(edges[i + 1]), float(v)) for i, v in enumerate(self.levels)
        ]
        pieces.append((self.end_s, max(t_end, self.end_s), 0.0))
        for ta, tb, v in pieces:
            ta, tb = max(ta, self.start_s), min(tb, t_end)
            if tb <= ta:
                continue
            if out and out[-1][2] == v and math.isclose(out[-1][1], ta, abs_tol=1e-12):
                out[-1] = (out[-1][0], tb, v)
            else:
                out.append((ta, tb, v))
        return out


def step_excitation(
    levels: ArrayLike, step_s: float = STEP_S, start_s: float = 0.0
) -> StepExcitation:
    """Build the piecewise-constant excitation of 0.050 s steps from a sequence of levels.

    Parameters
    ----------
    levels : array_like
        One excitation level in ``[0, 1]`` per step.
    step_s : float, default 0.050
        Step duration [s].
    start_s : float, default 0.0
        Start time [s].

    Returns
    -------
    StepExcitation

    Examples
    --------
    Rest 0.2 s, maximal 1 s, rest 0.5 s:

    >>> u = step_excitation([0.0] * 4 + [1.0] * 20 + [0.0] * 10)
    >>> u.end_s, u(0.25), u(1.3)
    (1.7000000000000002, 1.0, 0.0)
    """
    return StepExcitation(np.asarray(levels, dtype=float), step_s=step_s, start_s=start_s)


# ---------------------------------------------------------------------------
# elements
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ActivationDynamics:
    r"""First-order activation dynamics with activation and deactivation time constants.

    .. math:: \dot a = (u - a) / \tau(u, a), \qquad
              \tau = \tau_{act}\ (u > a), \quad \tau_{deact}\ (u \le a)

    Parameters
    ----------
    tau_act_s : float, default 0.015
        Activation time constant [s] (Thelen 2003; Zajac 1989 gives the same order).
    tau_deact_s : float, default 0.050
        Deactivation time constant [s] (Thelen 2003; Zajac 1989 gives the same order).
    """

    tau_act_s: float = 0.015
    tau_deact_s: float = 0.050

    def __post_init__(self) -> None:
        _positive(self, "tau_act_s", "tau_deact_s")

    def rate(self, a: float, u: float) -> float:
        """``da/dt`` [1/s] at activation ``a`` and excitation ``u``."""
        return (u - a) / (self.tau_act_s if u > a else self.tau_deact_s)

    def step_response(self, t_s: ArrayLike, a0: float, u: float) -> NDArray[np.float64]:
        r"""Closed-form activation after a step of the excitation to ``u`` at ``t = 0``.

        .. math:: a(t) = u + (a_0 - u)\, e^{-t/\tau}

        Parameters
        ----------
        t_s : array_like
            Time since the step [s].
        a0 : float
            Activation at the step.
        u : float
            Excitation after the step.

        Returns
        -------
        numpy.ndarray
            Activation (dimensionless).
        """
        tau = self.tau_act_s if u > a0 else self.tau_deact_s
        return u + (a0 - u) * np.exp(-np.asarray(t_s, dtype=float) / tau)


@dataclass(frozen=True)
class ContractileElement:
    """Contractile element: maximal force, optimal length, force–length and –velocity.

    Parameters
    ----------
    F_max_n : float, default 1000.0
        Maximal isometric force of the fresh muscle [N] (a generic value; every
        force scales with it).
    l_opt_m : float, default 0.10
        Optimal fibre length [m] (generic lower-limb order of magnitude).
    pennation_opt_rad : float, default 0.0
        Pennation angle at optimal fibre length [rad], in ``[0, pi/2)``.
    v_max_lopt_per_s : float, default 10.0
        Maximal shortening velocity [optimal lengths per second] (Zajac 1989;
        Thelen 2003, young adults).
    fl_width : float, default 0.45
        Width ``gamma`` of the Gaussian active force–length curve (Thelen 2003).
    fv_shape : float, default 0.25
        Hill's shape factor ``A_f = a / F_max`` of the concentric hyperbola
        (Hill 1938; Zajac 1989; Thelen 2003).
    fv_ecc_max : float, default 1.8
        Asymptotic eccentric force ``f_len`` (normalised), ``> 1`` (Thelen 2003, the
        default of OpenSim's Thelen2003Muscle; values of 1.4-1.8 are in use).
    damping : float, default 0.1
        Normalised fibre damping ``beta`` (Millard et al. 2013), ``> 0``: it makes
        the equilibrium equation solvable at zero activation.
    """

    F_max_n: float = 1000.0
    l_opt_m: float = 0.10
    pennation_opt_rad: float = 0.0
    v_max_lopt_per_s: float = 10.0
    fl_width: float = 0.45
    fv_shape: float = 0.25
    fv_ecc_max: float = 1.8
    damping: float = 0.1

    def __post_init__(self) -> None:
        _positive(
            self, "F_max_n", "l_opt_m", "v_max_lopt_per_s", "fl_width", "fv_shape", "damping"
        )
        alpha = float(self.pennation_opt_rad)
        if not (math.isfinite(alpha) and 0.0 <= alpha < math.pi / 2):
            raise ValueError(f"pennation_opt_rad must lie in [0, pi/2), got {alpha}")
        object.__setattr__(self, "pennation_opt_rad", alpha)
        f_len = float(self.fv_ecc_max)
        if not (math.isfinite(f_len) and f_len > 1.0):
            raise ValueError(f"fv_ecc_max must exceed 1, got {f_len}")
        object.__setattr__(self, "fv_ecc_max", f_len)

    @property
    def thickness_m(self) -> float:
        """Constant fibre-layer thickness ``l_opt sin(alpha_0)`` [m]."""
        return self.l_opt_m * math.sin(self.pennation_opt_rad)

    def cos_pennation(self, l_f_m: ArrayLike) -> float | NDArray[np.float64]:
        """``cos(alpha)`` at fibre length ``l_f_m`` [m] (constant thickness)."""
        lf = np.asarray(l_f_m, dtype=float)
        out = np.sqrt(1.0 - (self.thickness_m / lf) ** 2)
        return _scalar_or_array(out)

    def active_force_length(self, l_norm: ArrayLike) -> float | NDArray[np.float64]:
        r"""Gaussian active force–length :math:`f_L = e^{-(\tilde l - 1)^2/\gamma}`."""
        out = np.exp(-((np.asarray(l_norm, dtype=float) - 1.0) ** 2) / self.fl_width)
        return _scalar_or_array(out)

    def force_velocity(self, v_norm: ArrayLike) -> float | NDArray[np.float64]:
        """Force–velocity multiplier ``f_V`` at normalised velocity ``v~`` (< 0 shortening).

        Hill's hyperbola for ``v~ <= 0`` (``f_V(-1) = 0``), Thelen's (2003)
        eccentric branch for ``v~ > 0`` (module docstring).
        """
        v = np.asarray(v_norm, dtype=float)
        A, f_len = self.fv_shape, self.fv_ecc_max
        e = f_len - 1.0
        conc = (1.0 + np.minimum(v, 0.0)) / (1.0 - np.minimum(v, 0.0) / A)
        ecc = f_len - e / (1.0 + (2.0 + 2.0 / A) * np.maximum(v, 0.0) / e)
        out = np.where(v <= 0.0, conc, ecc)
        return _scalar_or_array(out)

    def fibre_velocity(self, force_norm: float, drive: float, passive: float) -> float:
        r"""Normalised fibre velocity ``v~`` at which the fibre carries ``force_norm``.

        Solves :math:`d\, f_V(\tilde v) + f_{PE} + \beta \tilde v = F` exactly (a
        quadratic on each branch of ``f_V``; the left side increases strictly, so the
        root is unique).

        Parameters
        ----------
        force_norm : float
            Fibre-direction force ``F = f_T / cos(alpha)`` (normalised).
        drive : float
            ``a c f_L`` (normalised active isometric force), ``>= 0``.
        passive : float
            ``f_PE`` (normalised).

        Returns
        -------
        float
            ``v~`` (units of ``v_max``; negative when shortening).
        """
        d = force_norm - passive
        g = max(drive, 0.0)
        beta, A = self.damping, self.fv_shape
        if d < g:  # shortening: g (1 + v) / (1 - v/A) + beta v = d
            qa, qb, qc = beta / A, -(g + beta + d / A), d - g
            return _quadratic_root(qa, qb, qc, negative=True)
        e = self.fv_ecc_max - 1.0  # lengthening
        s = (2.0 + 2.0 / A) / e
        qa, qb, qc = beta * s, s * (g * self.fv_ecc_max - d) + beta, g - d
        return _quadratic_root(qa, qb, qc, negative=False)


def _quadratic_root(a: float, b: float, c: float, *, negative: bool) -> float:
    """The negative (or non-negative) root of ``a x^2 + b x + c``, ``a > 0``, ``c <= 0``."""
    q = -0.5 * (b + math.copysign(math.sqrt(b * b - 4.0 * a * c), b))
    if q == 0.0:
        return 0.0
    r1, r2 = q / a, c / q
    return min(r1, r2) if negative else max(r1, r2)


@dataclass(frozen=True)
class ParallelElasticElement:
    r"""Passive fibre elasticity (Thelen 2003).

    .. math:: f_{PE}(\tilde l) = \frac{e^{k_{PE} (\tilde l - 1)/\varepsilon_0^M} - 1}
              {e^{k_{PE}} - 1}, \quad \tilde l > 1; \qquad 0 \text{ otherwise}

    Parameters
    ----------
    strain_at_fmax : float, default 0.6
        Passive fibre strain ``eps0_M`` at which ``f_PE = 1`` (Thelen 2003, young).
    k_shape : float, default 5.0
        Exponential shape factor ``k_PE`` (Thelen 2003; OpenSim's default).
    """

    strain_at_fmax: float = 0.6
    k_shape: float = 5.0

    def __post_init__(self) -> None:
        _positive(self, "strain_at_fmax", "k_shape")

    def force(self, l_norm: ArrayLike) -> float | NDArray[np.float64]:
        """Normalised passive force at normalised fibre length ``l~``."""
        x = np.maximum(np.asarray(l_norm, dtype=float) - 1.0, 0.0)
        out = np.expm1(self.k_shape * x / self.strain_at_fmax) / math.expm1(self.k_shape)
        return _scalar_or_array(out)


@dataclass(frozen=True)
class SeriesTendon:
    r"""Series elastic tendon: exponential toe region and linear region (Thelen 2003).

    .. math::
        f_T(\varepsilon) = \begin{cases}
        0 & \varepsilon \le 0 \\
        F_{toe} (e^{k_{toe} \varepsilon/\varepsilon_{toe}} - 1)/(e^{k_{toe}} - 1)
            & 0 < \varepsilon \le \varepsilon_{toe} \\
        F_{toe} + k_{lin} (\varepsilon - \varepsilon_{toe}) & \varepsilon > \varepsilon_{toe}
        \end{cases}

    with strain :math:`\varepsilon = l_T / l_s - 1`; ``eps_toe`` and ``k_lin`` follow
    from ``f_T(eps0) = 1`` and a continuous slope (for the defaults
    ``eps_toe = 0.609 eps0``, ``k_lin = 1.712 / eps0``, Thelen's values).

    Parameters
    ----------
    l_slack_m : float, default 0.20
        Tendon slack length [m] (generic; twice the default ``l_opt_m``).
    strain_at_fmax : float, default 0.04
        Tendon strain ``eps0`` at ``F_max`` (Thelen 2003; 0.033, after Zajac 1989, is
        OpenSim's default).
    k_toe : float, default 3.0
        Exponential shape factor of the toe region (Thelen 2003).
    f_toe : float, default 0.33
        Normalised force at the end of the toe region (Thelen 2003), in ``(0, 1)``.
    """

    l_slack_m: float = 0.20
    strain_at_fmax: float = 0.04
    k_toe: float = 3.0
    f_toe: float = 0.33

    def __post_init__(self) -> None:
        _positive(self, "l_slack_m", "strain_at_fmax", "k_toe", "f_toe")
        if self.f_toe >= 1.0:
            raise ValueError(f"f_toe must lie in (0, 1), got {self.f_toe}")

    @property
    def strain_toe(self) -> float:
        """Strain at the end of the toe region, ``eps_toe``."""
        m = self.f_toe * self.k_toe * math.exp(self.k_toe) / math.expm1(self.k_toe)
        return m * self.strain_at_fmax / (1.0 - self.f_toe + m)

    @property
    def stiffness_linear(self) -> float:
        """Normalised stiffness of the linear region, ``k_lin = df_T/d eps``."""
        return (1.0 - self.f_toe) / (self.strain_at_fmax - self.strain_toe)

    def force(self, strain: ArrayLike) -> float | NDArray[np.float64]:
        """Normalised tendon force at tendon strain ``eps``."""
        eps = np.asarray(strain, dtype=float)
        e_t = self.strain_toe
        toe = (
            self.f_toe
            * np.expm1(self.k_toe * np.clip(eps, 0.0, e_t) / e_t)
            / math.expm1(self.k_toe)
        )
        lin = self.f_toe + self.stiffness_linear * (eps - e_t)
        out = np.where(eps <= e_t, toe, lin)
        return _scalar_or_array(out)

    def strain(self, force_norm: float) -> float:
        """Inverse of :meth:`force`: the strain at normalised force ``f >= 0``."""
        f = float(force_norm)
        if f < 0.0:
            raise ValueError(f"tendon force must be non-negative, got {f}")
        if f <= self.f_toe:
            return (
                self.strain_toe * math.log1p(f * math.expm1(self.k_toe) / self.f_toe) / self.k_toe
            )
        return self.strain_toe + (f - self.f_toe) / self.stiffness_linear


@dataclass(frozen=True)
class MuscleTendonUnit:
    """A Hill-type muscle–tendon unit: CE and PE along the fibres, tendon in series.

    Parameters
    ----------
    contractile : ContractileElement
    parallel : ParallelElasticElement
    tendon : SeriesTendon
    activation : ActivationDynamics
        All default to their documented defaults.
    """

    contractile: ContractileElement = field(default_factory=ContractileElement)
    parallel: ParallelElasticElement = field(default_factory=ParallelElasticElement)
    tendon: SeriesTendon = field(default_factory=SeriesTendon)
    activation: ActivationDynamics = field(default_factory=ActivationDynamics)

    def __post_init__(self) -> None:
        for name, cls in (
            ("contractile", ContractileElement),
            ("parallel", ParallelElasticElement),
            ("tendon", SeriesTendon),
            ("activation", ActivationDynamics),
        ):
            if not isinstance(getattr(self, name), cls):
                raise TypeError(f"{name} must be a {cls.__name__}")

    def optimal_mtu_length_m(self, drive: float = 1.0) -> float:
        r"""Muscle–tendon length at which the fibres sit at optimal length in equilibrium.

        At ``l~ = 1`` and zero velocity the tendon carries
        ``f_T = drive * cos(alpha_0)`` (``f_PE(1) = 0``), so
        :math:`l_{MT} = l_{opt} \cos\alpha_0 + l_s (1 + \varepsilon_T(f_T))`.

        Parameters
        ----------
        drive : float, default 1.0
            ``a c``: activation times capacity, in ``[0, 1]``.

        Returns
        -------
        float
            ``l_MT`` [m].
        """
        if not 0.0 <= drive <= 1.0:
            raise ValueError(f"drive must lie in [0, 1], got {drive}")
        ce = self.contractile
        cos_a = math.cos(ce.pennation_opt_rad)
        return ce.l_opt_m * cos_a + self.tendon.l_slack_m * (
            1.0 + self.tendon.strain(drive * cos_a)
        )

    def tendon_force_n(self, l_mtu_m: float, l_f_m: ArrayLike) -> float | NDArray[np.float64]:
        """Tendon force [N] at fibre length(s) ``l_f_m`` for a fixed ``l_mtu_m``."""
        ce = self.contractile
        lt = l_mtu_m - np.asarray(l_f_m, dtype=float) * np.asarray(ce.cos_pennation(l_f_m))
        out = ce.F_max_n * np.asarray(self.tendon.force(lt / self.tendon.l_slack_m - 1.0))
        return _scalar_or_array(out)

    def _check_length(self, l_mtu_m: float) -> float:
        l_mtu = float(l_mtu_m)
        if not (
            math.isfinite(l_mtu) and l_mtu > self.tendon.l_slack_m + self.contractile.thickness_m
        ):
            raise ValueError(
                f"l_mtu_m must exceed the tendon slack length plus the fibre-layer thickness "
                f"({self.tendon.l_slack_m + self.contractile.thickness_m} m), got {l_mtu_m}"
            )
        return l_mtu

    def equilibrium_fibre_length_m(self, l_mtu_m: float, drive: float) -> float:
        r"""Static (zero-velocity) fibre length at a muscle–tendon length.

        Solves :math:`f_T / \cos\alpha = d\, f_L(\tilde l) + f_{PE}(\tilde l)` for
        ``l_f`` by Brent's method (if the tendon is slack with no fibre force, the
        length at which it just becomes slack is returned).

        Parameters
        ----------
        l_mtu_m : float
            Muscle–tendon length [m].
        drive : float
            ``a c`` in ``[0, 1]``.

        Returns
        -------
        float
            Fibre length [m].
        """
        l_mtu = self._check_length(l_mtu_m)
        if not 0.0 <= drive <= 1.0:
            raise ValueError(f"drive must lie in [0, 1], got {drive}")
        ce, pe, te = self.contractile, self.parallel, self.tendon
        h = ce.thickness_m

        def imbalance(lf: float) -> float:
            cos_a = math.sqrt(1.0 - (h / lf) ** 2)
            ln = lf / ce.l_opt_m
            f_t = te.force((l_mtu - lf * cos_a) / te.l_slack_m - 1.0)
            return float(f_t / cos_a - drive * ce.active_force_length(ln) - pe.force(ln))

        lf_slack = math.hypot(l_mtu - te.l_slack_m, h)
        if imbalance(lf_slack) >= 0.0:
            return lf_slack
        lf_lo = max(h * (1.0 + 1e-9), 1e-3 * ce.l_opt_m)
        return brentq(imbalance, lf_lo, lf_slack, xtol=1e-15, rtol=1e-13)


# ---------------------------------------------------------------------------
# isometric simulation
# ---------------------------------------------------------------------------


class IsometricResult(NamedTuple):
    """Output of :func:`simulate_isometric` (arrays at ``time_s``)."""

    time_s: NDArray[np.float64]
    """Output times [s]."""
    excitation: NDArray[np.float64]
    """Neural excitation ``u`` (dimensionless)."""
    activation: NDArray[np.float64]
    """Activation ``a`` (dimensionless)."""
    fibre_length_m: NDArray[np.float64]
    """Fibre length [m]."""
    tendon_force_n: NDArray[np.float64]
    """Tendon (muscle–tendon unit) force [N]."""
    capacity: NDArray[np.float64]
    """Fatigue capacity ``c`` (dimensionless)."""


def simulate_isometric(
    unit: MuscleTendonUnit,
    excitation: StepExcitation,
    *,
    l_mtu_m: float | None = None,
    curves: FatigueCurves | None = None,
    c0: float = 1.0,
    a0: float = 0.0,
    t_end_s: float | None = None,
    dt_out_s: float = 0.001,
    rtol: float = 1e-8,
    atol: float = 1e-11,
) -> IsometricResult:
    """Simulate an isometric contraction: force over time for an excitation pattern.

    State ``(a, l_f, c)``: activation (:class:`ActivationDynamics`), fibre length
    from the damped equilibrium equation (module docstring) and the fatigue capacity
    from :func:`~bayesmuscle.fatigue.capacity.capacity_rate` driven by ``a``. The
    muscle–tendon length is fixed. Each run of constant excitation is integrated
    separately with :func:`scipy.integrate.solve_ivp` (LSODA: the fibre equation is
    stiff at low activation).

    Parameters
    ----------
    unit : MuscleTendonUnit
    excitation : StepExcitation
        From :func:`step_excitation`; the simulation starts at its ``start_s``.
    l_mtu_m : float, optional
        Muscle–tendon length [m]; default ``unit.optimal_mtu_length_m(1.0)``
        (fibres optimal under a fresh maximal isometric contraction).
    curves : FatigueCurves, optional
        Fatigue law; without it the capacity stays at ``c0``.
    c0 : float, default 1.0
        Initial capacity in ``(0, 1]``.
    a0 : float, default 0.0
        Initial activation in ``[0, 1]``; the fibre starts in static equilibrium
        at drive ``a0 * c0``.
    t_end_s : float, optional
        End time [s]; default ``excitation.end_s`` (excitation 0 after it).
    dt_out_s : float, default 0.001
        Output spacing [s].
    rtol, atol : float
        Solver tolerances (``atol`` applies to lengths in m and to ``a``, ``c``).

    Returns
    -------
    IsometricResult
    """
    if not isinstance(unit, MuscleTendonUnit):
        raise TypeError("unit must be a MuscleTendonUnit")
    if not isinstance(excitation, StepExcitation):
        raise TypeError("excitation must be a StepExcitation (see step_excitation)")
    if curves is not None and not isinstance(curves, FatigueCurves):
        raise TypeError("curves must be a FatigueCurves or None")
    if not 0.0 < c0 <= 1.0:
        raise ValueError(f"c0 must lie in (0, 1], got {c0}")
    if not 0.0 <= a0 <= 1.0:
        raise ValueError(f"a0 must lie in [0, 1], got {a0}")
    if not (math.isfinite(dt_out_s) and dt_out_s > 0.0):
        raise ValueError(f"dt_out_s must be positive, got {dt_out_s}")
    l_mtu = unit.optimal_mtu_length_m(1.0) if l_mtu_m is None else unit._check_length(l_mtu_m)
    t0 = excitation.start_s
    t_end = excitation.end_s if t_end_s is None else float(t_end_s)
    if not (math.isfinite(t_end) and t_end > t0):
        raise ValueError(f"t_end_s must be finite and after the start {t0} s, got {t_end_s}")

    ce, pe, te, act = unit.contractile, unit.parallel, unit.tendon, unit.activation
    h, l_opt, l_s = ce.thickness_m, ce.l_opt_m, te.l_slack_m
    v_scale = ce.v_max_lopt_per_s * l_opt
    # the solver may try fibres shorter than the layer is thick: cos(alpha) >= 1e-6 then
    lf_min = h / math.sqrt(1.0 - 1e-12)

    def rhs(_t: float, y: NDArray[np.float64], u: float) -> list[float]:
        a, lf, c = float(y[0]), float(y[1]), float(y[2])
        cos_a = float(ce.cos_pennation(max(lf, lf_min)))
        f_t = float(te.force((l_mtu - lf * cos_a) / l_s - 1.0))
        ln = lf / l_opt
        a_c = min(max(a, 0.0), 1.0)
        drive = a_c * max(c, 0.0) * float(ce.active_force_length(ln))
        v = ce.fibre_velocity(f_t / cos_a, drive, float(pe.force(ln)))
        if curves is None:
            dc = 0.0
        else:
            c_eq, tau = _law(np.array([a_c]), curves)
            dc = -(c - float(c_eq[0])) / float(tau[0])
        return [act.rate(a, u), v * v_scale, dc]

    y = np.array([a0, unit.equilibrium_fibre_length_m(l_mtu, a0 * c0), c0])
    n_out = math.floor((t_end - t0) / dt_out_s + 1e-9) + 1
    out_t = t0 + dt_out_s * np.arange(n_out)
    if out_t[-1] < t_end - 1e-12:
        out_t = np.append(out_t, t_end)
    states = np.empty((out_t.size, 3))
    states[0] = y
    segments = excitation.segments(t_end)
    for ta, tb, u in segments:
        sel = (out_t > ta) & (out_t <= tb)
        sol = solve_ivp(
            rhs,
            (ta, tb),
            y,
            method="LSODA",
            args=(u,),
            rtol=rtol,
            atol=atol,
            dense_output=True,
        )
        if not sol.success:  # pragma: no cover - guarded by the damped model
            raise RuntimeError(f"isometric integration failed at t = {sol.t[-1]} s: {sol.message}")
        if np.any(sel):
            states[sel] = sol.sol(out_t[sel]).T
        y = sol.y[:, -1]
    lf = states[:, 1]
    return IsometricResult(
        time_s=out_t,
        excitation=np.asarray(excitation(out_t), dtype=float),
        activation=states[:, 0],
        fibre_length_m=lf,
        tendon_force_n=np.asarray(unit.tendon_force_n(l_mtu, lf), dtype=float),
        capacity=states[:, 2],
    )
