"""``transit calibrate`` and ``transit loop``: Bayesian calibration of (G, μ, γ) per fMLP
level, and the closed loop (attached to the one ``transit`` entry point by ``transit.cli``)."""

from __future__ import annotations

import math
import sys

from oracle.settings import RESOLUTIONS

from .guard import (EXIT_FAILED, EXIT_MISFIT, SEED, RawEpilogFormatter, add_force, add_json, check_output_dir, integer,
                    number)


def cmd_calibrate(args, emit, CLIError):
    from inference.calibrate import calibrate

    s = calibrate(args.data, args.model, args.out, emulator=args.emulator, tensions=args.tensions,
                  nwalkers=args.walkers, max_steps=args.max_steps, check_every=args.check_every, seed=args.seed,
                  figures=not args.no_figures, force=args.force)
    ppc = s["ppc"]
    lines = [f"{args.out}: model '{args.model}', {s['mcmc']['n_steps']} steps x {s['mcmc']['nwalkers']} walkers, "
             f"acceptance {s['mcmc']['acceptance_fraction']:.2f}, {s['mcmc']['gate']}"]
    for row in s["levels"]:
        g, m, t = row["G_Pa"], row["mu_Pa_s"], row["gamma_pN_per_um"]
        lines.append(f"  {row['fmlp_M']:g} M: G {g['median']:.4g} [{g['lo95']:.4g}, {g['hi95']:.4g}] Pa, "
                     f"mu {m['median']:.4g} [{m['lo95']:.4g}, {m['hi95']:.4g}] Pa s, "
                     f"gamma {t['median']:.3g} [{t['lo95']:.3g}, {t['hi95']:.3g}] pN/um")
        if "fold_G" in row:
            f = row["fold_G"]
            lines.append(f"      fold change of G {f['median']:.3g} [{f['lo95']:.3g}, {f['hi95']:.3g}]")
    lines.append(f"  posterior predictive check: chi2 {ppc['chi2']:.3g} on {ppc['n']} data points, "
                 f"p = {ppc['p_value']:.3g}, max |z| {ppc['max_abs_z']:.3g}")
    if not s["converged"]:
        lines.append("  WARNING: the chain did not pass the convergence gate; the intervals above are not reliable")
    emit(s, args.json, lines)
    if ppc["misfit"]:
        sys.stderr.write(f"transit: warning: MISFIT: the model does not explain the data (chi2 {ppc['chi2']:.3g} on "
                         f"{ppc['n']} points, p = {ppc['p_value']:.2g} < {ppc['threshold_p']:g}); the intervals "
                         "describe a model the data reject (check the units of the data; --allow-misfit accepts)\n")
        if not args.allow_misfit:
            return EXIT_MISFIT
    return 0 if s["converged"] else EXIT_FAILED


def _mu_prior(text: str, CLIError, flag: str = "--mu-prior"):
    """MEDIAN,LOG_SD of a log-normal prior, both positive and finite (CLIError otherwise)."""
    unit = "s" if "lambda" in flag else "Pa s"
    try:
        med, lsd = (float(v) for v in text.split(","))
    except ValueError:
        raise CLIError(f"{flag} must be MEDIAN,LOG_SD ({unit}, dimensionless), got {text!r}") from None
    if not (math.isfinite(med) and math.isfinite(lsd) and med > 0 and lsd > 0):
        raise CLIError(f"{flag}: median and log-sd must be positive and finite, got {text!r}")
    return med, lsd


def cmd_loop(args, emit, CLIError):
    from inference.calibrate import DEFAULT_EMULATOR, DEFAULT_TENSIONS, DEFAULT_TRANSIT_EMULATOR
    from inference.data import tension_prior
    from inference.loop import default_prior, read_measurements, run_loop, write_report
    from oracle.resources import shipped

    tensions = args.tensions or shipped(DEFAULT_TENSIONS)
    check_output_dir(args.out, force=args.force, inputs=[args.data, tensions, args.emulator, args.transit_emulator])
    data = read_measurements(args.data)
    tp = tension_prior(tensions)
    prior = default_prior(log_gamma=(math.log(tp["median"]), tp["log_sd"]))
    if args.mu_prior:
        med, lsd = _mu_prior(args.mu_prior, CLIError)
        prior.gaussian["log_mu"] = (math.log(med), lsd)
    try:
        G = math.inf if args.G == "inf" else None if args.G == "fit" else float(args.G)
    except ValueError:
        raise CLIError(f"--G must be a modulus in Pa, inf or fit, got {args.G!r}") from None
    if G is not None and not G > 0:
        raise CLIError(f"--G must be positive, got {args.G!r}")
    if args.discretisation and RESOLUTIONS.index(args.discretisation) <= RESOLUTIONS.index(args.resolution):
        raise CLIError(f"--discretisation must be finer than --resolution {args.resolution}, got {args.discretisation}")
    if args.carry != "refit" and not args.discretisation:
        raise CLIError("--carry needs --discretisation")
    em = None
    if args.indent_model == "emulator":
        from surrogate.indent import IndentEmulator
        from surrogate.transit_errors import SurrogateError

        try:
            em = IndentEmulator.load(args.emulator or shipped(DEFAULT_EMULATOR))
        except (OSError, SurrogateError) as exc:
            raise CLIError(f"--emulator: {exc}") from None
    elif args.emulator:
        raise CLIError("--emulator needs --indent-model emulator")
    tem = None
    if args.transit_model == "surrogate":
        from surrogate.transit import TransitEmulator
        from surrogate.transit_errors import SurrogateError

        try:
            tem = TransitEmulator.load(args.transit_emulator or shipped(DEFAULT_TRANSIT_EMULATOR))
        except (OSError, SurrogateError) as exc:
            raise CLIError(f"--transit-emulator: {exc}") from None
    elif args.transit_emulator:
        raise CLIError("--transit-emulator needs --transit-model surrogate")
    if args.lambda_prior:
        med, lsd = _mu_prior(args.lambda_prior, CLIError, "--lambda-prior")
        if G is not None:
            raise CLIError("--lambda-prior needs --G fit (a relaxation time μ/G of a fitted modulus)")
        prior.gaussian["log_lambda"] = (math.log(med), lsd)
    rep = run_loop(data, G=G, prior=prior, resolution=args.resolution, indent_resolution=args.resolution,
                   shear_rate_ref=args.shear_rate_ref, indent_emulator=em, max_effects=args.max_effects,
                   indent_steps=args.indent_steps, max_refits=args.max_refits,
                   workers=args.workers, transit_emulator=tem,
                   discretisation=args.discretisation, carry_mode=args.carry,
                   progress=None if args.json else (lambda m: print("  " + m, flush=True))).to_dict()
    files = write_report(rep, data, args.out)
    rep["files"] = files
    a, b = rep["after"], rep["base"]
    lines = [f"{args.out}: {rep['verdict']}",
             f"  chi2/dof {b['chi2_dof']:.3g} -> {a['chi2_dof']:.3g} (fitted rows); report {files['markdown']}"]
    emit(rep, args.json, lines)
    return 0


LOOP_COLUMNS = """data columns (CSV, UTF-8, '#' lines are notes; one row per measurement):
  kind       Lp (aspirated length, um, at t_s) | mu_app (apparent viscosity, Pa s, m = 6 relation) |
             stiffness (indentation stiffness, nN/um, Worthen 1989 protocol) | force (indentation force, nN, at t_s) |
             threshold_dP (entry threshold, Pa) | recovery_s (recovery time, s, aspect0 -> aspect_end) |
             recovery_Tmu (the recovery's Newtonian-drop tension/viscosity, um/s) |
             transit_s (transit time, s, first to last contact); definitions in docs/loop.md
  dP_Pa      excess pressure (Pa; Lp, mu_app and transit_s rows)
  R_p_um     pipette radius (um; Lp, mu_app and threshold_dP rows, below R_cell_um)
  R_cell_um  cell radius (um)
  t_s        time (s; Lp and force rows)
  value      the measurement, in the unit of its kind
  sigma      its standard error (same unit; for mu_app and stiffness read as sigma/value on log value)
  role       fit | heldout (held-out rows are predicted, not fitted)
  source     where the value comes from (a repeated kind + conditions + source is refused)
  fmlp_M     optional: fMLP concentration (M), 0 when absent
  aspect0, aspect_end          recovery_s, recovery_Tmu rows: the released cell's aspect ratio and the one timed to
  R_min_um, a_um[, R_cap_um]   transit_s rows: throat radius, the constriction's radius of curvature and the
                               straight sections' radius (default 1.25 R_cell), um"""


def add_parsers(sub, wrap):
    pl = sub.add_parser("loop", help="closed loop: fit, find the residual, trace it to an effect, add it, report",
                        epilog=LOOP_COLUMNS, formatter_class=RawEpilogFormatter)
    pl.add_argument("--data", required=True, help="loop measurement CSV (columns below)")
    pl.add_argument("--out", required=True, help="output directory (report.json, report.md, residuals.png)")
    add_force(pl, "the files in --out")
    pl.add_argument("--G", default="inf",
                    help="cell modulus in Pa, inf for the liquid drop, or fit: fitted, one per fMLP level "
                         "(indentation force curves)")
    pl.add_argument("--mu-prior", help="log-normal prior on mu as MEDIAN,LOG_SD (Pa s, dimensionless; e.g. from an "
                                       "indentation calibration)")
    pl.add_argument("--lambda-prior", help="with --G fit: log-normal prior on the relaxation time lambda = mu/G as "
                                           "MEDIAN,LOG_SD (s, dimensionless; e.g. 0.1667,0.05 for the paper's 1/6 s); "
                                           "the relaxation_time candidate then tests a lambda other than it")
    pl.add_argument("--transit-model", choices=["fe", "surrogate"], default="fe",
                    help="transit_s rows from FE runs or from the transit surrogate (the paper's cell only; its "
                         "predictive variance joins the rows')")
    pl.add_argument("--transit-emulator", help="with --transit-model surrogate: the surrogate (default: the shipped "
                                               "data/transit_surrogate.h5)")
    pl.add_argument("--workers", type=integer(1, 64), default=1,
                    help="processes for the loop's FE runs (the report is the same for any number)")
    pl.add_argument("--max-effects", type=integer(1, 5), default=3,
                    help="the most effects the stepwise loop adds, one per stage")
    pl.add_argument("--max-refits", type=integer(0, 8), default=4,
                    help="candidates refitted per stage, in order of their score (a refit is a full fit with "
                         "the effect's size free)")
    pl.add_argument("--indent-steps", type=integer(20, 2000), default=100,
                    help="time steps per indentation stroke of stiffness and force rows (a Newtonian cell's "
                         "coarse stiffness is 3.5-4.9 %% above its 300-step value at 100)")
    pl.add_argument("--tensions", help="literature tensions for the gamma prior (default: the shipped "
                                       "data/measured/cortical_tension.csv)")
    pl.add_argument("--shear-rate-ref", type=number(0.0, lo_open=True, unit="1/s"), default=1.0,
                    help="rate (1/s) at which a shear-thinning cell's viscosity is its mu")
    pl.add_argument("--resolution", choices=RESOLUTIONS, default="coarse", help="FE resolution of the fits")
    pl.add_argument("--discretisation", choices=RESOLUTIONS[1:],
                    help="a finer resolution: add the oracle's discretisation error at the base fit (fine minus "
                         "--resolution) to each row's variance before testing for misfit, and carry the chosen "
                         "refit there (--carry)")
    pl.add_argument("--carry", choices=["refit", "correct"], default="refit",
                    help="with --discretisation: refit and profile the chosen effect at that resolution, "
                         "or correct the coarse model towards it (first order, trust-region walk; cheaper, approximate)")
    pl.add_argument("--indent-model", choices=["fe", "emulator"], default="fe",
                    help="indentation rows from FE runs or from the indentation emulator (the paper's cell "
                         "and the fMLP-dependent relaxation time only: the other candidates are skipped)")
    pl.add_argument("--emulator", help="with --indent-model emulator: the emulator (default: the shipped "
                                       "data/indent_emulator.h5)")
    add_json(pl)
    pl.set_defaults(func=wrap(cmd_loop))

    pc = sub.add_parser("calibrate", help="posterior of G, mu, gamma per fMLP level from indentation data or "
                                          "capillary transit times (emcee)")
    pc.add_argument("--data", action="append", required=True,
                    help="stiffness CSV (fmlp_M, stiffness_nN_per_um, sd_rel_assumed) or force-curve CSV (fmlp_M, "
                         "t_s, force_nN, sd_rel), e.g. data/measured/worthen1989_stiffness.csv (repeatable); or one "
                         "transit-time CSV (fmlp_M, R_cell_um, R_min_um, a_um, dP_Pa, status passed|blocked, T_s, "
                         "T_max_s, sd_rel), fitted with the transit surrogate")
    pc.add_argument("--model", choices=["paper", "shared", "free"], default="paper",
                    help="paper: lambda = 1/6 s and gamma = 31 pN/um fixed; shared: lambda, gamma shared and free; "
                         "free: G, mu, gamma per level")
    pc.add_argument("--out", required=True,
                    help="output directory; a chain of the same posterior there is resumed, anything else needs --force")
    add_force(pc, "the calibration files in --out")
    pc.add_argument("--allow-misfit", action="store_true",
                    help="exit 0 even when the posterior predictive check rejects the model (p < 0.001)")
    pc.add_argument("--emulator", help="indentation emulator (default: the shipped data/indent_emulator.h5); with "
                                       "transit-time data the transit surrogate (default: data/transit_surrogate.h5)")
    pc.add_argument("--tensions", help="literature tensions for the gamma prior (default: the shipped "
                                       "data/measured/cortical_tension.csv)")
    pc.add_argument("--walkers", type=integer(4, 10_000), default=32, help="emcee walkers (at least twice the parameters)")
    pc.add_argument("--max-steps", type=integer(1, 10_000_000), default=20000, help="longest chain (steps)")
    pc.add_argument("--check-every", type=integer(1, 10_000_000), default=1000, help="steps between convergence checks")
    pc.add_argument("--seed", type=SEED, default=0, help="random seed")
    pc.add_argument("--no-figures", action="store_true", help="skip corner.png and predictive.png")
    add_json(pc)
    pc.set_defaults(func=wrap(cmd_calibrate))
