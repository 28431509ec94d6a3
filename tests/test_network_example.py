"""The capillary-network example (examples/network_monte_carlo.py) on the shipped wide
surrogate: clipping to the box is flagged, and the whole-pass times respond to pressure
and stimulation as they must."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def net():
    spec = importlib.util.spec_from_file_location("network_mc", ROOT / "examples" / "network_monte_carlo.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    from surrogate.transit import TransitEmulator

    sur = TransitEmulator.load(ROOT / "data" / "transit_surrogate_wide.h5")
    levels = mod.posterior_levels(ROOT / "docs" / "validation" / "calibration_runs" / "real_paper" / "summary.json")
    return mod, sur, levels


def test_groups_are_clipped_to_the_box_and_flagged(net):
    mod, sur, _ = net
    G, dP, R, a = (np.array([200.0, 200.0]), np.array([20.0, 20.0]), np.array([2.8, 1.2]), np.array([10.0, 10.0]))
    X, clipped = mod.groups(sur, G, dP, R, a)
    assert list(clipped) == [False, True]  # R_min = 1.2 µm is R* = 0.3, below the box
    np.testing.assert_allclose(X[0], [10.0, 0.7, 2.5, 31e-6 / (20.0 * 2.8e-6)], rtol=1e-12)
    assert X[1, 1] == pytest.approx(sur.box_lo_[1])


def test_whole_pass_times_fall_with_pressure_and_rise_with_stimulation(net, monkeypatch):
    mod, sur, levels = net
    lv0, lv6 = levels[0.0], levels[1e-6]
    base = mod.simulate(sur, lv0, 1500, np.random.default_rng(1))
    ok = np.isfinite(base["T"])
    assert 0.0 < base["retained_share"] < 1.0 and 0.0 <= base["clipped_share"] < 0.5
    assert np.all(base["T"][ok] > 0) and np.all(base["T"][ok] >= 0.999 * base["rbc"][ok])
    stiff = mod.simulate(sur, lv6, 1500, np.random.default_rng(1))
    assert np.nanmedian(stiff["T"]) > 2.0 * np.nanmedian(base["T"])  # G and μ 7x: a much slower cell
    monkeypatch.setattr(mod, "DP_MEDIAN", 4.0 * mod.DP_MEDIAN)
    high = mod.simulate(sur, lv0, 1500, np.random.default_rng(1))
    assert np.nanmedian(high["T"]) < 0.5 * np.nanmedian(base["T"])
    assert high["retained_share"] < base["retained_share"]
    assert high["blocked_share"] < base["blocked_share"]
