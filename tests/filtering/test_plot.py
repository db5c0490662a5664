"""The figure of a filter run."""

from __future__ import annotations

from matplotlib.figure import Figure

from bayesmuscle import ukf
from tests.filtering.helpers import FLOOR


def test_plot_filter_returns_a_figure(fast_rec):
    res = ukf.filter_tap(fast_rec, ukf.UKFNoise(FLOOR, FLOOR, fast_rec.truth.noise_sd_m_s2))
    fig = ukf.plot_filter(res, fast_rec)
    assert isinstance(fig, Figure)
    assert len(fig.axes) >= 2
