"""Stored analyses: small files, and the same summaries, LOO and comparisons as in memory."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest

from bayesmuscle.inference.compare import change_probability
from bayesmuscle.inference.sampling import STORED_MAX_DRAWS, arviz, load_netcdf
from bayesmuscle.inference.state import (
    STATE_SAMPLER_CONFIG,
    analyze_state,
    estimate_tap,
    load_state_result,
    save_state_result,
)
from bayesmuscle.model import MuscleState
from bayesmuscle.simulate import simulate_muscle

#: A stored state or pair analysis (summaries, LOO, draws) is at most this size.
MAX_STORED_BYTES = 300_000
#: A change probability from the stored draws agrees with one from four times as many
#: draws (four seeds pooled) within this many combined Monte Carlo standard errors.
COMPARE_MCSE_FACTOR = 4.0
QUIET = dataclasses.replace(STATE_SAMPLER_CONFIG, progress=False)


def _estimates(pi_t: float, seed: int):
    scan = simulate_muscle(
        MuscleState(0.16, pi_t, 15.0), k_relaxed=8, k_tensed=8, snr_db=30, rng=seed
    )
    return [estimate_tap(r) for r in scan.relaxed], [estimate_tap(r) for r in scan.tensed]


@pytest.fixture(scope="module")
def sessions():
    """Two sessions of one muscle (Pi_T 2.5 then 2.8), 8 + 8 taps each."""
    return _estimates(2.5, 1), _estimates(2.8, 2)


@pytest.fixture(scope="module")
def stored(sessions, tmp_path_factory):
    folder = tmp_path_factory.mktemp("stored")
    (r0, t0), (r1, t1) = sessions
    results = [
        analyze_state(r0, t0, compare=True, config=QUIET, rng=0),
        analyze_state(r1, t1, config=QUIET, rng=1),
    ]
    paths = [save_state_result(r, folder / f"s{i}.nc") for i, r in enumerate(results)]
    return results, paths


def test_a_stored_state_analysis_is_small(stored):
    results, paths = stored
    for res, path in zip(results, paths, strict=True):
        assert path.stat().st_size <= MAX_STORED_BYTES
        idata = load_netcdf(path)
        post = idata.posterior
        assert post.sizes["chain"] == QUIET.n_ensembles  # no per-walker chains
        assert post.sizes["chain"] * post.sizes["draw"] <= STORED_MAX_DRAWS
        assert post["Pi_T"].dtype == np.float32
        assert "posterior_predictive" not in idata.groups()
        assert "posterior_predictive" in res.idata.groups()  # in memory, for plot_ppc
        assert "acceptance_rate" not in idata.sample_stats
        assert post["f0_hz"].attrs["units"] == "Hz"


def test_summaries_and_loo_survive_storage(stored):
    az = arviz()
    results, paths = stored
    res, back = results[0], load_state_result(paths[0])
    assert back.summaries == res.summaries
    assert back.loo == res.loo
    assert back.diagnostics == res.diagnostics
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        elpd_memory = az.loo(res.idata, var_name="taps").elpd_loo
        elpd_stored = az.loo(back.idata, var_name="taps").elpd_loo
    assert elpd_stored == pytest.approx(elpd_memory, rel=1e-6)  # float32 pointwise terms


def test_az_summary_has_one_chain_per_ensemble(stored):
    az = arviz()
    res = stored[0][0]
    summary = az.summary(res.idata, var_names=["Pi_d", "Pi_T"])
    assert np.all(summary["r_hat"] < 1.02)
    assert np.all(summary["ess_bulk"] > 400)


def test_comparison_from_stored_draws_matches_more_draws(sessions, stored):
    """db compare's change probability: stored draws against four pooled runs."""
    _, paths = stored
    a, b = (load_netcdf(p).posterior["Pi_T"].values for p in paths)
    got = change_probability(a, b, 0.05, rng=0)
    (r0, t0), (r1, t1) = sessions
    pooled = []
    for est_r, est_t, base in ((r0, t0, 10), (r1, t1, 20)):
        runs = [analyze_state(est_r, est_t, config=QUIET, rng=base + k) for k in range(4)]
        pooled.append(np.concatenate([r.idata.posterior["Pi_T"].values.ravel() for r in runs]))
    ref = change_probability(pooled[0], pooled[1], 0.05, rng=0)
    tol = COMPARE_MCSE_FACTOR * math.hypot(got.mcse_change, ref.mcse_change)
    assert abs(got.p_change - ref.p_change) <= tol
