"""Shared fixtures and the order of the suite.

* ``coarse_transit``: one coarse Newtonian transit of the reference cell (R* = 0.75,
  a* = 2.19, γ* = 0.28; inviscid plasma), run once per test process and shared by the
  transit and plasma tests that read it.
* The FE tier runs first, then the slow tier, then the fast one: on two xdist workers the
  minutes-long FE tests then start early instead of ending the run alone on one worker.
  The order inside each tier is the files' own.
"""

import pytest


def pytest_collection_modifyitems(config, items):
    def tier(item):
        return 0 if item.get_closest_marker("fe") else 1 if item.get_closest_marker("slow") else 2

    items.sort(key=tier)  # stable: each tier keeps its collection order


@pytest.fixture(scope="session")
def coarse_transit():
    from oracle.experiments.transit import run_transit
    from oracle.units import TransitGroups

    return run_transit(TransitGroups(0.75, 2.19, 0.28), "coarse")
