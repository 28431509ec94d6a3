"""Material laws of the cell interior and of its cortex.

A material law tells the solver, for one time step of length dt, the effective viscosity
of the Stokes problem it solves. The Newtonian law is the G -> inf limit of the paper's
Maxwell cell. A law with history (``has_history``) also gives the known part of the
extra stress of the step (a body prestress) and, after the step, the new stress.

Axisymmetric stress tensors are stored as arrays whose last axis holds the four
components (rr, zz, rz, θθ); velocity gradients likewise as (∂r u_r, ∂z u_r, ∂r u_z,
∂z u_z, u_r / r) in the last axis (``grad`` arrays of five).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Newtonian:
    """Incompressible Newtonian fluid of viscosity mu (scaled units inside the solver)."""

    mu: float

    has_history = False

    def effective_viscosity(self, dt: float) -> float:
        return self.mu

    def scaled(self, mu_ref: float) -> "Newtonian":
        return Newtonian(self.mu / mu_ref)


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


@dataclass(frozen=True)
class Maxwell:
    """Incompressible upper-convected Maxwell body: τ + λ τ^∇ = 2 μ D, λ = μ / G (paper
    Eq. 4 with an objective rate; PHYSICS.md §1).

    Time discretisation (backward Euler on the convected derivative): over a step of
    length dt with deformation gradient F,

        τ_{n+1} = 2 μ_eff D_{n+1} + β F τ_n Fᵀ,   μ_eff = μ dt / (λ + dt),  β = λ / (λ + dt),

    so each step is a Stokes problem with viscosity μ_eff and the known prestress
    β F τ_n Fᵀ. Limits: G → ∞ gives β = 0 and μ_eff = μ, the Newtonian fluid, exactly;
    μ → ∞ at fixed G gives μ_eff = G dt, β = 1, i.e. τ_{n+1} = F τ_n Fᵀ + 2 G dt D, the
    incremental form of τ = G (B − I) (neo-Hookean; B the left Cauchy–Green tensor).
    F is that of the step just taken (explicit in the convected part); the first-order
    error this adds vanishes with dt like the backward-Euler error itself.
    """

    mu: float
    G: float

    has_history = True

    @property
    def relaxation_time(self) -> float:
        return self.mu / self.G if math.isfinite(self.G) else 0.0

    def effective_viscosity(self, dt: float) -> float:
        if not math.isfinite(self.G):
            return self.mu
        if not math.isfinite(self.mu):
            return self.G * dt
        lam = self.mu / self.G
        return self.mu * dt / (lam + dt)

    def memory(self, dt: float) -> float:
        """β = λ / (λ + dt): the share of the convected old stress kept over a step."""
        if not math.isfinite(self.G):
            return 0.0
        if not math.isfinite(self.mu):
            return 1.0
        lam = self.mu / self.G
        return lam / (lam + dt)

    def prestress(self, tau_pushed: np.ndarray, dt: float) -> np.ndarray:
        """The known part of the new stress, β F τ_n Fᵀ (argument: F τ_n Fᵀ)."""
        return self.memory(dt) * tau_pushed

    def stress(self, grad: np.ndarray, tau_pushed: np.ndarray, dt: float) -> np.ndarray:
        """τ_{n+1} from the step's velocity gradient and the pushed-forward old stress."""
        return 2.0 * self.effective_viscosity(dt) * rate_of_deformation(grad) + self.prestress(tau_pushed, dt)

    def scaled(self, stress_ref: float, time_ref: float) -> "Maxwell":
        """Scaled units: stresses / stress_ref, times / time_ref (μ / (stress_ref time_ref))."""
        return Maxwell(self.mu / (stress_ref * time_ref), self.G / stress_ref)


def integrate_homogeneous(law: Maxwell, grad_of_t, t_end: float, dt: float, tau0=None):
    """Stress history of a material point under a prescribed homogeneous velocity
    gradient ``grad_of_t(t)`` (5,), with the same update as the FE solver: at each step
    the old stress is pushed forward by the step's F = I + dt ∇u and combined by
    :meth:`Maxwell.stress`. Returns (t (n+1,), tau (n+1, 4))."""
    n = int(round(t_end / dt))
    t = np.linspace(0.0, n * dt, n + 1)
    tau = np.zeros((n + 1, 4))
    if tau0 is not None:
        tau[0] = tau0
    for k in range(n):
        g = np.asarray(grad_of_t(t[k] + dt), dtype=float)  # backward Euler: end-of-step rate
        F = step_deformation(g, dt)
        tau[k + 1] = law.stress(g, push_forward(tau[k], F), dt)
    return t, tau


def uniaxial_extension_closed_form(law: Maxwell, rate: float, t: np.ndarray, tau0=None) -> np.ndarray:
    """Exact UCM stress under constant uniaxial extension along z at ``rate`` (velocity
    gradient diag(-rate/2, rate, -rate/2) in (rr, zz, θθ)), from ``tau0`` (diagonal):
    each diagonal component obeys dτ/dt = 2 L τ + (2 μ L − τ)/λ, so

        τ(t) = τ∞ + (τ(0) − τ∞) exp(−(1/λ − 2L) t),   τ∞ = 2 μ L / (1 − 2 λ L)."""
    lam, mu = law.relaxation_time, law.mu
    L = {0: -0.5 * rate, 1: rate, 3: -0.5 * rate}
    out = np.zeros((len(t), 4))
    tau0 = np.zeros(4) if tau0 is None else np.asarray(tau0, dtype=float)
    for k, Lk in L.items():
        k_rate = 1.0 / lam - 2.0 * Lk
        inf = 2.0 * mu * Lk / (1.0 - 2.0 * lam * Lk)
        out[:, k] = inf + (tau0[k] - inf) * np.exp(-k_rate * t)
    return out


@dataclass(frozen=True)
class ConstantTension:
    """Constant isotropic cortical tension gamma (paper Eq. 6)."""

    gamma: float

    def tension(self, area: float) -> float:
        return self.gamma

    def scaled(self, stress_ref: float, length_ref: float) -> "ConstantTension":
        return ConstantTension(self.gamma / (stress_ref * length_ref))
