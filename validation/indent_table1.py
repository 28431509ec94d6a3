"""Indentation against the paper's Table 1 (issue: FE oracle II).

Runs the indentation protocol (Bathe et al. 2002 after Worthen et al. 1989; docs/oracle.md) for the three fitted parameter sets of
Table 1 at default resolution, plus mesh (fine) and time-step (dt/2) refinement for the
stiffest set; reports the stiffness (slope of F against depth over the loading stroke)
and its sensitivity to the fit window, the hysteresis and the peak force; writes
docs/validation/indent_table1.{md,json,png}.

The oracle's default law is the corotational (Jaumann) Maxwell law, the incremental form of
the paper's updated-Lagrangian Hencky formulation; ``--rate upper`` runs the
upper-convected law (the default of oracle <= 0.4) into indent_table1_upper.*. The default
page lists the upper-convected stiffness next to its own when that page exists.

    python -m validation.indent_table1 [--rate corotational|upper] [--check]

``--check`` reruns the three Table 1 sets and compares their stiffness, hysteresis and peak
force with the committed JSON (relative 1e-10: the same oracle on the same machine and
library versions gives the same numbers); writes nothing, exits 1 on a difference.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from oracle.experiments.indent import IndentProtocol, indent_resolution, loading_slope, run_indent  # noqa: E402
from oracle.materials import DEFAULT_RATE, RATES  # noqa: E402

from validation._report import line_figure, write_outputs  # noqa: E402

ROWS = [("0", 185.0, 30.8, 0.540), ("1e-9", 625.0, 104.0, 1.65), ("1e-6", 1350.0, 225.0, 3.48)]
GAMMA = 31e-6
WINDOWS = [(0.0, 1.5), (0.25, 1.5), (0.5, 1.5), (0.75, 1.5), (0.2, 1.0), (0.0, 0.5)]


def slope(r, lo, hi):
    d = r.depth * 1e6
    F = r.force * 1e9
    load = r.t <= r.protocol.t_turn * (1 + 1e-9)
    w = load & (d >= lo - 1e-9) & (d <= hi + 1e-9)
    return loading_slope(d[w], F[w])


def refinement_variants():
    """(name, resolution, steps per stroke) of the refinement study of the stiffest set."""
    def res(h_factor=1.0, cfl=None, **kw):
        r = indent_resolution("default")
        r.name = "study"
        r.h *= h_factor
        r.curvature_resolution *= h_factor
        if cfl is not None:
            r.cfl = cfl
        for k, v in kw.items():
            setattr(r, k, v)
        return r

    return (("fine preset (h/2, step bound /2)", indent_resolution("fine"), 300),
            ("h/2, same step bound", res(0.5), 300),
            ("h/4, same step bound", res(0.25), 300),
            ("dt/2", indent_resolution("default"), 600),
            ("indenter zone only (contact edge h/8, min h/10)", res(contact_factor=0.125, h_min_factor=0.1), 300))


def convergence(base, k):
    """Observed order and Richardson estimate from the default, h/2 and h/4 stiffnesses."""
    k2, k4 = k["h/2, same step bound"], k["h/4, same step bound"]
    d1, d2 = k2 - base, k4 - k2
    order = float(np.log2(abs(d1 / d2))) if d2 != 0 else float("inf")
    extrap = k4 + d2 / (2**order - 1) if np.isfinite(order) and order > 0 else k4
    return dict(d1=d1 / base, d2=d2 / base, order=order, extrapolated=float(extrap), default_error=base / extrap - 1,
                h2_error=k2 / extrap - 1, dt2=k["dt/2"] / base - 1,
                corner=k["indenter zone only (contact edge h/8, min h/10)"] / base - 1)


STEP_SCAN = (200, 300, 450, 600, 900)  # steps per stroke of the reproducibility scan


def step_scan(rate):
    """The stiffest set at default resolution over several step bounds: its spread is the
    mesh-to-mesh (re-mesh) scatter of a default run, since the step bound changes when each
    re-mesh falls, and its trend the time-step error."""
    _, G, mu, _ = ROWS[2]
    rows = []
    for sps in STEP_SCAN:
        n = [0]

        def count(st, r, log):
            n[0] += st.mesh.t is not r.mesh.t

        r = run_indent(IndentProtocol(G, mu, GAMMA), "default", steps_per_stroke=sps, on_step=count,
                       objective_rate=rate)
        rows.append(dict(steps_per_stroke=sps, stiffness=r.summary()["stiffness_nN_per_um"], steps=r.steps,
                         remeshes=n[0], wall_s=r.wall_s))
        print("step scan", sps, rows[-1]["stiffness"], n[0], flush=True)
    return rows


def force_at(r, depth_um):
    """Loading-branch force (nN) at a depth (µm)."""
    load = r.t <= r.protocol.t_turn * (1 + 1e-12)
    return float(np.interp(depth_um * 1e-6, r.depth[load], r.force[load]) * 1e9)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rate", default=DEFAULT_RATE, choices=RATES)
    ap.add_argument("--render", action="store_true", help="rewrite the page from its JSON, without running")
    ap.add_argument("--step-scan-only", action="store_true",
                    help="rerun only the step-bound scan, keep the rest of the JSON, and rewrite the page")
    ap.add_argument("--check", action="store_true",
                    help="rerun the three sets and compare with the committed JSON to 1e-10; write nothing")
    args = ap.parse_args()
    rate = args.rate
    stem = "indent_table1" if rate == DEFAULT_RATE else f"indent_table1_{rate}"
    if args.check:
        return check(json.loads((ROOT / "docs" / "validation" / f"{stem}.json").read_text()), rate)
    upper = {}
    upper_page = ROOT / "docs" / "validation" / "indent_table1_upper.json"
    if rate != "upper" and upper_page.exists():
        upper = {r["fmlp_M"]: r["stiffness"] for r in json.loads(upper_page.read_text())["rows"]}
    if args.render or args.step_scan_only:
        out = json.loads((ROOT / "docs" / "validation" / f"{stem}.json").read_text())
        if args.step_scan_only:
            out["step_scan"] = step_scan(rate)
    else:
        out = compute(rate)
    render(out, rate, stem, upper)


def check(committed: dict, rate: str, rtol: float = 1e-10) -> int:
    """Rerun the Table 1 sets; 0 when every stiffness, hysteresis and peak force equals the
    committed one to ``rtol``, else 1 (each difference printed)."""
    bad = 0
    for row in committed["rows"]:
        s = run_indent(IndentProtocol(row["G_Pa"], row["mu_Pa_s"], GAMMA), "default", objective_rate=rate).summary()
        for key, new in (("stiffness", s["stiffness_nN_per_um"]), ("hysteresis_nN_um", s["hysteresis"]),
                         ("peak_force_nN", s["peak_force_nN"])):
            rel = abs(new / row[key] - 1)
            bad += rel > rtol
            print(f"{row['fmlp_M']} M {key}: committed {row[key]!r}, now {new!r}, rel. diff {rel:.2e}"
                  f"{'' if rel <= rtol else '  DIFFERS'}", flush=True)
    print("identical to 1e-10" if not bad else f"{bad} numbers differ")
    return int(bad > 0)


def compute(rate):
    out = dict(gamma_N_per_m=GAMMA, objective_rate=rate, rows=[], refinement=[])
    runs = {}
    for fmlp, G, mu, paper in ROWS:
        r = run_indent(IndentProtocol(G, mu, GAMMA), "default", objective_rate=rate)
        runs[fmlp] = r
        s = r.summary()
        out["rows"].append(dict(fmlp_M=fmlp, G_Pa=G, mu_Pa_s=mu, paper_stiffness=paper, status=r.status,
                                stiffness=s["stiffness_nN_per_um"], rel_err=s["stiffness_nN_per_um"] / paper - 1,
                                windows={f"{lo}-{hi}": slope(r, lo, hi) for lo, hi in WINDOWS},
                                hysteresis_nN_um=s["hysteresis"], peak_force_nN=s["peak_force_nN"], steps=r.steps,
                                wall_s=r.wall_s, volume_drift=r.volume_drift,
                                depth_um=s["depth"], force_nN=s["force_nN"], t_s=s["t"]))
        print(fmlp, s["stiffness_nN_per_um"], paper, flush=True)
    _, G, mu, paper = ROWS[2]
    base = out["rows"][2]["stiffness"]
    for name, res, sps in refinement_variants():
        r = run_indent(IndentProtocol(G, mu, GAMMA), res, steps_per_stroke=sps, objective_rate=rate)
        k = r.summary()["stiffness_nN_per_um"]
        row = dict(variant=name, stiffness=k, change=k / base - 1, steps=r.steps, wall_s=r.wall_s)
        if name == "h/2, same step bound":  # where along the loading stroke the force changes
            row["force_change_at_depth_um"] = {d: force_at(r, d) / force_at(runs[ROWS[2][0]], d) - 1
                                               for d in (0.25, 0.5, 0.75, 1.0, 1.25)}
        out["refinement"].append(row)
        print(name, k, flush=True)
    out["convergence"] = convergence(base, {r["variant"]: r["stiffness"] for r in out["refinement"]})
    out["convergence"]["force_change"] = next(r["force_change_at_depth_um"] for r in out["refinement"]
                                              if "force_change_at_depth_um" in r)
    out["step_scan"] = step_scan(rate)
    return out


def render(out, rate, stem, upper):
    G, mu = ROWS[2][1], ROWS[2][2]
    base = out["rows"][2]["stiffness"]
    law = "upper-convected" if rate == "upper" else "corotational (Jaumann; the paper's updated-Lagrangian Hencky)"
    L = ["# Indentation against Table 1 (generated by validation/indent_table1.py"
         + ("" if rate == DEFAULT_RATE else f" --rate {rate}") + ")", "",
         "Protocol of Bathe et al. 2002 (R_cell 4 µm, flat punch 1 µm with 0.15 µm corner, 5.1 µm/s to 1.5 µm and back), "
         f"γ = {GAMMA * 1e6:g} pN/µm, {law} Maxwell cell, default resolution. Stiffness = least-squares slope "
         "of F against depth over the whole loading stroke (0–1.5 µm), the squared residual integrated over depth "
         "(`loading_slope`, oracle ≥ 0.6.1); the paper gives no window, the table below "
         "shows what other windows give. Acceptance: within 10% of the paper's stiffness.", "",
         "| fMLP (M) | G (Pa) | μ (Pa·s) | stiffness (nN/µm) | paper | error | hysteresis (nN·µm) | peak F (nN) | steps | wall (s) |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for r in out["rows"]:
        L.append(f"| {r['fmlp_M']} | {r['G_Pa']:g} | {r['mu_Pa_s']:g} | {r['stiffness']:.3f} | {r['paper_stiffness']} | "
                 f"{100 * r['rel_err']:+.1f}% | {r['hysteresis_nN_um']:.3f} | {r['peak_force_nN']:.3f} | {r['steps']} | "
                 f"{r['wall_s']:.0f} |")
    L += ["", "Slope (nN/µm) for other fit windows (depth in µm):", "",
          "| fMLP (M) | " + " | ".join(f"{lo}–{hi}" for lo, hi in WINDOWS) + " | paper |",
          "|---|" + "---|" * (len(WINDOWS) + 1)]
    for r in out["rows"]:
        L.append(f"| {r['fmlp_M']} | " + " | ".join(f"{r['windows'][f'{lo}-{hi}']:.3f}" for lo, hi in WINDOWS)
                 + f" | {r['paper_stiffness']} |")
    L += ["", f"Refinement for G = {G:g} Pa, μ = {mu:g} Pa·s (default {base:.4f} nN/µm). h is every length of the "
          "mesh (free-surface edge, curvature bound, contact zone, interior); the step bound is the CFL number "
          "(node displacement per step over the local edge), so the fine preset, which also halves it, refines "
          "the step with the mesh:", "",
          "| variant | stiffness | change | steps | wall (s) |", "|---|---|---|---|---|"]
    for r in out["refinement"]:
        L.append(f"| {r['variant']} | {r['stiffness']:.4f} | {100 * r['change']:+.2f}% | {r['steps']} | {r['wall_s']:.0f} |")
    c = out["convergence"]
    asymptotic = 0.5 <= c["order"] <= 4.0
    L += ["", f"Mesh convergence (same step bound): the changes h → h/2 → h/4 are {100 * c['d1']:+.2f} % and "
          f"{100 * c['d2']:+.2f} % of the default, an observed order {c['order']:.2f}" +
          (f"; the Richardson estimate of the mesh-converged stiffness is {c['extrapolated']:.4f} nN/µm, so the default "
           f"resolution is {100 * c['default_error']:+.2f} % off it and h/2 {100 * c['h2_error']:+.2f} %."
           if asymptotic else ": the three levels are not in the asymptotic range, so no Richardson estimate is "
           "given."),
          "", f"Acceptance (h/2 and dt/2 each change the stiffness by ≤ 0.3 %): h/2 {100 * abs(c['d1']):.3f} %, dt/2 "
          f"{100 * abs(c['dt2']):.3f} %: {'PASS' if max(abs(c['d1']), abs(c['dt2'])) <= 0.003 else 'FAIL'}. The "
          f"refinement next to the indenter alone (contact edge h/8, smallest edge h/10) moves the stiffness "
          f"{100 * c['corner']:+.2f} % (force change at h/2 along the loading stroke: " +
          ", ".join(f"{100 * v:+.2f} % at {float(d):g} µm" for d, v in c["force_change"].items()) + ").",
          ""]
    scan = out.get("step_scan")
    if scan:
        k = np.array([r["stiffness"] for r in scan])
        L += ["Reproducibility of a default run: the stiffest set over several step bounds (steps per stroke). "
              "Where the re-meshes fall, and which step each surface node reaches the punch in, moves with the "
              "step, so the spread of this scan is the mesh-to-mesh and contact-to-contact scatter of one default "
              "run and its trend the time-step error (the transfer itself carries a homogeneous stress exactly: "
              "remesh_transfer.md):", "",
              "| steps per stroke | stiffness (nN/µm) | re-meshes | wall (s) |", "|---|---|---|---|"]
        for r in scan:
            L.append(f"| {r['steps_per_stroke']} | {r['stiffness']:.4f} | {r['remeshes']} | {r['wall_s']:.0f} |")
        mean, sd = float(k.mean()), float(k.std(ddof=1))
        h2 = next(r["stiffness"] for r in out["refinement"] if r["variant"] == "h/2, same step bound")
        slope = float(np.polyfit([1.0 / r["steps_per_stroke"] for r in scan], k, 1)[0]) / 300.0
        L += ["", f"Mean {mean:.4f} nN/µm, sd {100 * sd / mean:.2f} %, range {100 * (k.max() - k.min()) / mean:.2f} %; "
              f"a straight line in the step (1/steps) gives {100 * slope / mean:+.2f} % from dt to 0 at 300 steps per "
              f"stroke. Against the mean, h/2 changes the stiffness by {100 * (h2 / mean - 1):+.2f} %. Acceptance "
              f"(sd ≤ 0.05 %): {'PASS' if sd / mean <= 5e-4 else 'FAIL'}. The same scan with backward Euler and every "
              "edge splined is in time_scheme.md (sd 0.51 %)."]
    if upper:
        L += ["", "Against the upper-convected law (indent_table1_upper.md):", "",
              "| fMLP (M) | corotational | upper-convected | ratio |", "|---|---|---|---|"]
        for r in out["rows"]:
            u = upper.get(r["fmlp_M"])
            if u:
                r["stiffness_upper_convected"] = u
                L.append(f"| {r['fmlp_M']} | {r['stiffness']:.3f} | {u:.3f} | {r['stiffness'] / u:.3f} |")
    write_outputs(stem, out, L)
    line_figure(stem, [(r["depth_um"], r["force_nN"], f"fMLP {r['fmlp_M']} M: G={r['G_Pa']:g} Pa, "
                                   f"μ={r['mu_Pa_s']:g} Pa·s") for r in out["rows"]],
                "indentation depth (µm)", "force (nN)", title="Indentation, Table 1 parameter sets (FE, default)")


if __name__ == "__main__":
    raise SystemExit(main())
