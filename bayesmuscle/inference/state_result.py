"""The result of a muscle-state analysis: :class:`StateResult`, its JSON and its file."""

from __future__ import annotations

import copy
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..vocabulary import canonical_variable, rename_variables, summary_frame
from .sampling import Diagnostics, Summary, diagnostics_of, load_netcdf, save_netcdf, summarize
from .state_models import AUTO_ELPD_MARGIN
from .tap_estimate import TapEstimate

__all__ = ["OUTLIER_P", "StateResult", "TapUse", "load_state_result", "save_state_result"]

#: A tap whose distance from its state's fit has a posterior predictive tail
#: probability below this is reported as an outlier (with 16 taps, a tap of the
#: model itself is reported in about 1.6 % of muscles).
OUTLIER_P = 1e-3


class TapUse(NamedTuple):
    r"""How one tap entered the state: its tap model, QC flags, use and fit.

    Attributes
    ----------
    state : str
        ``"relaxed"`` or ``"tensed"``.
    source : str
        The tap's file name or label.
    tap_model : str
        The tap model stage 1 chose.
    flags, reasons : tuple of str
        QC flags of the tap and their reasons.
    used : bool
        Whether the tap entered the state (flagged taps are left out).
    mode3 : bool
        Whether its third mode entered the state likelihood.
    beta, f_hz : float
        The tap's own decrement and damped frequency [Hz] (stage 1).
    p_value : float or None
        Posterior predictive tail probability of the tap's distance from its state
        (used taps): the posterior mean of :math:`P(F_{D,\nu} > m_i^2 / D)`, ``m_i``
        the Mahalanobis distance under :math:`S_s + C_i`, ``D`` its coordinates.
    pareto_k : float or None
        PSIS-LOO Pareto k of the tap (above 0.7: the tap alone shapes the fit).
    """

    state: str
    source: str
    tap_model: str
    flags: tuple[str, ...]
    reasons: tuple[str, ...]
    used: bool
    mode3: bool
    beta: float
    f_hz: float
    p_value: float | None = None
    pareto_k: float | None = None

    @property
    def outlier(self) -> bool:
        """Used, and its tail probability below :data:`OUTLIER_P`."""
        return self.used and self.p_value is not None and self.p_value < OUTLIER_P

    def to_dict(self) -> dict[str, Any]:
        """JSON object of one tap."""
        d = self._asdict()
        d["flags"], d["reasons"] = list(self.flags), list(self.reasons)
        d["outlier"] = self.outlier
        return d


class StateResult(NamedTuple):
    """Posterior of a muscle's state from relaxed and tensed multiscans.

    Attributes
    ----------
    model : str
        ``"joint"``, ``"shared"``, ``"decrement"`` or ``"sls"`` (the model fitted; with
        ``"auto"`` the one chosen).
    idata : arviz.InferenceData
        ``posterior`` (``Pi_d``, ``Pi_T``, ``Pi_T_decrement``, ``Pi_T_frequency``,
        ``r_alpha``, ``beta_0``, ``beta``, ``f0_hz``, ``f_hz`` [Hz], ``n_0``, ``n``,
        ``omega_0``, ``omega`` [rad/s], tap scatter ``sigma_*``), ``sample_stats``,
        ``log_likelihood`` (``taps``, one value per tap, for LOO),
        ``posterior_predictive`` (a new tap's ``beta_new_*``/``f_hz_new_*`` per state,
        and each tap's replicate ``tap_beta``, ``tap_f_hz`` [Hz]), ``observed_data``
        (each tap's stage-1 ``tap_beta``, ``tap_f_hz``: the same names, so that
        ``arviz.plot_ppc`` pairs them), ``constant_data`` (the stage-1 means ``y`` and
        covariances ``y_cov`` in (ln n, ln omega_n), and ``tensed``).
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
    taps : tuple of TapUse
        Every readable tap: its tap model, QC flags, whether it was used, and its
        outlier check.
    requested_model : str or None
        The model asked for (``"auto"`` when ``model`` was chosen by LOO).
    auto_loo : dict of str to float or None
        ELPD (LOO) of the candidates ``"auto"`` chose among.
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
    taps: tuple[TapUse, ...] = ()
    requested_model: str | None = None
    auto_loo: dict[str, float] | None = None

    @property
    def excluded(self) -> tuple[TapUse, ...]:
        """Taps left out of the state because QC flagged them."""
        return tuple(t for t in self.taps if not t.used)

    @property
    def outliers(self) -> tuple[TapUse, ...]:
        """Used taps far from their state's fit (:data:`OUTLIER_P`)."""
        return tuple(t for t in self.taps if t.outlier)

    @property
    def converged(self) -> bool:
        """Whether the MCMC run met its convergence criteria."""
        return self.diagnostics.converged

    def draws(self, name: str) -> NDArray[np.float64]:
        """All posterior draws of a scalar quantity, flattened."""
        post = self.idata.posterior
        return np.asarray(post[canonical_variable(name)].values, dtype=float).ravel()

    def summary(self):
        """The posterior summaries as a table, one row per quantity (``pandas.DataFrame``)."""
        return summary_frame(self.summaries)

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of ``bayesmuscle state --json`` (two-state models)."""
        s = self.summaries
        if self.model == "single":
            return {
                "model": "single",
                "Pi_d": s["Pi_d"].to_dict(),
                "beta": s["beta_0"].to_dict(),
                "f_hz": s["f0_hz"].to_dict(),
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
                "f_hz": s["f0_hz"].to_dict(),
                "n_taps": len(self.relaxed),
            },
            "tensed": {
                "beta": s["beta"].to_dict(),
                "f_hz": s["f_hz"].to_dict(),
                "n_taps": len(self.tensed),
            },
            "loo": dict(self.loo) if self.loo is not None else None,
            "diagnostics": self.diagnostics.to_dict(),
            "rejected": [{"file": f, "error": e} for f, e in self.rejected],
        }
        out.update(self._extra_dict())
        return out

    def _extra_dict(self) -> dict[str, Any]:
        """Fields of the tap model family and the exact layer (two-state models)."""
        post = self.idata.posterior
        layer = None
        if self.model == "sls":
            layer = {
                "B_ms": summarize(post["B_s"].values * 1e3).to_dict(),
                "u": summarize(post["layer_u"].values).to_dict(),
            }
        return {
            "model_requested": self.requested_model or self.model,
            "auto": (
                None
                if self.auto_loo is None
                else {
                    "criterion": "loo",
                    "elpd": dict(self.auto_loo),
                    "margin": AUTO_ELPD_MARGIN,
                    "chosen": self.model,
                }
            ),
            "layer": layer,
            "mode3_taps": sum(t.mode3 for t in self.taps),
            "taps": [t.to_dict() for t in self.taps],
            "excluded": [
                {
                    "state": t.state,
                    "file": t.source,
                    "flags": list(t.flags),
                    "reasons": list(t.reasons),
                }
                for t in self.excluded
            ],
            "outliers": [
                {"state": t.state, "file": t.source, "p_value": t.p_value, "pareto_k": t.pareto_k}
                for t in self.outliers
            ],
        }


#: The posterior variables a two-state result summarizes.
SUMMARY_VARS = (
    "Pi_d",
    "Pi_T",
    "Pi_T_decrement",
    "Pi_T_frequency",
    "r_alpha",
    "beta_0",
    "beta",
    "f0_hz",
    "f_hz",
    "n_0",
    "n",
)
_SINGLE_VARS = ("Pi_d", "beta_0", "f0_hz", "n_0")


def save_state_result(result: StateResult, path: str | os.PathLike[str]) -> Path:
    """Save a state result's InferenceData (with its tap estimates) as netCDF.

    The tap estimates travel in the posterior's attributes of a shallow copy: the
    result's own ``idata`` is left as it was.
    """
    idata = copy.copy(result.idata)
    idata.posterior = result.idata.posterior.copy(deep=False)  # its own attrs
    idata.posterior.attrs["tap_estimates"] = json.dumps(
        {
            s: [_est_to_dict(t) for t in ts]
            for s, ts in (("relaxed", result.relaxed), ("tensed", result.tensed))
        }
    )
    idata.posterior.attrs["tap_use"] = json.dumps([t._asdict() for t in result.taps])
    if result.requested_model is not None:
        idata.posterior.attrs["requested_model"] = result.requested_model
    if result.auto_loo is not None:
        idata.posterior.attrs["auto_loo"] = json.dumps(result.auto_loo)
    return save_netcdf(idata, path)


def _est_to_dict(t: TapEstimate) -> dict[str, Any]:
    return {
        "source": t.source,
        "mean": t.mean.tolist(),
        "cov": t.cov.tolist(),
        "beta": t.beta,
        "f_hz": t.f_hz,
        "extra_names": list(t.extra_names),
        "mean_full": None if t.mean_full is None else np.asarray(t.mean_full).tolist(),
        "cov_full": None if t.cov_full is None else np.asarray(t.cov_full).tolist(),
        "tap_model": t.tap_model,
        "flags": list(t.flags),
        "reasons": list(t.reasons),
    }


def _est_from_dict(d: Mapping[str, Any]) -> TapEstimate:
    base = TapEstimate(d["source"], np.array(d["mean"]), np.array(d["cov"]), d["beta"], d["f_hz"])
    if "tap_model" not in d:  # written before the tap model family
        return base
    full = d.get("mean_full"), d.get("cov_full")
    return base._replace(
        extra_names=tuple(d.get("extra_names", ())),
        mean_full=None if full[0] is None else np.array(full[0]),
        cov_full=None if full[1] is None else np.array(full[1]),
        tap_model=d["tap_model"],
        flags=tuple(d.get("flags", ())),
        reasons=tuple(d.get("reasons", ())),
    )


def load_state_result(path: str | os.PathLike[str]) -> StateResult:
    """Load a result saved by :func:`save_state_result`."""
    idata = load_netcdf(path)
    attrs = idata.posterior.attrs
    if "model" not in attrs or "tap_estimates" not in attrs:
        raise InputError(str(path), "is not a muscle-state result", "give a file from --save")
    idata.posterior = rename_variables(idata.posterior)  # files written before the vocabulary
    est = json.loads(attrs["tap_estimates"])
    names = _SINGLE_VARS if attrs["model"] == "single" else SUMMARY_VARS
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
        tuple(
            TapUse(**{**u, "flags": tuple(u["flags"]), "reasons": tuple(u["reasons"])})
            for u in json.loads(attrs.get("tap_use", "[]"))
        ),
        attrs.get("requested_model"),
        json.loads(attrs["auto_loo"]) if "auto_loo" in attrs else None,
    )
