"""Surface and mesh motion of the cell solver between steps.

:class:`MeshMotion` is the part of :class:`oracle.solver.CellSolver` that moves the cell:
the target spacing of the free-surface chain, remeshing with gmsh, and
:meth:`MeshMotion.advance`, which moves the chain by one step's velocity, keeps its
spacing, shape and enclosed volume, keeps nodes out of rigid bodies, and moves or
rebuilds the triangulation. :func:`node_normals` gives the chain's outward normals.
Everything is in the solver's scaled units (lengths / R_cell).
"""

from __future__ import annotations

import math

import numpy as np

from .mesh import CellMesh, ChainCurve, MeshError, check_simple, distribute, mesh_from_curve, repair_folds, spline_mids
from .state import CellState, StepResult


def node_normals(curve: ChainCurve) -> np.ndarray:
    """Outward unit normals at the chain nodes v0, m0, v1, ... (vertex normals are the
    average of the two adjacent edges' end normals; the poles' normals are ∓e_z)."""
    from .mesh import p2_shape

    nodes = curve.nodes()
    out = np.empty((2, 2 * curve.n_edges + 1))
    tans = []
    for xi in (0.0, 0.5, 1.0):
        _, dN = p2_shape(np.array([xi]))
        d = np.einsum("dnj,j->dn", nodes, dN[:, 0])
        d /= np.hypot(d[0], d[1])
        tans.append(np.stack([d[1], -d[0]]))
    out[:, 1::2] = tans[1]
    v = np.zeros((2, curve.X.shape[1]))
    v[:, :-1] += tans[0]
    v[:, 1:] += tans[2]
    v /= np.hypot(v[0], v[1])
    v[:, 0] = (0.0, -1.0)
    v[:, -1] = (0.0, 1.0)
    out[:, 0::2] = v
    return out


def _chain_node_points(curve: ChainCurve) -> np.ndarray:
    """Chain nodes in the order v0, m0, v1, m1, ..., v_n: (2, 2n+1)."""
    return curve.node_points()


class MeshMotion:
    """The chain and mesh motion of :class:`oracle.solver.CellSolver` (a mixin).

    The host class provides ``res`` (:class:`oracle.settings.Resolution`), ``bodies``
    (rigid bodies), ``material``, ``space(mesh)`` (the Taylor–Hood space of a mesh),
    ``_transfer`` and ``_move_markers`` (history and nucleus-marker transfer), and the
    counters ``n_redistributions``, ``n_fold_repairs``, ``n_remeshes``,
    ``n_kink_limits`` and the list ``volume_corrections``, which the methods here update.
    """

    # ------------------------------------------------------------------ meshing
    def target_spacing(self, curve: ChainCurve, contact_nodes: np.ndarray | None) -> np.ndarray:
        """Target edge length at the chain vertices."""
        res = self.res
        # curvature smoothed over neighbouring vertices: the discrete surface has kinks
        # at contact edges that must not drive the spacing to zero
        kappa = curve.curvature_at_vertices()
        kp = np.pad(kappa, 2, mode="edge")
        kappa = (kp[:-4] + kp[1:-3] + kp[2:-2] + kp[3:-1] + kp[4:]) / 5.0
        h = np.full(curve.X.shape[1], res.h)
        with np.errstate(divide="ignore"):
            h = np.minimum(h, res.curvature_resolution / np.maximum(kappa, 1e-12))
        if self.bodies:
            gaps = np.min([b.gap(curve.X) for b in self.bodies], axis=0)
            near = gaps < res.contact_band * res.h
            if contact_nodes is not None and contact_nodes.any():
                near |= contact_nodes[0::2]
            h = np.where(near, np.minimum(h, res.h * res.contact_factor), h)
        h = np.maximum(h, res.h_min_factor * res.h)
        # limit the gradation to a factor 1.3 per edge
        for _ in range(3):
            h[1:] = np.minimum(h[1:], 1.3 * h[:-1])
            h[:-1] = np.minimum(h[:-1], 1.3 * h[1:])
        return h

    def remesh(self, curve: ChainCurve, contact_nodes: np.ndarray | None = None, t: float = 0.0) -> CellMesh:
        """Redistribute the chain to the target spacing and rebuild the mesh."""
        s = curve.arc_length()
        h_v = self.target_spacing(curve, contact_nodes)
        s_new, _ = distribute(s[-1], s, 1.0 / h_v)
        new_curve = self._project_out_of_bodies(curve.resampled(s_new), t)
        h_new = np.interp(s_new, s, h_v)
        return self._mesh(new_curve, h_new)

    def _mesh(self, curve: ChainCurve, h_vertices: np.ndarray, size_points=None, interface=None) -> CellMesh:
        res = self.res
        return mesh_from_curve(curve, h_vertices, grading=res.grading, h_interior=res.interior_factor * res.h,
                               size_points=size_points, interface=interface)

    @property
    def conforming_nucleus(self) -> bool:
        """A compound cell whose nucleus interface is kept as element edges
        (``Resolution.nucleus_mesh = "conforming"``, :mod:`oracle.nucleus`)."""
        return (self.res.nucleus_mesh == "conforming" and getattr(self.material, "phase_dependent", False)
                and not self.material.homogeneous and self.material.radius < 1.0)

    def _interface_points(self, p: np.ndarray, t: np.ndarray, phase: np.ndarray):
        """A compound cell's nucleus interface as size sources for the next mesh: the
        vertices shared by nucleus and cytoplasm elements, with size h (without them the
        interior grading would make the interface elements twice as large as the
        surface's, and the staircase interface the dominant error)."""
        ph = phase[:, 0]
        nv = p.shape[1]
        hi = np.zeros(nv, dtype=bool)
        lo = np.zeros(nv, dtype=bool)
        hi[t[:, ph > 0.5].ravel()] = True
        lo[t[:, ph <= 0.5].ravel()] = True
        on = np.flatnonzero(hi & lo)
        return p[:, on], np.full(len(on), self.res.interface_factor * self.res.h)

    def advance(self, state: CellState, res: StepResult) -> CellState:
        """Move the surface and the mesh by one step.

        ``Resolution.mesh_motion = "lagrangian"`` (the default, and always for a cell with
        memory): every node moves with the material velocity; contact nodes slide along
        the wall. The mesh is kept while its triangles stay good and re-meshed by gmsh
        (with a stress transfer for a cell with memory) when the chain is redistributed
        or a triangle degrades. ``"normal"`` (the 0.2 Newtonian path): surface nodes move
        by the normal velocity only, contact nodes along the body normal, and the interior
        follows by harmonic extension (ALE). That path keeps nodes from sliding along
        curved walls, but its T* is first order in h (the contact edge lags by up to one
        edge); the Lagrangian path changes T* by at most 0.25 % under h/2
        (docs/validation/transit_newtonian.md).
        """
        dt = res.dt
        history = self.material.has_history
        lagrangian = history or self.res.mesh_motion == "lagrangian"
        new_curve = self._moved_chain(state, res, lagrangian)
        V_target = self._target_volume(state, res)
        t1 = state.t + dt
        new_curve, h_v, redistributed = self._regular_chain(new_curve, res.contact_nodes, t1)
        new_curve, dv = self._restore_volume(new_curve, V_target, t1)
        self.volume_corrections.append(dv)
        markers = self._move_markers(state, res, dt) if state.markers is not None else None
        mesh = self._next_mesh(state, res, new_curve, h_v, lagrangian, redistributed, markers)
        tau = grad = None
        phase = state.phase
        if history:
            if mesh.t is state.mesh.t:
                tau, grad = res.tau, res.grad
            else:
                tau, grad, phase = self._transfer(state.mesh, res, mesh, state.phase, state.phase_fraction, markers)
        return CellState(mesh=mesh, t=state.t + dt, volume0=state.volume0, contact=self._map_contact(state, mesh, res),
                         volume_ref=V_target, tau=tau, grad=grad, phase=phase, phase_fraction=state.phase_fraction,
                         markers=markers)

    def _moved_chain(self, state: CellState, res: StepResult, lagrangian: bool) -> ChainCurve:
        """The free-surface chain of ``state`` moved by ``res.dt`` times the step's nodal
        velocity ``res.u_nodes``: the whole velocity when ``lagrangian``, else its normal
        part, along the body normal for nodes in contact. The poles are kept on the axis
        (r = 0). Returns the new chain (scaled units), not yet redistributed."""
        curve = state.mesh.curve
        dt = res.dt
        nrm = node_normals(curve)
        if lagrangian:
            # the surface and the mesh move with the material, contact nodes slide on the
            # wall (a cell with memory must: it carries its stress at material points)
            disp = dt * res.u_nodes
        if not lagrangian and res.contact_nodes.any() and self.bodies:
            # nodes in contact move along the body's normal, which keeps them on it
            pts = _chain_node_points(curve)
            c = res.contact_nodes
            gaps = np.array([b.gap(pts[:, c], state.t) for b in self.bodies])
            nb = np.argmin(gaps, axis=0)
            for k, body in enumerate(self.bodies):
                sel = np.flatnonzero(c)[nb == k]
                if len(sel):
                    nrm[:, sel] = -body.normal(pts[:, sel], state.t)
        if not lagrangian:
            un = np.sum(res.u_nodes * nrm, axis=0)
            disp = dt * un * nrm
        X = curve.X + disp[:, 0::2]
        M = curve.M + disp[:, 1::2]
        X[0, 0] = X[0, -1] = 0.0
        return ChainCurve(X, M)

    @staticmethod
    def _target_volume(state: CellState, res: StepResult) -> float:
        """The volume the chain should enclose after the step (scaled units): the
        reference volume of ``state`` (its present volume if it has none) plus ``res.dt``
        times the discrete volume flux 2π ∮ u·n r ds of the step's velocity on the old chain.

        That flux is the exact rate of the semi-discrete (continuous-time) system, which is
        zero up to quadrature error because the constant is a P1 pressure test function.
        The explicit position update, the normal projection, the redistribution of the
        chain, the spline mid nodes and the contact projection all change the volume at
        O(dt²) or O(h⁴) per step; a final uniform normal offset of the free nodes
        (:meth:`_restore_volume`) removes that, so the drift that remains is the flow
        discretisation's own. ``volume_corrections`` keeps what was removed."""
        curve = state.mesh.curve
        dt = res.dt
        q = curve.quadrature()
        N = q["N"]
        un_q = np.einsum("dnj,jq->dnq", np.stack([res.u_nodes[:, 0:-1:2], res.u_nodes[:, 1::2], res.u_nodes[:, 2::2]], axis=2), N)
        flux = 2 * np.pi * np.sum(np.sum(un_q * q["n"], axis=0) * q["x"][0] * q["J"] * q["w"][None, :])
        V_ref = state.volume_ref if math.isfinite(state.volume_ref) else curve.volume()
        return V_ref + dt * flux

    def _regular_chain(self, curve: ChainCurve, contact_nodes: np.ndarray, t: float):
        """A moved chain made fit for the next step at time ``t``: redistributed to the
        target spacing when its spacing is off (counted in ``n_redistributions``),
        spline mid nodes (``Resolution.spline_mids``), nodes inside a body put back on
        it, kinks limited, and a fold repaired if the chain is no longer simple (counted
        in ``n_fold_repairs``). ``contact_nodes``: bool over the chain nodes of the step.
        Returns (chain, target spacing at its vertices, whether it was redistributed)."""
        redistributed = False
        if self.spacing_off(curve, contact_nodes):
            redistributed = True
            s_old = curve.arc_length()
            h_v = self.target_spacing(curve, contact_nodes)
            s_new, _ = distribute(s_old[-1], s_old, 1.0 / h_v)
            curve = curve.resampled(s_new)
            h_v = np.interp(s_new, s_old, h_v)
            self.n_redistributions += 1
        else:
            h_v = self.target_spacing(curve, contact_nodes)
        if self.res.spline_mids:
            curve = spline_mids(curve, tol=self.res.spline_tol, keep=self._body_shaped_edges(curve, t))
        curve = self._project_out_of_bodies(curve, t)
        curve = self._limit_kinks(curve)
        try:
            check_simple(curve)
        except MeshError:
            curve = self._project_out_of_bodies(repair_folds(curve), t)
            self.n_fold_repairs += 1
        return curve, h_v, redistributed

    def _next_mesh(self, state: CellState, res: StepResult, new_curve: ChainCurve, h_v: np.ndarray,
                   lagrangian: bool, redistributed: bool, markers: np.ndarray | None = None) -> CellMesh:
        """The mesh after the step, bounded by ``new_curve``: the old triangulation moved
        (with the material when ``lagrangian``, else by harmonic extension) while the chain
        keeps its edges and the moved triangles stay good; otherwise a new gmsh mesh at the
        vertex spacing ``h_v`` (counted in ``n_remeshes``), its distorted curved elements
        relaxed, with a conforming nucleus's interface ``markers`` (moved) as element edges.
        A cell with memory re-meshes whenever its chain was ``redistributed``.
        Raises :class:`oracle.mesh.MeshError` when even the new mesh is distorted (the
        driver then retries the step smaller)."""
        dt = res.dt
        history = self.material.has_history
        mesh = None
        # (a cell with memory re-meshes, and transfers its stress, when its chain is
        # redistributed: the new surface nodes are no longer material points)
        if new_curve.n_edges == state.mesh.curve.n_edges and not (lagrangian and redistributed):
            # keep the triangulation and move it (with the material, or ALE) while its
            # elements stay good
            if lagrangian:
                p = state.mesh.p + dt * res.u_vertices
                p[:, state.mesh.chain] = new_curve.X
                moved = state.mesh.with_points(p, new_curve.M)
            else:
                moved = state.mesh.moved(new_curve)
            if moved.triangle_quality().min() >= self.res.min_quality:
                try:
                    moved._cache["geo"] = self.space(moved).geometry(moved.p, moved.mid)
                    mesh = moved
                except MeshError:
                    pass
        if mesh is None:
            size_points = interface = None
            if self.conforming_nucleus and markers is not None:
                interface = (markers, np.full(markers.shape[1], self.res.interface_factor * self.res.h))
            elif history and state.phase is not None and not self.material.homogeneous:
                size_points = self._interface_points(state.mesh.p + dt * res.u_vertices, state.mesh.t, state.phase)
            mesh = self._mesh(new_curve, h_v, size_points, interface)
            self.n_remeshes += 1
            mesh = self._relax_curved_elements(mesh)
            # still distorted: refuse the step (the driver retries it smaller)
            mesh._cache["geo"] = self.space(mesh).geometry(mesh.p, mesh.mid)
        return mesh

    max_sagitta = 0.15  # mid-node offset from the chord, as a fraction of the chord

    def _limit_kinks(self, curve: ChainCurve) -> ChainCurve:
        """Pull mid-edge nodes that sit further than ``max_sagitta`` chords off their
        chord back to that bound. A resolved surface bends a few degrees per edge
        (sagitta ≲ 0.03 chord); an offset of 0.15 is a kink — it forms where a node leaves
        or joins a wall — that would invert the curved element."""
        X0, X1 = curve.X[:, :-1], curve.X[:, 1:]
        chord = X1 - X0
        L = np.hypot(chord[0], chord[1])
        nrm = np.stack([chord[1], -chord[0]]) / L
        off = curve.M - 0.5 * (X0 + X1)
        s = np.sum(off * nrm, axis=0)
        lim = self.max_sagitta * L
        bad = np.abs(s) > lim
        if not bad.any():
            return curve
        self.n_kink_limits += int(bad.sum())
        M = curve.M.copy()
        M[:, bad] -= (s[bad] - np.sign(s[bad]) * lim[bad]) * nrm[:, bad]
        return ChainCurve(curve.X.copy(), M)

    def _relax_curved_elements(self, mesh: CellMesh, target: float = 0.35) -> CellMesh:
        """Halve the bend of free-surface edges whose curved element is distorted
        (Jacobian ratio below ``target``), up to three times. This happens only at kinks
        of a node spacing or less where the surface meets a wall; the volume this moves
        (of order sagitta x chord) is put back by the next step's volume restoration."""
        th = self.space(mesh)
        for _ in range(3):
            ratio = th.jacobian_ratio(mesh.p, mesh.mid)
            bad_el = np.flatnonzero(ratio < target)
            if len(bad_el) == 0:
                break
            # chain edges of those elements
            fac = th.t2f[:, bad_el].ravel()
            k = np.flatnonzero(np.isin(th.facet_of_chain, fac))
            if len(k) == 0:
                break
            ch = mesh.chain
            chord_mid = 0.5 * (mesh.p[:, ch[k]] + mesh.p[:, ch[k + 1]])
            mid = mesh.mid.copy()
            mid[:, k] = chord_mid + 0.5 * (mid[:, k] - chord_mid)
            self.n_kink_limits += len(k)
            mesh = mesh.with_points(mesh.p, mid)
        return mesh

    def _restore_volume(self, curve: ChainCurve, V_target: float, t: float):
        """Offset the nodes that are clear of every body along their normals so that the
        enclosed volume is V_target. Returns (curve, relative volume change applied)."""
        pts = _chain_node_points(curve)
        free = np.ones(pts.shape[1], dtype=bool)
        for body in self.bodies:
            free &= body.gap(pts, t) > 1e-9
        V = curve.volume()
        dv = V_target - V
        for _ in range(2):
            nrm = node_normals(curve)
            delta = (V_target - curve.volume()) / curve.area()
            A_free_frac = max(free.mean(), 1e-3)
            pts = _chain_node_points(curve) + (delta / A_free_frac) * nrm * free
            pts[0, 0] = pts[0, -1] = 0.0
            curve = ChainCurve(pts[:, 0::2].copy(), pts[:, 1::2].copy())
        return curve, dv / V_target

    def _body_shaped_edges(self, curve: ChainCurve, t: float) -> np.ndarray | None:
        """With ``Resolution.spline_near_bodies = False``, the chain edges with a node within
        ``contact_band`` × h of a body (their shape is the body's, which the vertex spline of
        :func:`oracle.mesh.spline_mids` does not follow: at an indenter's corner it pulled mid
        nodes off the body at every step); else None (every edge splined)."""
        if self.res.spline_near_bodies or not self.bodies:
            return None
        pts = _chain_node_points(curve)
        gap = np.min([body.gap(pts, t) for body in self.bodies], axis=0)
        near = gap < self.res.contact_band * self.res.h
        return near[0:-1:2] | near[1::2] | near[2::2]

    def _project_out_of_bodies(self, curve: ChainCurve, t: float) -> ChainCurve:
        """Move nodes that ended up (slightly) inside a rigid body back onto its surface,
        along the body normal (second-order errors of the linearised contact condition)."""
        if not self.bodies:
            return curve
        pts = _chain_node_points(curve)
        for body in self.bodies:
            g = body.gap(pts, t)
            bad = g < 0
            if bad.any():
                pts[:, bad] -= g[bad] * body.normal(pts[:, bad], t)
        pts[0, 0] = pts[0, -1] = 0.0
        return ChainCurve(pts[:, 0::2].copy(), pts[:, 1::2].copy())

    def spacing_off(self, curve: ChainCurve, contact_nodes) -> bool:
        L = curve.edge_lengths()
        h_t = self.target_spacing(curve, contact_nodes)
        ratio = L / (0.5 * (h_t[1:] + h_t[:-1]))
        off = curve.M - 0.5 * (curve.X[:, 1:] + curve.X[:, :-1])
        # mid-node off-centre along the chord, as a fraction of the chord
        chord = curve.X[:, 1:] - curve.X[:, :-1]
        along = np.abs(np.sum(off * chord, axis=0)) / np.sum(chord**2, axis=0)
        return bool(ratio.max() > self.res.long_edge_ratio or ratio.min() < self.res.short_edge_ratio
                    or along.max() > 0.15)

    @staticmethod
    def _map_contact(state, mesh, res) -> np.ndarray:
        """Contact flags carried to the new chain (by nearest old node if remeshed)."""
        n_new = 2 * mesh.curve.n_edges + 1
        old = res.contact_nodes
        if len(old) == n_new:
            return old.copy()
        new_pts = _chain_node_points(mesh.curve)
        old_pts = _chain_node_points(state.mesh.curve) + res.dt * res.u_nodes
        d = (new_pts[0][:, None] - old_pts[0][None, :]) ** 2 + (new_pts[1][:, None] - old_pts[1][None, :]) ** 2
        return old[np.argmin(d, axis=1)]
