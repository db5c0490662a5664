r"""The filter's public functions: initial state, likelihood, noise fit, :func:`filter_tap`.

Why a module of its own: these are the entry points users call; they check the
recording, start the filter, fit its noise by maximum likelihood and assemble the
:class:`~bayesmuscle.filtering.types.FilterResult` from a forward pass
(:mod:`~bayesmuscle.filtering.forward`) and the smoother
(:mod:`~bayesmuscle.filtering.smoother`).

Noise
-----
``sigma_n``, ``sigma_log_T`` and the measurement sd ``sigma_z`` maximise the
filter's marginal log-likelihood :math:`\sum_k \log N(y_k; 0, S_k)` (``y_k`` the
innovation, ``S_k`` its variance) over the recording (:func:`fit_noise`): a coarse
grid over the two process noises, then L-BFGS-B on the three log-sds within bounds,
then a likelihood-ratio test that keeps a process noise at its floor unless it
raises the log-likelihood by more than 2. The floor is ``1e-5`` s^-1/2 (a drift of
``n`` of about ``6e-6`` over 0.4 s, far below the Cramér–Rao bound): on
constant-damping data the filter is then the constant-parameter fit, and on taps
whose damping changes the fitted ``sigma_n`` sets how fast ``n(tau)`` may follow.

Sampling rate and length
------------------------
The filter is designed and validated at the device's 3200 Hz. A recording sampled
faster than :data:`MAX_FILTER_FS_HZ` is decimated first by the integer factor
:math:`q = \lfloor f_s / 3200 \rfloor` (a polyphase anti-alias FIR,
:func:`scipy.signal.resample_poly`, so the oscillation keeps its phase), and at most
:data:`MAX_FILTER_SAMPLES` samples after the tap force are filtered: the free
oscillation of the admitted taps has decayed by then, and the work stays bounded
(a 100,000-sample recording at 20 kHz costs what a device's tap costs). Both are
said in :attr:`FilterResult.notes`.

Initialisation
--------------
The filter starts at the first sample after the tap force
(:attr:`~bayesmuscle.recording.Recording.free_start_index`) from the device-style
estimates (:func:`~bayesmuscle.device.device_parameters`): ``n`` from ``D``
(:func:`~bayesmuscle.model.n_from_beta`), ``T_*`` from the peak-timing frequency
``F_peak_hz`` and ``n``, the offset, and ``(q, q')`` from a least-squares phasor fit
of the first two periods with that frequency and decay; see :func:`initial_state`.
The filter is then run again from the smoothed first state with a prior ten times
the smoothed sds (``UKFConfig.passes``, :func:`filter_tap`), which removes the
linearisation loss of starting from rough values with wide sigma points (the
reported sd of ``n`` drops from about 1.3 to 1.0 times the Cramér–Rao bound).
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize

from .._robust import second_difference_noise_sd
from ..device import device_parameters
from ..errors import ConvergenceWarning, InputError
from ..model import n_from_beta
from ..recording import DEFAULT_FS_HZ, Recording, check_tap
from .forward import _Forward, _forward_fast, _innovations_fast
from .smoother import _smooth, _sym, _tracks, _valid_length
from .types import (
    _DIM,
    _IL,
    _IN,
    Estimate,
    FilterResult,
    NoiseFit,
    UKFConfig,
    UKFInitial,
    UKFNoise,
)

__all__ = [
    "MAX_FILTER_FS_HZ",
    "MAX_FILTER_SAMPLES",
    "filter_tap",
    "fit_noise",
    "initial_state",
    "log_likelihood",
    "prepare_recording",
]

#: Recordings sampled faster [Hz] are decimated to about the device's 3200 Hz.
MAX_FILTER_FS_HZ = 2.0 * DEFAULT_FS_HZ
#: Largest number of samples filtered after the tap force (0.64 s at 3200 Hz).
MAX_FILTER_SAMPLES = 2048


def prepare_recording(recording: Recording) -> tuple[Recording, tuple[str, ...]]:
    r"""The recording the filter runs on, and what was done to it (module docstring).

    Decimated by :math:`q = \lfloor f_s / 3200 \rfloor` when
    :math:`f_s >` :data:`MAX_FILTER_FS_HZ`, then cut to
    :data:`MAX_FILTER_SAMPLES` samples after the tap force. A recording within both
    limits is returned as it is, so preparing twice changes nothing.
    """
    rec, notes = recording, []
    if rec.fs_hz > MAX_FILTER_FS_HZ:
        from scipy.signal import resample_poly

        q = int(rec.fs_hz // DEFAULT_FS_HZ)
        acc = resample_poly(rec.acceleration_m_s2, 1, q, padtype="line")
        rec = rec.replace(acceleration_m_s2=acc, fs_hz=rec.fs_hz / q)
        notes.append(
            f"decimated by {q} from {recording.fs_hz:.6g} Hz to {rec.fs_hz:.6g} Hz "
            "(anti-alias FIR) before filtering"
        )
    end = rec.free_start_index + MAX_FILTER_SAMPLES
    if rec.n_samples > end:
        rec = rec.replace(acceleration_m_s2=rec.acceleration_m_s2[:end])
        notes.append(
            f"filtered the first {MAX_FILTER_SAMPLES} samples after the tap force "
            f"({MAX_FILTER_SAMPLES / rec.fs_hz:.3g} s); the rest of the recording is not used"
        )
    return rec, tuple(notes)


def _check_recording(recording: Any) -> Recording:
    if not isinstance(recording, Recording):
        raise TypeError(f"recording must be a Recording, got {type(recording).__name__}")
    return check_tap(prepare_recording(recording)[0])


def _robust_noise_sd(acc: NDArray) -> float:
    """Noise sd from second differences: 1.4826 MAD(diff2) / sqrt(6) [signal units]."""
    return second_difference_noise_sd(acc)


def initial_state(recording: Recording, config: UKFConfig | None = None) -> UKFInitial:
    r"""Initial state and covariance of the filter from the device-style estimates.

    * :math:`n_0` from the decrement ``D`` (:func:`~bayesmuscle.model.n_from_beta`,
      clamped to [0.005, 0.95]);
    * :math:`T_* = \sqrt{1 - n_0^2} / (2\pi F_{peak})` (``F_peak_hz``, the
      peak-timing frequency, more accurate than the spectral peak);
    * ``c`` the device's offset;
    * :math:`(q, q')`: the acceleration of the first two periods after the tap is
      fitted by least squares as :math:`\mathrm{Re}(B e^{s_0 t}) + c`,
      :math:`s_0 = -\alpha_0 + i\omega_{d0}`; since the acceleration is
      :math:`q''/T_*^2` and :math:`q = \mathrm{Re}(C e^{s\tau})` with
      :math:`s = s_0 T_*`, :math:`C = B T_*^2 / s^2`, ``q = Re C``,
      ``q' = Re(C s)``.

    The prior covariance is diagonal with the sds of :class:`UKFConfig`.

    Parameters
    ----------
    recording : Recording
        One tap (checked with :func:`~bayesmuscle.recording.check_tap`).
    config : UKFConfig, optional

    Returns
    -------
    UKFInitial

    Raises
    ------
    InputError
        If the tap has no measurable oscillation (from the device estimates) or a
        non-positive decrement.
    """
    config = config or UKFConfig()
    rec = _check_recording(recording)
    where = rec.source or "recording"
    dev = device_parameters(rec)
    if not (math.isfinite(dev.D) and dev.D > 0):
        raise InputError(
            where,
            f"the oscillation does not decay (decrement D = {dev.D:.3g})",
            "check the recording: a tap's free oscillation must die out",
        )
    f0 = dev.F_peak_hz if math.isfinite(dev.F_peak_hz) and dev.F_peak_hz > 0 else dev.F_hz
    n0 = min(max(float(n_from_beta(dev.D)), 0.005), 0.95)
    w0 = math.sqrt(1.0 - n0 * n0)
    omega_n = 2.0 * math.pi * f0 / w0
    T0 = 1.0 / omega_n
    k0 = rec.free_start_index
    acc = rec.acceleration_m_s2[k0:]
    noise_sd = _robust_noise_sd(acc)
    c0 = dev.offset_m_s2
    m = int(min(acc.size, max(8, math.ceil(2.0 * rec.fs_hz / f0))))
    tt = np.arange(m) / rec.fs_hz
    env = np.exp(-n0 * omega_n * tt)
    wd = w0 * omega_n
    G = np.stack([env * np.cos(wd * tt), -env * np.sin(wd * tt)], axis=1)
    coef, *_ = np.linalg.lstsq(G, acc[:m] - c0, rcond=None)
    B = complex(coef[0], coef[1])
    s = complex(-n0, w0)
    C = B * T0 * T0 / (s * s)
    x0 = np.array([C.real, (C * s).real, n0, math.log(T0), c0])
    amp = max(abs(C), 1e-300)
    sd_n = config.init_n_sd if config.init_n_sd is not None else max(0.3 * n0, 0.03)
    a1 = abs(dev.a1_m_s2)
    sd_c = config.init_offset_sd * a1 + 3.0 * noise_sd
    sds = np.array(
        [
            config.init_amplitude_sd * amp,
            config.init_amplitude_sd * amp,
            sd_n,
            config.init_log_T_sd,
            sd_c,
        ]
    )
    P0 = np.diag(sds**2)
    x0.setflags(write=False)
    P0.setflags(write=False)
    return UKFInitial(x0, P0, max(noise_sd, 1e-12 * max(a1, 1e-300)), k0, dev)


def _data(recording: Recording, config: UKFConfig, initial: UKFInitial | None):
    rec = _check_recording(recording)
    init = initial if initial is not None else initial_state(rec, config)
    if not isinstance(init, UKFInitial):
        raise TypeError("initial must be a UKFInitial (from initial_state)")
    x0 = np.asarray(init.x0, dtype=float)
    P0 = np.asarray(init.P0, dtype=float)
    if x0.shape != (_DIM,) or P0.shape != (_DIM, _DIM):
        raise ValueError("initial state must have shape (5,) and covariance (5, 5)")
    z = rec.acceleration_m_s2[init.start_index :]
    return rec, init, z, x0, P0


def _loglik_terms(y: NDArray, S: NDArray) -> NDArray:
    with np.errstate(all="ignore"):
        return -0.5 * (np.log(2.0 * math.pi * S) + y * y / S)


def _loglik_many(
    z: NDArray, x0: NDArray, P0: NDArray, noises: NDArray, dt_s: float, config: UKFConfig
) -> NDArray:
    """Log-likelihoods of filters with noise rows ``(sigma_n, sigma_log_T, sd_z)``."""
    out = np.empty(noises.shape[0])
    for i, (sn, sl, sz) in enumerate(noises):
        qd = np.zeros(_DIM)
        qd[_IN] = sn * sn * dt_s
        qd[_IL] = sl * sl * dt_s
        y, S = _innovations_fast(z, x0, P0, qd, sz * sz, dt_s, config)
        ll = float(np.sum(_loglik_terms(y, S)))
        out[i] = ll if math.isfinite(ll) else -math.inf
    return out


def log_likelihood(
    recording: Recording,
    noise: UKFNoise,
    *,
    config: UKFConfig | None = None,
    initial: UKFInitial | None = None,
) -> float:
    r"""Marginal log-likelihood of the filter, :math:`\sum_k \log N(y_k; 0, S_k)`.

    Parameters
    ----------
    recording : Recording
    noise : UKFNoise
    config : UKFConfig, optional
    initial : UKFInitial, optional
        Default :func:`initial_state`.

    Returns
    -------
    float
        ``-inf`` if the filter breaks down.
    """
    config = config or UKFConfig()
    rec, _, z, x0, P0 = _data(recording, config, initial)
    row = np.array(
        [[noise.sigma_n_per_sqrt_s, noise.sigma_log_T_per_sqrt_s, noise.measurement_sd_m_s2]]
    )
    return float(_loglik_many(z, x0, P0, row, rec.dt_s, config)[0])


def fit_noise(
    recording: Recording,
    *,
    config: UKFConfig | None = None,
    initial: UKFInitial | None = None,
    start: UKFNoise | None = None,
) -> NoiseFit:
    r"""Noise that maximises the filter's marginal log-likelihood.

    Maximises :math:`\sum_k \log N(y_k; 0, S_k)` over
    :math:`\theta = (\ln\sigma_n, \ln\sigma_{\ln T}, \ln\sigma_z)` with
    L-BFGS-B and forward-difference gradients (step 1e-3 in :math:`\theta`), within
    ``config.sigma_bounds_per_sqrt_s`` for both diffusions and
    :math:`\hat\sigma / F \le \sigma_z \le F \hat\sigma` (:math:`\hat\sigma`
    the robust estimate of :func:`initial_state`, ``F =
    config.measurement_sd_factor``). Without ``start`` it starts from the best point
    of a 4 x 2 grid, :math:`\sigma_n \in \{10^{-5}, 10^{-2}, 0.1, 1\}`,
    :math:`\sigma_{\ln T} \in \{10^{-5}, 10^{-2}\}` s^-1/2, at
    :math:`\sigma_z = \hat\sigma` (clipped to the bounds).

    Parsimony: the maximiser is then compared with the same noise with either or
    both process noises at their floor, and the model with the fewest process
    noises above the floor whose log-likelihood is within
    ``config.simplicity_margin`` (2) of the maximum is chosen: a likelihood-ratio
    test at about 3 % for a variance on its boundary. On constant-damping data the
    maximum of a weakly identified process noise lies off the floor about half of
    the time (the boundary's chi-bar-square law), which would cost the summary
    accuracy for no gain in fit.

    Parameters
    ----------
    recording : Recording
    config : UKFConfig, optional
    initial : UKFInitial, optional
        Default :func:`initial_state`.
    start : UKFNoise, optional
        Starting point (skips the grid).

    Returns
    -------
    NoiseFit
    """
    config = config or UKFConfig()
    rec, init, z, x0, P0 = _data(recording, config, initial)
    dt = rec.dt_s
    lo, hi = config.sigma_bounds_per_sqrt_s
    s_hat = init.noise_sd_m_s2
    fac = config.measurement_sd_factor
    bounds = np.array(
        [
            (math.log(lo), math.log(hi)),
            (math.log(lo), math.log(hi)),
            (math.log(s_hat / fac), math.log(s_hat * fac)),
        ]
    )
    count = [0]

    def evaluate(thetas: NDArray) -> NDArray:
        count[0] += thetas.shape[0]
        return _loglik_many(z, x0, P0, np.exp(thetas), dt, config)

    if start is None:
        grid = np.array(
            [
                [math.log(a), math.log(b), math.log(s_hat)]
                for a in (1e-5, 1e-2, 0.1, 1.0)
                for b in (1e-5, 1e-2)
            ]
        )
    else:
        grid = np.log(
            [[start.sigma_n_per_sqrt_s, start.sigma_log_T_per_sqrt_s, start.measurement_sd_m_s2]]
        )
    grid = np.clip(grid, bounds[:, 0], bounds[:, 1])
    ll = evaluate(grid)
    best_theta, best_ll = grid[int(np.argmax(ll))], float(np.max(ll))
    step = 1e-3

    def fun(theta: NDArray) -> tuple[float, NDArray]:
        nonlocal best_theta, best_ll
        theta = np.clip(np.asarray(theta, dtype=float), bounds[:, 0], bounds[:, 1])
        sgn = np.where(theta + step > bounds[:, 1], -1.0, 1.0)  # step inwards at a bound
        vals = evaluate(np.vstack([theta, theta + np.diag(step * sgn)]))
        if not math.isfinite(vals[0]):
            return 1e300, np.zeros(3)
        if vals[0] > best_ll:
            best_theta, best_ll = theta, float(vals[0])
        grad = np.where(np.isfinite(vals[1:]), (vals[1:] - vals[0]) / (step * sgn), 0.0)
        return -float(vals[0]), -grad

    res = minimize(
        fun,
        best_theta,
        jac=True,
        method="L-BFGS-B",
        bounds=bounds,
        options={"maxiter": 50, "ftol": 1e-9, "gtol": 1e-2},
    )
    # parsimony: a process noise stays at its floor unless it raises the
    # log-likelihood by more than config.simplicity_margin (a likelihood-ratio test)
    cands = [best_theta]
    floor = math.log(lo)
    for mask in ((True, False), (False, True), (True, True)):
        th = best_theta.copy()
        th[:2] = np.where(mask, floor, th[:2])
        cands.append(th)
    cand = np.array(cands[1:])
    cll = np.concatenate([[best_ll], evaluate(cand)])
    simple = [int(np.sum(c[:2] > floor + 1e-9)) for c in cands]
    ok = [i for i in range(len(cands)) if cll[i] >= best_ll - config.simplicity_margin]
    pick = min(ok, key=lambda i: (simple[i], -cll[i]))
    sig = np.exp(cands[pick])
    sig[:2] = np.clip(sig[:2], lo, hi)
    noise = UKFNoise(float(sig[0]), float(sig[1]), float(sig[2]))
    return NoiseFit(noise, float(cll[pick]), count[0], bool(res.success), str(res.message))


def _single_pass(z, x0, P0, noise: UKFNoise, dt, config) -> _Forward:
    return _forward_fast(
        z, x0, P0, noise.process_variances(dt), noise.measurement_sd_m_s2**2, dt, config
    )


def filter_tap(
    recording: Recording,
    noise: UKFNoise | None = None,
    *,
    config: UKFConfig | None = None,
    initial: UKFInitial | None = None,
) -> FilterResult:
    r"""Track ``q(tau)`` and ``n(tau)`` of one tap: UKF, RTS smoother, summary.

    Runs ``config.passes`` passes. Pass 1 starts from ``initial`` (the device-based
    state with its broad prior); pass ``i + 1`` starts from the smoothed first
    state of pass ``i`` with prior sds
    :math:`\min(\mathrm{sd}_{initial}, F\,\mathrm{sd}^s_{i})` per component
    (``F = config.refine_inflation``, diagonal): the filter is re-linearised about
    the data's answer, which removes the information that the sigma points' wide
    early spread loses, while a prior ``F`` times wider than the posterior changes
    the estimate and its sd by about :math:`1/(2F^2)` (0.5 % for ``F = 10``). Without
    ``noise``, each pass fits it (:func:`fit_noise`; later passes start from the
    previous fit).

    Parameters
    ----------
    recording : Recording
        One tap (checked with :func:`~bayesmuscle.recording.check_tap`); the filter
        runs over the free oscillation after the tap force.
    noise : UKFNoise, optional
        Process and measurement noise; default: fitted by maximum likelihood.
    config : UKFConfig, optional
    initial : UKFInitial, optional
        Default :func:`initial_state`.

    Returns
    -------
    FilterResult
        Never raises for numerical trouble: see ``diverged`` and ``reason``; a
        diverged filter also warns with
        :class:`~bayesmuscle.errors.ConvergenceWarning`.

    Raises
    ------
    InputError
        For a recording that cannot be analysed as a tap.
    """
    config = config or UKFConfig()
    notes = prepare_recording(recording)[1] if isinstance(recording, Recording) else ()
    rec, init, z, _, P0 = _data(recording, config, initial)
    if noise is not None and not isinstance(noise, UKFNoise):
        raise TypeError("noise must be a UKFNoise")
    dt = rec.dt_s
    sd0 = np.sqrt(np.diag(P0))
    fit = None
    run = init
    for i in range(config.passes):
        if noise is None or fit is not None:
            fit = fit_noise(rec, config=config, initial=run, start=fit.noise if fit else None)
            use = fit.noise
        else:
            use = noise
        fw = _single_pass(z, np.asarray(run.x0), np.asarray(run.P0), use, dt, config)
        n_valid = _valid_length(fw)
        xs, Ps = _smooth(fw, n_valid)
        with np.errstate(all="ignore"):
            worst = float(np.max(fw.innovation[:, 0] ** 2 / fw.innovation_var[:, 0]))
        if (
            i == config.passes - 1
            or n_valid < z.size
            or not worst <= config.nis_limit  # diverged: a later pass would not help
            or not np.all(np.isfinite(Ps[0]))
        ):
            break
        sd = np.minimum(sd0, config.refine_inflation * np.sqrt(np.maximum(np.diag(Ps[0]), 0)))
        x_new = np.array(xs[0])
        P_new = np.diag(sd**2)
        x_new.setflags(write=False)
        P_new.setflags(write=False)
        run = run._replace(x0=x_new, P0=P_new)
    return _result(rec, run, z, fw, n_valid, xs, Ps, use, fit, config)._replace(notes=notes)


def _result(rec, init, z, fw, n_valid, xs, Ps, noise, fit, config) -> FilterResult:
    N = z.size
    t = rec.time_s[init.start_index :]
    xf = np.full((N, _DIM), np.nan)
    Pf = np.full((N, _DIM, _DIM), np.nan)
    xsm = np.full((N, _DIM), np.nan)
    Psm = np.full((N, _DIM, _DIM), np.nan)
    xf[:n_valid] = fw.x_post[:n_valid]
    Pf[:n_valid] = _sym(fw.P_post[:n_valid])
    xsm[:n_valid] = xs
    Psm[:n_valid] = Ps
    y = np.full(N, np.nan)
    S = np.full(N, np.nan)
    y[:n_valid] = fw.innovation[:n_valid, 0]
    S[:n_valid] = fw.innovation_var[:n_valid, 0]
    with np.errstate(all="ignore"):
        nis = y * y / S
        pred = np.where(np.isfinite(S), fw.predicted[:, 0], np.nan)
        pred_sd = np.sqrt(S)
    ll = float(np.sum(_loglik_terms(y[:n_valid], S[:n_valid]))) if n_valid else -math.inf
    nis_mean = float(np.mean(nis[:n_valid])) if n_valid else math.nan
    smoothed = _tracks(xsm, Psm)
    filtered = _tracks(xf, Pf)
    n_sd = np.where(np.isfinite(smoothed.n_sd), smoothed.n_sd, np.inf)
    idx = int(np.argmin(n_sd)) if n_valid else 0
    diverged, reason = False, ""
    if n_valid < N:
        diverged = True
        reason = (
            f"numerical breakdown at sample {init.start_index + n_valid} "
            f"(t = {t[n_valid]:.4f} s); later samples are not estimated"
        )
    elif n_valid and float(np.nanmax(nis)) > config.nis_limit:
        k = int(np.nanargmax(nis))
        diverged = True
        reason = (
            f"innovation of {math.sqrt(nis[k]):.3g} sd at sample {init.start_index + k} "
            f"(t = {t[k]:.4f} s): the model cannot explain the data there (a spike, "
            "clipping or a wrong model)"
        )
    elif not (0.0 < float(smoothed.n[idx]) < 1.0):
        diverged = True
        reason = f"the damping ratio left (0, 1) (n = {float(smoothed.n[idx]):.3g})"
    if diverged:
        warnings.warn(f"the filter diverged: {reason}", ConvergenceWarning, stacklevel=3)
    for a in (t, pred, pred_sd, nis):
        a.setflags(write=False)
    return FilterResult(
        time_s=t,
        start_index=init.start_index,
        smoothed=smoothed,
        filtered=filtered,
        prediction_m_s2=pred,
        prediction_sd_m_s2=pred_sd,
        nis=nis,
        nis_mean=nis_mean,
        log_likelihood=ll,
        n=Estimate(float(smoothed.n[idx]), float(smoothed.n_sd[idx])),
        beta=Estimate(float(smoothed.beta[idx]), float(smoothed.beta_sd[idx])),
        f_hz=Estimate(float(smoothed.f_hz[idx]), float(smoothed.f_sd_hz[idx])),
        summary_index=idx,
        noise=noise,
        noise_fit=fit,
        repairs=int(fw.repairs),
        diverged=diverged,
        reason=reason,
    )
