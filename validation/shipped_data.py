"""The shipped data sets of issue 4: four HDF5 stores under data/, at default resolution.

* ``data/transit_train.h5``: 320 scrambled-Sobol points over the box (1/G* ∈ [0, 0.5],
  R* ∈ [0.5, 0.8], log a* over [1, 50], γ* ∈ [0.05, 0.7]) plus 48 Newtonian points
  (1/G* = 0; a Sobol design over the other three), 368 in all.
* ``data/transit_test.h5``: an independent Latin hypercube (other seed): 64 points over
  the same box plus 12 Newtonian, 76 in all. Never used for fitting.
* ``data/indent_train.h5``: 128 Sobol points over (log λV/R_cell ∈ [0.02, 3],
  log γ/(G R_cell) ∈ [0.002, 0.2]); Table 1 sits at λV/R = 0.2125, γ/(GR) = 0.0057-0.042.
* ``data/indent_test.h5``: 160 points over the same box, three Latin hypercubes (32, 64
  and 64 points, other seeds). Never used for fitting.

Resumable (``oracle.campaign``): rerun the same command and finished runs are skipped;
``--limit N`` runs at most N new runs per store (a chunk). Each store carries provenance
(design, oracle version, commit, resolution, date, wall budget). ``--report`` writes
docs/validation/shipped_data.{md,json}: counts by status, ranges covered, run times.

    python -m validation.shipped_data --which transit_train --workers 2 [--limit 40]
    python -m validation.shipped_data --report
"""

from __future__ import annotations

import argparse
import datetime
import math
import subprocess
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from oracle import __version__  # noqa: E402
from oracle.campaign import INDENT_BOX, TRANSIT_BOX, box_design, environment, run_campaign  # noqa: E402
from oracle.solver import DEFAULT_WALL_BUDGET  # noqa: E402
from oracle.store import SampleStore  # noqa: E402

from validation._report import commit as git_commit, git, write_outputs  # noqa: E402

DATA = ROOT / "data"
RESOLUTION = "default"


def _newtonian(n, kind, seed):
    box = {k: v for k, v in TRANSIT_BOX.items() if k != "inv_G_star"}
    return [dict(p, inv_G_star=0.0) for p in box_design(n, kind, box, seed=seed)]


# name -> (experiment, design description, points)
def designs():
    return {
        "transit_train": ("transit", "sobol n=320 seed=11 over TRANSIT_BOX + Newtonian sobol n=48 seed=12",
                          box_design(320, "sobol", TRANSIT_BOX, seed=11) + _newtonian(48, "sobol", 12)),
        "transit_test": ("transit", "lhs n=64 seed=21 over TRANSIT_BOX + Newtonian lhs n=12 seed=22",
                         box_design(64, "lhs", TRANSIT_BOX, seed=21) + _newtonian(12, "lhs", 22)),
        "indent_train": ("indent", "sobol n=128 seed=31 over INDENT_BOX",
                         box_design(128, "sobol", INDENT_BOX, seed=31)),
        # three Latin hypercubes: the first 32 points, 64 more that resolve a 95 % coverage to
        # about ±2 points, and 64 drawn after the emulator's variance model was chosen (a
        # design that model has never been judged on)
        "indent_test": ("indent", "lhs n=32 seed=41 + lhs n=64 seed=42 + lhs n=64 seed=43 over INDENT_BOX",
                        box_design(32, "lhs", INDENT_BOX, seed=41) + box_design(64, "lhs", INDENT_BOX, seed=42)
                        + box_design(64, "lhs", INDENT_BOX, seed=43)),
    }


def _oracle_tree() -> str:
    """The git tree of oracle/ at HEAD, marked -dirty if oracle/ has local changes: what
    made the runs (edits elsewhere, e.g. to the surrogate, do not change them)."""
    try:
        return git("rev-parse", "HEAD:oracle") + ("-dirty" if git("status", "--porcelain", "oracle") else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def run(name: str, workers: int, limit: int | None) -> None:
    experiment, description, points = designs()[name]
    store = DATA / f"{name}.h5"
    print(f"{name}: {len(points)} points ({description})", flush=True)
    commit, tree = git_commit(), _oracle_tree()  # before the runs: the code that makes them
    summary = run_campaign(points, str(store), resolution=RESOLUTION, workers=workers, experiment=experiment,
                           limit=limit)
    with SampleStore(store, "a") as st:
        prov = st.provenance
        chunks = prov.get("chunks", [])
        chunks.append(dict(date=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
                           commit=commit, oracle_tree=tree, oracle_version=__version__, environment=environment(),
                           run=summary.run, by_status=summary.by_status, wall_s=round(summary.wall_s, 1)))
        st.set_provenance(dict(
            data_set=name, experiment=experiment, design=description, design_points=len(points),
            resolution=RESOLUTION, oracle_version=__version__, commit=commit, oracle_tree=tree,
            date=chunks[-1]["date"], wall_budget_s=DEFAULT_WALL_BUDGET, chunks=chunks,
            generated_by="python -m validation.shipped_data --which " + name,
        ))
    print(summary.as_dict(), flush=True)


def _range(v):
    v = np.asarray(v, float)
    return [float(np.nanmin(v)), float(np.nanmax(v))] if v.size else [math.nan, math.nan]


def report() -> None:
    data, lines = {}, ["# Shipped data sets (issue 4)", "",
                       "Generated by `python -m validation.shipped_data --which NAME` (resumable, in chunks); "
                       "this page by `--report`. Default resolution. Run times are wall-clock seconds per run "
                       "on this 2-core machine, two workers at a time.", ""]
    for name, (experiment, description, points) in designs().items():
        store = DATA / f"{name}.h5"
        if not store.exists():
            lines += [f"## {name}", "", "not generated yet", ""]
            continue
        with SampleStore(store) as st:
            tab = st.table(experiment)
            prov = st.provenance
        status = tab.get("status", np.array([]))
        wall = np.asarray(tab.get("wall_s", []), float)
        counts = {str(s): int(np.sum(status == s)) for s in np.unique(status)}
        d = dict(design=description, design_points=len(points), runs=int(len(status)), by_status=counts,
                 oracle_version=prov.get("oracle_version"), commit=prov.get("commit"),
                 oracle_tree=prov.get("oracle_tree"), date=prov.get("date"),
                 wall_s=dict(median=float(np.median(wall)) if wall.size else math.nan,
                             p90=float(np.percentile(wall, 90)) if wall.size else math.nan,
                             max=float(wall.max()) if wall.size else math.nan,
                             total_h=float(wall.sum() / 3600)))
        names = (["inv_G_star", "R_star", "a_star", "gamma_star"] if experiment == "transit"
                 else ["lam_V_over_R", "gamma_over_GR"])
        d["ranges"] = {k: _range(tab[f"in.{k}"]) for k in names if f"in.{k}" in tab}
        if experiment == "transit" and "in.inv_G_star" in tab:
            d["newtonian_runs"] = int(np.sum(np.asarray(tab["in.inv_G_star"]) == 0))
        data[name] = d
        lines += [f"## {name}", "", f"- design: {description} ({len(points)} points)",
                  f"- stored runs: {d['runs']} — " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())),
                  f"- provenance: oracle {d['oracle_version']}, commit {d['commit']} (oracle/ tree "
                  f"{d['oracle_tree']}), {d['date']}",
                  f"- run time: median {d['wall_s']['median']:.1f} s, 90th percentile {d['wall_s']['p90']:.1f} s, "
                  f"max {d['wall_s']['max']:.1f} s, total {d['wall_s']['total_h']:.2f} CPU h"]
        if "newtonian_runs" in d:
            lines.append(f"- Newtonian (1/G* = 0) runs: {d['newtonian_runs']}")
        lines += ["", "| input | min | max |", "|---|---|---|"]
        lines += [f"| {k} | {lo:.4g} | {hi:.4g} |" for k, (lo, hi) in d["ranges"].items()]
        lines.append("")
    write_outputs("shipped_data", data, lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--which", action="append", choices=list(designs()) + ["all"])
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--limit", type=int, default=None, help="at most this many new runs per store")
    ap.add_argument("--report", action="store_true")
    args = ap.parse_args()
    for name in (list(designs()) if "all" in (args.which or []) else args.which or []):
        run(name, args.workers, args.limit)
    if args.report:
        report()


if __name__ == "__main__":
    main()
