"""Figure of a muscle-state result: the universal curve and the taps' predictive bands."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .._random import RNGLike, as_generator
from ..recording import Recording
from .state_result import StateResult
from .tap import TapData
from .tap_estimate import TapEstimate

__all__ = ["plot_state"]


def _tap_bands(rec: Recording, est: TapEstimate, gen: np.random.Generator, n_draws: int = 200):
    """Time [s], observed window, and 2.5/50/97.5 % posterior predictive of one tap."""
    from .tap import tap_conditional, tap_mean_signal

    data = TapData.from_recording(rec)
    y = gen.multivariate_normal(est.mean, est.cov, n_draws)
    n, w = np.exp(np.minimum(y[:, 0], -1e-9)), np.exp(y[:, 1])
    alpha, omega_d = n * w, w * np.sqrt(1 - n * n)
    cond = tap_conditional(alpha, omega_d, data)
    sigma2 = cond.rss / gen.chisquare(cond.dof, n_draws)
    coef = np.array(
        [
            gen.multivariate_normal(c, s2 * v)
            for c, v, s2 in zip(cond.coef, cond.cov_unscaled, sigma2, strict=True)
        ]
    )
    mu = tap_mean_signal(alpha, omega_d, coef, data)
    pred = mu + np.sqrt(sigma2)[:, None] * gen.standard_normal(mu.shape)
    q = np.percentile(pred, [2.5, 50, 97.5], axis=0)
    return data.t_start_s + data.time_s, data.acceleration_m_s2, q


def plot_state(
    result: StateResult,
    relaxed: Sequence[Recording] = (),
    tensed: Sequence[Recording] = (),
    *,
    rng: RNGLike = 0,
):
    r"""Figure of a muscle-state result: the universal curve and the signals.

    Left: the posterior of :math:`(x, \Pi_T)`, :math:`x = \beta/\beta_0`, on the exact
    universal curve (at the posterior mean of :math:`\beta_0`) and the paper's; the
    tensed taps' own decrement ratios are marked on the exact curve. Right (when
    recordings are given): the first relaxed and first tensed tap against their 95 %
    posterior predictive bands.

    Parameters
    ----------
    result : StateResult
        A two-state result.
    relaxed, tensed : sequence of Recording, optional
        The recordings analysed (for the signal panels).
    rng : numpy.random.Generator, int or None
        For the predictive draws.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from ..model import universal_curve
    from ..plots import new_figure

    if result.model == "single":
        raise ValueError("plot_state needs a two-state result")
    gen = as_generator(rng)
    post = result.idata.posterior
    x = (post["beta"] / post["beta_0"]).values.ravel()
    pt = post["Pi_T"].values.ravel()
    keep = gen.permutation(x.size)[: min(x.size, 1500)]
    recs = [r for r in (relaxed[:1], tensed[:1]) if r]
    fig = new_figure(width_in=11.0 if recs else 6.4, height_in=4.5)
    axes = fig.subplots(1, 1 + len(recs), squeeze=False)[0]
    ax = axes[0]
    b0 = float(post["beta_0"].mean())
    lo = max(0.05, min(0.3, float(np.percentile(x, 0.5)) * 0.8))
    xs = np.linspace(lo, 1.2, 300)
    ax.plot(xs, universal_curve(xs, beta_0=b0), "k-", lw=1.5, label=f"exact, β₀ = {b0:.2f}")
    ax.plot(xs, universal_curve(xs, method="paper"), "k--", lw=1, label="paper, eq. (20)")
    ax.scatter(x[keep], pt[keep], s=3, alpha=0.25, color="C0", label=f"posterior ({result.model})")
    xt = np.array([t.beta for t in result.tensed]) / b0
    ax.plot(
        xt,
        universal_curve(xt, beta_0=b0),
        "o",
        ms=5,
        mfc="none",
        color="C3",
        label="tensed taps (decrement)",
    )
    s = result.summaries["Pi_T"]
    ax.axhspan(s.hdi_low, s.hdi_high, color="C0", alpha=0.12, label="95 % HDI of Π_T")
    ax.set_xlabel("x = β / β₀")
    ax.set_ylabel("Π_T")
    ax.set_title("Muscle state on the universal curve")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ests = {"relaxed": result.relaxed, "tensed": result.tensed}
    for ax, (label, rec_list) in zip(
        axes[1:],
        [(k, v) for k, v in (("relaxed", relaxed[:1]), ("tensed", tensed[:1])) if v],
        strict=True,
    ):
        rec = rec_list[0]
        est = next((e for e in ests[label] if e.source == (rec.source or "tap")), ests[label][0])
        t, y, q = _tap_bands(rec, est, gen)
        ax.fill_between(t * 1e3, q[0], q[2], color="C1", alpha=0.3, label="95 % predictive")
        ax.plot(t * 1e3, y, "k.", ms=1.5, label="data")
        ax.plot(t * 1e3, q[1], "C1-", lw=1, label="median")
        ax.set_xlabel("time from tap onset [ms]")
        ax.set_ylabel("acceleration [m/s²]")
        ax.set_title(f"{label}: {Path(est.source).name}")
        ax.legend(fontsize=8)
    return fig
