"""The worked example of README "Your own sensor", end to end: run, report, predict.

The example (runs/example-own-sensor.toml, sensors/example-50um.toml,
data/example-own-sensor.csv) was generated from the model by
scripts/make_example_data.py with known parameters and stated noise; the posterior
must recover them.
"""

from __future__ import annotations

import html
import importlib.util
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy import optimize

from bayes_tactile.cli.app import main
from bayes_tactile.physics import model
from bayes_tactile.physics.design import load_sensor
from bayes_tactile.reporting.sections.common import eps_r_statement
from bayes_tactile.rundir import load_run
from bayes_tactile.rundir.read import resolved_config_hash
from bayes_tactile.workflows.config import load_run_config

ROOT = Path(__file__).resolve().parents[1]


def _generator():
    spec = importlib.util.spec_from_file_location(
        "make_example_data", ROOT / "scripts" / "make_example_data.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_shipped_example_data_are_what_the_script_generates():
    generator = _generator()
    shipped = (ROOT / "data" / "example-own-sensor.csv").read_text(encoding="utf-8")
    assert generator.text() == shipped


def _example_tree(tmp_path: Path) -> Path:
    """The example's three files in the repository's layout, under tmp_path."""
    for relative in (
        "runs/example-own-sensor.toml",
        "sensors/example-50um.toml",
        "data/example-own-sensor.csv",
    ):
        target = tmp_path / relative
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(ROOT / relative, target)
    return tmp_path / "runs" / "example-own-sensor.toml"


#: What sensors/example-50um.toml states as the source of its eps_r.
STATED = "example value: a PDMS (Sylgard 184) datasheet's 2.65 at 100 kHz"


def test_the_sensor_files_eps_r_source_reaches_config_json_and_the_report(tmp_path):
    config = load_run_config(_example_tree(tmp_path))
    resolved = config.to_dict()
    assert resolved["sensor"]["name"] == load_sensor(ROOT / "sensors" / "example-50um.toml").name
    assert resolved["sensor"]["eps_r_source"].startswith(STATED)
    statement = eps_r_statement(resolved, config.design.eps_r, paper_data=False)
    assert statement.startswith(f"εr = 2.65 as set in the run's sensor design (source: {STATED}")
    # Where eps_r comes from describes the run and does not change it: not in the hash.
    resolved["sensor"]["eps_r_source"] = "measured"
    assert resolved_config_hash(resolved) == config.config_hash()


@pytest.mark.slow
def test_example_runs_reports_predicts_and_recovers_the_truth(tmp_path, capsys):
    truth = _generator().TRUTH
    run_file = _example_tree(tmp_path)
    assert main(["run", str(run_file), "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "This is what I understood:" in err
    assert "32 loading points in 2 test(s) at 8 depths" in err
    run_dir = run_file.parent / "example-own-sensor"

    summary = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
    assert summary["converged"]
    # Draws in SI (posterior.nc stores sigma_dC in fF, with its si_factor).
    draws = load_run(run_dir).draws()
    values = {name: np.asarray(draws[name]).ravel() for name in truth}
    # 99% central intervals: the data are one fixed draw, so each truth lies in its
    # 90% interval with probability 0.9; at 99% a chance miss among five parameters
    # has probability about 5%, and the check is deterministic for the fixed seed.
    for name, value in truth.items():
        low, high = np.quantile(values[name], [0.005, 0.995])
        assert low <= value <= high, (name, value, low, high)
    # Each test's baseline C0, a parameter measured by its zero readings: the same
    # 99% intervals hold the generator's C0 (seven checks in all, about 7% chance miss).
    C0 = draws["C0"]
    for j, (test, value) in enumerate(sorted(_generator().BASELINES.items())):
        low, high = np.quantile(C0[:, j], [0.005, 0.995])
        assert low <= value <= high, (test, value, low, high)
        assert f"C0[{test}]" in summary["parameters"]

    report_dir = tmp_path / "report"
    assert main(["report", str(run_dir), "--out", str(report_dir)]) == 0
    page = (report_dir / "index.html").read_text(encoding="utf-8")
    assert html.escape(f"source: {STATED}") in page  # the report escapes text as html.escape
    assert "no source stated" not in page

    # The force behind a 3 fF capacitance decrease, from the generating parameters.
    design = load_sensor(ROOT / "sensors" / "example-50um.toml").design
    U = optimize.brentq(
        lambda u: model.capacitance_change(u, truth["q"], truth["gamma"], design) + 3e-15,
        1e-6,
        500e-6,
        xtol=1e-15,
    )
    force = float(model.contact_force(U, truth["mu0"], design))
    capsys.readouterr()
    assert main(["predict", str(run_dir), "--dC", "3", "--unit", "fF", "--json"]) == 0
    prediction = json.loads(capsys.readouterr().out)
    assert prediction["lower"] <= force <= prediction["upper"], (force, prediction)
