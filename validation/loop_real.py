"""The real closed loop: the measured joint data set (data/measured/neutrophil_joint.csv)
through the stepwise loop with every effect of the library.

    python -m validation.loop_real [--workers 2] [--resolution coarse] [--from-json]

1. The paper's Maxwell cell as calibrated on Table 1 (docs/validation/calibration_real.json,
   paper model, 0 M fMLP: G, μ = G λ with λ = 1/6 s, γ = 31 pN/µm) predicts every row (FE).
2. The loop with the settings of ``transit loop --data data/measured/neutrophil_joint.csv``
   (its defaults: the liquid-drop base cell, G = ∞; γ's prior from the literature tensions;
   fits at ``coarse``; up to three effects; the ``hochmuth`` laboratory group's viscosity
   factor as a stated random effect, N(0, 0.5) on its log; four refits a stage): every stage's χ²/dof and held-out
   RMS, the error per source before and after each stage, the final parameters beside the
   literature values, the held-out predictions.

Outputs: docs/validation/loop_real.{md,json}, loop_real.png (residuals per source and stage),
docs/validation/loop_real/report.{md,json} (the loop's own report).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from validation._report import OUT, write_outputs

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data" / "measured" / "neutrophil_joint.csv"
TENSIONS = ROOT / "data" / "measured" / "cortical_tension.csv"

# Independent literature values to set beside the fitted parameters: (parameter, value, what, source).
LITERATURE = (
    ("mu", "105 Pa·s", "Newtonian fit of 0.5–2 kPa whole-cell aspiration, room temperature",
     "Hochmuth & Needham 1990, Biorheology 27:817 (abstract)"),
    ("mu", "≈ 100 Pa·s (1000 poise) at low shear", "interior viscosity of an FE fit of aspiration at eight "
     "pipette × pressure combinations", "Drury & Dembo 2001, Biophys. J. 81:3166 (abstract)"),
    ("mu", "30.8 Pa·s", "G λ with G = 185 Pa and the assumed λ = 1/6 s", "Bathe et al. 2002, Biophys. J. 83:1917"),
    ("mu", "60 Pa·s", "zero-deformation viscosity from small-deformation aspiration", "Hochmuth et al. 1993, "
     "Biophys. J. 64:1596 (abstract)"),
    ("gamma", "27 pN/µm", "cortical tension", "Tsai, Frank & Waugh 1993, Biophys. J. 65:2078 (abstract)"),
    ("gamma", "35 pN/µm", "persistent cortical tension", "Evans & Yeung 1989, Biophys. J. 56:151 (abstract)"),
    ("gamma", "24 pN/µm", "cortical tension", "Hochmuth et al. 1993, Biophys. J. 64:1596 (abstract)"),
    ("shear_b", "0.52", "power-law index of μ(γ̇) (attributed to Tsai et al. 1993; not in its stored abstract)",
     "Tsai, Frank & Waugh 1993"),
    ("shear_b_lab", "b ≈ 0 in the Hochmuth laboratory (entry \"highly linear\" over 200–1500 Pa; 150 → 100 Pa·s "
     "over 0 → 2 kPa) against Tsai's 0.52", "difference of the power-law index between laboratory groups",
     "J. Biomech. Eng. 1990 112:277 and Hochmuth & Needham 1990 (abstracts)"),
    ("cortex_rel", "≈ 0.1 N·s/m, i.e. κ_s/(μ R_cell) ≈ 0.1/(100 × 4.25e-6) ≈ 235", "cortical (surface "
     "dilatation) viscosity at low shear", "Drury & Dembo 2001 (abstract)"),
    ("network_rel", "G_n ≈ 28 ± 7 Pa, k0 ≈ 0.62 s⁻¹: G_n/(μ k0) ≈ 1.4 at μ = 32 Pa·s", "transient network "
     "(a pipette study; authors not identified)", "lead in the issue text, unverified"),
    ("relaxation_time", "λ = 1/6 s", "assumed by the paper (not determined by a stiffness)", "Bathe et al. 2002"),
    ("mu_lab_hochmuth", "2× between 23 and 37 °C", "temperature dependence of neutrophil viscosity "
     "(the size of a laboratory/temperature factor)", "Evans & Yeung 1989 (abstract)"),
    ("mu_lab_worthen", "2× between 23 and 37 °C", "temperature dependence of neutrophil viscosity "
     "(the size of a laboratory/temperature factor)", "Evans & Yeung 1989 (abstract)"),
)


def _paper_cell(data, resolution):
    """Predictions of every row by the paper's calibrated Maxwell cell (no fitted parameter)."""
    from inference.loop import Forward

    d = json.loads((OUT / "calibration_real.json").read_text())["paper"]["levels"][0]
    G, mu, gamma = d["G_Pa"]["median"], d["mu_Pa_s"]["median"], d["gamma_pN_per_um"]["median"] * 1e-6
    fwd = Forward(data, (), G=G, resolution=resolution, indent_resolution=resolution)
    x = np.array([math.log(mu), math.log(gamma)] + [0.0] * (len(fwd.names) - 2))
    pred = fwd.predict(x)
    return dict(G_Pa=G, mu_Pa_s=mu, gamma=gamma, pred=[float(v) for v in pred],
                source="docs/validation/calibration_real.json (paper model, 0 M fMLP)")


def _rms(r):
    r = np.where(np.isfinite(r), r, 1e3)
    return float(np.sqrt(np.mean(r**2))) if len(r) else float("nan")


def _short(src: str) -> str:
    return src.split("(")[0].strip()


def per_source(data, pred) -> dict:
    """RMS standardised residual of each source's rows (fitted and held-out together)."""
    r = data.standardise(np.asarray(pred, float))
    out = {}
    for s in dict.fromkeys(_short(x) for x in data.source):
        m = np.array([_short(x) == s for x in data.source])
        out[s] = _rms(r[m])
    return out


def run(resolution: str, workers: int) -> dict:
    from inference.data import tension_prior
    from inference.loop import default_prior, read_measurements, run_loop, write_report

    t0 = time.perf_counter()
    data = read_measurements(DATA)
    data.path = str(DATA.relative_to(ROOT))  # the report names the file as the repository does
    print("paper cell ...", flush=True)
    paper = _paper_cell(data, resolution)
    tp = tension_prior(TENSIONS)
    prior = default_prior(log_gamma=(math.log(tp["median"]), tp["log_sd"]))
    rep = run_loop(data, G=math.inf, prior=prior, resolution=resolution, indent_resolution=resolution,
                   max_effects=3, max_refits=4, workers=workers,
                   progress=lambda m: print(f"[loop] {m} ({time.perf_counter() - t0:.0f} s)", flush=True)).to_dict()
    write_report(rep, data, OUT / "loop_real")
    return dict(resolution=resolution, workers=workers, wall_s=time.perf_counter() - t0, paper_cell=paper, loop=rep,
                data=str(DATA.relative_to(ROOT)))


def from_report(resolution: str, workers: int, wall_s: float) -> dict:
    """The run's record rebuilt from the loop's own report (written by :func:`run` before the
    page): the paper cell's predictions made again (FE), the loop's wall time as measured,
    and the loop's report.md and figure written again from its report.json."""
    from inference.loop import read_measurements, write_report

    data = read_measurements(DATA)
    data.path = str(DATA.relative_to(ROOT))
    rep = json.loads((OUT / "loop_real" / "report.json").read_text())
    write_report(rep, data, OUT / "loop_real")
    return dict(resolution=resolution, workers=workers, wall_s=wall_s, paper_cell=_paper_cell(data, resolution),
                loop=rep, data=str(DATA.relative_to(ROOT)))


def _stage_preds(rep):
    """(label, predictions) of the base model, then after each stage's added effect."""
    out = [("base", rep["base"]["pred"])]
    model = []
    for st in rep["stages"]:
        if st.get("added") and st.get("pred_after") is not None:
            model.append(st["added"])
            out.append(("+ " + " + ".join(model), st["pred_after"]))
    if rep.get("after") and rep["after"].get("pred") is not None and rep.get("chosen"):
        out.append(("final (profiled)", rep["after"]["pred"]))
    return out


def page(res: dict) -> list[str]:
    from inference.loop import read_measurements

    data = read_measurements(DATA)
    rep, paper = res["loop"], res["paper_cell"]
    held = data.role == "heldout"
    L = ["# The real closed loop: measured neutrophil data from four kinds of experiment "
         "(generated by validation/loop_real.py)", "",
         f"Data `{res['data']}` ({len(data)} rows: {int((~held).sum())} fitted, {int(held.sum())} held out; sources, "
         "definitions, σ and every assumption in the file and in `data/measured/README.md`). Settings: those of "
         "`transit loop --data data/measured/neutrophil_joint.csv --out DIR` (its defaults): liquid-drop base cell "
         f"(G = ∞), fits at `{res['resolution']}`, γ's prior from `data/measured/cortical_tension.csv`, up to three "
         f"effects, four refits a stage, the viscosity factor of each laboratory group but the first "
         f"({', '.join('`' + g + '`' for g in dict.fromkeys(data.lab) if g)}) N(0, 0.5) on its log. Wall {res['wall_s']:.0f} s on "
         f"{res['workers']} worker(s); {rep.get('n_fe', 0)} FE runs.", "",
         f"**Outcome: {rep['outcome']}.** {rep['verdict']}", "",
         "## The rows and every model's prediction", ""]
    preds = [("paper's Maxwell cell", paper["pred"])] + _stage_preds(rep)
    L += ["| kind | conditions | measured ± σ | role | source | " + " | ".join(p[0] for p in preds) + " |",
          "|---|---|---|---|---|" + "---|" * len(preds)]
    for i in range(len(data)):
        cond = {"mu_app": f"ΔP {data.dP[i]:g} Pa, R_p {data.R_p[i] * 1e6:g} µm",
                "threshold_dP": f"R_p {data.R_p[i] * 1e6:g} µm", "stiffness": f"R_cell {data.R_cell[i] * 1e6:g} µm",
                "recovery_s": f"aspect {data.aspect0[i]:g} → {data.aspect_end[i]:g}",
                "recovery_Tmu": f"aspect {data.aspect0[i]:g} → {data.aspect_end[i]:g} (µm/s)"}.get(data.kind[i], "")
        cells = " | ".join(f"{p[1][i]:.3g}" for p in preds)
        L.append(f"| {data.kind[i]} | {cond} | {data.value[i]:g} ± {data.sigma[i]:g} | {data.role[i]} | "
                 f"{_short(data.source[i])}{' [' + data.lab[i] + ']' if data.lab[i] else ''} | {cells} |")
    L += ["", f"The paper's cell: G = {paper['G_Pa']:.4g} Pa, μ = {paper['mu_Pa_s']:.4g} Pa·s, "
          f"γ = {paper['gamma'] * 1e6:.3g} pN/µm ({paper['source']}), nothing fitted here.", "",
          "## Stages", "",
          "| stage | model | χ²/dof | held-out RMS (σ) | added | χ²/dof after | held-out RMS after | ΔAIC ± se | "
          "log BF |", "|---|---|---|---|---|---|---|---|---|"]
    for k, st in enumerate(rep["stages"]):
        f = lambda v: "—" if v is None else f"{v:.3g}"  # noqa: E731
        aic = f"{st['delta_aic']:.1f} ± {st['delta_aic_se']:.1f}" if st.get("added") else "—"
        step = st.get("step", "forward")
        added = (st.get("added") or "—") + ("" if step == "forward" else f" ({step}{'' if st.get('accepted', True) else ', not taken'})")
        L.append(f"| {k + 1} | {' + '.join(st['model']) or 'base'} | {st['chi2_dof']:.3g} | {f(st['heldout_rms_sigma'])} | "
                 f"{added} | {f(st.get('chi2_dof_after'))} | {f(st.get('heldout_rms_sigma_after'))} | "
                 f"{aic} | {f(st.get('log_bayes_factor'))} |")
    L += ["", "Candidate scores per stage (score test at the stage's model; `n.i.` = not identified by these rows):", ""]
    for k, st in enumerate(rep["stages"]):
        if "scores" not in st:  # a pair step: the pairs it refitted
            L.append(f"- stage {k + 1} ({st.get('step', 'pair')}): " + ", ".join(
                f"{n} χ²/dof {v['chi2_dof']:.3g}{' (explains)' if v.get('explains') else ''}"
                for n, v in (st.get("pairs") or {}).items()))
            continue
        sc = ", ".join(f"{n} {v['score']:.3g}{' n.i.' if not v.get('identified', True) else ''}"
                       for n, v in sorted(st["scores"].items(), key=lambda kv: -kv[1]["score"]))
        L.append(f"- stage {k + 1}: {sc}")
    L += ["", "## Error per source (RMS of (prediction − measurement)/σ over the source's rows)", ""]
    srcs = list(dict.fromkeys(_short(x) for x in data.source))
    L += ["| model | " + " | ".join(srcs) + " | fitted χ²/dof | held-out RMS (σ) |",
          "|---|" + "---|" * (len(srcs) + 2)]
    for name, pr in preds:
        ps = per_source(data, pr)
        r = data.standardise(np.asarray(pr, float))
        dof = max(int((~held).sum()) - 1, 1)
        L.append(f"| {name} | " + " | ".join(f"{ps[s]:.2g}" for s in srcs) +
                 f" | {np.sum(np.where(np.isfinite(r[~held]), r[~held], 1e3) ** 2) / dof:.3g}"
                 f"{' (dof ' + str(dof) + ', indicative)' if name == preds[0][0] else ''} | {_rms(r[held]):.3g} |")
    L += ["", "(The stage rows' fitted χ²/dof here divide by rows − 1; the loop's own χ²/dof, in the stage table, "
          "divides by rows − fitted parameters.)", "",
          "## The final model's parameters beside the literature", "",
          "| parameter | fitted [95 %] | literature | what | source |", "|---|---|---|---|---|"]
    params = rep["after"]["params"] if rep.get("chosen") else rep["base"]["params"]
    fitted = {n: v for n, v in params.items()}
    for e in rep.get("effects", []):
        lo, hi = e["ci95"] if e["ci95"] is not None else (math.nan, math.nan)  # None: profile open at both bounds
        fitted[e["name"]] = dict(median=e["value"], lo95=lo, hi95=hi)
    for n, v in fitted.items():
        scale = 1e6 if n == "gamma" else 1.0
        unit = {"gamma": " pN/µm", "mu": " Pa·s"}.get(n, "")
        val = (f"{v['median'] * scale:.3g} [{v['lo95'] * scale:.3g}, {v['hi95'] * scale:.3g}]{unit}"
               if math.isfinite(v["lo95"]) else f"{v['median'] * scale:.3g}{unit} (not determined: profile open at both bounds)")
        lits = [x for x in LITERATURE if x[0] == n]
        if not lits:
            L.append(f"| {n} | {val} | — | no independent value | |")
        for j, (_, lv, what, src) in enumerate(lits):
            L.append(f"| {n if j == 0 else ''} | {val if j == 0 else ''} | {lv} | {what} | {src} |")
    L += _lab_factors(data, fitted)
    L += _floor(data, rep, preds[-1][1])
    L += ["", "## Held-out predictions (the final model, fitted without these rows)", "",
          "| row | measured ± σ | predicted | (pred − meas)/σ |", "|---|---|---|---|"]
    fin = preds[-1][1]
    r = data.standardise(np.asarray(fin, float))
    for i in np.flatnonzero(held):
        L.append(f"| {data.kind[i]}, {_short(data.source[i])} | {data.value[i]:g} ± {data.sigma[i]:g} | {fin[i]:.3g} | "
                 f"{r[i]:+.2f} |")
    L += ["", f"Held-out RMS {_rms(r[held]):.3g} σ (acceptance: ≤ 1.5 σ, each within 2 σ).", "",
          "![standardised residuals per source and stage](loop_real.png)", "",
          "Full loop report: `docs/validation/loop_real/report.md`."]
    return L


def _floor(data, rep: dict, pred) -> list[str]:
    """The page's paragraph on the misfit that the tension rows and the Newtonian
    laboratory's rows leave whatever the cell: with the final model's other groups at
    b + Δb ≤ 0 (Newtonian), a threshold scales as γ (static), a liquid drop's μ_app as its
    group's μ (the threshold's share of the row's pressure left out) and a recovery_Tmu row
    as γ/μ; the least squares over (ln γ, ln μ of that group) of those rows is a floor of
    χ² that no other parameter moves (each other row has one of its own: Tsai's two
    viscosities μ and b, Worthen's stiffness its factor). Empty when the final model is
    another."""
    p = rep.get("after", {}).get("params", {}) if rep.get("chosen") else {}
    names = {e["name"] for e in rep.get("effects", [])}
    if names != {"shear_b", "shear_b_lab"} or p["shear_b"]["median"] + p["shear_b_lab"]["median"] > 0.0:
        return []
    from scipy.optimize import least_squares

    fit = data.role == "fit"
    ref = data.lab[0]  # the reference group: the first in the file (Forward.labs)
    thr = np.flatnonzero(fit & (data.kind == "threshold_dP"))
    newt = np.flatnonzero(fit & (data.lab != ref) & np.isin(data.kind, ("mu_app", "recovery_Tmu")))
    groups = sorted(set(data.lab[newt]))
    if len(thr) == 0 or len(newt) == 0 or len(groups) != 1:
        return []
    rows = np.concatenate([thr, newt])
    pred = np.asarray(pred, float)
    sig = data.sigma[rows] / data.value[rows]
    # exponents of (γ, μ_group) in each row's prediction
    eg = np.array([1.0] * len(thr) + [1.0 if data.kind[i] == "recovery_Tmu" else 0.0 for i in newt])
    em = np.array([0.0] * len(thr) + [-1.0 if data.kind[i] == "recovery_Tmu" else 1.0 for i in newt])

    def res(x):
        return (np.log(pred[rows] / data.value[rows]) + eg * x[0] + em * x[1]) / sig

    sol = least_squares(res, np.zeros(2))
    chi2 = float(np.sum(sol.fun ** 2))
    dof = rep["after"]["dof"]
    return ["", "## The misfit no cell of the library removes", "",
            f"In the final model the `{groups[0]}` group is Newtonian (b + Δb ≤ 0 is clipped to 0), so its "
            "viscosity rows scale as its μ (μ_app, up to the threshold's share of the row's pressure, under 1 %) "
            "and as γ/μ (recovery_Tmu, exactly), and every threshold as γ. The least squares over γ and that group's μ "
            f"of these {len(rows)} rows (" + ", ".join(f"{data.kind[i]} {_short(data.source[i])}" for i in rows)
            + f") leaves χ² = {chi2:.2f} at γ × {math.exp(sol.x[0]):.3g}, μ × {math.exp(sol.x[1]):.3g} "
            f"(residuals " + ", ".join(f"{v:+.2f}" for v in sol.fun) + " σ); each other fitted row has a parameter "
            f"of its own. With {dof} degree(s) of freedom that is χ²/dof ≥ {chi2 / max(dof, 1):.2f} for any "
            "parameters of this model. Shear-thinning in that group (b > 0) makes the small, slow recovery "
            "more viscous, not less (tests/test_loop_kinds.py: b = 0.3 reads 0.040 against 0.27 µm/s), and "
            "the library's viscous nucleus slows a small and a large recovery alike "
            "(data/measured/hochmuth1993_recovery.csv): the two thresholds (two laboratories' tensions at "
            "one pipette) and the group's large-deformation viscosity against its small-deformation recovery "
            "are what is left."]


def _lab_factors(data, fitted: dict) -> list[str]:
    """The page's paragraph on the laboratory factors of the final model ``fitted``: each
    factor, its prior z (log factor / 0.5) and the fitted rows that inform it."""
    from inference.loop.fitting import LAB_SD

    L = ["", "## Laboratory factors", ""]
    for g in dict.fromkeys(data.lab):
        if not g or f"mu_lab_{g}" not in fitted:
            continue
        v = fitted[f"mu_lab_{g}"]
        rows = [i for i in range(len(data)) if data.lab[i] == g and data.role[i] == "fit"]
        kinds = ", ".join(f"{data.kind[i]} ({_short(data.source[i])})" for i in rows)
        alone = (" One fitted row: the factor takes up its "
                 "misfit, and the row constrains the shared cell only through the factor's prior.") if len(rows) == 1 else ""
        L.append(f"- `{g}`: viscosity factor {v['median']:.3g} [{v['lo95']:.3g}, {v['hi95']:.3g}], "
                 f"{math.log(v['median']) / LAB_SD:+.2f} prior sd from 1; fitted rows: {kinds or 'none'}.{alone}")
    return L


def figure(res: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from inference.loop import read_measurements

    data = read_measurements(DATA)
    preds = [("paper's Maxwell cell", res["paper_cell"]["pred"])] + _stage_preds(res["loop"])
    x = np.arange(len(data))
    fig, ax = plt.subplots(figsize=(8.5, 4.2))
    ax.axhspan(-2, 2, color="0.92")
    w = 0.8 / len(preds)
    for k, (name, pr) in enumerate(preds):
        r = np.clip(data.standardise(np.asarray(pr, float)), -12, 12)
        ax.bar(x - 0.4 + (k + 0.5) * w, r, w, label=name)
    ax.axhline(0, color="k", lw=0.7)
    ax.set_xticks(x, [f"{data.kind[i]}\n{_short(data.source[i]).split(' ')[0]}{' (held)' if data.role[i] == 'heldout' else ''}"
                      for i in range(len(data))], fontsize=7)
    ax.set_ylabel("(prediction − measurement)/σ (clipped at ±12)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(OUT / "loop_real.png", dpi=130)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--resolution", default="coarse", choices=["coarse", "default", "fine"])
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--from-json", action="store_true", help="rewrite the page and figure from loop_real.json")
    ap.add_argument("--from-report", type=float, default=None, metavar="WALL_S",
                    help="rebuild loop_real.json from the loop's own report (docs/validation/loop_real/report.json) "
                         "and the paper cell's FE predictions, with the loop run's wall time WALL_S as measured")
    a = ap.parse_args()
    if a.from_json:
        res = json.loads((OUT / "loop_real.json").read_text())
    elif a.from_report is not None:
        res = from_report(a.resolution, a.workers, a.from_report)
    else:
        res = run(a.resolution, a.workers)
    (OUT / "loop_real.json").write_text(json.dumps(res, indent=1))  # before the page, which reads it
    figure(res)
    write_outputs("loop_real", res, page(res))


if __name__ == "__main__":
    main()
