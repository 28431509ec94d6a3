"""A compound cell's nucleus interface as a polyline of element edges
(``Resolution.nucleus_mesh = "conforming"``).

The interface runs in the (r, z) half-plane from the axis to the axis (bottom to top).
Its points are mesh vertices and its segments element edges
(:func:`oracle.mesh.mesh_from_curve` ``interface``), so no element straddles it. Between
remeshes the points move with the mesh (they are vertices of it); at a remesh the same
points are embedded again, so the interface is carried without resampling: a segment
stretched past ``STRETCH`` × its size is halved (its midpoint lies on it), and a point
between two segments both shorter than ``SHRINK`` × the size is dropped (moving the
interface by at most a sagitta of the two). The phase of an element is then exactly which
side of the polyline its centroid lies on.
"""

from __future__ import annotations

import math

import numpy as np

STRETCH = 1.5  # a segment longer than this × the interface size is halved
SHRINK = 0.5  # a point between two segments shorter than this × the size is dropped


def sphere_interface(radius: float, z_centre: float, h: float) -> np.ndarray:
    """The polyline (2, m) of a sphere of ``radius`` centred on the axis at ``z_centre``
    (scaled units), bottom pole to top pole, its points on the sphere at arc spacing of
    about ``h`` (at least two segments)."""
    nb = max(int(math.ceil(math.pi * radius / h)), 2)
    th = np.linspace(0.0, math.pi, nb + 1)
    out = np.stack([radius * np.sin(th), z_centre - radius * np.cos(th)])
    out[0, [0, -1]] = 0.0
    return out


def regular_interface(I: np.ndarray, h: float) -> np.ndarray:
    """The interface polyline ``I`` (2, m) with its segments kept between SHRINK × ``h``
    and STRETCH × ``h``: long segments halved, points between two short ones dropped (the
    axis points stay). Returns a new array."""
    I = np.array(I, dtype=float)
    while True:
        seg = np.hypot(*np.diff(I, axis=1))
        long = np.flatnonzero(seg > STRETCH * h)
        if not len(long):
            break
        I = np.insert(I, long + 1, 0.5 * (I[:, long] + I[:, long + 1]), axis=1)
    while I.shape[1] > 3:
        seg = np.hypot(*np.diff(I, axis=1))
        pair = np.maximum(seg[:-1], seg[1:])  # the longer of the two segments at interior point k + 1
        k = int(np.argmin(pair))
        if pair[k] >= SHRINK * h:
            break
        I = np.delete(I, k + 1, axis=1)
    I[0, [0, -1]] = 0.0
    return I


def inside(x: np.ndarray, I: np.ndarray) -> np.ndarray:
    """Whether the points ``x`` (2, ...) lie in the region the polyline ``I`` (2, m) bounds
    with the axis (bool, x's shape without the first axis)."""
    from matplotlib.path import Path

    pts = np.asarray(x, dtype=float).reshape(2, -1)
    poly = Path(np.concatenate([I, I[:, :1]], axis=1).T)
    return poly.contains_points(pts.T).reshape(np.shape(x)[1:])


def enclosed_volume(I: np.ndarray) -> float:
    """The volume (scaled units, revolved about the axis) of the region the polyline ``I``
    bounds with the axis: Σ over segments of the frustum π Δz (r₀² + r₀ r₁ + r₁²)/3."""
    r0, r1 = I[0, :-1], I[0, 1:]
    dz = np.diff(I[1])
    return float(np.pi * np.sum(dz * (r0**2 + r0 * r1 + r1**2)) / 3.0)
