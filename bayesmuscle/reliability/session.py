r"""One session's value of a device quantity (F, S, D, R, C) and its uncertainty.

A device export gives, per tap, the frequency ``F_hz`` [Hz], stiffness
``S_n_per_m`` [N/m], decrement ``D``, relaxation time ``R_ms`` [ms] and creep ``C``
(docs/physics.md section 4). A *session value* is what one condition (subject, site,
date) says about one of them: the mean of its taps, their sd and CV, and the
posterior of the condition's true mean.

Model (normal taps, Jeffreys prior)
    The taps of multiscan :math:`j` (of :math:`M`) are
    :math:`y_{jt} = \mu + \eta_j + \varepsilon_{jt}`, :math:`\varepsilon \sim
    N(0, \sigma_w^2)`. The session's value is the mean of its multiscans' true
    values, :math:`\mu + \bar\eta`; the multiscans of one session are what they are
    (their spread between sessions is part of the between-session variance that
    :mod:`bayesmuscle.reliability.variance` estimates from repeated sessions).
    With the prior :math:`p(\mu, \sigma_w) \propto 1/\sigma_w` the posterior of the
    tap-weighted mean is exactly Student-t,
    :math:`\bar y + s_w/\sqrt{n}\; t_{n - M}`, with :math:`s_w^2` the pooled
    within-multiscan variance on :math:`n - M` degrees of freedom (each multiscan
    a single tap: the taps' variance on :math:`n - 1`).

Rounding
    The export rounds each value (F to 0.1 Hz, D to 0.01, ...). Taps that agree to
    the last digit would give :math:`s_w = 0` and a zero-width interval; the
    rounding error, uniform with variance :math:`\Delta^2/12`, is a floor of
    :math:`s_w^2` (Sheppard's correction read as a lower bound).

Within-session variance
    :attr:`SessionValue.within_var` :math:`= s_w^2 / n` is the unbiased estimate of
    the sampling variance of the session mean that the reliability model takes as
    known (each session's own measurement uncertainty, propagated).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._random import RNGLike, as_generator
from ..inference.sampling import Summary

__all__ = [
    "DEFAULT_RESOLUTION",
    "DEVICE_QUANTITIES",
    "SessionValue",
    "session_value",
]

#: The device's own quantities, in the export's order (one vocabulary: these names
#: are the export reader's columns, the JSON keys and the store's quantities).
DEVICE_QUANTITIES = ("F_hz", "S_n_per_m", "D", "R_ms", "C")
#: Rounding step of each quantity in device exports, where the file does not show it.
DEFAULT_RESOLUTION = {"F_hz": 0.1, "S_n_per_m": 1.0, "D": 0.01, "R_ms": 0.1, "C": 0.01}


class SessionValue(NamedTuple):
    r"""One condition's value of one device quantity (module docstring).

    Attributes
    ----------
    quantity : str
        One of :data:`DEVICE_QUANTITIES`.
    n_taps, n_multiscans : int
    mean : float
        Mean of the taps (the device-style value), in the quantity's unit.
    sd : float
        Sample sd of the taps (``nan`` with one tap).
    cv_percent : float
        ``100 * sd / |mean|``.
    scale : float
        Posterior scale :math:`s_w/\sqrt{n}` of the true mean (rounding floor
        included; ``nan`` with one tap).
    dof : float
        Degrees of freedom of the Student-t posterior (0 with one tap).
    """

    quantity: str
    n_taps: int
    n_multiscans: int
    mean: float
    sd: float
    cv_percent: float
    scale: float
    dof: float

    @property
    def within_var(self) -> float:
        """Unbiased estimate of the session mean's sampling variance, :math:`s_w^2/n`."""
        return self.scale**2

    @property
    def posterior_var(self) -> float:
        r"""Variance of the Student-t posterior of the true mean, :math:`s^2\nu/(\nu - 2)`.

        What a comparison of two sessions adds for each (the variance of
        :meth:`draws`); :attr:`within_var` where :math:`\nu \le 2` (no finite
        variance).
        """
        if self.dof > 2:
            return self.scale**2 * self.dof / (self.dof - 2.0)
        return self.within_var

    @property
    def posterior(self) -> Summary:
        """Posterior of the true mean: mean, sd (``nan`` for ``dof <= 2``), 95 % interval.

        The Student-t posterior is symmetric and unimodal, so its 95 % HDI is the
        central interval ``mean ± t_{0.975, dof} scale``.
        """
        from scipy import stats

        if not self.dof > 0:
            return Summary(math.nan, math.nan, math.nan, math.nan)
        half = float(stats.t.ppf(0.975, self.dof)) * self.scale
        sd = self.scale * math.sqrt(self.dof / (self.dof - 2)) if self.dof > 2 else math.nan
        return Summary(self.mean, sd, self.mean - half, self.mean + half)

    def draws(self, n: int, rng: RNGLike = None) -> NDArray[np.float64]:
        """``n`` draws of the posterior of the true mean."""
        gen = as_generator(rng)
        if not self.dof > 0:
            raise ValueError(f"{self.quantity}: one tap has no posterior")
        return self.mean + self.scale * gen.standard_t(self.dof, n)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly: the descriptive values and ``"posterior"`` (a SUMMARY)."""
        return {
            "n_taps": self.n_taps,
            "n_multiscans": self.n_multiscans,
            "mean": self.mean,
            "sd": self.sd,
            "cv_percent": self.cv_percent,
            "posterior": self.posterior.to_dict(),
            "t": {"loc": self.mean, "scale": self.scale, "dof": self.dof},
        }

    @classmethod
    def from_dict(cls, quantity: str, d: dict[str, Any]) -> SessionValue:
        """Inverse of :meth:`to_dict`."""

        def num(x: Any) -> float:
            return math.nan if x is None else float(x)

        t = d["t"]
        return cls(
            quantity,
            int(d["n_taps"]),
            int(d["n_multiscans"]),
            num(d["mean"]),
            num(d["sd"]),
            num(d["cv_percent"]),
            num(t["scale"]),
            num(t["dof"]),
        )


def session_value(
    quantity: str,
    values: ArrayLike,
    multiscan: Sequence[Any] | None = None,
    *,
    resolution: float | None = None,
) -> SessionValue:
    """The :class:`SessionValue` of one condition's taps.

    Parameters
    ----------
    quantity : str
        One of :data:`DEVICE_QUANTITIES`.
    values : array_like
        The taps' values (NaN entries, empty export cells, are left out).
    multiscan : sequence, optional
        The multiscan of each tap (any labels); default: one multiscan.
    resolution : float, optional
        Rounding step of the values; default :data:`DEFAULT_RESOLUTION`.

    Returns
    -------
    SessionValue
    """
    if quantity not in DEVICE_QUANTITIES:
        raise ValueError(f"quantity must be one of {', '.join(DEVICE_QUANTITIES)}")
    y = np.asarray(values, dtype=float).ravel()
    labels = np.asarray(
        [0] * y.size if multiscan is None else [str(m) for m in multiscan], dtype=object
    )
    if labels.size != y.size:
        raise ValueError("multiscan must give one label per value")
    keep = np.isfinite(y)
    y, labels = y[keep], labels[keep]
    n = int(y.size)
    step = float(DEFAULT_RESOLUTION[quantity] if resolution is None else resolution)
    if n == 0:
        nan = math.nan
        return SessionValue(quantity, 0, 0, nan, nan, nan, nan, 0.0)
    _, codes = np.unique(labels, return_inverse=True)
    m = int(codes.max()) + 1
    mean = float(y.mean())
    if n == 1:
        return SessionValue(quantity, 1, 1, mean, math.nan, math.nan, math.nan, 0.0)
    sd = float(y.std(ddof=1))
    if n > m:
        group_mean = np.bincount(codes, weights=y) / np.bincount(codes)
        ss = float(np.sum((y - group_mean[codes]) ** 2))
        dof = float(n - m)
    else:  # every multiscan a single tap
        ss, dof = sd**2 * (n - 1), float(n - 1)
    s2 = max(ss / dof, step**2 / 12.0)
    cv = 100.0 * sd / abs(mean) if mean != 0 else math.nan
    return SessionValue(quantity, n, m, mean, sd, cv, math.sqrt(s2 / n), dof)
