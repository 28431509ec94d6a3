"""Synthetic data sets for the loop: oracle runs with known effects, plus noise."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from oracle.effects import Effects
from oracle.experiments.aspiration import aspirate
from oracle.experiments.indent import IndentProtocol, run_indent
from oracle.settings import with_nucleus_mesh

from .forward import NUCLEUS_MESH
from .measurements import Measurements


def synthetic_aspiration(mu: float = 100.0, gamma: float = 27e-6, effects: Effects | None = None,
                         pressures=(40.0, 80.0, 160.0, 320.0), heldout=(), R_p: float | tuple = 2e-6,
                         R_cell: float = 4.25e-6, n_times: int = 6, sigma_um: float = 0.05, seed: int = 0,
                         resolution: str = "default", edge: float = 0.25, material=None,
                         label: str = "", nucleus_mesh: str = NUCLEUS_MESH) -> Measurements:
    """L_p(t) at ``n_times`` times per pressure (10–85 % of each run's entry), from the
    oracle with the given effects (or a ``material`` of the caller's own), with Gaussian
    noise of ``sigma_um``. Pressures in ``heldout`` get role heldout. ``R_p`` may be a
    tuple of pipette radii: every pressure with each. A nucleus among the ``effects`` is
    meshed as ``nucleus_mesh`` (:attr:`Forward.nucleus_mesh`). Labelled synthetic."""
    rng = np.random.default_rng(seed)
    rows = {k: [] for k in ("kind", "dP", "R_p", "R_cell", "t", "value", "sigma", "role", "source")}
    radii = tuple(R_p) if np.ndim(R_p) else (R_p,)
    res = with_nucleus_mesh(resolution, effects, nucleus_mesh)
    for R_p, dP in ((r, p) for r in radii for p in list(pressures) + list(heldout)):
        r = aspirate(R_p, R_cell, dP, mu, gamma, edge=edge, effects=effects, resolution=res, material=material)
        if r.status == "failed" or len(r.t) < 2:
            raise ValueError(f"synthetic aspiration at {dP:g} Pa, R_p {R_p * 1e6:g} µm failed ({r.scaled.reason})")
        # an entered or a held (blocked) cell: samples over its run
        ts = np.linspace(0.10, 0.85, n_times) * r.t[-1]
        Lp = np.interp(ts, r.t, r.Lp) * 1e6 + sigma_um * rng.standard_normal(n_times)
        for t, v in zip(ts, Lp):
            rows["kind"].append("Lp")
            rows["dP"].append(dP)
            rows["R_p"].append(R_p)
            rows["R_cell"].append(R_cell)
            rows["t"].append(float(t))
            rows["value"].append(max(float(v), 1e-3))
            rows["sigma"].append(sigma_um)
            rows["role"].append("heldout" if dP in heldout else "fit")
            rows["source"].append(f"synthetic ({label or (effects.active() if effects else 'base')}, seed {seed})")
    mesh_note = f" ({nucleus_mesh} nucleus)" if effects is not None and effects.nucleus else ""
    note = (f"SYNTHETIC: oracle aspiration at mu={mu:g} Pa s, gamma={gamma:g} N/m, "
            f"R_p={'/'.join(f'{r * 1e6:g}' for r in radii)} um, effects="
            f"{(effects or Effects()).as_dict()}, resolution {resolution}{mesh_note}, noise sd {sigma_um} um, seed {seed}")
    return Measurements.from_rows(rows, [note])


# Table 1 of Bathe et al. 2002: the fMLP levels (M) with the paper's G (Pa) and μ (Pa·s),
# λ = μ/G = 1/6 s at every level
TABLE1_LEVELS = ((0.0, 185.0, 30.8), (1e-9, 625.0, 104.0), (1e-6, 1350.0, 225.0))


def synthetic_indentation(levels=TABLE1_LEVELS, gamma: float = 31e-6, effects: Effects | None = None,
                          n_per_stroke: int = 8, sigma_rel: float = 0.02, heldout_every: int = 0, seed: int = 0,
                          resolution: str = "default", steps_per_stroke: int = 300, R_cell: float = 4e-6,
                          label: str = "", nucleus_mesh: str = NUCLEUS_MESH) -> Measurements:
    """Indentation force curves (Worthen 1989 protocol) of cells at the fMLP ``levels``
    ((c in M, G in Pa, μ in Pa·s) each), from the oracle with the given effects at each
    level's c: the force at ``n_per_stroke`` times on the loading stroke (10–100 % of it)
    and as many on the unloading one (10–80 %: the indenter leaves the cell near the
    end), with Gaussian noise of ``sigma_rel`` × that level's peak force. Every
    ``heldout_every``-th row (0: none) gets role heldout. A nucleus is meshed as
    ``nucleus_mesh``. Labelled synthetic."""
    rng = np.random.default_rng(seed)
    rows = {k: [] for k in ("kind", "dP", "R_p", "R_cell", "t", "value", "sigma", "role", "source", "fmlp")}
    base = effects or Effects()
    res = with_nucleus_mesh(resolution, base, nucleus_mesh, "indent")
    for c, G, mu in levels:
        r = run_indent(IndentProtocol(G=G, mu=mu, gamma=gamma, R_cell=R_cell), resolution=res,
                       steps_per_stroke=steps_per_stroke, effects=replace(base, fmlp_M=float(c)))
        if r.status != "ok":
            raise ValueError(f"synthetic indentation at {c:g} M fMLP failed ({r.reason})")
        t_turn = r.protocol.t_turn
        ts = np.concatenate([np.linspace(0.1, 1.0, n_per_stroke), 1.0 + np.linspace(0.1, 0.8, n_per_stroke)]) * t_turn
        sd = sigma_rel * float(np.max(r.force)) * 1e9
        F = np.interp(ts, r.t, r.force) * 1e9 + sd * rng.standard_normal(len(ts))
        for t, v in zip(ts, F):
            i = len(rows["kind"])
            rows["kind"].append("force")
            rows["dP"].append(float("nan"))
            rows["R_p"].append(float("nan"))
            rows["R_cell"].append(R_cell)
            rows["t"].append(float(t))
            rows["value"].append(float(v))
            rows["sigma"].append(sd)
            rows["role"].append("heldout" if heldout_every and i % heldout_every == heldout_every - 1 else "fit")
            rows["source"].append(f"synthetic ({label or (effects.active() if effects else 'base')}, seed {seed})")
            rows["fmlp"].append(float(c))
    note = (f"SYNTHETIC: oracle indentation (Worthen 1989 protocol) at (fMLP M, G Pa, mu Pa s) = {list(levels)}, "
            f"gamma={gamma:g} N/m, effects={base.as_dict()}, resolution {resolution}, {steps_per_stroke} steps per "
            f"stroke, noise sd {sigma_rel:g} of each level's peak force, seed {seed}")
    return Measurements.from_rows(rows, [note])
