"""Indentation emulator validation (issue 6): fit on data/indent_train.h5, score on
data/indent_test.h5 (never fitted on): RMS error of the force history relative to the
peak force, and the stiffness error, per test run. Writes data/indent_emulator.h5 and
docs/validation/indent_emulator.{md,json}.

    python -m validation.indent_emulator
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from oracle import __version__  # noqa: E402
from oracle.store import SampleStore  # noqa: E402
from oracle.campaign import INDENT_BOX  # noqa: E402
from surrogate.indent import IndentEmulator  # noqa: E402
from validation._report import write_outputs  # noqa: E402

DATA = ROOT / "data"


def main():
    warnings.simplefilter("ignore")
    X, F, s, d, K, st = IndentEmulator.curves_from_store(DATA / "indent_train.h5")
    box = [np.exp([v[0] for v in INDENT_BOX.values()]).tolist(), np.exp([v[1] for v in INDENT_BOX.values()]).tolist()]
    em = IndentEmulator(box=box, n_restarts=3)
    t0 = time.perf_counter()
    em.fit(X, F, s, d, K)
    fit_s = time.perf_counter() - t0
    em.save(DATA / "indent_emulator.h5", provenance=dict(store="data/indent_train.h5", n_runs=int(len(X)),
                                                          oracle_version=__version__, fit_seconds=round(fit_s, 1),
                                                          generated_by="python -m validation.indent_emulator"))
    Xt, Ft, _, _, Kt, stt = IndentEmulator.curves_from_store(DATA / "indent_test.h5")
    ok = stt == "ok"
    Fp, V = em.predict(Xt[ok], return_var=True)
    peak = Ft[ok].max(1)
    rms = np.sqrt(np.mean((Fp - Ft[ok]) ** 2, 1)) / peak
    kp, ks = em.predict_stiffness(Xt[ok], return_std=True)
    kerr = kp / Kt[ok] - 1
    z = np.abs(kp - Kt[ok]) / ks
    zc = np.abs(Fp - Ft[ok]) / np.sqrt(np.maximum(V, 1e-300))
    # the same without the GP's white noise (the oracle's run-to-run jitter): intervals for the smooth mean
    _, ks_lat = em.predict_stiffness(Xt[ok], return_std=True, latent=True)
    _, V_lat = em.predict(Xt[ok], return_var=True, latent=True)
    z_lat = np.abs(kp - Kt[ok]) / ks_lat
    zc_lat = np.abs(Fp - Ft[ok]) / np.sqrt(np.maximum(V_lat, 1e-300))
    loo = em.loo_z()  # leave-one-out on the training runs: columns log P, log k*, scores
    log_err = np.log(Kt[ok] / kp)
    z_signed = (Kt[ok] - kp) / ks
    outside = [(float(zz), x) for zz, x in zip(z_signed, Xt[ok]) if abs(zz) > 1.96]
    n_out = len(outside)
    # the test design's parts: the first 96 runs were seen before the variance model (BIC amplitude,
    # cross-validated curve factors) was chosen, the last 64 (seed 43) only after
    first = np.flatnonzero(ok) < 96
    parts = {"first 96 (LHS seeds 41, 42)": first, "last 64 (LHS seed 43)": ~first}
    by_part = {k: dict(n=int(m.sum()), inside=int(np.sum(z[m] <= 1.96)), z2_mean=float(np.mean(z_signed[m] ** 2)))
               for k, m in parts.items() if m.any()}
    unload = em._unloading()
    regions = {"loading": np.broadcast_to(~unload, zc.shape),
               "unloading, FE force > 0": np.broadcast_to(unload, zc.shape) & (Ft[ok] > 0),
               "unloading, FE force 0 (after lift-off)": np.broadcast_to(unload, zc.shape) & (Ft[ok] <= 0)}
    by_region = {k: dict(n=int(m.sum()), coverage95=float(np.mean(zc[m] <= 1.96)), z2_mean=float(np.mean(zc[m] ** 2)))
                 for k, m in regions.items() if m.any()}
    data = dict(n_train=em.n_train_, n_failed_train=em.n_failed_, n_test=int(ok.sum()), n_failed_test=int((~ok).sum()),
                components=int(len(em.components_)), explained=float(em.explained_[-1]), fit_s=fit_s,
                rms_over_peak=dict(median=float(np.median(rms)), max=float(rms.max())),
                stiffness_rel_err=dict(median=float(np.median(np.abs(kerr))), max=float(np.abs(kerr).max())),
                stiffness_coverage95=float(np.mean(z <= 1.96)), curve_point_coverage95=float(np.mean(zc <= 1.96)),
                stiffness_coverage95_latent=float(np.mean(z_lat <= 1.96)),
                curve_point_coverage95_latent=float(np.mean(zc_lat <= 1.96)),
                stiffness_noise_sd_log=float(np.sqrt(em.gp_noise_[1])),
                stiffness_test_log_error=dict(mean=float(log_err.mean()), sd=float(log_err.std(ddof=1))),
                stiffness_test_z2_mean=float(np.mean(z_signed**2)), stiffness_by_design_part=by_part,
                curve_points_by_region=by_region, amplitude_terms=[int(t) for t in em.gp_terms_],
                variance_edges=[float(e) for e in em.var_edges_], variance_factors=em.var_factor_.tolist(),
                stiffness_variance_factor=float(em.stiffness_var_factor_),
                loo_train=dict(stiffness_z2_mean=float(np.mean(loo[:, 1] ** 2)),
                               stiffness_coverage95=float(np.mean(np.abs(loo[:, 1]) <= 1.96)),
                               peak_coverage95=float(np.mean(np.abs(loo[:, 0]) <= 1.96)),
                               scores_coverage95=float(np.mean(np.abs(loo[:, 2:]) <= 1.96))),
                per_run=[dict(lam_V_over_R=float(x[0]), gamma_over_GR=float(x[1]), rms_over_peak=float(r),
                              stiffness_rel_err=float(e)) for x, r, e in zip(Xt[ok], rms, kerr)])
    pf = lambda c: "PASS" if c else "FAIL"  # noqa: E731
    L = ["# Indentation emulator against held-out FE runs (generated by validation/indent_emulator.py)", "",
         f"Fitted on data/indent_train.h5 ({em.n_train_} runs, {em.n_failed_} failed left out) in {fit_s:.1f} s: "
         f"log peak force, log stiffness and {len(em.components_)} principal components of the force shape "
         f"({100 * em.explained_[-1]:.5f} % of its variance), one GP each over (log λV/R, log γ/(GR)). Scored on "
         f"data/indent_test.h5 ({int(ok.sum())} runs; {int((~ok).sum())} failed). Oracle {__version__}.", "",
         "| metric | median | max | target | |", "|---|---|---|---|---|",
         f"| RMS force error / peak force | {100 * np.median(rms):.3f} % | {100 * rms.max():.3f} % | ≤ 1 % | "
         f"{pf(rms.max() <= 0.01)} |",
         f"| stiffness error | {100 * np.median(np.abs(kerr)):.3f} % | {100 * np.abs(kerr).max():.3f} % | ≤ 0.3 % | "
         f"{pf(np.abs(kerr).max() <= 0.003)} |", "",
         f"95 % predictive intervals of an FE run (the GP's latent variance plus its fitted white noise, the "
         f"oracle's run-to-run jitter, sd {100 * data['stiffness_noise_sd_log']:.2f} % in the stiffness) contain "
         f"{100 * data['stiffness_coverage95']:.0f} % of the test stiffnesses and "
         f"{100 * data['curve_point_coverage95']:.0f} % of the test force samples; without the noise (`latent=True`, "
         f"intervals for the smooth mean) {100 * data['stiffness_coverage95_latent']:.0f} % and "
         f"{100 * data['curve_point_coverage95_latent']:.0f} %.", "",
         f"Leave-one-out on the training runs (closed form, `IndentEmulator.loo_z`): the 95 % intervals contain "
         f"{100 * data['loo_train']['stiffness_coverage95']:.0f} % of the stiffnesses (mean z² "
         f"{data['loo_train']['stiffness_z2_mean']:.2f}), {100 * data['loo_train']['peak_coverage95']:.0f} % of the "
         f"peak forces and {100 * data['loo_train']['scores_coverage95']:.0f} % of the shape scores. On the test runs "
         f"the stiffness error is {100 * data['stiffness_test_log_error']['mean']:+.2f} % ± "
         f"{100 * data['stiffness_test_log_error']['sd']:.2f} % (mean ± sd); the test z-scores of the stiffness "
         f"(FE minus emulator over the predictive sd) have mean z² {data['stiffness_test_z2_mean']:.2f}, and "
         f"{n_out} of {len(z)} lie outside ±1.96"
         + (": " + ", ".join(f"{zz:+.2f} at (λV/R, γ/(GR)) = ({x[0]:.3g}, {x[1]:.3g})" for zz, x in outside)
            if outside else "") + ".", "",
         "By part of the test design: "
         + "; ".join(f"{k}: {v['inside']} / {v['n']} inside (mean z² {v['z2_mean']:.2f})" for k, v in by_part.items())
         + ". The amplitude of each GP is A s(z), log s a polynomial in z with 0, 2 or 5 terms, the one of smallest "
         f"BIC for log P and log k* (chosen: {em.gp_terms_[0]} and {em.gp_terms_[1]} terms) and constant for the "
         f"shape scores. The log-stiffness variance is multiplied by {float(em.stiffness_var_factor_):.3f}, the mean z² "
         f"of an {em.cv_folds}-fold cross-validation on the training runs that refits the hyperparameters (the "
         "closed-form leave-one-out above keeps them).", "",
         "Force samples by part of the curve (95 % intervals; the curve's variance is multiplied by factors "
         f"from {em.cv_folds}-fold cross-validation on the training runs, by stroke and predicted level F*/P*):", "",
         "| part of the curve | samples | inside 95 % | mean z² |", "|---|---|---|---|"]
    L += [f"| {k} | {v['n']} | {100 * v['coverage95']:.1f} % | {v['z2_mean']:.2f} |" for k, v in by_region.items()]
    L += ["", "| F*/P* below | " + " | ".join(f"{e:g}" for e in em.var_edges_) + " | ∞ |",
          "|---|" + "---|" * (len(em.var_edges_) + 1),
          "| loading | " + " | ".join(f"{f:.2f}" for f in em.var_factor_[0]) + " |",
          "| unloading | " + " | ".join(f"{f:.2f}" for f in em.var_factor_[1]) + " |", "",
          f"Acceptance: stiffness error ≤ 0.3 % at most, {100 * np.abs(kerr).max():.3f} %: "
          f"{pf(np.abs(kerr).max() <= 0.003)}; 95 % intervals cover 90–98 % of the test stiffnesses, "
          f"{100 * data['stiffness_coverage95']:.1f} % ({int(np.sum(z <= 1.96))} / {len(z)}): "
          f"{pf(0.90 <= data['stiffness_coverage95'] <= 0.98)}.", "",
          "| λV/R | γ/(GR) | RMS/peak | stiffness error |", "|---|---|---|---|"]
    for r in sorted(data["per_run"], key=lambda r: -r["rms_over_peak"])[:10]:
        L.append(f"| {r['lam_V_over_R']:.4g} | {r['gamma_over_GR']:.4g} | {100 * r['rms_over_peak']:.3f} % | "
                 f"{100 * r['stiffness_rel_err']:+.3f} % |")
    L.append("\n(the ten worst test runs by force error)")
    # the settings each store's runs were made with: one oracle and one rule for training and test
    made = {}
    for name in ("indent_train", "indent_test"):
        with SampleStore(DATA / f"{name}.h5") as st:
            made[name] = sorted({(r.oracle_version, r.settings.get("short_edge_ratio", 0.5),
                                  r.settings.get("time_scheme", "euler"), r.settings.get("spline_near_bodies", True))
                                 for r in st.records()})
    data["runs_made_with"] = {k: [list(v) for v in vs] for k, vs in made.items()}
    L += ["", "The runs were made with (oracle version, redistribution below this share of the target edge, Maxwell "
          "update, mid-node spline on the edges along a body): "
          + "; ".join(f"{k}: " + ", ".join(str(tuple(v)) for v in vs) for k, vs in made.items()) + "."]
    write_outputs("indent_emulator", data, L)


if __name__ == "__main__":
    main()
