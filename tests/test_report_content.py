"""What the report says, and when: paper content only for the paper's data, honest
read-back intervals, Pareto k as ArviZ categorises it.

A user's own sensor (D_e = 50 um, eight depths, data simulated from the model with
one force set below the one before it) must get a report without a word of the
paper's numbers, and its own suspicious point found by the general check.
"""

from __future__ import annotations

import csv
import html
import json

import numpy as np
import pytest
from scipy import stats

from bayes_tactile.data.csv_reader import is_paper_table1
from bayes_tactile.physics import model, paper
from bayes_tactile.physics.design import PAPER
from bayes_tactile.predict import core as predict
from bayes_tactile.reporting import report
from bayes_tactile.reporting.sections import checks
from bayes_tactile.reporting.sections.common import suspicious_forces

from .report_helpers import OWN_DESIGN_UM, OWN_SUSPICIOUS_UM, own_sensor_run, parse, small_run

#: Phrases that belong to the paper's Table 1 only.
PAPER_PHRASES = (
    "paper's deterministic fit",
    "the paper's values",
    "paper's value",
    "not given in the paper",
    f"{paper.MU0_PRINTED / 1e3:.2f}",
    "90 µm",
    "Green dash-dot",
    "Green lines",
)


def _csv(path):
    with path.open(newline="", encoding="utf-8") as stream:
        return list(csv.DictReader(stream))


@pytest.fixture(scope="module")
def own(tmp_path_factory):
    run_dir = own_sensor_run(tmp_path_factory)
    index = report.build_report(run_dir, tmp_path_factory.mktemp("own-report") / "r")
    text = index.read_text(encoding="utf-8")
    return index, html.unescape(text), parse(text)


@pytest.fixture(scope="module")
def table1(tmp_path_factory):
    index = report.build_report(
        small_run(tmp_path_factory), tmp_path_factory.mktemp("t1") / "r", max_draws=1000
    )
    text = index.read_text(encoding="utf-8")
    return index, html.unescape(text), parse(text)


def test_own_sensor_report_has_no_paper_content(own):
    index, text, page = own
    for phrase in PAPER_PHRASES:
        assert phrase not in text, phrase
    headline = page.tables[0][0]
    assert "paper" not in headline and "least squares" in headline
    assert "paper" not in _csv(index.parent / "tables" / "headline.csv")[0]
    # The user's eps_r is stated as theirs.
    assert f"εr = {OWN_DESIGN_UM['eps_r']:g} as set in the run's sensor design" in text


def test_table1_report_keeps_the_paper_content(table1):
    index, text, page = table1
    assert "paper" in page.tables[0][0]
    for phrase in (
        "paper's deterministic fit",
        "not given in the paper",
        "224.02",
        "Green dash-dot",
    ):
        assert phrase in text, phrase


def test_own_suspicious_point_found_by_the_general_check(own):
    index, text, page = own
    assert "SUSPICIOUS DATA POINT" in [t for t, _ in page.banner_titles]
    flagged = [float(r["U_um"]) for r in _csv(index.parent / "tables" / "data.csv") if r["flag"]]
    assert flagged == [pytest.approx(OWN_SUSPICIOUS_UM)]


def test_paper_data_is_recognised_by_name_or_declared_source(tmp_path):
    from bayes_tactile.data.csv_reader import load_dataset
    from bayes_tactile.data.measurements import dataset_from_arrays

    assert is_paper_table1(load_dataset("paper-table1"))
    U, F = np.array([30e-6, 60e-6]), np.array([1.0, 2.0])
    assert not is_paper_table1(dataset_from_arrays(U, F, None, name="mine"))
    declared = dataset_from_arrays(
        U, F, None, name="copy", metadata={"source": "Kalayeh & Charalambides 2018, Table 1"}
    )
    assert is_paper_table1(declared)


def test_suspicious_forces_compares_with_the_shallower_depth():
    from bayes_tactile.data.csv_reader import load_dataset

    assert suspicious_forces(load_dataset("paper-table1")) == [2]  # 90 um, docs/paper.md §8


def test_loo_is_reported_by_pareto_k_category_never_as_fail(own, table1):
    assert checks.good_k(16000) == pytest.approx(0.7)  # min(1 - 1/log10 S, 0.7)
    assert checks.good_k(100) == pytest.approx(0.5)  # 1 - 1/2
    assert checks.k_counts([0.1, 0.69, 0.8, 1.2, 0.7], 0.7) == {
        "good": 3,
        "bad": 1,
        "very bad": 1,
    }
    for index, _, page in (own, table1):
        loo = next(t for t in page.tables if t[0][:2] == ["observations", "n"])
        for row in loo[1:]:
            assert "FAIL" not in row[-1] and "PASS" not in row[-1]
            assert "good" in row[-1] or "bad" in row[-1]
        rows = _csv(index.parent / "tables" / "loo.csv")
        for r in rows:
            total = int(r["n_good"]) + int(r["n_bad"]) + int(r["n_very_bad"])
            assert total == int(r["n"])


def _model_data(n, rng, theta, sigma_F, sigma_dC, U_max):
    """Readings of the model at true forces uniform over its range (the read-back's prior)."""
    U_grid = np.linspace(1e-6 * PAPER.H, U_max, 4000)
    K = model.force_per_mu0(U_grid, PAPER)
    F_true = theta["mu0"] * rng.uniform(K[0], K[-1], n)
    U = np.interp(F_true / theta["mu0"], K, U_grid)
    dC = model.capacitance_change(U, theta["q"], theta["gamma"], PAPER)
    return F_true + sigma_F * rng.standard_normal(n), dC + sigma_dC * rng.standard_normal(n)


def test_force_read_back_covers_90_percent_of_model_generated_points():
    # A posterior concentrated at the truth, Gaussian noise at the values it states:
    # readings of forces drawn from the read-back's own force prior (uniform over the
    # model's range), so the 90% predictive interval of the measured force is
    # calibrated and the count inside is binomial(n, 0.9). Readings the model cannot
    # reach once noise is added (within a noise width of the range's ends, ~1%) are
    # refused and left out; that shifts the coverage by far less than the band.
    rng = np.random.default_rng(90)
    theta = dict(paper.PARAMETERS)
    sigma_F, sigma_dC, n_draws = 0.3, 0.15e-15, 200
    draws = {
        **{k: np.full(n_draws, v) for k, v in theta.items()},
        "sigma_F": np.full(n_draws, sigma_F),
        "sigma_dC": np.full(n_draws, sigma_dC),
    }
    F_meas, dC_meas = _model_data(200, rng, theta, sigma_F, sigma_dC, 0.5 * PAPER.H)
    inside, inside_applied, n = 0, 0, 0
    for F, dC in zip(F_meas, dC_meas, strict=True):
        try:
            measured = predict.predict_measured_force_from_dC(draws, PAPER, dC, rng)
            applied = predict.predict_force_from_dC(draws, PAPER, dC, rng)
        except ValueError:
            continue
        n += 1
        inside += measured.lower <= F <= measured.upper
        inside_applied += applied.lower <= F <= applied.upper
    assert n >= 190
    # Central 99.8% of binomial(n, 0.9): about 0.84 to 0.95 of n for n = 200.
    lo, hi = stats.binom.ppf([0.001, 0.999], n, 0.9)
    assert lo <= inside <= hi, (inside, n, lo, hi)
    # The interval of the applied force alone (the old read-back) misses the force
    # noise and covers far less: the reason the report once marked clean points FAIL.
    assert inside_applied < lo, (inside_applied, n)


def test_a_sensor_files_eps_r_source_reaches_config_json_and_the_report(tmp_path):
    """The stated branch, end to end: [sensor] file -> config.json -> the report's text."""
    from pathlib import Path

    from bayes_tactile.physics.design import load_sensor
    from bayes_tactile.workflows.run import run

    from .calib_helpers import toml_value
    from .report_helpers import SMALL_SAMPLER

    root = Path(__file__).resolve().parents[1]
    sensor = root / "sensors" / "example-50um.toml"
    stated = load_sensor(sensor).eps_r_source
    lines = [
        'name = "stated-eps"',
        "[data]",
        f"dataset = {toml_value(str(root / 'data' / 'example-own-sensor.csv'))}",
        "[sensor]",
        f"file = {toml_value(str(sensor))}",
        "[prior]",
        'file = "weakly-informative"',
        "[likelihood]",
        'observables = ["F", "dC"]',
        "[likelihood.F]",
        'family = "normal"\nnoise = "absolute"\nsigma = "sampled"',
        "[likelihood.dC]",
        'family = "normal"\nnoise = "absolute"\nsigma = "sampled"',
        "[sampler]",
        *(f"{k} = {toml_value(v)}" for k, v in SMALL_SAMPLER.items()),
    ]
    config = tmp_path / "stated-eps.toml"
    config.write_text("\n".join(lines) + "\n", encoding="utf-8")
    outcome = run(config, out=tmp_path / "run", progress=False, command=["pytest"])
    written = json.loads((outcome.directory / "config.json").read_text(encoding="utf-8"))
    assert written["sensor"]["eps_r_source"] == stated
    index = report.build_report(outcome.directory, tmp_path / "report", max_draws=500)
    text = html.unescape(index.read_text(encoding="utf-8"))
    assert f"(source: {stated})" in text
    assert "no source stated" not in text
