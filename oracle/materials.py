"""Material laws of the cell interior and of its cortex.

A material law tells the solver, for one time step of length dt, the effective viscosity
of the Stokes problem it solves. The Newtonian law is the G -> inf limit of the paper's
Maxwell cell. A law with history (``has_history``) also gives the known part of the
extra stress of the step (a body prestress) and, after the step, the new stress.

Axisymmetric stress tensors are stored as arrays whose last axis holds the four
components (rr, zz, rz, θθ); velocity gradients likewise as (∂r u_r, ∂z u_r, ∂r u_z,
∂z u_z, u_r / r) in the last axis (``grad`` arrays of five). A law's stress history has
``stress_width`` components per point (4; :class:`Network`, two branches: 8). The step
kinematics (push-forward, objective rates, time schemes) are in :mod:`oracle.kinematics`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .bulk import BulkLaw, Material  # noqa: F401 (re-exported)
from .kinematics import (DEFAULT_RATE, RATES, SCHEMES, check_rate, convect_stress,  # noqa: F401 (re-exported)
                         push_forward, rate_of_deformation, step_deformation, step_deformation_midpoint,
                         step_rotation)
from .units import ParameterError


@dataclass(frozen=True)
class Newtonian(BulkLaw):
    """Incompressible Newtonian fluid of viscosity mu (scaled units inside the solver)."""

    mu: float

    def effective_viscosity(self, dt: float) -> float:
        return self.mu

    def scaled(self, mu_ref: float) -> "Newtonian":
        return Newtonian(self.mu / mu_ref)


@dataclass(frozen=True)
class Maxwell(BulkLaw):
    """Incompressible Maxwell body: τ + λ τ^□ = 2 μ D, λ = μ / G (paper Eq. 4 with an
    objective rate τ^□; Bathe et al. 2002). ``rate`` chooses it:

    - ``"upper"``: upper-convected, τ^∇ = τ̇ − Lτ − τLᵀ (the default of oracle ≤ 0.4).
      Its elastic limit is exactly neo-Hookean, τ = G (B − I). In steady extension at
      rate ε̇ it hardens, η_E = 3μ / ((1 − 2λε̇)(1 + λε̇)), without bound as λε̇ → 1/2.
    - ``"corotational"`` (default since 0.5.0, ``DEFAULT_RATE``): Jaumann, τ° = τ̇ − Wτ + τW.
      This is the incremental form of the
      paper's updated-Lagrangian Hencky formulation (ADINA): the stress is carried by the
      material's rotation only, the elastic strain is the integrated stretching (a
      logarithmic strain for coaxial histories) and the flow is D_v = τ'/(2μ), so steady
      extension is Newtonian, η_E = 3μ, at every rate. In simple shear it thins,
      η = μ / (1 + (λγ̇)²). docs/oracle.md compares the two.

    The two rates agree to first order in the elastic strain, and exactly as G → ∞.

    Time discretisation (backward Euler on the convected derivative): over a step of
    length dt with deformation gradient F,

        τ_{n+1} = 2 μ_eff D_{n+1} + β F τ_n Fᵀ,   μ_eff = μ dt / (λ + dt),  β = λ / (λ + dt),

    so each step is a Stokes problem with viscosity μ_eff and the known prestress
    β F τ_n Fᵀ. Limits: G → ∞ gives β = 0 and μ_eff = μ, the Newtonian fluid, exactly;
    μ → ∞ at fixed G gives μ_eff = G dt, β = 1, i.e. τ_{n+1} = F τ_n Fᵀ + 2 G dt D, the
    incremental form of τ = G (B − I) (neo-Hookean; B the left Cauchy–Green tensor).
    F is that of the step just taken (explicit in the convected part); the first-order
    error this adds vanishes with dt like the backward-Euler error itself. With the
    corotational rate F τ_n Fᵀ becomes R τ_n Rᵀ (the step's rotation) and the elastic limit
    is τ_{n+1} = R τ_n Rᵀ + 2 G dt D (hypoelastic).

    ``scheme = "exponential"``: the law's exact solution over a step of constant velocity
    gradient (the step's mean, as a step's solved velocity is),

        τ_{n+1} = E F τ_n Fᵀ + 2 μ (1 − E) F_½ D F_½ᵀ,   E = exp(−dt/λ),

    with the Cayley map F of the step (upper; the rotation R for corotational) and F_½
    that of the half step: second order in dt (the half-step push places the source at
    the step's weighted middle), exact relaxation at any dt/λ, and the same limits as
    backward Euler (G → ∞ Newtonian, μ → ∞ the elastic increment). μ_eff = μ (1 − E),
    β = E. docs/validation/maxwell_homogeneous.md measures the order of both schemes.
    """

    mu: float
    G: float
    rate: str = DEFAULT_RATE
    scheme: str = "euler"

    has_history = True

    def __post_init__(self):
        check_rate(self.rate)
        if self.scheme not in SCHEMES:
            raise ParameterError(f"Maxwell time scheme must be one of {SCHEMES}, got {self.scheme!r}")

    def convect(self, tau: np.ndarray, grad: np.ndarray, dt: float) -> np.ndarray:
        """The old stress carried through a step of velocity gradient ``grad``."""
        return convect_stress(tau, grad, dt, self.rate, midpoint=self.scheme == "exponential")

    @property
    def relaxation_time(self) -> float:
        return self.mu / self.G if math.isfinite(self.G) else 0.0

    def effective_viscosity(self, dt: float) -> float:
        if not math.isfinite(self.G):
            return self.mu
        if not math.isfinite(self.mu):
            return self.G * dt
        lam = self.mu / self.G
        if self.scheme == "exponential":
            return -self.mu * math.expm1(-dt / lam)
        return self.mu * dt / (lam + dt)

    def memory(self, dt: float) -> float:
        """β = λ / (λ + dt) (``exponential``: exp(−dt/λ)): the share of the convected old
        stress kept over a step."""
        if not math.isfinite(self.G):
            return 0.0
        if not math.isfinite(self.mu):
            return 1.0
        lam = self.mu / self.G
        if self.scheme == "exponential":
            return math.exp(-dt / lam)
        return lam / (lam + dt)

    def prestress(self, tau_pushed: np.ndarray, dt: float) -> np.ndarray:
        """The known part of the new stress, β F τ_n Fᵀ (argument: F τ_n Fᵀ)."""
        return self.memory(dt) * tau_pushed

    def stress(self, grad: np.ndarray, tau_pushed: np.ndarray, dt: float) -> np.ndarray:
        """τ_{n+1} from the step's velocity gradient and the pushed-forward old stress."""
        D = rate_of_deformation(grad)
        if self.scheme == "exponential":
            D = convect_stress(D, grad, 0.5 * dt, self.rate, midpoint=True)
        return 2.0 * self.effective_viscosity(dt) * D + self.prestress(tau_pushed, dt)

    def scaled(self, stress_ref: float, time_ref: float) -> "Maxwell":
        """Scaled units: stresses / stress_ref, times / time_ref (μ / (stress_ref time_ref))."""
        return Maxwell(self.mu / (stress_ref * time_ref), self.G / stress_ref, self.rate, self.scheme)


def with_time_scheme(material, scheme: str):
    """``material`` integrated in time by ``scheme`` (:data:`SCHEMES`): a :class:`Maxwell`
    law with that scheme; a law without history as it is. Raises ParameterError for
    another law with history under a scheme other than ``"euler"`` (the exponential update
    is the Maxwell law's only)."""
    if scheme not in SCHEMES:
        raise ParameterError(f"time scheme must be one of {SCHEMES}, got {scheme!r}")
    if isinstance(material, Maxwell):
        return material if material.scheme == scheme else replace(material, scheme=scheme)
    if scheme_of(material, scheme) != scheme:
        raise ParameterError(f"the {scheme} time scheme is implemented for the Maxwell law only, "
                             f"not for {type(material).__name__}")
    return material


def scheme_of(material, scheme: str) -> str:
    """The time scheme ``material`` runs with when a preset asks for ``scheme``: the
    preset's for the Maxwell law and for a law without history, backward Euler
    (``"euler"``) for another law with history (the network, a shear-thinning or compound
    cell), which has no exponential update. Experiments resolve a preset through this, so
    a run records the scheme it used; :func:`with_time_scheme` refuses the mismatch when
    the solver is asked for it directly."""
    if isinstance(material, Maxwell) or not material.has_history:
        return scheme
    return "euler"


def integrate_homogeneous(law: Maxwell, grad_of_t, t_end: float, dt: float, tau0=None):
    """Stress history of a material point under a prescribed homogeneous velocity
    gradient ``grad_of_t(t)`` (5,), with the same update as the FE solver: at each step
    the old stress is carried through the step (:meth:`Maxwell.convect`: F τ Fᵀ with
    F = I + dt ∇u, or R τ Rᵀ) and combined by :meth:`Maxwell.stress`. The step's
    gradient is the one at its end (backward Euler), or at its middle for a law of
    ``scheme = "exponential"`` (the step's mean to second order: a step's solved
    velocity is its mean).
    Returns (t (n+1,), tau (n+1, w)): w = ``law.stress_width`` history components
    (4 for a Maxwell body, 8 for :class:`Network`)."""
    n = int(round(t_end / dt))
    t = np.linspace(0.0, n * dt, n + 1)
    tau = np.zeros((n + 1, getattr(law, "stress_width", 4)))
    if tau0 is not None:
        tau[0] = tau0
    at = 0.5 if getattr(law, "scheme", "euler") == "exponential" else 1.0
    for k in range(n):
        g = np.asarray(grad_of_t(t[k] + at * dt), dtype=float)
        tau[k + 1] = law.stress(g, law.convect(tau[k], g, dt), dt)
    return t, tau


def uniaxial_extension_closed_form(law: Maxwell, rate: float, t: np.ndarray, tau0=None) -> np.ndarray:
    """Exact stress under constant uniaxial extension along z at ``rate`` (velocity
    gradient diag(-rate/2, rate, -rate/2) in (rr, zz, θθ)), from ``tau0`` (diagonal).
    Upper-convected: each diagonal component obeys dτ/dt = 2 L τ + (2 μ L − τ)/λ, so

        τ(t) = τ∞ + (τ(0) − τ∞) exp(−(1/λ − 2L) t),   τ∞ = 2 μ L / (1 − 2 λ L).

    Corotational: W = 0 in extension, so the same with the 2L terms dropped (the linear
    Maxwell response, τ∞ = 2 μ L)."""
    lam, mu = law.relaxation_time, law.mu
    corot = getattr(law, "rate", "upper") == "corotational"
    L = {0: -0.5 * rate, 1: rate, 3: -0.5 * rate}
    out = np.zeros((len(t), 4))
    tau0 = np.zeros(4) if tau0 is None else np.asarray(tau0, dtype=float)
    for k, Lk in L.items():
        conv = 0.0 if corot else Lk
        k_rate = 1.0 / lam - 2.0 * conv
        inf = 2.0 * mu * Lk / (1.0 - 2.0 * lam * conv)
        out[:, k] = inf + (tau0[k] - inf) * np.exp(-k_rate * t)
    return out


def _tensor3(tau: np.ndarray) -> np.ndarray:
    trr, tzz, trz, ttt = tau
    return np.array([[trr, trz, 0.0], [trz, tzz, 0.0], [0.0, 0.0, ttt]])


def homogeneous_closed_form(law: Maxwell, grad, t: np.ndarray, tau0=None) -> np.ndarray:
    """Exact stress of the continuous Maxwell law (either objective rate) under a constant
    homogeneous velocity gradient ``grad`` (5,), from ``tau0`` (4,). The law is linear in
    τ with constant coefficients, τ̇ = A(τ) + 2GD, so τ(t) follows from one matrix
    exponential of the 9 × 9 operator (upper: A τ = Lτ + τLᵀ − τ/λ; corotational:
    A τ = Wτ − τW − τ/λ). Returns (len(t), 4) as (rr, zz, rz, θθ)."""
    from scipy.linalg import expm

    g = np.asarray(grad, dtype=float)
    L = np.array([[g[0], g[1], 0.0], [g[2], g[3], 0.0], [0.0, 0.0, g[4]]])
    D = 0.5 * (L + L.T)
    W = 0.5 * (L - L.T)
    lam = law.relaxation_time
    M = L if law.rate == "upper" else W
    A = np.zeros((9, 9))
    for j in range(9):
        E = np.zeros(9)
        E[j] = 1.0
        X = E.reshape(3, 3)
        A[:, j] = (M @ X + X @ M.T - X / lam).ravel()
    b = (2.0 * law.G * D).ravel()
    aug = np.zeros((10, 10))
    aug[:9, :9] = A
    aug[:9, 9] = b
    x0 = np.append(_tensor3(np.zeros(4) if tau0 is None else np.asarray(tau0, dtype=float)).ravel(), 1.0)
    out = np.zeros((len(t), 4))
    for i, ti in enumerate(np.asarray(t, dtype=float)):
        X = (expm(aug * ti) @ x0)[:9].reshape(3, 3)
        out[i] = (X[0, 0], X[1, 1], X[0, 1], X[2, 2])
    return out


def _check_surface_viscosities(law) -> None:
    for name in ("dilatational_viscosity", "shear_viscosity"):
        v = getattr(law, name)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise ValueError(f"cortical {name} must be non-negative and finite, got {v!r}")


def _scaled_surface_viscosities(law, stress_ref: float, length_ref: float, time_ref: float | None) -> dict:
    """The law's surface viscosities in units of stress_ref · length_ref · time_ref."""
    if time_ref is None:
        if law.dilatational_viscosity or law.shear_viscosity:
            raise ValueError("scaling a cortex with surface viscosity needs time_ref")
        return {}
    f = 1.0 / (stress_ref * length_ref * time_ref)
    return dict(dilatational_viscosity=law.dilatational_viscosity * f, shear_viscosity=law.shear_viscosity * f)
def equivalent_stress(tau: np.ndarray) -> np.ndarray:
    """Von Mises equivalent stress σ_eq = √(3/2 τ':τ') of stresses (..., 4) as
    (rr, zz, rz, θθ), τ' the deviator (θθ included): σ_eq of a uniaxial stress σ is |σ|,
    of a simple shear stress s it is √3 |s|. Invariant under rotations of the meridian
    plane."""
    tau = np.asarray(tau, dtype=float)
    p = (tau[..., 0] + tau[..., 1] + tau[..., 3]) / 3.0
    dev2 = (tau[..., 0] - p) ** 2 + (tau[..., 1] - p) ** 2 + (tau[..., 3] - p) ** 2 + 2.0 * tau[..., 2] ** 2
    return np.sqrt(1.5 * dev2)


@dataclass(frozen=True)
class Network(BulkLaw):
    """The cell's law (:class:`Maxwell` with μ, G; G = ∞ its Newtonian limit) in parallel
    with a transient elastic network of modulus ``G_n`` whose bonds break at the stress-
    dependent rate k (a stress-relaxing network in the sense of a pipette fit of
    cytoplasm): total extra stress τ = τ_M + τ_n, with

        τ_M + λ τ_M^□ = 2 μ D,                            λ = μ / G,
        τ_n^□ = 2 G_n D − k(τ_n) τ_n,                     k(τ_n) = k0 (1 + α σ_eq(τ_n)),

    τ^□ the same objective rate for both branches (``rate``, as :class:`Maxwell`) and
    σ_eq the von Mises equivalent stress (:func:`equivalent_stress`). Units: any
    consistent set (scaled inside the solver: μ in stress·time, G, G_n in stress, k0 in
    1/time, α in 1/stress). α = 0 makes the branch a linear Maxwell body of modulus G_n and
    relaxation time 1/k0 (viscosity G_n/k0); k0 → ∞ removes it; k0 = 0 makes it an
    elastic solid (hypoelastic, or neo-Hookean with the upper-convected rate).

    History: ``stress_width`` = 8 components per point, (τ_M, τ_n) each as (rr, zz, rz, θθ);
    :meth:`total` gives τ. Time discretisation: the cell branch as :class:`Maxwell`; the
    network branch by backward Euler with k at the convected old stress τ̂_n,

        τ_n,{n+1} = (τ̂_n + 2 G_n dt D_{n+1}) / (1 + k(τ̂_n) dt),

    so a step is a Stokes problem with the per-point viscosity
    μ_eff = μ_eff,M + G_n dt / (1 + k dt) and the prestress β_M τ̂_M + τ̂_n / (1 + k dt)
    (``stress_dependent``: :meth:`effective_viscosity` takes the old stress). k is
    explicit in the step, a first-order error that vanishes with dt like backward Euler's
    (docs/validation/network.md). With the corotational rate σ_eq(τ̂_n) = σ_eq(τ_n)
    exactly; with the upper-convected rate the solver's default ``convect = "post"``
    assembles with the unconvected old stress, as it does the Maxwell prestress.
    """

    mu: float
    G: float
    G_n: float
    k0: float
    alpha: float = 0.0
    rate: str = DEFAULT_RATE

    has_history = True
    stress_dependent = True
    stress_width = 8

    def __post_init__(self):
        check_rate(self.rate)
        if not (self.mu > 0 and self.G > 0):
            raise ValueError(f"cell mu and G must be positive (inf allowed), got mu = {self.mu!r}, G = {self.G!r}")
        for name, v in (("G_n", self.G_n), ("k0", self.k0), ("alpha", self.alpha)):
            if not (v >= 0 and math.isfinite(v)):
                raise ValueError(f"network {name} must be non-negative and finite, got {v!r}")

    @property
    def cell(self) -> Maxwell:
        """The cell branch alone."""
        return Maxwell(self.mu, self.G, self.rate)

    @staticmethod
    def total(tau: np.ndarray) -> np.ndarray:
        """τ = τ_M + τ_n (..., 4) of a history (..., 8)."""
        return tau[..., :4] + tau[..., 4:]

    def convect(self, tau: np.ndarray, grad: np.ndarray, dt: float) -> np.ndarray:
        """Both branches (..., 8) carried through the step by the objective rate."""
        return np.concatenate([convect_stress(tau[..., :4], grad, dt, self.rate),
                               convect_stress(tau[..., 4:], grad, dt, self.rate)], axis=-1)

    def breaking_rate(self, tau_n: np.ndarray | None):
        """k = k0 (1 + α σ_eq(τ_n)) at network stresses (..., 4); ``None``: k0."""
        if tau_n is None or self.alpha == 0.0:
            return self.k0
        return self.k0 * (1.0 + self.alpha * equivalent_stress(tau_n))

    def branch_coefficients(self, dt: float, tau_hat: np.ndarray | None):
        """(μ_eff,n, β_n) = (G_n dt, 1) / (1 + k(τ̂_n) dt) of the network branch from the
        convected old history ``tau_hat`` (..., 8) (``None``: an unstressed network)."""
        k = self.breaking_rate(None if tau_hat is None else tau_hat[..., 4:])
        den = 1.0 + k * dt
        return self.G_n * dt / den, 1.0 / den

    def effective_viscosity(self, dt: float, tau_hat: np.ndarray | None = None):
        """μ_eff of the step, per point (scalar for an unstressed network)."""
        return self.cell.effective_viscosity(dt) + self.branch_coefficients(dt, tau_hat)[0]

    def prestress(self, tau_hat: np.ndarray, dt: float) -> np.ndarray:
        """The known part of the new total stress (..., 4): β_M τ̂_M + β_n τ̂_n."""
        beta_n = self.branch_coefficients(dt, tau_hat)[1]
        return self.cell.memory(dt) * tau_hat[..., :4] + np.expand_dims(beta_n, -1) * tau_hat[..., 4:]

    def stress(self, grad: np.ndarray, tau_hat: np.ndarray, dt: float) -> np.ndarray:
        """The new history (..., 8) from the step's velocity gradient and the convected
        old history."""
        D = rate_of_deformation(grad)
        mu_n, beta_n = self.branch_coefficients(dt, tau_hat)
        tau_n = 2.0 * np.expand_dims(mu_n, -1) * D + np.expand_dims(beta_n, -1) * tau_hat[..., 4:]
        return np.concatenate([np.broadcast_to(self.cell.stress(grad, tau_hat[..., :4], dt), tau_n.shape), tau_n],
                              axis=-1)

    def scaled(self, stress_ref: float, time_ref: float) -> "Network":
        """Scaled units: stresses / stress_ref, times / time_ref."""
        return Network(self.mu / (stress_ref * time_ref), self.G / stress_ref, self.G_n / stress_ref,
                       self.k0 * time_ref, self.alpha * stress_ref, self.rate)


def homogeneous_ode(law, grad, t: np.ndarray, tau0=None, rtol: float = 1e-10, atol: float = 1e-12) -> np.ndarray:
    """The continuous law of ``law`` (:class:`Maxwell` or :class:`Network`) under a
    constant homogeneous velocity gradient ``grad`` (5,), integrated by
    ``scipy.integrate.solve_ivp`` (DOP853, ``rtol``, ``atol`` in the law's stress units)
    from the history ``tau0`` (w,) at t[0]: the reference of the discrete update
    (:func:`integrate_homogeneous`). Each branch τ obeys τ̇ = Mτ + τMᵀ + 2 G D − k τ
    (M = L upper-convected, W corotational; k = 1/λ for the Maxwell branch, k(τ_n) for the
    network); a Newtonian cell branch (G = ∞) is τ_M = 2μD. Returns (len(t), w)."""
    from scipy.integrate import solve_ivp

    g = np.asarray(grad, dtype=float)
    L = np.array([[g[0], g[1], 0.0], [g[2], g[3], 0.0], [0.0, 0.0, g[4]]])
    D = 0.5 * (L + L.T)
    M = L if law.rate == "upper" else 0.5 * (L - L.T)
    cell = law.cell if isinstance(law, Network) else law
    width = getattr(law, "stress_width", 4)
    tau0 = np.zeros(width) if tau0 is None else np.asarray(tau0, dtype=float)
    viscous = not math.isfinite(cell.G)
    branches = []  # (modulus, rate of relaxation as a function of the branch stress (4,))
    if not viscous:
        branches.append((cell.G, lambda s: 1.0 / cell.relaxation_time))
    if isinstance(law, Network):
        branches.append((law.G_n, lambda s: float(law.breaking_rate(s))))
    y0 = np.concatenate([_tensor3(tau0[4 * i:4 * i + 4]).ravel() for i in range(width // 4)
                         if not (viscous and i == 0)])

    def rhs(_t, y):
        out = []
        for i, (mod, k) in enumerate(branches):
            X = y[9 * i:9 * i + 9].reshape(3, 3)
            s = np.array([X[0, 0], X[1, 1], X[0, 1], X[2, 2]])
            out.append((M @ X + X @ M.T + 2.0 * mod * D - k(s) * X).ravel())
        return np.concatenate(out)

    t = np.asarray(t, dtype=float)
    sol = solve_ivp(rhs, (t[0], t[-1]), y0, method="DOP853", t_eval=t, rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(f"solve_ivp: {sol.message}")
    out = np.zeros((len(t), width))
    for i in range(len(branches)):
        X = sol.y[9 * i:9 * i + 9].T.reshape(-1, 3, 3)
        j = i + (1 if viscous else 0)
        out[:, 4 * j:4 * j + 4] = np.stack([X[:, 0, 0], X[:, 1, 1], X[:, 0, 1], X[:, 2, 2]], axis=-1)
    if viscous:
        Dv = np.array([D[0, 0], D[1, 1], D[0, 1], D[2, 2]])
        out[:, :4] = 2.0 * cell.mu * Dv
    return out


@dataclass(frozen=True)
class ConstantTension:
    """Constant isotropic cortical tension gamma (paper Eq. 6), optionally a viscous
    cortex (Boussinesq–Scriven surface): surface stress

        γ I_s + κ_s (∇_s·u) I_s + 2 η_s (D_s − ½ (∇_s·u) I_s),

    ``dilatational_viscosity`` κ_s and ``shear_viscosity`` η_s in units of γ × time
    (N·s/m in SI; the solver's scaled units inside it, κ_s/(μ R_cell) when the time unit
    is μ/stress_ref). Both 0 (the default) is the paper's cortex.
    The solver assembles the viscous part implicitly (:meth:`oracle.solver.CellSolver._assemble`)."""

    gamma: float
    dilatational_viscosity: float = 0.0
    shear_viscosity: float = 0.0

    def __post_init__(self):
        _check_surface_viscosities(self)

    def tension(self, area: float) -> float:
        return self.gamma

    def scaled(self, stress_ref: float, length_ref: float, time_ref: float | None = None) -> "ConstantTension":
        """γ / (stress_ref · length_ref); the viscosities also / time_ref (needed when nonzero)."""
        return ConstantTension(self.gamma / (stress_ref * length_ref),
                               **_scaled_surface_viscosities(self, stress_ref, length_ref, time_ref))


def shear_rate(grad: np.ndarray) -> np.ndarray:
    """Equivalent shear rate γ̇ = √(2 D:D) of velocity gradients (..., 5) (the θθ part
    included); γ̇ of simple shear at rate k is k, of uniaxial extension at rate ε̇ is √3 ε̇."""
    D = rate_of_deformation(grad)
    return np.sqrt(2.0 * (D[..., 0] ** 2 + D[..., 1] ** 2 + 2.0 * D[..., 2] ** 2 + D[..., 3] ** 2))


class _PowerLaw:
    """The power law μ (γ̇_s/rate_ref)^(−b), γ̇_s = √(γ̇² + rate_floor²), of the laws with the
    fields ``b``, ``rate_ref`` and ``rate_floor`` (:class:`ShearThinning`, a shear-thinning
    :class:`Compound`)."""

    def _check_power_law(self):
        if not (0.0 <= self.b < 1.0):
            raise ValueError(f"power-law index b must be in [0, 1), got {self.b!r}")
        if not (self.rate_ref > 0 and math.isfinite(self.rate_ref)):
            raise ValueError(f"rate_ref must be positive and finite, got {self.rate_ref!r}")

    @property
    def floor(self) -> float:
        return 1e-3 * self.rate_ref if self.rate_floor is None else self.rate_floor

    def _thinned(self, mu, grad):
        """``mu`` (at the reference rate) at the rates of ``grad`` (..., 5); ``mu`` itself
        without a rate (``None``) or without thinning (b = 0)."""
        if grad is None or self.b == 0.0:
            return mu
        g = np.sqrt(shear_rate(grad) ** 2 + self.floor ** 2)
        return mu * (g / self.rate_ref) ** (-self.b)


@dataclass(frozen=True)
class ShearThinning(_PowerLaw, BulkLaw):
    """Shear-thinning (power-law) Maxwell cytoplasm (Tsai, Frank & Waugh 1993):

        μ(γ̇) = μ (γ̇_s / rate_ref)^(−b),   γ̇_s = √(γ̇² + rate_floor²),   λ(γ̇) = μ(γ̇) / G,

    i.e. the paper's Maxwell body (:class:`Maxwell`, either objective rate) whose viscosity follows the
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
    rate: str = DEFAULT_RATE  # objective rate, as :class:`Maxwell`

    has_history = True
    rate_dependent = True

    def convect(self, tau: np.ndarray, grad: np.ndarray, dt: float) -> np.ndarray:
        return convect_stress(tau, grad, dt, self.rate)

    def __post_init__(self):
        check_rate(self.rate)
        self._check_power_law()

    def viscosity(self, grad: np.ndarray | None) -> np.ndarray | float:
        """μ(γ̇) at the rates of ``grad`` (..., 5); ``None`` (no rate known yet) gives μ
        at the reference rate."""
        return self._thinned(self.mu, grad)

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
                             self.rate_ref * time_ref, floor, self.rate)


def integrate_homogeneous_rate_law(law: ShearThinning, grad_of_t, t_end: float, dt: float):
    """:func:`integrate_homogeneous` for a rate-dependent law (viscosity from the step's
    own rate, as the solver converges it)."""
    n = int(round(t_end / dt))
    t = np.linspace(0.0, n * dt, n + 1)
    tau = np.zeros((n + 1, 4))
    for k in range(n):
        g = np.asarray(grad_of_t(t[k] + dt), dtype=float)
        mu_eff, beta = law.coefficients(dt, g)
        tau[k + 1] = 2.0 * mu_eff * rate_of_deformation(g) + beta * law.convect(tau[k], g, dt)
    return t, tau


@dataclass(frozen=True)
class DilationTension:
    """Cortical tension that rises with the dilation of the cell's surface area:

        γ(A) = γ0 (1 + K (A/A0 − 1))  for A ≥ A0,   γ0 below,

    (an area-expansion stiffening of the cortex; K = 0 is :class:`ConstantTension`).
    ``area0`` is the resting area (scaled units inside the solver). The surface
    viscosities are :class:`ConstantTension`'s."""

    gamma0: float
    K: float
    area0: float
    dilatational_viscosity: float = 0.0
    shear_viscosity: float = 0.0

    def __post_init__(self):
        if not (self.K >= 0 and math.isfinite(self.K)):
            raise ValueError(f"dilation modulus K must be non-negative and finite, got {self.K!r}")
        if not (self.area0 > 0):
            raise ValueError(f"area0 must be positive, got {self.area0!r}")
        _check_surface_viscosities(self)

    def tension(self, area: float) -> float:
        return self.gamma0 * (1.0 + self.K * max(area / self.area0 - 1.0, 0.0))

    def scaled(self, stress_ref: float, length_ref: float, time_ref: float | None = None) -> "DilationTension":
        """As :meth:`ConstantTension.scaled`; the area / length_ref²."""
        return DilationTension(self.gamma0 / (stress_ref * length_ref), self.K, self.area0 / length_ref**2,
                               **_scaled_surface_viscosities(self, stress_ref, length_ref, time_ref))


@dataclass(frozen=True)
class Compound(_PowerLaw, BulkLaw):
    """A compound cell (Kan et al. 1998; Tran-Son-Tay et al. 1998): a nucleus of radius
    ``radius`` (scaled units), concentric with the resting cell, inside the cytoplasm;
    each phase a Maxwell body (:class:`Maxwell`, either objective rate) with its own μ
    and G, or a Newtonian liquid (both G infinite).

    The nucleus is a material region made of whole elements: at the start those whose
    centroid lies inside the sphere (the solver refines the mesh to h/2 along it,
    ``Resolution.interface_factor``), so the interface runs along element edges, where the
    P2 velocity may kink. The solver carries the phase φ (1 in the nucleus, 0 outside) at
    the quadrature points (``CellState.phase``), which move with the material between
    remeshes, and marker points on the interface (``CellState.markers``), moved with the
    flow; on remeshing the nucleus is the new elements deepest inside the marker curve, up
    to its share of the volume at the start (``CellState.phase_fraction``). The interface
    is thus a staircase of element edges (the compound drop's relaxation rate approaches
    its closed form from below as h falls, docs/validation/compound_drop.md). With
    ``Resolution.nucleus_mesh = "conforming"`` the interface is instead a polyline of
    element edges through its markers, embedded again at every remesh (:mod:`oracle.nucleus`),
    and φ is exact. The step coefficients are :class:`Maxwell`'s with each element's μ and G
    (linear in φ, which is 0 or 1).

    Shear-thinning (``b`` > 0, Tsai, Frank & Waugh 1993, as :class:`ShearThinning`): both
    phases thin with the local equivalent shear rate by one law, the nucleus keeping its
    ratio to the cytoplasm, μ(γ̇, φ) = [μ + (μ_nucleus − μ) φ] (γ̇_s/rate_ref)^(−b) with
    γ̇_s = √(γ̇² + rate_floor²); λ = μ(γ̇, φ)/G per phase. The solver iterates each step
    (Picard) as for :class:`ShearThinning`. ``b`` = 0 is the Newtonian-viscosity compound
    cell exactly.

    Limits: ``radius`` = 0, or a nucleus equal to the cytoplasm, is the homogeneous cell
    exactly (φ does not enter); ``radius`` beyond the cell is a homogeneous cell of the
    nucleus's properties.
    """

    mu: float
    G: float
    radius: float
    mu_nucleus: float
    G_nucleus: float
    rate: str = DEFAULT_RATE
    b: float = 0.0
    rate_ref: float = 1.0
    rate_floor: float | None = None

    has_history = True
    phase_dependent = True

    @property
    def rate_dependent(self) -> bool:
        return self.b > 0.0

    def __post_init__(self):
        check_rate(self.rate)
        for name, v in (("mu", self.mu), ("mu_nucleus", self.mu_nucleus)):
            if not (v > 0 and math.isfinite(v)):
                raise ValueError(f"{name} must be positive and finite, got {v!r}")
        if not (self.radius >= 0 and math.isfinite(self.radius)):
            raise ValueError(f"nucleus radius must be non-negative and finite, got {self.radius!r}")
        if math.isfinite(self.G) != math.isfinite(self.G_nucleus) or not (self.G > 0 and self.G_nucleus > 0):
            raise ValueError("cytoplasm and nucleus moduli must both be positive, and both finite (Maxwell) or both "
                             f"infinite (Newtonian); got G = {self.G!r}, G_nucleus = {self.G_nucleus!r}")
        self._check_power_law()

    def convect(self, tau: np.ndarray, grad: np.ndarray, dt: float) -> np.ndarray:
        return convect_stress(tau, grad, dt, self.rate)

    @property
    def homogeneous(self) -> bool:
        """No nucleus to speak of (radius 0, or the cytoplasm's μ and G)."""
        return self.radius == 0.0 or (self.mu_nucleus == self.mu and self.G_nucleus == self.G)

    def initial_phase(self, xq: np.ndarray, centre: np.ndarray) -> np.ndarray:
        """φ at quadrature points ``xq`` (2, ...) of the resting cell centred at ``centre`` (r, z)."""
        d = np.hypot(xq[0] - centre[0], xq[1] - centre[1])
        return (d < self.radius).astype(float)

    def viscosity(self, grad, phase=None):
        """μ at the points of ``phase`` (the cytoplasm's without it), at the rates of
        ``grad`` (..., 5) when shear-thinning (``None``: at the reference rate)."""
        return self._thinned(self.mu if phase is None else self.mu + (self.mu_nucleus - self.mu) * phase, grad)

    def coefficients(self, dt: float, grad, phase=None):
        """(μ_eff, β) per point, as :meth:`ShearThinning.coefficients`."""
        mu = self.viscosity(grad, phase)
        if not math.isfinite(self.G):
            return mu, 0.0
        G = self.G if phase is None else self.G + (self.G_nucleus - self.G) * phase
        lam = mu / G
        return mu * dt / (lam + dt), lam / (lam + dt)

    def effective_viscosity(self, dt: float, grad=None):
        return self.coefficients(dt, grad)[0]

    def scaled(self, stress_ref: float, time_ref: float, length_ref: float = 1.0) -> "Compound":
        s = stress_ref * time_ref
        floor = None if self.rate_floor is None else self.rate_floor * time_ref
        return Compound(self.mu / s, self.G / stress_ref, self.radius / length_ref, self.mu_nucleus / s,
                        self.G_nucleus / stress_ref, self.rate, self.b, self.rate_ref * time_ref, floor)
