"""Backward, exchange and chain steps on the forward stages' final model
(:func:`revised`): the stepwise search's guard against its greedy early choices."""

from __future__ import annotations

import numpy as np

from .fitting import Prior, fit
from .forward import Forward
from .library import candidate, compatible
from .report import LoopReport, _refit_summary, heldout_rms
from .stages import _beats, _stage, _versus


def _known_fits(fwd: Forward, base, stages: list) -> dict:
    """Every fit the stages made, by its set of effects: {frozenset: (forward model, fit)}."""
    known = {frozenset(): (fwd, base)}
    for st in stages:
        for fe, f in st["fits"].values():
            known[frozenset(fe.effects)] = (fe, f)
    return known


def _without(model: Forward, model_fit, name: str, known: dict, prior: Prior, max_iter: int, forwards: list):
    """The model ``model`` without the effect ``name`` and its fit, from ``known`` or
    refitted from ``model_fit`` with that coordinate removed (then added to ``known`` and
    its forward model to ``forwards``)."""
    key = frozenset(model.effects) - {name}
    if key not in known:
        R = model.with_effects(tuple(n for n in model.effects if n != name))
        x0 = np.delete(model_fit.x, list(model.names).index(name))
        known[key] = (R, fit(R, prior, x0=x0, max_iter=max_iter))
        forwards.append(R)
    return known[key]


def _step_entry(step: str, model: Forward, f, removed: str, added: str | None, g, cmp: dict, accepted: bool) -> dict:
    """A revision step's line in ``report.stages`` (:func:`_revise`): the model and its
    χ²/dof and held-out RMS before the step, the effect ``removed`` and the one ``added``
    in its place (None for a drop), the χ²/dof after (fit ``g``) and the comparison of the
    new model with the old (``cmp``: ΔAIC ± se, log Bayes factor; positive: the new one
    is better), and whether the step was taken."""
    return dict(step=step, model=list(model.effects), chi2_dof=f.chi2 / f.dof, p_value=f.p_value,
                heldout_rms_sigma=heldout_rms(model.data, f.pred), removed=removed, added=added,
                accepted=bool(accepted), chi2_dof_after=g.chi2 / g.dof,
                heldout_rms_sigma_after=heldout_rms(model.data, g.pred), pred=[float(v) for v in f.pred],
                pred_after=[float(v) for v in g.pred], **cmp)


def _required(model: Forward, name: str) -> bool:
    """Whether another effect of ``model`` acts on top of ``name`` (shear_b_lab on shear_b):
    then ``name`` is neither dropped nor exchanged."""
    return any(name in candidate(o).requires for o in model.effects if o != name)


def _revise(rep: LoopReport, model: Forward, model_fit, known: dict, library, prior: Prior, alpha: float,
            max_refits: int, max_iter: int, disc, say, forwards: list, passes: int = 3):
    """Backward and exchange steps on the forward stages' final model of two or more
    effects: the stepwise search's guard against its greedy early choices (a plasma film
    chosen first for a viscous nucleus, whose signature it shares until the other missing
    effect is in the model). Each pass first drops the effect that costs least to remove
    when the model does not beat the model without it (:func:`_beats`; never an effect
    without which the data are no longer explained); else it traces each effect's slot
    again: a stage (:func:`_stage`) at the model without the effect, over the compatible
    candidates not in the model, whose chosen refit replaces the effect when it beats the
    model (ΔAIC beyond 2 se and a Bayes factor in its favour). A replacement that explains
    the data but is not told apart from the model (ΔAIC within 2 se) is a rival. Stops
    after a pass that changes nothing (at most ``passes``). Every step is appended to
    ``rep.stages`` (``step`` "drop" or "exchange"). Returns (model, fit, rivals)."""
    rivals = []
    for _ in range(passes):
        if len(model.effects) < 2:
            break
        explains = model_fit.p_value >= alpha
        drops = []
        for name in model.effects:
            if _required(model, name):
                continue
            R, fR = _without(model, model_fit, name, known, prior, max_iter, forwards)
            cmp = _versus(model_fit, fR)
            if not _beats(cmp) and (fR.p_value >= alpha or not explains):
                drops.append((cmp["delta_aic"], name, R, fR, cmp))
        if drops:
            _, name, R, fR, cmp = min(drops, key=lambda t: t[0])
            say(f"{name} no longer earns its place beside {' + '.join(R.effects)}: dropped (ΔAIC "
                f"{-cmp['delta_aic']:+.1f} ± {cmp['delta_aic_se']:.1f} for the model without it)")
            rep.stages.append(_step_entry("drop", model, model_fit, name, None, fR,
                                          {k: -v for k, v in cmp.items() if k != "delta_aic_se"}
                                          | dict(delta_aic_se=cmp["delta_aic_se"]), True))
            model, model_fit = R, fR
            continue
        changed = False
        for name in model.effects:
            if _required(model, name):
                continue
            R, fR = _without(model, model_fit, name, known, prior, max_iter, forwards)
            remaining = [c for c in library if c.name not in model.effects and compatible(R.effects + (c.name,))]
            if not remaining:
                continue
            say(f"the slot of {name}, traced again at {' + '.join(R.effects)}")
            st = _stage(R, fR, remaining, prior, alpha, max_refits, max_iter, disc, say)
            for fe, f in st["fits"].values():
                known[frozenset(fe.effects)] = (fe, f)
                forwards.append(fe)
            if st["chosen"] is None:
                continue
            fe_c, f_c = st["fit"]
            cmp = _versus(f_c, model_fit)
            take = _beats(cmp)
            rep.stages.append(_step_entry("exchange", model, model_fit, name, st["chosen"]["effect"], f_c, cmp, take))
            if take:
                say(f"{st['chosen']['effect']} replaces {name} (ΔAIC {cmp['delta_aic']:.1f} ± {cmp['delta_aic_se']:.1f})")
                model, model_fit, changed = fe_c, f_c, True
                break
            if st["explained"] and abs(cmp["delta_aic"]) <= 2.0 * max(cmp["delta_aic_se"], 1.0):
                c = candidate(st["chosen"]["effect"])
                rivals.append(dict(effect=c.name, label=f"{c.label} in place of {candidate(name).label}",
                                   model=list(fe_c.effects), delta_aic_vs_chosen=-cmp["delta_aic"],
                                   se=cmp["delta_aic_se"], distinguished=False))
        if not changed:
            break
    return model, model_fit, rivals


def _chain(model: Forward, model_fit, known: dict, prior: Prior, alpha: float, max_iter: int, forwards: list) -> list:
    """The revised model's effects as a chain of steps in their order in ``model``: for
    each, the fit of the effects up to it (from ``known``, else refitted from
    ``model_fit``) and its refit summary against the fit before it, in the shape of a
    stage that added it (``chosen``, ``fit``, ``explained``, ``rivals``), so that the
    final model is carried, profiled and reported as the forward stages' would be."""
    chain, prev = [], known[frozenset()][1]
    names = list(model.names)
    for i, name in enumerate(model.effects):
        key = frozenset(model.effects[:i + 1])
        if key not in known:
            fe = model.with_effects(model.effects[:i + 1])
            drop = [names.index(n) for n in model.effects[i + 1:]]
            known[key] = (fe, fit(fe, prior, x0=np.delete(model_fit.x, drop), max_iter=max_iter))
            forwards.append(fe)
        fe, f = known[key]
        summ = _refit_summary(fe, f, prev, candidate(name), alpha)
        chain.append(dict(chosen=summ, fit=(fe, f), explained=summ["explains"], rivals=[]))
        prev = f
    return chain


def revised(rep: LoopReport, fwd: Forward, base, stages: list, added: list, model: Forward, model_fit, library,
            prior: Prior, alpha: float, max_refits: int, max_iter: int, disc, say, forwards: list):
    """The forward stages' final ``model`` (fit ``model_fit``, two or more effects) revised
    by :func:`_revise`, and the stages that built it (``added``) as the rest of the loop
    reads them: rebuilt as a chain (:func:`_chain`) when the revision changed the model or a
    pair step added two effects at once, the revision's rivals joined to the last one's.
    ``fwd``/``base``: the base model and its fit; ``stages``: every forward stage.
    Returns (model, fit, added)."""
    known = _known_fits(fwd, base, stages)
    new, new_fit, rivals = _revise(rep, model, model_fit, known, library, prior, alpha, max_refits, max_iter, disc,
                                   say, forwards)
    changed = new.effects != model.effects
    if changed or any(st.get("pair") for st in added):
        # a pair step or a revision leaves no stage that ends in the final model's last effect
        kept = [] if changed else added[-1]["rivals"]
        added = _chain(new, new_fit, known, prior, alpha, max_iter, forwards)
        added[-1]["rivals"] = kept
    added[-1]["rivals"] = added[-1]["rivals"] + rivals
    return new, new_fit, added
