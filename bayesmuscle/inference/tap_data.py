r"""The data and the prior of one tap: the window analysed and the box of ``(beta, f)``.

:class:`TapData` is the free-oscillation window of a tap with what every tap likelihood
precomputes (the blocked layout of the samples for exact sums
:math:`\sum_k y_k z^k`, sums of squares, the lag-1 product, the end samples);
:class:`TapPrior` is the prior on the first mode's decrement and damped frequency
(``docs/physics.md`` sections 1 and 5). Both are shared by the one-mode posterior
(:mod:`bayesmuscle.inference.tap`) and the tap model family
(:mod:`bayesmuscle.inference.tap_family`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._random import RNGLike, as_generator
from ..errors import InputError
from ..recording import MAX_FREQUENCY_HZ, MIN_FREQUENCY_HZ, Recording, check_tap

__all__ = ["TapData", "TapPrior", "block_powers", "tap_window"]

_TWO_PI = 2.0 * math.pi

# ---------------------------------------------------------------------------
# prior
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class TapPrior:
    r"""Prior on the decrement and the damped frequency of one tap.

    Independent on the box ``beta`` x ``f_hz``, log-uniform
    (:math:`p(\beta, f) = 1/(\beta f \ln(\beta_1/\beta_0)\ln(f_1/f_0))`) or uniform.
    See the module docstring for the choice.

    Parameters
    ----------
    beta : (float, float), default (0.1, 3.0)
        Bounds of the logarithmic decrement (dimensionless), ``0 < low < high``.
    f_hz : (float, float), default (6.0, 60.0)
        Bounds of the damped frequency [Hz], ``0 < low < high``.
    shape : {"log-uniform", "uniform"}, default "log-uniform"
        Density within the box.
    """

    beta: tuple[float, float] = (0.1, 3.0)
    f_hz: tuple[float, float] = (MIN_FREQUENCY_HZ, MAX_FREQUENCY_HZ)
    shape: Literal["log-uniform", "uniform"] = "log-uniform"

    def __post_init__(self) -> None:
        for name in ("beta", "f_hz"):
            value = getattr(self, name)
            try:
                lo, hi = (float(v) for v in value)
            except (TypeError, ValueError):
                raise ValueError(f"{name} must be a pair (low, high)") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
                raise ValueError(f"{name} bounds must satisfy 0 < low < high, got {value}")
            object.__setattr__(self, name, (lo, hi))
        if self.shape not in ("log-uniform", "uniform"):
            raise ValueError("shape must be 'log-uniform' or 'uniform'")

    @property
    def log_bounds(self) -> NDArray[np.float64]:
        r"""Bounds of :math:`\theta = (\ln\beta, \ln f)`, shape ``(2, 2)`` (rows low, high)."""
        return np.log(np.array([[self.beta[0], self.f_hz[0]], [self.beta[1], self.f_hz[1]]]))

    def log_density_theta(self, theta: ArrayLike) -> NDArray[np.float64]:
        r"""Normalised log prior density of :math:`\theta = (\ln\beta, \ln f)`.

        Parameters
        ----------
        theta : array_like, shape ``(..., 2)``

        Returns
        -------
        numpy.ndarray
            ``log p(theta)``, shape ``(...)``; ``-inf`` outside the box. Uniform shape:
            :math:`\ln\beta + \ln f - \ln(\Delta\beta\,\Delta f)` (the Jacobian).
        """
        th = np.asarray(theta, dtype=float)
        lb = self.log_bounds
        inside = np.all((th >= lb[0]) & (th <= lb[1]), axis=-1)
        if self.shape == "log-uniform":
            val = -math.log(lb[1, 0] - lb[0, 0]) - math.log(lb[1, 1] - lb[0, 1])
            dens = np.full(th.shape[:-1], val)
        else:
            area = (self.beta[1] - self.beta[0]) * (self.f_hz[1] - self.f_hz[0])
            dens = th[..., 0] + th[..., 1] - math.log(area)
        return np.where(inside, dens, -np.inf)

    def log_density(self, beta: ArrayLike, f_hz: ArrayLike) -> NDArray[np.float64]:
        """Normalised log prior density of ``(beta, f_hz)`` [1/Hz]; ``-inf`` outside."""
        b = np.asarray(beta, dtype=float)
        f = np.asarray(f_hz, dtype=float)
        inside = (b >= self.beta[0]) & (b <= self.beta[1]) & (f >= self.f_hz[0])
        inside &= f <= self.f_hz[1]
        with np.errstate(divide="ignore", invalid="ignore"):
            th = np.stack([np.log(np.where(inside, b, 1.0)), np.log(np.where(inside, f, 1.0))], -1)
            out = self.log_density_theta(th) - th[..., 0] - th[..., 1]
        return np.where(inside, out, -np.inf)

    def sample(
        self, size: int | tuple[int, ...] = (), rng: RNGLike = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Draw ``(beta, f_hz)`` from the prior (for simulation-based calibration).

        Parameters
        ----------
        size : int or tuple of int
        rng : numpy.random.Generator, int or None

        Returns
        -------
        beta, f_hz : numpy.ndarray
        """
        gen = as_generator(rng)
        shape = (size,) if isinstance(size, int | np.integer) else tuple(size)
        u = gen.random((*shape, 2))
        out = []
        for j, (lo, hi) in enumerate((self.beta, self.f_hz)):
            if self.shape == "log-uniform":
                out.append(lo * (hi / lo) ** u[..., j])
            else:
                out.append(lo + (hi - lo) * u[..., j])
        return out[0], out[1]

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict."""
        return {"beta": list(self.beta), "f_hz": list(self.f_hz), "shape": self.shape}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TapPrior:
        """Inverse of :meth:`to_dict`."""
        return cls(tuple(d["beta"]), tuple(d["f_hz"]), d.get("shape", "log-uniform"))


# ---------------------------------------------------------------------------
# the likelihood core (pure functions; reused by hierarchical models)
# ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class TapData:
    r"""The free-oscillation window of one tap, with what the likelihood precomputes.

    Build it with :meth:`from_recording` (or from raw arrays with :meth:`from_arrays`).

    Parameters
    ----------
    acceleration_m_s2 : numpy.ndarray
        Window samples ``y_k`` [m/s^2] (read-only).
    dt_s : float
        Sampling interval [s].
    t_start_s : float
        Time of the window's first sample from the tap's onset [s] (model time
        ``t_k = k dt_s`` counts from it).
    source : str or None
        Where the data came from.
    block : numpy.ndarray
        ``y`` zero-padded and reshaped to ``(J, B)`` for the blocked data term,
        stored transposed ``(B, J)`` as complex for the matrix product.
    yy, y_sum : float
        :math:`\sum y_k^2` [m^2/s^4] and :math:`\sum y_k` [m/s^2].
    y_lag1 : float
        :math:`\sum_{k<N-1} y_k y_{k+1}` [m^2/s^4] (for the AR(1) noise model).
    """

    acceleration_m_s2: NDArray[np.float64]
    dt_s: float
    t_start_s: float
    source: str | None
    block: NDArray[np.complex128]
    yy: float
    y_sum: float
    y_lag1: float = 0.0

    @classmethod
    def from_arrays(
        cls,
        acceleration_m_s2: ArrayLike,
        dt_s: float,
        t_start_s: float = 0.0,
        source: str | None = None,
    ) -> TapData:
        """Precompute from window samples [m/s^2] and the sampling interval [s]."""
        y = np.array(acceleration_m_s2, dtype=float)
        if y.ndim != 1 or y.size < 8 or not np.all(np.isfinite(y)):
            raise ValueError("need a 1-D finite window of at least 8 samples")
        if not (dt_s > 0 and math.isfinite(dt_s)):
            raise ValueError("dt_s must be positive")
        n = y.size
        b = max(1, math.ceil(math.sqrt(n)))
        j = -(-n // b)
        blk = np.zeros(j * b, dtype=complex)
        blk[:n] = y
        blk = np.ascontiguousarray(blk.reshape(j, b).T)
        y.setflags(write=False)
        blk.setflags(write=False)
        return cls(
            y,
            float(dt_s),
            float(t_start_s),
            source,
            blk,
            float(y @ y),
            float(y.sum()),
            float(y[:-1] @ y[1:]),
        )

    @classmethod
    def from_recording(cls, recording: Recording) -> TapData:
        """The window from ``recording.free_start_index`` to the end (module docstring)."""
        t, y = recording.free_oscillation()
        if y.size < 8:
            raise InputError(
                recording.source or "recording",
                f"only {y.size} samples after the tap force ends",
                "record for longer after the tap",
            )
        return cls.from_arrays(y, recording.dt_s, float(t[0]), recording.source)

    @property
    def n(self) -> int:
        """Number of samples ``N`` in the window."""
        return int(self.acceleration_m_s2.size)

    @property
    def time_s(self) -> NDArray[np.float64]:
        """Model time ``t_k = k dt_s`` from the window's first sample [s]."""
        return np.arange(self.n, dtype=float) * self.dt_s


def block_powers(s: NDArray[np.complex128], data: TapData) -> tuple[NDArray, NDArray]:
    r"""``z^r`` (``r < B``) and ``(z^B)^j`` (``j < J``) for ``z = exp(s)``, shapes (K,B), (K,J).

    With them :math:`\sum_{k<N} y_k z^k = \sum_j (z^B)^j \sum_r y_{jB+r} z^r` is one
    matrix product with :attr:`TapData.block` (``O(sqrt N)`` exponentials per ``z``).
    """
    bn, jn = data.block.shape
    return np.exp(np.multiply.outer(s, np.arange(bn))), np.exp(
        np.multiply.outer(s, np.arange(0, bn * jn, bn))
    )


def tap_window(recording: Recording, prior: TapPrior) -> TapData:
    """Check a recording and return its free-oscillation window (the analyses' entry).

    Raises
    ------
    TypeError
        If ``recording`` is not a :class:`~bayesmuscle.recording.Recording`.
    InputError
        If the recording cannot be analysed as a tap
        (:func:`~bayesmuscle.recording.check_tap`) or is sampled too slowly for the
        prior's frequencies.
    """
    if not isinstance(recording, Recording):
        raise TypeError("recording must be a bayesmuscle.recording.Recording")
    check_tap(recording)
    if prior.f_hz[1] >= 0.25 * recording.fs_hz:
        raise InputError(
            recording.source or "recording",
            f"sampling rate {recording.fs_hz:.0f} Hz is too low for the prior's "
            f"frequencies up to {prior.f_hz[1]:.0f} Hz",
            "sample at least four times faster than the highest frequency",
        )
    return TapData.from_recording(recording)
