"""The campaign's view of an experiment: what a sampling campaign needs to design, key,
run and record one of its runs. Each experiment module that campaigns can run exposes one
:class:`CampaignExperiment` as ``CAMPAIGN`` (``oracle.experiments.transit``,
``oracle.experiments.indent``); ``oracle.campaign`` dispatches on it.

This module stays light (no FE imports): the design boxes are read by the command line
before any FE module loads."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

# design box of the shipped transit data sets (name -> (lo, hi); ``log_`` names sampled in log)
TRANSIT_BOX = {
    "inv_G_star": (0.0, 0.5),
    "R_star": (0.5, 0.8),
    "log_a_star": (math.log(1.0), math.log(50.0)),
    "gamma_star": (0.05, 0.7),
}

# design box of the shipped indentation data sets: Table 1 has λV/R = 0.2125 and
# γ/(GR) = 0.0057-0.042; the box spans a decade or more on each side of both
INDENT_BOX = {
    "log_lam_V_over_R": (math.log(0.02), math.log(3.0)),
    "log_gamma_over_GR": (math.log(0.002), math.log(0.2)),
}

CAMPAIGN_EXPERIMENTS = ("transit", "indent")


@dataclass(frozen=True)
class CampaignExperiment:
    """One experiment as a campaign runs it. A design point is a dict of the
    experiment's dimensionless groups (``columns``, plus an optional
    ``objective_rate``).

    - ``box``: the default design box;
    - ``columns``: the groups a CSV design must give (``read_point`` turns a CSV row of
      strings into a point; raises ValueError or ZeroDivisionError on a bad number);
    - ``inputs(point)``: the run record's inputs (groups and SI realisation); raises
      ``ParameterError`` for a point outside the experiment's domain;
    - ``settings(point, resolution)``: the run record's settings (they and the inputs
      make the store key);
    - ``run(point, resolution)``: run it and return its ``RunRecord`` (may raise: the
      campaign records the failure with :meth:`failed_record`)."""

    name: str
    box: dict
    columns: tuple
    read_point: Callable[[dict], dict]
    inputs: Callable[[dict], dict]
    settings: Callable[[dict, str], dict]
    run: Callable[[dict, str], object]

    def record(self, point: dict, resolution: str, status, reason: str, wall_s: float = 0.0):
        """A result-less record of ``point`` (status ``failed``, ...) with the inputs and
        settings, and so the key, the run would have had."""
        from .. import __version__
        from ..records import RunRecord

        return RunRecord(experiment=self.name, inputs=self.inputs(point), outputs={}, histories={}, status=status,
                         reason=" ".join(str(reason).split()), oracle_version=__version__,
                         settings=self.settings(point, resolution), wall_s=float(wall_s))

    def failed_record(self, point: dict, resolution: str, reason: str, wall_s: float = 0.0):
        from ..status import Status

        return self.record(point, resolution, Status.FAILED, reason, wall_s)

    def run_recorded(self, point: dict, resolution: str):
        """:meth:`run`, with any exception turned into a ``failed`` record that keeps its
        reason (a campaign never drops a run)."""
        t0 = time.perf_counter()
        try:
            return self.run(point, resolution)
        except Exception as exc:
            return self.failed_record(point, resolution, f"{type(exc).__name__}: {exc}", time.perf_counter() - t0)


def objective_rate(point: dict) -> str:
    """The point's objective rate of the Maxwell stress (default the oracle's)."""
    from ..materials import DEFAULT_RATE, check_rate

    return check_rate(point.get("objective_rate", DEFAULT_RATE))


def campaign_experiment(name: str) -> CampaignExperiment:
    """The ``CAMPAIGN`` of experiment ``name`` (imports its module); KeyError if campaigns
    cannot run it."""
    import importlib

    if name not in CAMPAIGN_EXPERIMENTS:
        raise KeyError(name)
    return importlib.import_module(f"{__package__}.{name}").CAMPAIGN
