"""Saving a filter run: the loaded run equals the saved one; tables of a run."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from bayesmuscle.errors import InputError
from bayesmuscle.filtering import (
    FilterResult,
    Tracks,
    filter_tap,
    load_filter_result,
    save_filter_result,
)


def assert_same(a, b):
    """Field by field equality of (nested) NamedTuples holding arrays (NaN equal NaN)."""
    if isinstance(a, tuple) and hasattr(a, "_fields"):
        assert type(a) is type(b)
        for name in a._fields:
            assert_same(getattr(a, name), getattr(b, name))
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b)
    elif isinstance(a, float):
        assert a == b or (np.isnan(a) and np.isnan(b))
    else:
        assert a == b


@pytest.fixture(scope="module")
def run(rec) -> FilterResult:
    return filter_tap(rec)


def test_a_saved_run_loads_equal(run, tmp_path):
    path = save_filter_result(run, tmp_path / "run.nc")
    back = load_filter_result(path)
    assert_same(run, back)
    assert back.noise_fit is not None  # the fitted noise travels too
    assert_same(pickle.loads(pickle.dumps(back)), run)


def test_a_run_with_given_noise_and_notes_loads_equal(rec, tmp_path):
    res = filter_tap(rec, noise=filter_tap(rec).noise)._replace(notes=("cut",))
    assert res.noise_fit is None
    assert_same(load_filter_result(save_filter_result(res, tmp_path / "b.nc")), res)


def test_loading_another_file_is_refused(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        load_filter_result(tmp_path / "missing.nc")
    (tmp_path / "text.nc").write_text("time_s,acceleration_m_s2\n")
    with pytest.raises(InputError, match="not a readable netCDF"):
        load_filter_result(tmp_path / "text.nc")
    import xarray as xr

    xr.Dataset({"x": ("a", [1.0])}).to_netcdf(tmp_path / "other.nc", engine="h5netcdf")
    with pytest.raises(InputError, match="not a filter run"):
        load_filter_result(tmp_path / "other.nc")


def test_summary_and_tracks_tables(run):
    s = run.summary()
    assert list(s.index) == ["n", "beta", "f_hz"] and list(s.columns) == ["mean", "sd"]
    assert s.loc["f_hz", "mean"] == run.f_hz.mean and s.loc["n", "sd"] == run.n.sd
    frame = run.to_frame()
    assert list(frame.columns) == ["time_s", *Tracks._fields]
    np.testing.assert_array_equal(frame["time_s"], run.time_s)
    np.testing.assert_array_equal(frame["n_sd"], run.smoothed.n_sd)
    assert list(run.filtered.to_frame().columns) == list(Tracks._fields)
