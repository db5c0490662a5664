r"""Cramér–Rao bounds for a damped sinusoid in white noise (docs/physics.md section 5).

For :math:`a(t) = A e^{-\alpha t}\cos(\omega t + \phi) + c` sampled at times
``t_k`` in white Gaussian noise of standard deviation ``sigma``, the Fisher
information of :math:`\theta = (A, \alpha, \omega, \phi, c)` is
:math:`I = J^T J / \sigma^2`, ``J`` the Jacobian of ``a(t_k)``. The bound on a
derived quantity :math:`g(\theta)` is :math:`\nabla g^T I^{-1} \nabla g`; here
for :math:`\beta = 2\pi\alpha/\omega`, :math:`n = \alpha/\sqrt{\alpha^2+\omega^2}`
and :math:`f = \omega / 2\pi`. Time is measured from the first sample of the
window (the bound does not depend on the origin once ``A`` and ``phi`` refer to it).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .model import ModeParameters
from .recording import Recording

__all__ = ["CramerRaoBound", "crb_damped_sinusoid", "crb_for_recording"]


class CramerRaoBound(NamedTuple):
    """Cramér–Rao lower bounds (standard deviations) for one damped sinusoid.

    Attributes
    ----------
    covariance : numpy.ndarray
        Inverse Fisher matrix of ``(A, alpha, omega, phi, c)``.
    sd_beta, sd_n : float
        Bounds on the logarithmic decrement and the damping ratio (dimensionless).
    sd_f_hz : float
        Bound on the damped frequency [Hz].
    sd_alpha_per_s, sd_omega_rad_s : float
        Bounds on the decay rate [1/s] and damped angular frequency [rad/s].
    """

    covariance: NDArray[np.float64]
    sd_beta: float
    sd_n: float
    sd_f_hz: float
    sd_alpha_per_s: float
    sd_omega_rad_s: float


def crb_damped_sinusoid(
    time_s: ArrayLike,
    *,
    amplitude: float,
    alpha_per_s: float,
    omega_rad_s: float,
    phase_rad: float,
    noise_sd: float,
    offset: bool = True,
) -> CramerRaoBound:
    """Cramér–Rao bound of a damped sinusoid's parameters.

    Parameters
    ----------
    time_s : array_like
        Sample times [s] (any origin; ``amplitude`` and ``phase_rad`` refer to it).
    amplitude : float
        ``A`` [signal units].
    alpha_per_s : float
        Decay rate [1/s].
    omega_rad_s : float
        Damped angular frequency [rad/s].
    phase_rad : float
        Phase ``phi`` [rad].
    noise_sd : float
        Standard deviation of the white noise [signal units].
    offset : bool, default True
        Whether the offset ``c`` is an unknown parameter.

    Returns
    -------
    CramerRaoBound
    """
    t = np.asarray(time_s, dtype=float)
    if not (noise_sd > 0 and amplitude != 0 and omega_rad_s > 0):
        raise ValueError("need noise_sd > 0, amplitude != 0 and omega_rad_s > 0")
    env = np.exp(-alpha_per_s * t)
    ph = omega_rad_s * t + phase_rad
    c, s = np.cos(ph), np.sin(ph)
    cols = [
        env * c,  # d/dA
        -amplitude * t * env * c,  # d/dalpha
        -amplitude * t * env * s,  # d/domega
        -amplitude * env * s,  # d/dphi
    ]
    if offset:
        cols.append(np.ones_like(t))
    J = np.stack(cols, axis=1)
    cov = np.linalg.inv(J.T @ J / noise_sd**2)
    a, w = alpha_per_s, omega_rad_s
    g_beta = np.zeros(J.shape[1])
    g_beta[1], g_beta[2] = 2 * math.pi / w, -2 * math.pi * a / w**2
    r3 = (a * a + w * w) ** 1.5
    g_n = np.zeros(J.shape[1])
    g_n[1], g_n[2] = w * w / r3, -a * w / r3
    return CramerRaoBound(
        covariance=cov,
        sd_beta=float(math.sqrt(g_beta @ cov @ g_beta)),
        sd_n=float(math.sqrt(g_n @ cov @ g_n)),
        sd_f_hz=float(math.sqrt(cov[2, 2]) / (2 * math.pi)),
        sd_alpha_per_s=float(math.sqrt(cov[1, 1])),
        sd_omega_rad_s=float(math.sqrt(cov[2, 2])),
    )


def crb_for_recording(
    recording: Recording, mode: ModeParameters | None = None, noise_sd: float | None = None
) -> CramerRaoBound:
    """Bound for the free oscillation of a (simulated) tap, given its true mode.

    The amplitude, phase and offset are those of the least-squares fit of the
    free-oscillation window with ``alpha`` and ``omega_d`` fixed at the true
    mode's (they enter linearly); the window is the one the estimators use (from
    the end of the tap force).

    Parameters
    ----------
    recording : Recording
        A tap; simulated recordings supply ``mode`` and ``noise_sd`` from their truth.
    mode : ModeParameters, optional
        True first mode (default ``recording.truth.effective_mode``).
    noise_sd : float, optional
        Noise standard deviation [m/s^2] (default ``recording.truth.noise_sd_m_s2``).

    Returns
    -------
    CramerRaoBound
    """
    truth = recording.truth
    if mode is None or noise_sd is None:
        if truth is None:
            raise ValueError("give mode and noise_sd for a recording without truth")
        mode = mode or truth.effective_mode
        noise_sd = noise_sd if noise_sd is not None else truth.noise_sd_m_s2
    t, y = recording.free_oscillation()
    tt = t - t[0]
    a, w = mode.alpha_per_s, mode.omega_d_rad_s
    env = np.exp(-a * tt)
    G = np.stack([env * np.cos(w * tt), env * np.sin(w * tt), np.ones_like(tt)], axis=1)
    coef, *_ = np.linalg.lstsq(G, y, rcond=None)
    amp = math.hypot(coef[0], coef[1])
    phase = math.atan2(-coef[1], coef[0])
    return crb_damped_sinusoid(
        tt, amplitude=amp, alpha_per_s=a, omega_rad_s=w, phase_rad=phase, noise_sd=noise_sd
    )
