"""The data the cell solver passes between steps.

:class:`CellState` is the cell between steps (its mesh, time, volume reference, contact
flags and, for materials with history, the quadrature-point stress); :class:`StepResult`
is what one step computed; :class:`StepInfo` is what a pressure load or a stop rule may
know about the present step. All in the solver's scaled units. Re-exported by
:mod:`oracle.solver`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .mesh import CellMesh, ChainCurve


class PressureLoad(Protocol):
    """An external load on the free surface. It may also define ``shear(x, info)``: the
    tangential traction (along the chain, bottom pole to top pole) at the same points,
    which :class:`oracle.solver.CellSolver` then adds (e.g. a lubricating film's wall
    shear, :class:`oracle.experiments.loads.LubricationPressure`)."""

    def __call__(self, x: np.ndarray, info: "StepInfo") -> np.ndarray:
        """External pressure at free-surface quadrature points x (2, n_edges, q)."""


@dataclass
class StepInfo:
    """What a load or a stop rule may know about the present step."""

    t: float
    curve: ChainCurve
    contact_nodes: np.ndarray  # bool (2 n + 1,) over chain nodes ordered v0, m0, v1, m1, ...


@dataclass
class CellState:
    mesh: CellMesh
    t: float = 0.0
    volume0: float = float("nan")
    contact: np.ndarray | None = None  # bool over chain nodes of the last step
    # the volume the surface should enclose (start volume plus the integrated discrete
    # flux); representation changes that alter the volume are corrected against it
    volume_ref: float = float("nan")
    # materials with history: extra stress (ne, nq, w) and velocity gradient (ne, nq, 5)
    # at the quadrature points of this mesh, from the last step; w is the material's
    # ``stress_width`` (4 as (rr, zz, rz, θθ); materials.Network: 8, two branches)
    tau: np.ndarray | None = None
    grad: np.ndarray | None = None
    # a compound cell (materials.Compound): the phase (ne, nq) at the quadrature points of
    # this mesh, 1 in the nucleus and 0 outside, whole per element, carried with the material
    phase: np.ndarray | None = None
    # the nucleus' share of the cell volume at the start: both phases are incompressible,
    # so every remesh makes the phase whole at this share of the new mesh's volume
    phase_fraction: float = float("nan")
    # and its interface: material marker points (2, m) from the axis (below) to the axis
    # (above), moved with the flow each step; each remesh takes as nucleus the elements
    # deepest inside this curve, up to ``phase_fraction``
    markers: np.ndarray | None = None


@dataclass
class StepResult:
    dt: float
    u_nodes: np.ndarray  # (2, 2n+1) velocity at chain nodes v0, m0, v1, ...
    u_vertices: np.ndarray  # (2, nv) velocity at mesh vertices
    pressure: np.ndarray  # P1 pressure at mesh vertices
    p_mean: float  # volume-weighted mean pressure
    contact_nodes: np.ndarray  # bool over chain nodes: active (lambda > 0)
    contact_force: np.ndarray  # (2,) total contact force on the cell (full turn)
    max_speed: float
    courant: float
    u_max_all: float
    body_forces: np.ndarray | None = None  # (n_bodies, 2) force of each body on the cell (full turn)
    tau: np.ndarray | None = None  # new extra stress at the quadrature points (history laws)
    grad: np.ndarray | None = None  # velocity gradient at the quadrature points (history laws)
    mesh: "CellMesh | None" = None  # the mesh this step was solved on (set by simulate, for recorders)
