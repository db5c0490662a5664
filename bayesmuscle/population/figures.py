"""Figures of a study: forest plots, per-condition posterior densities, the cohort overview.

Every figure is built with :func:`bayesmuscle.plots.new_figure` (no pyplot state),
takes its axis labels from :func:`~bayesmuscle.population.quantities.axis_label`
(symbol and unit) and draws 95 % intervals: highest-density intervals of posteriors
(HDI), the classical t interval where it is shown next to them (CI).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ..inference.sampling import summarize
from ..plots import new_figure
from .asymmetry import AsymmetryRow
from .cohort import PopulationEffects, PopulationRow
from .hierarchical import PopulationFit
from .quantities import axis_label, quantity

__all__ = ["BAND_LABEL", "forest_plot", "plot_cohort_overview", "plot_condition_densities"]

#: How every figure names its intervals.
BAND_LABEL = "95 % HDI"
_POP_COLOR = "C3"
_SUBJECT_COLOR = "C0"
_RAW_COLOR = "0.55"


def _row_title(keys: Mapping[str, Any]) -> str:
    ref = keys.get("reference_pattern") or keys.get("reference_state") or ""
    load = keys.get("loaded_pattern") or keys.get("loaded_state") or ""
    site = keys.get("pattern") or keys.get("state") or ""
    side = f" ({keys['side']})" if keys.get("side") else ""
    return f"{ref} → {load}{side}" if ref or load else f"{site}{side}"


def _resolve(result, what: str | None):
    """``(fit, quantity, what, title, null, band, classical)`` of a fit or a row."""
    if isinstance(result, PopulationRow):
        return (
            result.change,
            result.quantity,
            what or "change",
            _row_title(result.keys),
            0.0,
            None,
            result.classical,
        )
    if isinstance(result, AsymmetryRow):
        return (
            result.population,
            result.quantity,
            "asymmetry",
            _row_title(result.keys),
            0.0,
            result.band_percent,
            result.classical,
        )
    if isinstance(result, PopulationFit):
        return result, None, what or "change", "", 0.0, None, None
    raise TypeError("forest_plot takes a PopulationFit, PopulationRow or AsymmetryRow")


def forest_plot(
    result: PopulationFit | PopulationRow | AsymmetryRow,
    *,
    quantity_name: str | None = None,
    what: str | None = None,
    title: str | None = None,
    sort: bool = True,
    show_raw: bool = True,
) -> Figure:
    """Forest plot: each subject's effect with its 95 % HDI and the population diamond.

    Parameters
    ----------
    result : PopulationFit, PopulationRow or AsymmetryRow
        A population effect (rows carry their quantity, title and classical CI).
    quantity_name : str, optional
        Quantity of a bare :class:`PopulationFit` (for the axis label).
    what : {"change", "value", "asymmetry"}, optional
        What the effect is (axis label); rows know it.
    title : str, optional
    sort : bool, default True
        Subjects ordered by their shrunken estimate.
    show_raw : bool, default True
        Also draw each subject's own estimate ± 1.96 sd (grey, before shrinkage).

    Returns
    -------
    matplotlib.figure.Figure
        Subjects: own estimate (grey) and shrunken posterior (blue) with 95 % HDIs;
        bottom: the population mean (diamond spanning its 95 % HDI, shaded band),
        the classical paired 95 % CI where known; the null line at 0 and, for the
        asymmetry, the normal band.
    """
    fit, q, what, auto_title, null, band, classical = _resolve(result, what)
    q = quantity_name or q
    n = fit.n_subjects
    shrunk = [summarize(fit.theta[:, i]) for i in range(n)]
    order = np.argsort([s.mean for s in shrunk]) if sort else np.arange(n)
    fig = new_figure(width_in=6.4, height_in=max(3.4, 2.2 + 0.22 * (n + 3)))
    ax = fig.add_subplot()
    for rank, i in enumerate(order):
        y = n + 2 - rank
        if show_raw:
            half = 1.96 * fit.estimate_sd[i]
            ax.errorbar(
                fit.estimate[i],
                y + 0.2,
                xerr=half,
                fmt="o",
                ms=3,
                mfc="white",
                color=_RAW_COLOR,
                lw=1,
                label="own estimate ± 1.96 sd" if rank == 0 else None,
            )
        s = shrunk[i]
        ax.errorbar(
            s.mean,
            y - 0.1,
            xerr=[[s.mean - s.hdi_low], [s.hdi_high - s.mean]],
            fmt="s",
            ms=4,
            color=_SUBJECT_COLOR,
            lw=1.4,
            label=f"subject, shrunken ({BAND_LABEL})" if rank == 0 else None,
        )
    pop = fit.mean_summary()
    ax.axvspan(pop.hdi_low, pop.hdi_high, color=_POP_COLOR, alpha=0.12, lw=0)
    diamond_y = 0.8
    ax.fill(
        [pop.hdi_low, pop.mean, pop.hdi_high, pop.mean],
        [diamond_y, diamond_y + 0.45, diamond_y, diamond_y - 0.45],
        color=_POP_COLOR,
        label=f"population mean ({BAND_LABEL})",
    )
    ticks = [diamond_y]
    labels = [f"population (n = {n})"]
    if classical is not None:
        ax.errorbar(
            classical.mean,
            -0.2,
            xerr=[[classical.mean - classical.ci95_low], [classical.ci95_high - classical.mean]],
            fmt="D",
            ms=4,
            color="k",
            lw=1.2,
            label="classical paired t (95 % CI)",
        )
        ticks.append(-0.2)
        labels.append("paired t test")
    ax.axvline(null, color="k", lw=0.8, ls=":")
    if band is not None:
        for b in (-band, band):
            ax.axvline(b, color="C2", lw=1, ls="--")
        ax.axvspan(-band, band, color="C2", alpha=0.06, lw=0, label=f"normal band ±{band:g} %")
    ticks += [n + 2 - rank for rank in range(n)]
    labels += [fit.subjects[i] for i in order]
    ax.set_yticks(ticks, labels, fontsize="small")
    ax.set_ylim(-1.0, n + 3)
    ax.set_xlabel(axis_label(q, what) if q else what)
    ax.grid(axis="x", alpha=0.3)
    fig.legend(loc="outside lower center", ncols=2, fontsize="x-small")
    sd = fit.between_sd_summary()
    ax.set_title(
        title
        if title is not None
        else f"{auto_title}\nmean {pop.mean:.3g} [{pop.hdi_low:.3g}, {pop.hdi_high:.3g}], "
        f"between-subject sd {sd.mean:.3g}",
        fontsize="medium",
    )
    return fig


def plot_condition_densities(
    posteriors: Mapping[str, Any],
    quantity_name: str,
    *,
    title: str = "",
) -> Figure:
    """Posterior density of a quantity in each condition, with its 95 % HDI shaded.

    Parameters
    ----------
    posteriors : mapping of str to draws or (mean, sd)
        Condition label (e.g. ``"Prone"``, ``"Sit."``) to posterior draws, or to the
        mean and sd of a normal posterior.
    quantity_name : str
        The quantity (axis label with unit).
    title : str

    Returns
    -------
    matplotlib.figure.Figure
    """
    from scipy import stats

    fig = new_figure(width_in=6.4, height_in=3.6)
    ax = fig.add_subplot()
    for k, (label, post) in enumerate(posteriors.items()):
        arr = np.asarray(post, dtype=float)
        color = f"C{k}"
        if arr.shape == (2,):
            mean, sd = arr
            lo, hi = mean - 1.96 * sd, mean + 1.96 * sd
            x = np.linspace(mean - 4.5 * sd, mean + 4.5 * sd, 300)
            dens = stats.norm.pdf(x, mean, sd)
        else:
            s = summarize(arr)
            mean, lo, hi = s.mean, s.hdi_low, s.hdi_high
            kde = stats.gaussian_kde(arr.ravel())
            lo_x, hi_x = np.quantile(arr, [0.0005, 0.9995])
            x = np.linspace(float(lo_x), float(hi_x), 300)
            dens = kde(x)
        ax.plot(x, dens, color=color, lw=1.6, label=f"{label}: {mean:.3g} [{lo:.3g}, {hi:.3g}]")
        inside = (x >= lo) & (x <= hi)
        ax.fill_between(x[inside], dens[inside], color=color, alpha=0.25, lw=0)
    ax.set_xlabel(axis_label(quantity_name, "value"))
    ax.set_ylabel("posterior density")
    ax.set_title(
        title
        or f"posterior of {quantity(quantity_name).symbol} per condition (shaded: {BAND_LABEL})",
        fontsize="medium",
    )
    ax.legend(fontsize="small")
    ax.grid(alpha=0.3)
    return fig


def plot_cohort_overview(
    effects: PopulationEffects,
    *,
    quantities: Sequence[str] | None = None,
) -> Figure:
    """Every site pair's population effect, one panel per quantity.

    Parameters
    ----------
    effects : PopulationEffects
    quantities : sequence of str, optional
        Panels (default: every quantity in ``effects``).

    Returns
    -------
    matplotlib.figure.Figure
        Per site pair and side: the population mean change with its 95 % HDI (red)
        and the classical paired 95 % CI (black), the null line at 0.
    """
    rows = list(effects.rows)
    if not rows:
        raise ValueError("no population rows to draw")
    qs = list(quantities) if quantities else list(dict.fromkeys(r.quantity for r in rows))
    sites = list(dict.fromkeys(_row_title(r.keys) for r in rows))
    ncols = min(3, len(qs))
    nrows = -(-len(qs) // ncols)
    fig = new_figure(width_in=4.0 * ncols + 1.5, height_in=1.3 + nrows * (0.5 + 0.32 * len(sites)))
    axes = np.atleast_1d(fig.subplots(nrows, ncols, sharey=True, squeeze=False)).ravel()
    for ax, q in zip(axes, qs, strict=False):
        for r in (r for r in rows if r.quantity == q):
            y = len(sites) - sites.index(_row_title(r.keys))
            s = r.change.mean_summary()
            c = r.classical
            ax.errorbar(
                s.mean,
                y + 0.12,
                xerr=[[s.mean - s.hdi_low], [s.hdi_high - s.mean]],
                fmt="o",
                color=_POP_COLOR,
                ms=4,
                lw=1.5,
            )
            ax.errorbar(
                c.mean,
                y - 0.12,
                xerr=[[c.mean - c.ci95_low], [c.ci95_high - c.mean]],
                fmt="D",
                color="k",
                ms=3,
                lw=1,
            )
        ax.axvline(0.0, color="k", lw=0.8, ls=":")
        ax.set_xlabel(axis_label(q, "change"))
        ax.grid(axis="x", alpha=0.3)
    for ax in axes[len(qs) :]:
        ax.set_visible(False)
    axes[0].set_yticks(range(len(sites), 0, -1), sites, fontsize="x-small")
    for ax in axes:  # the shared ticks are labelled on every row's first panel
        ax.tick_params(axis="y", labelsize="x-small")
    axes[0].plot([], [], "o", color=_POP_COLOR, label=f"population mean ({BAND_LABEL})")
    axes[0].plot([], [], "D", color="k", label="classical paired t (95 % CI)")
    fig.legend(loc="outside lower center", ncols=2, fontsize="x-small")
    fig.suptitle(
        f"Cohort overview: population effect per site pair "
        f"({max(r.change.n_subjects for r in rows)} subjects at most)"
    )
    return fig
