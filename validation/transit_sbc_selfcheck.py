"""Self-consistent SBC check of the transit-time calibration: the SBC of
validation/transit_calibration.py (same design, prior, 10 % noise, 300 s window, sampler and
seeds) with every data set drawn from the calibration's own likelihood instead of FE runs,
so that data and likelihood share one model. Nominal coverage here tests the likelihood and
the sampler alone.

Per row: the outcome from the surrogate's classifier (blocked, snap, creep); a creeping
cell's log T from N(m, s²), the surrogate's mean and predictive variance; a snap's log T*
uniform on the snap branch; then 10 % log-normal measurement noise and the 300 s window
(a blocked cell, or one slower than the window, is censored).

    OMP_NUM_THREADS=1 python -m validation.transit_sbc_selfcheck [--n 60]

Prints the 50 / 90 / 95 % coverage per parameter and the truth's mean rank; writes
docs/validation/transit_sbc_selfcheck.json (every 10 data sets, so a stopped run keeps them).
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from dataclasses import replace

import numpy as np

from validation import transit_calibration as tc
from validation._report import OUT


def draw_rows(model, theta, rng):
    """One synthetic data set from ``model``'s likelihood at θ (ndim,): (passed (n,), T (n,)
    in s, NaN where censored, outcome codes (n,): 0 blocked, 1 snap, 2 creep)."""
    m, v, p, logscale = (a[0] for a in model.predict_rows(np.asarray(theta)[None, :]))
    n = len(m)
    u = rng.random(n)
    cls = np.where(u < p[:, 0], 0, np.where(u < p[:, 0] + p[:, 1], 1, 2))
    log_creep = m + np.sqrt(v) * rng.standard_normal(n)
    log_snap = logscale + rng.uniform(model._snap_lo, model._snap_hi, n)
    logT = np.where(cls == 2, log_creep, log_snap) + tc.SD_REL * rng.standard_normal(n)
    T = np.where(cls == 0, np.inf, np.exp(logT))
    passed = T <= tc.SBC_T_MAX
    return passed, np.where(passed, T, np.nan), cls


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=60)
    n = ap.parse_args().n
    em = tc._emulator()
    base = tc.design(tc.SBC_ROWS, tc.SBC_T_MAX)
    m0 = tc.model_for(base, em=em)
    th, _ = tc.sbc_draws(m0, n)
    out, t0, path = [], time.perf_counter(), OUT / "transit_sbc_selfcheck.json"
    for j in range(n):
        passed, T, cls = draw_rows(m0, th[j], np.random.default_rng(tc.SBC_SEED + 10_000 + j))
        data = replace(base, passed=passed, T=T, path="synthetic (the calibration's likelihood)")
        model = tc.model_for(data, "shared", em)
        warnings.simplefilter("ignore")
        res = tc._posterior(model, seed=tc.SBC_SEED + j, walkers=16, max_steps=20000, check_every=500)
        out.append(dict(j=j, converged=bool(res.converged), outcomes=np.bincount(cls, minlength=3).tolist(),
                        censored=int((~passed).sum()), **tc.coverage(res.samples, th[j])))
        if (j + 1) % 10 == 0 or j + 1 == n:
            path.write_text(json.dumps(dict(names=m0.names, rows=out, wall_s=time.perf_counter() - t0), indent=1))
            print(f"{j + 1} data sets, {time.perf_counter() - t0:.0f} s", flush=True)
    for q in (50, 90, 95):
        print(q, np.round(100 * np.mean([r[f"in{q}"] for r in out], axis=0), 1))
    print("mean rank", np.round(np.mean([r["rank"] for r in out], axis=0), 3))


if __name__ == "__main__":
    main()
