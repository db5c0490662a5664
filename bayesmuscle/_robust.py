r"""Robust noise scales: one formula for every module that needs one.

:func:`robust_sd` is the normal-consistent median absolute deviation,
:math:`\hat\sigma = 1.4826\,\mathrm{median}|x - \mathrm{median}\,x|`
(:func:`scipy.stats.median_abs_deviation`; 1.4826 is :math:`1/\Phi^{-1}(3/4)`
rounded as the package has always used it, so that stored results are
reproduced); :func:`second_difference_noise_sd` applies it to the second differences
of a sampled signal, where a smooth oscillation nearly cancels and white noise of
sd :math:`\sigma` has sd :math:`\sqrt 6\,\sigma`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["MAD_TO_SD", "robust_sd", "second_difference_noise_sd"]

#: Factor from the median absolute deviation to the sd of a normal sample.
MAD_TO_SD = 1.4826


def robust_sd(x: ArrayLike) -> float:
    """Normal-consistent median absolute deviation of ``x`` (module docstring), in its units."""
    # imported here: reading a tap file at the command line's start-up needs no scipy.stats
    from scipy.stats import median_abs_deviation

    return MAD_TO_SD * float(median_abs_deviation(np.asarray(x, dtype=float)))


def second_difference_noise_sd(signal: ArrayLike) -> float:
    r"""White-noise sd of a sampled signal from its second differences [signal units].

    :math:`\hat\sigma = \mathrm{MAD}_N(\Delta^2 a) / \sqrt 6` (:func:`robust_sd`).
    """
    return robust_sd(np.diff(np.asarray(signal, dtype=float), 2)) / math.sqrt(6.0)
