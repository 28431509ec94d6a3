"""The stepwise loop on synthetic data: new effects alone, two effects at once, and one
joint data set that mixes row kinds (issue 23 acceptance).

    python -m validation.loop_stepwise [--only CASE[,CASE]] [--workers 2] [--report]

Every case makes its data with the oracle at ``default`` resolution (the effects on at the
sizes given below) with Gaussian noise, and the loop fits them at ``coarse`` with the
discretisation error estimated at ``default`` (``run_loop(discretisation="default")``), so the
oracle's own error is part of what the loop lives with. Each case writes
docs/validation/loop_stepwise/<case>.json when it finishes (a stopped campaign resumes at the
cases without one); ``--report`` writes docs/validation/loop_stepwise.md from them.

Cases:

* ``cortex``: aspiration L_p(t) (40–320 Pa fitted, 240 Pa held out, 12 frames each, 0.05 µm)
  of a cell with a dissipative cortex, κ_s/(μ R_cell) = 30;
* ``relaxation_time``: indentation force curves at the three fMLP levels of Table 1, the cells'
  relaxation time e^0.7 = 2.0 times the prior's 1/6 s (prior ln λ ~ N(ln 1/6, 0.05)); the moduli
  fitted per level;
* ``network``: aspiration of a cell with a transient network, G_n/(μ k0) = 1 (k0 = 0.62 s⁻¹,
  α = 0.0026 Pa⁻¹);
* pairs ``shear+dilation``, ``cortex+nucleus``, ``cortex+shear``, ``network+dilation`` (the
  oracle's network does not combine with shear-thinning): aspiration at two pipette radii (2.0
  and 1.5 µm) so that the pair's signatures differ;
* ``joint``: one cell with tension dilation K = 20 seen by five kinds: L_p(t) at 60 and 200 Pa,
  μ_app at 300 Pa, entry thresholds at two pipette radii, a recovery time and two transit
  times.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from validation._report import OUT, commit, write_outputs

MU, R_CELL, GAMMA = 100.0, 4.25e-6, 27e-6
CASE_DIR = OUT / "loop_stepwise"
LAMBDA0 = 1.0 / 6.0


def _has(effect: str) -> bool:
    from inference.loop import LIBRARY

    return any(c.name == effect for c in LIBRARY)


def _effects(truth: dict, mu=MU, R=R_CELL):
    from inference.loop import candidate
    from oracle.effects import Effects

    e = Effects()
    for name, v in truth.items():
        e = candidate(name).effects(v, mu, R, e)
    return e


def _aspiration(truth, seed, radii=(2e-6,), n_times=12, heldout=(240.0,)):
    from inference.loop import synthetic_aspiration

    return synthetic_aspiration(mu=MU, gamma=GAMMA, effects=_effects(truth), resolution="default", heldout=heldout,
                                n_times=n_times, R_p=radii if len(radii) > 1 else radii[0], seed=seed,
                                label="+".join(truth))


def _joint(truth, seed):
    """Five row kinds of one cell (the effects of ``truth``), at default resolution, with
    relative noise 5 % (thresholds, times, μ_app) and 0.05 µm (L_p)."""
    from inference.loop import Forward, Measurements

    rng = np.random.default_rng(seed)
    nan = float("nan")
    rows = {k: [] for k in ("kind", "dP", "R_p", "R_cell", "t", "value", "sigma", "role", "source", "aspect0",
                            "aspect_end", "R_min", "a", "R_cap")}

    def add(kind, value=nan, sigma=nan, role="fit", dP=nan, R_p=nan, t=nan, aspect0=nan, aspect_end=nan,
            R_min=nan, a=nan, R_cap=nan):
        for k, v in dict(kind=kind, dP=dP, R_p=R_p, R_cell=R_CELL, t=t, value=value, sigma=sigma, role=role,
                         source=f"synthetic joint ({'+'.join(truth)}, seed {seed})", aspect0=aspect0,
                         aspect_end=aspect_end, R_min=R_min, a=a, R_cap=R_cap).items():
            rows[k].append(v)

    for dP in (60.0, 200.0):
        for t in (0.5, 1.5, 3.0, 6.0):
            add("Lp", dP=dP, R_p=2e-6, t=t * 100.0 / dP, sigma=0.05)
    add("mu_app", dP=300.0, R_p=2e-6, sigma=0.05)
    for R_p in (2e-6, 1.5e-6):
        add("threshold_dP", R_p=R_p, sigma=0.05)
    add("recovery_s", aspect0=1.5, aspect_end=1.1, sigma=0.05)
    add("transit_s", dP=40.0, R_min=2.5e-6, a=40e-6, R_cap=5.3e-6, sigma=0.05)
    add("transit_s", dP=100.0, R_min=2.5e-6, a=40e-6, R_cap=5.3e-6, sigma=0.05, role="heldout")
    add("Lp", dP=120.0, R_p=2e-6, t=2.0, sigma=0.05, role="heldout")
    d = Measurements.from_rows({k: v for k, v in rows.items()})
    fw = Forward(d, tuple(truth), resolution="default")
    x = np.array([math.log(MU), math.log(GAMMA)] + list(truth.values()))
    pred = fw.predict(x)
    if not np.all(np.isfinite(pred)):
        raise RuntimeError(f"joint data: the truth predicts no value for rows {np.flatnonzero(~np.isfinite(pred))}")
    lg = d.log_scale
    noise = rng.standard_normal(len(d))
    value = np.where(lg, pred * np.exp(0.05 * noise), pred + 0.05 * noise)
    sigma = np.where(lg, 0.05 * value, 0.05)
    note = (f"SYNTHETIC joint data: oracle at default, mu={MU:g} Pa s, gamma={GAMMA:g} N/m, R_cell={R_CELL * 1e6:g} "
            f"um, effects {truth}, noise 5 % (log rows) and 0.05 um (Lp), seed {seed}")
    return Measurements(d.kind, d.dP, d.R_p, d.R_cell, d.t, value, sigma, d.role, d.source, [note], "",
                        d.fmlp, d.aspect0, d.aspect_end, d.R_min, d.a, d.R_cap)


def _relaxation_data(seed):
    from inference.loop import TABLE1_LEVELS, synthetic_indentation
    from oracle.effects import Effects

    return synthetic_indentation(levels=TABLE1_LEVELS, effects=Effects(lambda_scale=math.exp(0.7)),
                                 resolution="default", steps_per_stroke=100, n_per_stroke=8, heldout_every=4,
                                 seed=seed, label="relaxation_time")


def cases() -> dict:
    """case -> (truth {candidate: size}, how the data are made, run_loop keywords)."""
    # the network does not combine with shear-thinning in the oracle: its pair is with dilation
    third = ("network_rel", "dilation_K") if _has("network_rel") else ("film_rel", "shear_b")
    out = {
        "cortex": ({"cortex_rel": 30.0}, "aspiration", {}),
        # carried to default by corrected coarse models (a default refit of three force curves
        # per evaluation is hours), as validation/loop_synthetic.py does for its fMLP-level effect
        "relaxation_time": ({"relaxation_time": 0.7}, "relaxation", dict(G=None, indent_steps=100,
                                                                          carry_mode="correct")),
        "shear+dilation": ({"shear_b": 0.3, "dilation_K": 30.0}, "two_pipettes", {}),
        "cortex+nucleus": ({"cortex_rel": 30.0, "nucleus_rel": 9.0}, "two_pipettes", {}),
        "cortex+shear": ({"cortex_rel": 30.0, "shear_b": 0.3}, "two_pipettes", {}),
        "+".join(n.split("_")[0] for n in third): ({third[0]: 10.0 if third[0] == "film_rel" else 1.0,
                                                     third[1]: 0.3 if third[1] == "shear_b" else 30.0},
                                                    "two_pipettes", {}),
        "joint": ({"dilation_K": 20.0}, "joint", {}),
    }
    if _has("network_rel"):
        out["network"] = ({"network_rel": 1.0}, "aspiration", {})
    return out


def run_case(name: str, workers: int, seed: int = 100) -> dict:
    from inference.data import tension_prior
    from inference.loop import default_prior, run_loop
    from inference.calibrate import DEFAULT_TENSIONS
    from oracle.resources import shipped

    truth, how, kw = cases()[name]
    code = commit()  # the code the case runs with (HEAD may move while it runs)
    t0 = time.perf_counter()
    if how == "aspiration":
        data = _aspiration(truth, seed)
    elif how == "two_pipettes":
        data = _aspiration(truth, seed, radii=(2e-6, 1.5e-6), n_times=8)
    elif how == "relaxation":
        data = _relaxation_data(seed)
    else:
        data = _joint(truth, seed)
    t_data = time.perf_counter() - t0
    tp = tension_prior(shipped(DEFAULT_TENSIONS))
    prior = default_prior(log_gamma=(math.log(tp["median"]), tp["log_sd"]))
    if how == "relaxation":
        prior.gaussian["log_lambda"] = (math.log(LAMBDA0), 0.05)
    print(f"[{name}] {len(data)} rows made in {t_data:.0f} s; looping", flush=True)
    rep = run_loop(data, prior=prior, resolution="coarse", indent_resolution="coarse", discretisation="default",
                   workers=workers, progress=lambda m: print(f"[{name}] {m} ({time.perf_counter() - t0:.0f} s)",
                                                             flush=True), **kw).to_dict()
    found = {e["name"]: e for e in rep["effects"]}
    row = dict(case=name, truth=truth, seed=seed, rows=len(data), kinds=sorted(set(data.kind)),
               outcome=rep["outcome"], verdict=rep["verdict"], flagged=rep["misfit"]["flagged"],
               first=rep["candidates"][0]["effect"] if rep["candidates"] else None,
               effects=rep["effects"], chi2_dof_before=rep["base"]["chi2_dof"], chi2_dof_after=rep["after"]["chi2_dof"],
               heldout_rms_before=(rep["base"]["errors_heldout"] or {}).get("rms_std"),
               heldout_rms_after=(rep["after"]["errors_heldout"] or {}).get("rms_std"),
               stages=[{k: s.get(k) for k in ("step", "model", "chi2_dof", "heldout_rms_sigma", "added", "removed",
                                             "accepted", "chi2_dof_after", "delta_aic", "delta_aic_se",
                                             "log_bayes_factor")} for s in rep["stages"]],
               rivals=rep["rivals"], not_identified=rep["not_identified"], n_fe=rep["n_fe"],
               wall_s=time.perf_counter() - t0, data_s=t_data, workers=workers)
    row["code"] = code
    row["all_found"] = set(found) == set(truth)
    row["truth_inside"] = {n: bool(found[n]["ci95"] and found[n]["ci95"][0] <= v <= found[n]["ci95"][1])
                           for n, v in truth.items() if n in found}
    row["ok"] = bool(row["flagged"] and row["all_found"] and all(row["truth_inside"].values())
                     and row["chi2_dof_after"] <= 1.5)
    CASE_DIR.mkdir(parents=True, exist_ok=True)
    tmp = CASE_DIR / f".{name}.json.tmp"
    tmp.write_text(json.dumps(row, indent=1, default=float))
    tmp.replace(CASE_DIR / f"{name}.json")
    print(f"[{name}] {rep['verdict']} ({row['wall_s']:.0f} s)", flush=True)
    return row


def _stage_text(s: dict) -> str:
    """One stage of a case as the page lists it: the model and its χ²/dof, then the step
    (an effect or a pair added, an effect dropped, or one exchanged for another)."""
    head = f"[{' + '.join(s['model']) or 'base'}] {s['chi2_dof']:.3g}"
    step = s.get("step") or "forward"
    if step in ("forward", "pair") and not s["added"]:
        return head
    what = {"forward": f" + {s['added']}", "pair": f" + {s['added']} (pair step)",
            "drop": f" − {s.get('removed')}", "exchange": f" {s.get('removed')} → {s['added']}"}[step]
    if step in ("drop", "exchange", "pair") and s.get("accepted") is False:
        what += " not taken"
    return (head + what + f" → {s['chi2_dof_after']:.3g} (ΔAIC {s['delta_aic']:.1f} ± {s['delta_aic_se']:.1f}, "
            f"log BF {s['log_bayes_factor']:.1f})")


def report() -> None:
    rows = [json.loads(p.read_text()) for p in sorted(CASE_DIR.glob("*.json"))]
    lines = ["# The stepwise loop on synthetic data (generated by validation/loop_stepwise.py)", "",
             "Data made by the oracle at `default` with the effects on; the loop fits at `coarse` with the "
             "discretisation error estimated at `default` (its variance added, `run_loop(discretisation=...)`), "
             "up to 3 effects, 2 refits per stage. A case passes when the misfit is flagged, the final model holds "
             "exactly the true effects, each truth lies in its 95 % joint profile interval, and χ²/dof ≤ 1.5.", "",
             "| case | kinds | truth | outcome | final effects, value [95 % profile] | χ²/dof before → after | "
             "held-out RMS σ before → after | FE runs | wall (s) | pass |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        eff = "; ".join(f"{e['name']} {e['value']:.3g} " + ("[not determined]" if e["ci95"] is None else
                                                          f"[{e['ci95'][0]:.3g}, {e['ci95'][1]:.3g}]")
                        for e in r["effects"]) or "—"
        h0, h1 = r["heldout_rms_before"], r["heldout_rms_after"]
        held = f"{h0:.3g} → {h1:.3g}" if h0 is not None and h1 is not None else "—"
        lines.append(f"| {r['case']} | {', '.join(r['kinds'])} | {r['truth']} | {r['outcome']} | {eff} | "
                     f"{r['chi2_dof_before']:.3g} → {r['chi2_dof_after']:.3g} | {held} | {r['n_fe']} | "
                     f"{r['wall_s']:.0f} | {'yes' if r['ok'] else 'no'} |")
    lines += ["", "Stages (model before the step: χ²/dof, the step (+ an effect added, − an effect dropped, "
              "a → b an exchange), χ²/dof after, ΔAIC ± se and log Bayes factor, positive for the new model; "
              "docs/loop.md):", ""]
    for r in rows:
        st = "; ".join(_stage_text(s) for s in r["stages"])
        lines.append(f"- {r['case']}: {st}. Verdict: {r['verdict']}"
                     + (f" (code: {r['code']})" if r.get("code") else ""))
    missing = sorted(set(cases()) - {r["case"] for r in rows})
    if missing:
        lines += ["", f"Not run yet: {', '.join(missing)}."]
    lines.append("")
    write_outputs("loop_stepwise", dict(rows=rows, missing=missing), lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", default="", help="comma-separated cases (default: those without a result)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--report", action="store_true", help="only write the page from the finished cases")
    args = ap.parse_args()
    if not args.report:
        todo = [c for c in args.only.split(",") if c] or [c for c in cases() if not (CASE_DIR / f"{c}.json").exists()]
        for c in todo:
            run_case(c, args.workers)
    report()


if __name__ == "__main__":
    main()
