"""Muscle-state posteriors: truth recovery, the two-stage approximation, robustness."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from bayesmuscle.errors import InputError
from bayesmuscle.inference.state import (
    STATE_SAMPLER_CONFIG,
    TapEstimate,
    analyze_condition,
    analyze_state,
    estimate_tap,
    estimates_from_device,
    load_state_result,
    plot_state,
    save_state_result,
)
from bayesmuscle.inference.tap import TapData, tap_log_marginal
from bayesmuscle.model import MuscleState
from bayesmuscle.simulate import simulate_muscle, simulate_tap

TWO_PI = 2 * math.pi


@pytest.fixture(scope="module")
def paper_muscle():
    state = MuscleState(0.16, 2.5, 15.0)
    scan = simulate_muscle(state, k_relaxed=6, k_tensed=6, snr_db=30, rng=21)
    est_r = [estimate_tap(r) for r in scan.relaxed]
    est_t = [estimate_tap(r) for r in scan.tensed]
    return state, scan, est_r, est_t


@pytest.fixture(scope="module")
def joint_result(paper_muscle):
    _, _, est_r, est_t = paper_muscle
    return analyze_state(est_r, est_t, rng=3, compare=True)


# ------------------------------------------------------------------ stage 1
MEAN_TOL_SD = 0.15  # Laplace mean within 0.15 posterior sd of the exact mean
SD_RTOL = 0.05  # Laplace sd within 5 % of the exact sd


@pytest.mark.parametrize(("beta", "f_hz", "snr"), [(1.0, 15.0, 20.0), (0.4, 30.0, 30.0)])
def test_stage1_laplace_matches_exact_marginal_by_quadrature(beta, f_hz, snr):
    """The tap's exact marginal likelihood integrated on a grid in (ln n, ln omega_n)."""
    from bayesmuscle.model import ModeParameters

    rec = simulate_tap(ModeParameters.from_decrement(beta, f_hz), snr_db=snr, rng=5)
    est = estimate_tap(rec)
    data = TapData.from_recording(rec)
    sd = np.sqrt(np.diag(est.cov))
    g = np.linspace(-6, 6, 121)
    ln_n = est.mean[0] + g[:, None] * sd[0]
    ln_w = est.mean[1] + g[None, :] * sd[1]
    n, w = np.exp(ln_n), np.exp(ln_w)
    alpha, omega_d = n * w, w * np.sqrt(1 - n * n)
    # density in (ln beta, ln f) is flat-prior likelihood; change variables to y
    lp = tap_log_marginal(alpha, omega_d, data)
    beta_g = TWO_PI * n / np.sqrt(1 - n * n)
    jac = np.log((TWO_PI**2 + beta_g**2) / TWO_PI**2)  # |d(ln beta, ln f)/d(ln n, ln w)|
    lp = lp + jac
    p = np.exp(lp - lp.max())
    p /= p.sum()
    m_n, m_w = (p * ln_n).sum(), (p * ln_w).sum()
    s_n = math.sqrt((p * (ln_n - m_n) ** 2).sum())
    s_w = math.sqrt((p * (ln_w - m_w) ** 2).sum())
    assert abs(est.mean[0] - m_n) < MEAN_TOL_SD * s_n
    assert abs(est.mean[1] - m_w) < MEAN_TOL_SD * s_w
    assert sd[0] == pytest.approx(s_n, rel=SD_RTOL)
    assert sd[1] == pytest.approx(s_w, rel=SD_RTOL)


def test_device_estimates_carry_rounding_variance():
    (e,) = estimates_from_device([1.2], [15.0])
    assert e.beta == 1.2
    assert e.f_hz == 15.0
    q = TWO_PI**2 + 1.44
    assert e.mean[0] == pytest.approx(math.log(1.2 / math.sqrt(q)))
    assert e.mean[1] == pytest.approx(math.log(15.0 * math.sqrt(q)))
    # rounding of D to 0.01: sd of ln D = 0.01 / sqrt(12) / 1.2, mapped by 4 pi^2 / q
    assert math.sqrt(e.cov[0, 0]) == pytest.approx(0.01 / math.sqrt(12) / 1.2 * TWO_PI**2 / q)
    with pytest.raises(ValueError):
        estimates_from_device([1.0, -1.0], [10.0, 10.0])


# ------------------------------------------------------------------ stage 2
def test_recovers_the_simulated_state(paper_muscle, joint_result):
    state, *_ = paper_muscle
    s = joint_result.summaries
    for name, truth in (
        ("Pi_T", state.Pi_T),
        ("Pi_d", state.Pi_d),
        ("r_alpha", 1.0),
        ("f0_hz", state.f0_hz),
        ("beta_0", state.relaxed.beta),
    ):
        assert s[name].hdi_low < truth < s[name].hdi_high, name
    assert joint_result.converged
    assert s["Pi_T"].sd < 0.05 * state.Pi_T  # 6 + 6 taps at 30 dB: a few percent


def test_loo_compares_the_three_models(joint_result):
    assert set(joint_result.loo) == {"joint", "shared", "decrement", "sls"}
    # the paper's model is true here: the restricted model is not worse by more than noise
    assert joint_result.loo["shared"] > joint_result.loo["joint"] - 2.0


def test_loo_rejects_the_shared_decay_rate_when_it_is_false():
    state = MuscleState(0.16, 2.0, 15.0, r_alpha=1.3)
    scan = simulate_muscle(state, k_relaxed=6, k_tensed=6, snr_db=30, rng=8)
    res = analyze_state(scan.relaxed, scan.tensed, rng=1, compare=True)
    assert res.loo["joint"] > res.loo["shared"] + 4.0
    s = res.summaries
    assert s["r_alpha"].hdi_low < 1.3 < s["r_alpha"].hdi_high
    assert s["r_alpha"].hdi_low > 1.0
    # decrements alone would read Pi_T = (1 + Pi_T) / r^2 - 1
    pt_dec = (1 + 2.0) / 1.3**2 - 1
    assert s["Pi_T_decrement"].hdi_low < pt_dec < s["Pi_T_decrement"].hdi_high
    dec = analyze_state(res.relaxed, res.tensed, model="decrement", rng=1)
    assert dec.summaries["Pi_T"].mean == pytest.approx(pt_dec, rel=0.1)


OUTLIER_SHIFT_TOL = 0.5  # Pi_T moves by less than half its posterior sd


def test_one_outlying_tap_does_not_dominate(paper_muscle, joint_result):
    _, _, est_r, est_t = paper_muscle
    bad = est_t[0]
    outlier = TapEstimate(
        "outlier",
        bad.mean + np.array([math.log(1.6), -math.log(1.15)]),
        bad.cov,
        bad.beta * 1.6,
        bad.f_hz / 1.15,
    )
    res = analyze_state(est_r, [*est_t, outlier], rng=3)
    base = joint_result.summaries["Pi_T"]
    assert abs(res.summaries["Pi_T"].mean - base.mean) < OUTLIER_SHIFT_TOL * base.sd + 0.02


def test_determinism_and_round_trip(paper_muscle, tmp_path):
    _, _, est_r, est_t = paper_muscle
    cfg = dataclasses.replace(STATE_SAMPLER_CONFIG, progress=False)
    a = analyze_state(est_r, est_t, rng=11, config=cfg)
    b = analyze_state(est_r, est_t, rng=11, config=cfg)
    assert np.array_equal(a.draws("Pi_T"), b.draws("Pi_T"))
    path = save_state_result(a, tmp_path / "s.nc")
    back = load_state_result(path)
    assert back.summaries["Pi_T"] == a.summaries["Pi_T"]
    assert back.relaxed[0].source == a.relaxed[0].source
    assert back.to_dict()["Pi_T"] == a.to_dict()["Pi_T"]
    groups = set(a.idata.groups())
    assert {"posterior", "log_likelihood", "posterior_predictive", "observed_data"} <= groups


def test_too_few_taps_is_an_error(paper_muscle):
    _, scan, est_r, _ = paper_muscle
    flat = scan.tensed[0].replace(acceleration_m_s2=np.zeros(1280) + 0.1, source="flat.csv")
    with pytest.raises(InputError, match=r"tensed multiscan.*flat.csv"):
        analyze_state(est_r, [scan.tensed[1], flat], rng=0)


def test_single_condition(paper_muscle):
    state, _, est_r, _ = paper_muscle
    res = analyze_condition(est_r, rng=2)
    s = res.summaries
    assert s["Pi_d"].hdi_low < state.Pi_d < s["Pi_d"].hdi_high
    assert res.to_dict()["n_taps"] == len(est_r)


def test_arviz_tools_work_on_the_result(joint_result):
    import arviz as az
    import matplotlib.pyplot as plt

    idata = joint_result.idata
    # one chain per independent ensemble, walkers folded into draws
    assert idata.posterior.sizes["chain"] < 10 <= idata.posterior.sizes["draw"]
    assert idata.posterior["f_hz"].attrs.get("units") == "Hz"
    summary = az.summary(idata, var_names=["Pi_T", "Pi_d"])
    assert set(summary.index) == {"Pi_T", "Pi_d"}
    assert set(idata.observed_data.data_vars) <= set(idata.posterior_predictive.data_vars)
    axes = az.plot_ppc(idata, num_pp_samples=20, random_seed=0)
    assert np.size(axes) == 2  # tap_beta and tap_f_hz
    plt.close("all")


def test_plot(paper_muscle, joint_result):
    _, scan, *_ = paper_muscle
    fig = plot_state(joint_result, scan.relaxed, scan.tensed)
    assert len(fig.axes) == 3
