"""The float reference of the chapter-3 adaptive law behaves as the thesis derives:
first-order convergence with time constant 1/gamma (fig. 3.1), the error-dynamics
eigenvalues of 3.24, divergence under a constant perturbation exactly where 3.27 puts
it, a projection h(e) that finds every deviant rotor (3.40, table 3.1) and the
reconfigured mixer of 3.42."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from firmware.design import adaptive as ad
from plant.params import HEXA_XL, hover_rotor_speed_rad_s

GAMMA = ad.DEFAULT.gamma_per_s
E = ad.hexa_e()
W2_HOVER = hover_rotor_speed_rad_s(HEXA_XL) ** 2


def _scalar_flight(lam: float, lam_hat0: float, r: float, b: float, eps: float, t_end: float):
    """Integrate 3.9 for one actuator, the error computed from the plant each instant."""

    def rhs(_t: float, y: np.ndarray) -> np.ndarray:
        lh = y[:1]
        e = ad.ideal_error(np.array([[b]]), np.array([lam]), lh, np.array([r]))
        return ad.lambda_hat_rate(e / b, lh, np.array([r]), GAMMA, eps)

    return solve_ivp(rhs, (0.0, t_end), [lam_hat0], rtol=1e-10, atol=1e-12, dense_output=True)


@pytest.mark.parametrize(
    "lam_hat0", [1.3, 0.4, 1.01, 0.99], ids=["above", "below", "1%-above", "1%-below"]
)
def test_scalar_estimate_converges_as_first_order_lag_with_time_constant_one_over_gamma(lam_hat0):
    lam, r, b, eps = 0.8, 5.0, -3.0, 0.5  # |r| > eps: kappa = 1
    sol = _scalar_flight(lam, lam_hat0, r, b, eps, 6.0 / GAMMA)
    for t in (0.25 / GAMMA, 1.0 / GAMMA, 3.0 / GAMMA):
        expected = lam + (lam_hat0 - lam) * math.exp(-GAMMA * t)
        assert sol.sol(t)[0] == pytest.approx(expected, rel=1e-6)
    # monotone approach from the side it started on (fig. 3.1)
    ys = sol.sol(np.linspace(0, 6.0 / GAMMA, 200))[0]
    assert np.all(np.sign(ys - lam) == np.sign(lam_hat0 - lam))


def test_scalar_estimate_inside_the_dead_zone_is_slower_by_r_squared_over_eps_squared():
    lam, lam_hat0, r, b, eps = 0.5, 1.0, 0.2, 2.0, 0.8  # kappa = r^2/eps^2 = 1/16
    k = r * r / (eps * eps)
    t = 1.0 / GAMMA
    sol = _scalar_flight(lam, lam_hat0, r, b, eps, 2 * t)
    assert sol.sol(t)[0] == pytest.approx(
        lam + (lam_hat0 - lam) * math.exp(-GAMMA * k * t), rel=1e-6
    )


def test_no_command_means_no_adaptation():
    rate = ad.lambda_hat_rate(np.array([0.0]), np.array([0.7]), np.array([0.0]), GAMMA, 0.5)
    assert rate[0] == 0.0


def test_protected_inverse_is_continuous_at_the_dead_zone_edge():
    eps = 0.3
    g = ad.protected_inverse(
        np.array([eps * (1 - 1e-12), eps * (1 + 1e-12), -eps * (1 + 1e-12)]), eps
    )
    assert g[0] == pytest.approx(1 / eps, rel=1e-9)
    assert g[1] == pytest.approx(1 / eps, rel=1e-9)
    assert g[2] == pytest.approx(-1 / eps, rel=1e-9)


@pytest.mark.parametrize("seed", range(20))
def test_error_dynamics_eigenvalues_equal_equation_3_24(seed):
    """Linearise the closed loop numerically (error -> law -> estimates -> error) and
    compare its eigenvalues with the closed form of 3.24."""
    rng = np.random.default_rng(seed)
    n = 4
    b = rng.normal(size=(n, n)) + 3 * np.eye(n)
    lam = rng.uniform(0.2, 1.5, n)
    lam_hat = rng.uniform(0.2, 1.5, n)
    r = rng.uniform(0.5, 3.0, n) * rng.choice([-1, 1], n)
    r[0] = 0.1 * np.sign(r[0])  # one command inside the dead zone
    eps = 0.4
    # e(lambda_hat) = B (Lambda Lambda_hat^-1 - I) r; edot = de/dlambda_hat . lambda_hat_dot(e)
    h = 1e-7
    jac = np.empty((n, n))
    for i in range(n):
        d = np.zeros(n)
        d[i] = h
        jac[:, i] = (
            ad.ideal_error(b, lam, lam_hat + d, r) - ad.ideal_error(b, lam, lam_hat - d, r)
        ) / (2 * h)
    a = np.empty((n, n))
    for i in range(n):
        unit = np.zeros(n)
        unit[i] = 1.0
        a[:, i] = jac @ ad.lambda_hat_rate(np.linalg.solve(b, unit), lam_hat, r, GAMMA, eps)
    got = np.sort(np.linalg.eigvals(a).real)
    want = np.sort(ad.error_dynamics_eigenvalues(lam, lam_hat, r, GAMMA, eps))
    assert got == pytest.approx(want, rel=1e-5, abs=1e-9)
    assert np.allclose(
        a, ad.error_dynamics_matrix(b, lam, lam_hat, r, GAMMA, eps), rtol=1e-5, atol=1e-8
    )


@pytest.mark.parametrize("margin", [0.9, 1.1])
@pytest.mark.parametrize("lam", [0.6, 1.0, 1.4])
def test_constant_perturbation_diverges_exactly_where_equation_3_27_says(lam, margin):
    """Scalar plant, constant measurement perturbation n: lambda_hat runs off to
    infinity when n g(r) / b exceeds kappa (and settles otherwise), for lambda != 1 too."""
    b, r, eps = 2.0, 3.0, 0.5
    kap = ad.kappa(np.array([r]), eps)[0]
    # choose n so that nu * g = margin * kappa
    n = margin * kap * b / ad.protected_inverse(np.array([r]), eps)[0]
    coeff = ad.perturbed_coefficient(np.array([[b]]), np.array([n]), np.array([r]), eps)[0]
    assert (coeff < 0) == (margin > 1)

    def rhs(_t, y):
        e = ad.ideal_error(np.array([[b]]), np.array([lam]), y, np.array([r])) + n
        return ad.lambda_hat_rate(e / b, y, np.array([r]), GAMMA, eps)

    sol = solve_ivp(rhs, (0.0, 120.0), [1.0], rtol=1e-9, atol=1e-12)
    final = sol.y[0, -1]
    if margin > 1:
        assert final > 100.0
    else:
        # the equilibrium of 3.27: lambda kappa / (kappa - nu g)
        assert final == pytest.approx(lam * kap / (kap - margin * kap), rel=1e-4)


def test_solvable_pairs_match_table_3_1():
    counts = [len(ad.solvable_pairs(E, k)) for k in range(6)]
    assert counts == [2, 3, 3, 2, 3, 3]
    for k in range(6):  # every solvable pair contains the wdot row (THESIS_GAPS 1.4.1)
        assert all(0 in pair for pair in ad.solvable_pairs(E, k))


def _hover_commands(rng: np.random.Generator) -> np.ndarray:
    """r: hover omega^2 on every rotor plus a random attitude command through the mixer."""
    cmd = np.array([0.0, *rng.uniform(-8.0, 8.0, 3)])  # rad/s^2 of p, q, r
    return W2_HOVER + np.linalg.pinv(E) @ cmd


@pytest.mark.parametrize("lam_k", [0.0, 0.5, 0.8, 1.2])
@pytest.mark.parametrize("k", range(6))
@pytest.mark.parametrize("scorer", [ad.project, ad.project_least_squares], ids=["thesis", "lsq"])
def test_projection_picks_the_deviant_rotor(k, lam_k, scorer):
    rng = np.random.default_rng(100 * k + int(10 * lam_k))
    for _ in range(5):
        r = _hover_commands(rng)
        lam = np.ones(6)
        lam[k] = lam_k
        e = ad.ideal_error(E, lam, np.ones(6), r)
        p = scorer(e, E)
        assert p.rotor == k
        assert p.e_u[k] == pytest.approx((lam_k - 1.0) * r[k], rel=1e-6)
        others = np.delete(p.e_u, k)
        assert np.allclose(others, 0.0, atol=1e-6 * W2_HOVER)


def test_projection_of_a_uniform_deviation_in_hover_gives_every_rotor_the_same_contribution():
    """All six at 0.9 in a steady hover (equal commands): every candidate fits exactly with
    e_uk = e_un = (lambda - 1) r, the case 3.40 names "a uniform deviation of the other
    five" (with unequal commands 3.40 cannot represent it exactly: THESIS_GAPS 1.6.3)."""
    r = np.full(6, W2_HOVER)
    p = ad.project(ad.ideal_error(E, np.full(6, 0.9), np.ones(6), r), E)
    assert p.e_u == pytest.approx(np.full(6, -0.1 * W2_HOVER), rel=1e-9)


def test_reconfigured_mixer_after_total_loss_of_rotor_1_shares_collective_as_thesis_says():
    lam_hat = np.array([0.0, 1, 1, 1, 1, 1])
    mix = ad.reconfigured_mixer(E, lam_hat)
    collective = np.array([E[0].sum() * W2_HOVER, 0.0, 0.0, 0.0])  # hover wdot command
    shares = (mix @ collective) / (np.linalg.pinv(E) @ collective)
    assert shares == pytest.approx([0.0, 1.5, 1.5, 0.0, 1.5, 1.5], abs=1e-9)
    assert np.all(mix[0] == 0.0)


def test_a_rotor_below_the_abandonment_threshold_gets_no_command():
    lam_hat = np.array([1, 1, 0.05, 1, 1, 1.0])
    assert np.all(ad.reconfigured_mixer(E, lam_hat)[2] == 0.0)
    assert np.any(ad.reconfigured_mixer(E, np.array([1, 1, 0.2, 1, 1, 1.0]))[2] != 0.0)


def test_reconfigured_mixer_delivers_the_command_when_nothing_is_abandoned():
    lam_hat = np.array([1.0, 0.6, 1.1, 0.9, 1.2, 0.8])
    cmd = np.array([-9.0, 3.0, -2.0, 1.0])
    u = ad.reconfigured_mixer(E, lam_hat) @ cmd
    assert E @ (lam_hat * u) == pytest.approx(cmd)


@pytest.mark.parametrize("k", [0, 1, 4])
def test_hexacopter_estimate_reaches_95_percent_of_a_step_in_1_5_s(k):
    """FTC-3: a step to lambda_k = 0.5 at constant commands, noise-free errors, gamma 2:
    95 % of the step by 3/gamma = 1.5 s (+-10 %), the other five untouched."""
    dt = 1.0 / 128  # one update per main-loop frame (THESIS_GAPS 1.5)
    cmd = np.array([E[0].sum() * W2_HOVER, 2.0, -1.0, 0.5])
    lam = np.ones(6)
    lam[k] = 0.5
    lam_hat = np.ones(6)
    t95 = None
    for i in range(int(3.0 / dt)):
        u = ad.reconfigured_mixer(E, lam_hat) @ cmd
        r = lam_hat * u
        e = ad.ideal_error(E, lam, lam_hat, r)
        lam_hat, proj = ad.hexa_step(lam_hat, e, r, E, dt)
        if t95 is None and lam_hat[k] <= 1.0 - 0.95 * 0.5:
            t95 = (i + 1) * dt
    assert t95 == pytest.approx(3.0 / GAMMA, rel=0.10)
    assert np.allclose(np.delete(lam_hat, k), 1.0, atol=1e-6)
    assert lam_hat[k] == pytest.approx(0.5, abs=0.01)
