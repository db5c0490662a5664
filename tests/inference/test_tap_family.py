"""Oracle tests of the tap model family's likelihood (bayesmuscle.inference.tap_family)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import gammaln

from bayesmuscle.inference.tap_data import TapData
from bayesmuscle.inference.tap_family import FamilyPrior, TapModel, family_roots
from bayesmuscle.inference.tap_linear import (
    HYPER_G_A,
    draw_linear,
    family_conditional,
    family_log_marginal,
    family_mean_signal,
    g_prior_log_marginal,
    innovations,
)

#: Closed forms against the dense N x N computation (rounding in sums of ~1000 terms).
ATOL_DENSE = 1e-8
#: Closed form against brute-force quadrature over (b, c, sigma): trapezoid rules on
#: smooth bell-shaped integrands, 21-25 nodes per axis.
ATOL_BRUTE = 2e-3
#: The per-term hyper-g mixture (adaptive ln g rule, the marginal linearised in the
#: terms' shrinkage: an error of about 2/N nats, N = 300 here) against exact quadrature
#: over every g.
ATOL_G = 1e-2
#: Monte Carlo tolerance of draw moments [standard errors].
Z_MC = 4.5

MODELS = [
    TapModel(),
    TapModel(noise="ar1"),
    TapModel("shared", creep=True),
    TapModel("own", True, True, "ar1"),
    TapModel(relaxation=True, noise="ar1"),
]


def _window(n=300, seed=1):
    gen = np.random.default_rng(seed)
    dt = 1 / 3200
    t = np.arange(n) * dt
    y = 2 * np.exp(-15 * t) * np.cos(2 * np.pi * 20 * t + 0.4) + 0.3 + 0.1 * np.exp(-5 * t)
    y += 0.2 * np.exp(-25 * t) * np.cos(2 * np.pi * 50 * t) + 0.3 * np.exp(-400 * t)
    return TapData.from_arrays(y + gen.normal(0, 0.05, n), dt), t


def _phi(model: TapModel, gen) -> np.ndarray:
    values = {
        "ln_beta": math.log(gen.uniform(0.4, 1.2)),
        "ln_f_hz": math.log(gen.uniform(15.0, 25.0)),
        "ln_f3_ratio": math.log(gen.uniform(1.5, 2.9)),
        "ln_alpha3_ratio": math.log(gen.uniform(0.4, 1.8)),
        "ln_relaxation_rate_per_s": math.log(gen.uniform(80.0, 2000.0)),
        "ln_creep_rate_per_s": math.log(gen.uniform(1.0, 40.0)),
        "rho": gen.uniform(-0.4, 0.95),
    }
    return np.array([values[k] for k in model.names])


def _dense_parts(model, phi, data, t):
    """Prewhitened design, data and constant column with explicit N x N matrices."""
    s, rho = family_roots(model, phi[None])
    s, rho = s[0], float(rho[0])
    cols = []
    for sj, osc in zip(s, model.root_is_complex, strict=True):
        z = np.exp(sj * t)
        cols.append(z.real)
        if osc:
            cols.append(z.imag)
    x = np.stack(cols, 1)
    n = t.size
    p = np.eye(n) - rho * np.eye(n, k=-1)
    p[0, 0] = math.sqrt(1 - rho * rho)
    return p @ x, p @ data.acceleration_m_s2, p @ np.ones(n), rho


def _dense_log_marginal(model, phi, data, t, g):
    xt, yt, ut, rho = _dense_parts(model, phi, data, t)
    n = t.size
    yc = yt - ut * (ut @ yt) / (ut @ ut)
    xc = xt - np.outer(ut, ut @ xt) / (ut @ ut)
    coef = np.linalg.lstsq(xc, yc, rcond=None)[0]
    s0, r = yc @ yc, yc @ (xc @ coef)
    s = s0 - g / (1 + g) * r
    return (
        gammaln((n - 1) / 2)
        - math.log(2)
        - (n - 1) / 2 * math.log(math.pi)
        + 0.5 * math.log(1 - rho * rho)
        - 0.5 * math.log(ut @ ut)
        - xt.shape[1] / 2 * math.log1p(g)
        - (n - 1) / 2 * math.log(s)
    )


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.descriptor)
def test_fixed_g_marginal_matches_dense_matrices(model):
    data, t = _window()
    gen = np.random.default_rng(4)
    for g in (10.0, 1e4, 1e8):
        phi = _phi(model, gen)
        got = float(g_prior_log_marginal(model, phi, data, g)[0])
        assert got == pytest.approx(_dense_log_marginal(model, phi, data, t, g), abs=ATOL_DENSE)


def test_fixed_g_marginal_matches_brute_force_integration():
    """ln of the integral over (b1, b2, c) and sigma of the AR(1) likelihood x priors."""
    gen = np.random.default_rng(2)
    dt = 8 / 3200
    n = 16
    t = np.arange(n) * dt
    y = 2.0 * np.exp(-15.0 * t) * np.cos(2 * np.pi * 15.0 * t + 0.3) + 0.2
    y += gen.normal(0.0, 0.15, n)
    data = TapData.from_arrays(y, dt)
    model = TapModel(noise="ar1")
    phi = np.array([math.log(0.9), math.log(14.0), 0.5])
    g = 30.0
    want = float(g_prior_log_marginal(model, phi, data, g)[0])
    xt, yt, ut, rho = _dense_parts(model, phi, data, t)
    xc = xt - np.outer(ut, ut @ xt) / (ut @ ut)
    gram_c = xc.T @ xc
    # whitened integration variables around the least-squares fit of (b, c)
    design = np.column_stack([xt, ut])
    fit = np.linalg.lstsq(design, yt, rcond=None)[0]
    chol = np.linalg.cholesky(np.linalg.inv(design.T @ design))
    u = np.linspace(-6.5, 6.5, 23)
    du = u[1] - u[0]
    grid = np.stack(np.meshgrid(u, u, u, indexing="ij"), -1).reshape(-1, 3)
    s_hat = math.sqrt(np.sum((yt - design @ fit) ** 2) / (n - 3))
    log_s = np.linspace(math.log(s_hat) - 2.5, math.log(s_hat) + 3.5, 121)
    inner = []
    for ls in log_s:
        s = math.exp(ls)
        bc = fit + s * grid @ chol.T
        resid = yt[None, :] - bc @ design.T
        loglik = -0.5 * np.sum(resid**2, 1) / s**2 - n * math.log(math.sqrt(2 * math.pi) * s)
        loglik += 0.5 * math.log(1 - rho * rho)  # |P|
        b = bc[:, :2]
        quad = np.einsum("ki,ij,kj->k", b, gram_c, b)
        logprior = -0.5 * quad / (g * s * s) - math.log(2 * math.pi * g * s * s)
        logprior += 0.5 * np.linalg.slogdet(gram_c)[1]
        val = loglik + logprior
        mx = val.max()
        vol = 3 * ls + np.sum(np.log(np.diag(chol))) + 3 * math.log(du)
        inner.append(mx + math.log(np.sum(np.exp(val - mx))) + vol)
    inner = np.asarray(inner)
    mx = inner.max()
    brute = mx + math.log(np.trapezoid(np.exp(inner - mx), log_s))
    assert want == pytest.approx(brute, abs=ATOL_BRUTE)


def _log_hyper_g(u):
    """ln(p(g) g) of the hyper-g/n prior at u = ln g, for the window of ``_window``."""
    n = 300
    a = HYPER_G_A
    return math.log((a - 2) / (2 * n)) - 0.5 * a * np.logaddexp(0, u - math.log(n)) + u


@pytest.mark.parametrize("model", [TapModel(), TapModel(creep=True)], ids=["one", "two"])
def test_hyper_g_mixture_matches_exact_quadrature(model):
    """One hyper-g/n per term, integrated exactly on a fine grid (1-D or 2-D)."""
    data, _ = _window()
    gen = np.random.default_rng(8)
    n = data.n
    phi = _phi(model, gen)
    got = float(family_log_marginal(model, phi, data)[0])
    cond = family_conditional(model, phi[None], data)
    rss, r = float(cond.rss[0]), cond.r_blocks[0]
    s0 = rss + float(r.sum())
    # the constant of the marginal, from the fixed-g closed form at g = 1
    fixed = float(g_prior_log_marginal(model, phi, data, 1.0)[0])
    const = (
        fixed + 0.5 * model.n_linear * math.log(2.0) + 0.5 * (n - 1) * math.log(s0 - 0.5 * r.sum())
    )
    sizes = [2 if c else 1 for c in model.root_is_complex]
    if len(sizes) == 1:
        u = np.linspace(-30.0, 80.0, 44001)
        g = np.exp(u)
        val = -0.5 * sizes[0] * np.logaddexp(0, u) - 0.5 * (n - 1) * np.log(
            s0 - g / (1 + g) * r[0]
        )
        val += _log_hyper_g(u)
        mx = val.max()
        want = const + mx + math.log(np.trapezoid(np.exp(val - mx), u))
    else:
        u = np.linspace(-15.0, 45.0, 1201)
        g = np.exp(u)
        f = g / (1 + g)
        s = s0 - f[:, None] * r[0] - f[None, :] * r[1]
        val = -0.5 * sizes[0] * np.logaddexp(0, u)[:, None] - 0.5 * sizes[1] * np.logaddexp(0, u)
        val = val - 0.5 * (n - 1) * np.log(s) + _log_hyper_g(u)[:, None] + _log_hyper_g(u)
        mx = val.max()
        inner = np.trapezoid(np.exp(val - mx), u, axis=1)
        want = const + mx + math.log(np.trapezoid(inner, u))
    assert got == pytest.approx(want, abs=ATOL_G)


@pytest.mark.parametrize("model", MODELS[:4], ids=lambda m: m.descriptor)
def test_mean_signal_and_conditional_match_explicit_computation(model):
    data, t = _window()
    gen = np.random.default_rng(5)
    phi = _phi(model, gen)
    xt, yt, ut, _rho = _dense_parts(model, phi, data, t)
    s, _ = family_roots(model, phi[None])
    cols = []
    for sj, osc in zip(s[0], model.root_is_complex, strict=True):
        z = np.exp(sj * t)
        cols += [z.real, z.imag] if osc else [z.real]
    x = np.stack([*cols, np.ones_like(t)], 1)
    coef = gen.normal(size=x.shape[1])
    mu = family_mean_signal(model, phi[None], coef[None], data)[0]
    np.testing.assert_allclose(mu, x @ coef, atol=1e-10)
    cond = family_conditional(model, phi[None], data)
    design = np.column_stack([xt, ut])
    ls = np.linalg.lstsq(design, yt, rcond=None)[0]
    np.testing.assert_allclose(cond.bhat[0], ls[:-1], rtol=1e-7, atol=1e-9)
    # sequential explained sums of squares: mode 1 alone first (centred, whitened)
    xc = xt - np.outer(ut, ut @ xt) / (ut @ ut)
    yc = yt - ut * (ut @ yt) / (ut @ ut)
    b1 = np.linalg.lstsq(xc[:, :2], yc, rcond=None)[0]
    assert cond.r_blocks[0, 0] == pytest.approx(yc @ (xc[:, :2] @ b1), rel=1e-8)
    full = yc @ (xc @ np.linalg.lstsq(xc, yc, rcond=None)[0])
    assert cond.r_blocks[0].sum() == pytest.approx(full, rel=1e-8)
    assert cond.rss[0] == pytest.approx(yc @ yc - full, rel=1e-8)
    # the posterior mean: each term's whitened block shrunk by its own factor
    chol = np.linalg.cholesky(xc.T @ xc)
    w = np.linalg.solve(chol, xc.T @ yc)
    want = np.linalg.solve(chol.T, cond.shrink[0] * w)
    np.testing.assert_allclose(cond.coef[0, :-1], want, rtol=1e-7, atol=1e-9)
    assert np.all((cond.shrink > 0.5) & (cond.shrink < 1.0))


def test_linear_draws_have_the_conditional_moments():
    data, _ = _window()
    model = TapModel(noise="ar1")
    phi = np.array([math.log(0.75), math.log(20.0), 0.3])
    k = 20000
    cond = family_conditional(model, np.repeat(phi[None], k, 0), data)
    sigma, coef = draw_linear(cond, np.random.default_rng(0))
    mean = coef.mean(0)
    se = coef.std(0) / math.sqrt(k)
    # mean of b given phi (integrated over g) and of the offset
    assert np.all(np.abs(mean - cond.coef[0]) < Z_MC * se)
    s_mean = np.sqrt(cond.scale_s[0] / cond.dof)
    assert sigma.mean() == pytest.approx(s_mean, rel=0.01)


def test_innovations_whiten_ar1_noise():
    gen = np.random.default_rng(3)
    rho = 0.8
    n = 50000
    z = gen.standard_normal(n)
    x = np.empty(n)
    x[0] = z[0] / math.sqrt(1 - rho * rho)
    for k in range(1, n):
        x[k] = rho * x[k - 1] + z[k]
    e = innovations(x, rho)
    lag1 = float(np.corrcoef(e[:-1], e[1:])[0, 1])
    assert abs(lag1) < Z_MC / math.sqrt(n)
    assert e.std() == pytest.approx(1.0, rel=0.02)


def test_model_descriptor_round_trip_and_names():
    for m in MODELS:
        assert TapModel.from_descriptor(m.descriptor) == m
        assert len(FamilyPrior().bounds(m, 1 / 3200).T) == m.dim
    m = TapModel("own", True, True, "ar1")
    assert m.names == (
        "ln_beta",
        "ln_f_hz",
        "ln_f3_ratio",
        "ln_alpha3_ratio",
        "ln_relaxation_rate_per_s",
        "ln_creep_rate_per_s",
        "rho",
    )
    assert m.n_linear == 6
    assert m.descriptor == "modes=1+3,decay3=own,relaxation=yes,creep=yes,noise=ar1"
    with pytest.raises(ValueError, match="mode3"):
        TapModel("maybe")


def test_prior_density_is_normalised_on_its_box():
    prior = FamilyPrior()
    m = TapModel(relaxation=True, noise="ar1")
    box = prior.bounds(m, 1 / 3200)
    gen = np.random.default_rng(0)
    x = box[0] + (box[1] - box[0]) * gen.random((200000, m.dim))
    dens = np.exp(prior.log_density(m, x, 1 / 3200))
    vol = float(np.prod(box[1] - box[0]))
    assert dens.mean() * vol == pytest.approx(1.0, rel=0.01)
    assert np.isneginf(prior.log_density(m, box[1] + 0.1, 1 / 3200))
