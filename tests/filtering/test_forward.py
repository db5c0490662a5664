"""The forward pass under numerical trouble: breakdowns reported, covariances repaired."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bayesmuscle import ukf
from bayesmuscle.errors import ConvergenceWarning
from tests.filtering.helpers import FLOOR


def test_numerical_breakdown_is_reported(rec):
    init = ukf.initial_state(rec)
    x0 = np.array(init.x0)
    x0[3] = -800.0  # T_* = e^-800 s: the oscillator step overflows
    with pytest.warns(ConvergenceWarning, match="breakdown"):
        res = ukf.filter_tap(rec, ukf.UKFNoise(FLOOR, FLOOR, 0.03), initial=init._replace(x0=x0))
    assert res.diverged
    assert "breakdown" in res.reason
    assert np.isnan(res.smoothed.n[-1])


def test_indefinite_covariance_is_repaired(rec):
    init = ukf.initial_state(rec)
    P0 = np.array(init.P0)
    P0[0, 1] = P0[1, 0] = 2.0 * math.sqrt(P0[0, 0] * P0[1, 1])  # correlation 2
    res = ukf.filter_tap(
        rec,
        ukf.UKFNoise(FLOOR, FLOOR, rec.truth.noise_sd_m_s2),
        config=ukf.UKFConfig(passes=1),
        initial=init._replace(P0=P0),
    )
    assert res.repairs >= 1
    assert np.all(np.isfinite(res.smoothed.n))


def test_clipped_cholesky_factor():
    a = np.array([[1.0, 2.0], [2.0, 1.0]])
    c = ukf._clipped_cholesky(a)
    assert np.all(np.isfinite(c))
    assert np.all(np.linalg.eigvalsh(c @ c.T) > 0)
    assert np.isnan(ukf._clipped_cholesky(np.full((2, 2), np.nan))).all()
