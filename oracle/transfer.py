"""Transfer of quadrature-point fields (stress, history, the nucleus' phase) between the
meshes of a remesh: point location in the old mesh, P2 interpolation of the recovered
nodal values, and the whole-element nucleus of its conserved share of the volume."""

from __future__ import annotations

import math

import numpy as np

from .fem import reference
from .nucleus import inside


def _signed_depth(x: np.ndarray, curve: np.ndarray) -> np.ndarray:
    """Signed distance of points x (2, m) of the (r, z) half-plane from a curve (2, k)
    running from the axis to the axis: positive inside the region it bounds with the axis."""
    a, b = curve[:, :-1], curve[:, 1:]
    ab = b - a
    L2 = np.maximum(np.sum(ab**2, axis=0), 1e-300)
    s = np.clip(((x[0][:, None] - a[0]) * ab[0] + (x[1][:, None] - a[1]) * ab[1]) / L2, 0.0, 1.0)
    d = np.hypot(x[0][:, None] - a[0] - s * ab[0], x[1][:, None] - a[1] - s * ab[1]).min(axis=1)
    return np.where(inside(x, curve), d, -d)


def _whole_elements(phase_q: np.ndarray, W: np.ndarray, fraction: float = float("nan"),
                    rank: np.ndarray | None = None) -> np.ndarray:
    """A phase field at quadrature points (ne, nq) made whole per element: the elements
    with the largest share of the phase (or the highest ``rank``, e.g. the depth inside a
    tracked interface) are taken, in that order, until their (weighted)
    volume is closest to ``fraction`` of the whole (the field's own integral if
    ``fraction`` is NaN), so remeshing neither smears the interface nor changes the
    phase's volume by more than part of one element."""
    vol_e = np.sum(W, axis=1)
    share = np.sum(phase_q * W, axis=1) / vol_e
    target = float(np.sum(share * vol_e)) if not math.isfinite(fraction) else fraction * float(np.sum(vol_e))
    order = np.argsort(-(share if rank is None else rank), kind="stable")
    cum = np.cumsum(vol_e[order])
    k = int(np.argmin(np.abs(np.concatenate([[0.0], cum]) - target)))
    out = np.zeros(len(vol_e))
    out[order[:k]] = 1.0
    return np.repeat(out[:, None], W.shape[1], axis=1)


def _p2_shape(xi: np.ndarray, eta: np.ndarray):
    """The P2 basis on the reference triangle in :func:`_p2_basis`'s order and its
    derivatives in ξ and η: three arrays (6, ...)."""
    L0 = 1.0 - xi - eta
    z = np.zeros_like(xi)
    phi = np.stack([L0 * (2 * L0 - 1), xi * (2 * xi - 1), eta * (2 * eta - 1), 4 * L0 * xi, 4 * xi * eta,
                    4 * L0 * eta])
    dxi = np.stack([1 - 4 * L0, 4 * xi - 1, z, 4 * (L0 - xi), 4 * eta, -4 * eta])
    deta = np.stack([1 - 4 * L0, z, 4 * eta - 1, -4 * xi, 4 * xi, 4 * (L0 - eta)])
    return phi, dxi, deta


def _p2_basis(xi: np.ndarray, eta: np.ndarray) -> np.ndarray:
    """scikit-fem's ElementTriP2 basis (vertices, then edges 0-1, 1-2, 0-2) at reference
    points: (6, m). (Evaluated by scikit-fem itself: the default transfer's numbers are
    those of the stored runs to the bit.)"""
    from skfem import ElementTriP2

    X = np.stack([np.asarray(xi, dtype=float), np.asarray(eta, dtype=float)])
    e = ElementTriP2()
    return np.array([e.lbasis(X, i)[0] for i in range(6)])


_Q2P = None


def _quad_to_p2() -> np.ndarray:
    """(6, nq) matrix taking values at the degree-4 quadrature points of a triangle to
    the P2 nodal values of the quadratic through them."""
    global _Q2P
    if _Q2P is None:
        Xq = reference()[0]
        V = _p2_basis(Xq[0], Xq[1]).T  # V[q, k] = phi_k(x_q)
        _Q2P = np.linalg.inv(V)
    return _Q2P


def curved_elements(X: np.ndarray) -> np.ndarray:
    """Mask (ne,) of the elements of six-node coordinates ``X`` (2, 6, ne) (vertices, then
    the mid nodes of edges 0-1, 1-2, 0-2) with a mid node off its chord."""
    chord = 0.5 * (X[:, [0, 1, 0]] + X[:, [1, 2, 2]])
    size = np.abs(X[:, :3]).max(axis=(0, 1)) + 1e-300
    return np.abs(X[:, 3:] - chord).max(axis=(0, 1)) > 1e-12 * size


def _inverse_p2(X: np.ndarray, pts: np.ndarray, lam0: np.ndarray, iters: int = 12) -> np.ndarray:
    """Reference coordinates of points ``pts`` (2, m) in curved P2 elements of nodes
    ``X`` (2, 6, m), by Newton's method on the element map from the straight triangle's
    barycentric coordinates ``lam0`` (3, m). Returns barycentric coordinates (3, m);
    NaN where Newton does not converge (a point far outside its element)."""
    xi, eta = lam0[1].copy(), lam0[2].copy()
    scale = np.hypot(*(X[:, 1] - X[:, 0]))
    ok = np.ones(pts.shape[1], dtype=bool)
    for _ in range(iters):
        phi, dxi, deta = _p2_shape(xi, eta)
        r = np.einsum("dkm,km->dm", X, phi) - pts
        J = np.stack([np.einsum("dkm,km->dm", X, dxi), np.einsum("dkm,km->dm", X, deta)], axis=1)  # (2, 2, m)
        det = J[0, 0] * J[1, 1] - J[0, 1] * J[1, 0]
        ok &= np.abs(det) > 1e-14 * scale**2
        det = np.where(ok, det, 1.0)
        dxi_ = (J[1, 1] * r[0] - J[0, 1] * r[1]) / det
        deta_ = (-J[1, 0] * r[0] + J[0, 0] * r[1]) / det
        xi = np.clip(xi - dxi_, -1.0, 2.0)
        eta = np.clip(eta - deta_, -1.0, 2.0)
    phi = _p2_shape(xi, eta)[0]
    ok &= np.hypot(*(np.einsum("dkm,km->dm", X, phi) - pts)) <= 1e-10 * scale
    lam = np.stack([1.0 - xi - eta, xi, eta])
    return np.where(ok[None], lam, np.nan)


def _locate(p: np.ndarray, t: np.ndarray, pts: np.ndarray, nodes: tuple | None = None):
    """Barycentric coordinates (3, m) and containing triangle (m,) of points in a
    triangulation; a point outside every triangle gets the triangle with the nearest
    centroid among a few candidates, with its coordinates clipped to it. With ``nodes``
    (the six-node coordinates (2, 6, ne) and :func:`curved_elements`' mask), a curved element's coordinates are the inverse of its
    P2 map rather than of its straight triangle, so a field on the curved elements is
    read where it lives."""
    from scipy.spatial import cKDTree

    cen = p[:, t].mean(axis=1)  # (2, ne)
    tree = cKDTree(cen.T)
    k = min(8, t.shape[1])
    _, cand = tree.query(pts.T, k=k)
    cand = np.atleast_2d(cand)
    if cand.shape[0] != pts.shape[1]:
        cand = cand.T
    a, b, c = p[:, t[0]], p[:, t[1]], p[:, t[2]]
    best_tri = cand[:, 0].copy()
    best_score = np.full(pts.shape[1], -np.inf)
    best_lam = None
    for j in range(k):
        e = cand[:, j]
        A, B, C = a[:, e], b[:, e], c[:, e]
        det = (B[0] - A[0]) * (C[1] - A[1]) - (B[1] - A[1]) * (C[0] - A[0])
        l1 = ((pts[0] - A[0]) * (C[1] - A[1]) - (pts[1] - A[1]) * (C[0] - A[0])) / det
        l2 = ((B[0] - A[0]) * (pts[1] - A[1]) - (B[1] - A[1]) * (pts[0] - A[0])) / det
        lam = np.stack([1.0 - l1 - l2, l1, l2])
        if nodes is not None:
            X, curved = nodes
            cv = np.flatnonzero(curved[e])
            if len(cv):
                lc = _inverse_p2(X[:, :, e[cv]], pts[:, cv], lam[:, cv])
                good = np.isfinite(lc[0])
                lam[:, cv[good]] = lc[:, good]
        score = lam.min(axis=0)  # >= 0 inside
        better = score > best_score
        best_score = np.where(better, score, best_score)
        best_tri = np.where(better, e, best_tri)
        best_lam = lam if best_lam is None else np.where(better[None], lam, best_lam)
    # outside (near the curved surface): clip to the triangle and renormalise
    lam = np.clip(best_lam, 0.0, None)
    lam /= lam.sum(axis=0, keepdims=True)
    return lam, best_tri
