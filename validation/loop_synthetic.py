"""The closed loop on synthetic data with an undeclared effect (issue 7 acceptance).

    python -m validation.loop_synthetic [--part all|effects|controls|report] [--data-resolution fine]
                                        [--fit-resolution default] [--discretisation fine] [--n-times 16]
                                        [--seeds 2] [--first-seed 0] [--controls 20] [--pipettes 2,3]
                                        [--only EFFECTS] [--workers 2]

``--part effects`` (the effects and the out-of-library case) and ``--part controls`` can run
apart (each writes docs/validation/loop_synthetic_<part>.json); ``--part report`` merges them.

For every effect of the library, data are made by the oracle with that effect switched on
(at a size that matters, ``inference.loop.SYNTHETIC_SIZES``), L_p(t) at 16 times for each of
40, 80, 160, 320 Pa (fitted) and 240 Pa (held out), each with pipettes of 2 and 3 µm
(``--pipettes``; rows of other designs are reported apart), noise 0.05 µm; for the fMLP-dependent relaxation
time, indentation force curves at the three fMLP levels of Table 1 (8 samples per stroke, every
fourth held out, noise 2 % of each level's peak force, 100 steps per stroke), the moduli fitted
per level; the loop sees only the data. The control repeats the
base model with new noise; the out-of-library case is a shear-thickening cytoplasm
(b = −0.3), which no candidate of the library (whose shear effect thins) can produce.
The data are made at a finer resolution than the loop fits with, so the discretisation
error is part of what the loop must live with; ``--discretisation fine`` has the loop
estimate it at its base fit and add it to the variance (``run_loop(discretisation=...)``).
Here that resolution is the data's own, so the estimate is exact at the base point: real
data have no such luxury (the fine oracle's own error is then the unknown left).

Outputs: docs/validation/loop_synthetic.{md,json}
"""

from __future__ import annotations

import argparse
import json
import math
import time
from multiprocessing import get_context
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

import numpy as np  # noqa: E402

from validation._report import OUT, write_outputs  # noqa: E402

MU, R_CELL = 100.0, 4.25e-6
# µm: the base design's pipette radii, every pressure with each (with one pipette of 2 µm a
# nucleus and a plasma film are not told apart: docs/validation/loop_synthetic.md)
BASE_PIPETTES = (2.0, 3.0)
ONE_PIPETTE = (2.0,)  # the design of the rows made before the option


def _design(row) -> tuple:
    """The pipette radii (µm) of a row's data: its own, one pipette of 2 µm for a row made
    before the option, and the base design for an effect across fMLP levels (indentation
    data, which no pipette enters)."""
    from inference.loop import LEVEL_EFFECTS

    if row.get("effect") in LEVEL_EFFECTS:
        return BASE_PIPETTES
    return tuple(row.get("pipettes_um", ONE_PIPETTE))


# the fMLP-level design (lambda_fmlp): force samples per stroke and level, time steps per stroke
INDENT_PER_STROKE, INDENT_STEPS = 8, 100


def _thickening(mu, dP):
    from oracle.materials import ShearThinning

    class Thickening(ShearThinning):
        def __post_init__(self):
            pass

    return Thickening(1.0, math.inf, -0.3, mu / dP)


def _aspiration_data(data_res, seed, n_times, pipettes_um=BASE_PIPETTES, **kw):
    """The aspiration data of a row (L_p(t) at 40–320 Pa, 240 Pa held out, μ = MU, each
    pressure with each pipette radius of ``pipettes_um``): one place for the design, so
    that ``--part reference`` remakes a row's data exactly."""
    from inference.loop import synthetic_aspiration

    R_p = tuple(r * 1e-6 for r in pipettes_um)
    return synthetic_aspiration(mu=MU, resolution=data_res, heldout=(240.0,), seed=seed, n_times=n_times,
                                R_p=R_p if len(R_p) > 1 else R_p[0], **kw)


def _effects(effect, truth):
    from inference.loop import candidate
    from oracle.effects import Effects

    return candidate(effect).effects(truth, MU, R_CELL, Effects())


def one(task):
    """One loop run; an exception is recorded with the task, never lost with the pool."""
    import traceback

    try:
        return _one(task)
    except Exception as exc:  # noqa: BLE001 - recorded and reported
        kind, effect, seed = task[:3]
        print(f"{kind} {effect} seed {seed}: ERROR {type(exc).__name__}: {exc}", flush=True)
        return dict(kind=kind, effect=effect, seed=seed, error=f"{type(exc).__name__}: {exc}",
                    traceback=traceback.format_exc(), truth=None, flagged=None, first=None, chosen=None,
                    verdict="error", chi2_dof_before=float("nan"), chi2_dof_after=float("nan"),
                    heldout_rms_before=float("nan"), heldout_rms_after=float("nan"), wall_s=0.0)


def _one(task):
    import os

    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from inference.loop import LEVEL_EFFECTS, SYNTHETIC_SIZES, run_loop, synthetic_indentation
    from inference.loop.forward import NUCLEUS_MESH
    from oracle import __version__

    kind, effect, seed, data_res, fit_res, disc, n_times, carry, pipettes = task
    t0 = time.perf_counter()
    loop_kw = dict(resolution=fit_res, discretisation=disc, carry_mode=carry)
    if kind == "effect" and effect in LEVEL_EFFECTS:
        # an effect across fMLP levels: indentation force curves at the three levels of
        # Table 1, the moduli fitted per level (the loop's base model is the paper's: λ shared)
        truth = SYNTHETIC_SIZES[effect]
        data = synthetic_indentation(effects=_effects(effect, truth),
                                     resolution=data_res, seed=seed, n_per_stroke=INDENT_PER_STROKE, heldout_every=4,
                                     steps_per_stroke=INDENT_STEPS)
        # carried by correction: a refit and profile at the finer resolution would take hours of
        # indentation runs here
        loop_kw.update(G=None, indent_resolution=fit_res, indent_steps=INDENT_STEPS, carry_mode="correct")
    elif kind == "effect":
        truth = SYNTHETIC_SIZES[effect]
        data = _aspiration_data(data_res, seed, n_times, pipettes, effects=_effects(effect, truth))
    elif kind == "control":
        truth, data = None, _aspiration_data(data_res, seed, n_times, pipettes)
    else:
        truth, data = None, _aspiration_data(data_res, seed, n_times, pipettes, material=_thickening,
                                             label="thickening")
    rep = run_loop(data, **loop_kw)
    top = rep["candidates"][0]
    out = dict(kind=kind, effect=effect, truth=truth, seed=seed, flagged=rep["misfit"]["flagged"],
               first=top["effect"] if top.get("explained", top["score"]) > 0 else None,
               chosen=rep["chosen"], verdict=rep["verdict"], chi2_dof_before=rep["base"]["chi2_dof"],
               chi2_dof_after=rep["after"]["chi2_dof"], heldout_rms_before=rep["base"]["errors_heldout"]["rms_std"],
               heldout_rms_after=rep["after"]["errors_heldout"]["rms_std"], n_fe=rep["n_fe"],
               wall_s=time.perf_counter() - t0, scores={c["effect"]: c["score"] for c in rep["candidates"]},
               explained={c["effect"]: c.get("explained") for c in rep["candidates"]},
               rivals=rep.get("rivals", []), discretisation=rep.get("discretisation"), oracle_version=__version__,
               nucleus_mesh=NUCLEUS_MESH, pipettes_um=list(pipettes))
    if kind == "effect" and rep["chosen"] == effect:
        p = rep["after"]["params"][effect]
        out.update(estimate=p["median"], lo95_laplace=p["lo95"], hi95_laplace=p["hi95"],
                   covered_laplace=bool(p["lo95"] <= truth <= p["hi95"]))
        if "uncorrected" in rep["after"]:  # the refit corrected to the discretisation resolution
            q = rep["after"]["uncorrected"]
            out.update(corrected_to=rep["after"]["corrected_to"], carry=rep["after"].get("carry", "correct"),
                       estimate_uncorrected=q["params"]["median"],
                       chi2_dof_uncorrected=q["chi2_dof"], correction_steps=rep["after"].get("correction_steps"),
                       correction_converged=rep["after"].get("correction_converged"))
        if "lo95_profile" in p:  # the interval the loop reports for the chosen effect
            wide = rep["after"]["profile"]["levels"]["0.999"]
            out.update(lo95=p["lo95_profile"], hi95=p["hi95_profile"],
                       covered=bool(p["lo95_profile"] <= truth <= p["hi95_profile"]),
                       lo999=max(wide["lo"], 0.0), hi999=wide["hi"],
                       covered999=bool(max(wide["lo"], 0.0) <= truth <= wide["hi"]),
                       profile_at_bound=bool(rep["after"]["profile"]["hi_at_bound"]
                                             or rep["after"]["profile"]["lo_at_bound"]))
        else:
            out.update(lo95=p["lo95"], hi95=p["hi95"], covered=out["covered_laplace"])
    print(f"{kind} {effect} seed {seed}: {rep['verdict'][:70]} ({out['wall_s']:.0f} s)", flush=True)
    return out


def reference(row, data_res, disc, n_times):
    """The fine model's own fit of an aspiration row's data (the reference the loop's
    corrected estimate should match): the data remade (same seed), the chosen effect fitted
    at resolution ``disc`` with the data's own σ, started at the truth, with its Laplace
    and profile-likelihood 95 % intervals."""
    import os

    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from inference.loop import Forward, default_prior, fit, profile_interval
    from oracle import __version__

    t0 = time.perf_counter()
    name, truth = row["effect"], row["truth"]
    data = _aspiration_data(data_res, row["seed"], n_times, _design(row), effects=_effects(name, truth))
    fine = Forward(data, (name,), resolution=disc)
    prior = default_prior()
    f = fit(fine, prior, x0=np.array([math.log(MU), math.log(27e-6), truth]))
    pr = profile_interval(fine, prior, f, name)
    m, lo, hi, _ = f.interval(name)
    out = dict(resolution=disc, estimate=float(m), lo95_laplace=max(float(lo), 0.0), hi95_laplace=float(hi),
               lo95=max(pr["lo"], 0.0), hi95=pr["hi"], covered=bool(max(pr["lo"], 0.0) <= truth <= pr["hi"]),
               chi2_dof=f.chi2 / f.dof, n_fe=fine.n_fe, wall_s=time.perf_counter() - t0, oracle_version=__version__)
    print(f"reference {name} seed {row['seed']}: {m:.4g} [{out['lo95']:.4g}, {out['hi95']:.4g}] "
          f"({out['wall_s']:.0f} s)", flush=True)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data-resolution", default="fine")
    ap.add_argument("--fit-resolution", default="default")
    ap.add_argument("--discretisation", default="fine",
                    help="resolution of the loop's discretisation-error estimate ('none': off)")
    ap.add_argument("--n-times", type=int, default=16, help="L_p frames per pressure")
    ap.add_argument("--carry", choices=["refit", "correct"], default="refit",
                    help="how the loop carries the chosen refit to --discretisation (run_loop carry_mode; the "
                         "fMLP-level effect is always corrected)")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--first-seed", type=int, default=0,
                    help="the noise draws are seeds first-seed .. first-seed + seeds - 1 (of 100 + k for the effects, "
                         "300 + k outside); with --only, rows of other seeds are kept")
    ap.add_argument("--controls", type=int, default=20)
    ap.add_argument("--pipettes", default=",".join(f"{v:g}" for v in BASE_PIPETTES),
                    help="pipette radii in µm (comma-separated) of the aspiration rows: every pressure with each. "
                         "Rows of another design than the base (2 and 3 µm) are kept beside the base rows and "
                         "reported in a section of their own")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--part", choices=["all", "effects", "controls", "reference", "report"], default="all",
                    help="reference: the fine model's own fit of each aspiration effect row's data, added to its row "
                         "of docs/validation/loop_synthetic_effects.json (about 5 min a row at one pipette); the "
                         "rows of the --pipettes design and the --seeds, --first-seed draws, of --only's effects")
    ap.add_argument("--only", default="",
                    help="with --part effects: rerun only these effects (comma-separated) and keep the other "
                         "rows of docs/validation/loop_synthetic_effects.json")
    args = ap.parse_args()
    t0 = time.perf_counter()
    from inference.loop import SYNTHETIC_SIZES

    dr, fr = args.data_resolution, args.fit_resolution
    disc = None if args.discretisation == "none" else args.discretisation
    pipettes = tuple(float(v) for v in args.pipettes.split(",") if v)
    if not pipettes or any(not 0.5 <= v < R_CELL * 1e6 for v in pipettes):
        ap.error(f"--pipettes takes radii between 0.5 µm and the cell's {R_CELL * 1e6:g} µm, got {args.pipettes!r}")
    common = (dr, fr, disc, args.n_times, args.carry, pipettes)
    tasks = []
    if args.part in ("all", "effects"):
        only = [e for e in args.only.split(",") if e]
        unknown = set(only) - set(SYNTHETIC_SIZES) - {"outside"}
        if unknown or (only and args.part != "effects"):
            ap.error(f"--only takes effects of the library ({', '.join(SYNTHETIC_SIZES)}) or 'outside' (the "
                     "effect outside the library) with --part effects")
        seeds = range(args.first_seed, args.first_seed + args.seeds)
        tasks += [("effect", e, 100 + s) + common for e in (only or SYNTHETIC_SIZES) if e != "outside" for s in seeds]
        if not only or "outside" in only:
            tasks += [("outside", "shear_thickening", 300 + s) + common for s in seeds]
    if args.part in ("all", "controls"):
        tasks += [("control", None, 200 + s) + common for s in range(args.controls)]
    rows = []
    if args.part == "controls" and (OUT / "loop_synthetic_controls.json").exists():
        rows = _kept(OUT / "loop_synthetic_controls.json", tasks)  # the controls of other seeds or designs
    if args.part == "reference":
        from inference.loop import LEVEL_EFFECTS

        if disc is None:
            ap.error("--part reference needs --discretisation (the resolution of the reference fit)")
        path = OUT / "loop_synthetic_effects.json"
        part = json.loads(path.read_text())
        only = [e for e in args.only.split(",") if e]
        seeds = range(100 + args.first_seed, 100 + args.first_seed + args.seeds)
        for row in part["rows"]:
            if (row["kind"] == "effect" and row["effect"] not in LEVEL_EFFECTS and (not only or row["effect"] in only)
                    and _design(row) == pipettes and row["seed"] in seeds):
                row["fine_fit"] = reference(row, dr, disc, args.n_times)
                path.write_text(json.dumps(part, indent=1))
        return
    if args.part == "effects" and args.only:
        # the rows of the other effects (and the outside case) stay as they were
        rows = _kept(OUT / "loop_synthetic_effects.json", tasks)

    def save(final: bool):
        # each part's rows so far (a run cut short keeps what it finished)
        for part, kinds in (("effects", ("effect", "outside")), ("controls", ("control",))):
            if args.part in (part, "all"):
                (OUT / f"loop_synthetic_{part}.json").write_text(json.dumps(dict(
                    rows=[r for r in rows if r["kind"] in kinds], wall_s=time.perf_counter() - t0,
                    workers=args.workers, complete=final), indent=1))

    if tasks:
        with get_context("spawn").Pool(args.workers) as pool:
            for r in pool.imap_unordered(one, tasks, chunksize=1):
                rows.append(r)
                save(False)
        save(True)
    if args.part in ("effects", "controls"):
        return
    if args.part == "report":
        parts = [json.loads((OUT / f"loop_synthetic_{p}.json").read_text()) for p in ("effects", "controls")]
        rows = parts[0]["rows"] + parts[1]["rows"]
        args.workers = max(p["workers"] for p in parts)
        t0 -= sum(p["wall_s"] for p in parts)
        if not all(p.get("complete", True) for p in parts):
            print("warning: a part was cut short; the page reports the runs it finished", flush=True)
            args.incomplete = True
    # the acceptance counts the base design's rows; rows of another pipette design get a section of their own
    designs = [r for r in rows if _design(r) != BASE_PIPETTES]
    rows = [r for r in rows if _design(r) == BASE_PIPETTES]
    eff = [r for r in rows if r["kind"] == "effect"]
    ctl = [r for r in rows if r["kind"] == "control"]
    out = [r for r in rows if r["kind"] == "outside"]
    ok_eff = [r for r in eff if _effect_ok(r)]
    ok_ctl = [r for r in ctl if _control_ok(r)]
    ok_out = [r for r in out if _outside_ok(r)]
    cov = [r for r in eff if "covered" in r]
    refs = [r for r in eff if r.get("fine_fit") and "estimate" in r]
    summary = dict(effects_passed=len(ok_eff), effects_total=len(eff), controls_clean=len(ok_ctl),
                   controls_total=len(ctl), outside_passed=len(ok_out), outside_total=len(out),
                   covered95=sum(bool(r["covered"]) for r in cov), covered999=sum(bool(r.get("covered999")) for r in cov),
                   n_intervals=len(cov), data_resolution=dr, fit_resolution=fr, discretisation=disc,
                   n_times=args.n_times, wall_s=time.perf_counter() - t0, workers=args.workers)
    dtxt = (f"the loop adds its discretisation error, estimated at `{disc}` at the base fit, to the variance, and "
            f"carries the chosen refit to `{disc}` (`run_loop(carry_mode=...)`, docs/loop.md: refitted and profiled "
            f"there, or, for the fMLP-level effect, corrected towards it): the estimates are the carried fit's, the "
            f"`{fr}` refit's in parentheses where the run recorded it" if disc else "no discretisation-error estimate")
    uncarried = [r["effect"] for r in eff if disc and "estimate" in r and "corrected_to" not in r]
    if uncarried:
        dtxt += (f"; the rows of {', '.join(uncarried)} were run before the loop carried its refit and keep their "
                 f"`{fr}` estimate")
    lines = ["# Closed loop on synthetic data with an undeclared effect (generated by validation/loop_synthetic.py)", "",
             f"Data made at resolution `{dr}`, fitted at `{fr}` ({dtxt}); L_p(t) at {args.n_times} times for 40, 80, "
             f"160, 320 Pa (fitted) and 240 Pa (held out), each with R_p = {' and '.join(f'{v:g}' for v in BASE_PIPETTES)} "
             f"µm, σ = 0.05 µm, μ = {MU:g} Pa·s, γ = 27 pN/µm, "
             f"R_cell = 4.25 µm; effect sizes {SYNTHETIC_SIZES}. For lambda_fmlp (an effect across fMLP levels): "
             f"indentation force curves of the three levels of Table 1 (G = 185, 625, 1350 Pa at λ = 1/6 s, "
             f"γ = 31 pN/µm), {INDENT_PER_STROKE} samples per stroke, every fourth held out, σ = 2 % of each level's "
             f"peak force, {INDENT_STEPS} steps per stroke, the moduli fitted per level. "
             f"{summary['wall_s']:.0f} s of wall time (parts summed; a part rerun with --only counts its rerun), "
             f"{args.workers} worker(s) each; each run's own time is in the table." +
             (" **A part was cut short: the runs below are those it finished.**" if getattr(args, "incomplete", False)
              else ""), "",
             "## Acceptance", "",
             f"- Undeclared effect flagged, named first, chosen, χ²/dof after ≤ 1.5 and its parameter inside the 95 % "
             f"interval: **{len(ok_eff)} / {len(eff)}** (intervals: {summary['covered95']} / {len(cov)} hold the "
             f"truth at 95 %, {summary['covered999']} / {len(cov)} at 99.9 %).",
             *([f"- The fine model's own fit of the same data (`--part reference`: the row's own effect fitted at "
                f"`{disc}` with the data's σ, started at the truth, profile interval): its 95 % interval holds the "
                f"truth in {sum(r['fine_fit']['covered'] for r in refs)} / {len(refs)}; the loop's corrected estimate "
                f"lies within it in {sum(r['fine_fit']['lo95'] <= r['estimate'] <= r['fine_fit']['hi95'] for r in refs)}"
                f" / {len(refs)} (a truth outside the fine model's own interval is the noise draw's miss, not "
                f"the loop's)."] if refs else []),
             f"- Control (base-model data): no misfit and no effect in **{len(ok_ctl)} / {len(ctl)}** "
             f"({100 * len(ok_ctl) / max(len(ctl), 1):.0f} %; acceptance ≥ 95 %).",
             f"- Effect outside the library (shear-thickening): misfit reported and no candidate blamed in "
             f"**{len(ok_out)} / {len(out)}**.", "",
             "## Runs", "",
             "| case | truth | seed | flagged | named first | chosen | χ²/dof before → after | held-out RMS σ before → after | "
             "estimate [95 %] | covered | fine model's own fit [95 %] | s |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    lines += [_row_line(r, fr) for r in rows]
    if designs:
        lines += ["", "## Other pipette designs", "",
                  "The same loop on data of other pipette designs (every pressure with each radius listed; 240 Pa "
                  "held out at each). Not counted in the acceptance above. With one pipette of 2 µm a viscous "
                  "nucleus and a plasma film are not told apart (the nucleus row of seed 100 chooses the film, "
                  "the nucleus as good): the reason the base design takes two. By design (the counts of the "
                  "acceptance, on the rows run so far):", ""]
        for dz in dict.fromkeys(_design(r) for r in designs):
            dr_ = [r for r in designs if _design(r) == dz]
            de = [r for r in dr_ if r["kind"] == "effect"]
            dc = [r for r in dr_ if r["kind"] == "control"]
            do = [r for r in dr_ if r["kind"] == "outside"]
            lines.append(f"- {'/'.join(f'{v:g}' for v in dz)} µm: one-effect rows "
                         f"{sum(map(_effect_ok, de))} / {len(de)} ({', '.join(sorted({r['effect'] for r in de}))}); "
                         f"controls clean {sum(map(_control_ok, dc))} / {len(dc)}; outside the library "
                         f"{sum(map(_outside_ok, do))} / {len(do)}.")
        lines += ["",
                  "| case | pipettes (µm) | seed | flagged | named first | chosen | χ²/dof before → after | held-out RMS σ "
                  "before → after | estimate [95 %] | covered | fine model's own fit [95 %] | s |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        lines += [_row_line(r, fr, design=True) for r in designs]
    versions = {}
    for r in rows + designs:
        v = r.get("oracle_version", "not recorded (runs before 0.5.1)")
        versions[v] = versions.get(v, 0) + 1
    lines += ["", "Runs by oracle version: " + ", ".join(f"{v}: {n}" for v, n in sorted(versions.items())) + "."]
    write_outputs("loop_synthetic", dict(summary=summary, runs=rows, other_designs=designs), lines)


def _kept(path, tasks) -> list:
    """The rows of the part file ``path`` that ``tasks`` do not rerun: a row is rerun by a
    task of its effect (None for a control), seed and pipette design."""
    rerun = {(t[1], t[2], t[-1]) for t in tasks}
    rows = json.loads(path.read_text())["rows"]
    return [r for r in rows if (r.get("effect"), r.get("seed"), _design(r)) not in rerun]


def _effect_ok(r) -> bool:
    """A one-effect row passes: flagged, its effect named first and chosen, χ²/dof after ≤ 1.5
    and the truth inside the 95 % interval."""
    return bool(r["flagged"] and r["first"] == r["effect"] and r["chosen"] == r["effect"]
                and r["chi2_dof_after"] <= 1.5 and r.get("covered"))


def _control_ok(r) -> bool:
    """A control (base-model data) is clean: no misfit flagged, no effect chosen."""
    return bool(not r["flagged"] and r["chosen"] is None)


def _outside_ok(r) -> bool:
    """The out-of-library case passes: misfit flagged, no candidate blamed."""
    return bool(r["flagged"] and r["chosen"] is None)


def _row_line(r, fr, design: bool = False) -> str:
    """A row of the page's run tables (``design``: the pipette radii in the second column
    instead of the truth)."""
    est = f"{r['estimate']:.3g} [{r['lo95']:.3g}, {r['hi95']:.3g}]" if "estimate" in r else ""
    if "estimate_uncorrected" in r:
        st = r.get("correction_steps") or []
        how = (f"; {sum(bool(c.get('accepted', True)) for c in st)} of {len(st)} corrected steps accepted"
               f"{'' if r.get('correction_converged') else ', not converged'}" if st
               else "; refitted" if r.get("carry") == "refit" else "; constant offset")
        est += f" (at `{fr}` {r['estimate_uncorrected']:.3g}{how})"
    ff = r.get("fine_fit")
    ref = f"{ff['estimate']:.3g} [{ff['lo95']:.3g}, {ff['hi95']:.3g}]" if ff else ""
    if r["effect"] == "nucleus_rel":
        est += f" ({r.get('nucleus_mesh', 'staircase')} nucleus)"
    close = [v["effect"] for v in r.get("rivals", []) if not v["distinguished"]]
    if close:
        est += f" (as good: {', '.join(close)})"
    second = "/".join(f"{v:g}" for v in _design(r)) if design else (r["truth"] if r["truth"] is not None else "")
    return (f"| {r['kind']} {r['effect'] or ''} | {second} | {r['seed']} | "
            f"{r['flagged']} | {r['first']} | {r['chosen']} | {r['chi2_dof_before']:.3g} → {r['chi2_dof_after']:.3g} | "
            f"{r['heldout_rms_before']:.3g} → {r['heldout_rms_after']:.3g} | {est} | {r.get('covered', '')} | "
            f"{ref} | {r['wall_s']:.0f} |")


if __name__ == "__main__":
    main()
