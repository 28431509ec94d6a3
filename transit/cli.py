"""The ``transit`` command line: a thin layer over the Python API.

    transit oracle transit --R-star 0.625 --a-star 2.19 --gamma-star 0.28 [--G-star 8] [--json]
    transit oracle indent --G 185 --mu 30.8 --gamma 31 [--json]
    transit oracle taper --alpha-deg 3 --Gamma-star 0.015 [--json]
    transit oracle relax --mode 2 --amplitude 0.01 [--json]
    transit oracle static [--json]
    transit sample --design sobol --n 300 --store runs.h5 [--workers 2 | --scheduler ADDR]
    transit store info FILE
    transit store export FILE --csv out.csv
    transit surrogate fit --store data/transit_train.h5 --out data/transit_surrogate.h5
    transit surrogate predict --surrogate FILE --R-star 0.7 --a-star 5 --gamma-star 0.3 [--G-star 8]
    transit surrogate validate --surrogate FILE --store data/transit_test.h5 [--json]
    transit surrogate sobol --surrogate FILE
    transit learn --store runs.h5 --budget 100 --batch 4
    transit calibrate --data data/measured/worthen1989_stiffness.csv --model paper --out DIR
    transit calibrate --data data/measured/synthetic_transit_times.csv --model shared --out DIR

Bad input prints one line ``transit: error: ...`` on stderr and exits with status 2;
nothing is written. Exit codes and the output rules: :mod:`transit.guard`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from oracle import __version__
from oracle.status import Status

from .guard import (EXIT_FAILED, EXIT_INTERRUPTED, EXIT_USAGE, SEED, CLIError, Parser, add_force, add_json,
                    add_resolution, atomic_path, check_output_dir, check_output_file, check_store, integer, number,
                    printable)

_float = number(allow_inf=True)  # any finite number or +inf; the library checks the range


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        if math.isnan(v):
            return None
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return v
    if isinstance(obj, (np.integer,)):
        return int(obj)
    return obj


def _emit(summary: dict, as_json: bool, lines: list[str]) -> None:
    if as_json:
        sys.stdout.write(json.dumps(_jsonable(summary)) + "\n")
    else:
        sys.stdout.write("\n".join(lines) + "\n")


def _append(path: str, record) -> str:
    from oracle.store import SampleStore

    with SampleStore(path, mode="a") as st:
        return st.append(record, overwrite=False)


def _check_vtk(args) -> None:
    if args.vtk:
        check_output_dir(args.vtk, force=args.force, option="--vtk", inputs=[args.store] if getattr(args, "store", None) else ())


# --------------------------------------------------------------------------- commands


def cmd_transit(args) -> int:
    from oracle.experiments.transit import run_transit
    from oracle.units import TransitGroups, transit_to_si

    groups = TransitGroups(args.R_star, args.a_star, args.gamma_star, args.G_star)
    params = transit_to_si(groups, R_cap_ratio=args.R_capillary)
    plasma = dict(plasma=args.plasma, mu_plasma=args.mu_plasma, gap=args.gap_nm * 1e-9)
    if args.plasma != "viscous" and args.mu_plasma != MU_PLASMA:
        raise CLIError("--mu-plasma needs --plasma viscous (the lubrication reduction is its limit mu_plasma -> 0)")
    if args.plasma == "inviscid" and args.gap_nm != GAP_NM:
        raise CLIError("--gap-nm needs --plasma viscous or --plasma lubrication")
    if args.vtk and args.plasma != "inviscid":
        raise CLIError(f"--vtk renders the inviscid reduction only; drop --plasma {args.plasma} or --vtk")
    if args.store:
        check_store(args.store)
        _check_store_writable(args.store)
    _check_vtk(args)
    if args.vtk:
        from oracle.viz import export, record_run

        res, frames = record_run("transit", params=params, resolution=args.resolution, every=3,
                                 objective_rate=args.objective_rate)
    else:
        res = run_transit(params, resolution=args.resolution, objective_rate=args.objective_rate, **plasma)
    s = res.summary()
    if args.vtk:
        s["vtk"] = export("transit", frames, args.vtk)
    if args.store:
        from oracle.experiments.transit import transit_record

        s["store_key"] = _append(args.store, transit_record(res))
    lines = [
        f"status      {res.status}" + (f" ({res.reason})" if res.reason else ""),
        f"T*          {res.T_star:.6g}" + (f"   (paper's timing, leading edge at the inlet to trailing edge at the "
                                              f"outlet: {res.summary()['T_star_paper']:.6g})"
                                              if args.plasma == "viscous" else ""),
        f"T           {res.T:.6g} s  (R_cell={params.R_cell * 1e6:g} um, mu={params.mu:g} Pa s, dP={params.delta_P:g} Pa)",
        f"steps       {res.steps}",
        f"wall        {res.wall_s:.1f} s",
        f"volume drift {res.volume_drift:.2e}",
    ]
    _emit(s, args.json, lines)
    return 0 if res.status != Status.FAILED else EXIT_FAILED


def cmd_demo(args) -> int:
    from .demo import run_demo

    check_output_dir(args.out, force=args.force)
    r = run_demo(args.out, quick=args.quick)
    print(f"transit demo: report written to {r['report']} ({r['wall_s']:.0f} s)")
    return 0


def cmd_relax(args) -> int:
    from oracle.experiments.drop import run_relax

    res = run_relax(mode=args.mode, amplitude=args.amplitude, resolution=args.resolution)
    s = res.summary()
    _emit(s, args.json, [
        f"status      {res.status}" + (f" ({res.reason})" if res.reason else ""),
        f"mode {res.mode}, amplitude {res.amplitude:g}",
        f"decay rate  {res.decay_rate:.6g} gamma/(mu R_cell)   ({res.decay_rate_per_s:.6g} 1/s)",
        f"fit window  t = {res.fit_window[0]:.3g} .. {res.fit_window[1]:.3g} mu R/gamma, rms {res.fit_rms:.2e}",
        f"steps {res.steps}, wall {res.wall_s:.1f} s",
    ])
    return 0 if res.status == Status.OK else EXIT_FAILED


def cmd_static(args) -> int:
    from oracle.experiments.drop import run_static

    res = run_static(resolution=args.resolution)
    _emit(res.summary(), args.json, [
        f"pressure jump  {res.pressure_jump:.8g} Pa   exact 2 gamma/R = {res.pressure_jump_exact:.8g} Pa   rel. error {res.rel_error:.2e}",
        f"max |u|        {res.max_speed_scaled:.2e} gamma/mu after settling ({res.max_speed_first_step:.2e} on the first solve)",
    ])
    return 0


def cmd_indent(args) -> int:
    from oracle.experiments.indent import IndentProtocol, run_indent

    proto = IndentProtocol(
        G=args.G, mu=args.mu, gamma=args.gamma * 1e-6, R_cell=args.R_cell * 1e-6,
        indenter_radius=args.indenter_radius * 1e-6, corner_radius=args.corner_radius * 1e-6,
        speed=args.speed * 1e-6, depth=args.depth * 1e-6,
        fit_window=(args.fit_from * 1e-6, (args.fit_to if args.fit_to is not None else args.depth) * 1e-6),
    )
    proto.validate()
    _check_vtk(args)
    if args.vtk:
        from oracle.viz import export, record_run

        res, frames = record_run("indent", protocol=proto, resolution=args.resolution, every=4,
                                 objective_rate=args.objective_rate)
    else:
        res = run_indent(proto, resolution=args.resolution, objective_rate=args.objective_rate)
    s = res.summary()
    if args.vtk:
        # the paper's Fig. 5 instants: maximum indentation and return
        s["vtk"] = export("indent", frames, args.vtk, t_marks=(proto.t_turn, 2 * proto.t_turn))
    _emit(s, args.json, [
        f"status      {res.status}" + (f" ({res.reason})" if res.reason else ""),
        f"stiffness   {s['stiffness_nN_per_um']:.4g} nN/um  (loading stroke, depth {s['fit_window_um'][0]:g}-{s['fit_window_um'][1]:g} um)",
        f"hysteresis  {s['hysteresis']:.4g} nN um",
        f"peak force  {s['peak_force_nN']:.4g} nN",
        f"steps {res.steps}, wall {res.wall_s:.1f} s, volume drift {res.volume_drift:.1e}",
    ])
    return 0 if res.status != Status.FAILED else EXIT_FAILED


def cmd_taper(args) -> int:
    from oracle.experiments.taper import run_taper

    res = run_taper(args.alpha_deg, args.Gamma_star, resolution=args.resolution, t_star_end=args.t_end)
    s = res.summary()
    _emit(s, args.json, [
        f"status      {res.status}" + (f" ({res.reason})" if res.reason else ""),
        f"L/D0 at t*=2.7  {s['L_over_D0_at_2_7']:.4g}",
        f"steps {res.steps}, wall {res.wall_s:.1f} s, volume drift {res.volume_drift:.1e}",
    ])
    return 0 if res.status != Status.FAILED else EXIT_FAILED


def cmd_sample(args) -> int:
    from oracle.campaign import BOXES, box_design, csv_design, run_campaign

    if args.points and args.design != "csv":
        raise CLIError("--points needs --design csv")
    if args.design == "csv":
        if not args.points:
            raise CLIError("--design csv needs --points FILE")
        if args.n is not None or args.box:
            raise CLIError("--design csv takes its points from --points: drop --n and --box")
        points = csv_design(args.points, args.experiment)
    else:
        if args.n is None:
            raise CLIError(f"--design {args.design} needs --n")
        box = dict(BOXES[args.experiment])
        for spec in args.box or []:
            try:
                name, rng = spec.split("=")
                lo, hi = (float(v) for v in rng.split(":"))
            except ValueError:
                raise CLIError(f"bad --box {spec!r} (use name=lo:hi)") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise CLIError(f"bad --box {spec!r}: need finite lo < hi")
            if name not in box:
                raise CLIError(f"unknown --box variable {name!r} (choose {', '.join(box)})")
            box[name] = (lo, hi)
        points = box_design(args.n, args.design, box, seed=args.seed)
    check_store(args.store)
    summary = run_campaign(points, args.store, resolution=args.resolution, workers=args.workers,
                           scheduler=args.scheduler, progress=not args.json, experiment=args.experiment)
    s = summary.as_dict()
    s["store"] = args.store
    _emit(s, args.json, [
        f"{args.store}: {s['run']} run ({', '.join(f'{k} {v}' for k, v in sorted(s['by_status'].items())) or 'none'}), "
        f"{s['skipped']} already stored, {s['total']} in the design, {s['wall_s']:.0f} s"
        + ("  (interrupted: rerun the same command to resume)" if s["interrupted"] else ""),
    ])
    return 130 if s["interrupted"] else 0


def cmd_store_export(args) -> int:
    import csv

    from oracle.store import SampleStore

    if args.csv != "-":
        check_output_file(args.csv, force=args.force, inputs=[args.file], option="--csv")
    with SampleStore(args.file, mode="r") as st:
        if args.experiment is not None:
            present = sorted(set(str(e) for e in st.table().get("experiment", [])))
            if args.experiment not in present:
                raise CLIError(f"{args.file} holds no {args.experiment!r} runs (it holds: {', '.join(present) or 'none'})")
        tab = st.table(experiment=args.experiment)
    cols = list(tab)
    n = len(next(iter(tab.values()))) if tab else 0

    def cell(v):
        if isinstance(v, (str, np.str_)):
            return str(v)
        v = float(v)
        return "" if math.isnan(v) else repr(v)

    def write(fh):
        w = csv.writer(fh)
        w.writerow(cols)
        for i in range(n):
            w.writerow([cell(tab[c][i]) for c in cols])

    if args.csv == "-":
        write(sys.stdout)
    else:
        with atomic_path(args.csv) as tmp:
            with open(tmp, "w", newline="", encoding="utf-8") as fh:
                write(fh)
        sys.stderr.write(f"{n} runs, {len(cols)} columns -> {args.csv}\n")
    return 0


def cmd_store_info(args) -> int:
    from oracle.store import SampleStore

    with SampleStore(args.file, mode="r") as st:
        tab = st.table()
        status = tab.get("status", np.array([]))
        exps = tab.get("experiment", np.array([]))
        summary = dict(
            file=args.file,
            runs=len(st),
            by_status={str(k): int(np.sum(status == k)) for k in np.unique(status)},
            by_experiment={str(k): int(np.sum(exps == k)) for k in np.unique(exps)},
            provenance=st.provenance,
        )
    lines = [f"{args.file}: {summary['runs']} runs", f"status: {summary['by_status']}",
             f"experiments: {summary['by_experiment']}"]
    lines += [f"{printable(k)}: {printable(v)}" for k, v in sorted(summary["provenance"].items())]
    _emit(summary, args.json, lines)
    return 0


def _check_store_writable(path: str) -> None:
    """Open (or create) the store once before a long run so a bad path fails fast."""
    import os

    from oracle.store import SampleStore

    existed = os.path.exists(path)
    with SampleStore(path, mode="a"):
        pass
    if not existed:
        os.remove(path)


# --------------------------------------------------------------------------- parser


EPILOG = """exit codes: 0 done; 1 a run failed or a chain did not converge (outputs written and flagged);
2 refused: bad input or output path, one line on stderr, nothing written; 3 the calibration's
posterior predictive check failed (outputs written; --allow-misfit accepts it); 130 interrupted.
Outputs: an existing output file or non-empty output directory is refused unless --force; an
input is never overwritten. --debug (anywhere on the line) shows the traceback of an internal error."""

MU_PLASMA, GAP_NM = 1.0e-3, 100.0  # the paper's plasma viscosity (Pa s) and glycocalyx gap (nm)

RATE_HELP = ("Maxwell finite-strain law: corotational (the paper's updated-Lagrangian Hencky) or "
             "upper-convected (the default of oracle <= 0.4)")


def _oracle_parsers(sub) -> None:
    po = sub.add_parser("oracle", help="run one finite-element experiment")
    so = po.add_subparsers(dest="experiment", metavar="{transit,indent,taper,relax,static}")
    so.required = True

    pt = so.add_parser("transit", help="capillary transit in the Eq. 10 geometry (plasma inviscid)")
    pt.add_argument("--R-star", type=_float, required=True,
                    help="R_min / R_cell; the oracle accepts 0.3 <= R* < 1 (paper: 0.5-0.75)")
    pt.add_argument("--a-star", type=_float, required=True,
                    help="constriction curvature radius a / R_cell; 0 < a* <= 200 (paper: 2-45)")
    pt.add_argument("--gamma-star", type=_float, required=True,
                    help="cortical tension gamma / (dP R_min); 0 <= gamma* <= 10 (paper: 0.13-0.62)")
    pt.add_argument("--G-star", type=_float, default=math.inf, help="shear modulus G / dP, > 0 (inf: Newtonian)")
    pt.add_argument("--R-capillary", type=_float, default=1.25,
                    help="straight-section radius / R_cell, 1 to 4")
    add_resolution(pt)
    pt.add_argument("--objective-rate", choices=["corotational", "upper"], default="corotational", help=RATE_HELP)
    pt.add_argument("--plasma", choices=["inviscid", "lubrication", "viscous"], default="inviscid",
                    help="inviscid: uniform pressure on the free surface (the reduction, fast); lubrication: the "
                         "viscous model's limit mu_plasma -> 0, the gap's pressure and shear (as fast); viscous: the "
                         "paper's coupled Stokes plasma around the cell (docs/plasma.md)")
    pt.add_argument("--mu-plasma", type=number(0.0, lo_open=True, unit="Pa s"), default=MU_PLASMA,
                    help="plasma viscosity (Pa s), with --plasma viscous")
    pt.add_argument("--gap-nm", type=number(0.0, lo_open=True, unit="nm"), default=GAP_NM,
                    help="glycocalyx gap between the contact surface and the wall (nm), with --plasma viscous or "
                         "lubrication")
    pt.add_argument("--store", help="append the run to this HDF5 sample store (created if missing)")
    pt.add_argument("--vtk", metavar="DIR", help="write the VTU/PVD time series and PNG renders (pyvista) to DIR")
    add_force(pt, "the files in --vtk DIR")
    add_json(pt)
    pt.set_defaults(func=cmd_transit)

    pn = so.add_parser("indent", help="indentation of a Maxwell cell (Worthen et al. 1989 protocol)")
    pn.add_argument("--G", type=_float, required=True,
                    help="shear modulus (Pa), > 0; inf for a Newtonian cell (a finite G must keep mu/G >= 1e-6 R_cell/V)")
    pn.add_argument("--mu", type=_float, required=True, help="viscosity (Pa s), > 0")
    pn.add_argument("--gamma", type=_float, required=True, help="cortical tension (pN/um), >= 0")
    pn.add_argument("--R-cell", type=_float, default=4.0, help="cell radius (um)")
    pn.add_argument("--indenter-radius", type=_float, default=1.0, help="flat punch radius (um)")
    pn.add_argument("--corner-radius", type=_float, default=0.15, help="punch corner radius (um)")
    pn.add_argument("--speed", type=_float, default=5.1, help="indenter speed (um/s)")
    pn.add_argument("--depth", type=_float, default=1.5, help="maximum depth (um), below R-cell")
    pn.add_argument("--fit-from", type=_float, default=0.0, help="stiffness fit window start (um)")
    pn.add_argument("--fit-to", type=_float, default=None, help="stiffness fit window end (um; default: depth)")
    add_resolution(pn)
    pn.add_argument("--objective-rate", choices=["corotational", "upper"], default="corotational", help=RATE_HELP)
    pn.add_argument("--vtk", metavar="DIR", help="write the VTU/PVD time series and PNG renders (pyvista) to DIR")
    add_force(pn, "the files in --vtk DIR")
    add_json(pn)
    pn.set_defaults(func=cmd_indent)

    pp = so.add_parser("taper", help="tapered-tube entry of a Newtonian drop (Tran-Son-Tay et al. 1994)")
    pp.add_argument("--alpha-deg", type=_float, required=True, help="cone half-angle (degrees), 0-45")
    pp.add_argument("--Gamma-star", type=_float, required=True, help="gamma / (dP D0), >= 0")
    pp.add_argument("--t-end", type=_float, default=3.0, help="end time t* = t dP / mu, at most 30")
    add_resolution(pp)
    add_json(pp)
    pp.set_defaults(func=cmd_taper)

    pr = so.add_parser("relax", help="small-amplitude relaxation of an l-mode shape perturbation")
    pr.add_argument("--mode", type=integer(2, 1000), default=2,
                    help="spherical-harmonic degree l >= 2; the mesh resolves l <= 1/h: 6 coarse, 10 default, 20 fine")
    pr.add_argument("--amplitude", type=_float, default=0.01, help="relative amplitude epsilon, 0 < |eps| <= 0.2")
    add_resolution(pr)
    add_json(pr)
    pr.set_defaults(func=cmd_relax)

    ps = so.add_parser("static", help="static drop: Laplace pressure and zero velocity")
    add_resolution(ps)
    add_json(ps)
    ps.set_defaults(func=cmd_static)


def _campaign_parsers(sub) -> None:
    psa = sub.add_parser("sample", help="run a design of transit or indentation cases into an HDF5 store (resumable)")
    psa.add_argument("--experiment", choices=["transit", "indent"], default="transit", help="what each point runs")
    psa.add_argument("--design", choices=["sobol", "lhs", "csv"], default="sobol", help="how the points are chosen")
    psa.add_argument("--n", type=integer(1, 100_000), help="number of design points (sobol, lhs), 1 to 100000")
    psa.add_argument("--seed", type=SEED, default=0, help="design seed, 0 to 2^32-1")
    psa.add_argument("--points", help="CSV of points, UTF-8 (transit: R_star, a_star, gamma_star[, inv_G_star | "
                                      "G_star]; indent: lam_V_over_R, gamma_over_GR)")
    psa.add_argument("--box", action="append", metavar="NAME=LO:HI",
                     help="override a box range: transit inv_G_star, R_star, log_a_star, gamma_star; "
                          "indent log_lam_V_over_R, log_gamma_over_GR")
    psa.add_argument("--store", required=True, help="HDF5 sample store (created if missing; appended to, resumable)")
    psa.add_argument("--workers", type=integer(1, 256), default=1, help="local worker processes")
    psa.add_argument("--scheduler", help="Dask distributed scheduler address (instead of local workers)")
    add_resolution(psa)
    psa.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    psa.set_defaults(func=cmd_sample)

    pst = sub.add_parser("store", help="inspect HDF5 sample stores")
    sst = pst.add_subparsers(dest="store_cmd", metavar="{info,export}")
    sst.required = True
    pi = sst.add_parser("info", help="count the runs in a store and print its provenance")
    pi.add_argument("file", help="sample store (.h5)")
    add_json(pi)
    pi.set_defaults(func=cmd_store_info)
    pe = sst.add_parser("export", help="write the runs' inputs, outputs and status as CSV")
    pe.add_argument("file", help="sample store (.h5)")
    pe.add_argument("--csv", required=True, help="output CSV path ('-' for stdout); never a store")
    pe.add_argument("--experiment", choices=["transit", "indent", "aspiration", "taper", "relax", "static"],
                    help="only this experiment's runs")
    add_force(pe, "the CSV")
    pe.set_defaults(func=cmd_store_export)


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="transit", description="Neutrophil transit toolkit (after Bathe et al. 2002).", epilog=EPILOG)
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    p.add_argument("--debug", action="store_true", help="show the traceback of an internal error (also anywhere on the line)")
    sub = p.add_subparsers(dest="group", metavar="{demo,oracle,sample,store,surrogate,learn,calibrate,loop,serve}")
    sub.required = True
    _oracle_parsers(sub)
    _campaign_parsers(sub)

    pd = sub.add_parser("demo", help="the main job: figures, calibration, FE renders and the closed loop on the shipped data")
    pd.add_argument("--out", default="transit_demo", help="report directory")
    pd.add_argument("--quick", action="store_true", help="reduced size (the CI's end-to-end run)")
    add_force(pd, "the files in --out")
    pd.set_defaults(func=cmd_demo)

    from .cli_inference import add_parsers as add_inference
    from .cli_surrogate import add_parsers as add_surrogate
    from .serve import add_parsers as add_serve

    wrap = lambda fn: (lambda args: fn(args, _emit, CLIError))  # noqa: E731
    add_surrogate(sub, wrap, _float)
    add_inference(sub, wrap)
    add_serve(sub, wrap)
    return p


def main(argv: list[str] | None = None) -> int:
    """Run one command; returns the exit code (module docstring of :mod:`transit.guard`)."""
    from oracle.errors import TransitError

    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    argv = [a for a in argv if a != "--debug"]
    try:
        args = build_parser().parse_args(argv)
        from oracle.threads import limited_blas

        with limited_blas():  # one BLAS thread unless TRANSIT_BLAS_THREADS says otherwise
            return int(args.func(args))
    except TransitError as exc:
        sys.stderr.write(f"transit: error: {printable(exc)}\n")
        return EXIT_USAGE
    except KeyboardInterrupt:
        sys.stderr.write("transit: interrupted\n")
        return EXIT_INTERRUPTED
    except (OSError, MemoryError) as exc:
        if debug:
            raise
        what = f"{exc.filename}: {exc.strerror}" if isinstance(exc, OSError) and exc.filename else str(exc) or type(exc).__name__
        sys.stderr.write(f"transit: error: {printable(what)}\n")
        return EXIT_USAGE
    except Exception as exc:  # an internal error: one line, the traceback with --debug
        if debug:
            raise
        sys.stderr.write(f"transit: internal error: {type(exc).__name__}: {printable(exc)} "
                         "(rerun with --debug for the traceback)\n")
        return EXIT_FAILED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
