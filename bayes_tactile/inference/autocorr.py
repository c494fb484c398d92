"""Integrated autocorrelation time: emcee's estimator (``emcee.autocorr.integrated_time``).

Sokal's estimator with the automatic window (c = 5) over the walker-averaged
autocorrelation. No minimum chain length is enforced here (``tol=0``): the driver
applies the 50-tau rule itself (:mod:`bayes_tactile.inference.sampler.schedule`).
"""

from __future__ import annotations

import emcee
import numpy as np

__all__ = ["integrated_time", "integrated_time_ensembles"]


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
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.atleast_1d(emcee.autocorr.integrated_time(chain, c=c, tol=0))


def integrated_time_ensembles(chains: np.ndarray, c: float = 5.0) -> np.ndarray:
    """:func:`integrated_time` of each ensemble of ``chains`` (ensembles, steps, walkers, ndim).

    Returns
    -------
    ndarray, shape (ensembles, ndim)
    """
    return np.array([integrated_time(chain, c) for chain in np.asarray(chains, dtype=float)])
