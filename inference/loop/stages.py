"""The stages of the stepwise loop: one stage traces the residual of a model over the
candidates not in it, refits the leading ones and chooses (:func:`_stage`); a pair step
tries two at once when no single one explains the data (:func:`_pair_step`);
:func:`_run_stages` runs them from the base model until the data are explained, nothing
is chosen, or the model holds ``max_effects`` effects."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .carry import _at_resolution
from .fitting import Prior, _aic_gap, fit
from .forward import Forward, prefetch
from .library import candidate, compatible
from .report import LoopReport, _refit_summary, heldout_rms
from .trace import scan, score, trace_points


def _beats(r: dict) -> bool:
    """Whether a refit clearly beats the model it extends: ΔAIC beyond twice its se and a
    Laplace Bayes factor in its favour (both criteria must agree)."""
    return bool(r["delta_aic"] > 2.0 * max(r["delta_aic_se"], 1.0) and r["log_bayes_factor"] > 0.0)


def _stage(fwd: Forward, base, library, prior: Prior, alpha: float, max_refits: int, max_iter: int, disc, say) -> dict:
    """One stage of the stepwise loop on the model ``fwd`` (its effects) with fit ``base``:
    the misfit test, the trace of the ``library``'s candidates (score, scan), the refits
    of the leading ones (``max_refits``) with the candidate added, and the choice: the
    lowest χ² among the refits that explain the data (p ≥ ``alpha``, ΔAIC > 0), compared
    at the finer resolution when ``disc`` is given and two or more explain; else the
    refit with the largest ΔAIC among those that beat the model (:func:`_beats`), which
    joins it as a partial explanation. Returns the stage's entry: ``misfit``,
    ``candidates``, ``refits``, ``chosen`` (a refit summary or None), ``explained``,
    ``fit`` (the chosen (forward model, fit)), ``rivals``, ``fine_of``."""
    st = dict(model=list(fwd.effects), candidates=[], refits=[], chosen=None, explained=False, fit=None,
              rivals=[], fine_of={}, fits={})
    say(f"[{' + '.join(fwd.effects) or 'base'}] χ²/dof = {base.chi2 / base.dof:.3g} (p = {base.p_value:.3g}); "
        f"tracing {len(library)} candidates")
    fit_rows = fwd.data.subset(fwd.data.role == "fit")
    prefetch(trace_points(fwd, base, library), fit_rows, owner=fwd)
    scores = sorted((score(fwd, base, c) for c in library), key=lambda s: -s["score"])
    p_score = min(s["p_value"] for s in scores) if scores else 1.0
    misfit = base.p_value < alpha or p_score < alpha / max(len(scores), 1)
    st["misfit"] = dict(flagged=bool(misfit), chi2_p=base.p_value, min_score_p=p_score,
                        bonferroni_alpha=alpha / max(len(scores), 1), alpha=alpha)
    st["candidates"] = scores
    if not misfit:
        return st
    # finite-size trace: a scan of each candidate's size; the candidates are ranked by
    # the χ² the better of the two traces removes (the score's is S, the scan's Δχ²)
    say("scanning the candidates' sizes")
    prefetch(trace_points(fwd, base, [candidate(c["effect"]) for c in scores], sizes=True), fit_rows, owner=fwd)
    starts = {}
    for s in scores:
        sc = scan(fwd, base, candidate(s["effect"]), prior)
        starts[s["effect"]] = sc.pop("x")
        s.update(sc)
        s["explained"] = max(s["score"], s["scan_delta_chi2"]) if s["identified"] else 0.0
    scores.sort(key=lambda s: -s["explained"])
    fits = st["fits"]
    _refit_leaders(st, fwd, base, scores, starts, prior, alpha, max_refits, max_iter, say)
    fine_of = st["fine_of"]
    if disc is not None and sum(r["explains"] for r in st["refits"]) > 1:
        # two or more refits explain the data: compare them at the finer resolution too
        # (each carried there by one Gauss-Newton step); the candidates' own discretisation
        # errors differ, and δ was measured at the base fit, without any of them
        for r in st["refits"]:
            if r["explains"]:
                say(f"{r['effect']} at resolution {disc['resolution']}")
                fine_of[r["effect"]] = _at_resolution(*fits[r["effect"]], prior, disc["resolution"])
                r["at_discretisation"] = {k: v for k, v in fine_of[r["effect"]].items() if k != "resid"}
    key = (lambda q: fine_of[q["effect"]]["chi2"]) if fine_of else (lambda q: q["chi2"])
    explaining = [r for r in st["refits"] if r["explains"]]
    if explaining:
        st["chosen"], st["explained"] = min(explaining, key=key), True
    else:
        beating = [r for r in st["refits"] if _beats(r)]
        if beating:
            st["chosen"] = max(beating, key=lambda r: r["delta_aic"])
    _rank_candidates(st, scores, base, key, disc, fwd.resolution)
    if st["chosen"] is not None:
        st["fit"] = fits[st["chosen"]["effect"]]
        st["rivals"] = _rivals(st, fits, fine_of)
    return st


def _refit_leaders(st: dict, fwd: Forward, base, scores: list, starts: dict, prior: Prior, alpha: float,
                   max_refits: int, max_iter: int, say) -> None:
    """Refit the model ``fwd`` with each of the leading ``max_refits`` candidates of
    ``scores`` (ranked, those that explain any χ²) added, from the scan's best size in
    ``starts`` (or 4 steps of the effect when the scan found none), restarted from the
    model's own fit when that start ends worse than it. Appends each refit's summary to
    ``st["refits"]`` and its (forward model, fit) to ``st["fits"]`` by effect name."""
    fits = st["fits"]
    for s in [s for s in scores if s["explained"] > 0][:max_refits]:
        cand = candidate(s["effect"])
        say(f"refitting with {cand.name}")
        fe = fwd.with_effects(tuple(fwd.effects) + (cand.name,))
        # start where the scan found the effect's best size (its step if the scan found none)
        start = starts[cand.name] if s["scan_best"] != 0 else np.concatenate([base.x, [min(4 * cand.step, cand.upper)]])
        f = fit(fe, prior, x0=start, max_iter=max_iter)
        if f.chi2 + f.prior_chi2 > base.chi2 + base.prior_chi2:
            # a local minimum worse than the null: restart from the model's fit itself
            f0 = fit(fe, prior, x0=np.concatenate([base.x, [0.0]]), max_iter=max_iter)
            f = f0 if f0.chi2 + f0.prior_chi2 < f.chi2 + f.prior_chi2 else f
        st["refits"].append(_refit_summary(fe, f, base, cand, alpha))
        fits[cand.name] = (fe, f)


def _rank_candidates(st: dict, scores: list, base, key, disc, resolution: str) -> None:
    """A stage's final ranking of its candidates ``scores`` into ``st["candidates"]``: the
    refits that explain the data first, ordered by ``key`` (the comparison that chose among
    them), then the others by the χ² their best trace removes (score, scan, or the refit's
    Δχ² against ``base``, kept as ``refit_delta_chi2``); each candidate's ``ranked_by``
    names which, with the resolution of the comparison (``disc``'s when the refits were
    carried there, else ``resolution``)."""
    fits, fine_of = st["fits"], st["fine_of"]
    # the refits are the fullest trace (every parameter free): a refitted candidate's rank
    # uses the χ² its refit removes when that is more than its score or scan found
    base_total = base.chi2 + base.prior_chi2
    for s in scores:
        if s["effect"] in fits:
            g = fits[s["effect"]][1]
            s["refit_delta_chi2"] = float(base_total - g.chi2 - g.prior_chi2)
            s["explained"] = max(s["explained"], s["refit_delta_chi2"])
    scores.sort(key=lambda s: -s["explained"])
    # the final ranking: the refits that explain the data first, in the order of the
    # comparison that chose among them, then the others by the χ² their best trace removes
    by_effect = {r["effect"]: r for r in st["refits"]}
    first = sorted((s for s in scores if by_effect.get(s["effect"], {}).get("explains")),
                   key=lambda s: key(by_effect[s["effect"]]))
    named = {s["effect"] for s in first}
    for s in scores:
        s["ranked_by"] = ("refit at resolution " + (disc["resolution"] if fine_of else resolution)
                          if s["effect"] in named else "trace (score, scan, refit Δχ²)")
    st["candidates"] = first + [s for s in scores if s["effect"] not in named]


def _rivals(st: dict, fits: dict, fine_of: dict) -> list:
    """The other refits of a stage that do as well as its chosen one: ΔAIC of each against
    the chosen with the se of the pointwise χ² differences; told apart only beyond 2 se
    (at both resolutions when the refits were carried to the finer one). For an
    explaining choice the rivals are the other explaining refits, for a partial one the
    other refits that beat the model."""
    best = st["chosen"]
    fb = fits[best["effect"]][1]
    rivals = []
    for r in st["refits"]:
        if r["effect"] == best["effect"] or not (r["explains"] if st["explained"] else _beats(r)):
            continue
        g = fits[r["effect"]][1]
        d_aic, se = _aic_gap(g.resid, fb.resid, g.k - fb.k)
        riv = dict(effect=r["effect"], label=r["label"], delta_aic_vs_chosen=d_aic, se=se,
                   distinguished=bool(d_aic > 2.0 * max(se, 1.0)))
        if r["effect"] in fine_of and best["effect"] in fine_of:
            da_f, se_f = _aic_gap(fine_of[r["effect"]]["resid"], fine_of[best["effect"]]["resid"], g.k - fb.k)
            riv.update(delta_aic_vs_chosen_fine=da_f, se_fine=se_f,
                       distinguished=bool(riv["distinguished"] and da_f > 2.0 * max(se_f, 1.0)))
        rivals.append(riv)
    return rivals


def _stage_entry(st: dict, f, fwd: Forward) -> dict:
    """A stage's line in the report: its model, χ²/dof and held-out RMS (σ units) before
    the stage's choice and after it, every row's prediction before and after (``pred``,
    ``pred_after``, in the rows' units), the candidates' scores and the choice."""
    entry = dict(step="forward", model=st["model"], chi2_dof=f.chi2 / f.dof, p_value=f.p_value,
                 heldout_rms_sigma=heldout_rms(fwd.data, f.pred),
                 misfit=st["misfit"]["flagged"],
                 scores={c["effect"]: dict(score=c["score"], explained=c.get("explained"),
                                           identified=c.get("identified", True)) for c in st["candidates"]},
                 added=st["chosen"]["effect"] if st["chosen"] else None, explained=st["explained"],
                 pred=[float(v) for v in f.pred])
    if st["chosen"]:
        entry.update(chi2_dof_after=st["chosen"]["chi2_dof"], pred_after=st["chosen"]["pred"],
                     heldout_rms_sigma_after=(st["chosen"]["errors_heldout"] or {}).get("rms_std"),
                     delta_aic=st["chosen"]["delta_aic"], delta_aic_se=st["chosen"]["delta_aic_se"],
                     log_bayes_factor=st["chosen"]["log_bayes_factor"])
    not_identified = [c["effect"] for c in st["candidates"] if not c.get("identified", True)]
    if not_identified:
        entry["not_identified"] = not_identified
    return entry


def _run_stages(rep: LoopReport, fwd: Forward, base, library, prior: Prior, alpha: float, max_refits: int,
                max_iter: int, disc, max_effects: int, say):
    """The stepwise stages (:func:`_stage`) from the base model ``fwd`` with fit ``base``,
    each over the compatible ``library`` candidates not yet in the model, its entry
    appended to ``rep.stages``; a stage that does not explain the data is followed by a
    pair step (:func:`_pair_step`, taken by :func:`_pair_wins`) while two more effects fit
    under ``max_effects``. Stops when a stage chooses nothing, explains the data, or the
    model holds ``max_effects`` effects. Returns (final forward model, its fit, every stage,
    the stages that added an effect, every forward model made)."""
    model, model_fit, stages, added = fwd, base, [], []
    forwards = [fwd]
    while True:
        remaining = [c for c in library if c.name not in model.effects and compatible(model.effects + (c.name,))]
        st = _stage(model, model_fit, remaining, prior, alpha, max_refits, max_iter, disc, say)
        forwards += [fe for fe, _ in st["fits"].values()]
        stages.append(st)
        rep.stages.append(_stage_entry(st, model_fit, model))
        if not st["explained"] and st["misfit"]["flagged"] and len(model.effects) + 2 <= max_effects:
            # no one effect explains the data: two at once, before a partial single is kept
            # (effects whose signatures, each alone, the model's parameters absorb, or that
            # a look-alike candidate takes at the first stage)
            pair = _pair_step(model, model_fit, st, prior, alpha, max_iter, say, library)
            if pair is not None:
                take = _pair_wins(pair, st)
                forwards += [fe for fe, _ in pair["fits"].values()]
                stages.append(pair)
                rep.stages.append(_pair_entry(pair, model_fit, model, take))
                if take:
                    st = pair
        if st["chosen"] is None:
            break
        added.append(st)
        model, model_fit = st["fit"]
        if st["explained"] or len(model.effects) >= max_effects:
            break
    return model, model_fit, stages, added, forwards


PAIR_LEADERS = 3  # the pair step refits the pairs of a stage's three leading candidates


def _versus(f, f_ref) -> dict:
    """``f`` against ``f_ref``: ΔAIC (positive: ``f`` is better) with the se of the
    pointwise χ² differences and the Laplace log Bayes factor, as :func:`_beats` reads them."""
    d_aic, se = _aic_gap(f_ref.resid, f.resid, f_ref.k - f.k)
    return dict(delta_aic=d_aic, delta_aic_se=se, log_bayes_factor=f.log_evidence - f_ref.log_evidence)


def _pair_wins(pair: dict, st: dict) -> bool:
    """Whether the pair step ``pair`` is taken instead of its stage ``st``'s choice: a pair
    that explains the data, else one that beats the model when the stage chose nothing,
    else one that clearly beats the stage's partial single (:func:`_beats`, one parameter
    more)."""
    if pair["chosen"] is None:
        return False
    if pair["explained"] or st["chosen"] is None:
        return True
    return _beats(_versus(pair["fit"][1], st["fit"][1]))


@dataclass(frozen=True)
class _Pair:
    """Two candidates added together, as a refit summary names them."""

    name: str
    label: str


def _pair_step(model: Forward, model_fit, st: dict, prior: Prior, alpha: float, max_iter: int, say,
               library=()) -> dict | None:
    """Two effects at once, after a stage ``st`` at ``model`` (fit ``model_fit``) in which no
    single candidate explained the data: every compatible pair of its :data:`PAIR_LEADERS`
    leading identified candidates is refitted, and each leader with every candidate of
    ``library`` that acts on top of it (``Candidate.requires``: shear_b with shear_b_lab,
    which no stage offers alone). Each effect starts at its own refit's size, else at 4
    steps, a laboratory difference at 0. The chosen pair is the lowest χ² among those that explain
    the data, else the largest ΔAIC among those that beat the model (:func:`_beats`).
    Returns a stage dict like :func:`_stage`'s (``pair`` True, ``chosen`` the pair's
    summary with ``effect`` "a+b") or None when there is no pair to try."""
    lead = [c["effect"] for c in st["candidates"] if c.get("identified", True)][:PAIR_LEADERS]
    pairs = [(a, b) for i, a in enumerate(lead) for b in lead[i + 1:] if compatible(model.effects + (a, b))]
    pairs += [(a, c.name) for a in lead for c in library
              if a in c.requires and c.name not in model.effects and compatible(model.effects + (a, c.name))]
    if not pairs:
        return None
    out = dict(st, pair=True, refits=[], fits={}, chosen=None, explained=False, rivals=[], fine_of={})

    def size(name):
        if candidate(name).lab_offset:
            return 0.0
        if name in st["fits"]:
            fe, f = st["fits"][name]
            return float(f.x[list(fe.names).index(name)])
        return min(4 * candidate(name).step, candidate(name).upper)

    for a, b in pairs:
        say(f"refitting with {a} and {b} together")
        fe = model.with_effects(model.effects + (a, b))
        f = fit(fe, prior, x0=np.concatenate([model_fit.x, [size(a), size(b)]]), max_iter=max_iter)
        tag = _Pair(f"{a}+{b}", f"{candidate(a).label} with {candidate(b).label}")
        out["refits"].append(_refit_summary(fe, f, model_fit, tag, alpha))
        out["fits"][tag.name] = (fe, f)
    explaining = [r for r in out["refits"] if r["explains"]]
    beating = [r for r in out["refits"] if _beats(r)]
    if explaining:
        out["chosen"], out["explained"] = min(explaining, key=lambda r: r["chi2"]), True
    elif beating:
        out["chosen"] = max(beating, key=lambda r: r["delta_aic"])
    if out["chosen"] is None:
        return out
    out["fit"] = out["fits"][out["chosen"]["effect"]]
    out["rivals"] = _rivals(out, out["fits"], {})
    return out


def _pair_entry(pair: dict, f, fwd: Forward, accepted: bool) -> dict:
    """A pair step's line in ``report.stages``: a stage's line (:func:`_stage_entry`)
    without the candidates' scores, with ``step`` "pair", ``added`` "a+b" (the best pair),
    ``accepted`` (whether the loop took it instead of the stage's own choice) and every
    pair's refit (``pairs``)."""
    entry = _stage_entry(pair, f, fwd)
    entry.pop("scores")
    entry.pop("not_identified", None)
    entry.update(step="pair", accepted=bool(accepted),
                 pairs={r["effect"]: dict(chi2_dof=r["chi2_dof"], delta_aic=r["delta_aic"],
                                          delta_aic_se=r["delta_aic_se"], explains=r["explains"])
                        for r in pair["refits"]})
    return entry
