"""The hierarchical model over subjects against closed forms, brute force, scipy and simulation."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
from scipy import stats

from bayesmuscle.errors import InputError
from bayesmuscle.inference.sampling import summarize
from bayesmuscle.population.hierarchical import (
    _mixture,
    classical_one_sample,
    estimate_from_draws,
    fit_population,
)

#: Monte Carlo error of a 2.5 % / 97.5 % quantile from 20000 draws, in posterior sds
#: (sqrt(q(1-q)/N)/pdf ~ 0.016 sd for a t density; three of those).
QUANTILE_TOL_SD = 0.05
#: Relative MC error of a posterior mean/sd from 20000 iid draws (several standard errors).
MOMENT_RTOL = 0.03
#: Interval-width ratio Bayes/classical allowed on a cohort of 27 with tiny within-subject
#: sds: the uniform prior on tau costs one degree of freedom (t_25 vs t_26: +2 %).
WIDTH_RATIO = (0.97, 1.08)
#: Coverage targets of 95 % HDIs over simulated cohorts (the population benchmark's band).
COVERAGE = (0.90, 0.98)
#: Relative error of the Student-t scale-mixture rule against scipy's t density.
MIXTURE_RTOL = 2e-6


def _tiny(n):
    return np.full(n, 1e-9)


def test_closed_form_without_within_subject_error():
    """s_i -> 0: mu ~ t_{n-2}(ybar, S sqrt((n-1)/((n-2)n))), (n-1)S^2/tau^2 ~ chi2_{n-2}."""
    rng = np.random.default_rng(3)
    n = 12
    y = rng.normal(4.0, 2.0, n)
    fit = fit_population(y, _tiny(n), n_draws=20000, rng=1)
    S = y.std(ddof=1)
    scale = S * math.sqrt((n - 1) / ((n - 2) * n))
    post_sd = scale * math.sqrt((n - 2) / (n - 4))
    q_mu = np.quantile(fit.mean, [0.025, 0.5, 0.975])
    exact = stats.t.ppf([0.025, 0.5, 0.975], n - 2, loc=y.mean(), scale=scale)
    assert np.max(np.abs(q_mu - exact)) < QUANTILE_TOL_SD * post_sd
    q_tau = np.quantile(fit.between_sd, [0.025, 0.5, 0.975])
    exact_tau = np.sqrt((n - 1) * S**2 / stats.chi2.ppf([0.975, 0.5, 0.025], n - 2))
    assert np.max(np.abs(q_tau - exact_tau)) < QUANTILE_TOL_SD * 3 * fit.between_sd.std()
    # the subjects' true effects are their own values when they carry no error
    assert np.allclose(fit.theta.mean(axis=0), y, atol=1e-6)


def test_covariates_closed_form_is_ols():
    """s_i -> 0 with covariates: b ~ t_{n-p-1}(b_OLS, se_OLS sqrt((n-p)/(n-p-1)))."""
    rng = np.random.default_rng(4)
    n = 20
    bmi = rng.normal(23, 2, n)
    male = (rng.random(n) < 0.5).astype(float)
    y = 5.0 + 0.8 * (bmi - bmi.mean()) - 1.5 * (male - male.mean()) + rng.normal(0, 1.0, n)
    fit = fit_population(
        y, _tiny(n), covariates={"bmi": bmi, "gender[Male]": male}, n_draws=20000, rng=2
    )
    X = np.column_stack([np.ones(n), bmi - bmi.mean(), male - male.mean()])
    b, rss, *_ = np.linalg.lstsq(X, y, rcond=None)
    p = X.shape[1]
    se = np.sqrt(rss[0] / (n - p) * np.diag(np.linalg.inv(X.T @ X)))
    nu = n - p - 1
    scale = se * math.sqrt((n - p) / nu)
    draws = np.column_stack([fit.mean, fit.coefficients])
    for j in range(p):
        exact = stats.t.ppf([0.025, 0.975], nu, loc=b[j], scale=scale[j])
        got = np.quantile(draws[:, j], [0.025, 0.975])
        assert np.max(np.abs(got - exact)) < QUANTILE_TOL_SD * scale[j] * 1.2
    assert fit.covariates == ("bmi", "gender[Male]")
    assert np.allclose(fit.covariate_means, [bmi.mean(), male.mean()])


def _brute_force_normal(y, s, mu_grid, tau_grid):
    """Posterior moments of (mu, tau) on a 2-D grid (flat mu, uniform tau)."""
    M, T = np.meshgrid(mu_grid, tau_grid, indexing="ij")
    V = s[None, None, :] ** 2 + T[..., None] ** 2
    logp = np.sum(-0.5 * np.log(V) - 0.5 * (y - M[..., None]) ** 2 / V, axis=2)
    w = np.exp(logp - logp.max())
    w /= w.sum()
    m_mu = np.sum(w * M)
    m_tau = np.sum(w * T)
    return (
        m_mu,
        math.sqrt(np.sum(w * (M - m_mu) ** 2)),
        m_tau,
        math.sqrt(np.sum(w * (T - m_tau) ** 2)),
    )


def test_unequal_errors_against_brute_force():
    rng = np.random.default_rng(5)
    n = 9
    s = rng.uniform(0.3, 2.5, n)
    y = 1.0 + 1.2 * rng.standard_normal(n) + s * rng.standard_normal(n)
    fit = fit_population(y, s, n_draws=20000, rng=3)
    mu, sd_mu, tau, sd_tau = _brute_force_normal(
        y, s, np.linspace(-6, 8, 561), np.linspace(1e-4, 15, 1200)
    )
    assert fit.mean.mean() == pytest.approx(mu, abs=MOMENT_RTOL * sd_mu * 3)
    assert fit.mean.std() == pytest.approx(sd_mu, rel=MOMENT_RTOL)
    assert fit.between_sd.mean() == pytest.approx(tau, rel=MOMENT_RTOL)
    assert fit.between_sd.std() == pytest.approx(sd_tau, rel=2 * MOMENT_RTOL)
    # shrinkage: each subject's posterior mean lies between its own value and the mean
    th = fit.theta.mean(axis=0)
    lo, hi = np.minimum(y, mu), np.maximum(y, mu)
    assert np.all((th >= lo - 0.05) & (th <= hi + 0.05))


def test_agrees_with_paired_t_test():
    """Normal tails, small within-subject sds: the paired t test's estimate is in the HDI
    and the interval widths are similar."""
    rng = np.random.default_rng(6)
    n = 27
    reference = rng.normal(15.0, 2.0, n)
    loaded = reference + rng.normal(6.5, 3.0, n)
    sd = np.full(n, 0.05)
    fit = fit_population(loaded - reference, np.hypot(sd, sd), n_draws=20000, rng=4)
    t = stats.ttest_rel(loaded, reference)
    ci = t.confidence_interval(0.95)
    est = float(np.mean(loaded - reference))
    s = summarize(fit.mean)
    assert s.hdi_low < est < s.hdi_high
    ratio = (s.hdi_high - s.hdi_low) / (ci.high - ci.low)
    assert WIDTH_RATIO[0] < ratio < WIDTH_RATIO[1]
    c = classical_one_sample(loaded - reference)
    assert c.mean == pytest.approx(est)
    assert (c.ci95_low, c.ci95_high) == pytest.approx((ci.low, ci.high))
    assert c.p_value == pytest.approx(t.pvalue)


def test_coverage_by_simulation():
    """95 % HDIs of the population mean and between-subject sd cover the truth 90-98 %."""
    rng = np.random.default_rng(7)
    reps, n, mu, tau = 200, 15, 2.0, 1.5
    hit_mu = hit_tau = 0
    for r in range(reps):
        s = rng.uniform(0.2, 1.0, n)
        y = mu + tau * rng.standard_normal(n) + s * rng.standard_normal(n)
        fit = fit_population(y, s, n_draws=1000, rng=r)
        a, b = fit.mean_summary(), fit.between_sd_summary()
        hit_mu += a.hdi_low <= mu <= a.hdi_high
        hit_tau += b.hdi_low <= tau <= b.hdi_high
    assert COVERAGE[0] <= hit_mu / reps <= COVERAGE[1]
    assert COVERAGE[0] <= hit_tau / reps <= COVERAGE[1]


def test_mixture_rule_is_the_t_density():
    for nu in (2.5, 3.0, 4.0, 10.0, 30.0):
        w, logw = _mixture(nu)
        r = np.linspace(0.0, 40.0, 201)
        mix = np.sum(np.exp(logw) * stats.norm.pdf(r[:, None], 0.0, 1.0 / np.sqrt(w)), axis=1)
        assert np.max(np.abs(mix / stats.t.pdf(r, nu) - 1.0)) < MIXTURE_RTOL


def _brute_force_student(y, s, nu, mu_grid, tau_grid):
    """Posterior means of (mu, tau): the t-normal convolution by trapezoid on a theta grid."""
    theta = np.linspace(y.min() - 30, y.max() + 30, 801)
    weights = np.full(theta.size, theta[1] - theta[0])
    weights[[0, -1]] /= 2
    lik_y = stats.norm.pdf(y[:, None], theta[None, :], s[:, None]) * weights  # n, K
    logp = np.zeros((mu_grid.size, tau_grid.size))
    for j, tau in enumerate(tau_grid):
        prior = stats.t.pdf(theta[None, :], nu, loc=mu_grid[:, None], scale=tau)  # M, K
        logp[:, j] = np.log(prior @ lik_y.T).sum(axis=1)
    w = np.exp(logp - logp.max())
    w /= w.sum()
    return float(np.sum(w * mu_grid[:, None])), float(np.sum(w * tau_grid[None, :]))


@pytest.mark.slow
def test_student_against_brute_force():
    rng = np.random.default_rng(8)
    n = 8
    s = rng.uniform(0.3, 1.0, n)
    y = 2.0 + rng.standard_t(4, n) + s * rng.standard_normal(n)
    y[0] += 6.0  # an odd subject
    fit = fit_population(y, s, tails="student", nu=4.0, rng=5)
    mu, tau = _brute_force_student(y, s, 4.0, np.linspace(-3, 8, 89), np.linspace(0.02, 30, 200))
    assert fit.converged
    assert fit.method == "emcee"
    assert fit.mean.mean() == pytest.approx(mu, abs=0.1 * fit.mean.std())
    scale = fit.between_sd / math.sqrt(4.0 / 2.0)
    assert scale.mean() == pytest.approx(tau, rel=0.05)


def test_student_is_robust_to_an_outlier():
    rng = np.random.default_rng(9)
    n, mu = 20, 3.0
    s = np.full(n, 0.2)
    y = mu + rng.normal(0.0, 1.0, n)
    y[:2] += 15.0
    normal = fit_population(y, s, rng=6)
    robust = fit_population(y, s, tails="student", rng=6)
    assert abs(robust.mean.mean() - mu) < 0.5 * abs(normal.mean.mean() - mu)


def test_results_are_reproducible_and_portable(tmp_path):
    y, s = np.array([1.0, 2.0, 3.5, 2.2, 1.7]), np.array([0.3, 0.2, 0.5, 0.1, 0.4])
    a = fit_population(y, s, subjects=list("ABCDE"), rng=11, n_draws=500)
    b = fit_population(y, s, subjects=list("ABCDE"), rng=11, n_draws=500)
    assert np.array_equal(a.mean, b.mean)
    assert pickle.loads(pickle.dumps(a)).mean_summary() == a.mean_summary()
    table = a.summary()
    assert list(table.columns) == ["mean", "sd", "hdi95_low", "hdi95_high"]
    assert "theta[C]" in table.index
    idata = a.to_idata()
    assert idata.posterior["theta"].sizes["subject"] == 5
    d = a.to_dict()
    assert set(d["mean"]) == {"mean", "sd", "hdi95"}
    assert [x["subject"] for x in d["subjects"]] == list("ABCDE")
    assert 0.0 <= d["p_increase"] <= 1.0
    with pytest.raises(ValueError, match=r"immutable|read-only"):
        a.mean[0] = 0.0


def test_estimate_from_draws():
    draws = np.random.default_rng(0).normal(2.0, 0.5, 10000)
    m, sd = estimate_from_draws(draws)
    assert m == pytest.approx(2.0, abs=0.02)
    assert sd == pytest.approx(0.5, rel=0.03)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"estimate": [1.0, 2.0, 3.0], "estimate_sd": [0.1] * 3}, "3 subject"),
        ({"estimate": [1.0, 2.0, np.nan, 4.0], "estimate_sd": [0.1] * 4}, "finite"),
        ({"estimate": [1.0, 2.0, 3.0, 4.0], "estimate_sd": [0.1] * 3}, "differ in length"),
        ({"estimate": [2.0] * 5, "estimate_sd": [0.0] * 5}, "neither vary"),
        (
            {"estimate": [1, 2, 3, 4, 5], "estimate_sd": [0.1] * 5, "covariates": {"g": [1] * 5}},
            "same for every subject",
        ),
        (
            {
                "estimate": [1, 2, 3, 4],
                "estimate_sd": [0.1] * 4,
                "covariates": {"g": [0, 1, 0, 1]},
            },
            "4 subject",
        ),
        (
            {"estimate": [1, 2, 3, 4, 5], "estimate_sd": [0.1] * 5, "subjects": list("AABCD")},
            "unique",
        ),
    ],
)
def test_bad_input(kwargs, match):
    with pytest.raises(InputError, match=match):
        fit_population(**kwargs)
