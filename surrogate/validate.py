"""Held-out validation of the transit emulator against FE runs, next to Eq. 21 and Eq. 22."""

from __future__ import annotations

import warnings

import numpy as np

from .baseline import eq21, eq22
from .transit import ExtrapolationWarning, TransitEmulator

# regions of the space for the side-by-side table: (name, test on the groups X)
REGIONS = (
    ("Newtonian (G* = inf)", lambda X: np.isinf(X[:, 0])),
    ("G* >= 8 (Eq. 21's range)", lambda X: np.isfinite(X[:, 0]) & (X[:, 0] >= 8)),
    ("2 <= G* < 8 (new)", lambda X: X[:, 0] < 8),
    ("R* < 0.625", lambda X: X[:, 1] < 0.625),
    ("R* >= 0.625", lambda X: X[:, 1] >= 0.625),
    ("a* < 5", lambda X: X[:, 2] < 5),
    ("a* >= 5", lambda X: X[:, 2] >= 5),
    ("gamma* < 0.26", lambda X: X[:, 3] < 0.26),
    ("0.26 <= gamma* <= 0.31 (paper)", lambda X: (X[:, 3] >= 0.26) & (X[:, 3] <= 0.31)),
    ("gamma* > 0.31", lambda X: X[:, 3] > 0.31),
)


def _errs(logp, logt):
    rel = np.abs(np.exp(logp - logt) - 1.0)
    return dict(median_rel_err=float(np.median(rel)) if rel.size else np.nan,
                p95_rel_err=float(np.percentile(rel, 95)) if rel.size else np.nan,
                rms_log_err=float(np.sqrt(np.mean((logp - logt) ** 2))) if rel.size else np.nan)


def validate(em: TransitEmulator, X, T_star, status, fast: bool = False) -> dict:
    """Metrics on FE runs (X groups, T*, store status). Accuracy and coverage are over the
    creeping runs (passed with T* >= the snap threshold); the classifier is scored on every
    run that did not fail."""
    X = np.asarray(X, float)
    T = np.asarray(T_star, float)
    lab = em.outcomes(T, status, em.snap_threshold)
    ok = lab != ""
    creep = lab == "creep"
    model = em.table_ if fast else em
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ExtrapolationWarning)
        m, s = model.predict_log(X[creep], return_std=True)
        pred = em.predict_outcome(X[ok])
    logt = np.log(T[creep])
    out = dict(n_runs=int(len(T)), n_creep=int(creep.sum()), n_failed=int((~ok).sum()),
               n_snap=int(np.sum(lab == "snap")), n_blocked=int(np.sum(lab == "blocked")))
    out.update(_errs(m, logt))
    e21 = np.log(eq21(X[creep, 0], X[creep, 1], X[creep, 2]))
    e22 = np.log(eq22(X[creep, 1], X[creep, 2]))
    out["eq21_rms_log_err"] = _errs(e21, logt)["rms_log_err"]
    out["eq22_rms_log_err"] = _errs(e22, logt)["rms_log_err"]
    out["eq21_median_rel_err"] = _errs(e21, logt)["median_rel_err"]
    z = np.abs(m - logt) / s
    out["coverage95"] = float(np.mean(z <= 1.959964)) if z.size else np.nan
    out["coverage68"] = float(np.mean(z <= 1.0)) if z.size else np.nan
    out["classifier_accuracy"] = float(np.mean(pred == lab[ok])) if ok.any() else np.nan
    regions = []
    Xc = X[creep]
    for name, sel in REGIONS:
        k = sel(Xc)
        if not k.any():
            continue
        row = dict(region=name, n=int(k.sum()))
        for tag, lp in (("surrogate", m), ("eq21", e21), ("eq22", e22)):
            e = _errs(lp[k], logt[k])
            row[f"{tag}_median_rel_err"] = e["median_rel_err"]
            row[f"{tag}_p95_rel_err"] = e["p95_rel_err"]
            row[f"{tag}_rms_log_err"] = e["rms_log_err"]
        row["coverage95"] = float(np.mean(z[k] <= 1.959964))
        regions.append(row)
    out["regions"] = regions
    return out
