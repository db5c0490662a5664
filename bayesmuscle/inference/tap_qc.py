r"""Quality control of one tap: the device's flags with a reason, and residual checks.

Flags (the device's categories, ``docs/physics.md`` section 7), each decided on the fitted
tap model (:mod:`~bayesmuscle.inference.tap_select`) at its posterior mode:

``insufficient_oscillation``
    Fewer than two positive peaks after the tap: local maxima of the window minus the
    model's non-oscillating part (offset, creep, relaxation), at least
    :data:`PEAK_Z` marginal noise sd high and half a period of mode 1 apart.
``probe_jump_off``
    The probe leaves the skin mid-oscillation, so the oscillation stops. Screen: with
    the fitted model's nonlinear parameters held, the window is split at every quarter
    period ``c`` (from one period in); the model's linear part is refitted to the
    samples before ``c`` (prefix sums of its normal equations) and a constant to the
    rest; the split that most lowers the residual sum of squares, by a log-likelihood
    ratio :math:`\tfrac N2 \ln(R_{full}/R_c)` over :data:`JUMP_LLR`, is a candidate.
    Confirmation: the tap's model is refitted to the window before the split, and its
    oscillation extrapolated into the rest must be clearly visible (energy over
    :data:`JUMP_VISIBLE` noise variances, AR(1)-corrected) and not followed by the data
    (at most :data:`JUMP_TAIL_MAX` of it, by least squares), both a quarter period (the
    screen's resolution) away from the split. A signal that ends in a
    flat run (constant samples for 2 ms or more) is flagged too.
``excessive_noise``
    A spike burst: two or more prewhitened residuals (innovations) beyond
    :data:`SPIKE_Z` robust standard deviations (1.4826 MAD; a Gaussian sample of 10^4
    exceeds 6 sd with probability 2e-5), or one beyond twice that; or an oscillation
    less than :data:`MIN_SNR_DB` above the noise (the window's mean square of
    :math:`\mu_{osc}` against the noise's marginal variance).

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

from .._robust import robust_sd
from .tap_data import TapData
from .tap_family import TapModel
from .tap_linear import family_conditional, family_mean_signal, innovations
from .tap_select import ModelFit

__all__ = [
    "JUMP_LLR",
    "JUMP_TAIL_MAX",
    "JUMP_VISIBLE",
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
#: Jump-off screen: log-likelihood ratio of a split into "model, then constant".
JUMP_LLR = 15.0
#: Jump-off confirmation: the extrapolated oscillation's energy in noise variances ...
JUMP_VISIBLE = 50.0
#: ... of which the data after the split follow at most this fraction.
JUMP_TAIL_MAX = 0.5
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
    from scipy.stats import chi2  # here: the CLI's start-up stays light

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
    from scipy.signal import find_peaks

    peaks, _ = find_peaks(x, height=PEAK_Z * sd, distance=distance)
    return int(peaks.size)


def jump_profile(
    model: TapModel, phi: NDArray, data: TapData, first: int, step: int
) -> tuple[float, int]:
    r"""Best split of the window into "model, then a constant" at the model's ``phi``.

    Returns ``(llr, c)``: :math:`\tfrac N2\ln(R_{full}/R_c)` (white-noise metric; a
    screen, not a test) and the split index; ``(0, -1)`` if the window is too short.
    """
    y = data.acceleration_m_s2
    n = y.size
    cand = np.arange(first, n - 2 * step, step)
    if cand.size == 0:
        return 0.0, -1
    m = model.n_linear + 1
    eye = np.eye(m)
    x = family_mean_signal(model, np.repeat(phi[None], m, axis=0), eye, data).T  # (N, m)
    scale = np.sqrt(np.sum(x * x, axis=0))
    x = x / scale
    gram = np.cumsum(x[:, :, None] * x[:, None, :], axis=0)
    rhs = np.cumsum(x * y[:, None], axis=0)
    yy = np.cumsum(y * y)
    ys = np.cumsum(y)
    g_c = gram[cand - 1] + 1e-12 * eye
    h_c = rhs[cand - 1]
    try:
        sol = np.linalg.solve(g_c, h_c[..., None])[..., 0]
    except np.linalg.LinAlgError:
        return 0.0, -1
    rss_head = yy[cand - 1] - np.sum(h_c * sol, axis=1)
    n_tail = n - cand
    s_tail = ys[-1] - ys[cand - 1]
    rss_tail = (yy[-1] - yy[cand - 1]) - s_tail * s_tail / n_tail
    full = np.linalg.lstsq(x, y, rcond=None)[0]
    rss_full = float(np.sum((y - x @ full) ** 2))
    total = np.maximum(rss_head + rss_tail, 1e-300)
    k = int(np.argmin(total))
    return float(0.5 * n * math.log(rss_full / total[k])), int(cand[k])


def _jump_confirmed(
    fit: ModelFit, data: TapData, split: int, tail_start: int
) -> tuple[float, float] | None:
    """Refit before ``split``; ``(visibility, followed fraction)`` of its extrapolation.

    Both are measured from ``tail_start`` on.
    """
    from .tap_family import FamilyPrior
    from .tap_select import fit_model

    y = data.acceleration_m_s2
    head = TapData.from_arrays(y[:split], data.dt_s, data.t_start_s, data.source)
    prior = FamilyPrior()
    box = prior.bounds(fit.model, data.dt_s)
    start = np.clip(fit.phi, box[0], box[1])
    try:
        hfit = fit_model(fit.model, head, prior, start, 0.5 * fit.sd)
    except (ValueError, np.linalg.LinAlgError):
        return None
    cond = family_conditional(fit.model, hfit.phi[None], head)
    if not np.all(np.isfinite(cond.coef)):
        return None
    mu_osc, _ = split_mean(fit.model, hfit.phi[None], cond.coef, data)
    if tail_start >= y.size - 2:
        return None
    tail = mu_osc[0, tail_start:]
    tail = tail - tail.mean()
    rho = max(float(cond.rho[0]), 0.0)
    # marginal variance, times the AR(1) spectrum's excess at low frequencies
    var = float(cond.scale_s[0]) / cond.dof / (1.0 - rho) ** 2
    energy = float(tail @ tail)
    if energy <= 0 or var <= 0:
        return None
    yt = y[tail_start:] - y[tail_start:].mean()
    return energy / var, float(yt @ tail) / energy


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

    # robust noise scale (spikes and misfit do not raise the peak threshold)
    sd_robust = robust_sd(e) / math.sqrt(1.0 - rho * rho)
    x = y - base
    n_peaks = _count_peaks(x, min(sd_marg, sd_robust), f1, data.dt_s)
    if n_peaks < 2:
        flags.append("insufficient_oscillation")
        reasons.append(
            f"only {n_peaks} positive peak(s) of at least {PEAK_Z:g} noise sd after the tap "
            "(the device needs two)"
        )
    period = 1.0 / (f1 * data.dt_s)
    llr, split = jump_profile(model, fit.phi, data, max(int(period), 8), max(int(period / 4), 1))
    jump = None
    if llr > JUMP_LLR:
        # refit before the split and compare after it, a quarter period (the screen's
        # resolution) away on either side
        quarter = max(int(period / 4), 1)
        conf = _jump_confirmed(fit, data, max(split - quarter, int(period)), split + quarter)
        if conf is not None and conf[0] > JUMP_VISIBLE and conf[1] < JUMP_TAIL_MAX:
            jump = conf
    flat = _flat_tail(y, data.dt_s)
    if jump is not None:
        t_s = data.t_start_s + split * data.dt_s
        flags.append("probe_jump_off")
        reasons.append(
            f"the oscillation stops at about t = {t_s * 1e3:.0f} ms: the data after it follow "
            f"{max(jump[1], 0.0) * 100:.0f} % of the oscillation the tap's start predicts "
            "there: the probe left the skin"
        )
    elif flat * data.dt_s >= FLAT_RUN_S and flat >= 4:
        flags.append("probe_jump_off")
        reasons.append(
            f"the signal is constant for its last {flat * data.dt_s * 1e3:.1f} ms: "
            "the recording ends abruptly"
        )
    if jump is not None:  # the step at the jump is not a spike
        e = e.copy()
        e[max(split - 3, 0) : split + 4] = 0.0
    z_rob = np.abs(e - np.median(e)) / max(robust_sd(e), 1e-300)
    max_z = float(z_rob.max())
    spikes = np.flatnonzero(z_rob > SPIKE_Z)
    if spikes.size < 2 and max_z <= 2 * SPIKE_Z:  # one moderate outlier is not a burst
        spikes = spikes[:0]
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
