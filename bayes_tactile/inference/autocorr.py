"""Integrated autocorrelation time, vectorised over ensembles, walkers and parameters.

The estimator is emcee's (``emcee.autocorr.integrated_time``, after Sokal): the
normalised autocorrelation function of each walker, averaged over walkers,
summed to ``tau(M) = 1 + 2 sum_{t=1}^{M} rho(t)`` with the window ``M`` the first
lag where ``M >= c tau(M)`` (c = 5). emcee computes one FFT per walker and
parameter in a Python loop and transforms back per walker. Here one real FFT
covers every walker, parameter and ensemble, and the walker average is taken in
the frequency domain: the inverse transform is linear, so::

    mean_w acov_w(t) / acov_w(0) = IFFT( sum_w |F_w|^2 / acov_w(0) )(t) / W,

which needs one inverse transform per parameter instead of one per walker. The
zero-lag autocovariance ``acov_w(0) = sum_i (x_i - mean)^2`` is summed directly.
The result is the same estimator; it agrees with emcee's to rounding, about
1e-15 relative (tests/test_autocorr.py), and is what makes the driver's frequent
convergence checks cheap.

The transforms are numpy's (``numpy.fft``, pocketfft, as emcee's own estimator
uses), not ``scipy.fft``: any scipy submodule costs a run 0.1-0.3 s of imports
(scipy 1.17's array-API layer). numpy's FFT runs on one thread and is fast for any
5-smooth length, which ``_next_fast_len`` picks.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "integrated_time",
    "autocorrelation",
    "integrated_time_ensembles",
    "integrated_time_ensembles_and_pooled",
]


def _next_fast_len(n: int) -> int:
    """The smallest ``2^a 3^b 5^c >= n``, for n >= 1: a length pocketfft transforms fast."""
    n = int(n)
    best = 1 << (n - 1).bit_length()  # the smallest power of two >= n
    odd5 = 1
    while odd5 < best:
        odd = odd5
        while odd < best:  # odd = 3^b 5^c; times the smallest power of two reaching n
            best = min(best, odd << (-(-n // odd) - 1).bit_length())
            odd *= 3
        odd5 *= 5
    return best


def _rho_sums(chains: np.ndarray, lags: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Sums over walkers of the normalised autocorrelation, and the walkers counted.

    (ensembles, steps, walkers, ndim) -> ``(sums (ensembles, ndim, lags), counts
    (ensembles, ndim))`` for lags ``0 .. lags - 1``; all ``steps`` lags when ``lags``
    is None. Zero padding to ``steps + lags`` points makes the circular correlation
    equal the linear one for those lags. A walker that never moved has no
    autocorrelation and is not counted.
    """
    n = chains.shape[1]
    lags = n if lags is None else min(int(lags), n)
    K, _, W, d = chains.shape
    size = _next_fast_len(n + lags)
    # Centre straight into a zero-padded buffer with the steps last and contiguous,
    # so the FFT runs along contiguous memory and needs no padding copy of its own.
    padded = np.empty((K, W, d, size))
    padded[..., n:] = 0.0
    centred = padded[..., :n]
    np.subtract(
        np.moveaxis(chains, 1, -1),
        np.moveaxis(chains.mean(axis=1, keepdims=True), 1, -1),
        out=centred,
    )
    acov0 = np.einsum("kwdn,kwdn->kwd", centred, centred)
    spectrum = np.fft.rfft(padded, axis=-1)
    del padded, centred
    power = np.square(spectrum.real)
    power += np.square(spectrum.imag)
    del spectrum
    moving = acov0 > 0
    weight = np.where(moving, 1.0 / np.where(moving, acov0, 1.0), 0.0)
    count = moving.sum(axis=1)  # (K, d)
    weighted = np.einsum("kwdf,kwd->kdf", power, weight)
    # irfft(|F|^2) is the autocovariance sum_i x_i x_{i+t} (zero padding to n + lags
    # makes the circular correlation linear for these lags); the weights divide by acov(0).
    acf = np.fft.irfft(weighted, n=size, axis=-1)[..., :lags]
    return acf, count


def _average(sums: np.ndarray, count: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count[..., None] > 0, sums / np.maximum(count, 1)[..., None], np.nan)


def _rho(chains: np.ndarray, lags: int | None = None) -> np.ndarray:
    """Walker-averaged normalised autocorrelation, (ensembles, ndim, lags)."""
    return _average(*_rho_sums(chains, lags))


def autocorrelation(chain: np.ndarray) -> np.ndarray:
    """Walker-averaged normalised autocorrelation function.

    Parameters
    ----------
    chain : ndarray, shape (steps, walkers, ndim)

    Returns
    -------
    ndarray, shape (steps, ndim)
        ``rho(t)`` for lags ``0 .. steps - 1``; NaN for a parameter constant in
        every walker.
    """
    chain = np.asarray(chain, dtype=float)
    return _rho(chain[None])[0].T


def _window_taus(rho: np.ndarray, c: float) -> tuple[np.ndarray, bool]:
    """Sokal's automatic window on ``rho`` of shape (..., lags): tau, shape (...).

    Also returns whether every series found its window among these lags.
    """
    taus = 2.0 * np.cumsum(rho, axis=-1) - 1.0
    lags = np.arange(rho.shape[-1])
    inside = lags < c * taus
    found = np.any(~inside, axis=-1)
    # First lag outside the window (emcee's auto_window); the last lag when none is.
    window = np.where(found, np.argmin(inside, axis=-1), rho.shape[-1] - 1)
    return np.take_along_axis(taus, window[..., None], axis=-1)[..., 0], bool(np.all(found))


def integrated_time_ensembles(chains: np.ndarray, c: float = 5.0) -> np.ndarray:
    """Integrated autocorrelation time of each parameter of each ensemble, in steps.

    One batched transform for all ensembles; each ensemble's value is what
    :func:`integrated_time` gives for it alone.

    Parameters
    ----------
    chains : ndarray, shape (ensembles, steps, walkers, ndim)
    c : float
        Window constant of Sokal's automatic windowing (emcee's default, 5).

    Returns
    -------
    ndarray, shape (ensembles, ndim)
        NaN for a parameter that never moves.
    """
    return _integrated_times(chains, c)[0]


def integrated_time_ensembles_and_pooled(
    chains: np.ndarray, c: float = 5.0
) -> tuple[np.ndarray, np.ndarray]:
    """Tau of each ensemble, and tau of all ensembles' walkers together, from one transform.

    The pooled value is emcee's estimator applied to the ``ensembles * walkers``
    walkers as one set (the walker-averaged autocorrelation averaged over every
    walker of every ensemble): what :func:`integrated_time` gives for the chains
    concatenated along the walker axis. With K ensembles it averages K times as many
    walkers as one ensemble's estimate, so it fluctuates about sqrt(K) times less
    from check to check. ``c`` as in :func:`integrated_time_ensembles`.

    Returns
    -------
    (ndarray (ensembles, ndim), ndarray (ndim,))
    """
    return _integrated_times(chains, c)


def _integrated_times(chains: np.ndarray, c: float) -> tuple[np.ndarray, np.ndarray]:
    chains = np.asarray(chains, dtype=float)
    if chains.ndim != 4:
        raise ValueError(
            f"chains must be (ensembles, steps, walkers, ndim), got shape {chains.shape}"
        )
    n = chains.shape[1]

    def both(lags: int | None) -> tuple[np.ndarray, np.ndarray, bool]:
        sums, count = _rho_sums(chains, lags)
        each, found_each = _window_taus(_average(sums, count), c)
        pooled, found_pooled = _window_taus(_average(sums.sum(axis=0), count.sum(axis=0)), c)
        return each, pooled, found_each and found_pooled

    # The window M ~ c tau is far below the chain length once the chain is long enough
    # to be judged (50 tau); try the first quarter of the lags (a transform of 1.25 n
    # points instead of 2 n) and fall back to all lags when some window lies beyond.
    first = max(n // 4, 1)
    if first < n:
        each, pooled, found = both(first)
        if found:
            return each, pooled
    each, pooled, _ = both(None)
    return each, pooled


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
        NaN for a parameter that never moves. No minimum chain length is enforced;
        the caller applies the 50-tau rule.
    """
    chain = np.asarray(chain, dtype=float)
    if chain.ndim == 2:
        chain = chain[:, :, None]
    if chain.ndim != 3:
        raise ValueError(f"chain must be (steps, walkers[, ndim]), got shape {chain.shape}")
    return integrated_time_ensembles(chain[None], c)[0]
