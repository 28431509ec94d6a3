"""The closed loop (issue 7) on data with an undeclared effect, on base-model data, and on
data with an effect outside the library. Coarse and small: the data are made at the
resolution the loop fits with (validation/loop_synthetic.py makes them finer and repeats
every effect and the control many times)."""

import math
from dataclasses import dataclass, field, replace

import numpy as np
import pytest
from scipy import stats

from inference.data import DataError
from inference.loop.forward import EMULATED_EFFECTS
from inference.loop import (LAB_EFFECTS, LEVEL_EFFECTS, LIBRARY, SYNTHETIC_SIZES, TABLE1_LEVELS, Forward, candidate, default_prior,
                            fit, read_measurements, run_loop, synthetic_aspiration, synthetic_indentation)
from oracle.effects import Effects
from oracle.materials import ShearThinning

pytestmark = pytest.mark.fe  # runs the FE oracle (the README's test tiers)

SIZES = SYNTHETIC_SIZES  # sizes that matter (base χ²/dof several times the noise's)
MU, R_CELL = 100.0, 4.25e-6
# frames per aspiration curve (free: one FE run gives the whole curve). With 16 the fitted
# rows have 61 degrees of freedom after a refit, so a correct model exceeds χ²/dof = 1.5 by
# noise alone in 0.7 % of draws (with 6 frames, 21 dof, in 6.6 %: the test was flaky)
N_T = 16


def _effects(name, value):
    return candidate(name).effects(value, MU, R_CELL, Effects())


@pytest.mark.minutes(3.5)
def test_the_loop_names_a_random_undeclared_effect_and_recovers_it():
    rng = np.random.default_rng()  # a different effect each run, as the issue asks
    # (the effects that act across fMLP levels need indentation data at several levels:
    # test_the_loop_traces_a_relaxation_time_rising_with_fmlp)
    name = str(rng.choice([c.name for c in LIBRARY if c.name not in LEVEL_EFFECTS + LAB_EFFECTS]))
    truth = SIZES[name]
    seed = int(rng.integers(1 << 30))
    case = f"{name} = {truth}, noise seed {seed}"  # in every message: a failure can be rerun
    data = synthetic_aspiration(mu=MU, effects=_effects(name, truth), resolution="coarse", heldout=(240.0,), n_times=N_T,
                                seed=seed)
    rep = run_loop(data, resolution="coarse", profile=False)
    assert rep["misfit"]["flagged"], case
    if rep["chosen"] != name:
        # allowed only where the loop itself says that these data cannot tell the truth
        # from the effect it chose (a film and a viscous nucleus both slow the late entry:
        # validation/loop_synthetic.py measured nucleus data chosen as film, ΔAIC 5.4 ± 5.4)
        close = [r["effect"] for r in rep.get("rivals", []) if not r["distinguished"]]
        assert name in close and "do not tell them apart" in rep["verdict"], (case, rep["verdict"])
        return
    assert rep["candidates"][0]["effect"] == name, case
    after = rep["after"]
    assert after["chi2_dof"] <= 1.5, case
    assert after["errors_heldout"]["chi2"] < rep["base"]["errors_heldout"]["chi2"], case
    # recovered: the truth lies inside the refit's 99.9 % profile-likelihood interval, i.e.
    # the fit with the effect held at the truth (every other parameter refitted) is within
    # χ²₁(0.999) = 10.83 of the refit. A correct 95 % interval misses the truth in 5 % of
    # noise draws, so a test on one random draw asserts 99.9 % (a miss in 0.1 % of draws);
    # the 95 % coverage over repeated draws, and the profile walk itself (run_loop's
    # profile=True), are measured by validation/loop_synthetic.py. One conditional fit
    # here instead of the walk's 4 to 8 keeps CI inside its budget.
    # (CI once drew b: 0.3 [0.3014, 0.3230] at 95 %, noise seed 348135102.)
    fe = Forward(data, (name,), G=math.inf, resolution="coarse")
    x0 = [truth if n == name else v for n, v in after["x"].items()]
    g = fit(fe, default_prior(), x0=x0, fixed={name: truth}, max_iter=12, xtol=1e-4, ftol=1e-6)
    rise = g.chi2 + g.prior_chi2 - (after["chi2"] + after["prior_chi2"])
    assert rise < stats.chi2.ppf(0.999, 1), (case, after["params"][name], rise)


def test_base_model_data_give_no_misfit_and_no_effect():
    data = synthetic_aspiration(mu=MU, resolution="coarse", heldout=(240.0,), n_times=N_T, seed=11)
    rep = run_loop(data, resolution="coarse")
    assert not rep["misfit"]["flagged"]
    assert rep["chosen"] is None and rep["refits"] == []
    assert rep["base"]["params"]["mu"]["lo95"] <= MU <= rep["base"]["params"]["mu"]["hi95"]


class _Thickening(ShearThinning):
    """Shear-thickening cytoplasm (b < 0): not in the library, whose shear effect thins."""

    def __post_init__(self):
        pass


@pytest.mark.minutes(1.5)
def test_an_effect_outside_the_library_is_reported_as_unexplained():
    # three fitted pressures (the lowest, the highest, one between) show the thickening: base
    # χ²/dof 16.9, the best single refit (film) 16.7, seed 5
    data = synthetic_aspiration(mu=MU, resolution="coarse", pressures=(40.0, 160.0, 320.0), heldout=(240.0,),
                                n_times=N_T, seed=5, label="thickening",
                                material=lambda mu, dP: _Thickening(1.0, math.inf, -0.3, mu / dP))
    # the candidates nearest a thickening cytoplasm: its mirror (shear-thinning) and the two
    # that slow the entry (a dissipative cortex, a lubrication film); one refit (the leading
    # candidate's) is enough to show that none explains it, one effect at a time (the pair
    # step's three pair refits are left to the validation). The whole library on such data,
    # with pairs, is validation/loop_synthetic.py's out-of-library case.
    lib = tuple(candidate(n) for n in ("shear_b", "cortex_rel", "film_rel"))
    rep = run_loop(data, resolution="coarse", library=lib, max_refits=1, max_effects=1)
    assert rep["misfit"]["flagged"]
    assert rep["chosen"] is None
    assert "no candidate" in rep["verdict"]


def test_loop_data_files_are_checked(tmp_path):
    good = synthetic_aspiration(mu=MU, resolution="coarse", pressures=(100.0,), n_times=3, seed=1)
    p = tmp_path / "d.csv"
    good.write(p)
    back = read_measurements(p)
    assert len(back) == 3 and np.allclose(back.value, good.value, rtol=1e-5)
    assert back.notes and "SYNTHETIC" in back.notes[0]
    text = p.read_text().replace(",fit,", ",train,", 1)
    (tmp_path / "bad.csv").write_text(text)
    with pytest.raises(DataError, match="role must be fit or heldout"):
        read_measurements(tmp_path / "bad.csv")
    (tmp_path / "kind.csv").write_text(p.read_text().replace("\nLp,", "\nLq,", 1))
    with pytest.raises(DataError, match="kind must be one of"):
        read_measurements(tmp_path / "kind.csv")


def test_transit_loop_refuses_bad_input_cleanly(tmp_path, capsys):
    from transit.cli import main

    assert main(["loop", "--data", str(tmp_path / "missing.csv"), "--out", str(tmp_path / "o")]) == 2
    assert "cannot read" in capsys.readouterr().err
    good = synthetic_aspiration(mu=MU, resolution="coarse", pressures=(100.0,), n_times=3, seed=1)
    good.write(tmp_path / "d.csv")
    assert main(["loop", "--data", str(tmp_path / "d.csv"), "--out", str(tmp_path / "o"), "--G", "soft"]) == 2
    assert "--G must be" in capsys.readouterr().err
    assert main(["loop", "--data", str(tmp_path / "d.csv"), "--out", str(tmp_path / "o"), "--resolution", "default",
                 "--discretisation", "default"]) == 2
    assert "--discretisation must be finer" in capsys.readouterr().err
    assert main(["loop", "--data", str(tmp_path / "d.csv"), "--out", str(tmp_path / "o"), "--carry", "correct"]) == 2
    assert "--carry needs --discretisation" in capsys.readouterr().err
    assert main(["loop", "--data", str(tmp_path / "d.csv"), "--out", str(tmp_path / "o"), "--emulator", "x.h5"]) == 2
    assert "--emulator needs --indent-model emulator" in capsys.readouterr().err
    assert main(["loop", "--data", str(tmp_path / "d.csv"), "--out", str(tmp_path / "o"), "--indent-model", "emulator",
                 "--emulator", str(tmp_path / "missing.h5")]) == 2
    assert "--emulator" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # nothing written


class _LinearForward:
    """A forward model linear in its parameters, L = log_mu + shear_b t: its profile
    likelihood is exactly quadratic, so the profile interval must equal the Laplace one."""

    names = ["log_mu", "shear_b"]
    n_fe = 0

    def __init__(self, data):
        self.data = data

    def predict(self, x, data=None):
        d = self.data if data is None else data
        return x[0] + x[1] * d.t


def test_profile_interval_of_a_linear_model_is_the_laplace_interval():
    from inference.loop import Measurements, default_prior, fit, profile_interval

    rng = np.random.default_rng(4)
    t = np.linspace(0.0, 1.0, 30)
    y = 2.0 + 0.3 * t + rng.normal(0.0, 0.05, t.size)
    n = t.size
    d = Measurements(np.array(["Lp"] * n), np.full(n, 100.0), np.full(n, 2e-6), np.full(n, 4e-6), t, y,
                     np.full(n, 0.05), np.array(["fit"] * n))
    fwd = _LinearForward(d)
    prior = default_prior()
    f = fit(fwd, prior, x0=np.array([1.5, 0.1]))
    m, lo, hi, sd = f.interval("shear_b")
    pr = profile_interval(fwd, prior, f, "shear_b", extra_levels=(0.999,))
    assert not (pr["lo_at_bound"] or pr["hi_at_bound"] or pr["better_fit"])
    assert pr["lo"] == pytest.approx(lo, abs=0.02 * sd) and pr["hi"] == pytest.approx(hi, abs=0.02 * sd)
    # the 99.9 % interval, read off the same walk, is the Laplace one at z = 3.29
    wide = pr["levels"]["0.999"]
    z = 3.2905
    assert wide["lo"] == pytest.approx(m - z * sd, abs=0.03 * sd) and wide["hi"] == pytest.approx(m + z * sd, abs=0.03 * sd)
    assert pr["levels"]["0.95"]["lo"] == pr["lo"]
    # held at a value, the conditional fit keeps it and re-fits the other parameter
    g = fit(fwd, prior, x0=f.x, fixed={"shear_b": 0.5})
    assert g.x[1] == 0.5 and g.cov[1, 1] == 0.0 and g.chi2 > f.chi2
    with pytest.raises(ValueError, match="cannot fix"):
        fit(fwd, prior, fixed={"log_G": 1.0})


def test_discretisation_error_joins_the_variance():
    """run_loop(discretisation=...): the base fit recomputed at a finer resolution; the
    difference is added to each row's variance, so χ² can only fall, and the report says
    by how much (data from the coarse oracle, so the coarse fit is exact up to noise)."""
    data = synthetic_aspiration(mu=MU, resolution="coarse", pressures=(200.0,), n_times=6, seed=3)
    # no candidates: the base fit and its test only
    plain = run_loop(data, resolution="coarse", library=(), profile=False)
    rep = run_loop(data, resolution="coarse", discretisation="default", library=(), profile=False)
    d = rep["discretisation"]
    assert d["resolution"] == "default" and d["n_fe"] >= 1
    assert 0.0 < d["rms_delta_over_sigma"] <= d["max_delta_over_sigma"]
    assert len(d["delta"]) == len(data) and min(d["delta"]) >= 0.0
    assert rep["base"]["chi2"] <= plain["base"]["chi2"] + 1e-6
    assert plain["discretisation"] is None


@dataclass
class _ShiftedForward:
    """Linear in its parameters; its "fine" resolution predicts 0.1 more everywhere (a
    discretisation error that a shift of log_mu absorbs exactly)."""

    data: object
    resolution: str = "coarse"
    n_fe: int = 0
    _cache: dict = field(default_factory=dict)
    names = ["log_mu", "shear_b"]

    def at_resolution(self, resolution):
        return replace(self, resolution=resolution, n_fe=0, _cache={})

    def predict(self, x, data=None):
        d = self.data if data is None else data
        return x[0] + x[1] * d.t + (0.1 if self.resolution == "fine" else 0.0)


def test_a_refit_carried_to_the_finer_resolution_by_one_gauss_newton_step():
    from inference.loop import Measurements, _at_resolution, default_prior, fit

    rng = np.random.default_rng(8)
    t = np.linspace(0.0, 1.0, 30)
    n = t.size
    d = Measurements(np.array(["Lp"] * n), np.full(n, 100.0), np.full(n, 2e-6), np.full(n, 4e-6), t,
                     2.0 + 0.3 * t + rng.normal(0.0, 0.05, n), np.full(n, 0.05), np.array(["fit"] * n))
    fe = _ShiftedForward(d)
    prior = default_prior()
    f = fit(fe, prior, x0=np.array([1.5, 0.1]))
    a = _at_resolution(fe, f, prior, "fine")
    # at the refit's parameters the fine model is 0.1 (2 σ) off on every row; one step
    # of the linear model removes it exactly
    assert a["chi2_at_refit"] > f.chi2 + 100 and a["stepped"]
    assert a["chi2"] == pytest.approx(f.chi2, rel=1e-6) and a["x"][0] == pytest.approx(f.x[0] - 0.1, abs=1e-9)


class _DampedForward(Forward):
    """L = log_mu + shear_b t; the "fine" resolution adds 0.1 everywhere and 25 % to the
    effect's slope (a coarse mesh that both offsets the level and damps the effect)."""

    def _predict(self, x, d):
        fine = self.resolution == "fine"
        return x[0] + x[2] * d.t * (1.25 if fine else 1.0) + (0.1 if fine else 0.0)


def test_a_correction_to_the_finer_resolution_removes_its_offset_and_its_bias_at_first_order():
    from inference.loop import Measurements

    rng = np.random.default_rng(9)
    t = np.linspace(0.0, 1.0, 40)
    n = t.size
    truth = 0.3
    d = Measurements(np.array(["Lp"] * n), np.full(n, 100.0), np.full(n, 2e-6), np.full(n, 4e-6), t,
                     2.1 + 1.25 * truth * t + rng.normal(0.0, 0.02, n), np.full(n, 0.02), np.array(["fit"] * n))
    fe = _DampedForward(d, ("shear_b",))
    prior = default_prior()
    f = fit(fe, prior, x0=np.array([2.0, math.log(27e-6), 0.1]))
    fc = fe.with_correction(f.x, "fine")
    g = fit(fc, prior, x0=f.x)
    # the corrected model equals the fine one at the refit, row by row
    assert np.allclose(fc.predict(f.x), fe.at_resolution("fine").predict(f.x), atol=1e-12)
    # the coarse refit reads the fine slope as a larger effect (0.375); one correction
    # leaves a fifth of that bias (the slopes' ratio, 0.25 / 1.25) and the level's none
    assert f.x[2] == pytest.approx(1.25 * truth, abs=0.02)
    assert abs(g.x[2] - truth) == pytest.approx(0.2 * abs(f.x[2] - truth), abs=0.01)
    assert g.x[0] == pytest.approx(2.0, abs=0.02)
    # the first-order correction also carries the fine slope: its fit is the fine model's
    # fit (here linear, so at once; re-taking it at that fit leaves it where it is)
    f1 = fe.with_correction(f.x, "fine", prior=prior)
    assert np.allclose(f1.predict(f.x + 0.3), fe.at_resolution("fine").predict(f.x + 0.3), atol=1e-9)
    g1 = fit(f1, prior, x0=f.x)
    ref = fit(fe.at_resolution("fine"), prior, x0=f.x)
    assert g1.x[2] == pytest.approx(ref.x[2], abs=1e-4) and abs(g1.x[2] - truth) < 0.02
    g2 = fit(fe.with_correction(g1.x, "fine", prior=prior), prior, x0=g1.x)
    assert g2.x[2] == pytest.approx(g1.x[2], abs=1e-4)
    # a row the correction does not cover is refused, not silently left uncorrected
    other = Measurements(np.array(["Lp"]), np.array([100.0]), np.array([2e-6]), np.array([4e-6]), np.array([2.0]),
                         np.array([1.0]), np.array([0.02]), np.array(["fit"]))
    with pytest.raises(ValueError, match="no correction"):
        fc.predict(g.x, other)


def _damped_predict(self, x, d):
    """Forward._predict of a linear stand-in for the oracle: L = log_mu + shear_b t; the
    default resolution adds 0.005 everywhere and 25 % to the effect's slope."""
    p = dict(zip(self.names, x))
    fine = self.resolution == "default"
    return p["log_mu"] + p.get("shear_b", 0.0) * d.t * (1.25 if fine else 1.0) + (0.005 if fine else 0.0)


@pytest.mark.parametrize("mode", ["refit", "correct"])
def test_the_loop_carries_the_chosen_refit_to_the_finer_models_fit(monkeypatch, mode):
    """run_loop(discretisation=...) on the linear stand-in: the coarse refit reads the
    finer resolution's steeper effect as 1.25 × the truth; refitted at the finer
    resolution, or walked there on first-order corrected models, the chosen effect is the
    fine model's own fit."""
    from inference.loop import Measurements

    monkeypatch.setattr(Forward, "_predict", _damped_predict)
    rng = np.random.default_rng(11)
    t = np.tile(np.linspace(0.0, 1.0, 20), 2)
    n = t.size
    truth = 0.3
    role = np.array(["fit"] * 20 + ["heldout"] * 20)
    d = Measurements(np.array(["Lp"] * n), np.full(n, 100.0), np.full(n, 2e-6), np.full(n, 4e-6), t,
                     2.1 + 1.25 * truth * t + 0.005 + rng.normal(0.0, 0.02, n), np.full(n, 0.02), role)
    rep = run_loop(d, resolution="coarse", discretisation="default", library=(candidate("shear_b"),), profile=False,
                   carry_mode=mode)
    assert rep["misfit"]["flagged"] and rep["chosen"] == "shear_b"
    a = rep["after"]
    assert a["corrected_to"] == "default" and a["carry"] == mode
    assert a["uncorrected"]["params"]["median"] == pytest.approx(1.25 * truth, abs=0.03)
    # the fine model's own fit of the fitted rows, as the reference
    fine = Forward(d, ("shear_b",), resolution="default")
    ref = fit(fine, default_prior(), x0=np.array([2.1, math.log(27e-6), truth]))
    assert a["params"]["shear_b"]["median"] == pytest.approx(ref.x[2], abs=2e-3)
    assert abs(a["params"]["shear_b"]["median"] - truth) < 0.03
    if mode == "correct":
        # the trust region (2 refit sds at first) takes the 5-sd move in two accepted steps,
        # the linear model's ρ = 1 doubling it, and the third stays put
        steps = a["correction_steps"]
        assert a["correction_converged"]
        assert all(c["accepted"] and c["rho"] == pytest.approx(1.0, abs=1e-3) for c in steps)
        assert len(steps) == 3 and steps[-1]["move_sd"] < 0.1
        assert [c["radius_sd"] for c in steps[:2]] == [2.0, 4.0]
    with pytest.raises(ValueError, match="carry_mode"):
        run_loop(d, resolution="coarse", discretisation="default", library=(), carry_mode="guess")


def test_synthetic_aspiration_with_two_pipettes():
    d = synthetic_aspiration(mu=MU, resolution="coarse", pressures=(100.0,), R_p=(2e-6, 1.5e-6), n_times=3, seed=2)
    assert len(d) == 6 and sorted(set(d.R_p)) == [1.5e-6, 2e-6]
    assert "R_p=2/1.5 um" in d.notes[0]
    # the narrower pipette takes longer to draw the cell in at the same pressure
    assert d.t[d.R_p == 1.5e-6].max() > d.t[d.R_p == 2e-6].max()


def test_the_loops_nucleus_is_meshed_conforming_and_other_runs_keep_their_settings():
    from oracle.settings import Resolution, with_nucleus_mesh

    nuc = _effects("nucleus_rel", 9.0)
    assert with_nucleus_mesh("coarse", Effects(), "conforming") == "coarse"  # no nucleus: the name as given
    assert with_nucleus_mesh("coarse", nuc, "staircase") == "coarse"
    res = with_nucleus_mesh("coarse", nuc, "conforming")
    assert res.nucleus_mesh == "conforming" and res.h == Resolution.resolve("coarse").h
    assert with_nucleus_mesh("coarse", nuc, "conforming", "indent").contact_factor == Resolution.resolve(
        "coarse", "indent").contact_factor
    with pytest.raises(ValueError, match="nucleus_mesh"):
        with_nucleus_mesh("coarse", nuc, "voxels")
    # the jobs the forward model would run (collected, not run)
    d = synthetic_aspiration(mu=MU, resolution="coarse", pressures=(100.0,), n_times=3, seed=2)
    x = np.array([math.log(MU), math.log(27e-6), 9.0])
    for effects, want in (((), "coarse"), (("nucleus_rel",), "conforming")):
        fwd = Forward(d, effects, resolution="coarse")
        fwd._collect = {}
        fwd.predict(x[: len(fwd.names)], d)
        (job,) = fwd._collect.values()
        got = job[1]["resolution"]
        assert (got if isinstance(got, str) else got.nucleus_mesh) == want


def test_a_laboratory_difference_of_the_power_law_acts_on_the_other_groups_only():
    from inference.loop import Measurements
    from inference.loop.library import compatible

    rows = dict(kind=["mu_app", "mu_app"], dP=[98.0, 548.0], R_p=[2e-6, 2e-6], R_cell=[4.25e-6, 4.25e-6],
                t=[math.nan, math.nan], value=[500.0, 135.0], sigma=[125.0, 40.0], role=["fit", "fit"],
                source=["a", "b"], lab=["", "hochmuth"])
    d = Measurements.from_rows(rows)
    assert compatible(("shear_b", "shear_b_lab")) and not compatible(("shear_b_lab",))
    assert not compatible(("shear_b_lab", "shear_b"))  # after the effect it offsets
    one_lab = Measurements.from_rows({**rows, "lab": ["", ""]})
    assert Forward(d, ()).represents("shear_b_lab") and not Forward(one_lab, ()).represents("shear_b_lab")
    fwd = Forward(d, ("shear_b", "shear_b_lab"), resolution="coarse")
    assert fwd.names == ["log_mu", "log_gamma", "log_mu_lab_hochmuth", "shear_b", "shear_b_lab"]
    fwd._collect = {}
    fwd.predict(np.array([math.log(MU), math.log(27e-6), 0.0, 0.3, -0.25]), d)
    b = sorted(job[1]["effects"].shear_b for job in fwd._collect.values())
    assert b == pytest.approx([0.05, 0.3])  # the reference group's b, the other group's b + Δb
    fwd._collect = {}
    fwd.predict(np.array([math.log(MU), math.log(27e-6), 0.0, 0.3, -0.5]), d)
    assert sorted(job[1]["effects"].shear_b for job in fwd._collect.values()) == pytest.approx([0.0, 0.3])


# the fMLP-level case, small: two levels, 4 samples per stroke, 40 steps per stroke
INDENT_STEPS = 40


@pytest.mark.minutes(1.0)
def test_the_loop_traces_a_relaxation_time_rising_with_fmlp():
    """Force curves of cells at 0 and 1e-6 M fMLP whose relaxation time rises with the
    level (λ ∝ (1 + c/1 nM)^β, β = 0.15: 2.8× at 1e-6 M), the moduli fitted per level: the
    paper's shared λ misfits and the score test of the λ candidate finds it. The trace only,
    with the λ candidate alone and a base fit of at most 5 evaluations (its start, each
    level's modulus scaled to its rows, is close): with the default budget and
    shear-thinning beside it this took 268 s alone, and a refit at this size ~10 min, too
    much for CI. The refit, its χ², the recovery of β and the ranking among the whole
    library are measured by validation/loop_synthetic.py on three levels."""
    truth = SIZES["lambda_fmlp"]
    data = synthetic_indentation(levels=(TABLE1_LEVELS[0], TABLE1_LEVELS[2]), effects=_effects("lambda_fmlp", truth),
                                 resolution="coarse", steps_per_stroke=INDENT_STEPS, n_per_stroke=4, heldout_every=4,
                                 seed=3)
    assert set(data.fmlp) == {0.0, 1e-6} and (data.role == "heldout").any()
    lib = (candidate("lambda_fmlp"),)
    rep = run_loop(data, G=None, library=lib, indent_steps=INDENT_STEPS, max_refits=0, profile=False, max_iter=5)
    assert "G_1e-06M" in rep["base"]["params"]
    assert rep["misfit"]["flagged"] and rep["base"]["chi2_dof"] > 3.0, rep["base"]["chi2_dof"]
    (only,) = rep["candidates"]
    assert only["effect"] == "lambda_fmlp" and only["score"] > 10.0 and only["p_value"] < 1e-3, only
    assert only["share"] > 0.3, only  # it can explain a good part of the base model's χ²


def test_the_loop_recovers_a_relaxation_time_rising_with_fmlp_through_the_emulator():
    """The whole loop on the λ effect, with the indentation emulator (data/indent_emulator.h5)
    as the forward model of the force rows: data from the FE oracle (default resolution, the
    emulator's) at the three Table 1 levels with β = 0.15 and 2 % noise, as
    validation/loop_synthetic.py makes them. The emulator runs the paper's cell and the λ
    effect only, so the other candidates are skipped and said so; the FE loop on these data
    (3150 s) is the validation script's."""
    import warnings
    from pathlib import Path

    from surrogate.indent import IndentEmulator
    from surrogate.transit_errors import ExtrapolationWarning

    em = IndentEmulator.load(Path(__file__).resolve().parents[1] / "data" / "indent_emulator.h5")
    truth = SIZES["lambda_fmlp"]
    data = synthetic_indentation(effects=_effects("lambda_fmlp", truth), resolution="default", n_per_stroke=8,
                                 heldout_every=4, seed=3)
    with warnings.catch_warnings():
        # the fit's steps leave the emulator's box at times: it warns and extrapolates
        warnings.simplefilter("ignore", ExtrapolationWarning)
        rep = run_loop(data, G=None, indent_emulator=em)
    assert rep["indent_model"] == "emulator" and rep["n_fe"] == 0
    # the emulator runs the paper's cell and the relaxation-time effects only (EMULATED_EFFECTS)
    assert sorted(rep["skipped"]) == sorted(c.name for c in LIBRARY if c.name not in EMULATED_EFFECTS)
    assert "lambda_fmlp" not in rep["skipped"] and "shear_b" in rep["skipped"]
    assert rep["misfit"]["flagged"] and rep["base"]["chi2_dof"] > 3.0, rep["base"]["chi2_dof"]
    assert rep["chosen"] == "lambda_fmlp" and rep["candidates"][0]["effect"] == "lambda_fmlp", rep["verdict"]
    after = rep["after"]
    assert after["chi2_dof"] <= 1.5, after["chi2_dof"]
    assert after["errors_heldout"]["chi2"] < rep["base"]["errors_heldout"]["chi2"]
    wide = after["profile"]["levels"]["0.999"]
    assert not after["profile"]["better_fit"] and wide["lo"] <= truth <= wide["hi"], (after["params"], wide)


def test_force_rows_and_fmlp_levels_round_trip_through_a_file(tmp_path):
    d = synthetic_indentation(levels=(TABLE1_LEVELS[0], TABLE1_LEVELS[1]), resolution="coarse", steps_per_stroke=30,
                              n_per_stroke=3, seed=1)
    path = tmp_path / "curves.csv"
    d.write(path)
    back = read_measurements(path)
    assert list(back.kind) == ["force"] * 12 and np.allclose(back.fmlp, d.fmlp)
    assert np.allclose(back.value, d.value, rtol=1e-5) and np.allclose(back.t, d.t, rtol=1e-5)
    assert not back.log_scale.any()  # forces are compared absolutely (they go to zero)
    # a file without the column is at 0 M (one level's rows: two levels' rows at the same
    # times would be the same conditions twice without it, and are refused)
    one = f",{d.fmlp[0]:.6g}"
    text = [ln for ln in path.read_text().splitlines() if ln.startswith(("#", "kind")) or ln.endswith(one)]
    text = "\n".join(text).replace(",fmlp_M", "").splitlines()
    path.write_text("\n".join(ln.rsplit(",", 1)[0] if ln and not ln.startswith(("#", "kind")) else ln
                                for ln in text) + "\n")
    assert np.all(read_measurements(path).fmlp == 0.0)
    with pytest.raises(DataError, match="same kind, conditions and source"):
        d.write(path)
        text = path.read_text().replace(",fmlp_M", "").splitlines()
        path.write_text("\n".join(ln.rsplit(",", 1)[0] if ln and not ln.startswith(("#", "kind")) else ln
                                    for ln in text) + "\n")
        read_measurements(path)
