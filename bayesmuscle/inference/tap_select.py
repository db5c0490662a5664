r"""Fitting the tap model family and choosing a model per tap by its Laplace evidence.

Fit of one model (:func:`fit_model`)
    The posterior mode of the nonlinear parameters :math:`\phi` (``tap_family``) by a
    batched Newton method: each iteration evaluates the log marginal likelihood on a
    finite-difference stencil of :math:`d^2 + d + 1` points in one vectorised call
    (centre, :math:`\pm h_i e_i`, :math:`\pm(h_ie_i + h_je_j)`), takes the gradient and
    Hessian from it, steps along the (eigenvalue-floored) Newton direction with a
    three-point line search, and re-scales the steps to half the current posterior
    standard deviations. The line search evaluates the stencil only at the point it
    accepts (:func:`_line_search`), and a search state met before is not evaluated
    again. The Hessian at the mode, taken on the posterior's own scale, gives the
    Laplace covariance :math:`\Sigma = (-\nabla^2 \ln p)^{-1}`.

Criterion: the Laplace evidence
    .. math::

        \ln Z_M \approx \ln p(y\mid\hat\phi, M) + \ln p(\hat\phi\mid M)
            + \tfrac d2\ln 2\pi + \tfrac12\ln|\Sigma| + \ln P_{\text{box}},

    with the proper priors of :class:`~bayesmuscle.inference.tap_family.FamilyPrior` and
    the g-prior on the linear parameters (:func:`~bayesmuscle.inference.tap_family.
    family_log_marginal`); :math:`P_{\text{box}}` is the mass of the Gaussian inside the
    prior box (product over the coordinates; it matters only for a mode at a bound).
    Every model has the same prior probability, so evidence ranks the models by their
    posterior probability; the search below keeps a term unless the model with it is
    more than :data:`INCLUDE_MARGIN` (ln 3) below the best evidence found.

Search (:func:`select_model`)
    Forward selection from the one-mode white-noise model, at most
    :data:`MAX_ROUNDS` rounds. In each round the residuals of the current model screen
    the terms not yet in it, each by a cheap score statistic on the prewhitened
    residuals: the lag-1 autocorrelation (noise), the periodogram against a damped
    complex exponential in ``[1.2, 3.2] x f1`` (mode 3, both decay options), and the
    reduction of the residual sum of squares by one exponential column from a grid
    (relaxation, creep). Screened terms are fitted (from the current mode and the
    screen's estimate) and the one of highest evidence is added if the model stays
    within :data:`INCLUDE_MARGIN` of the best evidence found (an asymmetric loss: a
    missing term biases, a superfluous one only widens); the search stops otherwise.
    Screening thresholds (:data:`SCREEN`) are below the evidence's own Occam penalty,
    so they only spare fits that could not win (the relaxation term, small and
    correlated with the decrement, is nearly always tried).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.special import ndtr

from .tap_data import TapData
from .tap_family import FamilyPrior, TapModel
from .tap_linear import family_conditional, family_log_marginal, family_mean_signal, innovations

__all__ = [
    "INCLUDE_MARGIN",
    "MAX_ROUNDS",
    "SCREEN",
    "ModelFit",
    "Selection",
    "fit_model",
    "log_posterior_function",
    "select_model",
]

_TWO_PI = 2.0 * math.pi
#: Largest number of forward-selection rounds (terms added).
MAX_ROUNDS = 4
#: A term is added while the model stays within this many nats of log evidence of the
#: best model fitted (posterior odds 1 : 3): leaving out a term that is present biases
#: the decrement, adding one that is absent only widens its interval a little, so the
#: decision that minimises the expected loss, with a loss ratio of 3, adds a term down
#: to a posterior probability of 1/4.
INCLUDE_MARGIN = math.log(3.0)
#: Screening thresholds: score statistics (chi-square-like, in units of the noise
#: variance) a term must exceed to be fitted, and the lag-1 autocorrelation (times
#: sqrt N) for the AR(1) noise model.
SCREEN = {"mode3": 12.0, "relaxation": 2.0, "creep": 6.0, "rho_z": 3.0}
#: A second periodogram peak is tried as mode 1 if its power is at least this
#: fraction of the highest one's.
SECOND_PEAK = 0.1
#: Newton iterations per fit, and the convergence tolerance on the predicted gain [nats].
MAX_NEWTON = 15
GAIN_TOL = 1e-4
#: Typical posterior standard deviations, the first finite-difference steps of a
#: coordinate that has no estimate yet.
_FIRST_STEP = {
    "ln_beta": 0.02,
    "ln_f_hz": 0.003,
    "ln_f3_ratio": 0.01,
    "ln_alpha3_ratio": 0.1,
    "ln_relaxation_rate_per_s": 0.1,
    "ln_creep_rate_per_s": 0.2,
    "rho": 0.02,
}


class ModelFit(NamedTuple):
    r"""The Laplace approximation of one model's posterior of :math:`\phi`.

    Attributes
    ----------
    model : TapModel
    phi : numpy.ndarray
        Posterior mode, shape ``(dim,)`` (order :attr:`TapModel.names`).
    cov : numpy.ndarray
        Laplace covariance, shape ``(dim, dim)``.
    log_post : float
        :math:`\ln p(y\mid\hat\phi) + \ln p(\hat\phi)` (normalised prior).
    log_evidence : float
        Laplace evidence (module docstring).
    n_evals : int
        Log-likelihood evaluations spent.
    converged : bool
        Newton's predicted gain fell below :data:`GAIN_TOL` at a negative-definite Hessian.
    """

    model: TapModel
    phi: NDArray[np.float64]
    cov: NDArray[np.float64]
    log_post: float
    log_evidence: float
    n_evals: int
    converged: bool

    @property
    def sd(self) -> NDArray[np.float64]:
        r"""Laplace standard deviations of :math:`\phi`."""
        return np.sqrt(np.diag(self.cov))


def _smooth_log_prior(prior: FamilyPrior, phi: NDArray) -> NDArray:
    """The prior's log density without its box (smooth: for finite differences)."""
    if prior.mode1.shape == "log-uniform":
        return np.zeros(phi.shape[0])
    return phi[:, 0] + phi[:, 1]


def log_posterior_function(
    model: TapModel, data: TapData, prior: FamilyPrior
) -> Callable[[NDArray], NDArray]:
    r"""Vectorised :math:`\ln p(y\mid\phi) + \ln p(\phi)` (normalised; ``-inf`` off the box)."""
    box = prior.bounds(model, data.dt_s)

    def log_prob(phi: NDArray) -> NDArray:
        x = np.atleast_2d(phi)
        inside = np.all((x >= box[0]) & (x <= box[1]), axis=1)
        out = np.full(x.shape[0], -np.inf)
        if inside.any():
            xi = x[inside]
            out[inside] = family_log_marginal(model, xi, data) + prior.log_density(
                model, xi, data.dt_s
            )
        return out

    return log_prob


def _stencil(d: int) -> NDArray:
    rows = [np.zeros(d)]
    eye = np.eye(d)
    rows += list(eye) + list(-eye)
    for i in range(d):
        for j in range(i + 1, d):
            rows.append(eye[i] + eye[j])
            rows.append(-eye[i] - eye[j])
    return np.array(rows)


_STENCILS = {d: _stencil(d) for d in range(1, 9)}


def _derivatives(fv: NDArray, h: NDArray) -> tuple[NDArray, NDArray]:
    """Gradient and Hessian from the values on :func:`_stencil` with steps ``h``."""
    d = h.size
    f0, fp, fm = fv[0], fv[1 : 1 + d], fv[1 + d : 1 + 2 * d]
    grad = (fp - fm) / (2 * h)
    hess = np.diag((fp + fm - 2 * f0) / (h * h))
    k = 1 + 2 * d
    for i in range(d):
        for j in range(i + 1, d):
            fpp, fmm = fv[k], fv[k + 1]
            k += 2
            hij = (fpp + fmm - fp[i] - fm[i] - fp[j] - fm[j] + 2 * f0) / (2 * h[i] * h[j])
            hess[i, j] = hess[j, i] = hij
    return grad, hess


#: Step fractions of the line search, tried in order (0: stay, only the steps change).
_SHRINKS = (1.0, 0.3, 0.1)


def _line_search(
    objective: Callable[[NDArray], NDArray],
    x: NDArray,
    f0: float,
    delta: NDArray,
    box: NDArray,
    offsets: NDArray | None,
    expect_full: bool,
) -> tuple[NDArray, NDArray, int]:
    r"""The first of ``x + s delta``, :math:`s \in` :data:`_SHRINKS`, not below ``f0``, else ``x``.

    Returns the point, the objective on its stencil (``point + offsets``; ``None``: at the
    point only) and the evaluations spent. The result is that of trying every step with
    its whole stencil in turn, at a fraction of the cost: one call takes the objective at
    the steps' end points and, on speculation, the stencil of the likely outcome -- the
    full step (``expect_full``: the Hessian is negative definite, the fit converging) or
    staying at ``x`` (the usual outcome before, where the Newton step overshoots); a
    second call, if the guess was wrong, the stencil of the point accepted.
    """
    trials = np.array([np.clip(x + s * delta, box[0], box[1]) for s in _SHRINKS])
    x_stay = np.clip(x, box[0], box[1])
    if not np.any(delta):
        fv = objective(trials[0] + (np.zeros((1, x.size)) if offsets is None else offsets))
        return trials[0], fv, fv.size
    points = [*trials, x_stay]
    guess = 0 if expect_full else len(trials)
    spec = np.zeros((0, x.size)) if offsets is None else points[guess] + offsets
    vals = objective(np.vstack([trials, spec]))
    centres = vals[: len(trials)]
    ok = np.flatnonzero(centres >= f0 - 1e-9)
    chosen = int(ok[0]) if ok.size else len(trials)
    if offsets is None:  # the last iteration: only the point is used
        return points[chosen], np.array([centres[min(chosen, len(trials) - 1)]]), vals.size
    if chosen == guess:
        return points[chosen], vals[len(trials) :], vals.size
    fv = objective(points[chosen] + offsets)
    return points[chosen], fv, vals.size + fv.size


def fit_model(
    model: TapModel,
    data: TapData,
    prior: FamilyPrior,
    start: NDArray,
    step: NDArray | None = None,
) -> ModelFit:
    """Posterior mode and Laplace approximation of one model (module docstring).

    Parameters
    ----------
    model : TapModel
    data : TapData
    prior : FamilyPrior
    start : numpy.ndarray
        Starting point, shape ``(dim,)`` (clipped into the prior box).
    step : numpy.ndarray, optional
        First finite-difference steps (about half the posterior sd; default from
        typical values).

    Returns
    -------
    ModelFit
    """
    d = model.dim
    box = prior.bounds(model, data.dt_s)
    width = box[1] - box[0]
    names = model.names
    h = np.array([_FIRST_STEP[n] for n in names]) if step is None else np.array(step, float)
    h = np.clip(h, 1e-6 * width, 0.05 * width)
    x = np.clip(np.asarray(start, dtype=float), box[0], box[1])
    stencil = _STENCILS[d]

    def objective(pts: NDArray) -> NDArray:
        return family_log_marginal(model, pts, data) + _smooth_log_prior(prior, pts)

    n_evals = 0
    converged = False
    hess = -np.diag(1.0 / (2 * h) ** 2)
    floor = 1.0 / (width * width).max()
    fv = objective(x + stencil * h)
    n_evals += fv.size
    stalled = False
    seen: dict[bytes, tuple[NDArray, NDArray]] = {}
    last_full = True
    for it in range(MAX_NEWTON):
        if not np.isfinite(fv[0]):
            break
        if not np.all(np.isfinite(fv)):
            h = 0.5 * h
            fv = objective(x + stencil * h)
            n_evals += fv.size
            continue
        grad, hess = _derivatives(fv, h)
        w, v = np.linalg.eigh(-hess)
        wf = np.maximum(w, floor)
        sd = np.sqrt(np.maximum(np.einsum("ij,j,ij->i", v, 1.0 / wf, v), 1e-300))
        # active set: coordinates at a bound whose gradient points out of the box
        tiny = 1e-9 * width
        active = ((x <= box[0] + tiny) & (grad < 0)) | ((x >= box[1] - tiny) & (grad > 0))
        free = ~active
        delta = np.zeros(d)
        if free.any():
            sub = -hess[np.ix_(free, free)]
            ws, vs = np.linalg.eigh(sub)
            delta[free] = vs @ ((vs.T @ grad[free]) / np.maximum(ws, floor))
        gain = 0.5 * float(grad @ delta)
        h_new = np.clip(0.5 * sd, 1e-6 * width, 0.05 * width)
        steps_ok = np.all(((h_new < 2.5 * h) & (h_new > 0.4 * h)) | active)
        if gain < GAIN_TOL and ((w.min() > 0 and steps_ok) or stalled):
            converged = bool(w.min() > 0)
            break
        stalled = gain < GAIN_TOL
        # a step of at most 4 posterior sd (or a quarter of the box) per coordinate
        lim = np.max(np.abs(delta) / np.minimum(4 * sd + 4 * h, 0.25 * width))
        if lim > 1:
            delta = delta / lim
        if gain < GAIN_TOL:  # at the mode already: only the steps change
            delta = 0.0 * delta
        # the iteration is deterministic in (x, h): a state met before (the search
        # cycling between the same points, as it does where the Hessian is not
        # negative definite) repeats its line search exactly, so its result is reused
        key = b"".join(a.tobytes() for a in (x, delta, h_new, fv[:1]))
        if key not in seen:
            # after the last iteration only the point is used (the covariance comes from
            # the Hessian above), so its line search needs the centres only
            offsets = stencil * h_new if it < MAX_NEWTON - 1 else None
            x_new, fv_new, used = _line_search(
                objective, x, fv[0], delta, box, offsets, expect_full=last_full and w.min() > 0
            )
            n_evals += used
            # outcomes come in runs: far from the mode the Newton step fails, near it
            # the full step is taken (the guess of the next line search)
            last_full = bool(np.array_equal(x_new, np.clip(x + delta, box[0], box[1])))
            seen[key] = (x_new, fv_new)
        x_new, fv_new = seen[key]
        x, fv, h = x_new, fv_new, h_new
    # Laplace covariance from the last Hessian (negative definite where the fit converged)
    w, v = np.linalg.eigh(-hess)
    floor = 1.0 / (width * width).max()
    cov = v @ np.diag(1.0 / np.maximum(w, floor)) @ v.T
    cov = 0.5 * (cov + cov.T)
    log_prior = float(prior.log_density(model, x[None], data.dt_s)[0])
    log_lik = float(family_log_marginal(model, x[None], data)[0])
    log_post = log_lik + log_prior
    sd = np.sqrt(np.diag(cov))
    with np.errstate(divide="ignore"):
        box_mass = float(
            np.sum(np.log(np.maximum(ndtr((box[1] - x) / sd) - ndtr((box[0] - x) / sd), 1e-300)))
        )
    sign, logdet = np.linalg.slogdet(cov)
    log_ev = log_post + 0.5 * d * math.log(_TWO_PI) + 0.5 * logdet + box_mass
    if not (np.isfinite(log_ev) and sign > 0):
        log_ev = -math.inf
    return ModelFit(model, x, cov, log_post, float(log_ev), n_evals, converged)


# ---------------------------------------------------------------------------
# starting point of mode 1
# ---------------------------------------------------------------------------


def _periodogram_peaks(y: NDArray, dt_s: float, band_hz: tuple[float, float], k: int = 2):
    """Frequencies [Hz] of the ``k`` highest local maxima of the zero-padded periodogram."""
    n_fft = 1 << max(12, math.ceil(math.log2(8 * y.size)))
    spec = np.abs(np.fft.rfft(y - y.mean(), n_fft)) ** 2
    freqs = np.fft.rfftfreq(n_fft, dt_s)
    idx = np.flatnonzero((freqs >= band_hz[0]) & (freqs <= band_hz[1]))
    s = spec[idx]
    interior = (s[1:-1] >= s[:-2]) & (s[1:-1] >= s[2:])
    peaks = np.flatnonzero(interior) + 1
    if peaks.size == 0:
        peaks = np.array([int(np.argmax(s))])
    peaks = peaks[np.argsort(s[peaks])[::-1][:k]]
    peaks = peaks[s[peaks] >= SECOND_PEAK * s[peaks[0]]]
    out = []
    df = freqs[1]
    for p in peaks:
        i = idx[p]
        if 0 < i < spec.size - 1:
            a, b, c = np.log(spec[i - 1 : i + 2] + 1e-300)
            den = a - 2 * b + c
            off = 0.5 * (a - c) / den if den < 0 else 0.0
            out.append(freqs[i] + float(np.clip(off, -0.5, 0.5)) * df)
        else:
            out.append(freqs[i])
    return out


def fit_mode1(data: TapData, prior: FamilyPrior) -> ModelFit:
    """Fit of the one-mode white-noise model from the periodogram's two highest peaks.

    For each peak: the best decrement of a 16-point log grid over the prior at the
    peak's frequency, the best frequency of an 81-point grid within 4 % of the peak at
    that decrement, and the best decrement again start :func:`fit_model`; the higher
    posterior wins.
    """
    model = TapModel()
    lb = prior.mode1.log_bounds
    lbeta = np.linspace(lb[0, 0], lb[1, 0], 18)[1:-1]
    best: ModelFit | None = None
    for f in _periodogram_peaks(data.acceleration_m_s2, data.dt_s, prior.mode1.f_hz):
        lf = float(np.clip(math.log(f), lb[0, 1], lb[1, 1]))
        # decrement on a grid at the peak, then frequency on a fine grid around it (the
        # peak of a damped, finite record is off f by up to a fraction of 1/T), then
        # the decrement again: a start inside the likelihood's quadratic core
        grid = np.stack([lbeta, np.full_like(lbeta, lf)], axis=1)
        lb_best = grid[int(np.argmax(family_log_marginal(model, grid, data))), 0]
        lfs = np.clip(lf + np.linspace(-0.04, 0.04, 81), lb[0, 1], lb[1, 1])
        grid = np.stack([np.full_like(lfs, lb_best), lfs], axis=1)
        lf = float(grid[int(np.argmax(family_log_marginal(model, grid, data))), 1])
        grid = np.stack([lbeta, np.full_like(lbeta, lf)], axis=1)
        start = grid[int(np.argmax(family_log_marginal(model, grid, data)))]
        fit = fit_model(model, data, prior, start)
        if best is None or fit.log_post > best.log_post:
            best = fit
    assert best is not None
    return best


# ---------------------------------------------------------------------------
# screening and forward selection
# ---------------------------------------------------------------------------


def residual_at_mode(fit: ModelFit, data: TapData) -> tuple[NDArray, NDArray, float]:
    """Residual window, fitted mean [m/s^2] and the AR(1) coefficient at the mode."""
    cond = family_conditional(fit.model, fit.phi[None], data)
    mu = family_mean_signal(fit.model, fit.phi[None], cond.coef, data)[0]
    return data.acceleration_m_s2 - mu, mu, float(cond.rho[0])


def _lag1(r: NDArray) -> float:
    r = r - r.mean()
    return float(r[:-1] @ r[1:] / (r @ r))


def _exp_score(e: NDArray, rho: float, rates: NDArray, t: NDArray) -> tuple[float, float]:
    """Best score of one prewhitened exponential column (centred on the constant)."""
    one = innovations(np.ones_like(t), rho)
    cols = innovations(np.exp(-np.outer(rates, t)), rho)
    cols = cols - np.outer(cols @ one / (one @ one), one)
    ec = e - one * (e @ one) / (one @ one)
    s2 = float(ec @ ec) / ec.size
    score = (cols @ ec) ** 2 / (np.sum(cols * cols, axis=1) * s2)
    k = int(np.argmax(score))
    return float(score[k]), float(rates[k])


def _mode3_score(
    e: NDArray, fit: ModelFit, data: TapData, prior: FamilyPrior, below: bool = False
) -> tuple[float, float]:
    r"""Best score of a damped complex exponential in the mode-3 band, and its frequency ratio.

    ``below``: search ``[f1 / 3.2, f1 / 1.2]`` instead (the current mode 1 may be mode 3
    of a weaker first mode). The score is the reduction of the prewhitened residual sum
    of squares by one damped complex exponential (decay rate of mode 1) in units of the
    residual variance, :math:`2|\sum_k e_k z^k|^2 / (\sum_k |z|^{2k}\,s^2)`.
    """
    beta, f1 = math.exp(fit.phi[0]), math.exp(fit.phi[1])
    alpha = beta * f1
    t = data.time_s
    env = np.exp(-alpha * t)
    n_fft = 1 << max(12, math.ceil(math.log2(4 * e.size)))
    spec = np.abs(np.fft.rfft((e - e.mean()) * env, n_fft)) ** 2
    freqs = np.fft.rfftfreq(n_fft, data.dt_s)
    lo, hi = prior.f3_ratio
    if below:
        band = (freqs >= max(f1 / hi, prior.mode1.f_hz[0])) & (freqs <= f1 / lo)
    else:
        band = (freqs >= lo * f1) & (freqs <= min(hi * f1, 0.45 / data.dt_s))
    if not band.any():
        return 0.0, 1.0
    energy = float(np.sum(env * env))
    s2 = float(np.mean((e - e.mean()) ** 2))
    idx = np.flatnonzero(band)
    k = idx[int(np.argmax(spec[idx]))]
    return float(2 * spec[k] / (energy * s2)), float(freqs[k] / f1)


def _swapped(fit: ModelFit, new: TapModel, ratio_below: float) -> tuple[NDArray, NDArray]:
    """Start of ``new`` (with mode 3) where the current mode 1 becomes mode 3."""
    old = dict(zip(fit.model.names, fit.phi, strict=True))
    ln_alpha = old["ln_beta"] + old["ln_f_hz"]
    ln_f_low = old["ln_f_hz"] + math.log(ratio_below)
    values = {
        "ln_beta": ln_alpha - ln_f_low,
        "ln_f_hz": ln_f_low,
        "ln_f3_ratio": -math.log(ratio_below),
        "ln_alpha3_ratio": 0.0,
    }
    start = [values.get(n, old.get(n, 0.0)) for n in new.names]
    return np.array(start), np.array([_FIRST_STEP[n] for n in new.names])


def _extend(fit: ModelFit, new: TapModel, values: dict[str, float]) -> tuple[NDArray, NDArray]:
    """Start and first steps of ``new`` from ``fit`` plus the screened values."""
    old = dict(zip(fit.model.names, fit.phi, strict=True))
    old_sd = dict(zip(fit.model.names, fit.sd, strict=True))
    start, step = [], []
    for name in new.names:
        if name in old:
            start.append(old[name])
            step.append(0.5 * old_sd[name])
        else:
            start.append(values[name])
            step.append(_FIRST_STEP[name])
    return np.array(start), np.array(step)


def _candidates(fit: ModelFit, data: TapData, prior: FamilyPrior):
    """Screened extensions of the current model: ``(model, start, step)``."""
    m = fit.model
    r, _, rho = residual_at_mode(fit, data)
    n = data.n
    lag1 = _lag1(r)
    rho_screen = rho if m.noise == "ar1" else float(np.clip(lag1, 0.0, 0.95))
    e = innovations(r, rho_screen)
    t = data.time_s
    out = []
    if m.noise == "white" and abs(lag1) * math.sqrt(n) > SCREEN["rho_z"]:
        new = m.replace(noise="ar1")
        lo, hi = prior.rho
        out.append((new, *_extend(fit, new, {"rho": float(np.clip(lag1, lo + 0.01, hi - 0.01))})))
    if m.mode3 == "no":
        score, ratio = _mode3_score(e, fit, data, prior)
        if score > SCREEN["mode3"]:
            vals = {"ln_f3_ratio": math.log(ratio), "ln_alpha3_ratio": 0.0}
            for kind in ("shared", "own"):
                new = m.replace(mode3=kind)
                out.append((new, *_extend(fit, new, vals)))
        score, ratio = _mode3_score(e, fit, data, prior, below=True)
        if score > SCREEN["mode3"]:
            for kind in ("shared", "own"):
                new = m.replace(mode3=kind)
                out.append((new, *_swapped(fit, new, ratio)))
    if not m.relaxation:
        new = m.replace(relaxation=True)
        box = prior.bounds(new, data.dt_s)
        lo, hi = box[:, new.names.index("ln_relaxation_rate_per_s")]
        rates = np.exp(np.linspace(lo, hi, 7))
        score, rate = _exp_score(e, rho_screen, rates, t)
        if score > SCREEN["relaxation"]:
            out.append((new, *_extend(fit, new, {"ln_relaxation_rate_per_s": math.log(rate)})))
    if not m.creep:
        lo, hi = (math.log(v) for v in prior.creep_rate_per_s)
        rates = np.exp(np.linspace(lo, hi, 6))
        score, rate = _exp_score(e, rho_screen, rates, t)
        if score > SCREEN["creep"]:
            new = m.replace(creep=True)
            out.append((new, *_extend(fit, new, {"ln_creep_rate_per_s": math.log(rate)})))
    return out


class Selection(NamedTuple):
    """The model chosen for one tap and the evidences of the models fitted on the way.

    Attributes
    ----------
    fit : ModelFit
        The chosen model's Laplace approximation.
    tried : tuple of (str, float)
        ``(descriptor, log evidence)`` of every model fitted, in order.
    n_evals : int
        Log-likelihood evaluations spent in total.
    """

    fit: ModelFit
    tried: tuple[tuple[str, float], ...]
    n_evals: int

    @property
    def model(self) -> TapModel:
        """The chosen model."""
        return self.fit.model


def select_model(
    data: TapData,
    prior: FamilyPrior | None = None,
    *,
    family: bool = True,
    max_rounds: int = MAX_ROUNDS,
) -> Selection:
    """Choose the tap model of highest Laplace evidence by forward selection (module docstring).

    Parameters
    ----------
    data : TapData
    prior : FamilyPrior, optional
        Default ``FamilyPrior()``.
    family : bool, default True
        ``False``: fit only the one-mode white-noise model.
    max_rounds : int, default :data:`MAX_ROUNDS`

    Returns
    -------
    Selection
    """
    prior = prior or FamilyPrior()
    fit = fit_mode1(data, prior)
    tried = [(fit.model.descriptor, fit.log_evidence)]
    n_evals = fit.n_evals
    best_ev = fit.log_evidence
    for _ in range(max_rounds if family else 0):
        best = None
        for model, start, step in _candidates(fit, data, prior):
            cand = fit_model(model, data, prior, start, step)
            n_evals += cand.n_evals
            tried.append((model.descriptor, cand.log_evidence))
            if best is None or cand.log_evidence > best.log_evidence:
                best = cand
        if best is None or not best.log_evidence > best_ev - INCLUDE_MARGIN:
            break
        fit = best
        best_ev = max(best_ev, fit.log_evidence)
    return Selection(fit, tuple(tried), n_evals)
