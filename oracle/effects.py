"""Effects beyond the paper's model, each switchable with its own parameters (issue 7).

All off (the default :class:`Effects`) is the paper's model: a Maxwell cell (or its
Newtonian limit) with constant cortical tension and inviscid plasma. Each effect is a
physical ingredient of the oracle, not a correction of its outputs:

* ``shear_b`` (with ``shear_rate_ref`` in 1/s): shear-thinning cytoplasm,
  μ(γ̇) = μ (γ̇/γ̇_ref)^(−b) (Tsai, Frank & Waugh 1993: b ≈ 0.52, γ̇_ref = 1 s⁻¹), the
  cell's μ being its viscosity at γ̇_ref (:class:`oracle.materials.ShearThinning`);
* ``dilation_K``: cortical tension that rises with surface-area dilation,
  γ = γ0 (1 + K (A/A0 − 1)) (:class:`oracle.materials.DilationTension`);
* ``film`` (Pa·s/m): plasma shear in the gap as a lubrication film, traction
  −(μ_plasma/δ) u on the wetted surface (:class:`oracle.solver.CellSolver` ``film``);
  e.g. μ_plasma = 1.2 mPa·s in a δ = 10 nm film is 1.2e5 Pa·s/m;
* ``nucleus_radius`` (fraction of R_cell), ``nucleus_mu_ratio``, ``nucleus_lambda_ratio``:
  a compound cell (Kan et al. 1998; Tran-Son-Tay et al. 1998), a concentric nucleus with
  viscosity μ_n = ratio × μ and relaxation time λ_n = ratio × λ, i.e. its own modulus
  G_n = μ_n/λ_n (:class:`oracle.materials.Compound`). Off when the radius is 0 or both
  ratios are 1. With ``shear_b`` both phases thin by the one power law, the nucleus
  keeping its ratio (Hochmuth et al. 1993 found the viscosity falling as the deformation
  does, and asked for models of two or more fluids).

* ``lambda_fmlp`` (exponent β), with ``fmlp_M`` (the run's fMLP concentration, M) and
  ``lambda_fmlp_ref_M``: a relaxation time that rises with stimulation (Worthen 1989: the
  hysteresis of the indentation grows with fMLP), λ(c) = λ (1 + c/c_ref)^β at the same
  modulus G, i.e. the viscosity μ (1 + c/c_ref)^β. The cell's μ and G are those it would
  have at λ = μ/G (the paper's assumption, λ shared by the levels); β = 0 or c = 0 is the
  paper's model. It acts where the cell is given in dimensional form with a finite G
  (:func:`oracle.experiments.indent.run_indent`, :func:`oracle.experiments.aspiration.aspirate`).
* ``lambda_scale`` (s, dimensionless): a relaxation time s μ/G instead of the μ/G the cell
  is given with, at the same modulus G, i.e. the viscosity s μ. The paper assumes
  λ = 1/6 s at every level (a stiffness measurement cannot determine it); s frees it. It
  acts where :meth:`Effects.viscosity` is used (finite G, dimensional cell); 1 is the
  paper's model.

* ``cortical_viscosity`` κ_s and ``cortical_shear_viscosity`` η_s (N·s/m): a dissipative
  cortex, surface stress γ I_s + κ_s (∇_s·u) I_s + 2 η_s (D_s − ½ (∇_s·u) I_s)
  (Boussinesq–Scriven; :class:`oracle.materials.ConstantTension`); in the solver's
  units κ_s/(μ R_cell) and η_s/(μ R_cell). Drury & Dembo (2001) fit a cortical
  dissipation of about 0.1 N·s/m to aspiration, i.e. κ_s/(μ R_cell) ≈ 250 for
  μ = 100 Pa·s, R_cell = 4 µm. A small shape mode of a free drop is slowed by less than
  1 % by κ_s alone, by up to ~40 % by η_s (:func:`oracle.theory.decay_rate_cortical_viscosity`);
  entry into a pipette, which dilates the surface, much more
  (docs/validation/cortical_viscosity.md).

* ``network_G`` (Pa), with ``network_k0`` (1/s) and ``network_alpha`` (1/Pa): a transient
  elastic network in parallel with the cell (Maxwell, or Newtonian for G = ∞), of modulus
  G_n whose bonds break at k = k0 (1 + α σ_eq(τ_n)), σ_eq the network stress's von Mises
  equivalent (:class:`oracle.materials.Network`). The defaults of k0 and α are a pipette
  fit of a stress-relaxing network (G_n ≈ 28 ± 7 Pa, k0 ≈ 0.62 s⁻¹, α ≈ 0.0026 Pa⁻¹,
  cytoplasmic viscosity ≈ 32 Pa·s); off when G_n = 0. Not combined with shear-thinning or
  the nucleus.

:func:`components` turns the dimensional cell and effects into the solver's scaled
material, tension and film coefficient; it is the one place where they are converted.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from .materials import (DEFAULT_RATE, Compound, ConstantTension, DilationTension, Maxwell, Network, Newtonian,
                        ShearThinning)
from .units import ParameterError


@dataclass(frozen=True)
class Effects:
    shear_b: float = 0.0
    shear_rate_ref: float = 1.0  # 1/s
    dilation_K: float = 0.0
    film: float = 0.0  # Pa·s/m (μ_plasma / δ)
    nucleus_radius: float = 0.0  # / R_cell
    nucleus_mu_ratio: float = 1.0  # μ_nucleus / μ
    nucleus_lambda_ratio: float = 1.0  # λ_nucleus / λ (G_nucleus = μ_nucleus / λ_nucleus)
    lambda_fmlp: float = 0.0  # β in λ(c) = λ (1 + c / c_ref)^β
    fmlp_M: float = 0.0  # the run's fMLP concentration c (M)
    lambda_fmlp_ref_M: float = 1e-9  # c_ref (M)
    lambda_scale: float = 1.0  # λ / (μ/G): the relaxation time relative to the cell's μ/G
    cortical_viscosity: float = 0.0  # κ_s, surface dilatational viscosity (N·s/m)
    cortical_shear_viscosity: float = 0.0  # η_s, surface shear viscosity (N·s/m)
    network_G: float = 0.0  # G_n (Pa) of the transient network; 0: no network
    network_k0: float = 0.62  # k0 (1/s), its breaking rate at zero stress
    network_alpha: float = 0.0026  # α (1/Pa) in k = k0 (1 + α σ_eq)

    def __post_init__(self):
        checks = (("shear_b", self.shear_b, 0.0, 0.95), ("dilation_K", self.dilation_K, 0.0, 1e3),
                  ("film", self.film, 0.0, 1e12), ("nucleus_radius", self.nucleus_radius, 0.0, 0.95),
                  ("nucleus_mu_ratio", self.nucleus_mu_ratio, 1e-3, 1e4),
                  ("nucleus_lambda_ratio", self.nucleus_lambda_ratio, 1e-3, 1e4),
                  ("lambda_fmlp", self.lambda_fmlp, -2.0, 2.0), ("fmlp_M", self.fmlp_M, 0.0, 1e-2),
                  ("lambda_scale", self.lambda_scale, 1e-3, 1e3),
                  ("cortical_viscosity", self.cortical_viscosity, 0.0, 100.0),
                  ("cortical_shear_viscosity", self.cortical_shear_viscosity, 0.0, 100.0),
                  ("network_G", self.network_G, 0.0, 1e4), ("network_k0", self.network_k0, 0.0, 1e6),
                  ("network_alpha", self.network_alpha, 0.0, 1.0))
        for name, v, lo, hi in checks:
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                raise ParameterError(f"effect {name} must be in [{lo:g}, {hi:g}], got {v!r}")
        if not (math.isfinite(self.shear_rate_ref) and self.shear_rate_ref > 0):
            raise ParameterError(f"shear_rate_ref must be a positive rate in 1/s, got {self.shear_rate_ref!r}")
        if not (isinstance(self.lambda_fmlp_ref_M, (int, float)) and math.isfinite(self.lambda_fmlp_ref_M)
                and self.lambda_fmlp_ref_M > 0):
            raise ParameterError(f"lambda_fmlp_ref_M must be a positive concentration in M, got "
                                 f"{self.lambda_fmlp_ref_M!r}")

    @property
    def relaxation_factor(self) -> float:
        """λ(c)/λ = s (1 + c/c_ref)^β: the factor on the viscosity at the same modulus
        (s = ``lambda_scale``)."""
        return self.lambda_scale * (1.0 + self.fmlp_M / self.lambda_fmlp_ref_M) ** self.lambda_fmlp

    def viscosity(self, mu: float, G: float) -> float:
        """The cell's viscosity with the fMLP-dependent relaxation time: μ (1 + c/c_ref)^β
        for a finite G (λ = μ/G grows at the same G); a liquid drop (G = ∞, λ = 0) is left
        as it is."""
        return mu * self.relaxation_factor if math.isfinite(G) else mu

    @property
    def nucleus(self) -> bool:
        return self.nucleus_radius > 0.0 and (self.nucleus_mu_ratio != 1.0 or self.nucleus_lambda_ratio != 1.0)

    @property
    def is_null(self) -> bool:
        return (self.shear_b == 0.0 and self.dilation_K == 0.0 and self.film == 0.0 and not self.nucleus
                and self.lambda_fmlp == 0.0 and self.lambda_scale == 1.0 and self.cortical_viscosity == 0.0
                and self.cortical_shear_viscosity == 0.0 and self.network_G == 0.0)

    def active(self) -> list[str]:
        on = [n for n in ("shear_b", "dilation_K", "film", "lambda_fmlp", "cortical_viscosity",
                          "cortical_shear_viscosity", "network_G") if getattr(self, n) != 0.0]
        return on + (["nucleus"] if self.nucleus else []) + (["lambda_scale"] if self.lambda_scale != 1.0 else [])

    def as_dict(self) -> dict:
        return asdict(self)

    def changed(self) -> dict:
        """The fields that differ from their defaults (dimensional), by name."""
        fields = self.__dataclass_fields__
        return {k: v for k, v in asdict(self).items() if v != fields[k].default}

    @classmethod
    def from_dict(cls, d: dict | None) -> "Effects":
        if not d:
            return cls()
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise ParameterError(f"unknown effect(s) {sorted(unknown)}; known: {sorted(cls.__dataclass_fields__)}")
        return cls(**{k: float(v) for k, v in d.items()})


def components(mu: float, G: float, gamma: float, effects: Effects | None, stress_ref: float, length_ref: float,
               area0: float, objective_rate: str = DEFAULT_RATE):
    """(material, tension, film) in the solver's scaled units: stresses / stress_ref,
    lengths / length_ref, times / (mu / stress_ref). ``area0``: the resting surface area
    in scaled units (4π for a sphere of radius length_ref). ``objective_rate``: the
    Maxwell law's finite-strain form (:class:`oracle.materials.Maxwell`), also the
    network's (G_n / stress_ref, k0 time_ref, α stress_ref). The tension carries the
    cortex's surface viscosities κ_s/(mu · length_ref) and η_s/(mu · length_ref)
    (N·s/m over stress_ref · length_ref · time_ref)."""
    e = effects or Effects()
    time_ref = mu / stress_ref
    G_s = G / stress_ref if math.isfinite(G) else math.inf
    if e.network_G > 0.0 and (e.nucleus or e.shear_b > 0.0):
        raise ParameterError("a transient network with shear-thinning or a nucleus is not implemented: switch on "
                             "network_G or shear_b / the nucleus, not both")
    if e.nucleus:
        mu_n = e.nucleus_mu_ratio
        G_n = mu_n / e.nucleus_lambda_ratio * G_s if math.isfinite(G_s) else math.inf
        # nucleus radius as a fraction of the resting cell radius, √(area0/4π) scaled
        material = Compound(1.0, G_s, e.nucleus_radius * math.sqrt(area0 / (4.0 * math.pi)), mu_n, G_n,
                            objective_rate, e.shear_b, e.shear_rate_ref * time_ref)
    elif e.shear_b > 0.0:
        material = ShearThinning(1.0, G_s, e.shear_b, e.shear_rate_ref * time_ref, rate=objective_rate)
    elif e.network_G > 0.0:
        material = Network(1.0, G_s, e.network_G / stress_ref, e.network_k0 * time_ref,
                           e.network_alpha * stress_ref, objective_rate)
    else:
        material = Newtonian(1.0) if math.isinf(G_s) else Maxwell(1.0, G_s, objective_rate)
    g_s = gamma / (stress_ref * length_ref)
    visc = dict(dilatational_viscosity=e.cortical_viscosity / (mu * length_ref),
                shear_viscosity=e.cortical_shear_viscosity / (mu * length_ref))
    tension = (DilationTension(g_s, e.dilation_K, area0, **visc) if e.dilation_K > 0.0
               else ConstantTension(g_s, **visc))
    film = e.film * length_ref / mu
    return material, tension, film
