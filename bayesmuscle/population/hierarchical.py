r"""The hierarchical model over subjects: population mean, between-subject sd, shrinkage.

Each subject ``i`` brings an estimate :math:`y_i` of its own effect (a change, a
ratio on the log scale, a symmetry index) with a standard deviation :math:`s_i`:
the mean and sd of that subject's posterior (its within-subject uncertainty, carried
up instead of dropped). The model is

.. math::

    y_i \mid \theta_i \sim \mathcal N(\theta_i, s_i^2), \qquad
    \theta_i = x_i^\top b + \tau\,\varepsilon_i, \qquad
    \varepsilon_i \sim \mathcal N(0, 1) \ \text{or}\ t_\nu,

with :math:`x_i = (1, z_i - \bar z)`: the intercept :math:`\mu = b_0` is the
population mean effect at the cohort's average covariates :math:`z` (Gender,
BMI, ...), the other :math:`b_j` the covariates' coefficients (effect per unit).

Priors
    Flat on :math:`b`; uniform on :math:`\tau > 0` (Gelman 2006, *Bayesian Anal.*
    1:515): proper posterior from ``p + 2`` subjects, and with :math:`s_i \to 0` the
    posterior of :math:`\mu` is :math:`t_{n-2}` around the sample mean with scale
    :math:`S\sqrt{(n-1)/((n-2)n)}` -- the classical paired analysis
    (:math:`t_{n-1}`, scale :math:`S/\sqrt n`) up to one degree of freedom.

Normal tails: exact posterior
    :math:`b` is integrated out in closed form (a Gaussian given :math:`\tau`), so
    :math:`p(\tau \mid y) \propto p(\tau)\,|X^\top V^{-1} X|^{-1/2} |V|^{-1/2}
    \exp(-\tfrac12 (y - X\hat b)^\top V^{-1} (y - X\hat b))`, :math:`V =
    \mathrm{diag}(s_i^2 + \tau^2)` (BDA3 sec. 5.4), is evaluated on a grid of
    :math:`u = \tau/(\tau + c)` covering all of :math:`(0, \infty)`; :math:`\tau` is
    drawn from it, then :math:`b \mid \tau` and :math:`\theta_i \mid b, \tau` exactly.
    Independent draws, milliseconds per quantity.

Student-t tails (``tails="student"``, robust to an odd subject)
    :math:`t_\nu` is a scale mixture of normals, :math:`\varepsilon = \eta/\sqrt w`,
    :math:`w \sim \mathrm{Gamma}(\nu/2, \nu/2)`; each subject's likelihood
    :math:`\int \mathcal N(y_i; x_i^\top b, s_i^2 + \tau^2/w)\,p(w)\,dw` is a
    trapezoid rule on :math:`\log w` (:data:`N_MIXTURE` nodes, relative error
    < 2e-6 out to 40 scale units for ``2 < nu <= 30``), and :math:`(b, \log\tau)`
    are sampled with :func:`bayesmuscle.inference.sampling.sample` (emcee; starts and
    independence proposals from the Laplace approximation of this posterior, found
    from the normal model's). The between-subject sd is then
    :math:`\tau\sqrt{\nu/(\nu-2)}` (so ``nu > 2``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any, Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._random import RNGLike, as_generator
from ..errors import InputError
from ..inference.sampling import (
    Diagnostics,
    SamplerConfig,
    Summary,
    laplace,
    sample,
    summarize,
)

__all__ = [
    "MIN_SUBJECTS",
    "NU_MAX",
    "N_MIXTURE",
    "TAILS",
    "ClassicalResult",
    "PopulationFit",
    "classical_one_sample",
    "estimate_from_draws",
    "fit_population",
]

TAILS = ("normal", "student")
#: Fewest subjects without covariates (each covariate needs one more): with the uniform
#: prior on tau the posterior is proper from p + 2 subjects, its mean from p + 3.
MIN_SUBJECTS = 4
#: Nodes of the scale-mixture rule of the Student-t likelihood.
N_MIXTURE = 48
#: Smallest mixing weight on the grid: the tails are right out to ~100 scale units.
_W_MIN = 1e-4
#: Largest Student-t degrees of freedom (beyond it the tails are normal for any cohort).
NU_MAX = 30.0
#: Grid points of the exact posterior of tau (coarse pass, refined pass).
_GRID = (256, 512)
#: The coarse pass keeps cells whose log density is within this of the maximum.
_GRID_LOG_RANGE = 40.0
#: emcee settings of the Student-t model: few parameters and a posterior close to the
#: normal model's, so independence proposals from it (re-fitted to the warm-up) mix in a
#: few steps.
_STUDENT_CONFIG = SamplerConfig(
    n_walkers=8, n_ensembles=4, n_warmup=100, n_steps=200, moves="independence", adapt=True
)


class ClassicalResult(NamedTuple):
    r"""The classical one-sample t analysis of the subjects' estimates.

    Attributes
    ----------
    mean : float
        Sample mean of the estimates (units of the quantity).
    ci95_low, ci95_high : float
        95 % confidence interval of the mean, :math:`\bar y \pm t_{n-1,0.975} S/\sqrt n`.
    t : float
        t statistic against 0.
    p_value : float
        Two-sided p-value.
    df : int
        Degrees of freedom ``n - 1``.
    sd : float
        Sample sd of the estimates (``ddof=1``).
    """

    mean: float
    ci95_low: float
    ci95_high: float
    t: float
    p_value: float
    df: int
    sd: float

    def to_dict(self) -> dict[str, Any]:
        """``{"mean", "ci95": [low, high], "t", "p_value", "df", "sd"}``."""
        return {
            "mean": self.mean,
            "ci95": [self.ci95_low, self.ci95_high],
            "t": self.t,
            "p_value": self.p_value,
            "df": self.df,
            "sd": self.sd,
        }


def classical_one_sample(estimates: ArrayLike) -> ClassicalResult:
    """Classical one-sample t analysis (a paired analysis when the estimates are changes).

    Parameters
    ----------
    estimates : array_like
        One value per subject (e.g. loaded - reference).

    Returns
    -------
    ClassicalResult
        From :func:`scipy.stats.ttest_1samp` (``ttest_rel`` of the two conditions
        gives the same numbers on the differences).
    """
    from scipy import stats

    y = np.asarray(estimates, dtype=float)
    if y.ndim != 1 or y.size < 2 or not np.isfinite(y).all():
        raise ValueError("need at least two finite estimates")
    res = stats.ttest_1samp(y, 0.0)
    ci = res.confidence_interval(0.95)
    return ClassicalResult(
        float(y.mean()),
        float(ci.low),
        float(ci.high),
        float(res.statistic),
        float(res.pvalue),
        int(y.size - 1),
        float(y.std(ddof=1)),
    )


def estimate_from_draws(draws: ArrayLike) -> tuple[float, float]:
    """A subject's ``(mean, sd)`` from posterior draws of its effect.

    The model's per-subject likelihood is the normal with that mean and sd (the
    usual two-stage approximation; exact when the subject's posterior is normal).
    """
    x = np.asarray(draws, dtype=float).ravel()
    x = x[np.isfinite(x)]
    if x.size < 2:
        raise ValueError("need at least two finite draws")
    return float(x.mean()), float(x.std(ddof=1))


class PopulationFit(NamedTuple):
    r"""Posterior of the hierarchical model (module docstring).

    Attributes
    ----------
    subjects : tuple of str
    estimate, estimate_sd : numpy.ndarray
        The subjects' inputs :math:`y_i`, :math:`s_i` (units of the quantity).
    covariates : tuple of str
        Names of the regressors (besides the intercept).
    covariate_means : numpy.ndarray
        The cohort means the covariates were centred at.
    covariate_values : numpy.ndarray
        The covariates, ``(n_subjects, n_covariates)``.
    tails : {"normal", "student"}
    nu : float
        Degrees of freedom of the Student-t (``inf`` for normal tails).
    mean : numpy.ndarray
        Draws of the population mean effect :math:`\mu = b_0`.
    between_sd : numpy.ndarray
        Draws of the between-subject sd (:math:`\tau`, or
        :math:`\tau\sqrt{\nu/(\nu-2)}` for Student-t tails).
    coefficients : numpy.ndarray
        Draws of the covariates' coefficients, shape ``(n_draws, n_covariates)``.
    theta : numpy.ndarray
        Draws of the subjects' true effects (shrunken), ``(n_draws, n_subjects)``.
    method : {"exact", "emcee"}
    diagnostics : Diagnostics or None
        emcee diagnostics (``None`` for the exact posterior).
    """

    subjects: tuple[str, ...]
    estimate: NDArray[np.float64]
    estimate_sd: NDArray[np.float64]
    covariates: tuple[str, ...]
    covariate_means: NDArray[np.float64]
    covariate_values: NDArray[np.float64]
    tails: str
    nu: float
    mean: NDArray[np.float64]
    between_sd: NDArray[np.float64]
    coefficients: NDArray[np.float64]
    theta: NDArray[np.float64]
    method: str
    diagnostics: Diagnostics | None

    @property
    def n_subjects(self) -> int:
        """Number of subjects."""
        return len(self.subjects)

    @property
    def converged(self) -> bool:
        """``True`` for the exact posterior, else the emcee run's verdict."""
        return self.diagnostics is None or bool(self.diagnostics.converged)

    @property
    def p_increase(self) -> float:
        """Posterior probability that the population mean effect is positive."""
        return float(np.mean(self.mean > 0))

    def standardized_residuals(self) -> NDArray[np.float64]:
        r"""Standardised residuals of the subjects' estimates.

        :math:`z_i = (y_i - \hat\mu - (x_i - \bar x)^\top \hat b) / \sqrt{\hat\sigma^2 +
        s_i^2}` with the posterior means of the population line and of the
        between-subject sd; under the model each ``z_i`` is roughly standard normal
        (a residual check).
        """
        pred = float(np.mean(self.mean)) + (
            (self.covariate_values - self.covariate_means) @ self.coefficients.mean(axis=0)
        )
        sigma = float(np.mean(self.between_sd))
        return (self.estimate - pred) / np.sqrt(sigma**2 + self.estimate_sd**2)

    def mean_summary(self) -> Summary:
        """Population mean effect (95 % HDI)."""
        return summarize(self.mean)

    def between_sd_summary(self) -> Summary:
        """Between-subject sd (95 % HDI)."""
        return summarize(self.between_sd)

    def coefficient_summaries(self) -> dict[str, Summary]:
        """Each covariate's coefficient (effect per unit of the covariate, 95 % HDI)."""
        return {n: summarize(self.coefficients[:, j]) for j, n in enumerate(self.covariates)}

    def subject_summaries(self) -> dict[str, Summary]:
        """Each subject's shrunken effect (95 % HDI)."""
        return {s: summarize(self.theta[:, i]) for i, s in enumerate(self.subjects)}

    def summary(self):
        """``pandas.DataFrame``: one row per quantity (mean, sd, hdi95_low, hdi95_high)."""
        import pandas as pd

        rows = {"mean": self.mean_summary(), "between_subject_sd": self.between_sd_summary()}
        rows.update({f"coefficient[{k}]": v for k, v in self.coefficient_summaries().items()})
        rows.update({f"theta[{k}]": v for k, v in self.subject_summaries().items()})
        df = pd.DataFrame.from_dict(rows, orient="index", columns=list(Summary._fields))
        return df.rename(columns={"hdi_low": "hdi95_low", "hdi_high": "hdi95_high"})

    def to_idata(self):
        """The draws as an ArviZ ``InferenceData`` (one chain; subjects as a dimension)."""
        from ..inference.sampling import arviz

        posterior = {
            "mean": self.mean[None],
            "between_subject_sd": self.between_sd[None],
            "theta": self.theta[None],
        }
        coords: dict[str, Any] = {"subject": list(self.subjects)}
        dims = {"theta": ["subject"]}
        if self.covariates:
            posterior["coefficient"] = self.coefficients[None]
            coords["covariate"] = list(self.covariates)
            dims["coefficient"] = ["covariate"]
        idata = arviz().from_dict(posterior=posterior, coords=coords, dims=dims)
        idata.posterior.attrs.update(
            {"tails": self.tails, "nu": float(self.nu), "method": self.method}
        )
        return idata

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly: SUMMARY of the mean, sd, coefficients, subjects; p_increase."""
        return {
            "mean": self.mean_summary().to_dict(),
            "between_subject_sd": self.between_sd_summary().to_dict(),
            "p_increase": self.p_increase,
            "n_subjects": self.n_subjects,
            "tails": self.tails,
            "nu": None if math.isinf(self.nu) else self.nu,
            "method": self.method,
            "converged": self.converged,
            "covariates": [
                {"name": k, "coefficient": v.to_dict(), "centred_at": float(c)}
                for (k, v), c in zip(
                    self.coefficient_summaries().items(), self.covariate_means, strict=True
                )
            ],
            "subjects": [
                {
                    "subject": s,
                    "estimate": float(y),
                    "estimate_sd": float(sd),
                    "shrunken": v.to_dict(),
                }
                for (s, v), y, sd in zip(
                    self.subject_summaries().items(), self.estimate, self.estimate_sd, strict=True
                )
            ],
        }


# ---------------------------------------------------------------------------
# input checks
# ---------------------------------------------------------------------------


def _design(
    covariates: Mapping[str, ArrayLike] | None, n: int, source: str
) -> tuple[NDArray, tuple[str, ...], NDArray]:
    """The design matrix ``[1, z - mean(z)]``, the names and the centres."""
    names = tuple(covariates or {})
    cols, centres = [np.ones(n)], []
    for name in names:
        z = np.asarray(covariates[name], dtype=float)  # type: ignore[index]
        if z.shape != (n,) or not np.isfinite(z).all():
            raise InputError(
                source,
                f"covariate {name!r} must have one finite value per subject",
                "drop the subjects without it or the covariate",
            )
        if np.ptp(z) == 0:
            raise InputError(
                source, f"covariate {name!r} is the same for every subject", "leave it out"
            )
        centres.append(z.mean())
        cols.append(z - z.mean())
    X = np.column_stack(cols)
    if np.linalg.matrix_rank(X) < X.shape[1]:
        raise InputError(source, "the covariates are collinear", "leave one of them out")
    return X, names, np.asarray(centres, dtype=float).reshape(len(names))


def _check_inputs(y, s, subjects, source) -> tuple[NDArray, NDArray, tuple[str, ...]]:
    y = np.asarray(y, dtype=float).ravel()
    s = np.asarray(s, dtype=float).ravel()
    if y.shape != s.shape:
        raise InputError(
            source, "estimates and their sds differ in length", "give one sd per estimate"
        )
    if not (np.isfinite(y).all() and np.isfinite(s).all() and (s >= 0).all()):
        raise InputError(
            source,
            "estimates must be finite and sds finite and >= 0",
            "drop subjects without a posterior",
        )
    names = (
        tuple(str(x) for x in subjects)
        if subjects is not None
        else tuple(f"subject {i + 1}" for i in range(y.size))
    )
    if len(names) != y.size or len(set(names)) != y.size:
        raise InputError(
            source,
            "subject names must be unique, one per estimate",
            "combine repeated measurements of a subject first",
        )
    return y, s, names


# ---------------------------------------------------------------------------
# normal tails: the exact posterior
# ---------------------------------------------------------------------------


def _gls(y, s, X, tau):
    """GLS pieces at each ``tau``: ``V (G,n)``, ``A = X'V^-1X``, ``b_hat``, residual form."""
    V = s[None, :] ** 2 + np.asarray(tau, dtype=float)[:, None] ** 2
    Xw = X[None, :, :] / V[:, :, None]  # G,n,p
    A = np.einsum("gnp,nq->gpq", Xw, X)
    r = np.einsum("gnp,n->gp", Xw, y)
    b_hat = np.linalg.solve(A, r[..., None])[..., 0]
    Q = np.sum(y[None, :] ** 2 / V, axis=1) - np.einsum("gp,gp->g", r, b_hat)
    return V, A, b_hat, Q


def _log_post_u(u, y, s, X, c):
    """Log marginal posterior density of ``u = tau / (tau + c)`` (uniform prior on tau)."""
    tau = c * u / (1.0 - u)
    V, A, _, Q = _gls(y, s, X, tau)
    _, logdet_A = np.linalg.slogdet(A)
    # dtau/du = c / (1 - u)^2: the uniform prior on tau seen on the u grid
    return (
        -0.5 * np.sum(np.log(V), axis=1)
        - 0.5 * logdet_A
        - 0.5 * Q
        + np.log(c)
        - 2.0 * np.log1p(-u)
    )


def _draw_u(edges, logp, n, gen) -> NDArray:
    """Draws from the piecewise-constant density ``exp(logp)`` on cells ``edges``."""
    w = np.exp(logp - logp.max()) * np.diff(edges)
    cell = gen.choice(w.size, size=n, p=w / w.sum())
    return edges[cell] + gen.random(n) * np.diff(edges)[cell]


def _exact_normal(y, s, X, n_draws, gen):
    """Draws of ``(b, tau, theta)`` from the exact posterior of the normal model."""
    c = float(max(np.std(y, ddof=1), np.median(s), 1e-300))
    edges = np.linspace(0.0, 1.0, _GRID[0] + 1)
    mid = 0.5 * (edges[1:] + edges[:-1])
    logp = _log_post_u(mid, y, s, X, c)
    keep = np.flatnonzero(logp > logp.max() - _GRID_LOG_RANGE)
    lo, hi = edges[max(keep[0] - 1, 0)], edges[min(keep[-1] + 2, edges.size - 1)]
    edges = np.linspace(lo, hi, _GRID[1] + 1)
    mid = 0.5 * (edges[1:] + edges[:-1])
    u = _draw_u(edges, _log_post_u(mid, y, s, X, c), n_draws, gen)
    u = np.clip(u, 1e-15, 1.0 - 1e-15)
    tau = c * u / (1.0 - u)
    _, A, b_hat, _ = _gls(y, s, X, tau)
    L = np.linalg.cholesky(np.linalg.inv(A))
    b = b_hat + np.einsum("gpq,gq->gp", L, gen.standard_normal(b_hat.shape))
    theta = _theta_given(y, s, X @ b.T, tau[None, :], gen)
    return b, tau, theta


def _theta_given(y, s, m, var_prior_scale, gen):
    """Draws of theta_i given its prior N(m, scale^2) and the likelihood N(y_i, s_i^2).

    ``m`` and ``var_prior_scale`` are ``(n, D)`` / broadcastable; returns ``(D, n)``.
    """
    t2 = np.broadcast_to(np.asarray(var_prior_scale) ** 2, m.shape)
    s2 = (s**2)[:, None]
    k = t2 / (t2 + s2)  # weight of the subject's own estimate
    mean = m + k * (y[:, None] - m)
    sd = np.sqrt(k * s2)
    return (mean + sd * gen.standard_normal(m.shape)).T


# ---------------------------------------------------------------------------
# Student-t tails: scale mixture + emcee
# ---------------------------------------------------------------------------


def _mixture(nu: float) -> tuple[NDArray, NDArray]:
    """Nodes ``w_k`` and log weights of the Gamma(nu/2, nu/2) mixing density (log-w grid)."""
    from scipy import stats

    a = nu / 2.0
    lo, hi = stats.gamma.ppf([1e-12, 1.0 - 1e-12], a, scale=1.0 / a)
    z = np.linspace(np.log(min(lo, _W_MIN)), np.log(hi), N_MIXTURE)
    logp = stats.gamma.logpdf(np.exp(z), a, scale=1.0 / a) + z
    logw = logp - logp.max()
    return np.exp(z), logw - np.log(np.exp(logw).sum())


def _student_log_lik(theta, y, s, X, w, logw):
    """Log likelihood of ``(b, log tau)`` points ``(k, p+1)`` -> ``(k,)``."""
    p = X.shape[1]
    m = theta[:, :p] @ X.T  # k,n
    tau2 = np.exp(2.0 * theta[:, p])
    var = s[None, :, None] ** 2 + tau2[:, None, None] / w[None, None, :]
    r2 = (y[None, :] - m)[..., None] ** 2
    ll = -0.5 * (np.log(2.0 * np.pi * var) + r2 / var) + logw
    top = ll.max(axis=2)
    return (top + np.log(np.exp(ll - top[..., None]).sum(axis=2))).sum(axis=1)


def _student(y, s, X, nu, b0, tau0, config, gen, label):
    """Draws of ``(b, tau, theta)`` of the Student-t model (emcee)."""
    w, logw = _mixture(nu)
    p = X.shape[1]
    start = np.column_stack([b0, np.log(tau0)])

    def log_prob(theta):
        # uniform prior on tau: density of log tau is tau
        return _student_log_lik(theta, y, s, X, w, logw) + theta[:, p]

    # the t posterior can sit far from the normal one (an odd subject): start and
    # propose from its own Laplace approximation, found from the normal posterior's median
    approx = laplace(log_prob, np.median(start, axis=0))
    chol = np.linalg.cholesky(approx.cov)

    def initial(g, k):
        return approx.mode + g.standard_normal((k, p + 1)) @ chol.T

    names = [f"b{j}" for j in range(p)] + ["log_tau"]
    res = sample(
        log_prob,
        initial,
        names=names,
        config=config,
        vectorize=True,
        rng=gen,
        label=label,
        approximation=(approx.mode, approx.cov),
    )
    flat = res.flat()
    b, tau = flat[:, :p], np.exp(flat[:, p])
    # subjects: pick a mixture node given (y_i, b, tau), then theta_i | node is normal
    m = X @ b.T  # n,D
    v = tau[None, :, None] ** 2 / w[None, None, :]  # 1,D,K
    var = s[:, None, None] ** 2 + v
    lp = -0.5 * (np.log(var) + (y[:, None, None] - m[..., None]) ** 2 / var) + logw
    prob = np.exp(lp - lp.max(axis=2, keepdims=True))
    cum = np.cumsum(prob, axis=2)
    pick = (cum < gen.random(cum.shape[:2])[..., None] * cum[..., -1:]).sum(axis=2)
    pick = np.minimum(pick, w.size - 1)
    scale = tau[None, :] / np.sqrt(w[pick])
    theta = _theta_given(y, s, m, scale, gen)
    return b, tau, theta, res.diagnostics


# ---------------------------------------------------------------------------
# the public entry point
# ---------------------------------------------------------------------------


def fit_population(
    estimate: ArrayLike,
    estimate_sd: ArrayLike,
    *,
    subjects: Sequence[str] | None = None,
    covariates: Mapping[str, ArrayLike] | None = None,
    tails: Literal["normal", "student"] = "normal",
    nu: float = 4.0,
    n_draws: int = 4000,
    config: SamplerConfig | None = None,
    rng: RNGLike = None,
    source: str = "population model",
) -> PopulationFit:
    r"""Posterior of the population mean effect, the between-subject sd and each subject's.

    Parameters
    ----------
    estimate : array_like
        Each subject's posterior mean of its effect :math:`y_i` (units of the quantity).
    estimate_sd : array_like
        Each subject's posterior sd :math:`s_i` (same units; 0 for a value known
        exactly).
    subjects : sequence of str, optional
        Names, one per subject (unique).
    covariates : mapping of str to array_like, optional
        Regressors, one value per subject (e.g. ``{"BMI": [...], "gender[Male]":
        [0, 1, ...]}``); centred at their cohort means, so the population mean
        stays the mean effect at the average covariates.
    tails : {"normal", "student"}, default "normal"
        Between-subject distribution (module docstring): exact posterior, or a
        Student-t with ``nu`` degrees of freedom sampled with emcee.
    nu : float, default 4
        Degrees of freedom of the Student-t (``> 2``, so the sd exists, and at most
        :data:`NU_MAX`).
    n_draws : int, default 4000
        Draws of the exact posterior (the emcee run keeps its own number).
    config : SamplerConfig, optional
        emcee settings of the Student-t model.
    rng : numpy.random.Generator, int or None
    source : str
        Named in error messages.

    Returns
    -------
    PopulationFit

    Raises
    ------
    InputError
        Fewer than :data:`MIN_SUBJECTS` subjects plus one per covariate,
        non-finite inputs, a constant or collinear covariate, estimates that neither
        vary nor carry uncertainty.
    """
    if tails not in TAILS:
        raise ValueError(f"tails must be one of {TAILS}")
    if not (isinstance(n_draws, int | np.integer) and n_draws >= 100):
        raise ValueError("n_draws must be an integer >= 100")
    if tails == "student" and not (2 < nu <= NU_MAX):
        raise ValueError(f"nu must be > 2 and <= {NU_MAX:g} (larger: use normal tails)")
    y, s, names = _check_inputs(estimate, estimate_sd, subjects, source)
    X, cov_names, centres = _design(covariates, y.size, source)
    p = X.shape[1]
    if y.size < MIN_SUBJECTS + p - 1:
        raise InputError(
            source,
            f"{y.size} subject(s) for {p} coefficient(s)",
            f"give at least {MIN_SUBJECTS + p - 1} subjects (or fewer covariates)",
        )
    if np.ptp(y) == 0 and not (s > 0).any():
        raise InputError(
            source,
            "the estimates neither vary nor carry uncertainty",
            "give each subject's posterior sd",
        )
    gen = as_generator(rng)
    b, tau, theta = _exact_normal(y, s, X, int(n_draws), gen)
    between, diag, method = tau, None, "exact"
    if tails == "student":
        cfg = config or _STUDENT_CONFIG
        if cfg.n_keep < 100:
            cfg = replace(cfg, n_keep=100)
        b, tau, theta, diag = _student(y, s, X, nu, b, tau, cfg, gen, source)
        between, method = tau * math.sqrt(nu / (nu - 2.0)), "emcee"
    values = X[:, 1:] + centres[None, :]
    arrays = [y, s, centres, values, b[:, 0], between, b[:, 1:], theta]
    arrays = [np.ascontiguousarray(a, dtype=float) for a in arrays]
    for a in arrays:
        a.setflags(write=False)
    y, s, centres, values, mean, between, coef, theta = arrays
    return PopulationFit(
        names,
        y,
        s,
        cov_names,
        centres,
        values,
        tails,
        float(nu) if tails == "student" else math.inf,
        mean,
        between,
        coef,
        theta,
        method,
        diag,
    )
