"""Indentation force-curve emulator over the similarity inputs of the indentation (Bathe et al. 2002).

With the Worthen geometry and protocol fixed (indenter radius, corner radius, depth and
speed in units of R_cell), the scaled force F* = F / (G R_cell²) is a function of the
scaled time s = t V / R_cell and of two groups, x = (λV/R_cell, γ/(G R_cell)):
F* = φ(s; x). The emulator

* puts each FE force history on a fixed grid of s over both strokes (``N_GRID`` points,
  loading 0 ≤ s ≤ s_turn and unloading to 2 s_turn; linear interpolation of the
  ~600-step FE history);
* splits each curve into its peak force P (a GP on log P) and its shape F*/P (the peak
  varies by two decades over the box, the shape much less), reduces the shapes to
  principal components (enough for ``1 - var_tol`` of the variance) and fits one GP per
  component score; all GPs are over z = (log λV/R, log γ/(GR)) scaled to the unit box
  (anisotropic Matérn 5/2 + white noise, :mod:`surrogate.gp`; hyperparameters by
  maximum marginal likelihood from the starts scikit-learn's GaussianProcessRegressor
  uses). The GPs of log P and log k* take an amplitude A s(z), log s a polynomial of 0,
  2 or 5 terms in z, the one of smallest BIC (the stiffness's smoothness varies across
  the box; a stationary amplitude gave intervals that were too narrow where γ/(GR) is
  large); the shape scores keep a constant amplitude (a varying one overfits the
  unloading tail);
* predicts the mean curve P·shape and its variance to first order: P² (Σ_k var_k φ_k² +
  truncation + shape² var(log P)), the truncation error being the per-point mean square
  of the training residual of the shapes, times a factor per stroke and predicted level
  F*/P* (:data:`VAR_EDGES`) from ``cv_folds``-fold cross-validation on the training runs:
  near lift-off the principal components cannot follow the moving end of contact and the
  first-order variance is several times too small there; linear functionals of the curve
  such as the stiffness (least-squares slope of F against depth on the loading stroke)
  get their mean and variance the same way;
* emulates the FE stiffness k* = k / (G R_cell) itself with a GP on log k* (the FE
  slope is fitted over the solver's own, slightly non-uniform, time steps; the slope of
  the gridded curve differs from it by up to 0.5 %), its variance multiplied by the mean
  z² (if above 1) of a ``cv_folds``-fold cross-validation that refits its hyperparameters.

``extra inputs``: the input list is ``INPUTS``; an effect that adds a group extends it
(and the store's design box) and the emulator fits over all of them.

Persistence is HDF5 without pickle, like the transit emulator.
"""

from __future__ import annotations

import json

import numpy as np
from sklearn.base import BaseEstimator

from oracle.status import Status

from . import gp
from .transit_errors import SurrogateError

INPUTS = ("lam_V_over_R", "gamma_over_GR")
FORMAT = "neutrophil-indent-emulator"
FORMAT_VERSION = 2
N_GRID = 241
AMPLITUDE_TERMS = (0, 2, 5)  # log-amplitude polynomial terms a GP may take (constant, linear, quadratic)
VAR_EDGES = (0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5)  # levels F*/P* of the cross-validated variance factors


class IndentEmulator(BaseEstimator):
    """PCA + GP emulator of the scaled indentation force curve."""

    def __init__(self, var_tol: float = 1e-7, max_components: int = 16, n_restarts: int = 2, nu: float = 2.5,
                 box=None, random_state: int = 0, amplitude_terms=AMPLITUDE_TERMS, cv_folds: int = 8):
        self.amplitude_terms = amplitude_terms
        self.cv_folds = cv_folds
        self.var_tol = var_tol
        self.max_components = max_components
        self.n_restarts = n_restarts
        self.nu = nu
        self.box = box
        self.random_state = random_state

    def params_json(self) -> dict:
        """The constructor parameters in JSON form (lists for the box), as ``save`` stores
        them; ``get_params`` (scikit-learn's) returns them as given."""
        return dict(var_tol=self.var_tol, max_components=self.max_components, n_restarts=self.n_restarts,
                    nu=self.nu, box=None if self.box is None else [list(map(float, b)) for b in self.box],
                    random_state=self.random_state, amplitude_terms=[int(t) for t in self.amplitude_terms],
                    cv_folds=int(self.cv_folds))

    # -- data --------------------------------------------------------------------

    @staticmethod
    def curves_from_store(path):
        """(x (n, 2) groups, F* (n, N_GRID), s grid, depth*/R grid, k* FE, status) from an
        indentation store; s_turn from the stored protocol."""
        from oracle.store import SampleStore, StoreError

        try:
            with SampleStore(path) as st:
                recs = list(st.records(experiment="indent"))
        except StoreError as exc:
            raise SurrogateError(str(exc)) from None
        if not recs:
            raise SurrogateError(f"{path}: no indentation runs")
        p0 = recs[0].inputs
        s_turn = p0["depth"] / p0["R_cell"]
        s = np.linspace(0.0, 2 * s_turn, N_GRID)
        X, F, K, status = [], [], [], []
        for r in recs:
            inp = r.inputs
            if abs(inp["depth"] / inp["R_cell"] - s_turn) > 1e-9:
                raise SurrogateError(f"{path}: runs with different depth / R_cell cannot share one emulator")
            X.append([inp[k] for k in INPUTS])
            status.append(r.status)
            if r.status != Status.OK:
                F.append(np.full(N_GRID, np.nan))
                K.append(np.nan)
                continue
            h = r.histories
            GR2 = inp["G"] * inp["R_cell"] ** 2
            sv = h["t"] * inp["speed"] / inp["R_cell"]
            F.append(np.interp(s, sv, h["force"] / GR2))
            K.append(r.outputs["stiffness_star"])
        depth = np.where(s <= s_turn, s, 2 * s_turn - s)
        return np.array(X), np.array(F), s, depth, np.array(K), np.array(status)

    # -- fitting -------------------------------------------------------------------

    def _scale(self, x):
        return (np.log(x) - self.box_lo_) / (self.box_hi_ - self.box_lo_)

    def fit(self, X, F, s, depth, stiffness):
        """X (n, 2) groups, F (n, m) scaled force on the grid s (depth*/R on that grid),
        stiffness (n,) the FE scaled stiffness k*."""
        X = _check_inputs(X)
        if not self.amplitude_terms or any(int(t) not in AMPLITUDE_TERMS for t in self.amplitude_terms):
            raise SurrogateError(f"amplitude_terms must be drawn from {AMPLITUDE_TERMS}, got {self.amplitude_terms!r}")
        if int(self.cv_folds) != self.cv_folds or self.cv_folds == 1 or self.cv_folds < 0:
            raise SurrogateError(f"cv_folds must be 0 (no cross-validation) or at least 2, got {self.cv_folds!r}")
        F = np.asarray(F, dtype=float)
        Kst = np.asarray(stiffness, dtype=float)
        ok = np.all(np.isfinite(F), axis=1) & np.isfinite(Kst) & (Kst > 0)
        self.n_failed_ = int((~ok).sum())
        X, F, Kst = X[ok], F[ok], Kst[ok]
        if len(X) < 8:
            raise SurrogateError(f"need at least 8 completed indentation runs, got {len(X)}")
        self.s_, self.depth_ = np.asarray(s, float), np.asarray(depth, float)
        L = np.log(X)
        if self.box is None:
            lo, hi = L.min(0), L.max(0)
        else:
            lo, hi = np.log(np.asarray(self.box[0], float)), np.log(np.asarray(self.box[1], float))
        self.box_lo_, self.box_hi_ = lo, hi
        Z = self._scale(X)
        peak = F.max(axis=1)
        if np.any(peak <= 0):
            raise SurrogateError("an indentation curve has no positive force")
        shape = F / peak[:, None]
        self.mean_curve_ = shape.mean(0)
        D = shape - self.mean_curve_
        U, S, Vt = np.linalg.svd(D, full_matrices=False)
        frac = np.cumsum(S**2) / np.sum(S**2)
        k = int(min(self.max_components, np.searchsorted(frac, 1 - self.var_tol) + 1))
        self.components_ = Vt[:k]  # (k, m)
        scores = D @ self.components_.T  # (n, k)
        resid = D - scores @ self.components_
        self.trunc_var_ = np.mean(resid**2, axis=0)  # (m,)
        self.explained_ = frac[:k]
        # GP 0: log peak; GP 1: log stiffness; GPs 2..k+1: the shape's component scores
        targets = np.column_stack([np.log(peak), np.log(Kst), scores])
        fits = [self._fit_gp(Z, targets[:, j], self.amplitude_terms if j < 2 else (0,)) for j in range(targets.shape[1])]
        for name in ("amp", "ls", "coef", "noise", "L", "alpha", "offset"):
            setattr(self, f"gp_{name}_", np.array([f[name] for f in fits]))
        self.gp_terms_ = np.array([f["terms"] for f in fits], dtype=int)
        self.Z_train_ = Z
        self.n_train_ = int(len(Z))
        from oracle.experiments.indent import loading_slope_weights  # (the FE solver's imports: at fit only)

        load = ~self._unloading()
        w = np.zeros_like(self.s_)
        w[load] = loading_slope_weights(self.depth_[load])
        self.slope_weights_ = w  # k* = w · F* (the oracle's slope on the loading stroke)
        self.var_edges_ = np.array(VAR_EDGES)
        self.var_factor_ = np.ones((2, len(VAR_EDGES) + 1))
        self.stiffness_var_factor_ = np.float64(1.0)
        if self.cv_folds:
            self.var_factor_ = self._cross_validated_factors(Z, F, targets[:, 0], k)
            self.stiffness_var_factor_ = np.float64(self._refit_cv_factor(Z, targets[:, 1]))
        return self

    def _folds(self, n):
        rng = np.random.default_rng(self.random_state)
        fold = np.empty(n, dtype=int)
        fold[rng.permutation(n)] = np.arange(n) % self.cv_folds
        return fold

    def _refit_cv_factor(self, Z, y):
        """max(1, mean z²) of the log-stiffness GP in ``cv_folds``-fold cross-validation with
        its hyperparameters (amplitude model included) refitted on each fold: the closed-form
        leave-one-out keeps the hyperparameters fitted to every run, which is optimistic for a
        kernel of up to nine of them."""
        z2 = np.empty(len(Z))
        fold = self._folds(len(Z))
        for f in range(self.cv_folds):
            tr, ho = fold != f, fold == f
            o = self._fit_gp(Z[tr], y[tr], self.amplitude_terms)
            m, v = gp.predict(_latent_kernel(o["amp"], o["ls"], self.nu, o["coef"]), Z[tr], o["alpha"], o["L"], Z[ho],
                              True)
            z2[ho] = (y[ho] - m - o["offset"]) ** 2 / (v + o["noise"])
        return max(1.0, float(np.mean(z2)))

    def _fit_gp(self, Z, y, amplitude_terms):
        """One GP on unit-box points Z: amplitude A s(z), log s(z) a polynomial of 0, 2 or 5
        terms (:data:`AMPLITUDE_TERMS`), the one of smallest BIC (−2 log L + p log n); returns
        its hyperparameters, Cholesky factor, α and offset."""
        off = float(y.mean())
        var0 = max(float(np.var(y)), 1e-12)
        best = None
        for terms in amplitude_terms:
            kern = gp.Constant(var0, (1e-8 * var0, 1e6 * var0)) * gp.Matern(np.full(2, 0.3), (1e-2, 1e3), nu=self.nu)
            if terms:
                kern = kern * gp.LogLinearAmplitude(np.zeros(terms), _amplitude_basis(terms), (-15.0, 15.0))
            kern = kern + gp.White(1e-6 * var0, (1e-12 * var0, 1e-1 * var0))
            res, _ = gp.maximise_marginal_likelihood(kern, Z, y - off,
                                                     gp.sklearn_starts(kern, self.n_restarts, self.random_state))
            bic = 2 * res.fun + (len(res.x)) * np.log(len(y))
            if best is None or bic < best[0]:
                best = (bic, terms, res.x)
        _, terms, th = best
        coef = np.zeros(max(AMPLITUDE_TERMS))
        coef[:terms] = th[3:3 + terms]
        out = dict(amp=float(np.exp(th[0])), ls=np.exp(th[1:3]), coef=coef, noise=float(np.exp(th[-1])), terms=terms,
                   offset=off)
        Kxx = _latent_kernel(out["amp"], out["ls"], self.nu, coef)(Z, Z)
        Kxx[np.diag_indices_from(Kxx)] += out["noise"] + 1e-12 * out["amp"]
        out["L"] = gp.cholesky(Kxx)
        out["alpha"] = gp.solve(out["L"], y - off)
        return out

    def _cross_validated_factors(self, Z, F, logP, k):
        """Variance factors (2, len(VAR_EDGES) + 1), loading and unloading by the predicted
        level F*/P*: the mean square of the standardised error of held-out curves in
        ``cv_folds``-fold cross-validation (components refitted per fold, GP hyperparameters
        kept), floored at 1. The first-order variance misses the error of a principal-
        component basis that cannot follow the moving lift-off of the unloading stroke."""
        fold = self._folds(len(Z))
        z2, level = [], []
        for f in range(self.cv_folds):
            tr, ho = fold != f, fold == f
            shape = F[tr] / np.exp(logP[tr])[:, None]
            mc = shape.mean(0)
            _, _, Vt = np.linalg.svd(shape - mc, full_matrices=False)
            comp = Vt[:k]
            sc = (shape - mc) @ comp.T
            trunc = np.mean((shape - mc - sc @ comp) ** 2, axis=0)
            targets = np.column_stack([logP[tr], sc])
            mv = [self._condition(j_gp, Z[tr], targets[:, i], Z[ho]) for i, j_gp in
                  enumerate([0] + list(range(2, 2 + k)))]
            m = np.column_stack([a for a, _ in mv])
            v = np.column_stack([b for _, b in mv])
            Fm, Fv, sh = _curve(m[:, 0], v[:, 0], m[:, 1:], v[:, 1:], mc, comp, trunc)
            z2.append(np.divide((F[ho] - Fm) ** 2, Fv, out=np.zeros_like(Fv), where=Fv > 0))
            level.append(sh)
        z2, level = np.concatenate(z2), np.concatenate(level)
        unload = np.broadcast_to(self._unloading(), level.shape)
        b = np.searchsorted(self.var_edges_, level)
        out = np.ones((2, len(self.var_edges_) + 1))
        for ph in (0, 1):
            for i in range(out.shape[1]):
                sel = (unload == bool(ph)) & (b == i)
                if sel.sum() >= 10:
                    out[ph, i] = max(1.0, float(np.mean(z2[sel])))
        return out

    def _condition(self, j, Z, y, Zq):
        """GP ``j``'s hyperparameters conditioned on (Z, y): mean and variance (noise
        included) at Zq."""
        kern = _latent_kernel(self.gp_amp_[j], self.gp_ls_[j], self.nu, self.gp_coef_[j])
        Kxx = kern(Z, Z)
        Kxx[np.diag_indices_from(Kxx)] += self.gp_noise_[j] + 1e-12 * self.gp_amp_[j]
        Lc = gp.cholesky(Kxx)
        off = float(y.mean())
        m, v = gp.predict(kern, Z, gp.solve(Lc, y - off), Lc, Zq, True)
        return m + off, v + self.gp_noise_[j]

    # -- prediction ----------------------------------------------------------------

    def _check_fitted(self):
        if not hasattr(self, "components_"):
            raise SurrogateError("this indentation emulator is not fitted yet")

    def _unloading(self) -> np.ndarray:
        """The grid points of the unloading stroke (after the turn), (m,) bool."""
        return self.s_ > self.s_[np.argmax(self.depth_)] + 1e-12

    def _scores(self, Z, return_var, which=None, latent=False):
        """Means (and variances) of (log P, log k*, score_1, ..., score_k) at unit-box points
        Z (only the GPs in ``which``; the other columns are NaN). The variance is that of a new
        FE run there: the GP's latent variance plus its fitted white noise, the oracle's run-to-run
        jitter at fixed resolution (re-meshing decisions that move with the inputs); ``latent``
        leaves the noise out (the variance of the smooth mean the GP estimates). The log k*
        variance is multiplied by ``stiffness_var_factor_`` (refitted cross-validation)."""
        from scipy.linalg import solve_triangular

        k = len(self.gp_amp_)
        mean = np.full((len(Z), k), np.nan)
        var = np.full((len(Z), k), np.nan) if return_var else None
        if return_var and not hasattr(self, "_Linv"):
            # L⁻¹ once: the variance is then a matrix product (a triangular solve per call
            # dominated the cost of an MCMC likelihood evaluation)
            eye = np.eye(len(self.Z_train_))
            self._Linv = [solve_triangular(Lj, eye, lower=True) for Lj in self.gp_L_]
        for j in range(k) if which is None else which:
            mj, vj = gp.predict(_latent_kernel(self.gp_amp_[j], self.gp_ls_[j], self.nu, self.gp_coef_[j]), self.Z_train_,
                                self.gp_alpha_[j], self.gp_L_[j], Z, return_var,
                                L_inv=self._Linv[j] if return_var else None)
            mean[:, j] = mj + self.gp_offset_[j]
            if return_var:
                var[:, j] = vj + (0.0 if latent else self.gp_noise_[j])
                if j == 1:
                    var[:, j] *= self.stiffness_var_factor_
        return mean, var

    def _prepare(self, X):
        self._check_fitted()
        X = _check_inputs(X)
        one = X.ndim == 1
        X = np.atleast_2d(X)
        Z = self._scale(X)
        if np.any((Z < -1e-9) | (Z > 1 + 1e-9)):
            import warnings

            from .transit_errors import ExtrapolationWarning

            warnings.warn("indentation query outside the trained box: the emulator extrapolates", ExtrapolationWarning,
                          stacklevel=3)
        return Z, one

    def predict(self, X, return_var: bool = False, latent: bool = False):
        """Mean scaled force curve (n, m) at groups X (n, 2) (or (2,)); with ``return_var``
        also the per-point predictive variance (n, m) of an FE run there (GP, its white noise
        unless ``latent``, and the truncation of the components; first order)."""
        Z, one = self._prepare(X)
        m, v = self._scores(Z, return_var, which=[0] + list(range(2, len(self.gp_amp_))), latent=latent)
        F, var, shape = _curve(m[:, 0], None if v is None else v[:, 0], m[:, 2:], None if v is None else v[:, 2:],
                               self.mean_curve_, self.components_, self.trunc_var_)
        if not return_var:
            return F[0] if one else F
        var = var * self.var_factor_[self._unloading().astype(int)[None, :], np.searchsorted(self.var_edges_, shape)]
        return (F[0], var[0]) if one else (F, var)

    def predict_stiffness(self, X, return_std: bool = False, latent: bool = False):
        """Scaled FE stiffness k* = k / (G R_cell): log-normal GP median and sd (of an FE run
        there; of the GP's smooth mean with ``latent``)."""
        Z, one = self._prepare(X)
        m, v = self._scores(Z, return_std, which=(1,), latent=latent)
        k = np.exp(m[:, 1])
        if not return_std:
            return k[0] if one else k
        sd = k * np.sqrt(np.expm1(v[:, 1]))
        return (k[0], sd[0]) if one else (k, sd)

    def loo_z(self) -> np.ndarray:
        """Leave-one-out standardised residuals (n_train, k) of each GP (log P, log k*, the
        component scores) on its own training runs, in closed form (Rasmussen & Williams 2006,
        Eq. 5.12): r_i = α_i / [K⁻¹]_ii with variance 1 / [K⁻¹]_ii, noise included. Near unit
        variance means the fitted intervals are calibrated on the training distribution."""
        from scipy.linalg import cho_solve

        self._check_fitted()
        out = []
        for Lj, aj in zip(self.gp_L_, self.gp_alpha_):
            d = np.diag(cho_solve((Lj, True), np.eye(len(Lj))))
            out.append(aj / np.sqrt(d))
        return np.stack(out, axis=1)

    def curve_stiffness(self, F):
        """Least-squares slope on the loading stroke of curves on the emulator's grid."""
        return np.asarray(F) @ self.slope_weights_

    # -- persistence ---------------------------------------------------------------

    _ARRAYS = ("s_", "depth_", "box_lo_", "box_hi_", "mean_curve_", "components_", "trunc_var_", "explained_",
               "gp_amp_", "gp_ls_", "gp_coef_", "gp_terms_", "gp_noise_", "gp_alpha_", "gp_L_", "gp_offset_", "Z_train_",
               "slope_weights_", "var_edges_", "var_factor_", "stiffness_var_factor_")

    def save(self, path, provenance: dict | None = None):
        from ._h5 import atomic_file

        self._check_fitted()
        with atomic_file(path, FORMAT, FORMAT_VERSION, self.params_json(), provenance) as f:
            f.attrs["inputs_json"] = json.dumps(list(INPUTS))
            f.attrs["n_train_"] = self.n_train_
            f.attrs["n_failed_"] = self.n_failed_
            for name in self._ARRAYS:
                f.create_dataset(name, data=getattr(self, name))

    @classmethod
    def load(cls, path):
        from ._h5 import open_checked

        with open_checked(path, FORMAT, FORMAT_VERSION, "indentation emulator") as f:
            try:
                em = cls(**json.loads(f.attrs["params_json"]))
                for name in cls._ARRAYS:
                    setattr(em, name, f[name][()])
                em.n_train_, em.n_failed_ = int(f.attrs["n_train_"]), int(f.attrs["n_failed_"])
                em.provenance_ = json.loads(f.attrs.get("provenance_json", "{}"))
            except (KeyError, TypeError, ValueError) as exc:
                raise SurrogateError(f"{path}: incomplete or corrupted emulator ({exc})") from None
        return em


def _amplitude_basis(terms: int):
    """φ(z) of the log amplitude: the first ``terms`` of (z₁, z₂, z₁², z₂², z₁z₂)."""
    def basis(Z):
        Z = np.asarray(Z, dtype=float)
        return np.column_stack([Z[:, 0], Z[:, 1], Z[:, 0] ** 2, Z[:, 1] ** 2, Z[:, 0] * Z[:, 1]])[:, :terms]
    return basis


def _latent_kernel(amplitude, length_scale, nu, coef=None) -> gp.Kernel:
    """A s(z) s(z') Matérn_ν(z, z') with length scales (2,) on unit-box points, log s = coef · φ(z)
    (:func:`_amplitude_basis`, 5 coefficients; None or zeros: s = 1): one GP's latent covariance."""
    k = gp.Constant(float(amplitude)) * gp.Matern(length_scale, nu=nu)
    if coef is None or not np.any(coef):
        return k  # s = 1: no factor (most GPs; the likelihood evaluates them at every step)
    coef = np.asarray(coef, float)
    return k * gp.LogLinearAmplitude(coef, _amplitude_basis(len(coef)))


def _curve(logP, var_logP, scores, var_scores, mean_curve, components, trunc_var):
    """Mean curve P·shape (n, m), its first-order variance P² (Σ_k var_k φ_k² + truncation +
    shape² var(log P)) (None when the variances are None) and the shape (n, m), from the GP
    means and variances."""
    P = np.exp(logP)[:, None]
    shape = mean_curve + scores @ components
    if var_logP is None:
        return P * shape, None, shape
    var = P**2 * (var_scores @ (components**2) + trunc_var + shape**2 * var_logP[:, None])
    return P * shape, var, shape


def _check_inputs(X):
    try:
        X = np.asarray(X, dtype=float)
    except (TypeError, ValueError):
        raise SurrogateError("indentation inputs must be numeric (λV/R, γ/(GR))") from None
    if X.shape[-1] != 2:
        raise SurrogateError(f"indentation inputs must have shape (..., 2) (λV/R, γ/(GR)), got {X.shape}")
    if np.isnan(X).any() or (X <= 0).any() or np.isinf(X).any():
        raise SurrogateError("indentation inputs must be positive and finite")
    return X
