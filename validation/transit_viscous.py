"""The paper's own transit model (a viscous plasma around the cell) against the oracle's
inviscid-plasma reduction, and the paper's Appendix A1 claim.

Runs (one at a time; results cached in docs/validation/transit_viscous.json, keyed by
case name, so an interrupted run resumes):

* ``limit``: R* = 0.75, a* = 2.19, γ* = 0.28, Newtonian, coarse: the inviscid reduction
  and the viscous model at μ_plasma = 1e-3, 1e-4, 1e-5 Pa·s (μ_cell = 30.8 Pa·s);
* ``refine``: the viscous run at μ_plasma = 1e-3 Pa·s under h/2 and dt/2;
* ``a1``: μ_plasma = 0.5e-3 and 5e-3 Pa·s, gap 50 and 200 nm, on that cell and on the
  Fig. 12 A cell (R_cell 4 µm, R_min 3 µm, a 5 µm, γ 31 pN/µm, ΔP 40 Pa, no fMLP:
  G = 185 Pa, μ = 30.8 Pa·s) and the same cell at R_min 2 µm (with the lubrication reduction
  and μ_plasma = 1e-5 Pa·s beside it);
* ``default``: the base cell at default resolution, and its h/2 and dt/2, both models;
* ``a1_default``: μ_plasma = 5e-3 Pa·s, gap 50 and 200 nm on the base cell at default
  resolution;
* ``gamma``: γ* = 0.04 and 0.62 at R* = 0.625, a* = 2.19 and 44.2 (the paper reports
  +22 % and +7 %), both models, coarse;
* ``plasma_mesh``: the base cell at gaps 100 and 200 nm on a finer plasma mesh (h_far
  0.25, grading 0.15, wall spacing at most 0.04 R_cell), the cell unchanged;
* ``edge``: the Eq. 21 edge cell R* = 0.75, a* = 44.2, γ* = 0.28, G* = 8 (corotational
  Maxwell), both models at coarse, default and default dt/2, against Eq. 21;
* ``free``: free travel in the unconstricted capillary (V_cell/V̄, the cell's added
  resistance, τ_conv), base and Fig. 12 cells, tube lengths and gaps, coarse and default;
* ``lubrication``: the lubrication reduction (``plasma="lubrication"``, the viscous model's
  limit μ_plasma → 0 without solving the plasma) on the base cell (gaps 50–200 nm, coarse
  and default, h/2 and dt/2), the Fig. 12 A cell, the edge cell and the γ* rows, beside the
  viscous model at μ_plasma = 1e-5 Pa·s;
* ``pressure``: on configurations of the inviscid run (t* = 0.3, 0.6, 0.9, 1.2), one
  coupled step at μ_plasma = 1e-5 Pa·s: the plasma pressure on the cell surface against
  the reduction's load, and the front speed and contact force of both.

Writes docs/validation/transit_viscous.{md,json}.

    python -m validation.transit_viscous [--part limit|refine|a1|all] [--report]
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from oracle.experiments.transit import run_transit  # noqa: E402
from oracle.solver import Resolution  # noqa: E402
from oracle.units import TransitGroups, TransitSI  # noqa: E402

OUT = ROOT / "docs" / "validation"
JSON = OUT / "transit_viscous.json"

BASE = TransitGroups(0.75, 2.19, 0.28)
EDGE = TransitGroups(0.75, 44.2, 0.28, G_star=8.0)
FIG12 = TransitSI(R_cell=4e-6, R_min=3e-6, a=5e-6, gamma=31e-6, mu=30.8, G=185.0, delta_P=40.0, R_capillary=5e-6)
FIG12_R2 = replace(FIG12, R_min=2e-6)  # the narrowest constriction of the paper's Fig. 12 A


def cases():
    c = {}
    coarse = Resolution.named("coarse")
    c["base_inviscid"] = dict(part="limit", params=BASE, res=coarse, kw={})
    for mu in (1e-3, 1e-4, 1e-5):
        c[f"base_mu{mu:g}"] = dict(part="limit", params=BASE, res=coarse, kw=dict(plasma="viscous", mu_plasma=mu))
    c["base_mu0.001_h/2"] = dict(part="refine", params=BASE, res=coarse.refined(0.5, 1.0),
                                 kw=dict(plasma="viscous", mu_plasma=1e-3))
    c["base_mu0.001_dt/2"] = dict(part="refine", params=BASE, res=coarse.refined(1.0, 0.5),
                                  kw=dict(plasma="viscous", mu_plasma=1e-3))
    c["base_inviscid_h/2"] = dict(part="refine", params=BASE, res=coarse.refined(0.5, 1.0), kw={})
    c["base_inviscid_dt/2"] = dict(part="refine", params=BASE, res=coarse.refined(1.0, 0.5), kw={})
    for mu in (0.5e-3, 5e-3):
        c[f"base_mu{mu:g}"] = dict(part="a1", params=BASE, res=coarse, kw=dict(plasma="viscous", mu_plasma=mu))
    for gap in (50e-9, 200e-9):
        c[f"base_gap{gap * 1e9:g}nm"] = dict(part="a1", params=BASE, res=coarse,
                                            kw=dict(plasma="viscous", mu_plasma=1e-3, gap=gap))
        # the gap's effect without viscous stress (the pressure's distribution along the gap)
        c[f"base_gap{gap * 1e9:g}nm_mu1e-05"] = dict(part="a1", params=BASE, res=coarse,
                                                    kw=dict(plasma="viscous", mu_plasma=1e-5, gap=gap))
    default = Resolution.named("default")
    c["base_inviscid_default"] = dict(part="default", params=BASE, res=default, kw={})
    c["base_mu0.001_default"] = dict(part="default", params=BASE, res=default, kw=dict(plasma="viscous", mu_plasma=1e-3))
    c["base_inviscid_default_dt/2"] = dict(part="default", params=BASE, res=default.refined(1.0, 0.5), kw={})
    c["base_mu0.001_default_dt/2"] = dict(part="default", params=BASE, res=default.refined(1.0, 0.5),
                                          kw=dict(plasma="viscous", mu_plasma=1e-3))
    c["base_inviscid_default_h/2"] = dict(part="default", params=BASE, res=default.refined(0.5, 1.0), kw={})
    c["base_mu0.001_default_h/2"] = dict(part="default", params=BASE, res=default.refined(0.5, 1.0),
                                         kw=dict(plasma="viscous", mu_plasma=1e-3))
    for key, kw in (("mu0.005", dict(mu_plasma=5e-3)), ("gap50nm", dict(mu_plasma=1e-3, gap=50e-9)),
                    ("gap200nm", dict(mu_plasma=1e-3, gap=200e-9))):
        c[f"base_{key}_default"] = dict(part="a1_default", params=BASE, res=default, kw=dict(plasma="viscous", **kw))
    c["fig12_inviscid_default"] = dict(part="a1_default", params=FIG12, res=default, kw={})
    for key, kw in (("mu0.001", dict(mu_plasma=1e-3)), ("mu0.005", dict(mu_plasma=5e-3)),
                    ("gap50nm", dict(mu_plasma=1e-3, gap=50e-9)), ("gap200nm", dict(mu_plasma=1e-3, gap=200e-9))):
        c[f"fig12_{key}_default"] = dict(part="a1_default", params=FIG12, res=default, kw=dict(plasma="viscous", **kw))
    for a in (2.19, 44.2):
        for gs in (0.04, 0.62):
            grp = TransitGroups(0.625, a, gs)
            c[f"gamma_a{a:g}_g{gs:g}_inviscid"] = dict(part="gamma", params=grp, res=coarse, kw={})
            c[f"gamma_a{a:g}_g{gs:g}_mu0.001"] = dict(part="gamma", params=grp, res=coarse,
                                                     kw=dict(plasma="viscous", mu_plasma=1e-3))
    for gap in (100e-9, 200e-9):
        c[f"base_gap{gap * 1e9:g}nm_fineplasma"] = dict(part="plasma_mesh", params=BASE, res=coarse,
                                                     kw=dict(plasma="viscous", mu_plasma=1e-3, gap=gap),
                                                     plasma_mesh=dict(h_far=0.25, grading=0.15, h_wall=0.04))
    # the Eq. 21 edge cell (docs/validation/transit_maxwell.md: the reduction's converged T* is
    # ~30 % below Eq. 21 there, where the sudden load at first contact decides)
    for key, res in (("coarse", coarse), ("default", default), ("default_dt/2", default.refined(1.0, 0.5))):
        c[f"edge_inviscid_{key}"] = dict(part="edge", params=EDGE, res=res, kw={})
        c[f"edge_mu0.001_{key}"] = dict(part="edge", params=EDGE, res=res, kw=dict(plasma="viscous", mu_plasma=1e-3))
    for cell, params in (("fig12", FIG12), ("fig12r2", FIG12_R2)):
        c[f"{cell}_inviscid"] = dict(part="a1", params=params, res=coarse, kw={})
        for mu in (1e-3, 0.5e-3, 5e-3):
            c[f"{cell}_mu{mu:g}"] = dict(part="a1", params=params, res=coarse, kw=dict(plasma="viscous", mu_plasma=mu))
        for gap in (50e-9, 200e-9):
            c[f"{cell}_gap{gap * 1e9:g}nm"] = dict(part="a1", params=params, res=coarse,
                                                  kw=dict(plasma="viscous", mu_plasma=1e-3, gap=gap))
    c["fig12r2_lubrication"] = dict(part="a1", params=FIG12_R2, res=coarse, kw=dict(plasma="lubrication"))
    c["fig12r2_mu1e-05"] = dict(part="a1", params=FIG12_R2, res=coarse, kw=dict(plasma="viscous", mu_plasma=1e-5))
    c.update(lubrication_cases(coarse, default))
    return c


def lubrication_cases(coarse: Resolution, default: Resolution) -> dict:
    """The lubrication reduction (``plasma="lubrication"``) beside the viscous model at
    μ_plasma = 1e-5 Pa·s (its limit): base cell at gaps 50, 100, 200 nm, coarse and default,
    with h/2 and dt/2; the Fig. 12 A cell; the edge cell; the γ* rows."""
    c = {}
    lub = dict(plasma="lubrication")
    for res_key, res in (("", coarse), ("_default", default)):
        for gap in (50e-9, 100e-9, 200e-9):
            tag = "" if gap == 100e-9 else f"_gap{gap * 1e9:g}nm"
            c[f"base_lubrication{tag}{res_key}"] = dict(part="lubrication", params=BASE, res=res, kw=dict(lub, gap=gap))
        for lab, r in (("h/2", res.refined(0.5, 1.0)), ("dt/2", res.refined(1.0, 0.5))):
            c[f"base_lubrication{res_key}_{lab}"] = dict(part="lubrication", params=BASE, res=r, kw=lub)
        c[f"fig12_lubrication{res_key}"] = dict(part="lubrication", params=FIG12, res=res, kw=lub)
        c[f"fig12_mu1e-05{res_key}"] = dict(part="lubrication", params=FIG12, res=res,
                                            kw=dict(plasma="viscous", mu_plasma=1e-5))
        c[f"edge_lubrication{res_key or '_coarse'}"] = dict(part="lubrication", params=EDGE, res=res, kw=lub)
    c["base_mu1e-05_default"] = dict(part="lubrication", params=BASE, res=default,
                                     kw=dict(plasma="viscous", mu_plasma=1e-5))
    for a in (2.19, 44.2):
        for gs in (0.04, 0.62):
            c[f"gamma_a{a:g}_g{gs:g}_lubrication"] = dict(part="lubrication", params=TransitGroups(0.625, a, gs),
                                                          res=coarse, kw=lub)
    return c


def load() -> dict:
    return json.loads(JSON.read_text()) if JSON.exists() else {}


def free_travel_rows() -> list:
    """The free travel of the base and Fig. 12 cells (:func:`oracle.experiments.free_travel.free_travel`):
    tube length 10, 20 and 40 R_cell, gaps 50, 100 and 200 nm, coarse and default."""
    from oracle.experiments.free_travel import free_travel

    rows = []
    for cell, params in (("base", BASE), ("fig12", FIG12)):
        for res in ("coarse", "default"):
            for length in (10.0, 20.0, 40.0):
                for gap in ((50e-9, 100e-9, 200e-9) if length == 20.0 else (100e-9,)):
                    f = free_travel(params, res, mu_plasma=1e-3, gap=gap, length=length)
                    rows.append(dict(cell=cell, resolution=res, length=length, gap_nm=gap * 1e9, ratio=f.ratio,
                                     resistance=f.resistance, rigidity=f.rigidity, V_cell=f.V_cell,
                                     tau_conv=f.tau_conv(), R_lumen=f.R_lumen, R_cell=f.R_cell,
                                     tau_100um_40Pa=f.tau_conv(100e-6, 40.0)))
    return rows


def run(part: str):
    done = load()
    if part in ("free", "all") and "free_travel" not in done:
        done["free_travel"] = free_travel_rows()
        JSON.write_text(json.dumps(done, indent=2))
        if part == "free":
            return
    if part in ("pressure", "all") and "pressure_diagnostic" not in done:
        done["pressure_diagnostic"] = pressure_diagnostic()
        JSON.write_text(json.dumps(done, indent=2))
        if part == "pressure":
            return
    for name, c in cases().items():
        if (part != "all" and c["part"] != part) or name in done:
            continue
        if c.get("plasma_mesh"):
            # a finer plasma mesh than run_transit's (h_far 0.5, grading 0.3, no wall bound)
            # with the cell's discretisation unchanged: the plasma mesh's own error
            import functools

            import oracle.plasma as plasma_mod

            orig = plasma_mod.coupled_solver
            plasma_mod.coupled_solver = functools.partial(orig, **c["plasma_mesh"])
            try:
                r = run_transit(c["params"], c["res"], keep_histories=True, **c["kw"])
            finally:
                plasma_mod.coupled_solver = orig
        else:
            r = run_transit(c["params"], c["res"], keep_histories=True, **c["kw"])
        s = r.summary()
        h = r.histories
        row = dict(part=c["part"], status=r.status, reason=r.reason, T_star=_f(r.T_star),
                   T_star_paper=_f(s.get("T_star_paper", float("nan"))), T_s=_f(r.T), steps=r.steps,
                   wall_s=r.wall_s, volume_drift=r.volume_drift, plasma=s.get("plasma", "inviscid"),
                   mu_plasma=s.get("mu_plasma"), gap=s.get("gap"), resolution=r.resolution.get("name"),
                   G_star=r.groups.G_star, R_star=r.groups.R_star, a_star=r.groups.a_star,
                   gamma_star=r.groups.gamma_star, time_unit=r.params.mu / r.params.delta_P,
                   plasma_relaxed_edges=s.get("plasma_relaxed_edges", 0), oracle_version=r.oracle_version)
        if c.get("plasma_mesh"):
            row["plasma_mesh"] = c["plasma_mesh"]
        if "plasma_t" in h and len(h["plasma_t"]):
            row["wall_s_per_step"] = r.wall_s / max(r.steps, 1)
        touched = np.flatnonzero(np.asarray(h.get("n_contact", [])) > 0)
        if r.plasma == "viscous" and len(touched):
            # the cell's axial length at first contact (R_cell; 2 undeformed): how much the
            # plasma stretched it on the approach
            k = touched[0] - 1
            row["length_at_contact"] = float((h["z_front"][k] - h["z_rear"][k]) / r.params.R_cell)
        done[name] = row
        OUT.mkdir(parents=True, exist_ok=True)
        JSON.write_text(json.dumps(done, indent=2))
        print(name, row["status"], row["T_star"], row["T_star_paper"], f"{row['wall_s']:.0f} s", flush=True)


def pressure_diagnostic(mu_plasma: float = 1e-5) -> dict:
    """The viscous-limit load against the reduction's on the same configurations."""
    from oracle.geometry import Constriction
    from oracle.materials import ConstantTension, Newtonian
    from oracle.plasma import coupled_solver
    from oracle.units import transit_to_si

    p = transit_to_si(BASE)
    grabbed = {}

    def grab(st, r, log):
        for ts in (0.3, 0.6, 0.9, 1.2):
            if ts not in grabbed and st.t >= ts:
                grabbed[ts] = (st, r)

    run_transit(BASE, "coarse", on_step=grab)
    L = p.R_cell
    body = Constriction(p.R_min, p.a, p.R_capillary).scaled(L)
    g = 100e-9 / L
    wall = Constriction(body.R_min + g, body.a - g, body.R_capillary + g)
    tension = ConstantTension(p.gamma).scaled(p.delta_P, L)
    out = {}
    for ts, (st, rr) in sorted(grabbed.items()):
        s = coupled_solver(Newtonian(1.0), tension, body, wall, float(st.mesh.curve.X[1, 0]) - 3.0,
                           body.half_length + 5.0, mu_plasma / p.mu, 1.0, Resolution.named("coarse"))
        rc = s.step(st, rr.dt)
        pp = s.last_plasma.p[s.last_plasma.space.mesh.chain]
        X = st.mesh.curve.X
        c = st.contact
        s_v = st.mesh.curve.arc_length()
        sn = np.empty(2 * len(s_v) - 1)
        sn[0::2], sn[1::2] = s_v, 0.5 * (s_v[1:] + s_v[:-1])
        idx = np.flatnonzero(c)
        p_inv = 1.0 - np.clip((s_v - sn[idx[0]]) / (sn[idx[-1]] - sn[idx[0]]), 0.0, 1.0)
        z_c = X[1, c[0::2]]
        sel = np.flatnonzero((X[1] > z_c.min() - 0.3) & (X[1] < z_c.max() + 0.3))
        out[f"{ts:g}"] = dict(
            t_star=float(st.t), front_speed_inviscid=float(rr.u_nodes[1, -1]), front_speed_viscous=float(rc.u_nodes[1, -1]),
            contact_nodes_inviscid=int(rr.contact_nodes.sum()), contact_nodes_viscous=int(rc.contact_nodes.sum()),
            Fz_inviscid=float(rr.contact_force[1]), Fz_viscous=float(rc.contact_force[1]),
            surface=[dict(z=float(X[1, k]), r=float(X[0, k]), contact=bool(c[2 * k]), p_viscous=float(pp[k]),
                          p_inviscid=float(p_inv[k])) for k in sel])
    return out


def _f(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _pct(a, b):
    if a is None or b is None:
        return "—"
    return f"{100 * (a / b - 1):+.2f} %"


def _row(d, name):
    return d.get(name) or {}


def _lubrication_section(rows: dict) -> list[str]:
    """Section 1b: the lubrication reduction against the viscous model at μ_plasma = 1e-5
    Pa·s (its limit), its refinement, and its γ* rise."""
    L = ["", "## 1b. The lubrication reduction: the viscous model's limit without the plasma solve", "",
         "`run_transit(..., plasma=\"lubrication\", gap=δ)` (`oracle.experiments.loads.LubricationPressure`): "
         "the pressure along the gap h (to the contact surface, plus δ) falls as Reynolds' equation for an "
         "annular film says, ∝ ∫ ds/(r_m h³), and the film's wall shear −(h/2) dp/ds pulls the surface "
         "downstream; neither depends on μ_plasma. Against the viscous model at μ_plasma = 1e-5 Pa·s "
         "(μ_plasma/μ_cell = 3e-7) and the inviscid reduction (ring rule):", "",
         "| cell | resolution | gap (nm) | viscous, 1e-5 Pa·s | lubrication | vs viscous | inviscid | vs viscous |",
         "|---|---|---|---|---|---|---|---|"]
    pairs = [("base", "coarse", 100, "base_mu1e-05", "base_lubrication", "base_inviscid"),
             ("base", "coarse", 50, "base_gap50nm_mu1e-05", "base_lubrication_gap50nm", None),
             ("base", "coarse", 200, "base_gap200nm_mu1e-05", "base_lubrication_gap200nm", None),
             ("base", "default", 100, "base_mu1e-05_default", "base_lubrication_default", "base_inviscid_default"),
             ("fig12", "coarse", 100, "fig12_mu1e-05", "fig12_lubrication", "fig12_inviscid"),
             ("fig12", "default", 100, "fig12_mu1e-05_default", "fig12_lubrication_default", "fig12_inviscid_default"),
             ("fig12r2", "coarse", 100, "fig12r2_mu1e-05", "fig12r2_lubrication", "fig12r2_inviscid")]
    for cell, res, gp, vk, lk, ik in pairs:
        v, lu, iv = _row(rows, vk).get("T_star"), _row(rows, lk).get("T_star"), _row(rows, ik).get("T_star")
        if v and lu:
            L.append(f"| {cell} | {res} | {gp} | {v:.4f} | {lu:.4f} | {_pct(lu, v)} | "
                     f"{'—' if iv is None else f'{iv:.4f}'} | {_pct(iv, v)} |")
    lc = {c: _row(rows, f"{c}_mu1e-05").get("length_at_contact") for c in ("base", "fig12")}
    if all(lc.values()):
        L += ["", f"Axial length of the viscous-limit cell at first contact (2 undeformed): base {lc['base']:.4f}, "
              f"fig12 {lc['fig12']:.4f} R_cell. The approach at μ_plasma → 0 takes no time, so a viscous cell "
              "arrives undeformed, but an elastic (Maxwell) one answers the flow's pressure around it at once "
              "and arrives stretched; the reduction starts from the undeformed sphere at first contact."]
    L += ["", "Refinement of the lubrication reduction (base cell, 100 nm):", "",
          "| resolution | T* | change |", "|---|---|---|"]
    for res_key, lab in (("", "coarse"), ("_default", "default")):
        ref = _row(rows, f"base_lubrication{res_key}").get("T_star")
        for suffix, name in (("", lab), ("_h/2", f"{lab} h/2"), ("_dt/2", f"{lab} dt/2")):
            t = _row(rows, f"base_lubrication{res_key}{suffix}").get("T_star")
            if t and ref:
                L.append(f"| {name} | {t:.4f} | {_pct(t, ref)} |")
    L += ["", "γ* 0.04 → 0.62 at R* = 0.625, coarse (the paper: +22 % at a* = 2.19, +7 % at a* = 44.2):", "",
          "| a* | inviscid T* rise | lubrication T* rise | viscous (1 mPa·s) T*_paper rise |", "|---|---|---|---|"]
    for a in ("2.19", "44.2"):
        r = {m: (_row(rows, f"gamma_a{a}_g0.04_{m}"), _row(rows, f"gamma_a{a}_g0.62_{m}"))
             for m in ("inviscid", "lubrication", "mu0.001")}
        if all(x.get("T_star") for pair in r.values() for x in pair):
            L.append(f"| {a} | {_pct(r['inviscid'][1]['T_star'], r['inviscid'][0]['T_star'])} | "
                     f"{_pct(r['lubrication'][1]['T_star'], r['lubrication'][0]['T_star'])} | "
                     f"{_pct(r['mu0.001'][1]['T_star_paper'], r['mu0.001'][0]['T_star_paper'])} |")
    e = {k: _row(rows, f"edge_lubrication_{k}").get("T_star") for k in ("coarse", "default")}
    if all(e.values()):
        L += ["", f"The Eq. 21 edge cell (section 8) with the lubrication reduction: T* {e['coarse']:.4f} (coarse), "
              f"{e['default']:.4f} (default), {e['default'] / 0.0976:.2f} of Eq. 21: it still snaps through under "
              "the full load at first contact, as the inviscid reduction does."]
    return L


def report():
    d = load()
    rows = {k: v for k, v in d.items() if k not in ("pressure_diagnostic", "free_travel")}
    L = ["# Transit with a viscous plasma (the paper's model) against the inviscid reduction", "",
         "Made by `python -m validation.transit_viscous` (runs cached in `transit_viscous.json`). "
         "Viscous model: `run_transit(..., plasma=\"viscous\")` (docs/plasma.md): cell and Stokes "
         "plasma in one linear system per step, plasma remeshed every step, no-slip wall at the gap "
         "outside the contact surface, inlet traction ΔP, outlet 0. Coarse resolution unless noted.", "",
         "The reading of these numbers is in docs/plasma.md (\"What it measures\").", "",
         "Oracle version of the runs: " + ", ".join(sorted({str(r.get("oracle_version")) for r in rows.values()}))
         + ".", "",
         "- T* (the oracle's definition): first contact to the contact ring reaching the throat or the "
         "loss of contact; for the inviscid reduction, first contact to its expulsion/throat rule "
         "(oracle/experiments/transit.py).",
         "- T*_paper: leading edge crossing the constriction inlet z = −l to trailing edge crossing "
         "its outlet z = +l (the paper's definition, below its Eq. 17). The inviscid reduction has no "
         "such time: its free motion costs nothing.", "",
         "Cells: *base* R* = 0.75, a* = 2.19, γ* = 0.28, Newtonian (μ_cell = 30.8 Pa·s, ΔP = 40 Pa, "
         "R_cell = 4 µm); *fig12* the Fig. 12 A cell: R_cell 4 µm, R_min 3 µm (R* = 0.75), a 5 µm "
         "(a* = 1.25), γ 31 pN/µm (γ* = 0.258), ΔP 40 Pa, no fMLP: G = 185 Pa (G* = 4.63), "
         "μ = 30.8 Pa·s, corotational Maxwell law; *fig12r2* the same cell at the narrowest constriction of "
         "Fig. 12 A, R_min 2 µm (R* = 0.5, γ* = 0.39).", "",
         "## All runs", "",
         "| case | plasma | μ_plasma (Pa·s) | gap (nm) | resolution | status | T* | T*_paper | steps | wall (s) | volume drift | relaxed edges |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in rows.items():
        mu = "—" if r["mu_plasma"] is None else f"{r['mu_plasma']:g}"
        gap = "—" if r["gap"] is None else f"{r['gap'] * 1e9:g}"
        T = "—" if r["T_star"] is None else f"{r['T_star']:.4f}"
        Tp = "—" if r["T_star_paper"] is None else f"{r['T_star_paper']:.4f}"
        L.append(f"| {name} | {r['plasma']} | {mu} | {gap} | {r['resolution']} | {r['status']} | {T} | {Tp} | "
                 f"{r['steps']} | {r['wall_s']:.0f} | {r['volume_drift']:.1e} | {r.get('plasma_relaxed_edges', 0) or 0} |")
    inv = _row(rows, "base_inviscid").get("T_star")
    L += ["", "## 1. The inviscid limit (base cell, coarse)", "",
          "| μ_plasma (Pa·s) | T* | vs inviscid reduction | T*_paper | T*_paper / T* − 1 |", "|---|---|---|---|---|"]
    for mu in ("0.001", "0.0001", "1e-05"):
        r = _row(rows, f"base_mu{mu}")
        if r.get("T_star"):
            L.append(f"| {mu} | {r['T_star']:.4f} | {_pct(r['T_star'], inv)} | {r['T_star_paper']:.4f} | "
                     f"{_pct(r['T_star_paper'], r['T_star'])} |")
    L += _lubrication_section(rows)
    L += ["", "## 2. Refinement (base cell, μ_plasma = 1e-3 Pa·s)", "",
          "| resolution | viscous T* | change | viscous T*_paper | change | inviscid T* | change | viscous / inviscid − 1 |",
          "|---|---|---|---|---|---|---|---|"]
    v0, vi0 = _row(rows, "base_mu0.001"), _row(rows, "base_inviscid")
    for lab, vk, ik in (("coarse", "base_mu0.001", "base_inviscid"), ("h/2", "base_mu0.001_h/2", "base_inviscid_h/2"),
                        ("dt/2", "base_mu0.001_dt/2", "base_inviscid_dt/2")):
        v, i_ = _row(rows, vk), _row(rows, ik)
        if v.get("T_star") and i_.get("T_star"):
            L.append(f"| {lab} | {v['T_star']:.4f} | {_pct(v['T_star'], v0['T_star'])} | {v['T_star_paper']:.4f} | "
                     f"{_pct(v['T_star_paper'], v0['T_star_paper'])} | {i_['T_star']:.4f} | "
                     f"{_pct(i_['T_star'], vi0['T_star'])} | {_pct(v['T_star'], i_['T_star'])} |")
    vd = [r["volume_drift"] for r in rows.values() if r["plasma"] == "viscous" and r["status"] == "passed"]
    if vd:
        L += ["", f"Volume drift, max |V/V0 − 1| over a run: at most {max(vd):.1e} over the {len(vd)} passed "
              "viscous runs (the cell solver's volume restoration acts as in the inviscid model)."]
    L += ["", "## 3. The Appendix A1 claim: T independent of μ_plasma (0.5–5 mPa·s) and gap (50–200 nm)", "",
          "A1 bound: the gap shear is negligible when T* ≫ μ*/(δ* R*⁵), μ* = μ_plasma/μ_cell, δ* = δ/R_cell. "
          "Here (R* = 0.75, μ_cell = 30.8 Pa·s): "
          + ", ".join(f"{mu * 1e3:g} mPa·s and {gp * 1e9:g} nm: {(mu / 30.8) / ((gp / 4e-6) * 0.75 ** 5):.2g}"
                      for mu, gp in ((0.5e-3, 100e-9), (1e-3, 100e-9), (5e-3, 100e-9), (1e-3, 50e-9), (1e-3, 200e-9)))
          + ".", "",
          "| cell | μ_plasma (mPa·s) | gap (nm) | T* | vs 1 mPa·s, 100 nm | T*_paper | vs 1 mPa·s, 100 nm |",
          "|---|---|---|---|---|---|---|"]
    for cell in ("base", "fig12", "fig12r2"):
        ref = _row(rows, f"{cell}_mu0.001")
        for key, mu, gp in ((f"{cell}_mu0.0005", 0.5, 100), (f"{cell}_mu0.001", 1, 100), (f"{cell}_mu0.005", 5, 100),
                            (f"{cell}_gap50nm", 1, 50), (f"{cell}_gap200nm", 1, 200)):
            r = _row(rows, key)
            if r.get("T_star") and ref.get("T_star"):
                L.append(f"| {cell} | {mu:g} | {gp} | {r['T_star']:.4f} | {_pct(r['T_star'], ref['T_star'])} | "
                         f"{r['T_star_paper']:.4f} | {_pct(r['T_star_paper'], ref['T_star_paper'])} |")
        if cell == "base":
            refd = _row(rows, "base_mu0.001_default")
            ref5 = _row(rows, "base_mu1e-05")
            for key, gp in (("base_gap50nm_mu1e-05", 50), ("base_gap200nm_mu1e-05", 200)):
                r = _row(rows, key)
                if r.get("T_star") and ref5.get("T_star"):
                    L.append(f"| base (vs 0.01 mPa·s, 100 nm) | 0.01 | {gp} | {r['T_star']:.4f} | "
                             f"{_pct(r['T_star'], ref5['T_star'])} | {r['T_star_paper']:.4f} | "
                             f"{_pct(r['T_star_paper'], ref5['T_star_paper'])} |")
            for key, mu, gp in (("base_mu0.005_default", 5, 100), ("base_gap50nm_default", 1, 50),
                                ("base_gap200nm_default", 1, 200)):
                r = _row(rows, key)
                if r.get("T_star") and refd.get("T_star"):
                    L.append(f"| base, default | {mu:g} | {gp} | {r['T_star']:.4f} | {_pct(r['T_star'], refd['T_star'])} | "
                             f"{r['T_star_paper']:.4f} | {_pct(r['T_star_paper'], refd['T_star_paper'])} |")
        ri = _row(rows, f"{cell}_inviscid")
        if ri.get("T_star"):
            L.append(f"| {cell} | inviscid reduction | — | {ri['T_star']:.4f} | {_pct(ri['T_star'], ref.get('T_star'))} | — | — |")
        if cell == "fig12":
            refd = _row(rows, "fig12_mu0.001_default")
            for key, mu, gp in (("fig12_mu0.005_default", 5, 100), ("fig12_gap50nm_default", 1, 50),
                                ("fig12_gap200nm_default", 1, 200)):
                r = _row(rows, key)
                if r.get("T_star") and refd.get("T_star"):
                    L.append(f"| fig12, default | {mu:g} | {gp} | {r['T_star']:.4f} | {_pct(r['T_star'], refd['T_star'])} | "
                             f"{r['T_star_paper']:.4f} | {_pct(r['T_star_paper'], refd['T_star_paper'])} |")
            rid = _row(rows, "fig12_inviscid_default")
            if rid.get("T_star") and refd.get("T_star"):
                L.append(f"| fig12, default | inviscid reduction | — | {rid['T_star']:.4f} | "
                         f"{_pct(rid['T_star'], refd['T_star'])} | — | — |")
    dv, di = _row(rows, "base_mu0.001_default"), _row(rows, "base_inviscid_default")
    if dv.get("T_star") and di.get("T_star"):
        L += ["", "## 4. Refinement at default resolution (base cell, μ_plasma = 1e-3 Pa·s)", "",
              "| resolution | viscous T* | change | viscous T*_paper | change | inviscid T* | change | viscous / inviscid − 1 |",
              "|---|---|---|---|---|---|---|---|"]
        for lab, vk, ik in (("default", "base_mu0.001_default", "base_inviscid_default"),
                            ("h/2", "base_mu0.001_default_h/2", "base_inviscid_default_h/2"),
                            ("dt/2", "base_mu0.001_default_dt/2", "base_inviscid_default_dt/2")):
            v, i_ = _row(rows, vk), _row(rows, ik)
            if v.get("T_star") and i_.get("T_star"):
                L.append(f"| {lab} | {v['T_star']:.4f} | {_pct(v['T_star'], dv['T_star'])} | {v['T_star_paper']:.4f} | "
                         f"{_pct(v['T_star_paper'], dv['T_star_paper'])} | {i_['T_star']:.4f} | "
                         f"{_pct(i_['T_star'], di['T_star'])} | {_pct(v['T_star'], i_['T_star'])} |")
    if any(k.endswith("_fineplasma") for k in rows):
        L += ["", "## 5. The plasma mesh alone (base cell, coarse cell discretisation, μ_plasma = 1e-3 Pa·s)", "",
              "The plasma mesh of `run_transit` (sizes growing from the cell surface's at 0.3 per R_cell up to "
              "0.5 R_cell, wall spacing from the same law) against a finer one (grading 0.15, up to 0.25 R_cell, "
              "wall spacing at most 0.04 R_cell):", "",
              "| gap (nm) | T* | T* finer plasma | change | T*_paper | T*_paper finer plasma | change | wall (s), finer |",
              "|---|---|---|---|---|---|---|---|"]
        for gp in ("100", "200"):
            a = _row(rows, "base_mu0.001" if gp == "100" else "base_gap200nm")
            b = _row(rows, f"base_gap{gp}nm_fineplasma")
            if a.get("T_star") and b.get("T_star"):
                L.append(f"| {gp} | {a['T_star']:.4f} | {b['T_star']:.4f} | {_pct(b['T_star'], a['T_star'])} | "
                         f"{a['T_star_paper']:.4f} | {b['T_star_paper']:.4f} | {_pct(b['T_star_paper'], a['T_star_paper'])} | "
                         f"{b['wall_s']:.0f} |")
    if any(k.startswith("gamma_") for k in rows):
        L += ["", "## 6. Surface-tension sensitivity with the paper's timing (R* = 0.625, coarse)", "",
              "The paper reports that raising γ* from 0.04 to 0.62 lengthens T by 22 % at a* = 2.19 and by 7 % "
              "at a* = 44.2 (docs/validation/transit_gamma_sensitivity.md: the reduction gives more). "
              "Rise (T(0.62)/T(0.04) − 1) by model and timing:", "",
              "| a* | T* reduction γ* 0.04 → 0.62 | rise | viscous T* | rise | viscous T*_paper | rise | paper |",
              "|---|---|---|---|---|---|---|---|"]
        for a, paper in (("2.19", "+22 %"), ("44.2", "+7 %")):
            i0, i1 = _row(rows, f"gamma_a{a}_g0.04_inviscid"), _row(rows, f"gamma_a{a}_g0.62_inviscid")
            v0_, v1_ = _row(rows, f"gamma_a{a}_g0.04_mu0.001"), _row(rows, f"gamma_a{a}_g0.62_mu0.001")
            if all(x.get("T_star") for x in (i0, i1, v0_, v1_)):
                L.append(f"| {a} | {i0['T_star']:.4f} → {i1['T_star']:.4f} | {_pct(i1['T_star'], i0['T_star'])} | "
                         f"{v0_['T_star']:.4f} → {v1_['T_star']:.4f} | {_pct(v1_['T_star'], v0_['T_star'])} | "
                         f"{v0_['T_star_paper']:.4f} → {v1_['T_star_paper']:.4f} | "
                         f"{_pct(v1_['T_star_paper'], v0_['T_star_paper'])} | {paper} |")
    pdg = d.get("pressure_diagnostic")
    if pdg:
        L += ["", "## 7. Where the reduction's load differs (base cell)", "",
              "On configurations of the inviscid run, one coupled step at μ_plasma = 1e-5 Pa·s (the "
              "viscous limit): front speed and axial contact force of both models on the same shape, and "
              "the plasma pressure on the cell surface (vertices within 0.3 R_cell of the contact ring) "
              "against the reduction's load (ΔP upstream of the ring, 0 downstream, linear in arc length "
              "across it). Pressures in units of ΔP.", "",
              "| t* | front speed, reduction | front speed, viscous limit | ratio | contact force z, reduction | viscous limit |",
              "|---|---|---|---|---|---|"]
        for ts, e in pdg.items():
            L.append(f"| {ts} | {e['front_speed_inviscid']:.4f} | {e['front_speed_viscous']:.4f} | "
                     f"{e['front_speed_viscous'] / e['front_speed_inviscid']:.4f} | {e['Fz_inviscid']:.4f} | {e['Fz_viscous']:.4f} |")
        e = pdg.get("0.9") or list(pdg.values())[-1]
        L += ["", f"Surface pressure at t* = {e['t_star']:.3f}:", "", "| z (R_cell) | r (R_cell) | in contact | p viscous limit | p reduction |",
              "|---|---|---|---|---|"]
        for q in e["surface"]:
            L.append(f"| {q['z']:+.3f} | {q['r']:.3f} | {'yes' if q['contact'] else 'no'} | {q['p_viscous']:.3f} | {q['p_inviscid']:.3f} |")
    if any(k.startswith("edge_") for k in rows):
        from surrogate.baseline import eq21

        e21 = float(eq21(EDGE.G_star, EDGE.R_star, EDGE.a_star))
        L += ["", "## 8. The Eq. 21 edge cell (R* = 0.75, a* = 44.2, γ* = 0.28, G* = 8)", "",
              f"Eq. 21 gives T* = {e21:.4f}. The reduction loads the cell with the full ΔP at first contact; "
              "in the coupled model the load builds up as the plasma carries the cell into the taper "
              "(docs/validation/transit_maxwell.md: with the sudden load the reduction's converged T* sits "
              "~30 % below Eq. 21).", "",
              "| resolution | reduction T* | / Eq. 21 | viscous T* | / Eq. 21 | viscous T*_paper | / Eq. 21 | "
              "steps (viscous) | wall (s) |", "|---|---|---|---|---|---|---|---|---|"]
        for key in ("coarse", "default", "default_dt/2"):
            i, v = _row(rows, f"edge_inviscid_{key}"), _row(rows, f"edge_mu0.001_{key}")
            if i.get("T_star") is None and v.get("T_star") is None:
                continue

            def cell(x):
                return "—" if x is None else f"{x:.4f} | {x / e21:.2f}"
            L.append(f"| {key} | {cell(i.get('T_star'))} | {cell(v.get('T_star'))} | "
                     f"{cell(v.get('T_star_paper'))} | {v.get('steps', '—')} | {v.get('wall_s', float('nan')):.0f} |")
    ft = d.get("free_travel")
    if ft:
        L += ["", "## 9. Free travel in the unconstricted capillary (μ_plasma = 1 mPa·s)", "",
              "`oracle.experiments.free_travel.free_travel`: one coupled step of the undeformed cell on the axis "
              "of a straight tube (lumen R_capillary + gap = 1.25 R_cell + gap), normal traction ΔP at the inlet "
              "and 0 at the outlet. V_cell/V̄: the cell's speed over the plasma's mean speed; resistance: the "
              "pressure drop the cell adds, dP_cell R_lumen/(μ_plasma V̄); rigidity: max |u_z − V_cell|/V_cell on "
              "the surface. τ_conv: R_cell/V_cell in the tube of the solve (ΔP = 40 Pa over its length); "
              "τ(100 µm, 40 Pa): the convective time across a 100 µm segment with 40 Pa across it "
              "(`FreeTravel.tau_conv(length, delta_P)`).", "",
              "| cell | resolution | tube (R_cell) | gap (nm) | V_cell/V̄ | resistance | rigidity | τ_conv (ms) | "
              "τ(100 µm, 40 Pa) (ms) |", "|---|---|---|---|---|---|---|---|---|"]
        for q in ft:
            L.append(f"| {q['cell']} | {q['resolution']} | {q['length']:g} | {q['gap_nm']:g} | {q['ratio']:.4f} | "
                     f"{q['resistance']:.3f} | {q['rigidity']:.1e} | {q['tau_conv'] * 1e3:.3f} | "
                     f"{q['tau_100um_40Pa'] * 1e3:.3f} |")
    (OUT / "transit_viscous.md").write_text("\n".join(L) + "\n")
    print("\n".join(L))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--part", default="all", choices=["limit", "refine", "a1", "pressure", "default", "a1_default",
                                                   "gamma", "plasma_mesh", "edge", "lubrication", "free", "all"])
    ap.add_argument("--report", action="store_true", help="only write the page from the cached runs")
    a = ap.parse_args()
    if not a.report:
        run(a.part)
    report()


if __name__ == "__main__":
    main()
