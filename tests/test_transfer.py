"""The remesh transfer's point location and interpolation (oracle/transfer.py): the P2
basis against scikit-fem's, and a field read on curved elements through the inverse of
their map against one read on the straight triangles."""

import numpy as np
import pytest

from oracle.fem import TaylorHood, reference
from oracle.mesh import mesh_from_curve, sphere_curve
from oracle.settings import Resolution
from oracle.transfer import _locate, _p2_basis, _p2_shape, _quad_to_p2, curved_elements


def test_p2_shape_is_scikit_fems_basis_with_its_derivatives():
    from skfem import ElementTriP2

    rng = np.random.default_rng(3)
    xi, eta = rng.uniform(0, 0.5, 20), rng.uniform(0, 0.5, 20)
    phi, dxi, deta = _p2_shape(xi, eta)
    e = ElementTriP2()
    X = np.stack([xi, eta])
    for i in range(6):
        v, g = e.lbasis(X, i)
        assert np.allclose(phi[i], v, atol=1e-14)
        assert np.allclose(dxi[i], g[0], atol=1e-13) and np.allclose(deta[i], g[1], atol=1e-13)
    assert np.allclose(phi.sum(axis=0), 1.0)  # partition of unity


def _quadrature_points(th: TaylorHood, mesh):
    X6 = th.element_nodes(mesh.p, mesh.mid)  # (2, 6, ne)
    N = reference()[2]  # (6, nq)
    return X6, np.einsum("dke,kq->deq", X6, N)


@pytest.fixture(scope="module")
def two_meshes():
    """Two triangulations of one curved (P2) sphere boundary: the same chain, different
    interior grading, so every point of the second lies in the first's curved domain."""
    curve = sphere_curve(16)
    h = np.full(curve.X.shape[1], np.pi / 16)
    old = mesh_from_curve(curve, h, grading=0.0)
    new = mesh_from_curve(curve, 0.6 * h, grading=0.2, h_interior=0.25)
    return old, new


def test_curved_location_carries_a_field_quadratic_per_element_exactly(two_meshes):
    old, new = two_meshes
    th_old, th_new = TaylorHood(old.p, old.t, old.chain), TaylorHood(new.p, new.t, new.chain)
    X6, xq_old = _quadrature_points(th_old, old)
    curved = curved_elements(X6)
    assert 0 < curved.sum() <= len(old.chain) - 1  # the elements on the surface, only
    # a linear field of the physical coordinates is quadratic in each curved element's
    # reference coordinates: the six-point fit holds it exactly
    f = lambda x: 1.0 + 2.0 * x[0] - 3.0 * x[1]  # noqa: E731
    coef = np.einsum("kq,eq->ek", _quad_to_p2(), f(xq_old))
    pts = _quadrature_points(th_new, new)[1].reshape(2, -1)
    err = {}
    for how, nodes in (("straight", None), ("curved", (X6, curved))):
        lam, tri = _locate(old.p, old.t, pts, nodes)
        val = np.einsum("km,mk->m", _p2_basis(lam[1], lam[2]), coef[tri])
        err[how] = float(np.max(np.abs(val - f(pts))))
    assert err["curved"] < 1e-11
    assert err["straight"] > 1e-4  # the straight triangles misread the field near the surface


def test_curved_location_finds_the_element_and_its_reference_point(two_meshes):
    old, _ = two_meshes
    th = TaylorHood(old.p, old.t, old.chain)
    X6, xq = _quadrature_points(th, old)
    nodes = (X6, curved_elements(X6))
    e = np.flatnonzero(nodes[1])
    pts = xq[:, e].reshape(2, -1)
    lam, tri = _locate(old.p, old.t, pts, nodes)
    Xq = reference()[0]
    assert np.array_equal(tri, np.repeat(e, xq.shape[2]))
    assert np.allclose(lam[1], np.tile(Xq[0], len(e)), atol=1e-10)
    assert np.allclose(lam[2], np.tile(Xq[1], len(e)), atol=1e-10)


def test_remesh_transfer_setting_is_checked_and_left_out_of_keys_at_its_default():
    assert "remesh_transfer" not in Resolution.resolve("default").as_dict()
    assert Resolution(remesh_transfer="curved").as_dict()["remesh_transfer"] == "curved"
    with pytest.raises(ValueError, match="remesh_transfer"):
        Resolution(remesh_transfer="nearest")


def test_every_remesh_of_an_indentation_carries_uniform_and_linear_stress_exactly():
    """The solver's own transfer at each remesh of a coarse Table 1 indentation
    (validation/remesh_transfer.py): a homogeneous stress to round-off, a linear one to
    round-off with the curved location, while the straight location misreads the surface
    elements; the run's own stress keeps its integral to well under a per cent."""
    from validation.remesh_transfer import measure

    rows = measure("coarse")["rows"]
    assert len(rows) >= 3 and any(not r["loading"] for r in rows)
    for r in rows:
        assert r["homogeneous_max_error"] < 1e-12
        assert r["linear_max_error_curved"] < 1e-12
        assert r["linear_max_error_straight"] > 1e-5
        assert max(abs(v) for v in r["integral_change"]) < 1e-2
        assert abs(r["volume_change"]) < 1e-4
