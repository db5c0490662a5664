"""crb_damped_sinusoid, the yardstick of the tap and filter tests, against independent
oracles: a finite-difference Fisher information, and the spread of least-squares fits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import least_squares

from bayesmuscle.bounds import crb_damped_sinusoid

FS_HZ = 3200.0
TIME_S = np.arange(1232) / FS_HZ
TRUE = {"amplitude": 3.0, "alpha_per_s": 15.0, "omega_rad_s": 2 * math.pi * 15.0}
PHASE_RAD = 0.4
NOISE_SD = 0.05

#: Central differences of step 1e-6 (relative) are exact to about 1e-8 here.
RTOL_FD = 1e-5

#: 400 least-squares fits estimate each sd to about 1/sqrt(2 * 400) = 3.5 %; 4 sd.
RTOL_MC = 0.14


def _signal(p: np.ndarray) -> np.ndarray:
    amp, alpha, omega, phi, c = p
    return amp * np.exp(-alpha * TIME_S) * np.cos(omega * TIME_S + phi) + c


def test_matches_a_finite_difference_fisher_information():
    p0 = np.array([TRUE["amplitude"], TRUE["alpha_per_s"], TRUE["omega_rad_s"], PHASE_RAD, 0.0])
    jac = np.empty((TIME_S.size, p0.size))
    for j in range(p0.size):
        h = 1e-6 * max(abs(p0[j]), 1.0)
        up, down = p0.copy(), p0.copy()
        up[j] += h
        down[j] -= h
        jac[:, j] = (_signal(up) - _signal(down)) / (2 * h)
    cov_fd = np.linalg.inv(jac.T @ jac / NOISE_SD**2)
    crb = crb_damped_sinusoid(TIME_S, phase_rad=PHASE_RAD, noise_sd=NOISE_SD, **TRUE)
    np.testing.assert_allclose(crb.covariance, cov_fd, rtol=RTOL_FD, atol=0.0)
    # derived bounds: beta = 2 pi alpha / omega and f = omega / (2 pi) by the delta method
    a, w = TRUE["alpha_per_s"], TRUE["omega_rad_s"]
    g = np.array([0.0, 2 * math.pi / w, -2 * math.pi * a / w**2, 0.0, 0.0])
    assert crb.sd_beta == pytest.approx(math.sqrt(g @ cov_fd @ g), rel=RTOL_FD)
    assert crb.sd_f_hz == pytest.approx(math.sqrt(cov_fd[2, 2]) / (2 * math.pi), rel=RTOL_FD)
    assert crb.sd_alpha_per_s == pytest.approx(math.sqrt(cov_fd[1, 1]), rel=RTOL_FD)


@pytest.mark.slow
def test_least_squares_fits_scatter_as_the_bound_says():
    """At high SNR the least-squares estimator is efficient: its spread is the bound."""
    gen = np.random.default_rng(11)
    p0 = np.array([TRUE["amplitude"], TRUE["alpha_per_s"], TRUE["omega_rad_s"], PHASE_RAD, 0.0])
    clean = _signal(p0)
    fits = []
    for _ in range(400):
        y = clean + gen.normal(0.0, NOISE_SD, TIME_S.size)
        fit = least_squares(lambda p, y=y: _signal(p) - y, p0, method="lm")
        fits.append(fit.x)
    fits = np.array(fits)
    beta = 2 * math.pi * fits[:, 1] / fits[:, 2]
    crb = crb_damped_sinusoid(TIME_S, phase_rad=PHASE_RAD, noise_sd=NOISE_SD, **TRUE)
    assert np.std(beta, ddof=1) == pytest.approx(crb.sd_beta, rel=RTOL_MC)
    assert np.std(fits[:, 2], ddof=1) / (2 * math.pi) == pytest.approx(crb.sd_f_hz, rel=RTOL_MC)
