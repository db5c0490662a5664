"""Saving and loading a fatigue posterior (:class:`FatigueResult`) as netCDF.

Why a module of its own: the fit (:mod:`~bayesmuscle.fatigue.posterior`) need not
know the file format, and a script that only reads saved fits needs nothing else.

The file is the result's InferenceData (:func:`~bayesmuscle.inference.sampling.save_netcdf`)
with the rest of the result in one JSON attribute of the posterior,
``fatigue_result``: the diagnostics (for a manifest: the worst case over the
fatigue run and every probe's muscle-state run), the parameters the data do not
inform and why, the prior, the numbers of probes and trials, the seed and the
per-probe posteriors of a fit from tap recordings. The summaries are recomputed
from the draws on loading (they are a function of them).
"""

from __future__ import annotations

import copy
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..inference.sampling import Diagnostics, load_netcdf, save_netcdf, summarize
from .posterior import FatiguePrior, FatigueResult
from .probes import ProbePosteriors
from .series import ProbeSeries

__all__ = ["load_fatigue_result", "save_fatigue_result"]

#: The posterior attribute that marks a file as a fatigue result and holds the rest.
_ATTR = "fatigue_result"


def _probes_to_dict(p: ProbePosteriors | None) -> dict[str, Any] | None:
    if p is None:
        return None
    s = p.series
    return {
        "series": {
            "time_s": s.time_s.tolist(),
            "activation": s.activation.tolist(),
            "Pi_T_mean": s.Pi_T_mean.tolist(),
            "Pi_T_sd": s.Pi_T_sd.tolist(),
            "source": s.source,
        },
        "log1p_mean": np.asarray(p.log1p_mean).tolist(),
        "log1p_cov": np.asarray(p.log1p_cov).tolist(),
        "rejected": [list(r) for r in p.rejected],
        "diagnostics": [d.to_dict() for d in p.diagnostics],
    }


def _probes_from_dict(d: dict[str, Any] | None) -> ProbePosteriors | None:
    if d is None:
        return None
    return ProbePosteriors(
        ProbeSeries(**d["series"]),
        np.array(d["log1p_mean"], dtype=float),
        np.array(d["log1p_cov"], dtype=float),
        tuple((str(f), str(e)) for f, e in d["rejected"]),
        tuple(Diagnostics.from_dict(x) for x in d["diagnostics"]),
    )


def save_fatigue_result(result: FatigueResult, path: str | os.PathLike[str]) -> Path:
    """Save a fatigue posterior as netCDF, atomically (module docstring).

    The result's own ``idata`` is left as it was (a shallow copy carries the
    attribute).

    Parameters
    ----------
    result : FatigueResult
    path : str or path-like

    Returns
    -------
    pathlib.Path
    """
    rest = {
        "summaries": list(result.summaries),
        "diagnostics": result.diagnostics.to_dict(),
        "prior_only": list(result.prior_only),
        "note": result.note,
        "prior": result.prior.to_dict(),
        "n_probes": int(result.n_probes),
        "n_trials": int(result.n_trials),
        "probes": _probes_to_dict(result.probes),
        "seed": result.seed,
    }
    idata = copy.copy(result.idata)
    idata.posterior = result.idata.posterior.copy(deep=False)  # its own attrs
    idata.posterior.attrs[_ATTR] = json.dumps(rest)
    return save_netcdf(idata, path)


def load_fatigue_result(path: str | os.PathLike[str]) -> FatigueResult:
    """Load a fatigue posterior saved by :func:`save_fatigue_result`.

    Raises
    ------
    InputError
        If the file is missing, unreadable or not a fatigue result.
    """
    idata = load_netcdf(path)
    post = idata.posterior
    if _ATTR not in post.attrs:
        raise InputError(
            str(path), "is not a fatigue result", "give a file saved by save_fatigue_result"
        )
    rest = json.loads(post.attrs.pop(_ATTR))
    fields: dict[str, Any] = {
        k: tuple(v) if isinstance(v, list) else v for k, v in rest["prior"].items()
    }
    prior = FatiguePrior(**fields)
    return FatigueResult(
        idata=idata,
        summaries={n: summarize(post[n].values) for n in rest["summaries"]},
        diagnostics=Diagnostics.from_dict(rest["diagnostics"]),
        prior_only=tuple(rest["prior_only"]),
        note=rest["note"],
        prior=prior,
        n_probes=int(rest["n_probes"]),
        n_trials=int(rest["n_trials"]),
        probes=_probes_from_dict(rest["probes"]),
        seed=rest["seed"],
    )
