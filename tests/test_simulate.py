"""The tap simulator against independent numerical solutions and its own truth."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from bayesmuscle.deviations import DEVIATION_KINDS, SPOIL_KINDS, Deviations, Spoil
from bayesmuscle.model import ModeParameters, MuscleParameters, MuscleState
from bayesmuscle.simulate import (
    ar1_noise,
    save_multiscan,
    simulate_multiscan,
    simulate_muscle,
    simulate_tap,
    simulate_tap_from_parameters,
)

RTOL_ODE = 1e-7  # exact exponential propagation against DOP853 at rtol 1e-11


def _ode_tap(mode: ModeParameters, t_eval, tap_s=0.015, peak=5.0):
    w, a = mode.omega_n_rad_s, mode.alpha_per_s

    def g(t):
        return peak * math.sin(math.pi * t / tap_s) if t <= tap_s else 0.0

    def rhs(t, y):
        return [y[1], g(t) - w * w * y[0] - 2 * a * y[1]]

    acc = np.empty(t_eval.size)
    y0 = [0.0, 0.0]
    for lo, hi in ((0.0, tap_s), (tap_s, t_eval[-1])):
        sel = (t_eval >= lo) & (t_eval <= hi) & ~((t_eval == tap_s) & (lo > 0))
        sol = solve_ivp(
            rhs,
            (lo, hi),
            y0,
            method="DOP853",
            rtol=1e-11,
            atol=1e-15,
            t_eval=t_eval[sel],
            dense_output=True,
        )
        acc[sel] = [g(t) for t in sol.t] - w * w * sol.y[0] - 2 * a * sol.y[1]
        y0 = sol.sol(hi)
    return acc


def test_tap_matches_independent_ode_solution(tap_mode):
    rec = simulate_tap(tap_mode)
    ref = _ode_tap(tap_mode, rec.time_s)
    scale = np.max(np.abs(ref))
    assert np.max(np.abs(rec.acceleration_m_s2 - ref)) < RTOL_ODE * scale


def test_free_oscillation_is_a_damped_sinusoid(tap_mode):
    rec = simulate_tap(tap_mode, offset_m_s2=0.4)
    t, y = rec.free_oscillation()
    a, w = tap_mode.alpha_per_s, tap_mode.omega_d_rad_s
    env = np.exp(-a * t)
    G = np.stack([env * np.cos(w * t), env * np.sin(w * t), np.ones_like(t)], 1)
    coef, *_ = np.linalg.lstsq(G, y, rcond=None)
    assert np.max(np.abs(G @ coef - y)) < 1e-9 * np.max(np.abs(y))
    assert coef[2] == pytest.approx(0.4, abs=1e-9)
    assert rec.truth.beta == pytest.approx(1.0)
    assert rec.truth.f_hz == pytest.approx(15.0)


def test_noise_level_and_seed(tap_mode):
    r1 = simulate_tap(tap_mode, snr_db=20.0, rng=5)
    r2 = simulate_tap(tap_mode, snr_db=20.0, rng=5)
    r0 = simulate_tap(tap_mode)
    assert np.array_equal(r1.acceleration_m_s2, r2.acceleration_m_s2)
    resid = r1.acceleration_m_s2 - r0.acceleration_m_s2
    power = np.mean(r0.acceleration_m_s2**2)
    assert r1.truth.noise_sd_m_s2 == pytest.approx(math.sqrt(power / 100.0))
    # sample sd of 1280 normal draws: relative standard error 2 %; 4 sigma tolerance
    assert np.std(resid) == pytest.approx(r1.truth.noise_sd_m_s2, rel=0.08)
    with pytest.raises(ValueError, match="not both"):
        simulate_tap(tap_mode, snr_db=20.0, noise_sd_m_s2=0.1)


def test_global_numpy_rng_untouched(tap_mode):
    state = np.random.get_state()[1].copy()
    simulate_muscle(MuscleState(0.16, 2.0, 15.0), k_relaxed=2, k_tensed=2, rng=3, snr_db=30)
    assert np.array_equal(np.random.get_state()[1], state)


def test_exact_three_element_layer_oscillates_at_its_cubic_root(tap_mode):
    B = 2e-3
    rec = simulate_tap(tap_mode, layer_time_constant_s=B, duration_s=0.4)
    eff = rec.truth.effective_mode
    assert eff.omega_d_rad_s != pytest.approx(tap_mode.omega_d_rad_s, rel=1e-4)
    t, y = rec.free_oscillation()
    late = t > 0.05  # the layer's fast real root has died out
    t, y = t[late], y[late]
    a, w = eff.alpha_per_s, eff.omega_d_rad_s
    env = np.exp(-a * t)
    G = np.stack([env * np.cos(w * t), env * np.sin(w * t)], 1)
    coef, *_ = np.linalg.lstsq(G, y, rcond=None)
    assert np.max(np.abs(G @ coef - y)) < 1e-6 * np.max(np.abs(y))


def test_from_physical_parameters_matches_modes():
    p = MuscleParameters(0.05, 0.03, 5e-5, 0.02, 1.4, 300.0, 2e4, 0.1)
    rec = simulate_tap_from_parameters(p, force_n=0.5, n_modes=2)
    m1, m3 = p.mode(1), p.mode(3)
    t, y = rec.free_oscillation()
    cols = []
    for m in (m1, m3):
        env = np.exp(-m.alpha_per_s * t)
        cols += [env * np.cos(m.omega_d_rad_s * t), env * np.sin(m.omega_d_rad_s * t)]
    G = np.stack(cols, 1)
    coef, *_ = np.linalg.lstsq(G, y, rcond=None)
    assert np.max(np.abs(G @ coef - y)) < 1e-8 * np.max(np.abs(y))
    assert rec.truth.extra_modes == (m3,)


def test_amplitude_dependent_damping(tap_mode):
    rec = simulate_tap(tap_mode, damping_amplitude_coefficient=1.0)
    n = rec.truth.n_track
    free = rec.free_start_index
    # damping ratio is highest right after the tap (close to 2 n: the nonlinear amplitude
    # is a little below the linear reference), then falls back to the linear value
    assert 1.8 * tap_mode.n < n[free] <= 2 * tap_mode.n
    assert n[-1] == pytest.approx(tap_mode.n, rel=0.02)
    assert np.all(n >= tap_mode.n * (1 - 1e-12))
    lin = simulate_tap(tap_mode, damping_amplitude_coefficient=0.0)
    assert lin.truth.n_track is None


def test_multiscan_scatter_statistics(tap_mode):
    taps = simulate_multiscan(tap_mode, 400, cv_n=0.05, cv_omega=0.02, rng=11)
    log_n = np.log([r.truth.mode.n for r in taps])
    log_w = np.log([r.truth.mode.omega_n_rad_s for r in taps])
    # 400 draws: relative standard error of an sd is 3.5 %; 4 sigma tolerance
    assert np.std(log_n, ddof=1) == pytest.approx(0.05, rel=0.15)
    assert np.std(log_w, ddof=1) == pytest.approx(0.02, rel=0.15)
    assert np.mean(log_n) == pytest.approx(math.log(tap_mode.n), abs=4 * 0.05 / 20)


def test_muscle_states_share_alpha_and_write_files(tmp_path):
    state = MuscleState(0.16, 3.0, 15.0)
    ms = simulate_muscle(state, k_relaxed=3, k_tensed=2, rng=1, cv_n=0, cv_omega=0, snr_db=30)
    assert len(ms.relaxed) == 3 and len(ms.tensed) == 2
    a0 = ms.relaxed[0].truth.mode.alpha_per_s
    a1 = ms.tensed[0].truth.mode.alpha_per_s
    assert a1 == pytest.approx(a0, rel=1e-12)
    assert ms.tensed[0].truth.mode.n == pytest.approx(0.16 / 2.0)
    paths = save_multiscan(ms, tmp_path / "scan")
    assert [p.name for p in paths][:2] == ["relaxed_01.csv", "relaxed_02.csv"]
    assert (tmp_path / "scan" / "truth.json").is_file()


# ---------------------------------------------------------------------------
# deviations from the one-mode model
# ---------------------------------------------------------------------------

RHO_SE_FACTOR = 4.0  # tolerances below are 4 standard errors of the statistic


def test_ar1_noise_variance_and_lag1_correlation():
    n, sigma, rho = 200_000, 0.3, 0.7
    e = ar1_noise(n, sigma, rho, rng=4)
    # se of a sample variance of AR(1): sqrt(2 (1 + rho^2) / ((1 - rho^2) n)) relative
    se_var = math.sqrt(2 * (1 + rho**2) / ((1 - rho**2) * n))
    assert np.var(e) == pytest.approx(sigma**2, rel=RHO_SE_FACTOR * se_var)
    r1 = np.corrcoef(e[:-1], e[1:])[0, 1]
    assert r1 == pytest.approx(rho, abs=RHO_SE_FACTOR * math.sqrt((1 - rho**2) / n))
    r2 = np.corrcoef(e[:-2], e[2:])[0, 1]
    assert r2 == pytest.approx(rho**2, abs=RHO_SE_FACTOR * 2 * math.sqrt(1 / n))
    # stationary from the first sample: the first value across many series has sd sigma
    first = np.array([ar1_noise(3, sigma, rho, rng=i)[0] for i in range(2000)])
    assert np.std(first) == pytest.approx(sigma, rel=RHO_SE_FACTOR * math.sqrt(0.5 / 2000))
    # rho = 0 is the white noise the simulator always drew
    assert np.array_equal(
        ar1_noise(50, sigma, 0.0, rng=9), np.random.default_rng(9).normal(0, sigma, 50)
    )
    with pytest.raises(ValueError, match="rho"):
        ar1_noise(10, 1.0, 1.0)


def test_ar1_tap_keeps_snr_on_marginal_variance(tap_mode):
    white = simulate_tap(tap_mode, snr_db=25.0, rng=3)
    red = simulate_tap(tap_mode, snr_db=25.0, noise_ar1_rho=0.8, rng=3)
    assert red.truth.noise_sd_m_s2 == pytest.approx(white.truth.noise_sd_m_s2, rel=1e-12)
    assert red.truth.noise_ar1_rho == 0.8
    clean = simulate_tap(tap_mode)
    resid = red.acceleration_m_s2 - clean.acceleration_m_s2
    assert np.corrcoef(resid[:-1], resid[1:])[0, 1] == pytest.approx(0.8, abs=0.06)


def test_creep_amplitude_and_time_constant(tap_mode):
    frac, tau = 0.03, 0.12
    base = simulate_tap(tap_mode)
    rec = simulate_tap(tap_mode, creep_fraction=frac, creep_time_constant_s=tau)
    diff = rec.acceleration_m_s2 - base.acceleration_m_s2
    t = rec.time_s
    peak = np.max(np.abs(base.acceleration_m_s2))
    assert rec.truth.creep_amplitude_m_s2 == pytest.approx(frac * peak, rel=1e-12)
    assert np.all(diff[t <= rec.tap_duration_s] == 0.0)
    after = t > rec.tap_duration_s + 1e-3
    # log of the remaining creep is linear in time with slope -1/tau
    rem = frac * peak - diff[after]
    slope = np.polyfit(t[after], np.log(rem), 1)[0]
    assert -1.0 / slope == pytest.approx(tau, rel=1e-9)
    assert diff[-1] == pytest.approx(
        frac * peak * (1 - math.exp(-(t[-1] - 0.015) / tau)), rel=1e-9
    )


def test_spike_burst_and_probe_jump_off(tap_mode):
    base = simulate_tap(tap_mode, snr_db=30, rng=2)
    spoil = Spoil("spike_burst", time_s=0.1, amplitude_fraction=0.8, n_spikes=5)
    rec = simulate_tap(tap_mode, snr_db=30, rng=2, spoil=spoil)
    diff = rec.acceleration_m_s2 - base.acceleration_m_s2
    hit = np.flatnonzero(diff)
    peak = np.max(np.abs(simulate_tap(tap_mode).acceleration_m_s2))
    assert hit.size == 5
    assert np.all((rec.time_s[hit] >= 0.1) & (rec.time_s[hit] <= 0.104))
    assert np.all(np.abs(diff[hit]) <= 0.8 * peak + 1e-12)
    assert np.all(np.abs(diff[hit]) >= 0.4 * peak - 1e-12)
    assert rec.truth.spoil == spoil
    jump = Spoil("probe_jump_off", time_s=0.09, amplitude_fraction=0.2)
    clean = simulate_tap(tap_mode, spoil=jump, offset_m_s2=0.3)
    off = clean.time_s >= 0.09
    assert np.allclose(clean.acceleration_m_s2[off], 0.3 - 0.2 * peak, rtol=0, atol=1e-12)
    assert np.array_equal(
        clean.acceleration_m_s2[~off],
        simulate_tap(tap_mode, offset_m_s2=0.3).acceleration_m_s2[~off],
    )


def test_tap_placed_elsewhere_has_other_damping(tap_mode):
    spoil = Spoil("elsewhere", tap_index=2, damping_factor=2.0, frequency_factor=1.1)
    taps = simulate_multiscan(tap_mode, 4, cv_n=0, cv_omega=0, spoil=spoil, rng=1)
    n = [r.truth.mode.n for r in taps]
    w = [r.truth.mode.omega_n_rad_s for r in taps]
    assert n[2] == pytest.approx(2 * tap_mode.n, rel=1e-12)
    assert w[2] == pytest.approx(1.1 * tap_mode.omega_n_rad_s, rel=1e-12)
    assert n[0] == n[1] == n[3] == pytest.approx(tap_mode.n)
    assert [r.truth.spoil for r in taps] == [None, None, spoil, None]
    with pytest.raises(ValueError, match="index"):
        simulate_multiscan(tap_mode, 2, spoil=spoil)


RTOL_ROOT = 1e-9  # numpy.roots of a well-conditioned cubic


def test_exact_layer_root_is_the_physics_cubic(tap_mode):
    """The simulator's exact layer oscillates at the root of docs/physics.md sec. 7's cubic."""
    B = 0.3 / tap_mode.omega_n_rad_s
    rec = simulate_tap(tap_mode, layer_time_constant_s=B)
    # per unit physical mass m: M = 1 - c B^2, d = c B with the simulator's M = 1
    d, K_M = 2 * tap_mode.alpha_per_s, tap_mode.omega_n_rad_s**2
    m = 1.0 + d * B
    c, K = d / (B * m), K_M / m
    roots = np.roots([1.0, 1.0 / B, K + c, K / B])
    osc = roots[np.argmax(roots.imag)]
    eff = rec.truth.effective_mode
    assert eff.alpha_per_s == pytest.approx(-osc.real, rel=RTOL_ROOT)
    assert eff.omega_d_rad_s == pytest.approx(osc.imag, rel=RTOL_ROOT)
    # the truth stays physical: Pi_d = d / (2 sqrt(M k)) = the given mode's n
    M = 1 - c * B**2
    assert (c * B) / (2 * math.sqrt(M * K)) == pytest.approx(tap_mode.n, rel=1e-12)
    # and the real root is near -1/B (Vieta: roots sum to -1/B)
    real = roots[np.abs(roots.imag) < 1e-9].real[0]
    assert roots.sum().real == pytest.approx(-1 / B, rel=1e-12)
    assert -real * B == pytest.approx(1.0, abs=0.35)


def test_muscle_with_deviations():
    state = MuscleState(0.18, 3.0, 15.0)
    dev = Deviations(
        third_mode_fraction=0.1,
        layer_time_constant_s=1e-3,
        noise_ar1_rho=0.5,
        creep_fraction=-0.02,
        creep_time_constant_s=0.2,
        spoil_tensed=Spoil("spike_burst", tap_index=1),
    )
    ms = simulate_muscle(state, k_relaxed=2, k_tensed=3, deviations=dev, snr_db=30, rng=5)
    assert ms.deviations == dev
    assert set(dev.labels) == {"mode3", "layer", "ar1", "creep", "spoiled"}
    t = ms.tensed[0].truth
    assert t.layer_time_constant_s == 1e-3 and t.noise_ar1_rho == 0.5
    (m3,) = t.extra_modes
    ratio = (m3.omega_n_rad_s / t.mode.omega_n_rad_s) ** 2
    assert ratio == pytest.approx((1 + 9 * 3.0) / (1 + 3.0), rel=1e-12)
    assert m3.alpha_per_s == pytest.approx(t.mode.alpha_per_s, rel=1e-12)
    assert t.extra_mode_amplitudes == (0.1,)
    assert ms.relaxed[0].truth.extra_modes == ()  # relaxed, mode 3 coincides with mode 1
    assert [r.truth.spoil is not None for r in ms.tensed] == [False, True, False]
    # mode 3's free-oscillation peak is 10 % of mode 1's
    free = ms.tensed[0].time_s > 0.015
    one = simulate_tap(t.mode, layer_time_constant_s=1e-3)
    both = simulate_tap(
        t.mode, extra_modes=(m3,), extra_mode_amplitudes=(0.1,), layer_time_constant_s=1e-3
    )
    third = both.acceleration_m_s2 - one.acceleration_m_s2
    ratio3 = np.max(np.abs(third[free])) / np.max(np.abs(one.acceleration_m_s2[free]))
    assert ratio3 == pytest.approx(0.1, rel=1e-9)
    with pytest.raises(ValueError, match="not both"):
        simulate_muscle(state, n_modes=2, deviations=dev)


def test_no_deviations_draws_the_clean_simulation():
    state = MuscleState(0.16, 2.0, 15.0)
    a = simulate_muscle(state, k_relaxed=2, k_tensed=2, snr_db=30, rng=7)
    b = simulate_muscle(state, k_relaxed=2, k_tensed=2, snr_db=30, rng=7, deviations=Deviations())
    for x, y in zip((*a.relaxed, *a.tensed), (*b.relaxed, *b.tensed), strict=True):
        assert np.array_equal(x.acceleration_m_s2, y.acceleration_m_s2)


def test_deviations_draw(tmp_path):
    state = MuscleState(0.16, 2.0, 15.0)
    draws = [Deviations.draw(state, rng=i) for i in range(300)]
    assert Deviations.draw(state, rng=3) == draws[3]
    assert all(d.labels for d in draws)
    counts = {k: sum(k in d.labels for d in draws) for k in DEVIATION_KINDS}
    # each present with probability about 0.5 (slightly more: at least one per muscle)
    assert all(120 < c < 200 for c in counts.values()), counts
    w0 = state.relaxed.omega_n_rad_s
    for d in draws:
        if d.layer_time_constant_s is not None:
            assert 0.05 <= d.layer_time_constant_s * w0 <= 0.3
        if d.noise_ar1_rho:
            assert 0.3 <= d.noise_ar1_rho <= 0.85
        if d.creep_fraction:
            assert 0.01 <= abs(d.creep_fraction) <= 0.05
            assert 0.05 <= d.creep_time_constant_s <= 0.3
        if d.third_mode_fraction:
            assert 0.03 <= d.third_mode_fraction <= 0.15
        for sp in (d.spoil_relaxed, d.spoil_tensed):
            if sp is not None:
                assert 0 <= sp.tap_index < 8
    kinds = {sp.kind for d in draws for sp in (d.spoil_relaxed, d.spoil_tensed) if sp}
    assert kinds == set(SPOIL_KINDS)
    one = Deviations.draw(state, rng=1, probability=0.0)
    assert len(one.labels) == 1
    assert Deviations.draw(state, rng=1, probability=0.0, require_one=False).labels == ()
    # every drawn muscle simulates, and its truth is saved
    ms = simulate_muscle(
        state,
        k_relaxed=2,
        k_tensed=2,
        deviations=Deviations.draw(state, rng=11, probability=1.0, k_relaxed=2, k_tensed=2),
        snr_db=30,
        rng=1,
    )
    save_multiscan(ms, tmp_path)
    truth = json.loads((tmp_path / "truth.json").read_text())
    assert set(truth["deviations"]["labels"]) == set(DEVIATION_KINDS)


def test_cli_simulate_deviations(tmp_path, capsys):
    from bayesmuscle.cli import main

    out = tmp_path / "dev"
    args = ["simulate", "--out", str(out), "--k", "3", "--seed", "2", "--noise-rho", "0.6"]
    assert main([*args, "--spoil", "elsewhere", "--creep-fraction", "0.02"]) == 0
    truth = json.loads((out / "truth.json").read_text())
    assert set(truth["deviations"]["labels"]) == {"ar1", "creep", "spoiled"}
    spoiled = [t for t in truth["taps"].values() if t["spoil"] is not None]
    assert len(spoiled) == 2 and all(t["noise_ar1_rho"] == 0.6 for t in truth["taps"].values())
    assert main(["simulate", "--out", str(tmp_path / "r"), "--random-deviations", "1"]) == 0
    assert "deviations: mode3, layer, ar1, creep, spoiled" in capsys.readouterr().out
    assert main([*args, "--random-deviations", "0.5"]) == 2
    assert main(["simulate", "--out", str(out), "--noise-rho", "1.2"]) == 2
    assert "noise_ar1_rho" in capsys.readouterr().err
