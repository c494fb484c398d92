"""Quantiles over posterior draws: bands, NaN-aware bands, and bands at fixed forces.

A draw's curve is parametric in the displacement; :func:`interpolate_to_force` puts
every draw on a common force grid (NaN where a draw does not reach), and
:func:`nan_bands` takes the quantiles over the draws present at each point.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "DEFAULT_PROBS",
    "FixedForceBands",
    "check_probs",
    "check_count",
    "check_coverage",
    "bands",
    "nan_bands",
    "count_nodes_le",
    "interpolate_to_force",
    "prob_index",
    "bands_at_fixed_force",
    "fixed_force_bands",
]

Array = NDArray[np.float64]

#: Quantiles of the default bands: the 90% and 50% central intervals and the median.
DEFAULT_PROBS = (0.05, 0.25, 0.5, 0.75, 0.95)


def check_probs(probs: Sequence[float]) -> Array:
    """Return ``probs`` as an array, shape (nprobs,): non-empty, every value in [0, 1]."""
    p = np.asarray(probs, dtype=float)
    if p.ndim != 1 or p.size == 0 or np.any(~np.isfinite(p)) or np.any((p < 0) | (p > 1)):
        raise ValueError(f"probs = {probs!r}: need a non-empty sequence of numbers in [0, 1]")
    return p


def check_count(value: int, name: str) -> int:
    """Return ``value`` as an int, refusing anything but a positive integer (named ``name``)."""
    if isinstance(value, bool) or int(value) != value or value < 1:
        raise ValueError(f"{name} = {value!r}: must be a positive integer")
    return int(value)


def bands(values: ArrayLike, probs: Sequence[float] = DEFAULT_PROBS) -> Array:
    """Quantiles over draws (axis 0), as ``numpy.quantile(values, probs, axis=0)``.

    Parameters
    ----------
    values : array_like, shape (ndraws, ...)
    probs : sequence of float in [0, 1]

    Returns
    -------
    ndarray, shape (nprobs, ...)

    Raises
    ------
    ValueError
        NaN in ``values`` (use :func:`nan_bands`, which also counts the draws).
    """
    values = np.asarray(values, dtype=float)
    if np.isnan(values).any():
        raise ValueError("values contain NaN; use nan_bands, which counts the draws per point")
    return np.quantile(values, check_probs(probs), axis=0)


def nan_bands(
    values: ArrayLike, probs: Sequence[float] = DEFAULT_PROBS
) -> tuple[Array, NDArray[np.int_]]:
    """Quantiles over the non-NaN draws at each point, and how many there are.

    Parameters
    ----------
    values : array_like, shape (ndraws, n)
        NaN marks a draw that does not reach a point.
    probs : sequence of float in [0, 1]

    Returns
    -------
    quantiles : ndarray, shape (nprobs, n)
        ``numpy.nanquantile`` (its default, linear method) where at least one draw
        is present, NaN elsewhere.
    count : ndarray of int, shape (n,)
        Number of non-NaN draws at each point.

    Raises
    ------
    ValueError
        Infinite values, or ``values`` not two-dimensional.

    Notes
    -----
    One sort of every column (NaN sorts last), then numpy's own linear rule on the
    ``count`` finite values of each column: virtual index ``(count - 1) p``, its floor
    and the next order statistic, and numpy's two-sided ``_lerp``. The values are
    those of ``numpy.nanquantile`` (tested equal), without its per-column
    ``apply_along_axis``; a column's zeros of either sign may come out as the
    other sign's zero.
    """
    values = np.asarray(values, dtype=float)
    if values.ndim != 2:
        raise ValueError(f"values has shape {values.shape}; expected (ndraws, n)")
    if np.isinf(values).any():
        raise ValueError("values contain inf")
    p = check_probs(probs)
    count = np.sum(~np.isnan(values), axis=0)
    out = np.full((p.size, values.shape[1]), np.nan)
    present = np.flatnonzero(count > 0)
    if present.size == 0:
        return out, count
    # Each column's draws as one contiguous row, sorted: NaN last, so a column's
    # finite values are the first count[j] entries of its row.
    rows = _transpose(values)
    rows.sort(axis=1)
    last = count[present] - 1
    # numpy's "linear" method (numpy.lib._function_base_impl._quantile, _get_indexes,
    # _get_gamma and _lerp), with each column's count as its sample size.
    virtual = last * p[:, None]
    previous = np.floor(virtual)
    above = virtual >= last
    previous[above] = -1.0
    gamma = virtual - previous
    lo = np.where(above, last, previous).astype(np.intp)
    hi = np.where(above, last, previous + 1.0).astype(np.intp)
    a, b = rows[present, lo], rows[present, hi]
    diff_b_a = b - a
    result = a + diff_b_a * gamma
    np.subtract(b, diff_b_a * (1 - gamma), out=result, where=gamma >= 0.5)
    out[:, present] = result
    return out, count


def _transpose(values: Array) -> Array:
    """A C-contiguous copy of ``values.T``, copied in blocks of rows.

    A plain ``ascontiguousarray(values.T)`` strides over the whole array for every
    output row; 64 input rows at a time stay in cache, about 2.5x faster for the
    16,000 x 500 readings of the predictive bands.
    """
    out = np.empty(values.shape[::-1])
    for start in range(0, values.shape[0], 64):
        out[:, start : start + 64] = values[start : start + 64].T
    return out


def count_nodes_le(nodes: Array, x: Array) -> NDArray[np.int_]:
    """Per row ``r``, the number of ``nodes[r]`` that are <= each ``x[r, j]``.

    Rows of ``nodes`` must be sorted. A loop over rows of ``searchsorted`` (each a
    C-level binary search) is 30x faster here than one global lexsort of all rows
    (benchmarks/RESULTS.md, predictive bands); NaN queries count every node, as
    a sort would place them last.
    """
    out = np.empty(x.shape, dtype=np.int_)
    for r in range(nodes.shape[0]):
        out[r] = np.searchsorted(nodes[r], x[r], side="right")
    return out


def interpolate_to_force(F_curves: ArrayLike, y_curves: ArrayLike, F_grid: ArrayLike) -> Array:
    """Each draw's ``y`` at common forces, by linear interpolation along its curve.

    Each draw's curve ``(F(U), y(U))`` is parametric in U and its force is strictly
    increasing in U, so ``y`` is a function of the force along the curve.

    Parameters
    ----------
    F_curves : array_like, shape (ndraws, nU), newtons
        Strictly increasing along axis 1.
    y_curves : array_like, shape (ndraws, nU)
        Any quantity on the same displacement grid.
    F_grid : array_like, shape (nF,), newtons

    Returns
    -------
    ndarray, shape (ndraws, nF)
        NaN where ``F_grid`` lies outside a draw's force range ``[F[0], F[-1]]``.

    Raises
    ------
    ValueError
        Mismatched shapes, fewer than two nodes, a force curve that is not strictly
        increasing (naming the draw), or a non-finite force.
    """
    F = np.asarray(F_curves, dtype=float)
    y = np.asarray(y_curves, dtype=float)
    x = np.asarray(F_grid, dtype=float)
    if F.ndim != 2 or F.shape != y.shape:
        raise ValueError(
            f"F_curves {F.shape} and y_curves {y.shape} must have the same (ndraws, nU) shape"
        )
    if F.shape[1] < 2:
        raise ValueError("need at least two displacements per curve")
    if x.ndim != 1 or not np.all(np.isfinite(x)):
        raise ValueError("F_grid must be a one-dimensional array of finite forces")
    if not np.all(np.isfinite(F)):
        raise ValueError("F_curves contain non-finite values")
    rising = np.all(np.diff(F, axis=1) > 0, axis=1)
    if not rising.all():
        raise ValueError(
            f"force curve of draw {np.flatnonzero(~rising)[0]} is not strictly increasing in U"
        )
    n_draws_, n_nodes = F.shape
    queries = np.broadcast_to(x, (n_draws_, x.size))
    right = np.clip(count_nodes_le(F, queries), 1, n_nodes - 1)
    # Flat indices into the raveled curves: take() gathers about 2x faster than
    # indexing with (rows, right) pairs.
    right += np.arange(0, n_draws_ * n_nodes, n_nodes)[:, None]
    F_flat, y_flat = F.ravel(), y.ravel()
    F0, F1 = F_flat.take(right - 1), F_flat.take(right)
    y0, y1 = y_flat.take(right - 1), y_flat.take(right)
    out = y0 + (queries - F0) / (F1 - F0) * (y1 - y0)
    inside = (queries >= F[:, :1]) & (queries <= F[:, -1:])
    return np.where(inside, out, np.nan)


@dataclasses.dataclass(frozen=True)
class FixedForceBands:
    """Quantiles of a quantity at fixed applied forces.

    Attributes
    ----------
    F : ndarray, shape (nF,), newtons
    probs : ndarray, shape (nprobs,)
    quantiles : ndarray, shape (nprobs, nF)
        Over the draws that reach each force; NaN where fewer than
        ``min_coverage * n_draws`` do.
    n_covering : ndarray of int, shape (nF,)
        Number of draws whose force range contains each force.
    n_draws : int
    min_coverage : float
    """

    F: Array
    probs: Array
    quantiles: Array
    n_covering: NDArray[np.int_]
    n_draws: int
    min_coverage: float

    def quantile(self, p: float) -> Array:
        """Return the band at probability ``p`` (one of ``probs``), shape (nF,)."""
        return self.quantiles[prob_index(self.probs, p)]


def prob_index(probs: ArrayLike, p: float) -> int:
    """Return the row of ``probs`` that holds probability ``p`` (to 1e-12).

    Raises
    ------
    KeyError
        ``p`` is not among ``probs``.
    """
    probs = np.asarray(probs, dtype=float)
    hits = np.flatnonzero(np.isclose(probs, p, rtol=0, atol=1e-12))
    if hits.size == 0:
        raise KeyError(f"probability {p} not among the band's probs {probs.tolist()}")
    return int(hits[0])


def bands_at_fixed_force(
    F_curves: ArrayLike,
    y_curves: ArrayLike,
    F_grid: ArrayLike,
    probs: Sequence[float] = DEFAULT_PROBS,
    min_coverage: float = 0.99,
) -> FixedForceBands:
    """Bands of ``y`` at fixed forces: :func:`interpolate_to_force`, then :func:`nan_bands`.

    Where some draws cannot reach a force, the quantiles are conditional on the draws
    that can, which biases them (only stiff draws reach the largest forces); they are
    therefore masked where fewer than ``min_coverage`` of the draws reach the force.

    Parameters
    ----------
    F_curves, y_curves : array_like, shape (ndraws, nU)
    F_grid : array_like, shape (nF,), newtons
    probs : sequence of float
    min_coverage : float in [0, 1]
        Fraction of draws needed for a quantile to be reported (0 reports wherever
        one draw reaches).

    Returns
    -------
    FixedForceBands
    """
    check_coverage(min_coverage)
    return fixed_force_bands(
        interpolate_to_force(F_curves, y_curves, F_grid), F_grid, probs, min_coverage
    )


def check_coverage(min_coverage: float) -> None:
    """Refuse a ``min_coverage`` outside [0, 1]."""
    if not 0.0 <= min_coverage <= 1.0:
        raise ValueError(f"min_coverage = {min_coverage!r}: must lie in [0, 1]")


def fixed_force_bands(
    at_force: Array, F_grid: ArrayLike, probs: Sequence[float], min_coverage: float
) -> FixedForceBands:
    """:func:`bands_at_fixed_force` from the curves already interpolated to ``F_grid``."""
    quantiles, count = nan_bands(at_force, probs)
    size = at_force.shape[0]
    quantiles[:, count < min_coverage * size] = np.nan
    return FixedForceBands(
        F=np.asarray(F_grid, dtype=float),
        probs=check_probs(probs),
        quantiles=quantiles,
        n_covering=count,
        n_draws=size,
        min_coverage=float(min_coverage),
    )
