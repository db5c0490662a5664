"""Figure of a filter run.

Why a module of its own: drawing needs matplotlib (imported lazily through
:mod:`bayesmuscle.plots`); the filter does not.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..recording import Recording
from .types import FilterResult

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["plot_filter"]


def plot_filter(result: FilterResult, recording: Recording) -> Figure:
    r"""Figure of a filter run: the signal with the filter's prediction, and ``n(tau)``.

    Top: the recorded acceleration [m/s^2] with the one-step-ahead prediction and its
    95 % band (:math:`\pm 1.96\sqrt{S_k}`, prediction plus measurement noise).
    Bottom: the smoothed damping ratio with its 95 % band and the filtered ``n``,
    against dimensionless time :math:`\tau = t / T_*` (``T_*`` of the summary
    sample) on the lower axis.

    Parameters
    ----------
    result : FilterResult
    recording : Recording
        The recording that was filtered.

    Returns
    -------
    matplotlib.figure.Figure
        Made with the object API (no pyplot state).
    """
    from ..plots import new_figure

    if not isinstance(result, FilterResult):
        raise TypeError("result must be a FilterResult")
    fig = new_figure(width_in=8.0, height_in=6.0)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    t = result.time_s
    ax1.plot(
        recording.time_s, recording.acceleration_m_s2, ".", ms=2, color="0.5", label="recorded"
    )
    band = 1.96 * result.prediction_sd_m_s2
    ax1.plot(t, result.prediction_m_s2, color="C0", lw=1, label="filter prediction")
    ax1.fill_between(
        t,
        result.prediction_m_s2 - band,
        result.prediction_m_s2 + band,
        color="C0",
        alpha=0.25,
        lw=0,
        label="95 % band",
    )
    ax1.set_ylabel("acceleration [m/s$^2$]")
    ax1.legend(loc="upper right", fontsize="small")
    sm = result.smoothed
    ax2.plot(t, sm.n, color="C1", label="smoothed n")
    ax2.fill_between(
        t,
        sm.n - 1.96 * sm.n_sd,
        sm.n + 1.96 * sm.n_sd,
        color="C1",
        alpha=0.25,
        lw=0,
        label="95 % band",
    )
    ax2.plot(t, result.filtered.n, color="C2", lw=0.8, ls="--", label="filtered n")
    finite = np.isfinite(sm.n) & np.isfinite(sm.n_sd)
    if np.any(finite):
        lo = float(np.min((sm.n - 2.5 * sm.n_sd)[finite]))
        hi = float(np.max((sm.n + 2.5 * sm.n_sd)[finite]))
        ax2.set_ylim(max(lo, -0.05), min(hi, 1.05))
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("damping ratio n")
    ax2.legend(loc="upper right", fontsize="small")
    T_star = (
        1.0 / (2.0 * math.pi * result.f_hz.mean / math.sqrt(1.0 - result.n.mean**2))
        if 0 < result.n.mean < 1 and result.f_hz.mean > 0
        else None
    )
    if T_star is not None:
        sec = ax2.secondary_xaxis("top", functions=(lambda s: s / T_star, lambda u: u * T_star))
        sec.set_xlabel("dimensionless time τ = t / T$_*$")
    title = f"n = {result.n.mean:.4g} ± {result.n.sd:.2g}, NIS mean {result.nis_mean:.3g}"
    if result.diverged:
        title += " (DIVERGED)"
    ax1.set_title(title)
    return fig
