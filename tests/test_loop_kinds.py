"""The row kinds the loop gained for measured data (entry threshold, recovery, transit time):
each oracle run against a closed form or a limit, and the file format round trip."""

import math

import numpy as np
import pytest

from inference.data import DataError
from inference.loop import Forward, Measurements, read_measurements
from oracle.effects import Effects
from oracle.experiments.aspiration import entry_threshold, threshold_pressure
from oracle.experiments.recovery import run_recovery
from oracle.experiments.transit import run_transit
from oracle.theory import decay_rate
from oracle.units import ParameterError, TransitGroups

pytestmark = pytest.mark.fe  # runs the FE oracle (the README's test tiers)

R, MU, GAMMA = 4.25e-6, 100.0, 27e-6


def _eps(aspect):
    """The P2 amplitude of a nearly spherical spheroid: AR = (1 + ε)/(1 − ε/2)."""
    return (aspect - 1.0) / (1.0 + aspect / 2.0)


def test_a_small_recovery_decays_at_the_l2_rate_of_a_viscous_drop():
    """A spheroid of aspect ratio 1.04 relaxes as the l = 2 mode, σ = (20/19) γ/(μR): the
    log amplitude's slope within 2 % at coarse (the scheme's own first-order error is ~1 %,
    docs/validation/drops.md), and the timed crossing within 3 % of ln(ε0/ε1)/σ."""
    r = run_recovery(R, 1.04, 1.01, MU, GAMMA, resolution="coarse")
    assert r.status == "ok" and r.volume_drift < 1e-6
    T = MU * R / GAMMA
    slope = -np.polyfit(r.t / T, np.log(_eps(r.aspect)), 1)[0]
    assert slope == pytest.approx(decay_rate(2), rel=0.02)
    assert r.t_recovery == pytest.approx(math.log(_eps(1.04) / _eps(1.01)) / decay_rate(2) * T, rel=0.03)
    # a liquid drop's time is μR/γ times a number: twice μ, twice the time, to round-off
    r2 = run_recovery(R, 1.04, 1.01, 2.0 * MU, GAMMA, resolution="coarse")
    assert r2.t_recovery == pytest.approx(2.0 * r.t_recovery, rel=1e-9)
    with pytest.raises(ParameterError, match="aspect_end"):
        run_recovery(R, 1.2, 1.3, MU, GAMMA)


def test_the_entry_threshold_of_the_fe_pipette():
    """The FE threshold (bisected between a held and an entering run) near the sharp-mouth
    static threshold and the Laplace estimate 2γ(1/R_p − 1/R_cell); proportional to γ
    (static: one search per geometry); a dilating tension raises the static threshold."""
    R_p = 2e-6
    fe = entry_threshold(R_p, R, GAMMA, resolution="coarse")
    sharp = threshold_pressure(R_p, R, GAMMA)
    laplace = 2.0 * GAMMA * (1.0 / R_p - 1.0 / R)
    assert sharp == pytest.approx(laplace, rel=0.02)
    assert fe == pytest.approx(sharp, rel=0.10)  # the oracle's mouth is rounded (edge 0.25 R_cell)
    assert entry_threshold(R_p, R, 2.0 * GAMMA, resolution="coarse") == pytest.approx(2.0 * fe, rel=1e-12)
    k = [threshold_pressure(R_p, R, GAMMA, Effects(dilation_K=K)) for K in (0.0, 5.0, 20.0)]
    assert k[0] < k[1] < k[2]
    with pytest.raises(ParameterError, match="narrower"):
        threshold_pressure(5e-6, R, GAMMA)


def test_transit_takes_effects_through_the_components():
    """Null effects are the paper's cell; a vanishing dilation builds the cell through
    oracle.effects.components and gives the same transit (1e-9); a lubrication film with
    the viscous plasma (which resolves the gap) is refused."""
    g = TransitGroups(0.8, 5.0, 0.1)
    a = run_transit(g, resolution="coarse", keep_histories=False)
    b = run_transit(g, resolution="coarse", keep_histories=False, effects=Effects(dilation_K=1e-12))
    assert a.status == b.status == "passed"
    assert b.T_star == pytest.approx(a.T_star, rel=1e-9)
    with pytest.raises(ParameterError, match="lubrication film"):
        run_transit(g, resolution="coarse", plasma="viscous", effects=Effects(film=1e5))


def _rows():
    return dict(kind=["threshold_dP", "recovery_s", "transit_s"], dP=[np.nan, np.nan, 50.0], R_p=[2e-6, np.nan, np.nan],
                R_cell=[R] * 3, t=[np.nan] * 3, value=[15.0, 20.0, 2.0], sigma=[1.5, 2.0, 0.2], role=["fit"] * 3,
                source=["s"] * 3, aspect0=[np.nan, 1.5, np.nan], aspect_end=[np.nan, 1.1, np.nan],
                R_min=[np.nan, np.nan, 2.5e-6], a=[np.nan, np.nan, 40e-6], R_cap=[np.nan, np.nan, 5.3e-6])


def test_new_kinds_round_trip_and_bad_rows_are_refused(tmp_path):
    d = Measurements.from_rows(_rows())
    p = tmp_path / "joint.csv"
    d.write(p)
    back = read_measurements(p)
    assert list(back.kind) == list(d.kind)
    assert back.aspect0[1] == 1.5 and back.R_min[2] == pytest.approx(2.5e-6) and back.R_cap[2] == pytest.approx(5.3e-6)
    assert np.all(back.log_scale)
    text = p.read_text()
    bad = tmp_path / "bad.csv"
    bad.write_text(text.replace("recovery_s,nan,nan,4.25,nan,20,2,fit,s,0,1.5,1.1",
                                "recovery_s,nan,nan,4.25,nan,20,2,fit,s,0,1.1,1.5"))
    with pytest.raises(DataError, match="aspect_end < aspect0"):
        read_measurements(bad)
    bad.write_text(text.replace("2.5,40,5.3", "5,40,5.3"))
    with pytest.raises(DataError, match="R_min < R_cell"):
        read_measurements(bad)
    lines = text.splitlines()
    bad.write_text("\n".join([lines[0].replace(",R_min_um,a_um,R_cap_um", "")] +
                             [",".join(ln.split(",")[:-3]) for ln in lines[1:]]) + "\n")
    with pytest.raises(DataError, match="column R_min_um"):
        read_measurements(bad)


def test_the_forward_model_predicts_every_kind_and_scales_the_drop():
    """One row of each new kind predicted by FE runs (coarse); a liquid drop's times scale
    with μ without new runs, its threshold does not move with μ."""
    d = Measurements.from_rows(_rows())
    fw = Forward(d, (), resolution="coarse")
    x = np.array([math.log(MU), math.log(GAMMA)])
    p1 = fw.predict(x)
    n = fw.n_fe
    assert np.all(np.isfinite(p1)) and n == 3
    p2 = fw.predict(x + np.array([math.log(2.0), 0.0]))
    assert fw.n_fe == n  # the drop's μ is a time scale
    assert p2[0] == p1[0] and p2[1] == pytest.approx(2.0 * p1[1]) and p2[2] == pytest.approx(2.0 * p1[2])


def test_a_recovery_read_as_tension_over_viscosity():
    """A recovery_Tmu row is what a Newtonian-drop analysis of the recovery reports: for a
    constant-tension liquid drop it is γ/μ (to round-off) whatever the window (the window
    sets the time, not the ratio); a shear-thinning cell (b = 0.3, μ at 1/s) recovers at
    low rates, where it is more viscous: its ratio reads lower and its time longer (coarse:
    0.040 against 0.27 µm/s, 86 against 16 s)."""
    rows = dict(kind=["recovery_Tmu", "recovery_Tmu", "recovery_s"], dP=[np.nan] * 3, R_p=[np.nan] * 3,
                R_cell=[R] * 3, t=[np.nan] * 3, value=[0.3, 0.3, 15.0], sigma=[0.075, 0.075, 3.0],
                role=["fit"] * 3, source=["s"] * 3, aspect0=[1.3, 1.6, 1.6], aspect_end=[1.05, 1.2, 1.2])
    d = Measurements.from_rows(rows)
    fw = Forward(d, (), resolution="coarse")
    p = fw.predict(np.array([math.log(MU), math.log(GAMMA)]))
    assert p[0] == pytest.approx(GAMMA / MU * 1e6, rel=1e-9) and p[1] == pytest.approx(GAMMA / MU * 1e6, rel=1e-9)
    thin = Forward(d, ("shear_b",), resolution="coarse")
    q = thin.predict(np.array([math.log(MU), math.log(GAMMA), 0.3]))
    assert q[0] < 0.8 * GAMMA / MU * 1e6 and q[2] > 1.25 * p[2]


def test_runs_on_workers_give_the_same_predictions():
    """Forward(workers=2) makes the missing runs of a point in worker processes (spawned):
    the predictions are the in-process ones to the bit, and every run is counted once."""
    from inference.loop import synthetic_aspiration

    d = synthetic_aspiration(mu=MU, resolution="coarse", pressures=(60.0, 240.0), n_times=3, seed=1)
    x = np.array([math.log(MU), math.log(GAMMA), 0.2])
    one = Forward(d, ("shear_b",), resolution="coarse")
    two = Forward(d, ("shear_b",), resolution="coarse", workers=2)
    a, b = one.predict(x), two.predict(x)
    assert np.array_equal(a, b) and one.n_fe == two.n_fe == 2
    assert np.array_equal(two.predict(x), b) and two.n_fe == 2  # from the cache


def test_a_newtonian_cells_stiffness_row_is_its_viscous_and_tension_resistance():
    """A liquid-drop cell (G = ∞) has an indentation stiffness: the viscous drag of the
    stroke plus the tension's (the oracle's Newtonian indentation). Between μ = 30 and
    100 Pa·s (γ fixed) it rises less than in proportion to μ, the tension's share being
    μ-free; the loop predicts the row (no refusal of a liquid drop)."""
    d = Measurements(np.array(["stiffness"]), np.array([np.nan]), np.array([np.nan]), np.array([4e-6]),
                     np.array([np.nan]), np.array([0.54]), np.array([0.054]), np.array(["fit"]), ["test"])
    fwd = Forward(d, (), G=math.inf, resolution="coarse", indent_resolution="coarse", indent_steps=100)
    k30, k100 = (float(fwd.predict(np.array([math.log(mu), math.log(GAMMA)]))[0]) for mu in (30.0, 100.0))
    assert 0.3 < k30 < 1.0  # nN/um: the measured 0.54 is of this order for μ ~ 30 Pa·s
    assert 1.5 * k30 < k100 < 100.0 / 30.0 * k30
