r"""Quality control of one tap: the device's flags with a reason, and residual checks.

Flags (the device's categories, ``PHYSICS.md`` section 7), each decided on the fitted
tap model (:mod:`~bayesmuscle.inference.tap_select`) at its posterior mode:

``insufficient_oscillation``
    Fewer than two positive peaks after the tap: local maxima of the window minus the
    model's non-oscillating part (offset, creep, relaxation), at least
    :data:`PEAK_Z` marginal noise sd high and half a period of mode 1 apart.
``probe_jump_off``
    The probe leaves the skin mid-oscillation, so the oscillation stops: the window is
    split at every quarter period (from one period in to 1.5 periods before the end);
    the oscillating part of the model :math:`\mu_{osc}` is scaled to the data on each
    side, :math:`\gamma = \langle y - \mu_{base}, \mu_{osc}\rangle /
    \langle \mu_{osc}, \mu_{osc}\rangle`; the tap is flagged where the tail keeps less
    than :data:`JUMP_TAIL_MAX` of the oscillation the head shows, the difference
    being more than :data:`JUMP_Z` of its standard error (AR(1)-corrected). A signal
    that ends in a flat run (constant samples for 2 ms or more) is flagged too.
``excessive_noise``
    A spike burst: prewhitened residuals (innovations) beyond :data:`SPIKE_Z` robust
    standard deviations (1.4826 MAD; a Gaussian sample of 10^4 exceeds 6 sd with
    probability 2e-5); or an oscillation less than :data:`MIN_SNR_DB` above the
    noise (the window's mean square of :math:`\mu_{osc}` against the noise's marginal
    variance).

A flagged tap is kept, never silently dropped: its estimate is computed as for any
other tap and carries the flags and reasons; the muscle-level models decide its use.

Residual checks (:class:`TapChecks`)
    Ljung-Box :math:`Q = N(N+2)\sum_{l=1}^{L} r_l^2/(N-l)` on the first
    :data:`LB_LAGS` autocorrelations :math:`r_l` of the innovations (white under the
    chosen noise model), referred to :math:`\chi^2_{L-q}` (``q`` = 1 for an estimated
    AR(1) coefficient); and a posterior predictive p-value filled in by the tap
    posterior (:mod:`~bayesmuscle.inference.tap_posterior`).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.signal import find_peaks
from scipy.stats import chi2

from .tap_data import TapData
from .tap_family import TapModel, family_conditional, family_mean_signal, innovations
from .tap_select import ModelFit

__all__ = [
    "JUMP_TAIL_MAX",
    "JUMP_Z",
    "LB_LAGS",
    "MIN_SNR_DB",
    "PEAK_Z",
    "QC_CATEGORIES",
    "SPIKE_Z",
    "TapChecks",
    "ljung_box",
    "quality_checks",
    "split_mean",
]

#: The device's quality categories.
QC_CATEGORIES = ("insufficient_oscillation", "probe_jump_off", "excessive_noise")
#: Height of a counted positive peak [marginal noise sd].
PEAK_Z = 4.0
#: Spike threshold [robust sd of the innovations].
SPIKE_Z = 6.0
#: Lowest acceptable oscillation-to-noise ratio of the window [dB].
MIN_SNR_DB = 6.0
#: Jump-off: the tail keeps at most this fraction of the head's oscillation ...
JUMP_TAIL_MAX = 0.5
#: ... and the drop exceeds this many standard errors.
JUMP_Z = 8.0
#: Lags of the Ljung-Box statistic.
LB_LAGS = 20
#: Shortest flat run at the end of a signal flagged as a jump-off [s].
FLAT_RUN_S = 0.002


class TapChecks(NamedTuple):
    """QC flags and residual checks of one tap.

    Attributes
    ----------
    flags : tuple of str
        Raised categories of :data:`QC_CATEGORIES`.
    reasons : tuple of str
        One plain-language reason per flag.
    n_positive_peaks : int
        Positive peaks counted after the tap.
    snr_db : float
        Oscillation-to-noise ratio of the window [dB].
    ljung_box_q, ljung_box_p : float
        Ljung-Box statistic of the innovations and its p-value.
    ljung_box_lags : int
    max_abs_z : float
        Largest innovation in robust sd.
    ppp : float or None
        Posterior predictive p-value (``None`` until a posterior fills it in).
    """

    flags: tuple[str, ...]
    reasons: tuple[str, ...]
    n_positive_peaks: int
    snr_db: float
    ljung_box_q: float
    ljung_box_p: float
    ljung_box_lags: int
    max_abs_z: float
    ppp: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON object ``qc``: flags, reasons and the checks."""
        return {
            "flags": list(self.flags),
            "reasons": list(self.reasons),
            "n_positive_peaks": int(self.n_positive_peaks),
            "snr_db": float(self.snr_db),
            "ljung_box_q": float(self.ljung_box_q),
            "ljung_box_p": float(self.ljung_box_p),
            "ljung_box_lags": int(self.ljung_box_lags),
            "max_abs_z": float(self.max_abs_z),
            "ppp": None if self.ppp is None else float(self.ppp),
        }


def ljung_box(z: NDArray, lags: int, n_fitted: int = 0) -> tuple[NDArray, NDArray]:
    """Ljung-Box statistic of ``z`` on lags ``1..lags`` and its chi-square p-value.

    Works on the last axis (``z`` may hold many series; autocorrelations by FFT); ``n_fitted``
    parameters of the noise model reduce the degrees of freedom.
    """
    x = np.asarray(z, dtype=float)
    x = x - x.mean(axis=-1, keepdims=True)
    n = x.shape[-1]
    n_fft = 1 << math.ceil(math.log2(n + lags + 1))
    spec = np.fft.rfft(x, n_fft, axis=-1)
    acov = np.fft.irfft(spec.real**2 + spec.imag**2, n_fft, axis=-1)[..., : lags + 1]
    r = acov[..., 1:] / acov[..., :1]
    q = n * (n + 2) * np.sum(r * r / (n - np.arange(1, lags + 1)), axis=-1)
    return q, chi2.sf(q, max(lags - n_fitted, 1))


def split_mean(
    model: TapModel, phi: NDArray, coef: NDArray, data: TapData
) -> tuple[NDArray, NDArray]:
    """Oscillating part (modes) and the rest (offset, relaxation, creep) of the mean signal."""
    n_osc = 2 * (1 + (model.mode3 != "no"))
    osc = coef.copy()
    osc[:, n_osc:] = 0.0
    mu_osc = family_mean_signal(model, phi, osc, data)
    base = coef.copy()
    base[:, :n_osc] = 0.0
    return mu_osc, family_mean_signal(model, phi, base, data)


def _count_peaks(x: NDArray, sd: float, f1_hz: float, dt_s: float) -> int:
    distance = max(1, int(0.5 / (f1_hz * dt_s)))
    peaks, _ = find_peaks(x, height=PEAK_Z * sd, distance=distance)
    return int(peaks.size)


def _jump_off(x: NDArray, mu_osc: NDArray, sd_scale: float, f1_hz: float, data: TapData):
    """The strongest loss of oscillation at a split point: ``(z, t_s, gamma_tail)`` or None."""
    n = x.size
    period = 1.0 / (f1_hz * data.dt_s)
    step = max(1, int(period / 4))
    starts = np.arange(int(period), int(n - 1.5 * period), step)
    if starts.size == 0:
        return None
    cx = np.concatenate([[0.0], np.cumsum(x * mu_osc)])
    ce = np.concatenate([[0.0], np.cumsum(mu_osc * mu_osc)])
    e_head, e_tail = ce[starts], ce[-1] - ce[starts]
    ok = (e_head > 0) & (e_tail > 0)
    if not ok.any():
        return None
    starts, e_head, e_tail = starts[ok], e_head[ok], e_tail[ok]
    g_head = cx[starts] / e_head
    g_tail = (cx[-1] - cx[starts]) / e_tail
    se = sd_scale * np.sqrt(1.0 / e_head + 1.0 / e_tail)
    z = (g_head - g_tail) / se
    hit = (g_tail < JUMP_TAIL_MAX * g_head) & (z > JUMP_Z)
    if not hit.any():
        return None
    k = int(np.argmax(np.where(hit, z, -np.inf)))
    return float(z[k]), float(data.t_start_s + starts[k] * data.dt_s), float(g_tail[k] / g_head[k])


def _flat_tail(y: NDArray, dt_s: float) -> int:
    """Length of the run of identical samples at the end of ``y``."""
    diff = np.flatnonzero(np.diff(y) != 0)
    return int(y.size - 1 - diff[-1]) if diff.size else int(y.size)


def quality_checks(data: TapData, fit: ModelFit) -> TapChecks:
    """QC flags with reasons and the Ljung-Box check of one fitted tap (module docstring).

    Parameters
    ----------
    data : TapData
    fit : ModelFit
        The chosen model's fit (:func:`~bayesmuscle.inference.tap_select.select_model`).

    Returns
    -------
    TapChecks
    """
    model = fit.model
    phi = fit.phi[None]
    cond = family_conditional(model, phi, data)
    mu_osc, base = split_mean(model, phi, cond.coef, data)
    mu_osc, base = mu_osc[0], base[0]
    y = data.acceleration_m_s2
    rho = float(cond.rho[0])
    sigma = math.sqrt(max(float(cond.scale_s[0]) / cond.dof, 1e-300))
    sd_marg = sigma / math.sqrt(1.0 - rho * rho)
    e = innovations(y - mu_osc - base, rho)
    f1 = math.exp(fit.phi[1])
    flags: list[str] = []
    reasons: list[str] = []

    x = y - base
    n_peaks = _count_peaks(x, sd_marg, f1, data.dt_s)
    if n_peaks < 2:
        flags.append("insufficient_oscillation")
        reasons.append(
            f"only {n_peaks} positive peak(s) of at least {PEAK_Z:g} noise sd after the tap "
            "(the device needs two)"
        )
    # the oscillation's standard error scale under AR(1) noise at low frequency
    sd_scale = sd_marg * math.sqrt((1 + max(rho, 0.0)) / (1 - max(rho, 0.0)))
    jump = _jump_off(x, mu_osc, sd_scale, f1, data)
    flat = _flat_tail(y, data.dt_s)
    if jump is not None:
        z, t_s, frac = jump
        flags.append("probe_jump_off")
        reasons.append(
            f"the oscillation stops at about t = {t_s * 1e3:.0f} ms (the rest keeps "
            f"{max(frac, 0.0) * 100:.0f} % of it, {z:.0f} standard errors below): the probe "
            "left the skin"
        )
    elif flat * data.dt_s >= FLAT_RUN_S and flat >= 4:
        flags.append("probe_jump_off")
        reasons.append(
            f"the signal is constant for its last {flat * data.dt_s * 1e3:.1f} ms: "
            "the recording ends abruptly"
        )
    mad = float(np.median(np.abs(e - np.median(e))))
    z_rob = np.abs(e - np.median(e)) / max(1.4826 * mad, 1e-300)
    max_z = float(z_rob.max())
    spikes = np.flatnonzero(z_rob > SPIKE_Z)
    snr_db = 10.0 * math.log10(max(float(np.mean(mu_osc * mu_osc)), 1e-300) / sd_marg**2)
    noisy = []
    if spikes.size:
        t_first = data.t_start_s + spikes[0] * data.dt_s
        noisy.append(
            f"{spikes.size} sample(s) beyond {SPIKE_Z:g} robust noise sd (largest "
            f"{max_z:.0f} sd, first at t = {t_first * 1e3:.0f} ms): a spike burst"
        )
    if snr_db < MIN_SNR_DB:
        noisy.append(
            f"the oscillation is only {snr_db:.1f} dB above the noise (< {MIN_SNR_DB:g} dB)"
        )
    if noisy:
        flags.append("excessive_noise")
        reasons.append("; ".join(noisy))
    lb_q, lb_p = ljung_box(e / sigma, LB_LAGS, int(model.noise == "ar1"))
    return TapChecks(
        tuple(flags), tuple(reasons), n_peaks, snr_db, float(lb_q), float(lb_p), LB_LAGS, max_z
    )
