"""The one axisymmetric cell solver.

Per time step it solves, on the current configuration, the creeping-flow problem of an
incompressible cell (Taylor–Hood P2/P1 on six-node isoparametric triangles, axisymmetric
(r, z) form with weight r)::

    ∫ 2μ D(u):D(v) r − ∫ p div v r − ∫ q div u r
      + dt ∫_Γ γ ∇_Γu:∇_Γv r ds + ε ∫_Γ u·v r ds
      + ∫_Γ [κ_s ∇_Γ·u ∇_Γ·v + 2 η_s dev D_Γ(u) : dev D_Γ(v)] r ds
      = − ∫_Γ γ ∇_Γ·v r ds − ∫_Γ p_ext n·v r ds + Σ_i λ_i n_i·v(x_i)

* surface tension by the surface-divergence form with Bänsch's semi-implicit term
  (the curvature is evaluated at the end of the step, X + dt u, to first order), which
  removes the capillary time-step limit;
* a viscous cortex (surface dilatational and shear viscosities κ_s, η_s; 0 by default)
  by the same surface virtual power, implicit in u;
* ε is a vanishing external drag (default 1e-6 μ/R_cell, the analogue of the paper's
  μ_ext/μ = 1e-6 in its tapered-tube check), present only so that a free cell with a net
  pressure force has a finite velocity;
* frictionless contact with rigid bodies: for every free-surface node near a body, the
  linearised non-penetration condition gap + dt n·(u − V) ≥ 0 with a non-negative
  multiplier λ (a nodal force along the body normal). The resulting linear
  complementarity problem is solved on the last step's active set when that (or one of
  two primal-dual updates of it) holds, with one factorisation of K + κ C_Aᵀ C_A and
  augmented-Lagrangian multipliers; otherwise exactly on the small dense Schur complement
  of the candidate set (docs/oracle.md, Contact). A fixed number of tries: no cycling.

Positions move with the computed velocity (forward position update, implicit
velocity: the scheme is first order in dt). The free surface is a chain of quadratic
edges; between gmsh remeshes the triangulation moves with it (harmonic extension for a
Newtonian cell, with the material for a cell with memory, whose stress lives at the
quadrature points and is transferred on remeshing): :class:`oracle.motion.MeshMotion`,
which :class:`CellSolver` inherits. The data passed between steps (:class:`CellState`,
:class:`StepResult`, :class:`StepInfo`) is defined in :mod:`oracle.state` and
re-exported here. Method and safeguards: docs/oracle.md.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import sparse
from skfem import BilinearForm

from .fem import TaylorHood, reference
from .materials import Material, rate_of_deformation, with_time_scheme
from .geometry import RigidBody
from .contact import ContactSolve, _solve_lcp  # noqa: F401 (re-exported)
from .errors import SolverError  # noqa: F401 (re-exported)
from .driver import DEFAULT_WALL_BUDGET, Decision, RunLog, record, simulate, _simulate  # noqa: F401 (re-exported)
from .settings import Resolution, run_settings  # noqa: F401 (re-exported)
from .transfer import _locate, _p2_basis, curved_elements, _quad_to_p2, _signed_depth, _whole_elements
from .mesh import CellMesh, ChainCurve, MeshError, check_simple, distribute, mesh_from_curve, repair_folds, spline_mids  # noqa: F401 (re-exported)
from .motion import MeshMotion, _chain_node_points, node_normals
from .state import CellState, PressureLoad, StepInfo, StepResult  # noqa: F401 (re-exported)


# --------------------------------------------------------------------------- forms


@BilinearForm
def _viscous(u, v, w):
    r = w.x[0]
    Drz_u = 0.5 * (u.grad[0][1] + u.grad[1][0])
    Drz_v = 0.5 * (v.grad[0][1] + v.grad[1][0])
    return 2.0 * (
        u.grad[0][0] * v.grad[0][0]
        + u.grad[1][1] * v.grad[1][1]
        + u[0] * v[0] / r**2
        + 2.0 * Drz_u * Drz_v
    ) * r


@BilinearForm
def _divergence(u, q, w):
    r = w.x[0]
    return -q * (u.grad[0][0] + u.grad[1][1] + u[0] / r) * r


def _add_surface_viscosity(Krr, Kzz, q: dict, kappa_s: float, eta_s: float):
    """The viscous cortex's surface matrices added to the diagonal blocks, and its
    cross block: ∫_Γ [κ_s (d_ss + d_φφ)(δ_ss + δ_φφ) + η_s (d_ss − d_φφ)(δ_ss − δ_φφ)] r ds,
    the virtual power of the surface stress κ_s (∇_s·u) I_s + 2 η_s (D_s − ½ ∇_s·u I_s)
    with the axisymmetric surface rates d_ss = t·∂s u (meridian) and d_φφ = u_r/r
    (parallel); ``q`` is the chain's quadrature (:meth:`oracle.mesh.ChainCurve.quadrature`).
    Returns (Krr, Kzz, Krz), Krz[e, i, j] for test v_r at node i and trial u_z at node j."""
    r, J, t, w, N, dN = q["x"][0], q["J"], q["t"], q["w"][None, :], q["N"], q["dN"]
    # rates times r J per shape function: d_ss r J = r t·dN (ξ-derivative), d_φφ r J = J N
    ss_r = np.einsum("nq,jq->njq", r * t[0], dN)
    ss_z = np.einsum("nq,jq->njq", r * t[1], dN)
    pp_r = np.einsum("nq,jq->njq", J, N)
    wq = w / (r * J)  # (rJ)⁻² × r J ds-weight

    def form(a, b):
        return np.einsum("nq,niq,njq->nij", wq, a, b)

    plus, minus = ss_r + pp_r, ss_r - pp_r
    Krr = Krr + kappa_s * form(plus, plus) + eta_s * form(minus, minus)
    Kzz = Kzz + (kappa_s + eta_s) * form(ss_z, ss_z)
    Krz = kappa_s * form(plus, ss_z) + eta_s * form(minus, ss_z)
    return Krr, Kzz, Krz


def courant_spacing(curve: ChainCurve) -> np.ndarray:
    """The length (scaled) against which a chain node's motion is measured, one per node of
    ``curve`` (2n+1): the edge at a mid node, the shorter adjacent edge at a vertex."""
    L = curve.edge_lengths()
    h_node = np.empty(2 * len(L) + 1)
    h_node[1::2] = L
    h_node[0::2] = np.minimum(np.concatenate([[L[0]], L]), np.concatenate([L, [L[-1]]]))
    return h_node


class CellSolver(MeshMotion, ContactSolve):
    """Axisymmetric incompressible cell with surface tension, pressure loads and contact.

    Everything is in scaled units (lengths / R_cell; the experiment chooses the stress
    unit). ``material`` gives the viscosity, ``tension`` the cortical tension (and, through
    its ``dilatational_viscosity`` and ``shear_viscosity``, a viscous cortex, assembled
    implicitly: :func:`_add_surface_viscosity`), ``bodies`` the rigid obstacles, ``load``
    the external pressure on the free surface.
    """

    def __init__(
        self,
        material: Material,
        tension,
        bodies: list[RigidBody] | None = None,
        load: PressureLoad | None = None,
        resolution: Resolution | None = None,
        candidate_distance: float | None = None,
        film: float = 0.0,
    ):
        if not (film >= 0 and math.isfinite(film)):
            raise ValueError(f"film drag coefficient must be non-negative and finite, got {film!r}")
        if not isinstance(material, Material):
            raise TypeError(f"{type(material).__name__} is not a bulk law (oracle.materials.Material: derive from "
                            "BulkLaw and set the flags it needs)")
        self.res = resolution or Resolution()
        self.material = with_time_scheme(material, self.res.time_scheme)
        # plasma lubrication film on the wetted (contact) surface: traction −film·u
        # (a Couette film μ_plasma/δ against a wall at rest; scaled units)
        self.film = float(film)
        self.picard_iterations: list[int] = []
        self.tension = tension
        self.bodies = list(bodies or [])
        self.load = load
        self.candidate_distance = candidate_distance
        self.n_factorisations = 0
        # contact steps solved on the last step's active set (one factorisation, no Schur
        # complement) and steps that fell back to the exact complementarity solve
        self.n_contact_guessed = 0
        self.n_contact_exact = 0
        self.n_redistributions = 0
        self.n_fold_repairs = 0
        self.n_remeshes = 0
        self.n_kink_limits = 0
        self.n_transfers = 0
        self.volume_corrections: list[float] = []

    def initial_state(self, curve: ChainCurve) -> CellState:
        # two passes: spacing from the given curve, then from the redistributed one
        mesh = self.remesh(curve)
        mesh = self.remesh(mesh.curve)
        phase = markers = None
        if self.material.phase_dependent:
            # the nucleus, concentric with the resting cell (its volume centroid on the axis)
            geo = mesh._cache.get("geo") or self.space(mesh).geometry(mesh.p, mesh.mid)
            mesh._cache["geo"] = geo
            xq = self._quadrature_points(mesh, geo)
            W = geo["W"]
            centre = np.array([0.0, float(np.sum(xq[1] * W) / np.sum(W))])
            if self.conforming_nucleus:
                return self._conforming_start(mesh, centre)
            if self.material.radius < 1.0 and not self.material.homogeneous:
                # a mesh with size interface_factor × h along the sphere, then the phase on
                # it, and the interface markers (four per element edge along it)
                h_i = self.res.interface_factor * self.res.h
                nb = max(int(math.ceil(math.pi * self.material.radius / h_i)), 2)
                th_ = np.linspace(0.0, math.pi, nb + 1)
                ring = np.stack([self.material.radius * np.sin(th_), centre[1] - self.material.radius * np.cos(th_)])
                mesh = self._mesh(mesh.curve, self.target_spacing(mesh.curve, None),
                                  size_points=(ring, np.full(ring.shape[1], h_i)))
                geo = self.space(mesh).geometry(mesh.p, mesh.mid)
                mesh._cache["geo"] = geo
                xq = self._quadrature_points(mesh, geo)
                W = geo["W"]
                th_m = np.linspace(0.0, math.pi, 4 * nb + 1)
                markers = np.stack([self.material.radius * np.sin(th_m),
                                    centre[1] - self.material.radius * np.cos(th_m)])
            # whole elements: the element whose centroid lies inside is nucleus (the
            # interface runs along element edges, where P2 velocities may kink; an
            # interface through elements would stiffen every element it cuts)
            xc = np.sum(xq * W, axis=2) / np.sum(W, axis=1)
            phase = np.repeat(self.material.initial_phase(xc, centre)[:, None], W.shape[1], axis=1)
            fraction = float(np.sum(phase * W) / np.sum(W))
        return CellState(mesh=mesh, t=0.0, volume0=mesh.volume(), phase=phase,
                         phase_fraction=fraction if phase is not None else float("nan"), markers=markers)

    def _conforming_start(self, mesh: CellMesh, centre: np.ndarray) -> CellState:
        """The start of a compound cell with a conforming nucleus: the sphere's polyline
        (:func:`oracle.nucleus.sphere_interface`, at interface_factor × h) as element edges
        of a new mesh of ``mesh``'s surface, the phase exactly the elements inside it, the
        polyline as the markers."""
        from .nucleus import sphere_interface

        h_i = self.res.interface_factor * self.res.h
        I = sphere_interface(self.material.radius, float(centre[1]), h_i)
        mesh = self._mesh(mesh.curve, self.target_spacing(mesh.curve, None), interface=(I, np.full(I.shape[1], h_i)))
        geo = self.space(mesh).geometry(mesh.p, mesh.mid)
        mesh._cache["geo"] = geo
        phase = self._conforming_phase(mesh, geo, I)
        fraction = float(np.sum(phase * geo["W"]) / np.sum(geo["W"]))
        return CellState(mesh=mesh, t=0.0, volume0=mesh.volume(), phase=phase, phase_fraction=fraction, markers=I)

    def _conforming_phase(self, mesh: CellMesh, geo, I: np.ndarray) -> np.ndarray:
        """φ (ne, nq) of a mesh whose elements do not straddle the polyline ``I``: 1 for
        the elements whose vertex centroid lies inside it."""
        from .nucleus import inside

        xc = mesh.p[:, mesh.t].mean(axis=1)  # (2, ne)
        return np.repeat(inside(xc, I).astype(float)[:, None], geo["W"].shape[1], axis=1)

    def _quadrature_points(self, mesh: CellMesh, geo) -> np.ndarray:
        """(2, ne, nq) positions of a mesh's quadrature points (on its curved elements)."""
        th = self.space(mesh)
        _, _, N, _, _ = reference()
        return np.einsum("aie,iq->aeq", geo["xn"][:, th.enodes], N)

    # ------------------------------------------------------------------ one step
    def space(self, mesh: CellMesh) -> TaylorHood:
        """The Taylor–Hood space of a mesh's topology (built once, kept while it moves)."""
        th = mesh._cache.get("space")
        if th is None:
            th = TaylorHood(mesh.p, mesh.t, mesh.chain)
            mesh._cache["space"] = th
        return th

    def _assemble(self, mesh: CellMesh, dt: float, t: float, contact_prev, prestress: np.ndarray | None = None,
                  mu: np.ndarray | float | None = None):
        """Assemble the step's saddle-point matrix on the free dofs (u_r = 0 on the axis
        eliminated) and its right-hand side; ``prestress`` (ne, nq, 4) is a known extra
        stress (history laws), moved to the right-hand side as −∫ σ₀ : ∇v r dA."""
        th = self.space(mesh)
        geo = mesh._cache.pop("geo", None) or th.geometry(mesh.p, mesh.mid)
        if mu is None:
            mu = self.material.effective_viscosity(dt)
        A_el = th.volume_matrices(geo, mu)
        W = geo["W"]
        nu, npr = th.nu, th.nv
        curve = mesh.curve
        node_dofs = th.node_dofs
        E = np.stack([2 * th.edge_nodes, 2 * th.edge_nodes + 1])  # (2, n, 3)

        q = curve.quadrature()
        r = q["x"][0]
        J = q["J"]
        w = q["w"][None, :]
        N, dN = q["N"], q["dN"]
        gamma = self.tension.tension(curve.area())
        F = np.zeros(nu + npr)
        # surface tension load: -γ ∫ ∇_Γ·v r ds
        fr = -gamma * (np.einsum("nq,jq->nj", w * r * q["t"][0], dN) + np.einsum("nq,jq->nj", w * J, N))
        fz = -gamma * np.einsum("nq,jq->nj", w * r * q["t"][1], dN)
        info = StepInfo(t=t, curve=curve, contact_nodes=contact_prev)
        if self.load is not None:
            pext = self.load(q["x"], info)
            fr -= np.einsum("nq,jq->nj", w * pext * q["n"][0] * r * J, N)
            fz -= np.einsum("nq,jq->nj", w * pext * q["n"][1] * r * J, N)
            shear = getattr(self.load, "shear", None)
            if shear is not None:  # a tangential traction along the chain (bottom -> top)
                tau = shear(q["x"], info)
                fr += np.einsum("nq,jq->nj", w * tau * q["t"][0] * r * J, N)
                fz += np.einsum("nq,jq->nj", w * tau * q["t"][1] * r * J, N)
        np.add.at(F, E[0], fr)
        np.add.at(F, E[1], fz)
        if prestress is not None:
            Gr, Gz, Wg = geo["Gr"], geo["Gz"], geo["W"]
            Nr = geo["N"][:, None, :] / geo["r"][None]
            s_rr, s_zz, s_rz, s_tt = (prestress[..., k] for k in range(4))
            f_r = -np.einsum("ieq,eq->ie", Gr, s_rr * Wg) - np.einsum("ieq,eq->ie", Gz, s_rz * Wg) \
                - np.einsum("ieq,eq->ie", Nr, s_tt * Wg)
            f_z = -np.einsum("ieq,eq->ie", Gr, s_rz * Wg) - np.einsum("ieq,eq->ie", Gz, s_zz * Wg)
            np.add.at(F, 2 * th.enodes, f_r)
            np.add.at(F, 2 * th.enodes + 1, f_z)
        # Bänsch semi-implicit tension and external drag (surface matrices)
        kss = np.einsum("nq,iq,jq->nij", w * r / J, dN, dN)  # ∂s u ∂s v r ds
        khoop = np.einsum("nq,iq,jq->nij", w * J / r, N, N)  # u_r v_r / r^2 r ds
        mss = np.einsum("nq,iq,jq->nij", w * r * J, N, N)  # u v r ds
        Krr = dt * gamma * (kss + khoop) + self.res.drag * mss
        Kzz = dt * gamma * kss + self.res.drag * mss
        if self.film > 0.0 and contact_prev is not None and contact_prev.any():
            # lubrication film where the cell wets a wall: −film·u on the wetted share of
            # each edge (its three chain nodes' contact flags); the normal part acts only
            # when the cell leaves the wall (the contact condition fixes u·n otherwise)
            c = contact_prev.astype(float)
            wet = (c[0:-1:2] + 2.0 * c[1::2] + c[2::2]) / 4.0
            Krr = Krr + self.film * wet[:, None, None] * mss
            Kzz = Kzz + self.film * wet[:, None, None] * mss
        Krz = None
        kappa_s = getattr(self.tension, "dilatational_viscosity", 0.0)
        eta_s = getattr(self.tension, "shear_viscosity", 0.0)
        if kappa_s > 0.0 or eta_s > 0.0:
            Krr, Kzz, Krz = _add_surface_viscosity(Krr, Kzz, q, kappa_s, eta_s)
        # vanishing pressure regularisation (quasi-definite LDLᵀ), relative to the
        # viscous diagonal; removed again by iterative refinement in TaylorHood.solve
        eps = th.eps_rel * float(np.mean(np.abs(A_el[np.arange(12), np.arange(12)])))
        data = th.matrix(A_el, Krr, Kzz, eps, S_rz=Krz)
        return dict(space=th, data=data, eps=eps, rhs=F[th.keep], pos=th.pos, keep=th.keep, nu=nu,
                    ntot=th.ntot, node_dofs=node_dofs, curve=curve, W=W, geo=geo)

    def matrix(self, asm) -> sparse.csc_matrix:
        """The unregularised free-dof step matrix of an assembly (for tests and checks)."""
        return asm["space"].unregularised(asm["data"], asm["eps"])

    picard_tol = 1e-2  # max |Δ log μ| between the assembled and the computed viscosity
    picard_max = 12

    def step(self, state: CellState, dt: float) -> StepResult:
        """One time step. A rate-dependent material (``rate_dependent``) is iterated
        (Picard): assemble with μ from the last rate, solve, recompute μ from the new
        rate, until they agree to ``picard_tol`` in log μ (counted in
        ``picard_iterations``); the stress of the accepted iterate is the one it solved."""
        if not self.material.rate_dependent:
            if self.material.phase_dependent:
                return self._step(state, dt, self.material.coefficients(dt, None, state.phase))
            return self._step(state, dt, None)
        g, law = state.grad, self.material
        phase = (state.phase,) if law.phase_dependent else ()
        for it in range(1, self.picard_max + 1):
            coef = law.coefficients(dt, g, *phase)
            res = self._step(state, dt, coef)
            mu_used = np.broadcast_to(law.viscosity(g, *phase), res.grad.shape[:-1])
            change = float(np.max(np.abs(np.log(law.viscosity(res.grad, *phase) / mu_used))))
            if change < self.picard_tol:
                break
            g = res.grad  # the error contracts by about b per iteration
        self.picard_iterations.append(it)
        return res

    def _step(self, state: CellState, dt: float, coef) -> StepResult:
        """One step's solve at fixed material coefficients ``coef`` ((μ_eff, β) of a
        rate- or phase-dependent material, or None for the material's own): the old
        stress convected, the system assembled, the contact conditions of the candidate
        nodes solved, and the step's velocity, pressure, contact forces, Courant number
        and (history laws) new stress collected. Scaled units; ``dt`` is the step."""
        history = self.material.has_history
        tau_hat = self._convected_stress(state, dt) if history else None
        mu_eff = None
        if coef is None:
            pre = self.material.prestress(tau_hat, dt) if tau_hat is not None else None
            if self.material.stress_dependent:  # μ_eff per point from the old stress
                mu_eff = self.material.effective_viscosity(dt, tau_hat)
        else:
            mu_eff, beta = coef
            pre = None
            if tau_hat is not None:
                pre = (beta[..., None] if np.ndim(beta) else beta) * tau_hat
        asm = self._assemble(state.mesh, dt, state.t, state.contact, prestress=pre, mu=mu_eff)
        th = asm["space"]
        nu, ntot = asm["nu"], asm["ntot"]
        curve = asm["curve"]
        pts = _chain_node_points(curve)
        node_dofs = asm["node_dofs"]
        owners, normals, cvals, which = self._contact_candidates(state, curve, pts, dt)
        x, lam, owners, normals = self._solve_step(state, asm, owners, normals, cvals)
        xfull = np.zeros(ntot)
        xfull[asm["keep"]] = x
        u = xfull[:nu]
        p = xfull[nu:]
        u_nodes = np.stack([u[node_dofs[0]], u[node_dofs[1]]])
        nv = state.mesh.p.shape[1]
        u_vert = np.stack([u[0 : 2 * nv : 2], u[1 : 2 * nv : 2]])
        contact, force, body_forces = self._contact_forces(lam, owners, normals, which, pts.shape[1])
        # volume-weighted mean pressure
        W = asm["W"]
        p_q = np.einsum("kq,ke->eq", asm["geo"]["P"], p[th.t])
        p_mean = float(np.sum(p_q * W) / np.sum(W))
        speed = np.hypot(u_nodes[0], u_nodes[1])
        courant = self._courant(curve, u_nodes, dt)
        tau_new = grad = None
        if history:
            tau_new, grad = self._new_stress(state, asm, u, tau_hat, coef, mu_eff, dt)
        return StepResult(
            tau=tau_new,
            grad=grad,
            dt=dt,
            u_nodes=u_nodes,
            u_vertices=u_vert,
            pressure=p,
            p_mean=p_mean,
            contact_nodes=contact,
            contact_force=force,
            body_forces=body_forces,
            max_speed=float(speed.max()),
            courant=courant,
            u_max_all=float(np.max(np.hypot(u[0::2], u[1::2]))),
        )

    def _convected_stress(self, state: CellState, dt: float) -> np.ndarray | None:
        """The extra stress of a material with history at the start of the step: the last
        step's stress ``state.tau`` (ne, nq, w), convected by the last velocity gradient
        over ``dt`` when ``Resolution.convect == "lagged"``; None before the first step."""
        tau_hat = None
        if state.tau is not None:
            # the old stress convected by the step: F predicted from the last velocity gradient
            if self.res.convect == "lagged" and state.grad is not None:
                tau_hat = self.material.convect(state.tau, state.grad, dt)
            else:
                tau_hat = state.tau
        return tau_hat

    def _courant(self, curve: ChainCurve, u_nodes: np.ndarray, dt: float) -> float:
        """The step's largest normal Courant number |u·n| dt / h over the chain nodes (h the
        shorter adjacent edge at a vertex, the edge at a mid node); the node where it is
        largest is kept in ``last_courant_node``."""
        un = np.abs(np.sum(u_nodes * node_normals(curve), axis=0))
        cour = un * dt / courant_spacing(curve)
        courant = float(np.max(cour))
        self.last_courant_node = int(np.argmax(cour))
        return courant

    def _new_stress(self, state: CellState, asm: dict, u: np.ndarray, tau_hat, coef, mu_eff, dt: float):
        """A history law's velocity gradient (ne, nq, 5) as (∂r u_r, ∂z u_r, ∂r u_z,
        ∂z u_z, u_r/r) at the quadrature points of the step's velocity ``u`` (all dofs),
        and the new extra stress (ne, nq, w) from it and the convected old stress
        ``tau_hat`` (zero on the first step). Returns (stress, gradient)."""
        geo = asm["geo"]
        th = asm["space"]
        ur, uz = u[2 * th.enodes], u[2 * th.enodes + 1]  # (6, ne)
        grad = np.stack([
            np.einsum("ieq,ie->eq", geo["Gr"], ur),
            np.einsum("ieq,ie->eq", geo["Gz"], ur),
            np.einsum("ieq,ie->eq", geo["Gr"], uz),
            np.einsum("ieq,ie->eq", geo["Gz"], uz),
            np.einsum("iq,ie->eq", geo["N"], ur) / geo["r"],
        ], axis=-1)
        if tau_hat is None:
            tau_hat = np.zeros(grad.shape[:-1] + (self.material.stress_width,))
        elif self.res.convect == "post":
            # convect with the step's own deformation, after the solve
            tau_hat = self.material.convect(state.tau, grad, dt)
        if coef is None:
            tau_new = self.material.stress(grad, tau_hat, dt)
        else:
            m = mu_eff[..., None] if np.ndim(mu_eff) else mu_eff
            bt = coef[1][..., None] if np.ndim(coef[1]) else coef[1]
            tau_new = 2.0 * m * rate_of_deformation(grad) + bt * tau_hat
        return tau_new, grad

    def _move_markers(self, state: CellState, res: StepResult, dt: float) -> np.ndarray:
        """The nucleus interface markers after the step: moved with the velocity
        interpolated linearly from the mesh vertices, the two ends kept on the axis, and a
        marker inserted at the middle of any segment stretched beyond a quarter of the
        interface's element size."""
        mk = state.markers
        lam, tri = _locate(state.mesh.p, state.mesh.t, mk)
        u = np.einsum("km,dkm->dm", lam, res.u_vertices[:, state.mesh.t[:, tri]])
        mk = mk + dt * u
        mk[0, [0, -1]] = 0.0
        if self.conforming_nucleus:
            from .nucleus import regular_interface

            return regular_interface(mk, self.res.interface_factor * self.res.h)
        seg = np.hypot(*np.diff(mk, axis=1))
        long = np.flatnonzero(seg > 0.25 * self.res.interface_factor * self.res.h)
        if len(long):
            mk = np.insert(mk, long + 1, 0.5 * (mk[:, long] + mk[:, long + 1]), axis=1)
        return mk

    def _transfer(self, old: CellMesh, res: StepResult, new: CellMesh, phase: np.ndarray | None = None,
                  phase_fraction: float = float("nan"), markers: np.ndarray | None = None):
        """Carry the quadrature-point stress and velocity gradient (and a compound cell's
        nucleus fraction ``phase``, made whole per new element by :func:`_whole_elements`
        at ``phase_fraction`` of the new mesh's volume; with interface ``markers``, the
        elements whose centroids lie deepest inside the marker curve)
        from the (moved) old mesh to a new triangulation. In each old element the six quadrature values
        define a unique quadratic (the degree-4 rule has six points), which is evaluated
        at the new quadrature points that element contains (point location on the old
        straight triangles, or with ``Resolution.remesh_transfer = "curved"`` on the
        curved elements through the inverse of their P2 map; a point just outside takes
        the nearest element's value at its clipped position). No smoothing across elements:
        a field that is quadratic per element is carried exactly. Counted in
        ``n_transfers``."""
        self.n_transfers += 1
        p_old = old.p + res.dt * res.u_vertices  # the old mesh at the end of the step
        w = res.tau.shape[-1]  # the history's width (materials: stress_width)
        vals = np.concatenate([res.tau, res.grad] + ([phase[..., None]] if phase is not None else []),
                              axis=-1)  # (ne, nq, w + 5, + 1 with a phase)
        coef = np.einsum("kq,eqc->ekc", _quad_to_p2(), vals)  # P2 nodal values per element
        th_new = self.space(new)
        geo_new = new._cache.get("geo") or th_new.geometry(new.p, new.mid)
        xq = self._quadrature_points(new, geo_new)  # (2, ne', nq)
        pts = xq.reshape(2, -1)
        nodes = None
        if self.res.remesh_transfer == "curved":
            X6 = self.space(old).element_nodes(p_old, old.mid + res.dt * res.u_nodes[:, 1::2])
            nodes = (X6, curved_elements(X6))
        lam, tri = _locate(p_old, old.t, pts, nodes)
        phi = _p2_basis(lam[1], lam[2])  # (6, m) at the reference coordinates
        out = np.einsum("km,mkc->mc", phi, coef[tri])
        out = out.reshape(xq.shape[1], xq.shape[2], -1)
        new._cache["geo"] = geo_new
        # the old phase is whole per element, so at each new point it is 0 or 1: the old
        # element's. Made whole per new element at the nucleus' conserved share of the
        # volume (the sampled phase's integral is off by a few elements' volume at each
        # remesh, and those errors added up: the nucleus grew by 6 % over one coarse
        # aspiration), taking the elements deepest inside the marker curve (by the signed
        # distance of their centroids), so the staircase follows the moving interface
        # instead of re-sampling the previous staircase (which makes entry times jump by 7 %
        # between nearby viscosities)
        if phase is not None and markers is not None and self.conforming_nucleus:
            return out[..., :w], out[..., w:w + 5], self._conforming_phase(new, geo_new, markers)
        rank = None
        if phase is not None and markers is not None:
            xc = np.sum(xq * geo_new["W"], axis=2) / np.sum(geo_new["W"], axis=1)
            rank = _signed_depth(xc, markers)
        phase_new = _whole_elements(np.clip(out[..., w + 5], 0.0, 1.0), geo_new["W"], phase_fraction, rank) \
            if phase is not None else None
        return out[..., :w], out[..., w:w + 5], phase_new

