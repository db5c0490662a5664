r"""Figure of one tap's posterior: the data in its predictive band, residuals, residual ACF.

One row per tap (:func:`plot_taps`), three panels:

* the window's acceleration [m/s^2] against time from the tap's onset [ms], with the
  posterior predictive median and its 95 % band (replicates of the tap's chosen model,
  its noise model included);
* the residuals :math:`y - \bar\mu` (data minus the posterior mean signal, the median
  of the replicates' means) with the 95 % band of the noise alone;
* the autocorrelation of the prewhitened residuals (innovations at the posterior mean
  of :math:`\rho`; the residuals themselves for white noise) at lags 1-40 with the 95 %
  band of white noise, :math:`\pm 1.96/\sqrt N`, titled with the Ljung-Box and
  posterior predictive p-values, the tap model and the QC flags.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .tap import TapResult
from .tap_linear import innovations

__all__ = ["plot_taps"]

#: Lags of the residual autocorrelation panel.
ACF_LAGS = 40


def _acf(x: np.ndarray, lags: int) -> np.ndarray:
    x = x - x.mean()
    den = float(x @ x)
    return np.array([float(x[:-k] @ x[k:]) / den for k in range(1, lags + 1)])


def plot_taps(results: Sequence[TapResult], labels: Sequence[str] | None = None):
    """The tap figure (module docstring), one row per result.

    Parameters
    ----------
    results : sequence of TapResult
        Results with a ``posterior_predictive`` group (``analyze_tap(...,
        predictive=True)``).
    labels : sequence of str, optional
        Row titles (default: each result's source).

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ValueError
        If a result has no posterior predictive draws.
    """
    from ..plots import new_figure

    rows = len(results)
    if rows == 0:
        raise ValueError("nothing to plot")
    fig = new_figure(width_in=13.0, height_in=3.2 * rows)
    axes = fig.subplots(rows, 3, squeeze=False, gridspec_kw={"width_ratios": [2.2, 2.2, 1.2]})
    for i, res in enumerate(results):
        idata = res.idata
        if "posterior_predictive" not in idata.groups():
            raise ValueError("the tap result has no predictive draws; use predictive=True")
        y = np.asarray(idata.observed_data["acceleration_m_s2"])
        t_ms = 1e3 * (
            float(idata.posterior.attrs["window_start_s"])
            + np.asarray(idata.constant_data["time_s"])
        )
        rep = np.asarray(idata.posterior_predictive["acceleration_m_s2"]).reshape(-1, y.size)
        lo, med, hi = np.percentile(rep, [2.5, 50, 97.5], axis=0)
        resid = y - med
        post = idata.posterior
        rho = float(np.mean(post["rho_noise"])) if "rho_noise" in post else 0.0
        sigma = float(np.mean(post["sigma_m_s2"]))
        label = (labels[i] if labels else None) or res.source or f"tap {i + 1}"
        ax = axes[i, 0]
        ax.fill_between(t_ms, lo, hi, color="C0", alpha=0.3, lw=0, label="95 % predictive")
        ax.plot(t_ms, y, color="k", lw=0.6, label="data")
        ax.plot(t_ms, med, color="C0", lw=0.9, label="predictive median")
        ax.set(xlabel="time from tap onset [ms]", ylabel="acceleration [m/s²]", title=label)
        ax.legend(loc="upper right", fontsize=7)
        ax = axes[i, 1]
        ax.axhspan(-1.96 * sigma, 1.96 * sigma, color="C0", alpha=0.2, lw=0, label="95 % noise")
        ax.plot(t_ms, resid, color="k", lw=0.5)
        ax.axhline(0.0, color="C0", lw=0.8)
        ax.set(
            xlabel="time from tap onset [ms]",
            ylabel="residual [m/s²]",
            title=f"residuals ({res.tap_model})",
        )
        ax.title.set_fontsize(8)
        ax.legend(loc="upper right", fontsize=7)
        ax = axes[i, 2]
        acf = _acf(innovations(resid, rho), ACF_LAGS)
        band = 1.96 / math.sqrt(y.size)
        ax.axhspan(-band, band, color="C0", alpha=0.2, lw=0)
        ax.vlines(np.arange(1, ACF_LAGS + 1), 0.0, acf, color="k", lw=1.2)
        ax.axhline(0.0, color="k", lw=0.6)
        chk = res.checks
        title = "residual ACF"
        if chk is not None:
            ppp = "n/a" if chk.ppp is None else f"{chk.ppp:.2f}"
            title = f"ACF: Ljung-Box p={chk.ljung_box_p:.2g}, ppp={ppp}"
            if chk.flags:
                title += "\nQC: " + ", ".join(chk.flags)
        ax.set(xlabel="lag [samples]", ylabel="autocorrelation", title=title)
        ax.title.set_fontsize(8)
    return fig
