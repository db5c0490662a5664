"""Figures of a study: they draw, carry units and 95 % bands."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from bayesmuscle.population import fit_population, population_effects
from bayesmuscle.population.asymmetry import asymmetry
from bayesmuscle.population.figures import (
    BAND_LABEL,
    forest_plot,
    plot_cohort_overview,
    plot_condition_densities,
)
from bayesmuscle.population.quantities import axis_label


def _conditions(n=8):
    gen = np.random.default_rng(0)
    rows = []
    for i in range(n):
        for side in ("Left", "Right"):
            ref = gen.normal(15, 2)
            for pattern, v in (("Prone", ref), ("Sit.", ref + gen.normal(6, 2))):
                rows.append(
                    {
                        "subject": f"S{i}",
                        "object": "Lumbar",
                        "location": "Central",
                        "side": side,
                        "state": "Relaxed",
                        "pattern": pattern,
                        "date": "2026-03-01",
                        "F_hz_posterior_mean": v,
                        "F_hz_posterior_sd": 0.1,
                        "S_n_per_m_posterior_mean": 20 * v,
                        "S_n_per_m_posterior_sd": 2.0,
                    }
                )
    return pd.DataFrame(rows)


def _legend_texts(fig):
    return [t.get_text() for leg in fig.legends for t in leg.get_texts()]


def test_forest_plot_of_a_row():
    eff = population_effects(_conditions(), reference="Prone", loaded="Sit.", rng=0)
    fig = forest_plot(eff.rows[0])
    ax = fig.axes[0]
    assert ax.get_xlabel() == "ΔF [Hz]"
    texts = _legend_texts(fig)
    assert any(BAND_LABEL in t for t in texts)
    assert any("paired t" in t for t in texts)
    labels = [t.get_text() for t in ax.get_yticklabels()]
    assert "population (n = 8)" in labels and "S3" in labels
    assert "Prone → Sit. (Left)" in ax.get_title()


def test_forest_plot_of_asymmetry_and_of_a_bare_fit():
    (row, *_) = asymmetry(_conditions(), rng=0).rows
    fig = forest_plot(row)
    assert fig.axes[0].get_xlabel().endswith("[%]")
    assert any("normal band ±10 %" in t for t in _legend_texts(fig))
    fit = fit_population([1.0, 2.0, 1.5, 3.0, 2.5], [0.2] * 5, rng=0)
    fig = forest_plot(fit, quantity_name="S_n_per_m", what="change")
    assert fig.axes[0].get_xlabel() == "ΔS [N/m]"
    with pytest.raises(TypeError):
        forest_plot("not a result")


def test_condition_densities_and_overview():
    fig = plot_condition_densities(
        {"Prone": (15.0, 0.3), "Sit.": np.random.default_rng(0).normal(21.0, 0.4, 2000)}, "F_hz"
    )
    ax = fig.axes[0]
    assert ax.get_xlabel() == "F [Hz]"
    assert BAND_LABEL in ax.get_title()
    assert len(ax.get_legend().get_texts()) == 2
    eff = population_effects(_conditions(), reference="Prone", loaded="Sit.", rng=0)
    fig = plot_cohort_overview(eff)
    visible = [a for a in fig.axes if a.get_visible()]
    assert [a.get_xlabel() for a in visible] == ["ΔF [Hz]", "ΔS [N/m]"]
    assert any(BAND_LABEL in t for t in _legend_texts(fig))


def test_axis_labels_are_one_vocabulary():
    assert axis_label("D") == "D (dimensionless)"
    assert axis_label("Pi_T", "change") == "Π_T (dimensionless)"
    assert axis_label("r_alpha", "change") == "r_α − 1 (dimensionless)"
    assert axis_label("R_ms", "change") == "ΔR [ms]"
    assert "ratio" in axis_label("F_hz", "ratio")
    with pytest.raises(ValueError, match="what must be"):
        axis_label("F_hz", "slope")
