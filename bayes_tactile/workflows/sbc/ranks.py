"""Ranks of the true values among posterior draws (Talts et al. 2018, section 4)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np


def thin_evenly(draws: np.ndarray, L: int) -> np.ndarray:
    """``L`` draws evenly spaced through ``draws``, the first and last included (``L <= n``)."""
    draws = np.asarray(draws, dtype=float).ravel()
    if L < 1 or draws.size < L:
        raise ValueError(f"{draws.size} posterior draws, fewer than the L = {L} the ranks need")
    index = np.round(np.linspace(0, draws.size - 1, L)).astype(int)
    return draws[index]


def rank_of_truth(draws: np.ndarray, truth: float, rng: np.random.Generator) -> int:
    """Count the ``draws`` below ``truth`` (``0..len(draws)``); ties broken uniformly at random."""
    draws = np.asarray(draws, dtype=float)
    below = int(np.sum(draws < truth))
    ties = int(np.sum(draws == truth))
    return below + (int(rng.integers(0, ties + 1)) if ties else 0)


def replicate_ranks(
    directory: Path,
    truth: Mapping[str, float],
    parameters: Sequence[str],
    L: int,
    rng: np.random.Generator,
) -> tuple[dict[str, int], int]:
    """Ranks of the truths among ``L`` evenly thinned draws of a finished replicate.

    Returns the ranks by parameter and the number of draws in ``posterior.nc``.
    """
    import h5py

    # posterior.nc is netCDF-4 (HDF5): one (chain, draw) dataset per variable of the
    # group "posterior", read directly; a variable not in SI (sigma_dC in fF) says its factor.
    with h5py.File(directory / "posterior.nc", "r") as f:
        values = {
            p: np.asarray(f["posterior"][p][()], dtype=float).ravel()
            * float(np.ravel(f["posterior"][p].attrs.get("si_factor", 1.0))[0])
            for p in parameters
        }
    available = int(next(iter(values.values())).size)
    return {
        p: rank_of_truth(thin_evenly(values[p], L), truth[p], rng) for p in parameters
    }, available
