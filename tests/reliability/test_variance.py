"""Variance components of repeated sessions against their oracles.

Oracles: the exact posterior of Box and Tiao for a balanced one-way design (drawn
from chi-squares), pingouin's ANOVA ICCs on the same session means, and simulations
with known variance components (coverage of the 95 % intervals).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from bayesmuscle.errors import InputError
from bayesmuscle.reliability.variance import MDC_FACTOR, variance_components

pg = pytest.importorskip("pingouin")

#: Posterior means and quantiles of the importance sampler within this many posterior
#: sds of the exact posterior (Monte Carlo error with an ESS of about 5000 is ~0.02 sd).
EXACT_SD_TOL = 0.1
#: Posterior means of ICC(3,1) and SEM within this many posterior sds of pingouin's
#: ANOVA estimates (benchmark: median 0.18 sd, 99.5 % of studies within 0.3 sd).
AGREE_SD = 0.3
#: ICC(2,1): the posterior mean of the occasions' own variance exceeds the unbiased
#: ANOVA estimate (MS_C - MS_E)/n by about 2 MS_E/n (it counts the uncertainty of
#: the occasion effects), so ICC(2,1) sits lower (benchmark: median 0.29 sd, at most
#: 0.03 absolute).
AGREE_SD_ICC2, AGREE_ICC2_ABS = 0.8, 0.035
#: Posterior median of the between-session variance against the moment estimate on
#: the same data (both estimate it from 60 differences; they differ by ~10 %).
MOMENT_RTOL = 0.25
#: Covered intervals out of COVERAGE_REPS simulated studies (P(X < 25 | 0.95) = 1.6 %).
COVERAGE_REPS, COVERAGE_MIN = 30, 25


def _balanced(rng, n, k, sd_s=2.0, sd_o=0.4, sd_e=1.0):
    y = 10 + rng.normal(0, sd_s, n)[:, None] + rng.normal(0, sd_o, k)[None, :]
    y = y + rng.normal(0, sd_e, (n, k))
    return y.ravel(), np.repeat(np.arange(n), k), np.tile(np.arange(k), n)


def _box_tiao(y, subj, n, k, draws, rng):
    """Exact posterior of (sigma_s^2, sigma_e^2), balanced one-way, prior 1/(t1 t3)."""
    m = y.reshape(n, k)
    ssr = k * np.sum((m.mean(1) - m.mean()) ** 2)
    sse = np.sum((m - m.mean(1, keepdims=True)) ** 2)
    t1 = ssr / rng.chisquare(n - 1, 4 * draws)
    t3 = sse / rng.chisquare(n * (k - 1), 4 * draws)
    keep = t1 >= t3
    return ((t1 - t3) / k)[keep][:draws], t3[keep][:draws]


def test_one_way_posterior_is_the_exact_one():
    rng = np.random.default_rng(11)
    n, k = 12, 3
    y, subj, _ = _balanced(rng, n, k, sd_s=1.0, sd_o=0.0)
    vc = variance_components(y, subj, rng=3)
    s2, e2 = _box_tiao(y, subj, n, k, 200_000, np.random.default_rng(4))
    for ours, exact in ((vc.sigma2_subject.ravel(), s2), (vc.sigma2_error.ravel(), e2)):
        sd = exact.std()
        assert abs(ours.mean() - exact.mean()) < EXACT_SD_TOL * sd
        for q in (0.05, 0.5, 0.95):
            assert abs(np.quantile(ours, q) - np.quantile(exact, q)) < EXACT_SD_TOL * sd
    assert vc.converged and vc.n_subjects == n and vc.n_sessions == n * k


@pytest.mark.parametrize(("n", "k", "seed"), [(20, 2, 1), (30, 2, 2), (20, 3, 3), (30, 3, 4)])
def test_point_estimates_agree_with_pingouin(n, k, seed):
    rng = np.random.default_rng(seed)
    y, subj, occ = _balanced(rng, n, k)
    vc = variance_components(y, subj, occ, rng=seed)
    s = vc.summaries()
    table = vc.summary()
    assert list(table.index) == list(s) and table.loc["sem", "mean"] == s["sem"].mean
    df = pd.DataFrame({"s": subj, "o": occ, "y": y})
    icc = pg.intraclass_corr(df, targets="s", raters="o", ratings="y").set_index("Type")["ICC"]
    icc2 = icc.get("ICC(A,1)", icc.get("ICC2"))
    icc3 = icc.get("ICC(C,1)", icc.get("ICC3"))
    assert abs(s["icc"].mean - icc2) < min(AGREE_SD_ICC2 * s["icc"].sd, AGREE_ICC2_ABS)
    assert abs(s["icc_3_1"].mean - icc3) < AGREE_SD * s["icc_3_1"].sd
    # SEM: sqrt(MS_E) of the two-way ANOVA
    m = y.reshape(n, k)
    resid = m - m.mean(1, keepdims=True) - m.mean(0, keepdims=True) + m.mean()
    sem = np.sqrt(np.sum(resid**2) / ((n - 1) * (k - 1)))
    assert abs(s["sem"].mean - sem) < AGREE_SD * s["sem"].sd
    assert s["mdc95"].mean == pytest.approx(MDC_FACTOR * s["sem"].mean)


def test_each_sessions_own_uncertainty_is_propagated():
    """Known within-session variances separate the between-session sd from them."""
    rng = np.random.default_rng(5)
    n, sd_between = 60, 0.8
    v = rng.uniform(0.05, 1.5, (n, 2))  # sessions with few or many taps
    y = rng.normal(0, 2, n)[:, None] + rng.normal(0, sd_between, (n, 2))
    y = y + rng.normal(0, np.sqrt(v))
    subj = np.repeat(np.arange(n), 2)
    vc = variance_components(y.ravel(), subj, None, v.ravel(), rng=1)
    between = vc.summaries()["between_sd"]
    # oracle: the moment estimate from the differences, E[d^2] = 2 s_b^2 + v_1 + v_2
    d = y[:, 0] - y[:, 1]
    moment = (np.mean(d**2) - np.mean(v.sum(axis=1))) / 2
    assert np.median(vc.sigma2_between) == pytest.approx(moment, rel=MOMENT_RTOL)
    assert vc.within_var_mean == pytest.approx(v.mean())
    assert between.hdi_low > 0.3  # clearly above zero
    # ignoring them puts them into the between-session variance; SEM is the same
    naive = variance_components(y.ravel(), subj, None, None, rng=1)
    assert np.median(naive.sigma2_between) == pytest.approx(
        np.median(vc.sigma2_error), rel=MOMENT_RTOL
    )


def test_bad_designs_are_clear_errors():
    with pytest.raises(InputError, match="1 subject"):
        variance_components([1.0, 2.0, 3.0], ["a", "a", "b"])
    with pytest.raises(InputError, match="only one occasion"):
        variance_components([1.0, 2.0, 3.0, 4.0], ["a", "a", "b", "b"], [1, 1, 1, 1])
    with pytest.raises(InputError, match="finite"):
        variance_components([1.0, np.nan, 3.0, 4.0], ["a", "a", "b", "b"])
    with pytest.raises(InputError, match="variance >= 0"):
        variance_components([1.0, 2.0, 3.0, 4.0], ["a", "a", "b", "b"], None, [1, -1, 1, 1])


def test_same_seed_same_draws():
    rng = np.random.default_rng(2)
    y, subj, occ = _balanced(rng, 10, 2)
    a = variance_components(y, subj, occ, rng=7).icc_2_1()
    b = variance_components(y, subj, occ, rng=7).icc_2_1()
    assert np.array_equal(a, b)


@pytest.mark.slow
def test_importance_sampling_agrees_with_emcee():
    rng = np.random.default_rng(8)
    y, subj, occ = _balanced(rng, 15, 2)
    a = variance_components(y, subj, occ, method="importance", rng=1).summaries()
    b = variance_components(y, subj, occ, method="mcmc", rng=1).summaries()
    for name in ("icc", "icc_3_1", "sem"):
        assert abs(a[name].mean - b[name].mean) < EXACT_SD_TOL * b[name].sd
        assert abs(a[name].hdi_low - b[name].hdi_low) < 2 * EXACT_SD_TOL * b[name].sd


@pytest.mark.slow
@pytest.mark.parametrize("misspecified", [False, True])
def test_intervals_cover_the_truth(misspecified):
    """Coverage of ICC(3,1), SEM and ICC(2,1) (occasions' own variance) intervals.

    Misspecified: subjects and session errors from Student-t with 4 dof (heavy tails)
    scaled to the same variances.
    """
    rng = np.random.default_rng(100 + misspecified)
    n, k, sd_s, sd_e = 12, 2, 1.5, 1.0
    hits = np.zeros(3, dtype=int)
    for rep in range(COVERAGE_REPS):
        if misspecified:
            a = rng.standard_t(4, n) * sd_s / np.sqrt(2.0)
            e = rng.standard_t(4, (n, k)) * sd_e / np.sqrt(2.0)
        else:
            a, e = rng.normal(0, sd_s, n), rng.normal(0, sd_e, (n, k))
        b = rng.normal(0, 0.3, k)
        y = (a[:, None] + b[None, :] + e).ravel()
        vc = variance_components(y, np.repeat(np.arange(n), k), np.tile(np.arange(k), n), rng=rep)
        s = vc.summaries()
        theta_o = np.var(b, ddof=1)
        truth = (sd_s**2 / (sd_s**2 + sd_e**2), sd_e, sd_s**2 / (sd_s**2 + theta_o + sd_e**2))
        for i, (name, t) in enumerate(zip(("icc_3_1", "sem", "icc"), truth, strict=True)):
            hits[i] += s[name].hdi_low <= t <= s[name].hdi_high
    assert (hits >= COVERAGE_MIN).all(), hits
