"""Discretisation settings of the cell solver: :class:`Resolution`, its presets
(:data:`RESOLUTIONS`), the one resolver that turns a preset name into settings
(:meth:`Resolution.resolve`) and the settings a run record carries."""

from __future__ import annotations

from dataclasses import dataclass, replace

from .kinematics import SCHEMES

# the presets' settings other than their defaults (lengths in units of R_cell)
_PRESETS = {
    "coarse": dict(h=0.16, curvature_resolution=0.30, cfl=0.16),
    "default": {},
    "fine": dict(h=0.05, curvature_resolution=0.10, cfl=0.05),
}

#: The preset names, coarsest first.
RESOLUTIONS = tuple(_PRESETS)

# what an experiment changes in every preset: indentation refines the contact zone,
# redistributes the surface later, integrates the Maxwell law with the exponential update
# and leaves the body-shaped edges to the body (oracle.experiments.indent.indent_resolution
# says why)
_EXPERIMENT_PRESETS = {
    "indent": dict(contact_factor=0.25, h_min_factor=0.2, short_edge_ratio=0.42, time_scheme="exponential",
                   spline_near_bodies=False),
}


@dataclass
class Resolution:
    """Discretisation settings (lengths in units of R_cell)."""

    name: str = "default"
    h: float = 0.10  # target free-surface edge length
    curvature_resolution: float = 0.20  # edge length <= this / |curvature|
    contact_factor: float = 0.5  # edge length near contact = h * this
    contact_band: float = 0.25  # "near contact": gap below this * h
    h_min_factor: float = 0.3  # edge length >= this * h
    cfl: float = 0.10  # max node displacement per step / local edge length
    intorder: int = 4
    drag: float = 1.0e-6  # external drag, units of mu / R_cell
    grading: float = 0.3  # interior element size grows by this per unit distance from the surface
    interior_factor: float = 2.5  # ... up to this times h
    interface_factor: float = 0.5  # a compound cell's nucleus interface is meshed at this times h (at h the
    # staircase of whole elements made coarse entry times jump by several % between nearby viscosities)
    min_quality: float = 0.3  # remesh when a moved triangle's radius ratio drops below this
    # redistribute the surface when an edge is longer than long_edge_ratio or shorter than
    # short_edge_ratio times its target (CellSolver.spacing_off)
    long_edge_ratio: float = 1.5
    short_edge_ratio: float = 0.5
    spline_mids: int = 1  # pull free-surface mid nodes that zigzag onto the vertex spline
    spline_tol: float = 0.02  # ... when they are more than about this many chords off it
    spline_near_bodies: bool = True  # ... also on edges within contact_band × h of a body
    convect: str = "post"  # Maxwell convected stress: F of this step after the solve ("post") or the last one ("lagged")
    # how the surface and mesh move: with the material ("lagrangian", always for a cell
    # with memory), or surface nodes along their normal plus harmonic interior motion
    # ("normal", the 0.2 oracle's Newtonian path; first order in h at the contact edge,
    # docs/validation/transit_newtonian_discussion.md)
    mesh_motion: str = "lagrangian"
    # how a remesh reads the old mesh's fields at the new quadrature points: on each old
    # element's straight triangle ("straight"), or through the inverse of its curved P2
    # map ("curved": a field quadratic per element is carried exactly up to the surface)
    remesh_transfer: str = "straight"
    # the Maxwell law's time integration (oracle.kinematics.SCHEMES): backward Euler, or
    # the second-order exponential update ("exponential"; the surface moves first order).
    # An experiment runs the other laws with memory (network, shear-thinning, compound)
    # by backward Euler whatever its preset says (oracle.materials.scheme_of)
    time_scheme: str = "euler"
    # a compound cell's nucleus: whole elements chosen at each remesh ("staircase"), or an
    # interface polyline kept as element edges and re-embedded at each remesh
    # ("conforming", oracle.nucleus)
    nucleus_mesh: str = "staircase"

    def __post_init__(self):
        if self.nucleus_mesh not in ("staircase", "conforming"):
            raise ValueError(f"nucleus_mesh must be 'staircase' or 'conforming', got {self.nucleus_mesh!r}")
        if self.time_scheme not in SCHEMES:
            raise ValueError(f"time_scheme must be one of {SCHEMES}, got {self.time_scheme!r}")
        if self.remesh_transfer not in ("straight", "curved"):
            raise ValueError(f"remesh_transfer must be 'straight' or 'curved', got {self.remesh_transfer!r}")
        if self.mesh_motion not in ("lagrangian", "normal"):
            raise ValueError(f"mesh_motion must be 'lagrangian' or 'normal', got {self.mesh_motion!r}")
        if self.convect not in ("post", "lagged"):
            raise ValueError(f"convect must be 'post' or 'lagged', got {self.convect!r}")

    @classmethod
    def resolve(cls, resolution: "str | Resolution", experiment: str = "transit") -> "Resolution":
        """The settings a run of ``experiment`` uses: ``resolution`` itself when it is a
        :class:`Resolution`, else the preset of that name (:data:`RESOLUTIONS`), for
        ``"indent"`` with the indentation's contact zone. Another name raises
        :class:`oracle.units.ParameterError` (a ValueError)."""
        if isinstance(resolution, Resolution):
            return resolution
        if not isinstance(resolution, str) or resolution not in _PRESETS:
            from .units import ParameterError

            choices = f"{', '.join(RESOLUTIONS[:-1])} or {RESOLUTIONS[-1]}"
            raise ParameterError(f"unknown resolution {resolution!r} (choose {choices})")
        return cls(name=resolution, **_PRESETS[resolution], **_EXPERIMENT_PRESETS.get(experiment, {}))

    @classmethod
    def named(cls, name: str) -> "Resolution":
        """The preset ``name`` as it is, without an experiment's changes (:meth:`resolve`)."""
        return cls.resolve(name)

    def refined(self, h_factor: float = 1.0, dt_factor: float = 1.0) -> "Resolution":
        """Every length (h and the curvature bound) times ``h_factor``, the step bound times
        ``dt_factor``; every other setting as it is."""
        return replace(self, name=f"{self.name}*h{h_factor:g}*dt{dt_factor:g}", h=self.h * h_factor,
                       curvature_resolution=self.curvature_resolution * h_factor, cfl=self.cfl * dt_factor)

    def as_dict(self) -> dict:
        """The settings (a store key holds them). A setting added after oracle 0.5.0 is left
        out while it has its default, so the keys of runs whose numerics it leaves alone
        stay as they were."""
        fields = self.__dataclass_fields__
        return {k: v for k, v in self.__dict__.items() if not (k in _ADDED_SINCE_050 and v == fields[k].default)}


def with_nucleus_mesh(resolution: "str | Resolution", effects, nucleus_mesh: str,
                      experiment: str = "transit") -> "str | Resolution":
    """The resolution of a run of a cell with ``effects`` (:class:`oracle.effects.Effects`)
    whose nucleus, if it has one, is meshed as ``nucleus_mesh`` ("staircase" or
    "conforming"): the settings :meth:`Resolution.resolve` gives for ``experiment`` with
    that nucleus mesh, or ``resolution`` itself when the cell has no nucleus or the mesh
    is the one it already names (runs without a nucleus keep their settings and keys).
    Raises ValueError for another ``nucleus_mesh``."""
    if nucleus_mesh not in ("staircase", "conforming"):
        raise ValueError(f"nucleus_mesh must be 'staircase' or 'conforming', got {nucleus_mesh!r}")
    if effects is None or not effects.nucleus:
        return resolution
    res = Resolution.resolve(resolution, experiment)
    return resolution if res.nucleus_mesh == nucleus_mesh else replace(res, nucleus_mesh=nucleus_mesh)


_ADDED_SINCE_050 = ("long_edge_ratio", "short_edge_ratio", "remesh_transfer", "time_scheme", "spline_near_bodies",
                    "nucleus_mesh")


def run_settings(resolution: dict, objective_rate: str) -> dict:
    """The store settings of a run: its resolution and the Maxwell law's objective rate
    (a record of oracle <= 0.4 has no ``objective_rate``: it is upper-convected)."""
    return dict(resolution, objective_rate=objective_rate)
