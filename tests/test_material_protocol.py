"""Every bulk law meets the solver's Material protocol; anything else is refused."""

import math

import pytest

from oracle.materials import BulkLaw, Compound, ConstantTension, Material, Maxwell, Network, Newtonian, ShearThinning
from oracle.solver import CellSolver


LAWS = [Newtonian(1.0), Maxwell(1.0, 6.0), ShearThinning(1.0, math.inf, 0.3, 1.0),
        Compound(1.0, math.inf, 0.5, 10.0, math.inf)]


@pytest.mark.parametrize("law", LAWS, ids=lambda m: type(m).__name__)
def test_every_bulk_law_is_a_material(law):
    assert isinstance(law, Material) and isinstance(law, BulkLaw)
    assert law.has_history == (type(law) is not Newtonian)
    assert law.stress_width == 4
    assert law.rate_dependent == (type(law) is ShearThinning)
    assert law.phase_dependent == (type(law) is Compound)


def test_the_network_stores_both_branches():
    assert Network.stress_width == 8 and Network.stress_dependent and Network.has_history


def test_the_solver_refuses_an_object_that_is_not_a_law():
    class NotALaw:
        mu = 1.0

    with pytest.raises(TypeError, match="not a bulk law"):
        CellSolver(NotALaw(), ConstantTension(0.1))
