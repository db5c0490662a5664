"""Device-style parameters of one tap: what a myotonometer reports (F, S, D, R, C).

Definitions follow the MyotonPRO User Manual (Appendix 2, "The formulas and legend
of the acceleration graph") and ``docs/physics.md`` section 4:

* ``F = f_max`` [Hz], the peak of the spectrum (FFT) of the free oscillation
  (MyotonPRO); the Myoton-3 variant ``F = 1 / (t_3 - t_1)`` from the times of two
  successive same-sign acceleration peaks is :attr:`DeviceParameters.F_peak_hz`.
* ``D = ln(a_1 / a_3)``, logarithmic decrement of two successive same-sign
  acceleration peaks one damped period apart (the paper's beta, eq. 1).
* ``S = a_max m_probe / delta_l`` [N/m], dynamic stiffness: the first peak
  acceleration ``a_max = |a_1|`` (at maximal displacement) times the probe mass
  over the maximal displacement ``delta_l`` (acceleration integrated twice from
  the tap's onset, starting at rest).
* ``R = t_R - t_1`` [ms], mechanical stress relaxation time: from the time of
  maximal displacement ``t_1`` to the time ``t_R`` the displacement first returns
  to its equilibrium (zero).
* ``C = R / (t_1 - t_T)``, creep as a Deborah number: relaxation time over
  deformation time, ``t_T`` the tap's onset.

How peaks are found: a rough offset (the median of the free oscillation's last
quarter) is removed; candidate extremes are located on a copy low-pass filtered
without phase shift (4th-order Butterworth, ``filtfilt``, cutoff
:data:`LOWPASS_HZ`); each extreme's time and value are then refined by a
least-squares parabola through the *unfiltered* samples within 1/16 of a period on
either side (all after the tap force ends), and the offset is re-estimated from
triples of successive extremes before it is subtracted from the peaks. A free
damped sinusoid one period later is the same curve scaled by ``exp(-beta)``, so
this local fit gives the ratio of two peaks without bias; the filter is used only to
find them, because its response to the end of the tap force would bias the first
peak. ``a_1`` is the first extreme after the tap force ends in the polarity of the
largest post-tap extreme.

These figures are the baseline users know and the sampler's starting point; they
are not the posterior.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ._robust import second_difference_noise_sd
from .errors import InputError
from .recording import MAX_FREQUENCY_HZ, MIN_FREQUENCY_HZ, Recording

__all__ = [
    "DEFAULT_PROBE_MASS_KG",
    "DEVICE_JSON_KEYS",
    "LOWPASS_HZ",
    "DeviceParameters",
    "device_parameters",
]

#: Default probe mass [kg]. Calibrated on the bundled real export
#: (``data/myoton_export_anon.csv``): the median over its 2,970 taps of
#: ``S / (2 pi F)^2``, the mass for which an undamped oscillator's
#: ``a_max / delta_l = omega^2`` reproduces the device's S, is 0.039 kg.
DEFAULT_PROBE_MASS_KG = 0.039
#: Cutoff of the zero-phase low-pass filter applied before peak picking [Hz].
LOWPASS_HZ = 2.0 * MAX_FREQUENCY_HZ


#: Keys of the JSON ``device`` object (:meth:`DeviceParameters.to_dict`).
DEVICE_JSON_KEYS: tuple[str, ...] = ("F_hz", "D", "S_n_per_m", "R_ms", "C", "F_peak_hz")


class DeviceParameters(NamedTuple):
    """What a myotonometer reports for one tap.

    Attributes
    ----------
    F_hz : float
        Spectral-peak frequency of the free oscillation [Hz] (MyotonPRO).
    F_peak_hz : float
        Peak-timing frequency ``1 / (t_3 - t_1)`` [Hz] (Myoton-3).
    D : float
        Logarithmic decrement ``ln(a_1 / a_3)`` (dimensionless).
    S_n_per_m : float or None
        Dynamic stiffness [N/m]; ``None`` when the recording does not start at the
        tap's onset (the displacement cannot be integrated).
    R_ms : float
        Mechanical stress relaxation time ``t_R - t_1`` [ms].
    C : float
        Creep, ``R / (t_1 - t_T)`` (dimensionless).
    a1_m_s2, a3_m_s2 : float
        The two peaks of D (signed, offset removed) [m/s^2].
    t1_s, t3_s : float
        Their times from the tap's onset [s].
    offset_m_s2 : float
        Offset removed from the peaks [m/s^2] (from triples of successive
        extremes; the median of the free oscillation's last quarter if none is
        usable).
    """

    F_hz: float
    F_peak_hz: float
    D: float
    S_n_per_m: float | None
    R_ms: float
    C: float
    a1_m_s2: float
    a3_m_s2: float
    t1_s: float
    t3_s: float
    offset_m_s2: float

    def to_dict(self) -> dict[str, Any]:
        """The JSON ``device`` object: ``F_hz, D, S_n_per_m, R_ms, C`` (plus ``F_peak_hz``)."""
        return {k: getattr(self, k) for k in DEVICE_JSON_KEYS}


def _refine(y: NDArray, k: int, h: int = 1) -> tuple[float, float]:
    """Vertex of the least-squares parabola through samples ``k-h .. k+h``.

    The window shrinks symmetrically near the ends of ``y``. Returns (fractional
    index, value); the sample itself where the parabola is degenerate.
    """
    h = min(h, k, y.size - 1 - k)
    if h < 1:
        return float(k), float(y[k])
    u = np.arange(-h, h + 1, dtype=float)
    c2, c1, c0 = np.polyfit(u, y[k - h : k + h + 1], 2)
    if c2 == 0:
        return float(k), float(y[k])
    delta = -c1 / (2.0 * c2)
    if abs(delta) > h:
        return float(k), float(y[k])
    return k + delta, float(c0 + c1 * delta + c2 * delta * delta)


def _true_extremes(y: NDArray, cand: NDArray, h: int) -> NDArray:
    """Candidates moved to the largest raw sample within ``h``, kept if interior maxima.

    Rejects the filter's artefacts near the end of the tap force, where the raw
    signal is still falling from the tap and has no extreme of its own.
    """
    out: list[int] = []
    for k in cand:
        lo, hi = max(int(k) - h, 0), min(int(k) + h + 1, y.size)
        j = lo + int(np.argmax(y[lo:hi]))
        interior = 0 < j < y.size - 1 and y[j] >= y[j - 1] and y[j] >= y[j + 1]
        if interior and (not out or j != out[-1]):
            out.append(j)
    return np.asarray(out, dtype=int)


def _offset_from_extremes(
    raw: NDArray, pos: NDArray, neg: NDArray, h: int, fallback: float
) -> float:
    """Offset from triples of successive extremes of a damped sinusoid.

    Successive extremes ``e0, e1, e2`` (half a damped period apart) about an offset
    ``c`` form a geometric sequence, ``(e1 - c)^2 = (e0 - c)(e2 - c)``, so
    ``c = (e0 e2 - e1^2) / (e0 + e2 - 2 e1)``. The median over the triples among
    the first six extremes is returned (``fallback`` if none is usable).
    """
    idx = np.sort(np.concatenate((pos, neg)))[:6]
    vals = np.array([_refine(raw, int(k), h)[1] for k in idx])
    est = []
    for e0, e1, e2 in zip(vals[:-2], vals[1:-1], vals[2:], strict=True):
        den = e0 + e2 - 2.0 * e1
        if (e0 - e1) * (e2 - e1) > 0 and den != 0:  # alternating extremes
            est.append((e0 * e2 - e1 * e1) / den)
    return float(np.median(est)) if est else fallback


def _spectral_peak_hz(x: NDArray, fs_hz: float) -> float:
    n_fft = 1 << max(16, math.ceil(math.log2(8 * x.size)))
    spec = np.abs(np.fft.rfft(x - x.mean(), n_fft))
    freqs = np.fft.rfftfreq(n_fft, 1.0 / fs_hz)
    band = (freqs >= 0.5 * MIN_FREQUENCY_HZ) & (freqs <= 1.5 * MAX_FREQUENCY_HZ)
    idx = np.flatnonzero(band)
    k = int(idx[np.argmax(spec[idx])])
    kf, _ = _refine(np.log(spec + 1e-300), k)
    return float(kf * fs_hz / n_fft)


def device_parameters(
    recording: Recording, *, m_probe_kg: float = DEFAULT_PROBE_MASS_KG
) -> DeviceParameters:
    """Compute the device-style parameters F, S, D, R, C of one tap.

    Parameters
    ----------
    recording : Recording
        One tap, time from the tap's onset.
    m_probe_kg : float, default :data:`DEFAULT_PROBE_MASS_KG` (0.039 kg)
        Probe mass for the dynamic stiffness S [kg].

    Returns
    -------
    DeviceParameters

    Raises
    ------
    InputError
        If fewer than two same-sign peaks follow the tap (no measurable
        oscillation).
    """
    # imported here: scipy.signal takes a second to import, and the command line
    # reads this module's constants at start-up
    from scipy.integrate import cumulative_trapezoid
    from scipy.signal import butter, find_peaks, sosfiltfilt

    if not (m_probe_kg > 0 and math.isfinite(m_probe_kg)):
        raise ValueError("m_probe_kg must be positive")
    where = recording.source or "recording"
    fs = recording.fs_hz
    t_all = recording.time_s
    acc = recording.acceleration_m_s2
    k0 = recording.free_start_index
    free = acc[k0:]
    rough_offset = float(np.median(free[3 * free.size // 4 :]))
    cutoff = min(LOWPASS_HZ, 0.45 * fs)
    sos = butter(4, cutoff, btype="low", fs=fs, output="sos")
    xf = sosfiltfilt(sos, acc - rough_offset) if acc.size > 30 else acc - rough_offset
    xfree = xf[k0:]
    # polarity of the dominant post-tap extreme
    sign = 1.0 if np.max(xfree) >= -np.min(xfree) else -1.0
    y = sign * xfree
    min_dist = max(1, int(fs / (1.5 * MAX_FREQUENCY_HZ)))
    # noise sd from second differences (the smooth oscillation nearly cancels there)
    noise_sd = second_difference_noise_sd(free)
    prominence = max(4.0 * noise_sd, 1e-3 * float(np.max(np.abs(y))))
    pos, _ = find_peaks(y, distance=min_dist, prominence=prominence)
    neg, _ = find_peaks(-y, distance=min_dist, prominence=prominence)
    # refine on the unfiltered signal within 1/16 of a (rough) period of each extreme
    f_rough = fs / float(np.median(np.diff(pos))) if pos.size >= 2 else MAX_FREQUENCY_HZ
    h = max(1, round(fs / (16.0 * f_rough)))
    pos = _true_extremes(sign * free, pos, h)
    neg = _true_extremes(-sign * free, neg, h)
    if pos.size < 2:
        raise InputError(
            where,
            "fewer than two oscillation peaks follow the tap, so no decrement can be measured",
            "check the probe contact; the tap may be overdamped or too noisy",
        )
    offset = _offset_from_extremes(free, pos, neg, h, rough_offset)
    h = min(h, int(pos[0]))  # the same window for both peaks keeps their ratio exact
    i1, v1 = _refine(free, int(pos[0]), h)
    i3, v3 = _refine(free, int(pos[1]), h)
    v1, v3 = sign * (v1 - offset), sign * (v3 - offset)
    if v3 <= 0 or v1 <= 0:
        raise InputError(where, "the oscillation peaks are not of one sign", "repeat the tap")
    t1 = recording.t0_s + (k0 + i1) / fs
    t3 = recording.t0_s + (k0 + i3) / fs
    D = math.log(v1 / v3)
    F_peak = 1.0 / (t3 - t1)
    F_spec = _spectral_peak_hz(xfree, fs)
    starts_at_onset = recording.t0_s <= 0.5 / fs
    k1 = k0 + round(i1)
    horizon = k1 + int(0.75 * fs / F_peak) + 1  # t_R lies within 3/4 period of t_1
    kr = None
    S = None
    if starts_at_onset:
        a = np.where(t_all >= 0, acc - offset, 0.0)
        v = cumulative_trapezoid(a, dx=1.0 / fs, initial=0.0)
        disp = cumulative_trapezoid(v, dx=1.0 / fs, initial=0.0)
        quarter = int(0.25 * fs / F_peak)
        delta_l = float(np.max(np.abs(disp[max(k1 - quarter, 0) : k1 + quarter + 1])))
        S = float(v1 * m_probe_kg / delta_l) if delta_l > 0 else None
        # displacement returns to equilibrium: its first sign change after t_1
        dsign = -sign  # displacement is opposite to acceleration at the extreme
        after = np.flatnonzero(np.sign(disp[k1:horizon]) != dsign)
        if after.size:
            kr, src = k1 + int(after[0]), disp
    if kr is None:  # no onset, or drift: the acceleration's zero crossing (x ~ -a / omega^2)
        after = np.flatnonzero(np.sign(xf[k1:horizon]) != sign)
        if after.size:
            kr, src = k1 + int(after[0]), xf
    if kr is None or kr <= 0:
        raise InputError(where, "the oscillation never returns to equilibrium", "repeat the tap")
    ya, yb = src[kr - 1], src[kr]
    frac = ya / (ya - yb) if ya != yb else 0.0
    t_R = recording.t0_s + (kr - 1 + frac) / fs
    R_ms = (t_R - t1) * 1e3
    C = (t_R - t1) / t1 if t1 > 0 else math.nan
    return DeviceParameters(
        F_hz=float(F_spec),
        F_peak_hz=float(F_peak),
        D=float(D),
        S_n_per_m=None if S is None else float(S),
        R_ms=float(R_ms),
        C=float(C),
        a1_m_s2=float(sign * v1),
        a3_m_s2=float(sign * v3),
        t1_s=float(t1),
        t3_s=float(t3),
        offset_m_s2=float(offset),
    )
