"""The next sensor in a plan file: [designs] and [spec], the ranking, its outputs.

Known answers: a spec every draw meets (P = 1) against one no draw can (P = 0) by
construction of the dynamic-range threshold; the SE of a share is checked against
its definition on the run's own draws (ensemble_ess of the indicator), and on
independent draws against the binomial sqrt(p (1 - p) / n) exactly.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from bayes_tactile.cli.app import main
from bayes_tactile.inference.convergence import ensemble_ess
from bayes_tactile.physics.design import PAPER_SPEC
from bayes_tactile.rundir import load_run
from bayes_tactile.workflows.plan.config import PlanConfigError, load_plan_config, resolve_designs
from bayes_tactile.workflows.plan.designs import proportion_se, ranking_changes

from .plan_helpers import assert_refused, write_plan
from .report_helpers import parse, small_run

GOOD = """
name = "p"
[belief]
run = "run"
[spec]
force_range = [0.5, 2.0]
resolution = 1000.0
capacitance_noise = 0.05
dynamic_range = 0.0
[designs]
outer = 60
inner = 60
[[designs.list]]
label = "twenty"
units = "um"
D_e = 20
[designs.sweep]
field = "D_e"
units = "um"
values = [30, 60]
[designs.calibration]
units = "um"
depths = [40, 100]
"""


def test_designs_part_parsed_in_si_with_compare_labels(tmp_path):
    cfg = load_plan_config(write_plan(tmp_path, GOOD))
    assert [label for label, _ in cfg.designs.changes] == ["twenty", "D_e = 30 um", "D_e = 60 um"]
    assert cfg.designs.designs == ()  # geometry once the belief's sensor is known
    d = resolve_designs(cfg, PAPER_SPEC).designs  # a run of the paper's sensor
    assert cfg.readings == 0 and cfg.depths == ()  # the next sensor only
    assert [label for label, _ in d.designs] == ["twenty", "D_e = 30 um", "D_e = 60 um"]
    assert [design.D_e for _, design in d.designs] == pytest.approx([20e-6, 30e-6, 60e-6])
    assert d.calibration_depths == pytest.approx((40e-6, 100e-6))
    assert d.spec.capacitance_noise == pytest.approx(0.05e-15)  # fF -> F
    assert d.assumptions == ("transfer", "trend") and (d.outer, d.inner) == (60, 60)


@pytest.mark.parametrize(
    "old, new, fragments",
    [
        ("resolution = 1000.0", "resolution = -1", ["spec.resolution", "-1", "N", "positive"]),
        ("capacitance_noise = 0.05", "capacitance_noise = 0", ["spec.capacitance_noise", "fF"]),
        # Farads written where the key is in fF: refused, not a sensor 1e15 times quieter.
        (
            "capacitance_noise = 0.05",
            "capacitance_noise = 5e-17",
            ["spec.capacitance_noise", "5e-17 fF", "not in F"],
        ),
        ("force_range = [0.5, 2.0]", "force_range = [2.0, 0.5]", ["spec.force_range", "0 < a < b"]),
        ("dynamic_range = 0.0\n", "", ["[spec]", "dynamic_range"]),
        ("[designs]", '[designs]\nassumptions = ["guess"]', ["designs.assumptions", "'guess'"]),
        ("[designs]", "[designs]\nwalkers = 3", ["[designs]", "unknown key", "'walkers'"]),
        ("D_e = 20", "D_e = -20", ["designs.list[0]", "D_e"]),
        ('units = "um"\nD_e = 20', "D_e = 20", ["designs.list[0]", "units"]),
        ("values = [30, 60]", "values = [30]", ["designs.sweep.values", "two"]),
        ('field = "D_e"', 'field = "gap"', ["designs.sweep.field", "'gap'"]),
        ("depths = [40, 100]", "depths = [40, -1]", ["designs.calibration.depths[1]", "-1 um"]),
        ('label = "twenty"', 'label = "D_e = 30 um"', ["designs.sweep", "'D_e = 30 um'"]),
        ("[spec]", "[specification]", ["unknown key", "'specification'"]),
    ],
)
def test_bad_designs_part_refused_naming_file_key_value(tmp_path, old, new, fragments):
    assert_refused(tmp_path, GOOD, old, new, fragments)


def test_designs_without_spec_and_calibration_depth_outside_domain_refused(tmp_path):
    text = GOOD[: GOOD.index("[spec]")] + GOOD[GOOD.index("[designs]") :]
    with pytest.raises(PlanConfigError, match=r"\[designs\] needs \[spec\]"):
        load_plan_config(write_plan(tmp_path, text))
    path = write_plan(tmp_path, GOOD.replace("depths = [40, 100]", "depths = [40, 950]"))
    assert main(["plan", str(path), "--out", str(tmp_path / "out")]) == 2


def test_designs_of_a_belief_without_dC_refused_before_any_output(tmp_path, capsys):
    """A design is ranked by its capacitance calibration: a force-only belief cannot."""
    sensor = Path(__file__).resolve().parents[1] / "sensors" / "paper-20um.toml"
    belief = (
        f'prior = "weakly-informative"\nsensor = {json.dumps(str(sensor))}\n'
        '[belief.likelihood]\nobservables = ["F"]'
    )
    path = write_plan(tmp_path, GOOD.replace('run = "run"', belief))
    out = tmp_path / "out"
    assert main(["plan", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "[designs]" in err and "only ['F']" in err
    assert not out.exists()


def test_proportion_se_uses_the_ensemble_ess_of_the_indicator(tmp_path_factory):
    # Correlated draws of known layout: each walker an AR(1) chain with rho = 0.9
    # (integrated time (1 + rho) / (1 - rho) = 19), 4 ensembles x 400 steps x 8 walkers,
    # stored step-major within an ensemble as posterior.nc holds them.
    K, S, W = 4, 400, 8
    rng = np.random.default_rng(5)
    z = np.empty((K, S, W))
    z[:, 0] = rng.standard_normal((K, W))
    for t in range(1, S):
        z[:, t] = 0.9 * z[:, t - 1] + np.sqrt(1 - 0.81) * rng.standard_normal((K, W))
    ok = (z > 0).reshape(-1)
    se, ess = proportion_se(ok, (K, W))
    assert ess == pytest.approx(ensemble_ess(ok.astype(float).reshape(K, -1), W, "mean"))
    # The indicator's time is below z's but far above 1: the ESS is a fraction of ndraws.
    assert ess < ok.size / 4, ess
    p = ok.mean()
    assert se == pytest.approx(np.sqrt(p * (1 - p) / ess))
    assert se > 2 * np.sqrt(p * (1 - p) / ok.size)  # the naive SE would be too small
    # Independent draws: the binomial SE on ndraws; a share that never varies: 0.
    assert proportion_se(ok, None) == pytest.approx((np.sqrt(p * (1 - p) / ok.size), ok.size))
    assert proportion_se(np.ones(ok.size, bool), (K, W))[0] == 0.0
    # The run's smallest ESS per draw (from every step) caps what the kept draws claim.
    capped = proportion_se(ok, (K, W, 0.1 * ess / ok.size))[1]
    assert capped == pytest.approx(0.1 * ess)
    # A run's draws as load_run gives them: the layout is the run's, the ESS capped at n.
    run = load_run(small_run(tmp_path_factory))
    K, W = int(run.summary["ensembles"]), int(run.summary["walkers"])
    mu0 = run.draws()["mu0"]
    ok = mu0 <= np.median(mu0)
    expected = min(ensemble_ess(ok.astype(float).reshape(K, -1), W, "mean"), ok.size)
    assert proportion_se(ok, (K, W))[1] == pytest.approx(expected)


def test_ranking_changes_reads_the_orders():
    def row(label, a, rank, p, se=0.01):
        return dict(label=label, assumption=a, rank=rank, P_meets=p, P_se=se, eig=1, eig_se=0.1)

    same = [row("x", "transfer", 1, 0.9), row("y", "transfer", 2, 0.1)]
    same += [row("x", "trend", 1, 0.8), row("y", "trend", 2, 0.79)]
    r = ranking_changes(same)
    assert not r["changes"] and r["best_resolved"] == {"transfer": True, "trend": False}
    flipped = same[:2] + [row("y", "trend", 1, 0.8), row("x", "trend", 2, 0.2)]
    r = ranking_changes(flipped)
    assert r["changes"] and r["best"] == {"transfer": "x", "trend": "y"}


def test_cli_ranks_designs_end_to_end_with_a_known_answer(tmp_path_factory, tmp_path, capsys):
    """A dynamic-range spec of 0 N every draw meets (P = 1); one no force the model
    reaches can meet is refused before anything is written; one between ranks the
    designs, each P with its ESS-based SE."""
    run_dir = small_run(tmp_path_factory)
    text = GOOD.replace('run = "run"', f"run = {json.dumps(str(run_dir))}")
    path = write_plan(tmp_path, text)
    out = tmp_path / "out"
    assert main(["plan", str(path), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "designs under 'transfer'" in printed and "designs under 'trend'" in printed
    summary = json.loads((out / "plan.json").read_text())
    rows = summary["designs"]["rows"]
    assert len(rows) == 6 and all(r["P_meets"] == 1.0 and r["P_se"] == 0.0 for r in rows)
    assert all(r["eig_se"] > 0 for r in rows)
    # EIG about one's own q, gamma: capacitance only, so a finite, positive number.
    assert all(0 < r["eig"] < 20 for r in rows)
    lines = (out / "designs.csv").read_text().splitlines()
    assert lines[0].startswith("assumption,rank,design,D_e (um),P(meets spec),P SE,P ESS")
    assert len(lines) == 7
    page = parse((out / "index.html").read_text())
    assert not page.errors
    assert page.h2 == ["Which sensor to build next", "What the answer hangs on"]
    assert not (out / "plan.csv").exists()  # no [candidates]: no measurement plan

    # 0.07 N over [0.5, 1] N: the 20 um gap resolves better than 0.04 N at 1 N in 95% of
    # the Table 1 posterior, a 200 um gap no better than 0.10 N at 0.5 N in 95% (its
    # sensitivity is (200 / 20)^(1 + gamma) ~ 6 times smaller).
    spec = text.replace("resolution = 1000.0", "resolution = 0.07")
    spec = spec.replace("force_range = [0.5, 2.0]", "force_range = [0.5, 1.0]")
    spec = spec.replace("values = [30, 60]", "values = [30, 200]")
    path = write_plan(tmp_path, spec)
    assert main(["plan", str(path), "--out", str(tmp_path / "out2")]) == 0
    d = json.loads((tmp_path / "out2" / "plan.json").read_text())["designs"]
    transfer = [r for r in d["rows"] if r["assumption"] == "transfer"]
    p = {r["label"]: r["P_meets"] for r in transfer}
    assert p["twenty"] > 0.95 and p["D_e = 200 um"] < 0.05, p
    assert transfer[0]["label"] == "twenty" and transfer[-1]["label"] == "D_e = 200 um"
    for r in transfer:
        if 0 < r["P_meets"] < 1:
            assert r["P_ess"] <= r["ndraws"] and r["P_se"] == pytest.approx(
                np.sqrt(r["P_meets"] * (1 - r["P_meets"]) / r["P_ess"])
            )


def test_shipped_sensor_plan_file_parses():
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "runs" / "plan-next-sensor.toml"
    cfg = load_plan_config(path)
    assert cfg.readings == 0 and cfg.designs is not None
    labels = [label for label, _ in cfg.designs.changes]
    assert labels[0] == "paper, D_e = 20 um" and len(labels) == 7
    assert cfg.designs.spec.force_range == (0.5, 2.0)
