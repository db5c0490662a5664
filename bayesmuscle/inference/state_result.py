"""The result of a muscle-state analysis: :class:`StateResult`, its JSON and its file."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from .sampling import Diagnostics, Summary, diagnostics_of, load_netcdf, save_netcdf, summarize
from .tap_estimate import TapEstimate

__all__ = ["StateResult", "load_state_result", "save_state_result"]


class StateResult(NamedTuple):
    """Posterior of a muscle's state from relaxed and tensed multiscans.

    Attributes
    ----------
    model : str
        ``"joint"``, ``"shared"`` or ``"decrement"``.
    idata : arviz.InferenceData
        ``posterior`` (``Pi_d``, ``Pi_T``, ``Pi_T_decrement``, ``Pi_T_frequency``,
        ``r_alpha``, ``beta_0``, ``beta``, ``f_0``, ``f`` [Hz], ``n_0``, ``n``,
        ``omega_0``, ``omega`` [rad/s], tap scatter ``sigma_*``), ``sample_stats``,
        ``log_likelihood`` (``taps``, one value per tap, for LOO),
        ``posterior_predictive`` (a new tap's ``beta``/``f`` per state and each tap's
        replicate), ``observed_data`` (per-tap stage-1 estimates).
    summaries : dict of str to Summary
        Posterior summaries of the main quantities.
    diagnostics : Diagnostics
    relaxed, tensed : tuple of TapEstimate
        The stage-1 estimates used.
    rejected : tuple of (str, str)
        Taps left out, with the reason.
    loo : dict of str to float or None
        ELPD (LOO) of each model, when the models were compared.
    seed : int or None
        Seed of the run (if given as an int).
    """

    model: str
    idata: Any
    summaries: dict[str, Summary]
    diagnostics: Diagnostics
    relaxed: tuple[TapEstimate, ...]
    tensed: tuple[TapEstimate, ...]
    rejected: tuple[tuple[str, str], ...] = ()
    loo: dict[str, float] | None = None
    seed: int | None = None

    @property
    def converged(self) -> bool:
        """Whether the MCMC run met its convergence criteria."""
        return self.diagnostics.converged

    def draws(self, name: str) -> NDArray[np.float64]:
        """All posterior draws of a scalar quantity, flattened."""
        return np.asarray(self.idata.posterior[name].values, dtype=float).ravel()

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of ``bayesmuscle state --json`` (two-state models)."""
        s = self.summaries
        if self.model == "single":
            return {
                "model": "single",
                "Pi_d": s["Pi_d"].to_dict(),
                "beta": s["beta_0"].to_dict(),
                "f_hz": s["f_0"].to_dict(),
                "n_taps": len(self.relaxed),
                "diagnostics": self.diagnostics.to_dict(),
                "rejected": [{"file": f, "error": e} for f, e in self.rejected],
            }
        out = {
            "model": self.model,
            "Pi_d": s["Pi_d"].to_dict(),
            "Pi_T": s["Pi_T"].to_dict(),
            "Pi_T_decrement": s["Pi_T_decrement"].to_dict(),
            "Pi_T_frequency": s["Pi_T_frequency"].to_dict(),
            "r_alpha": None if self.model == "shared" else s["r_alpha"].to_dict(),
            "relaxed": {
                "beta": s["beta_0"].to_dict(),
                "f_hz": s["f_0"].to_dict(),
                "n_taps": len(self.relaxed),
            },
            "tensed": {
                "beta": s["beta"].to_dict(),
                "f_hz": s["f"].to_dict(),
                "n_taps": len(self.tensed),
            },
            "loo": dict(self.loo) if self.loo is not None else None,
            "diagnostics": self.diagnostics.to_dict(),
            "rejected": [{"file": f, "error": e} for f, e in self.rejected],
        }
        return out


_SUMMARY_VARS = (
    "Pi_d",
    "Pi_T",
    "Pi_T_decrement",
    "Pi_T_frequency",
    "r_alpha",
    "beta_0",
    "beta",
    "f_0",
    "f",
    "n_0",
    "n",
)
_SINGLE_VARS = ("Pi_d", "beta_0", "f_0", "n_0")


def save_state_result(result: StateResult, path: str | os.PathLike[str]) -> Path:
    """Save a state result's InferenceData (with its tap estimates) as netCDF."""
    idata = result.idata
    idata.posterior.attrs["tap_estimates"] = json.dumps(
        {
            s: [_est_to_dict(t) for t in ts]
            for s, ts in (("relaxed", result.relaxed), ("tensed", result.tensed))
        }
    )
    return save_netcdf(idata, path)


def _est_to_dict(t: TapEstimate) -> dict[str, Any]:
    return {
        "source": t.source,
        "mean": t.mean.tolist(),
        "cov": t.cov.tolist(),
        "beta": t.beta,
        "f_hz": t.f_hz,
    }


def _est_from_dict(d: Mapping[str, Any]) -> TapEstimate:
    return TapEstimate(d["source"], np.array(d["mean"]), np.array(d["cov"]), d["beta"], d["f_hz"])


def load_state_result(path: str | os.PathLike[str]) -> StateResult:
    """Load a result saved by :func:`save_state_result`."""
    idata = load_netcdf(path)
    attrs = idata.posterior.attrs
    if "model" not in attrs or "tap_estimates" not in attrs:
        raise InputError(str(path), "is not a muscle-state result", "give a file from --save")
    est = json.loads(attrs["tap_estimates"])
    names = _SINGLE_VARS if attrs["model"] == "single" else _SUMMARY_VARS
    summaries = {v: summarize(idata.posterior[v].values) for v in names}
    loo = json.loads(attrs["loo"]) if "loo" in attrs else None
    seed = int(attrs.get("seed", -1))
    return StateResult(
        str(attrs["model"]),
        idata,
        summaries,
        diagnostics_of(idata),
        tuple(_est_from_dict(d) for d in est["relaxed"]),
        tuple(_est_from_dict(d) for d in est["tensed"]),
        tuple(tuple(x) for x in json.loads(attrs.get("rejected", "[]"))),
        loo,
        None if seed < 0 else seed,
    )
