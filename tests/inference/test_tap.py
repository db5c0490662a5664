"""Oracle tests of the one-tap posterior (bayesmuscle.inference.tap)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.special import gammaln

from bayesmuscle.bounds import crb_for_recording
from bayesmuscle.errors import ConvergenceWarning, InputError
from bayesmuscle.inference.sampling import arviz, sample
from bayesmuscle.inference.tap import (
    TAP_SAMPLER_CONFIG,
    TapData,
    TapPrior,
    analyze_tap,
    load_tap_result,
    save_tap_result,
    tap_conditional,
    tap_laplace,
    tap_log_marginal,
    tap_mean_signal,
)
from bayesmuscle.model import ModeParameters, n_from_beta
from bayesmuscle.simulate import simulate_tap

QUIET = dataclasses.replace(TAP_SAMPLER_CONFIG, progress=False)

#: Closed-form marginal vs a dense evaluation with the explicit N x 3 basis (rounding).
RTOL_DENSE = 1e-9
#: Closed-form marginal vs brute-force quadrature over (b1, b2, c, sigma): trapezoid
#: rules on smooth bell-shaped integrands (measured agreement 1e-12).
ATOL_LOG_BRUTE = 1e-9
#: Posterior mean within this many posterior sd of the truth (99.7 % if calibrated).
Z_MAX = 3.0
#: Posterior sd of beta and f against the Cramér-Rao bound of the tap: an efficient
#: posterior has sd ~ CRB; a broken likelihood or sampler would be off by far more.
SD_OVER_CRB = (0.85, 1.15)

RECOVERY_CASES = [
    # beta, f_hz, snr_db, offset_m_s2, seed
    (1.0, 15.0, 30.0, 0.0, 11),
    (0.4, 35.0, 20.0, 0.3, 12),
    (1.5, 12.0, 25.0, -0.2, 13),
    (0.7, 26.0, 40.0, 0.1, 14),
]


def _tap(beta=1.0, f_hz=15.0, snr_db=30.0, offset=0.0, seed=1):
    return simulate_tap(
        ModeParameters.from_decrement(beta, f_hz), snr_db=snr_db, offset_m_s2=offset, rng=seed
    )


@pytest.fixture(scope="module")
def result():
    return analyze_tap(_tap(seed=3), config=QUIET, rng=5, predictive=True)


# --- the likelihood core ---------------------------------------------------------------


def _dense_log_marginal(alpha, omega, t, y):
    g = np.stack(
        [
            np.exp(-alpha * t) * np.cos(omega * t),
            np.exp(-alpha * t) * np.sin(omega * t),
            np.ones_like(t),
        ],
        axis=1,
    )
    m = g.T @ g
    h = g.T @ y
    rss = y @ y - h @ np.linalg.solve(m, h)
    dof = y.size - 3
    return (
        gammaln(dof / 2)
        - math.log(2)
        - dof / 2 * math.log(math.pi * rss)
        - 0.5 * np.linalg.slogdet(m)[1]
    )


def test_log_marginal_matches_dense_normal_equations():
    rec = _tap(offset=0.4)
    data = TapData.from_recording(rec)
    gen = np.random.default_rng(0)
    alpha = gen.uniform(1.0, 60.0, 7)
    omega = 2 * np.pi * gen.uniform(6.0, 60.0, 7)
    got = tap_log_marginal(alpha, omega, data)
    want = [
        _dense_log_marginal(a, w, data.time_s, data.acceleration_m_s2)
        for a, w in zip(alpha, omega, strict=True)
    ]
    np.testing.assert_allclose(got, want, rtol=RTOL_DENSE)
    # broadcasting over parameter arrays keeps shapes
    assert tap_log_marginal(alpha.reshape(7, 1), omega[:3], data).shape == (7, 3)


def test_conditional_and_mean_signal_match_least_squares():
    rec = _tap(offset=0.4)
    data = TapData.from_recording(rec)
    a, w = rec.truth.alpha_per_s, 2 * np.pi * rec.truth.f_hz
    t, y = data.time_s, data.acceleration_m_s2
    g = np.stack(
        [np.exp(-a * t) * np.cos(w * t), np.exp(-a * t) * np.sin(w * t), np.ones_like(t)], axis=1
    )
    coef, *_ = np.linalg.lstsq(g, y, rcond=None)
    cond = tap_conditional(a, w, data)
    np.testing.assert_allclose(cond.coef, coef, rtol=1e-9)
    np.testing.assert_allclose(cond.cov_unscaled, np.linalg.inv(g.T @ g), rtol=1e-8)
    assert cond.rss == pytest.approx(np.sum((y - g @ coef) ** 2), rel=1e-9)
    assert cond.dof == y.size - 3
    mu = tap_mean_signal([a], [w], coef[None], data)
    np.testing.assert_allclose(mu[0], g @ coef, rtol=1e-10, atol=1e-12)


def _brute_log_marginal(alpha, omega, data):
    """ln of the integral over b (3-D grid) and sigma (log grid) of N(y|Gb, s^2) / s."""
    t, y = data.time_s, data.acceleration_m_s2
    g = np.stack(
        [
            np.exp(-alpha * t) * np.cos(omega * t),
            np.exp(-alpha * t) * np.sin(omega * t),
            np.ones_like(t),
        ],
        axis=1,
    )
    # grid in whitened coordinates b = b_hat + sigma L u, L L^T = (G^T G)^{-1} (a change
    # of variables with Jacobian sigma^3 |L|), u on [-7, 7]^3
    b_hat, *_ = np.linalg.lstsq(g, y, rcond=None)
    chol = np.linalg.cholesky(np.linalg.inv(g.T @ g))
    u = np.linspace(-7.0, 7.0, 25)
    du = u[1] - u[0]
    grid_u = np.stack(np.meshgrid(u, u, u, indexing="ij"), -1).reshape(-1, 3)
    s_hat = math.sqrt(np.sum((y - g @ b_hat) ** 2) / (y.size - 3))
    log_s = np.linspace(math.log(s_hat) - 3.0, math.log(s_hat) + 6.0, 181)
    log_jac = np.sum(np.log(np.diag(chol))) + 3 * math.log(du)
    inner = []
    for ls in log_s:
        s = math.exp(ls)
        b = b_hat + s * grid_u @ chol.T
        resid = y[None, :] - b @ g.T
        loglik = -0.5 * np.sum(resid**2, axis=1) / s**2 - y.size * math.log(
            math.sqrt(2 * math.pi) * s
        )
        mx = loglik.max()
        # integral over b (volume element s^3 |L| du^3); p(sigma) d sigma = d ln sigma
        inner.append(mx + math.log(np.sum(np.exp(loglik - mx))) + 3 * ls + log_jac)
    inner = np.asarray(inner)
    mx = inner.max()
    return mx + math.log(np.trapezoid(np.exp(inner - mx), log_s))


@pytest.mark.parametrize(("alpha", "f_hz"), [(15.0, 15.0), (40.0, 22.0), (5.0, 9.0)])
def test_log_marginal_matches_brute_force_integration(alpha, f_hz):
    gen = np.random.default_rng(2)
    dt = 1 / 3200
    n = 14
    t = np.arange(n) * 8 * dt  # a short, coarse window keeps the grids small
    y = 2.0 * np.exp(-15.0 * t) * np.cos(2 * np.pi * 15.0 * t + 0.3) + 0.2
    y += gen.normal(0.0, 0.1, n)
    data = TapData.from_arrays(y, 8 * dt)
    got = float(tap_log_marginal(alpha, 2 * np.pi * f_hz, data))
    assert got == pytest.approx(
        _brute_log_marginal(alpha, 2 * np.pi * f_hz, data), abs=ATOL_LOG_BRUTE
    )


def test_log_marginal_at_zero_decay_matches_dense():
    data = TapData.from_recording(_tap())
    want = _dense_log_marginal(0.0, 90.0, data.time_s, data.acceleration_m_s2)
    assert float(tap_log_marginal(0.0, 90.0, data)) == pytest.approx(want, rel=RTOL_DENSE)


def test_log_marginal_outside_support_is_minus_inf():
    data = TapData.from_recording(_tap())
    out = tap_log_marginal([10.0, 10.0, np.nan], [0.0, 2 * np.pi * 2000.0, 90.0], data)
    assert np.all(np.isneginf(out))


# --- the prior -------------------------------------------------------------------------


@pytest.mark.parametrize("shape", ["log-uniform", "uniform"])
def test_prior_is_normalised_and_samples_inside(shape):
    prior = TapPrior(beta=(0.2, 2.0), f_hz=(10.0, 50.0), shape=shape)
    b = np.linspace(0.2, 2.0, 801)
    f = np.linspace(10.0, 50.0, 801)
    dens = np.exp(prior.log_density(b[:, None], f[None, :]))
    total = np.trapezoid(np.trapezoid(dens, f, axis=1), b)
    assert total == pytest.approx(1.0, rel=1e-4)
    beta, f_hz = prior.sample(2000, rng=0)
    assert beta.min() >= 0.2 and beta.max() <= 2.0 and f_hz.min() >= 10 and f_hz.max() <= 50
    # the sampler agrees with the density: median of beta
    want = math.sqrt(0.2 * 2.0) if shape == "log-uniform" else 1.1
    assert np.median(beta) == pytest.approx(want, rel=0.05)
    assert np.isneginf(prior.log_density(2.5, 20.0))
    assert TapPrior.from_dict(prior.to_dict()) == prior


def test_prior_validation():
    with pytest.raises(ValueError, match="0 < low < high"):
        TapPrior(beta=(1.0, 0.5))
    with pytest.raises(ValueError, match="shape"):
        TapPrior(shape="normal")


# --- the posterior ---------------------------------------------------------------------


@pytest.mark.parametrize(("beta", "f_hz", "snr_db", "offset", "seed"), RECOVERY_CASES)
def test_posterior_recovers_simulated_tap(beta, f_hz, snr_db, offset, seed):
    rec = _tap(beta, f_hz, snr_db, offset, seed)
    res = analyze_tap(rec, config=QUIET, pointwise=False, rng=seed)
    crb = crb_for_recording(rec)
    assert res.converged
    for summ, truth, bound in (
        (res.beta, rec.truth.beta, crb.sd_beta),
        (res.f_hz, rec.truth.f_hz, crb.sd_f_hz),
    ):
        assert abs(summ.mean - truth) < Z_MAX * summ.sd
        assert SD_OVER_CRB[0] < summ.sd / bound < SD_OVER_CRB[1]
        assert summ.hdi_low < summ.mean < summ.hdi_high
    assert res.n.mean == pytest.approx(n_from_beta(res.beta.mean), rel=1e-3)
    assert res.alpha_per_s.mean == pytest.approx(rec.truth.alpha_per_s, rel=0.1)
    assert res.omega_n_rad_s.mean == pytest.approx(rec.truth.omega_n_rad_s, rel=0.01)


def test_truth_inside_95_hdi(result):
    truth = _tap(seed=3).truth
    for summ, value in ((result.beta, truth.beta), (result.f_hz, truth.f_hz)):
        assert summ.hdi_low <= value <= summ.hdi_high


#: Stored draws are float32: a quantity derived in float64 and rounded, against the
#: same relation applied to rounded draws, agree to a few float32 ulps (2^-24 each).
RTOL_FLOAT32 = 1e-6


def test_derived_quantities_per_draw(result):
    post = result.idata.posterior
    beta, f = np.asarray(post["beta"]), np.asarray(post["f_hz"])
    np.testing.assert_allclose(post["n"], n_from_beta(beta), rtol=RTOL_FLOAT32)
    np.testing.assert_allclose(post["alpha_per_s"], beta * f, rtol=RTOL_FLOAT32)
    np.testing.assert_allclose(post["omega_d_rad_s"], 2 * np.pi * f, rtol=RTOL_FLOAT32)
    n = np.asarray(post["n"])
    np.testing.assert_allclose(
        post["omega_n_rad_s"], 2 * np.pi * f / np.sqrt(1 - n**2), rtol=RTOL_FLOAT32
    )
    truth = _tap(seed=3).truth
    sigma = np.asarray(post["sigma_m_s2"])
    assert abs(sigma.mean() - truth.noise_sd_m_s2) < Z_MAX * sigma.std()
    offset = np.asarray(post["offset_m_s2"])
    assert abs(offset.mean()) < Z_MAX * offset.std()


def test_inference_data_groups_and_loo(result):
    idata = result.idata
    for group in (
        "posterior",
        "sample_stats",
        "log_likelihood",
        "observed_data",
        "constant_data",
        "posterior_predictive",
    ):
        assert group in idata.groups()
    n_window = _tap(seed=3).n_samples - _tap(seed=3).free_start_index
    assert idata.log_likelihood["acceleration_m_s2"].shape[-1] == n_window
    assert idata.observed_data["acceleration_m_s2"].shape == (n_window,)
    az = arviz()
    loo = az.loo(idata)
    assert np.isfinite(loo.elpd_loo)
    assert np.all(np.asarray(loo.pareto_k) < 0.7)


def test_netcdf_round_trip(result, tmp_path):
    path = save_tap_result(result, tmp_path / "tap.nc")
    back = load_tap_result(path)
    assert back.beta == result.beta and back.f_hz == result.f_hz and back.n == result.n
    assert back.device == result.device
    assert back.diagnostics == result.diagnostics
    assert back.prior == result.prior
    np.testing.assert_array_equal(back.idata.posterior["beta"], result.idata.posterior["beta"])
    np.testing.assert_array_equal(
        back.idata.log_likelihood["acceleration_m_s2"],
        result.idata.log_likelihood["acceleration_m_s2"],
    )
    assert back.to_dict() == result.to_dict()
    assert back.summary().equals(result.summary())


def test_summary_is_a_table_of_the_summaries(result):
    s = result.summary()
    assert list(s.index)[:5] == ["beta", "n", "f_hz", "omega_n_rad_s", "alpha_per_s"]
    assert list(s.columns) == ["mean", "sd", "hdi95_low", "hdi95_high"]
    b = result.beta
    assert tuple(s.loc["beta"]) == (b.mean, b.sd, b.hdi_low, b.hdi_high)


def test_load_rejects_other_files(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        load_tap_result(tmp_path / "missing.nc")


def test_same_seed_same_draws():
    rec = _tap(seed=4)
    a = analyze_tap(rec, config=QUIET, pointwise=False, rng=9)
    b = analyze_tap(rec, config=QUIET, pointwise=False, rng=9)
    c = analyze_tap(rec, config=QUIET, pointwise=False, rng=10)
    for name in ("beta", "f_hz", "sigma_m_s2", "b_cos_m_s2"):
        np.testing.assert_array_equal(a.idata.posterior[name], b.idata.posterior[name])
    assert not np.array_equal(a.idata.posterior["beta"], c.idata.posterior["beta"])


def test_tiny_run_is_flagged_not_converged():
    tiny = dataclasses.replace(
        QUIET, n_walkers=4, n_ensembles=2, n_warmup=0, n_steps=10, max_steps=10
    )
    with pytest.warns(ConvergenceWarning, match="did not converge"):
        res = analyze_tap(_tap(seed=4), config=tiny, pointwise=False, rng=1, method="emcee")
    assert not res.converged
    assert res.diagnostics.reasons
    assert res.to_dict()["diagnostics"]["converged"] is False
    assert res.idata.posterior.attrs["converged"] == 0


def test_device_failure_falls_back_to_grid():
    # at -5 dB the device finds no clean pair of peaks; the grid search still finds the mode
    rec = _tap(snr_db=-5.0, seed=1)
    res = analyze_tap(rec, config=QUIET, pointwise=False, rng=2)
    assert res.device is None
    assert res.to_dict()["device"] == dict.fromkeys(("F_hz", "D", "S_n_per_m", "R_ms", "C"))
    assert abs(res.beta.mean - rec.truth.beta) < Z_MAX * res.beta.sd
    assert abs(res.f_hz.mean - rec.truth.f_hz) < Z_MAX * res.f_hz.sd


def test_custom_prior_is_used():
    prior = TapPrior(beta=(0.8, 1.2), f_hz=(14.0, 16.0), shape="uniform")
    res = analyze_tap(_tap(seed=6, snr_db=0.0), prior=prior, config=QUIET, pointwise=False, rng=3)
    post = res.idata.posterior
    assert float(post["beta"].min()) >= 0.8 and float(post["beta"].max()) <= 1.2
    assert float(post["f_hz"].min()) >= 14.0 and float(post["f_hz"].max()) <= 16.0


def test_bad_recordings_raise_input_error():
    rec = _tap()
    with pytest.raises(InputError, match="flat"):
        analyze_tap(rec.replace(acceleration_m_s2=np.ones(rec.n_samples)), config=QUIET)
    with pytest.raises(InputError, match=r"two\s+periods"):
        analyze_tap(rec.replace(acceleration_m_s2=rec.acceleration_m_s2[:300]), config=QUIET)
    with pytest.raises(TypeError):
        analyze_tap(rec.acceleration_m_s2, config=QUIET)


def test_laplace_matches_posterior():
    rec = _tap(beta=0.8, f_hz=20.0, snr_db=25.0, seed=21)
    lap = tap_laplace(rec)
    res = analyze_tap(rec, config=QUIET, pointwise=False, rng=4)
    post = res.idata.posterior
    theta = np.stack(
        [np.log(np.asarray(post["beta"]).ravel()), np.log(np.asarray(post["f_hz"]).ravel())]
    )
    sd = np.sqrt(np.diag(lap.cov))
    assert np.all(np.abs(theta.mean(axis=1) - lap.theta) < 0.2 * sd)
    np.testing.assert_allclose(theta.std(axis=1), sd, rtol=0.1)
    assert lap.beta == pytest.approx(res.beta.mean, rel=0.01)
    assert lap.device is not None and lap.data.n == rec.n_samples - rec.free_start_index


def test_independence_moves_sample_a_known_gaussian():
    # the "independence" moves added to sampling.sample for this model: an exact
    # Gaussian target with a deliberately imperfect approximation
    mean = np.array([1.0, -2.0])
    cov = np.array([[1.0, 0.6], [0.6, 2.0]])
    prec = np.linalg.inv(cov)

    def log_prob(x):
        d = x - mean
        return -0.5 * np.einsum("ki,ij,kj->k", d, prec, d)

    cfg = dataclasses.replace(QUIET, n_steps=400, max_steps=400, n_keep=100_000)
    res = sample(
        log_prob,
        mean,
        names=("a", "b"),
        config=cfg,
        vectorize=True,
        rng=0,
        init_scale=[1.0, 1.0],
        approximation=(mean + 0.3, 0.7 * cov),
    )
    draws = res.flat()
    n_eff = res.diagnostics.ess_bulk_min
    assert res.diagnostics.converged
    assert np.all(np.abs(draws.mean(axis=0) - mean) < 4 * np.sqrt(np.diag(cov) / n_eff))
    # sampling sd of a covariance entry: sqrt((S_ii S_jj + S_ij^2) / ESS)
    cov_sd = np.sqrt((np.outer(np.diag(cov), np.diag(cov)) + cov**2) / n_eff)
    assert np.all(np.abs(np.cov(draws.T) - cov) < 4 * cov_sd)
    with pytest.raises(ValueError, match="approximation"):
        sample(log_prob, mean, names=("a", "b"), config=cfg, vectorize=True, rng=0)
