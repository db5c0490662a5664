r"""Can a protocol separate fatigue from recovery? Posterior contraction and correlation.

Why a module of its own: the fit (:mod:`~bayesmuscle.fatigue.posterior`) must warn
when its data cannot tell ``tau_F_s`` from ``tau_R_s`` (sustained loads alone
constrain fatigue and recovery only jointly, ``PHYSICS.md`` section 6), and the same
check applies to any set of draws, so it lives apart from the sampler.

Two measures, in the prior's normal coordinates (:meth:`FatiguePrior.location`,
where the prior is Gaussian with sds ``s_k``):

* **contraction** of parameter ``k``: posterior sd / prior sd. 1 means the data
  taught nothing (the posterior is the prior), 0.1 that the data pin the parameter
  ten times more tightly than the prior. Above :data:`CONTRACTION_WARN` the
  parameter is reported as *weakly informed*.
* **correlation** of :math:`\ln\tau_F` and :math:`\ln\tau_R` in the posterior. With
  :math:`|\rho| \ge` :data:`CORRELATION_WARN` the data constrain a combination of
  the two but not each (e.g. intermittent efforts with short rests, where only the
  balance of fatigue and recovery shows).
"""

from __future__ import annotations

import math
import warnings
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .prior import FatiguePrior

__all__ = [
    "CONTRACTION_WARN",
    "CORRELATION_WARN",
    "Identifiability",
    "IdentifiabilityWarning",
    "identifiability",
    "normal_coordinates",
]

#: Posterior-to-prior sd ratio above which tau_F_s or tau_R_s is reported as weakly
#: informed (the data shrink its prior sd by less than a third).
CONTRACTION_WARN = 0.67
#: |posterior correlation| of ln tau_F and ln tau_R from which they are reported as
#: constrained only jointly.
CORRELATION_WARN = 0.8

_NAMES = ("Pi_T_max", "c_inf", "tau_F_s", "tau_R_s", "b0_s", "b1")


class IdentifiabilityWarning(UserWarning):
    """The protocol does not separate fatigue from recovery (or informs one of them weakly)."""


class Identifiability(NamedTuple):
    """What the data taught about each parameter (module docstring)."""

    contraction: dict[str, float]
    """Posterior sd / prior sd per parameter (normal coordinates)."""
    correlation_tau_F_tau_R: float
    """Posterior correlation of ln tau_F and ln tau_R."""
    messages: tuple[str, ...]
    """Warnings in words (empty when fatigue and recovery are both well informed)."""

    @property
    def separable(self) -> bool:
        """Whether the data inform tau_F_s and tau_R_s each, and apart."""
        return not self.messages

    def to_dict(self) -> dict[str, Any]:
        """JSON object (the ``identifiability`` key of ``fatigue fit --json``)."""
        return {
            "contraction": dict(self.contraction),
            "correlation_tau_F_tau_R": self.correlation_tau_F_tau_R,
            "separable": self.separable,
            "messages": list(self.messages),
        }


def normal_coordinates(nat: dict[str, NDArray[np.float64]]) -> NDArray[np.float64]:
    r"""Draws in the prior's normal coordinates, shape (K, 6).

    :math:`(\ln\Pi_{T,max}, \operatorname{logit} c_\infty, \ln\tau_F, \ln\tau_R,
    \ln b_0, \ln(-b_1))`.
    """
    c = np.clip(np.asarray(nat["c_inf"], dtype=float), 1e-300, 1.0 - 1e-16)
    return np.column_stack(
        [
            np.log(nat["Pi_T_max"]),
            np.log(c) - np.log1p(-c),
            np.log(nat["tau_F_s"]),
            np.log(nat["tau_R_s"]),
            np.log(nat["b0_s"]),
            np.log(-np.asarray(nat["b1"], dtype=float)),
        ]
    )


def identifiability(
    nat: dict[str, NDArray[np.float64]],
    prior: FatiguePrior,
    *,
    prior_only: tuple[str, ...] = (),
    warn: bool = True,
) -> Identifiability:
    """Contraction and the tau_F-tau_R correlation of posterior draws (module docstring).

    Parameters
    ----------
    nat : dict of str to numpy.ndarray
        Posterior draws of the six parameters (natural units).
    prior : FatiguePrior
    prior_only : tuple of str
        Parameters the data cannot inform at all (already noted by the fit); they
        are not warned about again.
    warn : bool, default True
        Issue an :class:`IdentifiabilityWarning` with the messages.

    Returns
    -------
    Identifiability
    """
    x = normal_coordinates(nat)
    sd = x.std(axis=0, ddof=1)
    contraction = {n: float(s / p) for n, s, p in zip(_NAMES, sd, prior.scale(), strict=True)}
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = float(np.corrcoef(x[:, 2], x[:, 3])[0, 1])
    if not math.isfinite(rho):
        rho = 0.0
    msgs = []
    for name, what, fix in (
        (
            "tau_F_s",
            "fatigue",
            "probe a sustained maximal effort (activation 1) several times during the hold",
        ),
        (
            "tau_R_s",
            "recovery",
            "probe the rest after the effort, densely in its first minutes and until recovery",
        ),
    ):
        if name in prior_only:
            continue
        k = contraction[name]
        if k > CONTRACTION_WARN:
            msgs.append(
                f"{name} is weakly informed: its posterior sd is {100 * k:.0f} % of the "
                f"prior's, so the {what} estimate largely reflects the prior; {fix}"
            )
    if abs(rho) >= CORRELATION_WARN and not {"tau_F_s", "tau_R_s"} & set(prior_only):
        msgs.append(
            f"the protocol constrains fatigue and recovery only jointly (posterior "
            f"correlation of ln tau_F_s and ln tau_R_s {rho:+.2f}): add a sustained "
            "maximal phase and probes during a rest after it to separate them"
        )
    if warn and msgs:
        warnings.warn("; ".join(msgs), IdentifiabilityWarning, stacklevel=3)
    return Identifiability(contraction, rho, tuple(msgs))
