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


def test_normal_quantile_is_scipy_ndtri_to_rounding_from_1e_300_to_1_minus_1e_16():
    from scipy import special

    # Dense in each of AS241's three branches: |p - 1/2| <= 0.425, r = sqrt(-log(min(p,
    # 1 - p))) <= 5 (p down to 1.4e-11) and the far tails, on both sides.
    p = np.concatenate(
        [
            np.logspace(-300, -1, 200_001),
            np.linspace(0.0, 1.0, 200_000)[1:-1],
            1.0 - np.logspace(-16, -1, 100_001),
        ]
    )
    p = p[p != 0.5]  # 0 there, checked exactly below
    ours, theirs = convergence._ndtri(p), special.ndtri(p)
    # Wichura states AS241 accurate to about 1e-16 relative, and scipy's ndtri is of the
    # same order; each then loses a few ulp (2.2e-16) to rounding in doubles (eight-term
    # Horner sums, a division, a log and a square root in the tails). The two differ
    # by up to 1.05e-15 here (about 5 ulp near p = 0.14, x = -1.08, where a 50-digit
    # Newton solution puts AS241 at 4e-16 and ndtri at 6e-16 to 8e-16 from the truth).
    np.testing.assert_allclose(ours, theirs, rtol=1.5e-15, atol=0)
    # Symmetry, exact: for p in (1/2, 1), 1 - p is exact, and so are both values of
    # p - 1/2 (AS241's q) and min(p, 1 - p) (its r).
    upper = p[p > 0.5]
    np.testing.assert_array_equal(convergence._ndtri(1.0 - upper), -convergence._ndtri(upper))


def test_normal_quantile_keeps_ndtris_edge_values_and_shape():
    from scipy import special

    edges = np.array(
        [0.0, 1.0, 0.5, -0.0, -1e-300, -1.0, 1.0 + 2**-52, 2.0, np.nan, np.inf, -np.inf]
    )
    ours = convergence._ndtri(edges)
    np.testing.assert_array_equal(ours, special.ndtri(edges))
    assert ours[0] == -np.inf and ours[1] == np.inf and ours[2] == 0.0
    assert np.all(np.isnan(ours[4:]))
    assert convergence._ndtri(np.full((2, 3), 0.975)).shape == (2, 3)
    assert convergence._ndtri(np.zeros(0)).shape == (0,)
    tiny = np.array([5e-324, 1e-310, 1.0 - 2**-53])  # subnormals and the largest p < 1
    np.testing.assert_allclose(convergence._ndtri(tiny), special.ndtri(tiny), rtol=1.5e-15)
