"""Tests of the posterior predictive checks and PSIS-LOO wrappers."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy import stats

from bayes_tactile.data.measurements import dataset_from_arrays
from bayes_tactile.inference import loo as model_checking
from bayes_tactile.physics import model
from bayes_tactile.physics.design import PAPER
from bayes_tactile.predict import checks as predictive

from . import arviz_helpers

U = np.array([30.0, 60.0, 90.0]) * 1e-6


def test_tail_probability_by_hand():
    samples = np.arange(100.0)[:, None] * np.ones((1, 3))
    p = predictive.tail_probability(samples, np.array([10.0, 49.5, -1.0]))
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
    checks = predictive.predictive_checks(draws, PAPER, data, np.random.default_rng(8))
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
    return arviz_helpers.from_dict(
        {"posterior": {"theta": rng.standard_normal((chains, draws_))}, "log_likelihood": ll},
        dims={"F": ["obs_id"], "dC": ["obs_id"]},
        coords={"obs_id": np.arange(n)},
    )


def test_joint_loo_leaves_out_one_displacement():
    idata = _idata(np.random.default_rng(9))
    results = {r.label: r for r in model_checking.loo(idata)}
    assert set(results) == {"F", "dC", "joint"}
    joint = results["joint"]
    assert joint.observations == tuple(("F+dC", i) for i in range(3))
    # The pointwise joint log-likelihood is the sum of the observables' at the same U.
    ll = idata.log_likelihood
    np.testing.assert_allclose(
        model_checking.joint_log_likelihood(idata).values, ll["F"].values + ll["dC"].values
    )
    summed = arviz_helpers.from_dict(
        {
            "posterior": {"theta": idata.posterior["theta"].values},
            "log_likelihood": {"y": ll["F"].values + ll["dC"].values},
        }
    )
    direct = arviz_helpers.loo(summed, var_name="y")
    np.testing.assert_allclose(joint.elpd_i, direct["elpd_i"], rtol=1e-12)
    assert joint.se == pytest.approx(direct["se"], rel=1e-12)


def _physical_idata(force_unit: float, capacitance_unit: float):
    """Log-likelihoods of the same data and draws, with F and dC expressed in other units.

    ``force_unit`` newtons and ``capacitance_unit`` farads are the units (1e-3: mN;
    1e-15: fF): data, means and noise sd are divided by them, so each density is per
    that unit.
    """
    rng = np.random.default_rng(11)
    chains, draws_, n = 2, 800, 5
    mu0 = rng.normal(220e3, 5e3, (chains, draws_, 1))
    q = rng.normal(0.25, 0.01, (chains, draws_, 1))
    sF, sC = 0.05, 0.05e-15
    F_obs = model.contact_force(np.linspace(30, 150, n) * 1e-6, 220e3, PAPER)
    dC_obs = -np.linspace(0.2, 1.4, n) * 1e-15
    F_mean = F_obs * mu0 / 220e3
    dC_mean = dC_obs * q / 0.25
    a, b = force_unit, capacitance_unit
    ll = {
        "F": stats.norm.logpdf(F_obs / a + 0.03 / a, F_mean / a, sF / a),
        "dC": stats.norm.logpdf(dC_obs / b, dC_mean / b + 0.02e-15 / b, sC / b),
    }
    return arviz_helpers.from_dict(
        {"posterior": {"mu0": mu0[..., 0], "q": q[..., 0]}, "log_likelihood": ll},
        dims={"F": ["obs_id"], "dC": ["obs_id"]},
        coords={"obs_id": np.arange(n)},
    )


def test_joint_loo_standard_error_does_not_depend_on_units():
    si = model_checking.joint_loo(_physical_idata(1.0, 1.0), reff=1.0)
    other = model_checking.joint_loo(_physical_idata(1e-3, 1e-15), reff=1.0)
    # A change of unit adds log(1e-3) + log(1e-15) to every pointwise log density: the
    # importance weights, the Pareto k and the spread of elpd_i are unchanged; only
    # elpd moves, by n times the constant. The tolerance is rounding of ~40 in the logs.
    shift = np.log(1e-3) + np.log(1e-15)
    assert other.se == pytest.approx(si.se, rel=1e-9)
    assert other.p_loo == pytest.approx(si.p_loo, rel=1e-6, abs=1e-9)
    np.testing.assert_allclose(other.pareto_k, si.pareto_k, rtol=1e-6, atol=1e-9)
    assert other.elpd == pytest.approx(si.elpd + 5 * shift, rel=1e-12)

    # The concatenation of the observables (2n points) would not be: its standard error
    # is dominated by the gap between the force's and the capacitance's units.
    def concatenated_se(idata):
        ll = idata.log_likelihood
        both = np.concatenate([ll["F"].values, ll["dC"].values], axis=-1)
        data = arviz_helpers.from_dict(
            {"posterior": {"mu0": idata.posterior["mu0"].values}, "log_likelihood": {"y": both}}
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # high k: not what is measured here
            return arviz_helpers.loo(data, var_name="y", reff=1.0)["se"]

    ratio = concatenated_se(_physical_idata(1e-3, 1e-15)) / concatenated_se(
        _physical_idata(1.0, 1.0)
    )
    assert not 0.5 < ratio < 2.0, ratio  # 0.33 here: 20.4 in mN and fF against 61.9 in SI


def test_high_pareto_k_is_recorded_not_raised():
    # pytest turns warnings into errors: ArviZ's high-k warning must be caught and kept.
    results = model_checking.loo(_idata(np.random.default_rng(10), extreme=True))
    force = results[0]
    # ArviZ 0.23 estimates a k above the threshold; ArviZ 1.x gives NaN (the largest
    # ratios overflow): either way the observation is counted as unreliable.
    assert not force.pareto_k[0] <= model_checking.PARETO_K_MAX
    assert force.n_bad >= 1
    assert any("Pareto" in w for w in force.warnings)
