"""Capillary transit at coarse resolution: a committed reference value, the physics of
the run (volume, contact, direction), blocking, and input validation."""

import math

import numpy as np
import pytest

from oracle.experiments.transit import run_transit, transit_record
from oracle.geometry import Constriction
from oracle.store import SampleStore
from oracle.units import ParameterError, TransitGroups, transit_to_si
from surrogate.baseline import eq22

pytestmark = pytest.mark.fe  # runs the FE oracle (the README's test tiers)

# Reference: R* = 0.75, a* = 2.19, gamma* = 0.28, coarse resolution, computed with this
# oracle (see docs/validation/). The tolerance (1%) is far below what a broken
# tension, load or contact term changes (tens of per cent) and far above round-off.
REF = dict(R=0.75, a=2.19, g=0.28, T_star=1.31915)


@pytest.fixture(scope="module")
def coarse_run(coarse_transit):
    assert (coarse_transit.groups.R_star, coarse_transit.groups.a_star, coarse_transit.groups.gamma_star) == (
        REF["R"], REF["a"], REF["g"])
    return coarse_transit  # tests/conftest.py: one run shared with the plasma tests


def test_transit_passes_near_reference(coarse_run):
    r = coarse_run
    assert r.status == "passed", r.reason
    if REF["T_star"] is not None:
        assert r.T_star == pytest.approx(REF["T_star"], rel=0.01)
    # and within the paper's fit error band of Eq. 22
    assert r.T_star == pytest.approx(float(eq22(REF["R"], REF["a"])), rel=0.15)


def test_transit_physics(coarse_run):
    r = coarse_run
    h = r.histories
    assert r.volume_drift < 2e-3
    # the cell moves downstream, monotonically at the front
    assert np.all(np.diff(h["z_front"]) > -1e-12)
    # it is in contact during the whole transit, and the wall pushes it back (-z)
    assert np.all(h["n_contact"][1:-1] > 0)
    assert np.all(h["force_z"][1:-1] < 0)
    # axial force balance: contact force (per full turn) never exceeds dP times the
    # capillary cross-section
    p = r.params
    assert np.all(np.abs(h["force_z"]) <= p.delta_P * math.pi * p.R_capillary**2 * 1.01)
    # contact stays on the wall: every contact node is upstream of the throat until the end
    assert np.nanmin(h["contact_z_min"]) < 0
    # the transit ends by expulsion or loss of contact
    assert ("expelled" in r.reason) or ("contact" in r.reason)


def test_record_round_trip(tmp_path, coarse_run):
    rec = transit_record(coarse_run)
    with SampleStore(tmp_path / "s.h5", "a") as st:
        key = st.append(rec)
    with SampleStore(tmp_path / "s.h5", "r") as st:
        back = st.get(key)
    assert back.outputs["T_star"] == coarse_run.T_star
    assert back.status == "passed"
    assert np.array_equal(back.histories["t"], coarse_run.histories["t"])


def test_blocked_cell_is_reported_blocked():
    # strong tension (2 gamma / R_min = 6 dP): the cell sits at the entrance
    r = run_transit(TransitGroups(0.5, 2.19, 3.0), "coarse", t_star_max=500.0)
    assert r.status == "blocked"
    assert math.isnan(r.T_star)
    assert "upstream of the throat" in r.reason or "no passage" in r.reason
    assert r.histories["max_speed"][-1] < 1e-3 * r.params.delta_P * r.params.R_cell / r.params.mu
    # evidence: the contact ring stayed upstream of the throat
    assert np.nanmax(r.histories["contact_z_max"]) < 0


@pytest.mark.parametrize(
    "kw",
    [dict(R_star=0.0), dict(R_star=1.0), dict(R_star=1.3), dict(a_star=0.0), dict(a_star=-1.0),
     dict(gamma_star=-0.1), dict(gamma_star=float("nan")), dict(G_star=0.0), dict(G_star=-2.0),
     dict(a_star=float("inf"))],
)
def test_bad_groups(kw):
    base = dict(R_star=0.625, a_star=2.19, gamma_star=0.28)
    base.update(kw)
    with pytest.raises(ParameterError):
        TransitGroups(**base)


def test_bad_resolution_and_capillary():
    with pytest.raises(ValueError):
        run_transit(TransitGroups(0.625, 2.19, 0.28), "ultra")
    with pytest.raises(ParameterError):
        transit_to_si(TransitGroups(0.625, 2.19, 0.28), R_cap_ratio=0.9)


def test_first_contact_geometry():
    p = transit_to_si(TransitGroups(0.625, 2.19, 0.28))
    c = Constriction(p.R_min, p.a, p.R_capillary).scaled(p.R_cell)
    zc = c.first_contact_centre(1.0)
    assert -c.half_length < zc < 0


@pytest.fixture(scope="module")
def maxwell_runs():
    g = lambda G: TransitGroups(REF["R"], REF["a"], REF["g"], G_star=G)  # noqa: E731
    return {G: run_transit(g(G), "coarse") for G in (1e4, 20.0, 8.0)}


def test_maxwell_transit_tends_to_newtonian_and_softens_with_G(coarse_run, maxwell_runs):
    """A stiff Maxwell cell (G* = 1e4, λ* = 1e-4) runs the Lagrangian, stress-carrying
    path and must agree with the Newtonian run to the discretisation difference of the
    two mesh motions; a softer cell (smaller G*) passes faster (Eq. 21's trend)."""
    for G, r in maxwell_runs.items():
        assert r.status == "passed", (G, r.reason)
        assert r.volume_drift < 2e-3
    assert maxwell_runs[1e4].T_star == pytest.approx(coarse_run.T_star, rel=0.05)
    assert maxwell_runs[8.0].T_star < maxwell_runs[20.0].T_star < maxwell_runs[1e4].T_star


def test_soft_cell_snaps_through_under_a_sudden_load_and_not_under_a_ramp():
    """G* = 2 at R* = 0.75, a* = 10: with ΔP ramped over t* = 2 the cell passes once the
    load is large enough (T* of order 1); under the sudden full load its elastic
    deformation alone lets it through at once."""
    g = TransitGroups(0.75, 10.0, 0.28, G_star=2.0)
    ramped = run_transit(g, "coarse", load_ramp=2.0)
    assert ramped.status == "passed", ramped.reason
    assert 0.5 < ramped.T_star < 2.0
    # under the sudden full load it moves at 1e3-1e7 ΔP R/μ and passes in T* < 1e-3; with
    # the upper-convected law at coarse resolution the step collapses in that motion, which
    # the snap rule reports (the corotational cell gets through the throat)
    sudden = run_transit(g, "coarse")
    assert sudden.status == "passed" and sudden.T_star < 1e-3
    upper = run_transit(g, "coarse", objective_rate="upper")
    assert upper.status == "passed" and upper.T_star < 1e-3
    assert upper.reason.startswith("elastic snap-through")
    with pytest.raises(ParameterError):
        run_transit(g, "coarse", load_ramp=-1.0)


def test_wall_clock_budget_fails_the_run_with_its_reason(monkeypatch):
    import oracle.driver as driver  # simulate reads its budget there

    monkeypatch.setattr(driver, "DEFAULT_WALL_BUDGET", 0.0)
    r = run_transit(TransitGroups(REF["R"], REF["a"], REF["g"]), "coarse")
    assert r.status == "failed" and "wall-clock budget" in r.reason



def test_corotational_cell_is_faster_and_follows_eq21():
    """G* = 8, R* = 0.6875, a* = 44.2 (the largest Eq. 21 misfit of the upper-convected law):
    the corotational law (the paper's Hencky formulation) does not harden in extension, so
    the cell passes faster than the upper-convected one and within ±20 % of Eq. 21, which
    was fitted to the paper's runs; measured at default 1.02 vs 1.34 (transit_maxwell*.md)."""
    from surrogate.baseline import eq21

    g = TransitGroups(0.6875, 44.2, 0.28, G_star=8.0)
    co = run_transit(g, "coarse", keep_histories=False)  # the default since 0.5.0
    up = run_transit(g, "coarse", objective_rate="upper", keep_histories=False)
    assert co.status == up.status == "passed"
    assert co.objective_rate == "corotational" and up.objective_rate == "upper"
    assert co.T_star < 0.9 * up.T_star
    assert abs(co.T_star / float(eq21(8.0, 0.6875, 44.2)) - 1.0) <= 0.2
    with pytest.raises(ParameterError, match="objective_rate"):
        run_transit(g, "coarse", objective_rate="lower")
