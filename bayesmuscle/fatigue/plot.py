r"""Figures of a fatigue fit.

Why a module of its own: drawing needs matplotlib (imported lazily through
:mod:`bayesmuscle.plots`), the fit does not; the figure reads only the result's
``idata``, so it can also draw a stored or reloaded result.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .posterior import FatigueResult
    from .trend import TrendResult

__all__ = ["plot_fatigue_fit", "plot_trend"]


def plot_fatigue_fit(result: FatigueResult, *, level: float = 0.9):
    r"""Posterior predictive figure: the capacity, the probe series and the endurance.

    Left: the posterior median of :math:`c(t)` with its central ``level`` credible
    band, maximal-effort intervals shaded (darker for higher effort). Middle: the
    probes (``probe_Pi_T`` with ``±1 Pi_T_sd`` error bars), the band of
    :math:`\Pi_{T,max} c(t)` and the posterior predictive band of a repeated probe
    (which adds the probe's error). Right (with endurance trials only): the trials
    against the band of :math:`b_0 u^{b_1}`, log-log.

    Parameters
    ----------
    result : FatigueResult
    level : float, default 0.9
        Probability of the central credible bands.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from ..plots import new_figure

    if not 0.0 < level < 1.0:
        raise ValueError("level must lie in (0, 1)")
    q = (0.5 - level / 2.0, 0.5, 0.5 + level / 2.0)
    post, const = result.idata.posterior, result.idata.constant_data
    obs, ppc = result.idata.observed_data, result.idata.posterior_predictive
    grid = np.asarray(post["time_grid_s"].values)
    c = np.asarray(post["c"].values).reshape(-1, grid.size)
    pi_max = np.asarray(post["Pi_T_max"].values).ravel()
    t = np.asarray(const["time_s"].values)
    u = np.asarray(const["activation"].values)
    has_e = "endurance_s" in obs
    fig = new_figure(width_in=15.0 if has_e else 10.5, height_in=4.2)
    axes = fig.subplots(1, 3 if has_e else 2)
    ax_c, ax_p = axes[0], axes[1]
    t_min = grid / 60.0
    for ax in (ax_c, ax_p):
        for i in range(t.size - 1):
            if u[i] > 0:
                ax.axvspan(
                    t[i] / 60, t[i + 1] / 60, color="tab:red", alpha=0.08 + 0.17 * u[i], lw=0
                )
    lo, med, hi = np.quantile(c, q, axis=0)
    ax_c.fill_between(
        t_min, lo, hi, color="tab:blue", alpha=0.3, label=f"{100 * level:.0f} % credible band"
    )
    ax_c.plot(t_min, med, color="tab:blue", lw=1.8, label="posterior median")
    ax_c.set_xlabel("time [min]")
    ax_c.set_ylabel("capacity c")
    ax_c.set_ylim(0.0, 1.05)
    ax_c.set_title("Capacity c(t) (shaded: effort)")
    ax_c.grid(True, alpha=0.3)
    ax_c.legend(loc="lower right")
    band = pi_max[:, None] * c
    lo, med, hi = np.quantile(band, q, axis=0)
    ax_p.fill_between(
        t_min, lo, hi, color="tab:blue", alpha=0.3, label=f"Π_T,max c(t), {100 * level:.0f} %"
    )
    ax_p.plot(t_min, med, color="tab:blue", lw=1.8)
    rep = np.asarray(ppc["probe_Pi_T"].values).reshape(-1, t.size)
    r_lo, r_hi = np.quantile(rep, (q[0], q[2]), axis=0)
    ax_p.fill_between(
        t / 60,
        r_lo,
        r_hi,
        color="tab:gray",
        alpha=0.25,
        label=f"repeated probe, {100 * level:.0f} %",
    )
    ax_p.errorbar(
        t / 60,
        np.asarray(obs["probe_Pi_T"].values),
        yerr=np.asarray(const["Pi_T_sd"].values),
        fmt="o",
        color="k",
        ms=4,
        capsize=2,
        label="probes (± 1 sd)",
    )
    ax_p.set_xlabel("time [min]")
    ax_p.set_ylabel("Π_T")
    ax_p.set_title("Probe series and posterior predictive")
    ax_p.grid(True, alpha=0.3)
    ax_p.legend(loc="lower right")
    if has_e:
        ax_e = axes[2]
        load = np.asarray(const["relative_load"].values)
        et = np.asarray(obs["endurance_s"].values)
        uu = np.linspace(max(0.05, 0.8 * load.min()), min(0.95, 1.1 * load.max()), 100)
        b0 = np.asarray(post["b0_s"].values).ravel()
        b1 = np.asarray(post["b1"].values).ravel()
        curve = b0[:, None] * uu[None, :] ** b1[:, None]
        lo, med, hi = np.quantile(curve, q, axis=0)
        ax_e.fill_between(
            uu, lo, hi, color="tab:green", alpha=0.3, label=f"b0 u^b1, {100 * level:.0f} %"
        )
        ax_e.plot(uu, med, color="tab:green", lw=1.8)
        ax_e.plot(load, et, "ko", ms=5, label="trials")
        ax_e.set_xscale("log")
        ax_e.set_yscale("log")
        ax_e.set_xlabel("relative load u")
        ax_e.set_ylabel("endurance time [s]")
        ax_e.set_title("Endurance function")
        ax_e.grid(True, which="both", alpha=0.3)
        ax_e.legend(loc="upper right")
    return fig


def plot_trend(result: TrendResult):
    """The trend of a quantity over sessions: observations, filtered and smoothed bands, forecast.

    Parameters
    ----------
    result : TrendResult
        From :func:`bayesmuscle.fatigue.trend.fit_trend`.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from ..plots import new_figure

    fig = new_figure(width_in=9.0, height_in=4.2)
    ax = fig.subplots()
    t = result.t_days
    obs = np.exp(result.y)
    ax.errorbar(
        t,
        obs,
        yerr=obs * result.y_sd,
        fmt="o",
        color="k",
        ms=4,
        capsize=2,
        label="sessions (± 1 sd)",
    )
    fm, flo, fhi = result.band("filtered")
    sm, slo, shi = result.band("smoothed")
    ax.plot(t, fm, color="tab:orange", lw=1.2, ls="--", label="filtered")
    ax.fill_between(t, flo, fhi, color="tab:orange", alpha=0.15)
    ax.plot(t, sm, color="tab:blue", lw=1.8, label="smoothed, 95 % band")
    ax.fill_between(t, slo, shi, color="tab:blue", alpha=0.25)
    fd = t[-1] + result.forecast_days
    z = 1.959963984540054
    ax.plot(fd, np.exp(result.forecast_mean), color="tab:green", lw=1.5, label="forecast")
    ax.fill_between(
        fd,
        np.exp(result.forecast_mean - z * result.forecast_sd),
        np.exp(result.forecast_mean + z * result.forecast_sd),
        color="tab:green",
        alpha=0.15,
    )
    ax.axhline(np.exp(result.baseline_mean), color="gray", lw=1, ls=":", label="baseline")
    ax.set_xlabel(f"days since {result.t0:%Y-%m-%d}")
    ax.set_ylabel(result.quantity)
    ax.set_title(result.message, fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return fig
