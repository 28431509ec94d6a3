"""The time-step driver: :func:`simulate` steps a :class:`oracle.solver.CellSolver` until
the experiment's decision says done, adapting the step (Courant number, accepted and
rejected steps, remeshing failures) and collecting the :class:`RunLog`."""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

import numpy as np

from .errors import SolverError
from .fem import LinearSolveError
from .mesh import MeshError
from .status import Status

if TYPE_CHECKING:
    from .solver import CellSolver, CellState, StepResult


DEFAULT_WALL_BUDGET = float(os.environ.get("ORACLE_WALL_BUDGET", "3600"))


@dataclass
class Decision:
    """An experiment's verdict after a step: ``done``, and once done the run's
    :class:`oracle.status.Status` and its reason."""

    done: bool
    status: Status | str = ""
    reason: str = ""


@dataclass
class RunLog:
    """Time histories collected by the driver (scaled units)."""

    t: list = field(default_factory=list)
    dt: list = field(default_factory=list)
    volume: list = field(default_factory=list)
    area: list = field(default_factory=list)
    z_rear: list = field(default_factory=list)
    z_front: list = field(default_factory=list)
    r_max: list = field(default_factory=list)
    contact_z_min: list = field(default_factory=list)
    contact_z_max: list = field(default_factory=list)
    n_contact: list = field(default_factory=list)
    force_z: list = field(default_factory=list)
    max_speed: list = field(default_factory=list)
    p_mean: list = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v, dtype=float) for k, v in self.__dict__.items()}


def record(log: RunLog, state: CellState, res: StepResult | None, contact_z: np.ndarray | None = None) -> None:
    """Append the state after a step; ``contact_z`` are the axial positions of the active
    contact nodes on the configuration the step was solved on."""
    curve = state.mesh.curve
    log.t.append(state.t)
    log.dt.append(res.dt if res else np.nan)
    log.volume.append(curve.volume())
    log.area.append(curve.area())
    log.z_rear.append(curve.X[1, 0])
    log.z_front.append(curve.X[1, -1])
    log.r_max.append(float(np.max(curve.X[0])))
    if contact_z is not None and len(contact_z):
        log.contact_z_min.append(float(np.min(contact_z)))
        log.contact_z_max.append(float(np.max(contact_z)))
        log.n_contact.append(len(contact_z))
    else:
        log.contact_z_min.append(np.nan)
        log.contact_z_max.append(np.nan)
        log.n_contact.append(0)
    log.force_z.append(float(res.contact_force[1]) if res else 0.0)
    log.max_speed.append(res.max_speed if res else 0.0)
    log.p_mean.append(res.p_mean if res else np.nan)


def simulate(solver: CellSolver, state: CellState, decide, dt0: float, **kwargs):
    """Time-step until ``decide`` says done (:func:`_simulate`, whose arguments it takes),
    with BLAS held to :func:`oracle.threads.blas_threads` threads: the step's dense algebra
    is small, and a second thread made default-environment transits 40 % slower
    (``docs/validation/benchmark_maxwell.md``)."""
    from .threads import limited_blas

    with limited_blas():
        return _simulate(solver, state, decide, dt0, **kwargs)


def _simulate(
    solver: CellSolver,
    state: CellState,
    decide: Callable[[CellState, StepResult, RunLog], Decision],
    dt0: float,
    dt_max: float = math.inf,
    max_steps: int = 20000,
    wall_budget: float | None = None,
    on_step: Callable | None = None,
    cfl_factor: Callable | None = None,
    t_stops: tuple = (),
):
    """Time-step until ``decide`` says done. Returns (state, log, decision, last result).
    Steps are shortened so as to land exactly on every time in ``t_stops`` (protocol
    switches such as an indenter reversing). A run longer than ``wall_budget`` seconds
    (default ``DEFAULT_WALL_BUDGET``, 1 h or $ORACLE_WALL_BUDGET) or ``max_steps`` steps
    ends as failed with that reason: a run never hangs.

    The step is adapted so that no free-surface node moves more than ``cfl`` of its local
    edge length; a step that overshoots by more than 2x is repeated with a smaller dt.
    """
    log = RunLog()
    record(log, state, None)
    dt = min(dt0, dt_max)
    cfl0 = solver.res.cfl
    cfl = cfl0
    res = None
    prev_speed = 0.0
    budget = DEFAULT_WALL_BUDGET if wall_budget is None else wall_budget
    t_start = time.perf_counter()
    for _ in range(max_steps):
        if time.perf_counter() - t_start > budget:
            why = f"wall-clock budget {budget:g} s exceeded at t={state.t:.4g} after {len(log.t) - 1} steps"
            return state, log, Decision(True, Status.FAILED, why), res
        dt = _land_on_stops(state.t, dt, t_stops)
        new_state, res, dt, mesh_error = _try_step(solver, state, dt, cfl, prev_speed, res)
        if new_state is None or dt < 1e-9 * dt0:
            if new_state is not None:
                mesh_error = f"time step collapsed to {dt:.3g} (from {dt0:.3g})"
            why = mesh_error if mesh_error.startswith("solver") else (f"mesh: {mesh_error}" if mesh_error else "time step collapsed (30 rejections)")
            return state, log, Decision(True, Status.FAILED, why), res
        old_state, state = state, new_state
        prev_speed = res.max_speed
        pts_old = old_state.mesh.curve.node_points()
        record(log, state, res, pts_old[1, res.contact_nodes])
        if on_step is not None:
            res.mesh = old_state.mesh
            on_step(state, res, log)
        d = decide(state, res, log)
        if d.done:
            return state, log, d, res
        if cfl_factor is not None:
            cfl = cfl0 * cfl_factor(state, res, log)
        grow = cfl / max(res.courant, 1e-300)
        dt = min(dt_max, dt * min(1.5, grow))
    return state, log, Decision(True, Status.FAILED, f"step limit {max_steps} reached"), res


def _land_on_stops(t: float, dt: float, t_stops) -> float:
    """The step from time ``t`` shortened to land exactly on the next time in ``t_stops``
    (scaled units): cut to reach it when ``dt`` would pass it, halved to reach it in two
    even steps when two steps of ``dt`` would; ``dt`` otherwise."""
    for ts in sorted(t_stops):
        if t < ts - 1e-12 * max(1.0, ts):
            if t + dt > ts - 1e-9 * dt:
                dt = ts - t
            elif t + 2 * dt > ts:  # two even steps rather than a sliver
                dt = 0.5 * (ts - t)
            break
    return dt


def _try_step(solver: CellSolver, state: CellState, dt: float, cfl: float, prev_speed: float,
              res: StepResult | None):
    """One accepted step from ``state``, in up to 30 attempts: an attempt whose solve fails,
    whose Courant number exceeds 2 ``cfl``, whose speed jumps 50x over ``prev_speed`` in
    contact (a cell without memory), or whose motion tangles the mesh is repeated with a
    smaller dt. ``res`` is the last step's result, returned when no attempt solved.
    Returns (new state or None if every attempt failed, the last result, the dt of the last
    attempt, the reason of the last rejection or "")."""
    new_state = None
    mesh_error = ""
    for _attempt in range(30):
        try:
            res = solver.step(state, dt)
        except (SolverError, LinearSolveError, MeshError) as exc:
            mesh_error = f"solver: {exc}"
            dt *= 0.25
            continue
        if res.courant > 2.0 * cfl:
            dt = dt * max(0.05, 0.8 * cfl / res.courant)
            continue
        if (prev_speed > 0 and res.max_speed > 50.0 * prev_speed and res.contact_nodes.any()
                and not solver.material.has_history):
            # a legitimate acceleration is spread over many accepted steps; a jump
            # by 50x within one step while still in contact is a failed contact solve:
            # take a smaller step (losing the last contact frees the cell: that is
            # the end of a transit, for the experiment's stop rule to see). Not for a
            # cell with memory: near its elastic limit (μ_eff = G dt) a small
            # out-of-balance prestress, e.g. after a stress transfer, gives a velocity
            # ~ 1/dt at a displacement independent of dt; the cfl check bounds that)
            mesh_error = f"solver: speed jumped {res.max_speed / prev_speed:.3g}x in one step"
            dt *= 0.25
            continue
        try:
            new_state = solver.advance(state, res)
            break
        except MeshError as exc:  # the step tangled the surface: retry smaller
            mesh_error = str(exc)
            dt *= 0.25
    return new_state, res, dt, mesh_error
