"""Nelder-Mead minimisation of several starts at once, through one vectorised objective.

The MAP search (:func:`bayes_tactile.inference.sampler.driver.find_map`) minimises the
negative log-posterior from a few prior draws. The log-posterior is vectorised over
walkers, and one call costs about the same for one point as for a few, so the
simplices of all starts advance together: each iteration makes one call for the
reflected points of every simplex, one for the expanded or contracted points, and
one for the shrunk vertices of the simplices that shrink (rarely). Each simplex
follows the textbook algorithm on its own (the adaptive coefficients of Gao and Han
2012, the ones of ``scipy.optimize.minimize(method="Nelder-Mead", adaptive=True)``,
the same initial simplex and stopping test), so a start's result does not depend on
the others; the batching only shares the calls.

Why not scipy's: importing ``scipy.optimize`` costs about 0.3 s of a run's start
(with scipy 1.17 it imports the array-API layer, which imports numpy's f2py and
testing packages), and its loop makes one objective call per point.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

__all__ = ["NelderMeadResult", "nelder_mead"]

#: Relative size of the initial simplex's edges, and the edge for a zero coordinate
#: (scipy's ``nonzdelt`` and ``zdelt``).
STEP, ZERO_STEP = 0.05, 0.00025


@dataclasses.dataclass(frozen=True)
class NelderMeadResult:
    """The best vertex of each start's simplex.

    Attributes
    ----------
    x : ndarray, shape (starts, n)
    fun : ndarray, shape (starts,)
    converged : ndarray of bool, shape (starts,)
        Whether the start met the stopping test before ``max_iterations``.
    iterations : int
        Iterations of the batch (of the slowest start).
    """

    x: np.ndarray
    fun: np.ndarray
    converged: np.ndarray
    iterations: int


def _initial_simplices(x0: np.ndarray) -> np.ndarray:
    """(starts, n + 1, n): each start, then each coordinate moved by :data:`STEP`."""
    starts, n = x0.shape
    simplex = np.repeat(x0[:, None, :], n + 1, axis=1)
    rows = np.arange(n)
    moved = x0[:, rows]
    simplex[:, rows + 1, rows] = np.where(moved != 0, (1 + STEP) * moved, ZERO_STEP)
    return simplex


def nelder_mead(
    objective: Callable[[np.ndarray], np.ndarray],
    x0: np.ndarray,
    *,
    xatol: float = 1e-8,
    fatol: float = 1e-10,
    max_iterations: int | None = None,
) -> NelderMeadResult:
    """Minimise ``objective`` from each row of ``x0`` by Nelder-Mead, all starts at once.

    Parameters
    ----------
    objective : callable
        Vectorised, ``(m, n) -> (m,)``; every value finite (map a non-finite one to a
        large number).
    x0 : ndarray, shape (starts, n)
    xatol, fatol : float
        A start stops when every vertex is within ``xatol`` of the best one in every
        coordinate and within ``fatol`` of its value.
    max_iterations : int, optional
        Default ``4000 n``.
    """
    x0 = np.atleast_2d(np.asarray(x0, dtype=float))
    starts, n = x0.shape
    max_iterations = 4000 * n if max_iterations is None else int(max_iterations)
    rho, chi, psi, sigma = 1.0, 1.0 + 2.0 / n, 0.75 - 1.0 / (2.0 * n), 1.0 - 1.0 / n
    simplex = _initial_simplices(x0)
    values = objective(simplex.reshape(-1, n)).reshape(starts, n + 1)
    done = np.zeros(starts, dtype=bool)
    iterations = 0
    while iterations < max_iterations:
        order = np.argsort(values, axis=1, kind="stable")
        simplex = np.take_along_axis(simplex, order[..., None], axis=1)
        values = np.take_along_axis(values, order, axis=1)
        done |= (np.max(np.abs(simplex[:, 1:] - simplex[:, :1]), axis=(1, 2)) <= xatol) & (
            np.max(np.abs(values[:, 1:] - values[:, :1]), axis=1) <= fatol
        )
        active = np.flatnonzero(~done)
        if active.size == 0:
            break
        iterations += 1
        _iterate(objective, simplex, values, active, (rho, chi, psi, sigma))
    return NelderMeadResult(simplex[:, 0].copy(), values[:, 0].copy(), done, iterations)


def _iterate(
    objective: Callable[[np.ndarray], np.ndarray],
    simplex: np.ndarray,
    values: np.ndarray,
    active: np.ndarray,
    coefficients: tuple[float, float, float, float],
) -> None:
    """One Nelder-Mead iteration of the sorted simplices ``active``, in place."""
    rho, chi, psi, sigma = coefficients
    s, f = simplex[active], values[active]
    best, second_worst, worst = f[:, 0], f[:, -2], f[:, -1]
    centroid = s[:, :-1].mean(axis=1)
    away = centroid - s[:, -1]
    reflected = centroid + rho * away
    f_reflected = objective(reflected)
    expand = f_reflected < best
    outside = ~expand & (f_reflected >= second_worst) & (f_reflected < worst)
    inside = ~expand & (f_reflected >= worst)
    # The second point of each simplex: expanded, contracted outside or inside.
    factor = np.where(expand, rho * chi, np.where(outside, psi * rho, -psi))
    second = centroid + factor[:, None] * away
    needs_second = expand | outside | inside
    f_second = np.full_like(f_reflected, np.inf)
    if needs_second.any():
        f_second[needs_second] = objective(second[needs_second])
    new, f_new = reflected.copy(), f_reflected.copy()
    take_second = (expand & (f_second < f_reflected)) | (outside & (f_second <= f_reflected))
    take_second |= inside & (f_second < worst)
    new[take_second], f_new[take_second] = second[take_second], f_second[take_second]
    shrink = (outside | inside) & ~take_second
    kept = ~shrink
    s[kept, -1], f[kept, -1] = new[kept], f_new[kept]
    if shrink.any():
        # Every vertex but the best moves towards it (the old worst one included).
        rows = np.flatnonzero(shrink)
        shrunk = s[rows, :1] + sigma * (s[rows, 1:] - s[rows, :1])
        s[rows, 1:] = shrunk
        f[rows, 1:] = objective(shrunk.reshape(-1, s.shape[-1])).reshape(rows.size, -1)
    simplex[active], values[active] = s, f
