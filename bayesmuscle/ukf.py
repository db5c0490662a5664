"""Unscented Kalman filter tracking a tap's modal amplitude and damping.

The filter lives in the package :mod:`bayesmuscle.filtering` (one module per job:
containers, model, forward pass, smoother, API, filterpy reference, figure); this
module keeps today's import path ``bayesmuscle.ukf`` and re-exports its names.
"""

from .filtering import (
    STATE_NAMES,
    Estimate,
    FilterResult,
    NoiseFit,
    ReferenceRun,
    Tracks,
    UKFConfig,
    UKFInitial,
    UKFNoise,
    filter_tap,
    fit_noise,
    initial_state,
    log_likelihood,
    plot_filter,
    reference_filterpy,
)

# private names the tests and benchmarks of the filter use (kept importable here)
from .filtering.api import _single_pass  # noqa: F401
from .filtering.forward import _clipped_cholesky, _Forward, _forward_fast  # noqa: F401
from .filtering.model import _fx_point, _hx_point, _measurement, _transition  # noqa: F401
from .filtering.smoother import _smooth  # noqa: F401

__all__ = [
    "STATE_NAMES",
    "Estimate",
    "FilterResult",
    "NoiseFit",
    "ReferenceRun",
    "Tracks",
    "UKFConfig",
    "UKFInitial",
    "UKFNoise",
    "filter_tap",
    "fit_noise",
    "initial_state",
    "log_likelihood",
    "plot_filter",
    "reference_filterpy",
]
