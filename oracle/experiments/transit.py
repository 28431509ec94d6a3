"""Capillary transit (Bathe et al. 2002, Eq. 10 geometry), plasma inviscid (the paper's Appendix A1).

Configuration only: one rigid body (the constriction's contact surface), a pressure load
(ΔP on the free surface upstream of the contact ring, 0 downstream, linear in arc length
across the ring; or, with ``plasma="lubrication"``, the film's pressure and shear:
:mod:`oracle.experiments.loads`), and a stop rule. The solver is
:class:`oracle.solver.CellSolver`. ``plasma="viscous"`` solves the plasma with the cell
(:func:`_run_viscous`, :mod:`oracle.plasma`).

Time starts at first contact of the undeformed sphere with the contact surface.

End-of-transit rule: T is the time from first contact to the loss of contact. With an
inviscid surrounding nothing but the wall holds the cell back, and once the contact ring
nears the throat the cell accelerates without bound (the diverging wall downstream of
the throat can only push it forward). The run therefore stops at the first of:

* the cell has lost contact with the wall;
* no part of the contact ring lies upstream of the throat (z = 0);
* expulsion: the fastest free-surface node moves faster than ``expulsion_ratio``
  (default 300) times the cell's mean speed so far, with the contact ring's rear edge
  within 0.5 R_cell of the throat. As the cell keeps accelerating, the time left to loss
  of contact is below (remaining distance) / (present speed), i.e. of order
  T / expulsion_ratio at most; ``validation/transit_end_rule.py`` measures it.

Blocked: the cell comes to rest upstream of the throat — every free-surface node slower
than ``blocked_speed`` ΔP R_cell / μ for ``blocked_steps`` consecutive steps — or the
time limit passes while it creeps slower than that.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .. import __version__
from ..effects import Effects, components
from ..geometry import Constriction
from ..materials import DEFAULT_RATE, check_rate
from ..mesh import sphere_curve
from ..solver import CellSolver, Decision, Resolution, SolverError, run_settings, simulate
from ..status import Status
from ..units import ParameterError, TransitGroups, TransitSI, si_to_transit, transit_to_si
from .loads import LubricationPressure, TransitPressure
from .protocol import TRANSIT_BOX, CampaignExperiment, objective_rate


# the plasma models of run_transit: the two reductions (no plasma solved) and the coupled one
PLASMA_MODELS = ("inviscid", "lubrication", "viscous")


@dataclass
class TransitResult:
    """Outcome of one transit run. Times in s (SI) and T* = T ΔP / μ."""

    status: Status  # PASSED, BLOCKED or FAILED
    reason: str
    T: float  # s, NaN unless passed
    T_star: float
    groups: TransitGroups
    params: TransitSI
    steps: int
    wall_s: float
    volume_drift: float  # max |V/V0 - 1| over the run
    resolution: dict
    histories: dict = field(default_factory=dict)  # SI: t [s], z_rear [m], ...
    fold_repairs: int = 0  # surface folds cut out (see oracle.mesh.repair_folds)
    oracle_version: str = __version__
    objective_rate: str = DEFAULT_RATE  # the Maxwell law's finite-strain form
    # the plasma model (PLASMA_MODELS): "inviscid" (uniform pressures, the default),
    # "lubrication" (its film's pressure and shear, μ_plasma -> 0) or "viscous" (a Stokes
    # plasma solved with the cell, oracle.plasma); μ_plasma and T_paper only for "viscous",
    # the gap for both
    plasma: str = "inviscid"
    mu_plasma: float = float("nan")  # Pa s
    gap: float = float("nan")  # m, contact surface to wall (glycocalyx)
    # T by the paper's definition (leading edge crossing the constriction inlet z = -l to
    # the trailing edge crossing its outlet z = +l), s and T ΔP / μ
    T_paper: float = float("nan")
    T_star_paper: float = float("nan")
    plasma_relaxed_edges: int = 0  # cell edges whose bend the plasma mesh halved (oracle.plasma)
    # the effects beyond the paper's model the run had (Effects.changed(): dimensional, by name)
    effects: dict = field(default_factory=dict)

    def effect_settings(self) -> dict:
        """The effects a store key carries, flat (``effect_<name>``): none for the paper's
        model, so its keys stay as they were."""
        return {f"effect_{k}": float(v) for k, v in sorted(self.effects.items())}

    def plasma_settings(self) -> dict:
        """The plasma settings a store key carries: none for the inviscid default (so its
        keys stay as they were), else the model, the gap (m) and, for "viscous", μ_plasma
        (Pa s)."""
        if self.plasma == "inviscid":
            return {}
        if self.plasma == "lubrication":
            return dict(plasma=self.plasma, gap=float(self.gap))
        return dict(plasma=self.plasma, mu_plasma=float(self.mu_plasma), gap=float(self.gap))

    def summary(self) -> dict:
        """The run's numbers; ``T_star_paper`` (the paper's timing, leading edge at the
        constriction inlet to trailing edge at the outlet) follows ``T_star``. With the
        inviscid and lubrication reductions the two are equal by construction: free motion
        costs no time, so crossing the inlet before first contact and the outlet after the
        last adds none (the end rule's shortcut leaves out what
        docs/validation/transit_end_rule.md measures)."""
        out = self._summary()
        items = list(out.items())
        k = [i for i, (key, _) in enumerate(items) if key == "T_star"][0]
        items.insert(k + 1, ("T_star_paper", self.T_star_paper if self.plasma == "viscous" else self.T_star))
        out = dict(items)
        out.update(self.plasma_settings())
        if self.plasma == "viscous":
            out["plasma_relaxed_edges"] = self.plasma_relaxed_edges
        if self.effects:
            out["effects"] = dict(self.effects)
        return out

    def _summary(self) -> dict:
        g = self.groups
        return dict(
            experiment="transit",
            objective_rate=self.objective_rate,
            R_star=g.R_star,
            a_star=g.a_star,
            gamma_star=g.gamma_star,
            G_star=g.G_star,
            T_star=self.T_star,
            T_s=self.T,
            status=self.status,
            reason=self.reason,
            steps=self.steps,
            wall_s=self.wall_s,
            volume_drift=self.volume_drift,
            fold_repairs=self.fold_repairs,
            resolution=self.resolution.get("name", ""),
            oracle_version=self.oracle_version,
        )


def _touch(state, body: Constriction):
    """Shift the cell downstream so that its nearest free-surface node touches the body."""
    mesh = state.mesh

    def min_gap(dz):
        pts = mesh.curve.node_points() + np.array([[0.0], [dz]])
        return float(body.gap(pts).min())

    lo, hi = 0.0, 0.1
    if min_gap(lo) <= 0:
        return
    while min_gap(hi) > 0:
        hi *= 2
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if min_gap(mid) > 0:
            lo = mid
        else:
            hi = mid
    mesh.p[1] += lo
    mesh.mid[1] += lo
    if state.markers is not None:  # a compound cell's nucleus interface moves with it
        state.markers[1] += lo
    mesh._cache.pop("geo", None)
    mesh._cache.pop("curve", None)


def run_transit(params: TransitSI | TransitGroups, resolution: str | Resolution = "default", t_star_max: float = 2.0e3,
                blocked_speed: float = 1.0e-5, blocked_steps: int = 20, expulsion_ratio: float = 300.0,
                keep_histories: bool = True, on_step=None, cfl_boost: float = 3.0, boost_onset: float = 4.0,
                load_ramp: float = 0.0, snap_speed: float = 1.0e3, objective_rate: str = DEFAULT_RATE,
                plasma: str = "inviscid", mu_plasma: float = 1.0e-3, gap: float = 100e-9,
                effects: Effects | None = None) -> TransitResult:
    """One capillary transit. ``params`` in SI (TransitSI) or as dimensionless groups.
    ``plasma``: "inviscid" (default: uniform pressure ΔP upstream of the contact ring, 0
    downstream, the reduction of the paper's Appendix A1), "lubrication" (the viscous
    model's limit μ_plasma → 0: the pressure along the gap to a wall ``gap`` (m) outside the
    contact surface by Reynolds' equation, and the film's shear;
    :class:`oracle.experiments.loads.LubricationPressure`) or "viscous" (the paper's own
    model: a Stokes plasma of viscosity ``mu_plasma`` (Pa s) in the capillary, solved with
    the cell every step; wall ``gap`` (m) outside the contact surface; :func:`_run_viscous`).
    ``mu_plasma`` is read only for "viscous", ``gap`` for "viscous" and "lubrication".
    ``effects`` (:class:`oracle.effects.Effects`, dimensional with the run's SI μ, ΔP and
    R_cell; default none, the paper's cell): e.g. a viscous cortex (``cortical_viscosity``,
    ``cortical_shear_viscosity``); not an fMLP-dependent relaxation time (give the cell's
    μ at its concentration; so too for ``lambda_scale``, which acts through the μ of
    ``params``: pass ``effects.viscosity(μ, G)``, as the loop does), nor a film with the
    viscous plasma (which resolves the gap).
    The result and its store record carry them (:meth:`TransitResult.effect_settings`).
    ``objective_rate``: the Maxwell law's finite-strain form, "corotational" (default since
    0.5.0: the paper's updated-Lagrangian Hencky) or "upper" (upper-convected, the default of
    oracle ≤ 0.4; :class:`oracle.materials.Maxwell`).
    ``load_ramp`` (in T* units, default 0 = the paper's sudden load at first contact)
    raises ΔP linearly from 0; it matters for soft Maxwell cells (G* ≲ 4), which pass at
    once under a sudden full load (docs/validation/transit_maxwell.md).

    Snap-through: a soft cell that loses elastic equilibrium under the load moves at
    10³-10⁵ ΔP R_cell/μ (a creeping cell at O(1-10)), and the time step can collapse in
    that motion before the contact ring reaches the throat. A run whose time step
    collapses while its surface moves faster than ``snap_speed`` (units ΔP R_cell/μ) is
    reported ``passed`` with T* the time reached and a reason that starts "elastic
    snap-through", so it is never mistaken for a creeping passage (the surrogate's
    ``snap`` outcome: T* below its threshold)."""
    t_wall = time.perf_counter()
    params, groups, res, effects = _checked_inputs(params, resolution, objective_rate, plasma, effects)
    if plasma == "viscous":
        if effects.film != 0.0:
            raise ParameterError("a lubrication film with plasma='viscous': the viscous plasma resolves the gap")
        return _run_viscous(params, groups, res, t_wall, t_star_max=t_star_max, blocked_speed=blocked_speed,
                            blocked_steps=blocked_steps, keep_histories=keep_histories, on_step=on_step,
                            load_ramp=load_ramp, objective_rate=objective_rate, mu_plasma=mu_plasma, gap=gap,
                            effects=effects)
    L = params.R_cell
    S = params.delta_P  # stress unit; time unit mu / delta_P, so t_scaled = T*
    wall_gap = _checked_gap(params, gap) if plasma == "lubrication" else None  # m; the inviscid rule has none
    solver, state = _inviscid_start(params, res, load_ramp, effects, objective_rate, gap=wall_gap)
    plasma_fields = dict(plasma=plasma, gap=float("nan") if wall_gap is None else wall_gap)
    V0 = state.volume0
    decide = _throat_rule(expulsion_ratio, blocked_speed, blocked_steps, t_star_max)
    cfl_factor = _expulsion_boost(boost_onset, cfl_boost)
    dt0 = res.cfl * res.h * res.contact_factor
    try:
        state, log, decision, last = simulate(solver, state, decide, dt0=dt0, on_step=on_step, cfl_factor=cfl_factor)
    except (SolverError, np.linalg.LinAlgError, ValueError) as exc:
        return _failed(params, groups, res, t_wall, f"{type(exc).__name__}: {exc}", objective_rate,
                       effects=effects.changed(), **plasma_fields)
    h = log.arrays()
    decision = _snap_through(decision, h, snap_speed)
    T_s = _throat_time(h, decision)
    vol_drift = float(np.max(np.abs(h["volume"] / V0 - 1.0)))
    time_unit = params.mu / params.delta_P
    hist = _si_histories(h, L, S, time_unit) if keep_histories else {}
    passed = decision.status == Status.PASSED
    return TransitResult(
        effects=effects.changed(), status=decision.status, reason=decision.reason,
        T=T_s * time_unit if passed else float("nan"), T_star=T_s if passed else float("nan"),
        groups=groups, params=params, steps=len(h["t"]) - 1, wall_s=time.perf_counter() - t_wall,
        volume_drift=vol_drift, resolution=res.as_dict(), histories=hist, fold_repairs=solver.n_fold_repairs,
        objective_rate=objective_rate, **plasma_fields,
    )


def _checked_inputs(params: TransitSI | TransitGroups, resolution, objective_rate: str, plasma: str,
                    effects: Effects | None):
    """:func:`run_transit`'s inputs checked and completed: the SI parameters and the
    groups (the groups as given when ``params`` are groups), the :class:`Resolution`, and
    the effects (none: ``Effects()``). Raises ParameterError for parameters out of range,
    an unknown objective rate or plasma model, or an fMLP-dependent relaxation time.
    Returns (params, groups, resolution, effects)."""
    if isinstance(params, TransitGroups):
        # report the groups as given: the SI round trip can move a group by one ulp, and a
        # record keyed by the moved value would not be found under the campaign's key
        groups = params
        params = transit_to_si(groups)
        si_to_transit(params)  # validates the ranges
    else:
        groups = si_to_transit(params)  # validates the ranges
    res = Resolution.resolve(resolution)
    check_rate(objective_rate)  # the Newtonian path builds no Maxwell law to check it
    if plasma not in PLASMA_MODELS:
        raise ParameterError(f"plasma must be one of {', '.join(PLASMA_MODELS)}, got {plasma!r}")
    effects = effects or Effects()
    if effects.lambda_fmlp != 0.0:
        raise ParameterError("an fMLP-dependent relaxation time is not a transit effect: give the cell's mu at "
                             "its fMLP concentration")
    return params, groups, res, effects


def _inviscid_start(params: TransitSI, res: Resolution, load_ramp: float, effects: Effects, objective_rate: str,
                    gap: float | None = None):
    """The solver of a transit whose plasma is not solved (scaled units: length R_cell,
    stress ΔP, time μ/ΔP) with the constriction as its body, its load ramped over
    ``load_ramp`` (T*): :class:`TransitPressure` or, given the wall ``gap`` (m),
    :class:`LubricationPressure`; and the undeformed cell touching the constriction, its
    ``volume0`` set. Raises ParameterError for a negative or non-finite ``load_ramp``.
    Returns (solver, state)."""
    L = params.R_cell
    body = Constriction(params.R_min, params.a, params.R_capillary).scaled(L)
    if not (math.isfinite(load_ramp) and load_ramp >= 0):
        raise ParameterError(f"load_ramp must be a non-negative finite number, got {load_ramp!r}")
    load = (TransitPressure(1.0, body, touch_tol=1e-9, ramp=load_ramp) if gap is None
            else LubricationPressure(1.0, body, gap / L, ramp=load_ramp))
    # scaled units: stress ΔP, time μ/ΔP, so μ = 1 and G = G* (Newtonian: G* = inf)
    material, tension, film = _cell(params, effects, objective_rate)
    solver = CellSolver(material, tension, bodies=[body], load=load, resolution=res, film=film)
    z0 = body.first_contact_centre(1.0)
    state = solver.initial_state(sphere_curve(64, 1.0, z0))
    _touch(state, body)
    V0 = state.mesh.volume()
    state.volume0 = V0
    return solver, state


def _throat_rule(expulsion_ratio: float, blocked_speed: float, blocked_steps: int, t_star_max: float):
    """The inviscid transit's stop rule, ``decide(state, result, log) -> Decision`` for
    :func:`oracle.driver.simulate` (scaled units; the module docstring states the rule):
    passed once the cell, having touched the wall, loses contact, its contact ring reaches
    the throat, or it is expelled; blocked at rest or creeping past ``t_star_max``;
    failed past ``t_star_max`` while moving."""
    slow = {"n": 0}
    had_contact = {"v": False}

    def decide(st, r, log):
        if r.contact_nodes.any():
            had_contact["v"] = True
        zc = log.contact_z_min[-1]
        if had_contact["v"] and (not r.contact_nodes.any() or zc >= 0.0):
            why = "contact ring passed the throat" if r.contact_nodes.any() else "contact lost"
            return Decision(True, Status.PASSED, why)
        mean_speed = (log.z_front[-1] - log.z_front[0]) / max(st.t, 1e-300)
        if had_contact["v"] and r.max_speed > expulsion_ratio * mean_speed and zc > -0.5:
            return Decision(
                True,
                Status.PASSED,
                f"expelled: surface speed {r.max_speed:.3g} > {expulsion_ratio:g} x mean cell speed "
                f"{mean_speed:.3g} ΔP R/μ with the contact ring's rear edge at z={zc:.3f} R_cell",
            )
        slow["n"] = slow["n"] + 1 if r.max_speed < blocked_speed else 0
        if slow["n"] >= blocked_steps:
            return Decision(
                True,
                Status.BLOCKED,
                f"cell at rest upstream of the throat: max surface speed {r.max_speed:.2e} ΔP R/μ "
                f"for {blocked_steps} steps at t*={st.t:.4g}, front at z={st.mesh.curve.X[1, -1]:.4f} R_cell, "
                f"contact ring from z={zc:.4f} R_cell",
            )
        if st.t > t_star_max:
            if r.max_speed < 100 * blocked_speed:
                return Decision(
                    True,
                    Status.BLOCKED,
                    f"no passage by t*={t_star_max:g}; creeping at {r.max_speed:.2e} ΔP R/μ, "
                    f"contact ring from z={zc:.4f} R_cell",
                )
            return Decision(True, Status.FAILED,
                            f"time limit t*={t_star_max:g} reached while moving at {r.max_speed:.2e}")
        return Decision(False)

    return decide


def _expulsion_boost(boost_onset: float, cfl_boost: float):
    """The transit's ``cfl_factor(state, result, log)`` for :func:`oracle.driver.simulate`:
    the ratio of the fastest surface speed to ``boost_onset`` times the cell's mean speed
    so far, clipped to [1, ``cfl_boost``]."""

    def cfl_factor(st, r, log):
        # Expulsion phase: once the surface moves much faster than the cell's mean speed
        # so far, the remaining steps carry a small share of T (the last 2.5% of T took
        # 30% of the steps at R* = 0.75, a* = 10); allow up to cfl_boost x larger steps
        # there (halving cfl still halves every step). Measured at default resolution:
        # boost 3 from 4x the mean speed changes T* by -0.05% (R* = 0.75, a* = 10) and
        # -0.13% (a* = 44.2) against boost 2 from 20x, for 13% fewer steps; boost 6 from
        # 2x made the surface tangle at a* = 10.
        mean_speed = (log.z_front[-1] - log.z_front[0]) / max(st.t, 1e-300)
        return float(np.clip(r.max_speed / (boost_onset * max(mean_speed, 1e-300)), 1.0, cfl_boost))

    return cfl_factor


def _snap_through(decision: Decision, h: dict, snap_speed: float) -> Decision:
    """A failed run whose last recorded surface speed (``h``: the driver's scaled
    histories) exceeds ``snap_speed`` (ΔP R_cell/μ) as a passed elastic snap-through;
    ``decision`` unchanged otherwise."""
    if decision.status == Status.FAILED and len(h["t"]) > 1 and h["max_speed"][-1] > snap_speed:
        decision = Decision(
            True, Status.PASSED,
            f"elastic snap-through: the time step collapsed ({decision.reason}) while the surface moved at "
            f"{h['max_speed'][-1]:.3g} ΔP R/μ (> {snap_speed:g}) at t*={h['t'][-1]:.3g}, front at "
            f"z={h['z_front'][-1]:.3f} R_cell; T* is the time reached",
        )
    return decision


def _throat_time(h: dict, decision: Decision) -> float:
    """T* of an inviscid transit from the driver's scaled histories ``h``: the last time,
    for a passed run whose contact ring crossed z = 0 in the last step the crossing
    interpolated linearly between the last two configurations."""
    T_s = h["t"][-1]  # scaled = T*
    if decision.status == Status.PASSED:
        # the rule fired between the last two steps: interpolate the crossing of z = 0
        zc = h["contact_z_min"]
        if len(zc) >= 3 and np.isfinite(zc[-1]) and np.isfinite(zc[-2]) and zc[-1] >= 0.0 > zc[-2]:
            f = -zc[-2] / (zc[-1] - zc[-2])
            T_s = h["t"][-2] + f * (h["t"][-1] - h["t"][-2])
    return T_s


def _si_histories(h: dict, L: float, S: float, time_unit: float) -> dict:
    """A transit's recorded histories in SI from the driver's scaled ones ``h``, with the
    length unit ``L`` (m), stress unit ``S`` (Pa) and time unit (s): t, dt (s), z_rear,
    z_front, contact_z_min, contact_z_max (m), n_contact, volume (m³), area (m²), force_z
    (N) and max_speed (m/s)."""
    return dict(
        t=h["t"] * time_unit,
        dt=h["dt"] * time_unit,
        z_rear=h["z_rear"] * L,
        z_front=h["z_front"] * L,
        contact_z_min=h["contact_z_min"] * L,
        contact_z_max=h["contact_z_max"] * L,
        n_contact=h["n_contact"],
        volume=h["volume"] * L**3,
        area=h["area"] * L**2,
        force_z=h["force_z"] * S * L**2,
        max_speed=h["max_speed"] * L / time_unit,
    )


def _crossing(t: np.ndarray, z: np.ndarray, level: float) -> float:
    """First time at which z(t) rises through ``level`` (linear between samples), NaN if never."""
    idx = np.flatnonzero((z[:-1] < level) & (z[1:] >= level))
    if len(idx) == 0:
        return float("nan")
    k = idx[0]
    return float(t[k] + (level - z[k]) / (z[k + 1] - z[k]) * (t[k + 1] - t[k]))


def _run_viscous(params, groups, res, t_wall, *, t_star_max, blocked_speed, blocked_steps, keep_histories,
                 on_step, load_ramp, objective_rate, mu_plasma, gap, effects):
    """The paper's transit model: cell and a viscous plasma solved together every step
    (:func:`oracle.plasma.coupled_solver`). SI inputs as :func:`run_transit`'s plus
    ``mu_plasma`` (Pa s) and ``gap`` (m, contact surface to wall); raises ParameterError for
    a non-positive μ_plasma or a gap outside (0, min(R_min, a)).

    The undeformed cell starts upstream with its leading edge 0.1 R_cell before the
    constriction inlet z = −l (l the half-length of Eq. 10's curved section) and is carried
    in by the plasma; the lumen runs from 3 R_cell behind the cell's rear to
    l + max(5, 1.5 + 4/(3 R*²)) R_cell,
    normal traction ΔP at the inlet and 0 at the outlet. The run ends when the trailing edge
    crosses the constriction outlet z = +l (passed), when the cell comes to rest (blocked),
    or at the time limit. Two transit times:

    * ``T_star`` (the oracle's definition): first contact to the contact ring reaching the
      throat or the loss of contact, whichever first;
    * ``T_star_paper``: leading edge crossing z = −l to trailing edge crossing z = +l.
    """
    from ..plasma import coupled_solver

    mu_plasma, gap = _checked_plasma(params, mu_plasma, gap, load_ramp)
    L = params.R_cell
    S = params.delta_P
    body = Constriction(params.R_min, params.a, params.R_capillary).scaled(L)
    g = gap / L
    wall = Constriction(body.R_min + g, body.a - g, body.R_capillary + g, name="wall")
    l = body.half_length
    material, tension, _ = _cell(params, effects, objective_rate)
    zc0 = min(-l - 1.1, body.first_contact_centre(1.0) - 0.05)
    # the outlet far enough for the front of a cell elongated to a cylinder of radius R_min
    # (length 4/(3 R*²) R_cell) when its rear reaches z = +l
    z_in, z_out = zc0 - 4.0, l + max(5.0, 1.5 + 4.0 / (3.0 * (params.R_min / L) ** 2))
    solver = coupled_solver(material, tension, body, wall, z_in, z_out, mu_plasma / params.mu, 1.0, res)
    try:
        state = solver.initial_state(sphere_curve(64, 1.0, zc0))
    except Exception as exc:  # gmsh / mesh failure at the start
        return _failed(params, groups, res, t_wall, f"{type(exc).__name__}: {exc}", objective_rate,
                       effects=effects.changed())
    V0 = state.mesh.volume()
    state.volume0 = V0
    decide = _outlet_rule(l, blocked_speed, blocked_steps, t_star_max)
    dt0 = res.cfl * res.h * res.contact_factor
    try:
        state, log, decision, last = simulate(solver, state, decide, dt0=dt0, on_step=on_step)
    except (SolverError, np.linalg.LinAlgError, ValueError) as exc:
        return _failed(params, groups, res, t_wall, f"{type(exc).__name__}: {exc}", objective_rate,
                       plasma="viscous", mu_plasma=mu_plasma, gap=gap, effects=effects.changed())
    h = log.arrays()
    t = h["t"]
    T_s = T_p = float("nan")
    if decision.status == Status.PASSED:
        T_s, T_p = _viscous_times(h, l)
    vol_drift = float(np.max(np.abs(h["volume"] / V0 - 1.0)))
    time_unit = params.mu / params.delta_P
    hist = {}
    if keep_histories:
        hist = _si_histories(h, L, S, time_unit)
        if solver.plasma_log:
            hist["plasma_Q_out"] = np.array([e["Q_out"] for e in solver.plasma_log]) * L**3 / time_unit
            hist["plasma_t"] = np.array([e["t"] for e in solver.plasma_log]) * time_unit
    passed = decision.status == Status.PASSED
    reason = decision.reason
    if passed and not math.isfinite(T_s):
        reason += "; no contact phase found, T_star undefined"
    return TransitResult(
        status=decision.status, reason=reason,
        T=T_s * time_unit if passed else float("nan"), T_star=T_s if passed else float("nan"),
        groups=groups, params=params, steps=len(t) - 1, wall_s=time.perf_counter() - t_wall,
        volume_drift=vol_drift, resolution=res.as_dict(), histories=hist, fold_repairs=solver.n_fold_repairs,
        objective_rate=objective_rate, plasma="viscous", mu_plasma=mu_plasma, gap=gap,
        T_paper=T_p * time_unit if passed else float("nan"), T_star_paper=T_p if passed else float("nan"),
        plasma_relaxed_edges=solver.n_plasma_relaxed, effects=effects.changed(),
    )


def _checked_plasma(params: TransitSI, mu_plasma, gap, load_ramp: float) -> tuple[float, float]:
    """The viscous plasma's μ_plasma (Pa s) and wall gap (m) as floats, checked: μ_plasma
    positive and finite, 0 < gap < min(R_min, a), no load ramp. Raises ParameterError
    otherwise. Returns (mu_plasma, gap)."""
    mu_plasma = float(mu_plasma)
    if not (math.isfinite(mu_plasma) and mu_plasma > 0):
        raise ParameterError(f"mu_plasma must be a positive viscosity in Pa s, got {mu_plasma!r}")
    gap = _checked_gap(params, gap)
    if load_ramp != 0.0:
        raise ParameterError("load_ramp is not available with plasma='viscous' (the inlet traction is constant)")
    return mu_plasma, gap


def _checked_gap(params: TransitSI, gap) -> float:
    """The wall gap (m, contact surface to wall) as a float, checked: 0 < gap <
    min(R_min, a); raises ParameterError otherwise."""
    gap = float(gap)
    if not (math.isfinite(gap) and 0 < gap < min(params.R_min, params.a)):
        raise ParameterError(f"gap must be in (0, min(R_min, a)) m, got {gap!r}")
    return gap


def _outlet_rule(l: float, blocked_speed: float, blocked_steps: int, t_star_max: float):
    """The viscous-plasma transit's stop rule, ``decide(state, result, log) -> Decision``
    for :func:`oracle.driver.simulate` (scaled units): passed when the trailing edge
    crosses the constriction outlet z = +``l``; blocked at rest for ``blocked_steps``
    steps or creeping past ``t_star_max``; failed past ``t_star_max`` while moving."""
    slow = {"n": 0}

    def decide(st, r, log):
        if st.mesh.curve.X[1, 0] >= l:
            return Decision(True, Status.PASSED,
                            f"trailing edge crossed the constriction outlet z = +l = {l:.4g} R_cell")
        slow["n"] = slow["n"] + 1 if r.max_speed < blocked_speed else 0
        zc = log.contact_z_min[-1]
        if slow["n"] >= blocked_steps:
            return Decision(True, Status.BLOCKED,
                            f"cell at rest: max surface speed {r.max_speed:.2e} ΔP R/μ for {blocked_steps} steps at "
                            f"t*={st.t:.4g}, front at z={st.mesh.curve.X[1, -1]:.4f} R_cell, contact ring from "
                            f"z={zc:.4f} R_cell")
        if st.t > t_star_max:
            if r.max_speed < 100 * blocked_speed:
                return Decision(True, Status.BLOCKED,
                                f"no passage by t*={t_star_max:g}; creeping at {r.max_speed:.2e} ΔP R/μ")
            return Decision(True, Status.FAILED,
                            f"time limit t*={t_star_max:g} reached while moving at {r.max_speed:.2e}")
        return Decision(False)

    return decide


def _viscous_times(h: dict, l: float) -> tuple[float, float]:
    """The two transit times (T*) of a passed viscous-plasma run from the driver's scaled
    histories ``h``: (first contact to the contact ring reaching the throat or the loss of
    contact, NaN without a contact phase; leading edge crossing z = −``l`` to trailing edge
    crossing z = +``l``)."""
    t = h["t"]
    T_s = float("nan")
    nc = h["n_contact"]
    touched = np.flatnonzero(nc > 0)
    if len(touched):
        k0 = touched[0]  # the step solved on configuration k0 - 1 had the first contact
        t0 = t[k0 - 1]
        after = np.flatnonzero((np.arange(len(t)) > k0) & ((nc == 0) | (h["contact_z_min"] >= 0.0)))
        if len(after):
            k1 = after[0]
            zc = h["contact_z_min"]
            if nc[k1] > 0 and np.isfinite(zc[k1 - 1]) and zc[k1 - 1] < 0.0 <= zc[k1]:
                t1 = t[k1 - 1] + (-zc[k1 - 1]) / (zc[k1] - zc[k1 - 1]) * (t[k1] - t[k1 - 1])
            else:
                t1 = t[k1 - 1]  # the last configuration whose step still had contact
            T_s = t1 - t0
    T_p = _crossing(t, h["z_rear"], l) - _crossing(t, h["z_front"], -l)
    return T_s, T_p


def _cell(params: TransitSI, effects: Effects, objective_rate: str):
    """(material, tension, film) of the transit cell in the solver's units: stress ΔP,
    length R_cell, time μ/ΔP (so μ = 1 and G = G*; Newtonian for G = ∞)."""
    return components(params.mu, params.G, params.gamma, effects, stress_ref=params.delta_P,
                      length_ref=params.R_cell, area0=4.0 * math.pi, objective_rate=objective_rate)


def _failed(params, groups, res, t_wall, reason, objective_rate, **extra):
    return TransitResult(
        status=Status.FAILED,
        reason=reason,
        T=float("nan"),
        T_star=float("nan"),
        groups=groups,
        params=params,
        steps=0,
        wall_s=time.perf_counter() - t_wall,
        volume_drift=float("nan"),
        resolution=res.as_dict(),
        objective_rate=objective_rate,
        **extra,
    )


def transit_inputs(groups: TransitGroups, params: TransitSI | None = None) -> dict:
    """The store inputs of a transit run: the dimensionless groups and their SI
    realisation (``transit_to_si`` defaults unless ``params`` is given). A campaign keys
    a run by these before running it."""
    p = transit_to_si(groups) if params is None else params
    inputs = dict(R_star=groups.R_star, a_star=groups.a_star, gamma_star=groups.gamma_star,
                  inv_G_star=0.0 if math.isinf(groups.G_star) else 1.0 / groups.G_star)
    inputs.update({f"si_{k}": float(v) for k, v in p.__dict__.items() if math.isfinite(v)})
    return inputs


def transit_record(result: TransitResult):
    """The store record of a transit run (inputs: the dimensionless groups and the SI
    realisation; outputs: T*, T, steps, volume drift; histories in SI)."""
    from ..store import RunRecord

    return RunRecord(
        experiment="transit",
        inputs=transit_inputs(result.groups, result.params),
        outputs=dict(T_star=result.T_star, T_s=result.T, steps=float(result.steps),
                     volume_drift=result.volume_drift, fold_repairs=float(result.fold_repairs),
                     **({} if result.plasma != "viscous" else
                        dict(T_star_paper=result.T_star_paper, T_paper_s=result.T_paper))),
        histories={k: np.asarray(v, dtype=float) for k, v in result.histories.items()},
        status=result.status,
        reason=result.reason,
        oracle_version=result.oracle_version,
        settings=dict(run_settings(result.resolution, result.objective_rate), **result.plasma_settings(),
                      **result.effect_settings()),
        wall_s=float(result.wall_s),
    )


# -- the campaign's view (oracle.experiments.protocol) ------------------------------------

def point_groups(point: dict) -> TransitGroups:
    """The groups of a campaign design point (``inv_G_star`` 0 or absent: Newtonian);
    raises ParameterError for a negative or non-finite 1/G*."""
    inv = point.get("inv_G_star", 0.0)
    if not (math.isfinite(inv) and inv >= 0):
        raise ParameterError(f"1/G* must be >= 0, got {inv!r}")
    return TransitGroups(point["R_star"], point["a_star"], point["gamma_star"],
                         G_star=math.inf if inv == 0 else 1.0 / inv)


def _csv_point(row: dict) -> dict:
    p = {k: float(row[k]) for k in ("R_star", "a_star", "gamma_star")}
    p["inv_G_star"] = (float(row["inv_G_star"]) if row.get("inv_G_star")
                       else 1.0 / float(row["G_star"]) if row.get("G_star") else 0.0)
    return p


def _campaign_settings(point: dict, resolution: str) -> dict:
    return run_settings(Resolution.resolve(resolution).as_dict(), objective_rate(point))


def _campaign_run(point: dict, resolution: str):
    return transit_record(run_transit(point_groups(point), resolution, objective_rate=objective_rate(point)))


CAMPAIGN = CampaignExperiment("transit", TRANSIT_BOX, ("R_star", "a_star", "gamma_star"), _csv_point,
                              inputs=lambda point: transit_inputs(point_groups(point)), settings=_campaign_settings,
                              run=_campaign_run)
