"""Many readings at once: the force behind each of a batch of capacitance readings.

The grid method (:func:`bayes_tactile.predict.inversion.predict_force_from_dC`) costs
about a second per reading; here each reading costs only what depends on it, for all
draws at once. The force prior is uniform in ``K = F / mu0`` (eq. 10); the model is
read from 1-D tables in ``U`` of ``K``, ``log|plate|`` and ``log(U/D_e)`` (eq. 12:
``log|dC| = log(q eps_r) + log|plate| + gamma log(U/D_e)``) at a fractional node index
``s``; per draw, ``per_draw`` values of ``s`` come from a Student-t proposal around the
root of its mean curve, weighted by exact over proposal density and divided by the
draw's evidence under the linearised curve, so each draw weighs 1 in the mixture.
Below ``min_ess``, or when the mean weight departs from 1 by more than 5 %, a reading
falls back to the grid method.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

from bayes_tactile.inference.draws import Draws
from bayes_tactile.inference.noise import noise_parameters
from bayes_tactile.physics import model
from bayes_tactile.physics.design import U_OVER_H_MAX, SensorDesign
from bayes_tactile.predict.curves import U_MIN_OVER_H
from bayes_tactile.predict.inversion import predict_force_from_dC

__all__ = ["BatchForce", "ForceReadout"]

Array = NDArray[np.float64]

#: Points of the 1-D tables: geometric nodes 1.3% apart in U (interpolation errs by
#: ~2e-5 relative).
_TABLE = 1025


@dataclasses.dataclass(frozen=True)
class BatchForce:
    """The force behind one reading of a batch (N), its median displacement (m) and diagnostics.

    ``coverage``: share of draws reaching the reading; ``ess``: of the importance
    weights (``nan`` for the grid method); ``method``: ``"importance"`` or ``"grid"``.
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

    ``rng`` makes the proposal draws once, shared by every reading; ``per_draw``
    importance samples per draw and reading; ``widen`` the proposal scale over the
    linearised posterior's.
    """

    def __init__(
        self,
        draws: Mapping[str, ArrayLike],
        design: SensorDesign,
        likelihood: object,
        rng: np.random.Generator,
        *,
        U_max: float | None = None,
        per_draw: int = 2,
        widen: float = 1.0,
    ) -> None:
        self.design = design
        self.U_max = 0.5 * design.H if U_max is None else float(U_max)
        if not 0 < self.U_max < U_OVER_H_MAX * design.H:
            raise ValueError(f"U_max = {self.U_max!r} m: must lie in (0, {U_OVER_H_MAX:.4f} H)")
        draws = Draws.of(draws)
        self.size = draws.size
        self.draws, self.likelihood = draws, likelihood
        self.per_draw, self.widen = int(per_draw), float(widen)
        self.noise, self.sigma, self.nu = noise_parameters(draws, "dC", likelihood)
        self.mu0, self.gamma = draws.mu0, draws.gamma
        self.log_q = np.log(draws.q_eps_r(design))
        U = np.geomspace(U_MIN_OVER_H * design.H, self.U_max, _TABLE)
        plate, log_ratio = model.capacitance_basis(U, design)
        self.table_U, self.table_K = U, model.force_per_mu0(U, design)
        self.table_A, self.table_B = np.log(np.abs(plate)), log_ratio
        # A table at fractional index s: table[i] + (s - i) step[i], i = floor(s).
        self.step_U, self.step_K = np.diff(self.table_U), np.diff(self.table_K)
        self.step_A, self.step_B = np.diff(self.table_A), np.diff(self.table_B)
        self.log_step_K = np.log(self.step_K)
        g = self.table_A[None, :] + self.gamma[:, None] * self.table_B[None, :]
        # |dC| may peak inside (0, U_max] (strongly negative gamma): a reading above
        # the draw's value at U_max then meets the curve twice.
        self.peak = np.argmax(g, axis=1)
        self.second_root_above = np.where(self.peak < _TABLE - 1, g[:, -1] + self.log_q, np.inf)
        self.reach = (g[:, 0] + self.log_q, g[np.arange(self.size), self.peak] + self.log_q)
        #: The draws whose ``|dC|`` peaks inside the range (a reading can meet them twice).
        self.two_root_draws = np.flatnonzero(np.isfinite(self.second_root_above))
        # Standardised proposal draws shared by every reading, (per_draw, ndraws): a
        # Student-t of PROPOSAL_NU degrees of freedom, fewer if the noise has fewer.
        nu_noise = self.nu if self.nu is not None else np.full(self.size, np.inf)
        self.proposal_nu = np.minimum(nu_noise, PROPOSAL_NU)
        shape = (self.size, self.per_draw)
        eps = rng.standard_t(np.broadcast_to(self.proposal_nu[:, None], shape))
        self.eps = np.ascontiguousarray(eps.T)
        self.pick = np.ascontiguousarray((rng.random(shape) < 0.5).T)
        self.log_kernel_eps = self._log_kernel(self.eps)

    def coverage(self, y: float) -> float:
        """Share of the draws whose mean curve reaches ``y`` (``C - C0``, farads)."""
        log_y = np.log(-y)
        reaching = (self.reach[0] <= log_y) & (log_y <= self.reach[1])
        return float(np.count_nonzero(reaching)) / self.size

    def _log_dC(self, node: NDArray[np.intp], rows: Any) -> Array:
        """``log|dC|`` of the draws ``rows`` at table nodes ``node`` (rows first)."""
        gamma, log_q = self.gamma[rows], self.log_q[rows]
        if node.ndim == 2:
            gamma, log_q = gamma[:, None], log_q[:, None]
        return self.table_A[node] + gamma * self.table_B[node] + log_q

    def _steps(self, log_y: Array) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """Per draw and reading ``log|y|``, the table step of the root before the peak and after.

        ``falling`` has a row per draw of ``two_root_draws`` only.
        """
        size, n = self.size, log_y.size
        everyone = np.arange(size)
        top = np.maximum(self.peak, 1)
        first = self._first_at_least(log_y, everyone, np.zeros(size, dtype=np.intp), top, 1.0)
        rising = np.clip(first, 1, top[:, None], out=first)
        rising -= 1
        falling = np.empty((0, n), dtype=np.intp)
        rows = self.two_root_draws
        if np.any(self.second_root_above[rows] < log_y.max()):
            # After the peak |dC| falls: searched negated.
            low = np.minimum(self.peak[rows], _TABLE - 2)
            last = np.full(rows.size, _TABLE - 1)
            first = self._first_at_least(-log_y, rows, low, last, -1.0)
            falling = np.clip(first, low[:, None] + 1, _TABLE - 1) - 1
        return rising, falling

    def _first_at_least(
        self,
        key: Array,
        rows: NDArray[np.intp],
        lo: NDArray[np.intp],
        hi: NDArray[np.intp],
        sign: float,
    ) -> NDArray[np.intp]:
        """Per draw of ``rows``: the first node of ``lo..hi`` where ``sign log|dC| >= key``.

        ``hi + 1`` where every node is below. A few keys: bisection of every draw at
        once; many: one sorted search per draw. The same nodes either way.
        """
        if key.size <= _SEARCH_PER_DRAW:
            shape = (rows.size, key.size)
            left = np.broadcast_to(lo[:, None], shape).copy()
            right = np.broadcast_to(hi[:, None] + 1, shape).copy()
            active = left < right
            while active.any():  # lower bound: value(left - 1) < key <= value(right)
                mid = (left + right) // 2
                value = sign * self._log_dC(np.minimum(mid, _TABLE - 1), rows)
                below = active & (value < key)
                left = np.where(below, mid + 1, left)
                right = np.where(active & ~below, mid, right)
                active = left < right
            return left
        out = np.empty((rows.size, key.size), dtype=np.intp)
        nodes = np.arange(_TABLE)
        for i, row in enumerate(rows):
            curve = sign * self._log_dC(nodes[lo[i] : hi[i] + 1], row)
            out[i] = lo[i] + np.searchsorted(curve, key)
        return out

    def _root(self, log_y: float, step: NDArray[np.intp], rows: Any) -> tuple[Array, Array]:
        """Fractional node ``s`` (clipped to ``step``) where the draws ``rows`` meet the reading.

        Also ``d|dC|/ds`` there (farads per table step).
        """
        at_lo, at_hi = self._log_dC(step, rows), self._log_dC(step + 1, rows)
        rise = at_hi - at_lo
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.clip((log_y - at_lo) / rise, 0.0, 1.0)
        t[rise == 0.0] = 0.0  # a flat step (0/0)
        slope = np.exp(log_y) * np.maximum(np.abs(rise), np.finfo(float).tiny)
        return step + t, slope

    def predict(
        self,
        y: float,
        rng: np.random.Generator,
        *,
        level: float = 0.90,
        min_ess: float = 1000.0,
    ) -> BatchForce:
        """The force behind one reading ``y = C - C0`` (farads): a row of :meth:`predict_many`."""
        return self.predict_many([y], rng, level=level, min_ess=min_ess)[0]

    def predict_many(
        self,
        ys: ArrayLike,
        rng: np.random.Generator,
        *,
        level: float = 0.90,
        min_ess: float = 1000.0,
    ) -> list[BatchForce]:
        """The force behind each reading of ``ys = C - C0`` (farads).

        A reading's result does not depend on the others in the batch; ``rng`` serves
        the grid method of a reading with too few effective samples.
        """
        ys = np.atleast_1d(np.asarray(ys, dtype=float))
        out: list[BatchForce] = []
        for start in range(0, ys.size, _CHUNK):
            chunk = ys[start : start + _CHUNK]
            rising, falling = self._steps(np.log(-chunk))
            out.extend(
                self._importance(float(y), rising[:, r], falling[:, r], rng, level, min_ess)
                for r, y in enumerate(chunk)
            )
        return out

    def _importance(
        self,
        y: float,
        rising: NDArray[np.intp],
        falling: NDArray[np.intp],
        rng: np.random.Generator,
        level: float,
        min_ess: float,
    ) -> BatchForce:
        """One reading: self-normalised importance sampling within each draw."""
        s, K, w = self._weights(y, rising, falling, self.eps, self.pick, self.log_kernel_eps)
        total = float(w.sum())
        ess = total**2 / float(np.sum(w * w)) if total > 0 else 0.0
        # The weights average 1 per sample when the linearised evidence is right.
        balance = total / w.size
        if ess < min_ess or not 1 - _BALANCE <= balance <= 1 + _BALANCE:
            return self._grid(y, rng, level)
        w = w.ravel()
        probs = (0.5 - level / 2, 0.5, 0.5 + level / 2)
        lower, median, upper = _weighted_quantiles((self.mu0 * K).ravel(), w, probs)
        # U rises with s (one table for every draw): the median s gives the median U.
        (s_median,) = _weighted_quantiles(s.ravel(), w, (0.5,))
        node_median = min(int(s_median), _TABLE - 2)
        median_U = float(
            self.table_U[node_median] + (s_median - node_median) * self.step_U[node_median]
        )
        return BatchForce(median, lower, upper, median_U, self.coverage(y), ess, "importance")

    def _weights(
        self,
        y: float,
        rising: NDArray[np.intp],
        falling: NDArray[np.intp],
        eps: Array,
        pick: NDArray[np.bool_],
        log_kernel_eps: Array,
    ) -> tuple[Array, Array, Array]:
        """Samples ``s`` and ``K`` behind one reading and their weights, (per_draw, ndraws)."""
        log_y = float(np.log(-y))
        s1, slope1 = self._root(log_y, rising, slice(None))
        scale = self.noise.scale(y, self.sigma)
        width1 = self.widen * scale / slope1
        # (s - s1) / width1 is eps itself: its kernel was evaluated once.
        s = s1 + width1 * eps
        log_q = log_kernel_eps - np.log(width1)
        log_Z = self._log_evidence(s1, slope1, scale, slice(None))
        two = np.flatnonzero(log_y > self.second_root_above)
        if two.size:
            # Draws meeting the reading twice: an equal mixture around both roots.
            slot = np.searchsorted(self.two_root_draws, two)  # its row of `falling`
            s2, slope2 = self._root(log_y, falling[slot], two)
            width2 = self.widen * scale[two] / slope2
            eps2, first = eps[:, two], s1[two]
            s[:, two] = np.where(pick[:, two], s2 + width2 * eps2, first + width1[two] * eps2)
            q1 = self._log_kernel((s[:, two] - first) / width1[two], two) - np.log(width1[two])
            q2 = self._log_kernel((s[:, two] - s2) / width2, two) - np.log(width2)
            log_q[:, two] = np.logaddexp(q1, q2) - np.log(2.0)
            log_Z[two] = np.logaddexp(log_Z[two], self._log_evidence(s2, slope2, scale[two], two))
        inside = (s >= 0.0) & (s <= _TABLE - 1)
        s = np.clip(s, 0.0, _TABLE - 1)
        node = np.minimum(s.astype(np.intp), _TABLE - 2)
        t = s - node
        A = self.table_A[node] + t * self.step_A[node]
        B = self.table_B[node] + t * self.step_B[node]
        K = self.table_K[node] + t * self.step_K[node]
        mean = -np.exp(self.log_q + A + self.gamma * B)
        # The noise's density wants the draws first, (ndraws, n): the transposed view.
        nu = None if self.nu is None else self.nu[:, None]
        log_p = self.noise.log_density(y, mean.T, self.sigma[:, None], nu).T
        # The force prior is uniform in K: its density per table step is dK/ds.
        log_u = np.where(inside, log_p + self.log_step_K[node] - log_q, -np.inf)
        # Each draw weighs 1: divided by its linearised evidence, or by its samples'
        # own mean where the draw does not reach the reading.
        reaching = (self.reach[0] <= log_y) & (log_y <= self.reach[1])
        if not reaching.all():
            top = np.max(log_u, axis=0)  # -inf: no sample inside, the draw weighs 0
            shift = np.where(np.isfinite(top), top, 0.0)
            with np.errstate(divide="ignore"):
                own = np.log(np.mean(np.exp(log_u - shift), axis=0)) + shift
            log_Z = np.where(reaching, log_Z, own)
        with np.errstate(invalid="ignore"):
            w = np.nan_to_num(np.exp(log_u - log_Z))
        return s, K, w

    def importance_samples(
        self, y: float, rng: np.random.Generator | None = None
    ) -> tuple[Array, Array]:
        """Importance samples of ``K = F / mu0`` behind one reading and their weights.

        Shape (ndraws, per_draw) each; ``rng`` draws fresh proposal draws instead of
        the shared ones.
        """
        rising, falling = self._steps(np.log(-np.array([float(y)])))
        if rng is None:
            eps, pick, kernel = self.eps, self.pick, self.log_kernel_eps
        else:
            shape = (self.per_draw, self.size)
            eps = rng.standard_t(np.broadcast_to(self.proposal_nu[None, :], shape))
            pick = rng.random(shape) < 0.5
            kernel = self._log_kernel(eps)
        _, K, w = self._weights(float(y), rising[:, 0], falling[:, 0], eps, pick, kernel)
        return K.T, w.T

    def mean_reading(self, K: ArrayLike) -> Array:
        """Mean reading ``C - C0`` (farads) of every draw at ``K``, shape (..., ndraws)."""
        K = np.asarray(K, dtype=float)
        A = np.interp(K, self.table_K, self.table_A)
        B = np.interp(K, self.table_K, self.table_B)
        return -np.exp(self.log_q + A + self.gamma * B)

    def _log_evidence(self, s: Array, slope: Array, scale: Array, rows: Any) -> Array:
        """Log of each draw's evidence ``integral p(y | K) dK`` under the linearised curve."""
        width = scale / slope
        ends = (np.array([0.0, _TABLE - 1])[:, None] - s) / width
        nu = None if self.nu is None else self.nu[rows]
        mass = self.noise.dist.cdf(ends[1], nu) - self.noise.dist.cdf(ends[0], nu)
        node = np.minimum(s.astype(np.intp), _TABLE - 2)
        with np.errstate(divide="ignore"):
            return self.log_step_K[node] - np.log(slope) + np.log(mass)

    def _log_kernel(self, z: Array, rows: Any = slice(None)) -> Array:
        """Log density of the standardised proposal at ``z`` (per_draw, rows)."""
        return stats.t.logpdf(z, self.proposal_nu[rows])

    def _grid(self, y: float, rng: np.random.Generator, level: float) -> BatchForce:
        p = predict_force_from_dC(
            self.draws, self.design, y, rng, self.likelihood, U_max=self.U_max, level=level
        )
        return BatchForce(
            p.median, p.lower, p.upper, float(np.median(p.U)), self.coverage(y), np.nan, "grid"
        )


#: Degrees of freedom of the Student-t proposal (or the noise's, if fewer).
PROPOSAL_NU = 4.0
#: Readings above which the root search goes draw by draw (ForceReadout._first_at_least).
_SEARCH_PER_DRAW = 16
#: Largest departure of the mean importance weight from 1 before the grid method is used.
_BALANCE = 0.05
#: Readings whose root steps are found together (memory: ndraws x _CHUNK indices).
_CHUNK = 1024
#: Bins of the first pass of :func:`_weighted_quantiles`.
_BINS = 1024


def _weighted_quantiles(
    values: Array, weights: Array, probs: tuple[float, ...]
) -> tuple[float, ...]:
    """The first sample, in sorted order, whose cumulative weight reaches each ``p``.

    A weighted histogram finds the bin of each quantile; only those bins are sorted.
    """
    lo, hi = float(values.min()), float(values.max())
    if not hi > lo:
        return tuple(lo for _ in probs)
    index = np.minimum(((values - lo) * (_BINS / (hi - lo))).astype(np.intp), _BINS - 1)
    cumulative = np.cumsum(np.bincount(index, weights=weights, minlength=_BINS))
    targets = np.asarray(probs) * cumulative[-1]
    bins = np.minimum(np.searchsorted(cumulative, targets), _BINS - 1)
    wanted = np.zeros(_BINS, dtype=bool)
    wanted[bins] = True
    members = np.flatnonzero(wanted[index])  # every sample of the bins wanted, one pass
    order = np.argsort(values[members])
    members = members[order]
    member_bins, member_values, member_weights = index[members], values[members], weights[members]
    out = []
    for k, target in zip(bins, targets, strict=True):
        inside = member_bins == k
        before = cumulative[k - 1] if k else 0.0
        running = before + np.cumsum(member_weights[inside])
        at = min(int(np.searchsorted(running, target)), running.size - 1)
        out.append(float(member_values[inside][at]))
    return tuple(out)
