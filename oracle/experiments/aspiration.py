"""Micropipette-like entrance: a cell pushed by ΔP into a pipette of radius R_p whose
inner edge is rounded with radius a (a* = a/R_cell small: 0.25, 0.5), as the a* → 0
limit of the paper's Fig. 10 (Bathe et al. 2002) and the experiment behind the measured
aspiration data.

Configuration: the cell (sphere) starts touching the mouth from below (z < 0); ΔP on the
free surface outside the contact ring (upstream), 0 inside the pipette; frictionless
contact; plasma inviscid. Outputs: the aspirated length L_p(t) (front pole above the
mouth plane z = 0), the entry time (L_p reaches R_cell, or the cell passes) and the
apparent viscosity of the liquid-drop relation (Yeung & Evans 1989),

    μ_app = R_p (ΔP − ΔP_crit) / [m (dL_p/dt) (1 − R_p/R_cell)],  ΔP_crit = 2γ(1/R_p − 1/R_cell),

evaluated with the model's own dL_p/dt and reported as the effective m: the value that
makes μ_app equal the model's viscosity (the literature uses m ≈ 6).
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field

import numpy as np

from .. import __version__
from ..geometry import Pipette
from ..effects import Effects, components
from ..mesh import sphere_curve
from ..solver import CellSolver, Decision, Resolution, SolverError, simulate
from ..status import Status
from ..units import ParameterError
from .loads import TransitPressure
from .transit import _touch


@dataclass
class AspirationResult:
    status: Status
    reason: str
    R_star: float  # R_p / R_cell
    a_star: float
    gamma_star: float  # γ / (ΔP R_p)
    t_star: np.ndarray = field(default_factory=lambda: np.zeros(0))  # tΔP/μ
    Lp: np.ndarray = field(default_factory=lambda: np.zeros(0))  # aspirated length / R_cell
    entry_time_star: float = float("nan")
    rate: float = float("nan")  # dL_p/dt (R_cell ΔP/μ) over the fit range
    m_eff: float = float("nan")
    fit_range: tuple = (float("nan"), float("nan"))
    steps: int = 0
    wall_s: float = 0.0
    volume_drift: float = float("nan")
    curve_final: np.ndarray = field(default_factory=lambda: np.zeros((2, 0)))  # surface vertices at the end (R_cell)
    area_final: float = float("nan")  # surface area at the end / R_cell²
    oracle_version: str = __version__

    def summary(self) -> dict:
        return dict(experiment="aspiration", R_star=self.R_star, a_star=self.a_star, gamma_star=self.gamma_star,
                    status=self.status, reason=self.reason, entry_time_star=self.entry_time_star, rate=self.rate,
                    m_eff=self.m_eff, fit_range=list(self.fit_range), steps=self.steps, wall_s=self.wall_s,
                    volume_drift=self.volume_drift)


def run_aspiration(R_star: float, a_star: float, gamma_star: float, resolution: str | Resolution = "default",
                   t_star_max: float = 200.0, G_star: float = math.inf, effects: Effects | None = None,
                   mu: float = 1.0, dP: float = 1.0, R_cell: float = 1.0, material=None,
                   snap_speed: float = 1.0e3) -> AspirationResult:
    """Aspiration in scaled form (lengths / R_cell, stresses / ΔP, times / (μ/ΔP)):
    R* = R_p/R_cell, a* = edge radius / R_cell, γ* = γ/(ΔP R_p), G* = G/ΔP (∞: the
    Newtonian liquid drop). ``effects`` are dimensional (:mod:`oracle.effects`): their
    scaled size needs the cell's μ (Pa·s), ΔP (Pa) and R_cell (m), which default to 1
    (then the scaled and the SI numbers coincide); :func:`aspirate` passes them.
    ``material`` replaces the cell's law (scaled units) by a user's own, e.g. one
    outside the effects library."""
    t_wall = time.perf_counter()
    for name, v, lo, hi in (("R*", R_star, 0.0, 1.0), ("a*", a_star, 0.0, math.inf)):
        if not (math.isfinite(v) and lo < v < hi):
            raise ParameterError(f"{name} must be in ({lo}, {hi}), got {v!r}")
    if not (math.isfinite(gamma_star) and gamma_star >= 0):
        raise ParameterError(f"gamma* must be a non-negative finite number, got {gamma_star!r}")
    res = Resolution.resolve(resolution)
    # scaled: length R_cell, stress ΔP, time μ/ΔP; γ/(ΔP R_cell) = γ* R*
    body = Pipette(R_star, a_star)
    if not (G_star > 0):
        raise ParameterError(f"G* must be positive (inf: Newtonian), got {G_star!r}")
    # scaled components: stress unit ΔP, length unit R_cell, time unit μ/ΔP
    law = material
    material, tension, film = components(mu, G_star * dP, gamma_star * R_star * dP * R_cell, effects,
                                         stress_ref=dP, length_ref=R_cell, area0=4.0 * math.pi)
    if law is not None:
        material = law(mu, dP) if callable(law) else law
    load = TransitPressure(1.0, body, touch_tol=1e-9)
    solver = CellSolver(material, tension, bodies=[body], load=load, resolution=res, film=film)
    # start below the mouth: the sphere touching the rounded edge
    state = solver.initial_state(sphere_curve(64, 1.0, -1.0 - a_star))
    _touch(state, body)
    V0 = state.mesh.volume()
    state.volume0 = V0
    decide = _entry_rule(t_star_max)

    try:
        state, log, decision, _ = simulate(solver, state, decide, dt0=res.cfl * res.h * res.contact_factor)
    except (SolverError, np.linalg.LinAlgError, ValueError) as exc:
        return AspirationResult(Status.FAILED, f"{type(exc).__name__}: {exc}", R_star, a_star, gamma_star,
                                wall_s=time.perf_counter() - t_wall)
    h = log.arrays()
    t, Lp = h["t"], h["z_front"]
    snapped = decision.status == Status.FAILED and len(t) > 1 and h["max_speed"][-1] > snap_speed
    if snapped:
        # as in transit: a Maxwell cell with no elastic equilibrium in the mouth (ΔP well
        # above G) jumps in; the time step collapses while the surface races
        decision = Decision(True, Status.ENTERED, f"elastic snap-through: the time step collapsed ({decision.reason}) "
                            f"while the surface moved at {h['max_speed'][-1]:.3g} ΔP R/μ (> {snap_speed:g}) at "
                            f"t*={t[-1]:.3g} with L_p = {Lp[-1]:.3f} R_cell; the entry time is the time reached")
    out = AspirationResult(decision.status, decision.reason, R_star, a_star, gamma_star, t_star=t, Lp=Lp,
                           steps=len(t) - 1, wall_s=0.0, volume_drift=float(np.max(np.abs(h["volume"] / V0 - 1.0))),
                           curve_final=state.mesh.curve.X.copy(), area_final=float(state.mesh.curve.area()))
    if decision.status == Status.ENTERED:
        _fit_entry(out, t, Lp, R_star, gamma_star, snapped)
    out.wall_s = time.perf_counter() - t_wall
    return out


def _entry_rule(t_star_max: float):
    """The aspiration's stop rule, ``decide(state, result, log) -> Decision`` for
    :func:`oracle.driver.simulate` (scaled units): entered when the front reaches
    L_p = 1 (R_cell); blocked after 20 steps in a row slower than 1e-5 ΔP R/μ, or past
    ``t_star_max`` while creeping below 1e-3; failed past ``t_star_max`` while faster."""
    slow = {"n": 0}

    def decide(st, r, log):
        Lp = st.mesh.curve.X[1, -1]
        if Lp >= 1.0:
            return Decision(True, Status.ENTERED, "aspirated length reached R_cell")
        slow["n"] = slow["n"] + 1 if r.max_speed < 1e-5 else 0
        if slow["n"] >= 20:
            return Decision(True, Status.BLOCKED, f"at rest with L_p = {Lp:.4f} R_cell (below the critical pressure)")
        if st.t > t_star_max:
            if r.max_speed < 1e-3:
                return Decision(True, Status.BLOCKED, f"no entry by t* = {t_star_max:g}: creeping at {r.max_speed:.2e} "
                                f"ΔP R/μ with L_p = {Lp:.4f} R_cell (below the critical pressure)")
            return Decision(True, Status.FAILED, f"no entry by t* = {t_star_max:g} while moving at {r.max_speed:.2e}")
        return Decision(False)

    return decide


def _fit_entry(out: AspirationResult, t: np.ndarray, Lp: np.ndarray, R_star: float, gamma_star: float,
               snapped: bool) -> None:
    """Fill an entered run's ``entry_time_star``, ``rate``, ``fit_range`` and ``m_eff`` in
    ``out`` from its history t* and L_p (R_cell): the rate dL_p/dt* fitted over
    R* <= L_p <= 0.9 (at least 5 points; then m_eff by the liquid-drop relation), or for
    a snap-through the mean rate from the start."""
    out.entry_time_star = float(t[-1])
    # the liquid-drop relation describes the steady entry once the projection is a
    # cylinder: fit dL_p/dt for R_p <= L_p <= 0.9 R_cell
    lo, hi = R_star, 0.9
    w = (Lp >= lo) & (Lp <= hi)
    if snapped:
        # the jump completes the entry at once: the mean rate from the start
        out.rate = float((1.0 - Lp[0]) / max(t[-1], 1e-300))
        out.fit_range = (float(Lp[0]), 1.0)
    elif w.sum() >= 5:
        out.rate = float(np.polyfit(t[w], Lp[w], 1)[0])
        out.fit_range = (lo, hi)
        dP_crit = 2.0 * gamma_star * R_star * (1.0 / R_star - 1.0)  # scaled: 2γ(1/R_p − 1/R_cell)
        out.m_eff = float(R_star * (1.0 - dP_crit) / (out.rate * (1.0 - R_star)))


APP_M = 6.0  # the liquid-drop relation's m (Yeung & Evans 1989)


@dataclass
class DimensionalAspiration:
    """An aspiration in SI units: t (s), L_p (m), and the apparent viscosity μ_app (Pa·s)
    by the liquid-drop relation (Yeung & Evans 1989) with m = 6 applied to the model's own entry
    rate: what an experimenter would report from this run."""

    scaled: AspirationResult
    t: np.ndarray
    Lp: np.ndarray
    rate: float  # m/s
    mu_app: float
    dP_crit: float

    @property
    def status(self) -> str:
        return self.scaled.status


def aspirate(R_p: float, R_cell: float, dP: float, mu: float, gamma: float, G: float = math.inf,
             edge: float = 0.25, effects: Effects | None = None, resolution: str | Resolution = "default",
             t_star_max: float = 200.0, material=None) -> DimensionalAspiration:
    """Micropipette aspiration, SI inputs: pipette radius R_p (m), cell radius R_cell (m),
    excess pressure dP (Pa), viscosity mu (Pa·s; with shear-thinning its value at
    ``effects.shear_rate_ref``), cortical tension gamma (N/m), modulus G (Pa; ∞ for the
    liquid drop), mouth edge radius ``edge`` as a fraction of R_cell. ``material``: a
    law of the user's own, or a callable (mu, dP) -> law in the scaled units. With
    ``effects.lambda_fmlp`` the cell's viscosity is μ (1 + c/c_ref)^β (its relaxation time
    at the run's fMLP concentration, :class:`oracle.effects.Effects`)."""
    for name, v in (("R_p", R_p), ("R_cell", R_cell), ("dP", dP), ("mu", mu)):
        if not (math.isfinite(v) and v > 0):
            raise ParameterError(f"{name} must be positive and finite, got {v!r}")
    if not (math.isfinite(gamma) and gamma >= 0):
        raise ParameterError(f"gamma must be non-negative and finite, got {gamma!r}")
    if effects is not None:
        mu = effects.viscosity(mu, G)  # an fMLP-dependent relaxation time: λ(c) at the same G
    R_star = R_p / R_cell
    res = run_aspiration(R_star, edge, gamma / (dP * R_p), resolution=resolution, t_star_max=t_star_max,
                         G_star=G / dP, effects=effects, mu=mu, dP=dP, R_cell=R_cell, material=material)
    T = mu / dP
    dP_crit = 2.0 * gamma * (1.0 / R_p - 1.0 / R_cell)
    rate = res.rate * R_cell / T if math.isfinite(res.rate) else float("nan")
    mu_app = R_p * (dP - dP_crit) / (APP_M * rate * (1.0 - R_star)) if math.isfinite(rate) else float("nan")
    return DimensionalAspiration(res, res.t_star * T, res.Lp * R_cell, rate, mu_app, dP_crit)


def threshold_pressure(R_p: float, R_cell: float, gamma: float, effects: Effects | None = None,
                       n: int = 400, entered: float = 1.0) -> float:
    """The smallest excess pressure (Pa) at which a cell of radius ``R_cell`` (m) and
    cortical tension ``gamma`` (N/m) enters a pipette of radius ``R_p`` (m): the largest
    pressure of static equilibrium along the entry, ΔP(L) = 2 γ(A) (1/R_in − 1/R_out),
    over the projection lengths L ≤ ``entered`` R_cell (the length at which
    :func:`run_aspiration` counts the cell as entered; a spherical cap inside of radius R_in ≥ R_p, then a
    cylinder capped by a hemisphere of R_p; the outer part a sphere of radius R_out cut by
    the mouth, holding the rest of the volume). Below it the cell comes to rest; above it,
    no equilibrium remains and it flows in (Evans & Yeung 1989). For a constant tension the
    maximum is at the hemispherical projection, 2γ(1/R_p − 1/R_out), close to the Laplace
    estimate 2γ(1/R_p − 1/R_cell); a tension rising with area dilation
    (``effects.dilation_K``, :class:`oracle.materials.DilationTension`) raises it along the
    entry. Viscous and elastic-relaxing effects do not change a static threshold. The
    mouth is taken sharp (the oracle's rounded edge of a few tenths of R_cell shifts the
    FE threshold by a few per cent). ``n``: points of the entry path. Raises
    ParameterError unless 0 < R_p < R_cell and γ > 0."""
    for name, v in (("R_p", R_p), ("R_cell", R_cell), ("gamma", gamma)):
        if not (math.isfinite(v) and v > 0):
            raise ParameterError(f"{name} must be positive and finite, got {v!r}")
    if not R_p < R_cell:
        raise ParameterError(f"the pipette (R_p = {R_p:g} m) must be narrower than the cell ({R_cell:g} m)")
    e = effects or Effects()
    rp = R_p / R_cell
    V = 4.0 / 3.0 * math.pi

    def outer(v_in):
        # the sphere of radius R cut by the mouth circle (radius rp) on its far side:
        # volume 4/3 π R³ − cap(h), h = R − √(R² − rp²); area 4πR² − 2πRh
        def vol(R):
            h = R - math.sqrt(max(R * R - rp * rp, 0.0))
            return 4.0 / 3.0 * math.pi * R**3 - math.pi * h * h * (3.0 * R - h) / 3.0
        lo, hi = rp, 2.0
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if vol(mid) < V - v_in else (lo, mid)
        R = 0.5 * (lo + hi)
        h = R - math.sqrt(R * R - rp * rp)
        return R, 4.0 * math.pi * R * R - 2.0 * math.pi * R * h

    best = 0.0
    # the inner cap: height c from 0 to rp (radius (rp² + c²)/(2c)); then a cylinder of length ℓ
    for c in np.linspace(rp / n, rp, n):
        r_in = (rp * rp + c * c) / (2.0 * c)
        v_in = math.pi * c * c * (3.0 * r_in - c) / 3.0
        if v_in >= V:
            break
        R_out, a_out = outer(v_in)
        area = a_out + 2.0 * math.pi * r_in * c
        g = gamma * (1.0 + e.dilation_K * (area / (4.0 * math.pi) - 1.0))
        best = max(best, 2.0 * g / R_cell * (1.0 / r_in - 1.0 / R_out))
    v_hemi = 2.0 / 3.0 * math.pi * rp**3
    for ell in np.linspace(0.0, min((V - v_hemi) / (math.pi * rp * rp), entered - rp), n)[1:]:
        v_in = v_hemi + math.pi * rp * rp * ell
        if v_in >= V - 1e-9:
            break
        R_out, a_out = outer(v_in)
        if R_out <= rp * (1.0 + 1e-9):
            break
        area = a_out + 2.0 * math.pi * rp * rp + 2.0 * math.pi * rp * ell
        g = gamma * (1.0 + e.dilation_K * (area / (4.0 * math.pi) - 1.0))
        best = max(best, 2.0 * g / R_cell * (1.0 / rp - 1.0 / R_out))
    return float(best)


def entry_threshold(R_p: float, R_cell: float, gamma: float, effects: Effects | None = None, edge: float = 0.25,
                    resolution: str | Resolution = "coarse", rtol: float = 2e-3) -> float:
    """The entry threshold ΔP_c (Pa) of the FE oracle's own pipette (mouth edge radius
    ``edge`` R_cell): the pressure between the largest at which :func:`run_aspiration`
    holds the cell (blocked, or still creeping short of entry at t* = 200 μ/ΔP: near the
    threshold the entry slows without bound) and the smallest at which it enters,
    bisected to ``rtol``. A static threshold depends on the tension law only: the run uses a
    Newtonian cell (the viscosity sets the time to rest, not where it rests) with the
    tension of ``effects`` (``dilation_K``); ΔP_c/γ is found once per geometry and tension
    law (:func:`_threshold_scaled`, cached). :func:`threshold_pressure` is the sharp-mouth
    static estimate that brackets the search."""
    for name, v in (("R_p", R_p), ("R_cell", R_cell), ("gamma", gamma)):
        if not (math.isfinite(v) and v > 0):
            raise ParameterError(f"{name} must be positive and finite, got {v!r}")
    if not R_p < R_cell:
        raise ParameterError(f"the pipette (R_p = {R_p:g} m) must be narrower than the cell ({R_cell:g} m)")
    K = (effects or Effects()).dilation_K
    res = Resolution.resolve(resolution)
    return gamma / R_cell * _threshold_scaled(round(R_p / R_cell, 12), round(K, 12), float(edge), res.name, rtol)


@functools.lru_cache(maxsize=4096)
def _threshold_scaled(rp: float, K: float, edge: float, resolution: str, rtol: float) -> float:
    """ΔP_c R_cell/γ of the FE pipette for R_p/R_cell = ``rp`` and tension dilation ``K``."""
    guess = threshold_pressure(rp, 1.0, 1.0, Effects(dilation_K=K))

    def enters(x):  # x = ΔP R_cell/γ; scaled run with ΔP = 1, R_cell = 1: γ* = γ/(ΔP R_p) = 1/(x rp)
        r = run_aspiration(rp, edge, 1.0 / (x * rp), resolution=resolution, effects=Effects(dilation_K=K))
        if r.status == Status.FAILED and not r.reason.startswith("no entry by"):
            raise ParameterError(f"the entry-threshold search failed at ΔP R_cell/γ = {x:.4g}: {r.reason}")
        return r.status == Status.ENTERED

    lo, hi = 0.8 * guess, 1.25 * guess
    while enters(lo):
        lo, hi = 0.8 * lo, lo
    while not enters(hi):
        lo, hi = hi, 1.25 * hi
    while hi / lo - 1.0 > rtol:
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if enters(mid) else (mid, hi)
    return math.sqrt(lo * hi)
