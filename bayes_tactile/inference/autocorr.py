"""Integrated autocorrelation time: emcee's estimator, batched over walkers and parameters."""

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
    """Integrated autocorrelation time of each parameter, in steps."""
    chain = np.asarray(chain, dtype=float)
    if chain.ndim not in (2, 3):
        raise ValueError(f"chain must be (steps, walkers[, ndim]), got shape {chain.shape}")
    return _tau(chain if chain.ndim == 3 else chain[..., None], c)


def integrated_time_ensembles(chains: np.ndarray, c: float = 5.0) -> np.ndarray:
    """:func:`integrated_time` of each ensemble of ``chains`` (ensembles, steps, walkers, ndim)."""
    chains = np.asarray(chains, dtype=float)
    return np.stack([_tau(chain, c) for chain in chains])
