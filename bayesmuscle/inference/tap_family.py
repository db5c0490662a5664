r"""The tap model family: modes, relaxation, creep and coloured noise, linear parts integrated out.

Model (``docs/physics.md`` sections 1, 5 and 7)
    The free-oscillation window :math:`y_k`, :math:`t_k = k\Delta` (``TapData``), is

    .. math::

        y_k = \underbrace{\operatorname{Re}\!\big(w_1 z_1^k\big)}_{\text{mode 1}}
            + \underbrace{\operatorname{Re}\!\big(w_3 z_3^k\big)}_{\text{mode 3}}
            + \underbrace{a_R\, e^{-\lambda t_k}}_{\text{relaxation}}
            + \underbrace{a_C\, e^{-\kappa t_k}}_{\text{creep}} + c + \varepsilon_k,

    :math:`z_j = e^{(-\alpha_j + i\omega_j)\Delta}` (decay rate :math:`\alpha_j` [1/s],
    damped angular frequency :math:`\omega_j` [rad/s]; :math:`\operatorname{Re}(w z^k) =
    b_{\cos} e^{-\alpha t}\cos\omega t + b_{\sin} e^{-\alpha t}\sin\omega t` with
    :math:`w = b_{\cos} - i b_{\sin}`), offset :math:`c`, and noise either white,
    :math:`\varepsilon_k \sim \mathcal N(0, \sigma^2)`, or stationary AR(1),
    :math:`\varepsilon_k = \rho\,\varepsilon_{k-1} + \eta_k`, :math:`\eta_k \sim
    \mathcal N(0, \sigma^2)`. Which terms are present is a :class:`TapModel`:

    * ``mode3``: ``"no"``; ``"shared"`` (:math:`\alpha_3 = \alpha_1`, the paper's
      string: every mode decays at :math:`d/2M`); ``"own"`` (:math:`\alpha_3` free: the
      exact layer's effective damping :math:`cB/(1+\omega^2B^2)` falls with frequency).
      A centre tap excites odd modes; tensed, :math:`\omega_3/\omega_1 =
      \sqrt{(1+9\Pi_T)/(1+\Pi_T)}` is 1.5-2.9, relaxed it coincides with mode 1.
    * ``relaxation``: the real, non-oscillating root of the exact three-element layer's
      cubic (rate near :math:`1/B`).
    * ``creep``: a slow offset change (probe settling, tissue creep); with the constant
      it spans both :math:`c + a(1 - e^{-\kappa t})` and a decaying offset, and for
      small :math:`\kappa` a linear drift.
    * ``noise``: ``"white"`` or ``"ar1"``.

Nonlinear parameters :math:`\phi` (:attr:`TapModel.names`), proper priors (:class:`FamilyPrior`)
    ``ln_beta``, ``ln_f_hz`` of mode 1 (:class:`~bayesmuscle.inference.tap_data.TapPrior`,
    :math:`\alpha_1 = \beta f`, :math:`\omega_1 = 2\pi f`); ``ln_f3_ratio``
    (:math:`\omega_3/\omega_1`, log-uniform on [1.2, 3.2]: separable from mode 1 and
    up to the string's bound 3 plus damping); ``ln_alpha3_ratio``
    (:math:`\alpha_3/\alpha_1`, log-uniform on [0.25, 2]); ``ln_relaxation_rate_per_s``
    (:math:`\lambda`, log-uniform on [50, 3000] 1/s, at most :math:`1/\Delta`:
    :math:`B` from 0.3 to 20 ms); ``ln_creep_rate_per_s`` (:math:`\kappa`, log-uniform on
    [0.5, 50] 1/s: time constants 20 ms to 2 s, disjoint from the relaxation's);
    ``rho`` (uniform on [-0.5, 0.98]). Every nonlinear prior is proper, so evidences of
    different models compare.

The linear parameters (amplitudes, offset), the g-prior on them and the noise sd are
integrated out in closed form by :mod:`~bayesmuscle.inference.tap_linear`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .tap_data import TapPrior

__all__ = ["FamilyPrior", "TapModel", "family_roots"]

_TWO_PI = 2.0 * math.pi
Mode3 = Literal["no", "shared", "own"]
Noise = Literal["white", "ar1"]


@dataclass(frozen=True)
class TapModel:
    """One member of the tap model family (module docstring).

    Parameters
    ----------
    mode3 : {"no", "shared", "own"}, default "no"
        Third mode absent, with mode 1's decay rate, or with its own.
    relaxation : bool, default False
        The exact layer's real root (a fast exponential).
    creep : bool, default False
        A slow exponential offset change.
    noise : {"white", "ar1"}, default "white"
        Noise model.
    """

    mode3: Mode3 = "no"
    relaxation: bool = False
    creep: bool = False
    noise: Noise = "white"

    def __post_init__(self) -> None:
        if self.mode3 not in ("no", "shared", "own"):
            raise ValueError("mode3 must be 'no', 'shared' or 'own'")
        if self.noise not in ("white", "ar1"):
            raise ValueError("noise must be 'white' or 'ar1'")
        object.__setattr__(self, "relaxation", bool(self.relaxation))
        object.__setattr__(self, "creep", bool(self.creep))

    @property
    def names(self) -> tuple[str, ...]:
        r"""Names of the nonlinear parameters :math:`\phi`, in order."""
        out = ["ln_beta", "ln_f_hz"]
        if self.mode3 != "no":
            out.append("ln_f3_ratio")
        if self.mode3 == "own":
            out.append("ln_alpha3_ratio")
        if self.relaxation:
            out.append("ln_relaxation_rate_per_s")
        if self.creep:
            out.append("ln_creep_rate_per_s")
        if self.noise == "ar1":
            out.append("rho")
        return tuple(out)

    @property
    def dim(self) -> int:
        """Number of nonlinear parameters."""
        return len(self.names)

    @property
    def root_is_complex(self) -> tuple[bool, ...]:
        """One entry per geometric component (without the offset): oscillating or real."""
        return (True,) * (1 + (self.mode3 != "no")) + (False,) * (self.relaxation + self.creep)

    @property
    def n_linear(self) -> int:
        """``p``: linear coefficients under the g-prior (all but the offset)."""
        return sum(2 if c else 1 for c in self.root_is_complex)

    @property
    def linear_names(self) -> tuple[str, ...]:
        """Names of the linear coefficients, offset last [m/s^2]."""
        out = ["b_cos_m_s2", "b_sin_m_s2"]
        if self.mode3 != "no":
            out += ["b3_cos_m_s2", "b3_sin_m_s2"]
        if self.relaxation:
            out.append("relaxation_amplitude_m_s2")
        if self.creep:
            out.append("creep_amplitude_m_s2")
        return (*out, "offset_m_s2")

    @property
    def descriptor(self) -> str:
        """Short description, e.g. ``"modes=1+3,decay3=own,relaxation=no,creep=yes,noise=ar1"``."""
        modes = "modes=1" if self.mode3 == "no" else f"modes=1+3,decay3={self.mode3}"
        yn = {True: "yes", False: "no"}
        rest = f"relaxation={yn[self.relaxation]},creep={yn[self.creep]},noise={self.noise}"
        return f"{modes},{rest}"

    @classmethod
    def from_descriptor(cls, text: str) -> TapModel:
        """Inverse of :attr:`descriptor`."""
        items = dict(part.split("=", 1) for part in text.split(",") if "=" in part)
        mode3 = "no" if items.get("modes", "1") == "1" else items.get("decay3", "shared")
        return cls(
            mode3,  # type: ignore[arg-type]
            items.get("relaxation", "no") == "yes",
            items.get("creep", "no") == "yes",
            items.get("noise", "white"),  # type: ignore[arg-type]
        )

    def replace(self, **changes: Any) -> TapModel:
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class FamilyPrior:
    r"""Proper priors of the nonlinear parameters of every :class:`TapModel` (module docstring).

    Parameters
    ----------
    mode1 : TapPrior
        Decrement and damped frequency of mode 1.
    f3_ratio : (float, float), default (1.2, 3.2)
        Bounds of :math:`\omega_3/\omega_1` (log-uniform).
    alpha3_ratio : (float, float), default (0.25, 2.0)
        Bounds of :math:`\alpha_3/\alpha_1` (log-uniform; ``mode3="own"``).
    relaxation_rate_per_s : (float, float), default (50, 3000)
        Bounds of the relaxation rate :math:`\lambda` [1/s] (log-uniform; capped at
        the sampling rate).
    creep_rate_per_s : (float, float), default (0.5, 50)
        Bounds of the creep rate :math:`\kappa` [1/s] (log-uniform).
    rho : (float, float), default (-0.5, 0.98)
        Bounds of the AR(1) coefficient (uniform).
    """

    mode1: TapPrior = TapPrior()  # noqa: RUF009 (frozen, immutable default)
    f3_ratio: tuple[float, float] = (1.2, 3.2)
    alpha3_ratio: tuple[float, float] = (0.25, 2.0)
    relaxation_rate_per_s: tuple[float, float] = (50.0, 3000.0)
    creep_rate_per_s: tuple[float, float] = (0.5, 50.0)
    rho: tuple[float, float] = (-0.5, 0.98)

    def __post_init__(self) -> None:
        for name in ("f3_ratio", "alpha3_ratio", "relaxation_rate_per_s", "creep_rate_per_s"):
            lo, hi = (float(v) for v in getattr(self, name))
            if not (0 < lo < hi < math.inf):
                raise ValueError(f"{name} bounds must satisfy 0 < low < high")
            object.__setattr__(self, name, (lo, hi))
        lo, hi = (float(v) for v in self.rho)
        if not (-1 < lo < hi < 1):
            raise ValueError("rho bounds must satisfy -1 < low < high < 1")
        object.__setattr__(self, "rho", (lo, hi))

    def bounds(self, model: TapModel, dt_s: float) -> NDArray[np.float64]:
        r"""Box of :math:`\phi` for ``model``, shape ``(2, dim)`` (rows low, high)."""
        lb = self.mode1.log_bounds
        lo, hi = [lb[0, 0], lb[0, 1]], [lb[1, 0], lb[1, 1]]
        logs = []
        if model.mode3 != "no":
            logs.append(self.f3_ratio)
        if model.mode3 == "own":
            logs.append(self.alpha3_ratio)
        if model.relaxation:
            r_lo, r_hi = self.relaxation_rate_per_s
            logs.append((r_lo, max(min(r_hi, 1.0 / dt_s), 1.5 * r_lo)))
        if model.creep:
            logs.append(self.creep_rate_per_s)
        for a, b in logs:
            lo.append(math.log(a))
            hi.append(math.log(b))
        if model.noise == "ar1":
            lo.append(self.rho[0])
            hi.append(self.rho[1])
        return np.array([lo, hi])

    def log_density(self, model: TapModel, phi: ArrayLike, dt_s: float) -> NDArray[np.float64]:
        r"""Normalised log prior density of :math:`\phi`, ``-inf`` outside the box.

        Uniform in every coordinate of :math:`\phi` (log-uniform in the rates and
        ratios) except ``(ln beta, ln f)``, which follow :attr:`mode1`.
        """
        x = np.asarray(phi, dtype=float)
        box = self.bounds(model, dt_s)
        inside = np.all((x >= box[0]) & (x <= box[1]), axis=-1)
        out = self.mode1.log_density_theta(x[..., :2])
        out = out - float(np.sum(np.log(box[1, 2:] - box[0, 2:])))
        return np.where(inside, out, -np.inf)


# ---------------------------------------------------------------------------
# roots and the prewhitened normal equations
# ---------------------------------------------------------------------------


def family_roots(model: TapModel, phi: ArrayLike) -> tuple[NDArray, NDArray]:
    r"""Continuous-time roots :math:`s_j = -\alpha_j + i\omega_j` [1/s] and the AR(1) coefficient.

    Parameters
    ----------
    model : TapModel
    phi : array_like, shape ``(K, dim)``

    Returns
    -------
    s : numpy.ndarray
        Shape ``(K, n_roots)`` complex: mode 1, [mode 3], [relaxation], [creep].
    rho : numpy.ndarray
        Shape ``(K,)`` (zeros for white noise).
    """
    x = np.atleast_2d(np.asarray(phi, dtype=float))
    names = model.names
    f1 = np.exp(x[:, 1])
    alpha1 = np.exp(x[:, 0]) * f1
    omega1 = _TWO_PI * f1
    cols = [-alpha1 + 1j * omega1]
    if model.mode3 != "no":
        omega3 = omega1 * np.exp(x[:, names.index("ln_f3_ratio")])
        alpha3 = alpha1
        if model.mode3 == "own":
            alpha3 = alpha1 * np.exp(x[:, names.index("ln_alpha3_ratio")])
        cols.append(-alpha3 + 1j * omega3)
    if model.relaxation:
        cols.append(-np.exp(x[:, names.index("ln_relaxation_rate_per_s")]) + 0j)
    if model.creep:
        cols.append(-np.exp(x[:, names.index("ln_creep_rate_per_s")]) + 0j)
    rho = x[:, names.index("rho")] if model.noise == "ar1" else np.zeros(x.shape[0])
    return np.stack(cols, axis=1), rho
