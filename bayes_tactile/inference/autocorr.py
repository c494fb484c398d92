"""Integrated autocorrelation time: emcee's estimator, batched over walkers and parameters.

The statistic of ``emcee.autocorr.integrated_time``: each walker's normalised
autocorrelation function (FFT of the centred series, zero-padded to twice the next
power of two), averaged over the walkers, summed to ``tau(M) = 2 sum_{t <= M} rho(t) -
1``, and read at Sokal's automatic window (the first ``M`` with ``M >= c tau(M)``, c =
5). The transforms of every walker and parameter are one numpy FFT along the steps
(in batches of at most :data:`BATCH_BYTES`), where emcee transforms one series per
call; the values equal emcee's to rounding (tests/test_autocorr.py). Why not emcee's
function itself: its loop over series was a measurable share of a paper run's
sampling (benchmarks/RESULTS.md, "Today: 0.8.0 against 0.7.1"). No minimum chain
length is enforced here (emcee's ``tol=0``): the driver applies the 50-tau rule
itself (:mod:`bayes_tactile.inference.sampler.schedule`).
"""

from __future__ import annotations

import numpy as np

#: Most memory one batch of transforms takes (its complex spectra).
BATCH_BYTES = 1 << 26


def _walker_mean_acf(x: np.ndarray, n_fft: int) -> np.ndarray:
    """Walker-averaged normalised autocorrelation of ``x`` (steps, walkers, m): (steps, m)."""
    centred = x - x.mean(axis=0)
    spectrum = np.fft.rfft(centred, n=n_fft, axis=0)
    acf = np.fft.irfft(spectrum.real**2 + spectrum.imag**2, n=n_fft, axis=0)[: x.shape[0]]
    acf /= acf[0]
    return acf.mean(axis=1)


def _windowed_tau(rho: np.ndarray, c: float) -> np.ndarray:
    """The tau at Sokal's automatic window of each column of ``rho`` (steps, m)."""
    steps = rho.shape[0]
    taus = 2.0 * np.cumsum(rho, axis=0) - 1.0
    inside = np.arange(steps)[:, None] < c * taus
    window = np.where(inside.any(axis=0), np.argmin(inside, axis=0), steps - 1)
    return taus[window, np.arange(taus.shape[1])]


def _tau(chain: np.ndarray, c: float) -> np.ndarray:
    """The tau of each parameter of ``chain`` (steps, walkers, ndim), in batches of parameters."""
    steps, walkers, ndim = chain.shape
    n_fft = 2 * (1 << max(steps - 1, 0).bit_length())
    per_parameter = walkers * (n_fft // 2 + 1) * 16
    batch = max(1, BATCH_BYTES // per_parameter)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.concatenate(
            [
                _windowed_tau(_walker_mean_acf(chain[..., j : j + batch], n_fft), c)
                for j in range(0, ndim, batch)
            ]
        )


def integrated_time(chain: np.ndarray, c: float = 5.0) -> np.ndarray:
    """Integrated autocorrelation time of each parameter, in steps.

    Parameters
    ----------
    chain : ndarray, shape (steps, walkers, ndim) or (steps, walkers)
    c : float
        Window constant of Sokal's automatic windowing (emcee's default, 5).

    Returns
    -------
    ndarray, shape (ndim,)
        NaN for a parameter with a walker that never moves.
    """
    chain = np.asarray(chain, dtype=float)
    if chain.ndim not in (2, 3):
        raise ValueError(f"chain must be (steps, walkers[, ndim]), got shape {chain.shape}")
    return _tau(chain if chain.ndim == 3 else chain[..., None], c)


def integrated_time_ensembles(chains: np.ndarray, c: float = 5.0) -> np.ndarray:
    """:func:`integrated_time` of each ensemble of ``chains`` (ensembles, steps, walkers, ndim).

    Returns
    -------
    ndarray, shape (ensembles, ndim)
    """
    chains = np.asarray(chains, dtype=float)
    return np.stack([_tau(chain, c) for chain in chains])
