"""Tests of the posterior predictive checks and PSIS-LOO wrappers."""

from __future__ import annotations

import arviz as az
import numpy as np
import pytest
from scipy import stats

from bayes_tactile.data.dataset import dataset_from_arrays
from bayes_tactile.inference import model_checking
from bayes_tactile.physics import model
from bayes_tactile.physics.design import PAPER

U = np.array([30.0, 60.0, 90.0]) * 1e-6


def test_tail_probability_by_hand():
    samples = np.arange(100.0)[:, None] * np.ones((1, 3))
    p = model_checking.tail_probability(samples, np.array([10.0, 49.5, -1.0]))
    # 11 of 100 at or below 10, 90 at or above; 50 either side of 49.5; none below -1.
    np.testing.assert_allclose(p, [0.22, 1.0, 0.0])


def test_point_posterior_gives_normal_intervals_and_tail_probabilities():
    n = 4000
    mu0, q, gamma, sF, sC = 220e3, 0.2469, -0.272, 0.1, 1e-16
    draws = {
        "mu0": np.full(n, mu0),
        "q": np.full(n, q),
        "gamma": np.full(n, gamma),
        "sigma_F": np.full(n, sF),
        "sigma_dC": np.full(n, sC),
    }
    F = model.contact_force(U, mu0, PAPER)
    dC = model.capacitance_change(U, q, gamma, PAPER)
    z = stats.norm.ppf(0.95)
    data = dataset_from_arrays(U, F + z * sF, dC - 0.0 * sC)
    checks = model_checking.predictive_checks(draws, PAPER, data, np.random.default_rng(8))
    assert [c.observable for c in checks] == ["F"] * 3 + ["dC"] * 3
    new = 4 * n
    # Quantile standard error sqrt(p (1 - p) / n) / pdf(z), in units of sigma; allow 5.
    q_tol = 5 * np.sqrt(0.05 * 0.95 / new) / stats.norm.pdf(z)
    p_tol = 5 * np.sqrt(0.1 * 0.9 / new) * 2
    for c in checks[:3]:
        assert c.residual == pytest.approx(z * sF, rel=1e-9)
        assert (c.upper - F[c.index]) / sF == pytest.approx(z, abs=q_tol)
        assert (F[c.index] - c.lower) / sF == pytest.approx(z, abs=q_tol)
        assert c.tail_probability == pytest.approx(0.10, abs=p_tol)
    for c in checks[3:]:
        assert c.tail_probability == pytest.approx(1.0, abs=p_tol)


def _idata(rng, extreme: bool = False):
    chains, draws_, n = 2, 600, 3
    ll = {
        "F": rng.normal(-1.0, 0.3, (chains, draws_, n)),
        "dC": rng.normal(30.0, 0.3, (chains, draws_, n)),
    }
    if extreme:
        ll["F"][..., 0] = rng.standard_t(1.0, (chains, draws_)) * 20.0
    return az.from_dict(
        posterior={"theta": rng.standard_normal((chains, draws_))},
        log_likelihood=ll,
        dims={"F": ["obs_id"], "dC": ["obs_id"]},
        coords={"obs_id": np.arange(n)},
    )


def test_joint_loo_is_the_concatenation_of_the_observables():
    results = {r.label: r for r in model_checking.loo(_idata(np.random.default_rng(9)))}
    assert set(results) == {"F", "dC", "joint"}
    joint = results["joint"]
    assert joint.observations == tuple((o, i) for o in ("F", "dC") for i in range(3))
    # Each observation's importance weights depend on its own log-likelihood only.
    np.testing.assert_allclose(
        joint.elpd_i, np.concatenate([results["F"].elpd_i, results["dC"].elpd_i]), rtol=1e-12
    )
    np.testing.assert_allclose(
        joint.pareto_k, np.concatenate([results["F"].pareto_k, results["dC"].pareto_k]), rtol=1e-12
    )
    assert joint.elpd == pytest.approx(results["F"].elpd + results["dC"].elpd, rel=1e-12)


def test_high_pareto_k_is_recorded_not_raised():
    # pytest turns warnings into errors: ArviZ's high-k warning must be caught and kept.
    results = model_checking.loo(_idata(np.random.default_rng(10), extreme=True))
    force = results[0]
    assert force.pareto_k[0] > model_checking.PARETO_K_MAX
    assert force.n_bad >= 1
    assert any("Pareto" in w for w in force.warnings)
