"""The differential-evolution and snooker moves within blocks of walkers (inference.sampler.moves)."""

import emcee
import numpy as np
import pytest

from bayes_tactile.inference.convergence import ensemble_ess
from bayes_tactile.inference.sampler.moves import DEBlocks, SnookerBlocks

MEAN = np.array([1.0, -2.0, 0.5])
COV = np.array([[1.0, 0.8, 0.3], [0.8, 2.0, -0.5], [0.3, -0.5, 0.5]])
K, W, STEPS, BURN = 8, 16, 600, 200


def _gaussian(x):
    d = x - MEAN
    return -0.5 * np.einsum("ni,ij,nj->n", d, np.linalg.inv(COV), d)


@pytest.mark.parametrize("move", [DEBlocks, SnookerBlocks])
def test_the_moves_leave_a_correlated_gaussian_invariant(move):
    """Each move alone on a correlated 3-d Gaussian, 8 ensembles of 16 walkers.

    Every mean and every entry of the covariance (the mean of the centred products)
    within 4 Monte Carlo standard errors of the target's: MCSE = sd / sqrt(ESS), the
    ensemble ESS of the mean of each quantity over the post-burn-in steps; 9 quantities,
    so a correct move fails with probability about 9 * 6e-5. The snooker update with
    emcee 3.1.6's scale and halved Jacobian (``DESnookerMove``) fails: its variances
    are about 17% low, the covariance entries 4 to 6.5 MCSE away at this length.
    """
    sampler = emcee.EnsembleSampler(
        K * W, 3, _gaussian, moves=[(move(K, accepted=np.zeros(K * W)), 1.0)], vectorize=True
    )
    sampler.random_state = np.random.RandomState(3).get_state()
    start = MEAN + np.random.default_rng(3).standard_normal((K * W, 3))
    sampler.run_mcmc(start, STEPS)
    kept = sampler.get_chain()[BURN:].reshape(STEPS - BURN, K, W, 3).transpose(1, 0, 2, 3)
    centred = kept - MEAN
    quantities = [(kept[..., i], MEAN[i]) for i in range(3)]
    quantities += [
        (centred[..., i] * centred[..., j], COV[i, j]) for i in range(3) for j in range(i, 3)
    ]
    for values, expected in quantities:
        x = values.reshape(K, -1)  # step-major within an ensemble
        mcse = x.std() / np.sqrt(ensemble_ess(x, W, "mean"))
        assert abs(x.mean() - expected) < 4 * mcse, (expected, x.mean(), mcse)
    assert 0.2 < sampler.acceptance_fraction.mean() < 0.6


@pytest.mark.parametrize("move", [DEBlocks, SnookerBlocks])
def test_a_proposal_uses_the_walkers_of_its_own_block_only(move):
    # Block k sits about 1e6 * k away from the others with a spread of 1: a
    # complement walker from another block would move a proposal by about 1e6.
    rng = np.random.RandomState(1)
    blocks, ndim = 3, 2
    coords = rng.randn(blocks, 16, ndim) + 1e6 * np.arange(blocks)[:, None, None]
    m = move(blocks)
    m.setup(coords.reshape(-1, ndim))
    sets = np.split(coords, m.nsplits, axis=1)
    q, factor = m.get_proposal(sets[0], sets[1:], rng)
    assert q.shape == sets[0].shape and factor.shape == sets[0].shape[:2]
    assert np.all(np.abs(q - sets[0]) < 100.0)
    assert np.all(np.isfinite(factor))
