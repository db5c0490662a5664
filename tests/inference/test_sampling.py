"""The emcee/ArviZ wrapper against closed-form posteriors."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from bayesmuscle.errors import ConvergenceWarning, InputError
from bayesmuscle.inference.sampling import (
    SamplerConfig,
    diagnostics_of,
    load_netcdf,
    sample,
    save_netcdf,
    summarize,
    to_inference_data,
)

COV = np.array([[1.0, 0.6], [0.6, 2.0]])
PREC = np.linalg.inv(COV)
MEAN = np.array([1.0, -2.0])
FAST = SamplerConfig(n_walkers=16, n_ensembles=4, n_warmup=200, n_steps=600, progress=False)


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
    assert gauss_run.samples.shape[1] >= 100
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
    path = save_netcdf(idata, tmp_path / "r.nc")
    back = load_netcdf(path)
    assert diagnostics_of(back) == gauss_run.diagnostics
    assert np.array_equal(back.posterior["a"].values, gauss_run.draws("a"))
    with pytest.raises(InputError, match="not a readable netCDF"):
        load_netcdf(_garbage(tmp_path))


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
