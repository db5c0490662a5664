r"""Longitudinal fatigue tracking: the trend of a muscle quantity over sessions.

Why a module of its own: :mod:`~bayesmuscle.fatigue.trend_model` holds the
state-space model and its exact Kalman inference; this module fits the model's four
parameters to a history (:func:`fit_trend`), returns the filtered and smoothed trend
with bands and the recovery forecast (:class:`TrendResult`), and reads the training
load a user gives (:func:`read_load`).

Scale
    Session values are positive (``Pi_T``, the device's F and S), so the model runs
    on :math:`y = \ln(\text{value})` with sd :math:`\sigma_k = \text{sd}_k/\text{mean}_k`
    (the delta method): deviations, gains, ``q`` and ``sigma_day`` are then
    relative (0.05 = 5 %), comparable across quantities and muscles.

Parameters (MAP of the Kalman marginal likelihood times weak priors)
    :math:`\ln\tau_d \sim N(\ln 2, 1)` (recovery from training fatigue over
    hours to a week: 95 % 0.3-14 days), :math:`\ln q \sim N(\ln 0.05, 1)`,
    :math:`\ln\sigma_d \sim N(\ln 0.05, 1)` (the day-to-day SEM of myotonometry is
    a few per cent, ``PHYSICS.md`` section 8), gain flat (its unit is the user's
    load unit). Found by L-BFGS-B from a few starts. The bands are those of the
    exact filter and smoother at these values (the parameters' own uncertainty is
    not propagated: with ten or more sessions its effect on the bands is small,
    measured in the trend benchmark).

Forecast
    With no further load the deviation decays as :math:`x e^{-\Delta/\tau_d}` from
    the last filtered state; "back to baseline" is the first day on which
    :math:`|E[x]| \le` ``tolerance`` (default 0.02, 2 %), 0 if already so.

LOAD.csv
    Header ``date,load``; one row per training session: an ISO 8601 date or
    date-time (time zones are converted to UTC, as the store's session times) and
    the load, a finite number ``>= 0`` in any unit (e.g. sets x reps x kg, minutes of
    exercise, session RPE). Lines starting with ``#`` and blank lines are ignored.
"""

from __future__ import annotations

import math
import os
from datetime import UTC, datetime
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize

from ..errors import InputError
from ..recording import data_lines, header_error, parse_float, read_text
from .trend_model import (
    TrendParameters,
    kalman_filter,
    log_likelihood,
    rts_smoother,
    state_space,
)

__all__ = [
    "LOAD_HEADER",
    "TrainingLoad",
    "TrendResult",
    "fit_trend",
    "read_load",
    "session_times",
]

LOAD_HEADER = ("date", "load")
_Z95 = 1.959963984540054
#: Weak priors of (ln tau_days, ln q, ln sigma_day): (mean, sd) of normals.
_PRIOR_LN_TAU = (math.log(2.0), 1.0)
_PRIOR_LN_Q = (math.log(0.05), 1.0)
_PRIOR_LN_SD = (math.log(0.05), 1.0)
#: Box of (ln tau_days, gain, ln q, ln sigma_day): 0.05-365 days, |gain| <= 10.
_LOWER = np.array([math.log(0.05), -10.0, -12.0, -12.0])
_UPPER = np.array([math.log(365.0), 10.0, 1.0, 1.0])


class TrainingLoad(NamedTuple):
    """Training loads at times: ``when`` (naive UTC datetimes) and ``load`` (>= 0)."""

    when: tuple[datetime, ...]
    load: NDArray[np.float64]
    source: str = "LOAD.csv"


def _utc_naive(dt: datetime) -> datetime:
    return dt.astimezone(UTC).replace(tzinfo=None) if dt.tzinfo else dt


def read_load(path: str | os.PathLike[str]) -> TrainingLoad:
    """Read a LOAD.csv file (module docstring).

    Raises
    ------
    InputError
        Naming the file and line: missing header, wrong number of values, a date
        that is not ISO 8601, a load that is negative, NaN or infinite, no rows.
    """
    where = str(path)
    lines = data_lines(read_text(path, "a LOAD.csv of training loads"))
    if not lines:
        raise InputError(
            where, "the file is empty", "give a header date,load and one row per load"
        )
    first = lines[0][1]
    found = [h.strip().strip('"').lower() for h in first.split(",")]
    if found != list(LOAD_HEADER):
        raise header_error(where, found, LOAD_HEADER)
    when: list[datetime] = []
    vals: list[float] = []
    for lineno, line in lines[1:]:
        cells = line.split(",")
        if len(cells) != 2:
            raise InputError(
                f"{where} line {lineno}",
                f"expected 2 comma-separated values, found {len(cells)}",
                "give one date and one load per row, e.g. 2026-03-02,120",
            )
        try:
            dt = datetime.fromisoformat(cells[0].strip())
        except ValueError:
            raise InputError(
                f"{where} line {lineno}",
                f"{cells[0].strip()[:40]!r} is not an ISO 8601 date",
                "write dates as YYYY-MM-DD or YYYY-MM-DDTHH:MM",
            ) from None
        v = parse_float(cells[1], where, lineno, "load")
        if not (math.isfinite(v) and v >= 0.0):
            raise InputError(
                f"{where} line {lineno}",
                f"load {v!r} is negative, NaN or infinite",
                "give a finite load >= 0 (0 for a rest day)",
            )
        when.append(_utc_naive(dt))
        vals.append(v)
    if not when:
        raise InputError(where, "the file has a header but no rows", "give one row per load")
    return TrainingLoad(tuple(when), np.array(vals), where)


class TrendResult(NamedTuple):
    """Filtered and smoothed trend of a quantity over sessions, and the forecast.

    Levels are ``ln(value)``; the ``*_value`` methods give natural units.
    """

    quantity: str
    sessions: tuple[str, ...]
    t_days: NDArray[np.float64]
    y: NDArray[np.float64]
    y_sd: NDArray[np.float64]
    filtered_mean: NDArray[np.float64]
    filtered_sd: NDArray[np.float64]
    smoothed_mean: NDArray[np.float64]
    smoothed_sd: NDArray[np.float64]
    baseline_mean: float
    baseline_sd: float
    deviation_mean: float
    """Smoothed deviation from baseline at the last session (relative, log scale)."""
    deviation_sd: float
    params: TrendParameters
    log_likelihood: float
    days_to_baseline: float
    """Days after the last session until the expected deviation is within tolerance."""
    tolerance: float
    forecast_days: NDArray[np.float64]
    forecast_mean: NDArray[np.float64]
    forecast_sd: NDArray[np.float64]
    n_loads: int
    t0: datetime

    def band(self, which: str = "smoothed") -> tuple[NDArray, NDArray, NDArray]:
        """``(mean, low, high)`` in natural units, 95 % (filtered or smoothed)."""
        m = self.smoothed_mean if which == "smoothed" else self.filtered_mean
        s = self.smoothed_sd if which == "smoothed" else self.filtered_sd
        return np.exp(m), np.exp(m - _Z95 * s), np.exp(m + _Z95 * s)

    @property
    def message(self) -> str:
        """The forecast in words."""
        dev, sd = self.deviation_mean, self.deviation_sd
        if abs(dev) <= self.tolerance:
            return (
                f"at baseline: the last session is {100 * dev:+.1f} % ± {100 * sd:.1f} % "
                f"from it (within {100 * self.tolerance:.0f} %)"
            )
        return (
            f"{100 * dev:+.1f} % ± {100 * sd:.1f} % from baseline at the last session; "
            f"back to baseline (within {100 * self.tolerance:.0f} %) in about "
            f"{math.ceil(self.days_to_baseline)} days without further load"
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON object of ``bayesmuscle db trend --json``."""
        fm, flo, fhi = self.band("filtered")
        sm, slo, shi = self.band("smoothed")
        fc = np.exp(self.forecast_mean)
        return {
            "quantity": self.quantity,
            "sessions": list(self.sessions),
            "t_days": self.t_days.tolist(),
            "observed": np.exp(self.y).tolist(),
            "observed_rel_sd": self.y_sd.tolist(),
            "filtered": {"mean": fm.tolist(), "low95": flo.tolist(), "high95": fhi.tolist()},
            "smoothed": {"mean": sm.tolist(), "low95": slo.tolist(), "high95": shi.tolist()},
            "baseline": {
                "value": math.exp(self.baseline_mean),
                "low95": math.exp(self.baseline_mean - _Z95 * self.baseline_sd),
                "high95": math.exp(self.baseline_mean + _Z95 * self.baseline_sd),
            },
            "deviation": {"mean": self.deviation_mean, "sd": self.deviation_sd},
            "parameters": {
                "tau_days": self.params.tau_days,
                "gain_per_load": self.params.gain,
                "q": self.params.q,
                "sigma_day": self.params.sigma_day,
            },
            "forecast": {
                "days_to_baseline": self.days_to_baseline,
                "tolerance": self.tolerance,
                "message": self.message,
                "days": self.forecast_days.tolist(),
                "mean": fc.tolist(),
                "low95": np.exp(self.forecast_mean - _Z95 * self.forecast_sd).tolist(),
                "high95": np.exp(self.forecast_mean + _Z95 * self.forecast_sd).tolist(),
            },
            "n_sessions": int(self.t_days.size),
            "n_loads": self.n_loads,
            "log_likelihood": self.log_likelihood,
        }


def _neg_log_post(
    x: NDArray, t: NDArray, y: NDArray, sd: NDArray, lt: NDArray, lv: NDArray, base: tuple
) -> float:
    ln_tau, gain, ln_q, ln_sd = np.clip(x, _LOWER, _UPPER)
    p = TrendParameters(math.exp(ln_tau), float(gain), math.exp(ln_q), math.exp(ln_sd))
    ll = log_likelihood(y, t, sd, p, load_t_days=lt, load=lv, baseline_prior=base)
    lp = 0.0
    for v, (m, s) in ((ln_tau, _PRIOR_LN_TAU), (ln_q, _PRIOR_LN_Q), (ln_sd, _PRIOR_LN_SD)):
        lp += -0.5 * ((v - m) / s) ** 2
    return -(ll + lp)


def _params(x: NDArray) -> TrendParameters:
    ln_tau, gain, ln_q, ln_sd = np.clip(x, _LOWER, _UPPER)
    return TrendParameters(math.exp(ln_tau), float(gain), math.exp(ln_q), math.exp(ln_sd))


def _moments(p: TrendParameters, t, y, ys, lt, lv, base, fd) -> dict[str, Any]:
    """(mean, sd) of the filtered and smoothed level, baseline, last deviation, forecast."""
    ss = state_space(t, ys, p, load_t_days=lt, load=lv, baseline_prior=base)
    kf = kalman_filter(y, ss)
    ms, Ps = rts_smoother(kf, ss)
    H = ss.H
    a = np.exp(-fd / p.tau_days)
    m, P = kf.m_filt[-1], kf.P_filt[-1]
    fv = P[0, 0] + 2 * a * P[0, 1] + a * a * P[1, 1] + p.q**2 * (1 - a * a)
    return {
        "f": (kf.m_filt @ H, np.sqrt(np.einsum("i,kij,j->k", H, kf.P_filt, H))),
        "s": (ms @ H, np.sqrt(np.einsum("i,kij,j->k", H, Ps, H))),
        "b": (ms[-1, 0], math.sqrt(Ps[-1, 0, 0])),
        "dev": (ms[-1, 1], math.sqrt(Ps[-1, 1, 1])),
        "fc": (m[0] + a * m[1], np.sqrt(fv)),
        "loglik": kf.log_likelihood,
    }


def _sigma_points(x_hat: NDArray, args: tuple) -> list[NDArray] | None:
    """2d points x_hat ± sqrt(d) L e_i of the Laplace approximation (None if not concave)."""
    d = x_hat.size
    h = 1e-3
    f0 = _neg_log_post(x_hat, *args)
    Hm = np.zeros((d, d))
    for i in range(d):
        for j in range(i, d):
            ei, ej = np.eye(d)[i] * h, np.eye(d)[j] * h
            if i == j:
                Hm[i, i] = (
                    _neg_log_post(x_hat + ei, *args) - 2 * f0 + _neg_log_post(x_hat - ei, *args)
                ) / h**2
            else:
                Hm[i, j] = Hm[j, i] = (
                    _neg_log_post(x_hat + ei + ej, *args)
                    - _neg_log_post(x_hat + ei - ej, *args)
                    - _neg_log_post(x_hat - ei + ej, *args)
                    + _neg_log_post(x_hat - ei - ej, *args)
                ) / (4 * h * h)
    w, V = np.linalg.eigh(0.5 * (Hm + Hm.T))
    if not np.all(np.isfinite(w)) or w.max() <= 0:
        return None
    # directions of non-positive curvature (a parameter pinned at its box) get the
    # prior's unit variance
    var = np.where(w > 1e-8, 1.0 / np.maximum(w, 1e-8), 1.0)
    L = V * np.sqrt(np.minimum(var, 4.0))
    return [x_hat + s * math.sqrt(d) * L[:, i] for i in range(d) for s in (1.0, -1.0)]


def fit_trend(
    when: tuple[datetime, ...] | list[datetime],
    mean: NDArray[np.float64],
    sd: NDArray[np.float64],
    *,
    quantity: str = "Pi_T",
    sessions: tuple[str, ...] | None = None,
    load: TrainingLoad | None = None,
    tolerance: float = 0.02,
    horizon_days: float = 28.0,
    params: TrendParameters | None = None,
) -> TrendResult:
    """Fit the session model and return the trend and the recovery forecast.

    Parameters
    ----------
    when : sequence of datetime
        Session times (naive UTC), increasing.
    mean, sd : numpy.ndarray
        Sessions' posterior means (``> 0``) and sds of the quantity.
    quantity : str, default "Pi_T"
    sessions : tuple of str, optional
        Session labels (default the ISO times).
    load : TrainingLoad, optional
        Training loads; without, the deviation is driven by its disturbance only.
    tolerance : float, default 0.02
        Relative deviation counted as back at baseline.
    horizon_days : float, default 28
        Length of the forecast curve [days].
    params : TrendParameters, optional
        Use these parameters instead of fitting them (the exact linear case).

    Returns
    -------
    TrendResult

    Raises
    ------
    InputError
        Fewer than 3 sessions, a non-positive mean or sd, or times out of order.
    """
    mean = np.asarray(mean, dtype=float)
    sd = np.asarray(sd, dtype=float)
    n = mean.size
    label = f"{quantity} history"
    if n < 3:
        raise InputError(
            label, f"only {n} session(s) with a value", "a trend needs at least 3 sessions"
        )
    if not (
        np.all(np.isfinite(mean))
        and np.all(mean > 0)
        and np.all(np.isfinite(sd))
        and np.all(sd > 0)
    ):
        raise InputError(
            label,
            "a session's value or sd is not positive and finite",
            "trend a positive quantity (Pi_T, F_hz, S_n_per_m) with its posterior sd",
        )
    t0 = when[0]
    t = np.array([(w - t0).total_seconds() / 86400.0 for w in when])
    if np.any(np.diff(t) < 0):
        raise InputError(label, "session times are not in order", "sort the sessions by time")
    y = np.log(mean)
    ys = sd / mean
    if load is not None:
        lt = np.array([(w - t0).total_seconds() / 86400.0 for w in load.when])
        lv = np.asarray(load.load, dtype=float)
    else:
        lt, lv = np.zeros(0), np.zeros(0)
    base = (float(np.median(y)), 10.0)  # diffuse on the log scale (a factor e^10)
    fitted = params is None
    if params is None:
        best = None
        for ln_tau in (math.log(1.0), math.log(5.0)):
            x0 = np.array([ln_tau, 0.0, _PRIOR_LN_Q[0], _PRIOR_LN_SD[0]])
            with np.errstate(all="ignore"):
                # BFGS, not L-BFGS-B: the latter's BLAS calls oversubscribe a busy
                # machine (10x slower under load); the box is imposed by clipping
                sol = minimize(_neg_log_post, x0, args=(t, y, ys, lt, lv, base), method="BFGS")
            if best is None or sol.fun < best.fun:
                best = sol
        assert best is not None
        ln_tau, gain, ln_q, ln_sd = np.clip(best.x, _LOWER, _UPPER)
        params = TrendParameters(math.exp(ln_tau), float(gain), math.exp(ln_q), math.exp(ln_sd))
    fd = np.linspace(0.0, float(horizon_days), 57)
    args = (t, y, ys, lt, lv, base, fd)
    centre = _moments(params, *args)
    if fitted:
        # the parameters' own uncertainty: a Laplace approximation of their posterior,
        # integrated by 2d symmetric sigma points (the moments of the mixture)
        x_hat = np.array(
            [
                math.log(params.tau_days),
                params.gain,
                math.log(params.q),
                math.log(params.sigma_day),
            ]
        )
        points = _sigma_points(x_hat, (t, y, ys, lt, lv, base))
        parts = [centre] if points is None else [_moments(_params(x), *args) for x in points]
    else:
        parts = [centre]
    mix = {}
    for key in ("f", "s", "b", "dev", "fc"):
        m = np.mean([p_[key][0] for p_ in parts], axis=0)
        v = np.mean([p_[key][1] ** 2 + (p_[key][0] - m) ** 2 for p_ in parts], axis=0)
        mix[key] = (m, np.sqrt(v))
    dev = float(centre["dev"][0])
    tau = params.tau_days
    days = 0.0 if abs(dev) <= tolerance else tau * math.log(abs(dev) / tolerance)
    f_mean, f_sd = mix["f"]
    s_mean, s_sd = mix["s"]
    b, b_sd = float(mix["b"][0]), float(mix["b"][1])
    dev_sd = float(mix["dev"][1])
    dev = float(mix["dev"][0])
    fm, fsd = mix["fc"]
    loglik = centre["loglik"]
    labels = sessions if sessions is not None else tuple(w.isoformat() for w in when)
    return TrendResult(
        quantity,
        tuple(labels),
        t,
        y,
        ys,
        f_mean,
        f_sd,
        s_mean,
        s_sd,
        b,
        b_sd,
        dev,
        dev_sd,
        params,
        float(loglik),
        float(days),
        float(tolerance),
        fd,
        fm,
        fsd,
        int(lv.size),
        t0,
    )


def session_times(labels: tuple[str, ...]) -> tuple[datetime, ...]:
    """Stored ISO session times as naive UTC datetimes."""
    return tuple(_utc_naive(datetime.fromisoformat(s)) for s in labels)
