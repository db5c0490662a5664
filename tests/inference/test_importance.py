"""PSIS-corrected Laplace draws (bayesmuscle.inference.importance) and the fast tap posterior."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.special import polygamma, psi

from bayesmuscle.inference.importance import (
    khat_threshold,
    laplace_importance,
    systematic_resample,
)
from bayesmuscle.inference.sampling import sample
from bayesmuscle.inference.tap import TAP_SAMPLER_CONFIG, analyze_tap
from bayesmuscle.inference.tap_data import TapData
from bayesmuscle.inference.tap_family import FamilyPrior
from bayesmuscle.inference.tap_select import log_posterior_function, select_model
from bayesmuscle.model import ModeParameters
from bayesmuscle.simulate import simulate_tap

#: Monte Carlo tolerance [standard errors of the importance estimate].
Z_MC = 4.0
#: PSIS and a long emcee run agree on posterior means to this many posterior sd
#: (MC error of both: sd / sqrt(ESS) with ESS ~ 1000 each, so ~0.05 sd).
MEAN_TOL_SD = 0.2
#: ... and on posterior sd to this fraction.
SD_RTOL = 0.1

QUIET = dataclasses.replace(TAP_SAMPLER_CONFIG, progress=False)


def _log_gamma_target(k: float):
    """u = ln X, X ~ Gamma(k, 1): skewed; v | u ~ N(u / 2, 1)."""

    def log_prob(x):
        u, v = x[:, 0], x[:, 1]
        return k * u - np.exp(u) - 0.5 * (v - 0.5 * u) ** 2

    mode = np.array([math.log(k), 0.5 * math.log(k)])
    cov_u = 1.0 / k  # curvature at the mode
    cov = np.array([[cov_u, 0.5 * cov_u], [0.5 * cov_u, 1.0 + 0.25 * cov_u]])
    return log_prob, mode, cov


def test_psis_corrects_the_laplace_moments_of_a_skewed_target():
    k = 8.0
    log_prob, mode, cov = _log_gamma_target(k)
    imp = laplace_importance(log_prob, mode, cov, 4000, rng=0)
    assert imp.reliable and imp.khat < 0.5
    mean, c = imp.moments()
    sd_u = math.sqrt(float(polygamma(1, k)))
    se = sd_u / math.sqrt(imp.ess)
    assert abs(mean[0] - psi(k)) < Z_MC * se  # exact mean of ln Gamma(k)
    assert abs(mode[0] - psi(k)) > 4 * se  # which the Laplace mode misses
    assert math.sqrt(c[0, 0]) == pytest.approx(sd_u, rel=0.05)
    assert abs(mean[1] - 0.5 * psi(k)) < Z_MC * math.sqrt(c[1, 1] / imp.ess)
    idx = systematic_resample(imp.log_weights, 1000, rng=1)
    assert abs(imp.draws[idx, 0].mean() - psi(k)) < Z_MC * sd_u / math.sqrt(1000)


def test_khat_flags_a_proposal_with_too_light_tails():
    def log_prob(x):  # Cauchy in both coordinates
        return -np.log1p(x[:, 0] ** 2) - np.log1p(x[:, 1] ** 2)

    imp = laplace_importance(log_prob, np.zeros(2), 0.05 * np.eye(2), 2000, rng=3)
    assert not imp.reliable
    assert imp.khat > khat_threshold(2000) == pytest.approx(1 - 1 / math.log10(2000))


@pytest.mark.slow
def test_psis_tap_posterior_matches_a_long_emcee_run():
    rec = simulate_tap(
        ModeParameters.from_decrement(0.6, 22.0), snr_db=22.0, noise_ar1_rho=0.7, rng=4
    )
    res = analyze_tap(rec, config=QUIET, pointwise=False, rng=1)
    assert res.method == "psis" and res.converged and res.tap_model.endswith("noise=ar1")
    post = res.idata.posterior
    fast = np.stack(
        [
            np.log(np.asarray(post["beta"]).ravel()),
            np.log(np.asarray(post["f_hz"]).ravel()),
            np.asarray(post["rho_noise"]).ravel(),
        ],
        1,
    )
    data = TapData.from_recording(rec)
    fit = select_model(data).fit
    log_prob = log_posterior_function(fit.model, data, FamilyPrior())
    cfg = dataclasses.replace(QUIET, n_steps=200, max_steps=200, n_keep=6400)
    long = sample(
        log_prob,
        fit.phi,
        names=fit.model.names,
        config=cfg,
        vectorize=True,
        rng=2,
        init_scale=fit.sd,
        approximation=(fit.phi, fit.cov),
    ).flat()
    sd = long.std(0)
    assert np.all(np.abs(fast.mean(0) - long.mean(0)) < MEAN_TOL_SD * sd)
    np.testing.assert_allclose(fast.std(0), sd, rtol=SD_RTOL)
