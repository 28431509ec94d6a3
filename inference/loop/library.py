"""The candidate library: each effect the loop can add, as the loop sees it."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

from oracle.effects import Effects


@dataclass(frozen=True)
class Candidate:
    """One effect of the library as the loop sees it: the loop parameter ``name``, its null
    value 0, its bounds (``lower``, ``upper``; ``lower`` < 0 makes it two-sided: the effect
    may act either way), the step of its signature (finite differences at the null), and
    ``apply``, which writes the effect's size into the fields of
    :class:`oracle.effects.Effects` (a dict of them, the parameter's value, the cell's μ in
    Pa·s and R_cell in m). ``finite_G``: the effect acts only on a cell with a finite
    modulus (it says nothing about a liquid drop). ``own_time``: the effect brings a time
    scale of its own (a rate in 1/s), so a liquid drop's viscosity is no longer a mere time
    scale and its runs are made at the cell's own μ. ``lab_offset``: the parameter is a
    difference between laboratory groups, applied to the rows of every group but the
    reference (a stated random effect of the rows' laboratories, not of the cell), on top of
    the effects it ``requires``."""

    name: str
    label: str
    upper: float
    step: float
    apply: Callable[[dict, float, float, float], None] = field(compare=False, repr=False, default=None)
    lower: float = 0.0
    finite_G: bool = False
    own_time: bool = False
    # a laboratory difference: applied only to the rows of the groups other than the reference
    # (the first; data/measured/README.md), after the effects it ``requires``
    lab_offset: bool = False
    requires: tuple = ()

    @property
    def two_sided(self) -> bool:
        return self.lower < 0.0

    def effects(self, value: float, mu: float, R_cell: float, base: Effects) -> Effects:
        """``base`` with this effect at size ``value`` (the cell's ``mu`` in Pa·s and
        ``R_cell`` in m for the effects given relative to them)."""
        d = base.as_dict()
        self.apply(d, value, mu, R_cell)
        return Effects(**d)


def _set(field_name: str):
    def apply(d, value, mu, R_cell):
        d[field_name] = value
    return apply


def _shear_b_offset(d, value, mu, R_cell):
    # the other laboratories' power-law index b + Δb, kept within the law's [0, 0.95]
    d["shear_b"] = min(max(d["shear_b"] + value, 0.0), 0.95)


def _film(d, value, mu, R_cell):
    # film R_cell / μ: the film keeps the viscosity's time-scale similarity
    d["film"] = value * mu / R_cell


def _nucleus(d, value, mu, R_cell):
    # μ_nucleus/μ − 1 with the cytoplasm's relaxation time, relative for the same reason
    d.update(nucleus_radius=NUCLEUS_RADIUS, nucleus_mu_ratio=1.0 + value, nucleus_lambda_ratio=1.0)


def _cortex(d, value, mu, R_cell):
    # κ_s/(μ R_cell): the cortex's dilatational viscosity relative to the cytoplasm's, so
    # that it keeps the viscosity's time-scale similarity
    d["cortical_viscosity"] = value * mu * R_cell


def _network(d, value, mu, R_cell):
    # G_n/(μ k0): the network's viscosity G_n/k0 over the cytoplasm's; k0 and α at the
    # defaults of oracle.effects.Effects (a pipette fit: 0.62 1/s, 0.0026 1/Pa)
    d["network_G"] = value * mu * d["network_k0"]


def _relaxation_time(d, value, mu, R_cell):
    # ln(λ / (μ/G)): the relaxation time moved from the one the cell's μ and G give
    d["lambda_scale"] = math.exp(value)


# the loop's nucleus: a concentric sphere of 0.6 R_cell (21.6 % of the cell volume; the
# measured nucleus is 21.3 %, Schmid-Schönbein et al. 1980, data/measured/README.md) standing
# in for the lobed neutrophil nucleus; an assumption of the candidate, not fitted (its
# viscosity and its size trade off in aspiration data of one cell size)
NUCLEUS_RADIUS = 0.6

LIBRARY = (
    Candidate("shear_b", "shear-thinning cytoplasm, power-law index b", 0.8, 0.05, _set("shear_b")),
    Candidate("dilation_K", "tension rising with area dilation, K", 60.0, 1.0, _set("dilation_K")),
    Candidate("film_rel", "plasma lubrication film, (μ_p/δ) R_cell/μ", 20.0, 0.5, _film),
    Candidate("nucleus_rel", f"viscous nucleus ({NUCLEUS_RADIUS:g} R_cell), μ_n/μ − 1", 30.0, 0.5, _nucleus),
    Candidate("cortex_rel", "dissipative cortex, dilatational viscosity κ_s/(μ R_cell)", 300.0, 2.0, _cortex),
    Candidate("network_rel", "transient elastic network, G_n/(μ k0)", 3.0, 0.1, _network, own_time=True),
    # β of λ (1 + c/1 nM)^β at each row's fMLP concentration c, which the base effects carry
    Candidate("lambda_fmlp", "relaxation time rising with fMLP, λ ∝ (1 + c/1 nM)^β", 1.0, 0.05,
              _set("lambda_fmlp"), finite_G=True),
    Candidate("relaxation_time", "relaxation time other than the prior's, ln(λ/λ_prior)", 2.5, 0.05,
              _relaxation_time, lower=-2.5, finite_G=True),
    # Tsai, Frank & Waugh 1993 see μ_app fall tenfold over 98 -> 882 Pa, while the Hochmuth
    # laboratory's entry rates are "highly linear" over 200-1500 Pa (J. Biomech. Eng. 1990):
    # one power law with a viscosity factor per laboratory cannot hold both
    Candidate("shear_b_lab", "power-law index of the other laboratory groups minus the reference's, Δb", 0.8, 0.05,
              _shear_b_offset, lower=-0.8, lab_offset=True, requires=("shear_b",)),
)
# the candidates that are differences between laboratory groups (no synthetic one-effect row)
LAB_EFFECTS = tuple(c.name for c in LIBRARY if c.lab_offset)


# effect sizes that matter for the synthetic designs of the tests and of
# validation/loop_synthetic.py (aspiration at 40–320 Pa, R_p 2 µm, 0.05 µm noise; for
# lambda_fmlp, indentation force curves at the three fMLP levels, 2 % noise): each makes
# the base model's χ²/dof several times the noise's
SYNTHETIC_SIZES = {"shear_b": 0.3, "dilation_K": 40.0, "film_rel": 10.0, "nucleus_rel": 9.0, "lambda_fmlp": 0.15,
                   "relaxation_time": 0.7, "cortex_rel": 30.0, "network_rel": 1.0}
# the effects that act only across fMLP levels: their synthetic data are indentation
# curves at the levels of Table 1 (:func:`synthetic_indentation`), not aspiration
LEVEL_EFFECTS = ("lambda_fmlp", "relaxation_time")


def level_name(fmlp: float) -> str:
    """The parameter name of the log modulus of the cells at fMLP concentration ``fmlp``."""
    return f"log_G_{fmlp:g}M"

LIBRARY_NAMES = tuple(c.name for c in LIBRARY)


def compatible(names) -> bool:
    """Whether the oracle can run the candidates ``names`` together, in this order (each at
    its step; a network with shear-thinning or a nucleus is not implemented), each after
    the effects it ``requires``."""
    from oracle.effects import components
    from oracle.units import ParameterError

    e = Effects()
    try:
        for k, n in enumerate(names):
            c = candidate(n)
            if not set(c.requires) <= set(names[:k]):
                return False
            e = c.effects(c.step, 1.0, 1.0, e)
        components(1.0, 1.0, 1.0, e, stress_ref=1.0, length_ref=1.0, area0=4.0 * math.pi)
    except ParameterError:
        return False
    return True


def lab_name(group: str) -> str:
    """The parameter name of laboratory group ``group``'s log viscosity factor."""
    return f"log_mu_lab_{group}"


def candidate(name: str) -> Candidate:
    for c in LIBRARY:
        if c.name == name:
            return c
    raise KeyError(f"unknown effect {name!r}; the library has {', '.join(c.name for c in LIBRARY)}")
