"""The vectorised autocorrelation-time estimator."""

import emcee
import numpy as np
import pytest

from bayes_tactile.inference.autocorr import (
    integrated_time,
    integrated_time_ensembles,
    integrated_time_ensembles_and_pooled,
)


def ar1(rng, a, steps, walkers, ndim=1):
    x = np.empty((steps, walkers, ndim))
    x[0] = rng.standard_normal((walkers, ndim)) / np.sqrt(1 - a * a)
    eps = rng.standard_normal((steps, walkers, ndim))
    for t in range(1, steps):
        x[t] = a * x[t - 1] + eps[t]
    return x


def test_equals_emcee_estimator():
    rng = np.random.default_rng(1)
    chain = ar1(rng, 0.9, 3000, 16, 3)
    ours = integrated_time(chain)
    theirs = emcee.autocorr.integrated_time(chain, tol=0, quiet=True)
    # Same estimator, different FFT length: agreement to rounding.
    np.testing.assert_allclose(ours, theirs, rtol=1e-10)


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


@pytest.mark.parametrize("steps", [400, 3000])
def test_pooled_tau_is_emcee_over_all_walkers_of_all_ensembles(steps):
    """One transform gives each ensemble's tau and the pooled tau of the stopping rule."""
    rng = np.random.default_rng(11)
    K, W, d = 4, 10, 3
    chains = np.stack([ar1(rng, a, steps, W, d) for a in (0.6, 0.7, 0.8, 0.9)])
    each, pooled = integrated_time_ensembles_and_pooled(chains)
    for k in range(K):
        np.testing.assert_allclose(
            each[k], emcee.autocorr.integrated_time(chains[k], tol=0, quiet=True), rtol=1e-10
        )
    everything = np.concatenate(list(chains), axis=1)  # (steps, K W, d)
    np.testing.assert_allclose(
        pooled, emcee.autocorr.integrated_time(everything, tol=0, quiet=True), rtol=1e-10
    )
    np.testing.assert_array_equal(each, integrated_time_ensembles(chains))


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


def test_transform_length_is_scipys_next_fast_len_for_real_input():
    # numpy has no next_fast_len: the padded length is the smallest 5-smooth number
    # >= steps + lags, which is what scipy.fft.next_fast_len(n, real=True) returns.
    from scipy import fft

    from bayes_tactile.inference.autocorr import _next_fast_len

    sizes = [*range(1, 20_001), 2**20 + 1, 3**13 - 1, 5**9 + 7, 10**9 + 7, 2**40 + 1]
    assert [_next_fast_len(n) for n in sizes] == [fft.next_fast_len(n, real=True) for n in sizes]
