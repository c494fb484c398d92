"""Posterior predictions: curves, bands, and the calibration curve inverted.

Everything here is a pure function of arrays (numpy only; no files, no plotting).
Posterior draws are a mapping ``name -> ndarray, shape (ndraws,)`` in SI units:

* ``mu0`` (Pa); if absent, ``C1 - C2`` or ``2 (C10 + C01)`` (eq. 15).
* ``q`` (dimensionless; multiplied by the design's ``eps_r``) or ``q_eps_r``; only
  the product enters eq. 12 (docs/paper.md §5).
* ``gamma`` (dimensionless).
* Noise, per observable ``X`` in ``("F", "dC")``: ``sigma_X`` (absolute, in the
  observable's SI unit) or ``sigma_X_rel`` (a fraction of the model value), and
  ``nu_X`` (Student-t degrees of freedom) when the noise is Student-t.

Sign conventions follow :mod:`bayes_tactile.physics.model`: the force is positive in
compression and ``dC`` is ``C - C0`` in farads, negative for this sensor.

The model's force does not vanish as ``U -> 0``: eq. 7's hydrostatic term leaves
``F(0+) = mu0 K(0+)`` with ``K(0+) = 2 w_p L_p (2 zeta Pi_0 - 1/2)``, about 0.195 N
for the paper's sensor. Forces below that are outside the model's range, and the
inverse predictions say so.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayes_tactile.inference.draws import draw_vector, mu0_draws, n_draws, q_eps_r_draws
from bayes_tactile.inference.noise import (
    OBSERVABLES,
    NoiseModel,
    noise_parameters,
    observation_noise,
    reading_log_density,
)
from bayes_tactile.physics import model, paper
from bayes_tactile.physics.design import U_OVER_H_MAX, SensorDesign

__all__ = [
    "DEFAULT_PROBS",
    "PAPER_PARAMETERS",
    "NoiseModel",
    "Predictive",
    "FixedForceBands",
    "DisplacementBands",
    "n_draws",
    "mu0_draws",
    "q_eps_r_draws",
    "noise_parameters",
    "default_U_grid",
    "curves",
    "observation_noise",
    "bands",
    "nan_bands",
    "interpolate_to_force",
    "bands_at_fixed_force",
    "displacement_bands",
    "dC_bands_at_fixed_force",
    "prob_index",
    "calibration_curve_bands",
    "ResidualBands",
    "residual_bands",
    "predict_force_from_dC",
    "predict_measured_force_from_dC",
    "predict_dC_from_force",
]

Array = NDArray[np.float64]

#: Quantiles of the default bands: the 90% and 50% central intervals and the median.
DEFAULT_PROBS = (0.05, 0.25, 0.5, 0.75, 0.95)

#: The paper's deterministic fit (mu0, q, gamma), from :mod:`bayes_tactile.physics.paper`.
PAPER_PARAMETERS: Mapping[str, float] = paper.PARAMETERS

_SI_UNIT = {"F": "N", "dC": "F"}

#: Lower end of the displacement grids, as a fraction of H: the model is singular
#: only at U = 0 itself, and the force and capacitance change there are within
#: 1e-4 relative of their U -> 0 limits.
_U_MIN_OVER_H = 1e-6


# --------------------------------------------------------------------------- draws


def _check_rng(rng: Any) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise TypeError(
            f"rng must be a numpy.random.Generator (numpy.random.default_rng(seed)), "
            f"got {type(rng).__name__}"
        )
    return rng


# --------------------------------------------------------------------------- curves


def default_U_grid(design: SensorDesign, U_max: float | None = None, n: int = 200) -> Array:
    """Displacement grid for curves, metres, shape (n,): ``U_max / n`` to ``U_max``.

    Parameters
    ----------
    design : SensorDesign
    U_max : float, metres, optional
        Default ``0.5 H``, the range the paper plots (Fig. 11: U up to 500 um).
    n : int
    """
    U_max = _check_U_max(U_max, design)
    return np.linspace(U_max / n, U_max, n)


def _check_U_max(U_max: float | None, design: SensorDesign) -> float:
    if U_max is None:
        return 0.5 * design.H
    model.check_displacement(U_max, design.H, name="U_max")
    return float(U_max)


def curves(
    draws: Mapping[str, ArrayLike], design: SensorDesign, U_grid: ArrayLike
) -> tuple[Array, Array]:
    """Mean force and capacitance-change curves of every draw (eqs. 10, 12).

    The data-only factors ``K = F / mu0`` and ``(plate, log_ratio)`` are computed
    once on the grid; the draws enter by broadcasting.

    Parameters
    ----------
    draws : mapping of str to ndarray, shape (ndraws,)
        ``mu0`` (Pa; or ``C1``, ``C2``), ``q`` or ``q_eps_r``, ``gamma``.
    design : SensorDesign
    U_grid : array_like, shape (nU,), metres
        Displacements, ``0 < U < 0.8893 H``.

    Returns
    -------
    F : ndarray, shape (ndraws, nU), newtons
        Contact force, positive in compression.
    dC : ndarray, shape (ndraws, nU), farads
        ``C - C0``, negative for this sensor.

    Raises
    ------
    ValueError
        A displacement outside the model's domain, or malformed draws.
    """
    U = np.asarray(U_grid, dtype=float)
    if U.ndim != 1:
        raise ValueError(f"U_grid has shape {U.shape}; expected (nU,)")
    K = model.force_per_mu0(U, design)
    plate, log_ratio = model.capacitance_basis(U, design)
    n_draws(draws)
    mu0 = mu0_draws(draws)[:, None]
    q_eps_r = q_eps_r_draws(draws, design)[:, None]
    gamma = draw_vector(draws, "gamma")[:, None]
    return mu0 * K, q_eps_r * plate * np.exp(gamma * log_ratio)


# --------------------------------------------------------------------------- bands


def _check_probs(probs: Sequence[float]) -> Array:
    p = np.asarray(probs, dtype=float)
    if p.ndim != 1 or p.size == 0 or np.any(~np.isfinite(p)) or np.any((p < 0) | (p > 1)):
        raise ValueError(f"probs = {probs!r}: need a non-empty sequence of numbers in [0, 1]")
    return p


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
    return np.quantile(values, _check_probs(probs), axis=0)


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
    p = _check_probs(probs)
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


def _count_nodes_le(nodes: Array, x: Array) -> NDArray[np.int_]:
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
    right = np.clip(_count_nodes_le(F, queries), 1, n_nodes - 1)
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
    _check_coverage(min_coverage)
    return _fixed_force_bands(
        interpolate_to_force(F_curves, y_curves, F_grid), F_grid, probs, min_coverage
    )


def _check_coverage(min_coverage: float) -> None:
    if not 0.0 <= min_coverage <= 1.0:
        raise ValueError(f"min_coverage = {min_coverage!r}: must lie in [0, 1]")


def _fixed_force_bands(
    at_force: Array, F_grid: ArrayLike, probs: Sequence[float], min_coverage: float
) -> FixedForceBands:
    """:func:`bands_at_fixed_force` from the curves already interpolated to ``F_grid``."""
    quantiles, count = nan_bands(at_force, probs)
    size = at_force.shape[0]
    quantiles[:, count < min_coverage * size] = np.nan
    return FixedForceBands(
        F=np.asarray(F_grid, dtype=float),
        probs=_check_probs(probs),
        quantiles=quantiles,
        n_covering=count,
        n_draws=size,
        min_coverage=float(min_coverage),
    )


@dataclasses.dataclass(frozen=True)
class DisplacementBands:
    """Posterior predictive bands against displacement (SI units).

    Attributes
    ----------
    U : ndarray, shape (nU,), metres
    probs : ndarray, shape (nprobs,)
    F_mean, F_obs : ndarray, shape (nprobs, nU), newtons
        Quantiles of the mean force curve and of a new force observation.
    dC_mean, dC_obs : ndarray, shape (nprobs, nU), farads
        The same for ``C - C0`` (negative; the quantile at ``p`` of ``C - C0`` is
        minus the quantile at ``1 - p`` of ``C0 - C``).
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
    """Bands of the mean curves and of new observations at each displacement.

    ``new_per_draw`` new observations per draw and displacement, with that draw's
    noise (:func:`observation_noise`; more per draw smooth the band's Monte Carlo
    jitter); see :func:`noise_parameters` for ``likelihood``.

    Returns
    -------
    DisplacementBands
    """
    F, dC = curves(draws, design, U_grid)
    F_noise, F_sigma, F_nu = noise_parameters(draws, "F", likelihood)
    dC_noise, dC_sigma, dC_nu = noise_parameters(draws, "dC", likelihood)
    F_new = _new_observations(rng, F, F_noise, F_sigma, F_nu, new_per_draw)
    dC_new = _new_observations(rng, dC, dC_noise, dC_sigma, dC_nu, new_per_draw)
    return DisplacementBands(
        U=np.asarray(U_grid, dtype=float),
        probs=_check_probs(probs),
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
    """Bands of the mean ``C - C0`` and of a new ``C - C0`` reading at fixed forces.

    The applied force is the controlled variable: each draw's curve is interpolated
    to the force grid, then a new reading adds that draw's capacitance noise.

    Parameters
    ----------
    draws : mapping of str to ndarray, shape (ndraws,)
    design : SensorDesign
    F_grid : array_like, shape (nF,), newtons
    rng : numpy.random.Generator
    likelihood : see :func:`noise_parameters`
    U_grid : array_like, metres, optional
        Nodes of the curves (default :func:`default_U_grid` with 400 points).
    probs : sequence of float
    min_coverage : float
        See :func:`bands_at_fixed_force`.
    new_per_draw : int
        New readings per draw and force.

    Returns
    -------
    mean, observed : FixedForceBands
        Quantiles in farads (``C - C0``).
    """
    U = default_U_grid(design, n=400) if U_grid is None else np.asarray(U_grid, dtype=float)
    F, dC = curves(draws, design, U)
    noise, sigma, nu = noise_parameters(draws, "dC", likelihood)
    at_force = interpolate_to_force(F, dC, F_grid)
    new = _new_observations(rng, at_force, noise, sigma, nu, new_per_draw)
    # The mean band from the same interpolated curves (bands_at_fixed_force would
    # interpolate them again); the checks come after the noise, as they did.
    _check_coverage(min_coverage)
    mean_bands = _fixed_force_bands(at_force, F_grid, probs, min_coverage)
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

    The force grid runs from where 99.5% of the draws' curves have started
    (``F(0+)`` differs per draw, eq. 7) to where 99.5% still reach at ``U_max``,
    cut at ``F_max``, so that every band point has at least ``min_coverage`` of
    the draws; :func:`dC_bands_at_fixed_force` on that grid.

    Parameters
    ----------
    draws : mapping of str to ndarray, shape (ndraws,)
    design : SensorDesign
    rng : numpy.random.Generator
        For the new readings.
    likelihood : see :func:`noise_parameters`
    U_max : float, metres, optional
        Largest displacement of the curves, default ``0.5 H`` (the paper's range).
    F_max : float, newtons
        Upper end of the force grid (default: as far as the draws reach).
    n_force : int
        Points of the force grid.
    min_coverage : float

    Returns
    -------
    mean, observed : FixedForceBands
        Quantiles in farads (``C - C0``) on the grid ``mean.F``, shape (n_force,).
    """
    U = default_U_grid(design, U_max, n=400)
    F, _ = curves(draws, design, U)
    F_lo = float(np.quantile(F[:, 0], 0.995))
    F_hi = min(float(np.quantile(F[:, -1], 0.005)), float(F_max))
    F_grid = np.linspace(F_lo, F_hi, _check_count(n_force, "n_force"))
    return dC_bands_at_fixed_force(
        draws, design, F_grid, rng, likelihood, U_grid=U, min_coverage=min_coverage
    )


@dataclasses.dataclass(frozen=True)
class ResidualBands:
    """Residuals of one observable's data and the predictive interval of a new value.

    Attributes
    ----------
    observable : {"F", "dC"}
    U : ndarray, shape (n,), metres
    residual : ndarray, shape (n,)
        Observation minus the posterior median of the mean curve (N or F, ``C - C0``).
    probs : ndarray, shape (nprobs,)
    quantiles : ndarray, shape (nprobs, n)
        Quantiles of a new observation minus the same median.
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
    """Residuals of ``observed`` against the posterior median curve, with new-value intervals.

    Parameters
    ----------
    draws : mapping of str to ndarray, shape (ndraws,)
    design : SensorDesign
    U : array_like, shape (n,), metres
    observed : array_like, shape (n,)
        Newtons (``"F"``) or farads as ``C - C0`` (``"dC"``).
    observable : {"F", "dC"}
    rng : numpy.random.Generator
    likelihood : see :func:`noise_parameters`
    probs : sequence of float

    Returns
    -------
    ResidualBands
    """
    if observable not in OBSERVABLES:
        raise ValueError(f"observable {observable!r}; allowed: {list(OBSERVABLES)}")
    U = np.asarray(U, dtype=float)
    F, dC = curves(draws, design, U)
    mean = F if observable == "F" else dC
    noise, sigma, nu = noise_parameters(draws, observable, likelihood)
    new = observation_noise(rng, mean, noise.family, noise.noise, sigma, nu)
    centre = np.median(mean, axis=0)
    return ResidualBands(
        observable=observable,
        U=U,
        residual=np.asarray(observed, dtype=float) - centre,
        probs=_check_probs(probs),
        quantiles=np.quantile(new - centre, _check_probs(probs), axis=0),
    )


def _new_observations(
    rng: np.random.Generator,
    mean: Array,
    noise: NoiseModel,
    sigma: Array,
    nu: Array | None,
    per_draw: int,
) -> Array:
    """``per_draw`` new observations per draw: shape (ndraws * per_draw, n).

    Rows ``d * per_draw`` to ``d * per_draw + per_draw - 1`` belong to draw ``d``. The
    draw's mean is broadcast over a (ndraws, per_draw, n) view instead of repeated, so
    the random numbers, drawn in the same C order, and the values are those of
    ``observation_noise`` on the repeated arrays.
    """
    per_draw = _check_count(per_draw, "new_per_draw")
    mean = np.asarray(mean, dtype=float)
    if mean.ndim != 2:
        raise ValueError(f"mean has shape {mean.shape}; expected (ndraws, n)")
    size, n = mean.shape
    new = observation_noise(
        rng,
        np.broadcast_to(mean[:, None, :], (size, per_draw, n)),
        noise.family,
        noise.noise,
        sigma,
        nu,
    )
    return new.reshape(size * per_draw, n)


# --------------------------------------------------------------------------- inversion


@dataclasses.dataclass(frozen=True)
class Predictive:
    """Posterior predictive samples of one quantity, with their summary.

    Attributes
    ----------
    quantity : str
        ``"F"`` (applied force, newtons) or ``"dC"`` (a new ``C - C0`` reading, farads).
    unit : str
        SI unit of ``samples``.
    samples : ndarray, shape (nsamples,)
    U : ndarray, shape (nsamples,), metres
        The displacement behind each sample.
    draw_index : ndarray of int, shape (nsamples,)
        The posterior draw behind each sample.
    level : float
        Probability of the central interval.
    median, lower, upper : float
        Median and central ``level`` interval of ``samples``.
    n_draws : int
        Posterior draws given.
    n_draws_reaching : int
        Draws whose mean curve reaches the input within ``0 < U <= U_max``. A force
        prediction mixes every draw (one that cannot reach the reading puts its force
        near the top of the prior's range); a capacitance prediction leaves out the
        draws that cannot reach the force.
    """

    quantity: str
    unit: str
    samples: Array
    U: Array
    draw_index: NDArray[np.int_]
    level: float
    median: float
    lower: float
    upper: float
    n_draws: int
    n_draws_reaching: int

    @property
    def interval(self) -> tuple[float, float]:
        """Central ``level`` interval ``(lower, upper)``."""
        return self.lower, self.upper

    def to_dict(self) -> dict[str, float | int | str]:
        """Summary without the samples, for JSON."""
        return {
            "quantity": self.quantity,
            "unit": self.unit,
            "level": self.level,
            "median": self.median,
            "lower": self.lower,
            "upper": self.upper,
            "n_samples": int(self.samples.size),
            "n_draws": self.n_draws,
            "n_draws_reaching": self.n_draws_reaching,
        }


def _predictive(
    quantity: str,
    samples: Array,
    U: Array,
    index: NDArray[np.int_],
    level: float,
    n_total: int,
    n_reaching: int,
) -> Predictive:
    lo, med, hi = np.quantile(samples, [0.5 - level / 2, 0.5, 0.5 + level / 2])
    return Predictive(
        quantity=quantity,
        unit=_SI_UNIT[quantity],
        samples=samples,
        U=U,
        draw_index=index,
        level=float(level),
        median=float(med),
        lower=float(lo),
        upper=float(hi),
        n_draws=int(n_total),
        n_draws_reaching=int(n_reaching),
    )


def _check_level(level: float) -> float:
    if not 0.0 < level < 1.0:
        raise ValueError(f"level = {level!r}: must lie strictly between 0 and 1")
    return float(level)


def _check_count(value: int, name: str) -> int:
    if isinstance(value, bool) or int(value) != value or value < 1:
        raise ValueError(f"{name} = {value!r}: must be a positive integer")
    return int(value)


def _fC(value: float) -> str:
    return f"{value * 1e15:.4g} fF"


def predict_force_from_dC(
    draws: Mapping[str, ArrayLike],
    design: SensorDesign,
    dC_obs: float,
    rng: np.random.Generator,
    likelihood: Any = None,
    *,
    U_max: float | None = None,
    level: float = 0.90,
    samples_per_draw: int = 4,
    n_grid: int = 512,
    n_refine: int = 256,
) -> Predictive:
    """Posterior predictive of the applied force behind one capacitance reading.

    The calibration curve inverted with its parameter and noise uncertainty. For
    each draw ``theta``, the displacement has the grid posterior

        p(U | dC_obs, theta)  proportional to  p(dC_obs | dC(U; theta), sigma) p(U | theta),

    and the force is ``F = mu0 K(U)`` (eq. 10). The prior is **uniform in force**
    over the model's range, ``F in [mu0 K(0+), mu0 K(U_max)]``; since
    ``F = mu0 K(U)``, that is uniform in ``K`` on the same interval for every draw.
    The draws are mixed with equal weights: the one reading is not used to update
    the calibration parameters (its information about them is negligible next to
    the calibration data, and this keeps the force prior out of the parameters).

    The grid per draw is ``n_grid`` displacements spread over ``(0, U_max]`` (which
    carry heavy Student-t tails) joined with ``n_refine`` points within ten noise
    widths of the draw's most likely displacement; the density is integrated by the
    trapezoid rule in ``K`` and sampled exactly within each interval. For
    ``U_max <= 0.5 H`` and plausible parameters the mean curve is monotone and the
    posterior unimodal; beyond that ``|dC|`` peaks (near 0.75 H for the paper's
    values) and a second, narrow mode is resolved only by the coarse grid.

    Parameters
    ----------
    draws : mapping of str to ndarray, shape (ndraws,)
        ``mu0``, ``q`` (or ``q_eps_r``), ``gamma`` and the capacitance noise.
    design : SensorDesign
    dC_obs : float, farads
        The reading as ``C - C0`` (negative for this sensor: a decrease of 3 fF is
        ``-3e-15``).
    rng : numpy.random.Generator
    likelihood : NoiseModel, mapping or None
        Capacitance noise; see :func:`noise_parameters`.
    U_max : float, metres, optional
        Upper end of the force prior's range, default ``0.5 H`` (the paper's plotted
        range); must lie inside the model's domain ``U < 0.8893 H``.
    level : float
        Probability of the central interval (default 0.90).
    samples_per_draw : int
    n_grid, n_refine : int
        Grid sizes (see above).

    Returns
    -------
    Predictive
        ``quantity = "F"``, samples in newtons.

    Raises
    ------
    ValueError
        ``dC_obs`` positive (the model cannot produce a capacitance increase) or
        beyond the range the draws' mean curves reach on ``(0, U_max]``; the message
        names the value and the attainable range.
    """
    rng = _check_rng(rng)
    level = _check_level(level)
    m = _check_count(samples_per_draw, "samples_per_draw")
    if n_grid < 8 or n_refine < 8:
        raise ValueError(f"n_grid = {n_grid}, n_refine = {n_refine}: need at least 8 each")
    y = float(dC_obs)
    if not np.isfinite(y):
        raise ValueError(f"dC_obs = {dC_obs!r} F is not finite")
    U_max = _check_U_max(U_max, design)
    size = n_draws(draws)
    mu0 = mu0_draws(draws)
    q_eps_r = q_eps_r_draws(draws, design)[:, None]
    gamma = draw_vector(draws, "gamma")[:, None]
    noise, sigma, nu = noise_parameters(draws, "dC", likelihood)

    def mean_dC(U: Array) -> Array:
        plate, log_ratio = model.capacitance_basis(U, design)
        return q_eps_r * plate * np.exp(gamma * log_ratio)

    U_lo = _U_MIN_OVER_H * design.H
    coarse = np.linspace(U_lo, U_max, n_grid)
    dC_coarse = mean_dC(coarse)
    lowest, highest = float(dC_coarse.min()), float(dC_coarse.max())
    if y > 0:
        raise ValueError(
            f"dC_obs = {y!r} F is positive, but dC is C - C0 and this sensor loses "
            f"capacitance under load (eq. 12); a decrease of {_fC(y)} is dC_obs = {-y!r}"
        )
    if not lowest <= y <= highest:
        raise ValueError(
            f"dC_obs = {y!r} F ({_fC(y)}) is outside the range the posterior draws reach for "
            f"0 < U <= U_max = {U_max * 1e6:g} um: [{lowest!r}, {highest!r}] F "
            f"([{_fC(lowest)}, {_fC(highest)}]); a larger U_max "
            f"(< {U_OVER_H_MAX * design.H * 1e6:.1f} um) extends the range"
        )

    # Refine around each draw's most likely displacement, width = noise / slope.
    log_like = reading_log_density(y, dC_coarse, noise, sigma, nu)
    best = np.argmax(log_like, axis=1)[:, None]
    slope = np.take_along_axis(np.gradient(dC_coarse, coarse, axis=1), best, axis=1)
    mean_best = np.take_along_axis(dC_coarse, best, axis=1)
    scale = sigma[:, None] * (np.abs(mean_best) if noise.noise == "proportional" else 1.0)
    with np.errstate(divide="ignore"):
        width = np.minimum(scale / np.abs(slope), U_max)
    fine = coarse[best] + width * np.linspace(-10.0, 10.0, n_refine)
    common = np.broadcast_to(coarse, (size, n_grid))
    grid = np.sort(np.concatenate([common, np.clip(fine, U_lo, U_max)], axis=1), axis=1)

    K = model.force_per_mu0(grid, design)
    log_like = reading_log_density(y, mean_dC(grid), noise, sigma, nu)
    density = np.exp(log_like - log_like.max(axis=1, keepdims=True))
    mass = 0.5 * (density[:, 1:] + density[:, :-1]) * np.diff(K, axis=1)
    cdf = np.cumsum(mass, axis=1)
    cdf /= cdf[:, -1:]
    cdf[:, -1] = 1.0
    interval = np.minimum(_count_nodes_le(cdf, rng.random((size, m))), cdf.shape[1] - 1)

    # Exact draw from the linear density within the interval (stable root of the CDF).
    rows = np.arange(size)[:, None]
    pa, pb = density[rows, interval], density[rows, interval + 1]
    u = rng.random((size, m))
    denominator = pa + np.sqrt(pa**2 + u * (pb**2 - pa**2))
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(denominator > 0, u * (pa + pb) / denominator, 0.0)
    K_sample = K[rows, interval] + t * (K[rows, interval + 1] - K[rows, interval])
    U_sample = grid[rows, interval] + t * (grid[rows, interval + 1] - grid[rows, interval])
    index = np.repeat(np.arange(size), m)
    reaching = np.count_nonzero((dC_coarse.min(axis=1) <= y) & (y <= dC_coarse.max(axis=1)))
    return _predictive(
        "F", (mu0[:, None] * K_sample).ravel(), U_sample.ravel(), index, level, size, reaching
    )


def predict_measured_force_from_dC(
    draws: Mapping[str, ArrayLike],
    design: SensorDesign,
    dC_obs: float,
    rng: np.random.Generator,
    likelihood: Any = None,
    *,
    level: float = 0.90,
    **kwargs: Any,
) -> Predictive:
    """Posterior predictive of a force *measurement* made with one capacitance reading.

    :func:`predict_force_from_dC` gives the applied force behind the reading (its
    uncertainty is the parameters' and the capacitance noise's); a force gauge
    reading the same load adds its own noise. Each sample of the applied force
    gets one draw of the force noise of the same posterior draw
    (:func:`observation_noise`), so the interval is the one a measured force
    should fall in, at the stated level, when the model holds.

    Parameters
    ----------
    draws : mapping of str to ndarray, shape (ndraws,)
        As for :func:`predict_force_from_dC`, plus the force noise
        (``sigma_F`` or ``sigma_F_rel``, ``nu_F`` unless fixed by ``likelihood``).
    design : SensorDesign
    dC_obs : float, farads
        The reading as ``C - C0``.
    rng : numpy.random.Generator
    likelihood : see :func:`noise_parameters` (both observables)
    level : float
    **kwargs
        Passed to :func:`predict_force_from_dC` (``U_max``, ``samples_per_draw``, ...).

    Returns
    -------
    Predictive
        ``quantity = "F"``, samples of the measured force in newtons.
    """
    applied = predict_force_from_dC(draws, design, dC_obs, rng, likelihood, level=level, **kwargs)
    noise, sigma, nu = noise_parameters(draws, "F", likelihood)
    index = applied.draw_index
    # One row per sample, with the noise of the draw behind it.
    samples = observation_noise(
        rng,
        applied.samples[:, None],
        noise.family,
        noise.noise,
        sigma[index],
        None if nu is None else nu[index],
    )[:, 0]
    return _predictive(
        "F",
        samples,
        applied.U,
        index,
        level,
        applied.n_draws,
        applied.n_draws_reaching,
    )


def _invert_force(kappa: Array, design: SensorDesign, U_lo: float, U_max: float) -> Array:
    """Solve ``K(U) = kappa`` by bisection (K strictly increasing in U), metres."""
    lo = np.full(kappa.shape, U_lo)
    hi = np.full(kappa.shape, U_max)
    # 60 halvings take the bracket below 1e-18 of U_max: machine precision.
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        below = model.force_per_mu0(mid, design) < kappa
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    return 0.5 * (lo + hi)


def predict_dC_from_force(
    draws: Mapping[str, ArrayLike],
    design: SensorDesign,
    F_value: float,
    rng: np.random.Generator,
    likelihood: Any = None,
    *,
    U_max: float | None = None,
    level: float = 0.90,
    samples_per_draw: int = 4,
) -> Predictive:
    """Posterior predictive of a new ``C - C0`` reading at a known applied force.

    Per draw, ``U`` solves ``mu0 K(U) = F_value`` (eq. 10, monotone in U, by
    bisection), then the reading is ``dC(U; theta)`` (eq. 12) plus that draw's noise.

    Parameters
    ----------
    draws : mapping of str to ndarray, shape (ndraws,)
    design : SensorDesign
    F_value : float, newtons
    rng : numpy.random.Generator
    likelihood : see :func:`noise_parameters` (capacitance noise).
    U_max : float, metres, optional
        Largest displacement considered, default ``0.5 H``.
    level : float
    samples_per_draw : int

    Returns
    -------
    Predictive
        ``quantity = "dC"``, samples in farads (``C - C0``). Draws that cannot reach
        ``F_value`` within ``(0, U_max]`` are left out (``n_draws_reaching``).

    Raises
    ------
    ValueError
        ``F_value`` outside every draw's force range ``[mu0 K(0+), mu0 K(U_max)]``;
        the message names the value and the attainable range.
    """
    rng = _check_rng(rng)
    level = _check_level(level)
    m = _check_count(samples_per_draw, "samples_per_draw")
    F_value = float(F_value)
    if not np.isfinite(F_value):
        raise ValueError(f"F_value = {F_value!r} N is not finite")
    U_max = _check_U_max(U_max, design)
    size = n_draws(draws)
    mu0 = mu0_draws(draws)
    q_eps_r = q_eps_r_draws(draws, design)
    gamma = draw_vector(draws, "gamma")
    noise, sigma, nu = noise_parameters(draws, "dC", likelihood)

    U_lo = _U_MIN_OVER_H * design.H
    K_lo, K_hi = model.force_per_mu0(np.array([U_lo, U_max]), design)
    kappa = F_value / mu0
    reach = (kappa >= K_lo) & (kappa <= K_hi)
    if not reach.any():
        raise ValueError(
            f"F_value = {F_value!r} N is outside the force range of every posterior draw for "
            f"0 < U <= U_max = {U_max * 1e6:g} um: [{float(mu0.min() * K_lo):.4g}, "
            f"{float(mu0.max() * K_hi):.4g}] N (the model's force does not vanish as U -> 0, "
            f"eq. 7)"
        )
    used = np.flatnonzero(reach)
    U = _invert_force(kappa[used], design, U_lo, U_max)
    plate, log_ratio = model.capacitance_basis(U, design)
    mean = (q_eps_r[used] * plate * np.exp(gamma[used] * log_ratio))[:, None]
    mean = np.broadcast_to(mean, (used.size, m))
    new = observation_noise(
        rng, mean, noise.family, noise.noise, sigma[used], None if nu is None else nu[used]
    )
    return _predictive(
        "dC", new.ravel(), np.repeat(U, m), np.repeat(used, m), level, size, used.size
    )
