"""Oracle tests of the paper's model (bayesmuscle.model)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import least_squares

from bayesmuscle.model import (
    ModeParameters,
    MuscleParameters,
    MuscleState,
    beta_from_n,
    complexes_from_decrements,
    decrements_from_complexes,
    n_from_beta,
    pi_t_from_frequencies,
    sls_modal_roots,
    tension_surface,
    universal_curve,
)

TWO_PI = 2 * math.pi


def reference_muscle(
    T_n: float = 1.4, B_s: float = 5e-5, E_m_pa: float = 2.0e4
) -> MuscleParameters:
    """A muscle of about 15 Hz and beta about 1 when relaxed."""
    return MuscleParameters(
        m_kg_m=0.05, b_m=0.03, B_s=B_s, H_m=0.02, T_n=T_n, E_p_pa=300.0, E_m_pa=E_m_pa, L_m=0.1
    )


# ---------------------------------------------------------------- relations
def test_exact_relations_invert_each_other():
    beta = np.linspace(0.05, 3.0, 60)
    assert np.allclose(beta_from_n(n_from_beta(beta)), beta, rtol=1e-13)
    n = np.linspace(0.01, 0.95, 60)
    assert np.allclose(n_from_beta(beta_from_n(n)), n, rtol=1e-13)
    b0, b = np.meshgrid(np.linspace(0.3, 2.0, 9), np.linspace(0.1, 1.5, 11))
    pd, pt = complexes_from_decrements(b0, b)
    b0_back, b_back = decrements_from_complexes(pd, pt)
    assert np.allclose(b0_back, b0, rtol=1e-12)
    assert np.allclose(b_back, b, rtol=1e-12)


def test_paper_forms_invert_each_other():
    pd, pt = complexes_from_decrements(1.2, 0.5, method="paper")
    assert pd == pytest.approx(1.2 / TWO_PI)
    assert pt == pytest.approx(1.2**2 / 0.5**2 - 1)
    b0, b = decrements_from_complexes(pd, pt, method="paper")
    assert (b0, b) == pytest.approx((1.2, 0.5))


def test_erratum_e2_exact_n_against_envelope_definition():
    # beta = ln(A_k / A_{k+1}) of exp(-n tau) over the damped period 2 pi / sqrt(1 - n^2)
    for n in (0.05, 0.16, 0.3, 0.6):
        beta = n * TWO_PI / math.sqrt(1 - n * n)
        assert n_from_beta(beta) == pytest.approx(n, rel=1e-14)
        # the paper's printed eq. (15) is wrong beyond small beta
        printed = beta / (TWO_PI * math.sqrt(1 + beta**2))
        if beta > 0.5:
            assert abs(printed - n) / n > 0.1


def test_paper_approximations_differ_as_predicted_for_beta_near_one():
    # paper/exact for Pi_T is exactly 1 + beta_0^2 / (4 pi^2), for any x (closed form);
    # for Pi_d it is sqrt of that.
    for beta_0 in (0.5, 1.0, 1.6):
        x = np.linspace(0.2, 0.95, 20)
        ratio = universal_curve(x, method="paper") / universal_curve(x, beta_0=beta_0)
        assert np.allclose(ratio, 1 + beta_0**2 / TWO_PI**2, rtol=1e-12)
        pd_paper, _ = complexes_from_decrements(beta_0, 0.5 * beta_0, method="paper")
        pd_exact, _ = complexes_from_decrements(beta_0, 0.5 * beta_0)
        assert pd_paper / pd_exact == pytest.approx(math.sqrt(1 + beta_0**2 / TWO_PI**2))
    # at beta_0 = 1.6 the paper's Pi_T is 6.5 % too high: the size the docs warn about
    assert pytest.approx(0.0648, abs=5e-4) == 1 + 1.6**2 / TWO_PI**2 - 1


def test_relations_vectorise_and_validate():
    assert np.shape(n_from_beta(np.ones((3, 4)))) == (3, 4)
    assert isinstance(n_from_beta(1.0), float)
    with pytest.raises(ValueError, match="positive"):
        n_from_beta(-1.0)
    with pytest.raises(ValueError, match="finite"):
        n_from_beta(np.nan)
    with pytest.raises(ValueError, match="overdamped"):
        beta_from_n(1.0)
    with pytest.raises(ValueError, match="method"):
        n_from_beta(1.0, method="approx")
    with pytest.raises(ValueError, match="beta_0"):
        universal_curve(0.5)
    with pytest.raises(ValueError, match="Pi_T"):
        decrements_from_complexes(0.1, -1.5)


def test_tension_surface_is_eq_17():
    k, L = np.meshgrid([1e3, 5e3], [0.1, 0.2])
    T = tension_surface(k, L, 6.0)
    assert np.allclose(math.pi**2 * T / (k * L**2), 6.0)


def test_frequency_relation_matches_states():
    s = MuscleState(0.2, 3.0, 14.0)
    pt = pi_t_from_frequencies(s.relaxed.f_hz, s.tensed.f_hz, s.relaxed.n, s.tensed.n)
    assert pt == pytest.approx(3.0, rel=1e-12)


# ------------------------------------------------------------ containers
def test_muscle_parameters_derived_quantities():
    p = reference_muscle()
    assert p.M_kg_m == pytest.approx(0.05 - 0.03 * 5e-5**2 * 2e4 / 0.02)
    assert p.k_n_m2 == pytest.approx(0.03 * 300 / 0.02)
    assert p.d_n_s_m2 == pytest.approx(0.03 * 5e-5 * 2e4 / 0.02)
    # n = Pi_d / sqrt(1 + Pi_T) (eq. 17) and alpha = d / 2M for every mode
    assert p.n(1) == pytest.approx(p.Pi_d / math.sqrt(1 + p.Pi_T), rel=1e-12)
    for j in (1, 3, 5):
        m = p.mode(j)
        assert m.alpha_per_s == pytest.approx(p.alpha_per_s, rel=1e-12)
        assert m.period_s == pytest.approx(TWO_PI * p.T_star_s(j) / math.sqrt(1 - p.n(j) ** 2))
    assert p.beta(1) == pytest.approx(beta_from_n(p.n(1)))
    st = p.state()
    assert st.tensed.omega_n_rad_s == pytest.approx(p.omega_n_rad_s(1), rel=1e-12)
    assert st.tensed.n == pytest.approx(p.n(1), rel=1e-12)
    assert MuscleParameters.from_layer(
        1000.0, 0.15, b_m=0.03, B_s=5e-5, H_m=0.001, T_n=0, E_p_pa=300, E_m_pa=2e4, L_m=0.1
    ).m_kg_m == pytest.approx(0.05)


def test_muscle_parameters_validation():
    with pytest.raises(ValueError, match="H_m must be positive"):
        MuscleParameters(0.05, 0.03, 5e-5, 0.0, 1.0, 300, 2e4, 0.1)
    with pytest.raises(ValueError, match="T_n must be >= 0"):
        MuscleParameters(0.05, 0.03, 5e-5, 0.02, -1.0, 300, 2e4, 0.1)
    with pytest.raises(ValueError, match="M = m - b B"):
        MuscleParameters(0.05, 0.03, 0.5, 0.02, 1.0, 300, 2e4, 0.1)
    with pytest.raises(TypeError):
        MuscleParameters("a", 0.03, 5e-5, 0.02, 1.0, 300, 2e4, 0.1)
    with pytest.raises(AttributeError):
        reference_muscle().T_n = 3.0  # frozen
    with pytest.raises(ValueError, match="mode number"):
        reference_muscle().n(0)


def test_mode_and_state_containers():
    m = ModeParameters.from_decrement(1.0, 15.0)
    assert m.beta == pytest.approx(1.0)
    assert m.f_hz == pytest.approx(15.0)
    with pytest.raises(ValueError):
        ModeParameters(100.0, 1.2)
    s = MuscleState(0.16, 2.5, 15.0, r_alpha=1.2)
    assert s.tensed.alpha_per_s / s.relaxed.alpha_per_s == pytest.approx(1.2)
    assert s.tensed.omega_n_rad_s**2 / s.relaxed.omega_n_rad_s**2 - 1 == pytest.approx(2.5)
    assert s.Pi_T_decrement == pytest.approx((1 + 2.5) / 1.2**2 - 1)
    omega_3 = s.relaxed.omega_n_rad_s * math.sqrt(1 + 9 * 2.5)
    assert s.mode(3).omega_n_rad_s == pytest.approx(omega_3)


# ------------------------------------------ oracle: the PDE by method of lines
def _fit_damped(t, y, guess):
    def res(p):
        a, alpha, w, phi = p
        return a * np.exp(-alpha * t) * np.cos(w * t + phi) - y

    return least_squares(res, guess, xtol=1e-14, ftol=1e-14, gtol=1e-14).x


FD_POINTS = 120  # interior grid points of the method of lines
RTOL_FD_FREQ = 2e-4  # discrete-Laplacian error (pi h / L)^2 / 12 * Pi_T / (1 + Pi_T) ~ 5e-5
RTOL_FD_DECAY = 1e-4


@pytest.mark.parametrize("T_n", [0.0, 1.4, 6.0])
def test_pde_method_of_lines_reproduces_first_mode(T_n):
    """Eq. (9) with both ends fixed, solved numerically from a tap-like initial velocity."""
    p = reference_muscle(T_n=T_n)
    L, N = p.L_m, FD_POINTS
    h = L / (N + 1)
    z = np.linspace(h, L - h, N)
    off = np.diag(np.ones(N - 1), 1)
    lap = (off + off.T - 2 * np.eye(N)) / h**2
    M, d, k, T = p.M_kg_m, p.d_n_s_m2, p.k_n_m2, p.T_n

    def rhs(t, y):
        V, W = y[:N], y[N:]
        return np.concatenate([W, (T * (lap @ V) - d * W - k * V) / M])

    # a localised initial velocity at the centre (a tap) excites modes 1, 3, 5, ...
    v0 = np.exp(-(((z - L / 2) / (0.05 * L)) ** 2))
    mode1 = p.mode(1)
    t_end = 4 * mode1.period_s
    t_eval = np.linspace(0, t_end, 800)
    sol = solve_ivp(
        rhs,
        (0, t_end),
        np.concatenate([np.zeros(N), v0]),
        method="DOP853",
        rtol=1e-11,
        atol=1e-14,
        t_eval=t_eval,
    )
    q1 = (2 / L) * h * (np.sin(np.pi * z / L) @ sol.y[:N])  # projection on mode 1
    _, alpha, w, _ = _fit_damped(
        t_eval, q1, [q1.max(), mode1.alpha_per_s * 1.1, mode1.omega_d_rad_s * 0.98, -np.pi / 2]
    )
    assert w == pytest.approx(mode1.omega_d_rad_s, rel=RTOL_FD_FREQ)
    assert alpha == pytest.approx(mode1.alpha_per_s, rel=RTOL_FD_DECAY)
    # even modes are not excited by a centre tap
    q2 = (2 / L) * h * (np.sin(2 * np.pi * z / L) @ sol.y[:N])
    assert np.max(np.abs(q2)) < 1e-8 * np.max(np.abs(q1))


def test_pde_higher_mode_decays_at_the_same_alpha():
    p = reference_muscle(T_n=6.0)
    assert p.mode(3).alpha_per_s == pytest.approx(p.mode(1).alpha_per_s)
    assert p.mode(3).omega_n_rad_s > p.mode(1).omega_n_rad_s


# --------------------------------- oracle: small-B expansion of the SLS layer
SLOPE_TOL = 0.15


def test_small_B_expansion_matches_exact_sls_root_to_expected_order():
    """With E_m fixed, the E1-corrected quadratic errs by O(B^3), the paper's by O(B^2)."""
    Bs = np.array([4e-3, 2e-3, 1e-3, 5e-4])
    err_e1, err_paper = [], []
    for B in Bs:
        p = reference_muscle(T_n=1.4, B_s=B, E_m_pa=400.0)
        exact = sls_modal_roots(p, expansion="exact")[0]
        err_e1.append(abs(sls_modal_roots(p, expansion="E1")[0] - exact))
        err_paper.append(abs(sls_modal_roots(p, expansion="paper")[0] - exact))
    slope_e1 = np.polyfit(np.log(Bs), np.log(err_e1), 1)[0]
    slope_paper = np.polyfit(np.log(Bs), np.log(err_paper), 1)[0]
    assert slope_e1 == pytest.approx(3.0, abs=SLOPE_TOL)
    assert slope_paper == pytest.approx(2.0, abs=SLOPE_TOL)
    assert all(e < q for e, q in zip(err_e1, err_paper, strict=True))


def test_sls_cubic_roots_satisfy_the_layer_law():
    p = reference_muscle(B_s=2e-3, E_m_pa=400.0)
    K = p.modal_stiffness_n_m2(1)
    for s in sls_modal_roots(p):
        # m s^2 + K + (b/H) [E_p + E_m B s / (1 + B s)] ... with k = b E_p / H inside K
        val = p.m_kg_m * s**2 + K + p.b_m * p.E_m_pa * p.B_s * s / (p.H_m * (1 + p.B_s * s))
        assert abs(val) < 1e-9 * K
