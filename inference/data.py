"""Measured (and synthetic) indentation data sets under data/measured/, read with checks.

File formats (CSV, ``#`` comment lines carry the source, status and assumptions, and are
kept as the data set's ``notes``):

* stiffness: columns ``fmlp_M, stiffness_nN_per_um, sd_rel_assumed`` (one row per fMLP
  level; sd_rel_assumed is the assumed relative standard error of the mean stiffness);
* cortical tension: columns ``source, gamma_pN_per_um, status, method``;
* force curves: columns ``fmlp_M, t_s, force_nN, sd_rel`` (one row per sample; the noise
  is multiplicative: log F_obs = log F + N(0, sd_rel²)).

Everything is returned in SI (N/m, N, s). Bad files raise :class:`DataError` with one
clear line: missing columns, non-numeric values, NaN, non-positive stiffness or force.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field

import numpy as np


class DataError(ValueError):
    """A measured-data file cannot be used (one clear line)."""


def _read(path, need):
    try:
        with open(path, newline="") as fh:
            lines = fh.read().splitlines()
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror or exc})") from None
    notes = [ln[1:].strip() for ln in lines if ln.startswith("#")]
    body = [ln for ln in lines if ln.strip() and not ln.startswith("#")]
    rows = list(csv.DictReader(body))
    if not rows:
        raise DataError(f"{path}: no data rows")
    missing = [c for c in need if c not in rows[0]]
    if missing:
        raise DataError(f"{path}: missing column(s) {', '.join(missing)} (need {', '.join(need)})")
    return rows, notes


def _num(path, i, row, name, positive=False, allow_zero=False):
    text = row.get(name)
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise DataError(f"{path}: row {i}: {name} is not a number ({text!r})") from None
    if math.isnan(v) or math.isinf(v):
        raise DataError(f"{path}: row {i}: {name} is {text} (must be finite)")
    if positive and not (v > 0 or (allow_zero and v == 0)):
        raise DataError(f"{path}: row {i}: {name} must be {'non-negative' if allow_zero else 'positive'}, got {v:g}")
    return v


@dataclass
class StiffnessData:
    fmlp: np.ndarray  # M
    k: np.ndarray  # N/m
    sd: np.ndarray  # N/m (assumed standard error)
    notes: list = field(default_factory=list)
    path: str = ""


@dataclass
class CurveData:
    fmlp: np.ndarray  # (n_levels,) M
    t: list  # per level, s
    force: list  # per level, N
    sd_rel: list  # per level
    notes: list = field(default_factory=list)
    path: str = ""


def read_stiffness(path) -> StiffnessData:
    rows, notes = _read(path, ("fmlp_M", "stiffness_nN_per_um", "sd_rel_assumed"))
    f, k, s = [], [], []
    for i, r in enumerate(rows, start=1):
        f.append(_num(path, i, r, "fmlp_M", positive=True, allow_zero=True))
        k.append(_num(path, i, r, "stiffness_nN_per_um", positive=True) * 1e-3)
        s.append(_num(path, i, r, "sd_rel_assumed", positive=True))
    order = np.argsort(f)
    f, k, s = np.array(f)[order], np.array(k)[order], np.array(s)[order]
    if len(np.unique(f)) != len(f):
        raise DataError(f"{path}: repeated fMLP level")
    return StiffnessData(f, k, k * s, notes, str(path))


def read_tensions(path) -> tuple[np.ndarray, list]:
    rows, notes = _read(path, ("source", "gamma_pN_per_um"))
    g = np.array([_num(path, i, r, "gamma_pN_per_um", positive=True) for i, r in enumerate(rows, start=1)]) * 1e-6
    return g, notes


def read_curves(path) -> CurveData:
    rows, notes = _read(path, ("fmlp_M", "t_s", "force_nN", "sd_rel"))
    by = {}
    for i, r in enumerate(rows, start=1):
        lev = _num(path, i, r, "fmlp_M", positive=True, allow_zero=True)
        t = _num(path, i, r, "t_s", positive=True, allow_zero=True)
        F = _num(path, i, r, "force_nN", positive=True) * 1e-9
        s = _num(path, i, r, "sd_rel", positive=True)
        by.setdefault(lev, []).append((t, F, s))
    levels = np.array(sorted(by))
    out = CurveData(levels, [], [], [], notes, str(path))
    for lev in levels:
        a = np.array(sorted(by[lev]))
        out.t.append(a[:, 0])
        out.force.append(a[:, 1])
        out.sd_rel.append(a[:, 2])
    return out


def tension_prior(path, inflate: float = 2.0, floor: float = 0.1) -> dict:
    """Log-normal prior on γ from the literature values: median = their geometric mean,
    log-sd = ``inflate`` × their log-sd (at least ``floor``). The inflation is an
    assumption: the values come from different methods and none from stimulated cells."""
    g, notes = read_tensions(path)
    lg = np.log(g)
    sd = max(float(np.std(lg, ddof=1)) if len(g) > 1 else 0.0, floor) * inflate
    return dict(median=float(np.exp(lg.mean())), log_sd=sd, n=int(len(g)), inflate=inflate, path=str(path))
