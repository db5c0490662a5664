"""The fatigue priors: centred on the published neighbours, the stated densities."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, stats

from bayesmuscle.fatigue.posterior import (
    FATIGUE_PARAMETERS,
    FatiguePrior,
    reference_curves,
)
from bayesmuscle.fatigue.prior import DEFAULT_C_INF
from tests.fatigue.helpers import RTOL_CLOSED

ATOL_DENSITY = 1e-8  # quadrature of a normalised prior density


def test_prior_is_centred_on_published_neighbours():
    prior = FatiguePrior()
    F, R, r = 0.00970, 0.00091, 15.0  # Frey-Law 2012 general, Looft 2018 multiplier
    # c_inf sits between the three-compartment R/(F+R) and a sustained-MVC plateau
    assert R / (F + R) < prior.c_inf[0] == DEFAULT_C_INF < 0.4
    assert prior.tau_F_s[0] == pytest.approx(1 / (F + R), rel=RTOL_CLOSED)
    assert prior.tau_R_s[0] == pytest.approx(1 / (r * R), rel=RTOL_CLOSED)
    assert (prior.b0_s[0], prior.b1[0]) == (21.92, -1.98)  # Frey-Law & Avin 2010 general
    knee = FatiguePrior.for_joint("knee", Pi_T_max=(5.0, 0.5))
    assert knee.tau_R_s[0] == pytest.approx(1 / (15.0 * 0.00149), rel=RTOL_CLOSED)
    assert (knee.b0_s[0], knee.b1[0], knee.Pi_T_max) == (19.38, -1.88, (5.0, 0.5))
    assert reference_curves("trunk").tau_R_s == pytest.approx(1 / (15.0 * 0.00075))
    for bad in (
        {"c_inf": (1.2, 1.0)},
        {"b1": (2.0, 0.2)},
        {"tau_F_s": (60.0, 0.0)},
        {"endurance_log_sd": -0.1},
    ):
        with pytest.raises(ValueError):
            FatiguePrior(**bad)
    with pytest.raises(ValueError, match="unknown joint"):
        FatiguePrior.for_joint("wrist")


def test_prior_density_is_the_stated_logit_normal_and_log_normals():
    prior = FatiguePrior()
    draws = prior.sample(50, rng=2)
    theta = np.column_stack([draws[n] for n in FATIGUE_PARAMETERS])
    theta[:, [0, 2, 3, 4]] = np.log(theta[:, [0, 2, 3, 4]])  # sampled: c_inf, b1 as they are
    x = theta.copy()
    x[:, 1] = np.log(theta[:, 1] / (1 - theta[:, 1]))
    x[:, 5] = np.log(-theta[:, 5])
    # normals of (ln, logit, ln, ln, ln, ln(-)) and the Jacobians of logit and ln(-b1)
    expected = stats.norm.logpdf(x, prior.location(), prior.scale()).sum(axis=1)
    expected -= np.log(theta[:, 1] * (1 - theta[:, 1])) + np.log(-theta[:, 5])
    np.testing.assert_allclose(prior.log_density(theta), expected, rtol=RTOL_CLOSED)
    # the c_inf marginal is a normalised density on (0, 1)
    mu, sd = prior.location()[1], prior.scale()[1]
    mass = integrate.quad(
        lambda c: stats.norm.pdf(math.log(c / (1 - c)), mu, sd) / (c * (1 - c)),
        0,
        1,
        points=[prior.c_inf[0]],
    )[0]
    assert mass == pytest.approx(1.0, abs=ATOL_DENSITY)
    outside = theta[:4].copy()
    outside[:3, 1] = (-0.1, 1.0, np.nan)
    outside[3, 5] = 0.5
    assert np.all(prior.log_density(outside) == -np.inf)
    big = prior.sample(4000, rng=1)
    assert np.median(big["tau_F_s"]) == pytest.approx(prior.tau_F_s[0], rel=0.05)
    assert np.all(big["b1"] < 0) and np.all((big["c_inf"] > 0) & (big["c_inf"] < 1))


def test_prior_intervals_are_the_documented_weakly_informative_ones():
    # the 95 % intervals the module docstring states (rounded as printed there)
    prior = FatiguePrior()
    z = stats.norm.ppf(0.975)
    lo = prior.location() - z * prior.scale()
    hi = prior.location() + z * prior.scale()
    tau_f = np.exp([lo[2], hi[2]])
    tau_r = np.exp([lo[3], hi[3]])
    assert tau_f[0] < 50 and tau_f[1] > 155  # spans every joint's 1/(F+R)
    assert tau_r[0] < 45 and tau_r[1] > 600  # Looft's r and (almost) r = 1
    c = 1 / (1 + np.exp(-np.array([lo[1], hi[1]])))
    assert c[0] < 0.04 and c[1] > 0.6  # three-compartment values and MVC plateaus
