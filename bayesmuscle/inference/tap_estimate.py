r"""Stage 1 of the muscle-state models: one Gaussian per tap in ``(ln n, ln omega_n)``.

Each tap's likelihood, with its linear parameters and noise integrated out, is a sharp,
nearly Gaussian function of its decrement and frequency. :func:`estimate_tap` replaces it
by that Gaussian (Laplace approximation at the mode) mapped to
:math:`y = (\ln n, \ln\omega_n)`; :func:`estimates_from_device` does the same for a
device export's per-tap D and F, with the export's rounding as the only per-tap
uncertainty. The muscle-level models (:mod:`bayesmuscle.inference.state`) take these
estimates.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..recording import Recording
from .tap import TapPrior, tap_laplace

__all__ = [
    "DEVICE_ROUNDING",
    "TapEstimate",
    "estimate_tap",
    "estimates_from_device",
]

_TWO_PI = 2.0 * math.pi


class TapEstimate(NamedTuple):
    """Stage-1 summary of one tap: a Gaussian in ``y = (ln n, ln omega_n)``.

    Attributes
    ----------
    source : str
        File name (or label) of the tap.
    mean : numpy.ndarray
        ``(ln n, ln omega_n)`` at the tap's likelihood mode (n dimensionless,
        omega_n [rad/s]).
    cov : numpy.ndarray
        2 x 2 covariance of ``mean``.
    beta : float
        Logarithmic decrement at the mode (dimensionless).
    f_hz : float
        Damped frequency at the mode [Hz].
    extra_names : tuple of str
        Names of further per-tap coordinates estimated jointly with ``mean`` (for
        example ``"ln_omega_n3"``, the log natural angular frequency of the third mode
        [rad/s]); empty for a one-mode tap.
    mean_full, cov_full : numpy.ndarray or None
        ``(ln n, ln omega_n, *extras)`` and its covariance; ``None`` without extras.
    tap_model : str
        The tap model the estimate comes from (number of modes, noise model, ...).
    flags : tuple of str
        Quality-control categories raised for the tap (empty if none).
    reasons : tuple of str
        One plain-language reason per flag.
    """

    source: str
    mean: NDArray[np.float64]
    cov: NDArray[np.float64]
    beta: float
    f_hz: float
    extra_names: tuple[str, ...] = ()
    mean_full: NDArray[np.float64] | None = None
    cov_full: NDArray[np.float64] | None = None
    tap_model: str = "modes=1,noise=white"
    flags: tuple[str, ...] = ()
    reasons: tuple[str, ...] = ()

    @property
    def names_full(self) -> tuple[str, ...]:
        """Names of the coordinates of :attr:`full_mean`: ``ln_n``, ``ln_omega_n``, extras."""
        return ("ln_n", "ln_omega_n", *self.extra_names)

    @property
    def full_mean(self) -> NDArray[np.float64]:
        """``(ln n, ln omega_n, *extras)``; equal to :attr:`mean` without extras."""
        return self.mean if self.mean_full is None else self.mean_full

    @property
    def full_cov(self) -> NDArray[np.float64]:
        """Covariance of :attr:`full_mean`; equal to :attr:`cov` without extras."""
        return self.cov if self.cov_full is None else self.cov_full


def _y_from_beta_f(beta: float, f_hz: float, cov_lnbeta_lnf: NDArray) -> tuple[NDArray, NDArray]:
    r"""Map ``(ln beta, ln f)`` and its covariance to ``(ln n, ln omega_n)`` (delta method).

    :math:`n = \beta/\sqrt{4\pi^2+\beta^2}`, :math:`\omega_n = 2\pi f/\sqrt{1-n^2} =
    f\sqrt{4\pi^2+\beta^2}`, so the Jacobian is
    :math:`\begin{pmatrix} 4\pi^2/q & 0 \\ \beta^2/q & 1\end{pmatrix}`,
    :math:`q = 4\pi^2 + \beta^2`.
    """
    q = _TWO_PI**2 + beta * beta
    mean = np.array([math.log(beta) - 0.5 * math.log(q), math.log(f_hz) + 0.5 * math.log(q)])
    jac = np.array([[_TWO_PI**2 / q, 0.0], [beta * beta / q, 1.0]])
    return mean, jac @ cov_lnbeta_lnf @ jac.T


def estimate_tap(recording: Recording, prior: TapPrior | None = None) -> TapEstimate:
    r"""Stage 1 for one tap: the Laplace approximation of its marginal likelihood.

    :func:`bayesmuscle.inference.tap.tap_laplace`: the mode of the tap's marginal
    posterior in :math:`(\ln\beta, \ln f)` (a flat prior there, so the mode of its
    likelihood inside the prior box), found from the device-style seeds and a grid,
    and the inverse Fisher information there; mapped to :math:`(\ln n, \ln\omega_n)`.

    Parameters
    ----------
    recording : Recording
        One tap.
    prior : TapPrior, optional
        The box the mode is searched in (default ``TapPrior()``).

    Returns
    -------
    TapEstimate

    Raises
    ------
    InputError
        If the recording cannot be analysed.
    """
    lap = tap_laplace(recording, prior=prior)
    mean, cov_y = _y_from_beta_f(lap.beta, lap.f_hz, lap.cov)
    return TapEstimate(recording.source or "tap", mean, cov_y, lap.beta, lap.f_hz)


#: Rounding steps of device exports: D to 0.01, F to 0.1 Hz.
DEVICE_ROUNDING = {"D": 0.01, "F_hz": 0.1}


def estimates_from_device(
    D: ArrayLike, F_hz: ArrayLike, sources: Sequence[str] | None = None
) -> list[TapEstimate]:
    """Stage-1 estimates from a device export's per-tap decrement D and frequency F.

    Assumptions: D is the one-period logarithmic decrement (the paper's beta) and F
    the damped frequency (PHYSICS.md section 4). The only per-tap uncertainty is the
    export's rounding (uniform, variance step^2/12: D to 0.01, F to 0.1 Hz);
    everything else the device adds is part of the tap scatter that stage 2
    estimates.

    Parameters
    ----------
    D, F_hz : array_like
        Per-tap decrements (dimensionless, > 0) and frequencies [Hz].
    sources : sequence of str, optional
        Labels of the taps (default ``tap_1, tap_2, ...``).

    Returns
    -------
    list of TapEstimate
    """
    d = np.atleast_1d(np.asarray(D, dtype=float))
    f = np.atleast_1d(np.asarray(F_hz, dtype=float))
    if d.shape != f.shape or d.ndim != 1:
        raise ValueError("D and F_hz must be 1-D arrays of equal length")
    if not (np.all(np.isfinite(d)) and np.all(np.isfinite(f)) and np.all(d > 0) and np.all(f > 0)):
        raise ValueError("D and F_hz must be positive and finite")
    labels = list(sources) if sources is not None else [f"tap_{i + 1}" for i in range(d.size)]
    out = []
    for di, fi, lab in zip(d, f, labels, strict=True):
        var = np.diag(
            [(DEVICE_ROUNDING["D"] / di) ** 2 / 12.0, (DEVICE_ROUNDING["F_hz"] / fi) ** 2 / 12.0]
        )
        mean, cov = _y_from_beta_f(float(di), float(fi), var)
        out.append(TapEstimate(str(lab), mean, cov, float(di), float(fi)))
    return out
