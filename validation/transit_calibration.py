"""Validation of the transit-time calibration (``inference.transit_model.TransitModel``)
against fresh FE transit runs (never in the surrogate's training stores) at the
resolution of those stores (``default``: at ``coarse`` the cell misses the elastic
snap-through that ``default`` runs show near the snap boundary, so coarse data carry
outcomes the surrogate's classifier was never meant to predict), in parts:

* ``pool``: the FE runs: every row of the recovery data set and of the SBC data sets,
  run through the campaign executor into ``docs/validation/transit_calibration_pool.h5``
  (keyed by their groups, so a rerun resumes; ``--chunk`` runs at most that many and
  returns, ``--n`` SBC data sets);
* ``recovery``: known (G, μ, γ) at three fMLP levels (the paper's G = 185, 625, 1350 Pa,
  λ = 1/6 s, γ = 31 pN/µm), four capillaries per level, 10 % noise on T and a 30 s
  observation window; models ``shared`` and ``paper``: truth inside the 95 % intervals?
* ``sbc``: simulation-based calibration with model ``shared``: per data set θ from the
  prior (truncated to the surrogate's box at the design's rows), two capillaries per
  level at three levels, FE T* at the rows' groups, T = T* μ/ΔP with 10 % log-normal
  noise, censored past T_max = 300 s; one posterior per data set (16 walkers, DE moves,
  the calibration's convergence gate); coverage of the central 50 / 90 / 95 % intervals
  and rank histograms.

    OMP_NUM_THREADS=1 python -m validation.transit_calibration --part pool [--n 200] [--chunk 60] [--workers 2]
    python -m validation.transit_calibration --part recovery|sbc|report [--n 200]

(``sbc`` keeps the posteriors already in the json and adds those of data sets whose FE
runs have arrived since; ``report`` rewrites the page from the json.)

Outputs: docs/validation/transit_calibration.{md,json} (recovery and sbc sections;
the json keeps both parts), transit_calibration_ranks.png.
"""

from __future__ import annotations

import argparse
import json
import math
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from validation._report import OUT  # noqa: E402

POOL = OUT / "transit_calibration_pool.h5"
RESOLUTION = "default"  # the surrogate's training resolution
LEVELS = (0.0, 1e-9, 1e-6)
SD_REL = 0.10
# recovery: the paper's values (Bathe 2002: mu = G / 6 s, gamma = 31 pN/um)
TRUTH = dict(G=(185.0, 625.0, 1350.0), lam=1.0 / 6.0, gamma=31e-6)
# capillaries (R_cell, R_min, a in um; dP in Pa)
# chosen where the surrogate's p_snap < 0.02 at every level of the truth: a default-resolution
# snap-through passes in ~1e-7 s, a time no transit measurement reports (the data files'
# plausible range starts at 1 µs)
REC_ROWS = ((4.0, 2.4, 8.0, 40.0), (4.0, 2.8, 40.0, 40.0), (4.0, 2.6, 16.0, 50.0), (4.0, 2.8, 20.0, 60.0))
REC_T_MAX = 30.0
SBC_ROWS = ((4.0, 2.4, 8.0, 40.0), (4.0, 2.8, 40.0, 60.0))
SBC_T_MAX = 300.0
SBC_SEED = 5000


def _emulator():
    from surrogate.transit import TransitEmulator

    return TransitEmulator.load(ROOT / "data" / "transit_surrogate.h5")


def _prior():
    from inference.data import tension_prior

    return tension_prior(ROOT / "data" / "measured" / "cortical_tension.csv")


def design(rows, T_max, n_rep=1):
    """TransitData of the design (one row per level and capillary; T placeholders)."""
    from inference.data import TransitData

    lev = np.repeat(LEVELS, len(rows) * n_rep)
    r = np.array([rows[k % len(rows)] for k in range(len(lev))], float)
    n = len(lev)
    return TransitData(lev, r[:, 0] * 1e-6, r[:, 1] * 1e-6, r[:, 2] * 1e-6, r[:, 3], np.ones(n, bool), np.ones(n),
                       np.full(n, T_max), np.full(n, SD_REL), path="design")


def model_for(data, kind="shared", em=None):
    from inference.transit_model import TransitModel

    return TransitModel(em or _emulator(), kind, LEVELS, _prior(), data)


def points_of(model, theta):
    """Campaign points (1/G*, R*, a*, γ*) of every row at θ (ndim,), and log(μ/ΔP) per row."""
    X, logscale = model._rows(np.asarray(theta)[None, :])
    pts = [dict(inv_G_star=float(1.0 / x[0]), R_star=float(x[1]), a_star=float(x[2]), gamma_star=float(x[3]))
           for x in X[0]]
    return pts, logscale[0]


def truth_theta():
    return np.concatenate([np.log(TRUTH["G"]), [math.log(TRUTH["lam"]), math.log(TRUTH["gamma"])]])


def sbc_draws(model, n):
    """(θ (n, ndim), noise ε (n, rows)): data set j from the generator seeded SBC_SEED + j."""
    th, eps = [], []
    for j in range(n):
        rng = np.random.default_rng(SBC_SEED + j)
        th.append(model.sample_prior(1, rng)[0])
        eps.append(rng.standard_normal(len(model.data)))
    return np.array(th), np.array(eps)


def all_points(n):
    em = _emulator()
    rec = model_for(design(REC_ROWS, REC_T_MAX), em=em)
    pts = points_of(rec, truth_theta())[0]
    sbc = model_for(design(SBC_ROWS, SBC_T_MAX), em=em)
    th, _ = sbc_draws(sbc, n)
    for t in th:
        pts += points_of(sbc, t)[0]
    return pts


def part_pool(n, chunk, workers=1):
    from oracle.campaign import run_campaign

    pts = all_points(n)
    t0 = time.perf_counter()
    s = run_campaign(pts, str(POOL), resolution=RESOLUTION, workers=workers, limit=chunk, progress=False)
    compact_pool()
    print(json.dumps(dict(points=len(pts), **s.as_dict(), wall=time.perf_counter() - t0)), flush=True)
    return s


def compact_pool(path=POOL):
    """Rewrite the pool without the runs' time histories (50 kB a coarse run with them,
    7 kB without; this validation reads only status and T*). The keys, and so the
    campaign's resume, are unchanged. Holds the campaign's writer lock meanwhile."""
    import dataclasses
    import os

    from oracle.campaign import _WriterLock
    from oracle.store import SampleStore

    if not Path(path).exists():
        return
    tmp = Path(str(path) + ".compact.tmp")
    with _WriterLock(str(path)):
        tmp.unlink(missing_ok=True)
        with SampleStore(str(path), "r") as st:
            if not any(len(r.histories) for r in st.records()):
                return
            prov = dict(st.provenance, made_by="python -m validation.transit_calibration --part pool",
                        design="the rows of the recovery and SBC data sets (validation/transit_calibration.py)",
                        resolution=RESOLUTION, histories="dropped (compact_pool)")
            with SampleStore(str(tmp), "a") as out:
                out.set_provenance(prov)
                for rec in st.records():
                    out.append(dataclasses.replace(rec, histories={}))
        os.replace(tmp, path)


def fe_outcomes(points):
    """(status, T*) of the pool's run at each point; ('missing', NaN) where not yet run."""
    from oracle.campaign import make_job
    from oracle.store import SampleStore

    out = []
    if not POOL.exists():
        return [("missing", math.nan)] * len(points)
    with SampleStore(str(POOL), "r") as st:
        keys = set(st.keys())
        for p in points:
            k = make_job(p, RESOLUTION).key
            if k not in keys:
                out.append(("missing", math.nan))
                continue
            r = st.get(k)
            out.append((r.status, float(r.outputs.get("T_star", math.nan))))
    return out


def synth_data(base, outcomes, logscale, eps, T_max):
    """The observed rows from FE outcomes: T = T* μ/ΔP e^{σε}; censored (not passed) when
    the FE cell blocked or T > T_max. None if a run failed or is missing."""
    from dataclasses import replace

    if any(s not in ("passed", "blocked") for s, _ in outcomes):
        return None
    T = np.array([math.exp(math.log(t) + ls + SD_REL * e) if s == "passed" else math.inf
                  for (s, t), ls, e in zip(outcomes, logscale, eps)])
    passed = T <= T_max
    return replace(base, passed=passed, T=np.where(passed, T, np.nan), path=f"synthetic (FE {RESOLUTION})")


def _posterior(model, seed, walkers=16, max_steps=20000, check_every=500):
    import tempfile

    from inference.mcmc import run

    with tempfile.TemporaryDirectory() as d:
        return run(model, f"{d}/c.h5", nwalkers=walkers, max_steps=max_steps, check_every=check_every, seed=seed)


def part_recovery():
    from inference.calibrate import summarise

    em = _emulator()
    base = design(REC_ROWS, REC_T_MAX)
    m0 = model_for(base, em=em)
    pts, logscale = points_of(m0, truth_theta())
    outc = fe_outcomes(pts)
    rng = np.random.default_rng(7)
    data = synth_data(base, outc, logscale, rng.standard_normal(len(pts)), REC_T_MAX)
    if data is None:
        raise SystemExit(f"recovery: FE runs missing or failed: {[s for s, _ in outc]}")
    write_synthetic_csv(data)
    res_all = {}
    for kind in ("shared", "paper"):
        model = model_for(data, kind, em)
        t0 = time.perf_counter()
        res = _posterior(model, seed=11, walkers=32, max_steps=60000)
        s = summarise(model, res)
        s["wall_s"] = time.perf_counter() - t0
        truth = dict(G_Pa=list(TRUTH["G"]), mu_Pa_s=[g * TRUTH["lam"] for g in TRUTH["G"]],
                     gamma_pN_per_um=[TRUTH["gamma"] * 1e6] * 3, lambda_s=[TRUTH["lam"]] * 3)
        inside = {}
        for key, tv in truth.items():
            inside[key] = [bool(row[key]["lo95"] * (1 - 1e-9) <= v <= row[key]["hi95"] * (1 + 1e-9))
                           for row, v in zip(s["levels"], tv)]
        res_all[kind] = dict(summary=s, truth=truth, inside=inside)
    fe = [dict(point=p, status=st, T_star=t) for p, (st, t) in zip(pts, outc)]
    return dict(fe_runs=fe, data=dict(T_s=data.T.tolist(), passed=data.passed.tolist(), T_max_s=REC_T_MAX,
                                      sd_rel=SD_REL, rows=[list(r) for r in REC_ROWS]), models=res_all)


def coverage(samples, truth) -> dict:
    """Whether ``truth`` (ndim,) lies in the central 50 / 90 / 95 % intervals of ``samples``
    (n, ndim), per parameter (``in50``, ``in90``, ``in95``), and its rank (the fraction of
    samples below it)."""
    out = {}
    for q in (50, 90, 95):
        lo, hi = np.percentile(samples, [50 - q / 2, 50 + q / 2], axis=0)
        out[f"in{q}"] = ((lo <= truth) & (truth <= hi)).tolist()
    out["rank"] = np.mean(samples < truth, axis=0).tolist()
    return out


def part_sbc(n, previous=None, save=None):
    """SBC posteriors of data sets 0..n-1 whose FE runs are all in the pool (data sets done
    in ``previous``, an earlier result, are kept, not redone); ``save(result)`` is called
    every 10 posteriors (a killed run keeps what it had)."""
    em = _emulator()
    base = design(SBC_ROWS, SBC_T_MAX)
    m0 = model_for(base, em=em)
    th, eps = sbc_draws(m0, n)
    prev = previous or {}
    rows, skipped, missing = list(prev.get("rows", [])), [], []
    done = {r["j"] for r in rows}
    t0 = time.perf_counter()
    wall0 = float(prev.get("wall_s", 0.0))

    def result():
        return dict(n_requested=n, names=m0.names, rows=sorted(rows, key=lambda r: r["j"]), skipped=skipped,
                    missing=len(missing), wall_s=wall0 + time.perf_counter() - t0)

    for j in range(n):
        if j in done:
            continue
        pts, logscale = points_of(m0, th[j])
        outc = fe_outcomes(pts)
        if any(st == "missing" for st, _ in outc):
            missing.append(j)
            continue
        data = synth_data(base, outc, logscale, eps[j], SBC_T_MAX)
        if data is None:
            skipped.append(dict(j=j, statuses=[s for s, _ in outc]))
            continue
        model = model_for(data, "shared", em)
        warnings.simplefilter("ignore")
        res = _posterior(model, seed=SBC_SEED + j, walkers=16, max_steps=20000, check_every=500)
        r = dict(j=j, converged=bool(res.converged), steps=int(res.n_steps), tau_max=float(np.max(res.tau)),
                 n_samples=int(len(res.samples)), censored=int((~data.passed).sum()),
                 fe_status=[s for s, _ in outc], truth=th[j].tolist())
        r.update(coverage(res.samples, th[j]))
        rows.append(r)
        if len(rows) % 10 == 0:
            print(f"sbc: {len(rows)} posteriors, {time.perf_counter() - t0:.0f} s", flush=True)
            if save:
                save(result())
    return result()


RESULTS = OUT / "transit_calibration.json"


def _load_results() -> dict:
    return json.loads(RESULTS.read_text()) if RESULTS.exists() else {}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", choices=["pool", "recovery", "sbc", "report"], required=True)
    ap.add_argument("--n", type=int, default=200, help="SBC data sets")
    ap.add_argument("--chunk", type=int, default=None, help="pool: run at most this many FE runs, then return")
    ap.add_argument("--workers", type=int, default=1, help="pool: campaign workers")
    a = ap.parse_args()
    if a.part == "pool":
        part_pool(a.n, a.chunk, a.workers)
        return
    out = _load_results()
    if a.part == "recovery":
        out["recovery"] = part_recovery()
    elif a.part == "sbc":
        def save(res):
            out["sbc"] = res
            RESULTS.write_text(json.dumps(out, indent=1, default=float))

        out["sbc"] = part_sbc(a.n, out.get("sbc"), save)
    if POOL.exists():
        out["fe_vs_surrogate"] = fe_vs_surrogate()
    if a.part != "report":
        RESULTS.write_text(json.dumps(out, indent=1, default=float))
    report(out)


SYNTHETIC_CSV = ROOT / "data" / "measured" / "synthetic_transit_times.csv"


def write_synthetic_csv(data, path=SYNTHETIC_CSV):
    """The recovery data set as a transit-time CSV (``inference.data.read_transit``), its
    truth and provenance in the notes."""
    L = [f"# SYNTHETIC transit times: FE oracle (run_transit, {RESOLUTION} resolution, inviscid plasma, straight sections "
         "1.25 R_cell) at known parameters, 10 % log-normal noise on T, censored past T_max_s",
         f"# truth: G = {', '.join(f'{g:g}' for g in TRUTH['G'])} Pa at 0, 1e-9, 1e-6 M; lambda = mu/G = "
         f"{TRUTH['lam']:.6g} s; gamma = {TRUTH['gamma'] * 1e6:g} pN/um",
         "# made by: python -m validation.transit_calibration --part recovery",
         "fmlp_M,R_cell_um,R_min_um,a_um,dP_Pa,status,T_s,T_max_s,sd_rel"]
    for i in range(len(data)):
        ok = bool(data.passed[i])
        L.append(f"{data.fmlp[i]:g},{data.R_cell[i] * 1e6:g},{data.R_min[i] * 1e6:g},{data.a[i] * 1e6:g},"
                 f"{data.dP[i]:g},{'passed' if ok else 'blocked'},{f'{data.T[i]:.5g}' if ok else ''},"
                 f"{data.T_max[i]:g},{data.sd_rel[i]:g}")
    Path(path).write_text("\n".join(L) + "\n")


def _f(d):
    return f"{d['median']:.4g} [{d['lo95']:.4g}, {d['hi95']:.4g}]"


def report(out):
    from validation._report import write_markdown

    L = ["# Transit-time calibration against fresh FE runs (generated by validation/transit_calibration.py)", "",
         "Model: `inference.transit_model.TransitModel` with the shipped surrogate `data/transit_surrogate.h5` "
         f"(fast path). Data: FE transit runs (`run_transit`, {RESOLUTION} resolution) at the rows' groups, made for "
         "this page into `transit_calibration_pool.h5` (never in the surrogate's training stores), "
         f"T = T* μ/ΔP with {100 * SD_REL:g} % log-normal noise; a cell not through by T_max is censored.", ""]
    rec = out.get("recovery")
    if rec:
        n_rows = len(rec["fe_runs"])
        n_cens = int(sum(not v for v in rec["data"]["passed"]))
        L += ["## (a) Recovery of known parameters", "",
              f"Truth: G = {', '.join(f'{g:g}' for g in TRUTH['G'])} Pa at 0, 1e-9, 1e-6 M, λ = μ/G = 1/6 s, "
              f"γ = {TRUTH['gamma'] * 1e6:g} pN/µm (the paper's values). {n_rows} rows: capillaries (R_cell, R_min, a "
              f"µm; ΔP Pa) {', '.join(str(tuple(r)) for r in REC_ROWS)} at each level; window T_max = "
              f"{REC_T_MAX:g} s ({n_cens} rows censored). FE outcomes: "
              + ", ".join(f"{k} {v}" for k, v in _count([r['status'] for r in rec['fe_runs']]).items())
              + f". The data set is `data/measured/{SYNTHETIC_CSV.name}`.", ""]
        for kind, r in rec["models"].items():
            s = r["summary"]
            m = s["mcmc"]
            L += [f"### Model `{kind}`", "", f"{m['n_steps']} steps × {m['nwalkers']} walkers, {m['gate']}; "
                  f"{s['wall_s']:.0f} s.", "",
                  "| fMLP (M) | parameter | truth | median [95 %] | inside |", "|---|---|---|---|---|"]
            for i, row in enumerate(s["levels"]):
                for key, name in (("G_Pa", "G (Pa)"), ("mu_Pa_s", "μ (Pa·s)"), ("lambda_s", "λ (s)"),
                                  ("gamma_pN_per_um", "γ (pN/µm)")):
                    if kind == "paper" and key in ("lambda_s", "gamma_pN_per_um", "mu_Pa_s"):
                        continue
                    L.append(f"| {row['fmlp_M']:g} | {name} | {r['truth'][key][i]:.4g} | {_f(row[key])} | "
                             f"{'yes' if r['inside'][key][i] else 'NO'} |")
            hits = [v for key, vs in r["inside"].items() for v in vs
                    if not (kind == "paper" and key != "G_Pa")]
            L += ["", f"{sum(hits)} of {len(hits)} true values inside their 95 % intervals.", ""]
    sbc = out.get("sbc")
    if sbc:
        L += _sbc_lines(sbc)
    fs = out.get("fe_vs_surrogate")
    if fs:
        L += ["## The FE runs against the surrogate", "",
              f"Over the pool's {fs['n_runs']} runs ({fs['by_status']}): of the {fs['n_creep']} creeping ones "
              f"(T* ≥ 0.02), log(T*_FE / T*_surrogate) has median {fs['log_ratio_median']:+.4f} and central 90 % "
              f"[{fs['log_ratio_q05']:+.4f}, {fs['log_ratio_q95']:+.4f}] ({fs['log_ratio_median'] / SD_REL:.2f} of "
              f"the rows' {100 * SD_REL:g} % noise at the median; |z| > 2 against the surrogate's own sd, median "
              f"{fs['sd_median']:.4f}, in {100 * fs['frac_z_gt2']:.0f} % of the runs). "
              f"{fs['n_snap_fe']} runs snapped (T* < 0.02), where the surrogate's p_snap was > 0.5 for "
              f"{fs['n_snap_agree']} of them; of the creeping runs {fs['n_creep_psnap']} had p_snap > 0.5.", "",
              "The pool is at the resolution of the surrogate's training stores. At `coarse` the outcome "
              "differs near the snap boundary: an earlier coarse pool of this design (1332 runs) had 1 snap where "
              "the classifier gave p_snap > 0.9 to 60 creeping runs, and all 66 of its creeping runs with "
              "p_snap > 0.5 snapped when rerun at `default` (T* ≈ 1e-7). Scored with the outcome mixture, those "
              "coarse rows pulled the posteriors off the truth (coverage 38–46 / 73–83 / 83–91 %). The "
              "self-consistent check (`python -m validation.transit_sbc_selfcheck`, "
              "`transit_sbc_selfcheck.json`: outcomes, creeping times and noise drawn from the likelihood "
              "itself) tests the likelihood and sampler without any FE run.", ""]
    write_markdown("transit_calibration", L)


def fe_vs_surrogate():
    """The pool's FE T* against the surrogate at the same groups (numbers for the page)."""
    from oracle.store import SampleStore

    em = _emulator()
    with SampleStore(str(POOL), "r") as st:
        tab = st.table("transit")
    st_ = np.asarray(tab["status"]).astype(str)
    inv = tab["in.inv_G_star"]
    with np.errstate(divide="ignore"):
        G = np.where(inv == 0, np.inf, 1.0 / inv)
    X = np.stack([G, tab["in.R_star"], tab["in.a_star"], tab["in.gamma_star"]], -1)
    T = np.asarray(tab["out.T_star"], float)
    m, sd = em.predict_log(X, return_std=True)
    p = em.predict_proba(X)
    ok = st_ == "passed"
    creep = ok & (T >= em.snap_threshold)
    snap = ok & (T < em.snap_threshold)
    r = np.log(T[creep]) - m[creep]
    return dict(n_runs=int(len(T)), by_status=_count(st_.tolist()), n_creep=int(creep.sum()),
                log_ratio_median=float(np.median(r)), log_ratio_q05=float(np.percentile(r, 5)),
                log_ratio_q95=float(np.percentile(r, 95)), sd_median=float(np.median(sd[creep])),
                frac_z_gt2=float(np.mean(np.abs(r / sd[creep]) > 2)), n_snap_fe=int(snap.sum()),
                n_snap_agree=int((snap & (p[:, 1] > 0.5)).sum()), n_creep_psnap=int((creep & (p[:, 1] > 0.5)).sum()))


def _count(xs):
    out = {}
    for x in xs:
        out[x] = out.get(x, 0) + 1
    return out


def _sbc_lines(sbc):
    from scipy.stats import chisquare

    rows = sbc["rows"]
    n = len(rows)
    names = sbc["names"]
    L = ["## (b) Simulation-based calibration", ""]
    if not n:
        return L + ["No data set had its FE runs yet.", ""]
    conv = float(np.mean([r["converged"] for r in rows]))
    cov = {q: np.mean([r[f"in{q}"] for r in rows], axis=0) for q in (50, 90, 95)}
    ok = all(abs(cov[q][k] - q / 100) <= 0.05 for q in cov for k in range(len(names)))
    ranks = np.array([r["rank"] for r in rows])
    p_unif = [float(chisquare(np.histogram(ranks[:, k], bins=10, range=(0, 1))[0]).pvalue) for k in range(len(names))]
    cens = np.array([r["censored"] for r in rows])
    fe = _count([s for r in rows for s in r["fe_status"]])
    L += [f"{n} data sets of the {sbc['n_requested']} planned ({sbc.get('missing', 0)} still without all their FE "
          f"runs, {len(sbc['skipped'])} skipped for a failed run); θ from the `shared` model's prior truncated to the "
          f"surrogate's box at the rows; per level the capillaries {', '.join(str(tuple(r)) for r in SBC_ROWS)} "
          f"(R_cell, R_min, a µm; ΔP Pa), window {SBC_T_MAX:g} s. FE outcomes: "
          + ", ".join(f"{k} {v}" for k, v in fe.items())
          + f"; censored rows per data set: mean {cens.mean():.2f} (data sets with any: {np.mean(cens > 0):.0%}). "
          f"One posterior each: 16 walkers, DE moves, gate checked every 500 steps; {100 * conv:.0f} % passed the "
          f"gate (median {np.median([r['steps'] for r in rows]):.0f} steps, max τ median "
          f"{np.median([r['tau_max'] for r in rows]):.0f}); {sbc['wall_s']:.0f} s for the posteriors.", "",
          "| parameter | 50 % interval | 90 % | 95 % |", "|---|---|---|---|"]
    for k, name in enumerate(names):
        L.append(f"| {name} | {100 * cov[50][k]:.0f} % | {100 * cov[90][k]:.0f} % | {100 * cov[95][k]:.0f} % |")
    L += ["", f"Target: nominal ±5 points: {'PASS' if ok else 'FAIL'} (binomial standard error with n = {n}: "
          f"{100 * math.sqrt(0.25 / n):.1f} points at 50 %, {100 * math.sqrt(0.09 / n):.1f} at 90 %, "
          f"{100 * math.sqrt(0.0475 / n):.1f} at 95 %). Ranks of the truth in its posterior, χ² test of "
          "uniformity over 10 bins: p = " + ", ".join(f"{v:.2f}" for v in p_unif)
          + " (parameters in the order above); mean rank (uniform: 0.5 ± " + f"{math.sqrt(1 / 12 / n):.3f}): "
          + ", ".join(f"{np.mean(np.asarray(ranks)[:, k]):.2f}" for k in range(len(names)))
          + ". Rank histograms: `transit_calibration_ranks.png`.", ""]
    _rank_figure(ranks, names)
    return L


def _rank_figure(ranks, names):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = len(names)
    fig, axs = plt.subplots(1, k, figsize=(2.3 * k, 2.4), squeeze=False)
    for j in range(k):
        ax = axs[0, j]
        ax.hist(ranks[:, j], bins=10, range=(0, 1), color="0.4")
        ax.axhline(len(ranks) / 10, color="C3", lw=0.8)
        ax.set_title(names[j], fontsize=8)
        ax.set_xlabel("rank of truth", fontsize=7)
        ax.tick_params(labelsize=6)
    fig.tight_layout()
    fig.savefig(OUT / "transit_calibration_ranks.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
