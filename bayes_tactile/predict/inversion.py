"""The calibration curve inverted: the force behind a reading, and the reading at a force.

The model's force does not vanish as ``U -> 0``: eq. 7's hydrostatic term leaves
``F(0+) = mu0 K(0+)`` with ``K(0+) = 2 w_p L_p (2 zeta Pi_0 - 1/2)``, about 0.195 N
for the paper's sensor. Forces below that are outside the model's range, and the
inverse predictions say so.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayes_tactile.inference.draws import Draws
from bayes_tactile.inference.noise import NoiseModel, noise_parameters
from bayes_tactile.physics import model
from bayes_tactile.physics.design import U_OVER_H_MAX, SensorDesign
from bayes_tactile.predict.bands import check_count, check_level, count_nodes_le
from bayes_tactile.predict.curves import U_MIN_OVER_H, check_rng, check_U_max

__all__ = [
    "Predictive",
    "predict_force_from_dC",
    "predict_measured_force_from_dC",
    "predict_dC_from_force",
]

Array = NDArray[np.float64]

_SI_UNIT = {"F": "N", "dC": "F"}


@dataclasses.dataclass(frozen=True)
class Predictive:
    """Posterior predictive samples of one quantity, with their summary.

    ``quantity`` is ``"F"`` (applied force, N) or ``"dC"`` (a new ``C - C0`` reading,
    F); ``U`` and ``draw_index`` the displacement and posterior draw behind each sample;
    ``median``, ``lower``, ``upper`` the median and central ``level`` interval;
    ``n_draws_reaching`` the draws whose mean curve reaches the input within
    ``0 < U <= U_max`` (a force prediction still mixes every draw).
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

    Per draw ``theta``, ``p(U | dC_obs, theta)`` on a grid (``n_grid`` displacements
    over ``(0, U_max]`` and ``n_refine`` within ten noise widths of the most likely
    one), with a prior uniform in force ``F = mu0 K(U)`` (eq. 10) over the model's
    range; the draws are mixed with equal weights (the reading does not update the
    calibration parameters).

    ``dC_obs`` is ``C - C0`` in farads (negative); ``U_max`` defaults to ``0.5 H``.
    A positive ``dC_obs``, or one beyond the draws' mean curves on ``(0, U_max]``, is
    refused (ValueError naming the attainable range).
    """
    rng = check_rng(rng)
    level = check_level(level)
    m = check_count(samples_per_draw, "samples_per_draw")
    if n_grid < 8 or n_refine < 8:
        raise ValueError(f"n_grid = {n_grid}, n_refine = {n_refine}: need at least 8 each")
    y = float(dC_obs)
    if not np.isfinite(y):
        raise ValueError(f"dC_obs = {dC_obs!r} F is not finite")
    U_max = check_U_max(U_max, design)
    draws = Draws.of(draws)
    size, mu0 = draws.size, draws.mu0
    q_eps_r, gamma = draws.q_eps_r(design)[:, None], draws.gamma[:, None]
    noise, sigma, nu = noise_parameters(draws, "dC", likelihood)

    U_lo = U_MIN_OVER_H * design.H
    coarse = np.linspace(U_lo, U_max, n_grid)
    basis_coarse = model.capacitance_basis(coarse, design)
    dC_coarse = model.capacitance_from_basis(basis_coarse, q_eps_r, gamma)
    _check_reading(y, dC_coarse, U_max, design)
    fine, log_like_coarse = _refined_points(
        y, coarse, dC_coarse, noise, sigma, nu, (U_lo, U_max), n_refine
    )
    # The model on the common coarse grid once and on each draw's refinement points,
    # merged in order: the values of the sorted joint grid.
    order = np.argsort(np.concatenate([np.broadcast_to(coarse, (size, n_grid)), fine], axis=1))

    def merged(on_coarse: Array, on_fine: Array) -> Array:
        joint = np.concatenate([np.broadcast_to(on_coarse, (size, n_grid)), on_fine], axis=1)
        return np.take_along_axis(joint, order, axis=1)

    dC_fine = model.capacitance_from_basis(model.capacitance_basis(fine, design), q_eps_r, gamma)
    log_like_fine = noise.log_density(y, dC_fine, *_per_row(sigma, nu))
    grid = merged(coarse, fine)
    K = merged(model.force_per_mu0(coarse, design), model.force_per_mu0(fine, design))
    log_like = merged(log_like_coarse, log_like_fine)
    density = np.exp(log_like - log_like.max(axis=1, keepdims=True))
    K_sample, U_sample = _sample_linear_density(rng, K, grid, density, m)
    index = np.repeat(np.arange(size), m)
    reaching = int(np.count_nonzero((dC_coarse.min(axis=1) <= y) & (y <= dC_coarse.max(axis=1))))
    return _predictive(
        "F", (mu0[:, None] * K_sample).ravel(), U_sample.ravel(), index, level, size, reaching
    )


def _check_reading(y: float, dC_coarse: Array, U_max: float, design: SensorDesign) -> None:
    """Refuse a reading of the wrong sign, or beyond the mean curves ``dC_coarse`` reach."""
    lowest, highest = float(dC_coarse.min()), float(dC_coarse.max())
    if y > 0:
        raise ValueError(
            f"dC_obs = {y:.4g} F is positive, but dC is C - C0 and this sensor loses "
            f"capacitance under load (eq. 12); a decrease of {_fC(y)} is dC_obs = {-y:.4g}"
        )
    if not lowest <= y <= highest:
        raise ValueError(
            f"dC_obs = {y:.4g} F ({_fC(y)}) is outside the range the posterior draws reach for "
            f"0 < U <= U_max = {U_max * 1e6:g} um: [{_fC(lowest)}, {_fC(highest)}]; a larger "
            f"U_max (< {U_OVER_H_MAX * design.H * 1e6:.1f} um) extends the range"
        )


def _refined_points(
    y: float,
    coarse: Array,
    dC_coarse: Array,
    noise: NoiseModel,
    sigma: Array,
    nu: Array | None,
    U_range: tuple[float, float],
    n_refine: int,
) -> tuple[Array, Array]:
    """Each draw's ``n_refine`` displacements within ten noise widths of its most likely one.

    Also the reading's log density on the ``coarse`` grid, shape (ndraws, n_grid).
    """
    U_lo, U_max = U_range
    log_like = noise.log_density(y, dC_coarse, *_per_row(sigma, nu))
    best = np.argmax(log_like, axis=1)[:, None]
    slope = np.take_along_axis(np.gradient(dC_coarse, coarse, axis=1), best, axis=1)
    mean_best = np.take_along_axis(dC_coarse, best, axis=1)
    scale = noise.scale(mean_best, sigma[:, None])
    with np.errstate(divide="ignore"):
        width = np.minimum(scale / np.abs(slope), U_max)
    fine = coarse[best] + width * np.linspace(-10.0, 10.0, n_refine)
    return np.clip(fine, U_lo, U_max), log_like


def _per_row(sigma: Array, nu: Array | None) -> tuple[Array, Array | None]:
    """Per-draw noise parameters as columns, (ndraws, 1), against (ndraws, n) means."""
    return sigma[:, None], None if nu is None else nu[:, None]


def _sample_linear_density(
    rng: np.random.Generator, K: Array, grid: Array, density: Array, m: int
) -> tuple[Array, Array]:
    """``m`` exact samples per row of a density linear in ``K`` between the nodes, with their U."""
    size = K.shape[0]
    mass = 0.5 * (density[:, 1:] + density[:, :-1]) * np.diff(K, axis=1)
    cdf = np.cumsum(mass, axis=1)
    cdf /= cdf[:, -1:]
    cdf[:, -1] = 1.0
    interval = np.minimum(count_nodes_le(cdf, rng.random((size, m))), cdf.shape[1] - 1)

    # Exact draw from the linear density within the interval (stable root of the CDF).
    rows = np.arange(size)[:, None]
    pa, pb = density[rows, interval], density[rows, interval + 1]
    u = rng.random((size, m))
    denominator = pa + np.sqrt(pa**2 + u * (pb**2 - pa**2))
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(denominator > 0, u * (pa + pb) / denominator, 0.0)
    K_sample = K[rows, interval] + t * (K[rows, interval + 1] - K[rows, interval])
    U_sample = grid[rows, interval] + t * (grid[rows, interval + 1] - grid[rows, interval])
    return K_sample, U_sample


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

    :func:`predict_force_from_dC` (``kwargs`` go to it), each sample plus one draw of
    the force noise of its posterior draw: the interval a force gauge's reading of the
    same load should fall in.
    """
    draws = Draws.of(draws)
    applied = predict_force_from_dC(draws, design, dC_obs, rng, likelihood, level=level, **kwargs)
    noise, sigma, nu = noise_parameters(draws, "F", likelihood)
    index = applied.draw_index
    # One row per sample, with the noise of the draw behind it.
    samples = noise.rvs(
        rng, applied.samples[:, None], sigma[index], None if nu is None else nu[index]
    )[:, 0]
    reaching = applied.n_draws_reaching
    return _predictive("F", samples, applied.U, index, level, applied.n_draws, reaching)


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

    Draws that cannot reach ``F_value`` within ``(0, U_max]`` are left out; a force
    outside every draw's range is refused (ValueError naming the range).
    """
    rng = check_rng(rng)
    level = check_level(level)
    m = check_count(samples_per_draw, "samples_per_draw")
    F_value = float(F_value)
    if not np.isfinite(F_value):
        raise ValueError(f"F_value = {F_value!r} N is not finite")
    U_max = check_U_max(U_max, design)
    draws = Draws.of(draws)
    size, mu0, q_eps_r, gamma = draws.size, draws.mu0, draws.q_eps_r(design), draws.gamma
    noise, sigma, nu = noise_parameters(draws, "dC", likelihood)

    U_lo = U_MIN_OVER_H * design.H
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
    basis = model.capacitance_basis(U, design)
    mean = model.capacitance_from_basis(basis, q_eps_r[used], gamma[used])[:, None]
    mean = np.broadcast_to(mean, (used.size, m))
    new = noise.rvs(rng, mean, sigma[used], None if nu is None else nu[used])
    return _predictive(
        "dC", new.ravel(), np.repeat(U, m), np.repeat(used, m), level, size, used.size
    )
