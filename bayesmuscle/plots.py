"""Figures of the model: the universal curve (Fig. 8) and the tension surface (Fig. 9).

Every function returns a :class:`matplotlib.figure.Figure` built with the object
API (no global pyplot state), so it works in notebooks, scripts and servers alike;
save it with ``fig.savefig(path)``. Figures of results (posteriors, filters,
fatigue) live next to the results that they draw.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure

from .model import tension_surface, universal_curve

__all__ = ["new_figure", "plot_tension_surface", "plot_universal_curve", "show_in_notebooks"]


def new_figure(*, width_in: float = 6.4, height_in: float = 4.2) -> Figure:
    """A figure without pyplot state (``Figure`` with a constrained layout).

    In a Jupyter kernel the figure also displays as an image when it is a cell's
    value (:func:`show_in_notebooks`).
    """
    show_in_notebooks()
    return Figure(figsize=(width_in, height_in), layout="constrained")


def show_in_notebooks() -> bool:
    """Let Jupyter draw figures that were built without pyplot.

    IPython registers its image formatter for :class:`~matplotlib.figure.Figure` only
    when pyplot activates the inline backend, so a figure built with the object API
    would show as ``<Figure size ...>`` text. This registers the PNG formatter on the
    running kernel (once; nothing happens outside IPython, and IPython is never
    imported here).

    Returns
    -------
    bool
        Whether a kernel's display formatter is now set to draw figures.
    """
    ipython = sys.modules.get("IPython")
    if ipython is None:
        return False
    shell = ipython.get_ipython()
    if shell is None or not hasattr(shell, "display_formatter"):
        return False
    png = shell.display_formatter.formatters.get("image/png")
    if png is None:
        return False
    if Figure not in png.type_printers:
        from IPython.core.pylabtools import select_figure_formats

        select_figure_formats(shell, {"png"})
    return True


def plot_universal_curve(
    beta_0: Sequence[float] = (0.5, 1.0, 1.6),
    *,
    x_min: float = 0.3,
    x_max: float = 1.0,
) -> Figure:
    """The universal curve ``Pi_T(x)``, ``x = beta / beta_0`` (paper Fig. 8).

    Draws the paper's small-beta curve :math:`1/x^2 - 1` (eq. 20) and the exact
    curves for the given relaxed decrements (docs/physics.md section 2), which show how
    far the approximation is off for real relaxed muscle (``beta_0 ~ 1-1.6``).

    Parameters
    ----------
    beta_0 : sequence of float
        Relaxed decrements for the exact curves (dimensionless).
    x_min, x_max : float
        Range of the decrement ratio.

    Returns
    -------
    matplotlib.figure.Figure
    """
    if not 0 < x_min < x_max:
        raise ValueError("need 0 < x_min < x_max")
    x = np.linspace(x_min, x_max, 400)
    paper = np.asarray(universal_curve(x, method="paper"))
    fig = new_figure(width_in=10.0, height_in=4.2)
    ax, ax_err = fig.subplots(1, 2)
    ax.plot(x, paper, "k--", lw=2, label="paper, eq. (20): 1/x² − 1")
    for b0 in beta_0:
        exact = np.asarray(universal_curve(x, beta_0=b0))
        (line,) = ax.plot(x, exact, lw=1.6, label=f"exact, β₀ = {b0:g}")
        inside = paper > 0.05
        ax_err.plot(
            x[inside],
            100 * (paper[inside] - exact[inside]) / exact[inside],
            color=line.get_color(),
            lw=1.6,
            label=f"β₀ = {b0:g}",
        )
    ax.set_xlabel("x = β / β₀")
    ax.set_ylabel("Π_T")
    ax.set_title("Universal curve Π_T(x) (Fig. 8)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax_err.set_xlabel("x = β / β₀")
    ax_err.set_ylabel("paper − exact [% of exact]")
    ax_err.set_title("Error of the small-β form (erratum E4)")
    ax_err.grid(True, alpha=0.3)
    ax_err.legend()
    return fig


def plot_tension_surface(
    Pi_T: float = 6.0,
    *,
    k_range_n_m2: tuple[float, float] = (1.0e3, 2.0e4),
    L_range_m: tuple[float, float] = (0.05, 0.30),
    n_grid: int = 40,
) -> Figure:
    r"""The surface of active tension ``T(k, L)`` at fixed ``Pi_T`` (paper Fig. 9).

    :math:`T = \Pi_T k L^2 / \pi^2` (eq. 17): a longer fibre needs a stiffer layer
    (or more tension) for the same state.

    Parameters
    ----------
    Pi_T : float, default 6
        Tension complex (dimensionless).
    k_range_n_m2 : (float, float)
        Range of the layer stiffness ``k`` [N m^-2].
    L_range_m : (float, float)
        Range of the effective fibre length ``L`` [m].
    n_grid : int
        Grid points per axis.

    Returns
    -------
    matplotlib.figure.Figure
    """
    k = np.linspace(*k_range_n_m2, n_grid)
    L = np.linspace(*L_range_m, n_grid)
    K, LL = np.meshgrid(k, L)
    T = tension_surface(K, LL, Pi_T)
    fig = new_figure(width_in=6.4, height_in=5.0)
    ax = fig.add_subplot(projection="3d")
    ax.plot_surface(K / 1e3, LL * 100, T, cmap="viridis", linewidth=0, antialiased=True)
    ax.set_xlabel("k [kN/m²]")
    ax.set_ylabel("L [cm]")
    ax.set_zlabel("T [N]")
    ax.set_title(f"Active tension T(k, L) at Π_T = {Pi_T:g} (Fig. 9)")
    return fig
