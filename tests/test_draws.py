"""The posterior draws as one validated type, and what a finished run hands the ecosystem:
the InferenceData of ``run()``'s outcome, labelled arrays with units, a table for a batch."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from bayes_tactile.inference.draws import Draws
from bayes_tactile.io import inference_data
from bayes_tactile.physics.design import PAPER
from bayes_tactile.predict import core
from bayes_tactile.rundir import readout
from bayes_tactile.rundir.read import RunDirectoryError, load_run
from bayes_tactile.workflows.run import RunOutcome

from .report_helpers import small_run

GOOD = {"mu0": [2e5, 2.1e5], "q": [0.2, 0.21], "gamma": [-0.1, -0.12], "sigma_dC": [1e-17, 2e-17]}


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return small_run(tmp_path_factory)


@pytest.fixture(scope="module")
def run(run_dir):
    return load_run(run_dir)


@pytest.mark.parametrize(
    ("change", "error", "message"),
    [
        ({"q": [0.2]}, ValueError, r"differ in length: 'q' has 1, 'mu0' has 2"),
        ({"gamma": [0.1, np.nan]}, ValueError, r"draws\['gamma'\]\[1\] = nan is not finite"),
        ({"q": [0.2, -0.1]}, ValueError, r"draws\['q'\]\[1\] = -0.1 is not positive"),
        ({"sigma_dC": [0.0, 1e-17]}, ValueError, r"draws\['sigma_dC'\]\[0\] = 0.0 is not"),
        ({"gamma": []}, ValueError, r"draws\['gamma'\] is empty"),
        ({"gamma": None}, KeyError, r"need 'gamma'; present: \['mu0', 'q', 'sigma_dC'\]"),
        ({"q": None}, KeyError, r"need 'q' or 'q_eps_r'"),
        ({"mu0": None}, KeyError, r"need 'mu0', or 'C1' and 'C2', or 'C10' and 'C01'"),
    ],
)
def test_bad_draws_are_refused_once_naming_the_entry(change, error, message):
    values = {k: v for k, v in (GOOD | change).items() if v is not None}
    with pytest.raises(error, match=message):
        Draws(values)
    # A prediction refuses the same mapping at its door, with the same words.
    with pytest.raises(error, match=message):
        core.curves(values, PAPER, [1e-4])


def test_draws_are_an_immutable_mapping_with_the_derived_quantities_kept():
    raw = {"C1": np.array([3e5, 3.2e5]), "C2": np.array([-1e4, -2e4]), "q": [0.2, 0.3]}
    draws = Draws(raw | {"gamma": [0.0, 0.1]})
    assert list(draws) == list(draws.keys()) == ["C1", "C2", "q", "gamma"]
    assert len(draws) == 4 and draws.size == 2 and len(draws["q"]) == 2
    np.testing.assert_array_equal(draws.mu0, raw["C1"] - raw["C2"])  # eq. 15
    assert draws.q_eps_r(PAPER) is draws.q_eps_r(PAPER)  # computed once per eps_r
    np.testing.assert_allclose(draws.q_eps_r(PAPER), np.array([0.2, 0.3]) * PAPER.eps_r)
    with pytest.raises(ValueError, match="read-only"):
        draws["q"][0] = 1.0
    with pytest.raises(TypeError):
        draws["q"] = np.ones(2)  # type: ignore[index]
    raw["C1"][0] = 0.0  # the caller's arrays stay theirs: the draws hold a copy
    assert draws["C1"][0] == 3e5
    assert Draws.of(draws) is draws  # checked already: not again
    with pytest.raises(KeyError, match=r"no 'nu_F'; present"):
        draws["nu_F"]
    assert Draws({"C1": [1.0]}, model=False).size == 1  # a subset: no model required


def test_to_xarray_labels_the_draws_with_their_si_units():
    ds = Draws(GOOD | {"C0": np.ones((2, 3))}).to_xarray()
    assert ds.sizes["draw"] == 2 and ds["C0"].dims == ("draw", "C0_dim_0")
    units = {name: ds[name].attrs.get("units") for name in ds.data_vars}
    # From the one parameter table (physics.parameters.SI_UNITS).
    assert units == {"mu0": "Pa", "q": "1", "gamma": "1", "sigma_dC": "F", "C0": "F"}
    np.testing.assert_array_equal(ds["mu0"].values, GOOD["mu0"])


def test_a_run_gives_its_draws_once_and_predicts_the_numbers_a_plain_mapping_does(run):
    draws = run.draws()
    assert isinstance(draws, Draws) and run.draws() is draws  # read and checked once
    posterior = run.posterior_file.posterior
    # mu0 is posterior.nc's own variable, and equals C1 - C2 (eq. 15) draw by draw.
    np.testing.assert_allclose(draws.mu0, draws["C1"] - draws["C2"], rtol=1e-12)
    assert draws.size == posterior.sizes["chain"] * posterior.sizes["draw"]
    # The same prediction, same seed, from the Draws and from a plain dict of its arrays
    # (checked at the function's door): the numbers agree exactly.
    subset = run.draws(max_draws=200)
    plain = {name: np.array(values) for name, values in subset.items()}
    a = core.predict_force_from_dC(subset, run.design, -3e-15, np.random.default_rng(5))
    b = core.predict_force_from_dC(plain, run.design, -3e-15, np.random.default_rng(5))
    np.testing.assert_array_equal(a.samples, b.samples)
    assert a.n_draws == 200
    two = run.draws(["C1", "C2"], max_draws=10)
    assert list(two) == ["C1", "C2"] and two.size == 10


def test_a_batch_is_a_table_with_the_documented_columns_and_units(run):
    values = [2.0, 40.0, 3.0]
    table = readout.forces_from_capacitances(run, values, seed=3)
    assert isinstance(table, pd.DataFrame) and table.index.name == "reading"
    assert tuple(table.columns) == readout.COLUMNS
    assert table.attrs["units"] == {
        "value": "fF",
        "median": "N",
        "lower": "N",
        "upper": "N",
        "median_U_um": "um",
    }
    assert list(table["status"]) == ["ok", "refused", "ok"]
    # The rows the command line prints (the streaming iterator), number for number.
    rows = list(readout.iter_forces_from_capacitances(run, values, seed=3))
    assert table.equals(pd.DataFrame.from_records(rows, columns=table.columns))
    assert np.isnan(table.loc[1, "median"])  # a refused reading has no numbers
    forces = readout.capacitances_from_forces(run, [1.0], seed=3)
    assert tuple(forces.columns) == tuple(
        c for c in readout.COLUMNS if c not in ("convention", "method", "ess")
    )
    assert forces.attrs["units"]["median"] == "fF" and forces.loc[0, "status"] == "ok"


def test_the_outcome_of_a_run_is_the_run_as_arviz_reads_it(run_dir):
    finished = RunOutcome(run_dir, "finished", dict(load_run(run_dir).summary), None, [])
    assert "posterior" in inference_data.group_names(finished.idata)
    assert finished.run.draws().size == finished.run.draws()["q"].size
    interrupted = RunOutcome(run_dir, "interrupted", None, None, [])
    with pytest.raises(RunDirectoryError, match="the run is interrupted, not finished"):
        _ = interrupted.idata
