"""Finite-G* transit against Eq. 21 (issue: FE oracle II).

Maxwell cell (upper-convected), γ* = 0.28, default resolution, on R* ∈ {0.625, 0.6875,
0.75} × a* ∈ {2.19, 10, 44.2} × G* ∈ {2, 4, 8, 20, 80} (G* < 8 are new results: the
paper's runs stopped at G* = 8), into docs/validation/transit_maxwell.h5 (resumable);
writes docs/validation/transit_maxwell.{md,json}: T* against Eq. 21, the plateau above
G* ≈ 20 (T*(80)/T*(20)), and the Newtonian values of the main grid for comparison.

    python validation/transit_maxwell.py [--workers 2] [--resolution default]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from multiprocessing import get_context
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from oracle.experiments.transit import run_transit, transit_record  # noqa: E402
from oracle.store import SampleStore  # noqa: E402
from oracle.units import TransitGroups  # noqa: E402
from surrogate.baseline import eq21  # noqa: E402

sys.path.insert(0, str(ROOT / "validation"))
from _report import write_outputs  # noqa: E402

OUT = ROOT / "docs" / "validation"
STORE = OUT / "transit_maxwell.h5"
NEWT = OUT / "transit_newtonian.json"
GAMMA = 0.28
RS = (0.625, 0.6875, 0.75)
AS = (2.19, 10.0, 44.2)
GS = (2.0, 4.0, 8.0, 20.0, 80.0)
SNAP = 1e-4  # T* below this: elastic snap-through (see the notes the report writes)
NOTES = [
    "",
    "Notes (measured, oracle 0.2.0):",
    "- \"snap\": the cell passed within T* < 1e-4. The load ΔP is applied at first contact; a soft cell "
    "(G* ≤ 4) then deforms elastically by O(R_cell/G*) at once, and where that alone is enough to pass (a* ≥ 10) "
    "the transit takes no viscous time: the Maxwell model's answer to a suddenly applied load. Checked at "
    "coarse resolution with the load ramped up over t* = 2 (`run_transit(..., load_ramp=2.0)`): at R* = 0.75, "
    "a* = 10 the cell then passes at T* = 1.02 (G* = 2) and 1.23 (G* = 4), i.e. once the load has reached 51 % "
    "and 62 % of ΔP, where the full load passes it at once. A load that builds up as the cell enters (viscous "
    "plasma) is the physical case; these entries depend on the loading history. The sudden full load on "
    "a soft cell is also numerically fragile: at coarse resolution the same G* = 2 case fails (time step "
    "collapse) instead of snapping through.",
    "- Convection of the stress: the table uses the split update (stress convected with the step's own F after "
    "the solve, `Resolution.convect = \"post\"`). With F predicted from the previous step inside the solve "
    "(\"lagged\") R* = 0.75, a* = 2.19, G* = 2 failed (time step collapse: the velocity grew without bound near "
    "the elastic limit); at G* = 8 the two schemes differ by 0.5–0.8 % in T*.",
    "- The Maxwell path moves the mesh with the material and the Newtonian path moves surface nodes normally; "
    "at G* = 1e4 (λ* = 1e-4) the two differ: R* = 0.75, a* = 44.2 gives T* = 0.2786 against the Newtonian "
    "0.2921 (−4.6 %), coarse R* = 0.75, a* = 2.19 gives 1.319 against 1.366 (−3.5 %). The Newtonian path "
    "converges to a value ~3 % below its default (first order in h, transit_newtonian_discussion.md), so "
    "the Maxwell path is not necessarily the less accurate; the \"Newtonian\" column is the Newtonian path.",
    "- At R* = 0.75, a* = 44.2, T* keeps rising with G*: 0.2039 (20), 0.2541 (80), 0.2711 (320), 0.2761 (1000), "
    "0.2786 (1e4); the plateau the paper reports above G* ≈ 20 is reached at small a* and R* only.",
]


def _key(R, a, G):
    return (round(R, 6), round(a, 6), round(G, 6))


def _run(job):
    R, a, G, res = job
    return job, transit_record(run_transit(TransitGroups(R, a, GAMMA, G_star=G), res))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--resolution", default="default")
    ap.add_argument("--report", action="store_true")
    args = ap.parse_args()
    if not args.report:
        done = set()
        if STORE.exists():
            with SampleStore(STORE, "r") as st:
                done = {_key(r.inputs["R_star"], r.inputs["a_star"], 1.0 / r.inputs["inv_G_star"]) for r in st.records()}
        todo = [(R, a, G, args.resolution) for R in RS for a in AS for G in GS if _key(R, a, G) not in done]
        todo.sort(key=lambda j: (-j[0], j[1]))
        print(f"{len(done)} done, {len(todo)} to run", flush=True)
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
            os.environ.setdefault(var, "1")
        if todo:
            with get_context("spawn").Pool(args.workers) as pool:
                for job, rec in pool.imap_unordered(_run, todo):
                    with SampleStore(STORE, "a") as st:
                        st.append(rec)
                    print(job[:3], rec.status, rec.outputs["T_star"], f"{rec.wall_s:.0f}s", flush=True)
    report()


def report():
    with SampleStore(STORE, "r") as st:
        rows = {_key(r.inputs["R_star"], r.inputs["a_star"], 1.0 / r.inputs["inv_G_star"]): r for r in st.records()}
    newt = {}
    if NEWT.exists():
        newt = {(g["R_star"], g["a_star"]): g["T_star"] for g in json.loads(NEWT.read_text())["grid"]}
    out = dict(gamma_star=GAMMA, runs=[])
    L = ["# Finite-G* transit against Eq. 21 (generated by validation/transit_maxwell.py)", "",
         f"Upper-convected Maxwell cell, γ* = {GAMMA}, plasma inviscid. Each cell: T* (FE) / Eq. 21 ratio. "
         "Eq. 21 was fitted for G* ≥ 8; G* = 2 and 4 are new.", "",
         "| R* | a* | " + " | ".join(f"G* = {G:g}" for G in GS) + " | Newtonian | T*(80)/T*(20) |",
         "|---|---|" + "---|" * (len(GS) + 2)]
    ratios_ge8 = []
    for R in RS:
        for a in AS:
            cells, T = [], {}
            for G in GS:
                rec = rows.get(_key(R, a, G))
                if rec is None:
                    cells.append("(not run)")
                    continue
                e = float(eq21(G, R, a))
                t = rec.outputs["T_star"]
                T[G] = t
                out["runs"].append(dict(R_star=R, a_star=a, G_star=G, T_star=t, eq21=e, status=rec.status,
                                        reason=rec.reason, steps=rec.outputs["steps"], wall_s=rec.wall_s,
                                        volume_drift=rec.outputs["volume_drift"]))
                if rec.status == "passed" and t < SNAP:
                    cells.append(f"snap ({t:.0e})")
                elif rec.status == "passed":
                    cells.append(f"{t:.4g} ({t / e:.2f})")
                    if G >= 8:
                        ratios_ge8.append(t / e)
                else:
                    cells.append(rec.status)
            tn = newt.get((R, a))
            plateau = f"{T[80.0] / T[20.0]:.3f}" if 80.0 in T and 20.0 in T else ""
            L.append(f"| {R} | {a} | " + " | ".join(cells) + f" | {tn:.4g} | {plateau} |" if tn else
                     f"| {R} | {a} | " + " | ".join(cells) + f" | | {plateau} |")
    if ratios_ge8:
        r = np.array(ratios_ge8)
        out["eq21_ratio_Gge8"] = dict(min=float(r.min()), max=float(r.max()), median=float(np.median(r)))
        L += ["", f"FE / Eq. 21 for G* ≥ 8: {r.min():.3f} – {r.max():.3f} (median {np.median(r):.3f}); "
              "acceptance ±20 %."]
    L += NOTES
    walls = [x["wall_s"] for x in out["runs"]]
    if walls:
        L += [f"Wall time per run (two runs at a time on the two cores): median {np.median(walls):.0f} s, "
              f"max {np.max(walls):.0f} s."]
    write_outputs("transit_maxwell", out, L)


if __name__ == "__main__":
    main()
