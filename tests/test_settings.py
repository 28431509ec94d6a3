"""The one resolver of resolution names (`Resolution.resolve`): its presets, the
indentation's changes, its errors, and the store keys and settings it gives."""

import ast
from pathlib import Path

import pytest

from oracle.errors import TransitError
from oracle.settings import RESOLUTIONS, Resolution, run_settings
from oracle.units import ParameterError

ROOT = Path(__file__).resolve().parents[1]
INDENT_CHANGES = dict(contact_factor=0.25, h_min_factor=0.2, short_edge_ratio=0.42, time_scheme="exponential",
                      spline_near_bodies=False)


def test_the_presets_coarsest_first():
    assert RESOLUTIONS == ("coarse", "default", "fine")
    got = {n: (r.name, r.h, r.curvature_resolution, r.cfl) for n in RESOLUTIONS for r in [Resolution.resolve(n)]}
    assert got == {"coarse": ("coarse", 0.16, 0.30, 0.16), "default": ("default", 0.10, 0.20, 0.10),
                   "fine": ("fine", 0.05, 0.10, 0.05)}
    for n in RESOLUTIONS:
        assert Resolution.named(n) == Resolution.resolve(n) == Resolution.resolve(n, "transit")
        assert Resolution.resolve(n) is not Resolution.resolve(n)  # a fresh object each call


def test_a_settings_object_is_its_own_resolution_for_every_experiment():
    r = Resolution(h=0.2)
    assert Resolution.resolve(r) is r and Resolution.resolve(r, "indent") is r


def test_indentation_changes_its_contact_zone_redistribution_and_time_scheme_only():
    from oracle.experiments.indent import indent_resolution

    for n in RESOLUTIONS:
        base, ind = Resolution.resolve(n).__dict__, Resolution.resolve(n, "indent").__dict__
        assert {k for k in base if base[k] != ind[k]} == set(INDENT_CHANGES)
        assert {k: ind[k] for k in INDENT_CHANGES} == INDENT_CHANGES
        assert indent_resolution(n) == Resolution.resolve(n, "indent")
        assert list(ind) == list(base)  # same field order: the same settings_json bytes


@pytest.mark.parametrize("bad", ["medium", "", "Coarse", None, 1])
def test_an_unknown_name_is_one_user_error(bad):
    with pytest.raises(ParameterError) as e:
        Resolution.resolve(bad)
    assert str(e.value) == f"unknown resolution {bad!r} (choose coarse, default or fine)"
    assert isinstance(e.value, ValueError) and isinstance(e.value, TransitError)


def test_campaign_keys_of_each_preset_are_unchanged(monkeypatch):
    """The keys a campaign gives a design point at each preset: transit's as at oracle 0.5.1
    (its settings are those of 0.5.1), indentation's as at 0.6.0 (its presets changed)."""
    import oracle
    import oracle.campaign as campaign

    transit = dict(R_star=0.8, a_star=2.0, gamma_star=0.5, inv_G_star=0.0)
    indent = dict(lam_V_over_R=0.05, gamma_over_GR=0.1)
    keys = {}
    for exp, p, version in (("transit", transit, "0.5.1"), ("indent", indent, "0.6.0")):
        monkeypatch.setattr(oracle, "__version__", version)  # the records' version (oracle.experiments.protocol)
        keys.update({(exp, n): campaign.make_job(p, n, exp).key for n in RESOLUTIONS})
    assert keys == {
        ("transit", "coarse"): "a551c0d5125dfc3dd3a43c61dbc7a988",
        ("transit", "default"): "d67b67f373e6bdd2b541c6349ccde0e8",
        ("transit", "fine"): "c15d139b3639e4c222d19b552c59183a",
        ("indent", "coarse"): "5d92641b0a392ab21735fbc78fb59b87",
        ("indent", "default"): "a5bd1bdbe5440958aa00436b4ecdadef",
        ("indent", "fine"): "03841c18b9e4f82a72838d2d876080d7",
    }
    for job in (campaign.make_job(transit, "fine"), campaign.make_job(indent, "fine", "indent")):
        assert campaign.compute_key(campaign.failed_record(job, "why")) == job.key


def test_the_shipped_transit_runs_have_the_settings_and_keys_of_their_preset():
    """The preset's settings re-derive every shipped run's settings and key (oracle 0.5.0;
    a setting added since is left out of those runs and is at its default)."""
    from oracle.store import RunRecord, SampleStore, compute_key

    with SampleStore(ROOT / "data" / "transit_test.h5") as st:
        name = st.provenance["resolution"]
        records = list(st.records())
    assert records
    defaults = Resolution().__dict__
    for rec in records:
        preset = run_settings(Resolution.resolve(name).as_dict(), rec.settings["objective_rate"])
        settings = {k: preset[k] for k in rec.settings}
        assert settings == rec.settings
        assert all(preset[k] == defaults[k] for k in set(preset) - set(rec.settings))
        again = RunRecord(experiment="transit", inputs=rec.inputs, outputs={}, histories={}, status="failed",
                          reason="", oracle_version=rec.oracle_version, settings=settings, wall_s=0.0)
        assert compute_key(again) == rec.key


def test_no_module_keeps_a_list_of_the_preset_names_of_its_own():
    """Every list of the names is :data:`oracle.settings.RESOLUTIONS` (the command line's
    choices, the UM-Bridge config check, the loop's --discretisation order)."""
    names = set(RESOLUTIONS)
    bad = []
    for pkg in ("oracle", "surrogate", "inference", "transit"):
        for f in sorted((ROOT / pkg).rglob("*.py")):
            if f == ROOT / "oracle" / "settings.py":
                continue
            for node in ast.walk(ast.parse(f.read_text(), filename=str(f))):
                if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
                    elts = {e.value for e in node.elts if isinstance(e, ast.Constant)}
                    if names <= elts:
                        bad.append(f"{f.relative_to(ROOT)}:{node.lineno}")
    assert not bad, "preset names listed outside oracle/settings.py:\n" + "\n".join(bad)


def test_the_command_line_offers_the_presets():
    import argparse

    from transit.cli import build_parser

    def parsers(p):
        yield p
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                for sub in a.choices.values():
                    yield from parsers(sub)

    choices = {tuple(a.choices) for p in parsers(build_parser()) for a in p._actions if a.dest == "resolution"}
    assert choices == {RESOLUTIONS}, choices
