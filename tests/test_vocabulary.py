"""One name per quantity: the summary columns, the state words, the former names."""

from __future__ import annotations

import math

import numpy as np
import pytest
import xarray as xr

from bayesmuscle import vocabulary as vocab
from bayesmuscle.inference.sampling import Summary
from tests.inference.helpers import small_state_result


def test_flatten_summaries_takes_summaries_and_json_alike():
    s = Summary(1.0, 0.5, 0.2, 1.8)
    as_json = {"mean": 1.0, "sd": 0.5, "hdi95": [0.2, 1.8]}
    want = {"x_mean": 1.0, "x_sd": 0.5, "x_hdi95_low": 0.2, "x_hdi95_high": 1.8}
    assert vocab.flatten_summaries({"x": s}, ("x",)) == want
    assert vocab.flatten_summaries({"x": as_json}, ("x",)) == want
    assert list(want) == vocab.summary_columns("x")


def test_flatten_summaries_follows_paths_and_fills_missing():
    d = {"relaxed": {"f_hz": {"mean": 15.0, "sd": 1.0, "hdi95": [13.0, None]}}}
    row = vocab.flatten_summaries(d, missing=math.nan)
    assert row["f0_hz_mean"] == 15.0 and math.isnan(row["f0_hz_hdi95_high"])
    assert math.isnan(row["Pi_T_mean"]) and math.isnan(row["f_hz_sd"])  # absent: missing
    assert list(row) == [
        c for prefix, _ in vocab.STATE_SUMMARY_COLUMNS for c in vocab.summary_columns(prefix)
    ]
    assert vocab.flatten_summaries({}, ("x",))["x_mean"] is None  # the default: None


def test_the_store_csv_and_the_batch_table_name_summaries_alike():
    from bayesmuscle.batch import RESULT_COLUMNS
    from bayesmuscle.store import STORE_CSV_COLUMNS

    summary = [c for p, _ in vocab.STATE_SUMMARY_COLUMNS for c in vocab.summary_columns(p)]
    assert set(summary) <= set(RESULT_COLUMNS) and set(summary) <= set(STORE_CSV_COLUMNS)
    for gone in ("f_0_hz_mean", "f_hz_relaxed_mean", "beta_relaxed_mean", "beta_tensed_mean"):
        assert gone not in RESULT_COLUMNS and gone not in STORE_CSV_COLUMNS


def test_former_variable_names_are_read():
    post = xr.Dataset({"f_0": (("chain", "draw"), np.ones((1, 3))), "beta_0": 1.0})
    new = vocab.rename_variables(post)
    assert "f0_hz" in new and "f_0" not in new and "beta_0" in new
    assert vocab.rename_variables(new) is new  # nothing to rename
    assert vocab.canonical_variable("f") == "f_hz"
    assert vocab.variable_spellings("f0_hz") == ("f0_hz", "f_0")


def test_the_state_sets_are_one_vocabulary():
    from bayesmuscle.batch import STATES as batch_states
    from bayesmuscle.fatigue.probes import PROBE_MANIFEST_STATES
    from bayesmuscle.store import STATES as store_states

    assert batch_states == vocab.MULTISCAN_STATES == ("relaxed", "tensed")
    assert store_states == vocab.STORED_STATES == ("relaxed", "tensed", "probe")
    assert PROBE_MANIFEST_STATES == vocab.PROBE_MANIFEST_STATES == ("relaxed", "probe")


def test_former_names_of_the_colliding_names_still_import():
    from bayesmuscle import batch, recording, store
    from bayesmuscle.fatigue import posterior, probes

    assert batch.read_manifest is batch.read_batch_manifest
    assert batch.MANIFEST_COLUMNS is batch.BATCH_MANIFEST_COLUMNS
    assert probes.read_manifest is probes.read_probe_manifest is posterior.read_manifest
    assert probes.MANIFEST_COLUMNS is probes.PROBE_MANIFEST_COLUMNS
    assert store.EXPORT_COLUMNS is store.STORE_CSV_COLUMNS
    assert recording.EXPORT_COLUMNS is recording.DEVICE_EXPORT_COLUMNS
    assert batch.BATCH_MANIFEST_COLUMNS != probes.PROBE_MANIFEST_COLUMNS


@pytest.mark.parametrize("old", ["f_0", "f"])
def test_a_state_result_answers_to_the_former_names(old):
    res = small_state_result()
    np.testing.assert_array_equal(res.draws(old), res.draws(vocab.canonical_variable(old)))


def test_a_posterior_file_with_the_former_names_loads_with_the_new(tmp_path):
    from bayesmuscle.inference.sampling import load_netcdf, save_netcdf
    from bayesmuscle.inference.state import load_state_result, save_state_result

    res = small_state_result()
    path = save_state_result(res, tmp_path / "new.nc")
    idata = load_netcdf(path)
    idata.posterior = idata.posterior.rename({"f0_hz": "f_0", "f_hz": "f"})  # as written before
    old = save_netcdf(idata, tmp_path / "old.nc")
    back = load_state_result(old)
    assert "f0_hz" in back.idata.posterior and "f_0" not in back.idata.posterior
    np.testing.assert_allclose(back.draws("f0_hz"), res.draws("f0_hz"))
