"""bayesmuscle: Bayesian estimation of skeletal-muscle state from myotonometry.

The layers, bottom to top: :mod:`bayesmuscle.model` (the seed paper's physics),
:mod:`bayesmuscle.recording` (taps and device exports), :mod:`bayesmuscle.simulate`,
:mod:`bayesmuscle.device` (device-style F, S, D, R, C), :mod:`bayesmuscle.filtering`,
:mod:`bayesmuscle.inference` (emcee posteriors), :mod:`bayesmuscle.fatigue`,
:mod:`bayesmuscle.store`, :mod:`bayesmuscle.batch` and :mod:`bayesmuscle.cli`.
"""

from ._version import __version__
from .errors import ConvergenceWarning, InputError
from .model import (
    ModeParameters,
    MuscleParameters,
    MuscleState,
    beta_from_n,
    complexes_from_decrements,
    decrements_from_complexes,
    n_from_beta,
    universal_curve,
)
from .recording import Recording, read_device_export, read_tap_csv, write_tap_csv

#: The analyses, imported on first use so that ``import bayesmuscle`` stays light
#: (name -> module that defines it).
_LAZY = {
    "analyze_tap": "bayesmuscle.inference.tap",
    "analyze_state": "bayesmuscle.inference.state",
    "filter_tap": "bayesmuscle.filtering",
    "fit_fatigue": "bayesmuscle.fatigue.posterior",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'bayesmuscle' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)


__all__ = [
    "ConvergenceWarning",
    "InputError",
    "ModeParameters",
    "MuscleParameters",
    "MuscleState",
    "Recording",
    "__version__",
    "analyze_state",
    "analyze_tap",
    "beta_from_n",
    "complexes_from_decrements",
    "decrements_from_complexes",
    "filter_tap",
    "fit_fatigue",
    "n_from_beta",
    "read_device_export",
    "read_tap_csv",
    "universal_curve",
    "write_tap_csv",
]
