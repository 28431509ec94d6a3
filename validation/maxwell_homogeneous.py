"""Homogeneous-deformation checks of the Maxwell law (issue: FE oracle II).

The law as the solver uses it (``oracle.materials.Maxwell`` with the same push-forward
and backward-Euler update, driven by ``integrate_homogeneous``) against closed forms of
the upper-convected Maxwell model under homogeneous uniaxial extension:

1. step and relaxation: a fast stretch to s = 1.5 (rate 100/λ), then held: the stress
   decays as exp(-t/λ) from its value after the step, which tends to the elastic
   G (B - I) as the rate grows;
2. constant-rate loading then unloading (rate ±0.3/λ for λ each);
3. limits: G → ∞ gives τ = 2μD at every step; μ → ∞ gives τ = G (B - I) (neo-Hookean).

The same checks for the corotational (Jaumann) law, the incremental form of the paper's
updated-Lagrangian Hencky formulation (elastic limit in extension: N1 = 3 G ln s), plus
start-up of simple shear for both laws against the matrix exponential of the continuous
law (``oracle.materials.homogeneous_closed_form``).

Writes docs/validation/maxwell_homogeneous.{md,json}.

    python -m validation.maxwell_homogeneous
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from oracle.materials import (Maxwell, homogeneous_closed_form, integrate_homogeneous,  # noqa: E402
                              uniaxial_extension_closed_form)

OUT = ROOT / "docs" / "validation"
LAW = Maxwell(mu=30.8, G=185.0, rate="upper")  # Table 1, fMLP 0 (Pa s, Pa): λ = 1/6 s
COROT = Maxwell(mu=30.8, G=185.0, rate="corotational")


def ext(rate):
    return np.array([-0.5 * rate, 0.0, 0.0, rate, -0.5 * rate])


def n1(tau):
    return tau[..., 1] - tau[..., 0]


def step_relax(dt_frac, law=LAW):
    lam = law.relaxation_time
    rate = 100.0 / lam
    s = 1.5
    t1 = math.log(s) / rate
    t_end = t1 + 3.0 * lam
    dt = lam * dt_frac
    # loading resolved with 200 steps whatever dt is (the step is 'instantaneous')
    dt1 = t1 / 200
    t_a, tau_a = integrate_homogeneous(law, lambda t: ext(rate), t1, dt1)
    t_b, tau_b = integrate_homogeneous(law, lambda t: ext(0.0), t_end - t1, dt, tau0=tau_a[-1])
    exact_a = uniaxial_extension_closed_form(law, rate, t_a)
    exact_b = exact_a[-1][None, :] * np.exp(-t_b / lam)[:, None]
    elastic = law.G * (s**2 - 1.0 / s) if law.rate == "upper" else 3.0 * law.G * math.log(s)
    err_a = float(abs(n1(tau_a[-1]) - n1(exact_a[-1])) / abs(n1(exact_a[-1])))
    i = np.searchsorted(t_b, [lam, 2 * lam, 3 * lam - 1e-12])
    err_b = float(np.max(np.abs(n1(tau_b[i]) - n1(exact_b[i])) / np.abs(n1(exact_b[i]))))
    return dict(dt_over_lambda=dt_frac, N1_after_step=float(n1(tau_a[-1])), N1_after_step_exact=float(n1(exact_a[-1])),
                N1_elastic_limit=elastic, err_step=err_a, err_relax_at_1_2_3_lambda=err_b,
                ratio_at_lambda=float(n1(tau_b[i[0]]) / n1(tau_a[-1])), ratio_exact=math.exp(-1.0))


def load_unload(dt_frac, law=LAW):
    lam = law.relaxation_time
    rate = 0.3 / lam
    dt = lam * dt_frac
    t_a, tau_a = integrate_homogeneous(law, lambda t: ext(rate), lam, dt)
    t_b, tau_b = integrate_homogeneous(law, lambda t: ext(-rate), lam, dt, tau0=tau_a[-1])
    ex_a = uniaxial_extension_closed_form(law, rate, t_a)
    ex_b = uniaxial_extension_closed_form(law, -rate, t_b, tau0=ex_a[-1])
    scale = np.abs(n1(ex_a)).max()
    err = max(np.abs(n1(tau_a) - n1(ex_a)).max(), np.abs(n1(tau_b) - n1(ex_b)).max()) / scale
    err_comp = max(np.abs(tau_a - ex_a).max(), np.abs(tau_b - ex_b).max()) / np.abs(ex_a).max()
    return dict(dt_over_lambda=dt_frac, N1_peak=float(n1(ex_a[-1])), N1_end=float(n1(ex_b[-1])),
                max_err_N1_rel_peak=float(err), max_err_components_rel=float(err_comp))


def limits(dt_frac, law=LAW):
    lam = law.relaxation_time
    rate = 1.0 / lam
    dt = lam * dt_frac
    newt = Maxwell(law.mu, math.inf, law.rate)
    t, tau = integrate_homogeneous(newt, lambda t: ext(rate), lam, dt)
    err_newt = float(np.abs(tau[1:] - 2 * LAW.mu * np.array([-0.5 * rate, rate, 0.0, -0.5 * rate])).max()
                     / (2 * LAW.mu * rate))
    el = Maxwell(math.inf, law.G, law.rate)
    t, tau = integrate_homogeneous(el, lambda t: ext(rate), math.log(2.0) / rate, dt * math.log(2.0))
    s = np.exp(rate * t)
    exact = law.G * (s**2 - 1.0 / s) if law.rate == "upper" else 3.0 * law.G * np.log(s)
    err_el = float(np.abs(n1(tau) - exact).max() / np.abs(exact).max())
    return dict(dt_over_lambda=dt_frac, newtonian_max_rel_err=err_newt, elastic_stretch=2.0,
                elastic_max_rel_err_N1=err_el)


def shear_startup(dt_frac, law):
    """Start-up of simple shear (u_r = k z) at λk = 3 for 4λ, against the exact solution."""
    lam = law.relaxation_time
    k = 3.0 / lam
    g = np.array([0.0, k, 0.0, 0.0, 0.0])
    t, tau = integrate_homogeneous(law, lambda t: g, 4 * lam, lam * dt_frac)
    idx = np.linspace(0, len(t) - 1, 41).astype(int)
    exact = homogeneous_closed_form(law, g, t[idx])
    err = float(np.abs(tau[idx] - exact).max() / np.abs(exact).max())
    steady = law.mu * k / (1 + (lam * k) ** 2) if law.rate == "corotational" else law.mu * k
    return dict(dt_over_lambda=dt_frac, tau_rz_end=float(tau[-1, 2]), tau_rz_end_exact=float(exact[-1, 2]),
                tau_rz_steady=steady, max_err_rel=err)


def _extension_rows(part, limit_name, elastic_law):
    """Table rows of the extension checks (step, relaxation, load/unload, limits)."""
    L = []
    for r in part["step_relax"]:
        L.append(f"| step to s = 1.5 at 100/λ: N1 after the step (Pa) | {r['dt_over_lambda']:g} | "
                 f"{r['N1_after_step']:.2f} | {r['N1_after_step_exact']:.2f} ({limit_name} {r['N1_elastic_limit']:.2f}) "
                 f"| {r['err_step']:.2e} |")
        L.append(f"| relaxation: N1(λ)/N1(0) | {r['dt_over_lambda']:g} | {r['ratio_at_lambda']:.5f} | "
                 f"{r['ratio_exact']:.5f} | max over t = λ, 2λ, 3λ: {r['err_relax_at_1_2_3_lambda']:.2e} |")
    for r in part["load_unload"]:
        L.append(f"| load (0.3/λ for λ) then unload: N1 history (peak {r['N1_peak']:.2f} Pa, end {r['N1_end']:.2f} Pa) "
                 f"| {r['dt_over_lambda']:g} | | | max {r['max_err_N1_rel_peak']:.2e} of peak "
                 f"(components {r['max_err_components_rel']:.2e}) |")
    for r in part["limits"]:
        L.append(f"| G → ∞: τ = 2μD | {r['dt_over_lambda']:g} | | | {r['newtonian_max_rel_err']:.1e} |")
        L.append(f"| μ → ∞: N1 = {elastic_law} up to s = 2 | {r['dt_over_lambda']:g} | | | "
                 f"{r['elastic_max_rel_err_N1']:.2e} |")
    return L


ORDER_DT = (0.1, 0.05, 0.025, 0.0125)  # dt/λ of the order study


def observed_orders() -> list[dict]:
    """Both schemes (backward Euler, exponential) and both rates: the errors of the shear
    start-up and of the load/unload extension at the steps :data:`ORDER_DT`, and the
    observed orders log2(e(dt)/e(dt/2))."""
    rows = []
    for rate in ("upper", "corotational"):
        for scheme in ("euler", "exponential"):
            law = Maxwell(LAW.mu, LAW.G, rate, scheme)
            for check, err in (("shear start-up λk = 3", lambda f: shear_startup(f, law)["max_err_rel"]),
                               ("load/unload 0.3/λ (N1)", lambda f: load_unload(f, law)["max_err_N1_rel_peak"])):
                e = np.array([err(f) for f in ORDER_DT])
                if e.max() < 1e-12:  # exact at every step (corotational extension: no spin)
                    orders = []
                else:
                    orders = np.log2(e[:-1] / e[1:]).tolist()
                rows.append(dict(rate=rate, scheme=scheme, check=check, errors=e.tolist(), orders=orders))
    return rows


def main():
    res = dict(law=dict(mu_Pa_s=LAW.mu, G_Pa=LAW.G, lambda_s=LAW.relaxation_time), step_relax=[], load_unload=[],
               limits=[])
    for f in (1e-2, 1e-3):
        res["step_relax"].append(step_relax(f))
        res["load_unload"].append(load_unload(f))
        res["limits"].append(limits(f))
    res["shear_startup_upper"] = [shear_startup(f, LAW) for f in (1e-2, 1e-3)]
    res["corotational"] = dict(step_relax=[step_relax(f, COROT) for f in (1e-2, 1e-3)],
                               load_unload=[load_unload(f, COROT) for f in (1e-2, 1e-3)],
                               limits=[limits(f, COROT) for f in (1e-2, 1e-3)],
                               shear_startup=[shear_startup(f, COROT) for f in (1e-2, 1e-3)])
    res["orders"] = observed_orders()
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "maxwell_homogeneous.json").write_text(json.dumps(res, indent=2))
    L = ["# Maxwell law: homogeneous-deformation checks (generated by validation/maxwell_homogeneous.py)", "",
         f"Law: upper-convected Maxwell, μ = {LAW.mu} Pa·s, G = {LAW.G} Pa, λ = {LAW.relaxation_time:.4f} s; "
         "backward Euler with the old stress pushed forward by the step's F, exactly as in the FE solver. "
         "Uniaxial extension along z; N1 = τ_zz − τ_rr. Acceptance: within 1%.", "",
         "| check | dt/λ | measured | closed form | rel. error |", "|---|---|---|---|---|"]
    L += _extension_rows(res, "elastic limit", "G(s² − 1/s)")
    L += ["", "The error is first order in dt (backward Euler). At dt = λ/100 the loading, unloading and limit "
          "checks are within 0.8%, but relaxation over 3λ is off by 1.3%: the per-step error compounds as "
          "n (dt/λ)²/2 over n steps. At dt = λ/1000 every check is within 0.13%. The FE solver runs the same update "
          "at every quadrature point (the old stress convected with the step's own F after the solve); backward Euler is "
          "L-stable, so dt is not bounded by λ there, and the FE time error is measured by halving dt."]
    L += ["", "Start-up of simple shear (u_r = k z, λk = 3, for 4λ), upper-convected, against the matrix "
          "exponential of the continuous law:", "", "| dt/λ | τ_rz(4λ) (Pa) | exact | max rel. error |", "|---|---|---|---|"]
    for r in res["shear_startup_upper"]:
        L.append(f"| {r['dt_over_lambda']:g} | {r['tau_rz_end']:.3f} | {r['tau_rz_end_exact']:.3f} | {r['max_err_rel']:.2e} |")
    c = res["corotational"]
    L += ["", "## Corotational (Jaumann) law", "",
          "`Maxwell(mu, G, rate=\"corotational\")`: the old stress is rotated by the step's spin (Hughes–Winget "
          "rotation) instead of pushed forward by F. This is the incremental form of the paper's updated-"
          "Lagrangian Hencky formulation: in extension (no spin) it is the linear Maxwell law and its elastic "
          "limit is Hencky, N1 = 3G ln s; in simple shear it thins, τ_rz → μk/(1 + (λk)²).", "",
          "| check | dt/λ | measured | closed form | rel. error |", "|---|---|---|---|---|"]
    L += _extension_rows(c, "Hencky limit", "3G ln s (Hencky)")
    for r in c["shear_startup"]:
        L.append(f"| simple shear start-up λk = 3: τ_rz(4λ) (Pa), steady {r['tau_rz_steady']:.3f} | {r['dt_over_lambda']:g} | "
                 f"{r['tau_rz_end']:.3f} | {r['tau_rz_end_exact']:.3f} | max {r['max_err_rel']:.2e} |")
    L += ["", "## Observed order in dt", "",
          "`Maxwell(..., scheme=\"exponential\")` (`Resolution(time_scheme=\"exponential\")` in the solver) "
          "integrates the law exactly over a step of constant velocity gradient, τ_{n+1} = E F τ_n Fᵀ + "
          "2μ(1 − E) F_½ D F_½ᵀ with E = exp(−dt/λ), the Cayley map F of the step (upper) or its rotation "
          "(corotational) and F_½ that of the half step, the step's gradient taken at its middle; backward Euler "
          "(`\"euler\"`, the default) takes it at the end. Errors (max over the history, relative) at "
          f"dt/λ = {', '.join(f'{f:g}' for f in ORDER_DT)} and the observed orders log2(e(dt)/e(dt/2)) "
          "(acceptance ≥ 1.8):", "",
          "| rate | scheme | check | errors | observed orders |", "|---|---|---|---|---|"]
    for r in res["orders"]:
        orders = ", ".join(f"{o:.2f}" for o in r["orders"]) or "exact (no spin: constant D integrated exactly)"
        L.append(f"| {r['rate']} | {r['scheme']} | {r['check']} | {', '.join(f'{e:.2e}' for e in r['errors'])} | "
                 f"{orders} |")
    L += ["", "The FE solver's surface and mesh still move by the step's velocity (first order), so this is the "
          "order of the stress update, not yet of a whole FE run."]
    (OUT / "maxwell_homogeneous.md").write_text("\n".join(L) + "\n")
    print("\n".join(L))


if __name__ == "__main__":
    main()
