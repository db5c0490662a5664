r"""The seed paper's muscle model: a fibre under tension on a visco-elastic layer.

A muscle is a flexible filament of effective length ``L_m`` fixed at both ends,
under active contraction force ``T_n``, resting on a standard-linear-solid layer of
depth ``H_m`` (``docs/physics.md`` section 1, paper eqs. 2-17). Mode ``j`` of the
vibration equation (9)

.. math:: M V_{tt} + d V_t + k V = T V_{zz}, \qquad V(t, 0) = V(t, L) = 0

is the damped oscillator :math:`M q'' + d q' + (k + j^2 \pi^2 T / L^2) q = 0`, with

* :math:`k = b E_p / H` [N m^-2], :math:`d = b B E_m / H` [N s m^-2],
* :math:`M = m - b B^2 E_m / H` [kg m^-1] (erratum E1: the paper prints ``+``).

The dimensionless complexes (17) are :math:`\Pi_d = d / (2\sqrt{Mk})` and
:math:`\Pi_T = \pi^2 T / (k L^2)`; the first mode's damping ratio is
:math:`n = \Pi_d / \sqrt{1 + \Pi_T}` and its logarithmic decrement is
:math:`\beta = 2\pi n / \sqrt{1 - n^2}` (exact; erratum E2).

Contents
--------
* :class:`MuscleParameters` -- the eight physical parameters, validated, with all
  derived quantities for any mode ``j``.
* :class:`ModeParameters` -- one damped mode ``(omega_n_rad_s, n)``: what a tap
  measures. :class:`MuscleState` -- ``(Pi_d, Pi_T, f0_hz, r_alpha)``, giving the
  relaxed and tensed modes.
* Measurement relations, vectorised, exact by default with the paper's small-beta
  forms (eqs. 18-20) as ``method="paper"``: :func:`n_from_beta`, :func:`beta_from_n`,
  :func:`complexes_from_decrements`, :func:`decrements_from_complexes`.
* :func:`universal_curve` (Fig. 8) and :func:`tension_surface` (Fig. 9).
* :func:`sls_modal_roots` -- exact roots of a mode on the three-element layer (for
  the expansion check behind erratum E1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "Method",
    "ModeParameters",
    "MuscleParameters",
    "MuscleState",
    "beta_from_n",
    "complexes_from_decrements",
    "decrements_from_complexes",
    "n_from_beta",
    "pi_t_from_frequencies",
    "sls_modal_roots",
    "tension_surface",
    "universal_curve",
]

Method = Literal["exact", "paper"]
_TWO_PI = 2.0 * math.pi
_METHODS = ("exact", "paper")


def _check_method(method: str) -> None:
    if method not in _METHODS:
        raise ValueError(f"method must be 'exact' or 'paper', got {method!r}")


def _as_float_array(x: ArrayLike, name: str) -> NDArray[np.float64]:
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a number or an array of numbers") from exc
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {x!r}")
    return arr


def _scalar_or_array(arr: NDArray[np.float64]) -> float | NDArray[np.float64]:
    return float(arr) if arr.ndim == 0 else arr


# ---------------------------------------------------------------------------
# Measurement relations (docs/physics.md section 2)
# ---------------------------------------------------------------------------


def n_from_beta(beta: ArrayLike, method: Method = "exact") -> float | NDArray[np.float64]:
    r"""Damping ratio from the logarithmic decrement over one damped period.

    Parameters
    ----------
    beta : float or array_like
        Logarithmic decrement ``ln(A_k / A_{k+1})`` (dimensionless, > 0).
    method : {"exact", "paper"}
        ``"exact"``: :math:`n = \beta / \sqrt{4\pi^2 + \beta^2}` (docs/physics.md
        section 2; erratum E2 corrects the paper's eq. 15). ``"paper"``: the
        small-beta form :math:`n = \beta / (2\pi)` of eq. (16), valid for
        ``beta << 1`` only.

    Returns
    -------
    float or numpy.ndarray
        Damping ratio ``n`` (dimensionless); exact values lie in (0, 1).
    """
    _check_method(method)
    b = _as_float_array(beta, "beta")
    if np.any(b <= 0):
        raise ValueError("beta must be positive")
    n = b / _TWO_PI if method == "paper" else b / np.sqrt(_TWO_PI**2 + b**2)
    return _scalar_or_array(n)


def beta_from_n(n: ArrayLike, method: Method = "exact") -> float | NDArray[np.float64]:
    r"""Logarithmic decrement over one damped period from the damping ratio.

    Parameters
    ----------
    n : float or array_like
        Damping ratio (dimensionless), ``0 < n < 1`` for an oscillation.
    method : {"exact", "paper"}
        ``"exact"``: :math:`\beta = 2\pi n / \sqrt{1 - n^2}` (from eq. 14: the
        envelope ``exp(-n tau)`` over the damped period ``2 pi / sqrt(1 - n^2)``).
        ``"paper"``: :math:`\beta = 2\pi n` (eq. 16).

    Returns
    -------
    float or numpy.ndarray
        Logarithmic decrement ``beta`` (dimensionless).
    """
    _check_method(method)
    x = _as_float_array(n, "n")
    if np.any(x <= 0):
        raise ValueError("n must be positive")
    if method == "paper":
        return _scalar_or_array(_TWO_PI * x)
    if np.any(x >= 1):
        raise ValueError("n must be < 1: an overdamped mode (n >= 1) does not oscillate")
    return _scalar_or_array(_TWO_PI * x / np.sqrt(1.0 - x**2))


def complexes_from_decrements(
    beta_0: ArrayLike, beta: ArrayLike, method: Method = "exact"
) -> tuple[float | NDArray[np.float64], float | NDArray[np.float64]]:
    r"""Muscle-state complexes ``(Pi_d, Pi_T)`` from relaxed and tensed decrements.

    Parameters
    ----------
    beta_0 : float or array_like
        Logarithmic decrement of the relaxed muscle (``Pi_T = 0``), dimensionless.
    beta : float or array_like
        Logarithmic decrement of the tensed muscle, dimensionless. Broadcast
        against ``beta_0``.
    method : {"exact", "paper"}
        ``"exact"`` (default): :math:`\Pi_d = n_0`, :math:`\Pi_T = n_0^2/n^2 - 1`
        with :math:`n = \beta/\sqrt{4\pi^2+\beta^2}` (docs/physics.md section 2).
        ``"paper"``: eqs. (19), (20): :math:`\Pi_d = \beta_0/(2\pi)`,
        :math:`\Pi_T = \beta_0^2/\beta^2 - 1` (first order in beta, erratum E4).

    Returns
    -------
    Pi_d, Pi_T : float or numpy.ndarray
        Dimensionless damping and tension complexes (17). ``Pi_T`` is negative if
        the tensed decrement exceeds the relaxed one (no physical tension); it is
        returned as computed so that estimators stay unbiased.
    """
    n0 = np.asarray(n_from_beta(beta_0, method))
    n = np.asarray(n_from_beta(beta, method))
    return _scalar_or_array(n0 + 0.0 * n), _scalar_or_array(n0**2 / n**2 - 1.0)


def decrements_from_complexes(
    Pi_d: ArrayLike, Pi_T: ArrayLike, method: Method = "exact"
) -> tuple[float | NDArray[np.float64], float | NDArray[np.float64]]:
    r"""Relaxed and tensed decrements ``(beta_0, beta)`` from ``(Pi_d, Pi_T)``.

    The inverse of :func:`complexes_from_decrements`.

    Parameters
    ----------
    Pi_d : float or array_like
        Damping complex, dimensionless, ``0 < Pi_d < 1`` for ``method="exact"``.
    Pi_T : float or array_like
        Tension complex, dimensionless, ``Pi_T > -1``.
    method : {"exact", "paper"}
        ``"exact"``: :math:`n = \Pi_d/\sqrt{1+\Pi_T}` (eq. 17) and
        :math:`\beta = 2\pi n/\sqrt{1-n^2}`. ``"paper"``: eq. (18),
        :math:`\beta = 2\pi\Pi_d/\sqrt{1+\Pi_T}`.

    Returns
    -------
    beta_0, beta : float or numpy.ndarray
        Relaxed and tensed logarithmic decrements (dimensionless).
    """
    pd = _as_float_array(Pi_d, "Pi_d")
    pt = _as_float_array(Pi_T, "Pi_T")
    if np.any(pt <= -1):
        raise ValueError("Pi_T must be > -1")
    n = pd / np.sqrt(1.0 + pt)
    return beta_from_n(pd + 0.0 * n, method), beta_from_n(n, method)


def pi_t_from_frequencies(
    f0_hz: ArrayLike, f_hz: ArrayLike, n_0: ArrayLike, n: ArrayLike
) -> float | NDArray[np.float64]:
    r"""Tension complex from damped frequencies and damping ratios of both states.

    Tension adds stiffness and leaves ``k`` and ``M`` unchanged, so
    :math:`\omega_n^2 = \omega_0^2 (1 + \Pi_T)` and (docs/physics.md section 2)

    .. math:: 1 + \Pi_T = (f / f_0)^2 (1 - n_0^2) / (1 - n^2).

    Parameters
    ----------
    f0_hz, f_hz : float or array_like
        Damped frequencies of the relaxed and tensed muscle [Hz].
    n_0, n : float or array_like
        Damping ratios of the relaxed and tensed muscle (dimensionless, in (0, 1)).

    Returns
    -------
    float or numpy.ndarray
        ``Pi_T`` (dimensionless).
    """
    f0 = _as_float_array(f0_hz, "f0_hz")
    f = _as_float_array(f_hz, "f_hz")
    a0 = _as_float_array(n_0, "n_0")
    a = _as_float_array(n, "n")
    if np.any(f0 <= 0) or np.any(f <= 0):
        raise ValueError("frequencies must be positive")
    if np.any((a0 <= 0) | (a0 >= 1) | (a <= 0) | (a >= 1)):
        raise ValueError("damping ratios must lie in (0, 1)")
    return _scalar_or_array((f / f0) ** 2 * (1.0 - a0**2) / (1.0 - a**2) - 1.0)


# ---------------------------------------------------------------------------
# Figures 8 and 9
# ---------------------------------------------------------------------------


def universal_curve(
    x: ArrayLike, beta_0: ArrayLike | None = None, method: Method = "exact"
) -> float | NDArray[np.float64]:
    r"""The universal curve ``Pi_T(x)``, ``x = beta / beta_0`` (paper Fig. 8).

    Parameters
    ----------
    x : float or array_like
        Decrement ratio tensed / relaxed (dimensionless, > 0).
    beta_0 : float or array_like, optional
        Relaxed decrement. Required for ``method="exact"``: the exact curve is
        :math:`\Pi_T = (4\pi^2 + x^2\beta_0^2) / (x^2 (4\pi^2 + \beta_0^2)) - 1`,
        which depends on ``beta_0`` and tends to the paper's curve as
        ``beta_0 -> 0``. Ignored for ``method="paper"``.
    method : {"exact", "paper"}
        ``"paper"``: eq. (20), :math:`\Pi_T = 1/x^2 - 1`, the same for all muscles.

    Returns
    -------
    float or numpy.ndarray
        ``Pi_T`` (dimensionless), broadcast over ``x`` and ``beta_0``.
    """
    _check_method(method)
    xr = _as_float_array(x, "x")
    if np.any(xr <= 0):
        raise ValueError("x must be positive")
    if method == "paper":
        return _scalar_or_array(1.0 / xr**2 - 1.0)
    if beta_0 is None:
        raise ValueError(
            "the exact universal curve depends on beta_0: pass beta_0, "
            "or method='paper' for the small-beta curve of eq. (20)"
        )
    b0 = _as_float_array(beta_0, "beta_0")
    _, pi_t = complexes_from_decrements(b0, xr * b0, "exact")
    return pi_t


def tension_surface(k_n_m2: ArrayLike, L_m: ArrayLike, Pi_T: float) -> float | NDArray[np.float64]:
    r"""Active tension on the surface of constant ``Pi_T`` (paper Fig. 9).

    Implements eq. (17) solved for T: :math:`T = \Pi_T k L^2 / \pi^2`.

    Parameters
    ----------
    k_n_m2 : float or array_like
        Layer stiffness ``k = b E_p / H`` [N m^-2].
    L_m : float or array_like
        Effective fibre length [m]. Broadcast against ``k_n_m2`` (pass
        ``numpy.meshgrid`` outputs for a surface).
    Pi_T : float
        Tension complex (dimensionless, >= 0).

    Returns
    -------
    float or numpy.ndarray
        Active contraction force ``T`` [N].
    """
    k = _as_float_array(k_n_m2, "k_n_m2")
    length = _as_float_array(L_m, "L_m")
    if np.any(k <= 0) or np.any(length <= 0):
        raise ValueError("k_n_m2 and L_m must be positive")
    if not (math.isfinite(Pi_T) and Pi_T >= 0):
        raise ValueError("Pi_T must be finite and >= 0")
    return _scalar_or_array(Pi_T * k * length**2 / math.pi**2)


# ---------------------------------------------------------------------------
# One damped mode and the two-state muscle
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ModeParameters:
    r"""One damped modal oscillator: what a single tap measures.

    The mode obeys :math:`\ddot q + 2 n \omega_n \dot q + \omega_n^2 q = 0`
    (eq. 13 in physical time ``t = T_* tau``, ``omega_n = 1 / T_*``).

    Parameters
    ----------
    omega_n_rad_s : float
        Undamped natural angular frequency ``omega_n = 1/T_*`` [rad/s].
    n : float
        Damping ratio (dimensionless), ``0 < n < 1``.
    """

    omega_n_rad_s: float
    n: float

    def __post_init__(self) -> None:
        for name in ("omega_n_rad_s", "n"):
            value = getattr(self, name)
            if not isinstance(value, int | float | np.floating | np.integer):
                raise TypeError(f"{name} must be a real number, got {type(value).__name__}")
            object.__setattr__(self, name, float(value))
        if not (math.isfinite(self.omega_n_rad_s) and self.omega_n_rad_s > 0):
            raise ValueError(f"omega_n_rad_s must be positive, got {self.omega_n_rad_s}")
        if not (0.0 < self.n < 1.0):
            raise ValueError(f"damping ratio n must lie in (0, 1), got {self.n}")

    @classmethod
    def from_decrement(cls, beta: float, f_hz: float) -> ModeParameters:
        """Mode from its logarithmic decrement and damped frequency ``f_hz`` [Hz]."""
        n = float(n_from_beta(beta))
        if not (math.isfinite(f_hz) and f_hz > 0):
            raise ValueError(f"f_hz must be positive, got {f_hz}")
        return cls(_TWO_PI * f_hz / math.sqrt(1.0 - n * n), n)

    @property
    def T_star_s(self) -> float:
        r"""Time scale :math:`T_* = 1/\omega_n` [s] (eq. 12)."""
        return 1.0 / self.omega_n_rad_s

    @property
    def alpha_per_s(self) -> float:
        r"""Envelope decay rate :math:`\alpha = n \omega_n = d / (2M)` [1/s]."""
        return self.n * self.omega_n_rad_s

    @property
    def omega_d_rad_s(self) -> float:
        r"""Damped angular frequency :math:`\omega_n \sqrt{1 - n^2}` [rad/s]."""
        return self.omega_n_rad_s * math.sqrt(1.0 - self.n**2)

    @property
    def f_hz(self) -> float:
        r"""Damped frequency :math:`\omega_d / 2\pi` [Hz] (what a device reports as F)."""
        return self.omega_d_rad_s / _TWO_PI

    @property
    def period_s(self) -> float:
        r"""Damped period :math:`T_1 = 2\pi T_* / \sqrt{1 - n^2}` [s]."""
        return _TWO_PI / self.omega_d_rad_s

    @property
    def beta(self) -> float:
        """Logarithmic decrement over one damped period (dimensionless, exact)."""
        return float(beta_from_n(self.n))


@dataclass(frozen=True)
class MuscleState:
    r"""A muscle's state in the dimensionless complexes, with its frequency scale.

    Parameters
    ----------
    Pi_d : float
        Damping complex :math:`d / (2\sqrt{Mk})`, the relaxed damping ratio
        ``n_0`` (dimensionless, in (0, 1)).
    Pi_T : float
        Tension complex :math:`\pi^2 T / (k L^2)` of the tensed state
        (dimensionless, > -1; 0 means relaxed).
    f0_hz : float
        Damped frequency of the *relaxed* muscle [Hz] (the device's F at rest).
    r_alpha : float, default 1.0
        Decay-rate ratio :math:`\alpha_{tensed} / \alpha_{relaxed}`. The paper's
        model has ``r_alpha = 1`` (alpha = d / 2M in both states); other values
        describe muscles whose damping also changes with contraction.

    Notes
    -----
    Relaxed: :math:`n_0 = \Pi_d`, :math:`\omega_0 = 2\pi f_0 / \sqrt{1 - n_0^2}`.
    Tensed: :math:`\omega_n = \omega_0 \sqrt{1 + \Pi_T}` (tension adds stiffness,
    ``k`` and ``M`` unchanged) and :math:`n = r_\alpha \Pi_d / \sqrt{1 + \Pi_T}`
    (eq. 17 when ``r_alpha = 1``).
    """

    Pi_d: float
    Pi_T: float
    f0_hz: float
    r_alpha: float = 1.0

    def __post_init__(self) -> None:
        for name in ("Pi_d", "Pi_T", "f0_hz", "r_alpha"):
            object.__setattr__(self, name, float(getattr(self, name)))
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite")
        if not (0.0 < self.Pi_d < 1.0):
            raise ValueError(f"Pi_d must lie in (0, 1), got {self.Pi_d}")
        if self.Pi_T <= -1.0:
            raise ValueError(f"Pi_T must be > -1, got {self.Pi_T}")
        if self.f0_hz <= 0:
            raise ValueError(f"f0_hz must be positive, got {self.f0_hz}")
        if self.r_alpha <= 0:
            raise ValueError(f"r_alpha must be positive, got {self.r_alpha}")
        if self.r_alpha * self.Pi_d / math.sqrt(1.0 + self.Pi_T) >= 1.0:
            raise ValueError("the tensed mode would be overdamped (n >= 1)")

    @property
    def relaxed(self) -> ModeParameters:
        """The relaxed muscle's first mode (``Pi_T = 0``)."""
        omega_0 = _TWO_PI * self.f0_hz / math.sqrt(1.0 - self.Pi_d**2)
        return ModeParameters(omega_0, self.Pi_d)

    @property
    def tensed(self) -> ModeParameters:
        """The tensed muscle's first mode."""
        omega_0 = self.relaxed.omega_n_rad_s
        s = math.sqrt(1.0 + self.Pi_T)
        return ModeParameters(omega_0 * s, self.r_alpha * self.Pi_d / s)

    def mode(self, j: int = 1, *, tensed: bool = True) -> ModeParameters:
        r"""Mode ``j`` of the tensed (or relaxed) muscle.

        All modes decay at the state's alpha; their natural frequencies are
        :math:`\omega_j = \omega_0 \sqrt{1 + j^2 \Pi_T}` (mode equation of
        docs/physics.md section 1 divided by ``M``, with ``Pi_T = 0`` when relaxed).
        """
        _check_mode(j)
        base = self.tensed if tensed else self.relaxed
        pi_t = self.Pi_T if tensed else 0.0
        omega_j = self.relaxed.omega_n_rad_s * math.sqrt(1.0 + j * j * pi_t)
        n_j = base.alpha_per_s / omega_j
        if n_j >= 1.0:
            raise ValueError(f"mode {j} is overdamped (n = {n_j:.3g})")
        return ModeParameters(omega_j, n_j)

    @property
    def Pi_T_decrement(self) -> float:
        """``Pi_T`` as the decrement recipe would infer it: :math:`n_0^2/n^2 - 1`.

        Equals :attr:`Pi_T` when ``r_alpha = 1``.
        """
        return self.relaxed.n**2 / self.tensed.n**2 - 1.0


# ---------------------------------------------------------------------------
# Physical parameters
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class MuscleParameters:
    """The eight physical parameters of the paper's model (section III).

    Parameters
    ----------
    m_kg_m : float
        Reduced running mass of the layer, ``m = rho a H / 3`` [kg/m] (eq. 3).
    b_m : float
        Effective width on which the layer acts on the filament [m] (eq. 5).
    B_s : float
        Time constant of the layer, ``eta = B E_m`` [s].
    H_m : float
        Effective depth of the vibrating layer [m].
    T_n : float
        Active contraction force of the fibres [N] (>= 0; 0 = relaxed).
    E_p_pa : float
        Elastic modulus of the parallel spring of the three-element layer [Pa].
    E_m_pa : float
        Elastic modulus of the series (Maxwell) spring [Pa].
    L_m : float
        Effective fibre length between the fixed ends [m].

    Notes
    -----
    Derived coefficients of eq. (9), with erratum E1 applied:
    :math:`k = bE_p/H`, :math:`d = bBE_m/H`, :math:`M = m - bB^2E_m/H`. ``M`` must
    be positive, i.e. the layer's viscous time constant small enough for the
    second-order expansion (8) to describe it; otherwise ``ValueError``.
    """

    m_kg_m: float
    b_m: float
    B_s: float
    H_m: float
    T_n: float
    E_p_pa: float
    E_m_pa: float
    L_m: float

    def __post_init__(self) -> None:
        for name in ("m_kg_m", "b_m", "B_s", "H_m", "T_n", "E_p_pa", "E_m_pa", "L_m"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(
                value, int | float | np.floating | np.integer
            ):
                raise TypeError(f"{name} must be a real number, got {type(value).__name__}")
            value = float(value)
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value}")
            if name == "T_n":
                if value < 0:
                    raise ValueError(f"T_n must be >= 0 (a contraction force), got {value}")
            elif value <= 0:
                raise ValueError(f"{name} must be positive, got {value}")
            object.__setattr__(self, name, value)
        if self.M_kg_m <= 0:
            raise ValueError(
                "M = m - b B^2 E_m / H must be positive: the layer's time constant B_s "
                f"is too large for the expansion (8) (M = {self.M_kg_m:.3g} kg/m)"
            )

    @classmethod
    def from_layer(
        cls,
        rho_kg_m3: float,
        a_m: float,
        *,
        b_m: float,
        B_s: float,
        H_m: float,
        T_n: float,
        E_p_pa: float,
        E_m_pa: float,
        L_m: float,
    ) -> MuscleParameters:
        """Build parameters from the layer density and width, ``m = rho a H / 3`` (eq. 3).

        Parameters
        ----------
        rho_kg_m3 : float
            Density of the layer [kg/m^3].
        a_m : float
            Width of the layer [m].
        b_m, B_s, H_m, T_n, E_p_pa, E_m_pa, L_m : float
            As in the class.
        """
        if not (rho_kg_m3 > 0 and a_m > 0 and H_m > 0):
            raise ValueError("rho_kg_m3, a_m and H_m must be positive")
        return cls(rho_kg_m3 * a_m * H_m / 3.0, b_m, B_s, H_m, T_n, E_p_pa, E_m_pa, L_m)

    def with_tension(self, T_n: float) -> MuscleParameters:
        """The same muscle at another active tension ``T_n`` [N]."""
        return MuscleParameters(
            self.m_kg_m,
            self.b_m,
            self.B_s,
            self.H_m,
            T_n,
            self.E_p_pa,
            self.E_m_pa,
            self.L_m,
        )

    # coefficients of eq. (9) ------------------------------------------------
    @property
    def k_n_m2(self) -> float:
        """Layer stiffness :math:`k = b E_p / H` [N m^-2]."""
        return self.b_m * self.E_p_pa / self.H_m

    @property
    def d_n_s_m2(self) -> float:
        """Layer damping :math:`d = b B E_m / H` [N s m^-2]."""
        return self.b_m * self.B_s * self.E_m_pa / self.H_m

    @property
    def M_kg_m(self) -> float:
        """Effective running mass :math:`M = m - b B^2 E_m / H` [kg/m] (erratum E1)."""
        return self.m_kg_m - self.b_m * self.B_s**2 * self.E_m_pa / self.H_m

    def modal_stiffness_n_m2(self, j: int = 1) -> float:
        r"""Modal stiffness :math:`k + j^2\pi^2 T / L^2` [N m^-2] of mode ``j``."""
        _check_mode(j)
        return self.k_n_m2 + j**2 * math.pi**2 * self.T_n / self.L_m**2

    # per-mode quantities ----------------------------------------------------
    def T_star_s(self, j: int = 1) -> float:
        r"""Time scale :math:`T_* = \sqrt{M / (k + j^2\pi^2T/L^2)}` [s] (eq. 12)."""
        return math.sqrt(self.M_kg_m / self.modal_stiffness_n_m2(j))

    def omega_n_rad_s(self, j: int = 1) -> float:
        """Undamped natural angular frequency :math:`1/T_*` of mode ``j`` [rad/s]."""
        return 1.0 / self.T_star_s(j)

    @property
    def alpha_per_s(self) -> float:
        r"""Envelope decay rate :math:`\alpha = d / (2M)` [1/s], the same for all modes."""
        return self.d_n_s_m2 / (2.0 * self.M_kg_m)

    def n(self, j: int = 1) -> float:
        r"""Damping ratio :math:`n = d / (2\sqrt{M(k + j^2\pi^2T/L^2)})` (eq. 13)."""
        return self.d_n_s_m2 / (2.0 * math.sqrt(self.M_kg_m * self.modal_stiffness_n_m2(j)))

    def mode(self, j: int = 1) -> ModeParameters:
        """Mode ``j`` as a :class:`ModeParameters` (raises if overdamped)."""
        n = self.n(j)
        if n >= 1.0:
            raise ValueError(f"mode {j} is overdamped (n = {n:.3g} >= 1): it does not oscillate")
        return ModeParameters(self.omega_n_rad_s(j), n)

    def omega_d_rad_s(self, j: int = 1) -> float:
        """Damped angular frequency of mode ``j`` [rad/s]."""
        return self.mode(j).omega_d_rad_s

    def f_hz(self, j: int = 1) -> float:
        """Damped frequency of mode ``j`` [Hz]."""
        return self.mode(j).f_hz

    def period_s(self, j: int = 1) -> float:
        r"""Damped period :math:`T_1 = 2\pi T_*/\sqrt{1-n^2}` of mode ``j`` [s]."""
        return self.mode(j).period_s

    def beta(self, j: int = 1) -> float:
        """Logarithmic decrement of mode ``j`` (dimensionless, exact relation)."""
        return self.mode(j).beta

    # dimensionless complexes (17) ----------------------------------------------
    @property
    def Pi_d(self) -> float:
        r"""Damping complex :math:`\Pi_d = d / (2\sqrt{Mk})` (eq. 17)."""
        return self.d_n_s_m2 / (2.0 * math.sqrt(self.M_kg_m * self.k_n_m2))

    @property
    def Pi_T(self) -> float:
        r"""Tension complex :math:`\Pi_T = \pi^2 T / (k L^2)` (eq. 17)."""
        return math.pi**2 * self.T_n / (self.k_n_m2 * self.L_m**2)

    def state(self) -> MuscleState:
        """The complexes with the relaxed damped frequency, as a :class:`MuscleState`."""
        return MuscleState(self.Pi_d, self.Pi_T, self.with_tension(0.0).f_hz(1))


def _check_mode(j: int) -> None:
    if isinstance(j, bool) or not isinstance(j, int | np.integer) or j < 1:
        raise ValueError(f"mode number j must be a positive integer, got {j!r}")


def sls_modal_roots(
    params: MuscleParameters, j: int = 1, *, expansion: Literal["exact", "E1", "paper"] = "exact"
) -> NDArray[np.complex128]:
    r"""Characteristic roots of mode ``j`` on the three-element (SLS) layer.

    With the full standard-linear-solid law (6),
    :math:`B\dot\sigma + \sigma = (E_p + E_m) B \dot\varepsilon + E_p \varepsilon`,
    the mode's characteristic equation is the cubic

    .. math:: m B s^3 + m s^2 + (K B + d) s + K = 0, \qquad K = k + j^2\pi^2T/L^2,

    (one slow real root from the layer's relaxation and, for a muscle, a complex
    pair ``-alpha +- i omega_d``). The second-order expansion (8) replaces it by
    :math:`M s^2 + d s + K = 0`.

    Parameters
    ----------
    params : MuscleParameters
        The muscle.
    j : int, default 1
        Mode number.
    expansion : {"exact", "E1", "paper"}
        ``"exact"``: the roots of the cubic. ``"E1"``: the quadratic with the
        corrected mass :math:`M = m - bB^2E_m/H`. ``"paper"``: the quadratic with the
        paper's printed :math:`M = m + bB^2E_m/H` (for showing erratum E1).

    Returns
    -------
    numpy.ndarray of complex
        Roots [1/s] sorted by decreasing imaginary part (the oscillatory root with
        positive frequency first).
    """
    _check_mode(j)
    K = params.modal_stiffness_n_m2(j)
    m, B, d = params.m_kg_m, params.B_s, params.d_n_s_m2
    if expansion == "exact":
        roots = np.roots([m * B, m, K * B + d, K])
    elif expansion in ("E1", "paper"):
        sign = -1.0 if expansion == "E1" else 1.0
        roots = np.roots([m + sign * d * B, d, K])
    else:
        raise ValueError(f"expansion must be 'exact', 'E1' or 'paper', got {expansion!r}")
    return roots[np.argsort(-roots.imag)].astype(np.complex128)
