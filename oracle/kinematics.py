"""Kinematics of one time step at a material point: the rate of deformation, the step's
deformation gradient (explicit or Cayley) and rotation, the push-forward of a stress by
them, and the objective rates and time schemes the Maxwell laws of
:mod:`oracle.materials` are integrated with. Layouts as there: stresses (..., 4) as
(rr, zz, rz, θθ), velocity gradients (..., 5) as (∂r u_r, ∂z u_r, ∂r u_z, ∂z u_z, u_r/r),
deformation gradients (..., 5) as (F_rr, F_rz, F_zr, F_zz, F_θθ)."""

from __future__ import annotations

import numpy as np

from .units import ParameterError


def push_forward(tau: np.ndarray, F: np.ndarray) -> np.ndarray:
    """F τ Fᵀ for axisymmetric tensors: ``tau`` (..., 4) as (rr, zz, rz, θθ), ``F``
    (..., 5) as (F_rr, F_rz, F_zr, F_zz, F_θθ)."""
    a, b, c, d, e = (F[..., k] for k in range(5))
    trr, tzz, trz, ttt = (tau[..., k] for k in range(4))
    # [[a b],[c d]] [[trr trz],[trz tzz]] [[a c],[b d]]
    m00 = a * trr + b * trz
    m01 = a * trz + b * tzz
    m10 = c * trr + d * trz
    m11 = c * trz + d * tzz
    out = np.empty_like(tau)
    out[..., 0] = m00 * a + m01 * b
    out[..., 1] = m10 * c + m11 * d
    out[..., 2] = m00 * c + m01 * d
    out[..., 3] = e * e * ttt
    return out


def rate_of_deformation(grad: np.ndarray) -> np.ndarray:
    """D = sym(∇u) as (rr, zz, rz, θθ) from a velocity gradient (..., 5)."""
    out = np.empty(grad.shape[:-1] + (4,))
    out[..., 0] = grad[..., 0]
    out[..., 1] = grad[..., 3]
    out[..., 2] = 0.5 * (grad[..., 1] + grad[..., 2])
    out[..., 3] = grad[..., 4]
    return out


def step_deformation(grad: np.ndarray, dt: float) -> np.ndarray:
    """Deformation gradient of one step, I + dt ∇u, as (F_rr, F_rz, F_zr, F_zz, F_θθ)."""
    F = dt * np.asarray(grad, dtype=float)
    F[..., 0] += 1.0
    F[..., 3] += 1.0
    F[..., 4] += 1.0
    return F


def step_deformation_midpoint(grad: np.ndarray, dt: float) -> np.ndarray:
    """Deformation gradient of one step of constant velocity gradient L = ∇u by the
    Cayley (midpoint) map F = (I − dt L/2)⁻¹ (I + dt L/2), exp(dt L) to O(dt³), in the
    layout of :func:`step_deformation` (the hoop stretch (1 + dt u_r/2r)/(1 − dt u_r/2r))."""
    h = 0.5 * dt * np.asarray(grad, dtype=float)
    a, b, c, d = 1.0 - h[..., 0], -h[..., 1], -h[..., 2], 1.0 - h[..., 3]  # I − dt L/2
    det = a * d - b * c
    ia, ib, ic, id_ = d / det, -b / det, -c / det, a / det  # its inverse
    p, q, r, s = 1.0 + h[..., 0], h[..., 1], h[..., 2], 1.0 + h[..., 3]  # I + dt L/2
    F = np.empty(h.shape)
    F[..., 0] = ia * p + ib * r
    F[..., 1] = ia * q + ib * s
    F[..., 2] = ic * p + id_ * r
    F[..., 3] = ic * q + id_ * s
    F[..., 4] = (1.0 + h[..., 4]) / (1.0 - h[..., 4])
    return F


def step_rotation(grad: np.ndarray, dt: float) -> np.ndarray:
    """Rotation of one step from the spin W = skew(∇u), in the layout of
    :func:`step_deformation`: the Hughes–Winget midpoint rotation
    R = (I − dt W/2)⁻¹ (I + dt W/2), exactly orthogonal, R = I + dt W + O(dt²). In the
    meridian plane W has the single component w = (∂z u_r − ∂r u_z)/2; the hoop direction
    does not rotate."""
    g = np.asarray(grad, dtype=float)
    s = 0.25 * dt * (g[..., 1] - g[..., 2])  # dt w / 2
    den = 1.0 + s * s
    R = np.empty(g.shape)
    R[..., 0] = (1.0 - s * s) / den
    R[..., 1] = 2.0 * s / den
    R[..., 2] = -2.0 * s / den
    R[..., 3] = R[..., 0]
    R[..., 4] = 1.0
    return R


RATES = ("upper", "corotational")
#: Time integration of the Maxwell law (:class:`Maxwell`): backward Euler (the default) or
#: the second-order exponential update.
SCHEMES = ("euler", "exponential")
# the oracle's default since 0.5.0: the paper's formulation (stores of oracle <= 0.4 are "upper")
DEFAULT_RATE = "corotational"


def check_rate(rate: str) -> str:
    """``rate`` if it names an objective rate, else a ParameterError (a ValueError)."""
    if rate not in RATES:
        raise ParameterError(f"objective rate (objective_rate) must be one of {RATES}, got {rate!r}")
    return rate


def convect_stress(tau: np.ndarray, grad: np.ndarray, dt: float, rate: str = DEFAULT_RATE,
                   midpoint: bool = False) -> np.ndarray:
    """The old stress carried through one step by the objective rate of the law:
    ``upper`` (upper-convected, τ^∇): F τ Fᵀ with F = I + dt ∇u (``midpoint``: the
    Cayley map, :func:`step_deformation_midpoint`); ``corotational`` (Jaumann, τ°):
    R τ Rᵀ with the step's rotation (:func:`step_rotation`, itself a midpoint map)."""
    if check_rate(rate) == "upper":
        F = step_deformation_midpoint(grad, dt) if midpoint else step_deformation(grad, dt)
        return push_forward(tau, F)
    return push_forward(tau, step_rotation(grad, dt))
