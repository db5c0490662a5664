"""Containers of the unscented Kalman filter: settings, noise, results.

Why a module of its own: every other module of :mod:`bayesmuscle.filtering` (the
model, the forward pass, the smoother, the API, the filterpy reference and the
figure) reads these frozen dataclasses and NamedTuples, and none of them needs
anything else; callers building a :class:`UKFConfig` or reading a
:class:`FilterResult` need nothing else either.

The state is ordered as :data:`STATE_NAMES` (see :mod:`bayesmuscle.filtering.model`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..device import DeviceParameters

__all__ = [
    "STATE_NAMES",
    "W2_MIN",
    "Estimate",
    "FilterResult",
    "NoiseFit",
    "ReferenceRun",
    "Tracks",
    "UKFConfig",
    "UKFInitial",
    "UKFNoise",
]

#: Names of the state components, in order (see the module docstring).
STATE_NAMES = ("q_m", "dq_dtau_m", "n", "log_T_star", "offset_m_s2")
_IQ, _IP, _IN, _IL, _IC = range(5)
_DIM = 5
#: Floor of ``1 - n^2`` in the transition (sigma points with ``|n| >= 1``).
W2_MIN = 1e-6


def _check_real(name: str, value: Any, *, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v}")
    if positive and v <= 0:
        raise ValueError(f"{name} must be positive, got {v}")
    if nonneg and v < 0:
        raise ValueError(f"{name} must be >= 0, got {v}")
    return v


@dataclass(frozen=True)
class UKFNoise:
    r"""Process and measurement noise of the filter.

    Parameters
    ----------
    sigma_n_per_sqrt_s : float
        Diffusion of the damping ratio's random walk [s^-1/2]:
        :math:`Var(n(t + h) - n(t)) = \sigma_n^2 h`. Zero freezes ``n``.
    sigma_log_T_per_sqrt_s : float
        Diffusion of :math:`\ln T_*` [s^-1/2], likewise.
    measurement_sd_m_s2 : float
        Standard deviation of the white measurement noise [m/s^2] (> 0).
    """

    sigma_n_per_sqrt_s: float
    sigma_log_T_per_sqrt_s: float
    measurement_sd_m_s2: float

    def __post_init__(self) -> None:
        for name in ("sigma_n_per_sqrt_s", "sigma_log_T_per_sqrt_s"):
            object.__setattr__(self, name, _check_real(name, getattr(self, name), nonneg=True))
        object.__setattr__(
            self,
            "measurement_sd_m_s2",
            _check_real("measurement_sd_m_s2", self.measurement_sd_m_s2, positive=True),
        )

    def process_variances(self, dt_s: float) -> NDArray[np.float64]:
        """Diagonal of ``Q`` over one step of ``dt_s`` [s], in state order.

        Returns
        -------
        numpy.ndarray
            ``(0, 0, sigma_n^2 dt, sigma_log_T^2 dt, 0)``.
        """
        return np.array(
            [
                0.0,
                0.0,
                self.sigma_n_per_sqrt_s**2 * dt_s,
                self.sigma_log_T_per_sqrt_s**2 * dt_s,
                0.0,
            ]
        )

    def to_dict(self) -> dict[str, float]:
        """The three noise values by name."""
        return {
            "sigma_n_per_sqrt_s": self.sigma_n_per_sqrt_s,
            "sigma_log_T_per_sqrt_s": self.sigma_log_T_per_sqrt_s,
            "measurement_sd_m_s2": self.measurement_sd_m_s2,
        }


@dataclass(frozen=True)
class UKFConfig:
    r"""Settings of the filter that are not fitted.

    Parameters
    ----------
    alpha, beta, kappa : float, default 1.0, 2.0, 0.0
        Merwe's scaled sigma-point parameters (filterpy's
        ``MerweScaledSigmaPoints``); the defaults give non-negative weights.
    init_n_sd : float, optional
        Prior sd of ``n`` at the first sample (dimensionless); default
        ``max(0.3 n_0, 0.03)``.
    init_log_T_sd : float, default 0.05
        Prior sd of :math:`\ln T_*` (about 5 % in frequency).
    init_amplitude_sd : float, default 0.3
        Prior sd of ``q`` and ``q'`` relative to the initial modal amplitude.
    init_offset_sd : float, default 0.05
        Prior sd of the offset relative to the first peak acceleration ``|a_1|``
        (plus three measurement sds).
    passes : int, default 2
        Filter passes (see :func:`filter_tap`): pass ``i + 1`` starts from the
        smoothed first state of pass ``i``.
    refine_inflation : float, default 10.0
        Prior sds of a later pass are this many times the previous pass's smoothed
        sds at the first sample (at most the initial ones).
    nis_limit : float, default 1e4
        A normalised innovation squared above this (an innovation of 100 sd) means
        the filter has lost the signal: the result is marked diverged.
    simplicity_margin : float, default 2.0
        :func:`fit_noise` keeps a process noise at its floor unless it raises the
        log-likelihood by more than this.
    sigma_bounds_per_sqrt_s : (float, float), default (1e-5, 10.0)
        Bounds of both process-noise diffusions in :func:`fit_noise` [s^-1/2].
    measurement_sd_factor : float, default 10.0
        :func:`fit_noise` keeps the measurement sd within this factor of the robust
        estimate from second differences.
    """

    alpha: float = 1.0
    beta: float = 2.0
    kappa: float = 0.0
    init_n_sd: float | None = None
    init_log_T_sd: float = 0.05
    init_amplitude_sd: float = 0.3
    init_offset_sd: float = 0.05
    passes: int = 2
    refine_inflation: float = 10.0
    nis_limit: float = 1e4
    simplicity_margin: float = 2.0
    sigma_bounds_per_sqrt_s: tuple[float, float] = (1e-5, 10.0)
    measurement_sd_factor: float = 10.0

    def __post_init__(self) -> None:
        _check_real("alpha", self.alpha, positive=True)
        _check_real("beta", self.beta, nonneg=True)
        _check_real("kappa", self.kappa)
        if _DIM + self.lambda_ <= 0:
            raise ValueError("alpha and kappa give a non-positive sigma-point spread")
        if self.init_n_sd is not None:
            _check_real("init_n_sd", self.init_n_sd, positive=True)
        for name in (
            "init_log_T_sd",
            "init_amplitude_sd",
            "init_offset_sd",
            "nis_limit",
            "refine_inflation",
        ):
            _check_real(name, getattr(self, name), positive=True)
        if not (isinstance(self.passes, int) and self.passes >= 1):
            raise ValueError("passes must be an integer >= 1")
        lo, hi = (float(v) for v in self.sigma_bounds_per_sqrt_s)
        if not (0 < lo < hi and math.isfinite(hi)):
            raise ValueError("sigma_bounds_per_sqrt_s must be (low, high) with 0 < low < high")
        object.__setattr__(self, "sigma_bounds_per_sqrt_s", (lo, hi))
        _check_real("simplicity_margin", self.simplicity_margin, nonneg=True)
        if not _check_real("measurement_sd_factor", self.measurement_sd_factor) > 1:
            raise ValueError("measurement_sd_factor must be > 1")

    @property
    def lambda_(self) -> float:
        r"""Merwe's :math:`\lambda = \alpha^2 (d + \kappa) - d`, ``d = 5``."""
        return self.alpha**2 * (_DIM + self.kappa) - _DIM

    def weights(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Mean and covariance weights ``(Wm, Wc)`` of the 11 sigma points (filterpy's)."""
        lam = self.lambda_
        c = 0.5 / (_DIM + lam)
        wm = np.full(2 * _DIM + 1, c)
        wc = wm.copy()
        wm[0] = lam / (_DIM + lam)
        wc[0] = lam / (_DIM + lam) + (1.0 - self.alpha**2 + self.beta)
        return wm, wc


class UKFInitial(NamedTuple):
    """Starting point of the filter at the first free-oscillation sample.

    Attributes
    ----------
    x0 : numpy.ndarray
        Initial state (order :data:`STATE_NAMES`), read-only.
    P0 : numpy.ndarray
        Initial (prior) covariance, read-only.
    noise_sd_m_s2 : float
        Robust estimate of the measurement noise sd from second differences
        [m/s^2].
    start_index : int
        Index in the recording of the first filtered sample.
    device : DeviceParameters
        The device-style estimates the state was built from.
    """

    x0: NDArray[np.float64]
    P0: NDArray[np.float64]
    noise_sd_m_s2: float
    start_index: int
    device: DeviceParameters


class Estimate(NamedTuple):
    """A Gaussian summary ``mean ± sd``."""

    mean: float
    sd: float

    def to_dict(self) -> dict[str, float]:
        """``{"mean": .., "sd": ..}``."""
        return {"mean": self.mean, "sd": self.sd}


class Tracks(NamedTuple):
    r"""Per-sample estimates with their standard deviations (filtered or smoothed).

    Attributes
    ----------
    q_m, q_sd_m : numpy.ndarray
        Modal amplitude ``q`` [m] (its second time derivative is the acceleration).
    dq_dtau_m, dq_dtau_sd_m : numpy.ndarray
        :math:`dq/d\tau` [m] (dimensionless time).
    n, n_sd : numpy.ndarray
        Damping ratio (dimensionless).
    beta, beta_sd : numpy.ndarray
        Logarithmic decrement :math:`2\pi n/\sqrt{1-n^2}` (dimensionless; NaN where
        ``n`` is outside (0, 1)).
    f_hz, f_sd_hz : numpy.ndarray
        Damped frequency :math:`\sqrt{1-n^2} / (2\pi T_*)` [Hz].
    offset_m_s2, offset_sd_m_s2 : numpy.ndarray
        Accelerometer offset [m/s^2].
    """

    q_m: NDArray[np.float64]
    q_sd_m: NDArray[np.float64]
    dq_dtau_m: NDArray[np.float64]
    dq_dtau_sd_m: NDArray[np.float64]
    n: NDArray[np.float64]
    n_sd: NDArray[np.float64]
    beta: NDArray[np.float64]
    beta_sd: NDArray[np.float64]
    f_hz: NDArray[np.float64]
    f_sd_hz: NDArray[np.float64]
    offset_m_s2: NDArray[np.float64]
    offset_sd_m_s2: NDArray[np.float64]

    def to_frame(self, time_s: NDArray[np.float64] | None = None):
        """The tracks as a table, one row per sample, one column per attribute.

        Parameters
        ----------
        time_s : numpy.ndarray, optional
            The samples' times [s] (:attr:`FilterResult.time_s`), the first column
            when given.

        Returns
        -------
        pandas.DataFrame
        """
        import pandas as pd

        cols = {"time_s": time_s} if time_s is not None else {}
        return pd.DataFrame(cols | {k: np.asarray(v) for k, v in self._asdict().items()})


class FilterResult(NamedTuple):
    r"""What :func:`filter_tap` returns.

    Attributes
    ----------
    time_s : numpy.ndarray
        Times of the filtered samples (the free oscillation) [s].
    start_index : int
        Index in the recording of the first filtered sample.
    smoothed, filtered : Tracks
        RTS-smoothed and forward-filtered tracks.
    prediction_m_s2, prediction_sd_m_s2 : numpy.ndarray
        One-step-ahead predicted acceleration and the sd of the innovation
        (prediction plus measurement noise) [m/s^2].
    nis : numpy.ndarray
        Normalised innovation squared :math:`y_k^2 / S_k` per sample (mean 1 for a
        consistent filter).
    nis_mean : float
        Mean of ``nis`` over the samples filtered.
    log_likelihood : float
        :math:`\sum_k \log N(y_k; 0, S_k)`, the marginal log-likelihood.
    n, beta, f_hz : Estimate
        Summary: the smoothed estimates at ``summary_index``.
    summary_index : int
        Index (into ``time_s``) of the sample where the smoothed ``n`` is best
        determined (smallest sd); for constant damping every sample agrees.
    noise : UKFNoise
        Noise used (fitted unless given).
    noise_fit : NoiseFit or None
        The fit that chose ``noise`` (``None`` if it was given).
    repairs : int
        Covariance factorisations that needed the eigenvalue-clipping fallback.
    diverged : bool
        Whether the filter broke down or met an impossible innovation.
    reason : str
        Why it diverged (empty otherwise).
    notes : tuple of str
        What was done to the recording before filtering (decimated from a high
        sampling rate, the free oscillation cut to a bounded length), else empty.
    """

    time_s: NDArray[np.float64]
    start_index: int
    smoothed: Tracks
    filtered: Tracks
    prediction_m_s2: NDArray[np.float64]
    prediction_sd_m_s2: NDArray[np.float64]
    nis: NDArray[np.float64]
    nis_mean: float
    log_likelihood: float
    n: Estimate
    beta: Estimate
    f_hz: Estimate
    summary_index: int
    noise: UKFNoise
    noise_fit: NoiseFit | None
    repairs: int
    diverged: bool
    reason: str
    notes: tuple[str, ...] = ()

    def summary(self):
        """The smoothed estimates at :attr:`summary_index` as a table.

        Returns
        -------
        pandas.DataFrame
            Rows ``n``, ``beta`` (dimensionless) and ``f_hz`` [Hz] (index
            ``quantity``); columns ``mean`` and ``sd``.
        """
        import pandas as pd

        rows = {k: getattr(self, k) for k in ("n", "beta", "f_hz")}
        index = pd.Index(list(rows), name="quantity")
        return pd.DataFrame([tuple(e) for e in rows.values()], index=index, columns=["mean", "sd"])

    def to_frame(self):
        """The smoothed tracks with their times, one row per sample (:meth:`Tracks.to_frame`)."""
        return self.smoothed.to_frame(self.time_s)

    def to_dict(self) -> dict[str, Any]:
        """The JSON summary ``{"n", "beta", "f_hz", "nis_mean", "diverged"}``.

        Also ``"notes"`` when the recording was decimated or cut.
        """
        out = {
            "n": self.n.to_dict(),
            "beta": self.beta.to_dict(),
            "f_hz": self.f_hz.to_dict(),
            "nis_mean": self.nis_mean,
            "diverged": self.diverged,
        }
        if self.notes:
            out["notes"] = list(self.notes)
        return out


class NoiseFit(NamedTuple):
    """Maximum-likelihood choice of the noise (:func:`fit_noise`).

    Attributes
    ----------
    noise : UKFNoise
        The maximiser.
    log_likelihood : float
        The filter's marginal log-likelihood there.
    n_evaluations : int
        Filter passes run (each one likelihood evaluation).
    success : bool
        The optimiser's own convergence flag.
    message : str
        The optimiser's message.
    """

    noise: UKFNoise
    log_likelihood: float
    n_evaluations: int
    success: bool
    message: str


class ReferenceRun(NamedTuple):
    """Output of :func:`reference_filterpy` (plain filterpy objects, arrays only).

    Attributes
    ----------
    x_filtered, P_filtered : numpy.ndarray
        Posterior means ``(N, 5)`` and covariances ``(N, 5, 5)``.
    x_smoothed, P_smoothed : numpy.ndarray
        RTS-smoothed means and covariances.
    log_likelihood : float
        Sum of filterpy's per-update ``log_likelihood``.
    """

    x_filtered: NDArray[np.float64]
    P_filtered: NDArray[np.float64]
    x_smoothed: NDArray[np.float64]
    P_smoothed: NDArray[np.float64]
    log_likelihood: float
