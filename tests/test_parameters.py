"""physics.parameters is the one source of parameter names, order, units and labels.

The table itself (every row's quantity, SI and display unit, groups that partition
it), the module constants that used to be hand-written lists (they must be the
table's), and a written run: its sampled order, its summary, posterior.nc and the
report's headline rows follow the table's order, units and labels.
"""

from __future__ import annotations

import pytest

from bayes_tactile.inference import chain_metadata, identifiability, posterior
from bayes_tactile.inference.priors import registry
from bayes_tactile.physics import parameters, units
from bayes_tactile.reporting.plots import style
from bayes_tactile.reporting.sections import common, headline, marginals
from bayes_tactile.rundir import load_run, posterior_file, read

from .report_helpers import small_run


def test_every_row_has_a_known_quantity_an_si_unit_and_labels():
    for name, p in parameters.TABLE.items():
        assert p.name == name
        assert p.quantity in units.QUANTITIES
        assert units.QUANTITIES[p.quantity][p.si_unit] == 1.0
        assert p.display_unit, name
        assert p.display_factor > 0
        assert p.latex.startswith("$") and p.latex.endswith("$"), name
        assert p.text and p.description
        assert p.kind in ("material", "derived", "noise", "baseline")
        assert p.scale in ("linear", "log")


def test_groups_partition_the_table_in_its_order():
    together = parameters.MATERIAL + parameters.DERIVED + parameters.NOISE
    assert together + parameters.BASELINE == tuple(parameters.TABLE)
    assert parameters.BASELINE == ("C0", "C0_drift")
    assert parameters.SAMPLED == parameters.MATERIAL + parameters.NOISE
    assert parameters.REPORTED == parameters.MATERIAL + parameters.DERIVED
    assert set(parameters.LINEAR) | set(parameters.POSITIVE) == set(parameters.SAMPLED)
    assert not set(parameters.LINEAR) & set(parameters.POSITIVE)
    # The values the hand-written lists held before the table.
    assert parameters.MATERIAL == ("C1", "C2", "q", "gamma")
    # The model-discrepancy parameters are relative errors of either sign.
    assert parameters.LINEAR == ("C1", "C2", "gamma", "delta_F", "delta_dC")


def test_order_keeps_the_table_order_then_unknown_names_as_given():
    assert parameters.order(["sigma_F", "zeta", "mu0", "C1", "mu0", "alpha"]) == [
        "C1",
        "mu0",
        "sigma_F",
        "zeta",
        "alpha",
    ]
    assert parameters.get("zeta") is None
    assert parameters.get("gamma") is parameters.TABLE["gamma"]


def test_the_former_lists_are_the_tables():
    assert registry.PARAMETERS == parameters.SAMPLED
    assert registry.REQUIRED == parameters.MATERIAL
    assert registry.POSITIVE_PARAMETERS == parameters.POSITIVE
    for name, allowed in registry.UNITS.items():
        assert allowed is units.QUANTITIES[parameters.TABLE[name].quantity]
    assert posterior.MATERIAL_PARAMETERS == parameters.MATERIAL
    assert read.LINEAR_PARAMETERS == parameters.LINEAR
    assert identifiability.DIRECTION_PARAMETERS == parameters.MATERIAL
    assert headline.HEADLINE_ORDER == parameters.REPORTED
    assert set(marginals.CORNER) <= set(parameters.REPORTED)
    assert dict(chain_metadata.SI_UNITS) == dict(parameters.SI_UNITS)
    assert posterior_file.UNITS is chain_metadata.SI_UNITS


@pytest.mark.parametrize("name", list(parameters.TABLE))
def test_labels_come_from_the_table(name):
    p = parameters.TABLE[name]
    assert style.parameter_symbol(name) == p.latex
    assert style.parameter_scale(name) == p.display_factor
    assert common.symbol(name) == p.text
    label = style.parameter_label(name)
    assert label.startswith(p.latex)
    assert (p.display_unit in label) == (p.display_unit != "1")


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    return load_run(small_run(tmp_path_factory))


def test_a_written_run_follows_the_table(written):
    summary = written.summary
    sampled = summary["sampled"]
    assert sampled == parameters.order(sampled)
    assert set(sampled) <= set(parameters.SAMPLED)
    reported = list(summary["parameters"])
    assert reported == parameters.order(reported)
    assert set(parameters.REPORTED) <= set(reported)
    for name, entry in summary["parameters"].items():
        assert entry["unit"] == parameters.TABLE[name].si_unit, name
    # posterior.nc holds the sampled parameters (the table's order), then the derived
    # quantities (the table's order).
    in_file = [str(n) for n in written.posterior_file.posterior.data_vars]
    derived = [n for n in in_file if n in parameters.DERIVED]
    assert in_file == sampled + parameters.order(derived)
    assert derived == list(parameters.DERIVED)


def test_the_report_shows_every_reported_parameter_with_the_tables_unit_and_label(written):
    rows = headline.headline_rows(written.summary, 2.48, None)
    assert [r["name"] for r in rows] == parameters.order(written.summary["parameters"])
    for row in rows:
        p = parameters.TABLE[row["name"]]
        assert row["symbol"] == p.text
        assert row["unit"] == ("–" if p.display_unit == "1" else p.display_unit)
        entry = written.summary["parameters"][row["name"]]
        assert row["median"] == pytest.approx(entry["q50"] * p.display_factor, rel=1e-15)
