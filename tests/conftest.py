"""Shared fixtures and the order of the suite.

* ``coarse_transit``: one coarse Newtonian transit of the reference cell (R* = 0.75,
  a* = 2.19, γ* = 0.28; inviscid plasma), run once per test process and shared by the
  transit and plasma tests that read it.
* Order: the tests marked ``minutes(m)`` first, longest first, then the rest of the FE
  tier, the slow tier and the fast one (each tier in its files' own order).
* Dispatch: under xdist each worker holds at most two queued tests
  (``--maxschedchunk 1`` unless given), so the short tests fill in behind the long ones
  on whichever worker is free instead of being fixed to one worker at the start; on two
  workers this is close to longest-first list scheduling and both workers end together
  (``python -m benchmarks.suite`` measures the wall time).
"""

import pytest


def pytest_configure(config):
    if hasattr(config.option, "maxschedchunk") and config.option.maxschedchunk is None:
        config.option.maxschedchunk = 1


def pytest_collection_modifyitems(config, items):
    def key(item):
        m = item.get_closest_marker("minutes")
        if m is not None:
            return (0, -float(m.args[0]))
        return (1 if item.get_closest_marker("fe") else 2 if item.get_closest_marker("slow") else 3, 0.0)

    items.sort(key=key)  # stable: each tier keeps its collection order


@pytest.fixture(scope="session")
def coarse_transit():
    from oracle.experiments.transit import run_transit
    from oracle.units import TransitGroups

    return run_transit(TransitGroups(0.75, 2.19, 0.28), "coarse")
