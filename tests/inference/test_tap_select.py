"""Fit and model choice of the tap model family (bayesmuscle.inference.tap_select)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bayesmuscle.inference.tap_data import TapData
from bayesmuscle.inference.tap_family import FamilyPrior, TapModel
from bayesmuscle.inference.tap_linear import family_log_marginal
from bayesmuscle.inference.tap_select import fit_model, log_posterior_function, select_model
from bayesmuscle.model import ModeParameters
from bayesmuscle.simulate import simulate_tap

#: Laplace evidence against brute-force quadrature over the nonlinear parameters: the
#: posterior is nearly Gaussian, so the Laplace error is a few hundredths of a nat.
ATOL_EVIDENCE = 0.05
#: The fitted mode within this many sd of the brute-force posterior mean (mode and
#: mean differ by the posterior's slight skewness in rho).
MEAN_TOL_SD = 0.2
#: Laplace sd within this fraction of the brute-force posterior sd.
SD_RTOL = 0.05
#: Posterior mode within this many posterior sd of the simulated truth.
Z_MAX = 3.5


def _tap(seed=1, beta=0.8, f_hz=20.0, snr_db=30.0, **kw):
    mode = ModeParameters.from_decrement(beta, f_hz)
    return simulate_tap(mode, snr_db=snr_db, rng=seed, **kw)


def _grid_evidence(model, data, fit, half_width=7.0, n=41):
    prior = FamilyPrior()
    log_prob = log_posterior_function(model, data, prior)
    sd = fit.sd
    axes = [fit.phi[i] + np.linspace(-half_width, half_width, n) * sd[i] for i in range(model.dim)]
    mesh = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, model.dim)
    lp = log_prob(mesh)
    mx = lp.max()
    w = np.exp(lp - mx)
    vol = float(np.prod([a[1] - a[0] for a in axes]))
    mean = w @ mesh / w.sum()
    var = w @ (mesh - mean) ** 2 / w.sum()
    return mx + math.log(w.sum() * vol), mean, np.sqrt(var)


@pytest.mark.parametrize(
    ("model", "kw"),
    [(TapModel(), {}), (TapModel(noise="ar1"), {"noise_ar1_rho": 0.6})],
    ids=["white", "ar1"],
)
def test_laplace_evidence_matches_brute_force(model, kw):
    rec = _tap(seed=3, **kw)
    data = TapData.from_recording(rec)
    start = np.array([math.log(rec.truth.beta), math.log(rec.truth.f_hz), 0.5][: model.dim])
    fit = fit_model(model, data, FamilyPrior(), start)
    assert fit.converged
    log_z, mean, sd = _grid_evidence(model, data, fit, n=41 if model.dim == 2 else 25)
    assert fit.log_evidence == pytest.approx(log_z, abs=ATOL_EVIDENCE)
    assert np.all(np.abs(fit.phi - mean) < MEAN_TOL_SD * sd)
    np.testing.assert_allclose(fit.sd, sd, rtol=SD_RTOL)


def test_fit_recovers_truth_and_mode_is_a_maximum():
    rec = _tap(seed=7, beta=0.5, f_hz=33.0, snr_db=25.0)
    data = TapData.from_recording(rec)
    sel = select_model(data, family=False)
    fit = sel.fit
    truth = np.array([math.log(rec.truth.beta), math.log(rec.truth.f_hz)])
    assert np.all(np.abs(fit.phi - truth) < Z_MAX * fit.sd)
    around = fit.phi + 0.3 * fit.sd * np.array([[1, 0], [-1, 0], [0, 1], [0, -1]])
    vals = family_log_marginal(TapModel(), around, data)
    assert np.all(vals < family_log_marginal(TapModel(), fit.phi, data)[0])


def _mode3(mode: ModeParameters, pi_t: float = 3.0) -> ModeParameters:
    ratio = math.sqrt((1 + 9 * pi_t) / (1 + pi_t))
    w3 = mode.omega_n_rad_s * ratio
    return ModeParameters(w3, mode.alpha_per_s / w3)


@pytest.mark.parametrize(
    ("kw", "check"),
    [
        ({}, lambda m: m == TapModel()),
        ({"noise_ar1_rho": 0.7}, lambda m: m.noise == "ar1"),
        ({"creep_fraction": 0.04, "creep_time_constant_s": 0.12}, lambda m: m.creep),
        ({"mode3": 0.12}, lambda m: m.mode3 != "no"),
        ({"layer": 0.3, "snr_db": 40.0}, lambda m: m.relaxation),
    ],
    ids=["clean", "ar1", "creep", "mode3", "layer"],
)
def test_selection_finds_the_deviation(kw, check):
    kw = dict(kw)
    mode = ModeParameters.from_decrement(0.8, 20.0)
    if "mode3" in kw:
        kw["extra_modes"] = (_mode3(mode),)
        kw["extra_mode_amplitudes"] = (kw.pop("mode3"),)
    if "layer" in kw:
        kw["layer_time_constant_s"] = kw.pop("layer") / mode.omega_n_rad_s
    snr = kw.pop("snr_db", 30.0)
    rec = simulate_tap(mode, snr_db=snr, rng=11, **kw)
    sel = select_model(TapData.from_recording(rec))
    assert check(sel.model), sel.model.descriptor
    fit = sel.fit
    truth = np.array([math.log(rec.truth.beta), math.log(rec.truth.f_hz)])
    assert np.all(np.abs(fit.phi[:2] - truth) < Z_MAX * fit.sd[:2])
    assert sel.tried[0][0] == TapModel().descriptor


def test_dominant_third_mode_is_not_taken_for_mode_1():
    """Mode 3 with twice mode 1's acceleration: the lower frequency is still mode 1."""
    mode = ModeParameters.from_decrement(0.9, 14.0)
    rec = simulate_tap(
        mode, extra_modes=(_mode3(mode, 4.0),), extra_mode_amplitudes=(2.0,), snr_db=30.0, rng=2
    )
    sel = select_model(TapData.from_recording(rec))
    assert sel.model.mode3 != "no"
    assert math.exp(sel.fit.phi[1]) == pytest.approx(rec.truth.f_hz, rel=0.01)


def test_clean_taps_rarely_get_extra_terms():
    extras = 0
    for seed in range(8):
        sel = select_model(TapData.from_recording(_tap(seed=100 + seed)))
        extras += sel.model != TapModel()
    assert extras <= 2


def _reference_line_search(objective, x, f0, delta, box, offsets, expect_full):
    """The straightforward line search: every step with its whole stencil, in turn."""
    offs = np.zeros((1, x.size)) if offsets is None else offsets
    used = 0
    for shrink in (1.0, 0.3, 0.1, 0.0):
        x_new = np.clip(x + shrink * delta, box[0], box[1])
        fv = objective(x_new + offs)
        used += fv.size
        if fv[0] >= f0 - 1e-9 or shrink == 0.0:
            break
    return x_new, fv, used


def test_fast_line_search_gives_the_same_selection(monkeypatch):
    """Same model, mode and covariance as the straightforward search, fewer evaluations.

    Taps of the muscle simulation's defaults (mode 3, the exact layer's relaxation, AR(1)
    noise), where the fits take the most Newton steps; a clean tap for contrast. The
    fast search only reorders and spares evaluations, so the results agree to rounding.
    """
    from bayesmuscle.inference import tap_select
    from bayesmuscle.model import MuscleState
    from bayesmuscle.simulate import simulate_muscle

    scan = simulate_muscle(MuscleState(0.16, 2.5, 15.0), k_relaxed=1, k_tensed=1, rng=7)
    taps = [scan.tensed[0], _tap(seed=5)]
    fast = [select_model(TapData.from_recording(r)) for r in taps]
    monkeypatch.setattr(tap_select, "_line_search", _reference_line_search)
    slow = [select_model(TapData.from_recording(r)) for r in taps]
    for a, b in zip(fast, slow, strict=True):
        assert a.model == b.model
        assert [t[0] for t in a.tried] == [t[0] for t in b.tried]
        np.testing.assert_allclose(a.fit.phi, b.fit.phi, rtol=0, atol=1e-9 * a.fit.sd.min())
        np.testing.assert_allclose(a.fit.cov, b.fit.cov, rtol=1e-9, atol=0)
    # the slow tap's many failed Newton steps no longer cost a stencil each
    assert fast[0].n_evals < 0.7 * slow[0].n_evals


def test_g_integrand_of_all_terms_equals_term_by_term():
    """The one-pass hyper-g integrands are those of each term alone, to the last bit."""
    from bayesmuscle.inference.tap_linear import _g_integrand

    gen = np.random.default_rng(2)
    r = gen.exponential(50.0, size=(6, 3))
    rss = gen.uniform(0.5, 2.0, size=6)
    sizes = np.array([2.0, 1.0, 2.0])
    val, g = _g_integrand(r, rss, sizes, 5, 400)
    for j in range(sizes.size):
        vj, gj = _g_integrand(r[:, j : j + 1], rss, sizes[j : j + 1], 5, 400)
        np.testing.assert_array_equal(val[:, j], vj[:, 0])
        np.testing.assert_array_equal(g[:, j], gj[:, 0])
    assert _g_integrand(r, rss, sizes, 5, 400, nodes=False)[1] is None
