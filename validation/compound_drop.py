"""The nucleus effect (compound cell, issue 7) against its closed form and its limits.

1. Limits, exactly: a nucleus equal to the cytoplasm, or of zero radius, is the
   homogeneous cell; a nucleus larger than the cell is a homogeneous cell of the
   nucleus's viscosity (entry times of a coarse aspiration).
2. Closed form: the l = 2 capillary relaxation of a compound drop (core radius q R,
   viscosity κ μ; validation/drop_theory.py derives σ μR/γ) against the FE drop with a
   :class:`oracle.materials.Compound` interior, at three resolutions.
3. Aspiration with a nucleus at three resolutions: how the effect's discretisation
   error compares with the noise of the loop's synthetic data.

Each with the nucleus meshed as whole elements (``Resolution.nucleus_mesh = "staircase"``,
the default) and as a conforming interface (``"conforming"``, :mod:`oracle.nucleus`).

Writes docs/validation/compound_drop.{md,json}.

    python -m validation.compound_drop
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from validation._report import write_outputs  # noqa: E402
from oracle.theory import decay_rate_compound  # noqa: E402
from oracle.experiments.aspiration import run_aspiration  # noqa: E402
from oracle.experiments.drop import run_relax  # noqa: E402
from oracle.materials import Compound, Newtonian  # noqa: E402
from oracle.solver import Resolution  # noqa: E402

RES = ("coarse", "default", "fine")
CASES = [(1.0, 0.6), (3.0, 0.4), (3.0, 0.6), (3.0, 0.8), (10.0, 0.4), (10.0, 0.6), (10.0, 0.8), (30.0, 0.6)]
ASP = dict(R_star=0.47, a_star=0.25, gamma_star=0.1)


MODES = ("staircase", "conforming")  # Resolution.nucleus_mesh


def _res(name: str, mode: str) -> Resolution:
    return replace(Resolution.resolve(name), nucleus_mesh=mode)


def _limits(out: dict, lines: list) -> None:
    lines += ["## Limits (coarse aspiration, R* = 0.47, a* = 0.25, γ* = 0.1, Newtonian)", "",
              "| case | nucleus mesh | entry time t* | reference | reference t* | relative difference |",
              "|---|---|---|---|---|---|"]
    ref1 = run_aspiration(**ASP, resolution="coarse", material=Newtonian(1.0)).entry_time_star
    ref3 = run_aspiration(**ASP, resolution="coarse", material=Newtonian(3.0)).entry_time_star
    for label, mat, ref, rlab in (
            ("nucleus = cytoplasm (q 0.6, κ 1)", Compound(1.0, math.inf, 0.6, 1.0, math.inf), ref1, "homogeneous μ"),
            ("zero radius (q 0, κ 10)", Compound(1.0, math.inf, 0.0, 10.0, math.inf), ref1, "homogeneous μ"),
            ("nucleus beyond the cell (q 2, κ 3)", Compound(1.0, math.inf, 2.0, 3.0, math.inf), ref3,
             "homogeneous 3μ")):
        for mode in MODES:
            t = run_aspiration(**ASP, resolution=_res("coarse", mode), material=mat).entry_time_star
            d = t / ref - 1.0
            out["limits"].append(dict(case=label, nucleus_mesh=mode, t=t, reference=ref, rel_diff=d))
            lines.append(f"| {label} | {mode} | {t:.10g} | {rlab} | {ref:.10g} | {d:.1e} |")


def _relax(out: dict, lines: list) -> None:
    lines += ["", "## l = 2 relaxation of a compound drop (ε = 0.01, inviscid surrounding)", "",
              "σ in γ/(μR), μ the shell's (cytoplasm's) viscosity; theory: validation/drop_theory.py "
              "`decay_rate_compound` (Stokes flow, derived with sympy; κ = 1 gives 20/19). The homogeneous "
              "drop's own error at these resolutions is the κ = 1 row (first order in dt, docs/validation/drops.md).",
              "", "| κ | q | theory | " + " | ".join(f"{r} {m} σ (error)" for r in RES for m in MODES) + " |",
              "|---|---|---|" + "---|" * (len(RES) * len(MODES))]
    for kap, q in CASES:
        th = decay_rate_compound(kap, q)
        row = dict(kappa=kap, q=q, theory=th)
        cells = []
        for res in RES:
            for mode in MODES:
                r = run_relax(2, 0.01, resolution=_res(res, mode), material=Compound(1.0, math.inf, q, kap, math.inf))
                row[f"{res}_{mode}"] = dict(rate=r.decay_rate, rel_error=r.decay_rate / th - 1.0, steps=r.steps,
                                            wall_s=r.wall_s)
                cells.append(f"{r.decay_rate:.4f} ({100 * (r.decay_rate / th - 1):+.1f} %)")
        out["relax"].append(row)
        lines.append(f"| {kap:g} | {q:g} | {th:.4f} | " + " | ".join(cells) + " |")
        print(lines[-1], flush=True)
    errs = {(res, m): max(abs(r[f"{res}_{m}"]["rel_error"]) for r in out["relax"]) for res in RES for m in MODES}
    out["largest_error"] = {f"{res}_{m}": e for (res, m), e in errs.items()}
    lines += ["", "Largest error: " + "; ".join(
        f"{m} " + ", ".join(f"{res} {100 * errs[(res, m)]:.1f} %" for res in RES) for m in MODES) + ".", "",
        "*staircase*: the rate is low because the interface is rough at the element scale, and a rough, stiffer "
        "inclusion acts a little larger than the sphere; the error falls with h towards the homogeneous drop's own "
        "(the κ = 1 row). *conforming*: the interface is a polyline of element edges, so no element is partly "
        "nucleus, and the error is the homogeneous drop's own. An earlier version that let the interface cut "
        "elements (a phase field at the quadrature points) was off by up to 18 % at default and did not converge "
        "monotonically: every cut element was stiffened whole."]


def _aspiration(out: dict, lines: list) -> None:
    lines += ["", "## Aspiration with a nucleus (q 0.6, κ 5, R* = 0.47, a* = 0.25, γ* = 0.1, Newtonian)", "",
              "Entry t*: the end of the step in which L_p reached R_cell (the experiment's definition); "
              "t*(L_p = 1): the crossing interpolated between the last two steps, free of where that step ended.", "",
              "| resolution | nucleus mesh | entry t* | t*(L_p = 1) | L_p/R_cell at t* = 1.5, 3, 5 | steps | wall (s) |",
              "|---|---|---|---|---|---|---|"]
    for res in RES:
        for mode in MODES:
            r = run_aspiration(**ASP, resolution=_res(res, mode), material=Compound(1.0, math.inf, 0.6, 5.0, math.inf))
            lp = np.interp([1.5, 3.0, 5.0], r.t_star, r.Lp)
            t1 = float(np.interp(1.0, r.Lp[-2:], r.t_star[-2:]))
            out["aspiration"].append(dict(resolution=res, nucleus_mesh=mode, status=r.status,
                                          entry_time_star=r.entry_time_star, t_Lp1=t1, Lp=lp.tolist(), steps=r.steps,
                                          wall_s=r.wall_s))
            lines.append(f"| {res} | {mode} | {r.entry_time_star:.4f} | {t1:.4f} | "
                         f"{', '.join(f'{v:.4f}' for v in lp)} | {r.steps} | {r.wall_s:.1f} |")
    a = {(d["resolution"], d["nucleus_mesh"]): d for d in out["aspiration"]}
    for mode in MODES:
        d, f = a[("default", mode)], a[("fine", mode)]
        dt = d["t_Lp1"] / f["t_Lp1"] - 1
        dlp = max(abs(x - y) for x, y in zip(d["Lp"], f["Lp"]))
        lines += ["", f"{mode}, default against fine: t*(L_p = 1) {100 * dt:+.2f} %, L_p at most {dlp:.4f} R_cell "
                  f"apart ({dlp * 4.25:.3f} µm for a 4.25 µm cell; the loop's synthetic noise is 0.05 µm)."]


def main():
    t0 = time.perf_counter()
    out = dict(limits=[], relax=[], aspiration=[])
    lines = ["# Compound cell (nucleus) against its closed form and limits (generated by validation/compound_drop.py)",
             "", "Two ways to mesh the nucleus (`Resolution.nucleus_mesh`), both refined to h/2 along the interface "
             "(Resolution.interface_factor), the interface's points moving with the material:", "",
             "- *staircase* (the default): whole elements, those whose centroid lies inside the sphere at the start; "
             "when the mesh is rebuilt the nucleus is the new elements deepest inside the marker curve, up to its "
             "share of the volume at the start (oracle.transfer._whole_elements). The interface is a staircase of "
             "element edges.",
             "- *conforming* (oracle.nucleus): the interface a polyline whose points are mesh vertices and whose "
             "segments are element edges, embedded again at every remesh (gmsh meshes the nucleus and the "
             "cytoplasm as two surfaces sharing it), so no element straddles it and the phase is exact.", ""]
    _limits(out, lines)
    _relax(out, lines)
    _aspiration(out, lines)
    lines += ["", f"{time.perf_counter() - t0:.0f} s of wall time."]
    write_outputs("compound_drop", out, lines)


if __name__ == "__main__":
    main()
