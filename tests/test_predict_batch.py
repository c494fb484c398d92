"""Many readings at once (predict.batch, readout.forces_from_capacitances, --dC-file),
the one coverage rule of both directions, and the extrapolation flag."""

from __future__ import annotations

import csv
import io
import json
import math
import warnings

import numpy as np
import pytest

from bayes_tactile.cli.app import main
from bayes_tactile.physics import model, paper
from bayes_tactile.physics.design import PAPER
from bayes_tactile.predict import batch as batch_module
from bayes_tactile.predict import core
from bayes_tactile.predict.batch import ForceReadout
from bayes_tactile.predict.curves import U_MIN_OVER_H
from bayes_tactile.rundir import readout
from bayes_tactile.rundir.read import load_run

from .report_helpers import small_run


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return small_run(tmp_path_factory)


def _draws(n=3000, seed=0):
    """A posterior-like cloud around the paper's values, Student-t capacitance noise."""
    rng = np.random.default_rng(seed)
    return {
        "mu0": paper.PARAMETERS["mu0"] * np.exp(0.05 * rng.standard_normal(n)),
        "q": paper.Q * np.exp(0.05 * rng.standard_normal(n)),
        "gamma": paper.GAMMA + 0.05 * rng.standard_normal(n),
        "sigma_dC": 0.1e-15 * np.exp(0.2 * rng.standard_normal(n)),
        "nu_dC": np.full(n, 4.0),
    }


@pytest.mark.parametrize("reading_fF", [1.0, 2.5, 4.0])
def test_batch_equals_the_grid_method_within_monte_carlo_error(reading_fF):
    draws = _draws()
    y = -reading_fF * 1e-15
    batch = ForceReadout(draws, PAPER, None, np.random.default_rng(1)).predict(
        y, np.random.default_rng(2)
    )
    grid = core.predict_force_from_dC(draws, PAPER, y, np.random.default_rng(3))
    assert batch.method == "importance"
    # Standard error of a median from n effective samples of a near-normal predictive:
    # 1.2533 sd / sqrt(n), sd from the 90% interval (3.29 sd wide). The grid method
    # mixes 4 samples of each of 3,000 draws (n = 12,000); 4 combined errors allowed.
    sd = (grid.upper - grid.lower) / 3.29
    se = 1.2533 * sd * math.sqrt(1 / batch.ess + 1 / grid.samples.size)
    assert abs(batch.median - grid.median) < 4 * se
    # Interval ends: a 5% quantile's error is ~2.1x the median's for a normal.
    assert abs(batch.lower - grid.lower) < 4 * 2.1 * se
    assert abs(batch.upper - grid.upper) < 4 * 2.1 * se
    assert abs(batch.median_U - np.median(grid.U)) < 0.05 * np.median(grid.U)


def test_two_roots_of_a_curve_that_peaks_are_both_found():
    # gamma = -0.9 makes |dC| peak inside (0, 0.5 H]; a reading above its value at
    # U_max meets the curve twice. The batch mixture must match the grid.
    # One curve for every draw (q, gamma fixed; mu0 varies), so every draw reaches it.
    draws = _draws()
    draws["gamma"] = np.full(draws["gamma"].size, -0.9)
    draws["q"] = np.full(draws["q"].size, paper.Q)
    readout_ = ForceReadout(draws, PAPER, None, np.random.default_rng(1))
    assert np.all(np.isfinite(readout_.second_root_above))  # the peak lies inside
    at_max = float(-np.exp(readout_.second_root_above[0]))
    y = 1.01 * at_max  # slightly above |dC(U_max)|: two roots for every draw
    assert readout_.coverage(y) == 1.0
    batch = readout_.predict(y, np.random.default_rng(2))
    grid = core.predict_force_from_dC(draws, PAPER, y, np.random.default_rng(3))
    sd = (grid.upper - grid.lower) / 3.29
    # The second root sits near U_max, where many proposals fall outside the prior's
    # range; the batch may then fall back to the grid (its own random stream), and
    # either way must agree with an independent grid result.
    n_batch = batch.ess if batch.method == "importance" else grid.samples.size
    se = 1.2533 * sd * math.sqrt(1 / n_batch + 1 / grid.samples.size)
    assert abs(batch.median - grid.median) < 4 * se


def test_a_batch_gives_each_reading_what_it_gives_alone():
    # predict_many finds the roots of many readings by one sorted search per draw,
    # predict (one reading) by bisection of all draws at once; the weights and
    # quantiles of a reading depend on that reading only. So: equal, exactly,
    # including readings that meet a peaked curve twice (gamma = -0.9 for 1% of the
    # draws: readings of 1.19-1.31 fF meet those curves twice).
    draws = _draws()
    draws["gamma"][::100] = -0.9
    readout_ = ForceReadout(draws, PAPER, None, np.random.default_rng(1))
    assert readout_.two_root_draws.size == 30 and batch_module._SEARCH_PER_DRAW < 40
    ys = -np.linspace(0.8, 4.5, 40) * 1e-15
    many = readout_.predict_many(ys, np.random.default_rng(2))
    alone = [readout_.predict(y, np.random.default_rng(2)) for y in ys]
    # A reading that falls back to the grid method draws from the rng in turn: the
    # batch's stream differs from a fresh one; compare the importance rows.
    same = [a == b for a, b in zip(many, alone, strict=True) if a.method == "importance"]
    assert len(same) >= 35 and all(same)
    peaked = readout_.two_root_draws
    low = np.exp(readout_.second_root_above[peaked].min())  # |dC(U_max)|
    twice = (-ys > low) & (-ys < np.exp(readout_.reach[1][peaked].max()))  # below the peak
    assert twice.sum() >= 2
    assert any(b.method == "importance" for b, t in zip(many, twice, strict=True) if t)
    reversed_ = readout_.predict_many(ys[::-1], np.random.default_rng(2))[::-1]
    assert [b for b in reversed_ if b.method == "importance"] == [
        b for b in many if b.method == "importance"
    ]


def test_weighted_quantiles_equal_a_full_sort():
    rng = np.random.default_rng(3)
    for size in (1, 2, 7, 5000):
        values = rng.standard_t(3, size) * 10 ** rng.uniform(-3, 3)
        weights = rng.exponential(size=size) * (rng.random(size) < 0.9)
        weights[0] += 1.0  # at least one positive weight
        probs = (0.05, 0.5, 0.95)
        order = np.argsort(values)
        cdf = np.cumsum(weights[order])
        at = np.minimum(np.searchsorted(cdf, np.array(probs) * cdf[-1]), size - 1)
        expected = tuple(values[order][at])
        # The binned search sums the weights in another order: a target that falls
        # within rounding (1e-12 of the total) of a sample's cumulative weight may
        # pick its neighbour; these draws have no such tie.
        assert batch_module._weighted_quantiles(values, weights, probs) == expected


def test_one_coverage_rule_in_both_directions(run_dir):
    run = load_run(run_dir)
    # Beyond every draw's curve the grid method refuses first; between the envelope and
    # 99% of the draws the coverage rule does (both are ReadoutErrors naming the reading).
    # 400 fF: about 85 times the largest reading of the data (4.7 fF).
    with pytest.raises(readout.ReadoutError, match=r"outside the range the posterior draws"):
        readout.force_from_capacitance(run, 400.0)
    reach = readout.forces_from_capacitances(run, [400.0]).iloc[0]
    assert reach["status"] == "refused" and reach["coverage"] < readout.MIN_REACHING
    with pytest.raises(readout.ReadoutError, match=r"outside the force range of every"):
        readout.capacitance_from_force(run, 0.01)
    # Just above the smallest force some draws reach (the 0.5% quantile of each draw's
    # smallest force, mu0 K(U -> 0+)): refused by the same 99% rule.
    K_lo = model.force_per_mu0(np.array([U_MIN_OVER_H * run.design.H]), run.design)[0]
    lowest = run.draws().mu0 * K_lo
    with pytest.raises(readout.ReadoutError, match=r"only .*% of the posterior draws"):
        readout.capacitance_from_force(run, float(np.quantile(lowest, 0.005)))


def test_a_reading_beyond_the_calibration_is_flagged_and_warned(run_dir):
    run = load_run(run_dir)
    lo, hi = readout.calibrated_depths(run)
    inside = core.predict_dC_from_force(
        run.draws(), run.design, 1.0, np.random.default_rng(0), run.likelihood
    )
    assert inside.n_draws  # the run predicts
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        far = readout.force_from_capacitance(
            run, 0.6
        )  # shallower than any data point, above the noise
    assert far.extrapolated and far.to_dict()["extrapolated"] is True
    assert any(issubclass(w.category, readout.ExtrapolationWarning) for w in caught)
    assert readout.is_extrapolated(0.5 * (lo + hi), (lo, hi)) is False


def test_batch_rows_refuse_per_reading_and_keep_the_rest(run_dir):
    rows = readout.forces_from_capacitances(run_dir, [2.0, 40.0, -1.0, 3.0]).to_dict("records")
    assert [r["status"] for r in rows] == ["ok", "refused", "refused", "ok"]
    assert rows[0]["lower"] < rows[0]["median"] < rows[0]["upper"]
    assert "0." in rows[1]["reason"] or "%" in rows[1]["reason"]


def test_cli_dC_file_csv_and_json(run_dir, tmp_path, capsys):
    path = tmp_path / "readings.csv"
    path.write_text("# lab trace\ndC [fF]\n2.0\n3.0\n")
    assert main(["predict", str(run_dir), "--dC-file", str(path)]) == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert [r["value"] for r in rows] == ["2.0", "3.0"]
    assert float(rows[0]["median"]) < float(rows[1]["median"])
    assert main(["predict", str(run_dir), "--dC-file", str(path), "--json"]) == 0
    assert len(json.loads(capsys.readouterr().out)) == 2


@pytest.mark.parametrize(
    "text, needle",
    [
        ("", "no header"),
        ("force\n1\n", "header 'force'"),
        ("dC [kF]\n1\n", "header"),
        ("dC [fF]\n", "no readings"),
        ("dC [fF]\n1\nabc\n", "line 3: 'abc' is not a number"),
        ("dC [fF]\nnan\n", "not a finite number"),
        # float() reads these as 10 and 3; a data file does not (csv_reader.read_number).
        ("dC [fF]\n1_0\n", "line 2: '1_0' is not a number"),
        ("dC [fF]\n\uff13\n", "line 2: '\uff13' is not a number"),
    ],
)
def test_bad_readings_files_are_refused_with_file_and_line(tmp_path, text, needle):
    path = tmp_path / "r.csv"
    path.write_text(text)
    with pytest.raises(readout.ReadoutError, match=needle) as info:
        readout.read_values_csv(path)
    assert str(info.value).startswith(str(path))


def test_a_reading_within_the_capacitance_noise_is_refused_naming_the_resolution(run_dir):
    """At zero change a reading is noise alone: with the small run's Gaussian dC noise,
    90% of such readings lie within z_0.95 sigma_dC of 0 (sigma_dC: the posterior
    median). A reading inside that is refused in both directions of use; one outside
    it is predicted."""
    from scipy import stats

    run = load_run(run_dir)
    assert run.likelihood.get("dC").family == "normal"
    floor = stats.norm.ppf(0.95) * float(np.median(run.draws()["sigma_dC"]))
    assert readout.noise_floor(run) == pytest.approx(floor, rel=1e-12)
    inside = 0.5 * floor * 1e15
    with pytest.raises(readout.ReadoutError, match=r"within the capacitance noise") as err:
        readout.force_from_capacitance(run, inside)
    assert f"resolves at the 90% level is {floor * 1e15:.3g} fF" in str(err.value)
    (row,) = readout.forces_from_capacitances(run, [inside]).to_dict("records")
    assert row["status"] == "refused" and "cannot be told from no load" in row["reason"]
    above = readout.forces_from_capacitances(run, [3.0]).iloc[0]
    assert above["status"] == "ok" and above["lower"] > 0
