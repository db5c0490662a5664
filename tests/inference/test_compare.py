"""Change detection between two posteriors: closed form, calibrated MCSE, ratio HDI."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import optimize, stats

from bayesmuscle.errors import InputError
from bayesmuscle.inference.compare import change_probability

#: |p_hat - p| in units of the reported MCSE (a 4-sigma bound).
Z_MAX = 4.0


#: Replicates of the MCSE calibration and the allowed range of sd(z) (for 200
#: replicates the sd of a unit-normal sample's sd is 0.05; 5 sigma).
N_REPLICATES = 200


Z_SD_RANGE = (0.75, 1.25)


#: Relative error of the ratio's 95 % HDI bounds from 40 000 paired draws (the
#: bounds' MC sd is ~0.3 %; 3 sigma plus ArviZ's discrete HDI).
RTOL_HDI = 0.012


#: Relative error of the ratio's posterior mean from 40 000 draws (sd/mean = 0.14,
#: MC sd 0.07 %; 4 sigma).
RTOL_RATIO_MEAN = 0.003


def _closed_form(mu_a, sd_a, mu_b, sd_b, t):
    """P(B > A(1+t)), P(B < A(1-t)) for independent normals with A > 0 a.s."""
    up = stats.norm.sf(0, mu_b - (1 + t) * mu_a, math.hypot(sd_b, (1 + t) * sd_a))
    down = stats.norm.cdf(0, mu_b - (1 - t) * mu_a, math.hypot(sd_b, (1 - t) * sd_a))
    return up, down


def test_change_probability_matches_closed_form():
    mu_a, sd_a, mu_b, sd_b, t = 3.0, 0.25, 3.4, 0.3, 0.1
    gen = np.random.default_rng(11)
    a, b = gen.normal(mu_a, sd_a, (4, 1000)), gen.normal(mu_b, sd_b, (4, 1000))
    up, down = _closed_form(mu_a, sd_a, mu_b, sd_b, t)
    c = change_probability(a, b, t, rng=0)
    for p_hat, mcse, p in [
        (c.p_increase, c.mcse_increase, up),
        (c.p_decrease, c.mcse_decrease, down),
        (c.p_change, c.mcse_change, up + down),
    ]:
        assert 0 < mcse < 0.02
        assert abs(p_hat - p) < Z_MAX * mcse
    # the all-pairs estimate equals brute force over every pair
    diff = b.ravel()[None, :] - a.ravel()[:, None]
    brute = np.mean(diff > t * np.abs(a.ravel())[:, None])
    assert c.p_increase == pytest.approx(brute, abs=1e-12)
    assert c.p_change == pytest.approx(c.p_increase + c.p_decrease, abs=1e-12)
    assert (c.n_from, c.n_to, c.threshold) == (4000, 4000, t)


@pytest.mark.parametrize("rho", [0.0, 0.9])
def test_change_mcse_is_calibrated(rho):
    """z = (p_hat - p) / MCSE has sd ~ 1, for independent and for autocorrelated draws."""
    mu_a, sd_a, mu_b, sd_b, t = 1.0, 0.1, 1.12, 0.1, 0.1
    up, _ = _closed_form(mu_a, sd_a, mu_b, sd_b, t)
    gen = np.random.default_rng(5)
    e = gen.standard_normal((N_REPLICATES, 2, 4, 1000))
    x = np.empty_like(e)  # stationary AR(1) chains with unit marginal variance
    x[..., 0] = e[..., 0]
    for k in range(1, e.shape[-1]):
        x[..., k] = rho * x[..., k - 1] + math.sqrt(1 - rho**2) * e[..., k]
    z, naive = [], []
    for xa, xb in x:
        c = change_probability(mu_a + sd_a * xa, mu_b + sd_b * xb, t)
        z.append((c.p_increase - up) / c.mcse_increase)
        naive.append((c.p_increase - up) / math.sqrt(up * (1 - up) / xa.size))
    assert Z_SD_RANGE[0] < np.std(z) < Z_SD_RANGE[1]
    assert abs(np.mean(z)) < 4 / math.sqrt(N_REPLICATES)
    if rho > 0:  # a binomial error would be far too small for correlated draws
        assert np.std(naive) > 2.5


def test_ratio_posterior_and_hdi_match_lognormal():
    mu, s = 0.2, math.hypot(0.1, 0.1)  # log B - log A ~ N(mu, s^2)
    gen = np.random.default_rng(3)
    a, b = np.exp(gen.normal(0.0, 0.1, 40_000)), np.exp(gen.normal(mu, 0.1, 40_000))
    c = change_probability(a, b, 0.1, rng=1)

    def width(lo):  # the HDI of a lognormal: equal density at both ends, mass 0.95
        hi = math.exp(mu + s * stats.norm.ppf(stats.norm.cdf((math.log(lo) - mu) / s) + 0.95))
        return stats.lognorm.pdf(lo, s, scale=math.exp(mu)) - stats.lognorm.pdf(
            hi, s, scale=math.exp(mu)
        )

    lo_max = math.exp(mu + s * stats.norm.ppf(0.05)) * (1 - 1e-9)
    lo = optimize.brentq(width, math.exp(mu - 5 * s), lo_max)
    hi = math.exp(mu + s * stats.norm.ppf(stats.norm.cdf((math.log(lo) - mu) / s) + 0.95))
    assert c.ratio.hdi_low == pytest.approx(lo, rel=RTOL_HDI)
    assert c.ratio.hdi_high == pytest.approx(hi, rel=RTOL_HDI)
    assert c.ratio.mean == pytest.approx(math.exp(mu + s * s / 2), rel=RTOL_RATIO_MEAN)
    # P(B/A > 1.1) in closed form
    p_up = stats.norm.sf(math.log(1.1), mu, s)
    assert abs(c.p_increase - p_up) < Z_MAX * c.mcse_increase
    # the permutation pairing is reproducible from its seed and only moves the ratio
    again = change_probability(a, b, 0.1, rng=1)
    other = change_probability(a, b, 0.1, rng=2)
    assert again.ratio == c.ratio and other.ratio != c.ratio
    assert other.p_change == c.p_change


def test_change_probability_bad_input():
    good = np.ones(100)
    for kwargs, message in [
        ({"draws_from": [1.0, np.nan, 2, 3, 4]}, "NaN"),
        ({"draws_to": [[[1.0]]]}, "shape"),
        ({"threshold": -0.1}, "relative change"),
        ({"threshold": float("nan")}, "relative change"),
    ]:
        args = {"draws_from": good, "draws_to": good, "threshold": 0.1} | kwargs
        with pytest.raises(InputError, match=message):
            change_probability(args.pop("draws_from"), args.pop("draws_to"), **args)
