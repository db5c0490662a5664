r"""Unscented Kalman filter tracking a tap's modal amplitude and damping.

The filter follows one tap's free oscillation, :math:`q'' + 2 n q' + q = 0` in
dimensionless time, with the state :math:`(q, q', n, \ln T_*, c)` and ``n`` and
:math:`\ln T_*` as random walks, and returns smoothed tracks of ``n(tau)``,
``beta`` and the damped frequency with their sds. One module per job:

* :mod:`~bayesmuscle.filtering.types` -- settings, noise and result containers
  (:class:`UKFConfig`, :class:`UKFNoise`, :class:`FilterResult`, ...);
* :mod:`~bayesmuscle.filtering.model` -- the exact oscillator step and the
  measurement (the state-space model, with its equations);
* :mod:`~bayesmuscle.filtering.forward` -- the fast forward pass: named predict
  and update steps in scalar arithmetic, with a 5 x 5 Cholesky factorisation;
* :mod:`~bayesmuscle.filtering.smoother` -- the RTS smoother by a parallel prefix
  scan, and the derived tracks;
* :mod:`~bayesmuscle.filtering.api` -- :func:`initial_state`,
  :func:`log_likelihood`, :func:`fit_noise` and :func:`filter_tap`;
* :mod:`~bayesmuscle.filtering.reference` -- the same filter with plain filterpy
  objects (:func:`reference_filterpy`), the oracle of the tests;
* :mod:`~bayesmuscle.filtering.plot` -- :func:`plot_filter`;
* :mod:`~bayesmuscle.filtering.io` -- :func:`save_filter_result` and
  :func:`load_filter_result` (netCDF).

``bayesmuscle.ukf`` re-exports the same names.
"""

from .api import (
    MAX_FILTER_FS_HZ,
    MAX_FILTER_SAMPLES,
    filter_tap,
    fit_noise,
    initial_state,
    log_likelihood,
    prepare_recording,
)
from .io import load_filter_result, save_filter_result
from .plot import plot_filter
from .reference import reference_filterpy
from .types import (
    STATE_NAMES,
    W2_MIN,
    Estimate,
    FilterResult,
    NoiseFit,
    ReferenceRun,
    Tracks,
    UKFConfig,
    UKFInitial,
    UKFNoise,
)

__all__ = [
    "MAX_FILTER_FS_HZ",
    "MAX_FILTER_SAMPLES",
    "STATE_NAMES",
    "W2_MIN",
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
    "load_filter_result",
    "log_likelihood",
    "plot_filter",
    "prepare_recording",
    "reference_filterpy",
    "save_filter_result",
]
