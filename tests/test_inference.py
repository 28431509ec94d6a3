"""Indentation emulator and Bayesian calibration: emulator accuracy and persistence on a
known curve law, data-file checks, the convergence gate, and fast recovery of known
parameters (paper model from stiffness, free model from force curves)."""

import json
import math

import numpy as np
import pytest

from inference.data import DataError, read_curves, read_stiffness, tension_prior
from inference.mcmc import convergence_gate, run
from inference.model import IndentModel
from surrogate.indent import N_GRID, IndentEmulator

S_TURN = 1.5 / 4.0
S = np.linspace(0, 2 * S_TURN, N_GRID)
DEPTH = np.where(S <= S_TURN, S, 2 * S_TURN - S)
BOX = ([0.02, 0.002], [3.0, 0.2])


def law(x):
    """A smooth stand-in for F*(s; λV/R, γ/(GR)): stiffness grows with tension and with
    λV/R (less relaxation), unloading lags loading by an amount set by λV/R."""
    lam, g = np.atleast_2d(x).T
    k = 0.4 * (1 + 6 * g) * (lam / (1 + lam)) ** 0.3
    lag = 0.5 / (1 + 3 * lam)
    load = S[None, :] <= S_TURN
    F = np.where(load, k[:, None] * DEPTH[None, :],
                 k[:, None] * DEPTH[None, :] * (1 - lag[:, None] * (S_TURN - DEPTH[None, :]) / S_TURN))
    return F, k


@pytest.fixture(scope="module")
def emulator():
    from scipy.stats import qmc

    u = qmc.Sobol(2, scramble=True, seed=1).random_base2(6)
    X = np.exp(np.log(BOX[0]) + u * (np.log(BOX[1]) - np.log(BOX[0])))
    F, _ = law(X)
    kfe = F @ _slope_weights()
    return IndentEmulator(box=BOX, n_restarts=0).fit(X, F, S, DEPTH, kfe)


def _slope_weights():
    load = S <= S_TURN + 1e-12
    d = DEPTH[load]
    w = np.zeros_like(S)
    w[load] = (d - d.mean()) / np.sum((d - d.mean()) ** 2)
    return w


def test_emulator_accuracy_and_round_trip(emulator, tmp_path):
    Xt = np.array([[0.2125, 0.0124], [0.05, 0.1], [2.0, 0.004]])
    F, _ = law(Xt)
    Fp, V = emulator.predict(Xt, return_var=True)
    rms = np.sqrt(np.mean((Fp - F) ** 2, 1)) / F.max(1)
    assert np.all(rms < 0.01) and np.all(V >= 0) and np.all(V.max(1) > 0)
    k, sk = emulator.predict_stiffness(Xt, return_std=True)
    np.testing.assert_allclose(k, F @ _slope_weights(), rtol=0.01)
    path = tmp_path / "e.h5"
    emulator.save(path)
    back = IndentEmulator.load(path)
    np.testing.assert_array_equal(back.predict(Xt), emulator.predict(Xt))
    np.testing.assert_array_equal(back.predict_stiffness(Xt, True)[1], sk)


def test_emulator_intervals_include_the_runs_own_jitter():
    """FE runs scatter about a smooth law (re-meshing decisions): trained on stiffnesses with a
    0.5 % jitter, the emulator's white noise finds it, its intervals for a new run include it
    (and so cover new noisy runs at 95 %), the latent ones for the smooth mean do not, and the
    closed-form leave-one-out residuals have unit variance."""
    from scipy.stats import qmc

    rng = np.random.default_rng(4)

    def draws(u):
        X = np.exp(np.log(BOX[0]) + u * (np.log(BOX[1]) - np.log(BOX[0])))
        F, _ = law(X)
        k = F @ _slope_weights()
        return X, F, k, k * np.exp(0.005 * rng.standard_normal(len(k)))

    X, F, k, k_noisy = draws(qmc.Sobol(2, scramble=True, seed=2).random_base2(7))
    em = IndentEmulator(box=BOX, n_restarts=0).fit(X, F, S, DEPTH, k_noisy)
    assert 0.0035 < math.sqrt(em.gp_noise_[1]) < 0.007
    Xt, _, kt, kt_noisy = draws(qmc.Sobol(2, scramble=True, seed=3).random_base2(7))
    kp, sd = em.predict_stiffness(Xt, return_std=True)
    _, sd_lat = em.predict_stiffness(Xt, return_std=True, latent=True)
    assert np.all(sd > sd_lat) and np.all(sd >= 0.0035 * kp)
    cover = np.mean(np.abs(kt_noisy - kp) <= 1.96 * sd)
    assert 0.88 <= cover <= 1.0, cover
    assert np.mean(np.abs(kt_noisy - kp) <= 1.96 * sd_lat) < 0.8  # the smooth mean's intervals miss the jitter
    assert np.mean(np.abs(kt - kp) <= 1.96 * sd_lat) >= 0.85  # ... but hold the smooth law itself
    z = em.loo_z()[:, 1]
    assert 0.7 < np.mean(z**2) < 1.4 and np.mean(np.abs(z) <= 1.96) >= 0.9


def _lift_off_law(x):
    """The law above with an unloading that loses contact at a depth set by λV/R (the cell
    recovers more slowly than the punch retracts): a kink that moves across the grid."""
    F, _ = law(x)
    lam = np.atleast_2d(x)[:, 0]
    d_off = S_TURN * (0.15 + 0.5 / (1 + 2 * lam))
    unload = S[None, :] > S_TURN
    F = np.where(unload, F * np.clip((DEPTH[None, :] - d_off[:, None]) / (S_TURN - d_off[:, None]), 0, 1) ** 0.5, F)
    return F


def test_cross_validated_factors_widen_the_curve_where_the_components_fail():
    """With a lift-off that moves across the grid and few components, the first-order
    variance of the unloading tail is too small; the cross-validated factors (≥ 1) widen it
    there, so held-out tail samples are covered, and leave the loading stroke alone."""
    from scipy.stats import qmc

    def design(seed):
        u = qmc.Sobol(2, scramble=True, seed=seed).random_base2(6)
        return np.exp(np.log(BOX[0]) + u * (np.log(BOX[1]) - np.log(BOX[0])))

    X, Xt = design(5), design(6)
    F, Ft = _lift_off_law(X), _lift_off_law(Xt)
    fit = dict(box=BOX, n_restarts=0, max_components=6, amplitude_terms=(0,))
    em = IndentEmulator(**fit).fit(X, F, S, DEPTH, F @ _slope_weights())
    raw = IndentEmulator(**fit, cv_folds=0).fit(X, F, S, DEPTH, F @ _slope_weights())
    assert np.all(em.var_factor_ >= 1) and np.all(raw.var_factor_ == 1)
    assert em.var_factor_[0].max() < 1.5 < em.var_factor_[1].max()
    Fp, V = em.predict(Xt, return_var=True)
    _, V0 = raw.predict(Xt, return_var=True)
    tail = (S[None, :] > S_TURN) & (Ft > 0) & (Ft < 0.2 * Ft.max(1, keepdims=True))
    cover = np.mean(np.abs(Ft - Fp)[tail] <= 1.96 * np.sqrt(V[tail]))
    cover0 = np.mean(np.abs(Ft - Fp)[tail] <= 1.96 * np.sqrt(V0[tail]))
    assert cover >= 0.85 and cover > cover0 + 0.05, (cover, cover0)


def test_amplitude_terms_by_bic():
    """A stiffness law whose wiggles grow across the box takes a varying amplitude (BIC picks
    more than the constant); restricted to the constant, every coefficient is zero."""
    from scipy.stats import qmc

    u = qmc.Sobol(2, scramble=True, seed=7).random_base2(7)
    X = np.exp(np.log(BOX[0]) + u * (np.log(BOX[1]) - np.log(BOX[0])))
    F, k = law(X)
    k = k * np.exp(0.02 * np.exp(3 * u[:, 1]) * np.sin(12 * u[:, 0]))
    em = IndentEmulator(box=BOX, n_restarts=0, cv_folds=0).fit(X, F, S, DEPTH, k)
    assert em.gp_terms_[1] > 0 and np.all(em.gp_terms_[2:] == 0)
    const = IndentEmulator(box=BOX, n_restarts=0, cv_folds=0, amplitude_terms=(0,)).fit(X, F, S, DEPTH, k)
    assert np.all(const.gp_terms_ == 0) and np.all(const.gp_coef_ == 0)
    from surrogate.transit_errors import SurrogateError

    for bad in (dict(amplitude_terms=(3,)), dict(amplitude_terms=()), dict(cv_folds=1)):
        with pytest.raises(SurrogateError):
            IndentEmulator(box=BOX, n_restarts=0, **bad).fit(X, F, S, DEPTH, k)


def test_data_files_are_checked(tmp_path):
    ok = read_stiffness("data/measured/worthen1989_stiffness.csv")
    assert ok.k.tolist() == pytest.approx([0.540e-3, 1.65e-3, 3.48e-3]) and ok.fmlp.tolist() == [0, 1e-9, 1e-6]
    assert any("ASSUMPTION" in n for n in ok.notes)
    prior = tension_prior("data/measured/cortical_tension.csv")
    assert 20e-6 < prior["median"] < 35e-6 and prior["log_sd"] > 0.1
    cases = {"missing": "fmlp_M,stiffness_nN_per_um\n0,0.54\n",
             "negative": "fmlp_M,stiffness_nN_per_um,sd_rel_assumed\n0,-0.54,0.1\n",
             "nan": "fmlp_M,stiffness_nN_per_um,sd_rel_assumed\n0,nan,0.1\n",
             "text": "fmlp_M,stiffness_nN_per_um,sd_rel_assumed\n0,abc,0.1\n"}
    for name, text in cases.items():
        p = tmp_path / f"{name}.csv"
        p.write_text(text)
        with pytest.raises(DataError):
            read_stiffness(p)
    p = tmp_path / "curve.csv"
    p.write_text("fmlp_M,t_s,force_nN,sd_rel\n0,0.1,-0.2,0.03\n")
    with pytest.raises(DataError, match="positive"):
        read_curves(p)
    from transit.cli import main

    bad = tmp_path / "missing.csv"
    assert main(["calibrate", "--data", str(bad), "--out", str(tmp_path / "o")]) == 2


def test_convergence_gate_refuses_short_chains():
    assert not convergence_gate([], 1000)[0]
    assert not convergence_gate([np.array([40.0, 30.0])], 1000)[0]  # 1000 < 50 x 40
    assert not convergence_gate([np.array([10.0, 9.0])], 1000)[0]  # one estimate only
    assert not convergence_gate([np.array([9.0, 9.0]), np.array([10.0, 9.0])], 1000)[0]  # 10 % change
    assert convergence_gate([np.array([9.8, 9.0]), np.array([10.0, 9.0])], 1000)[0]  # 2 %: the estimator's noise
    ok, why = convergence_gate([np.array([10.0, 9.0]), np.array([10.05, 9.0])], 1000)
    assert ok and "stable" in why


def _stiffness_data(emulator, G, lam, gamma, sd_rel=0.03):
    from inference.data import StiffnessData

    x = np.stack([lam * 5.1e-6 / 4e-6 * np.ones(3), gamma / (G * 4e-6)], -1)
    k = emulator.predict_stiffness(x) * G * 4e-6
    return StiffnessData(np.array([0.0, 1e-9, 1e-6]), k, sd_rel * k)


class _Gaussian:
    """A correlated nine-dimensional Gaussian with the model interface ``run`` needs."""

    def __init__(self, d=9, seed=0):
        A = np.random.default_rng(seed).standard_normal((d, d))
        self.cov = A @ A.T / d + 0.1 * np.eye(d)
        self.prec = np.linalg.inv(self.cov)
        self.ndim, self.names = d, [f"x{i}" for i in range(d)]

    def reference_theta(self):
        return np.zeros(self.ndim)

    def log_prob(self, x):
        return -0.5 * np.einsum("...i,ij,...j->...", x, self.prec, x)


@pytest.mark.slow
def test_default_moves_sample_the_target(tmp_path):
    """The sampler's moves must leave the target invariant: on a correlated Gaussian the
    posterior standard deviations come out within 3 % of the truth. (emcee's
    DESnookerMove mixed in at 20 % gave 5.5 % too narrow here; the stretch and DE moves
    0.5 %.)"""
    g = _Gaussian()
    res = run(g, str(tmp_path / "g.h5"), nwalkers=32, max_steps=8000, check_every=8000, seed=3, factor=1e9)
    ratio = res.samples.std(0) / np.sqrt(np.diag(g.cov))
    assert np.all(np.abs(ratio - 1) < 0.03), ratio
    assert abs(np.mean(ratio) - 1) < 0.012, np.mean(ratio)  # the snooker mixture's mean ratio was 0.947


@pytest.mark.slow
def test_paper_model_recovers_G_and_a_short_chain_is_flagged(emulator, tmp_path):
    G = np.array([185.0, 625.0, 1350.0])
    data = _stiffness_data(emulator, G, 1 / 6, 31e-6)
    prior = dict(median=29e-6, log_sd=0.35)
    m = IndentModel(emulator, "paper", data.fmlp, prior, stiffness=data)
    res = run(m, str(tmp_path / "p.h5"), nwalkers=16, max_steps=6000, check_every=300, seed=1)
    assert res.converged, res.gate
    Gs = np.exp(res.samples)
    lo, hi = np.percentile(Gs, [2.5, 97.5], axis=0)
    assert np.all((lo < G) & (G < hi))
    assert np.allclose(np.median(Gs, 0), G, rtol=0.05)
    short = run(m, str(tmp_path / "s.h5"), nwalkers=16, max_steps=100, check_every=50, seed=1)
    assert not short.converged and short.gate.startswith("NOT CONVERGED")
    # resume: the same backend continues from where it stopped
    again = run(m, str(tmp_path / "s.h5"), nwalkers=16, max_steps=150, check_every=50, seed=1)
    assert again.n_steps == 150
    # a chain made by another model, emulator or data set is not resumed (its samples
    # would be mixed into this posterior): it is discarded, with a warning
    with pytest.warns(RuntimeWarning, match="fingerprint differs"):
        other = run(m, str(tmp_path / "s.h5"), nwalkers=16, max_steps=100, check_every=50, seed=1,
                    fingerprint="another emulator")
    assert other.n_steps == 100
    assert run(m, str(tmp_path / "s.h5"), nwalkers=16, max_steps=150, check_every=50, seed=1,
               fingerprint="another emulator").n_steps == 150
    # the move is part of what made the chain: a stretch-move chain is not continued with DE
    with pytest.warns(RuntimeWarning, match="fingerprint differs"):
        st = run(m, str(tmp_path / "s.h5"), nwalkers=16, max_steps=100, check_every=50, seed=1,
                 fingerprint="another emulator", moves="stretch")
    assert st.n_steps == 100
    with pytest.raises(ValueError, match="unknown moves"):
        run(m, str(tmp_path / "x.h5"), nwalkers=16, max_steps=10, moves="gibbs")


@pytest.mark.slow
def test_free_model_recovers_parameters_from_force_curves(emulator):
    from inference.data import CurveData

    truth = dict(G=400.0, mu=120.0, gamma=40e-6)
    x = np.array([[truth["mu"] / truth["G"] * 5.1e-6 / 4e-6, truth["gamma"] / (truth["G"] * 4e-6)]])
    F = emulator.predict(x)[0] * truth["G"] * 16e-12
    t = S * 4e-6 / 5.1e-6
    keep = (F > 0.02 * F.max()) & (np.arange(len(S)) % 4 == 0)
    rng = np.random.default_rng(3)
    Fobs = F[keep] * np.exp(0.02 * rng.standard_normal(keep.sum()))
    curves = CurveData(np.array([0.0]), [t[keep]], [Fobs], [np.full(keep.sum(), 0.02)])
    m = IndentModel(emulator, "free", [0.0], dict(median=30e-6, log_sd=0.5), curves=curves)
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        res = run(m, f"{d}/f.h5", nwalkers=16, max_steps=8000, check_every=400, seed=2)
    G, mu, gamma = (v[:, 0] for v in m.unpack(res.samples))
    for name, v in (("G", G), ("mu", mu), ("gamma", gamma)):
        lo, hi = np.percentile(v, [2.5, 97.5])
        assert lo < truth[name] < hi, (name, lo, hi)
    assert math.isfinite(res.acceptance) and 0.1 < res.acceptance < 0.9


@pytest.mark.slow
def test_calibrate_cli_writes_its_outputs(emulator, tmp_path, capsys):
    from transit.cli import main

    path = tmp_path / "em.h5"
    emulator.save(path)
    out = tmp_path / "cal"
    rc = main(["calibrate", "--data", "data/measured/worthen1989_stiffness.csv", "--model", "paper",
               "--out", str(out), "--emulator", str(path), "--walkers", "16", "--max-steps", "4000",
               "--check-every", "300", "--json"])
    s = json.loads(capsys.readouterr().out)
    assert rc == (0 if s["converged"] else 1)
    assert {"mcmc", "levels", "model", "converged"} <= set(s)
    assert "fold_G" in s["levels"][1] and s["mcmc"]["tau"]
    for f in ("posterior.h5", "summary.json", "corner.png", "predictive.png"):
        assert (out / f).exists()


def test_refine_points_map_posterior_draws_to_emulator_inputs(emulator):
    from inference.data import CurveData
    from inference.refine import refine_points

    curves = CurveData(np.array([0.0]), [np.linspace(0.01, 0.5, 10)], [np.linspace(1e-10, 5e-10, 10)],
                       np.array([0.03]), [], "synthetic")
    model = IndentModel(emulator, "free", [0.0], dict(median=31e-6, log_sd=0.3), curves=curves)
    samples = np.log(np.array([[185.0, 30.8, 31e-6], [600.0, 100.0, 40e-6], [1350.0, 225.0, 50e-6]]))
    pts = refine_points(model, samples, 2, seed=0)
    assert len(pts) == 2 and set(pts[0]) == {"lam_V_over_R", "gamma_over_GR"}
    want = {tuple(np.round(model.groups(*model.unpack(s[None]))[0, 0], 12)) for s in samples}
    assert all((round(p["lam_V_over_R"], 12), round(p["gamma_over_GR"], 12)) in want for p in pts)
    assert len({tuple(p.values()) for p in pts}) == 2  # distinct draws
    with pytest.raises(ValueError, match="n must be"):
        refine_points(model, samples, 4)
    with pytest.raises(ValueError, match="shape"):
        refine_points(model, samples[:, :2], 1)


@pytest.mark.fe
def test_refined_emulator_is_closer_to_the_oracle_where_it_was_refined(tmp_path):
    """Two FE runs added to the shipped indentation training store: the refitted emulator
    (same parameters and box) is closer to them than the shipped one. It does not
    interpolate them exactly: the shape is truncated to 16 principal components and each
    GP has a noise term (measured: 0.30 → 0.19 % and 0.12 → 0.10 % RMS of the peak)."""
    from inference.refine import refined_emulator
    from oracle.store import SampleStore

    shipped = IndentEmulator.load("data/indent_emulator.h5")
    pts = [dict(lam_V_over_R=0.2, gamma_over_GR=0.03), dict(lam_V_over_R=0.23, gamma_over_GR=0.045)]
    store = tmp_path / "refine.h5"
    em, summary = refined_emulator(shipped, "data/indent_train.h5", pts, str(store), workers=1)
    assert summary.by_status == {"ok": 2} and em.n_train_ == shipped.n_train_ + 2
    with SampleStore(store) as st:
        assert len(st) == 2
    X, F, *_ = IndentEmulator.curves_from_store(str(store))
    err_new = np.sqrt(np.mean((em.predict(X) - F) ** 2, 1)) / F.max(1)
    err_old = np.sqrt(np.mean((shipped.predict(X) - F) ** 2, 1)) / F.max(1)
    assert np.all(err_new < err_old) and np.all(err_new < 2.5e-3)
    np.testing.assert_allclose(em.box_lo_, shipped.box_lo_) and np.testing.assert_allclose(em.box_hi_, shipped.box_hi_)
