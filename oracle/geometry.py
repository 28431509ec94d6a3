"""Rigid bodies the cell can touch, in the axisymmetric (r, z) half-plane.

A rigid body is described by three things, all the solver ever asks of it:

* ``gap(x, t)``: signed distance from points ``x`` (shape (2, n), rows r and z) to the
  body's surface, positive on the side where the cell may be;
* ``normal(x, t)``: the unit gradient of the gap (points away from the body);
* ``velocity(t)``: the body's rigid velocity (2,), for moving indenters.

Units are whatever the caller uses consistently (the solver works in scaled units).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


class RigidBody:
    """Base class: a static body. Subclasses implement ``gap`` and ``normal``."""

    name = "body"

    def gap(self, x: np.ndarray, t: float = 0.0) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def normal(self, x: np.ndarray, t: float = 0.0) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def velocity(self, t: float = 0.0) -> np.ndarray:
        return np.zeros(2)

    def scaled(self, length: float) -> "RigidBody":  # pragma: no cover - abstract
        """The same body with every length divided by ``length``."""
        raise NotImplementedError


@dataclass(frozen=True)
class Constriction(RigidBody):
    """Contact surface of the capillary constriction of Bathe et al. (2002), Eq. 10.

    R(z) = (R_min + a) - sqrt(a^2 - z^2) for |z| <= l and R_capillary outside, with
    l from R(l) = R_capillary. The lumen is r < R(z); the throat is at z = 0.
    """

    R_min: float
    a: float
    R_capillary: float
    name: str = "constriction"

    def __post_init__(self):
        if not (0 < self.R_min < self.R_capillary):
            raise ValueError("need 0 < R_min < R_capillary")
        if not self.a > 0:
            raise ValueError("need a > 0")

    @property
    def half_length(self) -> float:
        """l: the axial half-length of the curved part."""
        d = self.R_min + self.a - self.R_capillary
        if d <= 0:  # the arc never reaches R_capillary: the straight part starts at |z| = a
            return self.a
        return math.sqrt(self.a**2 - d**2)

    @property
    def centre(self) -> tuple[float, float]:
        return (self.R_min + self.a, 0.0)

    def radius(self, z: np.ndarray) -> np.ndarray:
        """R(z) of Eq. 10 (contact-surface radius)."""
        z = np.asarray(z, dtype=float)
        l = self.half_length
        inside = np.abs(z) <= l
        out = np.full(z.shape, self.R_capillary)
        zi = z[inside]
        out[inside] = (self.R_min + self.a) - np.sqrt(self.a**2 - zi**2)
        return out

    def _parts(self, x):
        cr, cz = self.centre
        dr = x[0] - cr
        dz = x[1] - cz
        rho = np.hypot(dr, dz)
        g_arc = rho - self.a
        g_str = self.R_capillary - x[0]
        return dr, dz, rho, g_arc, g_str

    def gap(self, x, t=0.0):
        x = np.asarray(x, dtype=float)
        _, _, _, g_arc, g_str = self._parts(x)
        return np.minimum(g_arc, g_str)

    def normal(self, x, t=0.0):
        x = np.asarray(x, dtype=float)
        dr, dz, rho, g_arc, g_str = self._parts(x)
        n = np.empty_like(x)
        use_arc = g_arc <= g_str
        rho_safe = np.where(rho > 0, rho, 1.0)
        n[0] = np.where(use_arc, dr / rho_safe, -1.0)
        n[1] = np.where(use_arc, dz / rho_safe, 0.0)
        return n

    def first_contact_centre(self, R_cell: float) -> float:
        """Axial position of the centre of an undeformed sphere of radius R_cell that
        just touches the contact surface while approaching from upstream (z < 0)."""
        cr, _ = self.centre
        s = (self.a + R_cell) ** 2 - cr**2
        if s <= 0:
            raise ValueError("the sphere passes the constriction without contact (R_cell <= R_min)")
        return -math.sqrt(s)

    def scaled(self, length):
        return Constriction(self.R_min / length, self.a / length, self.R_capillary / length, self.name)


@dataclass(frozen=True)
class Plane(RigidBody):
    """A flat rigid wall through ``point`` with unit normal ``n`` pointing to the cell side,
    moving with a velocity ``velocity_fn(t)`` (None = static)."""

    point: tuple[float, float]
    n: tuple[float, float]
    name: str = "plane"

    def gap(self, x, t=0.0):
        x = np.asarray(x, dtype=float)
        return (x[0] - self.point[0]) * self.n[0] + (x[1] - self.point[1]) * self.n[1]

    def normal(self, x, t=0.0):
        x = np.asarray(x, dtype=float)
        out = np.empty_like(x)
        out[0] = self.n[0]
        out[1] = self.n[1]
        return out

    def scaled(self, length):
        return Plane((self.point[0] / length, self.point[1] / length), self.n, self.name)


@dataclass(frozen=True)
class FlatPunch(RigidBody):
    """A flat-ended cylindrical indenter on the axis with a rounded corner, pressing in
    the -z direction: it occupies r <= radius, z >= tip(t), its edge rounded with
    ``corner`` radius. The tip moves with the piecewise-constant speed ``speeds`` (z
    velocities) switching at ``switch_times``: tip(t) = tip0 + ∫ v dt."""

    radius: float
    corner: float
    tip0: float
    speeds: tuple = (0.0,)
    switch_times: tuple = ()
    name: str = "indenter"

    def __post_init__(self):
        if not (0 < self.corner < self.radius):
            raise ValueError("need 0 < corner radius < indenter radius")
        if len(self.speeds) != len(self.switch_times) + 1:
            raise ValueError("speeds needs one entry more than switch_times")

    def tip(self, t: float) -> float:
        z, t0 = self.tip0, 0.0
        for v, ts in zip(self.speeds, list(self.switch_times) + [math.inf]):
            t1 = min(t, ts)
            if t1 > t0:
                z += v * (t1 - t0)
            t0 = ts
            if t <= ts:
                break
        return z

    def velocity(self, t: float = 0.0) -> np.ndarray:
        k = int(np.searchsorted(np.asarray(self.switch_times, dtype=float), t, side="right"))
        return np.array([0.0, self.speeds[k]])

    def _sd(self, x, t):
        # the rounded punch is the sharp one shrunk by `corner`, dilated by a disk
        c = self.radius - self.corner
        zc = self.tip(t) + self.corner
        dr = np.abs(x[0]) - c
        dz = zc - x[1]
        pr, pz = np.maximum(dr, 0.0), np.maximum(dz, 0.0)
        out = np.hypot(pr, pz)
        inside = (dr <= 0) & (dz <= 0)
        out = np.where(inside, np.maximum(dr, dz), out)
        return out, dr, dz, pr, pz, inside

    def gap(self, x, t=0.0):
        x = np.asarray(x, dtype=float)
        sd = self._sd(x, t)[0]
        return sd - self.corner

    def normal(self, x, t=0.0):
        x = np.asarray(x, dtype=float)
        sd, dr, dz, pr, pz, inside = self._sd(x, t)
        n = np.empty_like(x)
        d = np.where(sd > 0, sd, 1.0)
        n[0] = np.where(inside, np.where(dr > dz, 1.0, 0.0), pr / d) * np.sign(np.where(x[0] == 0, 1.0, x[0]))
        n[1] = np.where(inside, np.where(dr > dz, 0.0, -1.0), -pz / d)
        return n

    def scaled(self, length, time=1.0):
        return FlatPunch(self.radius / length, self.corner / length, self.tip0 / length,
                         tuple(v * time / length for v in self.speeds),
                         tuple(ts / time for ts in self.switch_times), self.name)


@dataclass(frozen=True)
class Cone(RigidBody):
    """A tapered tube: lumen r < r_w(z) = radius0 - z tan(alpha), narrowing downstream
    (+z) with half-angle ``alpha`` (radians)."""

    radius0: float
    alpha: float
    name: str = "cone"

    def __post_init__(self):
        if not (0 < self.alpha < math.pi / 2):
            raise ValueError("need 0 < alpha < pi/2")
        if not self.radius0 > 0:
            raise ValueError("need radius0 > 0")

    def gap(self, x, t=0.0):
        x = np.asarray(x, dtype=float)
        rw = self.radius0 - x[1] * math.tan(self.alpha)
        return (rw - x[0]) * math.cos(self.alpha)

    def normal(self, x, t=0.0):
        x = np.asarray(x, dtype=float)
        n = np.empty_like(x)
        n[0] = -math.cos(self.alpha)
        n[1] = -math.sin(self.alpha)
        return n

    def scaled(self, length):
        return Cone(self.radius0 / length, self.alpha, self.name)


@dataclass(frozen=True)
class Pipette(RigidBody):
    """A micropipette mouth: a straight tube of inner radius ``radius`` along +z from
    z = 0, its end face the plane z = 0 for r beyond the tube, the inner edge rounded
    with ``corner`` radius. The wall occupies r >= radius, z >= 0 (rounded)."""

    radius: float
    corner: float
    name: str = "pipette"

    def __post_init__(self):
        if not (self.radius > 0 and self.corner > 0):
            raise ValueError("need radius > 0 and corner > 0")

    def _sd(self, x):
        dr = (self.radius + self.corner) - x[0]
        dz = self.corner - x[1]
        pr, pz = np.maximum(dr, 0.0), np.maximum(dz, 0.0)
        out = np.hypot(pr, pz)
        inside = (dr <= 0) & (dz <= 0)
        return np.where(inside, np.maximum(dr, dz), out), dr, dz, pr, pz, inside

    def gap(self, x, t=0.0):
        x = np.asarray(x, dtype=float)
        return self._sd(x)[0] - self.corner

    def normal(self, x, t=0.0):
        x = np.asarray(x, dtype=float)
        sd, dr, dz, pr, pz, inside = self._sd(x)
        d = np.where(sd > 0, sd, 1.0)
        n = np.empty_like(x)
        n[0] = np.where(inside, np.where(dr > dz, -1.0, 0.0), -pr / d)
        n[1] = np.where(inside, np.where(dr > dz, 0.0, -1.0), -pz / d)
        return n

    def scaled(self, length):
        return Pipette(self.radius / length, self.corner / length, self.name)
