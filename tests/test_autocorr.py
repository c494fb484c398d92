"""The autocorrelation-time estimator (emcee's, bayes_tactile.inference.autocorr)."""

import numpy as np
import pytest

from bayes_tactile.inference.autocorr import integrated_time, integrated_time_ensembles


def ar1(rng, a, steps, walkers, ndim=1):
    x = np.empty((steps, walkers, ndim))
    x[0] = rng.standard_normal((walkers, ndim)) / np.sqrt(1 - a * a)
    eps = rng.standard_normal((steps, walkers, ndim))
    for t in range(1, steps):
        x[t] = a * x[t - 1] + eps[t]
    return x


@pytest.mark.parametrize("a", [0.5, 0.8, 0.95])
def test_ar1_known_answer(a):
    """tau of AR(1) is (1 + a) / (1 - a)."""
    rng = np.random.default_rng(int(a * 100))
    steps, walkers = 20_000, 32
    chain = ar1(rng, a, steps, walkers)
    tau = integrated_time(chain)[0]
    expected = (1 + a) / (1 - a)
    # Relative sd of a windowed tau estimate is about sqrt(2 (2M + 1) / N_total)
    # (Sokal; M = window ~ 5 tau), N_total = steps * walkers; allow 4 sd. The
    # truncation bias, 2 a^(M+1) / (1 - a) / tau, is below 1e-4 here.
    rel_sd = np.sqrt(2 * (2 * 5 * expected + 1) / (steps * walkers))
    assert abs(tau / expected - 1) < 4 * rel_sd


def test_constant_parameter_is_nan_not_error():
    chain = np.ones((100, 4, 2))
    chain[:, :, 1] = np.random.default_rng(0).standard_normal((100, 4))
    tau = integrated_time(chain)
    assert np.isnan(tau[0]) and np.isfinite(tau[1])


def test_two_dimensional_input_is_one_parameter():
    rng = np.random.default_rng(3)
    chain = ar1(rng, 0.5, 500, 8)
    assert integrated_time(chain[..., 0]).shape == (1,)
    with pytest.raises(ValueError, match="steps, walkers"):
        integrated_time(np.zeros(10))


def test_each_ensemble_has_its_own_tau():
    rng = np.random.default_rng(11)
    chains = np.stack([ar1(rng, a, 3000, 10, 2) for a in (0.6, 0.9)])
    each = integrated_time_ensembles(chains)
    assert each.shape == (2, 2)
    np.testing.assert_array_equal(each[1], integrated_time(chains[1]))
    assert np.all(each[1] > 2 * each[0])


def test_a_power_of_two_multiple_has_the_same_tau_bit_for_bit():
    # The run's summary gives C10 = C1 / 2 and C01 = -C2 / 2 their source's tau
    # (rundir.posterior_file): scaling by a power of two and negation commute with every
    # rounding of the estimate (the means, the FFT, the normalisation by acov(0)). Values
    # of the order of the Mooney-Rivlin constants (1e5 Pa) and the chain's length.
    rng = np.random.default_rng(4)
    chain = 2.0e5 + 3.0e4 * ar1(rng, 0.97, 2886, 32, 2)
    tau = integrated_time(chain)
    assert np.array_equal(integrated_time(0.5 * chain), tau)
    assert np.array_equal(integrated_time(-0.5 * chain), tau)


@pytest.mark.parametrize("batch_bytes", [None, 1])
def test_equals_emcee_integrated_time_to_rounding(monkeypatch, batch_bytes):
    # The batched transforms compute emcee's statistic: only the summation order and
    # the real FFT in place of the complex one differ, a few ulp of tau. Lengths on
    # and off a power of two, several walkers and parameters, a slow and a fast series;
    # all parameters in one batch, and one parameter per batch.
    import emcee

    from bayes_tactile.inference import autocorr

    if batch_bytes is not None:
        monkeypatch.setattr(autocorr, "BATCH_BYTES", batch_bytes)

    rng = np.random.default_rng(8)
    for steps, walkers, a in ((1000, 8, 0.9), (777, 5, 0.5), (64, 3, 0.98)):
        chain = ar1(rng, a, steps, walkers, 3) * np.array([1.0, 1e5, 1e-9])
        expected = emcee.autocorr.integrated_time(chain, tol=0)
        np.testing.assert_allclose(integrated_time(chain), expected, rtol=1e-12)
        one = chain[:, :, 1]
        np.testing.assert_allclose(
            integrated_time(one), emcee.autocorr.integrated_time(one, tol=0), rtol=1e-12
        )
