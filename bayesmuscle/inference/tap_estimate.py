r"""Stage 1 of the muscle-state models: one Gaussian per tap in ``(ln n, ln omega_n, ...)``.

Each tap's likelihood, with its linear parameters and noise integrated out, is a sharp,
nearly Gaussian function of its nonlinear parameters. :func:`estimate_tap` chooses the
tap's model from the tap model family by its Laplace evidence
(:func:`~bayesmuscle.inference.tap_select.select_model`: third mode, relaxation term,
creep, white or AR(1) noise), replaces its posterior by the Laplace approximation at the
mode, and maps it to :math:`y = (\ln n, \ln\omega_n)` of mode 1 (``mean``, ``cov``) and,
with the further coordinates the model has, to ``(ln n, ln omega_n, *extras)``
(``mean_full``, ``cov_full``):

* ``ln_omega_n3`` -- :math:`\ln|s_3| = \tfrac12\ln(\alpha_3^2 + \omega_3^2)`, the log
  natural angular frequency of mode 3 [rad/s] (a third mode in the model);
* ``ln_alpha3_per_s`` -- the log decay rate of mode 3 [1/s] (mode 3 with its own decay);
* ``ln_relaxation_rate_per_s`` -- the log rate of the relaxation term [1/s].

The tap's quality-control flags and reasons (:func:`~bayesmuscle.inference.tap_qc.
quality_checks`) come with it; a flagged tap is kept, with its estimate computed as
for any other. :func:`estimates_from_device` does the same for a device export's per-tap
D and F, with the export's rounding as the only per-tap uncertainty. The muscle-level
models (:mod:`bayesmuscle.inference.state`) take these estimates.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..recording import Recording
from .tap_data import TapPrior, tap_window
from .tap_family import FamilyPrior
from .tap_qc import TapChecks, quality_checks
from .tap_select import ModelFit, Selection, select_model

__all__ = [
    "DEVICE_ROUNDING",
    "TapEstimate",
    "estimate_from_fit",
    "estimate_tap",
    "estimates_from_device",
    "stage1_tap",
]

_TWO_PI = 2.0 * math.pi


class TapEstimate(NamedTuple):
    """Stage-1 summary of one tap: a Gaussian in ``y = (ln n, ln omega_n)``.

    Attributes
    ----------
    source : str
        File name (or label) of the tap.
    mean : numpy.ndarray
        ``(ln n, ln omega_n)`` at the tap's likelihood mode (n dimensionless,
        omega_n [rad/s]).
    cov : numpy.ndarray
        2 x 2 covariance of ``mean``.
    beta : float
        Logarithmic decrement at the mode (dimensionless).
    f_hz : float
        Damped frequency at the mode [Hz].
    extra_names : tuple of str
        Names of further per-tap coordinates estimated jointly with ``mean`` (for
        example ``"ln_omega_n3"``, the log natural angular frequency of the third mode
        [rad/s]); empty for a one-mode tap.
    mean_full, cov_full : numpy.ndarray or None
        ``(ln n, ln omega_n, *extras)`` and its covariance; ``None`` without extras.
    tap_model : str
        The tap model the estimate comes from (number of modes, noise model, ...).
    flags : tuple of str
        Quality-control categories raised for the tap (empty if none).
    reasons : tuple of str
        One plain-language reason per flag.
    """

    source: str
    mean: NDArray[np.float64]
    cov: NDArray[np.float64]
    beta: float
    f_hz: float
    extra_names: tuple[str, ...] = ()
    mean_full: NDArray[np.float64] | None = None
    cov_full: NDArray[np.float64] | None = None
    tap_model: str = "modes=1,noise=white"
    flags: tuple[str, ...] = ()
    reasons: tuple[str, ...] = ()

    @property
    def names_full(self) -> tuple[str, ...]:
        """Names of the coordinates of :attr:`full_mean`: ``ln_n``, ``ln_omega_n``, extras."""
        return ("ln_n", "ln_omega_n", *self.extra_names)

    @property
    def full_mean(self) -> NDArray[np.float64]:
        """``(ln n, ln omega_n, *extras)``; equal to :attr:`mean` without extras."""
        return self.mean if self.mean_full is None else self.mean_full

    @property
    def full_cov(self) -> NDArray[np.float64]:
        """Covariance of :attr:`full_mean`; equal to :attr:`cov` without extras."""
        return self.cov if self.cov_full is None else self.cov_full


def _y_from_beta_f(beta: float, f_hz: float, cov_lnbeta_lnf: NDArray) -> tuple[NDArray, NDArray]:
    r"""Map ``(ln beta, ln f)`` and its covariance to ``(ln n, ln omega_n)`` (delta method).

    :math:`n = \beta/\sqrt{4\pi^2+\beta^2}`, :math:`\omega_n = 2\pi f/\sqrt{1-n^2} =
    f\sqrt{4\pi^2+\beta^2}`, so the Jacobian is
    :math:`\begin{pmatrix} 4\pi^2/q & 0 \ \beta^2/q & 1\end{pmatrix}`,
    :math:`q = 4\pi^2 + \beta^2`.
    """
    q = _TWO_PI**2 + beta * beta
    mean = np.array([math.log(beta) - 0.5 * math.log(q), math.log(f_hz) + 0.5 * math.log(q)])
    jac = np.array([[_TWO_PI**2 / q, 0.0], [beta * beta / q, 1.0]])
    return mean, jac @ cov_lnbeta_lnf @ jac.T


def _extras(fit: ModelFit) -> tuple[list[str], list[float], list[NDArray]]:
    """Names, values and gradients (in phi) of the extra stage-1 coordinates."""
    m = fit.model
    names = m.names
    phi = fit.phi
    d = phi.size
    out_n, out_v, out_g = [], [], []
    if m.mode3 != "no":
        i_r = names.index("ln_f3_ratio")
        ln_a3 = phi[0] + phi[1] + (phi[names.index("ln_alpha3_ratio")] if m.mode3 == "own" else 0)
        ln_w3 = math.log(_TWO_PI) + phi[1] + phi[i_r]
        a2, w2 = math.exp(2 * ln_a3), math.exp(2 * ln_w3)
        share = a2 / (a2 + w2)  # d ln|s3| / d ln alpha3
        g = np.zeros(d)
        g[0] += share
        g[1] += 1.0
        g[i_r] += 1.0 - share
        if m.mode3 == "own":
            g[names.index("ln_alpha3_ratio")] += share
        out_n.append("ln_omega_n3")
        out_v.append(0.5 * math.log(a2 + w2))
        out_g.append(g)
        if m.mode3 == "own":
            g = np.zeros(d)
            g[[0, 1, names.index("ln_alpha3_ratio")]] = 1.0
            out_n.append("ln_alpha3_per_s")
            out_v.append(float(ln_a3))
            out_g.append(g)
    if m.relaxation:
        g = np.zeros(d)
        i = names.index("ln_relaxation_rate_per_s")
        g[i] = 1.0
        out_n.append("ln_relaxation_rate_per_s")
        out_v.append(float(phi[i]))
        out_g.append(g)
    return out_n, out_v, out_g


def estimate_from_fit(source: str, fit: ModelFit, checks: TapChecks | None = None) -> TapEstimate:
    """The stage-1 :class:`TapEstimate` of a fitted tap model (module docstring).

    Parameters
    ----------
    source : str
        Label of the tap.
    fit : ModelFit
        Laplace approximation of the chosen model.
    checks : TapChecks, optional
        QC flags and reasons to attach.
    """
    beta, f_hz = math.exp(fit.phi[0]), math.exp(fit.phi[1])
    mean, cov = _y_from_beta_f(beta, f_hz, fit.cov[:2, :2])
    names, values, grads = _extras(fit)
    mean_full = cov_full = None
    if names:
        q = _TWO_PI**2 + beta * beta
        jac = np.zeros((2 + len(names), fit.phi.size))
        jac[0, 0] = _TWO_PI**2 / q
        jac[1, 0] = beta * beta / q
        jac[1, 1] = 1.0
        for i, g in enumerate(grads):
            jac[2 + i] = g
        mean_full = np.concatenate([mean, values])
        cov_full = jac @ fit.cov @ jac.T
        cov_full = 0.5 * (cov_full + cov_full.T)
    flags = checks.flags if checks is not None else ()
    reasons = checks.reasons if checks is not None else ()
    return TapEstimate(
        source,
        mean,
        cov,
        beta,
        f_hz,
        tuple(names),
        mean_full,
        cov_full,
        fit.model.descriptor,
        tuple(flags),
        tuple(reasons),
    )


def stage1_tap(
    recording: Recording, prior: TapPrior | None = None, *, family: bool = True
) -> tuple[TapEstimate, Selection, TapChecks]:
    """:func:`estimate_tap` with the model selection and the checks it rests on."""
    prior = prior or TapPrior()
    data = tap_window(recording, prior)
    selection = select_model(data, FamilyPrior(mode1=prior), family=family)
    checks = quality_checks(data, selection.fit)
    est = estimate_from_fit(recording.source or "tap", selection.fit, checks)
    return est, selection, checks


def estimate_tap(recording: Recording, prior: TapPrior | None = None) -> TapEstimate:
    r"""Stage 1 for one tap: the Laplace approximation of its chosen model (module docstring).

    Steps: check the recording; choose the tap's model from the family by its Laplace
    evidence (:func:`~bayesmuscle.inference.tap_select.select_model`); take the Laplace
    approximation of that model's posterior of its nonlinear parameters (the linear
    ones and the noise integrated out exactly); map mode 1's
    :math:`(\ln\beta, \ln f)` to :math:`(\ln n, \ln\omega_n)` (``mean``, ``cov``:
    marginal over every other parameter, so an AR(1) noise or a creep widens them as
    they should) and add the extra coordinates (``mean_full``, ``cov_full``); run the
    quality checks (``flags``, ``reasons``). ``tap_model`` names the model.

    Parameters
    ----------
    recording : Recording
        One tap.
    prior : TapPrior, optional
        The box of mode 1's decrement and frequency (default ``TapPrior()``).

    Returns
    -------
    TapEstimate

    Raises
    ------
    InputError
        If the recording cannot be analysed.
    """
    return stage1_tap(recording, prior)[0]


#: Rounding steps of device exports: D to 0.01, F to 0.1 Hz.
DEVICE_ROUNDING = {"D": 0.01, "F_hz": 0.1}


def estimates_from_device(
    D: ArrayLike, F_hz: ArrayLike, sources: Sequence[str] | None = None
) -> list[TapEstimate]:
    """Stage-1 estimates from a device export's per-tap decrement D and frequency F.

    Assumptions: D is the one-period logarithmic decrement (the paper's beta) and F
    the damped frequency (docs/physics.md section 4). The only per-tap uncertainty is the
    export's rounding (uniform, variance step^2/12: D to 0.01, F to 0.1 Hz);
    everything else the device adds is part of the tap scatter that stage 2
    estimates.

    Parameters
    ----------
    D, F_hz : array_like
        Per-tap decrements (dimensionless, > 0) and frequencies [Hz].
    sources : sequence of str, optional
        Labels of the taps (default ``tap_1, tap_2, ...``).

    Returns
    -------
    list of TapEstimate
    """
    d = np.atleast_1d(np.asarray(D, dtype=float))
    f = np.atleast_1d(np.asarray(F_hz, dtype=float))
    if d.shape != f.shape or d.ndim != 1:
        raise ValueError("D and F_hz must be 1-D arrays of equal length")
    if not (np.all(np.isfinite(d)) and np.all(np.isfinite(f)) and np.all(d > 0) and np.all(f > 0)):
        raise ValueError("D and F_hz must be positive and finite")
    labels = list(sources) if sources is not None else [f"tap_{i + 1}" for i in range(d.size)]
    out = []
    for di, fi, lab in zip(d, f, labels, strict=True):
        var = np.diag(
            [(DEVICE_ROUNDING["D"] / di) ** 2 / 12.0, (DEVICE_ROUNDING["F_hz"] / fi) ** 2 / 12.0]
        )
        mean, cov = _y_from_beta_f(float(di), float(fi), var)
        out.append(TapEstimate(str(lab), mean, cov, float(di), float(fi)))
    return out
