"""The protocol every bulk law of the cell interior meets (``oracle.materials``): the
flags by which the solver chooses its paths, with their defaults."""

from __future__ import annotations

from typing import Protocol, runtime_checkable


@runtime_checkable
class Material(Protocol):
    """What the solver asks of a bulk law. The flags say which of the solver's paths the
    law needs: ``has_history`` (a stress carried from step to step: prestress and
    update), ``rate_dependent`` (viscosity from the step's own rate: Picard iterations),
    ``phase_dependent`` (properties per material phase), ``stress_dependent`` (a rate
    from the old stress); ``stress_width`` is the number of stored stress components
    per point."""

    has_history: bool
    rate_dependent: bool
    phase_dependent: bool
    stress_dependent: bool
    stress_width: int

    def scaled(self, mu_ref: float) -> "Material": ...


class BulkLaw:
    """Defaults of the :class:`Material` flags: a law without history, rate, phase or
    stress dependence, storing four stress components. Every bulk law derives from it
    and overrides the flags it needs."""

    has_history = False
    rate_dependent = False
    phase_dependent = False
    stress_dependent = False
    stress_width = 4
