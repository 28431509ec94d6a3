"""Unit tests of the rigid-body geometry and the curved free-surface chain."""

import math

import numpy as np
import pytest

from oracle.geometry import Constriction, Plane
from oracle.mesh import ChainCurve, MeshError, check_simple, mesh_from_curve, sphere_curve


def test_constriction_radius_matches_eq10():
    c = Constriction(R_min=2.5, a=8.76, R_capillary=5.0)
    l = c.half_length
    assert math.isclose(float(c.radius(np.array([l]))[0]), 5.0, rel_tol=1e-12)
    assert math.isclose(float(c.radius(np.array([0.0]))[0]), 2.5, rel_tol=1e-12)
    z = np.linspace(-l, l, 7)
    assert np.allclose(c.radius(z), (2.5 + 8.76) - np.sqrt(8.76**2 - z**2))
    assert np.all(c.radius(np.array([-2 * l, 2 * l])) == 5.0)


def test_constriction_gap_is_signed_distance():
    c = Constriction(R_min=0.625, a=2.19, R_capillary=1.25)
    # points on the contact surface have zero gap; inside the lumen positive
    z = np.linspace(-0.9 * c.half_length, 0.9 * c.half_length, 11)
    wall = np.stack([c.radius(z), z])
    assert np.allclose(c.gap(wall), 0.0, atol=1e-12)
    n = c.normal(wall)
    inside = wall + 0.01 * n
    assert np.allclose(c.gap(inside), 0.01, atol=1e-12)
    # the normal points into the lumen (towards the axis at the throat)
    assert c.normal(np.array([[0.625], [0.0]]))[0, 0] == pytest.approx(-1.0)
    # straight section
    assert c.gap(np.array([[1.0], [-5.0]]))[0] == pytest.approx(0.25)


def test_first_contact_centre_touches():
    c = Constriction(R_min=0.625, a=2.19, R_capillary=1.25)
    zc = c.first_contact_centre(1.0)
    th = np.linspace(0, np.pi, 20001)
    pts = np.stack([np.sin(th), zc - np.cos(th)])
    assert c.gap(pts).min() == pytest.approx(0.0, abs=1e-7)


def test_plane_gap():
    p = Plane((0.0, -1.0), (0.0, 1.0))
    assert p.gap(np.array([[0.3], [0.5]]))[0] == pytest.approx(1.5)


def test_sphere_chain_volume_area_curvature():
    c = sphere_curve(48)
    assert c.volume() == pytest.approx(4 * math.pi / 3, rel=1e-5)
    assert c.area() == pytest.approx(4 * math.pi, rel=1e-5)
    assert np.allclose(c.curvature_at_vertices()[1:-1], 1.0, rtol=1e-2)
    s = c.arc_length()
    assert s[-1] == pytest.approx(math.pi, rel=1e-6)
    # resampling onto a different count keeps the shape (volume to ~1e-6)
    c2 = c.resampled(np.linspace(0, s[-1], 31))
    assert c2.volume() == pytest.approx(4 * math.pi / 3, rel=2e-5)


def test_mesh_from_curve_is_valid():
    c = sphere_curve(32)
    m = mesh_from_curve(c, np.full(33, math.pi / 32))
    assert m.triangle_quality().min() > 0.3
    assert np.all(m.p[0] >= 0)
    assert np.all(m.p[0, m.chain[1:-1]] > 0)
    assert m.p[0, m.chain[0]] == 0 and m.p[0, m.chain[-1]] == 0
    # triangle areas sum to the half-disk area (straight edges: slightly less)
    a, b, cc = m.p[:, m.t[0]], m.p[:, m.t[1]], m.p[:, m.t[2]]
    area = 0.5 * np.sum((b[0] - a[0]) * (cc[1] - a[1]) - (b[1] - a[1]) * (cc[0] - a[0]))
    assert area == pytest.approx(math.pi / 2, rel=1e-2)


def test_self_intersection_detected():
    c = sphere_curve(20)
    X = c.X.copy()
    X[:, [8, 12]] = X[:, [12, 8]]
    with pytest.raises(MeshError):
        check_simple(ChainCurve(X, c.M.copy()))



def test_mesher_refuses_a_surface_that_nearly_touches_itself():
    """gmsh hangs on a boundary with a vertex a hair's breadth from a non-adjacent edge:
    tests/data/gmsh_hang_curve.npz is the chain of a coarse soft-cell transit (0.3.1) whose
    zigzag (vertex 21 is 0.0043 R_cell from edge 22-23) hung generate() with every 2-D
    algorithm. The mesher refuses it with a MeshError, and accepts an ordinary sphere."""
    from pathlib import Path

    import numpy as np

    from oracle.mesh import ChainCurve, MeshError, _nearest_non_adjacent, check_simple, mesh_from_curve, sphere_curve

    gap, _ = _nearest_non_adjacent(sphere_curve(32, 1.0, 0.0).X)
    assert gap > 0.05
    d = np.load(Path(__file__).parent / "data" / "gmsh_hang_curve.npz")
    bad = ChainCurve(d["X"], d["M"])
    check_simple(bad)  # it does not intersect itself: the old guard let it through
    with pytest.raises(MeshError, match="nearly touches itself"):
        mesh_from_curve(bad, d["hv"], grading=float(d["grading"]), h_interior=float(d["h_int"]))


def test_spline_mids_keeps_the_masked_edges_and_the_solver_masks_those_near_a_body():
    """A zigzag mid node is pulled onto the vertex spline unless its edge is kept; with
    ``spline_near_bodies = False`` the solver keeps the edges within contact_band × h of a
    body (an indenter's corner is the body's shape, not a zigzag)."""
    from oracle.materials import ConstantTension, Newtonian
    from oracle.mesh import spline_mids
    from oracle.solver import CellSolver, Resolution

    c = sphere_curve(24)
    L = np.hypot(*np.diff(c.X, axis=1))
    M = c.M.copy()
    M[1, [3, 12]] += 0.2 * L[[3, 12]]  # two zigzags
    z = ChainCurve(c.X, M)
    keep = np.zeros(24, dtype=bool)
    keep[12] = True
    out = spline_mids(z, tol=0.02, keep=keep)
    assert np.array_equal(out.M[:, keep], M[:, keep])
    assert abs(out.M[1, 3] - c.M[1, 3]) < 0.05 * abs(M[1, 3] - c.M[1, 3])  # the free one is pulled back
    floor = Plane((0.0, -1.0), (0.0, 1.0), name="substrate")  # touches the south pole
    for near, expect_any in ((True, False), (False, True)):
        s = CellSolver(Newtonian(1.0), ConstantTension(1.0), bodies=[floor],
                       resolution=Resolution(spline_near_bodies=near))
        mask = s._body_shaped_edges(c, 0.0)
        if not expect_any:
            assert mask is None
        else:
            gaps = c.X[1] + 1.0
            assert mask[0] and not mask[12]  # the edge at the pole touches the floor
            assert np.all(mask == (np.minimum(np.minimum(gaps[:-1], gaps[1:]), c.M[1] + 1.0)
                                   < s.res.contact_band * s.res.h))
