"""A posterior piled up on its prior box's bound is not converged, in every boxed model."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from bayesmuscle.errors import ConvergenceWarning
from bayesmuscle.inference.sampling import (
    PILEUP_FRACTION,
    SamplerConfig,
    boundary_pileup,
    compute_diagnostics,
    sample,
)
from bayesmuscle.inference.state import STATE_SAMPLER_CONFIG, analyze_condition
from bayesmuscle.inference.tap import analyze_tap
from bayesmuscle.inference.tap_estimate import estimates_from_device
from bayesmuscle.model import ModeParameters
from bayesmuscle.simulate import simulate_tap

N_DRAWS = 40_000
#: Short runs: the pile-up check needs draws, not a converged chain.
QUICK = SamplerConfig(
    n_walkers=8, n_ensembles=2, n_warmup=100, n_steps=300, max_steps=300, progress=False
)


def _draws(kind: str) -> np.ndarray:
    g = np.random.default_rng(11)
    if kind == "inside":  # a Gaussian 3 sd from the bound at 0
        x = g.normal(3.0, 1.0, N_DRAWS)
    elif kind == "half-normal":  # the mode on the bound
        x = np.abs(g.normal(0.0, 1.0, N_DRAWS))
    else:  # squeezed onto the bound
        x = np.abs(g.normal(0.0, 1e-3, N_DRAWS)) + g.normal(0.0, 1e-6, N_DRAWS).clip(0)
    return x[:, None]


def test_pileup_oracle_on_known_distributions():
    assert boundary_pileup(_draws("inside"), ([0.0], [np.inf]), ["x"]) == []
    (reason,) = boundary_pileup(_draws("half-normal"), ([0.0], [np.inf]), ["x"])
    assert "x piles up on its prior's lower bound 0" in reason
    assert boundary_pileup(-_draws("squeezed"), ([-np.inf], [0.0]))[0].startswith(
        "the posterior of parameter 0 piles up on its prior's upper bound"
    )
    # the half-normal's share in the band is 2 phi(0) 0.1 sd = 0.048, well above the limit
    assert PILEUP_FRACTION < 0.048 * 0.6
    assert boundary_pileup(_draws("half-normal"), ([-np.inf], [np.inf])) == []


def test_compute_diagnostics_takes_the_bounds():
    chains = _draws("half-normal")[:4000].reshape(2, -1, 4, 1)
    diag, _ = compute_diagnostics(chains, QUICK, bounds=([0.0], [np.inf]), names=["x"])
    assert not diag.converged and any("piles up" in r for r in diag.reasons)


def test_sample_flags_a_truncated_posterior_and_not_an_interior_one():
    def log_prob(mean):
        return lambda th: np.where(th[:, 0] >= 0, -0.5 * ((th[:, 0] - mean) / 0.5) ** 2, -np.inf)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        piled = sample(
            log_prob(-1.0),
            [0.1],
            init_scale=[0.05],
            names=["x"],
            config=QUICK,
            vectorize=True,
            rng=1,
            bounds=([0.0], [np.inf]),
        )
        inside = sample(
            log_prob(3.0),
            [3.0],
            init_scale=[0.1],
            names=["x"],
            config=QUICK,
            vectorize=True,
            rng=1,
            bounds=([0.0], [np.inf]),
        )
    assert any("piles up" in r for r in piled.diagnostics.reasons)
    assert not piled.diagnostics.converged
    assert not any("piles up" in r for r in inside.diagnostics.reasons)


@pytest.mark.slow
def test_tap_model_flags_a_decrement_below_its_box():
    rec = simulate_tap(ModeParameters.from_decrement(0.05, 15.0), snr_db=30, rng=1)
    with pytest.warns(ConvergenceWarning):
        res = analyze_tap(rec, config=QUICK, rng=0)
    assert not res.diagnostics.converged
    assert any("ln_beta piles up on its prior's lower bound" in r for r in res.diagnostics.reasons)


@pytest.mark.slow
@pytest.mark.parametrize("f_hz", [1.257, 5000.0])
def test_state_models_flag_device_values_outside_the_box(f_hz):
    cfg = dataclasses.replace(STATE_SAMPLER_CONFIG, n_warmup=100, n_steps=200, max_steps=200)
    est = estimates_from_device([1.0, 1.1, 0.95, 1.05, 1.0], [f_hz] * 5)
    with pytest.warns(ConvergenceWarning):
        res = analyze_condition(est, config=cfg, rng=0)
    assert not res.diagnostics.converged
    assert any("log_f0_hz piles up" in r for r in res.diagnostics.reasons)
