"""Meshes and fields of a run: VTU/PVD time series for ParaView and off-screen PNG renders
with pyvista (the paper's Figs. 5, 7 and 11: the deformed cell with its pressure bands
and the wall or the indenter).

A :class:`FrameRecorder` is an ``on_step`` callback of :func:`oracle.solver.simulate`
(``run_transit(..., on_step=rec)``, ``run_indent(..., on_step=rec)``): it keeps every
``every``-th step's mesh (vertices in µm), pressure (Pa, P1 at the vertices) and velocity
(µm/s). The axisymmetric (r, z) section is written as a planar mesh in the x–y plane
(x = r, y = z), mirrored to −r for the renders.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class Frame:
    t: float  # s
    points: np.ndarray  # (nv, 2) µm (r, z)
    triangles: np.ndarray  # (ne, 3)
    pressure: np.ndarray  # (nv,) Pa
    velocity: np.ndarray  # (nv, 2) µm/s
    bodies: list  # the scaled bodies and the scaled time, for the outlines
    t_scaled: float
    length_um: float = 1.0  # µm per scaled length


@dataclass
class FrameRecorder:
    """``on_step`` callback. ``length`` (m), ``stress`` (Pa) and ``time`` (s) are the run's
    scaled units: R_cell, ΔP (transit) or G (indentation), and μ/ΔP or λ."""

    length: float
    stress: float
    time: float
    bodies: list = field(default_factory=list)
    every: int = 5
    frames: list = field(default_factory=list)
    _n: int = 0

    def __call__(self, state, res, log):
        self._n += 1
        if (self._n - 1) % self.every:
            return
        self.add(state, res)

    def add(self, state, res):
        # the fields belong to the mesh the step was solved on, at the start of the step
        m = res.mesh if getattr(res, "mesh", None) is not None else state.mesh
        t0 = state.t - res.dt if res.mesh is not None else state.t
        um = self.length * 1e6
        u = res.u_vertices
        self.frames.append(Frame(t=t0 * self.time, points=(m.p.T * um).copy(), triangles=m.t[:3].T.copy(),
                                 pressure=np.asarray(res.pressure[: m.p.shape[1]], float) * self.stress,
                                 velocity=(u.T * um / self.time).copy(), bodies=self.bodies, t_scaled=t0,
                                 length_um=um))


def _grid(frame: Frame):
    import pyvista as pv

    pts = np.column_stack([frame.points, np.zeros(len(frame.points))])
    cells = np.column_stack([np.full(len(frame.triangles), 3), frame.triangles]).ravel()
    grid = pv.UnstructuredGrid(cells, np.full(len(frame.triangles), 5, dtype=np.uint8), pts)  # 5 = VTK_TRIANGLE
    grid.point_data["pressure_Pa"] = frame.pressure
    grid.point_data["velocity_um_per_s"] = np.column_stack([frame.velocity, np.zeros(len(frame.velocity))])
    grid.field_data["time_s"] = np.array([frame.t])
    return grid


def write_series(frames: list[Frame], out_dir, stem: str = "cell") -> Path:
    """``stem_NNNN.vtu`` per frame and ``stem.pvd`` (the ParaView time series). Written to
    temporary names first, so a directory never holds a half-written series."""
    if not frames:
        raise ValueError("no frames recorded")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    entries = []
    for k, fr in enumerate(frames):
        name = f"{stem}_{k:04d}.vtu"
        tmp = out / f".{name}.tmp.vtu"
        _grid(fr).save(str(tmp))
        os.replace(tmp, out / name)
        entries.append(f'    <DataSet timestep="{fr.t:.9g}" group="" part="0" file="{name}"/>')
    pvd = ['<?xml version="1.0"?>', '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
           "  <Collection>", *entries, "  </Collection>", "</VTKFile>", ""]
    tmp = out / f".{stem}.pvd.tmp"
    tmp.write_text("\n".join(pvd))
    os.replace(tmp, out / f"{stem}.pvd")
    return out / f"{stem}.pvd"


def body_outlines(bodies, t_scaled: float, box, length_um: float, n: int = 300) -> list[np.ndarray]:
    """Zero contours of each body's gap function inside ``box`` = (rmin, rmax, zmin, zmax)
    (scaled units): the wall, the indenter, the substrate, as (m, 2) polylines in µm."""
    import contourpy

    r = np.linspace(box[0], box[1], n)
    z = np.linspace(box[2], box[3], int(n * (box[3] - box[2]) / max(box[1] - box[0], 1e-9)) or n)
    R, Z = np.meshgrid(r, z)
    lines = []
    for b in bodies:
        g = b.gap(np.stack([R.ravel(), Z.ravel()]), t_scaled).reshape(R.shape)
        for seg in contourpy.contour_generator(R, Z, g).lines(0.0):
            if len(seg) > 1:
                lines.append(np.asarray(seg) * length_um)
    return lines


def boundary_segments(frame: Frame) -> list[np.ndarray]:
    """The cell's surface in the section (edges of one triangle only, the symmetry axis left
    out), as 2-point segments in µm."""
    tri = frame.triangles
    e = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1)
    uniq, count = np.unique(e, axis=0, return_counts=True)
    segs = [frame.points[pair] for pair in uniq[count == 1]]
    return [sg for sg in segs if not np.all(np.abs(sg[:, 0]) < 1e-9)]  # not the symmetry axis


def render(frame: Frame, path, title: str = "", box=None, clim=None, window=(1000, 800), outline: Frame | None = None,
           show_edges: bool = False) -> Path:
    """Off-screen PNG of one frame: the cell section mirrored about the axis, coloured by
    pressure (Pa) with a colour bar, and the bodies' outlines in black; ``outline``: a
    frame (e.g. the first) whose surface is drawn in grey on top (the paper's
    superimposed configurations); ``show_edges``: the mesh (the paper's Fig. 7)."""
    import pyvista as pv

    # without a display VTK warns that it has no X server and renders off-screen anyway:
    # show its errors only (pyvista >= 0.45 has the switch)
    quiet = pv.vtk_verbosity("error") if hasattr(pv, "vtk_verbosity") else contextlib.nullcontext()
    with quiet:
        return _render(frame, path, title, box, clim, window, outline, show_edges)


def _render(frame, path, title, box, clim, window, outline, show_edges) -> Path:
    import pyvista as pv

    pv.OFF_SCREEN = True
    grid = _grid(frame)
    mirror = grid.copy()
    mirror.points[:, 0] *= -1.0
    p = pv.Plotter(off_screen=True, window_size=list(window))
    p.set_background("white")
    kw = dict(scalars="pressure_Pa", cmap="jet", clim=clim, show_edges=show_edges, edge_color="#4d4d4d")
    p.add_mesh(grid, scalar_bar_args=dict(title="pressure (Pa)", color="black", vertical=True,
                                          position_x=0.85, position_y=0.2, height=0.6, width=0.06), **kw)
    p.add_mesh(mirror, show_scalar_bar=False, **kw)
    if frame.bodies:
        P = frame.points / frame.length_um
        rmax, zmin, zmax = float(P[:, 0].max()), float(P[:, 1].min()), float(P[:, 1].max())
        span = max(rmax, zmax - zmin)
        b = box or (0.0, rmax + 0.8 * span, zmin - 0.6 * span, zmax + 0.6 * span)
        for seg in body_outlines(frame.bodies, frame.t_scaled, b, frame.length_um):
            for sgn in (1.0, -1.0):
                pts = np.column_stack([sgn * seg[:, 0], seg[:, 1], np.full(len(seg), 0.01)])
                p.add_mesh(pv.lines_from_points(pts), color="black", line_width=3)
    if outline is not None:
        segs = boundary_segments(outline)
        for sgn in (1.0, -1.0):
            pts = np.concatenate([[[sgn * a[0], a[1], 0.02], [sgn * b[0], b[1], 0.02]] for a, b in segs])
            lines = np.concatenate([[2, 2 * k, 2 * k + 1] for k in range(len(segs))])
            p.add_mesh(pv.PolyData(pts, lines=lines), color="#737373", line_width=2)
    p.view_xy()
    p.add_text(title or f"t = {frame.t:.3g} s", font_size=11, color="black")
    p.camera.zoom(1.2)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    p.screenshot(str(tmp))
    p.close()
    os.replace(tmp, path)  # never a half-written image under the final name
    return path


def record_run(kind: str, **kw):
    """Run a transit or an indentation with a recorder attached; returns (result, frames).

    kind "transit": ``params`` (:class:`oracle.units.TransitParams`), ``resolution``;
    kind "indent": ``protocol`` (:class:`oracle.experiments.indent.IndentProtocol`), ``resolution``;
    either: ``objective_rate`` (the Maxwell law's finite-strain form)."""
    from .materials import DEFAULT_RATE

    every = kw.pop("every", 5)
    if kind == "transit":
        from .experiments.transit import run_transit
        from .geometry import Constriction

        prm = kw["params"]
        body = Constriction(prm.R_min, prm.a, prm.R_capillary).scaled(prm.R_cell)
        rec = FrameRecorder(prm.R_cell, prm.delta_P, prm.mu / prm.delta_P, [body], every)
        res = run_transit(prm, resolution=kw.get("resolution", "default"), on_step=rec,
                          objective_rate=kw.get("objective_rate", DEFAULT_RATE))
    elif kind == "indent":
        from .experiments.indent import run_indent
        from .geometry import FlatPunch, Plane

        pr = kw["protocol"]
        tau = pr.relaxation_time
        punch = FlatPunch(pr.indenter_radius, pr.corner_radius, pr.R_cell, speeds=(-pr.speed, pr.speed),
                          switch_times=(pr.t_turn,)).scaled(pr.R_cell, tau)
        floor = Plane((0.0, -1.0), (0.0, 1.0), name="substrate")
        rec = FrameRecorder(pr.R_cell, pr.G, tau, [punch, floor], every)
        res = run_indent(pr, resolution=kw.get("resolution", "default"), on_step=rec,
                         objective_rate=kw.get("objective_rate", DEFAULT_RATE))
    else:
        raise ValueError(f"unknown experiment {kind!r}")
    return res, rec.frames


def nearest_frame(frames: list[Frame], t: float) -> Frame:
    return min(frames, key=lambda f: abs(f.t - t)) if frames else None


def export(kind: str, frames: list[Frame], out_dir, t_marks=None) -> dict:
    """The series (``<kind>.pvd`` + VTUs) and PNG renders at ``t_marks`` (s; default: a
    quarter, half and three quarters of the run) in ``out_dir``."""
    if not frames:
        raise ValueError("the run recorded no frames")
    pvd = write_series(frames, out_dir, kind)
    t_end = frames[-1].t
    marks = list(t_marks) if t_marks is not None else [0.25 * t_end, 0.5 * t_end, 0.75 * t_end]
    pngs = []
    for k, t in enumerate(marks):
        fr = nearest_frame(frames, t)
        pngs.append(str(render(fr, Path(out_dir) / f"{kind}_{k}.png", title=f"{kind}, t = {fr.t:.3g} s")))
    return dict(pvd=str(pvd), frames=len(frames), png=pngs)


__all__ = ["Frame", "FrameRecorder", "write_series", "render", "record_run", "nearest_frame", "body_outlines",
           "export"]
