"""Tapered-tube entry of a Newtonian drop with cortical tension (Tran-Son-Tay et al. 1994,
the validation of Bathe et al. 2002).

Configuration: a drop of diameter D0 (sphere) in a cone of half-angle α narrowing
downstream, touching its wall at t = 0; pressure ΔP on the free surface upstream of the
contact ring, 0 downstream (as in transit, the surrounding fluid inviscid); frictionless
contact. Γ* = γ / (ΔP D0), t* = t ΔP / μ. Output: the drop length L (front minus rear
pole) over D0 against t*; the run stops at ``t_star_end`` or when the drop comes to rest.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .. import __version__
from ..geometry import Cone
from ..materials import ConstantTension, Newtonian
from ..mesh import sphere_curve
from ..solver import CellSolver, Decision, Resolution, SolverError, simulate
from ..status import Status
from ..units import ParameterError
from .loads import TransitPressure
from .transit import _touch


@dataclass
class TaperResult:
    status: Status
    reason: str
    alpha_deg: float
    Gamma_star: float
    t_star: np.ndarray = field(default_factory=lambda: np.zeros(0))
    L_over_D0: np.ndarray = field(default_factory=lambda: np.zeros(0))
    steps: int = 0
    wall_s: float = 0.0
    volume_drift: float = float("nan")
    resolution: dict = field(default_factory=dict)
    oracle_version: str = __version__

    def at(self, t_star: float) -> float:
        """L/D0 at a given t* (linear interpolation; NaN outside the run)."""
        if len(self.t_star) == 0 or t_star > self.t_star[-1] or t_star < 0:
            return float("nan")
        return float(np.interp(t_star, self.t_star, self.L_over_D0))

    def summary(self) -> dict:
        return dict(experiment="taper", alpha_deg=self.alpha_deg, Gamma_star=self.Gamma_star,
                    L_over_D0_at_2_7=self.at(2.7), status=self.status, reason=self.reason, steps=self.steps,
                    wall_s=self.wall_s, volume_drift=self.volume_drift, t_star=self.t_star.tolist(),
                    L_over_D0=self.L_over_D0.tolist(), resolution=self.resolution.get("name", ""),
                    oracle_version=self.oracle_version)


T_STAR_END_MAX = 30.0  # the longest run accepted, in t* = t dP / mu


def run_taper(alpha_deg: float, Gamma_star: float, resolution: str | Resolution = "default",
              t_star_end: float = 3.0, rest_speed: float = 1e-5, on_step=None) -> TaperResult:
    t_wall = time.perf_counter()
    if not (math.isfinite(alpha_deg) and 0 < alpha_deg < 45):
        raise ParameterError(f"alpha must be in (0, 45) degrees, got {alpha_deg!r}")
    if not (math.isfinite(Gamma_star) and Gamma_star >= 0):
        raise ParameterError(f"Gamma* must be a non-negative finite number, got {Gamma_star!r}")
    if not (math.isfinite(t_star_end) and 0 < t_star_end <= T_STAR_END_MAX):
        raise ParameterError(f"t_star_end must be in (0, {T_STAR_END_MAX:g}] (the paper compares at t* = 2.7), "
                             f"got {t_star_end!r}")
    res = Resolution.resolve(resolution)
    alpha = math.radians(alpha_deg)
    # scaled units: length D0/2, stress ΔP, time μ/ΔP; γ/(ΔP R) = 2 Γ*
    body = Cone(1.0 / math.cos(alpha), alpha)  # touches the unit sphere centred at z = 0
    tension = ConstantTension(2.0 * Gamma_star)
    load = TransitPressure(1.0, body, touch_tol=1e-9)
    solver = CellSolver(Newtonian(1.0), tension, bodies=[body], load=load, resolution=res)
    state = solver.initial_state(sphere_curve(64, 1.0, 0.0))
    _touch(state, body)
    V0 = state.mesh.volume()
    state.volume0 = V0
    slow = {"n": 0}

    def decide(st, r, log):
        if st.t >= t_star_end * (1 - 1e-12):
            return Decision(True, Status.OK, f"reached t* = {t_star_end:g}")
        slow["n"] = slow["n"] + 1 if r.max_speed < rest_speed else 0
        if slow["n"] >= 20:
            return Decision(True, Status.OK, f"drop at rest at t* = {st.t:.4g}")
        return Decision(False)

    try:
        state, log, decision, _ = simulate(solver, state, decide, dt0=res.cfl * res.h * res.contact_factor,
                                           on_step=on_step, t_stops=(2.7, t_star_end))
    except (SolverError, np.linalg.LinAlgError, ValueError) as exc:
        return TaperResult(Status.FAILED, f"{type(exc).__name__}: {exc}", alpha_deg, Gamma_star,
                           wall_s=time.perf_counter() - t_wall, resolution=res.as_dict())
    h = log.arrays()
    L = (h["z_front"] - h["z_rear"]) / 2.0  # over D0 = 2 (scaled)
    return TaperResult(decision.status, decision.reason, alpha_deg, Gamma_star, t_star=h["t"], L_over_D0=L,
                       steps=len(h["t"]) - 1, wall_s=time.perf_counter() - t_wall,
                       volume_drift=float(np.max(np.abs(h["volume"] / V0 - 1.0))), resolution=res.as_dict())
