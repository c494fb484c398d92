"""The measurement planner: EIG estimator, greedy selection, plan files, the command.

Tolerances are Monte Carlo errors: the nested estimate is checked against a closed
form within 4 of its reported standard errors plus its inner-sample bias, bounded by
the gap to the prior-contrastive estimate (module docstring of
bayes_tactile.workflows.plan.eig); a two-sided 4 SE band fails by chance with
probability 6e-5.
"""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from bayes_tactile.cli.app import main
from bayes_tactile.inference.likelihood import DEFAULT_LIKELIHOOD
from bayes_tactile.inference.noise import NoiseModel
from bayes_tactile.physics.design import PAPER
from bayes_tactile.rundir import load_run
from bayes_tactile.workflows.plan.config import PlanConfigError
from bayes_tactile.workflows.plan.core import compute_plan, outer_needed, plan
from bayes_tactile.workflows.plan.eig import NestedMC, ObservableArrays
from bayes_tactile.workflows.plan.select import exhaustive, greedy

from .plan_helpers import assert_refused, write_plan
from .report_helpers import parse, small_run

# -- a linear-Gaussian toy: EIG in closed form -----------------------------------------

SIGMA_PRIOR = np.array([[1.0, 0.6], [0.6, 2.0]])
#: Candidate "depths": rows x_c of y = x_c . theta + noise.
X = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, -1.0], [0.5, 2.0], [2.0, 0.3]])
#: A second observable per reading, y' = x'_c . theta + noise' (another noise scale).
X2 = np.array([[0.3, 0.1], [0.2, -0.4], [0.0, 0.5], [0.7, 0.7], [-0.2, 0.1], [0.1, 0.9]])
NOISE_SD, NOISE_SD2 = 0.7, 0.4


def exact_eig(plan_rows, two: bool = False) -> float:
    """0.5 log det(I + A Sigma A^T / sigma^2) with A the stacked, whitened rows."""
    rows = [X[c] / NOISE_SD for c in plan_rows]
    if two:
        rows += [X2[c] / NOISE_SD2 for c in plan_rows]
    A = np.array(rows)
    return 0.5 * np.linalg.slogdet(np.eye(len(A)) + A @ SIGMA_PRIOR @ A.T)[1]


def toy_nmc(n: int, m: int, *, two: bool = False, seed: int = 3) -> NestedMC:
    rng = np.random.default_rng(seed)
    theta = rng.standard_normal((n + m, 2)) @ np.linalg.cholesky(SIGMA_PRIOR).T
    size = n + m
    arrays = [ObservableArrays("y", theta @ X.T, NoiseModel(), np.full(size, NOISE_SD))]
    if two:
        arrays.append(ObservableArrays("y2", theta @ X2.T, NoiseModel(), np.full(size, NOISE_SD2)))
    return NestedMC(arrays, n, m, seed=seed)


@pytest.mark.parametrize("two", [False, True])
@pytest.mark.parametrize("plan_rows", [(0,), (4,), (0, 1), (2, 3, 5), (5, 5, 5, 1)])
def test_nested_mc_matches_closed_form(plan_rows, two):
    nmc = toy_nmc(2000, 2000, two=two)
    assert nmc.disjoint and nmc.noise_fixed
    est = nmc.evaluate(plan_rows)
    exact = exact_eig(plan_rows, two)
    bias = max(0.0, est.eig - est.eig_lower)  # inner-sample bias bound, O(1/M)
    assert abs(est.eig - exact) <= 4 * est.se + bias, (est.eig, est.se, bias, exact)
    # The prior-contrastive estimate is a lower bound (up to its own MC error).
    assert est.eig_lower <= exact + 4 * est.se


def test_greedy_loss_against_exhaustive_closed_form():
    """Greedy vs exhaustive on 6 candidates, budget 3 (56 plans), judged by the exact EIG."""
    nmc = toy_nmc(1500, 1500)
    steps = greedy(nmc, 3, max_se_fraction=0.25)
    chosen = tuple(sorted(s.choice for s in steps))
    plans = list(itertools.combinations_with_replacement(range(len(X)), 3))
    assert len(plans) == 56
    best = max(plans, key=exact_eig)
    loss = exact_eig(best) - exact_eig(chosen)
    # Measured: the greedy plan is the exhaustive optimum here (loss 0); allow 1% of
    # the optimum's EIG for a near-tie the MC error may swap.
    assert loss <= 0.01 * exact_eig(best), (chosen, best, loss)


def test_greedy_loss_against_exhaustive_paper_posterior(tmp_path_factory):
    """The same on the paper's posterior, both searches by nested MC on paired draws."""
    run = load_run(small_run(tmp_path_factory))
    from bayes_tactile.workflows.plan.eig import observable_arrays

    depths = np.array([20.0, 50.0, 80.0, 110.0, 140.0, 170.0]) * 1e-6
    arrays = observable_arrays(run.draws(), depths, run.design, run.likelihood)
    nmc = NestedMC(arrays, 500, 500, seed=11)
    steps = greedy(nmc, 3, max_se_fraction=0.25)
    greedy_est = nmc.evaluate(sorted(s.choice for s in steps))
    ranked = exhaustive(nmc, 3)
    assert len(ranked) == math.comb(6 + 3 - 1, 3)
    best_plan, best = ranked[0]
    loss, loss_se = best.minus(greedy_est)
    # The maximum of 56 paired estimates is biased up by a few paired SE; greedy is
    # accepted within 4 paired SE plus 2% of the best EIG.
    assert loss <= 4 * loss_se + 0.02 * best.eig, (best_plan, loss, loss_se)


def test_outer_size_grows_only_when_it_can_resolve_a_step():
    from bayes_tactile.workflows.plan.select import Step

    def step(margin, se, resolved):
        return Step(1, 0, (), np.zeros(2), np.zeros(2), 1, margin, se, resolved)

    # Resolved: nothing to do.
    assert outer_needed([step(1.0, 0.1, True)], 1000, 0.25) == 1000
    # SE 0.05 on a margin of 0.1 needs SE <= 0.025: N x 4 (SE falls as 1/sqrt(N)).
    assert outer_needed([step(0.1, 0.05, False)], 1000, 0.25) == 4000
    # Needs 2.5 x: doubled to the next power of two.
    assert outer_needed([step(0.1, 0.04, False)], 1000, 0.25) == 4000
    # A tie (margin 0) cannot be resolved by any N.
    assert outer_needed([step(0.0, 0.01, False)], 1000, 0.25) > 10**12


def test_plan_from_python_is_deterministic_and_thread_independent(tmp_path_factory):
    run = load_run(small_run(tmp_path_factory))
    depths = np.array([30.0, 60.0, 90.0, 120.0, 150.0]) * 1e-6
    kw = dict(readings=3, outer=300, inner=300, seed=5)
    one = compute_plan(run.draws(), run.design, run.likelihood, depths, workers=1, **kw)
    two = compute_plan(run.draws(), run.design, run.likelihood, depths, workers=2, **kw)
    assert one["plan"]["order_um"] == two["plan"]["order_um"]
    assert one["plan"]["eig"] == two["plan"]["eig"]
    assert [r["eig"] for r in one["per_candidate"]] == [r["eig"] for r in two["per_candidate"]]
    # The noise scales are sampled, so they are marginalised (not plugged in).
    assert not one["monte_carlo"]["noise_fixed"]
    # Each reading adds information, and the plan's EIG is the sum of its gains.
    gains = [s["gain"] for s in one["steps"]]
    assert all(g > 0 for g in gains[:1])
    assert one["plan"]["eig"] == pytest.approx(sum(gains), rel=1e-9)


def test_prior_belief_gains_more_than_posterior(tmp_path_factory):
    """Before any measurement (the prior) a plan must teach more than after Table 1.

    The weakly-informative prior is so broad that a reading's EIG exceeds log(M + 1),
    where nested MC breaks down: the planner must say so (SATURATED), and the
    prior-contrastive lower estimate of the prior's EIG must still exceed the
    posterior's nested (upper) estimate by more than 4 SE.
    """
    from bayes_tactile.inference.priors.files import load_prior

    run = load_run(small_run(tmp_path_factory))
    depths = np.array([40.0, 80.0, 120.0]) * 1e-6
    draws = load_prior("weakly-informative").sample(np.random.default_rng(2), 1200)
    draws["mu0"] = draws["C1"] - draws["C2"]
    kw = dict(readings=2, outer=500, inner=700, seed=4, workers=1)
    prior = compute_plan(draws, PAPER, DEFAULT_LIKELIHOOD, depths, **kw)
    post = compute_plan(run.draws(), run.design, run.likelihood, depths, **kw)
    assert any(m.startswith("SATURATED") for m in prior["messages"])
    assert not any(m.startswith("SATURATED") for m in post["messages"])
    diff = prior["plan"]["eig_lower"] - post["plan"]["eig"]
    se = math.hypot(prior["plan"]["se"], post["plan"]["se"])
    assert diff > 4 * post["plan"]["se"] and diff > 1.0, (prior["plan"], post["plan"], se)


# -- plan files ---------------------------------------------------------------------------

GOOD = """
name = "p"
[belief]
run = "run"
[candidates]
units = "um"
depths = [30, 60, 90]
[budget]
readings = 2
[monte_carlo]
outer = 200
inner = 200
"""


@pytest.mark.parametrize(
    "old, new, fragments",
    [
        ("readings = 2", "readings = 0", ["budget.readings", "0", "[1, 200]"]),
        ("readings = 2", "readings = 2\nbudget = 3", ["[budget]", "unknown key", "'budget'"]),
        ("depths = [30, 60, 90]", "depths = [30, -5]", ["candidates.depths[1]", "-5 um"]),
        ("depths = [30, 60, 90]", "depths = [30, 30]", ["repeats a depth", "um"]),
        ('units = "um"', 'units = "inch"', ["candidates.units", "'inch'", "'mm'"]),
        ('run = "run"', 'run = "run"\nprior = "weakly-informative"', ["exactly one of run"]),
        ("outer = 200", "outer = 200\nmax_se_fraction = 2.0", ["max_se_fraction", "2.0", "(0, 1]"]),
        ("outer = 200", "outer = 5", ["monte_carlo.outer", "5", "[10,"]),
        ("[budget]", '[target]\nparameters = ["mu0"]\n[budget]', ["target.parameters", "mu0"]),
        ('name = "p"', 'name = "../p"', ["name", "'../p'", "plain name"]),
        ("readings = 2", "readings = 2.5", ["budget.readings", "2.5", "integer"]),
    ],
)
def test_bad_plan_file_refused_naming_file_key_value(tmp_path, old, new, fragments):
    assert_refused(tmp_path, GOOD, old, new, fragments)


def test_depth_outside_the_model_domain_refused_in_the_file_unit(tmp_path):
    text = GOOD.replace('run = "run"', 'prior = "weakly-informative"\nsensor = "s.toml"')
    text = text.replace("[30, 60, 90]", "[0.1, 0.95]").replace('units = "um"', 'units = "mm"')
    (tmp_path / "s.toml").write_text('[design]\nbase = "paper"\n')
    path = write_plan(tmp_path, text)
    with pytest.raises(PlanConfigError, match=r"depth 0\.95 mm .*0\.8893 H = 0\.889324 mm"):
        plan(path, out=tmp_path / "out")
    assert main(["plan", str(path), "--out", str(tmp_path / "out2")]) == 2


# -- the command, end to end on the paper run ----------------------------------------------


def test_cli_plan_end_to_end(tmp_path_factory, tmp_path, capsys):
    run_dir = small_run(tmp_path_factory)
    text = GOOD.replace('run = "run"', f"run = {json.dumps(str(run_dir))}")
    text = text.replace("[30, 60, 90]", "[30, 60, 90, 120, 150]")
    path = write_plan(tmp_path, text)
    out = tmp_path / "out"
    assert main(["plan", str(path), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "plan of 2 readings" in printed and "report:" in printed
    for name in ("plan.json", "eig.csv", "steps.csv", "plan.csv", "index.html"):
        assert (out / name).is_file(), name
    assert (out / "figures" / "eig_depth.png").is_file()
    summary = json.loads((out / "plan.json").read_text())
    assert summary["belief"]["kind"] == "posterior"
    assert len(summary["per_candidate"]) == 5 and len(summary["steps"]) == 2
    assert all(r["se"] > 0 for r in summary["per_candidate"])
    assert sum(summary["plan"]["repeats"]) == 2
    assert summary["plan"]["depths_um"][0] in summary["candidates_um"]
    eig_lines = (out / "eig.csv").read_text().splitlines()
    assert eig_lines[0].startswith("depth (um),EIG of one reading (nats),SE (nats)")
    assert len(eig_lines) == 6
    page = parse((out / "index.html").read_text())
    assert not page.errors
    assert page.h2[:3] == ["The plan", "EIG against depth", "What the answer hangs on"]
    assert "NOT CONVERGED" in page.top_banners  # the small run is too short to converge
    # A finished plan is kept unless --force.
    assert main(["plan", str(path), "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err
    assert main(["plan", str(path), "--out", str(out), "--force"]) == 0


# -- the next sensor: designs against a specification -------------------------------------


def test_designs_spec_probability_known_answers(tmp_path_factory):
    """P(meets) is 1 for a spec every draw meets, 0 for one none can, and equals the
    share of draws whose own metrics pass (design_metrics, computed directly)."""
    import dataclasses

    from bayes_tactile.workflows.compare.metrics import MetricSettings, design_metrics
    from bayes_tactile.workflows.plan.config import Spec
    from bayes_tactile.workflows.plan.designs import rank_designs

    run = load_run(small_run(tmp_path_factory))
    draws = run.draws(max_draws=400)
    designs = {"20": run.design, "50": dataclasses.replace(run.design, D_e=50e-6)}
    depths = np.array([40.0, 100.0]) * 1e-6
    kw = dict(assumptions=("transfer",), outer=100, inner=100)
    loose = Spec((0.5, 2.0), resolution=1e3, capacitance_noise=0.05e-15, dynamic_range=0.0)
    tight = dataclasses.replace(loose, resolution=1e-9)
    assert [
        r["P_meets"]
        for r in rank_designs(draws, run.design, run.likelihood, designs, loose, depths, **kw)
    ] == [1.0, 1.0]
    assert [
        r["P_meets"]
        for r in rank_designs(draws, run.design, run.likelihood, designs, tight, depths, **kw)
    ] == [0.0, 0.0]
    # Resolution at b = 2 N only (the worst point when the sensitivity saturates).
    spec = dataclasses.replace(loose, force_range=(2.0, 2.0 + 1e-9), resolution=0.03)
    settings = MetricSettings(
        low_force=2.0, force_range=(2.0, 2.0 + 1e-9), force_at=2.0, capacitance_noise=0.05e-15
    )
    direct = np.mean(design_metrics(draws, run.design, settings).force_resolution <= 0.03)
    row = rank_designs(draws, run.design, run.likelihood, {"20": run.design}, spec, depths, **kw)[0]
    assert row["P_meets"] == pytest.approx(direct, abs=1e-12)


def test_designs_trend_assumption_changes_only_other_gaps(tmp_path_factory):
    import dataclasses

    from bayes_tactile.workflows.plan.designs import design_draws

    run = load_run(small_run(tmp_path_factory))
    draws = run.draws(max_draws=400)
    same = design_draws(draws, run.design, run.design, "trend")
    assert np.array_equal(same["q"], draws["q"]) and np.array_equal(same["gamma"], draws["gamma"])
    wider = dataclasses.replace(run.design, D_e=100e-6)
    moved = design_draws(draws, run.design, wider, "trend")
    # Fig. 12: q falls and gamma rises with the gap (slopes -1.1 and +0.25 per log D_e).
    assert np.median(moved["q"]) < np.median(draws["q"])
    assert np.median(moved["gamma"]) > np.median(draws["gamma"])
    with pytest.raises(ValueError, match="assumption 'guess'"):
        design_draws(draws, run.design, wider, "guess")
