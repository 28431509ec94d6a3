"""Loop measurements: the rows of a data file, their kinds, units and checks."""

from __future__ import annotations

import csv
from dataclasses import dataclass, field

import numpy as np

from oracle.tables import refuse_duplicates

from ..data import DataError, _key_num, _num, _read


KINDS = {"Lp": "aspirated length L_p (µm) at time t_s", "mu_app": "apparent viscosity (Pa·s) by the m = 6 relation",
         "stiffness": "indentation stiffness (nN/µm), Worthen 1989 protocol",
         "force": "indentation force (nN) at time t_s of the Worthen 1989 protocol (loading, then unloading)",
         "threshold_dP": "entry threshold (Pa): the smallest excess pressure at which the cell enters a pipette of "
                         "radius R_p_um",
         "recovery_s": "recovery time (s) of a released cell from aspect ratio aspect0 to aspect_end",
         "recovery_Tmu": "tension over viscosity (µm/s) of the constant-tension Newtonian drop that recovers from "
                         "aspect0 to aspect_end in the cell's recovery time",
         "transit_s": "transit time (s) through a constriction of throat radius R_min_um and curvature radius a_um "
                      "(capillary radius R_cap_um, default 1.25 R_cell) under dP_Pa, first to last contact"}
INDENT_KINDS = ("stiffness", "force")  # rows made by an indentation
PIPETTE_KINDS = ("Lp", "mu_app", "threshold_dP")  # rows with a pipette (R_p, and dP but for the threshold)
RECOVERY_KINDS = ("recovery_s", "recovery_Tmu")  # rows of a released cell's recovery (aspect0, aspect_end)
LOG_KINDS = ("mu_app", "stiffness", "threshold_dP", "recovery_s", "recovery_Tmu", "transit_s")  # relative errors
# the optional condition columns of the newer kinds (NaN where a row does not use them)
CONDITIONS = {"aspect0": ("aspect0", 1.0), "aspect_end": ("aspect_end", 1.0), "R_min": ("R_min_um", 1e-6),
              "a": ("a_um", 1e-6), "R_cap": ("R_cap_um", 1e-6)}


@dataclass
class Measurements:
    """Rows of a loop data file (CSV, ``#`` comment lines are notes). Columns: ``kind``
    (Lp | mu_app | stiffness | force), ``dP_Pa``, ``R_p_um``, ``R_cell_um``, ``t_s`` (Lp and force),
    ``value``, ``sigma`` (standard error, same unit as value; for mu_app and stiffness rows
    it is read as a relative error σ/value on log value), ``role`` (fit | heldout),
    ``source``, and optionally ``fmlp_M`` (the cells' fMLP concentration, M; 0 when the
    column is absent) and ``lab`` (a laboratory or temperature group: every group but the
    first has its own viscosity factor, a stated random effect, :func:`.run.run_loop`). Indentation rows (stiffness, force) use R_cell_um and ignore dP_Pa
    and R_p_um; force rows are read at t_s."""

    kind: np.ndarray
    dP: np.ndarray  # Pa
    R_p: np.ndarray  # m
    R_cell: np.ndarray  # m
    t: np.ndarray  # s
    value: np.ndarray
    sigma: np.ndarray
    role: np.ndarray
    source: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    path: str = ""
    fmlp: np.ndarray | None = None  # M; zeros when not given
    aspect0: np.ndarray | None = None  # recovery rows: the start's aspect ratio
    aspect_end: np.ndarray | None = None  # recovery rows: the aspect ratio timed to
    R_min: np.ndarray | None = None  # transit rows: throat radius (m)
    a: np.ndarray | None = None  # transit rows: the constriction's radius of curvature (m)
    R_cap: np.ndarray | None = None  # transit rows: the straight sections' radius (m)
    lab: np.ndarray | None = None  # the row's laboratory/temperature group ("" when not given)

    def __post_init__(self):
        if self.fmlp is None:
            self.fmlp = np.zeros(len(self.value))
        for k in CONDITIONS:
            if getattr(self, k) is None:
                setattr(self, k, np.full(len(self.value), np.nan))
        if self.lab is None:
            self.lab = np.full(len(self.value), "", dtype=object)

    @classmethod
    def from_rows(cls, rows: dict, notes=(), path: str = "") -> "Measurements":
        """From lists per column (the field names; ``source`` a list of text, ``fmlp``
        optional)."""
        a = {k: np.array(v) if k != "source" else list(v) for k, v in rows.items()}
        return cls(a["kind"], a["dP"], a["R_p"], a["R_cell"], a["t"], a["value"], a["sigma"], a["role"],
                   a["source"], list(notes), path, a.get("fmlp"), **{k: a.get(k) for k in CONDITIONS},
                   lab=np.array(a["lab"], dtype=object) if "lab" in a else None)

    def __len__(self):
        return len(self.value)

    @property
    def log_scale(self) -> np.ndarray:
        """Rows whose error is relative (viscosities, stiffnesses, thresholds and times:
        positive and spread over decades): their residual is taken in log, with σ/value as its standard error.
        Lengths and forces (a force goes to zero as the indenter leaves) are absolute."""
        return np.isin(self.kind, LOG_KINDS)

    def standardise(self, pred) -> np.ndarray:
        """(prediction − measurement)/σ per row; in log for the relative-error rows. A
        non-positive or missing prediction of a log row gives NaN."""
        pred = np.asarray(pred, dtype=float)
        lg = self.log_scale
        out = (pred - self.value) / self.sigma
        with np.errstate(divide="ignore", invalid="ignore"):
            out = np.where(lg, np.log(np.where(pred > 0, pred, np.nan) / self.value) / (self.sigma / self.value), out)
        return out

    def subset(self, mask) -> "Measurements":
        m = np.asarray(mask, dtype=bool)
        return Measurements(self.kind[m], self.dP[m], self.R_p[m], self.R_cell[m], self.t[m], self.value[m],
                            self.sigma[m], self.role[m], [s for s, k in zip(self.source, m) if k], self.notes, self.path,
                            self.fmlp[m], **{k: getattr(self, k)[m] for k in CONDITIONS}, lab=self.lab[m])

    def write(self, path, notes=()):
        with open(path, "w", newline="") as fh:
            for n in list(notes) or self.notes:
                fh.write(f"# {n}\n")
            w = csv.writer(fh)
            extra = [k for k in CONDITIONS if np.isfinite(getattr(self, k)).any()]
            labs = any(self.lab)
            w.writerow(["kind", "dP_Pa", "R_p_um", "R_cell_um", "t_s", "value", "sigma", "role", "source", "fmlp_M"]
                       + [CONDITIONS[k][0] for k in extra] + (["lab"] if labs else []))
            for i in range(len(self)):
                w.writerow([self.kind[i], f"{self.dP[i]:.6g}", f"{self.R_p[i] * 1e6:.6g}", f"{self.R_cell[i] * 1e6:.6g}",
                            f"{self.t[i]:.6g}", f"{self.value[i]:.6g}", f"{self.sigma[i]:.6g}", self.role[i],
                            self.source[i] if self.source else "", f"{self.fmlp[i]:.6g}"]
                           + [f"{getattr(self, k)[i] / CONDITIONS[k][1]:.6g}" for k in extra]
                           + ([self.lab[i]] if labs else []))


def read_measurements(path) -> Measurements:
    """Read a loop data file (columns: :class:`Measurements`, and per kind the condition
    columns of :data:`KINDS`). Raises DataError naming the file, line and column for a
    missing or unparsable value, an unknown kind or role, a value outside its kind's
    plausible range (:data:`VALUE_RANGE`, a unit slip), impossible geometry and repeated
    rows."""
    need = ["kind", "dP_Pa", "R_p_um", "R_cell_um", "t_s", "value", "sigma", "role"]
    rows, notes = _read(path, need)
    out = {k: [] for k in ("kind", "dP", "R_p", "R_cell", "t", "value", "sigma", "role", "source", "fmlp", "lab",
                           *CONDITIONS)}
    nan = float("nan")
    for i, row in enumerate(rows, start=1):
        where = f"{path}:{row['_line']}" if "_line" in row else f"{path}: row {i}"
        kind = (row["kind"] or "").strip()
        if kind not in KINDS:
            raise DataError(f"{where}: kind must be one of {', '.join(KINDS)}, got {kind!r}")
        role = (row["role"] or "").strip()
        if role not in ("fit", "heldout"):
            raise DataError(f"{where}: role must be fit or heldout, got {role!r}")
        out["kind"].append(kind)
        out["role"].append(role)
        uses_dP = kind in ("Lp", "mu_app", "transit_s")
        out["dP"].append(_num(path, i, row, "dP_Pa", positive=True) if uses_dP else nan)
        out["R_p"].append(_num(path, i, row, "R_p_um", positive=True) * 1e-6 if kind in PIPETTE_KINDS else nan)
        out["R_cell"].append(_num(path, i, row, "R_cell_um", positive=True) * 1e-6)
        out["t"].append(_num(path, i, row, "t_s", positive=True) if kind in ("Lp", "force") else nan)
        # a force may be read slightly negative (noise on a vanishing force at the end of unloading)
        out["value"].append(_num(path, i, row, "value", positive=kind != "force"))
        out["fmlp"].append(_num(path, i, row, "fmlp_M", positive=True, allow_zero=True)
                           if (row.get("fmlp_M") or "").strip() else 0.0)
        out["sigma"].append(_num(path, i, row, "sigma", positive=True))
        out["source"].append((row.get("source") or "").strip())
        lab = (row.get("lab") or "").strip()
        if lab and not lab.replace("_", "").isalnum():
            raise DataError(f"{where}: lab must be letters, digits and _ (it names a parameter), got {lab!r}")
        out["lab"].append(lab)
        used = {"recovery_s": ("aspect0", "aspect_end"), "recovery_Tmu": ("aspect0", "aspect_end"),
                "transit_s": ("R_min", "a", "R_cap")}.get(kind, ())
        for k, (col, unit) in CONDITIONS.items():
            given = (row.get(col) or "").strip()
            if k in used and (given or k != "R_cap"):
                if col not in row:
                    raise DataError(f"{path}: {kind} rows need a column {col}")
                out[k].append(_num(path, i, row, col, positive=True) * unit)
            else:
                out[k].append(1.25 * out["R_cell"][-1] if k in used else nan)
        if kind in PIPETTE_KINDS and out["R_p"][-1] >= out["R_cell"][-1]:
            raise DataError(f"{where}: the pipette (R_p) must be narrower than the cell (R_cell)")
        if kind in RECOVERY_KINDS and not 1.0 < out["aspect_end"][-1] < out["aspect0"][-1] <= 3.0:
            raise DataError(f"{where}: a recovery needs 1 < aspect_end < aspect0 <= 3, got aspect0 "
                            f"{out['aspect0'][-1]:g}, aspect_end {out['aspect_end'][-1]:g}")
        if kind == "transit_s" and not (out["R_min"][-1] < out["R_cell"][-1] <= out["R_cap"][-1]):
            raise DataError(f"{where}: a transit needs R_min < R_cell <= R_cap, got R_min {out['R_min'][-1] * 1e6:g}, "
                            f"R_cell {out['R_cell'][-1] * 1e6:g}, R_cap {out['R_cap'][-1] * 1e6:g} um")
        lo, hi, unit = VALUE_RANGE[kind]
        if not lo <= out["value"][-1] <= hi:
            raise DataError(f"{where}: a {kind} value of {out['value'][-1]:g} is outside the plausible "
                            f"range {lo:g} to {hi:g}; {kind} values must be in {unit}")
    refuse_duplicates(path, rows, _condition, DataError, "kind, conditions and source")
    return Measurements.from_rows(out, notes, str(path))


# plausible values per row kind, in the unit the file must use (a unit slip is refused)
VALUE_RANGE = {"Lp": (0.0, 100.0, "µm"), "mu_app": (1.0, 1e5, "Pa·s"), "stiffness": (1e-2, 1e2, "nN/µm"),
               "force": (-1e2, 1e3, "nN"), "threshold_dP": (0.1, 1e4, "Pa"), "recovery_s": (1e-2, 1e4, "s"),
               "recovery_Tmu": (1e-4, 1e3, "µm/s"), "transit_s": (1e-4, 1e4, "s")}


def _condition(row) -> tuple:
    """What identifies a measurement: its kind, conditions and source (a row repeated
    with these would count twice)."""
    return (row["kind"].strip(), *(_key_num((row.get(c) or "").strip())
                                   for c in ("dP_Pa", "R_p_um", "R_cell_um", "t_s", "fmlp_M",
                                             *(col for col, _ in CONDITIONS.values()))),
            (row.get("source") or "").strip())
