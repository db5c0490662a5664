"""Simulated taps shared by the filter's tests."""

from __future__ import annotations

import pytest

from bayesmuscle.model import ModeParameters
from bayesmuscle.recording import Recording
from bayesmuscle.simulate import simulate_tap


@pytest.fixture(scope="module")
def rec() -> Recording:
    return simulate_tap(ModeParameters.from_decrement(1.0, 15.0), snr_db=30.0, rng=11)


@pytest.fixture(scope="module")
def fast_rec() -> Recording:
    return simulate_tap(ModeParameters.from_decrement(1.3, 30.0), snr_db=30.0, rng=5)
