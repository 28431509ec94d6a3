"""The shipped data sets and fitted emulators under data/: sizes, provenance, and the
physics the transit surrogate must respect on a random sample of its box."""

import warnings
from pathlib import Path

import numpy as np
import pytest

from oracle.store import SampleStore

DATA = Path(__file__).resolve().parents[1] / "data"
SIZES = {"transit_train.h5": 300, "transit_test.h5": 60, "indent_train.h5": 80, "indent_test.h5": 20}


@pytest.mark.parametrize("name,n", sorted(SIZES.items()))
def test_shipped_stores_have_their_sizes_and_provenance(name, n):
    with SampleStore(DATA / name) as st:
        assert len(st) >= n
        prov = st.provenance
        exp = "indent" if name.startswith("indent") else "transit"
        tab = st.table(exp)
    for key in ("oracle_version", "commit", "resolution", "date", "design"):
        assert prov.get(key), key
    assert prov["resolution"] == "default"
    # made by the oracle's default law (0.5.0: corotational), so the surrogate and the
    # emulator trained on them answer for the oracle users run
    from oracle.materials import DEFAULT_RATE

    with SampleStore(DATA / name) as st:
        rates = {r.settings.get("objective_rate", "upper") for r in st.records()}
    assert rates == {DEFAULT_RATE}, rates
    # failed runs are kept with their reasons, never dropped
    failed = tab["status"] == "failed"
    assert all(r for r in tab["reason"][failed])
    if exp == "transit":
        assert np.any(tab["in.inv_G_star"] == 0) and tab["in.inv_G_star"].max() > 0.45
        assert tab["in.a_star"].min() < 1.5 and tab["in.a_star"].max() > 40


@pytest.fixture(scope="module")
def shipped():
    from surrogate.transit import TransitEmulator

    return TransitEmulator.load(DATA / "transit_surrogate.h5")


def test_shipped_surrogate_respects_the_physics(shipped):
    """T* falls with a* and with R*, rises with γ* and with G*, wherever the classifier is
    confident the cell creeps (random sample of the box, 2 % steps)."""
    rng = np.random.default_rng(123)
    X = shipped.groups_from_unit(rng.random((2000, 4)))
    X = X[shipped.predict_proba(X)[:, 2] > 0.95][:300]
    assert len(X) > 100
    base = shipped.predict_log(X)
    for col, sign in ((2, -1), (1, -1), (3, +1)):
        Y = X.copy()
        Y[:, col] *= 1.02
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            d = shipped.predict_log(Y) - base
        assert np.mean(sign * d > 0) >= 0.98, col
    finite = np.isfinite(X[:, 0])
    Y = X[finite].copy()
    Y[:, 0] *= 1.05
    d = shipped.predict_log(Y) - base[finite]
    assert np.mean(d > 0) >= 0.98


def test_shipped_surrogate_loads_with_provenance_and_fast_path(shipped):
    assert shipped.provenance_["stores"][0].endswith("transit_train.h5")
    X = np.array([[8.0, 0.7, 5.0, 0.3], [np.inf, 0.6, 20.0, 0.2]])
    m, s = shipped.table_.predict_log(X, True)
    me, se = shipped.predict_log(X, True)
    np.testing.assert_allclose(m, me, atol=5e-3)


def test_shipped_indent_emulator_reproduces_table1_scale():
    """At the paper's Table 1 parameters the emulated stiffness is within 3 % of the
    paper's (the oracle itself is within 1.2 %, indent_table1.md)."""
    from surrogate.indent import IndentEmulator

    em = IndentEmulator.load(DATA / "indent_emulator.h5")
    G = np.array([185.0, 625.0, 1350.0])
    x = np.stack([np.full(3, (1 / 6) * 5.1 / 4), 31e-6 / (G * 4e-6)], -1)
    k = em.predict_stiffness(x) * G * 4e-6 * 1e3  # nN/um
    np.testing.assert_allclose(k, [0.540, 1.65, 3.48], rtol=0.03)
