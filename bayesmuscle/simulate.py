r"""Simulated myotonometer taps: what the probe's accelerometer records.

A tap is a half-sine force of duration ``tap_duration_s`` applied at the centre of
the fibre; the probe records the acceleration there from the tap's onset. Each odd
mode ``j`` of the paper's model (docs/physics.md section 1) is driven equally by a
point force at the centre (``sin(j pi / 2)^2 = 1``); even modes are not driven.
Per unit effective mass ``M``, mode ``j`` obeys

.. math:: \ddot q_j + 2\alpha \dot q_j + \omega_j^2 q_j = g(t), \qquad
          g(t) = g_0 \sin(\pi t / t_{tap}) \; (0 \le t \le t_{tap}),

and the recorded acceleration is :math:`a(t) = \sum_j \ddot q_j(t) + c +
\varepsilon(t)` with a constant offset ``c`` and white Gaussian noise.

Solutions are *exact*: the linear system, augmented with the harmonic oscillator
that generates the half-sine, is propagated by matrix exponentials sample to sample
(the tap's end falls between samples and is handled exactly). Options:

* ``layer_time_constant_s``: the exact three-element (standard linear solid) layer
  instead of its second-order expansion (8), with the same ``M``, ``d``, ``k``;
* ``extra_modes``: higher modes added to the first;
* ``damping_amplitude_coefficient``: amplitude-dependent damping
  :math:`n(t) = n \,(1 + \kappa A(t)/A_{ref})`, integrated with a high-order ODE
  solver (DOP853, rtol 1e-10); ``A`` is the mode's instantaneous amplitude
  :math:`\sqrt{q^2 + (\dot q/\omega_n)^2}` and ``A_ref`` its value at the end of
  the tap in the linear system.

Deviations from the one-mode model (:mod:`bayesmuscle.deviations`, docs/physics.md
section 7), each optional and off by default:

* ``noise_ar1_rho``: AR(1) noise :math:`\varepsilon_k = \rho\varepsilon_{k-1} +
  \sqrt{1-\rho^2}\,\sigma z_k`, stationary from the first sample (marginal sd
  :math:`\sigma`);
* ``creep_fraction``, ``creep_time_constant_s``: the baseline changes after the tap
  by :math:`\Delta (1 - e^{-(t - t_{tap})/\tau_c})`, :math:`\Delta` the fraction of the
  peak |acceleration|;
* ``spoil``: a spike burst, a probe jump-off mid-oscillation
  (:class:`~bayesmuscle.deviations.Spoil`), or, at multiscan level, a tap placed
  elsewhere;
* ``extra_mode_amplitudes``: the higher modes' peak free-oscillation accelerations
  relative to mode 1's (instead of equal forcing);
* at muscle level, :func:`simulate_muscle` ``(deviations=...)`` applies a
  :class:`~bayesmuscle.deviations.Deviations` (third mode, exact layer, AR(1) noise,
  creep, one spoiled tap per multiscan); :meth:`Deviations.draw
  <bayesmuscle.deviations.Deviations.draw>` draws a random mix.

The truth stays physical: the given modes are those of the physical ``M``, ``d``,
``k`` and ``K_T`` (also with the exact layer, whose oscillation is then at the
cubic's root, ``TapTruth.effective_mode``), so ``Pi_d = d / (2 sqrt(M k))`` and
``Pi_T = K_T / k`` of the muscle's :class:`~bayesmuscle.model.MuscleState` are the
truth.

The signal-to-noise ratio is :math:`10\log_{10}(\overline{a_0^2}/\sigma^2)` dB, the
mean square of the noise-free tissue acceleration (without offset, creep or spoil)
over the whole recording against the noise's (marginal) variance.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_ivp
from scipy.linalg import expm
from scipy.signal import lfilter

from ._random import RNGLike, as_generator
from .deviations import Deviations, Spoil
from .model import ModeParameters, MuscleParameters, MuscleState
from .recording import (
    DEFAULT_FS_HZ,
    DEFAULT_TAP_DURATION_S,
    Recording,
    atomic_write_text,
    write_tap_csv,
)

__all__ = [
    "Deviations",
    "Multiscan",
    "Spoil",
    "TapTruth",
    "ar1_noise",
    "save_multiscan",
    "simulate_multiscan",
    "simulate_muscle",
    "simulate_tap",
    "simulate_tap_from_parameters",
]

DEFAULT_DURATION_S = 0.4
DEFAULT_TAP_PEAK_M_S2 = 5.0


@dataclass(frozen=True, eq=False)
class TapTruth:
    """Ground truth of a simulated tap.

    Attributes
    ----------
    mode : ModeParameters
        The first mode given to the simulator.
    effective_mode : ModeParameters
        The first mode as the signal actually oscillates: equal to ``mode`` for the
        second-order layer; from the complex root of the exact three-element layer's
        cubic otherwise. ``beta``, ``n``, ``f_hz`` below refer to it.
    noise_sd_m_s2 : float
        Standard deviation of the added white noise [m/s^2].
    offset_m_s2 : float
        Constant offset [m/s^2].
    snr_db : float
        Signal-to-noise ratio (module docstring) [dB]; ``inf`` without noise.
    tap_peak_m_s2 : float
        Peak of the tap force per unit effective mass [m/s^2].
    extra_modes : tuple of ModeParameters
        Higher modes included.
    layer_time_constant_s : float or None
        ``B`` of the exact three-element layer, ``None`` for the expansion (8).
    n_track : numpy.ndarray or None
        Per-sample damping ratio with amplitude-dependent damping, else ``None``.
    noise_ar1_rho : float
        Lag-1 correlation of the noise (0: white).
    creep_amplitude_m_s2 : float
        Baseline change of the creep [m/s^2] (0: none).
    creep_time_constant_s : float or None
        Its time constant [s].
    spoil : Spoil or None
        How the tap is spoiled, if it is.
    extra_mode_amplitudes : tuple of float or None
        Peak accelerations of the extra modes relative to mode 1's, if set.
    """

    mode: ModeParameters
    effective_mode: ModeParameters
    noise_sd_m_s2: float
    offset_m_s2: float
    snr_db: float
    tap_peak_m_s2: float
    extra_modes: tuple[ModeParameters, ...] = ()
    layer_time_constant_s: float | None = None
    n_track: NDArray[np.float64] | None = None
    noise_ar1_rho: float = 0.0
    creep_amplitude_m_s2: float = 0.0
    creep_time_constant_s: float | None = None
    spoil: Spoil | None = None
    extra_mode_amplitudes: tuple[float, ...] | None = None

    @property
    def beta(self) -> float:
        """Logarithmic decrement of the effective first mode (dimensionless)."""
        return self.effective_mode.beta

    @property
    def n(self) -> float:
        """Damping ratio of the effective first mode (dimensionless)."""
        return self.effective_mode.n

    @property
    def f_hz(self) -> float:
        """Damped frequency of the effective first mode [Hz]."""
        return self.effective_mode.f_hz

    @property
    def omega_n_rad_s(self) -> float:
        """Natural angular frequency of the effective first mode [rad/s]."""
        return self.effective_mode.omega_n_rad_s

    @property
    def alpha_per_s(self) -> float:
        """Decay rate of the effective first mode [1/s]."""
        return self.effective_mode.alpha_per_s

    def to_dict(self) -> dict:
        """JSON-friendly summary (without the per-sample track)."""
        return {
            "beta": self.beta,
            "n": self.n,
            "f_hz": self.f_hz,
            "omega_n_rad_s": self.omega_n_rad_s,
            "mode": asdict(self.mode),
            "noise_sd_m_s2": self.noise_sd_m_s2,
            "offset_m_s2": self.offset_m_s2,
            "snr_db": self.snr_db,
            "tap_peak_m_s2": self.tap_peak_m_s2,
            "extra_modes": [asdict(m) for m in self.extra_modes],
            "layer_time_constant_s": self.layer_time_constant_s,
            "noise_ar1_rho": self.noise_ar1_rho,
            "creep_amplitude_m_s2": self.creep_amplitude_m_s2,
            "creep_time_constant_s": self.creep_time_constant_s,
            "spoil": None if self.spoil is None else self.spoil.to_dict(),
            "extra_mode_amplitudes": (
                None if self.extra_mode_amplitudes is None else list(self.extra_mode_amplitudes)
            ),
        }


class _ModeSpec(NamedTuple):
    omega_n_rad_s: float
    alpha_per_s: float
    gain: float  # forcing per unit M relative to the tap peak
    layer_time_constant_s: float | None


def _system(spec: _ModeSpec) -> tuple[NDArray, NDArray, NDArray, float]:
    """State matrix A, input vector b, output row c and feed-through for one mode.

    Units are per unit effective mass M. Second-order layer: x = (q, v),
    ``v' = -w^2 q - 2 alpha v + g``. Exact three-element layer: x = (q, v, f_m) with
    the Maxwell-branch force ``B f_m' + f_m = d v`` and ``m v' = -w^2 q - f_m + g``,
    ``m = 1 + d B`` (so that ``M = m - d B = 1``; erratum E1) and ``d = 2 alpha``.
    """
    w2 = spec.omega_n_rad_s**2
    d = 2.0 * spec.alpha_per_s
    B = spec.layer_time_constant_s
    if B is None:
        A = np.array([[0.0, 1.0], [-w2, -d]])
        b = np.array([0.0, spec.gain])
        return A, b, A[1].copy(), spec.gain
    m = 1.0 + d * B
    A = np.array([[0.0, 1.0, 0.0], [-w2 / m, 0.0, -1.0 / m], [0.0, d / B, -1.0 / B]])
    b = np.array([0.0, spec.gain / m, 0.0])
    return A, b, A[1].copy(), spec.gain / m


def _effective_mode(spec: _ModeSpec) -> ModeParameters:
    B = spec.layer_time_constant_s
    if B is None:
        return ModeParameters(spec.omega_n_rad_s, spec.alpha_per_s / spec.omega_n_rad_s)
    d = 2.0 * spec.alpha_per_s
    m = 1.0 + d * B
    roots = np.roots([m * B, m, spec.omega_n_rad_s**2 * B + d, spec.omega_n_rad_s**2])
    s = roots[np.argmax(roots.imag)]
    if s.imag <= 0:
        raise ValueError("the exact three-element layer gives no oscillatory root")
    return ModeParameters(abs(s), -s.real / abs(s))


def _linear_response(
    spec: _ModeSpec, t_s: NDArray, tap_duration_s: float, tap_peak: float
) -> NDArray[np.float64]:
    """Exact sampled acceleration of one linear mode driven by the half-sine tap."""
    A, b, c, dff = _system(spec)
    nx = A.shape[0]
    omega_tap = math.pi / tap_duration_s if tap_duration_s > 0 else 0.0
    # augmented state z = (x, u, w): u = g0 sin(W t), w = g0 cos(W t); u' = W w, w' = -W u
    Aa = np.zeros((nx + 2, nx + 2))
    Aa[:nx, :nx] = A
    Aa[:nx, nx] = b
    Aa[nx, nx + 1] = omega_tap
    Aa[nx + 1, nx] = -omega_tap
    out = np.zeros(t_s.size)
    z = np.zeros(nx + 2)
    z[nx + 1] = tap_peak  # u(0) = 0, w(0) = g0
    x = np.zeros(nx)
    t_prev = 0.0
    on = tap_duration_s > 0
    cache: dict[tuple[int, float], NDArray] = {}

    def prop(M: NDArray, h: float) -> NDArray:
        key = (id(M), round(h, 15))
        if key not in cache:
            cache[key] = expm(M * h)
        return cache[key]

    for i, ti in enumerate(t_s):
        if ti < 0:
            continue
        if on and ti <= tap_duration_s:
            z = prop(Aa, ti - t_prev) @ z
            out[i] = c @ z[:nx] + dff * z[nx]
            t_prev = ti
            continue
        if on:  # the tap ends in (t_prev, ti]
            z = prop(Aa, tap_duration_s - t_prev) @ z
            x = z[:nx].copy()
            t_prev = tap_duration_s
            on = False
        x = prop(A, ti - t_prev) @ x
        out[i] = c @ x
        t_prev = ti
    return out


def _nonlinear_response(
    spec: _ModeSpec, t_s: NDArray, tap_duration_s: float, tap_peak: float, kappa: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Acceleration and n(t) of the first mode with amplitude-dependent damping."""
    if spec.layer_time_constant_s is not None:
        raise ValueError(
            "amplitude-dependent damping is available with the second-order layer only"
        )
    w = spec.omega_n_rad_s
    n_lin = spec.alpha_per_s / w
    omega_tap = math.pi / tap_duration_s

    def force(t: float) -> float:
        return tap_peak * spec.gain * math.sin(omega_tap * t) if t <= tap_duration_s else 0.0

    # reference amplitude: the linear system's amplitude at the end of the tap
    lin = solve_ivp(
        lambda t, y: [y[1], force(t) - w * w * y[0] - 2 * n_lin * w * y[1]],
        (0.0, tap_duration_s),
        [0.0, 0.0],
        method="DOP853",
        rtol=1e-11,
        atol=1e-14,
    )
    q_end, v_end = lin.y[:, -1]
    a_ref = math.hypot(q_end, v_end / w)

    def n_of(y: NDArray) -> NDArray:
        return n_lin * (1.0 + kappa * np.hypot(y[0], y[1] / w) / a_ref)

    def rhs(t: float, y: NDArray) -> list[float]:
        return [y[1], force(t) - w * w * y[0] - 2.0 * float(n_of(y)) * w * y[1]]

    acc = np.zeros(t_s.size)
    n_track = np.full(t_s.size, n_lin)
    y0 = np.zeros(2)
    t_start = 0.0
    for lo, hi in ((0.0, tap_duration_s), (tap_duration_s, max(float(t_s[-1]), tap_duration_s))):
        sel = (t_s >= lo) & (t_s <= hi) & (t_s >= t_start)
        if hi <= lo:
            continue
        sol = solve_ivp(
            rhs,
            (lo, hi),
            y0,
            method="DOP853",
            rtol=1e-10,
            atol=1e-13 * max(a_ref, 1e-300),
            t_eval=t_s[sel],
            dense_output=True,
        )
        if sol.y.size:
            ys = sol.y
            nk = n_of(ys)
            g = np.array([force(tt) for tt in sol.t])
            acc[sel] = g - w * w * ys[0] - 2.0 * nk * w * ys[1]
            n_track[sel] = nk
        y0 = sol.sol(hi)
        t_start = np.nextafter(hi, np.inf)
    return acc, n_track


def ar1_noise(
    n_samples: int, sigma: float, rho: float = 0.0, rng: RNGLike = None
) -> NDArray[np.float64]:
    r"""Stationary Gaussian AR(1) noise of marginal standard deviation ``sigma``.

    :math:`\varepsilon_0 = \sigma z_0`, :math:`\varepsilon_k = \rho\varepsilon_{k-1} +
    \sigma\sqrt{1 - \rho^2}\, z_k` with standard normal ``z``: every sample has
    variance :math:`\sigma^2` and lag-``l`` correlation :math:`\rho^l`. ``rho = 0``
    draws exactly what ``rng.normal(0, sigma, n_samples)`` draws (white noise).

    Parameters
    ----------
    n_samples : int
    sigma : float
        Marginal standard deviation [signal units, e.g. m/s^2], >= 0.
    rho : float, default 0
        Lag-1 correlation, in [0, 1).
    rng : numpy.random.Generator, int or None

    Returns
    -------
    numpy.ndarray
    """
    if not (0.0 <= rho < 1.0):
        raise ValueError("the AR(1) correlation rho must lie in [0, 1)")
    if not (sigma >= 0 and math.isfinite(sigma)):
        raise ValueError("sigma must be finite and >= 0")
    gen = as_generator(rng)
    if sigma == 0:
        return np.zeros(n_samples)
    if rho == 0:
        return gen.normal(0.0, sigma, n_samples)
    z = gen.standard_normal(n_samples)
    out = np.empty(n_samples)
    out[0] = sigma * z[0]
    if n_samples > 1:
        b = [sigma * math.sqrt(1.0 - rho * rho)]
        out[1:], _ = lfilter(b, [1.0, -rho], z[1:], zi=[rho * out[0]])
    return out


def _creep(t_s: NDArray, amplitude: float, tau_s: float, t_tap_s: float) -> NDArray:
    r"""Baseline creep :math:`\Delta (1 - e^{-(t - t_{tap})/\tau})` after the tap, 0 before."""
    dt = np.maximum(t_s - t_tap_s, 0.0)
    return amplitude * -np.expm1(-dt / tau_s)


def _apply_spoil(
    signal: NDArray,
    t_s: NDArray,
    spoil: Spoil,
    peak: float,
    baseline: NDArray,
    noise: NDArray,
    gen: np.random.Generator,
) -> NDArray:
    """The recorded signal of a spoiled tap (spike burst or probe jump-off)."""
    out = signal.copy()
    if spoil.kind == "spike_burst":
        window = np.flatnonzero(
            (t_s >= spoil.time_s) & (t_s <= spoil.time_s + spoil.burst_duration_s)
        )
        if window.size == 0:
            raise ValueError("the spike burst lies outside the recording")
        idx = gen.choice(window, size=min(spoil.n_spikes, window.size), replace=False)
        sign = np.where(gen.random(idx.size) < 0.5, -1.0, 1.0)
        out[idx] += sign * gen.uniform(0.5, 1.0, idx.size) * spoil.amplitude_fraction * peak
    elif spoil.kind == "probe_jump_off":
        off = t_s >= spoil.time_s
        if not off.any():
            raise ValueError("the probe jump-off lies after the end of the recording")
        first = int(np.argmax(off))
        out[off] = baseline[first] - spoil.amplitude_fraction * peak + noise[off]
    return out


def _simulate(
    specs: Sequence[_ModeSpec],
    *,
    fs_hz: float,
    duration_s: float,
    tap_duration_s: float,
    tap_peak_m_s2: float,
    snr_db: float | None,
    noise_sd_m_s2: float | None,
    offset_m_s2: float,
    kappa: float,
    rng: RNGLike,
    source: str | None,
    truth_mode: ModeParameters,
    extra: tuple[ModeParameters, ...],
    noise_ar1_rho: float = 0.0,
    creep_fraction: float = 0.0,
    creep_time_constant_s: float = 0.1,
    spoil: Spoil | None = None,
    extra_mode_amplitudes: Sequence[float] | None = None,
) -> Recording:
    if not (fs_hz > 0 and duration_s > 0 and tap_duration_s > 0):
        raise ValueError("fs_hz, duration_s and tap_duration_s must be positive")
    if snr_db is not None and noise_sd_m_s2 is not None:
        raise ValueError("give snr_db or noise_sd_m_s2, not both")
    if noise_sd_m_s2 is not None and noise_sd_m_s2 < 0:
        raise ValueError("noise_sd_m_s2 must be >= 0")
    if kappa < 0:
        raise ValueError("damping_amplitude_coefficient must be >= 0")
    if not (math.isfinite(creep_fraction) and creep_time_constant_s > 0):
        raise ValueError("creep_fraction must be finite and creep_time_constant_s positive")
    amps = None if extra_mode_amplitudes is None else tuple(map(float, extra_mode_amplitudes))
    if amps is not None and (len(amps) != len(specs) - 1 or min(amps, default=0.0) < 0):
        raise ValueError("give one non-negative amplitude per extra mode")
    n_samples = round(duration_s * fs_hz)
    t_s = np.arange(n_samples) / fs_hz
    free = t_s > tap_duration_s
    clean = np.zeros(n_samples)
    n_track = None
    peak_1 = 0.0
    for i, spec in enumerate(specs):
        if i == 0 and kappa > 0:
            acc, n_track = _nonlinear_response(spec, t_s, tap_duration_s, tap_peak_m_s2, kappa)
        else:
            acc = _linear_response(spec, t_s, tap_duration_s, tap_peak_m_s2)
        if amps is not None:  # scale mode i to its share of mode 1's free peak
            peak_i = float(np.max(np.abs(acc[free]))) if free.any() else 1.0
            if i == 0:
                peak_1 = peak_i
            else:
                acc = acc * (amps[i - 1] * peak_1 / peak_i)
        clean += acc
    power = float(np.mean(clean**2))
    if snr_db is not None:
        sigma = math.sqrt(power / 10.0 ** (snr_db / 10.0))
    else:
        sigma = float(noise_sd_m_s2 or 0.0)
    snr = 10.0 * math.log10(power / sigma**2) if sigma > 0 else math.inf
    gen = as_generator(rng)
    noise = ar1_noise(n_samples, sigma, noise_ar1_rho, gen)
    peak = float(np.max(np.abs(clean)))
    baseline = offset_m_s2 + _creep(
        t_s, creep_fraction * peak, creep_time_constant_s, tap_duration_s
    )
    signal = clean + baseline + noise
    if spoil is not None:
        signal = _apply_spoil(signal, t_s, spoil, peak, baseline, noise, gen)
    truth = TapTruth(
        mode=truth_mode,
        effective_mode=_effective_mode(specs[0]),
        noise_sd_m_s2=sigma,
        offset_m_s2=float(offset_m_s2),
        snr_db=snr,
        tap_peak_m_s2=float(tap_peak_m_s2),
        extra_modes=extra,
        layer_time_constant_s=specs[0].layer_time_constant_s,
        n_track=n_track,
        noise_ar1_rho=float(noise_ar1_rho),
        creep_amplitude_m_s2=creep_fraction * peak,
        creep_time_constant_s=creep_time_constant_s if creep_fraction != 0 else None,
        spoil=spoil,
        extra_mode_amplitudes=amps,
    )
    if n_track is not None:
        n_track.setflags(write=False)
    return Recording(
        signal,
        fs_hz=fs_hz,
        t0_s=0.0,
        tap_duration_s=tap_duration_s,
        source=source,
        metadata={"simulated": True},
        truth=truth,
    )


def simulate_tap(
    mode: ModeParameters,
    *,
    fs_hz: float = DEFAULT_FS_HZ,
    duration_s: float = DEFAULT_DURATION_S,
    tap_duration_s: float = DEFAULT_TAP_DURATION_S,
    tap_peak_m_s2: float = DEFAULT_TAP_PEAK_M_S2,
    snr_db: float | None = None,
    noise_sd_m_s2: float | None = None,
    offset_m_s2: float = 0.0,
    extra_modes: Sequence[ModeParameters] = (),
    layer_time_constant_s: float | None = None,
    damping_amplitude_coefficient: float = 0.0,
    noise_ar1_rho: float = 0.0,
    creep_fraction: float = 0.0,
    creep_time_constant_s: float = 0.1,
    spoil: Spoil | None = None,
    extra_mode_amplitudes: Sequence[float] | None = None,
    rng: RNGLike = None,
    source: str | None = None,
) -> Recording:
    """Simulate one tap on a muscle whose first mode is ``mode``.

    Parameters
    ----------
    mode : ModeParameters
        First mode: natural angular frequency [rad/s] and damping ratio.
    fs_hz : float, default 3200
        Sampling rate [Hz].
    duration_s : float, default 0.4
        Recording length from the tap's onset [s].
    tap_duration_s : float, default 0.015
        Duration of the half-sine tap force [s].
    tap_peak_m_s2 : float, default 5.0
        Peak of the tap force per unit effective mass [m/s^2].
    snr_db, noise_sd_m_s2 : float, optional
        Noise level, as a signal-to-noise ratio [dB] (module docstring) or a
        standard deviation [m/s^2]; at most one. Neither: no noise.
    offset_m_s2 : float, default 0.0
        Constant accelerometer offset [m/s^2].
    extra_modes : sequence of ModeParameters, default ()
        Higher modes, each driven by the same tap (odd modes of a centre tap).
    layer_time_constant_s : float, optional
        Use the exact three-element layer with this time constant ``B`` [s] (for
        every mode) instead of the second-order expansion (8).
    damping_amplitude_coefficient : float, default 0.0
        ``kappa`` of the amplitude-dependent damping of the first mode.
    noise_ar1_rho : float, default 0.0
        Lag-1 correlation of AR(1) noise (:func:`ar1_noise`); the noise level refers
        to its marginal sd.
    creep_fraction : float, default 0.0
        Baseline change after the tap relative to the peak |acceleration| (signed).
    creep_time_constant_s : float, default 0.1
        Time constant of the creep [s].
    spoil : Spoil, optional
        A spike burst or a probe jump-off (``kind="elsewhere"`` is a multiscan-level
        spoil: here it is only recorded in the truth).
    extra_mode_amplitudes : sequence of float, optional
        Peak free-oscillation acceleration of each extra mode relative to mode 1's
        (default: every mode driven by the same force).
    rng : numpy.random.Generator, int or None
        Source of the noise (and of the spikes).
    source : str, optional
        Name given to the recording.

    Returns
    -------
    Recording
        With ``truth`` a :class:`TapTruth`.
    """
    if not isinstance(mode, ModeParameters):
        raise TypeError("mode must be a ModeParameters")
    extra = tuple(extra_modes)
    specs = [
        _ModeSpec(m.omega_n_rad_s, m.alpha_per_s, 1.0, layer_time_constant_s)
        for m in (mode, *extra)
    ]
    if layer_time_constant_s is not None and not layer_time_constant_s > 0:
        raise ValueError("layer_time_constant_s must be positive")
    return _simulate(
        specs,
        fs_hz=fs_hz,
        duration_s=duration_s,
        tap_duration_s=tap_duration_s,
        tap_peak_m_s2=tap_peak_m_s2,
        snr_db=snr_db,
        noise_sd_m_s2=noise_sd_m_s2,
        offset_m_s2=offset_m_s2,
        kappa=damping_amplitude_coefficient,
        rng=rng,
        source=source,
        truth_mode=mode,
        extra=extra,
        noise_ar1_rho=noise_ar1_rho,
        creep_fraction=creep_fraction,
        creep_time_constant_s=creep_time_constant_s,
        spoil=spoil,
        extra_mode_amplitudes=extra_mode_amplitudes,
    )


def simulate_tap_from_parameters(
    params: MuscleParameters,
    *,
    force_n: float,
    n_modes: int = 1,
    exact_layer: bool = False,
    fs_hz: float = DEFAULT_FS_HZ,
    duration_s: float = DEFAULT_DURATION_S,
    tap_duration_s: float = DEFAULT_TAP_DURATION_S,
    snr_db: float | None = None,
    noise_sd_m_s2: float | None = None,
    offset_m_s2: float = 0.0,
    rng: RNGLike = None,
    source: str | None = None,
) -> Recording:
    r"""Simulate a tap from the eight physical parameters.

    A point force of peak ``force_n`` at the fibre's centre drives odd mode ``j``
    with :math:`g_0 = 2 P_0 / (L M)` per unit mass (projection of the point force on
    ``sin(j pi z / L)``); the probe at the centre records :math:`\sum_j \ddot q_j`.

    Parameters
    ----------
    params : MuscleParameters
    force_n : float
        Peak tap force [N].
    n_modes : int, default 1
        Number of odd modes (1: mode 1; 2: modes 1 and 3; ...).
    exact_layer : bool, default False
        Use the exact three-element layer (time constant ``params.B_s``).
    fs_hz, duration_s, tap_duration_s, snr_db, noise_sd_m_s2, offset_m_s2, rng, source
        As in :func:`simulate_tap`.

    Returns
    -------
    Recording
    """
    if not (force_n > 0):
        raise ValueError("force_n must be positive")
    if n_modes < 1:
        raise ValueError("n_modes must be >= 1")
    modes = [params.mode(2 * i + 1) for i in range(n_modes)]
    B = params.B_s if exact_layer else None
    specs = [_ModeSpec(m.omega_n_rad_s, m.alpha_per_s, 1.0, B) for m in modes]
    g0 = 2.0 * force_n / (params.L_m * params.M_kg_m)
    return _simulate(
        specs,
        fs_hz=fs_hz,
        duration_s=duration_s,
        tap_duration_s=tap_duration_s,
        tap_peak_m_s2=g0,
        snr_db=snr_db,
        noise_sd_m_s2=noise_sd_m_s2,
        offset_m_s2=offset_m_s2,
        kappa=0.0,
        rng=rng,
        source=source,
        truth_mode=modes[0],
        extra=tuple(modes[1:]),
    )


def simulate_multiscan(
    mode: ModeParameters,
    k: int = 8,
    *,
    cv_n: float = 0.03,
    cv_omega: float = 0.01,
    cv_amplitude: float = 0.05,
    extra_modes: Sequence[ModeParameters] = (),
    spoil: Spoil | None = None,
    rng: RNGLike = None,
    source_prefix: str = "tap",
    **tap_kwargs,
) -> tuple[Recording, ...]:
    r"""Simulate ``k`` taps of one muscle state with tap-to-tap scatter.

    Tap ``i`` has :math:`n_i = n e^{c_n z_{1i}}`, :math:`\omega_i = \omega_n e^{c_\omega
    z_{2i}}` and tap force :math:`g_i = g_0 e^{c_a z_{3i}}` with independent standard
    normal ``z`` (log-normal scatter with median at the given mode); extra modes are
    scaled with the first mode's frequency factor and decay at its rate.

    Parameters
    ----------
    mode : ModeParameters
        The state's (median) first mode.
    k : int, default 8
        Number of taps.
    cv_n, cv_omega, cv_amplitude : float
        Log-scale standard deviations of the scatter (0.03 = about 3 %).
    extra_modes : sequence of ModeParameters
        Higher modes (as in :func:`simulate_tap`).
    spoil : Spoil, optional
        Spoils tap ``spoil.tap_index``: a spike burst or a jump-off in its signal, or,
        for ``kind="elsewhere"``, a tap on other tissue: its damping ratio times
        ``damping_factor`` (at most 0.95) and its natural frequencies times
        ``frequency_factor``.
    rng : numpy.random.Generator, int or None
    source_prefix : str
        Recordings are named ``{source_prefix}_{i:02d}``.
    **tap_kwargs
        Passed to :func:`simulate_tap` (``snr_db``, ``fs_hz``, ...).

    Returns
    -------
    tuple of Recording
        Each with its own :class:`TapTruth`.
    """
    if k < 1:
        raise ValueError("k must be >= 1")
    if min(cv_n, cv_omega, cv_amplitude) < 0:
        raise ValueError("scatter must be >= 0")
    if spoil is not None and spoil.tap_index >= k:
        raise ValueError(f"the spoiled tap's index {spoil.tap_index} is not below k = {k}")
    gen = as_generator(rng)
    peak = tap_kwargs.pop("tap_peak_m_s2", DEFAULT_TAP_PEAK_M_S2)
    out = []
    for i in range(k):
        z = gen.standard_normal(3)
        fw = math.exp(cv_omega * z[1])
        fn = math.exp(cv_n * z[0])
        tap_spoil = spoil if spoil is not None and i == spoil.tap_index else None
        if tap_spoil is not None and tap_spoil.kind == "elsewhere":
            fw *= tap_spoil.frequency_factor
            fn *= tap_spoil.damping_factor
        n_i = min(mode.n * fn, 0.95 if tap_spoil is not None else 0.99)
        tap_mode = ModeParameters(mode.omega_n_rad_s * fw, n_i)
        # every mode decays at the first mode's alpha_i = alpha fn fw
        extra = tuple(
            ModeParameters(m.omega_n_rad_s * fw, min(m.n * fn, 0.99)) for m in extra_modes
        )
        out.append(
            simulate_tap(
                tap_mode,
                tap_peak_m_s2=peak * math.exp(cv_amplitude * z[2]),
                extra_modes=extra,
                spoil=tap_spoil,
                rng=gen,
                source=f"{source_prefix}_{i + 1:02d}",
                **tap_kwargs,
            )
        )
    return tuple(out)


class Multiscan(NamedTuple):
    """Relaxed and tensed multiscans of one muscle with the state that made them."""

    relaxed: tuple[Recording, ...]
    tensed: tuple[Recording, ...]
    state: MuscleState
    deviations: Deviations | None = None


def simulate_muscle(
    state: MuscleState,
    *,
    k_relaxed: int = 8,
    k_tensed: int = 8,
    n_modes: int = 1,
    deviations: Deviations | None = None,
    rng: RNGLike = None,
    **multiscan_kwargs,
) -> Multiscan:
    r"""Simulate relaxed and tensed multiscans of a muscle given ``(Pi_d, Pi_T, f0_hz)``.

    The relaxed state has ``Pi_T = 0``; both states share the decay rate
    ``alpha = d / 2M`` unless ``state.r_alpha != 1`` (see
    :class:`~bayesmuscle.model.MuscleState`).

    Parameters
    ----------
    state : MuscleState
        The truth: ``Pi_d = d / (2 sqrt(M k))`` and ``Pi_T = K_T / k`` of the
        physical parameters, also with the exact layer (module docstring).
    k_relaxed, k_tensed : int, default 8
        Taps per state (either may be 0).
    n_modes : int, default 1
        Odd modes per tap (2 adds mode 3, with frequency
        :math:`\omega_0\sqrt{1 + 9\Pi_T}`, driven by the same force as mode 1).
    deviations : Deviations, optional
        Deviations from the one-mode model (:mod:`bayesmuscle.deviations`): the
        tensed state's mode 3 at ``third_mode_fraction`` of mode 1's amplitude (not
        with ``n_modes > 1``), the exact layer (not with ``layer_time_constant_s``
        in ``multiscan_kwargs``), AR(1) noise, creep, and the spoiled tap of each
        multiscan. ``None`` draws exactly what the clean simulation draws.
    rng : numpy.random.Generator, int or None
    **multiscan_kwargs
        Passed to :func:`simulate_multiscan` (scatter, ``snr_db``,
        ``layer_time_constant_s``, ...).

    Returns
    -------
    Multiscan
        With ``deviations`` as given.
    """
    gen = as_generator(rng)
    dev_kwargs: dict = {}
    if deviations is not None:
        if deviations.third_mode_fraction > 0 and n_modes > 1:
            raise ValueError("give n_modes > 1 or a third_mode_fraction, not both")
        if deviations.layer_time_constant_s is not None:
            if multiscan_kwargs.get("layer_time_constant_s") is not None:
                raise ValueError("give layer_time_constant_s once (here or in deviations)")
            dev_kwargs["layer_time_constant_s"] = deviations.layer_time_constant_s
        if deviations.noise_ar1_rho > 0:
            dev_kwargs["noise_ar1_rho"] = deviations.noise_ar1_rho
        if deviations.creep_fraction != 0:
            dev_kwargs["creep_fraction"] = deviations.creep_fraction
            dev_kwargs["creep_time_constant_s"] = deviations.creep_time_constant_s
    scans: list[tuple[Recording, ...]] = []
    for tensed, k, label in ((False, k_relaxed, "relaxed"), (True, k_tensed, "tensed")):
        if k == 0:
            scans.append(())
            continue
        first = state.mode(1, tensed=tensed)
        extra = [state.mode(2 * i + 1, tensed=tensed) for i in range(1, n_modes)]
        kwargs = dict(dev_kwargs)
        if deviations is not None:
            if tensed and deviations.third_mode_fraction > 0:
                extra = [state.mode(3, tensed=True)]
                kwargs["extra_mode_amplitudes"] = (deviations.third_mode_fraction,)
            kwargs["spoil"] = deviations.spoil(tensed)
        scans.append(
            simulate_multiscan(
                first,
                k,
                extra_modes=extra,
                rng=gen,
                source_prefix=label,
                **{**multiscan_kwargs, **kwargs},
            )
        )
    return Multiscan(scans[0], scans[1], state, deviations)


def save_multiscan(multiscan: Multiscan, folder: str | os.PathLike[str]) -> list[Path]:
    """Write a multiscan as tap CSVs (``relaxed_01.csv``, ...) and ``truth.json``.

    Parameters
    ----------
    multiscan : Multiscan
    folder : str or path-like
        Created if missing.

    Returns
    -------
    list of pathlib.Path
        The tap files written, relaxed first.
    """
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    truth: dict = {"state": asdict(multiscan.state), "taps": {}}
    if multiscan.deviations is not None:
        truth["deviations"] = multiscan.deviations.to_dict()
    for rec in (*multiscan.relaxed, *multiscan.tensed):
        p = out / f"{rec.source}.csv"
        write_tap_csv(rec, p)
        paths.append(p)
        if isinstance(rec.truth, TapTruth):
            truth["taps"][p.name] = rec.truth.to_dict()
    atomic_write_text(out / "truth.json", json.dumps(truth, indent=2, default=float) + "\n")
    return paths
