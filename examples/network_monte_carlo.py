"""Pulmonary capillary network Monte Carlo with the shipped transit surrogate.

Copy this script and change the ASSUMPTIONS block. It passes neutrophils through 40–100
capillary segments each. Each segment has its own geometry (R_min, a) and pressure drop.
The cell's G and μ are drawn from the Table 1 calibration for the chosen fMLP level. The
whole-pass transit times carry both the posterior of the cell and the surrogate's own
uncertainty. They are set next to Hogg et al. 1994, who found neutrophils 60–100× slower
than erythrocytes.

    python examples/network_monte_carlo.py [--cells 20000] [--out DIR]

What each segment does:
- a segment wider than the surrogate's box (R* = R_min/R_cell > 0.8) hardly deforms the cell.
  The cell crosses it with the blood, in an erythrocyte's segment time;
- otherwise the surrogate's outcome classifier gives p(blocked), p(snap), p(creep), and the
  segment's outcome is drawn from them. A blocked cell raises the segment pressure by a
  factor drawn from 2–4 (Huang 2001: +100–300 %) and the outcome is drawn again; a cell
  still blocked is retained: it counts as sequestered and gets no transit time. (The static
  criterion ΔP ≤ ΔP_crit = 2γ(1/R_min − 1/R_cell) is not used: FE cells pass up to ~1.2 ×
  above it, docs/validation/surrogate_wide.md; its share is reported for comparison);
- a cell that snaps through passes within a few time steps: an erythrocyte's segment time;
- a cell that creeps takes the surrogate's T (log-normal around its median, with the
  surrogate's σ).

The default surrogate is the wide one (data/transit_surrogate_wide.h5, γ* up to 2.5):
at ~10 Pa per segment γ* is 0.5–3, beyond the shipped surrogate's 0.7. Queries outside
its box are clipped to the edge, and the share of clipped segments is reported.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

# ---------------------------------------------------------------- ASSUMPTIONS
R_CELL = 4.0  # µm (Bathe 2002)
GAMMA = 31.0  # pN/µm (paper)
# capillary radius: human 1–7.5 µm, mean 3.7 µm (Doerschuk 1993, via Bathe 2002). ASSUMPTION: log-normal
# with that mean and log-sd 0.35, truncated to [1, 7.5]
R_MEAN, R_LOGSD, R_LO, R_HI = 3.7, 0.35, 1.0, 7.5
# radius of curvature of the constriction. ASSUMPTION: log-uniform between 4 and 20 µm (the paper used 5 and
# 20; below 4 µm, a* = a/R_cell < 1, the surrogates are not trained)
A_LO, A_HI = 4.0, 20.0
# segment pressure drop ~10 Pa (Huang 2001). ASSUMPTION: log-normal, median 10 Pa, log-sd 0.3
DP_MEDIAN, DP_LOGSD = 10.0, 0.3
DP_RISE = (2.0, 4.0)  # pressure rises 100–300 % when a neutrophil blocks (Huang 2001)
SEGMENTS = (40, 100)  # per pass (Huang 2001)
# erythrocyte: 1.37 s over ~60 segments (Hogg 1988, dog). ASSUMPTION: the same per-segment time in humans
RBC_SEGMENT_S = 1.37 / 60
HOGG_RATIO = (60.0, 100.0)  # neutrophil / erythrocyte transit time (Hogg 1994)
# the FE oracle's horizon: a cell not through by T* = TΔP/μ = 2000 counts as blocked
# (oracle.experiments.transit, t_star_max), so a drawn T* beyond it does too
T_STAR_HORIZON = 2000.0
# ------------------------------------------------------------------------------


def truncated_lognormal(rng, median, logsd, lo, hi, n):
    out = np.empty(0)
    while len(out) < n:
        x = median * np.exp(logsd * rng.standard_normal(2 * n))
        out = np.concatenate([out, x[(x >= lo) & (x <= hi)]])
    return out[:n]


def posterior_levels(summary_json):
    """Medians and log-sds of G, μ per fMLP level from a calibration summary (log-normal approximation)."""
    s = json.loads(Path(summary_json).read_text())
    out = {}
    for row in s["levels"]:
        lv = {}
        for k in ("G_Pa", "mu_Pa_s"):
            m, lo, hi = row[k]["median"], row[k]["lo95"], row[k]["hi95"]
            lv[k] = (m, (np.log(hi) - np.log(lo)) / 3.92)
        out[row["fmlp_M"]] = lv
    return out


def segment_outcomes(sur, G, dP, R, a, rng):
    """Outcome (0 blocked, 1 snap, 2 creep) and T* of each segment. The outcome is drawn
    from the surrogate's classifier, T* of a creeping cell from its log-normal prediction
    (fast path); a drawn T* beyond the oracle's horizon counts as blocked, as the oracle
    counts it. Also the mask of queries clipped to the surrogate's box."""
    X, clipped = groups(sur, G, dP, R, a)
    p = sur.predict_proba(X)
    u = rng.random(len(G))
    outcome = np.where(u < p[:, 0], 0, np.where(u < p[:, 0] + p[:, 1], 1, 2))
    T_star = np.full(len(G), np.nan)
    c = outcome == 2
    m, s_log = sur.table_.predict_log(X[c], return_std=True)
    with np.errstate(over="ignore"):  # where the surrogate knows nothing, exp overflows to inf: blocked
        T_star[c] = np.exp(m + s_log * rng.standard_normal(c.sum()))
    outcome[c & (T_star > T_STAR_HORIZON)] = 0
    return outcome, T_star, clipped


def groups(sur, G, dP, R, a):
    """(G*, R*, a*, γ*) of the segments, clipped to the surrogate's trained box, and the
    mask of the clipped ones."""
    g = GAMMA * 1e-6 / (dP * R * 1e-6)
    return sur.clip_to_box(np.stack([G / dP, R / R_CELL, a / R_CELL, g], axis=-1))


def simulate(sur, level, n_cells, rng):
    """Whole-pass times (s) of ``n_cells`` cells for one fMLP level; NaN = retained."""
    nseg = rng.integers(SEGMENTS[0], SEGMENTS[1] + 1, size=n_cells)
    total = int(nseg.sum())
    cell = np.repeat(np.arange(n_cells), nseg)
    # the cell's properties: one posterior draw per cell (G and μ correlated through λ = μ/G fixed in the paper model)
    zG = rng.standard_normal(n_cells)
    G = level["G_Pa"][0] * np.exp(level["G_Pa"][1] * zG)
    mu = level["mu_Pa_s"][0] * np.exp(level["mu_Pa_s"][1] * zG)
    R = truncated_lognormal(rng, R_MEAN, R_LOGSD, R_LO, R_HI, total)
    a = np.exp(rng.uniform(np.log(A_LO), np.log(A_HI), total))
    dP = DP_MEDIAN * np.exp(DP_LOGSD * rng.standard_normal(total))
    T = np.full(total, RBC_SEGMENT_S)
    wide = R / R_CELL > sur.box_hi_[1]  # hardly deformed: crosses with the blood
    d = np.flatnonzero(~wide)
    Gd, mud = G[cell[d]], mu[cell[d]]
    outcome, T_star, clipped = segment_outcomes(sur, Gd, dP[d], R[d], a[d], rng)
    blocked_first = outcome == 0
    # a blocked cell raises the segment pressure (Huang 2001) and is tried again
    b = np.flatnonzero(blocked_first)
    dP_d = dP[d].copy()
    dP_d[b] *= rng.uniform(*DP_RISE, len(b))
    outcome[b], T_star[b], clipped[b] = segment_outcomes(sur, Gd[b], dP_d[b], R[d[b]], a[d[b]], rng)
    retained = outcome == 0
    creep = outcome == 2  # a snap-through passes within a few time steps: an erythrocyte's segment time
    T[d[creep]] = T_star[creep] * mud[creep] / dP_d[creep]
    T[d[retained]] = np.nan
    per_cell = np.bincount(cell, weights=np.where(np.isnan(T), 0.0, T), minlength=n_cells)
    lost = np.bincount(cell[d], weights=retained.astype(float), minlength=n_cells) > 0
    rbc = nseg * RBC_SEGMENT_S
    static = 2.0 * GAMMA * 1e-6 * (1.0 / (R[d] * 1e-6) - 1.0 / (R_CELL * 1e-6)) >= dP[d]
    return dict(T=np.where(lost, np.nan, per_cell), rbc=rbc, segments=total,
                clipped_share=float(np.mean(clipped)) if len(d) else 0.0, deforming_share=float(len(d) / total),
                retained_share=float(lost.mean()), blocked_share=float(blocked_first.mean()) if len(d) else 0.0,
                static_blocked_share=float(static.mean()) if len(d) else 0.0,
                snap_share=float(np.mean(outcome == 1)) if len(d) else 0.0)


def main():
    from surrogate.transit import TransitEmulator

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cells", type=int, default=20000, help="cells per fMLP level (x 40-100 segments each)")
    ap.add_argument("--surrogate", default=str(ROOT / "data" / "transit_surrogate_wide.h5"),
                    help="transit surrogate with its fast path (default: the wide one, gamma* <= 2.5)")
    ap.add_argument("--calibration", default=str(ROOT / "docs" / "validation" / "calibration_runs" / "real_paper"
                                                 / "summary.json"), help="summary.json of transit calibrate")
    ap.add_argument("--out", default=str(ROOT / "docs" / "examples"))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    sur = TransitEmulator.load(args.surrogate)
    levels = posterior_levels(args.calibration)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results, lines = {}, []
    t0 = time.perf_counter()
    n_seg = 0
    for lev, prm in levels.items():
        r = simulate(sur, prm, args.cells, rng)
        n_seg += r["segments"]
        ok = np.isfinite(r["T"])
        ratio = r["T"][ok] / r["rbc"][ok]
        q = np.percentile(r["T"][ok], [5, 25, 50, 75, 95])
        results[lev] = dict(quantiles_s=q.tolist(), ratio_median=float(np.median(ratio)),
                            ratio_iqr=np.percentile(ratio, [25, 75]).tolist(), retained_share=r["retained_share"],
                            blocked_segment_share=r["blocked_share"], static_blocked_share=r["static_blocked_share"],
                            snap_share=r["snap_share"], deforming_share=r["deforming_share"],
                            clipped_share=r["clipped_share"], T=r["T"][ok], ratio=ratio)
        lines.append(f"{lev:g} M fMLP: whole pass median {q[2]:.3g} s (5-95 %: {q[0]:.3g}-{q[4]:.3g} s); "
                     f"neutrophil/erythrocyte median {np.median(ratio):.3g} (Hogg 1994: 60-100); cells retained "
                     f"{100 * r['retained_share']:.1f} %; of the deforming segments "
                     f"({100 * r['deforming_share']:.0f} % of all): blocked at first {100 * r['blocked_share']:.1f} % "
                     f"(static criterion {100 * r['static_blocked_share']:.1f} %), snap {100 * r['snap_share']:.1f} %, "
                     f"clipped to the surrogate box {100 * r['clipped_share']:.1f} %")
    wall = time.perf_counter() - t0
    lines.append(f"{n_seg:,} segments in {wall:.2f} s ({n_seg / wall:,.0f} segments/s)")
    print("\n".join(lines))
    _figure(results, out / "network_monte_carlo.png")
    md = ["# Capillary network Monte Carlo (generated by examples/network_monte_carlo.py)", "",
          f"{args.cells} cells per fMLP level, seed {args.seed}; assumptions in the script's ASSUMPTIONS block.", ""]
    md += [f"- {ln}" for ln in lines]
    clip = max(v["clipped_share"] for v in results.values())
    md += ["", f"Surrogate: `{Path(args.surrogate).name}` (fourth feature {sur.gamma_feature}). Read with care: "
           f"up to {100 * clip:.1f} % of the deforming segments lie outside its trained box (R_min below "
           f"{sur.box_lo_[1] * R_CELL:.3g} µm, a below {np.exp(sur.box_lo_[2]) * R_CELL:.3g} µm, or tension and "
           "pressure beyond its range) and are evaluated at the box edge. Next to blocking its T is uncertain "
           "by a factor of several (docs/validation/surrogate_wide.md); that uncertainty is in the histograms.",
           "", "![network](network_monte_carlo.png)", ""]
    (out / "network_monte_carlo.md").write_text("\n".join(md))
    (out / "network_monte_carlo.json").write_text(json.dumps(
        {str(k): {kk: vv for kk, vv in v.items() if kk not in ("T", "ratio")} for k, v in results.items()}
        | dict(segments=n_seg, wall_s=wall, lines=lines), indent=1))


def _figure(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for lev, r in results.items():
        bins = np.geomspace(max(np.percentile(r["T"], 0.5), 1e-2), np.percentile(r["T"], 99.5), 60)
        axes[0].hist(r["T"], bins=bins, histtype="step", density=True, label=f"{lev:g} M fMLP")
        rb = np.geomspace(max(np.percentile(r["ratio"], 0.5), 0.1), np.percentile(r["ratio"], 99.5), 60)
        axes[1].hist(r["ratio"], bins=rb, histtype="step", density=True, label=f"{lev:g} M fMLP")
    axes[1].axvspan(*HOGG_RATIO, color="0.85", label="Hogg 1994: 60–100")
    for ax, xl in zip(axes, ("whole-pass transit time (s)", "neutrophil / erythrocyte transit time")):
        ax.set_xscale("log")
        ax.set_xlabel(xl)
        ax.legend(fontsize=8)
    axes[0].set_ylabel("density")
    fig.suptitle("Capillary network Monte Carlo: 40–100 segments a pass, surrogate + calibration posterior", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
