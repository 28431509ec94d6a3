"""Indentation of a Maxwell cell (Worthen et al. 1989 protocol, as Bathe et al. 2002 model it).

Configuration only: the cell (radius R_cell) rests on a rigid flat substrate and a rigid
flat-ended cylindrical indenter (radius 1 µm, corner radius 0.15 µm) on the axis presses
it at 5.1 µm/s to 1.5 µm, then returns at the same speed to zero displacement. Both
contacts are frictionless; there is no external pressure. t = 0 when the undeformed
sphere touches both.

Scaled units inside: lengths / R_cell, stresses / G, times / λ (λ = μ/G), so the cell has
μ = G = 1 and the problem depends on λV/R_cell and γ/(G R_cell) only (the similarity of
Bathe et al. 2002) besides the fixed geometry ratios and Δ_max / R_cell.

Outputs: indenter force F(t) (compressive positive, nN), depth Δ(t), F(Δ) for both
strokes, stiffness (least-squares slope of F against Δ on the loading stroke over the
fit window, the squares integrated over Δ (:func:`loading_slope`), default the whole stroke
0–1.5 µm: the paper defines the stiffness as "the
slope of the linear, compressive portion" without a window, and the computed loading
curve is close to linear over the whole stroke; docs/validation/indent_table1.md gives
the slope for other windows), hysteresis (area between
the loading and unloading branches, ∮ F dΔ, in nN·µm = fJ), and the shapes at maximum
indentation and at return.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.integrate import trapezoid

from .. import __version__
from ..geometry import FlatPunch, Plane
from ..effects import components
from ..mesh import sphere_curve
from ..materials import DEFAULT_RATE, check_rate, scheme_of
from ..solver import CellSolver, Decision, Resolution, SolverError, run_settings, simulate
from ..status import Status
from ..units import ParameterError
from .protocol import INDENT_BOX, CampaignExperiment, objective_rate


# below this λV/R_cell the Maxwell cell is Newtonian to within round-off (measured: the
# stiffness at λV/R_cell = 3.9e-9 and 3.9e-11 moved by 34 %; docs/oracle.md)
LAMBDA_V_OVER_R_MIN = 1e-6


@dataclass(frozen=True)
class IndentProtocol:
    """SI inputs of an indentation (defaults: Worthen et al. 1989, Bathe et al. 2002)."""

    G: float  # Pa
    mu: float  # Pa s
    gamma: float  # N/m
    R_cell: float = 4.0e-6
    indenter_radius: float = 1.0e-6
    corner_radius: float = 0.15e-6
    speed: float = 5.1e-6  # m/s
    depth: float = 1.5e-6  # m
    fit_window: tuple | None = None  # depth range of the stiffness fit (m); None: the whole stroke

    def validate(self):
        """Raises :class:`ParameterError` for a non-positive or non-finite input, a
        geometry that does not fit, or a finite modulus so large that the cell's
        relaxation time is below ``LAMBDA_V_OVER_R_MIN`` R_cell/V (use ``G = inf``: the
        Newtonian limit, which the Maxwell cell approaches there)."""
        for name in ("mu", "R_cell", "indenter_radius", "corner_radius", "speed", "depth"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ParameterError(f"{name} must be a positive finite number, got {v!r}")
        if not (isinstance(self.G, (int, float)) and self.G > 0):
            raise ParameterError(f"G must be positive (inf for a Newtonian cell), got {self.G!r}")
        if math.isfinite(self.G) and self.relaxation_time * self.speed / self.R_cell < LAMBDA_V_OVER_R_MIN:
            raise ParameterError(
                f"G = {self.G:g} Pa makes the relaxation time mu/G = {self.relaxation_time:.3g} s, below "
                f"{LAMBDA_V_OVER_R_MIN:g} R_cell/V = {LAMBDA_V_OVER_R_MIN * self.R_cell / self.speed:.3g} s, where the "
                "Maxwell cell is Newtonian to within round-off and its scaled problem loses precision: use G = inf")
        if not (math.isfinite(self.gamma) and self.gamma >= 0):
            raise ParameterError(f"gamma must be a non-negative finite number, got {self.gamma!r}")
        if not self.corner_radius < self.indenter_radius < self.R_cell:
            raise ParameterError("need corner radius < indenter radius < R_cell")
        if not self.depth < self.R_cell:
            raise ParameterError("depth must be below R_cell")
        lo, hi = self.window
        if not (0 <= lo < hi <= self.depth * (1 + 1e-12)):
            raise ParameterError("fit window must lie within [0, depth]")

    @property
    def window(self) -> tuple:
        return (0.0, self.depth) if self.fit_window is None else tuple(self.fit_window)

    @property
    def t_turn(self) -> float:
        return self.depth / self.speed

    @property
    def relaxation_time(self) -> float:
        """λ = μ/G in s (0 for a Newtonian cell)."""
        return self.mu / self.G

    @property
    def stress_scale(self) -> float:
        """The solver's stress unit (Pa): G for a Maxwell cell, μV/R_cell for a Newtonian one."""
        return self.G if math.isfinite(self.G) else self.mu * self.speed / self.R_cell


@dataclass
class IndentResult:
    status: Status
    reason: str
    protocol: IndentProtocol
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))  # s
    depth: np.ndarray = field(default_factory=lambda: np.zeros(0))  # m
    force: np.ndarray = field(default_factory=lambda: np.zeros(0))  # N, compressive > 0
    stiffness: float = float("nan")  # N/m
    hysteresis: float = float("nan")  # J (area between branches)
    peak_force: float = float("nan")  # N
    shape_max: np.ndarray | None = None  # (2, nodes) m, at maximum indentation
    shape_end: np.ndarray | None = None  # at return
    steps: int = 0
    wall_s: float = 0.0
    volume_drift: float = float("nan")
    resolution: dict = field(default_factory=dict)
    oracle_version: str = __version__
    objective_rate: str = DEFAULT_RATE  # the Maxwell law's finite-strain form

    def summary(self) -> dict:
        p = self.protocol
        return dict(
            experiment="indent", objective_rate=self.objective_rate, G_Pa=p.G, mu_Pa_s=p.mu, gamma_pN_per_um=p.gamma * 1e6,
            stiffness_nN_per_um=self.stiffness * 1e3, hysteresis=self.hysteresis * 1e15,
            hysteresis_units="nN um", peak_force_nN=self.peak_force * 1e9,
            fit_window_um=[w * 1e6 for w in p.window], status=self.status, reason=self.reason,
            steps=self.steps, wall_s=self.wall_s, volume_drift=self.volume_drift,
            t=self.t.tolist(), depth=(self.depth * 1e6).tolist(), force_nN=(self.force * 1e9).tolist(),
            resolution=self.resolution.get("name", ""), oracle_version=self.oracle_version,
        )


def indent_resolution(name: str = "default") -> Resolution:
    """The transit presets with a finer contact zone (the 0.15 µm corner is 0.0375 R_cell)
    and a step bound of 1/300 of a stroke, and a surface redistributed only when an edge is
    shorter than 0.42 of its target (transit: 0.5). Each redistribution re-meshes and
    transfers the stress, and each transfer smooths the stress peak at the indenter's
    corner: the force falls by 0.1–0.3 % at every re-mesh of the loading stroke. At 0.5 half
    of the 22 re-meshes of the stiffest Table 1 cell come one step after the one before (an
    edge at the edge of the contact zone at 0.45–0.49 of a target that the new contact set
    has just doubled). Over step bounds of 1/250 to 1/400 of a stroke at five points of the
    emulator's box, 0.42 keeps the mean stiffness within 0.1 % of 0.5's and cuts the spread at
    the Table 1 point from 0.43 % to 0.19 % (sd; 14–15 re-meshes instead of 18–22); 0.35
    cuts the re-meshes further but lowers the mean by 1.2 % at λV/R = 0.087, γ/(GR) = 0.013
    (sd 0.86 %), so edges that short cost accuracy (docs/oracle.md). The Maxwell law is
    integrated by the second-order exponential update and the surface edges along a body
    keep the body's shape (no mid-node spline there): at the stiffest Table 1 point h/2
    and dt/2 then change the stiffness by +0.07 % and +0.13 % (backward Euler with every
    edge splined: +0.88 % and −0.91 %), and the step-bound scan's sd falls from 0.51 % to
    0.10 % (docs/validation/indent_table1.md, time_scheme.md). The settings are
    :meth:`oracle.settings.Resolution.resolve` of ``name`` for ``"indent"``."""
    return Resolution.resolve(name, "indent")


def effective_resolution(protocol: IndentProtocol, resolution: str | Resolution = "default",
                         steps_per_stroke: int = 300) -> Resolution:
    """The settings an indentation runs with (and is keyed by in a store): the preset,
    with the external drag relative to the cell's effective viscosity over a step."""
    res = copy.copy(Resolution.resolve(resolution, "indent"))
    # the vanishing drag must stay negligible against the cell's own stiffness over a
    # step, μ_eff = μ dt/(λ + dt), not against μ: for a nearly elastic cell (λ ≫ dt) a drag
    # of 1e-6 μ dissipated a quarter of the indentation work (docs/validation/indent_energy.md)
    if math.isfinite(protocol.G):
        dt_step = (protocol.t_turn / protocol.relaxation_time) / steps_per_stroke  # scaled, λ = 1
        res.drag = res.drag * dt_step / (1.0 + dt_step)
    return res


def _law_resolution(res: Resolution, material) -> Resolution:
    """``res`` with the time scheme ``material`` runs with (:func:`oracle.materials.scheme_of`):
    the presets' exponential update is the Maxwell law's; a network, shear-thinning or
    compound cell runs, and is recorded, with backward Euler."""
    scheme = scheme_of(material, res.time_scheme)
    return res if scheme == res.time_scheme else replace(res, time_scheme=scheme)


def loading_slope_weights(depth) -> np.ndarray:
    """Weights w (same shape as ``depth``) with w · F the slope of the straight line closest
    to F(Δ) over the sampled depth range in the integral sense, ∫ (F − a − kΔ)² dΔ minimal
    (trapezoidal weights q on the samples: w = q (Δ − Δ̄_q) / Σ q (Δ − Δ̄_q)²). A property of
    the curve, not of where the solver's steps fall: a fit with one weight per sample would
    lean towards the depths where steps are short (the first steps of a stroke, after each
    remesh), and the stiffness would then move with the step bound. ``depth`` increasing, at
    least 3 samples; the indentation emulator takes its stiffness functional from here."""
    d = np.asarray(depth, dtype=float)
    q = np.zeros_like(d)
    q[:-1] += 0.5 * np.diff(d)
    q[1:] += 0.5 * np.diff(d)
    dc = d - np.sum(q * d) / np.sum(q)
    return q * dc / np.sum(q * dc**2)


def loading_slope(depth, force) -> float:
    """Slope (N/m) of F (N) against depth (m) in the integral least-squares sense
    (:func:`loading_slope_weights`)."""
    return float(loading_slope_weights(depth) @ np.asarray(force, dtype=float))


def run_indent(protocol: IndentProtocol, resolution: str | Resolution = "default", steps_per_stroke: int = 300,
               on_step=None, effects=None, objective_rate: str = DEFAULT_RATE) -> IndentResult:
    """Indentation; ``effects`` (:class:`oracle.effects.Effects`) switch on effects beyond
    the paper's model (shear-thinning, dilation tension; a film has no wall to act on here
    except the indenter and the substrate, whose contact it drags; an fMLP-dependent
    relaxation time, ``effects.lambda_fmlp`` at ``effects.fmlp_M``). ``objective_rate``:
    "corotational" (default since 0.5.0, the paper's formulation) or "upper"
    (:class:`oracle.materials.Maxwell`)."""
    t_wall = time.perf_counter()
    protocol.validate()
    check_rate(objective_rate)
    if effects is not None and effects.relaxation_factor != 1.0:
        # a relaxation time other than μ/G (fMLP-dependent, λ(c) = λ (1 + c/c_ref)^β, or
        # scaled) at the same G; the result's protocol holds the viscosity the cell ran with
        protocol = replace(protocol, mu=effects.viscosity(protocol.mu, protocol.G))
    res = effective_resolution(protocol, resolution, steps_per_stroke)
    L = protocol.R_cell
    S = protocol.stress_scale
    tau = protocol.mu / S  # the solver's time unit: λ, or R_cell/V for a Newtonian cell
    punch = FlatPunch(protocol.indenter_radius, protocol.corner_radius, L,
                      speeds=(-protocol.speed, protocol.speed), switch_times=(protocol.t_turn,)).scaled(L, tau)
    floor = Plane((0.0, -1.0), (0.0, 1.0), name="substrate")
    material, tension, film = components(protocol.mu, protocol.G, protocol.gamma, effects, stress_ref=S,
                                         length_ref=L, area0=4.0 * math.pi, objective_rate=objective_rate)
    res = _law_resolution(res, material)
    solver = CellSolver(material, tension, bodies=[punch, floor], load=None, resolution=res, film=film)
    state = solver.initial_state(sphere_curve(64, 1.0, 0.0))
    t_turn = protocol.t_turn / tau
    t_end = 2 * t_turn
    V0 = state.mesh.volume()
    state.volume0 = V0
    forces = [0.0]
    shapes = {}

    def decide(st, r, log):
        forces.append(-float(r.body_forces[0][1]))  # indenter on cell, -z: compressive > 0
        if abs(st.t - t_turn) < 1e-9 * t_turn:
            shapes["max"] = st.mesh.curve.node_points().copy()
        if st.t >= t_end * (1 - 1e-12):
            shapes["end"] = st.mesh.curve.node_points().copy()
            return Decision(True, Status.OK, "protocol completed")
        return Decision(False)

    dt_max = t_turn / steps_per_stroke
    try:
        state, log, decision, last = simulate(solver, state, decide, dt0=dt_max / 4, dt_max=dt_max,
                                              on_step=on_step, t_stops=(t_turn, t_end))
    except (SolverError, np.linalg.LinAlgError, ValueError) as exc:
        return IndentResult(Status.FAILED, f"{type(exc).__name__}: {exc}", protocol,
                            wall_s=time.perf_counter() - t_wall, resolution=res.as_dict(),
                            objective_rate=objective_rate)
    h = log.arrays()
    t = h["t"]
    F = np.asarray(forces[: len(t)]) * S * L**2
    depth_s = np.where(t <= t_turn, t, 2 * t_turn - t) * (protocol.speed * tau / L)
    depth = depth_s * L
    out = IndentResult(decision.status, decision.reason, protocol,
                       t=t * tau, depth=depth, force=F, steps=len(t) - 1, wall_s=0.0,
                       volume_drift=float(np.max(np.abs(h["volume"] / V0 - 1.0))), resolution=res.as_dict(),
                       objective_rate=objective_rate)
    if decision.status != Status.OK:
        out.wall_s = time.perf_counter() - t_wall
        return out
    load = t <= t_turn * (1 + 1e-12)
    lo, hi = protocol.window
    win = load & (depth >= lo - 1e-15) & (depth <= hi * (1 + 1e-12))
    if win.sum() >= 3:
        out.stiffness = loading_slope(depth[win], F[win])
    # hysteresis: ∮ F dΔ = ∫_load F dΔ − ∫_unload F dΔ (both over increasing Δ)
    unload = t >= t_turn * (1 - 1e-12)
    w_load = trapezoid(F[load], depth[load])
    w_unload = -trapezoid(F[unload], depth[unload])
    out.hysteresis = float(w_load - w_unload)
    out.peak_force = float(F.max())
    if "max" in shapes:
        out.shape_max = shapes["max"] * L
    if "end" in shapes:
        out.shape_end = shapes["end"] * L
    out.wall_s = time.perf_counter() - t_wall
    return out


# --------------------------------------------------------------------------- campaigns

# reference modulus of the SI realisation of a similarity point (Bathe et al. 2002: the
# scaled problem depends on λV/R_cell and γ/(G R_cell) only, so any G gives the same
# F/(G R_cell²); 625 Pa is Table 1's middle row)
G_REF = 625.0


def protocol_from_groups(lam_V_over_R: float, gamma_over_GR: float, G: float = G_REF, **overrides) -> IndentProtocol:
    """The SI protocol of a similarity point (λV/R_cell, γ/(G R_cell)) with the Worthen
    geometry and speed (or ``overrides``) and modulus ``G``."""
    for name, v in (("lam_V_over_R", lam_V_over_R), ("gamma_over_GR", gamma_over_GR)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ParameterError(f"{name} must be a positive finite number, got {v!r}")
    base = IndentProtocol(G=G, mu=1.0, gamma=0.0, **overrides)
    lam = lam_V_over_R * base.R_cell / base.speed
    proto = IndentProtocol(G=G, mu=G * lam, gamma=gamma_over_GR * G * base.R_cell, **overrides)
    proto.validate()
    return proto


def indent_inputs(protocol: IndentProtocol) -> dict:
    """Store inputs of an indentation: the similarity groups and the SI realisation."""
    p = protocol
    return dict(lam_V_over_R=p.relaxation_time * p.speed / p.R_cell, gamma_over_GR=p.gamma / (p.G * p.R_cell),
                depth_over_R=p.depth / p.R_cell, G=p.G, mu=p.mu, gamma=p.gamma, R_cell=p.R_cell,
                indenter_radius=p.indenter_radius, corner_radius=p.corner_radius, speed=p.speed, depth=p.depth,
                fit_from=p.window[0], fit_to=p.window[1])


def indent_record(result: IndentResult):
    """The store record of an indentation run. Outputs in SI and scaled (``*_star``:
    force / (G R²), stiffness / (G R), hysteresis / (G R³)); histories t, depth, force in SI
    and the shapes at maximum indentation and at return as r, z node coordinates."""
    from ..store import RunRecord

    p = result.protocol
    GR = p.G * p.R_cell
    out = dict(stiffness=result.stiffness, stiffness_star=result.stiffness / GR,
               hysteresis=result.hysteresis, hysteresis_star=result.hysteresis / (GR * p.R_cell**2),
               peak_force=result.peak_force, peak_force_star=result.peak_force / (GR * p.R_cell),
               steps=float(result.steps), volume_drift=result.volume_drift)
    hist = dict(t=result.t, depth=result.depth, force=result.force)
    for name, shape in (("max", result.shape_max), ("end", result.shape_end)):
        if shape is not None:
            hist[f"shape_{name}_r"], hist[f"shape_{name}_z"] = shape[0], shape[1]
    return RunRecord(
        experiment="indent", inputs=indent_inputs(p), outputs=out,
        histories={k: np.asarray(v, dtype=float) for k, v in hist.items()},
        status=result.status, reason=result.reason, oracle_version=result.oracle_version,
        settings=run_settings(result.resolution, result.objective_rate), wall_s=float(result.wall_s),
    )


# -- the campaign's view (oracle.experiments.protocol) ------------------------------------

def _point_protocol(point: dict) -> IndentProtocol:
    return protocol_from_groups(point["lam_V_over_R"], point["gamma_over_GR"])


def _campaign_settings(point: dict, resolution: str) -> dict:
    return run_settings(effective_resolution(_point_protocol(point), resolution).as_dict(), objective_rate(point))


def _campaign_run(point: dict, resolution: str):
    return indent_record(run_indent(_point_protocol(point), resolution, objective_rate=objective_rate(point)))


CAMPAIGN = CampaignExperiment("indent", INDENT_BOX, ("lam_V_over_R", "gamma_over_GR"),
                              lambda row: {k: float(row[k]) for k in ("lam_V_over_R", "gamma_over_GR")},
                              inputs=lambda point: indent_inputs(_point_protocol(point)),
                              settings=_campaign_settings, run=_campaign_run)
