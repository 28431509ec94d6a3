"""The loop's report: fit summaries, the residual figure and report.md."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from .fitting import Fit, _aic_gap
from .forward import Forward
from .library import LIBRARY_NAMES, candidate
from .measurements import INDENT_KINDS, Measurements


OUTCOMES = ("no_misfit", "explained", "partial", "unexplained")


@dataclass
class LoopReport:
    """What a loop run found; :meth:`to_dict` is ``report.json`` (its keys are stable).

    ``outcome``: one of :data:`OUTCOMES`; ``verdict``: the sentence; ``effects``: the final
    model's effects in the order added, each ``{"name", "label", "value", "ci95": [lo, hi]
    or None, "interval"}`` (the joint profile's interval, every other parameter refitted;
    None when the data do not determine the effect); ``stages``: one entry per step with
    ``step`` ("forward": a stage that traces and adds; "drop" or "exchange": a revision of a
    model of two or more effects, with the effect ``removed`` and whether it was
    ``accepted``), ``model`` (its effects), ``chi2_dof`` and ``heldout_rms_sigma`` before
    the step, the candidates' scores (forward stages) and the effect ``added`` with the
    χ²/dof after it; ``base`` and
    ``after``: fit summaries (``chi2_dof``, ``errors_fit``, ``errors_heldout``, ``params``,
    ``pred``); ``candidates``, ``refits``, ``misfit``: the first stage's trace (what the
    base model's residual points to); ``chosen``: the explaining effects joined by "+"
    (None unless explained); ``partial`` and ``partial_fit``: the effects that improve the
    fit without removing the misfit; ``rivals``: the last step's refits that do as well;
    ``not_identified``: candidates whose signature the fitted parameters absorb.
    It reads like the JSON report too (``rep["verdict"]``)."""

    outcome: str = "unexplained"
    verdict: str = ""
    effects: list = field(default_factory=list)
    stages: list = field(default_factory=list)
    base: dict = field(default_factory=dict)
    after: dict = field(default_factory=dict)
    misfit: dict = field(default_factory=dict)
    candidates: list = field(default_factory=list)
    refits: list = field(default_factory=list)
    chosen: str | None = None
    partial: str | None = None
    partial_fit: dict | None = None
    rivals: list = field(default_factory=list)
    not_identified: list = field(default_factory=list)
    discretisation: dict | None = None
    skipped: list = field(default_factory=list)
    indent_model: str = "FE"
    transit_model: object = "FE"
    n_fe: int = 0

    def to_dict(self) -> dict:
        return asdict(self)

    def __getitem__(self, key: str):
        if key not in self._names():
            raise KeyError(key)
        return getattr(self, key)

    def get(self, key: str, default=None):
        return getattr(self, key) if key in self._names() else default

    def __contains__(self, key: str) -> bool:
        return key in self._names()

    @classmethod
    def _names(cls) -> frozenset:
        return frozenset(f.name for f in fields(cls))


def _refit_summary(fe, f, base, cand, alpha, moved_by_profile: bool = False) -> dict:
    """A refit's report entry: its fit summary, ΔAIC against the base fit (positive: the
    refit is better) with the se of the pointwise χ² differences, the Laplace Bayes factor
    and whether it explains the data."""
    dAIC, se = _aic_gap(base.resid, f.resid, base.k - f.k)
    summ = _fit_summary(fe, f)
    summ.update(effect=cand.name, label=cand.label, delta_aic=dAIC, delta_aic_se=se,
                log_bayes_factor=f.log_evidence - base.log_evidence, explains=bool(f.p_value >= alpha and dAIC > 0))
    if moved_by_profile:
        summ["moved_by_profile"] = True
    return summ


def heldout_rms(d, pred) -> float | None:
    """RMS of the standardised residuals (σ units) of the held-out rows of ``d`` for the
    predictions ``pred`` of every row (a row without a prediction counts 1000 σ); None when
    there are none."""
    held = d.role == "heldout"
    if not held.any():
        return None
    r = d.standardise(pred)[held]
    return float(np.sqrt(np.mean(np.where(np.isfinite(r), r, 1e3) ** 2)))


def _errors(fwd, x, d, pred=None) -> dict:
    pred = fwd.predict(x, d) if pred is None else pred
    r = d.standardise(pred)
    ok = np.isfinite(r)
    r = np.where(ok, r, 1e3)
    rel = (pred - d.value) / d.value
    return dict(n=int(len(d)), rms_std=float(np.sqrt(np.mean(r**2))) if len(d) else float("nan"),
                chi2=float(np.sum(r**2)), rms_rel=float(np.sqrt(np.mean(np.where(ok, rel, 1.0) ** 2))) if len(d) else
                float("nan"))


def _fit_summary(fwd: Forward, f: Fit) -> dict:
    out = dict(chi2=f.chi2, prior_chi2=f.prior_chi2, n=f.n, k=f.k, dof=f.dof, chi2_dof=f.chi2 / f.dof,
               p_value=f.p_value, log_evidence=f.log_evidence, converged=f.success, params={},
               x={n: float(v) for n, v in zip(f.names, f.x)})
    for n in f.names:
        m, lo, hi, sd = f.interval(n)
        if n.startswith("log_"):
            out["params"][n[4:]] = dict(median=math.exp(m), lo95=math.exp(lo), hi95=math.exp(hi))
        else:
            floor = candidate(n).lower if n in LIBRARY_NAMES else 0.0
            out["params"][n] = dict(median=m, lo95=max(lo, floor), hi95=hi, sd=sd)
    d = fwd.data
    out["pred"] = [float(v) for v in f.pred]
    out["errors_fit"] = _errors(fwd, f.x, d.subset(d.role == "fit"), f.pred[d.role == "fit"])
    out["errors_heldout"] = _errors(fwd, f.x, d.subset(d.role == "heldout"), f.pred[d.role == "heldout"]) \
        if (d.role == "heldout").any() else None
    return out


def plot_residuals(report: dict, data: Measurements, path) -> None:
    """Standardised residuals (prediction − measurement)/σ of every row, before and after
    (after: the chosen effect's refit, else a partial one's, else none)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    before = data.standardise(report["base"]["pred"])
    after_fit = report["after"] if report["chosen"] else report.get("partial_fit")
    after = data.standardise(after_fit["pred"]) if after_fit else None
    x = np.arange(len(data))
    held = data.role == "heldout"
    fig, ax = plt.subplots(figsize=(7.5, 3.8))
    ax.axhspan(-2, 2, color="0.9", label="±2σ")
    ax.plot(x[~held], before[~held], "o", color="tab:red", label="base model, fitted rows")
    ax.plot(x[held], before[held], "o", mfc="none", color="tab:red", label="base model, held out")
    if after is not None:
        lab = report["chosen"] or f"{report['partial']} (partial)"
        ax.plot(x[~held], after[~held], "s", color="tab:blue", label=f"+ {lab}, fitted")
        ax.plot(x[held], after[held], "s", mfc="none", color="tab:blue", label=f"+ {lab}, held out")
    ax.axhline(0, color="k", lw=0.7)
    vals = np.concatenate([before, after if after is not None else []])
    top = float(np.nanmax(np.abs(vals[np.isfinite(vals)]))) if np.isfinite(vals).any() else 3.0
    if top > 10:
        ax.set_yscale("symlog", linthresh=2)
    ax.set_ylim(-1.3 * max(top, 3), 1.3 * max(top, 3))
    if len(data) <= 12:
        ax.set_xticks(x, [f"{k} {p:g} Pa" if k not in INDENT_KINDS else f"{k} {c:g} M" for k, p, c in
                          zip(data.kind, data.dP, data.fmlp)],
                      rotation=30, fontsize=7)
    ax.set_xlabel("measurement (row of the data file)")
    ax.set_ylabel("(prediction − data)/σ\n(μ_app, stiffness: log ratio / rel. σ)", fontsize=8)
    ax.set_title(report["verdict"][:100], fontsize=8)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_report(report: dict, data: Measurements, out_dir) -> dict:
    """report.json, residuals.png and report.md in ``out_dir`` (made atomically per file)."""
    import json
    import os
    from pathlib import Path

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if isinstance(report, LoopReport):
        report = report.to_dict()
    tmp = out / ".report.json.tmp"
    tmp.write_text(json.dumps(report, indent=1, default=float))
    os.replace(tmp, out / "report.json")
    plot_residuals(report, data, out / "residuals.png")
    lines = (_md_summary(report, data) + _md_stages(report) + _md_candidates(report) + _md_notes(report)
             + _md_parameters(report))
    (out / "report.md").write_text("\n".join(lines))
    return dict(json=str(out / "report.json"), figure=str(out / "residuals.png"), markdown=str(out / "report.md"))


def _md_summary(report: dict, data: Measurements) -> list:
    """report.md's title, verdict, discretisation note and the base/after fit table, as lines."""
    b, a = report["base"], report["after"]
    lines = [f"# Closed loop on {data.path or 'data'}", "", f"Verdict: **{report['verdict']}**", ""]
    disc = report.get("discretisation")
    if disc:
        lines += [f"The oracle's discretisation error at the base fit (resolution {disc['resolution']} against the "
                  f"fitting one) joins each row's variance: δ/σ rms {disc['rms_delta_over_sigma']:.3g}, max "
                  f"{disc['max_delta_over_sigma']:.3g}.", ""]
    lines += ["| | χ²/dof (fitted) | p | RMS σ-units fitted | RMS σ-units held out | RMS relative held out |",
              "|---|---|---|---|---|---|"]
    for name, r in (("base model", b), ("after", a)):
        h = r["errors_heldout"] or {}
        lines.append(f"| {name} | {r['chi2_dof']:.3g} | {r['p_value']:.2g} | {r['errors_fit']['rms_std']:.3g} | "
                     f"{h.get('rms_std', float('nan')):.3g} | {h.get('rms_rel', float('nan')):.3g} |")
    return lines


def _md_stages(report: dict) -> list:
    """report.md's table of the loop's stages and the final effects with their 95 %
    intervals, as lines; none for a single stage that added nothing."""
    lines = []
    if len(report["stages"]) > 1 or report["effects"]:
        lines += ["", "Stages (each traces the residual of its model over the candidates not in it and adds the one "
                  "whose refit explains the data, or else clearly beats the model: ΔAIC beyond 2 se and a Laplace "
                  "Bayes factor above 1; two at once, a pair step, when no single one does; then, for two or more effects, backward and exchange steps: an effect is "
                  "dropped when the model does not beat the model without it, replaced when another candidate in "
                  "its slot beats the model; ΔAIC positive: the new model is better):", "",
                  "| stage | model | χ²/dof | held-out RMS (σ) | added | χ²/dof after | ΔAIC ± se | log Bayes factor |",
                  "|---|---|---|---|---|---|---|---|"]
        for k, st in enumerate(report["stages"], start=1):
            h = st["heldout_rms_sigma"]
            step = st.get("step", "forward")
            what = (st["added"] if step in ("forward", "pair") else f"drop {st['removed']}" if step == "drop"
                    else f"{st['added']} for {st['removed']}")
            if step == "pair" and not st["added"]:
                # the pairs tried, none taken: the best pair's χ²/dof after
                best = min(st.get("pairs", {}).items(), key=lambda kv: kv[1]["chi2_dof"], default=None)
                tail = (f"pairs {', '.join(st.get('pairs', {}))} (none taken) | {best[1]['chi2_dof']:.3g} ({best[0]}) "
                        f"| {best[1]['delta_aic']:.1f} ± {best[1]['delta_aic_se']:.1f} | —" if best else "— | — | — | —")
            else:
                if step in ("drop", "exchange", "pair") and not st.get("accepted", True):
                    what += " (not taken)"
                tail = (f"{what} | {st['chi2_dof_after']:.3g} | {st['delta_aic']:.1f} ± {st['delta_aic_se']:.1f} | "
                        f"{st['log_bayes_factor']:.1f}" if st["added"] or step == "drop" else "— | — | — | —")
            lines.append(f"| {k} | {' + '.join(st['model']) or 'base'} | {st['chi2_dof']:.3g} | "
                         f"{'—' if h is None else f'{h:.3g}'} | {tail} |")
        for e in report["effects"]:
            ci = "not determined by these data" if e["ci95"] is None else \
                f"[{e['ci95'][0]:.4g}, {e['ci95'][1]:.4g}] ({e['interval']})"
            lines.append(f"- {e['label']}: {e['value']:.4g}, 95 % {ci}")
    return lines


def _md_candidates(report: dict) -> list:
    """report.md's tables of the ranked candidates and of the refits, as lines."""
    lines = []
    lines += ["", "Candidates, in the order the loop ranks them (the refits that explain the data first, in the "
              "order of the comparison that chose among them; then the others by their trace: score test at the null, "
              "projected off the base parameters; scan of the size; the refit's Δχ² where refitted):", "",
              "| effect | score S | p | share of χ² | scan: Δχ² at best size (size) | refit Δχ² | ranked by |",
              "|---|---|---|---|---|---|---|"]
    for c in report["candidates"]:
        sc = f"{c['scan_delta_chi2']:.3g} ({c['scan_best']:.3g})" if "scan_delta_chi2" in c else "—"
        rf = f"{c['refit_delta_chi2']:.3g}" if "refit_delta_chi2" in c else "—"
        lines.append(f"| {c['label']} | {c['score']:.3g} | {c['p_value']:.2g} | {c['share']:.2f} | {sc} | {rf} | "
                     f"{c.get('ranked_by', 'score')} |")
    if report["refits"]:
        lines += ["", "| refit with | χ²/dof | p | ΔAIC ± se | log Bayes factor (Laplace) | parameter [95 % Laplace] "
                  "| [95 % profile] | explains |", "|---|---|---|---|---|---|---|---|"]
        for r in report["refits"]:
            p = r["params"][r["effect"]]
            prof = (f"[{p['lo95_profile']:.3g}, {p['hi95_profile']:.3g}]" if "lo95_profile" in p else "—")
            lines.append(f"| {r['effect']} | {r['chi2_dof']:.3g} | {r['p_value']:.2g} | {r['delta_aic']:.1f} ± "
                         f"{r['delta_aic_se']:.1f} | {r['log_bayes_factor']:.1f} | {p['median']:.3g} "
                         f"[{p['lo95']:.3g}, {p['hi95']:.3g}] | {prof} | {r['explains']} |")
    return lines


def _md_notes(report: dict) -> list:
    """report.md's notes on skipped candidates, the resolution correction of the chosen
    refit, rival effects and the 99.9 % profile interval, as lines."""
    a = report["after"]
    lines = []
    if report.get("rivals") or a.get("profile") or a.get("corrected_to") or report.get("skipped"):
        lines.append("")
    if report.get("skipped"):
        lines.append(f"- Skipped (the {report.get('indent_model', 'FE')} forward model cannot run them on these rows): "
                     + ", ".join(report["skipped"]) + ".")
    if a.get("corrected_to"):
        u = a["uncorrected"]
        how = "refitted and profiled at" if a.get("carry") == "refit" else "corrected to"
        lines.append(f"- {a['effect']}: the chosen refit {how} resolution {a['corrected_to']}: "
                     f"{a['params'][a['effect']]['median']:.3g}, χ²/dof {a['chi2_dof']:.3g} (at the fitting resolution "
                     f"{u['params']['median']:.3g}, {u['chi2_dof']:.3g}); the intervals below are the "
                     f"{'refitted' if a.get('carry') == 'refit' else 'corrected'} fit's.")
        if a.get("correction_steps"):
            st = a["correction_steps"]
            lines.append("  Trust-region steps on first-order corrected models, each checked by the fine χ² (ρ: "
                         "its fall over the predicted one): "
                         + ", ".join(f"{c['at']:.4g} → {c['to']:.4g} ({c['move_sd']:.2g} sd, ρ {c['rho']:.2g}, "
                                     f"{'accepted' if c['accepted'] else 'rejected'})" for c in st)
                         + ("" if a.get("correction_converged") else
                            "; not converged (no accepted step moved the estimate by less than 0.1 sd)") + ".")
    for r in report.get("rivals", []):
        lines.append(f"- Also explains the data: {r['label']}, ΔAIC {r['delta_aic_vs_chosen']:+.1f} ± {r['se']:.1f} "
                     f"against the chosen effect (positive: worse; "
                     f"{'told apart' if r['distinguished'] else 'not told apart'}).")
    if a.get("profile"):
        w = a["profile"].get("levels", {}).get("0.999")
        if w:
            # clipped at the parameter's own lower bound (below 0 for a two-sided effect)
            lo = max(w["lo"], candidate(a["effect"]).lower) if a["effect"] in LIBRARY_NAMES else w["lo"]
            lines.append(f"- {a['effect']}: 99.9 % profile interval [{lo:.3g}, {w['hi']:.3g}].")
    return lines


def _md_parameters(report: dict) -> list:
    """report.md's list of the final parameters (median and 95 % Laplace interval) and the
    residual figure, as lines."""
    a = report["after"]
    lines = []
    lines += ["", "Parameters after (median and 95 % Laplace interval):", ""]
    for k, v in a["params"].items():
        lines.append(f"- {k}: {v['median']:.4g} [{v['lo95']:.4g}, {v['hi95']:.4g}]")
    lines += ["", "![residuals](residuals.png)", ""]
    return lines
