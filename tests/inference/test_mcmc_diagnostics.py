"""The vectorised convergence diagnostics against ArviZ and emcee themselves."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from bayesmuscle.inference import mcmc_diagnostics as md
from bayesmuscle.inference.sampling import arviz

#: Same formulas, different summation order: agreement to rounding.
RTOL = 1e-9


def _chains(shape, seed, rho=0.7):
    """AR(1) chains, with Metropolis-like repeats (ties) and rounded values."""
    gen = np.random.default_rng(seed)
    c, n, d = shape
    x = np.zeros(shape)
    for t in range(1, n):
        x[:, t] = rho * x[:, t - 1] + gen.normal(size=(c, d))
    # parameter 1 repeats its previous value half the time (rejected proposals)
    stay = gen.random((c, n - 1)) < 0.5
    for t in range(1, n):
        x[:, t, 1] = np.where(stay[:, t - 1], x[:, t - 1, 1], x[:, t, 1])
    x[..., 2] = np.round(x[..., 2], 1)  # many ties
    x[..., 3] += np.arange(c)[:, None] * 0.5  # chains that disagree (large R-hat)
    return x


@pytest.mark.parametrize("shape", [(16, 121, 4), (4, 800, 4), (1, 50, 4)])
def test_ess_and_rhat_equal_arviz(shape):
    az = arviz()
    x = _chains(shape, seed=shape[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref_bulk = [az.ess(x[..., j], method="bulk") for j in range(shape[2])]
        ref_tail = [az.ess(x[..., j], method="tail") for j in range(shape[2])]
        ref_rhat = [az.rhat(x[..., j]) for j in range(shape[2])]
    np.testing.assert_allclose(md.ess_bulk(x), ref_bulk, rtol=RTOL)
    np.testing.assert_allclose(md.ess_tail(x), ref_tail, rtol=RTOL)
    if shape[0] > 1:
        np.testing.assert_allclose(md.rhat_rank(x), ref_rhat, rtol=RTOL)
        assert md.rhat_rank(x)[3] > 1.05  # the disagreeing chains are seen
    else:
        assert np.all(np.isnan(md.rhat_rank(x)))


def test_constant_and_short_chains_follow_arviz():
    az = arviz()
    x = _chains((4, 60, 4), seed=2)
    x[..., 0] = 1.5
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert md.ess_bulk(x)[0] == az.ess(x[..., 0], method="bulk")
    assert np.all(np.isnan(md.ess_bulk(x[:, :3])))
    assert np.all(np.isnan(md.ess_tail(x[:, :3])))


@pytest.mark.parametrize("steps", [37, 256])
def test_integrated_time_equals_emcee(steps):
    import emcee

    x = np.transpose(_chains((12, steps, 4), seed=steps, rho=0.9), (1, 0, 2))
    ref = emcee.autocorr.integrated_time(x, tol=0, quiet=True)
    np.testing.assert_allclose(md.integrated_time(x), ref, rtol=RTOL)


def test_a_constant_walker_gives_nan_as_emcee():
    x = np.transpose(_chains((6, 64, 4), seed=5), (1, 0, 2))
    x[:, 0, 0] = 3.0
    tau = md.integrated_time(x)
    assert np.isnan(tau[0]) and np.isfinite(tau[1])
