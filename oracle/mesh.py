"""Meshes of the axisymmetric cell: a linear triangulation with a curved (P2) free surface.

The cell occupies a region of the (r, z) half-plane r >= 0. Its boundary is the free
surface (a *chain* of quadratic edges from the bottom pole on the axis to the top pole,
through r > 0) closed by a straight segment of the symmetry axis.

Elements are six-node isoparametric triangles whose interior edges are straight and whose
free-surface edges are quadratic through a stored mid-edge node, which is what P2/P1
Taylor-Hood needs to see surface tension without spurious corner forces (Bathe et al. 2002, the isoparametric free surface).
Meshes are built by gmsh from the chain; between remeshes the interior follows the free
surface by harmonic extension (ALE, ``CellMesh.moved``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Gauss–Legendre rule on [0, 1] used for every line integral over the chain.
_GL_X, _GL_W = np.polynomial.legendre.leggauss(5)
GL_X = 0.5 * (_GL_X + 1.0)
GL_W = 0.5 * _GL_W


def p2_shape(xi):
    """Quadratic Lagrange shape functions on [0, 1] with nodes at 0, 1/2, 1 (start, mid, end)."""
    xi = np.asarray(xi, dtype=float)
    N = np.stack([2.0 * (xi - 0.5) * (xi - 1.0), 4.0 * xi * (1.0 - xi), 2.0 * xi * (xi - 0.5)])
    dN = np.stack([4.0 * xi - 3.0, 4.0 - 8.0 * xi, 4.0 * xi - 1.0])
    return N, dN


_GL_SHAPE = p2_shape(GL_X)  # (3, q) values and derivatives at the Gauss points


class MeshError(RuntimeError):
    """The mesh became unusable (inverted element, failed remesh)."""


@dataclass
class ChainCurve:
    """The free surface as a chain of quadratic edges.

    ``X`` (2, n+1) are the edge end points (vertices) from bottom pole to top pole and
    ``M`` (2, n) the mid-edge nodes. Edge k runs from X[:, k] through M[:, k] to X[:, k+1].
    """

    X: np.ndarray
    M: np.ndarray
    # quadrature data, computed on first use: a chain is not modified in place
    _quad: dict | None = field(default=None, init=False, repr=False, compare=False)

    @property
    def n_edges(self) -> int:
        return self.M.shape[1]

    def node_points(self) -> np.ndarray:
        """All chain nodes in the order v0, m0, v1, m1, ..., v_n: (2, 2n+1)."""
        out = np.empty((2, 2 * self.n_edges + 1))
        out[:, 0::2] = self.X
        out[:, 1::2] = self.M
        return out

    def nodes(self) -> np.ndarray:
        """(2, n, 3) node coordinates per edge: start, mid, end."""
        return np.stack([self.X[:, :-1], self.M, self.X[:, 1:]], axis=2)

    def evaluate(self, k, xi):
        """Points and tangents (derivative wrt xi) at edge indices k and local xi."""
        k = np.asarray(k)
        N, dN = p2_shape(xi)
        nodes = self.nodes()[:, k, :]  # (2, m, 3)
        pts = np.einsum("dmj,jm->dm", nodes, N)
        der = np.einsum("dmj,jm->dm", nodes, dN)
        return pts, der

    def quadrature(self):
        """Per-edge quadrature data at the Gauss points: dict of arrays (n, q)."""
        if self._quad is not None:
            return self._quad
        N, dN = _GL_SHAPE
        nodes = self.nodes()  # (2, n, 3)
        x = np.einsum("dnj,jq->dnq", nodes, N)
        dx = np.einsum("dnj,jq->dnq", nodes, dN)
        J = np.hypot(dx[0], dx[1])
        if np.any(J <= 0):
            raise MeshError("degenerate free-surface edge (zero length)")
        t = dx / J
        n = np.stack([t[1], -t[0]])  # outward normal for a chain oriented bottom -> top
        self._quad = dict(x=x, J=J, t=t, n=n, N=N, dN=dN, w=GL_W)
        return self._quad

    def edge_lengths(self) -> np.ndarray:
        q = self.quadrature()
        return (q["J"] * q["w"][None, :]).sum(axis=1)

    def arc_length(self) -> np.ndarray:
        """Cumulative arc length at the vertices (n+1,)."""
        return np.concatenate([[0.0], np.cumsum(self.edge_lengths())])

    def volume(self) -> float:
        """Volume of revolution enclosed by the chain and the axis: ∫ π r² dz (per full turn)."""
        q = self.quadrature()
        dz = q["t"][1] * q["J"]
        return float(np.pi * np.sum(q["x"][0] ** 2 * dz * q["w"][None, :]))

    def area(self) -> float:
        """Surface area of the free surface (full turn): ∫ 2π r ds."""
        q = self.quadrature()
        return float(2 * np.pi * np.sum(q["x"][0] * q["J"] * q["w"][None, :]))

    def curvature_at_vertices(self) -> np.ndarray:
        """|in-plane curvature| at the vertices, from the adjacent quadratic edges (n+1,)."""
        nodes = self.nodes()
        # the second derivative of a quadratic edge is constant: 4 (X0 - 2 M + X1)
        d2 = 4.0 * (nodes[:, :, 0] - 2.0 * nodes[:, :, 1] + nodes[:, :, 2])
        out = np.zeros(self.X.shape[1])
        kap = []
        for xi in (0.0, 1.0):
            _, dN = p2_shape(np.array([xi]))
            d1 = np.einsum("dnj,j->dn", nodes, dN[:, 0])
            cross = np.abs(d1[0] * d2[1] - d1[1] * d2[0])
            kap.append(cross / np.hypot(d1[0], d1[1]) ** 3)
        out[:-1] = kap[0]
        out[1:] = np.maximum(out[1:], kap[1])
        out[1:-1] = np.maximum(kap[0][1:], kap[1][:-1])
        return out

    def locate(self, s_targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Edge index and local coordinate of points at given arc lengths (monotone)."""
        # fine sampling of arc length inside each edge, then linear inversion
        m = 16
        xi = np.linspace(0.0, 1.0, m + 1)
        N, dN = p2_shape(xi)
        nodes = self.nodes()
        dx = np.einsum("dnj,jq->dnq", nodes, dN)
        speed = np.hypot(dx[0], dx[1])  # (n, m+1)
        seg = 0.5 * (speed[:, 1:] + speed[:, :-1]) / m  # trapezoid per sub-interval
        # correct the trapezoid to the Gauss length per edge so arc lengths are consistent
        L_gauss = self.edge_lengths()
        seg *= (L_gauss / seg.sum(axis=1))[:, None]
        s_fine = np.concatenate([[0.0], np.cumsum(seg.ravel())])
        k_fine = np.concatenate([np.repeat(np.arange(self.n_edges), m), [self.n_edges - 1]])
        xi_fine = np.concatenate([np.tile(xi[:-1], self.n_edges), [1.0]])
        # global parameter u = k + xi is monotone in s; interpolate it
        u_fine = k_fine + xi_fine
        u_fine[-1] = self.n_edges
        u = np.interp(s_targets, s_fine, u_fine)
        k = np.clip(np.floor(u).astype(int), 0, self.n_edges - 1)
        return k, u - k

    def resampled(self, s_vertices: np.ndarray) -> "ChainCurve":
        """A new chain with vertices at arc lengths ``s_vertices`` (first 0, last total) and
        mid-edge nodes at the arc-length midpoints, all on the present curve."""
        s_mid = 0.5 * (s_vertices[1:] + s_vertices[:-1])
        k, xi = self.locate(np.concatenate([s_vertices, s_mid]))
        pts, _ = self.evaluate(k, xi)
        nv = len(s_vertices)
        X = pts[:, :nv].copy()
        X[:, 0] = self.X[:, 0]
        X[:, -1] = self.X[:, -1]
        X[0, 0] = X[0, -1] = 0.0  # poles stay on the axis
        return ChainCurve(X, pts[:, nv:].copy())


def spline_mids(curve: "ChainCurve", tol: float | None = None, keep: np.ndarray | None = None) -> "ChainCurve":
    """The chain with its mid-edge nodes re-sampled from the cubic spline through its
    vertices (chord-length parameter; the chain is mirrored across the axis at both
    poles so the spline meets the axis at a right angle, as a smooth axisymmetric
    surface does). For a smooth surface this moves the mid nodes by O(h^4); what it
    removes is the mid-node zigzag that P2 surface nodes can carry independently of
    their vertices. With ``tol`` only mid nodes further than about ``tol`` chord
    lengths from the spline are moved (weight 1/(1 + (dev / tol L)^2)). ``keep``: a mask over
    the edges whose mid nodes stay as they are (e.g. where a body, not the surface's own
    smoothness, shapes it)."""
    from scipy.interpolate import CubicSpline

    X = curve.X
    n = X.shape[1]
    k = min(3, n - 1)
    lo = X[:, 1 : k + 1][:, ::-1] * np.array([[-1.0], [1.0]])
    hi = X[:, n - 1 - k : n - 1][:, ::-1] * np.array([[-1.0], [1.0]])
    P = np.hstack([lo, X, hi])
    d = np.hypot(*np.diff(P, axis=1))
    u = np.concatenate([[0.0], np.cumsum(d)])
    sp = CubicSpline(u, P, axis=1)
    um = 0.5 * (u[k : k + n - 1] + u[k + 1 : k + n])
    Ms = sp(um)
    if tol is None:
        return ChainCurve(X.copy(), Ms)
    # keep mid nodes within ~tol chords of the spline as they are (a resolved surface
    # deviates by O(h^4)); pull outliers (zigzag) onto it, smoothly in the deviation
    L = np.hypot(*np.diff(X, axis=1))
    dev = curve.M - Ms
    f = 1.0 / (1.0 + (np.hypot(dev[0], dev[1]) / (tol * L)) ** 2)
    if keep is not None:
        f = np.where(keep, 1.0, f)
    return ChainCurve(X.copy(), Ms + f * dev)


def distribute(s_total: float, density_s: np.ndarray, density: np.ndarray, n: int | None = None):
    """Arc-length positions of vertices equidistributing ∫ density ds (density = 1/h).

    Returns (s_vertices, n_edges)."""
    cum = np.concatenate(
        [[0.0], np.cumsum(0.5 * (density[1:] + density[:-1]) * np.diff(density_s))]
    )
    if n is None:
        n = max(4, int(round(cum[-1])))
    targets = np.linspace(0.0, cum[-1], n + 1)
    s = np.interp(targets, cum, density_s)
    s[0], s[-1] = 0.0, s_total
    return s, n


@dataclass
class CellMesh:
    """Linear triangulation ``p`` (2, nv), ``t`` (3, ne) with a curved free surface.

    ``chain`` lists the vertex indices of the free surface from bottom pole to top pole;
    ``mid`` (2, len(chain) - 1) the free-surface mid-edge nodes.
    """

    p: np.ndarray
    t: np.ndarray
    chain: np.ndarray
    mid: np.ndarray
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def copy(self) -> "CellMesh":
        return CellMesh(self.p.copy(), self.t.copy(), self.chain.copy(), self.mid.copy())

    @property
    def curve(self) -> ChainCurve:
        c = self._cache.get("curve")
        if c is None:
            c = self._cache["curve"] = ChainCurve(self.p[:, self.chain], self.mid)
        return c

    @property
    def axis_vertices(self) -> np.ndarray:
        if "axis" not in self._cache:
            self._cache["axis"] = np.flatnonzero(self.p[0] == 0.0)
        return self._cache["axis"]

    def skfem_mesh(self):
        """The isoparametric six-node skfem mesh (MeshTri2) and the facet index of each
        chain edge."""
        from skfem import MeshTri2

        if "facet_of_chain" not in self._cache:
            from skfem import MeshTri1

            m1 = MeshTri1(self.p, self.t, sort_t=False)
            facets = m1.facets
            key = {(int(a), int(b)): k for k, (a, b) in enumerate(zip(facets[0], facets[1]))}
            ch = self.chain
            idx = []
            for a, b in zip(ch[:-1], ch[1:]):
                lo, hi = (int(a), int(b)) if a < b else (int(b), int(a))
                idx.append(key[(lo, hi)])
            self._cache["facet_of_chain"] = np.array(idx)
            self._cache["facets"] = facets
        facets = self._cache["facets"]
        mids = 0.5 * (self.p[:, facets[0]] + self.p[:, facets[1]])
        mids[:, self._cache["facet_of_chain"]] = self.mid
        m2 = MeshTri2(doflocs=np.hstack([self.p, mids]), t=self.t, sort_t=False)
        return m2, self._cache["facet_of_chain"]

    def moved(self, new_curve: ChainCurve) -> "CellMesh":
        """The same triangulation with the free surface moved to ``new_curve`` (same
        number of edges) and the interior vertices following by harmonic extension of
        the chain displacement (ALE); axis vertices slide along the axis. Topology
        caches (facets, the Taylor–Hood space) carry over.

        The extension is the P1 Laplace problem on this mesh, factorised once per
        topology."""
        from scipy.sparse.linalg import splu

        if new_curve.n_edges != len(self.chain) - 1:
            raise ValueError("moved() needs a chain with the same number of edges")
        c = self._cache
        if "ale" not in c:
            K = _p1_laplacian(self.p, self.t)
            nv = self.p.shape[1]
            fixed_z = np.zeros(nv, dtype=bool)
            fixed_z[self.chain] = True
            fixed_r = fixed_z.copy()
            fixed_r[self.axis_vertices] = True
            ale = []
            for fixed in (fixed_r, fixed_z):
                free = np.flatnonzero(~fixed)
                fix = np.flatnonzero(fixed)
                Kff = K[free][:, free].tocsc()
                ale.append((free, fix, splu(Kff) if len(free) else None, K[free][:, fix].tocsr()))
            c["ale"] = ale
        d = np.zeros_like(self.p)
        d[:, self.chain] = new_curve.X - self.p[:, self.chain]
        for comp, (free, fix, lu, Kfc) in enumerate(c["ale"]):
            if lu is not None:
                d[comp, free] = lu.solve(-(Kfc @ d[comp, fix]))
        p = self.p + d
        p[:, self.chain] = new_curve.X
        return self.with_points(p, new_curve.M)

    _TOPOLOGY_CACHE = ("axis", "facets", "facet_of_chain", "space", "ale")

    def with_points(self, p: np.ndarray, mid: np.ndarray) -> "CellMesh":
        """The same triangulation with new vertex positions ``p`` (axis vertices kept on the
        axis) and free-surface mid nodes ``mid``; the topology caches (facets, the
        Taylor–Hood space, the ALE factorisation) carry over, the geometric ones do not."""
        p = np.array(p, dtype=float)
        p[0, self.axis_vertices] = 0.0
        out = CellMesh(p=p, t=self.t, chain=self.chain, mid=np.array(mid, dtype=float))
        for key in self._TOPOLOGY_CACHE:
            if key in self._cache:
                out._cache[key] = self._cache[key]
        return out

    def triangle_quality(self) -> np.ndarray:
        """Radius-ratio quality of the straight-sided triangles (1 = equilateral, <=0 inverted)."""
        a = self.p[:, self.t[0]]
        b = self.p[:, self.t[1]]
        c = self.p[:, self.t[2]]
        area2 = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
        la = np.hypot(*(b - c))
        lb = np.hypot(*(c - a))
        lc = np.hypot(*(a - b))
        return 2.0 * np.sqrt(3.0) * area2 / (la**2 + lb**2 + lc**2)

    def volume(self) -> float:
        return self.curve.volume()


def _p1_laplacian(p: np.ndarray, t: np.ndarray):
    """Stiffness matrix of the plain (planar) P1 Laplacian on a triangulation."""
    from scipy import sparse

    a, b, c = p[:, t[0]], p[:, t[1]], p[:, t[2]]
    e = [c - b, a - c, b - a]  # edge opposite each vertex
    area2 = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    rows, cols, vals = [], [], []
    for i in range(3):
        for j in range(3):
            rows.append(t[i])
            cols.append(t[j])
            vals.append((e[i][0] * e[j][0] + e[i][1] * e[j][1]) / (2.0 * np.abs(area2)))
    nv = p.shape[1]
    return sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(nv, nv))


# --------------------------------------------------------------------------- gmsh

_GMSH_READY = False


def _gmsh():
    global _GMSH_READY
    import gmsh

    if not _GMSH_READY:
        # not interruptible: gmsh would install a SIGINT handler, which only the main
        # thread may do (Dask runs jobs in worker threads)
        gmsh.initialize(readConfigFiles=False, interruptible=False)
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.Verbosity", 0)
        _GMSH_READY = True
    return gmsh


MIN_MESH_SIZE = 1e-3  # R_cell; the presets' spacing floor is 0.015-0.024
NEAR_TOUCH = 0.2  # a vertex closer than this x its size to a non-adjacent chain edge: refuse to mesh


def _nearest_non_adjacent(X: np.ndarray) -> tuple[float, int]:
    """Smallest distance from a chain vertex to a chain edge not incident to it (the two
    axis end points excluded from each other), and that vertex."""
    P = X.T
    A, B = P[:-1], P[1:]
    AB = B - A
    L2 = np.maximum(np.sum(AB * AB, axis=1), 1e-300)
    d = P[:, None, :] - A[None, :, :]  # (vertices, edges, 2)
    t = np.clip(np.einsum("vek,ek->ve", d, AB) / L2, 0.0, 1.0)
    dist = np.linalg.norm(d - t[..., None] * AB[None], axis=2)
    n = len(P)
    v = np.arange(n)[:, None]
    e = np.arange(n - 1)[None, :]
    dist[(e == v) | (e == v - 1)] = np.inf
    dist[0, -1] = dist[-1, 0] = np.inf  # the chain's two ends meet the axis
    k = int(np.argmin(dist))
    i = k // (n - 1)
    return float(dist.flat[k]), i


def orient_ccw(p: np.ndarray, t: np.ndarray) -> None:
    """Reorder, in place, the triangles ``t`` (3, m) of nodes ``p`` (2, n) counter-clockwise."""
    a, b, c = p[:, t[0]], p[:, t[1]], p[:, t[2]]
    area2 = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    flip = area2 < 0
    t1 = t[1].copy()
    t[1, flip] = t[2, flip]
    t[2, flip] = t1[flip]


def gmsh_triangles(gmsh, what: str):
    """After ``gmsh.model.mesh.generate(2)``: (node tags, node coordinates as gmsh gives
    them (flat x, y, z), the linear triangles (3, m) by node tag). Raises
    :class:`MeshError` when gmsh made no triangles for ``what``."""
    tags, coords, _ = gmsh.model.mesh.getNodes()
    etypes, _, enodes = gmsh.model.mesh.getElements(2)
    tri = None
    for et, en in zip(etypes, enodes):
        if et == 2:
            tri = np.asarray(en, dtype=np.int64).reshape(-1, 3).T
    if tri is None:
        raise MeshError(f"gmsh produced no triangles for {what}")
    return tags, coords, tri


def mesh_from_curve(curve: ChainCurve, h_vertices: np.ndarray, grading: float = 0.0,
                    h_interior: float | None = None, size_points: tuple | None = None,
                    interface: tuple | None = None) -> CellMesh:
    """Triangulate the region bounded by a free-surface chain and the axis with gmsh.

    The chain edges are kept as they are (one element edge each). Inside, the element
    size at x is min(h_interior, min_i(h_i + grading |x - X_i|)) over the chain
    vertices X_i with sizes ``h_vertices``: the mesh coarsens away from the free surface
    (where the flow is smooth) at the given rate. ``grading = 0`` keeps the chain's sizes.
    ``size_points`` = (X (2, k), h (k,)): interior points that join the chain vertices as
    sources of that size field (e.g. along a compound cell's nucleus interface; used only
    with ``grading > 0``). ``interface`` = (I (2, m), h (m,)): a polyline inside the cell from
    the axis to the axis (I[0, 0] = I[0, -1] = 0, bottom to top, between the chain's poles),
    kept as element edges (one per segment), so no element straddles it; its points join
    the size sources.
    """
    X = curve.X
    check_simple(curve)
    hv = np.asarray(h_vertices, dtype=float)
    _refuse_unmeshable(X, hv)
    gmsh = _gmsh()
    gmsh.model.add("cell")
    h_cap = float(h_interior) if h_interior is not None else float(hv.max())
    if interface is not None:
        size_points = interface if size_points is None else tuple(
            np.concatenate([np.asarray(a, dtype=float), np.asarray(b, dtype=float)], axis=-1)
            for a, b in zip(size_points, interface))
    if grading > 0.0:
        gmsh.model.mesh.setSizeCallback(_graded_size(X, hv, grading, h_cap, size_points))
    try:
        tags, coords, tri_nodes, chain_tags = _generate_cell(gmsh, X, h_vertices, grading, interface)
    except MeshError:
        raise
    except Exception as exc:  # gmsh raises plain Exceptions
        raise MeshError(f"gmsh failed to mesh the cell: {exc}") from None
    finally:
        if grading > 0.0:
            gmsh.model.mesh.removeSizeCallback()
        gmsh.model.remove()
    p, t, chain = _cell_arrays(tags, coords, tri_nodes, chain_tags, X)
    return CellMesh(p=p, t=t, chain=chain, mid=curve.M.copy())


def _refuse_unmeshable(X: np.ndarray, hv: np.ndarray) -> None:
    """Raise :class:`MeshError` for a chain (vertices X (2, n), sizes ``hv`` (n,), in
    R_cell) that gmsh should not be asked to mesh: a size not finite or below
    ``MIN_MESH_SIZE``, or a vertex closer than ``NEAR_TOUCH`` times its size to a
    non-adjacent edge."""
    if not (np.all(np.isfinite(hv)) and hv.min() > MIN_MESH_SIZE):
        raise MeshError(f"refusing to mesh: element size {hv.min():.3g} R_cell below {MIN_MESH_SIZE:g}")
    gap, i = _nearest_non_adjacent(X)
    if gap < NEAR_TOUCH * hv[i]:
        # gmsh does not return from a boundary that nearly touches itself (found in a
        # coarse soft-cell snap-through: a vertex 0.004 R_cell from a non-adjacent edge of
        # a zigzag hung generate() with every 2-D algorithm); refuse, so that the step is
        # retried smaller or the run fails with this reason
        raise MeshError(f"refusing to mesh: the surface nearly touches itself (vertex {i} is {gap:.3g} R_cell "
                        f"from a non-adjacent edge, local size {hv[i]:.3g})")


def _graded_size(X: np.ndarray, hv: np.ndarray, grading: float, h_cap: float, size_points: tuple | None):
    """gmsh's size callback (dim, tag, x, y, z, lc) -> size for the graded interior:
    min(h_cap, min_i(h_i + grading |x - X_i|)) over the chain vertices X (2, n) with
    sizes ``hv`` and the optional ``size_points`` (X (2, k), h (k,)), tabulated on a grid
    of spacing min(hv)/2 and interpolated bilinearly (lengths in R_cell)."""
    # the size field tabulated on a grid (vectorised) and looked up bilinearly in
    # plain Python: gmsh calls the callback thousands of times per mesh
    hmin = float(hv.min())
    g = 0.5 * hmin
    x0, y0 = -g, float(X[1].min()) - g
    nx = int((X[0].max() + 2 * g - x0) / g) + 2
    ny = int((X[1].max() + g - y0) / g) + 2
    gx = x0 + g * np.arange(nx)
    gy = y0 + g * np.arange(ny)
    src, hs = X, hv
    if size_points is not None and np.size(size_points[1]):
        src = np.concatenate([X, np.asarray(size_points[0], dtype=float)], axis=1)
        hs = np.concatenate([hv, np.asarray(size_points[1], dtype=float)])
    d = np.hypot(gx[:, None, None] - src[0][None, None, :], gy[None, :, None] - src[1][None, None, :])
    table = np.minimum(h_cap, np.min(hs[None, None, :] + grading * d, axis=2)).tolist()

    def size(dim, tag, x, y, z, lc):
        fx = min(max((x - x0) / g, 0.0), nx - 1.000001)
        fy = min(max((y - y0) / g, 0.0), ny - 1.000001)
        i, j = int(fx), int(fy)
        a, b = fx - i, fy - j
        r0, r1 = table[i], table[i + 1]
        return (1 - a) * ((1 - b) * r0[j] + b * r0[j + 1]) + a * ((1 - b) * r1[j] + b * r1[j + 1])

    return size


def _generate_cell(gmsh, X: np.ndarray, h_vertices: np.ndarray, grading: float, interface: tuple | None = None):
    """Triangulate, in the current gmsh model, the polygon of the chain vertices X (2, n)
    closed by the axis, one element edge per chain edge, point sizes ``h_vertices``
    (sizes from the callback instead when ``grading > 0``); with an ``interface``
    polyline (:func:`mesh_from_curve`) the two regions it parts as two surfaces sharing
    its segments. Returns (node tags, node coordinates (flat xyz), triangle node tags
    (3, nt), node tag of each chain vertex); raises what gmsh raises, or
    :class:`MeshError` for an unusable triangulation."""
    n = X.shape[1]
    geo = gmsh.model.geo
    pts = [geo.addPoint(float(X[0, i]), float(X[1, i]), 0.0, float(h_vertices[i])) for i in range(n)]
    lines = [geo.addLine(pts[i], pts[i + 1]) for i in range(n - 1)]
    kept = list(lines)
    if interface is None:
        geo.addPlaneSurface([geo.addCurveLoop(lines + [geo.addLine(pts[-1], pts[0])])])
    else:
        I, hI = np.asarray(interface[0], dtype=float), np.asarray(interface[1], dtype=float)
        if not (I[0, 0] == 0.0 == I[0, -1] and X[1, 0] < I[1, 0] < I[1, -1] < X[1, -1]):
            raise MeshError("the interface must run from the axis to the axis between the surface's poles")
        ip = [geo.addPoint(float(I[0, k]), float(I[1, k]), 0.0, float(hI[k])) for k in range(I.shape[1])]
        il = [geo.addLine(ip[k], ip[k + 1]) for k in range(len(ip) - 1)]
        inner_axis = geo.addLine(ip[-1], ip[0])
        geo.addPlaneSurface([geo.addCurveLoop(il + [inner_axis])])
        outer = lines + [geo.addLine(pts[-1], ip[-1])] + [-L for L in reversed(il)] + [geo.addLine(ip[0], pts[0])]
        geo.addPlaneSurface([geo.addCurveLoop(outer)])
        kept += il
    geo.synchronize()
    for L in kept:
        gmsh.model.mesh.setTransfiniteCurve(L, 2)
    gmsh.option.setNumber("Mesh.Algorithm", 6)
    gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0 if grading > 0.0 else 1)
    gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0 if grading > 0.0 else 1)
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
    gmsh.model.mesh.generate(2)
    tags, coords, tri_nodes = gmsh_triangles(gmsh, "the cell")
    chain_tags = []
    for ptag in pts:
        nt, _, _ = gmsh.model.mesh.getNodes(0, ptag)
        chain_tags.append(int(nt[0]))
    return tags, coords, tri_nodes, chain_tags


def _cell_arrays(tags, coords, tri_nodes, chain_tags, X: np.ndarray):
    """The mesh arrays from gmsh's output (as :func:`_generate_cell` returns it): vertices
    p (2, nv) numbered in tag order (nodes no triangle uses dropped), triangles t (3, nt)
    counter-clockwise, and the vertex index of each chain vertex, whose coordinates are
    set to the chain's X (2, n) exactly, the poles and near-axis vertices on r = 0.
    Returns (p, t, chain)."""
    tags = np.asarray(tags, dtype=np.int64)
    coords = np.asarray(coords).reshape(-1, 3)[:, :2].T
    used = np.unique(tri_nodes)
    index = -np.ones(tags.max() + 1, dtype=np.int64)
    order = np.argsort(tags)
    tags_sorted = tags[order]
    keep = tags_sorted[np.isin(tags_sorted, used)]
    index[keep] = np.arange(len(keep))
    tag_pos = {int(tg): k for k, tg in enumerate(tags)}
    p = np.ascontiguousarray(coords[:, [tag_pos[int(tg)] for tg in keep]])
    t = np.ascontiguousarray(index[tri_nodes])
    chain = index[np.asarray(chain_tags)]
    p[0, np.abs(p[0]) < 1e-14 * max(1.0, np.abs(p).max())] = 0.0
    p[:, chain] = X  # exact chain coordinates
    p[0, chain[0]] = p[0, chain[-1]] = 0.0
    orient_ccw(p, t)
    return p, t, chain


def _first_crossing(P: np.ndarray):
    """First pair (i, j), i < j - 1, of crossing segments of the closed polygon P (with
    the closing axis segment), or None."""
    A = np.hstack([P[:, :-1], P[:, -1:]])
    B = np.hstack([P[:, 1:], P[:, :1]])
    m = A.shape[1]
    d = B - A
    ox = A[0][:, None] - A[0][None, :]
    oy = A[1][:, None] - A[1][None, :]
    den = d[0][:, None] * d[1][None, :] - d[1][:, None] * d[0][None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (d[0][None, :] * oy - d[1][None, :] * ox) / den
        u = (d[0][:, None] * oy - d[1][:, None] * ox) / den
    i, j = np.triu_indices(m, k=2)
    keep = ~((i == 0) & (j == m - 1))
    i, j = i[keep], j[keep]
    si, uj = -s[i, j], -u[i, j]
    hit = np.isfinite(si) & (si > 1e-12) & (si < 1 - 1e-12) & (uj > 1e-12) & (uj < 1 - 1e-12)
    if not hit.any():
        return None
    k = int(np.flatnonzero(hit)[0])
    return int(i[k]), int(j[k]), float(si[k])


def repair_folds(curve: ChainCurve, max_cut: int = 8) -> ChainCurve:
    """Cut small self-intersecting folds (at most ``max_cut`` nodes) out of a chain and
    re-interpolate it on the polygon through its nodes, keeping the edge count.

    Folds of a few nodes can form where a free surface leaves a wall at a grazing angle;
    the loop they enclose is of the order of the node spacing squared."""
    P = curve.node_points()
    for _ in range(5):
        hit = _first_crossing(P)
        if hit is None:
            break
        i, j, si = hit
        if j - i > max_cut or j >= P.shape[1] - 1:
            raise MeshError(f"free surface intersects itself (segments {i} and {j}), fold too large to cut")
        x = P[:, i] + si * (P[:, i + 1] - P[:, i])
        P = np.hstack([P[:, : i + 1], x[:, None], P[:, j + 1:]])
    else:
        raise MeshError("free surface folds could not be cut")
    seg = np.hypot(*np.diff(P, axis=1))
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = curve.n_edges
    sv = np.linspace(0.0, s[-1], 2 * n + 1)
    Q = np.stack([np.interp(sv, s, P[0]), np.interp(sv, s, P[1])])
    Q[0, 0] = Q[0, -1] = 0.0
    return ChainCurve(Q[:, 0::2].copy(), Q[:, 1::2].copy())


def check_simple(curve: ChainCurve) -> None:
    """Raise MeshError unless chain + axis bound a simple region in r >= 0.

    The chain is checked as the polygon through its vertices and mid-nodes; gmsh can
    hang on self-intersecting input, so this runs before every mesh generation."""
    P = curve.node_points()
    if np.any(P[0] < -1e-12) or not np.all(np.isfinite(P)):
        raise MeshError("free surface crossed the axis or is not finite")
    if np.any(P[0, 1:-1] <= 0.0):
        raise MeshError("free surface touches the axis away from the poles")
    if not P[1, -1] > P[1, 0]:
        raise MeshError("poles out of order (top pole below bottom pole)")
    hit = _first_crossing(P)
    if hit is not None:
        raise MeshError(f"free surface intersects itself (segments {hit[0]} and {hit[1]})")


def sphere_curve(n_edges: int, R: float = 1.0, z0: float = 0.0) -> ChainCurve:
    """Half great circle of a sphere (radius R, centre on the axis at z0), n equal edges."""
    th = np.linspace(0.0, np.pi, n_edges + 1)
    thm = 0.5 * (th[1:] + th[:-1])
    X = np.stack([R * np.sin(th), z0 - R * np.cos(th)])
    X[0, 0] = X[0, -1] = 0.0
    M = np.stack([R * np.sin(thm), z0 - R * np.cos(thm)])
    return ChainCurve(X, M)


def shape_curve(radius_fn, n_edges: int, z0: float = 0.0) -> ChainCurve:
    """Chain for an axisymmetric star-shaped body r_s = radius_fn(θ) about (0, z0);
    θ measured from the bottom pole (θ = 0 at z = z0 - r_s)."""
    th = np.linspace(0.0, np.pi, n_edges + 1)
    thm = 0.5 * (th[1:] + th[:-1])

    def pts(a):
        rs = radius_fn(a)
        return np.stack([rs * np.sin(a), z0 - rs * np.cos(a)])

    X = pts(th)
    X[0, 0] = X[0, -1] = 0.0
    return ChainCurve(X, pts(thm))
