"""The one robust noise scale: the MAD formula and white noise under a smooth signal."""

from __future__ import annotations

import numpy as np

from bayesmuscle._robust import MAD_TO_SD, robust_sd, second_difference_noise_sd

#: sd of the MAD-based scale of 10^5 normal draws: about 1.65 sigma / sqrt(n) -> 0.5 %;
#: 2 % is four of those.
RTOL_NOISE = 0.02


def test_robust_sd_is_the_scaled_median_absolute_deviation():
    x = np.array([3.0, 1.0, 4.0, 1.0, 5.0, 9.0, 2.0, 6.0])
    by_hand = MAD_TO_SD * np.median(np.abs(x - np.median(x)))
    assert robust_sd(x) == by_hand
    assert robust_sd(x + 100.0) == by_hand  # centred: a level changes nothing


def test_second_differences_find_white_noise_under_an_oscillation():
    gen = np.random.default_rng(0)
    t = np.arange(100_000) / 3200.0
    smooth = 50.0 * np.exp(-3.0 * t) * np.sin(2 * np.pi * 15.0 * t)
    noise = 0.2 * gen.standard_normal(t.size)
    est = second_difference_noise_sd(smooth + noise)
    assert abs(est / 0.2 - 1.0) < RTOL_NOISE
