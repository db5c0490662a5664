r"""The muscle-state models of stage 2: parametrisations, priors and the tap likelihood.

Tap scatter (hierarchical, robust)
    Taps of one state scatter about the state's values: tap ``i`` of state ``s``
    has :math:`y_i - \mu_s \sim t_\nu(0, S_s)`, :math:`S_s =
    \operatorname{diag}(\sigma_{n,s}^2, \sigma_{\omega,s}^2)` (log-scale scatter of the
    damping ratio and of the natural frequency, estimated per state; shared by the two
    states when either has fewer than :data:`MIN_TAPS_PER_STATE_SCATTER` taps, whose
    own scatter is barely identified), :math:`\nu = 4`
    so that one outlying tap cannot dominate. With the tap's own uncertainty the
    likelihood of tap ``i`` is :math:`t_\nu(y_i \mid \mu_s, S_s + C_i)` (the sum of a
    Student-t and a much narrower Gaussian approximated by a Student-t of the summed
    scale).

Third mode (PHYSICS.md section 7)
    A tensed tap whose stage-1 model has a third mode adds the coordinate
    :math:`\ln\rho_i = \ln(\omega_{n3,i}/\omega_{n,i})` (:func:`mode3_coordinates`,
    with its covariance from the tap's joint Laplace approximation). The string gives
    :math:`\rho^2 = (1 + 9\Pi_T)/(1 + \Pi_T)`, so this ratio measures ``Pi_T`` within
    the tap, free of the relaxed state and of the tap-to-tap frequency scatter, which
    moves both modes alike. Such a tap enters with a trivariate Student-t, the third
    scatter :math:`\sigma_\rho` with a gamma prior (shape 2, mean 0.02) when at least
    :data:`MIN_TAPS_PER_STATE_SCATTER` tensed taps have a third mode; with fewer it is
    half the tensed frequency scatter (tension varying from tap to tap moves the ratio
    at most about half as much as the frequency; the ratio scatter of three taps alone
    is not identified). Every model
    uses the same coordinates, so LOO comparisons stay on the same data.

State means (PHYSICS.md section 2; issue models)
    Relaxed: :math:`n_0 = \Pi_d`, :math:`\omega_0 = 2\pi f_0/\sqrt{1 - n_0^2}`.
    Tensed, with :math:`s = \sqrt{1 + \Pi_T}`:

    * ``joint`` (default): :math:`\omega_n = \omega_0 s`,
      :math:`n = r_\alpha \Pi_d / s` -- tension adds stiffness (``k`` and ``M``
      unchanged) and the decay rate may change by the ratio
      :math:`r_\alpha = \alpha_t/\alpha_0` (prior centred on 1). ``Pi_T`` comes from
      the frequencies (:math:`\omega_n^2/\omega_0^2 - 1`).
    * ``shared``: the paper's model exactly, :math:`r_\alpha = 1`: decrements and
      frequencies both inform ``Pi_T``.
    * ``decrement``: the paper's recipe (eqs. 19-20, exact form): :math:`n = \Pi_d /
      s`, the tensed frequency free, so only decrements inform ``Pi_T``.
    * ``sls``: the exact three-element layer (:mod:`~bayesmuscle.inference.state_layer`)
      instead of its small-``B`` expansion. Parameters: ``f0_hz`` and ``beta_0`` of the
      physical second-order mode (so :math:`\Pi_d = d/(2\sqrt{Mk})` and
      :math:`\omega_0 = \sqrt{k/M}` with the physical ``M`` and ``d``), ``Pi_T = K_T /
      k`` and :math:`u = B\omega_0`. Each state's mean (and the third mode's ratio) is
      the oscillating root of the layer's cubic with :math:`\kappa = 1 + j^2\Pi_T`; the
      effective damping falls with frequency, so the layer itself makes
      :math:`r_\alpha < 1` and biases the frequency ratio by the frequency-dependent
      effective mass. ``sls`` has no free ``r_alpha``: as ``B -> 0`` it is ``shared``
      (``joint`` at :math:`r_\alpha = 1`); a muscle whose damping changes for another
      reason is told apart by LOO against ``joint``.

    All the models use the same data (both coordinates of every tap), so their
    pointwise log-likelihoods are comparable by LOO. ``joint`` and ``decrement`` are
    two parametrisations of the same likelihood (each state's mean free) and differ
    in their priors and in which number they call ``Pi_T``; ``shared`` is the
    restricted model. Every model also reports :math:`\Pi_{T,dec} = n_0^2/n^2 - 1`,
    :math:`\Pi_{T,freq} = \omega_n^2/\omega_0^2 - 1` and :math:`r_\alpha`, so users
    see at once whether the paper's assumption holds for their muscle.

Priors (:class:`StatePrior`)
    Relaxed damped frequency ``f0_hz`` log-uniform on [6, 60] Hz; relaxed
    decrement ``beta_0`` log-uniform on [0.1, 3] (as for one tap); :math:`\ln(1 +
    \Pi_T)` uniform on [-1, 3.5] (``Pi_T`` from -0.63 to 32; values below 0 mean the
    "tensed" recording is less tense, and are allowed so that the estimator is not
    biased near 0); :math:`\ln r_\alpha \sim N(0, 0.3^2)`; tensed frequency (decrement
    model) log-uniform on [6, 60] Hz; scatter sds half-normal with scales 0.1 (n) and
    0.05 (omega) on the log scale (device tap-to-tap CVs are 3-11 %); ``sls``:
    :math:`u \sim \mathrm{Gamma}(2, 0.075)`.

"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.special import gammaln

from .._robust import robust_sd
from ..model import beta_from_n
from ..recording import MAX_FREQUENCY_HZ, MIN_FREQUENCY_HZ
from ..vocabulary import MULTISCAN_STATES
from .state_layer import layer_root
from .tap_estimate import TapEstimate

__all__ = [
    "AUTO_CANDIDATES",
    "AUTO_ELPD_MARGIN",
    "FIT_MODELS",
    "MIN_TAPS_PER_STATE_SCATTER",
    "MODE3",
    "MODELS",
    "StateModel",
    "StatePrior",
    "mode3_coordinates",
]

_TWO_PI = 2.0 * math.pi
StateModel = Literal["joint", "shared", "decrement", "sls", "auto"]
#: The state models that are fitted; ``"auto"`` fits :data:`AUTO_CANDIDATES` and
#: chooses by LOO ELPD (:data:`AUTO_ELPD_MARGIN`).
FIT_MODELS: tuple[str, ...] = ("joint", "shared", "decrement", "sls")
#: Every value of ``model`` (``--model``).
MODELS: tuple[str, ...] = (*FIT_MODELS, "auto")
#: The models ``"auto"`` chooses among.
AUTO_CANDIDATES: tuple[str, ...] = ("joint", "sls")
#: ``"auto"`` keeps ``sls`` (the physical model, which contains the paper's as B -> 0)
#: unless ``joint``'s LOO ELPD is higher by more than this [nats]: a decay-rate change
#: the layer cannot explain (the layer only lowers it), shown clearly by the data. On
#: simulated muscles of the paper's model with or without deviations the difference
#: stays within about 1 nat.
AUTO_ELPD_MARGIN = 2.0
_STATES = MULTISCAN_STATES
#: The stage-1 coordinate of a third mode: its log natural frequency [rad/s].
MODE3 = "ln_omega_n3"


@dataclass(frozen=True)
class StatePrior:
    r"""Priors of the muscle-state models (module docstring).

    Parameters
    ----------
    f0_hz : (float, float), default (6, 60)
        Bounds of the log-uniform prior of the relaxed damped frequency [Hz] (and of
        the tensed one in the ``decrement`` model).
    beta_0 : (float, float), default (0.1, 3)
        Bounds of the log-uniform prior of the relaxed decrement (dimensionless).
    log1p_Pi_T : (float, float), default (-1, 3.5)
        Bounds of the uniform prior of :math:`\ln(1 + \Pi_T)`.
    r_alpha_log_sd : float, default 0.3
        Standard deviation of the normal prior of :math:`\ln r_\alpha` (mean 0).
    scatter_n_scale, scatter_omega_scale : float, default 0.1, 0.05
        Scales of the half-normal priors of the log-scale tap scatter of ``n`` and of
        ``omega_n``.
    nu : float, default 4
        Degrees of freedom of the Student-t tap scatter.
    scatter_ratio3_scale : float, default 0.01
        Scale of the gamma prior (shape 2; mean 0.02, density vanishing at 0 like
        ``layer_u``'s) of the tap scatter of the log frequency ratio of mode 3 to
        mode 1 (tensed taps with a third mode).
    layer_u_scale : float, default 0.075
        ``sls``: :math:`u = B\omega_0` (the layer's relaxation time in units of
        :math:`1/\omega_0`) has the gamma prior of shape 2 and this scale (mean 0.15,
        95 % below 0.36): its density vanishes linearly at ``u = 0``, where the data
        of a muscle without a visible layer leave it, so that the posterior neither
        piles up on the bound nor has the steep one-sided wall a log scale would
        give it; box ``[0, 1.5]``.
    """

    f0_hz: tuple[float, float] = (MIN_FREQUENCY_HZ, MAX_FREQUENCY_HZ)
    beta_0: tuple[float, float] = (0.1, 3.0)
    log1p_Pi_T: tuple[float, float] = (-1.0, 3.5)
    r_alpha_log_sd: float = 0.3
    scatter_n_scale: float = 0.1
    scatter_omega_scale: float = 0.05
    nu: float = 4.0
    scatter_ratio3_scale: float = 0.01
    layer_u_scale: float = 0.075

    def __post_init__(self) -> None:
        for name in ("f0_hz", "beta_0", "log1p_Pi_T"):
            lo, hi = (float(v) for v in getattr(self, name))
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(f"{name} must be (low, high) with low < high")
            if name != "log1p_Pi_T" and lo <= 0:
                raise ValueError(f"{name} bounds must be positive")
            object.__setattr__(self, name, (lo, hi))
        for name in (
            "r_alpha_log_sd",
            "scatter_n_scale",
            "scatter_omega_scale",
            "nu",
            "scatter_ratio3_scale",
            "layer_u_scale",
        ):
            if not (getattr(self, name) > 0 and math.isfinite(getattr(self, name))):
                raise ValueError(f"{name} must be positive")

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


#: Below this many taps in a state, the two states share one tap scatter (the
#: scatter of two or three taps alone is barely identified, and its posterior mixes
#: badly).
MIN_TAPS_PER_STATE_SCATTER = 4


def _names(model: str, shared_scatter: bool = False, mode3: bool = False) -> tuple[str, ...]:
    if model == "single":
        return ("log_f0_hz", "log_beta_0", "log_sigma_n_relaxed", "log_sigma_omega_relaxed")
    third = {
        "joint": ("log_r_alpha",),
        "shared": (),
        "decrement": ("log_f_t_hz",),
        "sls": ("layer_u",),
    }[model]
    scatter: tuple[str, ...] = (
        ("log_sigma_n", "log_sigma_omega")
        if shared_scatter
        else (
            "log_sigma_n_relaxed",
            "log_sigma_omega_relaxed",
            "log_sigma_n_tensed",
            "log_sigma_omega_tensed",
        )
    )
    if mode3:  # on its own scale: its posterior often reaches 0 (gamma prior)
        scatter = (*scatter, "sigma_ratio3")
    return ("log_f0_hz", "log_beta_0", "log1p_Pi_T", *third, *scatter)


class _Spec(NamedTuple):
    """A compiled stage-2 model: prior constants and per-tap data as flat arrays."""

    model: str
    names: tuple[str, ...]
    lo: NDArray  # box bounds of theta (-inf/inf where unbounded)
    hi: NDArray
    const: float  # log normalising constants of the priors
    r_sd: float  # sd of the normal prior of ln r_alpha (joint); scale of u's prior (sls)
    sig: int  # index of the first ln sigma
    sig_scale2: NDArray  # squared half-normal scales of the sigmas
    sig_cols: tuple[int, ...]  # columns of (n, omega) scatter of each state in the block
    nu: float
    t_const: float
    # per state: (y_n, y_w, c00, c01, c11), relaxed then tensed
    taps: tuple[tuple[NDArray, ...], ...]
    sources: tuple[str, ...]
    # tensed taps with a third mode: their indices among the tensed taps, and
    # z = (ln n, ln omega_n, ln(omega_n3 / omega_n)) with its covariance
    mode3_idx: NDArray = np.zeros(0, dtype=int)
    y3: NDArray = np.zeros((0, 3))
    c3: NDArray = np.zeros((0, 3, 3))
    t3_const: float = 0.0
    own_ratio3: bool = False  # sigma_ratio3 a parameter (else half the tensed sigma_omega)


def mode3_coordinates(est: TapEstimate) -> tuple[NDArray, NDArray] | None:
    r"""A tensed tap's ``z = (ln n, ln omega_n, ln(omega_n3/omega_n))`` and covariance.

    From the tap's stage-1 Gaussian in ``(ln n, ln omega_n, *extras)`` when its model
    has a third mode (``extra_names`` has :data:`MODE3`), marginal over the other
    extras; ``None`` otherwise (or when the covariance is not positive definite).
    The ratio of mode 3's natural frequency to mode 1's is
    :math:`\sqrt{(1 + 9\Pi_T)/(1 + \Pi_T)}` in the paper's model (PHYSICS.md
    section 7), so it measures ``Pi_T`` within one tap.
    """
    if MODE3 not in est.extra_names or est.mean_full is None or est.cov_full is None:
        return None
    idx = [0, 1, 2 + est.extra_names.index(MODE3)]
    y = np.asarray(est.mean_full, dtype=float)[idx]
    c = np.asarray(est.cov_full, dtype=float)[np.ix_(idx, idx)]
    a = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, -1.0, 1.0]])
    z, cz = a @ y, a @ c @ a.T
    cz = 0.5 * (cz + cz.T)
    if not (np.all(np.isfinite(z)) and np.all(np.isfinite(cz))):
        return None
    if np.linalg.eigvalsh(cz)[0] <= 0:
        return None
    return z, cz


def _compile(
    relaxed: Sequence[TapEstimate],
    tensed: Sequence[TapEstimate],
    model: str,
    prior: StatePrior,
    mode3: bool = True,
) -> _Spec:
    shared_scatter = model != "single" and min(len(relaxed), len(tensed)) < (
        MIN_TAPS_PER_STATE_SCATTER
    )
    m3 = [] if model == "single" or not mode3 else [mode3_coordinates(t) for t in tensed]
    idx3 = np.array([i for i, v in enumerate(m3) if v is not None], dtype=int)
    own3 = idx3.size >= MIN_TAPS_PER_STATE_SCATTER  # else sigma_ratio3 = sigma_omega / 2
    names = _names(model, shared_scatter, own3)
    d = len(names)
    lf, lb = np.log(prior.f0_hz), np.log(prior.beta_0)
    lo, hi = np.full(d, -np.inf), np.full(d, np.inf)
    lo[:2], hi[:2] = (lf[0], lb[0]), (lf[1], lb[1])
    const = -math.log(lf[1] - lf[0]) - math.log(lb[1] - lb[0])
    sig = 2
    if model != "single":
        lo[2], hi[2] = prior.log1p_Pi_T
        const -= math.log(prior.log1p_Pi_T[1] - prior.log1p_Pi_T[0])
        sig = 3
        if model == "joint":
            const -= math.log(prior.r_alpha_log_sd * math.sqrt(_TWO_PI))
            sig = 4
        elif model == "decrement":
            lo[3], hi[3] = lf
            const -= math.log(lf[1] - lf[0])
            sig = 4
        elif model == "sls":  # u ~ Gamma(2, scale): u exp(-u / scale) / scale^2
            lo[3], hi[3] = 0.0, 1.5
            const -= 2.0 * math.log(prior.layer_u_scale)
            sig = 4
    n_sig = d - sig - (1 if own3 else 0)
    sc = np.array([prior.scatter_n_scale, prior.scatter_omega_scale] * (n_sig // 2))
    lo[sig:], hi[sig:] = math.log(1e-5), math.log(2.0)
    const += float(np.sum(math.log(2 / math.sqrt(_TWO_PI)) - np.log(sc)))
    if own3:  # sigma ~ Gamma(2, scale): sigma exp(-sigma / scale) / scale^2
        lo[-1], hi[-1] = 0.0, 0.5
        const -= 2.0 * math.log(prior.scatter_ratio3_scale)
        sc = np.append(sc, prior.scatter_ratio3_scale)
    nu = prior.nu
    t_const = gammaln((nu + 2) / 2) - gammaln(nu / 2) - math.log(nu * math.pi)
    t3_const = gammaln((nu + 3) / 2) - gammaln(nu / 2) - 1.5 * math.log(nu * math.pi)
    groups = (relaxed,) if model == "single" else (relaxed, tensed)
    taps = []
    for ts in groups:
        y = np.array([t.mean for t in ts]).reshape(-1, 2)
        c = np.array([t.cov for t in ts]).reshape(-1, 2, 2)
        taps.append((y[:, 0], y[:, 1], c[:, 0, 0], c[:, 0, 1], c[:, 1, 1]))
    sources = tuple(
        f"{st}:{t.source}" for st, ts in zip(_STATES, groups, strict=False) for t in ts
    )
    sig_cols = (0, 1, 0, 1) if shared_scatter or model == "single" else (0, 1, 2, 3)
    y3 = np.array([m3[i][0] for i in idx3]).reshape(-1, 3)  # type: ignore[index]
    c3 = np.array([m3[i][1] for i in idx3]).reshape(-1, 3, 3)  # type: ignore[index]
    return _Spec(
        model,
        names,
        lo,
        hi,
        const,
        prior.layer_u_scale if model == "sls" else prior.r_alpha_log_sd,
        sig,
        sc**2,
        sig_cols,
        nu,
        t_const,
        tuple(taps),
        sources,
        idx3,
        y3,
        c3,
        t3_const,
        own3,
    )


def _sigmas(theta: NDArray, spec: _Spec) -> NDArray:
    """Tap scatter ``(sigma_n, sigma_omega)`` of relaxed then tensed, shape (K, 4)."""
    return np.exp(theta[:, spec.sig :])[:, list(spec.sig_cols)]


def _means(theta: NDArray, spec: _Spec | str) -> dict[str, NDArray]:
    r"""State means :math:`(\ln n, \ln\omega_n)` for rows of ``theta`` (shape (K, d)).

    With tensed third-mode taps also ``ln_r3``, the log ratio of mode 3's natural
    frequency to mode 1's; ``sls`` also returns the physical ``ln_Pi_d`` and
    ``ln_w0_phys`` (:math:`\ln\sqrt{k/M}`). ``nan`` where a mode does not oscillate.
    """
    model = spec if isinstance(spec, str) else spec.model
    has3 = not isinstance(spec, str) and spec.mode3_idx.size > 0
    lf0, lb0 = theta[:, 0], theta[:, 1]
    lq0 = 0.5 * np.log(_TWO_PI**2 + np.exp(2.0 * lb0))
    ln_n0 = lb0 - lq0
    ln_w0 = lf0 + lq0  # omega_0 = f0 sqrt(4 pi^2 + beta0^2)
    out = {"ln_n0": ln_n0, "ln_w0": ln_w0}
    if model == "single":
        return out
    half = 0.5 * theta[:, 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        if model == "sls":
            pt = np.expm1(theta[:, 2])
            kap = [np.ones_like(pt), 1.0 + pt] + ([1.0 + 9.0 * pt] if has3 else [])
            x = layer_root(np.exp(ln_n0)[:, None], theta[:, 3, None], np.stack(kap, axis=1))
            ax = np.abs(x)
            ln_n = np.log(-x.real) - np.log(ax)
            ln_w = ln_w0[:, None] + np.log(ax)
            out = {
                "ln_n0": ln_n[:, 0],
                "ln_w0": ln_w[:, 0],
                "ln_nt": ln_n[:, 1],
                "ln_wt": ln_w[:, 1],
                "ln_Pi_d": ln_n0,
                "ln_w0_phys": ln_w0,
            }
            if has3:
                out["ln_r3"] = np.log(ax[:, 2]) - np.log(ax[:, 1])
            return out
        if model == "joint":
            out["ln_nt"] = ln_n0 + theta[:, 3] - half
            out["ln_wt"] = ln_w0 + half
        elif model == "shared":
            out["ln_nt"] = ln_n0 - half
            out["ln_wt"] = ln_w0 + half
        else:  # decrement: n from Pi_T, tensed damped frequency free
            ln_nt = ln_n0 - half
            out["ln_nt"] = ln_nt
            n2 = np.exp(2.0 * np.minimum(ln_nt, 0.0))
            out["ln_wt"] = theta[:, 3] + math.log(_TWO_PI) - 0.5 * np.log1p(-n2)
        if has3:  # omega_3^2 / omega_1^2 = (1 + 9 Pi_T) / (1 + Pi_T)
            pt = np.expm1(theta[:, 2])
            out["ln_r3"] = 0.5 * (np.log1p(9.0 * pt) - theta[:, 2])
    return out


def _tap_terms(
    theta: NDArray, spec: _Spec, m: dict[str, NDArray] | None = None
) -> tuple[NDArray, NDArray, NDArray]:
    r"""Per tap: squared Mahalanobis distance, log determinant of :math:`S_s + C_i`, dimension.

    Shapes (K, N), (K, N), (N,). Tensed taps with a third mode have three coordinates
    (:func:`mode3_coordinates`; the third scatter is ``sigma_ratio3``), the others two.
    """
    m = _means(theta, spec) if m is None else m
    sig2 = _sigmas(theta, spec) ** 2
    keys = (("ln_n0", "ln_w0"), ("ln_nt", "ln_wt"))
    m2s, dets = [], []
    for s, (y_n, y_w, c00, c01, c11) in enumerate(spec.taps):
        dn = y_n[None, :] - m[keys[s][0]][:, None]
        dw = y_w[None, :] - m[keys[s][1]][:, None]
        a = c00[None, :] + sig2[:, 2 * s, None]
        c = c11[None, :] + sig2[:, 2 * s + 1, None]
        det = a * c - c01 * c01
        m2s.append((c * dn * dn - 2.0 * c01 * dn * dw + a * dw * dw) / det)
        dets.append(np.log(det))
    dim = np.full(sum(t[0].size for t in spec.taps), 2)
    if spec.mode3_idx.size:
        mu = np.stack([m["ln_nt"], m["ln_wt"], m["ln_r3"]], axis=1)  # (K, 3)
        r2 = theta[:, -1] ** 2 if spec.own_ratio3 else 0.25 * sig2[:, 3]
        s3 = np.stack([sig2[:, 2], sig2[:, 3], r2], axis=1)
        cov = spec.c3[None] + s3[:, None, :, None] * np.eye(3)  # (K, N3, 3, 3)
        diff = spec.y3[None] - mu[:, None, :]
        chol = np.linalg.cholesky(cov)
        w = np.linalg.solve(chol, diff[..., None])[..., 0]
        m2s[1][:, spec.mode3_idx] = np.sum(w * w, axis=-1)
        dets[1][:, spec.mode3_idx] = 2.0 * np.sum(
            np.log(np.diagonal(chol, axis1=-2, axis2=-1)), axis=-1
        )
        dim[spec.taps[0][0].size + spec.mode3_idx] = 3
    return np.concatenate(m2s, axis=1), np.concatenate(dets, axis=1), dim


def _pointwise(theta: NDArray, spec: _Spec, m: dict[str, NDArray] | None = None) -> NDArray:
    r"""Per-tap log-likelihood :math:`t_\nu(y_i \mid \mu_s, S_s + C_i)`, shape (K, N).

    ``m`` are the state means of ``theta`` if the caller has them already; taps with
    a third mode enter with three coordinates (:func:`_tap_terms`).
    """
    m2, logdet, dim = _tap_terms(theta, spec, m)
    const = np.where(dim == 3, spec.t3_const, spec.t_const)
    return const - 0.5 * logdet - 0.5 * (spec.nu + dim) * np.log1p(m2 / spec.nu)


def _log_prior(theta: NDArray, spec: _Spec) -> NDArray:
    """Log prior density of rows of theta known to lie in the box."""
    n3 = 1 if spec.own_ratio3 else 0
    ls = theta[:, spec.sig : theta.shape[1] - n3]
    lp = spec.const + np.sum(ls - 0.5 * np.exp(2.0 * ls) / spec.sig_scale2[: ls.shape[1]], axis=1)
    if n3:
        with np.errstate(divide="ignore"):
            lp = lp + np.log(theta[:, -1]) - theta[:, -1] / math.sqrt(spec.sig_scale2[-1])
    if spec.model == "joint":
        lp = lp - 0.5 * (theta[:, 3] / spec.r_sd) ** 2
    elif spec.model == "sls":
        with np.errstate(divide="ignore"):
            lp = lp + np.log(theta[:, 3]) - theta[:, 3] / spec.r_sd
    return lp


def _log_posterior_factory(spec: _Spec):
    """Vectorised log posterior of theta (walkers in rows)."""

    def log_prob(theta: NDArray) -> NDArray:
        theta = np.atleast_2d(theta)
        ok = np.all((theta >= spec.lo) & (theta <= spec.hi), axis=1)
        out = np.full(theta.shape[0], -np.inf)
        if not ok.any():
            return out
        th = theta[ok]
        m = _means(th, spec)
        if spec.model != "single":  # every mode must oscillate
            keep = (m["ln_nt"] < 0) & np.all(np.isfinite(np.stack(list(m.values()))), axis=0)
            ok[ok] = keep
            th, m = th[keep], {k: v[keep] for k, v in m.items()}
        if th.shape[0]:
            out[ok] = _log_prior(th, spec) + _pointwise(th, spec, m).sum(axis=1)
        return out

    return log_prob


def _initial_theta(
    relaxed: Sequence[TapEstimate],
    tensed: Sequence[TapEstimate],
    spec: _Spec,
    layer_u: float = 0.15,
) -> NDArray:
    """A start from per-state medians of the tap estimates (clipped into the box)."""
    b0 = float(np.median([t.beta for t in relaxed]))
    f0 = float(np.median([t.f_hz for t in relaxed]))

    def spread(ts, k):
        v = np.array([t.mean[k] for t in ts])
        mad = robust_sd(v) if v.size > 1 else 0.0
        return math.log(max(mad, 0.005))

    x = [math.log(f0), math.log(b0)]
    sig = [spread(relaxed, 0), spread(relaxed, 1)]
    if spec.model != "single":
        y0 = np.median([t.mean for t in relaxed], axis=0)
        yt = np.median([t.mean for t in tensed], axis=0)
        l1p = 2 * (y0[0] - yt[0]) if spec.model == "decrement" else 2 * (yt[1] - y0[1])
        x.append(l1p)
        if spec.model == "joint":
            x.append(float(yt[0] - y0[0] + 0.5 * l1p))
        elif spec.model == "decrement":
            x.append(math.log(float(np.median([t.f_hz for t in tensed]))))
        elif spec.model == "sls":
            x.append(layer_u)
        if spec.sig_cols == (0, 1, 2, 3):
            sig += [spread(tensed, 0), spread(tensed, 1)]
        else:  # one scatter for both states
            sig = [max(sig[0], spread(tensed, 0)), max(sig[1], spread(tensed, 1))]
        if spec.own_ratio3:
            sig.append(0.005)
    start = np.array(x + sig)
    span = np.where(np.isfinite(spec.hi - spec.lo), spec.hi - spec.lo, 1.0)
    return np.clip(start, spec.lo + 1e-3 * span, spec.hi - 1e-3 * span)


def _to_physical(ln_n: NDArray, ln_w: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """``(n, omega_n, beta, f_hz)`` from log damping ratio and log natural frequency."""
    n = np.exp(np.minimum(ln_n, -1e-12))
    w = np.exp(ln_w)
    return n, w, np.asarray(beta_from_n(n)), w * np.sqrt(1.0 - n * n) / _TWO_PI


def _derived(samples: NDArray, spec: _Spec) -> dict[str, NDArray]:
    """Posterior variables from sampled parameters, shape (chains, draws, d)."""
    shape = samples.shape[:2]
    th = samples.reshape(-1, samples.shape[-1])
    m = _means(th, spec)
    n0, w0, b0, f0 = _to_physical(m["ln_n0"], m["ln_w0"])
    sg = _sigmas(th, spec)
    out = {
        "Pi_d": np.exp(m["ln_Pi_d"]) if spec.model == "sls" else n0,
        "beta_0": b0,
        "f0_hz": f0,
        "n_0": n0,
        "omega_0": w0,
        "sigma_n_relaxed": sg[:, 0],
        "sigma_omega_relaxed": sg[:, 1],
    }
    if spec.model != "single":
        nt, wt, bt, ft = _to_physical(m["ln_nt"], m["ln_wt"])
        pt_freq = wt**2 / w0**2 - 1.0
        pt_dec = n0**2 / nt**2 - 1.0
        pt = {"decrement": pt_dec, "sls": np.expm1(th[:, 2])}.get(spec.model, pt_freq)
        out.update(
            {
                "Pi_T": pt,
                "Pi_T_decrement": pt_dec,
                "Pi_T_frequency": pt_freq,
                "r_alpha": (nt * wt) / (n0 * w0),
                "beta": bt,
                "f_hz": ft,
                "n": nt,
                "omega": wt,
                "sigma_n_tensed": sg[:, 2],
                "sigma_omega_tensed": sg[:, 3],
            }
        )
        if spec.mode3_idx.size:
            out["sigma_ratio3"] = th[:, -1] if spec.own_ratio3 else 0.5 * sg[:, 3]
            out["omega3_ratio"] = np.exp(m["ln_r3"])
        if spec.model == "sls":
            u = th[:, 3]
            out["layer_u"] = u
            out["B_s"] = u / np.exp(m["ln_w0_phys"])
    return {k: v.reshape(shape) for k, v in out.items()}


def _predictive(samples: NDArray, spec: _Spec, gen: np.random.Generator) -> dict[str, NDArray]:
    r"""Posterior predictive: a new tap per state, and a replicate of every tap's estimate.

    A new tap: :math:`y \sim t_\nu(\mu_s, S_s)`; a replicate of tap ``i``:
    :math:`y_i^{rep} \sim t_\nu(\mu_s, S_s + C_i)` (the likelihood's own form, in the
    two coordinates of mode 1).
    """
    shape = samples.shape[:2]
    th = samples.reshape(-1, samples.shape[-1])
    K = th.shape[0]
    m = _means(th, spec)
    sg = _sigmas(th, spec)
    keys = (("ln_n0", "ln_w0"), ("ln_nt", "ln_wt"))
    out: dict[str, NDArray] = {}
    reps_b, reps_f = [], []
    for si, (y_n, _, c00, c01, c11) in enumerate(spec.taps):
        name = _STATES[si]
        mu_n, mu_w = m[keys[si][0]], m[keys[si][1]]
        sn, sw = sg[:, 2 * si], sg[:, 2 * si + 1]
        g = np.sqrt(gen.chisquare(spec.nu, K) / spec.nu)
        z = gen.standard_normal((K, 2))
        _, _, b, f = _to_physical(mu_n + sn * z[:, 0] / g, mu_w + sw * z[:, 1] / g)
        out[f"beta_new_{name}"] = b.reshape(shape)
        out[f"f_hz_new_{name}"] = f.reshape(shape)
        N = y_n.size
        cov = np.stack([np.stack([c00, c01], -1), np.stack([c01, c11], -1)], -2)
        cov = cov + np.zeros((K, N, 2, 2))
        cov[..., 0, 0] += sn[:, None] ** 2
        cov[..., 1, 1] += sw[:, None] ** 2
        L = np.linalg.cholesky(cov)
        e = np.einsum("knij,knj->kni", L, gen.standard_normal((K, N, 2)))
        gg = np.sqrt(gen.chisquare(spec.nu, (K, N)) / spec.nu)
        _, _, b, f = _to_physical(mu_n[:, None] + e[..., 0] / gg, mu_w[:, None] + e[..., 1] / gg)
        reps_b.append(b)
        reps_f.append(f)
    out["tap_beta"] = np.concatenate(reps_b, axis=1).reshape(*shape, -1)
    out["tap_f_hz"] = np.concatenate(reps_f, axis=1).reshape(*shape, -1)
    return out
