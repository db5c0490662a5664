"""State models beyond the one-mode taps: the exact layer (sls), the third mode, QC use.

Oracles: the layer's cubic in the form of PHYSICS.md section 7 solved by ``np.roots``;
the second-order model as the layer's B -> 0 limit; the string's exact frequency ratio
of modes 3 and 1; stage-1 estimates simulated with known truth from the exact layer.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from bayesmuscle.inference.sampling import laplace
from bayesmuscle.inference.state import (
    STATE_SAMPLER_CONFIG,
    TapEstimate,
    analyze_state,
    load_state_result,
    save_state_result,
)
from bayesmuscle.inference.state_layer import layer_root
from bayesmuscle.inference.state_models import (
    MODE3,
    StatePrior,
    _compile,
    _initial_theta,
    _log_posterior_factory,
    _means,
    mode3_coordinates,
)
from bayesmuscle.model import MuscleState
from bayesmuscle.simulate import simulate_tap

TWO_PI = 2.0 * math.pi
# short runs: these tests check the models, not the sampler's convergence
FAST = dataclasses.replace(
    STATE_SAMPLER_CONFIG, n_warmup=20, n_steps=50, max_steps=50, min_ess=100.0, iat_factor=4.0
)


# ------------------------------------------------------------------ the layer's cubic
ROOT_RTOL = 1e-9


@pytest.mark.parametrize(
    ("c", "B", "kappa", "K_T"), [(4e4, 2e-3, 8e3, 2e4), (2e4, 5e-3, 1e4, 0.0)]
)
def test_layer_root_matches_the_physics_cubic(c, B, kappa, K_T):
    """lambda^3 + lambda^2/B + (K + c) lambda + K/B = 0 per unit m (PHYSICS.md section 7)."""
    M = 1.0 - c * B * B  # per unit m: M = m - b B^2 E_m / H, d = c B
    Pi_d = c * B / (2.0 * math.sqrt(M * kappa))
    w0 = math.sqrt(kappa / M)
    for j in (1, 3):
        K = kappa + j * j * K_T
        roots = np.roots([1.0, 1.0 / B, K + c, K / B])
        want = roots[np.argmax(roots.imag)]
        got = w0 * layer_root(Pi_d, B * w0, 1.0 + j * j * K_T / kappa)
        assert abs(got - want) <= ROOT_RTOL * abs(want)
        # Vieta: the three roots sum to -1/B
        assert np.sum(roots).real == pytest.approx(-1.0 / B, rel=1e-9)


def test_simulated_exact_layer_oscillates_at_the_root():
    """The simulator's exact layer keeps M and d physical: its signal is at the root."""
    state = MuscleState(0.2, 3.0, 15.0)
    u = 0.25
    B = u / state.relaxed.omega_n_rad_s
    mode = state.mode(1, tensed=True)
    rec = simulate_tap(mode, layer_time_constant_s=B, rng=0)
    x = layer_root(state.Pi_d, u, 1.0 + state.Pi_T)
    w0 = state.relaxed.omega_n_rad_s
    assert rec.truth.omega_n_rad_s == pytest.approx(w0 * abs(x), rel=1e-9)
    assert rec.truth.n == pytest.approx(-x.real / abs(x), rel=1e-9)


SMALL_B_TOL = 1e-6  # relative, at u = 1e-4 (the layer's effect is O(Pi_d u^2))


def test_sls_reduces_to_joint_and_shared_as_B_vanishes():
    est_r, est_t = _synthetic(MuscleState(0.18, 2.0, 15.0), rng=0)
    theta = np.array([[math.log(15.0), math.log(1.2), math.log(3.0), 0.0, -3.0, -3.0, -3, -3]])
    sls = _compile(est_r, est_t, "sls", StatePrior())
    shared = _compile(est_r, est_t, "shared", StatePrior())
    joint = _compile(est_r, est_t, "joint", StatePrior())
    m_sh = _means(np.delete(theta, 3, axis=1), shared)
    m_j = _means(theta, joint)  # ln r_alpha = 0
    for u, tol in ((1e-9, 1e-12), (1e-4, SMALL_B_TOL)):
        th = theta.copy()
        th[0, 3] = u
        m_s = _means(th, sls)
        for k in ("ln_n0", "ln_w0", "ln_nt", "ln_wt"):
            assert m_s[k][0] == pytest.approx(m_sh[k][0], rel=tol, abs=tol)
            assert m_s[k][0] == pytest.approx(m_j[k][0], rel=tol, abs=tol)
    # ... and moves away from them with a visible layer
    th = theta.copy()
    th[0, 3] = 0.3
    assert abs(_means(th, sls)["ln_n0"][0] - m_sh["ln_n0"][0]) > 0.01


# ------------------------------------------------------------------ synthetic stage 1
def _synthetic(
    state: MuscleState,
    rng,
    *,
    k: int = 8,
    u: float = 0.0,
    mode3_sd: float | None = None,
    sd=(0.03, 0.004),
    cv=(0.03, 0.01),
):
    """Stage-1 estimates with known truth: per-tap physical scatter, the exact layer's
    oscillating root (u > 0), Gaussian estimation noise; optionally a third mode."""
    gen = np.random.default_rng(rng)
    w0 = state.relaxed.omega_n_rad_s
    out = []
    for tensed in (False, True):
        ests = []
        pt = state.Pi_T if tensed else 0.0
        for i in range(k):
            n_i = state.Pi_d * math.exp(cv[0] * gen.standard_normal())
            w_i = w0 * math.exp(cv[1] * gen.standard_normal())
            x1 = layer_root(n_i, u * w_i / w0 if u else 0.0, 1.0 + pt)
            y = np.array([math.log(-x1.real / abs(x1)), math.log(w_i * abs(x1))])
            cov = np.diag(np.square(sd))
            y = y + gen.multivariate_normal(np.zeros(2), cov)
            n, w = math.exp(y[0]), math.exp(y[1])
            beta = TWO_PI * n / math.sqrt(1 - n * n)
            f = w * math.sqrt(1 - n * n) / TWO_PI
            e = TapEstimate(f"{'tensed' if tensed else 'relaxed'}_{i}", y, cov, beta, f)
            if tensed and mode3_sd is not None:
                x3 = layer_root(n_i, u * w_i / w0 if u else 0.0, 1.0 + 9.0 * pt)
                ln_r = math.log(abs(x3) / abs(x1)) + mode3_sd * gen.standard_normal()
                full = np.array([y[0], y[1], y[1] + ln_r])
                c = np.zeros((3, 3))
                c[:2, :2] = cov
                c[2, :2] = c[:2, 2] = cov[1]
                c[2, 2] = cov[1, 1] + mode3_sd**2
                e = e._replace(extra_names=(MODE3,), mean_full=full, cov_full=c)
            ests.append(e)
        out.append(ests)
    return out[0], out[1]


def test_mode3_coordinates_are_the_frequency_ratio():
    est_r, est_t = _synthetic(MuscleState(0.18, 2.0, 15.0), rng=1, mode3_sd=0.002)
    z, c = mode3_coordinates(est_t[0])
    full = est_t[0].mean_full
    assert z[2] == pytest.approx(full[2] - full[1], abs=1e-15)
    assert c[2, 2] == pytest.approx(0.002**2, rel=1e-9)  # the ratio's own variance
    assert mode3_coordinates(est_r[0]) is None


PI_T_MODE3_TOL_SD = 3.0  # the posterior mean within 3 sd of the truth
MODE3_SHARPENS = 0.4  # the third mode's ratio at least 2.5 x sharper than frequencies


def test_mode3_gives_Pi_T_from_the_exact_frequency_ratio():
    """Loose mode-1 frequencies, a sharp ratio of mode 3 to mode 1: Pi_T from the ratio."""
    state = MuscleState(0.18, 2.0, 15.0)
    est_r, est_t = _synthetic(state, rng=2, mode3_sd=0.002, sd=(0.03, 0.03), cv=(0.03, 0.0))
    with3 = analyze_state(est_r, est_t, model="joint", config=FAST, rng=1)
    without = analyze_state(est_r, est_t, model="joint", config=FAST, rng=1, mode3=False)
    s3, s1 = with3.summaries["Pi_T"], without.summaries["Pi_T"]
    assert abs(s3.mean - state.Pi_T) < PI_T_MODE3_TOL_SD * s3.sd
    assert s3.sd < MODE3_SHARPENS * s1.sd
    assert with3.to_dict()["mode3_taps"] == 8
    assert without.to_dict()["mode3_taps"] == 0
    ratio = with3.draws("omega3_ratio")
    want = math.sqrt((1 + 9 * state.Pi_T) / (1 + state.Pi_T))
    assert np.mean(ratio) == pytest.approx(want, rel=0.003)


# ------------------------------------------------------------------ calibration (Laplace)
COVERAGE_MIN = 0.8  # 95 % intervals over 30 muscles (binomial sd 4 points)
JOINT_PI_D_COVERAGE_MAX = 0.7  # the one-mode model reads the layer's damping as Pi_d


def _laplace_interval(est_r, est_t, model):
    spec = _compile(est_r, est_t, model, StatePrior())
    lp = _log_posterior_factory(spec)
    x0 = _initial_theta(est_r, est_t, spec)
    ap = laplace(lp, x0, bounds=(spec.lo, spec.hi), max_var=1.0)
    draws = np.random.default_rng(0).multivariate_normal(ap.mode, ap.cov, 2000)
    draws = draws[np.isfinite(lp(draws))]
    m = _means(draws, spec)
    pd = np.exp(m["ln_Pi_d"] if model == "sls" else m["ln_n0"])
    pt = np.expm1(draws[:, 2])
    return np.percentile(pt, [2.5, 97.5]), np.percentile(pd, [2.5, 97.5])


def test_sls_is_calibrated_on_the_exact_layer_and_joint_is_not():
    """Stage-1 estimates from the exact layer (u = B omega_0 in 0.1-0.3), a third mode in
    half of the muscles, and one tap placed elsewhere (twice the damping)."""
    gen = np.random.default_rng(5)
    hits = {"sls": [0, 0], "joint": [0, 0]}
    n_muscles = 30
    for i in range(n_muscles):
        state = MuscleState(gen.uniform(0.1, 0.26), gen.uniform(0.2, 7.0), gen.uniform(12, 18))
        u = gen.uniform(0.1, 0.3)
        est_r, est_t = _synthetic(state, gen, u=u, mode3_sd=0.004 if i % 2 else None)
        bad = est_r[3]
        est_r[3] = bad._replace(mean=bad.mean + np.array([math.log(2.0), 0.0]))
        for model in hits:
            (t_lo, t_hi), (d_lo, d_hi) = _laplace_interval(est_r, est_t, model)
            hits[model][0] += t_lo <= state.Pi_T <= t_hi
            hits[model][1] += d_lo <= state.Pi_d <= d_hi
    assert hits["sls"][0] >= COVERAGE_MIN * n_muscles
    assert hits["sls"][1] >= COVERAGE_MIN * n_muscles
    assert hits["joint"][1] <= JOINT_PI_D_COVERAGE_MAX * n_muscles


# ------------------------------------------------------------------ QC and outliers
FLAGGED_SHIFT_TOL = 0.5  # Pi_T within half a posterior sd of the clean answer


def test_flagged_tap_is_left_out_and_reported(tmp_path):
    state = MuscleState(0.18, 2.0, 15.0)
    est_r, est_t = _synthetic(state, rng=3)
    base = analyze_state(est_r, est_t, model="joint", config=FAST, rng=1)
    spoiled = est_t[2]._replace(
        mean=est_t[2].mean + np.array([0.8, 0.3]),
        flags=("probe_jump_off",),
        reasons=("the signal stops following the oscillation at 80 ms",),
    )
    est_t2 = [*est_t[:2], spoiled, *est_t[3:]]
    res = analyze_state(est_r, est_t2, model="joint", config=FAST, rng=1)
    assert [t.source for t in res.excluded] == [spoiled.source]
    assert spoiled.source not in [t.source for t in res.tensed]
    d = json.loads(json.dumps(res.to_dict()))
    assert d["excluded"] == [
        {
            "state": "tensed",
            "file": spoiled.source,
            "flags": ["probe_jump_off"],
            "reasons": list(spoiled.reasons),
        }
    ]
    assert len(d["taps"]) == 16 and sum(not t["used"] for t in d["taps"]) == 1
    s, s0 = res.summaries["Pi_T"], base.summaries["Pi_T"]
    assert abs(s.mean - s0.mean) < FLAGGED_SHIFT_TOL * s0.sd
    # kept when asked, and then shown as an outlier without dragging the state
    kept = analyze_state(est_r, est_t2, model="joint", config=FAST, rng=1, exclude_flagged=False)
    assert not kept.excluded
    assert [t.source for t in kept.outliers] == [spoiled.source]
    assert abs(kept.summaries["Pi_T"].mean - s0.mean) < FLAGGED_SHIFT_TOL * s0.sd
    # the per-tap record survives a save and load
    path = save_state_result(res, tmp_path / "r.nc")
    back = load_state_result(path)
    assert back.taps == res.taps
    assert back.tensed[0].tap_model == res.tensed[0].tap_model


def test_auto_chooses_by_loo_and_says_so():
    state = MuscleState(0.2, 4.0, 15.0)
    est_r, est_t = _synthetic(state, rng=4, u=0.3, sd=(0.01, 0.002))
    res = analyze_state(est_r, est_t, model="auto", config=FAST, rng=1)
    d = res.to_dict()
    assert d["model_requested"] == "auto"
    assert set(d["auto"]["elpd"]) == {"joint", "sls"}
    elpd = d["auto"]["elpd"]
    assert d["model"] == ("joint" if elpd["joint"] > elpd["sls"] + d["auto"]["margin"] else "sls")
    # the layer is visible here: the damping falls with frequency
    assert d["model"] == "sls"
    assert d["layer"]["u"]["hdi95"][0] < 0.3 < d["layer"]["u"]["hdi95"][1]
