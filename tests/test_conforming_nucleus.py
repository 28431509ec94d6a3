"""The conforming nucleus (``Resolution.nucleus_mesh = "conforming"``, oracle.nucleus): the
interface kept as element edges through remeshes, the phase exact, and the compound drop's
relaxation at its closed form."""

import math
from dataclasses import replace

import numpy as np
import pytest

from oracle.materials import Compound
from oracle.mesh import mesh_from_curve, sphere_curve
from oracle.nucleus import enclosed_volume, inside, regular_interface, sphere_interface
from oracle.settings import Resolution

pytestmark = pytest.mark.fe  # runs the FE oracle (the README's test tiers)


def _edges(t):
    return {tuple(sorted(e)) for a, b in ((0, 1), (1, 2), (2, 0)) for e in zip(t[a], t[b])}


def _on_interface(p, I, tol=1e-12):
    """The mesh vertex at each interface point (asserting there is one)."""
    idx = []
    for k in range(I.shape[1]):
        d = np.hypot(p[0] - I[0, k], p[1] - I[1, k])
        assert d.min() < tol, f"interface point {k} is not a mesh vertex ({d.min():.2e})"
        idx.append(int(np.argmin(d)))
    return idx


def _assert_conforming(mesh, I):
    idx = _on_interface(mesh.p, I)
    edges = _edges(mesh.t)
    assert all(tuple(sorted((idx[k], idx[k + 1]))) in edges for k in range(len(idx) - 1))
    # no element has vertices strictly on both sides
    on = np.zeros(mesh.p.shape[1], dtype=bool)
    on[idx] = True
    side = inside(mesh.p, I)
    for tri in mesh.t.T:
        free = [v for v in tri if not on[v]]
        assert len({bool(side[v]) for v in free}) <= 1


def test_interface_segments_are_element_edges():
    I = sphere_interface(0.6, 0.0, 0.05)
    mesh = mesh_from_curve(sphere_curve(40, 1.0), np.full(41, 0.08), grading=0.3, h_interior=0.25,
                           interface=(I, np.full(I.shape[1], 0.05)))
    _assert_conforming(mesh, I)


def test_regular_interface_halves_long_segments_and_drops_crowded_points():
    I = sphere_interface(0.6, 0.0, 0.1)
    assert np.array_equal(regular_interface(I, 0.1), I)  # within bounds: kept as it is
    long = regular_interface(I, 0.04)  # every segment (0.094) above 1.5 x 0.04: halved
    assert long.shape[1] == 2 * I.shape[1] - 1 and np.all(np.hypot(*np.diff(long, axis=1)) <= 1.5 * 0.04)
    short = regular_interface(I, 0.25)  # crowded: points dropped, the axis ends kept
    assert 3 <= short.shape[1] < I.shape[1] and short[0, 0] == short[0, -1] == 0.0
    assert short[1, 0] == I[1, 0] and short[1, -1] == I[1, -1]


def test_enclosed_volume_of_a_fine_sphere_polyline():
    r = 0.6
    I = sphere_interface(r, 0.2, 0.002)
    assert enclosed_volume(I) == pytest.approx(4.0 / 3.0 * math.pi * r**3, rel=2e-5)


def test_compound_drop_relaxes_at_its_closed_form():
    # kappa = 30, q = 0.6: the staircase nucleus is 6.3 % slow at coarse
    # (docs/validation/compound_drop.md); the conforming one within 1 %
    from oracle.experiments.drop import run_relax
    from oracle.theory import decay_rate_compound

    res = replace(Resolution.resolve("coarse"), nucleus_mesh="conforming")
    r = run_relax(2, 0.01, resolution=res, material=Compound(1.0, math.inf, 0.6, 30.0, math.inf))
    assert r.decay_rate == pytest.approx(decay_rate_compound(30.0, 0.6), rel=0.01)


def test_nucleus_stays_conforming_and_keeps_its_volume_through_remeshes(monkeypatch):
    from oracle.experiments.aspiration import run_aspiration
    from oracle.solver import CellSolver

    seen = []
    advance = CellSolver.advance

    def watched(self, state, res):
        new = advance(self, state, res)
        geo = new.mesh._cache.get("geo") or self.space(new.mesh).geometry(new.mesh.p, new.mesh.mid)
        v_phase = float(np.sum(new.phase * geo["W"]) / np.sum(geo["W"])) * new.mesh.volume()
        seen.append((self.n_remeshes, new.mesh, new.markers, v_phase))
        return new

    monkeypatch.setattr(CellSolver, "advance", watched)
    res = replace(Resolution.resolve("coarse"), nucleus_mesh="conforming")
    r = run_aspiration(0.47, 0.25, 0.1, resolution=res, material=Compound(1.0, math.inf, 0.6, 5.0, math.inf))
    assert r.status == "entered", r.reason
    assert seen[-1][0] >= 3  # the cell was remeshed along the way
    v0 = 4.0 / 3.0 * math.pi * 0.6**3
    for n, mesh, I, v_phase in seen:
        assert enclosed_volume(I) == pytest.approx(v0, rel=5e-3)
    last_remesh = max(k for k in range(len(seen)) if seen[k][0] > seen[k - 1][0])
    n, mesh, I, v_phase = seen[last_remesh]
    _assert_conforming(mesh, I)
    # the phase is the polyline's region exactly (P1 geometry inside the cell)
    assert v_phase == pytest.approx(enclosed_volume(I), rel=1e-6)


def test_staircase_stays_the_default_and_its_keys_unchanged():
    assert Resolution().nucleus_mesh == "staircase"
    assert "nucleus_mesh" not in Resolution().as_dict()
    assert replace(Resolution(), nucleus_mesh="conforming").as_dict()["nucleus_mesh"] == "conforming"
    with pytest.raises(ValueError, match="nucleus_mesh"):
        Resolution(nucleus_mesh="smooth")
