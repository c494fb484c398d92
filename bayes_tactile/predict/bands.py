"""Quantiles over posterior draws: bands of the mean curves and of new observations.

A draw's curve is parametric in the displacement; :func:`interpolate_to_force` puts
every draw on a common force grid (NaN where a draw does not reach), and
:func:`nan_bands` takes the quantiles over the draws present at each point. New
observations add each draw's noise (:meth:`~bayes_tactile.inference.noise.NoiseModel.rvs`):
bands against displacement, at fixed forces (the calibration curve) and as residuals.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayes_tactile.inference.draws import Draws
from bayes_tactile.inference.noise import OBSERVABLES, NoiseModel, noise_parameters
from bayes_tactile.physics.design import SensorDesign
from bayes_tactile.predict.curves import curves, default_U_grid

__all__ = [
    "DEFAULT_PROBS",
    "FixedForceBands",
    "check_probs",
    "check_count",
    "check_coverage",
    "check_level",
    "bands",
    "nan_bands",
    "count_nodes_le",
    "interpolate_to_force",
    "prob_index",
    "bands_at_fixed_force",
    "fixed_force_bands",
    "DisplacementBands",
    "ResidualBands",
    "displacement_bands",
    "dC_bands_at_fixed_force",
    "calibration_curve_bands",
    "residual_bands",
    "new_observations",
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


def check_level(level: float) -> float:
    """Return ``level`` as a float, refusing anything outside (0, 1)."""
    if not 0.0 < level < 1.0:
        raise ValueError(f"level = {level!r}: must lie strictly between 0 and 1")
    return float(level)


def bands(values: ArrayLike, probs: Sequence[float] = DEFAULT_PROBS) -> Array:
    """Quantiles over draws (axis 0), shape (nprobs, ...); NaN is refused (:func:`nan_bands`)."""
    values = np.asarray(values, dtype=float)
    if np.isnan(values).any():
        raise ValueError("values contain NaN; use nan_bands, which counts the draws per point")
    return np.quantile(values, check_probs(probs), axis=0)


def nan_bands(
    values: ArrayLike, probs: Sequence[float] = DEFAULT_PROBS
) -> tuple[Array, NDArray[np.int_]]:
    """Quantiles (nprobs, n) over the non-NaN draws of ``values`` (ndraws, n), and their count.

    The values of ``numpy.nanquantile`` (linear method; NaN where no draw is present)
    from one sort of every column, without its per-column ``apply_along_axis``.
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
    # Each column as one sorted row: its finite values first (NaN sorts last).
    rows = _transpose(values)
    rows.sort(axis=1)
    last = count[present] - 1
    # numpy's "linear" method, with each column's count as its sample size.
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
    """A C-contiguous copy of ``values.T``, copied 64 rows at a time (they stay in cache)."""
    out = np.empty(values.shape[::-1])
    for start in range(0, values.shape[0], 64):
        out[:, start : start + 64] = values[start : start + 64].T
    return out


def count_nodes_le(nodes: Array, x: Array) -> NDArray[np.int_]:
    """Per row ``r``, the number of ``nodes[r]`` (sorted) that are <= each ``x[r, j]``."""
    out = np.empty(x.shape, dtype=np.int_)
    for r in range(nodes.shape[0]):
        out[r] = np.searchsorted(nodes[r], x[r], side="right")
    return out


def interpolate_to_force(F_curves: ArrayLike, y_curves: ArrayLike, F_grid: ArrayLike) -> Array:
    """Each draw's ``y`` (ndraws, nU) at the forces ``F_grid``, linear along its curve.

    ``F_curves`` (ndraws, nU) must rise strictly along axis 1. Returns (ndraws, nF),
    NaN outside a draw's force range.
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
    # Flat indices into the raveled curves (take() gathers faster than pairs).
    right += np.arange(0, n_draws_ * n_nodes, n_nodes)[:, None]
    F_flat, y_flat = F.ravel(), y.ravel()
    F0, F1 = F_flat.take(right - 1), F_flat.take(right)
    y0, y1 = y_flat.take(right - 1), y_flat.take(right)
    out = y0 + (queries - F0) / (F1 - F0) * (y1 - y0)
    inside = (queries >= F[:, :1]) & (queries <= F[:, -1:])
    return np.where(inside, out, np.nan)


@dataclasses.dataclass(frozen=True)
class FixedForceBands:
    """Quantiles (nprobs, nF) of a quantity at fixed forces ``F`` (N).

    Over the draws that reach each force (``n_covering``); NaN where fewer than
    ``min_coverage * n_draws`` do.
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
    """Return the row of ``probs`` that holds probability ``p`` (to 1e-12), else KeyError."""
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

    Quantiles over the draws that reach a force are biased (only stiff draws reach
    the largest), so they are masked where fewer than ``min_coverage`` of them do.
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


@dataclasses.dataclass(frozen=True)
class DisplacementBands:
    """Quantiles (nprobs, nU) of the mean curves and of new observations against U (SI).

    ``F_mean``, ``F_obs`` in newtons; ``dC_mean``, ``dC_obs`` of ``C - C0`` in farads.
    """

    U: Array
    probs: Array
    F_mean: Array
    F_obs: Array
    dC_mean: Array
    dC_obs: Array

    def get(self, name: str, p: float) -> Array:
        """Band ``name`` (``"F_mean"``, ``"F_obs"``, ``"dC_mean"``, ``"dC_obs"``) at ``p``."""
        return getattr(self, name)[prob_index(self.probs, p)]


def displacement_bands(
    draws: Mapping[str, ArrayLike],
    design: SensorDesign,
    U_grid: ArrayLike,
    rng: np.random.Generator,
    likelihood: Any = None,
    probs: Sequence[float] = DEFAULT_PROBS,
    new_per_draw: int = 4,
) -> DisplacementBands:
    """Bands of the mean curves and of ``new_per_draw`` new observations per draw and U."""
    draws = Draws.of(draws)
    F, dC = curves(draws, design, U_grid)
    F_noise, F_sigma, F_nu = noise_parameters(draws, "F", likelihood)
    dC_noise, dC_sigma, dC_nu = noise_parameters(draws, "dC", likelihood)
    F_new = new_observations(rng, F, F_noise, F_sigma, F_nu, new_per_draw)
    dC_new = new_observations(rng, dC, dC_noise, dC_sigma, dC_nu, new_per_draw)
    return DisplacementBands(
        U=np.asarray(U_grid, dtype=float),
        probs=check_probs(probs),
        F_mean=bands(F, probs),
        F_obs=bands(F_new, probs),
        dC_mean=bands(dC, probs),
        dC_obs=bands(dC_new, probs),
    )


def dC_bands_at_fixed_force(
    draws: Mapping[str, ArrayLike],
    design: SensorDesign,
    F_grid: ArrayLike,
    rng: np.random.Generator,
    likelihood: Any = None,
    U_grid: ArrayLike | None = None,
    probs: Sequence[float] = DEFAULT_PROBS,
    min_coverage: float = 0.99,
    new_per_draw: int = 4,
) -> tuple[FixedForceBands, FixedForceBands]:
    """Bands (mean, observed) of the mean ``C - C0`` and of a new reading at fixed forces.

    Each draw's curve (on ``U_grid``, default 400 points) is interpolated to
    ``F_grid``, then ``new_per_draw`` readings add that draw's noise.
    """
    U = default_U_grid(design, n=400) if U_grid is None else np.asarray(U_grid, dtype=float)
    draws = Draws.of(draws)
    F, dC = curves(draws, design, U)
    noise, sigma, nu = noise_parameters(draws, "dC", likelihood)
    at_force = interpolate_to_force(F, dC, F_grid)
    new = new_observations(rng, at_force, noise, sigma, nu, new_per_draw)
    # The mean band from the same interpolated curves; checked after the noise is drawn.
    check_coverage(min_coverage)
    mean_bands = fixed_force_bands(at_force, F_grid, probs, min_coverage)
    quantiles, _ = nan_bands(new, probs)
    quantiles[:, np.isnan(mean_bands.quantiles[0])] = np.nan
    observed = dataclasses.replace(mean_bands, quantiles=quantiles)
    return mean_bands, observed


def calibration_curve_bands(
    draws: Mapping[str, ArrayLike],
    design: SensorDesign,
    rng: np.random.Generator,
    likelihood: Any = None,
    *,
    U_max: float | None = None,
    F_max: float = np.inf,
    n_force: int = 300,
    min_coverage: float = 0.99,
) -> tuple[FixedForceBands, FixedForceBands]:
    """Bands of the calibration curve ``C - C0`` against force on the range the draws reach.

    :func:`dC_bands_at_fixed_force` on ``n_force`` forces from where 99.5% of the
    draws' curves have started (``F(0+)``, eq. 7) to where 99.5% still reach at
    ``U_max`` (default ``0.5 H``), cut at ``F_max``.
    """
    U = default_U_grid(design, U_max, n=400)
    draws = Draws.of(draws)
    F, _ = curves(draws, design, U)
    F_lo = float(np.quantile(F[:, 0], 0.995))
    F_hi = min(float(np.quantile(F[:, -1], 0.005)), float(F_max))
    F_grid = np.linspace(F_lo, F_hi, check_count(n_force, "n_force"))
    return dC_bands_at_fixed_force(
        draws, design, F_grid, rng, likelihood, U_grid=U, min_coverage=min_coverage
    )


@dataclasses.dataclass(frozen=True)
class ResidualBands:
    """Residuals of one observable's data against the posterior median curve (N or F).

    ``quantiles`` (nprobs, n): of a new observation minus the same median.
    """

    observable: str
    U: Array
    residual: Array
    probs: Array
    quantiles: Array

    def quantile(self, p: float) -> Array:
        """Return the interval edge at probability ``p`` (one of ``probs``), shape (n,)."""
        return self.quantiles[prob_index(self.probs, p)]


def residual_bands(
    draws: Mapping[str, ArrayLike],
    design: SensorDesign,
    U: ArrayLike,
    observed: ArrayLike,
    observable: str,
    rng: np.random.Generator,
    likelihood: Any = None,
    probs: Sequence[float] = (0.05, 0.25, 0.75, 0.95),
) -> ResidualBands:
    """Residuals of ``observed`` (N, or ``C - C0`` in F) against the posterior median curve."""
    if observable not in OBSERVABLES:
        raise ValueError(f"observable {observable!r}; allowed: {list(OBSERVABLES)}")
    U = np.asarray(U, dtype=float)
    draws = Draws.of(draws)
    F, dC = curves(draws, design, U)
    mean = F if observable == "F" else dC
    noise, sigma, nu = noise_parameters(draws, observable, likelihood)
    new = noise.rvs(rng, mean, sigma, nu)
    centre = np.median(mean, axis=0)
    return ResidualBands(
        observable=observable,
        U=U,
        residual=np.asarray(observed, dtype=float) - centre,
        probs=check_probs(probs),
        quantiles=np.quantile(new - centre, check_probs(probs), axis=0),
    )


def new_observations(
    rng: np.random.Generator,
    mean: Array,
    noise: NoiseModel,
    sigma: Array,
    nu: Array | None,
    per_draw: int,
) -> Array:
    """``per_draw`` new observations per draw, shape (ndraws * per_draw, n), draw-major."""
    per_draw = check_count(per_draw, "new_per_draw")
    mean = np.asarray(mean, dtype=float)
    if mean.ndim != 2:
        raise ValueError(f"mean has shape {mean.shape}; expected (ndraws, n)")
    size, n = mean.shape
    new = noise.rvs(rng, np.broadcast_to(mean[:, None, :], (size, per_draw, n)), sigma, nu)
    return new.reshape(size * per_draw, n)
