"""The fast filter against independent implementations: the exact linear Kalman filter
and plain filterpy objects."""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from scipy.linalg import expm

from bayesmuscle import ukf

#: The fast path and the plain filterpy UKF do the same arithmetic in another
#: order: relative agreement (to each component's scale) is at round-off level.
TOL_FILTERPY = 1e-9


#: Smoothed sds only: filterpy's rts_smoother inverts the unscaled prior covariance
#: (condition number ~1e13, q in metres beside dimensionless n), which costs it
#: about 3e-9 relative (2e-10 with a correlation-scaled inverse); means, filtered
#: sds and the likelihood agree to 1e-11.
TOL_SMOOTHED_SD = 1e-8


#: Frozen (n, T_*) with sd 1e-12 leave second-order terms of ~1e-24: the UKF is
#: then the exact linear Kalman filter up to round-off.
TOL_LINEAR = 1e-9


def _rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    scale = np.max(np.abs(b), axis=0)
    return float(np.max(np.abs(a - b) / np.where(scale > 0, scale, 1.0)))


def test_linear_special_case_equals_exact_kalman_filter(rec):
    init = ukf.initial_state(rec)
    x0 = np.array(init.x0)
    P0 = np.array(init.P0)
    P0[2, 2] = P0[3, 3] = 1e-24  # n and T_* frozen (sd 1e-12), zero process noise
    frozen = init._replace(P0=P0)
    sd_z = rec.truth.noise_sd_m_s2
    noise = ukf.UKFNoise(0.0, 0.0, sd_z)
    res = ukf.filter_tap(rec, noise, config=ukf.UKFConfig(passes=1), initial=frozen)

    n, ell = x0[2], x0[3]
    dtau = rec.dt_s * math.exp(-ell)
    F = np.eye(3)
    F[:2, :2] = expm(np.array([[0.0, 1.0], [-1.0, -2.0 * n]]) * dtau)
    kf = KalmanFilter(dim_x=3, dim_z=1)
    kf.x = x0[[0, 1, 4]].copy()
    kf.P = P0[np.ix_([0, 1, 4], [0, 1, 4])].copy()
    kf.F = F
    kf.H = np.array([[-math.exp(-2 * ell), -2 * n * math.exp(-2 * ell), 1.0]])
    kf.R = np.array([[sd_z**2]])
    kf.Q = np.zeros((3, 3))
    z = rec.acceleration_m_s2[res.start_index :]
    xs, sds, ll = [], [], 0.0
    for k, zk in enumerate(z):
        if k:
            kf.predict()
        kf.update(np.array([zk]))
        ll += float(kf.log_likelihood)
        xs.append(kf.x.copy())
        sds.append(np.sqrt(np.diag(kf.P)))
    xs, sds = np.array(xs), np.array(sds)
    f = res.filtered
    assert _rel(np.c_[f.q_m, f.dq_dtau_m, f.offset_m_s2], xs) < TOL_LINEAR
    assert _rel(np.c_[f.q_sd_m, f.dq_dtau_sd_m, f.offset_sd_m_s2], sds) < TOL_LINEAR
    assert res.log_likelihood == pytest.approx(ll, rel=TOL_LINEAR)
    assert np.ptp(f.n) < 1e-9  # n stayed frozen


def test_fast_path_equals_plain_filterpy(fast_rec):
    noise = ukf.UKFNoise(0.05, 0.02, fast_rec.truth.noise_sd_m_s2)
    cfg = ukf.UKFConfig(passes=1)
    ref = ukf.reference_filterpy(fast_rec, noise, config=cfg)
    res = ukf.filter_tap(fast_rec, noise, config=cfg)
    for tracks, x, P, tol_sd in (
        (res.filtered, ref.x_filtered, ref.P_filtered, TOL_FILTERPY),
        (res.smoothed, ref.x_smoothed, ref.P_smoothed, TOL_SMOOTHED_SD),
    ):
        mine = np.c_[tracks.q_m, tracks.dq_dtau_m, tracks.n, tracks.offset_m_s2]
        assert _rel(mine, x[:, [0, 1, 2, 4]]) < TOL_FILTERPY
        sd = np.sqrt(np.diagonal(P, axis1=1, axis2=2))
        mine_sd = np.c_[tracks.q_sd_m, tracks.dq_dtau_sd_m, tracks.n_sd, tracks.offset_sd_m_s2]
        assert _rel(mine_sd, sd[:, [0, 1, 2, 4]]) < tol_sd
        f_ref = np.sqrt(1 - x[:, 2] ** 2) * np.exp(-x[:, 3]) / (2 * math.pi)
        assert _rel(tracks.f_hz, f_ref) < TOL_FILTERPY
    assert res.log_likelihood == pytest.approx(ref.log_likelihood, rel=TOL_FILTERPY)
    # the optimiser's likelihood is the same pass
    ll = ukf.log_likelihood(fast_rec, noise, config=cfg)
    assert ll == pytest.approx(ref.log_likelihood, rel=TOL_FILTERPY)
