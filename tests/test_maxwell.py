"""The Maxwell law against closed forms of the upper-convected Maxwell model, and its
Newtonian and elastic limits."""

import math

import numpy as np
import pytest

from oracle.materials import (Maxwell, integrate_homogeneous, push_forward, step_deformation,
                              uniaxial_extension_closed_form)

LAW = Maxwell(mu=30.8, G=185.0)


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
    el = Maxwell(math.inf, 185.0)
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
