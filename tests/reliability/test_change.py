"""Calibrated change: closed forms, false alarms and detection, the robust estimate."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, stats
from scipy.special import ndtr

from bayesmuscle.inference.compare import calibrated_change
from bayesmuscle.reliability.change import (
    MIN_REPEATED_SUBJECTS,
    PUBLISHED_SEM,
    between_session_variance,
    prior_between_session,
)
from bayesmuscle.reliability.variance import MDC_FACTOR

#: Monte Carlo tolerance of the probabilities (40000 joint draws: sd <= 0.0025).
MC_TOL = 0.01
#: Flags of unchanged comparisons out of N_COMPARE at a 95 % level: binomial(400, 0.05)
#: has 99.9 % of its mass within [8, 35].
N_COMPARE, MAX_FALSE_ALARMS = 400, 35


def _gauss(mean, sd, rng, n=4000):
    return mean + sd * rng.standard_normal(n)


def test_probabilities_match_the_closed_form():
    rng = np.random.default_rng(1)
    ma, mb, sa, sb, sigma = 15.0, 15.6, 0.1, 0.15, 0.4
    a, b = _gauss(ma, sa, rng, 20_000), _gauss(mb, sb, rng, 20_000)
    total = math.sqrt(2 * sigma**2 + sa**2 + sb**2)
    c = calibrated_change(a, b, sigma**2, 0.0, rng=2)
    assert c.p_increase == pytest.approx(stats.norm.cdf((mb - ma) / total), abs=MC_TOL)
    assert c.p_increase + c.p_decrease == pytest.approx(1.0)
    assert c.change.mean == pytest.approx(mb - ma, abs=MC_TOL)
    assert c.change.sd == pytest.approx(total, rel=0.02)
    assert c.from_summary.sd == pytest.approx(sa, rel=0.02)  # the session's own posterior
    assert c.true_from.sd == pytest.approx(math.hypot(sa, sigma), rel=0.02)
    # a relative threshold: P(|x_B - x_A| > t x_A) by quadrature over x_A
    t = 0.03
    sd_a, sd_b = math.hypot(sa, sigma), math.hypot(sb, sigma)

    def integrand(x):
        up = ndtr((mb - x * (1 + t)) / sd_b)
        down = ndtr((x * (1 - t) - mb) / sd_b)
        return (
            math.exp(-0.5 * ((x - ma) / sd_a) ** 2) / (sd_a * math.sqrt(2 * math.pi)) * (up + down)
        )

    exact = integrate.quad(integrand, ma - 10 * sd_a, ma + 10 * sd_a)[0]
    c = calibrated_change(a, b, sigma**2, t, rng=3)
    assert c.p_change == pytest.approx(exact, abs=MC_TOL)
    assert abs(c.p_change - exact) < 5 * c.mcse_change


@pytest.mark.slow
def test_unchanged_sessions_flag_at_the_nominal_rate():
    """With the true between-session variance, |z| > 1.96 in 5 % of comparisons."""
    rng = np.random.default_rng(4)
    sigma, se = 0.4, 0.1
    flags = 0
    for _ in range(N_COMPARE):
        ma, mb = (15 + rng.normal(0, sigma) + rng.normal(0, se) for _ in range(2))
        c = calibrated_change(
            _gauss(ma, se, rng, 400),
            _gauss(mb, se, rng, 400),
            sigma**2,
            0.0,
            n_draws=4000,
            rng=rng,
        )
        flags += max(c.p_increase, c.p_decrease) > 0.975
    assert 8 <= flags <= MAX_FALSE_ALARMS


def test_prior_when_too_few_repeated_sessions():
    assert MIN_REPEATED_SUBJECTS == 3
    b = between_session_variance([15.0, 15.4, 16.0], ["a", "a", "b"], [0.01] * 3, "F_hz")
    assert b.source == "prior" and "Sci. Rep. 12:13654" in b.detail
    # the prior's MDC95 of F at 15 Hz lies in the published 0.8-2.2 Hz
    median = PUBLISHED_SEM["F_hz"][0]
    assert b.mdc95.hdi_low > 0.5 and 0.8 < MDC_FACTOR * median * 15.2 < 2.2
    p = prior_between_session("Pi_T", 3.0, 0.0, rng=1)
    assert np.median(np.sqrt(p.var_draws)) == pytest.approx(0.10 * 4.0, rel=0.05)


def _site(rng, n=40, changed=0, sem=0.435, shift=1.81, v=0.009):
    subj = np.repeat(np.arange(n), 2).astype(str)
    y = np.repeat(rng.normal(15, 1.5, n), 2) + rng.normal(0, math.sqrt(sem**2 - v), 2 * n)
    y[1 : 2 * changed : 2] += shift
    return y, subj, np.full(2 * n, v)


def test_estimate_is_the_normal_one_without_changes_and_robust_with_them():
    """Oracle: the moment estimate from the unchanged subjects' differences."""
    robust, naive, clean = [], [], []
    for seed in range(8):
        y, subj, v = _site(np.random.default_rng(seed), changed=4)
        b = between_session_variance(y, subj, v, "F_hz")
        assert b.source == "estimated" and b.n_subjects == 40
        robust.append(np.median(b.var_draws))
        d = y[0::2] - y[1::2]
        naive.append(np.mean(d**2) / 2 - 0.009)  # all subjects, changes as noise
        clean.append(np.mean(d[4:] ** 2) / 2 - 0.009)  # the unchanged ones only
    robust, naive, clean = map(np.array, (robust, naive, clean))
    assert np.median(np.abs(robust - clean)) < 0.5 * np.median(np.abs(naive - clean))
    # without changes it agrees with the moment estimate
    y, subj, v = _site(np.random.default_rng(99))
    b = between_session_variance(y, subj, v, "F_hz")
    d = y[0::2] - y[1::2]
    assert np.median(b.var_draws) == pytest.approx(np.mean(d**2) / 2 - 0.009, rel=0.15)
    # the same data give the same draws (seeded by the data), whatever the rng
    again = between_session_variance(y, subj, v, "F_hz", rng=123)
    assert np.array_equal(again.var_draws, b.var_draws)


@pytest.mark.slow
def test_false_alarms_and_detection_with_the_estimated_variance():
    """Sites of 40 subjects, 4 changed by 1.5 MDC95; each subject left out of its own."""
    sem = 0.435
    mdc = MDC_FACTOR * sem
    rng = np.random.default_rng(7)
    alarms = tested = detected = changed = 0
    for _site_i in range(4):
        y, subj, v = _site(rng, changed=4, sem=sem, shift=1.5 * mdc)
        for i in range(0, 40, 2 if _site_i else 1):  # all subjects of the first site
            keep = subj != str(i)
            b = between_session_variance(y[keep], subj[keep], v[keep], "F_hz")
            ya, yb = y[2 * i], y[2 * i + 1]
            se = math.sqrt(0.009)
            c = calibrated_change(
                _gauss(ya, se, rng, 400),
                _gauss(yb, se, rng, 400),
                b.var_draws,
                0.0,
                n_draws=4000,
                rng=rng,
            )
            flag = max(c.p_increase, c.p_decrease) > 0.975
            if i < 4:
                changed += 1
                detected += flag
            else:
                tested += 1
                alarms += flag
    assert alarms / tested <= 0.08  # binomial sd 2.6 points at 5 % of ~90
    assert detected / changed >= 0.6


#: Detection of a change of 1.5 MDC95 by the estimated variance: within this many
#: points of the ideal z-test that knows the between-session variance (83.6 %). The
#: estimate from 39 other subjects, 3-4 of them changed themselves, costs power: the
#: t-like predictive of an estimated variance and the changes it cannot tell from
#: noise (measured: 9-11 points).
POWER_MARGIN = 0.15
#: Expected false-alarm rate of unchanged subjects at a 95 % level with changed
#: subjects in the store, and in a store without changes (the average over SITES
#: estimates; its sd is about 0.7 points). Without changes the robust estimate sits
#: a little low (it reads part of the normal tails as changes): measured 7.3 %.
FALSE_ALARM_MAX, FALSE_ALARM_CLEAN_MAX = 0.05, 0.08
SITES = 12


def _flag_probability(var_draws, own_var, shift, sd):
    """Exact P(flag) of ``max(P(increase), P(decrease)) > 0.975`` at threshold 0.

    The flag is ``|d| > c`` with ``mean(ndtr(c / sd_k)) = 0.975`` over the draws of
    the between-session variance (``sd_k^2 = 2 var_k + own_var``); ``d ~ N(shift,
    sd^2)`` in truth.
    """
    from scipy import optimize

    sds = np.sqrt(2 * np.asarray(var_draws) + own_var)
    c = optimize.brentq(lambda x: np.mean(ndtr(x / sds)) - 0.975, 0, 50 * sds.max())
    return float(ndtr((shift - c) / sd) + ndtr((-c - shift) / sd)), c


def test_detection_power_is_near_the_ideal_z_test_and_false_alarms_bounded():
    sem, v = 0.435, 0.009
    shift = 1.5 * MDC_FACTOR * sem
    sd = math.sqrt(2 * (sem**2 - v))  # _site: sem includes the sessions' own v
    z = shift / math.sqrt(2 * sem**2)
    ideal = float(ndtr(z - 1.96) + ndtr(-1.96 - z))
    power, alarms, alarms_clean = [], [], []
    for k in range(SITES):
        for changed, out in ((4, power), (4, alarms), (0, alarms_clean)):
            y, subj, vv = _site(np.random.default_rng(1000 + k), changed=changed, shift=shift)
            i = 0 if out is power else 10  # the subject compared, left out
            keep = subj != str(i)
            b = between_session_variance(y[keep], subj[keep], vv[keep], "F_hz")
            p, c = _flag_probability(b.var_draws, 2 * v, shift if out is power else 0.0, sd)
            out.append(p)
            if k == 0 and out is power:  # the rule is the one calibrated_change applies
                rng = np.random.default_rng(3)
                for d, flagged in ((c * 1.03, True), (c * 0.97, False)):
                    ch = calibrated_change(
                        _gauss(15.0, math.sqrt(v), rng, 20000),
                        _gauss(15.0 + d, math.sqrt(v), rng, 20000),
                        b.var_draws,
                        0.0,
                        rng=4,
                    )
                    assert (max(ch.p_increase, ch.p_decrease) > 0.975) == flagged
    assert ideal == pytest.approx(0.836, abs=0.001)
    assert np.mean(power) >= ideal - POWER_MARGIN, np.mean(power)
    assert np.mean(alarms) <= FALSE_ALARM_MAX, np.mean(alarms)
    assert np.mean(alarms_clean) <= FALSE_ALARM_CLEAN_MAX, np.mean(alarms_clean)
