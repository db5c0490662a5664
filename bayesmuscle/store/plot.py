"""Figures of a stored history.

Why a module of its own: drawing needs matplotlib (imported lazily through
:mod:`bayesmuscle.plots`); storing and querying do not.
"""

from __future__ import annotations

import numpy as np

from .names import _time_key
from .queries import History
from .schema import SOURCES

__all__ = ["plot_history"]


def plot_history(hist: History):
    """``Pi_d`` and ``Pi_T`` per session with their 95 % HDIs.

    Parameters
    ----------
    hist : History

    Returns
    -------
    matplotlib.figure.Figure
        Two panels against the session time; sessions without an analysis are left out.
        Tap and device-export analyses (:data:`SOURCES`) are drawn as separate series.
    """
    from ..plots import new_figure

    fig = new_figure(width_in=6.4, height_in=5.2)
    axes = fig.subplots(2, 1, sharex=True)
    side = f" {hist.side}" if hist.side else ""
    sources = [src for src in SOURCES if any(r.source == src for r in hist.rows)]
    for ax, q in zip(axes, ("Pi_d", "Pi_T"), strict=True):
        drawn = False
        for src in sources:
            rows = [r for r in hist.rows if r.source == src and getattr(r, q) is not None]
            if not rows:
                continue
            x = [_time_key(r.session) for r in rows]
            s = [getattr(r, q) for r in rows]
            mean = np.array([v.mean for v in s])
            err = np.array([[v.mean - v.hdi_low for v in s], [v.hdi_high - v.mean for v in s]])
            label = "posterior mean, 95 % HDI" + (f" ({src})" if len(sources) > 1 else "")
            ax.errorbar(x, mean, yerr=err.reshape(2, -1), fmt="o-", capsize=3, label=label)
            drawn = True
        if drawn and q == "Pi_d":
            ax.legend(loc="best", fontsize="small")
        ax.set_ylabel(f"{q} (dimensionless)")
        ax.grid(alpha=0.3)
    axes[0].set_title(f"{hist.subject} {hist.muscle}{side}")
    axes[-1].set_xlabel("session")
    fig.autofmt_xdate()
    return fig
