"""The filter's model: the exact oscillator step (against expm) and the measurement."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from bayesmuscle import ukf

#: Closed-form transition against scipy's matrix exponential.
TOL_EXPM = 1e-12


def test_transition_is_the_exact_oscillator_step():
    rng = np.random.default_rng(0)
    dt = 1 / 3200
    for _ in range(5):
        q, p, n, ell = [*rng.normal(size=2).tolist(), rng.uniform(0.02, 0.6), -4.0]
        out = ukf._fx_point(np.array([q, p, n, ell, 0.3]), dt)
        dtau = dt * math.exp(-ell)
        phi = expm(np.array([[0.0, 1.0], [-1.0, -2.0 * n]]) * dtau)
        np.testing.assert_allclose(out[:2], phi @ [q, p], rtol=TOL_EXPM, atol=TOL_EXPM)
        assert out[2:].tolist() == [n, ell, 0.3]


def test_measurement_is_the_acceleration():
    x = np.array([2e-4, -1e-4, 0.2, math.log(1 / 90.0), 0.05])
    T = 1 / 90.0
    expected = (-x[0] - 2 * 0.2 * x[1]) / T**2 + 0.05
    assert ukf._hx_point(x)[0] == pytest.approx(expected, rel=1e-13)
