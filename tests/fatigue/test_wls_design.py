"""The least-squares reference, the protocol family, the designer and the identifiability check."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from scipy.optimize import curve_fit

from bayesmuscle.fatigue.capacity import FatigueCurves, probe_pi_t
from bayesmuscle.fatigue.design import design_probes, expected_posterior
from bayesmuscle.fatigue.identify import (
    CORRELATION_WARN,
    IdentifiabilityWarning,
    identifiability,
)
from bayesmuscle.fatigue.prior import FatiguePrior
from bayesmuscle.fatigue.protocols import Protocol, schedule, simulate_family, simulate_series
from bayesmuscle.fatigue.series import ProbeSeries, simulate_endurance_trials
from bayesmuscle.fatigue.wls import fit_wls

TRUTH = FatigueCurves(c_inf=0.3, tau_F_s=80.0, tau_R_s=150.0, b0_s=25.0, b1=-1.9)
PI_MAX = 3.0
RTOL_EXACT_DATA = 1e-5  # WLS on noise-free data: optimiser tolerance only
RTOL_CURVE_FIT = 1e-4  # two least-squares solvers on the same closed form
RTOL_COV = 1e-3  # Gauss-Newton covariances: finite-difference Jacobians
RTOL_FISHER = 1e-4  # expected posterior sd vs an independent Fisher matrix
TOL_MONOTONE = 1e-12  # adding information never raises a variance (rounding only)


def _hold_rest(hold_s=120.0, spacing=10.0, rest_s=900.0):
    return Protocol(hold_s=hold_s, probe_interval_s=spacing, rest_s=rest_s)


def test_schedule_follows_the_protocol():
    t, u = schedule(_hold_rest())
    assert np.all(np.diff(t) > 0) and t[0] == 0.0 and t[-1] == 1020.0
    assert np.all(u[t < 120.0] == 1.0) and np.all(u[t >= 120.0] == 0.0)
    np.testing.assert_allclose(np.diff(t[t <= 120.0]), 10.0)
    t, u = schedule(Protocol(60.0, 10.0, 300.0, duty_on_s=10.0, duty_off_s=5.0))
    on = t[(u == 1.0)]
    np.testing.assert_allclose(on[:4], [0.0, 15.0, 30.0, 45.0])
    assert np.all(np.isin([10.0, 25.0, 40.0, 55.0], t[u == 0.0]))
    fam = simulate_family(6, rng=0)
    assert len({f.features["duty"] for f in fam}) > 1
    assert all(
        len(f.series) == f.features["n_fatigue_probes"] + f.features["n_recovery_probes"]
        for f in fam
    )


def test_wls_recovers_noise_free_curves_exactly():
    proto = _hold_rest(hold_s=180.0)
    t, u = schedule(proto)
    mu = probe_pi_t(t, u, TRUTH, PI_MAX)
    series = ProbeSeries(t, u, mu, 0.05 * mu)
    loads = np.array([0.3, 0.5, 0.7, 0.9])
    from bayesmuscle.fatigue.series import EnduranceTrials

    trials = EnduranceTrials(loads, TRUTH.b0_s * loads**TRUTH.b1)
    w = fit_wls(series, trials)
    truth = {
        "Pi_T_max": PI_MAX,
        **{k: getattr(TRUTH, k) for k in ("c_inf", "tau_F_s", "tau_R_s", "b0_s", "b1")},
    }
    for k, v in truth.items():
        assert w.estimate[k] == pytest.approx(v, rel=RTOL_EXACT_DATA), k
    assert w.chi2 < 1e-8


def test_wls_equals_curve_fit_of_the_closed_form_curves():
    # an independent implementation: the two closed-form curves of a hold then rest
    hold = 120.0
    proto = _hold_rest(hold_s=hold, spacing=10.0, rest_s=600.0)
    series = simulate_series(proto, TRUTH, PI_MAX, probe_rel_sd=0.03, rng=4)
    t, y, sd = series.time_s, series.Pi_T_mean, series.Pi_T_sd

    def model(t, ln_pi, logit_c, ln_tf, ln_tr):
        pi, c, tf, tr = (
            math.exp(ln_pi),
            1 / (1 + math.exp(-logit_c)),
            math.exp(ln_tf),
            math.exp(ln_tr),
        )
        c_h = c + (1 - c) * math.exp(-hold / tf)
        cap = np.where(
            t <= hold, c + (1 - c) * np.exp(-t / tf), 1 - (1 - c_h) * np.exp(-(t - hold) / tr)
        )
        return pi * cap

    w = fit_wls(series)
    p0 = w.phi[:4] + 0.05
    popt, pcov = curve_fit(model, t, y, p0=p0, sigma=sd, absolute_sigma=True)
    np.testing.assert_allclose(w.phi[:4], popt, rtol=RTOL_CURVE_FIT, atol=RTOL_CURVE_FIT)
    np.testing.assert_allclose(w.cov_phi[:4, :4], pcov, rtol=RTOL_COV, atol=1e-9)
    assert np.all(np.isnan(w.cov_phi[4:, 4:]))  # b0_s, b1 not estimated without trials


def test_expected_posterior_is_the_prior_plus_fisher_information():
    prior = FatiguePrior()
    proto = _hold_rest(hold_s=60.0, spacing=10.0, rest_s=300.0)
    t, u = schedule(proto)
    sd = expected_posterior(t, proto, probe_rel_sd=0.05, prior=prior, n_draws=0)
    # independent: forward differences of probe_pi_t in the natural parameters, chain rule
    loc = prior.location()
    pi, c = math.exp(loc[0]), 1 / (1 + math.exp(-loc[1]))
    nat = np.array([pi, c, math.exp(loc[2]), math.exp(loc[3])])

    def pred(v):
        cv = FatigueCurves(v[1], v[2], v[3], 21.92, -1.98)
        return probe_pi_t(t, u, cv, v[0])

    sig = 0.05 * pred(nat)
    J = np.zeros((t.size, 6))
    dnat_dphi = np.array([pi, c * (1 - c), nat[2], nat[3]])
    for k in range(4):
        h = 1e-6 * nat[k]
        up, dn = nat.copy(), nat.copy()
        up[k] += h
        dn[k] -= h
        J[:, k] = (pred(up) - pred(dn)) / (2 * h) * dnat_dphi[k] / sig
    cov = np.linalg.inv(np.diag(1 / prior.scale() ** 2) + J.T @ J)
    for k, name in enumerate(("Pi_T_max", "c_inf", "tau_F_s", "tau_R_s")):
        assert sd[name] == pytest.approx(math.sqrt(cov[k, k]), rel=RTOL_FISHER), name
    assert sd["b0_s"] == pytest.approx(prior.scale()[4])  # no trials: the prior


def test_more_probes_never_raise_the_expected_sd():
    proto = _hold_rest(hold_s=120.0, spacing=10.0, rest_s=780.0)
    rng = np.random.default_rng(1)
    grid = np.arange(0.0, 900.0 + 1e-9, 5.0)
    chosen = np.array([0.0, 120.0, 900.0])
    prev = expected_posterior(chosen, proto, n_draws=2)
    for _ in range(12):
        chosen = np.union1d(chosen, rng.choice(grid, 3, replace=False))
        cur = expected_posterior(chosen, proto, n_draws=2)
        for k in ("tau_F_s", "tau_R_s"):
            assert cur[k] <= prev[k] + TOL_MONOTONE
        prev = cur
    res = design_probes(proto, 20, n_draws=2)
    assert np.all(np.diff(res.path) <= TOL_MONOTONE)
    assert res.time_s.size == 20 and np.all(np.diff(res.time_s) >= 5.0 - 1e-9)
    assert {0.0, 120.0, 900.0} <= set(res.time_s.tolist())
    np.testing.assert_array_equal(res.activation, np.where(res.time_s < 120.0, 1.0, 0.0))
    crit = res.expected_sd["tau_F_s"] ** 2 + res.expected_sd["tau_R_s"] ** 2
    base = res.baseline_sd["tau_F_s"] ** 2 + res.baseline_sd["tau_R_s"] ** 2
    assert crit <= base
    bigger = design_probes(proto, 28, n_draws=2)
    assert bigger.path[-1] <= res.path[-1] + TOL_MONOTONE
    with pytest.raises(ValueError, match="at least"):
        design_probes(proto, 2)


def test_identifiability_flags_joint_constraints_and_weak_information():
    prior = FatiguePrior()
    rng = np.random.default_rng(0)
    loc, sc = prior.location(), prior.scale()

    def draws(cov_tf_tr, shrink):
        z = rng.standard_normal((4000, 6)) * sc * shrink + loc
        L = np.linalg.cholesky(np.array([[1.0, cov_tf_tr], [cov_tf_tr, 1.0]]))
        z[:, 2:4] = loc[2:4] + (rng.standard_normal((4000, 2)) @ L.T) * sc[2:4] * shrink
        return {
            "Pi_T_max": np.exp(z[:, 0]),
            "c_inf": 1 / (1 + np.exp(-z[:, 1])),
            "tau_F_s": np.exp(z[:, 2]),
            "tau_R_s": np.exp(z[:, 3]),
            "b0_s": np.exp(z[:, 4]),
            "b1": -np.exp(z[:, 5]),
        }

    good = identifiability(draws(0.1, 0.1), prior, warn=False)
    assert good.separable and good.contraction["tau_F_s"] == pytest.approx(0.1, rel=0.1)
    joint = identifiability(draws(0.95, 0.1), prior, warn=False)
    assert not joint.separable and abs(joint.correlation_tau_F_tau_R) >= CORRELATION_WARN
    assert "only jointly" in joint.messages[0]
    with pytest.warns(IdentifiabilityWarning, match="weakly informed"):
        weak = identifiability(draws(0.0, 0.9), prior)
    assert len(weak.messages) == 2
    quiet = identifiability(draws(0.0, 0.9), prior, prior_only=("tau_F_s", "tau_R_s"), warn=False)
    assert quiet.separable


def test_fit_warns_when_the_rest_is_probed_only_after_recovery():
    from bayesmuscle.fatigue.posterior import fit_fatigue
    from tests.fatigue.helpers import QUICK

    # a 60-s hold, then one probe 20 min into the rest: recovery is complete by then
    t = np.concatenate([np.arange(0.0, 61.0, 10.0), [1260.0]])
    u = np.where(t < 60.0, 1.0, 0.0)
    mu = probe_pi_t(t, u, TRUTH, PI_MAX)
    series = ProbeSeries(
        t, u, mu * (1 + 0.03 * np.random.default_rng(2).standard_normal(t.size)), 0.03 * mu
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", category=Warning)
        res = fit_fatigue(series, config=QUICK, rng=2, warn_identifiability=False)
    assert res.identifiability is not None
    assert any("tau_R_s is weakly informed" in m for m in res.identifiability.messages)
    assert "tau_R_s is weakly informed" in (res.note or "")
    assert res.to_dict()["identifiability"]["separable"] is False


#: where the data dominate, the posterior median lies within this many posterior sds
#: of the WLS optimum (the weakly informative prior shifts it by ~(sd/prior sd)^2 sd)
N_SD_POSTERIOR_VS_WLS = 0.35


def test_posterior_median_agrees_with_wls_where_the_data_dominate():
    from bayesmuscle.fatigue.posterior import fit_fatigue
    from tests.fatigue.helpers import QUICK

    # truth far from the prior medians (c_inf 0.45, tau_R_s 400 s): the old prior's case
    truth = FatigueCurves(c_inf=0.45, tau_F_s=70.0, tau_R_s=400.0, b0_s=30.0, b1=-1.7)
    proto = Protocol(hold_s=300.0, probe_interval_s=10.0, rest_s=1200.0)
    series = simulate_series(proto, truth, 4.0, probe_rel_sd=0.02, rng=9)
    trials = simulate_endurance_trials(truth, rng=10)
    w = fit_wls(series, trials)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = fit_fatigue(series, trials, config=QUICK, rng=3)
    for name in ("c_inf", "tau_F_s", "tau_R_s", "b0_s", "b1"):
        med = float(np.median(res.draws(name)))
        sd = res.summaries[name].sd
        assert abs(med - w.estimate[name]) < N_SD_POSTERIOR_VS_WLS * sd, (name, med, w.estimate)
    assert res.identifiability.separable
