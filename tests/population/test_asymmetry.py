"""Left against Right: the symmetry index, its interval, the population and the band."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from bayesmuscle.errors import InputError
from bayesmuscle.inference.sampling import Summary
from bayesmuscle.population.asymmetry import (
    SI_DEFINITION,
    asymmetry,
    flag_band,
    symmetry_index_draws,
)

#: SI posterior mean vs the plug-in value with tiny sds [%].
SI_ATOL = 0.01
#: Coverage band of the subjects' 95 % SI intervals over simulated subjects.
COVERAGE = (0.93, 0.97)


def _sides(n=12, si_true=None, sd=0.1, rng=0):
    gen = np.random.default_rng(rng)
    si_true = gen.normal(3.0, 4.0, n) if si_true is None else np.asarray(si_true, float)
    mean = gen.normal(15.0, 2.0, n)
    left, right = mean * (1 + si_true / 200), mean * (1 - si_true / 200)
    rows = []
    for i in range(n):
        for side, v in (("Left", left[i]), ("Right", right[i])):
            rows.append(
                {
                    "subject": f"S{i:02d}",
                    "object": "Lumbar",
                    "location": "Central",
                    "state": "Relaxed",
                    "pattern": "TLB Prone L2",
                    "side": side,
                    "date": "2026-03-01",
                    "F_hz_posterior_mean": v + sd * gen.standard_normal(),
                    "F_hz_posterior_sd": sd,
                }
            )
    return pd.DataFrame(rows), si_true


def test_symmetry_index_definition():
    si = symmetry_index_draws([11.0], [1e-9], [9.0], [1e-9], n_draws=100, rng=0)
    assert si.shape == (100, 1)
    assert np.allclose(si, 200 * (11 - 9) / (11 + 9))
    assert "(L - R) / ((L + R) / 2)" in SI_DEFINITION


def test_band_flags():
    assert flag_band(Summary(2, 1, -3, 7), 10) == "within"
    assert flag_band(Summary(14, 1, 11, 17), 10) == "outside"
    assert flag_band(Summary(-14, 1, -17, -11), 10) == "outside"
    assert flag_band(Summary(9, 1, 6, 12), 10) == "uncertain"
    assert flag_band(Summary(9, 1, 6, 12), 15) == "within"


def test_subjects_and_population():
    cond, si_true = _sides(n=12, sd=1e-6)
    res = asymmetry(cond, band_percent=5.0, rng=1)
    (row,) = res.rows
    got = np.array([s.si.mean for s in row.subjects])
    left = cond[cond.side == "Left"]["F_hz_posterior_mean"].to_numpy()
    right = cond[cond.side == "Right"]["F_hz_posterior_mean"].to_numpy()
    assert np.allclose(got, 200 * (left - right) / (left + right), atol=SI_ATOL)
    for s, true in zip(row.subjects, si_true, strict=True):
        assert s.flag == ("within" if abs(true) < 5 else "outside")
    pop = row.population.mean_summary()
    assert pop.hdi_low < row.classical.mean < pop.hdi_high
    d = json.loads(json.dumps(res.to_dict()))[0]
    assert d["definition"] == SI_DEFINITION and d["band_percent"] == 5.0
    assert set(d["population_si"]) == {"mean", "sd", "hdi95"}
    assert sum(d["flags"].values()) == 12
    assert set(d["subjects"][0]) >= {"subject", "si", "p_outside_band", "flag", "shrunken"}


def test_subject_interval_coverage():
    """Each subject's 95 % SI interval covers its true SI about 95 % of the time."""
    cond, _ = _sides(n=400, si_true=np.zeros(400) + 4.0, sd=0.3, rng=4)
    (row,) = asymmetry(cond, rng=2, n_draws=2000).rows
    hits = np.mean([s.si.hdi_low <= 4.0 <= s.si.hdi_high for s in row.subjects])
    assert COVERAGE[0] <= hits <= COVERAGE[1]


def test_only_sites_with_both_sides():
    cond, _ = _sides(n=6)
    cond = cond[~((cond.subject == "S00") & (cond.side == "Right"))]
    (row,) = asymmetry(cond, rng=0).rows
    assert len(row.subjects) == 5
    few = cond[cond.subject.isin(["S01", "S02", "S03"])]
    res = asymmetry(few, rng=0)
    assert res.rows == () and "fewer than 4" in res.skipped[0]["reason"]


def test_bad_band_and_quantity():
    cond, _ = _sides(n=5)
    with pytest.raises(InputError, match="positive percentage"):
        asymmetry(cond, band_percent=0)
    with pytest.raises(InputError, match="no per-condition posterior of Pi_T"):
        asymmetry(cond, quantities=["Pi_T"])
