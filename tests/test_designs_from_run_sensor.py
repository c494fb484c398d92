"""compare and plan build every design and sweep from the sensor of the run they start from.

A run calibrates a sensor of another geometry than the paper's (H, w_e, eps_r, ...
all changed), on data simulated from the model at known parameters; the comparison's
and the plan's designs must be that sensor with only the named field changed, and the
metrics those of that geometry.
"""

from __future__ import annotations

import dataclasses
import html
import json
from pathlib import Path

import numpy as np
import pytest

from bayes_tactile.io.errors import ConfigError
from bayes_tactile.physics import model
from bayes_tactile.physics.design import PAPER
from bayes_tactile.rundir import load_run
from bayes_tactile.workflows.compare.compute import (
    read_inputs,
    run_draws,
    subsample_draws,
    sweep_summary,
)
from bayes_tactile.workflows.compare.config import load_compare_config
from bayes_tactile.workflows.compare.core import compare, understood_comparison
from bayes_tactile.workflows.compare.metrics import MetricSettings, design_metrics
from bayes_tactile.workflows.plan.core import plan

from .calib_helpers import write_csv, write_run

REPO = Path(__file__).resolve().parents[1]

#: The user's own sensor, in um (eps_r dimensionless): every field but T_e differs
#: from the paper's.
OWN = {"H": 2000, "L_p": 2000, "w_p": 2500, "T_p": 500, "S_b": 1200, "D_e": 50,
       "D_p": 800, "w_e": 800, "eps_r": 2.7}  # fmt: skip
OWN_DESIGN = dataclasses.replace(
    PAPER, **{k: (v if k == "eps_r" else v / 1e6) for k, v in OWN.items()}
)
#: Fixed noise scales (four sampled parameters) and a short chain: the test is about
#: geometry, not convergence.
LIKELIHOOD = {
    "F": {"family": "normal", "sigma": 0.05, "sigma_unit": "N"},
    "dC": {"family": "normal", "sigma": 0.05, "sigma_unit": "fF"},
}
SAMPLER = {"ensembles": 2, "walkers": 8, "chunk": 200, "check_every": 100,
           "max_steps": 400, "prior_draws": 200, "stop_early": False}  # fmt: skip


@pytest.fixture(scope="module")
def own_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("own")
    rng = np.random.default_rng(5)
    U = np.linspace(30e-6, 300e-6, 8)
    F = model.contact_force(U, 230e3, OWN_DESIGN) + rng.normal(0, 0.05, U.size)
    dC = model.capacitance_change(U, 0.3, -0.2, OWN_DESIGN) + rng.normal(0, 0.05e-15, U.size)
    data = write_csv(tmp, "own", U * 1e6, F, dC * 1e15)
    cfg = write_run(
        tmp, name="own", dataset=str(data), likelihood=LIKELIHOOD, sampler=SAMPLER,
        design={"units": "um", **OWN},
    )  # fmt: skip
    from bayes_tactile.workflows.run import run

    return tmp, run(cfg)


def _compare_file(tmp, body="", *, sweep=False):
    path = tmp / ("compare-own-sweep.toml" if sweep else "compare-own.toml")
    path.write_text(
        'name = "compare-own"\nmode = "transfer"\ndraws = 200\n[calibration]\nrun = "own"\n'
        "[metrics]\nlow_force = 0.3\nforce_range = [0.3, 1.0]\nforce_at = 0.8\n"
        '[[designs]]\nlabel = "D_e = 30 um"\nunits = "um"\nD_e = 30\n' + body
        + ('[sweep]\nfield = "D_e"\nunits = "um"\nvalues = [30, 80]\n' if sweep else "")
    )  # fmt: skip
    return path


def test_compare_designs_and_sweep_are_the_runs_sensor_with_the_gap_changed(
    own_run, tmp_path, capsys
):
    """comparison.json (--json), the echo and the page, from one comparison."""
    from bayes_tactile.cli.app import main

    tmp, outcome = own_run
    path = _compare_file(tmp)
    assert main(["compare", str(path), "--out", str(tmp_path / "c"), "--json"]) == 0
    shown = capsys.readouterr()
    summary, messages = json.loads(shown.out), json.loads(shown.out)["messages"]
    # The echo ("what I understood", before the computation) gives the full geometry.
    assert (
        "H 2000, L_p 2000, w_p 2500, T_e 100, T_p 500, S_b 1200, D_e 30, D_p 800, w_e 800 um"
        in shown.err
    )
    page = html.unescape((tmp_path / "c" / "index.html").read_text())
    assert "Every design's geometry: changes of the calibration run's sensor" in page
    assert "Where the calibration data end" in page
    cfg = load_compare_config(path)
    own30 = dataclasses.replace(OWN_DESIGN, D_e=30e-6)
    geometry = summary["designs"]["D_e = 30 um"]
    assert geometry["H_um"] == pytest.approx(2000) and geometry["w_e_um"] == pytest.approx(800)
    assert geometry["eps_r"] == 2.7 and geometry["D_e_um"] == pytest.approx(30)
    assert geometry == pytest.approx(
        {
            (k if k == "eps_r" else f"{k}_um"): (v if k == "eps_r" else v * 1e6)
            for k, v in own30.to_dict().items()
        },
        rel=1e-12,
    )
    base = summary["base_sensor"]
    assert base["H_um"] == pytest.approx(2000) and base["D_e_um"] == pytest.approx(50)
    # The metrics are those of the own sensor's geometry, draw for draw.
    draws = subsample_draws(run_draws(load_run(outcome.directory)), 200,
                            np.random.default_rng(2018))  # fmt: skip
    settings = MetricSettings(low_force=0.3, force_range=(0.3, 1.0), force_at=0.8)
    expected = design_metrics(draws, own30, settings).sensitivity_mean
    got = summary["metrics"]["D_e = 30 um"]["sensitivity_mean"]["q50"]
    assert got == pytest.approx(float(np.median(expected)), rel=1e-12, abs=0)
    # The paper's geometry with the gap changed gives another value (about 4% apart).
    paper30 = design_metrics(draws, dataclasses.replace(PAPER, D_e=30e-6), settings)
    assert got != pytest.approx(float(np.median(paper30.sensitivity_mean)), rel=1e-3, abs=0)
    # A sweep's 30 um point is the listed 30 um design, on the same sensor (computed
    # without its figure; test_compare writes one), and the echo names that sensor.
    inputs = read_inputs(load_compare_config(_compare_file(tmp, sweep=True)))
    sweep = sweep_summary(inputs.config, draws)["quantiles"]["sensitivity_mean"]
    assert sweep[2][0] == pytest.approx(got, rel=1e-12, abs=0)
    line = understood_comparison(inputs.config, inputs)["sweep"]
    assert "every other field of sensor" in line and "H 2000," in line and "eps_r 2.7" in line
    # Where the data end: the depths and the largest force of the run's data.
    data = summary["calibration_data"][cfg.calibration_run]
    assert data["U_max_um"] == pytest.approx(300)
    assert data["F_max_N"] == pytest.approx(float(np.max(load_run(outcome.directory).dataset.F)))
    assert any(m.startswith("EXTRAPOLATED") for m in messages) == (data["F_max_N"] < 1.0)


def test_a_base_that_contradicts_the_runs_sensor_is_refused(own_run, tmp_path):
    tmp, _ = own_run
    path = _compare_file(tmp, '[[designs]]\nlabel = "paper 30"\nbase = "paper"\nunits = "um"\n'
                               "D_e = 30\n")  # fmt: skip
    with pytest.raises(ConfigError, match=r"base = 'paper' \(paper-20um: H 1000.*is not the "
                       r"sensor of the run it starts from"):  # fmt: skip
        compare(path, out=tmp_path / "c")
    assert not (tmp_path / "c" / "comparison.json").exists()
    # A sensor file stating the run's own sensor is accepted as its base; one of
    # another sensor (the shipped example) is refused, relative to the file's folder.
    lengths = "".join(f"{k} = {v}\n" for k, v in OWN.items() if k != "eps_r")
    (tmp / "own-sensor.toml").write_text(
        f'[sensor]\nunits = "um"\n{lengths}T_e = 100\neps_r = 2.7\neps_r_source = "stated"\n'
    )
    for base, accepted in (
        ("own-sensor.toml", True),
        (str(REPO / "sensors/example-50um.toml"), False),
    ):
        path = _compare_file(
            tmp, f'[[designs]]\nlabel = "b"\nbase = "{base}"\nunits = "um"\nD_e = 30\n'
        )
        cfg = load_compare_config(path)
        if accepted:
            assert read_inputs(cfg).config.designs[1].design == dataclasses.replace(
                OWN_DESIGN, D_e=30e-6
            )
        else:
            with pytest.raises(ConfigError, match=r"example-50um: H 1200.*is not the sensor"):
                read_inputs(cfg)


def test_a_design_judged_on_the_runs_sensor_not_the_papers(own_run, tmp_path):
    """D_e = 300 um is over H / 5 of the paper's 1000 um layer, within it for H = 2000 um;
    S_b = 1900 um puts the electrode outside the own 2000 um layer."""
    tmp, _ = own_run
    path = tmp / "wide.toml"
    path.write_text(
        'name = "wide"\nmode = "transfer"\n[calibration]\nrun = "own"\n'
        '[[designs]]\nunits = "um"\nD_e = 300\n[[designs]]\nunits = "um"\nS_b = 1950\n'
    )
    with pytest.raises(ConfigError, match=r"S_b \+ T_e = 2050 um.*changing sensor"):
        compare(path, out=tmp_path / "w")


def test_plan_designs_are_the_runs_sensor_with_the_gap_changed(own_run, tmp_path):
    tmp, _ = own_run
    path = tmp / "plan-own.toml"
    path.write_text(
        'name = "plan-own"\n[belief]\nrun = "own"\n[monte_carlo]\nseed = 3\n'
        "[spec]\nforce_range = [0.3, 1.0]\nresolution = 0.05\ncapacitance_noise = 0.05\n"
        "dynamic_range = 0.5\n[designs]\nassumptions = [\"transfer\"]\nouter = 10\ninner = 10\n"
        '[[designs.list]]\nlabel = "own, D_e = 30 um"\nunits = "um"\nD_e = 30\n'
        '[designs.sweep]\nfield = "w_e"\nunits = "um"\nvalues = [600, 700]\n'
        '[designs.calibration]\nunits = "um"\ndepths = [100, 200]\n'
    )  # fmt: skip
    result = plan(path, out=tmp_path / "p")
    geometry = result.summary["designs"]["geometry"]
    for label, changed in (("own, D_e = 30 um", {"D_e": 30}), ("w_e = 600 um", {"w_e": 600})):
        expected = {**OWN, "T_e": PAPER.T_e * 1e6, **changed}
        for field, value in expected.items():
            key = field if field == "eps_r" else f"{field}_um"
            assert geometry[label][key] == pytest.approx(value, rel=1e-12), (label, field)
    assert result.summary["designs"]["base_sensor"]["H_um"] == pytest.approx(2000)
    assert result.summary["designs"]["calibration_data"]["U_max_um"] == pytest.approx(300)
