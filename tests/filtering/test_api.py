"""filter_tap and fit_noise: recovery near the Cramer-Rao bound, consistency, tracking,
bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bayesmuscle import ukf
from bayesmuscle.bounds import crb_for_recording
from bayesmuscle.errors import ConvergenceWarning, InputError
from bayesmuscle.model import ModeParameters
from bayesmuscle.recording import Recording
from bayesmuscle.simulate import simulate_tap
from tests.filtering.helpers import FLOOR

#: A consistent filter's estimate lies within 3 reported sds of the truth.
Z_BAND = 3.0


#: The reported sd of n is within 25 % of the Cramér–Rao bound (efficient filter;
#: a single broad-prior pass reports about 1.25-1.5 times the bound).
SD_OVER_CRB = (0.8, 1.25)


#: Mean NIS of 1232 samples has sd sqrt(2/1232) = 0.04; 3 sd.
NIS_TOL = 0.12


#: Tracking: the true n(t) in the smoothed 95 % band for this fraction of the
#: samples above 3 noise sd (the benchmark's target).
COVERAGE_MIN = 0.90


def test_recovers_simulated_n_within_band_near_crb(rec):
    res = ukf.filter_tap(rec)
    truth = rec.truth
    crb = crb_for_recording(rec)
    assert not res.diverged, res.reason
    assert abs(res.n.mean - truth.n) <= Z_BAND * res.n.sd
    assert abs(res.beta.mean - truth.beta) <= Z_BAND * res.beta.sd
    assert abs(res.f_hz.mean - truth.f_hz) <= Z_BAND * res.f_hz.sd
    lo, hi = SD_OVER_CRB
    assert lo * crb.sd_n <= res.n.sd <= hi * crb.sd_n
    assert res.noise_fit is not None and res.noise_fit.log_likelihood == pytest.approx(
        res.log_likelihood, abs=50.0
    )
    # the summary is the smoothed track at the summary sample
    assert res.n.mean == res.smoothed.n[res.summary_index]
    with pytest.raises(ValueError, match="read-only"):
        res.smoothed.n[0] = 0.0


def test_nis_mean_near_one_on_a_consistent_case(rec):
    noise = ukf.UKFNoise(FLOOR, FLOOR, rec.truth.noise_sd_m_s2)
    res = ukf.filter_tap(rec, noise)
    assert abs(res.nis_mean - 1.0) < NIS_TOL
    assert res.nis.size == res.time_s.size == rec.n_samples - rec.free_start_index


#: The fitted measurement sd of a 1232-sample tap is within 6 % of the truth (its
#: relative sd is about 1/sqrt(2 N) = 2 %; 3 sd).
NOISE_SD_RTOL = 0.06

#: Moving the measurement sd 20 % away from the fit lowers the log-likelihood by at
#: least this much (N/2 * (0.2^2 - ...) is about 20 nats for N = 1232).
LOG_LIK_DROP_MIN = 5.0


def test_noise_fit_finds_the_measurement_noise(rec):
    fit = ukf.fit_noise(rec)
    assert fit.noise.measurement_sd_m_s2 == pytest.approx(
        rec.truth.noise_sd_m_s2, rel=NOISE_SD_RTOL
    )
    # the fit is a maximum: the floor-noise filter is not better
    floor = ukf.UKFNoise(FLOOR, FLOOR, fit.noise.measurement_sd_m_s2)
    assert fit.log_likelihood >= ukf.log_likelihood(rec, floor) - 1e-6
    # ... and a strict one in the measurement sd
    for factor in (0.8, 1.2):
        moved = dataclasses.replace(
            fit.noise, measurement_sd_m_s2=factor * fit.noise.measurement_sd_m_s2
        )
        assert ukf.log_likelihood(rec, moved) < fit.log_likelihood - LOG_LIK_DROP_MIN


@pytest.mark.slow
def test_tracks_amplitude_dependent_damping():
    mode = ModeParameters.from_decrement(1.0, 20.0)
    kwargs = {"damping_amplitude_coefficient": 0.8}
    rec = simulate_tap(mode, snr_db=30.0, rng=3, **kwargs)
    clean = simulate_tap(mode, **kwargs).acceleration_m_s2
    res = ukf.filter_tap(rec)
    k0 = res.start_index
    win = round(rec.fs_hz / mode.f_hz)
    env = np.array(
        [np.max(np.abs(clean[max(i - win // 2, 0) : i + win // 2 + 1])) for i in range(clean.size)]
    )[k0:]
    sel = env > 3.0 * rec.truth.noise_sd_m_s2
    true_n = rec.truth.n_track[k0:]
    inside = np.abs(true_n - res.smoothed.n) <= 1.96 * res.smoothed.n_sd
    assert np.mean(inside[sel]) >= COVERAGE_MIN
    # n really changes here, and the filter follows: early n above late n
    assert res.smoothed.n[0] - res.smoothed.n[sel][-1] > 4 * res.smoothed.n_sd[0]


def test_bad_input_gets_the_foundations_errors(rec):
    with pytest.raises(TypeError):
        ukf.filter_tap(rec.acceleration_m_s2)
    short = Recording(rec.acceleration_m_s2[:100], fs_hz=rec.fs_hz, source="short")
    with pytest.raises(InputError, match="short"):
        ukf.filter_tap(short)
    flat = Recording(np.ones(1280), fs_hz=3200.0, source="flat")
    with pytest.raises(InputError, match="flat"):
        ukf.filter_tap(flat)
    with pytest.raises(TypeError):
        ukf.filter_tap(rec, noise=(1e-3, 1e-3, 0.1))
    with pytest.raises(ValueError):
        ukf.UKFNoise(-1.0, 0.0, 0.1)
    with pytest.raises(ValueError):
        ukf.UKFNoise(0.0, 0.0, 0.0)
    with pytest.raises(TypeError):
        ukf.UKFNoise("a", 0.0, 0.1)
    with pytest.raises(ValueError):
        ukf.UKFConfig(passes=0)
    with pytest.raises(ValueError):
        ukf.UKFConfig(alpha=0.1, kappa=-5.0)


def test_huge_spike_gives_diverged_flag_not_linalgerror(rec):
    acc = np.array(rec.acceleration_m_s2)
    acc[400] += 1e6
    spiked = rec.replace(acceleration_m_s2=acc)
    init = ukf.initial_state(rec)  # the device-style initialisation of the clean tap
    noise = ukf.UKFNoise(FLOOR, FLOOR, rec.truth.noise_sd_m_s2)
    with pytest.warns(ConvergenceWarning, match="diverged"):
        res = ukf.filter_tap(spiked, noise, initial=init)
    assert res.diverged
    assert "innovation" in res.reason and "sample 400" in res.reason
    with pytest.warns(ConvergenceWarning):  # with the noise fit: no exception either
        res = ukf.filter_tap(spiked, initial=init)
    assert res.diverged
    assert np.all(np.isfinite(res.smoothed.n))
