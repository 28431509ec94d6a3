"""Global sensitivity of log T* from the transit emulator: first-order and total Sobol
indices with their uncertainty.

Inputs are independent and uniform over the emulator's box in the transformed
coordinates (1/G*, R*, log a*, γ*); the output is log T* of the creeping outcome. The
indices are estimated with Saltelli's (2010) first-order and Jansen's total-effect
estimators on an A, B, A_B^(i) design of N base points (N (d + 2) evaluations). Their
uncertainty combines two sources:

* the surrogate's own: the estimators are evaluated on joint draws of the GP posterior
  at the whole design (not just its mean), so an index that the training runs cannot
  pin down gets a wide interval;
* Monte Carlo: each draw is paired with a bootstrap resample of the N base rows.

Reported: the posterior-mean estimate (GP mean, all rows) and the 2.5-97.5 % range over
the draws.
"""

from __future__ import annotations

import numpy as np

from .transit import TransitEmulator, prior_log_mean


def _indices(fA, fB, fAB):
    """fA, fB (..., N), fAB (..., d, N) → S1, ST (..., d)."""
    f_all = np.concatenate([fA, fB], axis=-1)
    V = np.var(f_all, axis=-1)[..., None]
    S1 = np.mean(fB[..., None, :] * (fAB - fA[..., None, :]), axis=-1) / V
    ST = 0.5 * np.mean((fA[..., None, :] - fAB) ** 2, axis=-1) / V
    return S1, ST


def sobol_indices(em: TransitEmulator, n_base: int = 512, n_draws: int = 200, seed: int = 0,
                  G_star_min: float | None = None) -> dict:
    """First-order (S1) and total (ST) Sobol indices of log T* over the emulator's box,
    or over its sub-box G* ≥ ``G_star_min`` (Newtonian included).

    The creeping branch's log T* is only defined where cells creep; where they snap
    through (low G*, high R*) the GP has no creeping runs and its posterior there is a
    wide extrapolation that would dominate the variance. ``G_star_min`` (e.g. 8, the
    paper's range) keeps the indices to where the classifier expects a creeping cell.

    Returns a dict with, per feature, the estimate and the 95 % interval of S1 and ST,
    and the fraction of the (sub-)box where the classifier expects a creeping cell."""
    from scipy.stats import qmc

    em._check_fitted()
    d = 4
    top = 1.0
    if G_star_min is not None:
        if not G_star_min > 0:
            raise ValueError(f"G_star_min must be positive, got {G_star_min}")
        lo0, hi0 = em.box_lo_[0], em.box_hi_[0]
        top = float(np.clip((1.0 / G_star_min - lo0) / (hi0 - lo0), 0.0, 1.0))
        if top <= 0:
            raise ValueError(f"G* >= {G_star_min} leaves nothing of the box (1/G* from {lo0:g} to {hi0:g})")
    rng = np.random.default_rng(seed)
    base = qmc.Sobol(2 * d, scramble=True, seed=seed).random_base2(int(np.ceil(np.log2(n_base))))[:n_base]
    A, B = base[:, :d], base[:, d:]
    ABs = []
    for i in range(d):
        ABi = A.copy()
        ABi[:, i] = B[:, i]
        ABs.append(ABi)
    U = np.vstack([A, B] + ABs)  # ((d + 2) N, d)
    U[:, 0] *= top  # the sub-box in 1/G*: uniform still
    X = em.groups_from_unit(U)
    Z = U
    Ks = em.kernel(Z, em.X_train_)
    mean = Ks @ em.alpha_ + em.y_offset_ + prior_log_mean(X, em.prior_mean)
    from scipy.linalg import solve_triangular

    V = solve_triangular(em.L_, Ks.T, lower=True, check_finite=False)
    C = em.kernel(Z, Z) - V.T @ V
    C = 0.5 * (C + C.T)
    w, Q = np.linalg.eigh(C)
    root = Q * np.sqrt(np.clip(w, 0.0, None))
    draws = mean[None, :] + rng.standard_normal((n_draws, len(mean))) @ root.T  # (n_draws, (d+2)N)

    def split(f):
        N = n_base
        fA, fB = f[..., :N], f[..., N:2 * N]
        fAB = np.stack([f[..., (2 + i) * N:(3 + i) * N] for i in range(d)], axis=-2)
        return fA, fB, fAB

    S1_hat, ST_hat = _indices(*split(mean))
    rows = rng.integers(0, n_base, size=(n_draws, n_base))
    fA, fB, fAB = split(draws)
    take = lambda a, ax: np.take_along_axis(a, rows if ax == 1 else rows[:, None, :], axis=-1)  # noqa: E731
    S1_d, ST_d = _indices(take(fA, 1), take(fB, 1), take(fAB, 2))
    p_creep = em._proba_z(np.clip(Z[: 2 * n_base], 0, 1))[:, 2]
    out = dict(n_base=n_base, n_draws=n_draws, evaluations=len(mean), creep_fraction=float(np.mean(p_creep > 0.5)),
               G_star_min=G_star_min, indices={})
    for i, name in enumerate(em.feature_names_):
        out["indices"][name] = dict(
            S1=float(S1_hat[i]), S1_lo=float(np.percentile(S1_d[:, i], 2.5)), S1_hi=float(np.percentile(S1_d[:, i], 97.5)),
            ST=float(ST_hat[i]), ST_lo=float(np.percentile(ST_d[:, i], 2.5)), ST_hi=float(np.percentile(ST_d[:, i], 97.5)))
    return out
