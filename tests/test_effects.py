"""Effects beyond the paper's model (issue 7): each against a closed form or a limit."""

import math

import numpy as np
import pytest

from oracle.effects import Effects, components
from oracle.experiments.aspiration import aspirate, run_aspiration
from oracle.materials import (Compound, ConstantTension, DilationTension, Maxwell, Network, Newtonian, ShearThinning,
                              homogeneous_ode, integrate_homogeneous, integrate_homogeneous_rate_law, shear_rate,
                              uniaxial_extension_closed_form)
from oracle.units import ParameterError

pytestmark = pytest.mark.fe  # runs the FE oracle (the README's test tiers)


def test_shear_rate_of_simple_shear_and_extension():
    g_shear = np.array([0.0, 2.0, 0.0, 0.0, 0.0])  # ∂z u_r = 2: simple shear at rate 2
    assert shear_rate(g_shear) == pytest.approx(2.0)
    e = 0.7
    g_ext = np.array([-e / 2, 0.0, 0.0, e, -e / 2])
    assert shear_rate(g_ext) == pytest.approx(math.sqrt(3) * e)


@pytest.mark.parametrize("rate_law", ["upper", "corotational"])
@pytest.mark.parametrize("b", [0.0, 0.3, 0.6])
def test_power_law_maxwell_under_constant_extension_matches_closed_form(b, rate_law):
    """At a constant rate the power-law viscosity is constant, so the stress is that of the
    Maxwell body (same objective rate) with μ(√3 ε̇): closed form within 1 %."""
    law = ShearThinning(mu=2.0, G=5.0, b=b, rate_ref=1.0, rate=rate_law)
    rate = 0.8
    g = np.array([-rate / 2, 0.0, 0.0, rate, -rate / 2])
    t, tau = integrate_homogeneous_rate_law(law, lambda t: g, t_end=1.0, dt=1e-4)
    mu_eq = 2.0 * (math.sqrt(3) * rate) ** (-b)
    exact = uniaxial_extension_closed_form(Maxwell(mu_eq, 5.0, rate_law), rate, t)
    assert np.max(np.abs(tau[-1] - exact[-1])) <= 0.01 * np.max(np.abs(exact[-1]))


def test_power_law_limits():
    law = ShearThinning(mu=3.0, G=math.inf, b=0.5, rate_ref=2.0)
    g = np.array([0.0, 8.0, 0.0, 0.0, 0.0])
    assert law.viscosity(g) == pytest.approx(3.0 * (8.0 / 2.0) ** -0.5, rel=1e-6)
    assert law.coefficients(0.1, g)[1] == 0.0  # G = ∞: no memory, the power-law fluid
    m0 = ShearThinning(mu=3.0, G=7.0, b=0.0, rate_ref=1.0)
    mx = Maxwell(3.0, 7.0)
    assert m0.coefficients(0.05, g) == pytest.approx((mx.effective_viscosity(0.05), mx.memory(0.05)))
    with pytest.raises(ValueError, match="power-law index"):
        ShearThinning(1.0, 1.0, b=1.2, rate_ref=1.0)


def test_b_zero_in_the_solver_is_the_maxwell_cell():
    """ShearThinning with b = 0 through the Picard path gives the Maxwell cell's run."""
    a = run_aspiration(0.6, 0.25, 0.2, resolution="coarse", G_star=3.0)
    b = run_aspiration(0.6, 0.25, 0.2, resolution="coarse", G_star=3.0,
                       material=ShearThinning(1.0, 3.0, 0.0, 1.0))
    assert a.status == b.status == "entered"
    assert b.entry_time_star == pytest.approx(a.entry_time_star, rel=1e-9)


@pytest.mark.parametrize("b", [0.3, 0.5])
def test_power_law_fluid_obeys_its_exact_pressure_scaling(b):
    """Without tension a power-law fluid has no pressure scale of its own: quadrupling ΔP
    shortens the whole entry by 4^{1/(1−b)} exactly. The two runs are different scaled
    problems for the solver (its time unit is μ/ΔP), so this is a check of the
    discretised rate dependence, not of the scaling code."""
    T = [aspirate(2e-6, 4.25e-6, dP, 100.0, 0.0, effects=Effects(shear_b=b), resolution="coarse").t[-1]
         for dP in (200.0, 800.0)]
    assert T[0] / T[1] == pytest.approx(4 ** (1 / (1 - b)), rel=0.03)


def test_shear_thinning_apparent_viscosity_falls_with_pressure():
    mus = [aspirate(2e-6, 4.25e-6, dP, 100.0, 27e-6, effects=Effects(shear_b=0.5), resolution="coarse").mu_app
           for dP in (200.0, 800.0)]
    base = [aspirate(2e-6, 4.25e-6, dP, 100.0, 27e-6, resolution="coarse").mu_app for dP in (200.0, 800.0)]
    assert mus[1] < 0.4 * mus[0]
    assert base[1] == pytest.approx(base[0], rel=0.03)  # the liquid drop: one viscosity


def _cap_radius(X, front):
    z, r = X[1], X[0]
    pole = z.max() if front else z.min()
    sel = np.abs(z - pole) < 0.3
    A = np.stack([2 * z[sel], np.ones(sel.sum())], 1)
    (zc, c), *_ = np.linalg.lstsq(A, r[sel] ** 2 + z[sel] ** 2, rcond=None)
    return math.sqrt(c + zc**2)


def test_dilation_tension_holds_the_cell_at_its_laplace_equilibrium():
    """ΔP = 1.25 ΔP_crit of the resting tension: with constant tension the cell enters;
    with γ = γ0 (1 + 5 (A/A0 − 1)) it stops inside the mouth where the Laplace law with the
    dilated tension, ΔP = 2 γ(A) (1/R_front − 1/R_rear), holds (within 3 % at coarse)."""
    free = run_aspiration(0.5, 0.25, 0.8, resolution="coarse")
    held = run_aspiration(0.5, 0.25, 0.8, resolution="coarse", effects=Effects(dilation_K=5.0))
    assert free.status == "entered"
    assert held.status == "blocked"
    gamma = DilationTension(0.4, 5.0, 4 * math.pi).tension(held.area_final)
    dP = 2 * gamma * (1 / _cap_radius(held.curve_final, True) - 1 / _cap_radius(held.curve_final, False))
    assert dP == pytest.approx(1.0, abs=0.03)
    assert held.area_final / (4 * math.pi) > 1.02  # it is the dilation that held it


def test_dilation_and_film_limits():
    base = run_aspiration(0.5, 0.25, 0.1, resolution="coarse")
    for eff in (Effects(dilation_K=0.0), Effects(film=0.0)):
        r = run_aspiration(0.5, 0.25, 0.1, resolution="coarse", effects=eff)
        assert r.entry_time_star == base.entry_time_star
    t = [run_aspiration(0.5, 0.25, 0.1, resolution="coarse", effects=Effects(film=f)).entry_time_star
         for f in (1e-3, 1.0, 10.0)]
    assert t[0] == pytest.approx(base.entry_time_star, rel=2e-3)  # film → 0: frictionless
    assert base.entry_time_star < t[1] < t[2]  # the film drags


def test_components_are_the_papers_model_when_all_effects_are_off():
    m, tn, f = components(30.8, 185.0, 31e-6, Effects(), stress_ref=185.0, length_ref=4e-6, area0=4 * math.pi)
    assert isinstance(m, Maxwell) and isinstance(tn, ConstantTension) and f == 0.0
    m, tn, f = components(30.8, math.inf, 31e-6, None, stress_ref=100.0, length_ref=4e-6, area0=4 * math.pi)
    assert isinstance(m, Newtonian)
    m, tn, f = components(30.8, 185.0, 31e-6, Effects(shear_b=0.5, dilation_K=2.0, film=1e5), stress_ref=185.0,
                          length_ref=4e-6, area0=4 * math.pi)
    assert isinstance(m, ShearThinning) and m.rate_ref == pytest.approx(30.8 / 185.0)
    assert isinstance(tn, DilationTension) and f == pytest.approx(1e5 * 4e-6 / 30.8)


@pytest.mark.parametrize("bad", [dict(shear_b=-0.1), dict(shear_b=1.0), dict(dilation_K=float("nan")),
                                 dict(film=-1.0), dict(shear_rate_ref=0.0), dict(nucleus_radius=1.2),
                                 dict(nucleus_radius=0.5, nucleus_mu_ratio=0.0),
                                 dict(nucleus_lambda_ratio=float("inf")), dict(lambda_fmlp=3.0),
                                 dict(fmlp_M=-1e-9), dict(lambda_fmlp_ref_M=0.0), dict(network_G=-1.0),
                                 dict(network_G=2e4), dict(network_k0=-0.1), dict(network_k0=float("inf")),
                                 dict(network_alpha=float("nan")), dict(network_alpha=-1e-3)])
def test_bad_effect_parameters_are_refused(bad):
    with pytest.raises(ParameterError):
        Effects(**bad)


def test_unknown_effect_name_is_refused():
    with pytest.raises(ParameterError, match="unknown effect"):
        Effects.from_dict({"adhesion": 0.5})


def test_maxwell_cell_well_above_its_modulus_snaps_into_the_pipette():
    """ΔP ≈ 4.7 G: no elastic equilibrium in the mouth; the run is an entry by elastic
    snap-through (as in transit), not a failure, and its apparent viscosity is ~0 (the
    run ends either at full aspiration or by the snap rule if its step collapses)."""
    r = aspirate(2e-6, 4e-6, 882.0, 31.6, 31e-6, G=189.0, resolution="coarse")
    assert r.status == "entered"
    assert r.mu_app < 1e-2 * 31.6
    slow = aspirate(2e-6, 4e-6, 98.0, 31.6, 31e-6, G=189.0, resolution="coarse")
    assert slow.status == "entered" and not slow.scaled.reason.startswith("elastic")
    assert 0.5 * 31.6 < slow.mu_app < 2 * 31.6  # flows in as a viscous drop: μ_app ≈ μ


# ------------------------------------------------------------------ nucleus (compound cell)
def _entry(material, G_star=math.inf):
    return run_aspiration(0.47, 0.25, 0.1, resolution="coarse", material=material, G_star=G_star).entry_time_star


def test_nucleus_limits_are_the_homogeneous_cell():
    base = _entry(Newtonian(1.0))
    # a nucleus like the cytoplasm, or of no size, does not enter: the same run to the bit
    assert _entry(Compound(1.0, math.inf, 0.6, 1.0, math.inf)) == base
    assert _entry(Compound(1.0, math.inf, 0.0, 10.0, math.inf)) == base
    assert _entry(Compound(1.0, 5.0, 0.6, 1.0, 5.0)) == _entry(Maxwell(1.0, 5.0))
    # a nucleus enclosing the cell is a homogeneous cell of its viscosity (t ∝ μ)
    assert _entry(Compound(1.0, math.inf, 2.0, 3.0, math.inf)) == pytest.approx(_entry(Newtonian(3.0)), rel=1e-8)


def test_a_viscous_nucleus_slows_the_entry_and_shifts_it_late():
    t = [_entry(Compound(1.0, math.inf, 0.6, k, math.inf)) for k in (1.0, 3.0, 10.0)]
    assert t[0] < t[1] < t[2] < 3.0 * t[0]  # slower, but less than a cell 3x as viscous throughout
    # the drag comes late, when the nucleus reaches the mouth: L_p early in the entry is
    # relatively further along than the homogeneous cell's
    r1 = run_aspiration(0.47, 0.25, 0.1, resolution="coarse", material=Newtonian(1.0))
    rn = run_aspiration(0.47, 0.25, 0.1, resolution="coarse", material=Compound(1.0, math.inf, 0.6, 10.0, math.inf))
    f = 0.2
    assert np.interp(f * rn.t_star[-1], rn.t_star, rn.Lp) > np.interp(f * r1.t_star[-1], r1.t_star, r1.Lp)


def test_shear_thinning_compound_limits_and_behaviour():
    """Both phases thin by one law (Compound with b > 0): a nucleus of no size is
    ShearThinning to the bit, one enclosing the cell ShearThinning of its viscosity; the
    nucleus raises the apparent viscosity, and the cell still thins (μ_app falls with ΔP)."""
    thin = ShearThinning(1.0, math.inf, 0.3, 1.0)
    assert _entry(Compound(1.0, math.inf, 0.0, 10.0, math.inf, b=0.3, rate_ref=1.0)) == _entry(thin)
    assert _entry(Compound(1.0, math.inf, 2.0, 3.0, math.inf, b=0.3, rate_ref=1.0)) == pytest.approx(
        _entry(ShearThinning(3.0, math.inf, 0.3, 1.0)), rel=1e-8)
    # a cell of 4.25 µm in a 2 µm pipette at 80 and 320 Pa (μ 100 Pa·s at 1/s, γ 27 pN/µm)
    cells = dict(thin=Effects(shear_b=0.3), nucleus=Effects(nucleus_radius=0.6, nucleus_mu_ratio=10.0),
                 compound=Effects(shear_b=0.3, nucleus_radius=0.6, nucleus_mu_ratio=10.0))
    mu_app = {(k, dP): aspirate(2e-6, 4.25e-6, dP, 100.0, 27e-6, effects=e, resolution="coarse").mu_app
              for k, e in cells.items() for dP in (80.0, 320.0)}
    for dP in (80.0, 320.0):
        assert mu_app["compound", dP] > 1.5 * mu_app["thin", dP]  # the nucleus slows the thinning cell
    # a Newtonian nucleus leaves μ_app nearly independent of ΔP (measured 1.03); thinning halves it
    # over the fourfold pressure with the nucleus or without (measured 1.89 / 1.96)
    assert mu_app["nucleus", 80.0] / mu_app["nucleus", 320.0] < 1.15
    for k in ("thin", "compound"):
        assert mu_app[k, 80.0] / mu_app[k, 320.0] > 1.6


def test_compound_drop_relaxes_at_its_closed_form_rate():
    """l = 2 relaxation of a drop with a core ten times as viscous (q = 0.6): the closed
    form of oracle.theory (derived in validation/drop_theory.py), approached from below as h
    falls (docs/validation/compound_drop.md: -3.1 % coarse, -1.8 % default, -1.6 % fine)."""
    from oracle.theory import decay_rate_compound

    from oracle.experiments.drop import run_relax

    kappa, q = 10.0, 0.6
    assert decay_rate_compound(1.0, q) == pytest.approx(20 / 19) and decay_rate_compound(kappa, 0.0) == pytest.approx(20 / 19)
    exact = decay_rate_compound(kappa, q)
    err = {}
    for res in ("coarse", "default"):
        r = run_relax(2, 0.01, resolution=res, material=Compound(1.0, math.inf, q, kappa, math.inf))
        err[res] = r.decay_rate / exact - 1.0
    assert -0.03 < err["default"] < 0.0 and err["coarse"] < err["default"]  # converging from below
    assert exact < run_relax(2, 0.01, resolution="coarse").decay_rate  # the core slows it


def test_components_build_the_compound_cell():
    e = Effects(nucleus_radius=0.6, nucleus_mu_ratio=5.0, nucleus_lambda_ratio=2.0)
    assert e.active() == ["nucleus"] and not e.is_null
    assert Effects(nucleus_radius=0.6).is_null and Effects(nucleus_mu_ratio=5.0).is_null
    m, _, _ = components(100.0, 400.0, 27e-6, e, stress_ref=50.0, length_ref=4e-6, area0=4 * math.pi)
    assert isinstance(m, Compound) and m.radius == pytest.approx(0.6)
    assert m.mu_nucleus == pytest.approx(5.0 * m.mu) and m.G_nucleus == pytest.approx(m.G * 5.0 / 2.0)
    # the nucleus radius is a fraction of the resting cell's, whatever the length unit
    m2, _, _ = components(100.0, 400.0, 27e-6, e, stress_ref=50.0, length_ref=2e-6, area0=16 * math.pi)
    assert m2.radius == pytest.approx(1.2)
    # shear-thinning and a nucleus: one compound law, the reference rate in scaled units (time_ref = μ/stress_ref)
    m3, _, _ = components(100.0, math.inf, 27e-6, Effects(shear_b=0.3, shear_rate_ref=0.5, nucleus_radius=0.6,
                                                          nucleus_mu_ratio=3.0),
                          stress_ref=50.0, length_ref=4e-6, area0=4 * math.pi)
    assert isinstance(m3, Compound) and m3.rate_dependent and (m3.b, m3.rate_ref) == pytest.approx((0.3, 0.5 * 2.0))
    assert not m.rate_dependent
    with pytest.raises(ValueError, match="power-law index"):
        Compound(1.0, math.inf, 0.6, 3.0, math.inf, b=1.0)
    with pytest.raises(ValueError, match="both finite"):
        Compound(1.0, 5.0, 0.6, 3.0, math.inf)


def test_nucleus_interface_markers_and_whole_elements():
    """The remesh's nucleus: the elements deepest inside the tracked interface, up to the
    nucleus' conserved share of the volume (oracle.solver._signed_depth, _whole_elements)."""
    from oracle.solver import _signed_depth, _whole_elements

    th = np.linspace(0.0, math.pi, 41)
    curve = np.stack([0.5 * np.sin(th), -0.5 * np.cos(th)])  # a half circle of radius 0.5 about 0
    pts = np.array([[0.01, 0.2, 0.45, 0.7], [0.0, 0.1, 0.0, 0.0]])  # centroids: off the axis
    d = _signed_depth(pts, curve)
    assert d[0] == pytest.approx(0.49, abs=1e-3) and d[2] == pytest.approx(0.05, abs=1e-3)
    assert d[3] == pytest.approx(-0.2, abs=1e-3) and d[1] > 0
    # ten equal elements, ranked; the share of the sampled phase is ignored when ranked
    W = np.ones((10, 6))
    rank = np.arange(10.0)
    phase_q = np.zeros((10, 6))
    out = _whole_elements(phase_q, W, 0.3, rank)
    assert np.array_equal(np.flatnonzero(out[:, 0]), [7, 8, 9]) and np.all(out == out[:, :1])
    # without a fraction, the sampled phase's own volume, largest share first
    phase_q[[1, 2], :3] = 1.0
    assert np.array_equal(np.flatnonzero(_whole_elements(phase_q, W)[:, 0]), [1])


def test_nucleus_keeps_its_volume_through_an_aspiration(monkeypatch):
    """Every remesh of a compound cell makes the nucleus whole at its share of the volume
    at the start, within part of one element (the earlier scheme let it grow by 6 %)."""
    import oracle.solver as solver

    shares = []
    orig = solver._whole_elements

    def spy(phase_q, W, fraction=float("nan"), rank=None):
        out = orig(phase_q, W, fraction, rank)
        shares.append((fraction, float(np.sum(out * W) / np.sum(W)), float(np.max(np.sum(W, axis=1)) / np.sum(W))))
        return out

    monkeypatch.setattr(solver, "_whole_elements", spy)
    r = run_aspiration(0.47, 0.25, 0.1, resolution="coarse", material=Compound(1.0, math.inf, 0.6, 5.0, math.inf))
    assert r.status == "entered" and len(shares) >= 3
    f0 = shares[0][0]
    assert 0.18 < f0 < 0.25  # about 0.6³ of the cell
    for fraction, got, largest in shares:
        assert fraction == f0 and abs(got - f0) <= largest


@pytest.fixture(scope="module")
def table1_indent():
    """The Table 1 cell's indentation at coarse, 60 steps per stroke, no effects."""
    from oracle.experiments.indent import IndentProtocol, run_indent

    return run_indent(IndentProtocol(G=185.0, mu=30.8, gamma=31e-6), resolution="coarse", steps_per_stroke=60)


def test_fmlp_relaxation_time_is_the_viscosity_at_the_same_modulus(table1_indent):
    """λ(c) = λ (1 + c/c_ref)^β at the same G: the indentation with the effect is the
    indentation of a cell with μ (1 + c/c_ref)^β, to the bit; β = 0 or c = 0 is the paper's
    cell; a longer λ relaxes less during the stroke, so the peak force rises with c, and a
    liquid drop (λ = 0) is left alone."""
    from dataclasses import replace

    from oracle.experiments.indent import IndentProtocol, run_indent

    e = Effects(lambda_fmlp=0.3, fmlp_M=1e-6)
    assert e.relaxation_factor == pytest.approx(1001.0**0.3)
    assert e.active() == ["lambda_fmlp"] and not e.is_null
    assert Effects(lambda_fmlp=0.3).relaxation_factor == 1.0
    assert e.viscosity(30.8, math.inf) == 30.8
    cell = IndentProtocol(G=185.0, mu=30.8, gamma=31e-6)

    def run(protocol, effects=None):
        return run_indent(protocol, resolution="coarse", steps_per_stroke=60, effects=effects)

    base = table1_indent
    assert np.array_equal(run(cell, Effects(lambda_fmlp=0.3)).force, base.force)  # c = 0
    assert np.array_equal(run(cell, Effects(fmlp_M=1e-6)).force, base.force)  # β = 0
    with_effect = run(cell, e)
    same_mu = run(replace(cell, mu=30.8 * e.relaxation_factor))
    assert np.array_equal(with_effect.force, same_mu.force)
    assert with_effect.protocol.mu == pytest.approx(30.8 * e.relaxation_factor)
    peaks = [run(cell, Effects(lambda_fmlp=0.3, fmlp_M=c)).peak_force for c in (0.0, 1e-9, 1e-7)]
    assert peaks[0] < peaks[1] < peaks[2]


def test_a_scaled_relaxation_time_is_the_viscosity_at_the_same_modulus(table1_indent):
    """lambda_scale s (the loop's relaxation_time candidate, ln s): the cell runs with λ = s μ/G
    at the same G, i.e. the indentation of a cell with viscosity s μ, to the bit; s = 1 is
    the paper's cell; a longer λ relaxes less during the stroke, so the peak force rises."""
    from dataclasses import replace

    from oracle.experiments.indent import IndentProtocol, run_indent

    cell = IndentProtocol(G=185.0, mu=30.8, gamma=31e-6)

    def run(protocol, effects=None):
        return run_indent(protocol, resolution="coarse", steps_per_stroke=60, effects=effects)

    assert Effects(lambda_scale=1.0).is_null and Effects(lambda_scale=2.0).active() == ["lambda_scale"]
    scaled = run(cell, Effects(lambda_scale=2.0))
    assert np.array_equal(scaled.force, run(replace(cell, mu=61.6)).force)
    assert scaled.force.max() > table1_indent.force.max()
    with pytest.raises(ParameterError, match="lambda_scale"):
        Effects(lambda_scale=0.0)


def test_fmlp_relaxation_time_in_aspiration_leaves_a_liquid_drop_alone():
    drop = aspirate(2e-6, 4.25e-6, 200.0, 100.0, 27e-6, resolution="coarse")
    same = aspirate(2e-6, 4.25e-6, 200.0, 100.0, 27e-6, resolution="coarse", effects=Effects(lambda_fmlp=0.5,
                                                                                               fmlp_M=1e-6))
    assert np.array_equal(drop.Lp, same.Lp)


# ---------------------------------------------------------------- viscous cortex


def _cortex(k: float, e: float = 0.0) -> Effects:
    """κ_s = k μR, η_s = e μR for run_relax's default cell (μ = MU_REF, R = R_CELL_REF)."""
    from oracle.units import MU_REF, R_CELL_REF

    return Effects(cortical_viscosity=k * MU_REF * R_CELL_REF, cortical_shear_viscosity=e * MU_REF * R_CELL_REF)


def test_viscous_cortex_off_is_the_papers_cell_bit_for_bit():
    """κ_s = η_s = 0 is the paper's cell exactly (relative difference 0), and the surface
    matrix's cross blocks, when given as zeros, leave the step matrix's data unchanged."""
    from oracle.experiments.drop import run_relax
    from oracle.mesh import sphere_curve
    from oracle.solver import CellSolver, Resolution

    base = run_relax(2, 0.01, resolution="coarse", t_end_scaled=0.2)
    off = run_relax(2, 0.01, resolution="coarse", t_end_scaled=0.2, effects=_cortex(0.0, 0.0))
    assert np.array_equal(base.histories["amplitude"], off.histories["amplitude"])
    a = run_aspiration(0.5, 0.25, 0.1, resolution="coarse", G_star=3.0)
    b = run_aspiration(0.5, 0.25, 0.1, resolution="coarse", G_star=3.0,
                       effects=Effects(cortical_viscosity=0.0, cortical_shear_viscosity=0.0))
    assert np.array_equal(a.Lp, b.Lp) and a.entry_time_star == b.entry_time_star
    s = CellSolver(Newtonian(1.0), ConstantTension(1.0), resolution=Resolution.named("coarse"))
    st = s.initial_state(sphere_curve(64))
    th = s.space(st.mesh)
    geo = th.geometry(st.mesh.p, st.mesh.mid)
    A = th.volume_matrices(geo, 1.0)
    rng = np.random.default_rng(1)
    n = st.mesh.curve.n_edges
    Srr, Szz = rng.normal(size=(n, 3, 3)), rng.normal(size=(n, 3, 3))
    plain = th.matrix(A, Srr, Szz, 1e-9)
    assert np.array_equal(plain, th.matrix(A, Srr, Szz, 1e-9, S_rz=np.zeros((n, 3, 3))))


def test_viscous_cortex_l2_relaxation_matches_its_closed_form():
    """Coarse l = 2 relaxation: with k = e = 1 within 2.5 % of the closed form (measured
    −1.5 %; the drop's own coarse error is −1.1 %); κ_s alone (k = 3) shifts σ by −0.68 %
    and the FE's shift σ(k)/σ(0) matches theory's to 0.1 % (measured 0.02 %)."""
    from oracle.experiments.drop import run_relax
    from oracle.theory import decay_rate_cortical_viscosity as rate

    both = run_relax(2, 0.01, resolution="coarse", effects=_cortex(1.0, 1.0))
    assert both.status == "ok"
    assert both.decay_rate == pytest.approx(rate(2, 1.0, 1.0), rel=0.025)
    r0 = run_relax(2, 0.01, resolution="coarse").decay_rate
    r3 = run_relax(2, 0.01, resolution="coarse", effects=_cortex(3.0)).decay_rate
    assert r3 / r0 == pytest.approx(rate(2, 3.0) / rate(2, 0.0), rel=1e-3)


def test_viscous_cortex_slows_aspiration():
    """κ_s = 10 μR (coarse, measured 1.52×) slows the entry of a liquid drop by more than 1.3×."""
    mu, R = 100.0, 4e-6
    base = run_aspiration(0.5, 0.25, 0.1, resolution="coarse", mu=mu, R_cell=R, dP=100.0)
    slow = run_aspiration(0.5, 0.25, 0.1, resolution="coarse", mu=mu, R_cell=R, dP=100.0,
                          effects=Effects(cortical_viscosity=10 * mu * R))
    assert slow.status == base.status == "entered"
    assert slow.entry_time_star > 1.3 * base.entry_time_star


def test_viscous_cortex_closed_form_limits():
    from oracle.theory import decay_rate, decay_rate_cortical_viscosity as rate

    assert rate(2, 0.0) == pytest.approx(20.0 / 19.0, rel=1e-15)
    for l in range(2, 7):
        assert rate(l, 0.0, 0.0) == pytest.approx(decay_rate(l), rel=1e-14)
        # κ_s → ∞: a locally inextensible surface, l(l+1)(l+2)/(2l²+5l+5)
        assert rate(l, 1e12) == pytest.approx(l * (l + 1) * (l + 2) / (2 * l * l + 5 * l + 5), rel=1e-9)
        # η_s → ∞: a surface that cannot shear, l(l−1)(l+2)/(2l²+l+3)
        assert rate(l, 0.0, 1e12) == pytest.approx(l * (l - 1) * (l + 2) / (2 * l * l + l + 3), rel=1e-9)
        assert rate(l, 1e8, 1e8) < 1e-6  # both: a rigid surface
        ks = np.array([0.0, 0.3, 1.0, 3.0, 30.0])
        assert np.all(np.diff(rate(l, ks)) < 0) and np.all(np.diff(rate(l, 0.0, ks)) < 0)
    assert rate(2, 1e12) == pytest.approx(24.0 / 23.0, rel=1e-9)  # κ_s alone: at most −0.9 %
    with pytest.raises(ValueError):
        rate(2, -0.1)


def test_viscous_cortex_parameters_scale_and_are_bounded():
    e = Effects(cortical_viscosity=0.1, cortical_shear_viscosity=0.02)
    assert e.active() == ["cortical_viscosity", "cortical_shear_viscosity"] and not e.is_null
    assert Effects(cortical_viscosity=0.0).is_null
    for dil in (0.0, 2.0):
        _, tn, _ = components(100.0, math.inf, 31e-6, Effects(cortical_viscosity=0.1, cortical_shear_viscosity=0.02,
                                                              dilation_K=dil),
                              stress_ref=50.0, length_ref=4e-6, area0=4 * math.pi)
        assert tn.dilatational_viscosity == pytest.approx(0.1 / (100.0 * 4e-6))  # κ_s / (μ R) = 250
        assert tn.shear_viscosity == pytest.approx(0.02 / (100.0 * 4e-6))
    for bad in (dict(cortical_viscosity=-1e-3), dict(cortical_viscosity=float("nan")), dict(cortical_viscosity=101.0),
                dict(cortical_shear_viscosity=-1e-3), dict(cortical_shear_viscosity=float("inf"))):
        with pytest.raises(ParameterError, match="cortical"):
            Effects(**bad)
    with pytest.raises(ValueError, match="non-negative"):
        ConstantTension(1.0, dilatational_viscosity=-1.0)
    with pytest.raises(ValueError, match="time_ref"):
        ConstantTension(31e-6, 0.1).scaled(50.0, 4e-6)
    assert ConstantTension(31e-6, 0.1).scaled(50.0, 4e-6, 2.0).dilatational_viscosity == pytest.approx(0.1 / 400e-6)


def test_transit_takes_effects_and_records_them():
    from oracle.experiments.transit import TransitResult, run_transit
    from oracle.units import TransitGroups

    with pytest.raises(ParameterError, match="fMLP"):
        run_transit(TransitGroups(0.6, 0.5, 0.1), effects=Effects(lambda_fmlp=0.3, fmlp_M=1e-6))
    fields = {k: None for k in ("status", "reason", "T", "T_star", "groups", "params", "steps", "wall_s",
                                "volume_drift", "resolution")}
    assert TransitResult(**fields).effect_settings() == {}
    rec = TransitResult(**fields, effects=Effects(cortical_viscosity=0.05).changed())
    assert rec.effect_settings() == {"effect_cortical_viscosity": 0.05}
# ------------------------------------------------------------------ transient network
LEAD_NETWORK = dict(G_n=28.0, k0=0.62, alpha=0.0026)  # Pa, 1/s, 1/Pa


def test_network_off_is_the_current_cell_to_the_bit_and_on_stiffens_it(table1_indent):
    """G_n = 0 builds the cell's own law whatever k0 and α are: the same indentation to
    the bit; G_n = 28 Pa (the lead) raises the peak force of the Table 1 cell (by 23 % at
    coarse, docs/validation/network.md), its history carried through the remeshes."""
    from oracle.experiments.indent import IndentProtocol, run_indent

    off = Effects(network_G=0.0, network_k0=5.0, network_alpha=0.01)
    assert off.is_null and off.active() == []
    m, _, _ = components(30.8, 185.0, 31e-6, off, stress_ref=185.0, length_ref=4e-6, area0=4 * math.pi)
    assert type(m) is Maxwell
    cell = IndentProtocol(G=185.0, mu=30.8, gamma=31e-6)
    base = table1_indent
    same = run_indent(cell, resolution="coarse", steps_per_stroke=60, effects=off)
    assert np.array_equal(same.force, base.force) and np.array_equal(same.t, base.t)
    on = run_indent(cell, resolution="coarse", steps_per_stroke=60, effects=Effects(network_G=28.0))
    assert on.status == "ok"
    assert 1.15 < on.peak_force / base.peak_force < 1.35 and on.stiffness > base.stiffness


def test_components_build_the_network_in_scaled_units():
    e = Effects(network_G=28.0, network_k0=0.62, network_alpha=0.0026)
    assert e.active() == ["network_G"] and not e.is_null
    m, _, _ = components(30.8, 185.0, 31e-6, e, stress_ref=185.0, length_ref=4e-6, area0=4 * math.pi,
                         objective_rate="upper")
    lam = 30.8 / 185.0
    assert isinstance(m, Network) and m.rate == "upper" and (m.mu, m.G) == (1.0, 1.0)
    assert (m.G_n, m.k0, m.alpha) == pytest.approx((28.0 / 185.0, 0.62 * lam, 0.0026 * 185.0))
    m, _, _ = components(32.0, math.inf, 31e-6, e, stress_ref=40.0, length_ref=4e-6, area0=4 * math.pi)
    assert isinstance(m, Network) and m.G == math.inf and m.cell.effective_viscosity(0.1) == 1.0
    for other in (dict(shear_b=0.3), dict(nucleus_radius=0.6, nucleus_mu_ratio=3.0)):
        with pytest.raises(ParameterError, match="not both"):
            components(30.8, 185.0, 31e-6, Effects(network_G=28.0, **other), stress_ref=185.0, length_ref=4e-6,
                       area0=4 * math.pi)


@pytest.mark.parametrize("rate_law", ["upper", "corotational"])
def test_network_update_matches_the_ode(rate_law):
    """The solver's update against solve_ivp (rtol 1e-10) in uniaxial extension at 0.5/s
    for 2 s and a shear step then hold, α ten times the lead's: within 0.5 % of the peak
    at dt = 1e-3 s (measured ≤ 0.11 %), and first order (dt × 10: error × 10)."""
    law = Network(30.8, 185.0, 28.0, 0.62, 0.026, rate_law)
    g = np.array([-0.25, 0.0, 0.0, 0.5, -0.25])
    err = []
    for dt in (1e-3, 1e-2):
        t, tau = integrate_homogeneous(law, lambda _t: g, 2.0, dt)
        ref = homogeneous_ode(law, g, t)
        err.append(np.abs(Network.total(tau) - Network.total(ref))[1:].max() / np.abs(Network.total(ref)).max())
    assert err[0] <= 5e-3 and 8.0 < err[1] / err[0] < 12.0
    k = np.array([0.0, 50.0, 0.0, 0.0, 0.0])
    t1, tau1 = integrate_homogeneous(law, lambda _t: k, 0.02, 2e-5)
    t2, tau2 = integrate_homogeneous(law, lambda _t: 0 * k, 3.0, 1e-3, tau0=tau1[-1])
    ref1 = homogeneous_ode(law, k, t1)
    ref2 = homogeneous_ode(law, 0 * k, t2, tau0=ref1[-1])
    assert np.abs(tau2[1:, 4:] - ref2[1:, 4:]).max() <= 5e-3 * np.abs(ref2[:, 4:]).max()


def test_network_limits():
    """α = 0: a linear Maxwell branch (viscosity G_n/k0, relaxation time 1/k0); k0 = α = 0:
    an elastic solid beside the cell, the same update as Maxwell(inf, G_n); k0 → ∞: no
    branch; α > 0 breaks bonds faster, so the branch carries less stress."""
    g = np.array([0.0, 1.0, 0.0, 0.0, 0.0])
    cell = Maxwell(30.8, 185.0)
    _, tau_c = integrate_homogeneous(cell, lambda _t: g, 2.0, 1e-3)
    _, lin = integrate_homogeneous(Network(30.8, 185.0, 28.0, 0.62, 0.0), lambda _t: g, 2.0, 1e-3)
    _, mx = integrate_homogeneous(Maxwell(28.0 / 0.62, 28.0), lambda _t: g, 2.0, 1e-3)
    assert np.array_equal(lin[:, :4], tau_c)
    np.testing.assert_allclose(lin[:, 4:], mx, rtol=1e-12, atol=1e-12 * np.abs(mx).max())
    _, el = integrate_homogeneous(Network(30.8, 185.0, 28.0, 0.0, 0.0), lambda _t: g, 2.0, 1e-3)
    _, solid = integrate_homogeneous(Maxwell(math.inf, 28.0), lambda _t: g, 2.0, 1e-3)
    assert np.array_equal(el[:, 4:], solid) and np.array_equal(el[:, :4], tau_c)
    _, fast = integrate_homogeneous(Network(30.8, 185.0, 28.0, 1e8, 0.0), lambda _t: g, 2.0, 1e-3)
    assert np.abs(Network.total(fast) - tau_c).max() <= 1e-8 * np.abs(tau_c).max()
    _, nl = integrate_homogeneous(Network(30.8, 185.0, 28.0, 0.62, 0.01), lambda _t: g, 2.0, 1e-3)
    assert nl[1, 6] == lin[1, 6] and np.all(np.abs(nl[2:, 6]) < np.abs(lin[2:, 6])) and np.all(nl[1:, 6] > 0)
    _, tiny = integrate_homogeneous(Network(30.8, 185.0, 28.0, 0.62, 1e-12), lambda _t: g, 2.0, 1e-3)
    np.testing.assert_allclose(tiny, lin, rtol=1e-9, atol=1e-9)
    with pytest.raises(ValueError, match="non-negative"):
        Network(1.0, 1.0, 1.0, -1.0)


def test_indentation_presets_run_laws_without_an_exponential_update_by_backward_euler():
    """The indentation presets' exponential update is the Maxwell law's: a shear-thinning
    or network cell runs with backward Euler and records it (the setting at its default is
    left out of the run's settings), while the Maxwell cell records the exponential update;
    asked for directly, the solver still refuses the mismatch."""
    from oracle.experiments.indent import IndentProtocol, run_indent
    from oracle.materials import scheme_of, with_time_scheme

    cell = IndentProtocol(G=185.0, mu=30.8, gamma=31e-6)
    plain = run_indent(cell, resolution="coarse", steps_per_stroke=40)
    assert plain.status == "ok" and plain.resolution["time_scheme"] == "exponential"
    for e in (Effects(shear_b=0.3), Effects(network_G=28.0)):
        r = run_indent(cell, resolution="coarse", steps_per_stroke=40, effects=e)
        assert r.status == "ok" and "time_scheme" not in r.resolution, e.active()
    law = Network(1.0, 2.0, G_n=1.0, k0=1.0)
    assert scheme_of(law, "exponential") == "euler" and scheme_of(Maxwell(1.0, 2.0), "exponential") == "exponential"
    with pytest.raises(ParameterError, match="Maxwell law only"):
        with_time_scheme(law, "exponential")


def test_indentation_stiffness_is_the_integral_slope_of_its_curve(table1_indent):
    """The stiffness is the slope of the line closest to F(Δ) in the integral sense, so it
    does not lean towards depths where samples are dense: on a convex curve sampled ten
    times more densely over its first tenth it is the continuous least-squares slope, where
    one weight per sample is off by 2 %; and a run's stiffness is that slope of its own
    loading history."""
    from oracle.experiments.indent import loading_slope

    d = np.unique(np.concatenate([np.linspace(0, 1, 21), np.linspace(0, 0.1, 41)]))
    F = 2 * d + 0.3 * d**2  # continuous slope over [0, 1]: 2 + 0.3
    assert loading_slope(d, F) == pytest.approx(2.3, rel=2e-4)
    assert abs(np.polyfit(d, F, 1)[0] / 2.3 - 1) > 0.015
    r = table1_indent
    load = r.t <= r.protocol.t_turn * (1 + 1e-12)
    assert r.stiffness == pytest.approx(loading_slope(r.depth[load], r.force[load]), rel=1e-12)
