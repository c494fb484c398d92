"""Tests of the convergence checks: thresholds, verdicts, tau against chain length."""

from __future__ import annotations

import numpy as np
import pytest

from bayes_tactile.inference import convergence


def _p(r_hat, ess_bulk, ess_tail, tau, fixed=False):
    return {"r_hat": r_hat, "ess_bulk": ess_bulk, "ess_tail": ess_tail, "tau": tau, "fixed": fixed}


def test_parameter_checks_apply_the_thresholds():
    summary = {
        "steps": 1000,
        "parameters": {
            "good": _p(1.005, 400.0, 1000.0, 19.9),
            "bad": _p(1.02, 399.0, 100.0, 25.0),
            "edge": _p(1.01, 400.0, 400.0, 20.0),
            "fixed": _p(None, None, None, 0.0, fixed=True),
        },
    }
    rows = {row[0].quantity: row for row in convergence.parameter_checks(summary, 50.0)}
    assert [c.passed for c in rows["good"]] == [True, True, True, True]
    assert [c.passed for c in rows["bad"]] == [False, False, False, False]
    # R-hat must be strictly below 1.01; ESS and steps/tau may equal their bounds.
    assert [c.passed for c in rows["edge"]] == [False, True, True, True]
    assert [c.passed for c in rows["fixed"]] == [None] * 4
    assert rows["good"][3].value == pytest.approx(1000 / 19.9)
    assert [c.threshold for c in rows["good"]] == ["< 1.01", ">= 400", ">= 400", ">= 50"]


def test_acceptance_checks_are_inclusive():
    checks = convergence.acceptance_checks([0.1, 0.7, 0.05, 0.75, 0.3])
    assert [c.passed for c in checks] == [True, True, False, False, True]
    assert checks[0].quantity == "ensemble 1"


def test_length_grid():
    grid = convergence.length_grid(4300)
    assert grid[0] == 100 and grid[-1] == 4300
    assert np.all(np.diff(grid) > 0)
    assert convergence.length_grid(80).tolist() == [80]


def test_tau_of_ar1_chains():
    # AR(1) with coefficient a has integrated autocorrelation time (1 + a) / (1 - a) = 9.
    rng = np.random.default_rng(12)
    a, steps, walkers = 0.8, 20_000, 16
    chains = []
    for _ in range(2):
        x = np.empty((steps, walkers, 1))
        x[0] = rng.standard_normal((walkers, 1)) / np.sqrt(1 - a * a)
        noise = rng.standard_normal((steps, walkers, 1))
        for t in range(1, steps):
            x[t] = a * x[t - 1] + noise[t]
        chains.append(x)
    tau = convergence.tau_against_length(chains, [2000, 20_000])
    assert tau.shape == (2, 1)
    # The estimate's relative error is about sqrt(2 * 5 tau / (N walkers)) < 2%.
    assert tau[-1, 0] == pytest.approx(9.0, rel=0.06)
    with pytest.raises(ValueError, match="outside"):
        convergence.tau_against_length(chains, [30_000])


def test_tau_against_length_leaves_out_the_first_phase():
    """With ``start`` (summary.json's first_phase_steps) the lengths count from there: a
    first phase of a different process (here a constant drift) does not enter."""
    from bayes_tactile.inference.autocorr import integrated_time

    rng = np.random.default_rng(3)
    chains = [rng.standard_normal((1300, 8, 2)) for _ in range(2)]
    for c in chains:
        c[:300] += np.linspace(0.0, 50.0, 300)[:, None, None]  # a first phase that drifts
    tau = convergence.tau_against_length(chains, [500, 1000], start=300)
    expected = np.max([integrated_time(c[300:1300]) for c in chains], axis=0)
    np.testing.assert_array_equal(tau[-1], expected)
    assert np.all(tau < 2.0)  # white noise after the first phase
    with pytest.raises(ValueError, match="outside"):
        convergence.tau_against_length(chains, [1001], start=300)
