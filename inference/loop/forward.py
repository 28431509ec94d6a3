"""The loop's forward model: predictions of a measurement set from the FE oracle."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace

import numpy as np

from oracle.effects import Effects
from oracle.experiments.aspiration import aspirate, entry_threshold
from oracle.experiments.recovery import run_recovery
from oracle.experiments.transit import run_transit
from oracle.settings import with_nucleus_mesh
from oracle.units import TransitSI
from oracle.experiments.indent import IndentProtocol, run_indent

from .fitting import Prior, _jacobian
from .library import candidate, lab_name, level_name
from .measurements import CONDITIONS, INDENT_KINDS, Measurements

# the kinds predicted by a method of their own (Forward._<kind>)
OTHER_KINDS = ("threshold_dP", "recovery_s", "recovery_Tmu", "transit_s")
# the candidates the indentation emulator can run: it takes λ = μ/G as an input
EMULATED_EFFECTS = ("lambda_fmlp", "relaxation_time")
# how the loop meshes a viscous nucleus (oracle.settings.Resolution.nucleus_mesh): its interface
# kept as element edges, the compound drop within 0.8 % of its closed form at default
# (docs/validation/compound_drop.md; whole elements, "staircase": 3.4 %)
NUCLEUS_MESH = "conforming"


@dataclass
class Forward:
    """Predictions of a measurement set from the FE oracle. Parameters: ``log_mu``
    (Pa·s; with shear-thinning the viscosity at 1/s), ``log_gamma`` (N/m), ``log_G`` (Pa,
    only if ``G`` is None: fitted) and the effects in ``effects`` (names of
    :data:`LIBRARY`). ``G`` fixed (∞: liquid drop). Rows at several fMLP levels: with a
    fitted G, each level above the lowest has its own modulus ``log_G_<c>M`` and the
    viscosity that keeps the lowest level's relaxation time, μ_c = μ G_c/G (the paper's
    assumption: λ shared by the levels, which the ``lambda_fmlp`` effect breaks); ``log_mu``
    and ``log_G`` are the lowest level's."""

    data: Measurements
    effects: tuple = ()
    G: float | None = math.inf
    edge: float = 0.25
    resolution: str = "coarse"
    mu_ref: float = 100.0
    indent_resolution: str = "coarse"
    indent_steps: int = 300  # time steps per indentation stroke
    shear_rate_ref: float = 1.0  # 1/s: the rate at which a shear-thinning μ is the cell's μ
    n_fe: int = 0
    _cache: dict = field(default_factory=dict)
    # a finer resolution's correction of the predictions (with_correction): row key ->
    # (ratio, for log-scale rows, or difference)
    correction: dict = field(default_factory=dict)
    # its gradient in the parameters (first-order correction): row key -> d c / d x (of
    # log c for log-scale rows), about the point correction_at
    correction_grad: dict = field(default_factory=dict)
    correction_at: np.ndarray | None = None
    corrected_to: str | None = None
    # indentation rows from this emulator (surrogate.indent.IndentEmulator) instead of FE
    # runs: the paper's cell, with an fMLP-dependent relaxation time through its λ
    indent_emulator: object = None
    # FE runs on this many processes (prefetch); 1: in this process. The runs, and so the
    # report, are the same either way
    # transit_s rows from this emulator (surrogate.transit.TransitEmulator) instead of FE
    # runs: the paper's cell in the capillary of R_cap = 1.25 R_cell it was trained on
    transit_emulator: object = None
    workers: int = 1
    nucleus_mesh: str = NUCLEUS_MESH  # "conforming" or "staircase"
    _collect: dict | None = field(default=None, repr=False, compare=False)

    @property
    def levels(self) -> list[float]:
        """The fMLP concentrations of the rows (M), lowest first."""
        return sorted({float(c) for c in self.data.fmlp})

    @property
    def labs(self) -> list[str]:
        """The rows' laboratory groups in order of appearance; the first is the reference
        (no factor), each other has a viscosity factor ``log_mu_lab_<group>``."""
        seen = []
        for g in self.data.lab:
            if g not in seen:
                seen.append(g)
        return seen

    @property
    def names(self) -> list[str]:
        base = ["log_mu", "log_gamma"]
        if self.G is None:
            base += ["log_G"] + [level_name(c) for c in self.levels[1:]]
        return base + [lab_name(g) for g in self.labs[1:]] + list(self.effects)

    def with_effects(self, effects) -> "Forward":
        """The same forward model with other effects, sharing the FE cache (FE count from 0)."""
        return replace(self, effects=tuple(effects), n_fe=0)

    def at_resolution(self, resolution: str) -> "Forward":
        """The same forward model at another FE resolution (aspiration and indentation),
        with its own cache (its runs are other runs) and its FE count from 0."""
        return replace(self, resolution=resolution, indent_resolution=resolution, n_fe=0, _cache={}, correction={},
                       correction_grad={}, correction_at=None, corrected_to=None)

    @staticmethod
    def _row_key(d: "Measurements", i: int) -> tuple:
        def num(v):
            v = float(v)
            return None if v != v else round(v, 12)

        return (str(d.kind[i]), num(d.dP[i]), num(d.R_p[i]), num(d.R_cell[i]), num(d.fmlp[i]), num(d.t[i]),
                *(num(getattr(d, k)[i]) for k in CONDITIONS))

    def with_correction(self, x, resolution: str, prior: "Prior | None" = None, fine: "Forward | None" = None
                        ) -> "Forward":
        """This forward model corrected towards a finer ``resolution``: every prediction
        times (log-scale rows) or plus (the others) the finer resolution's departure from
        this one, c(θ) = f_fine(θ) / f(θ) or f_fine(θ) − f(θ), taken at the parameters ``x``.

        Without ``prior`` the correction is the constant c(x) (zeroth order): exact at x, it
        carries the fine model's level, which a fit at the coarse resolution misses, while the
        cheap model's runs (and cache) give the shape in θ. Its fit is not the fine model's
        fit where the two resolutions' sensitivities differ: the fit's gradient is the
        coarse one. With ``prior`` (for the finite-difference steps and their bounds, as the
        fit's own Jacobian) the correction is first order, c(x) + ∇c(x)·(θ − x) (in log c for
        log rows): the corrected model then has the fine model's value and gradient at x
        (first-order consistency, as in trust-region model management), so a fit of it is a
        Gauss-Newton step of the fine model's fit, and the fixed point of re-taking the
        correction at each fit is the fine model's fit. It costs one fine prediction per
        parameter more. ``fine``: the finer forward model to use (its cache is reused);
        by default a new one at ``resolution``. Shares this model's FE cache; the finer runs
        made here are counted in the returned model's ``n_fe``."""
        d = self.data
        raw = replace(self, correction={}, correction_grad={}, correction_at=None, corrected_to=None)
        if fine is None:
            fine = raw.at_resolution(resolution)
        elif fine.resolution != resolution or fine.correction:
            raise ValueError(f"the finer model given is at resolution {fine.resolution}"
                             f"{' and corrected' if fine.correction else ''}, not an uncorrected {resolution} one")
        n0 = fine.n_fe
        x = np.asarray(x, dtype=float)
        lg = d.log_scale

        def departure(xx):
            hi, lo = fine.predict(xx), raw.predict(xx)
            if not (np.all(np.isfinite(hi)) and np.all(np.isfinite(lo))):
                raise ValueError(f"the correction to resolution {resolution} failed on "
                                 f"{int(np.sum(~(np.isfinite(hi) & np.isfinite(lo))))} rows")
            if np.any(lg & ((hi <= 0) | (lo <= 0))):
                raise ValueError(f"the correction to resolution {resolution}: a log-scale row is not positive")
            return np.where(lg, np.log(np.where(lg, hi, 1.0) / np.where(lg, lo, 1.0)), hi - lo)

        c0 = departure(x)
        grad = None
        if prior is not None:
            grad = _jacobian(departure, x, self.names, prior, c0,
                             lambda xs: prefetch([(fine, v) for v in xs] + [(raw, v) for v in xs]))
        corr, cgrad = {}, {}
        for i in range(len(d)):
            key = self._row_key(d, i)
            corr[key] = float(math.exp(c0[i])) if lg[i] else float(c0[i])
            if grad is not None:
                cgrad[key] = grad[i].copy()
        return replace(self, correction=corr, correction_grad=cgrad, correction_at=x.copy() if cgrad else None,
                       corrected_to=resolution, n_fe=fine.n_fe - n0)

    def unpack(self, x):
        p = dict(zip(self.names, x))
        mu, gamma = math.exp(p["log_mu"]), math.exp(p["log_gamma"])
        G = math.exp(p["log_G"]) if self.G is None else self.G
        return p, mu, gamma, G

    def at_level(self, p, mu, G, fmlp):
        """(μ, G) of the cells at fMLP concentration ``fmlp``: the lowest level's, or with a
        fitted G the level's own modulus at the lowest level's relaxation time."""
        if self.G is None and fmlp != self.levels[0]:
            G_c = math.exp(p[level_name(fmlp)])
            return mu * G_c / G, G_c
        return mu, G

    def _eff(self, p, mu, R_cell, fmlp=0.0, lab: str = ""):
        """The effects of a row's cell at the parameters ``p``: each effect of the model at its
        value, a laboratory difference (``Candidate.lab_offset``) only for a row of ``lab``
        other than the reference group."""
        e = Effects(shear_rate_ref=self.shear_rate_ref, fmlp_M=float(fmlp))
        ref = self.labs[0] if self.labs else ""
        for n in self.effects:
            c = candidate(n)
            if c.lab_offset and lab == ref:
                continue
            e = c.effects(min(max(p[n], c.lower), c.upper), mu, R_cell, e)
        return e

    @staticmethod
    def _key_effects(eff: Effects) -> tuple:
        # the run's effects as a cache key; the relaxation time's factors (fMLP, scale) enter the
        # run only through the viscosity it gives (oracle.effects.Effects.viscosity), which
        # the key holds, so a level where it changes nothing (c = 0, or a liquid drop)
        # shares its run with the base model
        d = eff.as_dict()
        for k in ("lambda_fmlp", "fmlp_M", "lambda_fmlp_ref_M", "lambda_scale"):
            d.pop(k)
        return tuple(round(v, 10) for v in d.values())

    def _aspiration(self, dP, R_p, R_cell, mu, gamma, G, p, fmlp=0.0, lab=""):
        mu, G = self.at_level(p, mu, G, fmlp)
        scal = math.isinf(G) and self.similar
        mu_run = self.mu_ref if scal else mu
        eff = self._eff(p, mu_run, R_cell, fmlp, lab)
        key = ("asp", dP, R_p, R_cell, round(math.log(gamma), 10),
               None if scal else round(math.log(eff.viscosity(mu, G)), 10), None if scal else G,
               self._key_effects(eff))
        t, Lp, mu_app, status, reason = self._run(key, ("aspiration", dict(
            R_p=R_p, R_cell=R_cell, dP=dP, mu=mu_run, gamma=gamma, G=G, edge=self.edge, effects=eff,
            resolution=self._res(eff))))
        # time-scale similarity of the liquid drop: t ∝ μ^{1/(1−b)}
        k = (mu / self.mu_ref) ** (1.0 / (1.0 - eff.shear_b)) if scal else 1.0
        return t * k, Lp, mu_app * k, status

    def _indent(self, R_cell, mu, gamma, G, p, fmlp=0.0, lab=""):
        """(stiffness nN/µm, t s, force nN) of the indentation of the cells at ``fmlp``."""
        mu, G = self.at_level(p, mu, G, fmlp)
        eff = self._eff(p, mu, R_cell, fmlp, lab)
        key = ("ind", R_cell, round(math.log(eff.viscosity(mu, G)), 10), round(math.log(gamma), 10),
               None if math.isinf(G) else round(math.log(G), 10), self._key_effects(eff),
               self.indent_emulator is not None)
        if key not in self._cache and self.indent_emulator is not None:
            # one emulator call per level and parameter point, not one per force row
            self._cache[key] = self._indent_emulated(R_cell, eff.viscosity(mu, G), gamma, G, eff)
        return self._run(key, ("indentation", dict(G=G, mu=mu, gamma=gamma, R_cell=R_cell,
                                                   resolution=self._res(eff, "indent"),
                                                   steps_per_stroke=self.indent_steps, effects=eff)))

    def _res(self, eff, experiment: str = "transit"):
        """The resolution of a run of a cell with ``eff`` (:func:`oracle.settings.with_nucleus_mesh`):
        ``indent_resolution`` for indentation, else ``resolution``, with this model's nucleus mesh."""
        name = self.indent_resolution if experiment == "indent" else self.resolution
        return with_nucleus_mesh(name, eff, self.nucleus_mesh, experiment)

    def _run(self, key, job):
        """The cached result of the FE run ``job`` (:func:`execute`), made now unless this
        model is collecting the runs a batch needs (:func:`prefetch`), in which case the job
        is recorded and a placeholder of no value is returned."""
        if key in self._cache:
            return self._cache[key]
        if self._collect is not None:
            self._collect.setdefault(key, job)
            return PLACEHOLDER[job[0]]
        self._cache[key] = execute(job)
        self.n_fe += 1
        return self._cache[key]

    def prefetch(self, xs, data: Measurements | None = None) -> int:
        """Make the FE runs that predictions at the parameter points ``xs`` need, on
        ``workers`` processes (:func:`prefetch`); returns how many were made."""
        return prefetch([(self, x) for x in xs], data)

    def _similar(self, mu, G, eff):
        """(μ of the run, factor on its times): a liquid drop runs at ``mu_ref`` and its
        times scale as μ^{1/(1−b)} (the effects given relative to μ keep the similarity);
        a finite-G cell runs at its own viscosity (with its relaxation-time factors)."""
        if math.isinf(G) and self.similar:
            return self.mu_ref, (mu / self.mu_ref) ** (1.0 / (1.0 - eff.shear_b))
        return eff.viscosity(mu, G), 1.0

    @property
    def similar(self) -> bool:
        """Whether a liquid drop's μ is a time scale of these effects (none brings a rate
        of its own): its runs are then made once at ``mu_ref``."""
        return not any(candidate(n).own_time for n in self.effects)

    def mu_is_time_scale(self, data: Measurements | None = None) -> bool:
        """Whether a new μ changes no FE run of ``data``'s rows (default: all): a liquid
        drop whose effects bring no rate of their own (:attr:`similar`), without
        indentation rows (their stroke speed is fixed, so μ sets their capillary number)."""
        d = self.data if data is None else data
        return (self.G is not None and math.isinf(self.G) and self.similar
                and not np.isin(d.kind, INDENT_KINDS).any())

    def _threshold_dP(self, d, i, mu, gamma, G, p):
        """The entry threshold (Pa) of the FE pipette (:func:`oracle.experiments.aspiration.entry_threshold`):
        static, so it depends on γ and the tension law only (one search per geometry and law,
        counted as one FE run)."""
        mu, G = self.at_level(p, mu, G, d.fmlp[i])
        eff = self._eff(p, mu, d.R_cell[i], d.fmlp[i], d.lab[i])
        key = ("thr", d.R_p[i], d.R_cell[i], round(eff.dilation_K, 10))
        return gamma * self._run(key, ("threshold", dict(R_p=d.R_p[i], R_cell=d.R_cell[i], gamma=1.0, effects=eff,
                                                        edge=self.edge, resolution=self.resolution)))

    def _recovery_s(self, d, i, mu, gamma, G, p):
        """The recovery time (s) from aspect ratio aspect0 to aspect_end
        (:func:`oracle.experiments.recovery.run_recovery`); NaN when the cell does not recover."""
        mu, G = self.at_level(p, mu, G, d.fmlp[i])
        eff = self._eff(p, mu if math.isfinite(G) or not self.similar else self.mu_ref, d.R_cell[i], d.fmlp[i],
                        d.lab[i])
        mu_run, k = self._similar(mu, G, eff)
        key = ("rec", d.R_cell[i], d.aspect0[i], d.aspect_end[i], round(math.log(gamma), 10),
               round(math.log(mu_run), 10), None if math.isinf(G) else round(math.log(G), 10), self._key_effects(eff))
        # run_recovery applies the relaxation-time factors itself: the cell's own μ
        return k * self._run(key, ("recovery", dict(R_cell=d.R_cell[i], aspect0=d.aspect0[i],
                                                    aspect_end=d.aspect_end[i], mu=mu_run if math.isinf(G) else mu,
                                                    gamma=gamma, G=G, effects=eff, resolution=self._res(eff))))

    # the Newtonian reference drop of recovery_Tmu rows: its time scales as μR/γ, so one run
    # per geometry and resolution, made at these (its key holds only the geometry)
    _TMU_MU, _TMU_GAMMA = 100.0, 3.0e-5  # Pa·s, N/m

    def _recovery_Tmu(self, d, i, mu, gamma, G, p):
        """The tension-to-viscosity ratio (µm/s) of the constant-tension Newtonian liquid drop
        that recovers from aspect0 to aspect_end in the cell's recovery time
        (:meth:`_recovery_s`): the quantity a Newtonian-drop analysis of a recovery reports
        (Tran-Son-Tay et al. 1991, Hochmuth et al. 1993). For such a cell it is γ/μ whatever
        the window; NaN when the cell does not recover."""
        t_cell = self._recovery_s(d, i, mu, gamma, G, p)
        key = ("recN", d.R_cell[i], d.aspect0[i], d.aspect_end[i], self.resolution)
        t_ref = self._run(key, ("recovery", dict(R_cell=d.R_cell[i], aspect0=d.aspect0[i], aspect_end=d.aspect_end[i],
                                                 mu=self._TMU_MU, gamma=self._TMU_GAMMA, G=math.inf,
                                                 effects=Effects(), resolution=self.resolution)))
        return (t_ref / t_cell) * (self._TMU_GAMMA / self._TMU_MU) * 1e6

    def _transit_s(self, d, i, mu, gamma, G, p):
        """The transit time (s), first to last contact, through the row's constriction
        (:func:`oracle.experiments.transit.run_transit`, inviscid plasma); NaN unless passed."""
        mu, G = self.at_level(p, mu, G, d.fmlp[i])
        eff = self._eff(p, mu if math.isfinite(G) or not self.similar else self.mu_ref, d.R_cell[i], d.fmlp[i],
                        d.lab[i])
        mu_run, k = self._similar(mu, G, eff)
        key = ("tr", d.R_cell[i], d.R_min[i], d.a[i], d.R_cap[i], d.dP[i], round(math.log(gamma), 10),
               round(math.log(mu_run), 10), None if math.isinf(G) else round(math.log(G), 10), self._key_effects(eff))
        if self.transit_emulator is not None:
            return self._transit_emulated(d, i, eff.viscosity(mu, G), gamma, G, eff)[0]
        si = TransitSI(R_cell=d.R_cell[i], R_min=d.R_min[i], a=d.a[i], gamma=gamma, mu=mu_run, G=G,
                       delta_P=d.dP[i], R_capillary=d.R_cap[i])
        return k * self._run(key, ("transit", dict(params=si, resolution=self._res(eff), effects=eff)))

    def _transit_emulated(self, d, i, mu, gamma, G, eff):
        """(T s, sd of log T) of a transit row from the transit emulator: the median
        exp(E log T*) μ/ΔP of the creeping outcome and the emulator's predictive sd of log T*
        (noise included). NaN outside the emulator's box: it is not extrapolated."""
        other = [e for e in eff.active() if e not in ("lambda_fmlp", "lambda_scale")]
        if other:
            raise ValueError(f"the transit emulator knows the paper's cell only, not {', '.join(other)}: "
                             "fit these rows with FE runs (transit_emulator=None)")
        if abs(d.R_cap[i] / d.R_cell[i] - 1.25) > 1e-6:
            raise ValueError(f"the transit emulator was trained in capillaries of 1.25 R_cell; row {i} has "
                             f"R_cap = {d.R_cap[i] / d.R_cell[i]:.4g} R_cell")
        em = self.transit_emulator
        X = np.array([[G / d.dP[i], d.R_min[i] / d.R_cell[i], d.a[i] / d.R_cell[i], gamma / (d.dP[i] * d.R_min[i])]])
        if em.outside_box(X):
            return float("nan"), float("nan")
        m, sd = em.predict_log(X, return_std=True)
        return float(math.exp(m[0]) * mu / d.dP[i]), float(sd[0])

    def transit_log_sd(self, x) -> np.ndarray:
        """The transit emulator's predictive sd of log T at the parameters ``x`` for every
        row (0 for the other rows, and without an emulator)."""
        d = self.data
        out = np.zeros(len(d))
        if self.transit_emulator is None:
            return out
        p, mu, gamma, G = self.unpack(x)
        for i in np.flatnonzero(d.kind == "transit_s"):
            mu_c, G_c = self.at_level(p, mu, G, d.fmlp[i])
            eff = self._eff(p, mu_c, d.R_cell[i], d.fmlp[i], d.lab[i])
            out[i] = self._transit_emulated(d, i, eff.viscosity(mu_c, G_c), gamma, G_c, eff)[1]
        return out

    def represents(self, effect: str) -> bool:
        """Whether this forward model can run ``effect`` on its rows: an effect on the
        relaxation time needs a finite (or fitted) G, and the indentation emulator knows the
        paper's cell and the relaxation-time effects only (so does the transit emulator); a
        difference between laboratory groups needs rows of two groups or more."""
        if candidate(effect).finite_G and self.G is not None and math.isinf(self.G):
            return False
        if candidate(effect).lab_offset and len(self.labs) < 2:
            return False
        emulated = ((self.indent_emulator is not None and np.isin(self.data.kind, INDENT_KINDS).any())
                    or (self.transit_emulator is not None and (self.data.kind == "transit_s").any()))
        return not emulated or effect in EMULATED_EFFECTS

    def _indent_emulated(self, R_cell, mu, gamma, G, eff):
        """(stiffness nN/µm, t s, force nN) from the indentation emulator: the Worthen
        protocol (IndentProtocol's defaults, on which it was trained) at λ = μ/G, with μ the
        viscosity the cell runs with (an fMLP-dependent λ included)."""
        if not math.isfinite(G):
            raise ValueError("the indentation emulator is of Maxwell cells (finite G): a Newtonian cell's "
                             "indentation rows need FE runs (indent_emulator=None)")
        other = [e for e in eff.active() if e not in ("lambda_fmlp", "lambda_scale")]
        if other:
            raise ValueError(f"the indentation emulator knows the paper's cell only, not {', '.join(other)}: "
                             "fit these rows with FE runs (indent_emulator=None)")
        em, proto = self.indent_emulator, IndentProtocol(G=G, mu=mu, gamma=gamma, R_cell=R_cell)
        if abs(proto.depth / proto.R_cell - 0.5 * em.s_[-1]) > 1e-9 or R_cell != IndentProtocol.R_cell:
            raise ValueError(f"the indentation emulator was trained at R_cell = {IndentProtocol.R_cell * 1e6:g} µm "
                             f"and depth {0.5 * em.s_[-1]:g} R_cell; these rows have R_cell = {R_cell * 1e6:g} µm")
        X = np.array([proto.relaxation_time * proto.speed / R_cell, gamma / (G * R_cell)])
        Fs = em.predict(X)
        k = em.predict_stiffness(X) * G * R_cell
        return float(k * 1e3), em.s_ * R_cell / proto.speed, Fs * G * R_cell**2 * 1e9

    def predict(self, x, data: Measurements | None = None) -> np.ndarray:
        """Predictions of the rows of ``data`` (default: all), with the correction if any.
        With ``workers`` > 1 the point's missing FE runs are made in parallel first."""
        d = self.data if data is None else data
        if self.workers > 1 and self._collect is None:
            self.prefetch([x], d)
        out = self._predict(x, d)
        if self.correction:
            lg = d.log_scale
            dx = None if self.correction_at is None else np.asarray(x, dtype=float) - self.correction_at
            for i in range(len(d)):
                key = self._row_key(d, i)
                c = self.correction.get(key)
                if c is None:
                    raise ValueError(f"row {i} ({d.kind[i]}) has no correction to resolution {self.corrected_to}")
                if dx is not None:
                    s = float(self.correction_grad[key] @ dx)
                    c = c * math.exp(s) if lg[i] else c + s
                out[i] = out[i] * c if lg[i] else out[i] + c
        return out

    def _predict(self, x, d: Measurements) -> np.ndarray:
        p, mu0, gamma, G = self.unpack(x)
        out = np.empty(len(d))
        ref = self.labs[0] if len(self.labs) else ""
        for i in range(len(d)):
            # a laboratory group's viscosity factor (a random effect: temperature, protocol)
            mu = mu0 if d.lab[i] == ref else mu0 * math.exp(p[lab_name(d.lab[i])])
            if d.kind[i] in INDENT_KINDS:
                k, t, F = self._indent(d.R_cell[i], mu, gamma, G, p, d.fmlp[i], d.lab[i])
                if d.kind[i] == "stiffness":
                    out[i] = k
                else:
                    out[i] = np.interp(d.t[i], t, F) if len(t) else float("nan")
                continue
            if d.kind[i] in OTHER_KINDS:
                out[i] = getattr(self, "_" + d.kind[i])(d, i, mu, gamma, G, p)
                continue
            t, Lp, mu_app, status = self._aspiration(d.dP[i], d.R_p[i], d.R_cell[i], mu, gamma, G, p, d.fmlp[i],
                                                     d.lab[i])
            if d.kind[i] == "Lp":
                out[i] = np.interp(d.t[i], t, Lp) * 1e6 if len(t) else float("nan")
            else:
                out[i] = mu_app if status == "entered" else float("nan")
        return out


# what a run stands for while a batch only collects the runs it needs (Forward._run)
PLACEHOLDER = {"aspiration": (np.zeros(0), np.zeros(0), float("nan"), "failed", "collecting"),
               "indentation": (float("nan"), np.zeros(0), np.zeros(0)), "threshold": float("nan"),
               "recovery": float("nan"), "transit": float("nan")}


def execute(job) -> object:
    """One FE run of the loop, ``job`` = (kind, keyword arguments), reduced to what the
    forward model keeps of it; a module-level function, so that worker processes can run it."""
    kind, kw = job
    if kind == "aspiration":
        kw = dict(kw)
        r = aspirate(kw.pop("R_p"), kw.pop("R_cell"), kw.pop("dP"), kw.pop("mu"), kw.pop("gamma"), **kw)
        return (r.t.copy(), r.Lp.copy(), r.mu_app, r.status, r.scaled.reason)
    if kind == "indentation":
        kw = dict(kw)
        proto = IndentProtocol(G=kw.pop("G"), mu=kw.pop("mu"), gamma=kw.pop("gamma"), R_cell=kw.pop("R_cell"))
        r = run_indent(proto, **kw)
        ok = r.status == "ok"
        return (r.stiffness * 1e3 if ok else float("nan"), r.t if ok else np.zeros(0),
                r.force * 1e9 if ok else np.zeros(0))
    if kind == "threshold":
        return entry_threshold(**kw)
    if kind == "recovery":
        kw = dict(kw)
        r = run_recovery(kw.pop("R_cell"), kw.pop("aspect0"), kw.pop("aspect_end"), kw.pop("mu"), kw.pop("gamma"), **kw)
        return r.t_recovery if r.status == "ok" else float("nan")
    if kind == "transit":
        r = run_transit(kw["params"], resolution=kw["resolution"], keep_histories=False, effects=kw["effects"])
        return r.T if r.status == "passed" else float("nan")
    raise ValueError(f"unknown loop run {kind!r}")


_POOLS: dict = {}


def _pool(workers: int):
    """The loop's worker pool of ``workers`` processes, started once and kept (spawned, and
    ended with this process: :func:`oracle.campaign.spawn_pool`)."""
    if workers not in _POOLS:
        import atexit

        from oracle.campaign import spawn_pool

        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, "1")
        pool = _POOLS[workers] = spawn_pool(workers)
        atexit.register(pool.terminate)
    return _POOLS[workers]


def prefetch(points, data: Measurements | None = None, owner: "Forward | None" = None) -> int:
    """Make, in parallel, the FE runs that the predictions at ``points`` (pairs of a
    :class:`Forward` and its parameter point) still need, each into the cache of the model
    that needs it (models that share a cache, as :meth:`Forward.with_effects` makes them,
    share their runs). The runs go to the ``workers`` processes of ``owner`` (default: the
    first point's model) and are counted in its ``n_fe``. Runs are deterministic, so a prediction after it is the one
    without it. A point that cannot be predicted (e.g. no finite G for indentation rows) is
    left to the prediction itself to report. Returns the number of runs made."""
    points = [(f, np.asarray(x, dtype=float)) for f, x in points if isinstance(f, Forward)]
    if not points:
        return 0
    owner = owner or points[0][0]
    todo: dict = {}  # (id of the cache, key) -> (cache, job)
    for f, x in points:
        jobs: dict = {}
        f._collect = jobs
        try:
            f._predict(x, f.data if data is None else data)
        except (ValueError, KeyError):
            pass
        finally:
            f._collect = None
        for k, j in jobs.items():
            if k not in f._cache:
                todo.setdefault((id(f._cache), k), (f._cache, j))
    if not todo:
        return 0
    items = list(todo.items())
    if owner.workers > 1 and len(items) > 1:
        results = _pool(owner.workers).map(execute, [j for _, (_, j) in items], chunksize=1)
    else:
        results = [execute(j) for _, (_, j) in items]
    for ((_, k), (cache, _)), r in zip(items, results):
        cache[k] = r
    owner.n_fe += len(items)
    return len(items)
