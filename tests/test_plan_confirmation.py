"""Simulated confirmation of a measurement plan, with the full sampler (slow).

For the paper's sensor: the plan chosen by ``compute_plan`` on the Table 1
posterior and an evenly spaced plan of the same size (8 readings over 10-200 um).
The true sensor is the posterior median of every parameter (noise scales
included); for each seed readings are simulated at both plans with the run's noise
model and appended to Table 1, and each data set is refitted. The posterior width of the target is its Gaussian entropy proxy
``0.5 log det cov(mu0, q*eps_r, gamma)`` (nats, up to a constant): EIG is the prior
entropy minus the expected posterior entropy, so the expected difference of the
two plans' posterior entropies is the difference of their EIGs.

What must hold (the issue's criterion): the recommended plan gives the smaller
width on average, by a margin larger than the seed-to-seed spread (the sd of the
paired differences over seeds); and the average agrees with the EIG difference the
planner predicted, within 4 combined SE. Both plans see the same standard noise per
seed (common random numbers); without that the spread of one refit's width (about
0.8 nats over 10 seeds) hid the difference. Measured over 24 seeds: 0.638 +/- 0.027
nats (sd 0.13, every seed positive) against a predicted 0.646 +/- 0.044. Eight seeds
keep the power: a mean of 0.64 against an sd of 0.13 passes "mean > sd" with five
sd to spare, and a planner whose plan were no better than the even one (mean 0)
fails it unless chance moves the mean of 8 paired differences by sqrt(8) ~ 2.8 of
its SE (one-sided p ~ 0.013, t with 7 degrees of freedom); the agreement band is then 4 x hypot(0.046, 0.044) ~ 0.25 nats.
"""

from __future__ import annotations

import numpy as np
import pytest

from bayes_tactile.data.csv_reader import load_dataset
from bayes_tactile.inference.noise import noise_parameters
from bayes_tactile.physics import model
from bayes_tactile.rundir import load_run
from bayes_tactile.workflows.plan.core import compute_plan, even_plan
from bayes_tactile.workflows.run import run

from .calib_helpers import write_csv, write_run


def write_simulated_csv(directory, name, U_um, F_N, dC_fF):
    """write_csv marked ``# simulated: true``: noise may push a shallow force below 0."""
    path = write_csv(directory, name, U_um, F_N, dC_fF)
    path.write_text("# simulated: true\n" + path.read_text())
    return path


SEEDS = tuple(range(1, 9))
DEPTHS_UM = np.linspace(10.0, 200.0, 20)
READINGS = 8
TARGET = ("mu0", "q_eps_r", "gamma")
#: Refits: the package's test sampler settings (50-tau rule, 5% tau tolerance).
REFIT = {"ensembles": 4, "walkers": 16, "max_steps": 20000, "seed": 11}


def width(run_dir) -> float:
    """0.5 log det of the posterior covariance of the target, nats (+ a constant)."""
    draws = load_run(run_dir).draws(list(TARGET))
    x = np.column_stack([np.log(draws[n]) if n != "gamma" else draws[n] for n in TARGET])
    return 0.5 * float(np.linalg.slogdet(np.cov(x, rowvar=False))[1])


def simulate(truth: dict, depths_um: np.ndarray, likelihood, design, rng) -> tuple:
    """Force (N) and dC (fF, C - C0) readings of the true sensor at the depths."""
    U = depths_um * 1e-6
    out = []
    for name in ("F", "dC"):
        noise, sigma, nu = noise_parameters(truth, name, likelihood)
        if name == "F":
            mean = truth["mu0"][:, None] * model.force_per_mu0(U, design)[None, :]
        else:
            mean = model.capacitance_change(U, truth["q"][:, None], truth["gamma"][:, None], design)
        out.append(noise.rvs(rng, mean, sigma, nu)[0])
    return out[0], out[1] * 1e15


@pytest.mark.slow
def test_recommended_plan_narrows_the_posterior_more_than_even_spacing(tmp_path):
    paper = run(write_run(tmp_path, name="paper", sampler=REFIT), out=tmp_path / "paper")
    posterior = load_run(paper.directory)
    draws = posterior.draws()
    summary = compute_plan(
        draws, posterior.design, posterior.likelihood, DEPTHS_UM * 1e-6, readings=READINGS
    )
    recommended = np.array(summary["plan"]["order_um"])
    evenly = DEPTHS_UM[even_plan(DEPTHS_UM.size, READINGS)]
    predicted = summary["even_plan"]["advantage"]
    table1 = load_dataset("paper-table1")
    diffs = []
    for seed in SEEDS:
        truth = {n: np.median(v, keepdims=True) for n, v in draws.items()}
        widths = {}
        for label, depths in (("recommended", recommended), ("even", evenly)):
            # The same standard noise for both plans (common random numbers).
            rng = np.random.default_rng(seed)
            F, dC = simulate(truth, depths, posterior.likelihood, posterior.design, rng)
            U = np.concatenate([table1.U * 1e6, depths])
            order = np.argsort(U, kind="stable")
            csv = write_simulated_csv(
                tmp_path,
                f"{label}-{seed}",
                U[order],
                np.concatenate([table1.F, F])[order],
                np.concatenate([table1.dC * 1e15, dC])[order],
            )
            name = f"fit-{label}-{seed}"
            config = write_run(tmp_path, name=name, dataset=str(csv), sampler=REFIT)
            outcome = run(config, out=tmp_path / name, progress=False, command=["pytest"])
            assert outcome.summary is not None and outcome.summary["converged"], name
            widths[label] = width(outcome.directory)
        diffs.append(widths["even"] - widths["recommended"])
    diffs = np.array(diffs)
    spread = float(np.std(diffs, ddof=1))
    se = spread / np.sqrt(diffs.size)
    print(
        f"predicted {predicted:.3f} nats; measured {diffs.round(3)} "
        f"mean {diffs.mean():.3f} +/- {se:.3f}, sd {spread:.3f}"
    )
    assert diffs.mean() > spread, (diffs, spread, predicted)
    band = 4 * np.hypot(se, summary["even_plan"]["advantage_se"])
    assert abs(diffs.mean() - predicted) <= band, (diffs.mean(), predicted, band)
