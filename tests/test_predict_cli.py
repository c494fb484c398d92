"""Tests of ``bayes-tactile predict`` and the importable functions behind it."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bayes_tactile.cli.app import main
from bayes_tactile.predict import core as predict
from bayes_tactile.rundir import readout as calibration
from bayes_tactile.rundir.read import load_run

from .report_helpers import small_run

JSON_KEYS = {
    "coverage",
    "extrapolated",
    "calibrated_U_um",
    "median_U_um",
    "run",
    "converged",
    "given",
    "quantity",
    "unit",
    "level",
    "median",
    "lower",
    "upper",
    "si",
    "n_draws",
    "n_draws_reaching",
    "n_samples",
    "seed",
}


@pytest.fixture(scope="session")
def run_dir(tmp_path_factory):
    return small_run(tmp_path_factory)


@pytest.fixture(scope="session")
def run(run_dir):
    return load_run(run_dir)


def _json(capsys, *args: str) -> dict:
    assert main(["predict", *args, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_force_from_dC_json_keys_and_convention(run_dir, capsys):
    out = _json(capsys, str(run_dir), "--dC", "3")
    assert set(out) == JSON_KEYS
    assert out["quantity"] == "force" and out["unit"] == "N" and out["level"] == 0.9
    assert out["given"]["convention"] == "C0 - C"
    assert out["given"]["value_si"] == pytest.approx(-3e-15)
    assert out["lower"] < out["median"] < out["upper"]
    assert out["si"]["median"] == out["median"]
    assert out["converged"] is False
    # Table 1: C0 - C = 3.06 fF at 90 um, where the force trend gives about 2.5 N.
    assert 1.0 < out["median"] < 4.0


def test_signed_reading_gives_the_same_prediction(run_dir, capsys):
    plain = _json(capsys, str(run_dir), "--dC", "3")
    signed = _json(capsys, str(run_dir), "--dC", "-3", "--signed")
    assert signed["given"]["convention"] == "C - C0"
    for key in ("median", "lower", "upper"):
        assert signed[key] == plain[key]


def test_units_are_converted(run_dir, capsys):
    fF = _json(capsys, str(run_dir), "--dC", "3")
    pF = _json(capsys, str(run_dir), "--dC", "0.003", "--unit", "pF")
    assert pF["median"] == pytest.approx(fF["median"], rel=1e-12)
    N = _json(capsys, str(run_dir), "--force", "2.5")
    mN = _json(capsys, str(run_dir), "--force", "2500", "--unit", "mN")
    assert mN["median"] == pytest.approx(N["median"], rel=1e-12)


def test_dC_from_force_reports_the_decrease(run_dir, capsys):
    out = _json(capsys, str(run_dir), "--force", "2.5")
    assert set(out) == JSON_KEYS
    assert out["quantity"] == "capacitance" and out["unit"] == "fF"
    assert out["lower"] < out["median"] < out["upper"]
    # The decrease is minus C - C0: flipped quantiles.
    assert out["median"] == pytest.approx(-out["si"]["median"] * 1e15)
    assert out["lower"] == pytest.approx(-out["si"]["upper"] * 1e15)
    assert 1.0 < out["median"] < 6.0


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--dC", "-3"], "--signed"),  # negative magnitude: ambiguous
        (["--dC", "3", "--signed"], "increase"),  # positive C - C0
        (["--dC", "0"], "no load"),
        (["--force", "2", "--signed"], "--signed"),
        (["--dC", "3", "--unit", "N"], "allowed"),
        (["--force", "2", "--unit", "fF"], "allowed"),
        (["--force", "0.05"], "U -> 0"),  # below the model's smallest force
        (["--force", "0.2"], "U -> 0"),  # within reach of too few draws
        (["--dC", "300"], "outside the range"),
    ],
)
def test_refusals_exit_2_with_a_reason(run_dir, capsys, args, needle):
    assert main(["predict", str(run_dir), *args]) == 2
    err = capsys.readouterr().err
    assert needle in err and "error" in err


def test_text_output_and_warning(run_dir, capsys):
    assert main(["predict", str(run_dir), "--dC", "3"]) == 0
    captured = capsys.readouterr()
    assert "median" in captured.out and "90% interval" in captured.out
    assert "did NOT converge" in captured.err


def test_importable_functions_match_predict(run):
    p = calibration.force_from_capacitance(run, 3.0, seed=11)
    direct = predict.predict_force_from_dC(
        run.draws(),
        run.design,
        -3e-15,
        np.random.default_rng(np.random.SeedSequence([11, 5])),
        run.likelihood,
    )
    assert (p.median, p.lower, p.upper) == (direct.median, direct.lower, direct.upper)
    assert p.interval == (p.lower, p.upper)
    again = calibration.force_from_capacitance(run.path, 3.0, seed=11)  # a path works too
    assert again.median == p.median


def test_reading_to_si_sign_convention():
    assert calibration.reading_to_si(3.0) == pytest.approx(-3e-15)
    assert calibration.reading_to_si(-3.0, signed=True) == pytest.approx(-3e-15)
    assert calibration.reading_to_si(2.0, "pF") == pytest.approx(-2e-12)
    with pytest.raises(ValueError, match="signed"):
        calibration.reading_to_si(-3.0)
    with pytest.raises(ValueError, match="increase"):
        calibration.reading_to_si(3.0, signed=True)
    with pytest.raises(ValueError, match="allowed"):
        calibration.reading_to_si(3.0, "kF")
    with pytest.raises(ValueError, match="finite"):
        calibration.reading_to_si(float("nan"))
