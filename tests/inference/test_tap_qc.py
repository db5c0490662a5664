"""Quality flags and residual checks of one tap (bayesmuscle.inference.tap_qc)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

from bayesmuscle.deviations import Spoil
from bayesmuscle.inference.tap_data import TapData
from bayesmuscle.inference.tap_estimate import stage1_tap
from bayesmuscle.inference.tap_qc import QC_CATEGORIES, ljung_box, quality_checks
from bayesmuscle.inference.tap_select import select_model
from bayesmuscle.model import ModeParameters
from bayesmuscle.simulate import simulate_tap

#: Ljung-Box statistic against the explicit sum (FFT autocorrelation rounding).
RTOL_LB = 1e-9
#: Fraction of white series whose Ljung-Box p-value is below 0.05 (binomial, 400 series:
#: 0.05 +- 4.5 sd).
LB_LEVEL_TOL = 0.05


def _tap(seed, beta=0.9, f_hz=18.0, snr_db=30.0, **kw):
    return simulate_tap(ModeParameters.from_decrement(beta, f_hz), snr_db=snr_db, rng=seed, **kw)


def test_ljung_box_matches_explicit_sum_and_is_calibrated():
    gen = np.random.default_rng(0)
    z = gen.standard_normal((400, 1000))
    q, p = ljung_box(z, 20)
    x = z[7] - z[7].mean()
    r = np.array([x[:-k] @ x[k:] / (x @ x) for k in range(1, 21)])
    want = 1000 * 1002 * np.sum(r * r / (1000 - np.arange(1, 21)))
    assert q[7] == pytest.approx(want, rel=RTOL_LB)
    assert p[7] == pytest.approx(chi2.sf(want, 20), rel=1e-9)
    assert abs(np.mean(p < 0.05) - 0.05) < LB_LEVEL_TOL
    # an AR(1) series fails it
    ar = np.zeros(1000)
    e = gen.standard_normal(1000)
    for k in range(1, 1000):
        ar[k] = 0.4 * ar[k - 1] + e[k]
    assert ljung_box(ar, 20)[1] < 1e-6


@pytest.mark.parametrize("kw", [{}, {"noise_ar1_rho": 0.7}, {"creep_fraction": 0.04}])
def test_good_taps_are_not_flagged(kw):
    for seed in range(3):
        est, _sel, chk = stage1_tap(_tap(40 + seed, **kw))
        assert est.flags == () and est.reasons == ()
        assert chk.n_positive_peaks >= 2
        assert chk.ljung_box_p > 1e-3


def test_spike_burst_is_excessive_noise():
    spoil = Spoil("spike_burst", time_s=0.08, amplitude_fraction=0.6, n_spikes=5)
    est, _, _ = stage1_tap(_tap(3, spoil=spoil))
    assert "excessive_noise" in est.flags
    reason = est.reasons[est.flags.index("excessive_noise")]
    assert "spike" in reason


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_probe_jump_off_is_flagged_with_its_time(seed):
    spoil = Spoil("probe_jump_off", time_s=0.015 + 1.6 / 18.0, amplitude_fraction=0.15)
    est, _, _ = stage1_tap(_tap(seed, spoil=spoil))
    assert "probe_jump_off" in est.flags
    reason = est.reasons[est.flags.index("probe_jump_off")]
    t_ms = float(reason.split("t = ")[1].split(" ms")[0])
    assert t_ms == pytest.approx(spoil.time_s * 1e3, abs=0.25e3 / 18.0)


def test_overdamped_tap_has_insufficient_oscillation():
    est, _, chk = stage1_tap(_tap(5, beta=2.9, f_hz=7.0, snr_db=12.0))
    assert "insufficient_oscillation" in est.flags
    assert chk.n_positive_peaks < 2


def test_noise_level_flag_and_flat_tail():
    est, _, chk = stage1_tap(_tap(6, snr_db=3.0))
    assert "excessive_noise" in est.flags and chk.snr_db < 6.0
    rec = _tap(7)
    y = rec.acceleration_m_s2.copy()
    y[-40:] = y[-41]
    data = TapData.from_recording(rec.replace(acceleration_m_s2=y))
    chk = quality_checks(data, select_model(data, family=False).fit)
    assert "probe_jump_off" in chk.flags
    assert set(chk.flags) <= set(QC_CATEGORIES)
    assert len(chk.reasons) == len(chk.flags)
    assert math.isfinite(chk.ljung_box_q)
