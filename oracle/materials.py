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


def shear_rate(grad: np.ndarray) -> np.ndarray:
    """Equivalent shear rate γ̇ = √(2 D:D) of velocity gradients (..., 5) (the θθ part
    included); γ̇ of simple shear at rate k is k, of uniaxial extension at rate ε̇ is √3 ε̇."""
    D = rate_of_deformation(grad)
    return np.sqrt(2.0 * (D[..., 0] ** 2 + D[..., 1] ** 2 + 2.0 * D[..., 2] ** 2 + D[..., 3] ** 2))


@dataclass(frozen=True)
class ShearThinning:
    """Shear-thinning (power-law) Maxwell cytoplasm (Tsai, Frank & Waugh 1993):

        μ(γ̇) = μ (γ̇_s / rate_ref)^(−b),   γ̇_s = √(γ̇² + rate_floor²),   λ(γ̇) = μ(γ̇) / G,

    i.e. the paper's Maxwell body (UCM, :class:`Maxwell`) whose viscosity follows the
    local equivalent shear rate γ̇ = √(2 D:D). ``b = 0`` is exactly :class:`Maxwell`
    (and :class:`Newtonian` with G = ∞); ``rate_floor`` (default 1e-3 rate_ref) keeps the
    viscosity finite where the fluid is at rest (at most μ (rate_ref/rate_floor)^b).

    Time discretisation as :class:`Maxwell`, with μ_eff and β per quadrature point from
    the step's own rate: the solver iterates each step (Picard) until the viscosity field
    it assembled agrees with the rate it computed (:meth:`CellSolver.step`).
    """

    mu: float
    G: float
    b: float
    rate_ref: float
    rate_floor: float | None = None

    has_history = True
    rate_dependent = True

    def __post_init__(self):
        if not (0.0 <= self.b < 1.0):
            raise ValueError(f"power-law index b must be in [0, 1), got {self.b!r}")
        if not (self.rate_ref > 0 and math.isfinite(self.rate_ref)):
            raise ValueError(f"rate_ref must be positive and finite, got {self.rate_ref!r}")

    @property
    def floor(self) -> float:
        return 1e-3 * self.rate_ref if self.rate_floor is None else self.rate_floor

    def viscosity(self, grad: np.ndarray | None) -> np.ndarray | float:
        """μ(γ̇) at the rates of ``grad`` (..., 5); ``None`` (no rate known yet) gives μ
        at the reference rate."""
        if grad is None or self.b == 0.0:
            return self.mu
        g = np.sqrt(shear_rate(grad) ** 2 + self.floor ** 2)
        return self.mu * (g / self.rate_ref) ** (-self.b)

    def coefficients(self, dt: float, grad: np.ndarray | None):
        """(μ_eff, β) of the step, scalars or per-point arrays: τ_{n+1} = 2 μ_eff D + β F τ_n Fᵀ."""
        mu = self.viscosity(grad)
        if not math.isfinite(self.G):
            return mu, 0.0
        lam = mu / self.G
        return mu * dt / (lam + dt), lam / (lam + dt)

    def effective_viscosity(self, dt: float, grad: np.ndarray | None = None):
        return self.coefficients(dt, grad)[0]

    def scaled(self, stress_ref: float, time_ref: float) -> "ShearThinning":
        floor = None if self.rate_floor is None else self.rate_floor * time_ref
        return ShearThinning(self.mu / (stress_ref * time_ref), self.G / stress_ref, self.b,
                             self.rate_ref * time_ref, floor)


def integrate_homogeneous_rate_law(law: ShearThinning, grad_of_t, t_end: float, dt: float):
    """:func:`integrate_homogeneous` for a rate-dependent law (viscosity from the step's
    own rate, as the solver converges it)."""
    n = int(round(t_end / dt))
    t = np.linspace(0.0, n * dt, n + 1)
    tau = np.zeros((n + 1, 4))
    for k in range(n):
        g = np.asarray(grad_of_t(t[k] + dt), dtype=float)
        mu_eff, beta = law.coefficients(dt, g)
        tau[k + 1] = 2.0 * mu_eff * rate_of_deformation(g) + beta * push_forward(tau[k], step_deformation(g, dt))
    return t, tau


@dataclass(frozen=True)
class DilationTension:
    """Cortical tension that rises with the dilation of the cell's surface area:

        γ(A) = γ0 (1 + K (A/A0 − 1))  for A ≥ A0,   γ0 below,

    (an area-expansion stiffening of the cortex; K = 0 is :class:`ConstantTension`).
    ``area0`` is the resting area (scaled units inside the solver)."""

    gamma0: float
    K: float
    area0: float

    def __post_init__(self):
        if not (self.K >= 0 and math.isfinite(self.K)):
            raise ValueError(f"dilation modulus K must be non-negative and finite, got {self.K!r}")
        if not (self.area0 > 0):
            raise ValueError(f"area0 must be positive, got {self.area0!r}")

    def tension(self, area: float) -> float:
        return self.gamma0 * (1.0 + self.K * max(area / self.area0 - 1.0, 0.0))

    def scaled(self, stress_ref: float, length_ref: float) -> "DilationTension":
        return DilationTension(self.gamma0 / (stress_ref * length_ref), self.K, self.area0 / length_ref**2)
