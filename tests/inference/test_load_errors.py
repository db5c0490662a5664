"""The load_* functions name the file and the problem when given the wrong file."""

from __future__ import annotations

import numpy as np
import pytest

from bayesmuscle.errors import InputError
from bayesmuscle.inference.sampling import arviz, load_netcdf, save_netcdf
from bayesmuscle.inference.state import load_state_result
from bayesmuscle.inference.tap import load_tap_result

LOADERS = [load_netcdf, load_tap_result, load_state_result]


def _idata(attrs):
    az = arviz()
    idata = az.from_dict(posterior={"x": np.zeros((2, 10))})
    idata.posterior.attrs.update(attrs)
    return idata


@pytest.mark.parametrize("load", LOADERS, ids=lambda f: f.__name__)
def test_missing_file(load, tmp_path):
    with pytest.raises(InputError, match="no such file") as err:
        load(tmp_path / "absent.nc")
    assert "absent.nc" in str(err.value)


@pytest.mark.parametrize("load", LOADERS, ids=lambda f: f.__name__)
def test_not_netcdf(load, tmp_path):
    bad = tmp_path / "taps.csv"
    bad.write_text("time_s,acceleration_m_s2\n0,1\n")
    with pytest.raises(InputError, match="not a readable netCDF") as err:
        load(bad)
    assert "taps.csv" in str(err.value)


def test_a_state_result_is_not_a_tap_result(tmp_path):
    path = save_netcdf(_idata({"model": "joint"}), tmp_path / "state.nc")
    with pytest.raises(InputError, match="not a one-tap result"):
        load_tap_result(path)


def test_a_tap_result_is_not_a_state_result(tmp_path):
    path = save_netcdf(_idata({"model": "bayesmuscle.inference.tap"}), tmp_path / "tap.nc")
    with pytest.raises(InputError, match="not a muscle-state result"):
        load_state_result(path)


def test_no_posterior_group(tmp_path):
    az = arviz()
    idata = az.from_dict(observed_data={"y": np.zeros(3)})
    path = tmp_path / "obs.nc"
    idata.to_netcdf(str(path))
    with pytest.raises(InputError, match="no posterior group"):
        load_netcdf(path)
