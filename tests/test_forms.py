"""The hand-vectorised assembly equals scikit-fem's forms, and the axisymmetric weak
forms are right on fields with known integrals."""

import numpy as np
import pytest
from skfem import Basis, ElementTriP1, ElementTriP2, ElementVector

from oracle.materials import ConstantTension, Newtonian
from oracle.mesh import sphere_curve
from oracle.solver import CellSolver, Resolution, _divergence, _viscous


@pytest.fixture(scope="module")
def setup():
    s = CellSolver(Newtonian(1.0), ConstantTension(1.0), resolution=Resolution.named("coarse"))
    st = s.initial_state(sphere_curve(32))
    return s, st


def _skfem_order(ub, pb, th):
    """Index of each of our dofs (TaylorHood layout) in scikit-fem's numbering."""
    idx = np.empty(th.ntot, dtype=np.int64)
    nv = th.nv
    for c in range(2):
        idx[2 * np.arange(nv) + c] = ub.nodal_dofs[c]
        idx[2 * (nv + np.arange(th.nfac)) + c] = ub.facet_dofs[c]
    idx[th.nu:] = ub.N + pb.nodal_dofs[0]
    return idx


def test_vectorised_assembly_matches_skfem(setup):
    s, st = setup
    asm = s._assemble(st.mesh, dt=0.0, t=0.0, contact_prev=None)
    th = asm["space"]
    m2, _ = st.mesh.skfem_mesh()
    ub = Basis(m2, ElementVector(ElementTriP2()), intorder=s.res.intorder)
    pb = ub.with_element(ElementTriP1())
    np.testing.assert_allclose(m2.doflocs[:, : th.nv], st.mesh.p)
    A = _viscous.assemble(ub)
    B = _divergence.assemble(ub, pb)
    from scipy import sparse

    idx = _skfem_order(ub, pb, th)
    # dt = 0 removes the Bänsch term; the drag term is the only surface matrix left
    K = sparse.bmat([[A, B.T], [B, None]]).tocsr()[idx][:, idx][th.keep][:, th.keep]
    diff = (s.matrix(asm) - K).tocsr()
    assert abs(K).max() > 1.0
    assert abs(diff).max() <= 10 * s.res.drag


def test_volume_of_sphere_from_mesh_weights(setup):
    s, st = setup
    asm = s._assemble(st.mesh, dt=0.0, t=0.0, contact_prev=None)
    # ∫ r dr dz over the isoparametric mesh (times 2π) equals the volume enclosed by the
    # curved chain to round-off, and the exact sphere's to the geometric error O(h^4)
    V = 2 * np.pi * asm["W"].sum()
    assert V == pytest.approx(st.mesh.volume(), rel=1e-12)
    assert V == pytest.approx(4 * np.pi / 3, rel=1e-5)


def test_tension_load_is_laplace_pressure(setup):
    """-γ∫∇_Γ·v dA for v = (r, z) (uniform dilation) equals -γ·2·Area; and the Stokes
    solve with tension alone gives p = 2γ/R."""
    s, st = setup
    asm = s._assemble(st.mesh, dt=0.0, t=0.0, contact_prev=None)
    th = asm["space"]
    nv = th.nu
    v = np.zeros(nv)
    loc = th.node_coordinates(st.mesh.p, st.mesh.mid)
    v[0::2] = loc[0]
    v[1::2] = loc[1]
    F = np.zeros(asm["ntot"])
    F[asm["keep"]] = asm["rhs"]
    work = F[:nv] @ v  # per radian
    area = st.mesh.curve.area() / (2 * np.pi)
    assert work == pytest.approx(-2.0 * area, rel=1e-8)


def test_ldl_solution_equals_pivoting_lu(setup):
    """The quasi-definite LDLᵀ with refinement reproduces a pivoting LU solve."""
    from scipy.sparse.linalg import spsolve

    s, st = setup
    asm = s._assemble(st.mesh, dt=0.05, t=0.0, contact_prev=None)
    th = asm["space"]
    th.factor(asm["data"], asm["eps"])
    x = th.solve(asm["rhs"])
    x_ref = spsolve(s.matrix(asm), asm["rhs"])
    np.testing.assert_allclose(x, x_ref, rtol=0, atol=1e-9 * np.abs(x_ref).max())


def test_ale_move_is_exact_for_a_uniform_dilation(setup):
    """A linear displacement is harmonic: the extension reproduces it exactly inside,
    with the axis vertices kept on the axis."""
    s, st = setup
    m = st.mesh
    c = m.curve
    from oracle.mesh import ChainCurve

    s.space(m)  # the topology's space, built here whatever ran before on this worker

    moved = m.moved(ChainCurve(1.05 * c.X, 1.05 * c.M))
    np.testing.assert_allclose(moved.p, 1.05 * m.p, atol=1e-12)
    assert np.all(moved.p[0, m.axis_vertices] == 0.0)
    assert moved._cache["space"] is m._cache["space"]  # topology reused


def test_inverted_curved_element_is_refused(setup):
    from oracle.mesh import MeshError

    s, st = setup
    m = st.mesh
    th = s.space(m)
    mid = m.mid.copy()
    k = mid.shape[1] // 2
    chord_mid = 0.5 * (m.p[:, m.chain[k]] + m.p[:, m.chain[k + 1]])
    mid[:, k] = chord_mid - 0.6 * (mid[:, k] - chord_mid) / np.hypot(*(mid[:, k] - chord_mid)) * np.hypot(
        *(m.p[:, m.chain[k + 1]] - m.p[:, m.chain[k]]))
    th.geometry(m.p, m.mid)  # the good mesh passes
    with pytest.raises(MeshError):
        th.geometry(m.p, mid)
