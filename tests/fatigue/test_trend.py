"""The session trend: exact Kalman inference against filterpy and brute-force conditioning."""

from __future__ import annotations

import math
from datetime import datetime, timedelta

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from bayesmuscle.errors import InputError
from bayesmuscle.fatigue.trend import fit_trend, read_load
from bayesmuscle.fatigue.trend_model import (
    TrendParameters,
    kalman_filter,
    log_likelihood,
    rts_smoother,
    simulate_history,
    state_space,
)

ATOL_EXACT = 1e-10  # two exact Gaussian computations: rounding only
RTOL_LOGLIK = 1e-10
#: recovered gain within this factor of the truth on a long simulated history
RTOL_GAIN = 0.5
#: coverage of the 95 % smoothed band of the true level over 12 simulated histories
#: (288 sessions, but correlated within a history: about 3-4 points of binomial sd)
COVERAGE_RANGE = (0.85, 0.995)

PARAMS = TrendParameters(tau_days=3.0, gain=-0.01, q=0.04, sigma_day=0.03)


def _case(seed: int = 0, n: int = 12):
    rng = np.random.default_rng(seed)
    t = np.concatenate([[0.0], np.sort(rng.uniform(0, 40, n - 1))])
    sd = rng.uniform(0.02, 0.05, n)
    lt = np.array([1.5, 5.0, 9.0, 20.0])
    lv = np.array([3.0, 5.0, 2.0, 4.0])
    ss = state_space(t, sd, PARAMS, load_t_days=lt, load=lv, baseline_prior=(1.0, 2.0))
    y, truth = simulate_history(t, sd, PARAMS, 1.0, load_t_days=lt, load=lv, rng=seed + 1)
    return t, sd, lt, lv, ss, y, truth


def test_filter_equals_filterpy():
    from filterpy.kalman import KalmanFilter

    *_, ss, y, _ = _case()
    kf = kalman_filter(y, ss)
    f = KalmanFilter(dim_x=2, dim_z=1)
    f.x, f.P, f.H = ss.m0.copy(), ss.P0.copy(), ss.H[None]
    for k in range(y.size):
        if k > 0:
            f.predict(u=ss.u[k], B=np.eye(2), F=ss.F[k], Q=ss.Q[k])
        f.update(y[k], R=ss.R[k])
        np.testing.assert_allclose(f.x, kf.m_filt[k], atol=ATOL_EXACT)
        np.testing.assert_allclose(f.P, kf.P_filt[k], atol=ATOL_EXACT)


def test_scalar_likelihood_equals_the_matrix_filter():
    t, sd, lt, lv, ss, y, _ = _case(seed=7)
    ll = log_likelihood(y, t, sd, PARAMS, load_t_days=lt, load=lv, baseline_prior=(1.0, 2.0))
    assert ll == pytest.approx(kalman_filter(y, ss).log_likelihood, rel=RTOL_LOGLIK)


def test_smoother_and_likelihood_equal_brute_force_conditioning():
    *_, ss, y, _ = _case(seed=3)
    n = y.size
    # s = T z + c with z = (s_0, w_1, ..., w_{n-1}) independent Gaussians
    T = np.zeros((2 * n, 2 * n))
    c = np.zeros(2 * n)
    cov_z = np.zeros((2 * n, 2 * n))
    cov_z[:2, :2] = ss.P0
    cur = np.zeros((2, 2 * n))
    cur[:, :2] = np.eye(2)
    cc = ss.m0.copy()
    T[:2], c[:2] = cur, cc
    for k in range(1, n):
        cov_z[2 * k : 2 * k + 2, 2 * k : 2 * k + 2] = ss.Q[k]
        cur = ss.F[k] @ cur
        cur[:, 2 * k : 2 * k + 2] += np.eye(2)
        cc = ss.F[k] @ cc + ss.u[k]
        T[2 * k : 2 * k + 2], c[2 * k : 2 * k + 2] = cur, cc
    S = T @ cov_z @ T.T
    Hm = np.zeros((n, 2 * n))
    for k in range(n):
        Hm[k, 2 * k : 2 * k + 2] = ss.H
    Sy = Hm @ S @ Hm.T + np.diag(ss.R)
    K = S @ Hm.T @ np.linalg.inv(Sy)
    post_m = (c + K @ (y - Hm @ c)).reshape(n, 2)
    post_S = S - K @ Hm @ S
    kf = kalman_filter(y, ss)
    ms, Ps = rts_smoother(kf, ss)
    np.testing.assert_allclose(ms, post_m, atol=1e-9)
    blocks = np.array([post_S[2 * k : 2 * k + 2, 2 * k : 2 * k + 2] for k in range(n)])
    np.testing.assert_allclose(Ps, blocks, atol=1e-9)
    ll = multivariate_normal(Hm @ c, Sy).logpdf(y)
    assert kf.log_likelihood == pytest.approx(ll, rel=RTOL_LOGLIK)


def _history(seed: int, n: int = 24, params: TrendParameters = PARAMS):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 2.0 + rng.uniform(0, 0.3, n)
    sd = rng.uniform(0.02, 0.04, n)
    lt = np.arange(0.5, 2 * n, 3.5)
    lv = rng.uniform(2, 6, lt.size)
    y, truth = simulate_history(t, sd, params, math.log(3.0), load_t_days=lt, load=lv, rng=rng)
    t0 = datetime(2026, 1, 5, 9)
    when = tuple(t0 + timedelta(days=float(d)) for d in t)
    from bayesmuscle.fatigue.trend import TrainingLoad

    load = TrainingLoad(tuple(t0 + timedelta(days=float(d)) for d in lt), lv)
    return when, np.exp(y), np.exp(y) * sd, load, truth


def test_fit_with_known_parameters_is_the_exact_filter():
    when, mean, sd, load, _ = _history(5)
    res = fit_trend(when, mean, sd, load=load, params=PARAMS)
    t = res.t_days
    lt = np.array([(w - when[0]).total_seconds() / 86400 for w in load.when])
    ss = state_space(
        t,
        sd / mean,
        PARAMS,
        load_t_days=lt,
        load=load.load,
        baseline_prior=(float(np.median(np.log(mean))), 10.0),
    )
    kf = kalman_filter(np.log(mean), ss)
    np.testing.assert_allclose(res.filtered_mean, kf.m_filt @ ss.H, atol=ATOL_EXACT)


def test_fitted_trend_covers_the_true_level_and_forecasts_recovery():
    hits, total = 0, 0
    gains = []
    for seed in range(12):
        when, mean, sd, load, truth = _history(seed)
        res = fit_trend(when, mean, sd, load=load)
        lo = res.smoothed_mean - 1.96 * res.smoothed_sd
        hi = res.smoothed_mean + 1.96 * res.smoothed_sd
        hits += int(np.sum((lo <= truth) & (truth <= hi)))
        total += truth.size
        gains.append(res.params.gain)
    cov = hits / total
    assert COVERAGE_RANGE[0] <= cov <= COVERAGE_RANGE[1], cov
    assert np.median(gains) == pytest.approx(PARAMS.gain, rel=RTOL_GAIN)


def test_days_to_baseline_is_the_exponential_decay_time():
    when, mean, sd, load, _ = _history(2)
    res = fit_trend(when, mean, sd, load=load, params=PARAMS, tolerance=0.005)
    if abs(res.deviation_mean) > 0.005:
        assert res.days_to_baseline == pytest.approx(
            PARAMS.tau_days * math.log(abs(res.deviation_mean) / 0.005), rel=1e-12
        )
    assert "baseline" in res.message
    d = res.to_dict()
    assert set(d) >= {"filtered", "smoothed", "forecast", "baseline", "parameters"}


def test_bad_inputs_are_input_errors(tmp_path):
    when, mean, sd, _, _ = _history(1)
    with pytest.raises(InputError, match="at least 3"):
        fit_trend(when[:2], mean[:2], sd[:2])
    with pytest.raises(InputError, match="positive"):
        fit_trend(when, -mean, sd)
    bad = tmp_path / "load.csv"
    for text, match in (
        ("when,amount\n2026-01-01,3\n", "header|column"),
        ("date,load\n2026-13-01,3\n", "ISO 8601"),
        ("date,load\n2026-01-01,-3\n", "negative"),
        ("date,load\n2026-01-01\n", "2 comma-separated"),
        ("date,load\n", "no rows"),
    ):
        bad.write_text(text)
        with pytest.raises(InputError, match=match) as exc:
            read_load(bad)
        assert str(bad) in str(exc.value)
    good = tmp_path / "ok.csv"
    good.write_text("# loads\ndate,load\n2026-01-01,3\n2026-01-02T18:00+02:00,0\n")
    ld = read_load(good)
    assert ld.when[1] == datetime(2026, 1, 2, 16, 0)
