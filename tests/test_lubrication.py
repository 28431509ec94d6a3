"""The lubrication reduction (``run_transit(plasma="lubrication")``) against the coupled
viscous-plasma model in its limit μ_plasma → 0, at coarse resolution: the surface pressure
on one configuration, and the transit time of the reference cell."""

import json
import math

import numpy as np
import pytest

from oracle.experiments.loads import LubricationPressure
from oracle.experiments.transit import run_transit, transit_record
from oracle.units import ParameterError, TransitGroups, transit_to_si

pytestmark = pytest.mark.fe  # runs the FE oracle (the README's test tiers)

CELL = TransitGroups(0.75, 2.19, 0.28)  # the reference Newtonian cell of docs/validation/transit_viscous.md
GAP = 100e-9


@pytest.fixture(scope="module")
def lubricated():
    return run_transit(CELL, "coarse", plasma="lubrication", gap=GAP)


def _configuration(t_star=0.9):
    """A mid-transit configuration of the inviscid reduction (state, step result)."""
    got = {}

    def grab(st, r, log):
        if "s" not in got and st.t >= t_star:
            got["s"] = (st, r)

    run_transit(CELL, "coarse", on_step=grab)
    return got["s"]


def test_film_pressure_is_the_viscous_plasmas_as_its_viscosity_vanishes():
    # one coupled Stokes step at mu_plasma / mu_cell = 3e-7 on the same shape: its pressure on
    # the cell surface is what Reynolds' equation in the gap says, within 1 % of dP (the
    # ring rule of the inviscid reduction is 0.2 dP off just downstream of the ring)
    from oracle.geometry import Constriction
    from oracle.materials import ConstantTension, Newtonian
    from oracle.plasma import coupled_solver
    from oracle.solver import Resolution
    from oracle.state import StepInfo

    p = transit_to_si(CELL)
    L = p.R_cell
    body = Constriction(p.R_min, p.a, p.R_capillary).scaled(L)
    g = GAP / L
    wall = Constriction(body.R_min + g, body.a - g, body.R_capillary + g)
    st, rr = _configuration()
    s = coupled_solver(Newtonian(1.0), ConstantTension(p.gamma).scaled(p.delta_P, L), body, wall,
                       float(st.mesh.curve.X[1, 0]) - 3.0, body.half_length + 5.0, 1e-5 / p.mu, 1.0,
                       Resolution.named("coarse"))
    s.step(st, rr.dt)
    p_stokes = s.last_plasma.p[s.last_plasma.space.mesh.chain]  # at the chain's vertices
    curve = st.mesh.curve
    load = LubricationPressure(1.0, body, g)
    info = StepInfo(t=st.t, curve=curve, contact_nodes=st.contact)
    p_q = load(curve.quadrature()["x"], info)
    # the load at the vertices: its partial integrals at the start of each edge
    p_v = np.concatenate([[1.0], p_q[:, -1]])  # last Gauss point of each edge, near its end
    X = curve.X
    near = (X[1] > -1.3) & (X[1] < 0.9)  # the ring and 0.3 R_cell either side
    assert near.sum() > 10 and st.contact.any()
    assert np.max(np.abs(p_v[near] - p_stokes[near])) < 0.02
    # the pressure drops along the gap, from dP at the rear pole to 0 at the front
    assert p_q[0, 0] == pytest.approx(1.0, abs=1e-3) and p_q[-1, -1] == pytest.approx(0.0, abs=1e-3)
    assert np.all(np.diff(p_q.ravel()) <= 1e-12)
    # and the film's shear pulls the surface downstream: on the ring (gap = the wall's g) the
    # Poiseuille wall shear -(g/2) dp/ds of the pressure just checked
    from oracle.mesh import GL_X

    tau = load.shear(curve.quadrature()["x"], info)
    assert np.all(tau > 0)
    s_v = curve.arc_length()
    s_q = (s_v[:-1, None] + GL_X[None, :] * np.diff(s_v)[:, None]).ravel()
    on_ring = body.gap(curve.quadrature()["x"].reshape(2, -1)) < 1e-3
    dp_ds = np.gradient(p_q.ravel(), s_q)[on_ring]
    assert on_ring.sum() > 20
    assert np.max(np.abs(tau.ravel()[on_ring] / (-0.5 * g * dp_ds) - 1)) < 0.1


def test_lubrication_reduction_is_the_viscous_model_at_vanishing_plasma_viscosity(lubricated):
    # T* of the coupled model at mu_plasma = 1e-5 Pa s (the page's limit row: 1.2763) and of
    # the lubrication reduction agree within 1 %; the inviscid ring rule is 3.3 % above
    viscous = run_transit(CELL, "coarse", plasma="viscous", mu_plasma=1e-5, gap=GAP)
    assert viscous.status == "passed" and lubricated.status == "passed", (viscous.reason, lubricated.reason)
    assert lubricated.T_star == pytest.approx(viscous.T_star, rel=0.01)
    inviscid = run_transit(CELL, "coarse")
    assert inviscid.T_star > 1.02 * lubricated.T_star


def test_a_wider_gap_lets_the_cell_through_sooner(lubricated):
    # a wider gap: more of the drop sits in the film beyond the ring and its shear is larger
    # (as the coupled model at mu_plasma = 1e-5 Pa s: 1.2955 / 1.2763 / 1.2418 at 50 / 100 / 200 nm)
    T = {gap: run_transit(CELL, "coarse", plasma="lubrication", gap=gap).T_star for gap in (50e-9, 200e-9)}
    T[GAP] = lubricated.T_star
    assert T[50e-9] > T[100e-9] > T[200e-9]


def test_lubrication_settings_enter_the_record_and_the_summary(lubricated):
    rec = transit_record(lubricated)
    assert rec.settings["plasma"] == "lubrication" and rec.settings["gap"] == GAP
    assert "mu_plasma" not in rec.settings and "T_star_paper" not in rec.outputs
    s = lubricated.summary()
    assert s["plasma"] == "lubrication" and s["T_star_paper"] == s["T_star"]


@pytest.mark.parametrize("gap", [0.0, -1e-9, 1e-3, math.nan])
def test_bad_gap_raises_parameter_error(gap):
    with pytest.raises(ParameterError, match="gap"):
        run_transit(CELL, "coarse", plasma="lubrication", gap=gap)


def test_cli_takes_the_lubrication_plasma_and_refuses_a_plasma_viscosity(capsys, lubricated):
    from transit.cli import main

    base = ["oracle", "transit", "--R-star", "0.75", "--a-star", "2.19", "--gamma-star", "0.28",
            "--resolution", "coarse", "--plasma", "lubrication"]
    assert main(base + ["--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["plasma"] == "lubrication" and out["T_star"] == pytest.approx(lubricated.T_star, rel=1e-9)
    assert main(base + ["--mu-plasma", "2e-3"]) == 2
    assert "--mu-plasma needs --plasma viscous" in capsys.readouterr().err
