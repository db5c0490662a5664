"""The emcee/ArviZ wrapper against closed-form posteriors."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from bayesmuscle.errors import ConvergenceWarning, InputError
from bayesmuscle.inference.sampling import (
    STORED_MAX_DRAWS,
    STORED_MIN_DRAWS,
    SamplerConfig,
    arviz,
    diagnostics_of,
    fold_walkers,
    load_netcdf,
    sample,
    save_netcdf,
    summarize,
    to_inference_data,
    units_of,
)

COV = np.array([[1.0, 0.6], [0.6, 2.0]])
PREC = np.linalg.inv(COV)
MEAN = np.array([1.0, -2.0])
#: iat_factor 20: the stretch move's autocorrelation time on this Gaussian is about
#: 35 steps, so emcee's 50 x IAT would extend the run to 2400 steps; 20 x IAT with the
#: ESS >= 400 check keeps the moment test's power (its tolerance scales with the ESS).
FAST = SamplerConfig(
    n_walkers=16, n_ensembles=4, n_warmup=200, n_steps=800, iat_factor=20.0, progress=False
)


def gauss_lp(x):
    d = x - MEAN
    return -0.5 * np.einsum("ki,ij,kj->k", d, PREC, d)


@pytest.fixture(scope="module")
def gauss_run():
    return sample(
        gauss_lp,
        MEAN + 1.0,
        names=["a", "b"],
        init_scale=[1, 1],
        vectorize=True,
        config=FAST,
        rng=42,
    )


def test_recovers_gaussian_moments(gauss_run):
    draws = gauss_run.flat()
    ess = gauss_run.diagnostics.ess_bulk_min
    assert gauss_run.diagnostics.converged
    # Monte Carlo standard error of the mean: sd / sqrt(ESS); 5-sigma tolerance
    se = np.sqrt(np.diag(COV) / ess)
    assert np.all(np.abs(draws.mean(0) - MEAN) < 5 * se)
    assert np.allclose(np.cov(draws.T), COV, rtol=0.15, atol=0.1)


def test_layout_and_determinism(gauss_run):
    n_chains = FAST.n_ensembles * gauss_run.n_walkers
    assert gauss_run.samples.shape[0] == n_chains
    # thinned to about the ESS of draws, within [STORED_MIN_DRAWS, STORED_MAX_DRAWS]
    n_draws = gauss_run.samples.shape[0] * gauss_run.samples.shape[1]
    ess = gauss_run.diagnostics.ess_bulk_min
    target = min(max(ess, STORED_MIN_DRAWS), STORED_MAX_DRAWS)
    assert target / 2 < n_draws <= target
    assert n_draws / FAST.n_ensembles >= FAST.min_draws_per_chain
    again = sample(
        gauss_lp,
        MEAN + 1.0,
        names=["a", "b"],
        init_scale=[1, 1],
        vectorize=True,
        config=FAST,
        rng=42,
    )
    assert np.array_equal(again.samples, gauss_run.samples)


def test_non_vectorised_equals_vectorised():
    cfg = SamplerConfig(
        n_walkers=8,
        n_ensembles=2,
        n_warmup=20,
        n_steps=40,
        max_steps=40,
        min_ess=0,
        iat_factor=0,
        progress=False,
    )
    r1 = sample(
        gauss_lp,
        MEAN,
        names=["a", "b"],
        init_scale=[1, 1],
        vectorize=True,
        config=cfg,
        rng=3,
        warn=False,
    )
    r2 = sample(
        lambda x: float(gauss_lp(x[None])[0]),
        MEAN,
        names=["a", "b"],
        init_scale=[1, 1],
        config=cfg,
        rng=3,
        warn=False,
    )
    assert np.allclose(r1.samples, r2.samples)


def test_global_rng_untouched():
    before = np.random.get_state()[1].copy()
    cfg = SamplerConfig(
        n_walkers=8,
        n_ensembles=2,
        n_warmup=10,
        n_steps=20,
        max_steps=20,
        min_ess=0,
        iat_factor=0,
        progress=False,
    )
    sample(gauss_lp, MEAN, names=["a", "b"], vectorize=True, config=cfg, rng=1, warn=False)
    assert np.array_equal(np.random.get_state()[1], before)


def bimodal_lp(x):
    return np.logaddexp(-0.5 * np.sum((x - 6) ** 2, 1) / 0.1, -0.5 * np.sum((x + 6) ** 2, 1) / 0.1)


def test_rhat_across_ensembles_detects_stuck_ensembles():
    # ensembles started in different, well-separated modes never meet: R-hat must say so
    starts = iter([6.0, -6.0, 6.0, -6.0])

    def init(gen, n):
        return next(starts) + 0.1 * gen.standard_normal((n, 1))

    cfg = SamplerConfig(
        n_walkers=8, n_ensembles=4, n_warmup=50, n_steps=200, max_steps=200, progress=False
    )
    with pytest.warns(ConvergenceWarning, match="R-hat"):
        res = sample(bimodal_lp, init, names=["x"], vectorize=True, config=cfg, rng=0)
    assert not res.diagnostics.converged
    assert res.diagnostics.rhat_max > 1.5


def test_short_run_is_flagged_not_silent():
    cfg = SamplerConfig(
        n_walkers=8, n_ensembles=2, n_warmup=0, n_steps=10, max_steps=10, progress=False
    )
    with pytest.warns(ConvergenceWarning):
        res = sample(gauss_lp, MEAN, names=["a", "b"], vectorize=True, config=cfg, rng=0)
    assert not res.diagnostics.converged
    assert any("ESS" in r for r in res.diagnostics.reasons)


def test_bad_start_is_a_clear_error():
    with pytest.raises(ValueError, match="finite log-probability"):
        sample(
            lambda x: np.full(x.shape[0], -np.inf),
            [0.0],
            names=["x"],
            vectorize=True,
            config=FAST,
            rng=0,
        )


def test_inference_data_round_trip(gauss_run, tmp_path):
    ll = -0.5 * gauss_run.samples[..., :1] ** 2
    idata = to_inference_data(gauss_run, log_likelihood={"y": ll}, observed_data={"y": [0.0]})
    assert {"posterior", "sample_stats", "log_likelihood", "observed_data"} <= set(idata.groups())
    path = save_netcdf(idata, tmp_path / "r.nc", compact=False)
    back = load_netcdf(path)
    assert diagnostics_of(back) == gauss_run.diagnostics
    folded = fold_walkers(gauss_run.draws("a"), FAST.n_ensembles, gauss_run.n_walkers)
    assert np.array_equal(back.posterior["a"].values, folded.astype(np.float32))
    assert np.array_equal(back.posterior["a"].values, idata.posterior["a"].values)
    with pytest.raises(InputError, match="not a readable netCDF"):
        load_netcdf(_garbage(tmp_path))


def test_ensembles_are_the_arviz_chains(gauss_run):
    """az.summary's R-hat is across ensembles; walkers are folded into draws."""
    az = arviz()
    ll = -0.5 * gauss_run.samples[..., :1] ** 2
    idata = to_inference_data(gauss_run, log_likelihood={"y": ll}, observed_data={"y": [0.0]})
    post = idata.posterior
    assert post.sizes["chain"] == FAST.n_ensembles
    assert post.sizes["draw"] == gauss_run.n_walkers * gauss_run.samples.shape[1]
    # draw w * n_steps + s of chain g is step s of walker w of ensemble g
    w, step = 3, 5
    n_steps = gauss_run.samples.shape[1]
    expected = gauss_run.draws("a")[gauss_run.n_walkers + w, step]
    assert post["a"].values[1, w * n_steps + step] == np.float32(expected)
    summary = az.summary(idata, var_names=["a", "b"])
    assert np.all(summary["r_hat"] < 1.02)
    # ArviZ's ESS of the folded chains agrees with the sampler's (per-walker) ESS
    # within a factor of 2 (different estimators of the same quantity)
    assert np.all(summary["ess_bulk"] > 0.5 * gauss_run.diagnostics.ess_bulk_min)
    assert idata.sample_stats["acceptance_rate"].shape == post["a"].shape


def test_stuck_ensemble_shows_in_az_summary():
    """One ensemble started far away and kept there: az.summary's R-hat sees it."""
    az = arviz()
    starts = iter([6.0, -6.0, 6.0, 6.0])

    def init(gen, n):
        return next(starts) + 0.1 * gen.standard_normal((n, 1))

    cfg = SamplerConfig(
        n_walkers=8, n_ensembles=4, n_warmup=20, n_steps=60, max_steps=60, progress=False
    )
    res = sample(bimodal_lp, init, names=["x"], vectorize=True, config=cfg, rng=0, warn=False)
    assert az.summary(to_inference_data(res), var_names=["x"])["r_hat"].iloc[0] > 1.5


def test_compact_file_is_small_float32_and_thinned(gauss_run, tmp_path):
    ll = -0.5 * gauss_run.samples[..., :1] ** 2
    pp = gauss_run.samples[..., :1] + 1.0
    idata = to_inference_data(
        gauss_run,
        log_likelihood={"y": ll},
        posterior_predictive={"y": pp},
        observed_data={"y": [0.0]},
    )
    assert idata.posterior["a"].dtype == np.float32
    full = save_netcdf(idata, tmp_path / "full.nc", compact=False)
    small = save_netcdf(idata, tmp_path / "small.nc")
    back = load_netcdf(small)
    # what is stored is what was summarised: the sampler's draws, unthinned
    assert np.array_equal(back.posterior["a"].values, idata.posterior["a"].values)
    assert "posterior_predictive" not in back.groups()
    assert "posterior_predictive" in load_netcdf(full).groups()
    assert "posterior_predictive" in idata.groups()  # the caller's object is untouched
    kept = save_netcdf(idata, tmp_path / "pp.nc", predictive=True)
    assert "posterior_predictive" in load_netcdf(kept).groups()
    assert small.stat().st_size < full.stat().st_size
    # a result with more draws than STORED_MAX_DRAWS is thinned when stored
    many = to_inference_data(
        gauss_run._replace(
            samples=np.tile(gauss_run.samples, (1, 4, 1)),
            log_prob=np.tile(gauss_run.log_prob, (1, 4)),
        )
    )
    thinned = load_netcdf(save_netcdf(many, tmp_path / "many.nc")).posterior
    assert thinned.sizes["chain"] * thinned.sizes["draw"] <= STORED_MAX_DRAWS
    assert thinned.attrs["stored_thin"] > 1


def test_files_of_the_walker_layout_load_with_ensemble_chains(gauss_run, tmp_path):
    """Files written before ensembles were chains (one chain per walker) still load."""
    az = arviz()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # more chains than draws
        old = az.from_dict(
            posterior={"a": gauss_run.draws("a")},
            sample_stats={"lp": gauss_run.log_prob},
        )
    old.posterior.attrs.update(
        {
            "n_ensembles": FAST.n_ensembles,
            "n_walkers_per_ensemble": gauss_run.n_walkers,
            "diagnostics": json.dumps(gauss_run.diagnostics.to_dict()),
        }
    )
    old.to_netcdf(tmp_path / "old.nc")
    back = load_netcdf(tmp_path / "old.nc")
    assert back.posterior.sizes["chain"] == FAST.n_ensembles
    folded = fold_walkers(gauss_run.draws("a"), FAST.n_ensembles, gauss_run.n_walkers)
    assert np.array_equal(back.posterior["a"].values, folded)
    assert back.sample_stats["lp"].shape == folded.shape
    assert "draw_layout" in back.posterior.attrs


def test_units_in_variable_attributes():
    assert units_of("f_0") == "Hz"
    assert units_of("tau_F_s") == "s"
    assert units_of("log_f0_hz") == "log of Hz"
    assert units_of("Pi_T") == "1"
    assert units_of("acceleration_m_s2") == "m/s^2"
    assert units_of("something") is None
    assert units_of("something", {"something": "kg"}) == "kg"


def _garbage(tmp_path):
    p = tmp_path / "bad.nc"
    p.write_text("not netcdf")
    return p


def test_summarize_normal_hdi():
    x = np.random.default_rng(0).normal(3.0, 2.0, 200_000)
    s = summarize(x)
    assert s.mean == pytest.approx(3.0, abs=0.02)
    assert s.sd == pytest.approx(2.0, rel=0.01)
    assert s.hdi_low == pytest.approx(3.0 - 1.96 * 2.0, abs=0.05)
    assert s.hdi_high == pytest.approx(3.0 + 1.96 * 2.0, abs=0.05)
    assert s.to_dict()["hdi95"] == [s.hdi_low, s.hdi_high]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match="two finite"):
            summarize([np.nan])
