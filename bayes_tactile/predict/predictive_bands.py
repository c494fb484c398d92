"""Posterior predictive bands: new observations of force and capacitance, with their noise.

The mean curves (:mod:`.curves`) of every draw, plus that draw's observation noise
(:meth:`bayes_tactile.inference.noise.NoiseModel.rvs`), summarised by the
quantiles of :mod:`.bands`: against displacement, at fixed forces (the
calibration curve) and as residuals of measured data.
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
from bayes_tactile.predict.bands import (
    DEFAULT_PROBS,
    FixedForceBands,
    bands,
    check_count,
    check_coverage,
    check_probs,
    fixed_force_bands,
    interpolate_to_force,
    nan_bands,
    prob_index,
)
from bayes_tactile.predict.curves import curves, default_U_grid

__all__ = [
    "DisplacementBands",
    "ResidualBands",
    "displacement_bands",
    "dC_bands_at_fixed_force",
    "calibration_curve_bands",
    "residual_bands",
]

Array = NDArray[np.float64]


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
    noise (:meth:`NoiseModel.rvs`; more per draw smooth the band's Monte Carlo
    jitter); see :func:`noise_parameters` for ``likelihood``.

    Returns
    -------
    DisplacementBands
    """
    draws = Draws.of(draws)
    F, dC = curves(draws, design, U_grid)
    F_noise, F_sigma, F_nu = noise_parameters(draws, "F", likelihood)
    dC_noise, dC_sigma, dC_nu = noise_parameters(draws, "dC", likelihood)
    F_new = _new_observations(rng, F, F_noise, F_sigma, F_nu, new_per_draw)
    dC_new = _new_observations(rng, dC, dC_noise, dC_sigma, dC_nu, new_per_draw)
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
    draws = Draws.of(draws)
    F, dC = curves(draws, design, U)
    noise, sigma, nu = noise_parameters(draws, "dC", likelihood)
    at_force = interpolate_to_force(F, dC, F_grid)
    new = _new_observations(rng, at_force, noise, sigma, nu, new_per_draw)
    # The mean band from the same interpolated curves (bands_at_fixed_force would
    # interpolate them again); the checks come after the noise, as they did.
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
    ``noise.rvs`` on the repeated arrays.
    """
    per_draw = check_count(per_draw, "new_per_draw")
    mean = np.asarray(mean, dtype=float)
    if mean.ndim != 2:
        raise ValueError(f"mean has shape {mean.shape}; expected (ndraws, n)")
    size, n = mean.shape
    new = noise.rvs(rng, np.broadcast_to(mean[:, None, :], (size, per_draw, n)), sigma, nu)
    return new.reshape(size * per_draw, n)
