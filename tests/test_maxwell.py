"""The Maxwell law against closed forms of the upper-convected and corotational Maxwell
models, and their Newtonian and elastic limits."""

import math

import numpy as np
import pytest

from oracle.materials import (Maxwell, integrate_homogeneous, push_forward, step_deformation,
                              uniaxial_extension_closed_form)

LAW = Maxwell(mu=30.8, G=185.0, rate="upper")


def ext(rate):
    return np.array([-0.5 * rate, 0.0, 0.0, rate, -0.5 * rate])


def test_effective_viscosity_and_memory():
    lam = LAW.relaxation_time
    assert lam == pytest.approx(30.8 / 185.0)
    dt = 0.01
    assert LAW.effective_viscosity(dt) == pytest.approx(30.8 * dt / (lam + dt))
    assert LAW.memory(dt) == pytest.approx(lam / (lam + dt))
    assert Maxwell(30.8, math.inf).effective_viscosity(dt) == 30.8
    assert Maxwell(30.8, math.inf).memory(dt) == 0.0
    assert Maxwell(math.inf, 185.0).effective_viscosity(dt) == pytest.approx(185.0 * dt)
    assert Maxwell(math.inf, 185.0).memory(dt) == 1.0


def test_push_forward_matches_matrix_product():
    rng = np.random.default_rng(3)
    tau = rng.standard_normal(4)
    F = rng.standard_normal(5)
    T = np.array([[tau[0], tau[2]], [tau[2], tau[1]]])
    M = np.array([[F[0], F[1]], [F[2], F[3]]])
    P = M @ T @ M.T
    out = push_forward(tau, F)
    np.testing.assert_allclose(out, [P[0, 0], P[1, 1], P[0, 1], F[4] ** 2 * tau[3]])


def test_constant_rate_extension_matches_closed_form():
    lam = LAW.relaxation_time
    rate = 0.3 / lam
    t, tau = integrate_homogeneous(LAW, lambda t: ext(rate), lam, lam / 400)
    ex = uniaxial_extension_closed_form(LAW, rate, t)
    n1, n1e = tau[:, 1] - tau[:, 0], ex[:, 1] - ex[:, 0]
    assert np.abs(n1 - n1e).max() < 0.005 * np.abs(n1e).max()
    # first order: halving dt halves the error
    t2, tau2 = integrate_homogeneous(LAW, lambda t: ext(rate), lam, lam / 800)
    ex2 = uniaxial_extension_closed_form(LAW, rate, t2)
    e1 = abs(n1[-1] - n1e[-1])
    e2 = abs((tau2[-1, 1] - tau2[-1, 0]) - (ex2[-1, 1] - ex2[-1, 0]))
    assert e2 / e1 == pytest.approx(0.5, abs=0.05)


def test_relaxation_after_a_step():
    lam = LAW.relaxation_time
    tau0 = np.array([-50.0, 100.0, 0.0, -50.0])
    t, tau = integrate_homogeneous(LAW, lambda t: ext(0.0), 2 * lam, lam / 1000, tau0=tau0)
    np.testing.assert_allclose(tau[-1], tau0 * math.exp(-2.0), rtol=3e-3)


def test_elastic_limit_is_neo_hookean():
    el = Maxwell(math.inf, 185.0, "upper")
    rate = 1.0
    t, tau = integrate_homogeneous(el, lambda t: ext(rate), math.log(1.8), 1e-4)
    s = math.exp(rate * t[-1])
    assert tau[-1, 1] - tau[-1, 0] == pytest.approx(185.0 * (s**2 - 1 / s), rel=2e-3)


def test_newtonian_limit_is_exact():
    newt = Maxwell(30.8, math.inf)
    g = np.array([0.3, 0.1, -0.2, -0.5, 0.2])
    F = step_deformation(g, 0.1)
    tau = newt.stress(g, push_forward(np.array([5.0, 1.0, 2.0, 3.0]), F), 0.1)
    np.testing.assert_allclose(tau, 2 * 30.8 * np.array([0.3, -0.5, -0.05, 0.2]))


# --------------------------------------------------------------------------- objective rates
# The corotational (Jaumann) law is the incremental form of the paper's updated-Lagrangian
# Hencky formulation; the upper-convected one is the default of every shipped store.

COROT = Maxwell(mu=30.8, G=185.0, rate="corotational")


def shear(rate):
    """Simple shear in the meridian plane: u_r = rate z."""
    return np.array([0.0, rate, 0.0, 0.0, 0.0])


def test_default_rate_is_corotational_and_bad_rates_are_refused():
    """Since 0.5.0 the default is the paper's formulation; stores of oracle <= 0.4 are upper."""
    from oracle.materials import DEFAULT_RATE

    assert DEFAULT_RATE == "corotational" and Maxwell(30.8, 185.0).rate == "corotational"
    with pytest.raises(ValueError, match="objective rate"):
        Maxwell(30.8, 185.0, "lower")


@pytest.mark.parametrize("law", [LAW, COROT], ids=["upper", "corotational"])
def test_simple_shear_matches_the_exact_solution(law):
    """Start-up of simple shear at λγ̇ = 3 (far from linear), the FE update at dt = λ/1000
    against the matrix exponential of the continuous law, within 1 %."""
    from oracle.materials import homogeneous_closed_form

    lam = law.relaxation_time
    k = 3.0 / lam
    t, tau = integrate_homogeneous(law, lambda t: shear(k), 4 * lam, lam / 1000)
    exact = homogeneous_closed_form(law, shear(k), t[::400])
    assert np.abs(tau[::400] - exact).max() <= 0.01 * np.abs(exact).max()


def test_corotational_steady_shear_thins_and_upper_convected_does_not():
    """Steady shear stress: corotational μγ̇/(1 + (λγ̇)²), upper-convected μγ̇ (closed forms)."""
    from oracle.materials import homogeneous_closed_form

    lam = COROT.relaxation_time
    k = 2.0 / lam
    t = np.array([40 * lam])
    assert homogeneous_closed_form(COROT, shear(k), t)[0, 2] == pytest.approx(30.8 * k / 5.0, rel=1e-6)
    assert homogeneous_closed_form(LAW, shear(k), t)[0, 2] == pytest.approx(30.8 * k, rel=1e-6)
    t2, tau = integrate_homogeneous(COROT, lambda t: shear(k), 40 * lam, lam / 1000)
    assert tau[-1, 2] == pytest.approx(30.8 * k / 5.0, rel=0.01)


def test_extension_hardens_only_upper_convected():
    """Constant extension at λε̇ = 0.4: the corotational law is linear Maxwell (no spin in
    extension), τ_zz → 2με̇; the upper-convected stress heads for 2με̇/(1 − 2λε̇) = 5× that.
    Both FE updates follow their closed forms within 1 %."""
    lam = LAW.relaxation_time
    rate = 0.4 / lam
    for law in (LAW, COROT):
        t, tau = integrate_homogeneous(law, lambda t: ext(rate), 3 * lam, lam / 1000)
        exact = uniaxial_extension_closed_form(law, rate, t)
        assert np.abs(tau - exact).max() <= 0.01 * np.abs(exact).max()
    corot = uniaxial_extension_closed_form(COROT, rate, np.array([200 * lam]))[0, 1]
    upper = uniaxial_extension_closed_form(LAW, rate, np.array([200 * lam]))[0, 1]
    assert corot == pytest.approx(2 * 30.8 * rate, rel=1e-6)
    assert upper == pytest.approx(2 * 30.8 * rate / (1 - 0.8), rel=1e-6)


def test_corotational_elastic_limit_is_hencky_in_extension():
    """μ → ∞: the corotational law integrates the stretching, so in extension to stretch s
    N1 = 3 G ln s (Hencky), where the upper-convected one gives G (s² − 1/s)."""
    el = Maxwell(math.inf, 185.0, "corotational")
    t, tau = integrate_homogeneous(el, lambda t: ext(1.0), math.log(1.8), 1e-4)
    assert tau[-1, 1] - tau[-1, 0] == pytest.approx(3 * 185.0 * t[-1], rel=1e-9)  # ln s = ε̇ t


def test_rates_agree_in_the_newtonian_limit_and_in_rotation():
    """G → ∞ forgets the old stress under both rates; a rigid rotation rotates the stress
    under both (an objective rate does not create stress from spin)."""
    g = np.array([0.3, 0.1, -0.2, -0.5, 0.2])
    old = np.array([5.0, 1.0, 2.0, 3.0])
    for rate in ("upper", "corotational"):
        newt = Maxwell(30.8, math.inf, rate)
        np.testing.assert_allclose(newt.stress(g, newt.convect(old, g, 0.1), 0.1),
                                   2 * 30.8 * np.array([0.3, -0.5, -0.05, 0.2]))
    spin = np.array([0.0, 0.5, -0.5, 0.0, 0.0])  # rigid rotation, D = 0
    from oracle.materials import step_rotation

    R = step_rotation(spin, 0.01)
    M = np.array([[R[0], R[1]], [R[2], R[3]]])
    np.testing.assert_allclose(M @ M.T, np.eye(2), atol=1e-15)
    rotated = COROT.convect(old, spin, 0.01)
    # the invariants of the meridian block and the hoop stress are kept
    assert rotated[0] + rotated[1] == pytest.approx(old[0] + old[1])
    assert rotated[0] * rotated[1] - rotated[2] ** 2 == pytest.approx(old[0] * old[1] - old[2] ** 2)
    assert rotated[3] == old[3]


def _final_error(law, grad_of_t, exact_of_t, n):
    lam = law.relaxation_time
    t, tau = integrate_homogeneous(law, grad_of_t, 2.0 * lam, 2.0 * lam / n)
    ex = exact_of_t(t)
    return float(np.max(np.abs(tau[-1] - ex[-1])) / np.max(np.abs(ex)))


@pytest.mark.parametrize("rate", ["upper", "corotational"])
def test_exponential_scheme_is_second_order_and_euler_first(rate):
    """Start-up of simple shear at λγ̇ = 3 against the exact solution, dt = λ/10 … λ/80:
    the exponential update halves its error four times per halving of dt, backward Euler
    twice; at dt = λ/80 the exponential error is below 1e-4 against Euler's 0.85–0.91 %."""
    from oracle.materials import homogeneous_closed_form

    order = {}
    for scheme in ("euler", "exponential"):
        law = Maxwell(30.8, 185.0, rate, scheme)
        g = np.array([0.0, 3.0 / law.relaxation_time, 0.0, 0.0, 0.0])
        e = [_final_error(law, lambda t: g, lambda t: homogeneous_closed_form(law, g, t), n) for n in (20, 40, 80, 160)]
        order[scheme] = np.log2(np.array(e[:-1]) / np.array(e[1:]))
        if scheme == "exponential":
            assert e[-1] < 1e-4
        else:
            assert 5e-3 < e[-1] < 2e-2
    assert np.all(order["exponential"] > 1.9) and np.all(np.abs(order["euler"] - 1.0) < 0.1)


def test_exponential_scheme_in_extension_and_under_a_varying_rate():
    """Upper-convected constant-rate extension (closed form) and an oscillating shear rate
    (against the same scheme at dt = λ/2000): observed order ≥ 1.9."""
    law = Maxwell(30.8, 185.0, "upper", "exponential")
    lam = law.relaxation_time
    r = 0.3 / lam
    e = [_final_error(law, lambda t: ext(r), lambda t: uniaxial_extension_closed_form(law, r, t), n)
         for n in (20, 40, 80)]
    assert np.all(np.log2(np.array(e[:-1]) / np.array(e[1:])) > 1.9)
    w = 2.0 * math.pi / lam
    gf = lambda t: np.array([0.0, 2.0 / lam * math.cos(w * t), 0.0, 0.0, 0.0])  # noqa: E731
    t_ref, tau_ref = integrate_homogeneous(law, gf, 2.0 * lam, lam / 2000)
    e = [_final_error(law, gf, lambda t: tau_ref[[np.argmin(np.abs(t_ref - ti)) for ti in t]], n)
         for n in (20, 40, 80)]
    assert np.all(np.log2(np.array(e[:-1]) / np.array(e[1:])) > 1.9)


def test_exponential_scheme_limits_and_relaxation():
    """Exact relaxation at any step (β = e^{-dt/λ}), the Newtonian limit G → ∞ and the
    elastic increment μ → ∞ of backward Euler; an unknown scheme is refused."""
    from oracle.units import ParameterError

    law = Maxwell(30.8, 185.0, "upper", "exponential")
    lam, dt = law.relaxation_time, 0.05
    assert law.memory(dt) == pytest.approx(math.exp(-dt / lam), rel=1e-15)
    assert law.effective_viscosity(dt) == pytest.approx(30.8 * (1.0 - math.exp(-dt / lam)), rel=1e-14)
    newt = Maxwell(30.8, math.inf, "upper", "exponential")
    assert newt.effective_viscosity(dt) == 30.8 and newt.memory(dt) == 0.0
    el = Maxwell(math.inf, 185.0, "upper", "exponential")
    assert el.effective_viscosity(dt) == pytest.approx(185.0 * dt) and el.memory(dt) == 1.0
    # held after a stretch: the stress decays by exactly e^{-t/λ} whatever the step
    tau0 = np.array([-50.0, 100.0, 0.0, -50.0])
    t, tau = integrate_homogeneous(law, lambda t: np.zeros(5), lam, lam / 3, tau0=tau0)
    np.testing.assert_allclose(tau[-1], tau0 * math.exp(-1.0), rtol=1e-13)
    assert law.scaled(2.0, 3.0).scheme == "exponential"
    with pytest.raises(ParameterError, match="scheme"):
        Maxwell(1.0, 1.0, "upper", "crank")


def test_the_solver_takes_the_time_scheme_from_its_resolution():
    from oracle.materials import ConstantTension, Network, Newtonian, with_time_scheme
    from oracle.solver import CellSolver, Resolution
    from oracle.units import ParameterError

    res = Resolution(time_scheme="exponential")
    assert CellSolver(Maxwell(1.0, 2.0), ConstantTension(1.0), resolution=res).material.scheme == "exponential"
    assert CellSolver(Maxwell(1.0, 2.0), ConstantTension(1.0)).material.scheme == "euler"
    assert with_time_scheme(Newtonian(1.0), "exponential") == Newtonian(1.0)
    with pytest.raises(ParameterError, match="Maxwell law only"):
        with_time_scheme(Network(1.0, 2.0, G_n=1.0, k0=1.0), "exponential")
    assert "time_scheme" not in Resolution.resolve("default").as_dict()
    with pytest.raises(ValueError, match="time_scheme"):
        Resolution(time_scheme="rk4")
