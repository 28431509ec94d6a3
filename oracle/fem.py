"""Taylor–Hood P2/P1 discretisation of the axisymmetric Stokes step on a fixed topology.

A :class:`TaylorHood` object is built once per triangulation (after every gmsh remesh) and
reused while the mesh moves (ALE): it holds the dof layout, the sparsity pattern of the
step matrix and its symbolic factorisation. Each step only recomputes the isoparametric
geometry and the numbers. The reference element (scikit-fem's ``ElementTriP2`` /
``ElementTriP1``), the quadrature rule and the facet numbering come from scikit-fem; the
assembly is the same bilinear forms as ``solver._viscous`` / ``solver._divergence``
evaluated in one vectorised pass (``tests/test_forms.py`` checks them against
scikit-fem's own assembly).

Dof layout: velocity component c at P2 node k is dof 2k + c, P2 nodes being the mesh
vertices followed by the edges (facets); pressure at vertex j is dof 2 n_nodes + j. The
radial velocity on the symmetry axis is eliminated (u_r = 0).

The saddle-point matrix is made quasi-definite by a vanishing pressure term
−ε ∫ p q (ε = 1e-10 relative) so that a sparse LDLᵀ with a fixed fill-reducing ordering
(QDLDL) applies; one step of iterative refinement against the unregularised matrix
removes the perturbation from the solution (residual checked; SuperLU is the fallback).
"""

from __future__ import annotations

import os

import numpy as np
from scipy import sparse
from scipy.sparse.linalg import splu

from .mesh import MeshError


def _reference():
    from skfem import ElementTriP1, ElementTriP2
    from skfem.quadrature import get_quadrature
    from skfem.refdom import RefTri

    Xq, Wq = get_quadrature(RefTri, 4)
    e2, e1 = ElementTriP2(), ElementTriP1()
    N = np.array([e2.lbasis(Xq, i)[0] for i in range(6)])  # (6, nq)
    dN = np.array([e2.lbasis(Xq, i)[1] for i in range(6)])  # (6, 2, nq)
    P = np.array([e1.lbasis(Xq, i)[0] for i in range(3)])  # (3, nq)
    return Xq, Wq, N, dN, P


_REF = None
# ORACLE_FORCE_LU=1 solves every step with SuperLU instead of QDLDL (a cross-check of the
# linear algebra; results agree to round-off on the rigid-translation floor, ~1e-8)
_FORCE_LU = bool(os.environ.get("ORACLE_FORCE_LU"))


def reference():
    global _REF
    if _REF is None:
        _REF = _reference()
    return _REF


class LinearSolveError(RuntimeError):
    pass


class TaylorHood:
    """Dof layout, sparsity pattern and factorisation for one triangulation.

    ``p`` (2, nv) vertices, ``t`` (3, ne) counter-clockwise triangles, ``chain`` the
    free-surface vertex indices from bottom to top pole.
    """

    eps_rel = 1.0e-10
    min_jacobian_ratio = 0.2

    def __init__(self, p: np.ndarray, t: np.ndarray, chain: np.ndarray):
        from skfem import MeshTri1

        self.nv = p.shape[1]
        self.ne = t.shape[1]
        self.t = t
        self.chain = np.asarray(chain)
        m1 = MeshTri1(p, t, sort_t=False)
        self.facets = m1.facets  # (2, nf)
        self.t2f = m1.t2f  # (3, ne): facets 0-1, 1-2, 0-2 of each triangle
        self.nfac = self.facets.shape[1]
        key = {(int(a), int(b)): k for k, (a, b) in enumerate(zip(self.facets[0], self.facets[1]))}
        ch = self.chain
        self.facet_of_chain = np.array(
            [key[(int(min(a, b)), int(max(a, b)))] for a, b in zip(ch[:-1], ch[1:])], dtype=np.int64
        )
        self.n_nodes = self.nv + self.nfac
        self.nu = 2 * self.n_nodes
        self.ntot = self.nu + self.nv
        # P2 nodes of each element in scikit-fem's ElementTriP2 order
        self.enodes = np.vstack([t, self.nv + self.t2f])  # (6, ne)
        # chain nodes v0, m0, v1, ... as P2 node indices
        cn = np.empty(2 * len(self.facet_of_chain) + 1, dtype=np.int64)
        cn[0::2] = self.chain
        cn[1::2] = self.nv + self.facet_of_chain
        self.chain_nodes = cn
        self.node_dofs = np.stack([2 * cn, 2 * cn + 1])  # (2, 2n+1)
        self.edge_nodes = np.stack([cn[0:-1:2], cn[1::2], cn[2::2]], axis=1)  # (n, 3)
        # Dirichlet u_r = 0 on the axis
        axis_v = np.flatnonzero(p[0] == 0.0)
        on_axis = np.isin(self.facets[0], axis_v) & np.isin(self.facets[1], axis_v)
        axis_nodes = np.concatenate([axis_v, self.nv + np.flatnonzero(on_axis)])
        keep = np.ones(self.ntot, dtype=bool)
        keep[2 * axis_nodes] = False
        self.keep = keep
        pos = -np.ones(self.ntot, dtype=np.int64)
        pos[keep] = np.arange(int(keep.sum()))
        self.pos = pos
        self.nf = int(keep.sum())
        self._pattern()
        self._ldl = None
        self.n_factorisations = 0
        self.n_fallbacks = 0

    # ------------------------------------------------------------------ pattern
    def _pattern(self):
        ne = self.ne
        ed = np.empty((15, ne), dtype=np.int64)
        ed[0:12:2] = 2 * self.enodes
        ed[1:12:2] = 2 * self.enodes + 1
        ed[12:] = self.nu + self.t
        self.edofs = ed
        rows = [np.broadcast_to(ed[:, None, :], (15, 15, ne)).ravel()]
        cols = [np.broadcast_to(ed[None, :, :], (15, 15, ne)).ravel()]
        en = self.edge_nodes  # (n, 3)
        for c in range(2):
            d = 2 * en + c
            rows.append(np.repeat(d, 3, axis=1).ravel())
            cols.append(np.tile(d, (1, 3)).ravel())
        pd = self.nu + np.arange(self.nv)
        rows.append(pd)
        cols.append(pd)
        # the surface matrices' cross-component blocks (rz, then zr) come last: the entries
        # before them are summed in the same order whether or not a step has such blocks
        dr, dz = 2 * en, 2 * en + 1
        n_plain = sum(len(a.ravel()) for a in rows)
        rows += [np.repeat(dr, 3, axis=1).ravel(), np.repeat(dz, 3, axis=1).ravel()]
        cols += [np.tile(dz, (1, 3)).ravel(), np.tile(dr, (1, 3)).ravel()]
        R = self.pos[np.concatenate(rows)]
        C = self.pos[np.concatenate(cols)]
        ok = (R >= 0) & (C >= 0)
        self._ok = ok
        self._ok_plain = ok[:n_plain]
        nf = self.nf
        keyc = C[ok] * nf + R[ok]  # column-major order
        uniq, inv = np.unique(keyc, return_inverse=True)
        self._keys = uniq
        self._inv = inv
        self._inv_plain = inv[: int(self._ok_plain.sum())]
        self._nnz = len(uniq)
        self.indices = (uniq % nf).astype(np.int32)
        colidx = uniq // nf
        self.indptr = np.searchsorted(colidx, np.arange(nf + 1)).astype(np.int32)
        self._upper = np.flatnonzero(self.indices <= colidx)
        up_cols = colidx[self._upper]
        self.up_indices = self.indices[self._upper]
        self.up_indptr = np.searchsorted(up_cols, np.arange(nf + 1)).astype(np.int32)

    # ------------------------------------------------------------------ geometry
    def node_coordinates(self, p: np.ndarray, mid: np.ndarray) -> np.ndarray:
        """P2 node coordinates (2, n_nodes): vertices, straight mid-edges, chain mid nodes."""
        x = np.empty((2, self.n_nodes))
        x[:, : self.nv] = p
        x[:, self.nv:] = 0.5 * (p[:, self.facets[0]] + p[:, self.facets[1]])
        x[:, self.nv + self.facet_of_chain] = mid
        return x

    def element_nodes(self, p: np.ndarray, mid: np.ndarray) -> np.ndarray:
        """The six P2 nodes of every element (2, 6, ne): its vertices, then the nodes of its
        edges 0-1, 1-2, 0-2 (:meth:`node_coordinates` per element)."""
        return self.node_coordinates(p, mid)[:, self.enodes]

    def _jacobian(self, p, mid):
        Xq, Wq, N, dN, P = reference()
        xn = self.node_coordinates(p, mid)
        X6 = xn[:, self.enodes]  # (2, 6, ne)
        J = np.einsum("aie,ibq->abeq", X6, dN)  # dx_a/dxi_b
        det = J[0, 0] * J[1, 1] - J[0, 1] * J[1, 0]
        a, b, c = X6[:, 0], X6[:, 1], X6[:, 2]
        det_lin = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
        return xn, X6, J, det, det_lin

    def jacobian_ratio(self, p: np.ndarray, mid: np.ndarray) -> np.ndarray:
        """Per element, the smallest ratio of the isoparametric Jacobian (at the
        quadrature points and the vertices) to the straight triangle's: 1 for straight
        edges, towards 0 as a curved edge bends into its element."""
        _, X6, J, det, det_lin = self._jacobian(p, mid)
        # at the vertices the Jacobian is extreme for a quadratic map: check them too
        from skfem import ElementTriP2

        e2 = ElementTriP2()
        Xv = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
        dNv = np.array([e2.lbasis(Xv, i)[1] for i in range(6)])
        Jv = np.einsum("aie,ibq->abeq", X6, dNv)
        detv = Jv[0, 0] * Jv[1, 1] - Jv[0, 1] * Jv[1, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.minimum(det.min(axis=1), detv.min(axis=1)) / det_lin
        ratio[det_lin <= 0] = -np.inf
        return ratio

    def geometry(self, p: np.ndarray, mid: np.ndarray) -> dict:
        """Isoparametric quantities at the quadrature points of every element."""
        Xq, Wq, N, dN, P = reference()
        xn, X6, J, det, det_lin = self._jacobian(p, mid)
        # distortion of the curved elements: the Jacobian relative to the straight
        # triangle's; near zero the element is (nearly) inverted by its curved edge
        if np.any(det_lin <= 0) or np.any(det <= self.min_jacobian_ratio * det_lin[:, None]):
            raise MeshError("inverted or badly distorted isoparametric element")
        inv00, inv01 = J[1, 1] / det, -J[0, 1] / det
        inv10, inv11 = -J[1, 0] / det, J[0, 0] / det
        # grad_x phi = J^{-T} grad_xi phi
        Gr = dN[:, 0, None, :] * inv00[None] + dN[:, 1, None, :] * inv10[None]
        Gz = dN[:, 0, None, :] * inv01[None] + dN[:, 1, None, :] * inv11[None]
        r = np.einsum("ie,iq->eq", X6[0], N)
        W = r * det * Wq[None, :]
        return dict(xn=xn, Gr=Gr, Gz=Gz, r=r, W=W, N=N, P=P, det=det)

    # ------------------------------------------------------------------ assembly
    def volume_matrices(self, geo: dict, mu) -> np.ndarray:
        """Local 15x15 matrices (viscous + divergence) of every element: (15, 15, ne).
        ``mu`` is a scalar or an (ne, nq) array of viscosities."""
        Gr, Gz, r, W, N, P = geo["Gr"], geo["Gz"], geo["r"], geo["W"], geo["N"], geo["P"]
        Wm = 2.0 * mu * W
        Nr = N[:, None, :] / r[None]  # (6, ne, nq)
        A = np.zeros((15, 15, self.ne))
        GrW, GzW = Gr * Wm, Gz * Wm
        ee = "ieq,jeq->ije"
        GrGr = np.einsum(ee, GrW, Gr)
        GzGz = np.einsum(ee, GzW, Gz)
        GrGz = np.einsum(ee, GrW, Gz)
        NN = np.einsum(ee, Nr * Wm, Nr)
        A[0:12:2, 0:12:2] = GrGr + NN + 0.5 * GzGz
        A[1:12:2, 1:12:2] = GzGz + 0.5 * GrGr
        A[1:12:2, 0:12:2] = 0.5 * GrGz  # row v_z (i), column u_r (j): ½ ∂r v_z ∂z u_r
        A[0:12:2, 1:12:2] = 0.5 * GrGz.transpose(1, 0, 2)
        PW = P[:, None, :] * W  # (3, ne, nq)
        Br = -np.einsum(ee, PW, Gr + Nr)
        Bz = -np.einsum(ee, PW, Gz)
        A[12:, 0:12:2] = Br
        A[12:, 1:12:2] = Bz
        A[0:12:2, 12:] = Br.transpose(1, 0, 2)
        A[1:12:2, 12:] = Bz.transpose(1, 0, 2)
        return A

    def matrix(self, A_el: np.ndarray, S_rr: np.ndarray, S_zz: np.ndarray, eps: float,
               S_rz: np.ndarray | None = None, S_zr: np.ndarray | None = None) -> np.ndarray:
        """Global free-dof matrix data (CSC, on the fixed pattern) from element matrices
        (15, 15, ne), the chain's surface matrices (n, 3, 3) per edge and the pressure
        regularisation ``eps``. The surface matrix of an edge is the 2×2 block
        [[S_rr, S_rz], [S_zr, S_zz]] over its three nodes' (u_r, u_z): ``S_rz[e, i, j]``
        couples test v_r at node i with trial u_z at node j; ``S_zr`` defaults to its
        transpose. Without cross blocks (``S_rz`` None) the data is that of the diagonal
        blocks alone, summed in the same order."""
        vals = np.concatenate([A_el.ravel(), S_rr.ravel(), S_zz.ravel(), np.full(self.nv, -eps)])
        if S_rz is None:
            if S_zr is not None:
                raise ValueError("S_zr without S_rz")
            return np.bincount(self._inv_plain, weights=vals[self._ok_plain], minlength=self._nnz)
        if S_zr is None:
            S_zr = np.swapaxes(S_rz, 1, 2)
        vals = np.concatenate([vals, S_rz.ravel(), S_zr.ravel()])
        return np.bincount(self._inv, weights=vals[self._ok], minlength=self._nnz)

    def entry_index(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Positions in the data array (full CSC pattern) of the free-dof entries (rows, cols);
        every pair must be in the pattern."""
        key = np.asarray(cols, dtype=np.int64) * self.nf + np.asarray(rows, dtype=np.int64)
        k = np.searchsorted(self._keys, key)
        if np.any(k >= len(self._keys)) or np.any(self._keys[np.minimum(k, len(self._keys) - 1)] != key):
            raise ValueError("an entry outside the matrix pattern")
        return k

    def csc(self, data: np.ndarray) -> sparse.csc_matrix:
        return sparse.csc_matrix((data, self.indices, self.indptr), shape=(self.nf, self.nf))

    # ------------------------------------------------------------------ solving
    def factor(self, data: np.ndarray, eps: float):
        """Factorise the regularised matrix (data includes −eps on pressure)."""
        import qdldl

        if _FORCE_LU:
            self._eps_data, self._K0, self._eps, self._lu = data, None, eps, None
            self._pivoting_lu()
            self.n_factorisations += 1
            return

        up = sparse.csc_matrix((data[self._upper], self.up_indices, self.up_indptr), shape=(self.nf, self.nf))
        try:
            if self._ldl is None:
                self._ldl = qdldl.Solver(up, upper=True)
            else:
                self._ldl.update(up, upper=True)
        except Exception as exc:  # qdldl raises ValueError on a zero pivot
            raise LinearSolveError(f"LDL factorisation failed: {exc}") from None
        self.n_factorisations += 1
        # the unregularised matrix, for refinement
        self._eps_data = data
        self._K0 = None
        self._eps = eps
        self._lu = None

    def unregularised(self, data: np.ndarray, eps: float) -> sparse.csc_matrix:
        """The step matrix without the −eps pressure regularisation that ``data`` holds."""
        d = np.zeros(self.nf)
        d[self.pos[self.nu:]] = eps  # undo the -eps on the pressure diagonal
        return (self.csc(data) + sparse.diags(d)).tocsc()

    def _unregularised(self) -> sparse.csc_matrix:
        if self._K0 is None:
            self._K0 = self.unregularised(self._eps_data, self._eps)
        return self._K0

    def _pivoting_lu(self):
        """SuperLU with pivoting of the unregularised matrix (fallback and cross-check)."""
        if self._lu is None:
            try:
                self._lu = splu(self._unregularised(), permc_spec="COLAMD", diag_pivot_thresh=0.01,
                                options=dict(SymmetricMode=True))
            except RuntimeError as exc:
                raise LinearSolveError(f"singular Stokes matrix: {exc}") from None
        return self._lu

    def solve(self, b: np.ndarray, refine: bool = True) -> np.ndarray:
        if _FORCE_LU:
            return self._lu.solve(b)
        x = self._ldl.solve(b)
        if not refine:
            return x
        Kreg = self.csc(self._eps_data)
        pd = self.pos[self.nu:]

        def residual(x):  # b - K x for the unregularised K = Kreg + eps on the pressure
            r = b - Kreg @ x
            r[pd] -= self._eps * x[pd]
            return r

        x = x + self._ldl.solve(residual(x))
        r = residual(x)
        # the attainable residual is set by round-off on the nearly free rigid
        # translation (vanishing drag): ~1e-8 of |b|; far above it the factorisation broke
        scale = np.linalg.norm(b) + 1e-300
        if not np.all(np.isfinite(x)) or np.linalg.norm(r) > 1e-6 * scale:
            # a badly conditioned pivot sequence: fall back to pivoting LU
            self.n_fallbacks += 1
            x = self._pivoting_lu().solve(b)
        return x

    def solve_columns(self, B: np.ndarray) -> np.ndarray:
        """K⁻¹ B for the columns of a dense (nf, m) block (contact Schur complement)."""
        if self._lu is not None:
            return self._lu.solve(B)
        Bt = np.ascontiguousarray(B.T)
        out = np.empty_like(Bt)
        for j in range(Bt.shape[0]):
            out[j] = self._ldl.solve(Bt[j])
        return out.T
