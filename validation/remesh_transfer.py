"""What a remesh's stress transfer keeps: every remesh of one indentation, measured.

At each remesh of the stiffest Table 1 indentation (G = 1350 Pa, μ = 225 Pa·s, γ = 31 pN/µm,
default indentation presets) the solver's own transfer (``CellSolver._transfer``: per old
element the quadratic through its six quadrature values, read at the new quadrature points)
is applied three times, to

* the run's stress (the extra stress τ, rr/zz/rz/θθ): the change of its integral over the cell
  ∫τ dV (each component, relative to ∫|τ| dV), of its L² norm and of its largest value (the
  peak at the indenter's corner);
* a homogeneous field (the run's mean stress at every point): the largest pointwise error of
  the carried field, relative (a field constant per element is carried exactly, so this is the
  transfer's round-off, and it bounds the loss of a uniform stress per remesh);
* a field linear in (r, z): its largest pointwise error, with the default straight-triangle
  location and with the curved one (``Resolution.remesh_transfer``).

Writes docs/validation/remesh_transfer.{md,json}:

    python -m validation.remesh_transfer [--resolution default]
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from oracle.experiments.indent import IndentProtocol, indent_resolution, run_indent
from oracle.solver import CellSolver

from validation._report import write_outputs

G, MU, GAMMA = 1350.0, 225.0, 31e-6


def _geometry(solver, mesh, p, mid):
    """The isoparametric quantities (quadrature weights ``W`` with the axisymmetric r) of
    ``mesh`` with its vertices at ``p`` and its surface mid nodes at ``mid``."""
    return solver.space(mesh).geometry(p, mid)


def measure(resolution: str = "default") -> dict:
    """Run the indentation at the preset ``resolution`` and measure every remesh (module
    docstring). Returns a dict with the run's stiffness (nN/µm) and one row per remesh:
    its step, depth (µm) and stroke, the relative changes and the three fields' errors."""
    rows = []
    steps = [0]  # steps taken so far: the remesh's place in the run
    original = CellSolver._transfer

    def recording(self, old, res, new, phase=None, phase_fraction=float("nan"), markers=None):
        out = original(self, old, res, new, phase, phase_fraction, markers)
        n_transfers = self.n_transfers
        geo_old = _geometry(self, old, old.p + res.dt * res.u_vertices, old.mid + res.dt * res.u_nodes[:, 1::2])
        geo_new = new._cache["geo"]
        W0, W1 = geo_old["W"], geo_new["W"]
        t0, t1 = res.tau[..., :4], out[0][..., :4]
        norm0 = float(np.sum(W0 * np.linalg.norm(t0, axis=-1)))
        int0 = np.einsum("eq,eqc->c", W0, t0)
        int1 = np.einsum("eq,eqc->c", W1, t1)
        vol0, vol1 = float(W0.sum()), float(W1.sum())
        l2 = lambda W, t: float(np.sqrt(np.sum(W[..., None] * t**2)))  # noqa: E731
        peak0, peak1 = float(np.abs(t0).max()), float(np.abs(t1).max())
        # a homogeneous field: the run's mean stress everywhere (and the mean gradient)
        mean_tau = np.einsum("eq,eqc->c", W0, res.tau) / vol0
        mean_grad = np.einsum("eq,eqc->c", W0, res.grad) / vol0
        hom = dataclasses.replace(res, tau=np.broadcast_to(mean_tau, res.tau.shape).copy(),
                                  grad=np.broadcast_to(mean_grad, res.grad.shape).copy())
        th = original(self, old, hom, new)[0]
        hom_err = float(np.abs(th - mean_tau).max() / np.abs(mean_tau).max())
        # a linear field of the end-of-step position, a (r, z)-linear stress
        xq_old = self._quadrature_points(old, geo_old)
        xq_new = self._quadrature_points(new, geo_new)
        scale = float(np.abs(mean_tau[:4]).max())
        L = float(np.abs(xq_old).max())
        lin = lambda x: scale * (1.0 + 0.3 * x[0] / L - 0.2 * x[1] / L)  # noqa: E731
        f_old = np.repeat(lin(xq_old)[..., None], res.tau.shape[-1], axis=-1)
        exact = lin(xq_new)
        lin_err = {}
        how = self.res.remesh_transfer
        try:
            for location in ("straight", "curved"):
                self.res.remesh_transfer = location
                tl = original(self, old, dataclasses.replace(res, tau=f_old), new)[0][..., 0]
                lin_err[location] = float(np.abs(tl - exact).max() / scale)
        finally:
            self.res.remesh_transfer = how
        self.n_transfers = n_transfers
        rows.append(dict(
            remesh=n_transfers, step=steps[0], elements_old=int(old.t.shape[1]), elements_new=int(new.t.shape[1]),
            volume_change=vol1 / vol0 - 1.0,
            integral_change=[float(v) for v in (int1 - int0) / norm0],
            l2_change=l2(W1, t1) / l2(W0, t0) - 1.0, peak_change=peak1 / peak0 - 1.0,
            homogeneous_max_error=hom_err, linear_max_error_straight=lin_err["straight"],
            linear_max_error_curved=lin_err["curved"]))
        return out

    CellSolver._transfer = recording
    try:
        proto = IndentProtocol(G=G, mu=MU, gamma=GAMMA)
        r = run_indent(proto, indent_resolution(resolution), on_step=lambda *_: steps.__setitem__(0, steps[0] + 1))
    finally:
        CellSolver._transfer = original
    for row in rows:  # the indenter's depth and stroke at the remesh (the end of the step before it)
        k = min(row["step"], len(r.t) - 1)
        row.update(depth_um=float(r.depth[k] * 1e6), loading=bool(r.t[k] <= r.protocol.t_turn * (1 + 1e-12)))
    return dict(resolution=resolution, G=G, mu=MU, gamma=GAMMA, stiffness=r.summary()["stiffness_nN_per_um"],
                rows=rows)


def page(data: dict) -> list[str]:
    """The page's Markdown lines from :func:`measure`'s result."""
    rows = data["rows"]
    hom = max(r["homogeneous_max_error"] for r in rows)
    lin = {k: max(r[f"linear_max_error_{k}"] for r in rows) for k in ("straight", "curved")}
    lines = [
        "# What a remesh's stress transfer keeps (generated by validation/remesh_transfer.py)", "",
        f"Every remesh of the stiffest Table 1 indentation (G = {G:g} Pa, μ = {MU:g} Pa·s, γ = {GAMMA * 1e6:g} pN/µm, "
        f"`{data['resolution']}` indentation presets; stiffness {data['stiffness']:.4f} nN/µm, "
        f"{len(rows)} remeshes). The transfer (`oracle.solver.CellSolver._transfer`) fits in each old element the "
        "quadratic through its six quadrature values and reads it at the new quadrature points, with no smoothing "
        "across elements. Changes are new over old; ∫τ dV per component (rr, zz, rz, θθ) relative to ∫|τ| dV; "
        "the volume change is that of the new triangulation's domain against the moved old one's.", "",
        "| remesh | depth (µm), stroke | elements old → new | volume | ∫τ_rr | ∫τ_zz | ∫τ_rz | ∫τ_θθ | L² norm | peak | homogeneous field, max error "
        "| linear field, max error (straight; curved) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        ic = r["integral_change"]
        lines.append(f"| {r['remesh']} | {r['depth_um']:.3f}, {'loading' if r['loading'] else 'unloading'} | "
                     f"{r['elements_old']} → {r['elements_new']} | {r['volume_change']:+.1e} | "
                     + " | ".join(f"{v:+.1e}" for v in ic)
                     + f" | {r['l2_change']:+.1e} | {r['peak_change']:+.2%} | {r['homogeneous_max_error']:.1e} | "
                     f"{r['linear_max_error_straight']:.1e}; {r['linear_max_error_curved']:.1e} |")
    lines += ["", f"Acceptance (loss per remesh on a homogeneous field ≤ 1e-6 relative): largest error {hom:.1e} over "
              f"{len(rows)} remeshes: {'PASS' if hom <= 1e-6 else 'FAIL'}. A field linear in (r, z) is carried to "
              f"{lin['curved']:.1e} with the curved location (`Resolution.remesh_transfer = \"curved\"`, which inverts "
              f"each curved surface element's P2 map) and to {lin['straight']:.1e} with the default straight one, which "
              "reads a surface element's field on its straight triangle. The curved location leaves the step-bound scan "
              "of docs/validation/indent_table1.md within its spread (sd 0.11 % against 0.10 %), so the default stays "
              "straight.",
              "", "The run's own stress is not a smooth field: it varies within an element faster than a quadratic at "
              "the indenter's corner, and the new quadrature points read it elsewhere, so its integral and L² norm "
              f"move by up to {max(max(abs(v) for v in r['integral_change']) for r in rows if r['loading']):.1e} and "
              f"{max(abs(r['l2_change']) for r in rows if r['loading']):.1e} per remesh of the loading stroke and "
              f"by up to {max([max(abs(v) for v in r['integral_change']) for r in rows if not r['loading']] or [0]):.1e} "
              f"and {max([abs(r['l2_change']) for r in rows if not r['loading']] or [0]):.1e} in the unloading "
              "stroke, where the contact opens; its largest value (one quadrature point) jumps either way. The "
              "transfer conserves neither integral exactly; a conservative (supermesh) projection would, at the cost "
              "of intersecting the two triangulations' curved elements."]
    return lines


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--resolution", default="default")
    args = ap.parse_args()
    data = measure(args.resolution)
    write_outputs("remesh_transfer", data, page(data))


if __name__ == "__main__":
    main()
