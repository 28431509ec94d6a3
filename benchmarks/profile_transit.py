"""Where the time of a transit step goes: cProfile of the first N steps of one run,
grouped into assembly, factorisation, solves, contact, meshing and the rest.

    python benchmarks/profile_transit.py [--steps 150] [--R-star 0.625] [--a-star 2.19]
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from oracle.experiments.transit import run_transit  # noqa: E402
from oracle.units import TransitGroups  # noqa: E402


class _Stop(Exception):
    pass


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--R-star", type=float, default=0.625)
    ap.add_argument("--a-star", type=float, default=2.19)
    ap.add_argument("--resolution", default="default")
    args = ap.parse_args()
    count = {"n": 0}

    def on_step(st, r, log):
        count["n"] += 1
        if count["n"] >= args.steps:
            raise _Stop

    prof = cProfile.Profile()
    prof.enable()
    try:
        run_transit(TransitGroups(args.R_star, args.a_star, 0.28), args.resolution, on_step=on_step)
    except _Stop:
        pass
    prof.disable()
    st = pstats.Stats(prof)
    total = sum(v[3] for k, v in st.stats.items() if k[2] == "simulate")
    groups = {
        "assembly (isoparametric geometry + vectorised forms)": lambda f, fn: fn == "_assemble" and f.endswith("solver.py"),
        "LDLᵀ factorisation (QDLDL, fixed pattern)": lambda f, fn: fn == "factor" and f.endswith("fem.py"),
        "solves (rhs with refinement)": lambda f, fn: fn == "solve" and f.endswith("fem.py"),
        "solves (contact columns)": lambda f, fn: fn == "solve_columns",
        "gmsh remeshing": lambda f, fn: fn == "mesh_from_curve",
        "ALE mesh motion": lambda f, fn: fn == "moved",
        "contact LCP (NNLS)": lambda f, fn: fn == "_solve_lcp",
    }
    out = [f"{count['n']} steps, {total:.2f} s in simulate, {1e3 * total / max(count['n'], 1):.1f} ms/step"]
    for name, match in groups.items():
        t = sum(v[3] for (fname, _line, func), v in st.stats.items() if match(fname, func))
        out.append(f"  {name:45s} {t:7.2f} s  {100 * t / total:5.1f}%")
    print("\n".join(out))
    st.sort_stats("cumulative").print_stats(25)


if __name__ == "__main__":
    main()
