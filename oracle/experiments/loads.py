"""The plasma's loads on a transit cell's free surface (scaled units: length R_cell,
stress ΔP), for the reductions that do not solve the plasma (``run_transit(plasma=
"inviscid" | "lubrication")``; ``plasma="viscous"`` solves it, :mod:`oracle.plasma`).

* :class:`TransitPressure` (``inviscid``, the default): ΔP upstream of the contact ring,
  0 downstream, linear in arc length across the ring.
* :class:`LubricationPressure` (``lubrication``): the viscous plasma's limit μ_plasma → 0.
  The pressure falls along the gap between the cell and the wall as Reynolds' equation
  says, and the same film pulls the surface downstream; neither depends on μ_plasma.
"""

from __future__ import annotations

import numpy as np

from ..geometry import Constriction
from ..mesh import GL_X
from ..state import StepInfo

# partial integrals over [0, 1] at the Gauss points: (A f)[q] = ∫_0^{ξ_q} p(ξ) dξ for the
# polynomial p through the values f at the Gauss points (exact to degree q - 1)
_K = np.arange(len(GL_X))
_PARTIAL = (GL_X[:, None] ** (_K + 1) / (_K + 1)) @ np.linalg.inv(np.vander(GL_X, increasing=True))


class TransitPressure:
    """ΔP upstream of the contact ring, 0 downstream, linear in arc length across it;
    optionally ramped up linearly from 0 over the time ``ramp`` (scaled units)."""

    def __init__(self, delta_P: float, body: Constriction, touch_tol: float, ramp: float = 0.0):
        self.delta_P = delta_P
        self.body = body
        self.touch_tol = touch_tol
        self.ramp = ramp

    def __call__(self, x, info: StepInfo):
        curve = info.curve
        n = curve.n_edges
        s_v = curve.arc_length()
        s_q = s_v[:-1, None] + GL_X[None, :] * np.diff(s_v)[:, None]
        s_nodes = np.empty(2 * n + 1)
        s_nodes[0::2] = s_v
        s_nodes[1::2] = 0.5 * (s_v[1:] + s_v[:-1])
        contact = info.contact_nodes
        if contact is None or len(contact) != 2 * n + 1 or not contact.any():
            pts = curve.node_points()
            contact = self.body.gap(pts) < self.touch_tol
        if not contact.any():
            # no ring: the whole surface upstream of the widest point is loaded
            i = int(np.argmax(np.concatenate([curve.X[0], [0]])[: n + 1]))
            s0 = s1 = s_v[i]
        else:
            idx = np.flatnonzero(contact)
            s0, s1 = s_nodes[idx[0]], s_nodes[idx[-1]]
        if s1 > s0:
            frac = np.clip((s_q - s0) / (s1 - s0), 0.0, 1.0)
        else:
            frac = (s_q > s0).astype(float)
        scale = min(1.0, info.t / self.ramp) if self.ramp > 0 else 1.0
        return scale * self.delta_P * (1.0 - frac)


class LubricationPressure:
    """The load of a plasma whose viscosity is negligible against the cell's, with the
    wall ``delta`` (scaled: gap / R_cell) outside the contact surface ``body``.

    With μ_plasma → 0 the plasma flows through the gap much faster than the cell moves, so
    the cell is a fixed obstacle to it and the flux Q through every section of the gap is
    the same. Where the gap h (the distance to the contact surface, ≥ 0, plus ``delta``) is
    thin, Reynolds' equation for an annular film of mean radius r_m = r + h/2 gives
    dp/ds = −6 μ_plasma Q / (π r_m h³): the pressure falls from ΔP at the rear pole to 0 at
    the front pole in proportion to R(s) = ∫_0^s ds' / (r_m h³) (μ_plasma cancels), and the
    Poiseuille film pulls the surface along the flow with the shear traction
    τ = −(h/2) dp/ds = ΔP / (2 R(S) r_m h²). Where the gap is wide h³ makes its share
    negligible ((δ/R_cell)³ ≈ 1.6e-5 of a film's), so the thin-film form is used everywhere.
    The cell's own motion (a Couette part μ_plasma U/h) vanishes in this limit; the
    ``film`` effect adds it. ``ramp`` (T*) raises ΔP linearly from 0, as in
    :class:`TransitPressure`.
    """

    def __init__(self, delta_P: float, body: Constriction, delta: float, ramp: float = 0.0):
        if not (delta > 0 and np.isfinite(delta)):
            raise ValueError(f"the wall gap must be positive and finite, got {delta!r}")
        self.delta_P = delta_P
        self.body = body
        self.delta = float(delta)
        self.ramp = ramp
        self._last = None  # (curve, t) -> (p, tau): the solver asks for both on one chain

    def _film(self, info: StepInfo):
        if self._last is not None and self._last[0] is info.curve and self._last[1] == info.t:
            return self._last[2]
        q = info.curve.quadrature()
        x = q["x"]  # (2, n, q)
        h = np.maximum(self.body.gap(x.reshape(2, -1)).reshape(x.shape[1:]), 0.0) + self.delta
        r_m = x[0] + 0.5 * h
        f = q["J"] / (r_m * h**3)  # film resistance per unit of the edge parameter
        per_edge = (f * q["w"][None, :]).sum(axis=1)
        before = np.concatenate([[0.0], np.cumsum(per_edge)[:-1]])
        R = before[:, None] + f @ _PARTIAL.T
        total = per_edge.sum()
        scale = min(1.0, info.t / self.ramp) if self.ramp > 0 else 1.0
        out = (scale * self.delta_P * (1.0 - R / total), scale * self.delta_P / (2.0 * total * r_m * h**2))
        self._last = (info.curve, info.t, out)
        return out

    def __call__(self, x, info: StepInfo):
        """The pressure at the chain's quadrature points (n_edges, q)."""
        return self._film(info)[0]

    def shear(self, x, info: StepInfo):
        """The tangential traction along the chain (rear pole to front pole) at its
        quadrature points (n_edges, q): the film's wall shear."""
        return self._film(info)[1]
