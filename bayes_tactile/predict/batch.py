"""Many readings at once: the force behind each of a batch of capacitance readings.

:func:`bayes_tactile.predict.inversion.predict_force_from_dC` integrates each reading on
a grid per posterior draw (exact to the grid, about a second per reading for 6,500
draws). A lab turning a recorded trace into forces has thousands of readings, so
this module does per reading only what depends on the reading, for all draws at once:

* the force prior is uniform in force, hence uniform in ``K = F / mu0`` on
  ``[K(U_lo), K(U_max)]`` for every draw (eq. 10; ``K`` depends on the design only),
  and the draws are mixed with equal weights, as in the grid method;
* per draw, the displacement at which the mean curve meets the reading is found by
  bisection on a 1-D table of the data-only factors of eq. 12 (``log|plate|`` and
  ``log(U/D_e)``, so ``log|dC| = log(q eps_r) + log|plate| + gamma log(U/D_e)``);
* ``per_draw`` values of ``K`` are drawn from the linearised posterior around that
  point (a Student-t or normal of the noise's family, widened by ``widen``) and
  weighted by exact density over proposal density (the model evaluated by table
  interpolation, relative error ~1e-7): self-normalised importance sampling within
  each draw, exact in the limit of many samples. The effective sample size is
  reported; below ``min_ess`` the reading falls back to the grid method, so
  precision is never silently lost.

The two methods agree within the Monte Carlo error of the quantiles
(``tests/test_predict_batch.py``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayes_tactile.inference.draws import mu0_draws, n_draws, q_eps_r_draws
from bayes_tactile.inference.noise import noise_parameters, reading_log_density
from bayes_tactile.physics import model
from bayes_tactile.physics.design import U_OVER_H_MAX, SensorDesign
from bayes_tactile.predict.curves import U_MIN_OVER_H
from bayes_tactile.predict.inversion import predict_force_from_dC

__all__ = ["BatchForce", "ForceReadout"]

Array = NDArray[np.float64]

#: Points of the 1-D tables of K(U), log|plate| and log(U/D_e): geometric nodes
#: 1.3% apart in U, so linear interpolation errs by ~2e-5 relative, a thousandth of
#: a typical capacitance noise.
_TABLE = 1025


@dataclasses.dataclass(frozen=True)
class BatchForce:
    """The force behind one reading of a batch, newtons, with its diagnostics.

    Attributes
    ----------
    median, lower, upper : float
        Median and central ``level`` interval, N.
    median_U : float
        Weighted median displacement, metres.
    coverage : float
        Share of draws whose mean curve reaches the reading on ``(0, U_max]``.
    ess : float
        Effective sample size of the importance weights (``nan`` if the grid method
        was used).
    method : {"importance", "grid"}
    """

    median: float
    lower: float
    upper: float
    median_U: float
    coverage: float
    ess: float
    method: str


class ForceReadout:
    """Posterior-predictive force for many capacitance readings of one calibrated sensor.

    Parameters
    ----------
    draws : mapping of str to ndarray, shape (ndraws,)
        Posterior draws (``mu0`` or ``C1``/``C2``, ``q`` or ``q_eps_r``, ``gamma``,
        the capacitance noise).
    design : SensorDesign
    likelihood : optional
        Capacitance noise model, see :func:`bayes_tactile.inference.noise.noise_parameters`.
    rng : numpy.random.Generator
        For the proposal draws (made once, shared by every reading).
    U_max : float, metres, optional
        Upper end of the force prior's range, default ``0.5 H``.
    per_draw : int
        Importance samples per draw and reading.
    widen : float
        Proposal scale over the linearised posterior's (heavier than needed is safe).
    """

    def __init__(
        self,
        draws: Mapping[str, ArrayLike],
        design: SensorDesign,
        likelihood: object,
        rng: np.random.Generator,
        *,
        U_max: float | None = None,
        per_draw: int = 4,
        widen: float = 1.5,
    ) -> None:
        self.design = design
        self.U_max = 0.5 * design.H if U_max is None else float(U_max)
        if not 0 < self.U_max < U_OVER_H_MAX * design.H:
            raise ValueError(f"U_max = {self.U_max!r} m: must lie in (0, {U_OVER_H_MAX:.4f} H)")
        self.size = n_draws(draws)
        self.draws, self.likelihood = draws, likelihood
        self.per_draw, self.widen = int(per_draw), float(widen)
        self.noise, self.sigma, self.nu = noise_parameters(draws, "dC", likelihood)
        self.mu0 = mu0_draws(draws)
        self.log_q = np.log(q_eps_r_draws(draws, design))
        self.gamma = np.asarray(draws["gamma"], dtype=float)
        U = np.geomspace(U_MIN_OVER_H * design.H, self.U_max, _TABLE)
        plate, log_ratio = model.capacitance_basis(U, design)
        self.table_U, self.table_K = U, model.force_per_mu0(U, design)
        self.table_A, self.table_B = np.log(np.abs(plate)), log_ratio
        g = self.table_A[None, :] + self.gamma[:, None] * self.table_B[None, :]
        # |dC| rises with U up to a peak (inside (0, U_max] only for strongly negative
        # gamma); the bisection searches the rising part, and a reading above a draw's
        # value at U_max has a second root on the falling part: the grid method then.
        self.peak = np.argmax(g, axis=1)
        self.second_root_above = np.where(self.peak < _TABLE - 1, g[:, -1] + self.log_q, np.inf)
        self.reach = (g[:, 0] + self.log_q, g[np.arange(self.size), self.peak] + self.log_q)
        # Standardised proposal draws, made once and shared by every reading (common
        # random numbers: a batch's readings differ only by what the reading changes).
        self.eps, self.pick = self._proposal(rng)

    def _proposal(self, rng: np.random.Generator) -> tuple[Array, NDArray[np.bool_]]:
        """Standardised proposal draws (ndraws, per_draw) and the choice between two roots."""
        shape = (self.size, self.per_draw)
        if self.noise.family == "student_t":
            eps = rng.standard_t(np.broadcast_to(self.nu[:, None], shape))
        else:
            eps = rng.standard_normal(shape)
        return eps, rng.random(shape) < 0.5

    def coverage(self, y: float) -> float:
        """Share of the draws whose mean curve reaches ``y`` (``C - C0``, farads)."""
        log_y = np.log(-y)
        reaching = (self.reach[0] <= log_y) & (log_y <= self.reach[1])
        return float(np.count_nonzero(reaching)) / self.size

    def mean_reading(self, K: ArrayLike) -> Array:
        """Mean reading ``C - C0`` (farads) of every draw at ``K = F / mu0``.

        ``K`` has shape (..., ndraws), the draws along the last axis; table
        interpolation as in :meth:`predict`.
        """
        K = np.asarray(K, dtype=float)
        A = np.interp(K, self.table_K, self.table_A)
        B = np.interp(K, self.table_K, self.table_B)
        return -np.exp(self.log_q + A + self.gamma * B)

    def _roots(self, log_y: float, rising: bool) -> tuple[Array, Array]:
        """Per draw: K where the mean curve meets the reading, and |d|dC|/dK| there.

        ``rising``: on the rising part (before the peak of |dC|), else the falling part.
        """
        target = log_y - self.log_q
        sign = 1.0 if rising else -1.0
        if rising:
            lo, hi = np.zeros(self.size, dtype=np.intp), np.maximum(self.peak, 1)
        else:
            lo, hi = np.minimum(self.peak, _TABLE - 2), np.full(self.size, _TABLE - 1)
        for _ in range(int(np.ceil(np.log2(_TABLE)))):
            mid = (lo + hi) // 2
            value = self.table_A[mid] + self.gamma * self.table_B[mid]
            below = sign * (value - target) < 0
            lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
        hi = np.minimum(lo + 1, _TABLE - 1)
        lo = hi - 1
        g_lo = self.table_A[lo] + self.gamma * self.table_B[lo]
        g_hi = self.table_A[hi] + self.gamma * self.table_B[hi]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.nan_to_num(np.clip((target - g_lo) / (g_hi - g_lo), 0.0, 1.0))
        K = self.table_K[lo] + t * (self.table_K[hi] - self.table_K[lo])
        slope = np.exp(log_y) * np.abs(g_hi - g_lo) / (self.table_K[hi] - self.table_K[lo])
        return K, np.maximum(slope, np.finfo(float).tiny)

    def _mean_at(self, K: Array) -> Array:
        """:meth:`mean_reading` of ``K`` shaped (ndraws, per_draw)."""
        return self.mean_reading(K.T).T

    def importance_samples(
        self, y: float, rng: np.random.Generator | None = None
    ) -> tuple[Array, Array]:
        """Importance samples of ``K = F / mu0`` behind one reading, per draw.

        The proposal and weights of :meth:`predict` (module docstring): per draw,
        ``per_draw`` values of ``K`` around the root(s) of the mean curve, weighted by
        exact over proposal density and normalised within the draw, so every draw has
        total weight 1 (the draws mixed with equal weights) or 0 (no sample inside the
        force prior's range).

        Parameters
        ----------
        y : float
            The reading ``C - C0``, farads (negative).
        rng : numpy.random.Generator, optional
            Fresh standardised proposal draws for this reading; default the shared
            ones (common random numbers across readings, as :meth:`predict` uses).

        Returns
        -------
        K : ndarray, shape (ndraws, per_draw), metres^2 (``F / mu0``, eq. 10)
        w : ndarray, shape (ndraws, per_draw)
        """
        log_y = float(np.log(-y))
        # Draws whose |dC| peaks inside the range and falls back below the reading by
        # U_max meet it twice: their proposal is an equal mixture around both roots.
        K1, slope1 = self._roots(log_y, rising=True)
        K2, slope2 = self._roots(log_y, rising=False)
        two = log_y > self.second_root_above
        scale = self.sigma * (-y if self.noise.noise == "proportional" else 1.0)
        eps, pick = (self.eps, self.pick) if rng is None else self._proposal(rng)
        if self.noise.family == "student_t":
            nu = self.nu[:, None]

            def log_kernel(z: Array) -> Array:
                return -0.5 * (nu + 1.0) * np.log1p(z**2 / nu)
        else:

            def log_kernel(z: Array) -> Array:
                return -0.5 * z**2

        second = two[:, None] & pick
        width1 = (self.widen * scale / slope1)[:, None]
        width2 = (self.widen * scale / slope2)[:, None]
        K_star = np.where(second, K2[:, None], K1[:, None])
        width = np.where(second, width2, width1)
        K = K_star + width * eps
        q1 = log_kernel((K - K1[:, None]) / width1) - np.log(width1)
        q2 = log_kernel((K - K2[:, None]) / width2) - np.log(width2)
        log_q = np.where(two[:, None], np.logaddexp(q1, q2) - np.log(2.0), q1)
        inside = (K >= self.table_K[0]) & (K <= self.table_K[-1])
        K = np.clip(K, self.table_K[0], self.table_K[-1])
        log_p = reading_log_density(y, self._mean_at(K), self.noise, self.sigma, self.nu)
        log_w = np.where(inside, log_p - log_q, -np.inf)
        peak = np.max(log_w, axis=1, keepdims=True)
        ok = np.isfinite(peak[:, 0])
        w = np.exp(log_w - np.where(np.isfinite(peak), peak, 0.0))
        w[ok] /= w[ok].sum(axis=1, keepdims=True)
        w[~ok] = 0.0
        return K, w

    def predict(
        self,
        y: float,
        rng: np.random.Generator,
        *,
        level: float = 0.90,
        min_ess: float = 1000.0,
    ) -> BatchForce:
        """The force behind one reading ``y = C - C0`` (farads, negative for this sensor)."""
        K, w = self.importance_samples(y)
        ok = np.any(w > 0, axis=1)
        ess = float(w.sum() ** 2 / np.sum(w * w)) if ok.any() else 0.0
        if ess < min_ess or ok.mean() < 0.99:
            return self._grid(y, rng, level)
        force = (self.mu0[:, None] * K).ravel()
        order = np.argsort(force)
        cdf = np.cumsum(w.ravel()[order])
        cdf /= cdf[-1]
        probs = np.array([0.5 - level / 2, 0.5, 0.5 + level / 2])
        at = np.minimum(np.searchsorted(cdf, probs), cdf.size - 1)
        lower, median, upper = force[order][at]
        U = np.interp(K, self.table_K, self.table_U).ravel()[order]
        median_U = _weighted_median(U, w.ravel()[order])
        return BatchForce(
            float(median), float(lower), float(upper), median_U, self.coverage(y), ess, "importance"
        )

    def _grid(self, y: float, rng: np.random.Generator, level: float) -> BatchForce:
        p = predict_force_from_dC(
            self.draws, self.design, y, rng, self.likelihood, U_max=self.U_max, level=level
        )
        return BatchForce(
            p.median, p.lower, p.upper, float(np.median(p.U)), self.coverage(y), np.nan, "grid"
        )


def _weighted_median(values: Array, weights: Array) -> float:
    order = np.argsort(values)
    cdf = np.cumsum(weights[order])
    return float(values[order][np.searchsorted(cdf, 0.5 * cdf[-1])])
