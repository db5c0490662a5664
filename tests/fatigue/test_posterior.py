"""The fatigue posterior: likelihood pieces, recovery of known parameters, the result."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from matplotlib.figure import Figure

from bayesmuscle.errors import ConvergenceWarning
from bayesmuscle.fatigue import posterior as P
from bayesmuscle.fatigue.capacity import FatigueCurves, simulate_capacity
from bayesmuscle.fatigue.posterior import (
    FATIGUE_PARAMETERS,
    FatiguePrior,
    ProbePosteriors,
    fit_fatigue,
    plot_fatigue_fit,
)
from bayesmuscle.fatigue.series import (
    ProbeSeries,
    benchmark_protocol,
    simulate_endurance_trials,
    simulate_protocol,
)
from bayesmuscle.inference.sampling import diagnostics_of, laplace
from tests.fatigue.helpers import PI_T_MAX, QUICK, RTOL_CLOSED, TRUTH, _quiet

RTOL_PRIOR_MOMENT = 0.06  # prior-only posterior mean vs prior mean: MC error ~1.5 %, 4 sd


RTOL_PRIOR_SD = 0.12  # and its sd (heavier-tailed log-normal: MC error ~3 %)


RTOL_LAPLACE = 1e-5  # mode and covariance of a Gaussian: optimiser and FD tolerance


# a calibrated posterior has the truth within 3 sd of its mean in ~99.7 % of data sets
# (Gaussian), so 12 checks (6 parameters, 2 seeds) fail by chance ~3 % of the time; the
# 95 % HDI would fail ~46 % (c_inf, prior-limited, is 2.1 sd off for seed 0)
N_SD_RECOVERY = 3.0


@pytest.fixture(scope="module", params=[0, 1])
def full_fit(request):
    """The benchmark protocol and four endurance trials, fitted with the defaults."""
    seed = request.param
    series = simulate_protocol(TRUTH, PI_T_MAX, rng=seed)
    trials = simulate_endurance_trials(TRUTH, rng=seed + 100)
    return fit_fatigue(series, trials, rng=seed)


@pytest.fixture(scope="module")
def series_only_fit():
    series = simulate_protocol(TRUTH, PI_T_MAX, rng=3)
    return fit_fatigue(series, rng=3)


def test_vectorised_capacity_equals_simulate_capacity():
    t, u = benchmark_protocol()
    rng = np.random.default_rng(4)
    draws = FatiguePrior().sample(20, rng=rng)
    mixed = np.where(rng.uniform(size=t.size) < 0.5, rng.uniform(size=t.size), 0.0)
    for uu in (u, rng.integers(0, 2, t.size).astype(float), np.ones_like(u), mixed):
        fast = P._capacities(draws, t, uu)
        for k in range(20):
            cv = FatigueCurves(
                *(draws[n][k] for n in ("c_inf", "tau_F_s", "tau_R_s", "b0_s", "b1"))
            )
            np.testing.assert_allclose(fast[k], simulate_capacity(t, uu, cv), rtol=RTOL_CLOSED)


def test_laplace_is_exact_for_a_gaussian():
    mean = np.array([1.0, -2.0, 0.5])
    A = np.array([[2.0, 0.3, 0.0], [0.3, 1.0, -0.2], [0.0, -0.2, 0.5]])
    prec = np.linalg.inv(A)

    def log_prob(x):
        d = np.atleast_2d(x) - mean
        return -0.5 * np.einsum("ki,ij,kj->k", d, prec, d)

    approx = laplace(log_prob, np.zeros(3))
    np.testing.assert_allclose(approx.mode, mean, atol=RTOL_LAPLACE * 10)
    np.testing.assert_allclose(approx.cov, A, rtol=RTOL_LAPLACE * 100, atol=RTOL_LAPLACE)
    assert approx.log_prob == pytest.approx(0.0, abs=1e-9)


def test_prior_only_logic():
    prior = FatiguePrior()
    t = np.array([0.0, 60.0, 120.0, 300.0])

    def flags(u, endurance=None):
        s = ProbeSeries(t, u, np.full(4, 2.0), np.full(4, 0.1))
        return P._prior_only(P._data(s, endurance, prior))

    assert flags([1.0, 1.0, 0.0, 0.0]) == ("b0_s", "b1")
    trials = simulate_endurance_trials(TRUTH, rng=0)
    assert flags([1.0, 1.0, 0.0, 0.0], trials) == ()
    assert flags([0.0, 0.0, 0.0, 1.0]) == ("c_inf", "tau_F_s", "tau_R_s", "b0_s", "b1")
    assert flags([1.0, 1.0, 1.0, 0.0]) == ("tau_R_s", "b0_s", "b1")
    # a submaximal effort uses ET(u) and c_inf, but tau_F_s only acts above u = 0.95
    assert flags([0.5, 0.0, 0.0, 0.0]) == ("tau_F_s",)
    assert flags([0.97, 0.0, 0.0, 0.0]) == ()


def test_fit_recovers_known_parameters(full_fit):
    res = full_fit
    assert res.converged and res.prior_only == () and res.note is None
    truth = {"Pi_T_max": PI_T_MAX, **{n: getattr(TRUTH, n) for n in FATIGUE_PARAMETERS[1:]}}
    for name in FATIGUE_PARAMETERS:
        s = res.summaries[name]
        assert abs(s.mean - truth[name]) < N_SD_RECOVERY * s.sd, (name, s, truth[name])
    # and the intervals are informative: the probes pin the fresh level to ~1.5 % and
    # the recovery to ~8 %, the hold the fatigue time constant to ~10-15 % (posterior sd)
    assert res.summaries["Pi_T_max"].sd < 0.03 * PI_T_MAX
    assert res.summaries["tau_R_s"].sd < 0.15 * TRUTH.tau_R_s
    assert res.summaries["tau_F_s"].sd < 0.25 * TRUTH.tau_F_s


#: float32 draws: a few units of 2^-24 relative.
RTOL_FLOAT32 = 1e-6


def test_result_contract_and_inference_data(full_fit):
    d = full_fit.to_dict()
    assert list(d) == [*FATIGUE_PARAMETERS, "diagnostics", "prior_only", "note", "identifiability"]
    for name in FATIGUE_PARAMETERS:
        assert set(d[name]) == {"mean", "sd", "hdi95", "median"} and len(d[name]["hdi95"]) == 2
    assert {"converged", "rhat_max", "ess_bulk_min"} <= set(d["diagnostics"])
    idata = full_fit.idata
    for group in (
        "posterior",
        "log_likelihood",
        "posterior_predictive",
        "observed_data",
        "constant_data",
        "sample_stats",
    ):
        assert group in idata.groups(), group
    post = idata.posterior
    assert set(FATIGUE_PARAMETERS) | {"c", "Pi_T_probe"} <= set(post.data_vars)
    assert post["c"].dims[-1] == "time_grid_s"
    assert idata.log_likelihood["probes"].shape[-1] == 28
    assert idata.log_likelihood["endurance"].shape[-1] == 4
    assert idata.posterior_predictive["probe_Pi_T"].shape[-1] == 28
    # observed and replicated data share names, so ArviZ's predictive check pairs them
    assert set(idata.observed_data.data_vars) == set(idata.posterior_predictive.data_vars)
    assert diagnostics_of(idata) == full_fit.diagnostics
    # the derived capacity is the closed form of each draw's parameters
    k = (0, 5)
    cv = FatigueCurves(*(float(post[n][k]) for n in ("c_inf", "tau_F_s", "tau_R_s", "b0_s", "b1")))
    t = idata.constant_data["time_s"].values
    u = idata.constant_data["activation"].values
    grid = post["time_grid_s"].values
    # draws are stored as float32: the closed form of the rounded parameters agrees to
    # a few float32 ulps
    np.testing.assert_allclose(
        post["c"][k].values, simulate_capacity(t, u, cv, at_s=grid), rtol=RTOL_FLOAT32
    )


def test_without_endurance_b0_b1_are_their_priors(series_only_fit):
    res = series_only_fit
    assert res.prior_only == ("b0_s", "b1")
    assert "b0_s and b1 are their priors" in res.note and "ENDURANCE" in res.note
    prior = res.prior
    for name in ("b0_s", "b1"):
        median, sd = getattr(prior, name)
        mean = median * math.exp(sd**2 / 2)
        sdev = abs(mean) * math.sqrt(math.expm1(sd**2))
        assert res.summaries[name].mean == pytest.approx(mean, rel=RTOL_PRIOR_MOMENT)
        assert res.summaries[name].sd == pytest.approx(sdev, rel=RTOL_PRIOR_SD)
    assert res.to_dict()["prior_only"] == ["b0_s", "b1"]
    assert "endurance" not in res.idata.log_likelihood


def test_same_seed_same_numbers_and_convergence_warning():
    series = simulate_protocol(TRUTH, PI_T_MAX, rng=9)
    a = _quiet(fit_fatigue, series, config=QUICK, rng=5).to_dict()
    b = _quiet(fit_fatigue, series, config=QUICK, rng=5).to_dict()
    assert a == b
    c = _quiet(fit_fatigue, series, config=QUICK, rng=6).to_dict()
    assert c["tau_F_s"] != a["tau_F_s"]
    strict = dataclasses.replace(QUICK, min_ess=1e6)
    with pytest.warns(ConvergenceWarning, match="fatigue"):
        res = fit_fatigue(series, config=strict, rng=5)
    assert not res.converged and res.to_dict()["diagnostics"]["converged"] is False


def test_arviz_plot_ppc_draws_the_probes_and_trials(full_fit):
    import arviz as az
    import matplotlib.pyplot as plt

    axes = az.plot_ppc(full_fit.idata, num_pp_samples=20, random_seed=0)
    assert np.size(axes) == 2  # probe_Pi_T and endurance_s
    plt.close("all")


def test_plot_returns_a_figure(full_fit, series_only_fit):
    fig = plot_fatigue_fit(full_fit)
    assert isinstance(fig, Figure) and len(fig.axes) == 3
    assert len(plot_fatigue_fit(series_only_fit, level=0.5).axes) == 2
    with pytest.raises(ValueError):
        plot_fatigue_fit(full_fit, level=1.5)


def test_fit_rejects_wrong_types():
    series = simulate_protocol(TRUTH, PI_T_MAX, rng=0)
    with pytest.raises(TypeError):
        fit_fatigue({"time_s": [0, 1]})
    with pytest.raises(TypeError):
        fit_fatigue(series, endurance=[(0.5, 60.0)])
    with pytest.raises(ValueError, match="positive definite"):
        ProbePosteriors(series, np.zeros(28), -np.eye(28))
