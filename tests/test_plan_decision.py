"""The planner's decision target: the expected reduction of the force read-back width.

A linear-Gaussian toy has the answer in closed form: calibration readings
``z = x_c theta + N(0, SIG^2)``, ``theta ~ N(0, TAU^2)``, and a sensor whose reading
at force F is ``y = F + theta + N(0, S^2)``. With a flat force prior the read-back
``F | y`` is normal with variance ``S^2 + Var(theta | data)``, whatever ``y``, so its
90% width after readings at ``x_1..x_n`` is ``2 z_0.95 sqrt(S^2 + 1/(1/TAU^2 +
sum x^2/SIG^2))``. The estimator (the same ForceWidthMC the sensor uses, fed the
toy's read-back samples) must agree within

* 4 of its reported outer SEs (a two-sided 4 SE band fails by chance w.p. 6e-5),
* plus its self-normalised importance-sampling bias: quantiles of a weighted sample
  of effective size n are biased by about 2.25 W / n for a normal (W the width;
  the O(1/n) order-statistic bias at the 5% and 95% points), bounded here by
  3 W / ESS with ESS that of the inner draws (each carries PER samples, so the
  samples' own ESS is larger),
* plus the error of the inner draws as a sample of the prior: they are a quantile
  grid of it, so their variance is TAU^2 to 1e-3 and the width moves by at most
  the ``grid`` term computed below.
"""

from __future__ import annotations

import contextlib
import html
import io
import json
from statistics import NormalDist

import numpy as np
import pytest

from bayes_tactile.cli.app import main
from bayes_tactile.inference.noise import NoiseModel
from bayes_tactile.workflows.plan.config import load_plan_config
from bayes_tactile.workflows.plan.core import compute_plan
from bayes_tactile.workflows.plan.decision import (
    ForceWidthMC,
    ReadoutArrays,
    force_nodes,
)
from bayes_tactile.workflows.plan.eig import NestedMC, ObservableArrays
from bayes_tactile.workflows.plan.outputs import plan_notes
from bayes_tactile.workflows.plan.select import greedy

from .plan_helpers import assert_refused, write_plan
from .report_helpers import parse, small_run

TAU, SIG, S, PER = 1.0, 0.7, 0.5, 2
#: Candidate "depths": the sensitivity x_c of a calibration reading to theta.
X = np.array([0.3, 1.0, 2.0, 0.5])
FORCES = np.array([1.0, 3.0])
Z = NormalDist().inv_cdf(0.95)


def exact_width(plan) -> float:
    post = 1.0 / (1.0 / TAU**2 + sum(X[c] ** 2 for c in plan) / SIG**2)
    return 2 * Z * np.sqrt(S**2 + post)


def toy(n: int = 600, m: int = 1500, seed: int = 3) -> ForceWidthMC:
    size = n + m
    dummy = [ObservableArrays("z", np.zeros((size, 1)), NoiseModel(), np.ones(size))]
    split = NestedMC(dummy, n, m, seed)  # the same outer / inner split for this seed
    theta = np.empty(size)
    theta[split.outer] = TAU * np.random.default_rng(1).standard_normal(n)
    grid = (np.arange(m) + 0.5) / m
    theta[split.inner] = TAU * np.array([NormalDist().inv_cdf(p) for p in grid])
    obs = [ObservableArrays("z", theta[:, None] * X[None, :], NoiseModel(), np.full(size, SIG))]

    def readout(o, i):
        rng = np.random.default_rng(9)
        y = FORCES[:, None] + theta[o][None, :] + S * rng.standard_normal((FORCES.size, o.size))
        eps = rng.standard_normal((FORCES.size, o.size, i.size, PER))  # fresh per reading
        samples = y[:, :, None, None] - theta[i][None, None, :, None] + S * eps
        return ReadoutArrays.from_samples(FORCES, samples, np.full(samples.shape, 1 / PER), 0.9)

    return ForceWidthMC(obs, n, m, seed, readout)


@pytest.fixture(scope="module")
def toy_mc():
    return toy()


@pytest.mark.parametrize("plan", [(), (0,), (2,), (1, 2), (2, 2, 2), (0, 1, 2, 3)])
def test_width_matches_closed_form(toy_mc, plan):
    est = toy_mc.evaluate(plan) if plan else toy_mc.current()
    exact = exact_width(plan)
    inner = toy_mc.inner
    theta_inner = toy_mc.observables[0].mean[inner, 1]  # x = 1: theta itself
    grid = 2 * Z * abs(np.sqrt(S**2 + np.var(theta_inner)) - np.sqrt(S**2 + TAU**2))
    bias = 3 * exact / np.median(est.ess)
    assert abs(est.width - exact) <= 4 * est.width_se + bias + grid, (
        est.width,
        est.width_se,
        bias,
        grid,
        exact,
    )
    # The reduction is today's width minus the width after, per outer draw.
    assert est.value == pytest.approx(np.mean(toy_mc.before) - est.width, abs=1e-12)
    # No data, no reduction; the ESS of no data is M.
    if not plan:
        assert est.value == 0.0 and np.allclose(est.ess, toy_mc.M)


def test_greedy_chooses_the_known_best_reading(toy_mc):
    """The width shrinks with sum x^2 alone, so every reading goes to the largest |x|."""
    steps = greedy(toy_mc, 3, max_se_fraction=0.25)
    assert [s.choice for s in steps] == [2, 2, 2]
    assert all(s.resolved for s in steps)
    # Each greedy gain is the paired difference of the widths (common random numbers).
    exact = [exact_width((2,) * k) - exact_width((2,) * (k + 1)) for k in range(3)]
    for s, e in zip(steps, exact, strict=True):
        bias = 3 * exact_width((2,) * s.index) / np.median(s.total.ess)
        assert abs(s.gains[2] - e) <= 4 * s.gain_se[2] + bias, (s.gains[2], s.gain_se[2], e)


def test_force_nodes_are_cell_midpoints():
    assert np.allclose(force_nodes((1.0, 3.0), 4), [1.25, 1.75, 2.25, 2.75])


# -- the sensor: the readout's own samples, ESS, collapse -----------------------------------


def test_sensor_width_plan_reports_ess_and_collapse(tmp_path_factory):
    from bayes_tactile.rundir import load_run
    from bayes_tactile.workflows.plan.config import ForceInterval

    run = load_run(small_run(tmp_path_factory))
    depths = np.array([40.0, 100.0, 160.0]) * 1e-6
    kw = dict(readings=2, outer=100, inner=200, seed=5, workers=1)
    target = ForceInterval((1.0, 3.0), forces=2)
    ok = compute_plan(
        run.draws(), run.design, run.likelihood, depths, force_interval=target, min_ess=2.0, **kw
    )
    assert ok["utility"]["kind"] == "force_interval" and ok["utility"]["unit"] == "N"
    p = ok["plan"]
    assert 0 < p["ess_min"] <= p["ess_median"] <= 200
    # Today's width is the readout's scale (about 1 N over 1-3 N for this run) and the
    # plan's width is today's minus its reduction.
    assert 0.3 < ok["utility"]["width_before"] < 3.0
    assert p["width"] == pytest.approx(ok["utility"]["width_before"] - p["value"], rel=1e-9)
    assert not any(m.startswith("COLLAPSED") for m in ok["messages"])
    # An ESS floor no reweighting can meet (all 200 draws) must be reported.
    strict = compute_plan(
        run.draws(), run.design, run.likelihood, depths, force_interval=target, min_ess=200.0, **kw
    )
    assert any(m.startswith("COLLAPSED") for m in strict["messages"])
    assert strict["plan"]["value"] == p["value"]  # the estimate itself is the same


# -- plan files ---------------------------------------------------------------------------

GOOD = """
name = "p"
[belief]
run = "run"
[candidates]
units = "um"
depths = [30, 90, 150]
[budget]
readings = 2
[target]
force_interval = {range = [1.0, 3.0], forces = 2}
[monte_carlo]
outer = 100
inner = 200
"""


@pytest.mark.parametrize(
    "old, new, fragments",
    [
        (
            "force_interval = {",
            'parameters = ["mu0", "q_eps_r", "gamma"]\nforce_interval = {',
            ["[target]", "not both"],
        ),
        (
            "range = [1.0, 3.0]",
            "range = [3.0, 1.0]",
            ["target.force_interval.range", "[3.0, 1.0]", "0 < a < b"],
        ),
        ("range = [1.0, 3.0]", "range = [1.0]", ["target.force_interval.range", "[1.0]", "in N"]),
        ("forces = 2", "forces = 0", ["target.force_interval.forces", "0", "[1, 50]"]),
        (
            "forces = 2",
            "forces = 2, level = 1.5",
            ["target.force_interval.level", "1.5", "[0.5, 1)"],
        ),
        (
            "forces = 2",
            "forces = 2, width = 3",
            ["[target.force_interval]", "unknown key", "'width'"],
        ),
        ("forces = 2}", "forces = 2}\nwidth = 1", ["[target]", "unknown key", "'width'"]),
        (
            "inner = 200",
            "inner = 200\nmin_ess = 500",
            ["monte_carlo.min_ess", "500", "inner = 200"],
        ),
        # The default min_ess (100) above a small inner: refused, not an internal error.
        ("inner = 200", "inner = 50", ["monte_carlo.min_ess = 100 (the default)", "inner = 50"]),
    ],
)
def test_bad_force_interval_refused_naming_file_key_value(tmp_path, old, new, fragments):
    assert_refused(tmp_path, GOOD, old, new, fragments)


def test_good_force_interval_parsed(tmp_path):
    cfg = load_plan_config(write_plan(tmp_path, GOOD))
    assert cfg.force_interval.force_range == (1.0, 3.0)
    assert cfg.force_interval.forces == 2 and cfg.force_interval.level == 0.9
    assert cfg.min_ess == 100.0


def test_force_range_the_belief_cannot_read_back_refused(tmp_path_factory, tmp_path, capsys):
    """Below F(0+) (eq. 7: about 0.2 N for this sensor) no draw can produce the force."""
    run_dir = small_run(tmp_path_factory)
    text = GOOD.replace('run = "run"', f"run = {json.dumps(str(run_dir))}")
    path = write_plan(tmp_path, text.replace("[1.0, 3.0]", "[0.05, 3.0]"))
    assert main(["plan", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "target.force_interval.range = [0.05, 3] N" in err and "0.05 N" in err
    assert "allowed: a range within" in err and str(path) in err


@pytest.fixture(scope="module")
def force_plan(tmp_path_factory):
    """A finished force-interval plan of the small run: its folder, plan file and console."""
    folder = tmp_path_factory.mktemp("force-plan")
    run_dir = small_run(tmp_path_factory)
    path = write_plan(folder, GOOD.replace('run = "run"', f"run = {json.dumps(str(run_dir))}"))
    out = folder / "out"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert main(["plan", str(path), "--out", str(out)]) == 0
    return out, path, printed.getvalue()


def test_cli_force_interval_end_to_end(force_plan):
    out, _, printed = force_plan
    assert "target: expected reduction of the width of the 90% force interval" in printed
    assert "read-back width" in printed and "median ESS" in printed
    for name in ("plan.json", "width.csv", "steps.csv", "plan.csv", "index.html"):
        assert (out / name).is_file(), name
    assert not (out / "eig.csv").exists()
    summary = json.loads((out / "plan.json").read_text())
    assert summary["targets"] == ["force_interval"]
    assert summary["utility"]["forces_N"] == [1.5, 2.5]
    assert sum(summary["plan"]["repeats"]) == 2
    header = (out / "width.csv").read_text().splitlines()[0]
    assert header.startswith("depth (um),width reduction of one reading (N),SE (N)")
    assert (out / "steps.csv").read_text().startswith("reading,depth (um),width reduction (N)")
    text = (out / "index.html").read_text()
    page = parse(text)
    assert not page.errors
    assert page.h2[:3] == ["The plan", "Width reduction against depth", "What the answer hangs on"]
    # The console flags what the page flags, in the same words.
    for note in plan_notes(summary):
        assert note in summary["messages"] and note in printed and html.escape(note) in text
    for title in ("AT THE NOISE FLOOR", "EXTRAPOLATED"):
        assert (title in printed) == (title in page.top_banners), title


def test_a_plan_at_the_noise_floor_says_so_on_the_console_and_the_page(
    force_plan, tmp_path, capsys, monkeypatch
):
    """A width reduction within its Monte Carlo error of zero: 'AT THE NOISE FLOOR' in both.

    The summary of the finished plan with its reduction set to 0.2 +/- 0.3 mN of a
    1 N width: printed in significant digits (not as 0.000 +/- 0.000) and flagged by
    the console and the page alike, in the same words.
    """
    from bayes_tactile.workflows.plan import core
    from bayes_tactile.workflows.plan.outputs import write_plan_outputs

    out, path, _ = force_plan
    summary = json.loads((out / "plan.json").read_text())
    floor = {**summary, "plan": {**summary["plan"], "value": 2e-4, "se": 3e-4}}
    floor["utility"] = {**summary["utility"], "width_before": 1.0}
    kept = [m for m in summary["messages"] if not m.startswith("AT THE NOISE FLOOR")]
    floor["messages"] = kept + [n for n in plan_notes(floor) if n not in kept]
    (note,) = [n for n in plan_notes(floor) if n.startswith("AT THE NOISE FLOOR")]
    assert "by 0.0002 \u00b1 0.0003 N of 1 N today" in note
    page_dir = tmp_path / "page"
    page_dir.mkdir()
    write_plan_outputs(floor, page_dir)
    text = (page_dir / "index.html").read_text()
    assert "AT THE NOISE FLOOR" in parse(text).top_banners and html.escape(note) in text
    monkeypatch.setattr(
        core, "plan", lambda *a, **k: core.PlanResult(page_dir, floor, tuple(floor["messages"]))
    )
    assert main(["plan", str(path)]) == 0
    printed = capsys.readouterr().out
    assert note in printed
    assert "width reduction 0.0002 +/- 0.0003 N" in printed


def test_shipped_plan_file_parses():
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "runs" / "plan-next-force.toml"
    cfg = load_plan_config(path)
    assert cfg.force_interval.force_range == (0.5, 4.0) and cfg.readings == 3
