"""Saving and loading a filter run (:class:`FilterResult`) as netCDF.

Why a module of its own: the filter need not know the file format, and a script
that only reads saved runs needs nothing else.

The file is one netCDF group (h5netcdf) with one dimension, ``sample``: the
variables ``time_s``, ``prediction_m_s2``, ``prediction_sd_m_s2``, ``nis`` and the
tracks as ``smoothed_<name>`` and ``filtered_<name>`` (``name`` an attribute of
:class:`Tracks`: ``q_m``, ``n_sd``, ``f_hz``, ...). The scalars (the summary
estimates, the noise and its fit, the log-likelihood, divergence and notes) are
one JSON attribute, ``filter_result``. Loading gives back an equal result.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from .._io import atomic_path
from ..errors import InputError
from .types import Estimate, FilterResult, NoiseFit, Tracks, UKFNoise

__all__ = ["load_filter_result", "save_filter_result"]

#: The attribute that marks a file as a filter run and holds its scalars.
_ATTR = "filter_result"
_ARRAYS = ("time_s", "prediction_m_s2", "prediction_sd_m_s2", "nis")
_TRACKS = ("smoothed", "filtered")


def _noise_fit_to_dict(fit: NoiseFit | None) -> dict[str, Any] | None:
    if fit is None:
        return None
    return {**fit._asdict(), "noise": fit.noise.to_dict()}


def save_filter_result(result: FilterResult, path: str | os.PathLike[str]) -> Path:
    """Save a filter run as netCDF, atomically (module docstring).

    Parameters
    ----------
    result : FilterResult
    path : str or path-like

    Returns
    -------
    pathlib.Path
    """
    import xarray as xr

    data = {k: ("sample", np.asarray(getattr(result, k), dtype=float)) for k in _ARRAYS}
    for group in _TRACKS:
        tracks: Tracks = getattr(result, group)
        for name, values in tracks._asdict().items():
            data[f"{group}_{name}"] = ("sample", np.asarray(values, dtype=float))
    scalars = {
        "start_index": int(result.start_index),
        "nis_mean": float(result.nis_mean),
        "log_likelihood": float(result.log_likelihood),
        "n": list(result.n),
        "beta": list(result.beta),
        "f_hz": list(result.f_hz),
        "summary_index": int(result.summary_index),
        "noise": result.noise.to_dict(),
        "noise_fit": _noise_fit_to_dict(result.noise_fit),
        "repairs": int(result.repairs),
        "diverged": bool(result.diverged),
        "reason": result.reason,
        "notes": list(result.notes),
    }
    ds = xr.Dataset(data, attrs={_ATTR: json.dumps(scalars)})
    p = Path(path)
    with atomic_path(p, expected_bytes=int(ds.nbytes)) as tmp:
        ds.to_netcdf(tmp, engine="h5netcdf")
    return p


def load_filter_result(path: str | os.PathLike[str]) -> FilterResult:
    """Load a filter run saved by :func:`save_filter_result`.

    Raises
    ------
    InputError
        If the file is missing, unreadable or not a filter run.
    """
    import xarray as xr

    p = Path(path)
    if not p.is_file():
        raise InputError(str(p), "no such file", "give the path of a saved .nc filter run")
    try:
        with xr.open_dataset(p, engine="h5netcdf") as opened:
            ds = opened.load()
    except Exception as exc:  # h5py/xarray raise many types for a bad file
        raise InputError(
            str(p),
            f"is not a readable netCDF file ({type(exc).__name__})",
            "give a file written by save_filter_result",
        ) from exc
    if _ATTR not in ds.attrs:
        raise InputError(str(p), "is not a filter run", "give a file saved by save_filter_result")
    s = json.loads(ds.attrs[_ATTR])

    def tracks(group: str) -> Tracks:
        return Tracks(*(ds[f"{group}_{name}"].values for name in Tracks._fields))

    fit = s["noise_fit"]
    noise_fit = None if fit is None else NoiseFit(**{**fit, "noise": UKFNoise(**fit["noise"])})
    return FilterResult(
        **{k: ds[k].values for k in _ARRAYS},
        start_index=int(s["start_index"]),
        smoothed=tracks("smoothed"),
        filtered=tracks("filtered"),
        nis_mean=float(s["nis_mean"]),
        log_likelihood=float(s["log_likelihood"]),
        n=Estimate(*s["n"]),
        beta=Estimate(*s["beta"]),
        f_hz=Estimate(*s["f_hz"]),
        summary_index=int(s["summary_index"]),
        noise=UKFNoise(**s["noise"]),
        noise_fit=noise_fit,
        repairs=int(s["repairs"]),
        diverged=bool(s["diverged"]),
        reason=str(s["reason"]),
        notes=tuple(s["notes"]),
    )
