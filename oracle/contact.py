"""Frictionless contact of the cell with rigid bodies within a step: the candidate nodes
and their linearised conditions, the solve on a guessed active set or the exact dense
linear complementarity problem (:func:`_solve_lcp`), and the contact forces
(:class:`ContactSolve`, which :class:`oracle.solver.CellSolver` inherits)."""

from __future__ import annotations

import numpy as np
from scipy import linalg
from scipy.optimize import nnls

from .errors import SolverError
from .fem import LinearSolveError
from .mesh import ChainCurve
from .motion import _chain_node_points
from .state import CellState


def _solve_lcp(S: np.ndarray, b: np.ndarray) -> np.ndarray:
    """λ >= 0, S λ - b >= 0, λ·(S λ - b) = 0 for symmetric positive (semi)definite S,
    as the convex QP min ½ λᵀSλ − bᵀλ, λ >= 0, solved by NNLS on a Cholesky factor."""
    m = len(b)
    reg = 1e-14 * max(np.trace(S) / m, 1e-300)
    try:
        L = linalg.cholesky(S + reg * np.eye(m), lower=True)
    except linalg.LinAlgError:
        w, V = linalg.eigh(S)
        w = np.maximum(w, reg)
        L = V * np.sqrt(w)
        y = (V.T @ b) / np.sqrt(w)
        lam, _ = nnls(L.T, y, maxiter=50 * m)
        return lam
    y = linalg.solve_triangular(L, b, lower=True)
    try:
        lam, _ = nnls(L.T, y, maxiter=50 * m)
    except RuntimeError as exc:
        raise SolverError(f"contact LCP: {exc}") from None
    return lam


# per-run wall-clock budget of simulate() (seconds); a run that exceeds it is recorded as
# failed with that reason instead of running on. Override per call, or set
# ORACLE_WALL_BUDGET in the environment (campaigns on slow machines).


class ContactSolve:
    """The step's contact with rigid bodies, for :class:`oracle.solver.CellSolver` (a mixin:
    it uses the solver's ``bodies``, ``res``, ``candidate_distance`` and counters): the
    candidate nodes and their linearised non-penetration conditions, the linear solve
    with them (on the last step's active set when that holds, else the exact
    complementarity problem on the Schur complement, :func:`_solve_lcp`) and the contact
    forces from the multipliers."""

    def _contact_candidates(self, state: CellState, curve: ChainCurve, pts: np.ndarray, dt: float):
        """The (body, chain node) pairs that may touch within the step: the nodes ``pts``
        (2, 2n+1) of ``curve`` closer to a body than ``candidate_distance`` (default
        3 cfl times the local edge length). Returns lists per body that has any, of the
        node indices, the body normals (2, k) there, the right-hand sides
        −max(gap, 0)/dt + V·n of the linearised non-penetration condition, and the body
        index of each node."""
        # nodes that can reach a body within an accepted step (displacement <= 2 cfl L)
        L_e = curve.edge_lengths()
        L_node = np.empty(pts.shape[1])
        L_node[1::2] = L_e
        L_node[0::2] = np.maximum(np.concatenate([[L_e[0]], L_e]), np.concatenate([L_e, [L_e[-1]]]))
        limit = self.candidate_distance if self.candidate_distance is not None else 3.0 * self.res.cfl * L_node
        owners, normals, cvals, which = [], [], [], []
        for kb, body in enumerate(self.bodies):
            g = body.gap(pts, state.t)
            idx = np.flatnonzero(g < limit)
            if len(idx) == 0:
                continue
            nrm = body.normal(pts[:, idx], state.t)
            V = body.velocity(state.t)
            owners.append(idx)
            which.append(np.full(len(idx), kb))
            normals.append(nrm)
            # a node found (slightly) inside is only kept from going deeper; the position
            # correction after the step puts it back on the surface
            cvals.append(-np.maximum(g[idx], 0.0) / dt + V @ nrm)
        return owners, normals, cvals, which

    def _contact_forces(self, lam: np.ndarray, owners, normals, which: list, n_nodes: int):
        """The contact outcome of a step from the multipliers ``lam`` of the candidate
        nodes ``owners`` (concatenated, with their body ``normals`` (2, m) and per-body
        lists ``which`` of body indices), over ``n_nodes`` chain nodes. Returns (bool flags
        of the active nodes, total contact force (2,) on the cell over the full turn, the
        force of each body (n_bodies, 2)); zero forces without candidates."""
        contact = np.zeros(n_nodes, dtype=bool)
        force = np.zeros(2)
        body_forces = np.zeros((len(self.bodies), 2))
        if len(lam):
            active = lam > 1e-12 * max(1.0, lam.max())
            contact[owners[active]] = True
            force = 2 * np.pi * (normals[:, active] @ lam[active])
            which = np.concatenate(which)
            for kb in range(len(self.bodies)):
                sel = active & (which == kb)
                body_forces[kb] = 2 * np.pi * (normals[:, sel] @ lam[sel])
        return contact, force, body_forces

    def _solve_step(self, state: CellState, asm: dict, owners: list, normals: list, cvals: list):
        """The step's linear solve with the contact conditions of the candidate nodes
        (``owners``, lists per body, with their body ``normals`` and right-hand sides
        ``cvals``). Returns (x on the free dofs of ``asm``, λ, owners, normals) with the
        candidates concatenated (λ empty and owners [] without candidates)."""
        th = asm["space"]
        rhs, pos = asm["rhs"], asm["pos"]
        node_dofs = asm["node_dofs"]
        pts = _chain_node_points(asm["curve"])
        nf = th.nf
        lam = np.zeros(0)
        if owners:
            owners = np.concatenate(owners)
            normals = np.concatenate(normals, axis=1)
            cvals = np.concatenate(cvals)
            m = len(owners)
            # C (m x nf) has at most two entries a row (the node's two velocity dofs):
            # keep it as index/weight pairs; an eliminated u_r on the axis weighs 0
            jr, jz = pos[node_dofs[0, owners]], pos[node_dofs[1, owners]]
            wr = np.where(jr >= 0, normals[0], 0.0)
            jr = np.maximum(jr, 0)
            wz = normals[1]
            x = None
            guess = state.contact
            if self.contact_guess and guess is not None and len(guess) == pts.shape[1] and guess[owners].any():
                # primal-dual active-set updates of the guess, each on one factorisation
                g = guess[owners]
                for _ in range(1 + self.contact_retries):
                    x, lam, g = self._guessed_contact(th, asm, g, jr, jz, wr, wz, cvals)
                    if x is not None or g is None or not g.any():
                        break
                if x is not None:
                    self.n_contact_guessed += 1
            if x is None:
                self._factor(th, asm["data"], asm["eps"])
                self.n_contact_exact += 1
                CT = np.zeros((nf, m))
                CT[jr, np.arange(m)] += wr
                CT[jz, np.arange(m)] += wz
                x0 = th.solve(rhs)
                Z = th.solve_columns(CT)
                Sm = wr[:, None] * Z[jr] + wz[:, None] * Z[jz]
                Sm = 0.5 * (Sm + Sm.T)
                lam = _solve_lcp(Sm, cvals - (wr * x0[jr] + wz * x0[jz]))
                x = x0 + Z @ lam
        else:
            self._factor(th, asm["data"], asm["eps"])
            x = th.solve(rhs)
        return x, lam, owners, normals

    # the guessed-active-set contact solve: penalty κ = contact_kappa × (median z diagonal of
    # the active nodes), augmented-Lagrangian updates until the multipliers move by less than
    # contact_tol of their largest (round-off stalls them at ~1e-10), at most contact_updates
    # solves; up to contact_retries active-set updates before the exact solve
    contact_guess = True
    contact_kappa = 1.0e6
    contact_tol = 1.0e-8
    contact_updates = 12
    contact_retries = 2

    def _factor(self, th, data, eps):
        try:
            th.factor(data, eps)
        except LinearSolveError as exc:
            raise SolverError(str(exc)) from None
        self.n_factorisations += 1

    def _guessed_contact(self, th, asm, guess, jr, jz, wr, wz, cvals):
        """The contact step with the last step's active set A as a guess: factorise
        K + κ C_Aᵀ C_A (the pattern of K: a node's two velocity dofs are already coupled),
        then the multipliers by augmented-Lagrangian updates λ ← λ + κ (c_A − C_A x) on that
        one factor. Each iterate solves K x = rhs + C_Aᵀ λ exactly, so at convergence x and λ
        solve the equality-constrained problem on A. Returns (x, λ, A) if that is the
        complementarity solution (λ_A ≥ 0, no other candidate node moving into its body); if
        not, (None, None, A') with the next primal-dual active-set guess A' (the nodes that
        pull leave, the nodes that would move into a body join), or A' None when the updates
        did not converge. The caller solves the complementarity problem exactly when no guess
        holds. Saves the m column solves of the Schur complement."""
        a = np.flatnonzero(guess)
        data = asm["data"]
        kappa = self.contact_kappa * float(np.median(np.abs(data[th.entry_index(jz[a], jz[a])])))
        rows, cols, vals = [], [], []
        for ja, wa in ((jr, wr), (jz, wz)):
            for jb, wb in ((jr, wr), (jz, wz)):
                rows.append(ja[a])
                cols.append(jb[a])
                vals.append(kappa * wa[a] * wb[a])
        rows, cols, vals = (np.concatenate(v) for v in (rows, cols, vals))
        nz = vals != 0.0  # an eliminated u_r on the axis has weight 0 (and a stand-in index)
        pen = data.copy()
        np.add.at(pen, th.entry_index(rows[nz], cols[nz]), vals[nz])
        self._factor(th, pen, asm["eps"])
        rhs = asm["rhs"]
        ra, za, wra, wza, ca = jr[a], jz[a], wr[a], wz[a], cvals[a]
        lam_a = np.zeros(len(a))

        def update(lam_a, refine):
            b = rhs.copy()
            v = lam_a + kappa * ca
            np.add.at(b, ra, wra * v)
            np.add.at(b, za, wza * v)
            x = th.solve(b, refine=refine)
            step = kappa * (ca - (wra * x[ra] + wza * x[za]))
            return x, lam_a + step, np.max(np.abs(step))

        # updates on the bare factor until the multipliers settle to 10 contact_tol, then on
        # refined solves (the pressure regularisation removed as in TaylorHood.solve)
        refine = False
        for _ in range(self.contact_updates):
            x, lam_a, moved = update(lam_a, refine=refine)
            rel = moved / max(float(np.max(np.abs(lam_a))), 1e-300)
            if refine and rel <= self.contact_tol:
                break
            refine = refine or rel <= 10.0 * self.contact_tol
        else:
            return None, None, None
        top = max(float(lam_a.max()), 0.0)
        pulls = np.zeros(len(guess), dtype=bool)
        pulls[a] = lam_a < -1e-8 * top  # nodes of the guess that pull on their body
        w = wr * x[jr] + wz * x[jz] - cvals
        scale = max(float(np.max(np.abs(cvals))), float(np.max(np.abs(x[jz]))), 1e-300)
        enters = ~guess & (w < -1e-8 * scale)  # free nodes that would move into their body
        if top == 0.0 or pulls.any() or enters.any():
            return None, None, (guess & ~pulls) | enters
        lam = np.zeros(len(guess))
        lam[a] = np.maximum(lam_a, 0.0)
        return x, lam, guess

