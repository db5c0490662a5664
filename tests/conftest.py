"""Shared fixtures: simulated taps written as files, and a headless matplotlib."""

from __future__ import annotations

import os

# one BLAS thread, set before NumPy loads OpenBLAS (matplotlib imports NumPy): the
# package's matrices are tiny, and BLAS threads on a busy machine cost 10-50 x the
# arithmetic; notebook kernels and worker processes inherit it
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import matplotlib  # noqa: E402
import pytest  # noqa: E402

matplotlib.use("Agg")

from bayesmuscle.model import ModeParameters  # noqa: E402
from bayesmuscle.recording import write_tap_csv  # noqa: E402
from bayesmuscle.simulate import simulate_tap  # noqa: E402


@pytest.fixture
def tap_mode() -> ModeParameters:
    """A typical relaxed muscle: beta = 1.0 at 15 Hz."""
    return ModeParameters.from_decrement(1.0, 15.0)


@pytest.fixture
def tap_file(tmp_path, tap_mode):
    """A simulated tap at 30 dB written as a tap CSV."""
    rec = simulate_tap(tap_mode, snr_db=30.0, rng=7, source="tap")
    return write_tap_csv(rec, tmp_path / "tap.csv")
