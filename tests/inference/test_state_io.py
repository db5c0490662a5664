"""Saving a muscle-state result: the caller's result is left as it was."""

from __future__ import annotations

import numpy as np

from bayesmuscle.inference.state import load_state_result, save_state_result
from tests.inference.helpers import small_state_result


def test_saving_does_not_write_into_the_callers_idata(tmp_path):
    res = small_state_result()
    before = dict(res.idata.posterior.attrs)
    save_state_result(res, tmp_path / "a.nc")
    assert dict(res.idata.posterior.attrs) == before  # no tap_estimates added
    back = load_state_result(tmp_path / "a.nc")
    assert "tap_estimates" in back.idata.posterior.attrs
    assert back.relaxed[0].source == "a.csv" and back.tensed[0].source == "b.csv"
    np.testing.assert_array_equal(back.draws("Pi_T"), res.draws("Pi_T"))


def test_summary_is_a_table_of_the_summaries():
    res = small_state_result()
    s = res.summary()
    assert list(s.index) == list(res.summaries) and s.index.name == "quantity"
    assert list(s.columns) == ["mean", "sd", "hdi95_low", "hdi95_high"]
    want = res.summaries["f0_hz"]
    assert tuple(s.loc["f0_hz"]) == (want.mean, want.sd, want.hdi_low, want.hdi_high)
