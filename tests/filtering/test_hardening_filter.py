"""The filter on fast and long recordings: decimated to the device's rate, bounded work."""

from __future__ import annotations

import numpy as np
import pytest

from bayesmuscle.filtering import (
    MAX_FILTER_FS_HZ,
    MAX_FILTER_SAMPLES,
    filter_tap,
    prepare_recording,
)
from bayesmuscle.model import ModeParameters
from bayesmuscle.simulate import simulate_tap

#: The estimates must cover the truth within this many of their own sds.
Z_MAX = 4.0
MODE = ModeParameters.from_decrement(1.0, 15.0)


def test_a_device_rate_recording_is_left_as_it_is():
    rec = simulate_tap(MODE, snr_db=30, rng=1)
    prepared, notes = prepare_recording(rec)
    assert prepared is rec and notes == ()


def test_a_fast_long_recording_is_decimated_and_cut():
    rec = simulate_tap(MODE, snr_db=30, rng=1, fs_hz=20_000.0, duration_s=5.0)
    prepared, notes = prepare_recording(rec)
    assert prepared.fs_hz == pytest.approx(20_000.0 / 6) and prepared.fs_hz <= MAX_FILTER_FS_HZ
    assert prepared.n_samples - prepared.free_start_index == MAX_FILTER_SAMPLES
    assert "decimated by 6" in notes[0] and "first 2048 samples" in notes[1]
    # the decimated signal is the signal: the anti-alias FIR keeps the oscillation's phase
    t = prepared.time_s
    fine = np.interp(t, rec.time_s, rec.acceleration_m_s2)
    free = slice(prepared.free_start_index, prepared.free_start_index + 600)
    scale = np.max(np.abs(fine[free]))
    assert np.max(np.abs(prepared.acceleration_m_s2[free] - fine[free])) < 0.05 * scale
    assert prepare_recording(prepared)[1] == ()  # preparing twice changes nothing


@pytest.mark.slow
def test_the_filter_on_a_20_khz_tap_finds_the_truth():
    rec = simulate_tap(MODE, snr_db=30, rng=2, fs_hz=20_000.0, duration_s=0.4)
    res = filter_tap(rec)
    assert not res.diverged
    assert np.diff(res.time_s)[0] == pytest.approx(6 / 20_000.0)
    assert res.to_dict()["notes"] == list(res.notes) and "decimated" in res.notes[0]
    assert abs(res.beta.mean - 1.0) < Z_MAX * res.beta.sd
    assert abs(res.f_hz.mean - 15.0) < Z_MAX * res.f_hz.sd
